"""A live run recorded to tlog and MCAP replays to the same decisions (DESIGN.md: one core,
three drivers). The recorder stamps every packet with the driver time its samples got, so the
replay driver (feed a receive batch, then poll at its time) repeats the live control cycles."""

from __future__ import annotations

import pytest
from _live_util import run_live, write_config

from companion.app import load_forecasters
from companion.config import load_config

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

_POLICY = ("predicted_violation", "escalation", "clear", "episode")


def _decisions(cycles: list[dict], t0: int) -> list[tuple]:
    """Estimator-triggered cycles: time since the first, policy alerts, forecasts."""
    out = []
    for c in cycles:
        if c["trigger"] != "estimator":
            continue
        alerts = tuple(a["text"] for a in c["alerts"] if a["kind"] in _POLICY)
        fc = tuple((r, round(f["tail_max"], 9)) for r, f in sorted(c["forecasts"].items()))
        states = tuple((r, d["state"]) for r, d in sorted(c["decisions"].items()))
        out.append((c["t_ns"] - t0, alerts, fc, states))
    return out


def test_recorded_live_run_replays_to_the_same_decisions(tmp_path):
    from replay.driver import replay_file

    cfg_path = write_config(tmp_path / "m.yaml", "ardupilot-rover", he=False)
    tlog, mcap = tmp_path / "live.tlog", tmp_path / "live.mcap"
    run = run_live(
        tmp_path,
        53,
        55.0,
        cfg_path,
        monitor_args=("--record", str(tlog), "--mcap", str(mcap), "--no-action"),
    )
    live = [c for c in run.cycle_log if c["trigger"] == "estimator"]
    assert len(live) > 30 and any(c["alerts"] for c in live)
    cfg = load_config(cfg_path)
    fc, _ = load_forecasters(cfg, test_forecaster=True)
    want = _decisions(live, live[0]["t_ns"])
    for path in (tlog, mcap):
        rep = [c.to_json_dict() for c in replay_file(path, cfg, fc).cycles]
        rep = [c for c in rep if c["trigger"] == "estimator"]
        got = _decisions(rep, rep[0]["t_ns"])
        assert got == want, path.suffix
    # the comparison covered a cte alert: a WARNING ("CTE breach ..."), or the CRITICAL at once
    # when the stop was already due (cte waits for no debounce and no persistence before acting)
    cte = ("CTE breach", "CTE CRIT")
    assert any(a.startswith(cte) for _t, alerts, _f, _s in want for a in alerts)
