"""The in-process closed loop (harness/sim_driver.py, used by bench/closed_loop.py) behaves
like the two-process UDP loop, and its world-only replay of an action reproduces it."""

from __future__ import annotations

import pytest
from _live_util import breach_texts, run_live, write_config

from companion.app import load_forecasters
from companion.config import load_config
from harness.sim_driver import run_closed_loop, world_outcome
from sim.scenarios import sample_scenarios

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]


@pytest.fixture(scope="module")
def rover_cte(tmp_path_factory):
    path = write_config(tmp_path_factory.mktemp("cfg") / "m.yaml", "ardupilot-rover", he=False)
    cfg = load_config(path)
    return path, cfg, load_forecasters(cfg, test_forecaster=True)[0]


def test_world_outcome_reproduces_the_closed_loop_world_after_the_action(rover_cte):
    _path, cfg, fc = rover_cte
    run = run_closed_loop(99, cfg, fc, action_enabled=True)
    assert run.outcomes and run.outcomes[0].acked
    t_a = run.outcomes[0].t_ns / 1e9
    got = world_outcome(99, sample_scenarios(1, 99)[0], "hold", t_a)
    assert got == (
        run.first_cte_violation_s,
        run.first_he_violation_s,
        run.max_abs_cte_m,
        run.duration_s,
    )
    off = world_outcome(99, sample_scenarios(1, 99)[0], None, None)
    assert off[0] is not None and run.first_cte_violation_s is None  # the action mattered


def test_in_process_loop_warns_and_acts_like_the_udp_loop(tmp_path, rover_cte):
    path, cfg, fc = rover_cte
    sim = run_closed_loop(99, cfg, fc, action_enabled=True)
    live = run_live(tmp_path, 99, 60.0, path)
    t_sim = sim.warnings()[0].t_s
    t_live = breach_texts(live.emulator, "CTE")[0]["t_s"]
    assert abs(t_sim - t_live) <= 1.0  # one control cycle of scheduling jitter at most
    assert abs(sim.action_applied_s - live.emulator["mode_changes"][0][0]) <= 1.0
    assert sim.first_cte_violation_s is None and live.emulator["first_cte_violation_s"] is None
    assert abs(sim.max_abs_cte_m - live.emulator["max_abs_cte_m"]) < 0.3
