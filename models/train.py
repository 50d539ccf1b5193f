"""The one training loop for all four kinds: Adam, gradient-norm clipping, early stopping on the
validation loss, seeded, with a progress bar; CPU by default, CUDA when asked for and present.

``train(config, dataset) -> TrainResult`` is the library entry point (the CLI and the study
runner both call it); it prints nothing except the tqdm bar (stderr, ``config.progress``).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from models.api import QUANTILES, FeatureSchema, ForecastSpec
from models.artifact import dims_for
from models.config import TrainConfig
from models.errors import ModelError
from models.registry import build_module
from models.runtime import TorchForecaster
from models.windowing import Normalizer, Part, WindowArrays, fingerprint, make_windows


@dataclass(frozen=True)
class EpochStats:
    """One epoch: mean training loss, validation loss, wall seconds, batches seen, the learning
    rate its batches used."""

    epoch: int
    train_loss: float
    val_loss: float
    seconds: float
    batches: int
    lr: float


@dataclass(frozen=True)
class TrainResult:
    """The trained forecaster (best validation epoch) and how it got there."""

    forecaster: TorchForecaster
    history: tuple[EpochStats, ...]
    best_epoch: int
    train_seconds: float
    n_train_windows: int
    n_val_windows: int
    config: TrainConfig
    data_fingerprint: str


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ModelError("train config: device='cuda' but no CUDA device is available")
    return torch.device(name)


def to_tensors(w: WindowArrays, norm: Normalizer, device: torch.device) -> dict[str, torch.Tensor]:
    """Normalised model inputs plus ``y_future`` as tensors on ``device``."""
    pm, ps = np.asarray(norm.past_mean, np.float32), np.asarray(norm.past_std, np.float32)
    sm, ss = np.asarray(norm.static_mean, np.float32), np.asarray(norm.static_std, np.float32)
    arrays = {
        "y_past": (w.y_past - norm.y_mean) / norm.y_std,
        "past_real": (w.past_real - pm) / ps,
        "static_cat": w.static_cat,
        "static_real": (w.static_real - sm) / ss,
        "y_future": (w.y_future - norm.y_mean) / norm.y_std,
    }
    out = {}
    for k, v in arrays.items():
        dtype = np.int64 if k == "static_cat" else np.float32
        out[k] = torch.from_numpy(np.ascontiguousarray(v, dtype=dtype)).to(device)
    return out


def _subsample(w: WindowArrays, limit: int | None, rng: np.random.Generator) -> WindowArrays:
    if limit is None or len(w) <= limit:
        return w
    return w.subset(np.sort(rng.choice(len(w), size=limit, replace=False)))


def _concat(a: WindowArrays, b: WindowArrays) -> WindowArrays:
    """Windows of ``a`` followed by those of ``b`` (same k and h)."""
    return WindowArrays(
        *(np.concatenate([getattr(a, f), getattr(b, f)]) for f in a.__dataclass_fields__)
    )


def _mean_loss(module, data: dict[str, torch.Tensor], batch_size: int) -> float:
    module.eval()
    total, n = 0.0, len(data["y_past"])
    with torch.no_grad():
        for i in range(0, n, batch_size):
            part = {k: v[i : i + batch_size] for k, v in data.items()}
            total += float(module.training_loss(part, part["y_future"])) * len(part["y_past"])
    return total / max(1, n)


def train(config: TrainConfig, dataset) -> TrainResult:
    """Train ``config.kind`` for ``config.target`` on ``dataset`` (``models.dataset.Dataset``).

    Windows: train part for fitting, validation part for early stopping (see windowing).
    Returns the best-validation forecaster (optimised inference path built). With
    ``config.fit_on_train_val`` the validation windows join the training windows, training runs
    exactly ``config.epochs`` epochs (or to ``max_seconds``) and the last weights are kept.
    """
    t_start = time.perf_counter()
    if config.num_threads:
        torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    device = _device(config.device)
    schema = FeatureSchema.for_case(getattr(dataset, "case", "act"), config.target)
    if config.past_real is not None:
        schema = replace(schema, past_real=tuple(config.past_real))
    k, h = config.context_length, config.horizon
    norm = Normalizer.fit(dataset, schema)
    train_all = make_windows(dataset, schema, k, h, Part.TRAIN)
    val_all = make_windows(dataset, schema, k, h, Part.VAL)
    if config.fit_on_train_val:
        train_all = _concat(train_all, val_all)
    train_w = _subsample(train_all, config.max_train_windows, rng)
    val_w = _subsample(val_all, config.max_val_windows, rng)
    if len(train_w) == 0 or len(val_w) == 0:
        raise ModelError(
            f"dataset too short for k={k}, h={h}: {len(train_w)} train / {len(val_w)} validation windows"
        )
    spec = ForecastSpec(
        kind=config.kind,
        target=config.target,
        horizon=h,
        context_multiplier=config.context_multiplier,
        dt_s=float(dataset.dt_s),
        quantiles=QUANTILES,
        schema=schema,
    )
    params = config.model_params
    module = build_module(config.kind, dims_for(spec), params).to(device)
    train_t, val_t = to_tensors(train_w, norm, device), to_tensors(val_w, norm, device)
    noise_std = config.y_noise_std / norm.y_std  # in normalised units
    opt = torch.optim.Adam(module.parameters(), lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed)
    n = len(train_w)
    n_batches = config.steps_per_epoch or math.ceil(n / config.batch_size)
    history: list[EpochStats] = []
    best = (math.inf, 0, copy.deepcopy(module.state_dict()))
    from tqdm import tqdm

    perm, pos, out_of_time = torch.randperm(n, generator=gen), 0, False
    for epoch in range(1, config.epochs + 1):
        t0 = time.perf_counter()
        module.train()
        running, done = 0.0, 0
        bar = tqdm(
            range(n_batches),
            desc=f"{config.kind}/{config.target} epoch {epoch}",
            disable=not config.progress,
            leave=False,
            mininterval=2.0,
        )
        for j in bar:
            if pos >= n:  # continuing pass: reshuffle when exhausted
                perm, pos = torch.randperm(n, generator=gen), 0
            idx = perm[pos : pos + config.batch_size].to(device)
            pos += config.batch_size
            batch = {key: v[idx] for key, v in train_t.items()}
            if noise_std > 0:  # per-window noise level drawn from U(0, noise_std)
                y = batch["y_past"]
                level = noise_std * torch.rand(y.shape[0], 1, device=device)
                batch["y_past"] = y + level * torch.randn_like(y)
            loss = module.training_loss(batch, batch["y_future"])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(module.parameters(), config.grad_clip)
            opt.step()
            running += float(loss.detach())
            done += 1
            if j % 20 == 0:
                bar.set_postfix(loss=f"{running / done:.4f}")
            if config.max_seconds and time.perf_counter() - t_start > config.max_seconds:
                out_of_time = True
                break
        bar.close()
        val_loss = _mean_loss(module, val_t, 2048)
        history.append(
            EpochStats(
                epoch,
                running / max(1, done),
                val_loss,
                time.perf_counter() - t0,
                done,
                opt.param_groups[0]["lr"],
            )
        )
        if not math.isfinite(val_loss):
            raise ModelError(f"training diverged at epoch {epoch} (validation loss {val_loss})")
        if config.fit_on_train_val:  # no held-out part: keep the last weights, no stopping
            best = (val_loss, epoch, None)
        elif val_loss < best[0]:
            best = (val_loss, epoch, copy.deepcopy(module.state_dict()))
        elif epoch - best[1] >= config.patience or out_of_time:
            break
        elif config.lr_decay_patience and (epoch - best[1]) % config.lr_decay_patience == 0:
            for group in opt.param_groups:
                group["lr"] *= 0.5
        if out_of_time:
            break
    if best[2] is not None:
        module.load_state_dict(best[2])
    module = module.cpu().eval()
    fp = fingerprint(dataset)
    train_seconds = time.perf_counter() - t_start
    meta = {
        "train_config": config.to_dict(),
        "data_fingerprint": fp,
        "data_seed": dataset.seed,
        "n_train_windows": len(train_w),
        "n_val_windows": len(val_w),
        "best_epoch": best[1],
        "stopped_by_time_budget": out_of_time,
        "fit_on_train_val": config.fit_on_train_val,
        "best_val_loss": best[0],
        "train_seconds": round(train_seconds, 1),
        "history": [
            list(map(float, (e.epoch, e.train_loss, e.val_loss, e.seconds, e.lr))) for e in history
        ],
    }
    fc = TorchForecaster(module, spec, norm, seed=config.seed, meta=meta, params=params)
    return TrainResult(
        fc, tuple(history), best[1], train_seconds, len(train_w), len(val_w), config, fp
    )
