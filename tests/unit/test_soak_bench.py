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
