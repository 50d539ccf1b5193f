"""The ADS world (sim/ads/): lane keeping on the circuit, resets, the study's preprocessing,
and the 31-run design's statistics against the study's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.scenario import Weather
from geometry import LAKE_CIRCUIT
from models.dataset import load_dataset, save_dataset
from models.errors import DatasetError
from sim.ads.generate import generate_ads_dataset, split_run
from sim.ads.scenarios import AdsScenario, lhs_design, study_design
from sim.ads.stats import ads_stats
from sim.ads.steering import SteeringParams
from sim.ads.world import AdsConfig, AdsWorld


def test_clear_weather_keeps_the_lane_for_a_whole_lap():
    w = AdsWorld([AdsScenario(Weather.CLEAR, 0.0)], LAKE_CIRCUIT, seed=3)
    worst = 0.0
    while not w.done.all():
        w.step()
        worst = max(worst, abs(float(w.cte_m[0])))
    assert w.resets[0] == 0
    assert worst < 1.0  # 1.5 deg of estimator noise, 25 m bends at 10 m/s
    assert w.t_s == pytest.approx(LAKE_CIRCUIT.length_m / 10.0, rel=0.05)


def test_perfect_estimator_follows_the_centerline_through_the_twisty_half():
    cfg = AdsConfig(steering=SteeringParams(perfect=True), laps=0.5)
    w = AdsWorld([AdsScenario(Weather.SNOW, 100.0, start_frac=0.4)], LAKE_CIRCUIT, 0, cfg)
    worst = 0.0
    while not w.done.all():
        w.step()
        worst = max(worst, abs(float(w.cte_m[0])))
    assert worst < 0.5 and w.resets[0] == 0


def test_a_car_off_the_road_is_reset_at_the_next_waypoint_on_the_centerline():
    cfg = AdsConfig()
    w = AdsWorld([AdsScenario(Weather.CLEAR, 0.0)], LAKE_CIRCUIT, 0, cfg)
    w.step()
    # Push the car 15 m to the left, beyond the edge + half the car (7.5 m), too far to
    # steer back within reset_after_s.
    h = float(w.heading_rad[0])
    w.e = w.e - 15.0 * math.cos(h)
    w.n_m = w.n_m + 15.0 * math.sin(h)
    before = float(w.progress_m[0])
    steps = 0
    while w.resets[0] == 0 and steps < 200:
        w.step()
        steps += 1
    assert steps * cfg.dt_s == pytest.approx(cfg.reset_after_s, abs=2 * cfg.dt_s)
    assert abs(float(w.cte_m[0])) < 1e-6
    assert math.remainder(float(w.along_m[0]), cfg.reset_spacing_m) == pytest.approx(0.0, abs=1e-6)
    assert 0.0 < float(w.progress_m[0]) - before <= cfg.reset_spacing_m + 15.0


def test_worlds_are_deterministic_per_run_whatever_else_is_simulated():
    sc = study_design()
    a = AdsWorld(sc[25:27], LAKE_CIRCUIT, 4, indices=[25, 26])
    b = AdsWorld(sc, LAKE_CIRCUIT, 4)
    for _ in range(400):
        a.step()
        b.step()
    assert np.array_equal(a.cte_m, b.cte_m[25:27])
    assert np.array_equal(a.sa_est_rad, b.sa_est_rad[25:27])


def test_split_run_cuts_at_resets_drops_short_pieces_and_chunks_long_ones():
    reset = np.zeros(100, bool)
    reset[[40, 50]] = True  # pieces of 40, 10 and 50 rows
    out = split_run(100, reset, 15, 15)
    lens = [s.stop - s.start for s in out]
    assert lens == [20, 20, 16, 17, 17]  # 40 -> 2 x 20; 10 dropped; 50 -> 3 of 16-17
    assert out[0].start == 0 and out[2].start == 50 and out[-1].stop == 100
    assert all(n >= 15 for n in lens)


def test_designs_the_study_s_31_runs_and_an_lhs():
    sc = study_design()
    assert len(sc) == 31
    assert [s.weather for s in sc].count(Weather.CLEAR) == 1
    for w in (Weather.FOG, Weather.RAIN, Weather.SNOW):
        assert sorted(s.intensity_pct for s in sc if s.weather is w) == list(range(10, 101, 10))
    lhs = lhs_design(40, 1)
    counts = np.bincount([int(s.weather) for s in lhs], minlength=4)
    assert counts.tolist() == [10, 10, 10, 10]  # Latin hypercube: equal strata
    assert lhs == lhs_design(40, 1)


def test_study_design_matches_the_study_s_dataset_within_20_percent(tmp_path):
    """175 episodes, mean 17.5 s, 33.7 % with a violation in the test part (issue 13)."""
    ds = generate_ads_dataset("study", seed=0)
    st = ads_stats(ds)
    for key, v in st["vs_study"].items():
        assert v["within_20pct"], (key, v)
    assert st["by_weather"]["clear"]["frac_cte_violation_test"] == 0.0
    p = tmp_path / "ads.parquet"
    save_dataset(ds, p)
    again = load_dataset(p)
    assert again.case == "ads" and again.n_episodes == ds.n_episodes
    assert np.array_equal(again.columns["y_cte_m"], ds.columns["y_cte_m"])


def test_ads_dataset_validation_names_the_bad_column():
    ds = generate_ads_dataset("lhs", runs=2, seed=2, config=AdsConfig(laps=0.3))
    cols = dict(ds.columns)
    cols["weather"] = np.full_like(cols["weather"], 7)
    with pytest.raises(DatasetError, match="'weather': expected codes 0..3"):
        type(ds)(cols, ds.dt_s, case="ads")
    cols.pop("weather")
    with pytest.raises(DatasetError, match="missing column"):
        type(ds)(cols, ds.dt_s, case="ads")
