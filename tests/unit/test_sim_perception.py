"""Perception-error model: calibration targets, degradation, failures, temporal correlation."""

import math

import numpy as np
import pytest

from sim.perception import NoiseSource, PerceptionModel, PerceptionParams, degradation, hazards

DT = 0.05


def _run(params, period, cloud, n=400, seconds=120.0, sample_s=1.0):
    """Open-loop errors (true state held at 0) sampled every ``sample_s``: (T, n) each."""
    period = np.full(n, period)
    cloud = np.full(n, cloud)
    m = PerceptionModel(params, period, cloud, NoiseSource(11, np.arange(n)))
    zeros = np.zeros(n)
    active = np.ones(n, bool)
    m.advance(DT, zeros, active)
    every = round(sample_s / DT)
    e_c, e_h = [], []
    for k in range(round(seconds / DT)):
        m.advance(DT, zeros, active)
        if k % every == 0:
            c, h = m.estimate(zeros, zeros)
            e_c.append(c)
            e_h.append(np.degrees(h))
    return np.array(e_c), np.array(e_h), m


def test_morning_clear_sky_nominal_errors_match_tinytaxinet_calibration():
    e_c, e_h, _ = _run(PerceptionParams(enable_failures=False), 0, 0)
    assert np.std(e_c) == pytest.approx(1.5, rel=0.1)
    assert np.std(e_h) == pytest.approx(3.1, rel=0.1)
    assert np.mean(e_c) == pytest.approx(0.14, abs=0.15)
    assert np.mean(e_h) == pytest.approx(1.0, abs=0.3)
    assert np.corrcoef(e_c.ravel(), e_h.ravel())[0, 1] == pytest.approx(-0.6, abs=0.06)


def test_errors_are_temporally_correlated_frame_to_frame():
    e_c, e_h, _ = _run(PerceptionParams(enable_failures=False), 0, 0)
    for e in (e_c, e_h):
        lag1 = np.corrcoef(e[:-1].ravel(), e[1:].ravel())[0, 1]
        assert lag1 > 0.7


def test_night_is_several_times_worse_and_afternoon_cloud_hardest_daytime():
    p = PerceptionParams()
    s_cte, s_he = degradation(p, np.array([0, 1, 2, 1, 1, 0]), np.array([0, 0, 0, 2, 3, 3]))
    assert s_cte[2] >= 2.0 * s_cte[0] and s_he[2] > s_he[0]
    assert s_cte[1] > s_cte[0]
    day = [(per, cl) for per in (0, 1) for cl in range(4)]
    worst = max(day, key=lambda pc: degradation(p, np.array([pc[0]]), np.array([pc[1]]))[0][0])
    assert worst[0] == 1 and worst[1] in (2, 3)
    lock, burst = hazards(p, np.array([0, 1, 2]), np.array([0, 0, 0]))
    assert lock[0] < lock[1] < lock[2] and burst[0] < burst[1] < burst[2]


def test_lock_failures_offset_the_estimate_beyond_the_threshold():
    p = PerceptionParams(lock_hazard_per_s=(0.05, 0.05, 0.05), lock_release_per_s=0.0)
    e_c, _, m = _run(p, 0, 0, n=200, seconds=120.0)
    st = m.state
    assert st.locked.mean() > 0.9
    assert np.all(np.abs(st.lock_target_m[st.locked]) > 5.0)
    # Estimated cte = act - offset: the error carries the (ramped-in) offset.
    assert np.median(np.abs(e_c[-1][st.locked])) > 4.0


def test_heading_bursts_add_large_heading_errors():
    p = PerceptionParams(burst_hazard_per_s=(0.2, 0.2, 0.2), lock_hazard_per_s=(0.0, 0.0, 0.0))
    _, e_h, m = _run(p, 0, 0, n=100, seconds=60.0)
    assert m.state.burst_count.min() >= 1
    assert np.mean(np.abs(e_h) > 6.0) > 0.2


def test_perfect_estimator_returns_the_true_state():
    m = PerceptionModel(PerceptionParams(perfect=True), [2], [3], NoiseSource(0, np.arange(1)))
    m.advance(DT, np.zeros(1), np.ones(1, bool))
    c, h = m.estimate(np.array([1.25]), np.array([math.radians(2.0)]))
    assert c[0] == 1.25 and h[0] == math.radians(2.0)


def test_noise_streams_depend_only_on_seed_and_vehicle_index():
    a = NoiseSource(5, np.array([0, 1, 2]))
    b = NoiseSource(5, np.array([2]))
    for _ in range(250):  # crosses a block boundary
        za, ua = a.next()
        zb, ub = b.next()
    assert np.array_equal(za[2], zb[0]) and np.array_equal(ua[2], ub[0])
    assert np.array_equal(a.static_uniform[2], b.static_uniform[0])
