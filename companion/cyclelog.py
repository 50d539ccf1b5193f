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

    def flush(self) -> None:
        self.stream.flush()

    def close(self) -> None:
        """Flush; the caller owns (and closes) the stream."""
        self.stream.flush()


def read_cycle_log(stream: IO[str]) -> Iterator[dict]:
    """Yield the cycle dicts of a log written by :class:`CycleLogWriter` (blank lines skipped).

    A last line without its newline is a record cut by a killed writer: it is skipped, so a
    log reads up to its last complete record. Any other malformed line raises ValueError."""
    for line in stream:
        if not line.endswith("\n"):
            try:
                obj = json.loads(line)
            except ValueError:
                return  # the cut record at the end
            yield obj
            return
        line = line.strip()
        if line:
            yield json.loads(line)
