"""JSON-lines log of every control cycle: inputs (fused state, estimator, metrics), forecasts
and decisions (alerts, actions, health, episode). One JSON object per line.

The writer takes a text IO (a file, ``sys.stdout`` or ``io.StringIO`` in tests); it never opens
files itself. ``include_timing=False`` leaves out forecaster latencies so two runs over the same
inputs produce byte-identical logs (the replay determinism check).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import IO

from companion.decisions import CycleResult


class CycleLogWriter:
    """Appends one line per :class:`CycleResult` to ``stream``."""

    def __init__(self, stream: IO[str], include_timing: bool = True, flush_every: int = 1) -> None:
        self.stream = stream
        self.include_timing = include_timing
        self.flush_every = max(1, flush_every)
        self.count = 0

    def write(self, result: CycleResult) -> None:
        line = json.dumps(
            result.to_json_dict(self.include_timing), separators=(",", ":"), allow_nan=False
        )
        self.stream.write(line + "\n")
        self.count += 1
        if self.count % self.flush_every == 0:
            self.stream.flush()

    def close(self) -> None:
        """Flush; the caller owns (and closes) the stream."""
        self.stream.flush()


def read_cycle_log(stream: IO[str]) -> Iterator[dict]:
    """Yield the cycle dicts of a log written by :class:`CycleLogWriter` (blank lines skipped)."""
    for line in stream:
        line = line.strip()
        if line:
            yield json.loads(line)
