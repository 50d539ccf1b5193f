"""The replay driver: a log's samples through the monitor core, on log time.

The same :class:`companion.core.MonitorCore` as the live app, given the same samples in the same
order with the same ``t_ns``; only the clock differs (log time instead of the monotonic clock)
and actions are recorded instead of sent. The samples received at one time are fed, then the
core is polled at that time (health, fixed-rate cycles), in the live loop's order (``drive``).

Forecaster latency is measured with a fixed clock (``clock_ns=lambda: 0``) so a replay does not
depend on the machine: two runs give identical output, and no forecast-deadline health issue
appears that the live run did not have. Speed: as fast as possible by default, or paced to
``speed`` x real time (``speed=1`` replays in the log's own time).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from companion.config import MonitorConfig
from companion.decisions import CycleResult, Requirement
from mavlink_io.samples import Sample
from models.api import Forecaster
from replay.errors import ReplayError
from replay.sources import LogSource, SourceStats, make_source
from replay.truth import Truth, TruthBuilder


@dataclass(frozen=True)
class ReplayRun:
    """One log replayed. ``cycles``: every CycleResult the core returned, in order."""

    path: str
    kind: str
    cycles: tuple[CycleResult, ...]
    truth: Truth
    stats: SourceStats
    wall_s: float
    first_t_ns: int | None
    last_t_ns: int | None

    @property
    def log_duration_s(self) -> float:
        if self.first_t_ns is None or self.last_t_ns is None:
            return 0.0
        return (self.last_t_ns - self.first_t_ns) / 1e9

    @property
    def realtime_factor(self) -> float | None:
        """Log seconds replayed per wall-clock second."""
        return self.log_duration_s / self.wall_s if self.wall_s > 0 else None


def _zero_clock() -> int:
    return 0


def drive(
    core,
    samples: Iterable[Sample],
    on_sample: Callable[[Sample], None] | None = None,
    speed: float | None = None,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
) -> list[CycleResult]:
    """Feed ``samples`` to ``core`` the way the live loop does; returns every CycleResult.

    The live loop (companion.app) decodes and feeds what one receive call returned, then polls
    the core at that time. A log keeps the receive time of every packet, so here the samples
    that share one log time are fed, then ``poll(t)`` runs; a log stamped per packet gives a
    feed and a poll per packet. ``speed``: None = as fast as possible; X > 0 = X times real time:
    a sample is fed once ``clock()`` (s) is (its log time - the first) / speed past the start,
    ``sleep`` waiting for it (tests inject both).
    """
    if speed is not None and not speed > 0:
        raise ReplayError(f"--speed {speed}: expected a positive real-time factor")
    cycles: list[CycleResult] = []
    append = cycles.append
    poll, feed = core.poll, core.feed
    t0_log: int | None = None
    t0_wall = clock()
    prev: int | None = None
    for s in samples:
        t = s.t_ns
        if prev is not None and t != prev:
            r = poll(prev)
            if r is not None:
                append(r)
        prev = t
        if speed is not None:
            if t0_log is None:
                t0_log = t
            ahead = (t - t0_log) / 1e9 / speed - (clock() - t0_wall)
            if ahead > 0:
                sleep(ahead)
        if on_sample is not None:
            on_sample(s)
        r = feed(s)
        if r is not None:
            append(r)
    if prev is not None:
        r = poll(prev)
        if r is not None:
            append(r)
    return cycles


def make_core(config: MonitorConfig, forecasters: Mapping[Requirement, Forecaster]):
    """The monitor core as replay runs it: fixed latency clock (see module docstring)."""
    from companion.core import MonitorCore

    return MonitorCore(config, forecasters, clock_ns=_zero_clock)


def replay_source(
    source: LogSource,
    config: MonitorConfig,
    forecasters: Mapping[Requirement, Forecaster],
    speed: float | None = None,
    progress: bool | None = False,
) -> ReplayRun:
    """Replay one opened source through a fresh core. ``progress``: a tqdm bar over the file's
    bytes (None: only when stderr is a terminal)."""
    for f in forecasters.values():
        # Sampling forecasters (DeepAR) draw noise from a generator: restart it so a log's
        # result does not depend on the logs replayed before it in this process.
        reseed = getattr(f, "reseed", None)
        if reseed is not None:
            reseed()
    core = make_core(config, forecasters)
    truth = TruthBuilder()
    bar = None
    if progress is not False:
        from tqdm import tqdm

        size = source.path.stat().st_size
        bar = tqdm(
            total=size,
            unit="B",
            unit_scale=True,
            desc=source.path.name,
            leave=False,
            disable=None if progress is None else False,
        )
    on_sample = truth.add
    if bar is not None:
        position = source.position
        count = [0]

        def on_sample(s: Sample, _add=truth.add) -> None:
            _add(s)
            count[0] += 1
            if count[0] % 2000 == 0:
                bar.update(position() - bar.n)

    t0 = time.perf_counter()
    try:
        cycles = drive(core, source.samples(), on_sample, speed)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    st = source.stats()
    return ReplayRun(
        path=str(source.path),
        kind=source.kind,
        cycles=tuple(cycles),
        truth=truth.build(config.runway),
        stats=st,
        wall_s=wall,
        first_t_ns=st.first_t_ns,
        last_t_ns=st.last_t_ns,
    )


def replay_file(
    path: str | Path,
    config: MonitorConfig,
    forecasters: Mapping[Requirement, Forecaster],
    speed: float | None = None,
    progress: bool | None = False,
) -> ReplayRun:
    """Open ``path`` with :func:`make_source` (estimator mapping from ``config``) and replay it."""
    source = make_source(path, config.mavlink.estimator)
    return replay_source(source, config, forecasters, speed, progress)
