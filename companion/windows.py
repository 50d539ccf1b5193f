"""Window builder: the control-rate history of one taxi run, resampled to a model's time step.

The core pushes one row per control cycle (time, both safety metrics, both estimator outputs,
the fused signed cte and he)
into a fixed-size ring buffer; :meth:`History.window` samples it at ``t, t-dt, ..,
t-(k-1)dt`` by linear interpolation, so the newest point of every window is the current cycle
(no up-to-``dt`` lag from waiting for a grid tick). Rows closer than ``dt/20`` to the previous
one overwrite it, which bounds the buffer however fast the estimator publishes; a gap longer
than ``2 dt`` (a dropout) restarts the history, since interpolating across it would feed the
model a made-up series.

Memory is allocated once: the buffer is stored twice over (``[i]`` and ``[i + cap]``) so the
newest ``n`` rows are always one contiguous slice, with no per-cycle concatenation.
"""

from __future__ import annotations

import math

import numpy as np

from models.api import DERIVED_PAST_REAL, Window, toward_edge

# Row layout of the history buffer.
COL_Y_CTE = 0  # |cte| - thr, m
COL_Y_HE = 1  # |he| - thr, deg
COL_CTE_EST = 2  # estimator cte, m
COL_HE_EST = 3  # estimator he, deg
COL_CTE_ACT = 4  # fused cte, m (signed)
COL_HE_ACT = 5  # fused he, deg (signed)
_NCOL = 6

# Model input names (models.api.FeatureSchema) -> history column, or for a derived input
# (models.api.DERIVED_PAST_REAL) (column, orienting column): the value is toward_edge of them.
_RAW_COLUMNS = {
    "cte_est_m": COL_CTE_EST,
    "he_est_deg": COL_HE_EST,
    "cte_act_m": COL_CTE_ACT,
    "he_act_deg": COL_HE_ACT,
}
PAST_REAL_COLUMNS: dict[str, int | tuple[int, int]] = {
    **_RAW_COLUMNS,
    **{
        name: (_RAW_COLUMNS[src], _RAW_COLUMNS[by]) for name, (src, by) in DERIVED_PAST_REAL.items()
    },
}
TARGET_COLUMNS: dict[str, int] = {"y_cte_m": COL_Y_CTE, "y_he_deg": COL_Y_HE}
STATIC_CAT_NAMES = ("period", "cloud")
STATIC_REAL_NAMES = ("start_cte_m", "start_he_deg")

_SUBSTEPS = 20  # rows per model step kept at most
_TOL = 1e-6  # s, slack when checking that the history spans the window


class History:
    """Ring buffer of per-cycle rows covering at least ``span_s`` seconds.

    ``dt_s`` is the smallest model time step served; times are stored as float seconds since
    the history (re)started, exact to well below a microsecond over a taxi run.
    """

    def __init__(self, span_s: float, dt_s: float) -> None:
        if not (span_s > 0 and dt_s > 0):
            raise ValueError(f"History: expected span_s, dt_s > 0, found {span_s}, {dt_s}")
        self.min_spacing_s = dt_s / _SUBSTEPS
        self.max_gap_s = 2.0 * dt_s
        self.cap = int(math.ceil(span_s / self.min_spacing_s)) + 4
        self._t = np.zeros(2 * self.cap)
        self._v = np.zeros((_NCOL, 2 * self.cap))
        self._offsets: dict[tuple[int, float], np.ndarray] = {}  # (k, dt) -> grid offsets
        self._cache_key: tuple | None = None
        self._version = 0  # bumped on every write: invalidates the resample cache
        self._cache = np.zeros((_NCOL, 1))
        self.reset()

    def reset(self) -> None:
        """Forget everything (new taxi run, or a gap)."""
        self._t0_ns: int | None = None
        self._n = 0
        self._w = 0
        self._cache_key = None
        self.restarts = getattr(self, "restarts", -1) + 1

    @property
    def span_s(self) -> float:
        """Seconds between the oldest and the newest row (0 when fewer than two)."""
        if self._n < 2:
            return 0.0
        last = (self._w - 1) % self.cap
        first = (self._w - self._n) % self.cap
        return float(self._t[last] - self._t[first])

    def push(
        self,
        t_ns: int,
        y_cte: float,
        y_he: float,
        cte_est_m: float,
        he_est_deg: float,
        cte_act_m: float,
        he_act_deg: float,
    ) -> None:
        """Append one row at ``t_ns`` (non-decreasing). Non-finite rows are skipped."""
        row = (y_cte, y_he, cte_est_m, he_est_deg, cte_act_m, he_act_deg)
        if not all(math.isfinite(v) for v in row):
            return
        if self._t0_ns is None:
            self._t0_ns = t_ns
        t = (t_ns - self._t0_ns) * 1e-9
        cap = self.cap
        if self._n:
            last = (self._w - 1) % cap
            dt = t - self._t[last]
            if dt < 0.0:
                return
            if dt > self.max_gap_s:
                self.reset()
                self.push(t_ns, *row)
                return
            if dt < self.min_spacing_s and self._n >= 2:
                # Too close to the previous row: replace it rather than grow.
                self._write(last, t, row)
                return
        self._write(self._w, t, row)
        self._w = (self._w + 1) % cap
        self._n = min(self._n + 1, cap)

    def _write(self, i: int, t: float, row: tuple[float, ...]) -> None:
        self._version += 1
        j = i + self.cap
        self._t[i] = self._t[j] = t
        self._v[:, i] = self._v[:, j] = row

    def window(
        self,
        t_ns: int,
        k: int,
        dt_s: float,
        target_col: int,
        past_cols: tuple[int | tuple[int, int], ...],
        static_cat: np.ndarray,
        static_real: np.ndarray,
    ) -> Window | None:
        """The model window ending at ``t_ns`` (normally the newest row), or None when the
        history does not reach back ``(k-1) dt`` or ``t_ns`` lies after the newest row.

        ``past_cols``: PAST_REAL_COLUMNS values. Shapes: y_past (k,), past_real (k,
        len(past_cols)); the static arrays are passed through (the caller owns them and must
        not mutate them while the window is in use).
        """
        n = self._n
        if n == 0 or self._t0_ns is None:
            return None
        start = (self._w - n) % self.cap
        ts = self._t[start : start + n]
        t = (t_ns - self._t0_ns) * 1e-9
        if t > ts[-1] + _TOL or t - (k - 1) * dt_s < ts[0] - _TOL:
            return None
        grid_vals = self._resample(t, k, dt_s, start, n)
        y = grid_vals[target_col].copy()
        past = np.empty((k, len(past_cols)))
        for j, c in enumerate(past_cols):
            if isinstance(c, int):
                past[:, j] = grid_vals[c]
            else:  # derived: (value column, orienting column)
                past[:, j] = toward_edge(grid_vals[c[0]], grid_vals[c[1]])
        return Window(y, past, static_cat, static_real)

    def _resample(self, t: float, k: int, dt_s: float, start: int, n: int) -> np.ndarray:
        """All columns at the grid ``t - (k-1-j) dt``, shape (NCOL, k), linearly interpolated.
        Cached per (t, k, dt) and buffer version, so the second requirement's window in a cycle
        costs only its copies."""
        key = (t, k, dt_s, self._version)
        if self._cache_key == key:
            return self._cache
        offsets = self._offsets.get((k, dt_s))
        if offsets is None:
            offsets = self._offsets[(k, dt_s)] = dt_s * np.arange(k - 1, -1, -1, dtype=np.float64)
        ts = self._t[start : start + n]
        grid = t - offsets
        vals = self._v[:, start : start + n]
        out = np.empty((_NCOL, k))
        for c in range(_NCOL):  # np.interp per column beats a vectorised lerp at these sizes
            out[c] = np.interp(grid, ts, vals[c])
        self._cache_key = key
        self._cache = out
        return out
