"""``timeline.png``: per requirement, the safety metric over log time with the forecast band.

Each panel (cte in m, he in deg) shows: the ground-truth metric y from the logged position, the
core's fused metric, the forecast band at each cycle (from the lowest quantile's to the decision
quantile's maximum over the horizon, i.e. the range the monitor compared with zero), its median,
the threshold (y = 0), warning intervals (orange) and actual violations (red).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from companion.decisions import Requirement
from replay.driver import ReplayRun
from replay.report import requirement_series


def plot_timeline(
    path: str | Path,
    run: ReplayRun,
    requirements: Sequence[Requirement],
    thresholds: dict[str, float],
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = run.first_t_ns or 0
    n = max(1, len(requirements))
    fig, axes = plt.subplots(n, 1, figsize=(11, 3.2 * n), sharex=True, squeeze=False)
    for ax, req in zip(axes[:, 0], requirements, strict=False):
        r = req.value
        tt = (run.truth.t_ns - t0) / 1e9
        y = run.truth.y(r, thresholds[r])
        ax.plot(tt, y, color="black", lw=1.0, label="actual y (log position)")
        ct, fused, lo, med, hi = [], [], [], [], []
        quantile = None  # the requirement's decision quantile, as its forecasts carry it
        for c in run.cycles:
            m = c.metric(req)
            f = c.forecast(req)
            if m is None:
                continue
            ct.append((c.t_ns - t0) / 1e9)
            fused.append(m.y)
            if f is None:
                lo.append(np.nan), med.append(np.nan), hi.append(np.nan)
                continue
            levels = np.asarray(f.levels)
            quantile = f.q
            q = np.asarray(f.quantiles)
            lo.append(float(q[:, 0].max()))
            med.append(float(q[:, int(np.argmin(np.abs(levels - 0.5)))].max()))
            hi.append(float(f.tail_max))
        ct = np.asarray(ct)
        if ct.size:
            ax.plot(ct, fused, color="tab:blue", lw=0.8, alpha=0.7, label="fused y (monitor)")
            ax.fill_between(
                ct,
                np.asarray(lo),
                np.asarray(hi),
                color="tab:green",
                alpha=0.25,
                lw=0,
                label=f"forecast max over horizon, q{min(levels):g}..q{quantile:g}"
                if quantile is not None
                else "forecast",
            )
            ax.plot(ct, med, color="tab:green", lw=0.8, label="forecast median (max over horizon)")
        ax.axhline(
            0.0, color="red", ls="--", lw=0.8, label=f"threshold ({thresholds[r]:g} {req.units})"
        )
        ser = requirement_series(run, req)
        _spans(ax, (ser["t_ns"] - t0) / 1e9, ser["warned"], "orange", 0.25, "warning")
        _spans(ax, tt, y >= 0, "red", 0.15, "actual violation")
        ax.set_ylabel(f"{req.label} metric y ({req.units})")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left", fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel("log time (s)")
    fig.suptitle(f"{Path(run.path).name}: replay timeline")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _spans(ax, t: np.ndarray, flags: np.ndarray, color: str, alpha: float, label: str) -> None:
    if t.size == 0:
        return
    d = np.diff(np.r_[0, np.asarray(flags, np.int8), 0])
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    for k, (i, j) in enumerate(zip(starts, ends, strict=True)):
        right = t[j + 1] if j + 1 < t.size else t[j]
        ax.axvspan(t[i], right, color=color, alpha=alpha, lw=0, label=label if k == 0 else None)
