"""One offline taxi episode (`companion sim --seed S`): simulate, summarise, plot."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.scenario import CloudCover, PeriodOfDay, Scenario
from models.dataset import CTE_THRESHOLD_M, HE_THRESHOLD_DEG
from sim.errors import SimError
from sim.generate import simulate_chunk
from sim.scenarios import sample_scenarios
from sim.world import WorldConfig


@dataclass(frozen=True)
class EpisodeResult:
    """A simulated episode sampled at 1 s. Arrays shape (T,); cte in m, he in deg."""

    seed: int
    scenario: Scenario
    t_s: np.ndarray
    cte_act_m: np.ndarray
    he_act_deg: np.ndarray
    cte_est_m: np.ndarray
    he_est_deg: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def summary(self) -> dict:
        """JSON-ready summary: duration, worst errors, violation intervals [start, end] in s."""
        s = self.scenario
        return {
            "seed": self.seed,
            "scenario": {
                "period": s.period.name.lower(),
                "cloud": s.cloud.name.lower(),
                "start_cte_m": round(s.start_cte_m, 3),
                "start_he_deg": round(math.degrees(s.start_he_rad), 3),
            },
            "duration_s": self.duration_s,
            "steps": int(len(self.t_s)),
            "max_abs_cte_m": float(np.max(np.abs(self.cte_act_m))),
            "max_abs_he_deg": float(np.max(np.abs(self.he_act_deg))),
            "cte_violation_s": violation_intervals(
                self.t_s, np.abs(self.cte_act_m) >= CTE_THRESHOLD_M
            ),
            "he_violation_s": violation_intervals(
                self.t_s, np.abs(self.he_act_deg) >= HE_THRESHOLD_DEG
            ),
        }


def violation_intervals(t_s: np.ndarray, flags: np.ndarray) -> list[list[float]]:
    """Maximal runs of True in ``flags`` as [[t_first, t_last], ...] (s)."""
    f = np.r_[False, np.asarray(flags, bool), False]
    edges = np.flatnonzero(np.diff(f.astype(np.int8)))
    return [
        [float(t_s[a]), float(t_s[b - 1])] for a, b in zip(edges[::2], edges[1::2], strict=True)
    ]


def make_scenario(
    seed: int,
    period: str | None = None,
    cloud: str | None = None,
    start_cte_m: float | None = None,
    start_he_deg: float | None = None,
    episode: int | None = None,
    n_scenarios: int = 1996,
) -> Scenario:
    """The scenario drawn for ``seed`` (one LHS sample), with optional overrides.

    With ``episode`` set: episode ``episode`` of the ``n_scenarios`` dataset of ``seed``.
    """
    if episode is None:
        base = sample_scenarios(1, seed)[0]
    elif not 0 <= episode < n_scenarios:
        raise SimError(f"--episode {episode}: expected 0 <= episode < --scenarios {n_scenarios}")
    else:
        base = sample_scenarios(n_scenarios, seed)[episode]
    try:
        p = PeriodOfDay[period.upper()] if period else base.period
        c = CloudCover[cloud.upper()] if cloud else base.cloud
    except KeyError as exc:
        raise SimError(f"unknown scenario value {exc}") from None
    if start_he_deg is not None and abs(start_he_deg) > 10.0:
        raise SimError(f"--start-he {start_he_deg}: expected within +-10 deg")
    if start_cte_m is not None and abs(start_cte_m) > 10.0:
        raise SimError(f"--start-cte {start_cte_m}: expected within +-10 m (the runway half-width)")
    return Scenario(
        p,
        c,
        base.start_cte_m if start_cte_m is None else float(start_cte_m),
        base.start_he_rad if start_he_deg is None else math.radians(start_he_deg),
    )


def run_episode(
    seed: int, scenario: Scenario, config: WorldConfig | None = None, index: int = 0
) -> EpisodeResult:
    """Simulate one episode (vehicle ``index`` of ``seed``) and sample it at 1 s.

    With the scenario and index of a dataset episode this reproduces that episode exactly.
    """
    ep = simulate_chunk([scenario], [index], seed, config or WorldConfig())[0]
    return EpisodeResult(
        seed,
        scenario,
        ep["t_s"],
        ep["cte_m"],
        np.degrees(ep["he_rad"]),
        ep["cte_est_m"],
        np.degrees(ep["he_est_rad"]),
    )


def plot_episode(result: EpisodeResult, path: str | Path) -> None:
    """Actual and estimated cte and he against the +-5 m / +-5 deg thresholds (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    t = result.t_s
    t_test = t[int(round(0.8 * len(t)))] if len(t) else 0.0
    for ax, act, est, thr, unit, name in (
        (axes[0], result.cte_act_m, result.cte_est_m, CTE_THRESHOLD_M, "m", "cte"),
        (axes[1], result.he_act_deg, result.he_est_deg, HE_THRESHOLD_DEG, "deg", "he"),
    ):
        ax.plot(t, act, color="C0", label=f"{name} actual")
        ax.plot(t, est, color="C1", alpha=0.7, drawstyle="steps-post", label=f"{name} estimated")
        for s in (-1, 1):
            ax.axhline(s * thr, color="C3", linestyle="--", linewidth=1)
        ax.axvspan(t_test, t[-1], color="0.9", zorder=0, label="test part (last 20%)")
        ax.set_ylabel(f"{name} ({unit})")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("time (s)")
    sc = result.scenario
    fig.suptitle(
        f"seed {result.seed}: {sc.period.name.lower()}, cloud {sc.cloud.name.lower()}, "
        f"start cte {sc.start_cte_m:.1f} m, he {math.degrees(sc.start_he_rad):.1f} deg"
    )
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise SimError(f"cannot write plot {path}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
