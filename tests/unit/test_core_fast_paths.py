"""The hand-written fast paths give what the generic code they replace gives.

Replay speed (bench.replay) comes from plain-float code on the per-sample path; the replay's
decisions must stay those of the generic code, so each fast path is checked against it.
"""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from rounding import U64

from companion.fusion import _Channel
from geometry import KMWH_04, Runway
from mavlink_io.decode import Decoder
from replay.errors import LogFormatError
from replay.synth import VIOLATING, synth_packets, write_tlog
from replay.tlog import TlogSource

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics

RUNWAYS = (KMWH_04, Runway("alpine", 47.2, 8.5, 1.1, 3000.0, 45.0, 400.0))


# The two runway-frame paths do the same float64 operations in the same order, with math's
# sin/cos/sqrt in one and numpy's in the other. Those may differ by a few ulp where numpy uses
# its own SIMD kernels (AVX-512 builds), and every intermediate is an ECEF coordinate or
# difference of magnitude <= N + alt ~ 6.4e6 m: about 12 operations, each off by <= 4 ulp of
# that, bound the difference of along and cte by 64 u64 * 6.4e6 m = 4.6e-8 m. The heading wrap
# is subtraction and fmod only, exactly rounded in IEEE 754: equal on every machine.
FRAME_TOL_M = 64 * U64 * 6.4e6


@pytest.mark.parametrize("rw", RUNWAYS, ids=lambda r: r.name)
def test_scalar_runway_frame_equals_to_runway_within_float64_rounding(rw):
    rng = random.Random(0)
    for _ in range(2000):
        lat, lon = rw.from_runway(rng.uniform(-500, 4000), rng.uniform(-200, 200))
        lat, lon = float(lat) + rng.gauss(0, 1e-3), float(lon) + rng.gauss(0, 1e-3)
        fast, ref = rw.to_runway_scalar(lat, lon), rw.to_runway(lat, lon)
        assert fast == pytest.approx(tuple(float(v) for v in ref), rel=0, abs=FRAME_TOL_M)
        h = rng.uniform(-10.0, 10.0)
        assert rw.heading_error_scalar(h) == float(rw.heading_error(h))


def test_scalar_runway_frame_gives_nan_for_non_finite_input_like_to_runway():
    for bad in (math.inf, -math.inf, math.nan):
        with np.errstate(invalid="ignore"):
            along, cte = KMWH_04.to_runway_scalar(bad, -119.3)
        assert math.isnan(along) and math.isnan(cte)


def _cv(dt, q):
    F = np.array([[1.0, dt], [0.0, 1.0]])
    dt2 = dt * dt
    return F, q * np.array([[dt2 * dt2 / 4.0, dt2 * dt / 2.0], [dt2 * dt / 2.0, dt2]])


# Both filters do the same float64 maths (~40 operations a predict + update, values of the
# state and covariance's own magnitude). Written without the filter's contraction (a stable
# filter damps old errors), n steps add at most 40 n rounding errors of u64 times the largest
# magnitude seen: the tolerance at step n, over 300 steps at most 1.3e-12 of it.
def _kf_tol(steps: int, values) -> float:
    return 40 * steps * U64 * max(1.0, *(abs(v) for v in values))


@pytest.mark.parametrize("dim_z", [1, 2])
def test_float_kalman_channel_matches_filterpy_within_float64_rounding(dim_z):
    rng = random.Random(dim_z)
    q = 0.3
    R = np.diag([0.8, 0.2]) if dim_z == 2 else np.array([[0.01]])
    H = np.eye(2) if dim_z == 2 else np.array([[1.0, 0.0]])
    P0 = (0.8, 0.0, 0.0, 0.2) if dim_z == 2 else (0.01, 0.0, 0.0, 0.03)
    ch = _Channel(q, R, H, gate=1e9, max_rejects=10**9)  # no gating: every sample updates
    kf = KalmanFilter(dim_x=2, dim_z=dim_z)
    kf.H, kf.R = H, R
    t = 0
    for i in range(300):
        t += rng.choice([50_000_000, 100_000_000, 333_000_000, 0])
        z = [rng.gauss(0, 2), rng.gauss(0, 1)][:dim_z]
        ch.step(t, z[0], z[1] if dim_z == 2 else None, P0)
        if i == 0:
            kf.x = np.array([[z[0]], [z[1] if dim_z == 2 else 0.0]])
            kf.P = np.array(P0).reshape(2, 2)
            t_kf = t
        else:
            dt = (t - t_kf) * 1e-9
            if dt > 0:
                F, Q = _cv(dt, q)
                kf.predict(F=F, Q=Q)
                t_kf = t
            kf.update(np.array(z).reshape(dim_z, 1))
        mine = (ch.x0, ch.x1, ch.p00, ch.p01, ch.p10, ch.p11)
        ref = (*kf.x[:, 0], *kf.P.ravel())
        assert mine == pytest.approx(ref, rel=0, abs=_kf_tol(i + 1, ref)), i


def _tlog(tmp_path: Path) -> bytes:
    scenario, seed, index = VIOLATING
    path = tmp_path / "clean.tlog"
    write_tlog(path, list(synth_packets(scenario, seed, index, max_s=8.0)))
    return path.read_bytes()


def _read(path: Path, pymavlink_only: bool):
    src = TlogSource(path, Decoder())
    if pymavlink_only:  # no clean prefix: the whole file through mavutil's reader
        src._clean_prefix = lambda data: iter(())
        src._last = None
    return list(src.samples()), src.stats()


@pytest.mark.parametrize("damage", ["clean", "flips", "garbage", "cut"])
def test_tlog_clean_prefix_reads_exactly_what_pymavlinks_reader_reads(tmp_path, damage):
    data = bytearray(_tlog(tmp_path))
    rng = random.Random(7)
    if damage == "flips":
        for _ in range(5):
            i = rng.randrange(len(data) // 3, len(data))
            data[i] ^= 1 << rng.randrange(8)
    elif damage == "garbage":
        i = len(data) // 2
        data[i:i] = bytes(rng.randrange(256) for _ in range(97))
    elif damage == "cut":
        data = data[: len(data) - 5]
    path = tmp_path / f"{damage}.tlog"
    path.write_bytes(bytes(data))
    fast, fast_stats = _read(path, pymavlink_only=False)
    ref, ref_stats = _read(path, pymavlink_only=True)
    assert fast == ref
    assert fast_stats == ref_stats
    if damage != "clean":
        assert ref_stats.bad_packets > 0


def test_tlog_cut_inside_its_first_packet_is_one_clear_error(tmp_path):
    path = tmp_path / "tiny.tlog"
    path.write_bytes(_tlog(tmp_path)[:20])
    with pytest.raises(LogFormatError, match="no MAVLink message found"):
        list(TlogSource(path, Decoder()).samples())
