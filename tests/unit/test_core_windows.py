"""Window builder: resampling to the model step, warm-up, bounded memory, gaps."""

from __future__ import annotations

import numpy as np
import pytest
from rounding import U64

from companion.windows import COL_CTE_EST, COL_HE_EST, COL_Y_CTE, COL_Y_HE, History

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics

# Windows are float64 linear interpolations of linear series: each value is off by a few
# roundings (the grid time t - j dt, the lerp) of u64 times the magnitudes involved (times
# <= 60 s, values <= 1100, slopes <= 10 per s): 16 u64 * 2000 ~ 3.6e-12.
TOL = 16 * U64 * 2000
CAT = np.array([1, 2], dtype=np.int64)
REAL = np.array([0.5, -1.0])


def _fill(h: History, t_end_s: float, hz: float, t0_s: float = 0.0):
    n = int(round((t_end_s - t0_s) * hz)) + 1
    for i in range(n):
        t = t0_s + i / hz
        h.push(int(round(t * 1e9)), t, -t, 10 * t, 100 + t, 1000 + t, -1.0)  # "obvious" series


def _win(h: History, t_s: float, k: int = 9):
    return h.window(int(round(t_s * 1e9)), k, 1.0, COL_Y_CTE, (COL_CTE_EST, COL_HE_EST), CAT, REAL)


def test_window_samples_the_history_on_the_model_grid_ending_now():
    h = History(span_s=10.0, dt_s=1.0)
    _fill(h, 12.3, hz=10)
    w = _win(h, 12.3)
    assert w.y_past == pytest.approx(np.arange(4.3, 12.31, 1.0), rel=0, abs=TOL)
    assert w.past_real[:, 0] == pytest.approx(10 * np.arange(4.3, 12.31, 1.0), rel=0, abs=TOL)
    assert w.past_real[:, 1] == pytest.approx(100 + np.arange(4.3, 12.31, 1.0), rel=0, abs=TOL)
    assert w.past_real.shape == (9, 2) and w.static_cat is CAT and w.static_real is REAL


def test_other_target_column():
    h = History(span_s=10.0, dt_s=1.0)
    _fill(h, 9.0, hz=4)
    w = h.window(int(9e9), 9, 1.0, COL_Y_HE, (COL_CTE_EST,), CAT, REAL)
    assert w.y_past == pytest.approx(-np.arange(1.0, 9.01), rel=0, abs=TOL)
    assert w.past_real.shape == (9, 1)


def test_no_window_until_the_context_is_covered():
    h = History(span_s=10.0, dt_s=1.0)
    _fill(h, 7.9, hz=10)
    assert _win(h, 7.9) is None  # needs (k-1) dt = 8 s
    h.push(int(8.0e9), 8.0, -8.0, 80.0, 108.0, 1008.0, -1008.0)
    assert _win(h, 8.0) is not None


def test_memory_is_bounded_however_fast_rows_arrive():
    h = History(span_s=10.0, dt_s=1.0)
    cap = h.cap
    before = (h._t.nbytes, h._v.nbytes)
    _fill(h, 60.0, hz=200)  # 200 Hz for a minute
    assert h.cap == cap and (h._t.nbytes, h._v.nbytes) == before
    w = _win(h, 60.0)
    assert w is not None and w.y_past == pytest.approx(np.arange(52.0, 60.01), rel=0, abs=TOL)


def test_a_gap_longer_than_two_steps_restarts_the_history():
    h = History(span_s=10.0, dt_s=1.0)
    _fill(h, 10.0, hz=10)
    _fill(h, 14.0, hz=10, t0_s=12.5)  # 2.5 s without rows
    assert h.restarts == 1
    assert _win(h, 14.0) is None


def test_reset_forgets_the_previous_run():
    h = History(span_s=10.0, dt_s=1.0)
    _fill(h, 10.0, hz=10)
    h.reset()
    assert _win(h, 10.0) is None and h.span_s == 0.0


def test_non_finite_rows_are_skipped():
    """Rule: a row with a NaN is not stored: the window read exactly at its time interpolates
    between its finite neighbours (a stored NaN row would be that grid point's value)."""
    h = History(span_s=10.0, dt_s=1.0)
    _fill(h, 9.0, hz=10)
    h.push(int(9.1e9), float("nan"), -9.1, 91.0, 109.1, 1009.1, -1.0)
    h.push(int(9.2e9), 9.2, -9.2, 92.0, 109.2, 1009.2, -1.0)
    w = _win(h, 9.1)
    assert np.isfinite(w.y_past).all() and np.isfinite(w.past_real).all()
    assert w.y_past[-1] == pytest.approx(9.1)  # halfway between the rows at 9.0 and 9.2


def test_window_after_the_newest_row_is_refused():
    h = History(span_s=10.0, dt_s=1.0)
    _fill(h, 9.0, hz=10)
    assert _win(h, 9.5) is None  # would extrapolate
