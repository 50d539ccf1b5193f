"""bench.soak keeps nothing per cycle beyond the hour it is in, so the RSS growth it reports is
the monitor's (bench/soak.py). Found by a 4-simulated-hour soak counted by gc: after the first
hour the process gained ~1,100 objects an hour, 2,802 of them in 4 h the emulator's record of
every STATUSTEXT it received, plus each hour's step times kept to the end (~5 MiB a day)."""

from __future__ import annotations

import pytest

from bench.soak import _Hour, soak
from companion.app import load_forecasters
from companion.config import default_config


def test_an_hour_keeps_its_p99_and_frees_its_step_times():
    h = _Hour()
    h.step_ms.extend(float(i) for i in range(1, 101))
    h.step_cpu_ms.extend(0.5 * i for i in range(1, 101))
    h.close()
    # numpy's linear interpolation: 99 + 0.01 x (100 - 99), and half of it
    assert h.p99 == pytest.approx(99.01) and h.p99_cpu == pytest.approx(49.505)
    assert h.step_ms == [] and h.step_cpu_ms == []


def test_a_short_soak_reports_per_hour_p99_and_leaves_no_emulator_texts_behind(monkeypatch):
    import harness.loopback as loopback

    seen = []
    real = loopback.Loopback

    class Watched(real):  # the soak's loopbacks, to look at the emulator afterwards
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            seen.append(self)

    monkeypatch.setattr(loopback, "Loopback", Watched)
    cfg = default_config()
    fc, _ = load_forecasters(cfg, True)  # the analytic test forecaster: seconds, not minutes
    out = soak(0.03, 0, cfg, fc, progress=False)
    assert out["crashes"] == 0 and out["cycles"] > 50
    assert len(out["cycle_step_cpu_ms_p99_per_hour"]) == 1  # the one (partial) hour
    assert out["ground_station_texts_per_hour"][0] > 0  # texts arrived, were counted ...
    assert seen and all(lb.emulator.received_texts == [] for lb in seen)  # ... and not kept


def test_the_normalised_p99_divides_by_the_same_hours_reference_speed():
    """A machine twice as slow in one hour doubles both the cycle times and the reference
    workload's: the normalised p99 is the same (the shared machine's speed cancels)."""
    fast, slow = _Hour(), _Hour()
    for h, k in ((fast, 1.0), (slow, 2.0)):
        h.step_ms.extend(k * i for i in range(1, 101))
        h.step_cpu_ms.extend(k * i for i in range(1, 101))
        h.ref_cpu_ms.extend(k * x for x in (0.9, 1.0, 1.1))
        h.close()
    assert slow.p99_cpu == pytest.approx(2 * fast.p99_cpu)
    assert fast.ref_median == pytest.approx(1.0) and slow.ref_median == pytest.approx(2.0)
    assert slow.p99_normalised == pytest.approx(fast.p99_normalised) == pytest.approx(99.01)
    assert fast.ref_cpu_ms == [] and _Hour().p99_normalised is None


def test_the_soak_times_the_reference_and_reports_the_normalised_p99():
    cfg = default_config()
    fc, _ = load_forecasters(cfg, True)
    out = soak(0.03, 0, cfg, fc, progress=False)
    (ref,) = out["reference_cpu_ms_median_per_hour"]
    (norm,) = out["cycle_step_cpu_p99_normalised_per_hour"]
    (p99,) = out["cycle_step_cpu_ms_p99_per_hour"]
    assert ref > 0 and norm == pytest.approx(p99 / ref, rel=0.01)
    assert out["goals"]["p99_normalised_within_20_percent_of_first_hour"] is True  # one hour


def test_the_pooled_p99_comes_from_the_hourly_histograms():
    """Rule: the hours' CPU step times survive their hour only as counts in fixed log bins,
    and the p99 of pooled hours read from the summed counts is the exact p99 of the pooled
    times to within one bin (0.58 %)."""
    import numpy as np

    from bench.soak import hist_p99

    rng = np.random.default_rng(3)
    hours = []
    pooled = []
    for _ in range(3):
        h = _Hour()
        xs = rng.lognormal(0.5, 0.4, 3000).tolist()
        h.step_ms.extend(xs)
        h.step_cpu_ms.extend(xs)
        pooled += xs
        h.close()
        hours.append(h)
    got = hist_p99(sum(h.hist_cpu for h in hours))
    exact = float(np.percentile(pooled, 99))
    assert exact <= got <= exact * 1.0059
    assert hist_p99(np.zeros_like(hours[0].hist_cpu)) is None
