"""Column names of results.csv, hp_results.csv and per_scenario.csv (one definition for the
runner, the tables and explain). Quantile columns are suffixed with the quantile as written in
the evaluate JSON ("0.995"), e.g. ``qrisk_0.995``, ``f3_0.995``.
"""

from __future__ import annotations

from collections.abc import Sequence

from models.api import QUANTILES

IDENTITY_COLUMNS: tuple[str, ...] = (
    "stage",
    "trial_id",
    "model",
    "target",
    "horizon",
    "context_multiplier",
    "candidate",
    "run",
    "seed",
)
SCENARIO_COLUMNS: tuple[str, ...] = (
    "episode",
    "period",
    "cloud",
    "start_cte_m",
    "start_he_deg",
    "n_windows",
)
SCENARIO_FEATURES: tuple[str, ...] = ("period", "cloud", "start_cte_m", "start_he_deg")
# Values that are measurements of this machine at this moment, not functions of the seed: the
# Ray-versus-local equality check and resume checks leave them out.
MEASURED_COLUMNS: tuple[str, ...] = (
    "train_s",
    "latency_ms_mean",
    "latency_ms_p99",
    "peak_inference_mb",
    "device",
)
COUNTS = ("tp", "fp", "fn")
RATES = ("precision", "recall", "f3")


def qkey(q: float) -> str:
    """Quantile as written in column names and the evaluate JSON: 0.995 -> "0.995"."""
    return f"{q:g}"


def violation_quantiles(quantiles: Sequence[float] = QUANTILES) -> tuple[float, ...]:
    """Quantiles used to predict violations (q >= 0.5, as in the study)."""
    return tuple(q for q in quantiles if q >= 0.5)


def row_columns(quantiles: Sequence[float] = QUANTILES) -> tuple[str, ...]:
    """Columns of results.csv / hp_results.csv, in order."""
    cols = [*IDENTITY_COLUMNS, "hparams", "val_loss"]
    cols += [f"qrisk_{qkey(q)}" for q in quantiles]
    for q in violation_quantiles(quantiles):
        cols += [f"{m}_{qkey(q)}" for m in (*COUNTS, *RATES)]
    cols += ["lead_time_s", "n_windows", "model_mb", "epochs_run", "best_epoch", *MEASURED_COLUMNS]
    return tuple(cols)


def scenario_columns(quantiles: Sequence[float] = QUANTILES) -> tuple[str, ...]:
    """Columns of per_scenario.csv: trial identity, scenario, counts per violation quantile."""
    cols = [*IDENTITY_COLUMNS, *SCENARIO_COLUMNS]
    for q in violation_quantiles(quantiles):
        cols += [f"{m}_{qkey(q)}" for m in COUNTS]
    return tuple(cols)
