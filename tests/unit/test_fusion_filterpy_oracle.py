"""The fused filter is filterpy's KalmanFilter, written out in floats for speed.

filterpy is the reference: on random measurement sequences (2-D H = I and 1-D H = [1 0], varying
time steps) the hand-written channel must give filterpy's state and covariance.
"""

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from rounding import U64

from companion.fusion import FixOutcome, _Channel

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics


# Same float64 maths in both (~40 operations a step): after n steps the difference is at most
# 40 n u64 times the largest magnitude of the state or covariance (no credit taken for the
# filter damping old errors); 200 steps: 8.9e-13 of it.
def _tol(steps: int, *values) -> float:
    return 40 * steps * U64 * max(1.0, *(float(np.max(np.abs(v))) for v in values))


def _reference(dim_z: int, accel_var: float, R: np.ndarray, x0, P0) -> KalmanFilter:
    kf = KalmanFilter(dim_x=2, dim_z=dim_z)
    kf.x = np.array(x0, dtype=float)
    kf.P = np.array(P0, dtype=float).reshape(2, 2)
    kf.R = R
    kf.H = np.eye(2) if dim_z == 2 else np.array([[1.0, 0.0]])
    return kf


@pytest.mark.parametrize("dim_z", [1, 2])
def test_channel_matches_filterpy_predict_update_joseph_form(dim_z):
    rng = np.random.default_rng(3)
    accel_var = 0.25
    R = np.diag([0.5**2, 0.2**2])[:dim_z, :dim_z]
    H = np.eye(2) if dim_z == 2 else np.array([[1.0, 0.0]])
    P0 = (4.0, 0.0, 0.0, 1.0)
    ch = _Channel(accel_var, R, H, gate=1e9, max_rejects=10**9)  # no gating: pure KF maths
    t_ns = 0
    z = rng.normal(size=2)
    assert ch.step(t_ns, z[0], z[1] if dim_z == 2 else None, P0) is FixOutcome.ACCEPTED
    kf = _reference(dim_z, accel_var, R, (z[0], z[1] if dim_z == 2 else 0.0), P0)
    for step in range(1, 201):
        dt_ns = int(rng.integers(20_000_000, 400_000_000))
        t_ns += dt_ns
        dt = dt_ns * 1e-9
        z = rng.normal(scale=3.0, size=2)
        ch.step(t_ns, z[0], z[1] if dim_z == 2 else None, P0)
        kf.F = np.array([[1.0, dt], [0.0, 1.0]])
        kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=accel_var)
        kf.predict()
        kf.update(z[:dim_z])  # filterpy's update uses the Joseph form too
        tol = _tol(step, kf.x, kf.P)
        np.testing.assert_allclose([ch.x0, ch.x1], kf.x, rtol=0, atol=tol)
        np.testing.assert_allclose([[ch.p00, ch.p01], [ch.p10, ch.p11]], kf.P, rtol=0, atol=tol)
