"""Hyper-parameter candidates (full grid or seeded random sample) and the choice of the best.

The best candidate of a (model, target, window) group is the one with the lowest mean
validation loss over its runs (the paper selects "in terms of the loss function"); ties go to
the lower candidate index so the choice is deterministic.
"""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Iterable, Mapping

from study.grid import HParams, StudyConfig, tuning_windows


def grid_candidates(space: tuple[tuple[str, tuple], ...]) -> list[HParams]:
    """Cartesian product of the space, in a fixed order (names sorted, values as listed)."""
    if not space:
        return [()]
    names = [name for name, _ in space]
    return [
        tuple(zip(names, combo, strict=True)) for combo in itertools.product(*(v for _, v in space))
    ]


def random_candidates(space: tuple[tuple[str, tuple], ...], n: int, seed: int) -> list[HParams]:
    """``n`` distinct candidates drawn without replacement from the grid (all if n >= grid)."""
    full = grid_candidates(space)
    if n >= len(full):
        return full
    idx = sorted(random.Random(seed).sample(range(len(full)), n))
    return [full[i] for i in idx]


def candidates_for(config: StudyConfig) -> dict[str, list[HParams]]:
    """Candidates per model for the ``hp`` stage (empty lists with strategy ``none``)."""
    hs = config.hpsearch
    out: dict[str, list[HParams]] = {}
    for i, model in enumerate(config.models):
        space = hs.space_for(model)
        if hs.strategy == "grid":
            out[model] = grid_candidates(space)
        elif hs.strategy == "random":
            out[model] = random_candidates(space, hs.candidates, config.seed * 1009 + i)
        else:
            out[model] = []
    return out


def select_best(
    config: StudyConfig,
    candidates: Mapping[str, list[HParams]],
    hp_rows: Iterable[Mapping],
) -> dict[tuple[str, str, int, int], HParams]:
    """Best hyper-parameters per tuning group from finished ``hp`` rows.

    ``hp_rows`` need the keys model, target, horizon, context_multiplier, candidate, val_loss.
    With strategy ``none`` every group gets ``hpsearch.fixed[model]``.
    """
    best: dict[tuple[str, str, int, int], HParams] = {}
    losses: dict[tuple, list[float]] = {}
    for row in hp_rows:
        key = (row["model"], row["target"], int(row["horizon"]), int(row["context_multiplier"]))
        losses.setdefault((*key, int(row["candidate"])), []).append(float(row["val_loss"]))
    for model in config.models:
        for target in config.targets:
            for h, cm in tuning_windows(config):
                key = (model, target, h, cm)
                cands = candidates.get(model, [])
                if not cands:
                    best[key] = config.hpsearch.fixed_for(model)
                    continue
                scored = []
                for ci in range(len(cands)):
                    vals = [v for v in losses.get((*key, ci), []) if not math.isnan(v)]
                    mean = sum(vals) / len(vals) if vals else math.inf
                    scored.append((mean, ci))
                _, ci = min(scored)
                best[key] = cands[ci]
    return best


def refit_epochs(
    best: Mapping[tuple[str, str, int, int], HParams],
    candidates: Mapping[str, list[HParams]],
    hp_rows: Iterable[Mapping],
) -> dict[tuple[str, str, int, int], int]:
    """Epochs for the train+validation refit per tuning group: the median (rounded up) best
    epoch of the chosen candidate's hp runs. Groups without such rows are left out."""
    epochs: dict[tuple, list[int]] = {}
    for row in hp_rows:
        key = (row["model"], row["target"], int(row["horizon"]), int(row["context_multiplier"]))
        cands = candidates.get(key[0], [])
        ci = int(row["candidate"])
        be = float(row.get("best_epoch", math.nan))
        chosen = key in best and 0 <= ci < len(cands) and cands[ci] == best[key]
        if chosen and not math.isnan(be) and be >= 1:
            epochs.setdefault(key, []).append(int(be))
    out = {}
    for key, vals in epochs.items():
        vals.sort()
        out[key] = vals[len(vals) // 2]  # upper median of the runs
    return out
