"""Which scenarios does the monitor get wrong? A regression tree of per-scenario F3.

As in the study's discussion: features are the scenario parameters (period of day, cloud cover,
start cte, start he), the target is the F3 the monitor reaches on that scenario's test part; a
grid search over maximum depth and minimum samples per leaf, scored by mean squared error with
10-fold cross-validation, picks the tree; we report its R^2 and the rules of the leaves with the
lowest mean F3.

Per-scenario F3 pools the confusion counts of all repetitions of the chosen (model, target,
window); scenarios with no actual and no predicted violation (F3 undefined) are left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.scenario import CloudCover, PeriodOfDay
from study.errors import StudyError
from study.schema import SCENARIO_FEATURES, qkey
from study.stats import f_beta_counts

CATEGORIES = {
    "period": {int(p): p.name.lower() for p in PeriodOfDay},
    "cloud": {int(c): c.name.lower() for c in CloudCover},
}
DEPTHS = (1, 2, 3, 4, 5, 6, 8)
MIN_LEAF = (1, 2, 5, 10, 20, 50)


@dataclass(frozen=True)
class ScenarioTable:
    """``x`` shape (n, len(features)) in feature units; ``f3`` shape (n,)."""

    features: tuple[str, ...]
    x: np.ndarray
    f3: np.ndarray
    dropped: int = 0


@dataclass(frozen=True)
class Leaf:
    rule: tuple[str, ...]
    mean_f3: float
    n_scenarios: int


@dataclass(frozen=True)
class Explanation:
    max_depth: int
    min_samples_leaf: int
    cv_folds: int
    cv_mse: float
    r2: float
    leaves: tuple[Leaf, ...]  # lowest mean F3 first
    n_scenarios: int
    dropped: int

    def format(self, top: int = 3) -> str:
        lines = [
            f"regression tree of per-scenario F3: {self.n_scenarios} scenarios "
            f"({self.dropped} without any actual or predicted violation left out)",
            f"grid search ({self.cv_folds}-fold CV, MSE): max_depth={self.max_depth}, "
            f"min_samples_leaf={self.min_samples_leaf}, CV MSE={self.cv_mse:.4f}",
            f"R^2 = {self.r2:.3f}",
            f"lowest-F3 leaves (of {len(self.leaves)}):",
        ]
        for leaf in self.leaves[:top]:
            rule = " and ".join(leaf.rule) or "(all scenarios)"
            lines.append(f"  F3 {leaf.mean_f3:.3f} over {leaf.n_scenarios} scenarios: {rule}")
        return "\n".join(lines)


def fit_tree(table: ScenarioTable, seed: int = 0) -> Explanation:
    """Grid search over depth x min samples per leaf, k-fold CV by MSE; rules of every leaf."""
    from sklearn.model_selection import GridSearchCV, KFold
    from sklearn.tree import DecisionTreeRegressor

    n = len(table.f3)
    if n < 4:
        raise StudyError(f"explain: need at least 4 scenarios with a defined F3, found {n}")
    folds = min(10, n)
    grid = {
        "max_depth": list(DEPTHS),
        "min_samples_leaf": [m for m in MIN_LEAF if m <= max(1, n // 2)],
    }
    search = GridSearchCV(
        DecisionTreeRegressor(random_state=seed),
        grid,
        cv=KFold(folds, shuffle=True, random_state=seed),
        scoring="neg_mean_squared_error",
    )
    search.fit(table.x, table.f3)
    tree = search.best_estimator_
    leaves = sorted(_leaf_rules(tree, table.features), key=lambda leaf: (leaf.mean_f3, leaf.rule))
    return Explanation(
        max_depth=int(search.best_params_["max_depth"]),
        min_samples_leaf=int(search.best_params_["min_samples_leaf"]),
        cv_folds=folds,
        cv_mse=float(-search.best_score_),
        r2=float(tree.score(table.x, table.f3)),
        leaves=tuple(leaves),
        n_scenarios=n,
        dropped=table.dropped,
    )


def _leaf_rules(tree, features: tuple[str, ...]) -> list[Leaf]:
    t = tree.tree_
    out: list[Leaf] = []

    def walk(node: int, bounds: dict[str, list[float]], cats: dict[str, set[int]]) -> None:
        if t.children_left[node] == -1:
            out.append(
                Leaf(_render(bounds, cats), float(t.value[node][0][0]), int(t.n_node_samples[node]))
            )
            return
        name = features[t.feature[node]]
        thr = float(t.threshold[node])
        for child, is_left in ((t.children_left[node], True), (t.children_right[node], False)):
            b = {k: list(v) for k, v in bounds.items()}
            c = {k: set(v) for k, v in cats.items()}
            if name in CATEGORIES:
                keep = {
                    code for code in c.get(name, set(CATEGORIES[name])) if (code <= thr) == is_left
                }
                c[name] = keep
            else:
                lo, hi = b.get(name, [-math.inf, math.inf])
                b[name] = [lo, min(hi, thr)] if is_left else [max(lo, thr), hi]
            walk(child, b, c)

    walk(0, {}, {})
    return out


def _render(bounds: dict[str, list[float]], cats: dict[str, set[int]]) -> tuple[str, ...]:
    parts = []
    for name in SCENARIO_FEATURES:
        if name in cats and cats[name] != set(CATEGORIES[name]):
            parts.append(
                f"{name} in {{{', '.join(CATEGORIES[name][c] for c in sorted(cats[name]))}}}"
            )
        if name in bounds:
            lo, hi = bounds[name]
            if lo > -math.inf and hi < math.inf:
                parts.append(f"{lo:.3g} < {name} <= {hi:.3g}")
            elif lo > -math.inf:
                parts.append(f"{name} > {lo:.3g}")
            elif hi < math.inf:
                parts.append(f"{name} <= {hi:.3g}")
    return tuple(parts)


def scenario_table(
    rows: list[dict], model: str, target: str, horizon: int, cm: int, quantile: float
) -> ScenarioTable:
    """Pool per_scenario.csv rows of one (model, target, window) per episode into F3 values."""
    q = qkey(quantile)
    sel = [
        r for r in rows
        if r["model"] == model and r["target"] == target and int(r["horizon"]) == horizon
        and int(r["context_multiplier"]) == cm
    ]  # fmt: skip
    if not sel:
        raise StudyError(
            f"explain: no per-scenario rows for model={model} target={target} h={horizon} cm={cm}"
        )
    if f"tp_{q}" not in sel[0]:
        raise StudyError(f"explain: quantile {q} has no violation counts (expected q >= 0.5)")
    pooled: dict[int, list] = {}
    for r in sel:
        ep = int(r["episode"])
        acc = pooled.setdefault(ep, [[float(r[f]) for f in SCENARIO_FEATURES], 0, 0, 0])
        acc[1] += int(r[f"tp_{q}"])
        acc[2] += int(r[f"fp_{q}"])
        acc[3] += int(r[f"fn_{q}"])
    xs, ys, dropped = [], [], 0
    for ep in sorted(pooled):
        feats, tp, fp, fn = pooled[ep]
        f3 = f_beta_counts(tp, fp, fn)
        if math.isnan(f3):
            dropped += 1
            continue
        xs.append(feats)
        ys.append(f3)
    x = np.asarray(xs, dtype=float).reshape(-1, len(SCENARIO_FEATURES))
    return ScenarioTable(SCENARIO_FEATURES, x, np.asarray(ys, dtype=float), dropped)


def explain_results(
    results_dir: str | Path,
    model: str | None = None,
    target: str = "cte",
    horizon: int | None = None,
    cm: int | None = None,
    quantile: float = 0.995,
) -> Explanation:
    """Explain a finished study folder. Defaults: TFT if studied (else the first model), the
    study's reference window, q = 0.995 (the paper's example)."""
    import csv

    import yaml

    d = Path(results_dir)
    path = d / "per_scenario.csv"
    if not path.is_file():
        raise StudyError(f"explain: {path} not found (run `companion study` first)")
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise StudyError(f"explain: {path} has no rows")
    models = list(dict.fromkeys(r["model"] for r in rows))
    model = model or ("tft" if "tft" in models else models[0])
    if horizon is None or cm is None:
        cfg_path = d / "config.yaml"
        eff = (
            (yaml.safe_load(cfg_path.read_text()) or {}).get("_effective", {})
            if cfg_path.is_file()
            else {}
        )
        ref = eff.get("reference") or {
            "h": int(rows[0]["horizon"]),
            "cm": int(rows[0]["context_multiplier"]),
        }
        horizon = ref["h"] if horizon is None else horizon
        cm = ref["cm"] if cm is None else cm
    return fit_tree(scenario_table(rows, model, target, int(horizon), int(cm), quantile))
