"""Helpers of the SITL tests (beside conftest.py's fixtures)."""

from __future__ import annotations

MAX_GAP_S = 1.0  # simulated s between two driver steps (one control period) beyond which a
# run is not valid


def run_unstalled(session, *args, attempts: int = 3, runner=None, **kw):
    """``session.run(...)`` (or ``runner(...)``, e.g. ``session.run_ads``), again when the
    driver fell behind SITL (a starved process on a loaded machine steers on stale poses,
    sim/sitl_driver.py ``max_step_gap_s``): that run is not the study's vehicle, and its
    outcome says nothing about the monitor."""
    runner = runner or session.run
    for _ in range(attempts - 1):
        r = runner(*args, **kw)
        if r.outcome.max_step_gap_s <= MAX_GAP_S:
            return r
    r = runner(*args, **kw)
    assert r.outcome.max_step_gap_s <= MAX_GAP_S, (
        f"the SITL driver fell {r.outcome.max_step_gap_s} simulated s behind in each of "
        f"{attempts} runs (machine overloaded? lower $COMPANION_SITL_SPEEDUP)"
    )
    return r
