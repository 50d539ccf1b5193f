"""The shipped default forecasters load through every documented entry point and forecast."""

import json

import numpy as np
import pytest
import torch

import models
from models.api import QUANTILES, FeatureSchema, Window
from models.artifact import DEFAULTS_DIR, read_meta

torch.set_num_threads(1)


@pytest.mark.parametrize("target", ["cte", "he"])
def test_default_model_loads_and_forecasts_noncrossing_quantiles(target):
    fc = models.load_default(target)
    same = models.load(f"default:{target}", schema=fc.spec.schema)
    spec = fc.spec
    assert spec.schema.target == FeatureSchema.for_target(target).target
    h, cm = {"cte": (5, 2), "he": (3, 3)}[target]  # models/defaults/__init__.py
    assert (spec.kind, spec.target, spec.horizon, spec.context_multiplier) == ("tft", target, h, cm)
    assert spec.quantiles == QUANTILES and same.spec == spec
    k = spec.context_length
    window = Window(
        np.linspace(-3.0, -1.0, k, dtype=np.float32),
        np.zeros((k, len(spec.schema.past_real)), np.float32),
        np.array([0, 1]),
        np.array([1.0, -2.0], np.float32),
    )
    out = fc.predict(window)
    assert out.shape == (h, len(QUANTILES)) and np.all(np.isfinite(out))
    assert np.all(np.diff(out, axis=-1) >= 0)


@pytest.mark.parametrize("target", ["cte", "he"])
def test_default_model_ships_its_evaluation_on_an_unseen_seed(target):
    report = json.loads((DEFAULTS_DIR / f"tft_{target}.eval.json").read_text())
    meta = read_meta(DEFAULTS_DIR / f"tft_{target}.npz")
    assert report["data"]["seed"] != meta["data_seed"]  # held-out seed, never trained on
    assert set(report["violation"]) == {"0.5", "0.95", "0.975", "0.995"}
    assert (DEFAULTS_DIR / f"tft_{target}.npz").stat().st_size < 8 * 2**20


@pytest.mark.parametrize("target", ["cte", "he"])
def test_the_live_monitor_can_serve_the_shipped_model(target):
    """Rule: every input the shipped model asks for is one the live history produces."""
    from companion.decisions import Requirement
    from companion.slots import check_spec

    fc = models.load_default(target)
    assert check_spec(Requirement(target), fc, 0.995) is None
