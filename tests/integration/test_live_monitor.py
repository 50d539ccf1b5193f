"""The live monitor and the autopilot emulator as two processes over UDP loopback: warnings
before violations, the mode command acknowledged and effective, silence on a nominal run.

The monitor runs with the analytic test forecaster (the pipeline is under test here, not a
trained model) and its clock scaled by the emulator's speed-up. Ground truth is the emulator's
own record: the TRUE cte, STATUSTEXT arrival times and mode changes in simulated seconds.
"""

from __future__ import annotations

import pytest
from _live_util import breach_texts, run_live, write_config

from harness.demo import counterfactual

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

VIOLATING_SEED = 70  # estimator locks onto a parallel line: |cte| >= 5 m at ~36 s; the analytic
# test model warns early enough on it for ArduRover's coast (sim/stops.py), not on 53
NOMINAL_SEED = 89  # well-behaved estimator for the first 40 s


@pytest.fixture(scope="module")
def violating_truth():
    cf = counterfactual(VIOLATING_SEED)
    assert cf.first_cte_violation_s is not None and cf.first_cte_violation_s > 30
    return cf


def test_warning_precedes_cte_violation_and_acked_hold_stops_inside_corridor(
    tmp_path, violating_truth
):
    cfg = write_config(tmp_path / "m.yaml", "ardupilot-rover", he=False)
    run = run_live(tmp_path, VIOLATING_SEED, 60.0, cfg)
    emu, mon = run.emulator, run.monitor
    assert run.monitor_rc == 0
    warned = breach_texts(emu, "CTE")
    assert warned, emu["statustexts"]
    assert warned[0]["t_s"] <= violating_truth.first_cte_violation_s - 1.0
    assert warned[0]["src_component"] == 191 and warned[0]["src_system"] == 1
    assert (176, 0) in {(c, r) for _t, c, r in emu["commands"]}  # DO_SET_MODE ACCEPTED
    assert [m for _t, m in emu["mode_changes"]] == ["HOLD"]
    assert mon["actions"][0]["result"] == "ACCEPTED" and not mon["actions"][0]["suppressed"]
    assert emu["first_cte_violation_s"] is None
    assert emu["max_abs_cte_m"] < 5.0 and emu["stopped_s"] is not None
    assert mon["autopilot"] == [1, 1]
    assert mon["heartbeats_sent"] >= 3 and mon["stream_requests"] > 0
    assert "Action HOLD accepted" in [t["text"] for t in emu["statustexts"]]
    assert run.monitor_out.strip().splitlines()[-1].startswith("companion: ")
    assert any(c["forecasts"].get("cte") for c in run.cycle_log)


def test_warnings_only_run_warns_a_second_before_the_actual_violation_and_commands_nothing(
    tmp_path, violating_truth
):
    cfg = write_config(tmp_path / "m.yaml", "ardupilot-rover", he=False)
    run = run_live(tmp_path, VIOLATING_SEED, 55.0, cfg, monitor_args=("--no-action",))
    emu, mon = run.emulator, run.monitor
    t_v = emu["first_cte_violation_s"]
    assert t_v is not None and abs(t_v - violating_truth.first_cte_violation_s) < 0.2
    warned = breach_texts(emu, "CTE")
    assert warned and warned[0]["t_s"] <= t_v - 1.0
    assert 176 not in {c for _t, c, _r in emu["commands"]}
    assert emu["mode_changes"] == []
    assert mon["actions"] and all(a["suppressed"] for a in mon["actions"])


def test_nominal_run_raises_no_warning_and_no_command(tmp_path):
    cfg = write_config(tmp_path / "m.yaml", "ardupilot-rover", he=True)
    run = run_live(tmp_path, NOMINAL_SEED, 40.0, cfg)
    emu, mon = run.emulator, run.monitor
    assert emu["first_cte_violation_s"] is None and emu["first_he_violation_s"] is None
    assert breach_texts(emu) == []
    assert mon["warnings"] == 0 and mon["criticals"] == 0 and mon["actions"] == []
    assert emu["mode_changes"] == []
    assert mon["cycles"] >= 30  # it was monitoring: about one cycle per estimator output
    assert sum(1 for c in run.cycle_log if c["forecasts"]) >= 20
