"""Our TFT against pytorch-forecasting's, on the same data and the same test windows.

    python -m bench.pf_compare --json --data DS.parquet --target he --horizon 2 \\
        --context-multiplier 3 [--past-real a,b,...] [--minutes 8] [--cal-data CAL.parquet]

Needs ``pip install .[bench]`` (pytorch-forecasting 1.8, with ``torch==2.13.0`` pinned).

Both models: state 160, 4 heads, dropout 0.1, the seven study quantiles, one CPU thread, the
same wall-clock budget (``--minutes``), the same inputs (past metric + ``--past-real``, period
and cloud as static categories, start cte/he as static reals), our per-episode 70/10/20 time
split (models/windowing.py): theirs is fitted on the training part and early-stopped on the
validation part, as ours. Theirs is set up as its documentation shows a user (TimeSeriesDataSet
with fixed encoder length k and prediction length h, its default target normaliser, Adam,
gradient clip 0.1, EarlyStopping on val_loss); ours is ``models.train.train``.

Scored on exactly our stride-1 test windows (every origin of every episode's test part, the
context reaching back into earlier parts; theirs enumerates the same windows from each
episode's rows b-k..n-1, matched by (episode, origin)): q-Risk per level, window-level
precision / recall / F3 at each q >= 0.5 (models/metrics.py), coverage per level. With
``--cal-data`` (data neither model saw) both are also scored after split-conformal calibration
(models/calibration.py's offsets, computed on each model's own forecasts of that data).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def _frame(ds, schema, target_col):
    """All rows as the long DataFrame pytorch-forecasting reads."""
    import pandas as pd

    from models.windowing import _column

    cols = ds.columns
    frame = {
        "series": cols["episode"].astype(str),
        "time_idx": np.concatenate(
            [np.arange(ds.offsets[i + 1] - ds.offsets[i]) for i in range(len(ds.offsets) - 1)]
        ),
        "y": cols[target_col].astype(np.float64),
        "period": cols["period"].astype(int).astype(str),
        "cloud": cols["cloud"].astype(int).astype(str),
        "start_cte": cols["start_cte_m"].astype(np.float64),
        "start_he": cols["start_he_deg"].astype(np.float64),
    }
    for name in schema.past_real:
        frame[name] = _column(cols, name).astype(np.float64)
    return pd.DataFrame(frame)


def _segments(df, ds, k: int, h: int, part: str):
    """Rows of each episode that give exactly our windows of ``part`` (val/test/train)."""
    import pandas as pd

    from models.windowing import split_bounds

    out = []
    for i in range(len(ds.offsets) - 1):
        n = int(ds.offsets[i + 1] - ds.offsets[i])
        a, b = split_bounds(n)
        lo, hi = {"train": (0, a), "val": (max(0, a - k), b), "test": (max(0, b - k), n)}[part]
        if hi - lo >= k + h:
            out.append(df.iloc[int(ds.offsets[i]) + lo : int(ds.offsets[i]) + hi])
    return pd.concat(out)


def train_theirs(ds, schema, k: int, h: int, minutes: float, seed: int):
    """A pytorch-forecasting TFT fitted on the training parts (val parts for early stopping)."""
    import warnings

    warnings.filterwarnings("ignore")
    import logging

    logging.disable(logging.WARNING)
    import lightning.pytorch as pl
    import torch
    from lightning.pytorch.callbacks import EarlyStopping
    from pytorch_forecasting import TemporalFusionTransformer, TimeSeriesDataSet
    from pytorch_forecasting.metrics import QuantileLoss

    from models.api import QUANTILES

    pl.seed_everything(seed, workers=True)
    torch.set_num_threads(1)
    df = _frame(ds, schema, schema.target)
    reals = ["y", *schema.past_real]
    train = TimeSeriesDataSet(
        _segments(df, ds, k, h, "train"),
        time_idx="time_idx",
        target="y",
        group_ids=["series"],
        max_encoder_length=k,
        min_encoder_length=k,
        max_prediction_length=h,
        min_prediction_length=h,
        static_categoricals=["period", "cloud"],
        static_reals=["start_cte", "start_he"],
        time_varying_unknown_reals=reals,
        add_relative_time_idx=True,
    )
    val = TimeSeriesDataSet.from_dataset(train, _segments(df, ds, k, h, "val"))
    model = TemporalFusionTransformer.from_dataset(
        train,
        hidden_size=160,
        attention_head_size=4,
        dropout=0.1,
        hidden_continuous_size=160,
        learning_rate=1e-3,
        loss=QuantileLoss(quantiles=list(QUANTILES)),
    )
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=1,
        max_epochs=1000,
        max_time={"minutes": minutes},
        gradient_clip_val=0.1,
        callbacks=[EarlyStopping(monitor="val_loss", patience=3)],
        enable_progress_bar=False,
        enable_model_summary=False,
        logger=False,
        enable_checkpointing=False,
    )
    trainer.fit(
        model,
        train.to_dataloader(train=True, batch_size=128, num_workers=0),
        val.to_dataloader(train=False, batch_size=1024, num_workers=0),
    )
    return model, train, df, trainer.current_epoch


def predict_theirs(model, train, df, ds, w, k: int, h: int, part: str = "test") -> np.ndarray:
    """(N, h, Q) forecasts of their model for our windows ``w`` (WindowArrays) of ``part``."""
    from pytorch_forecasting import TimeSeriesDataSet

    seg = TimeSeriesDataSet.from_dataset(train, _segments(df, ds, k, h, part), predict=False)
    out = model.predict(
        seg.to_dataloader(train=False, batch_size=2048, num_workers=0),
        mode="quantiles",
        return_index=True,
        trainer_kwargs={"accelerator": "cpu", "enable_progress_bar": False, "logger": False},
    )
    pred = out.output.detach().cpu().numpy()  # (N, h, Q)
    idx = out.index
    origin = idx["time_idx"].to_numpy() - 1  # first decoder step - 1
    episode = idx["series"].astype(int).to_numpy()
    pos = {(int(e), int(o)): i for i, (e, o) in enumerate(zip(episode, origin, strict=True))}
    rows = [pos[(int(e), int(o))] for e, o in zip(w.episode, w.origin, strict=True)]
    return pred[rows]


def score(y: np.ndarray, pred: np.ndarray, w, dt: float) -> dict:
    """q-Risk, coverage and violation metrics of (N, h, Q) forecasts on windows ``w``."""
    from models.api import QUANTILES
    from models.calibration import coverage
    from models.metrics import q_risk, violation_metrics

    actual = y.max(1) >= 0
    y_now, y_next = w.y_past[:, -1], y[:, 0]
    out = {"q_risk": {}, "coverage": {}, "violation": {}}
    cov = coverage(y, pred, QUANTILES)
    for i, q in enumerate(QUANTILES):
        out["q_risk"][repr(q)] = round(q_risk(y, pred[:, :, i], q), 6)
        out["coverage"][repr(q)] = round(cov[q], 4)
        if q >= 0.5:
            warn = pred[:, :, i].max(1) >= 0
            v = violation_metrics(warn, actual, warn, y_now, y_next, w.episode, w.origin, dt)
            out["violation"][repr(q)] = {
                "f3": round(v.f3, 4),
                "precision": round(v.precision, 4),
                "recall": round(v.recall, 4),
                "lead_time_s": v.lead_time_s,
            }
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.pf_compare", description=__doc__.split("\n")[0]
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--data", required=True)
    p.add_argument("--cal-data", default=None, help="calibration data (another seed)")
    p.add_argument("--target", default="he", choices=("cte", "he"))
    p.add_argument("--horizon", type=int, default=3)
    p.add_argument("--context-multiplier", type=int, default=3)
    p.add_argument("--past-real", default=None, help="comma-separated; default the study's")
    p.add_argument("--minutes", type=float, default=8.0, help="training budget of each model")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    import dataclasses

    from models.api import FeatureSchema
    from models.calibration import conformal_offsets, predict_all
    from models.config import TrainConfig
    from models.dataset import load_dataset
    from models.runtime import set_threads
    from models.train import train
    from models.windowing import Part, make_windows

    set_threads(1)
    ds = load_dataset(args.data)
    schema = FeatureSchema.for_target(args.target)
    if args.past_real:
        schema = dataclasses.replace(schema, past_real=tuple(args.past_real.split(",")))
    h, k = args.horizon, args.horizon * args.context_multiplier
    test = make_windows(ds, schema, k, h, Part.TEST)
    y = test.y_future.astype(np.float64)
    t0 = time.perf_counter()
    cfg = TrainConfig(
        kind="tft",
        target=args.target,
        horizon=h,
        context_multiplier=args.context_multiplier,
        epochs=1000,
        batch_size=128,
        lr=1e-3,
        grad_clip=1.0,
        preset="paper",
        seed=args.seed,
        patience=3,
        max_seconds=60.0 * args.minutes,
        past_real=schema.past_real,
        num_threads=1,
        progress=False,
    )
    ours = train(cfg, ds)
    t_ours = time.perf_counter() - t0
    pred_ours = predict_all(ours.forecaster, test)
    t0 = time.perf_counter()
    model, tds, df, epochs = train_theirs(ds, schema, k, h, args.minutes, args.seed)
    t_theirs = time.perf_counter() - t0
    pred_theirs = predict_theirs(model, tds, df, ds, test, k, h)
    dt = float(ds.dt_s)
    res = {
        "ours": {
            "train_s": round(t_ours, 1),
            "epochs": len(ours.history),
            **score(y, pred_ours, test, dt),
        },
        "theirs": {
            "train_s": round(t_theirs, 1),
            "epochs": epochs,
            **score(y, pred_theirs, test, dt),
        },
    }
    if args.cal_data:
        cal_ds = load_dataset(args.cal_data)
        cw = make_windows(cal_ds, schema, k, h, Part.TEST)
        cy = cw.y_future.astype(np.float64)[..., None]
        cdf = _frame(cal_ds, schema, schema.target)
        for name, cal_pred, pred in (
            ("ours", predict_all(ours.forecaster, cw), pred_ours),
            ("theirs", predict_theirs(model, tds, cdf, cal_ds, cw, k, h), pred_theirs),
        ):
            from models.api import QUANTILES

            off = conformal_offsets(cy - cal_pred, QUANTILES)
            res[f"{name}_calibrated"] = score(
                y, np.maximum.accumulate(pred + off, axis=-1), test, dt
            )
    print(
        json.dumps(
            {
                "bench": "pf_compare",
                "data": args.data,
                "cal_data": args.cal_data,
                "target": args.target,
                "horizon": h,
                "context_length": k,
                "past_real": list(schema.past_real),
                "minutes": args.minutes,
                "test_windows": len(test),
                **res,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
