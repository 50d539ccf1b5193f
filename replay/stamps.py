"""Log times that the core can trust: monotonic, with damaged stamps skipped and clock steps
absorbed.

Recorders stamp packets with the wall clock, and neither tlog stamps nor MCAP log times are
covered by any CRC. Three things happen in real logs:

- one damaged stamp (a flipped byte): a single packet far from its neighbours;
- a clock step (NTP sync on a companion computer that booted at 1970, or a manual set): every
  later stamp shifted by the same amount, forwards or backwards;
- small reordering (a recorder on several links): a stamp a little before the previous one.

Rules (``JUMP_NS`` = 10 s, ``REORDER_NS`` = 0.5 s): a stamp within ``[last - REORDER_NS,
last + JUMP_NS]`` is accepted (reordered ones clamped to ``last``). Any other stamp is held
back: if the next stamp lies within ``JUMP_NS`` after it, the step is real and both are
accepted; a forward step keeps its gap (a link outage is a real gap), a backward step is
re-based to continue at ``last`` (time never runs backwards for the core). Otherwise the held
packet is dropped and counted as a damaged record. Packets without a time of their own
(``None``: parser garbage) pass through stamped ``last``.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

JUMP_NS = 10 * 10**9
REORDER_NS = 5 * 10**8


class StampStats:
    """Counters of :func:`sanitize` (mutable, read after iteration)."""

    def __init__(self) -> None:
        self.dropped = 0  # packets with a damaged stamp, skipped
        self.steps = 0  # clock steps accepted (forward gaps and re-based backward steps)
        self.reordered = 0  # stamps clamped to the previous one


def sanitize(items: Iterable[tuple[int | None, T]], stats: StampStats) -> Iterator[tuple[int, T]]:
    """(raw_t_ns or None, item) -> (t_ns, item) with monotonic t_ns (rules in the docstring)."""
    last: int | None = None
    offset = 0
    held: tuple[int, T] | None = None  # (raw t + offset, item) waiting for confirmation
    for raw, item in items:
        if raw is None:  # garbage: no samples, only counters; never held back
            yield (0 if last is None else last), item
            continue
        t = raw + offset
        if last is None or last - REORDER_NS <= t <= last + JUMP_NS:
            if held is not None:
                stats.dropped += 1  # the held stamp was an outlier: its neighbours agree
                held = None
            if last is not None and t < last:
                stats.reordered += 1
                t = last
            last = t
            yield t, item
            continue
        if held is not None and 0 <= t - held[0] <= JUMP_NS:
            stats.steps += 1
            if held[0] < last:  # backward step: continue at `last`
                offset += last - held[0]
                t += last - held[0]
                held = (last, held[1])
            yield held
            last = t
            held = None
            yield t, item
            continue
        if held is not None:
            stats.dropped += 1
        held = (t, item)
    if held is not None:
        stats.dropped += 1  # an unconfirmed stamp at the very end
