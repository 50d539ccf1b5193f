"""The TFT's fast inference path computes the same function as before and as eager mode.

``data/tft_reference.npz`` holds six windows and the eager outputs of the shipped defaults and
of a seed-0 state-160 TFT, recorded with the module code before the inference rewrite (commit
d717e27): the reparametrised module (contexts projected once per episode, variables-first
grouped GRNs, folded attention maps) must reproduce them within 1e-5, eager and optimised.
The shipped cte model's windows and outputs were re-recorded when it was replaced (stop 9:
h = 5, k = 10, oriented inputs), with its eager outputs from the code of that commit.
"""

from pathlib import Path

import numpy as np
import pytest
import torch

import models
from models.api import QUANTILES, FeatureSchema, ForecastSpec, Window, WindowBatch
from models.artifact import dims_for
from models.config import ModelParams
from models.registry import build_module
from models.runtime import TorchForecaster
from models.tft.engine import TFTEngine
from models.windowing import Normalizer

torch.set_num_threads(1)
REF = np.load(Path(__file__).parent / "data" / "tft_reference.npz")
TOL = 1e-5


_FIELDS = ("y_past", "past_real", "static_cat", "static_real")


def _batch(model: str = "") -> WindowBatch:
    """The six reference windows; a model with its own window and inputs (the shipped cte model:
    k = 10, five past inputs) has its own, stored under ``default_cte_<field>``."""
    pre = f"{model}_" if model and f"{model}_y_past" in REF.files else ""
    return WindowBatch(*(REF[pre + f] for f in _FIELDS))


def _windows(model: str = ""):
    b = _batch(model)
    return [
        Window(b.y_past[i], b.past_real[i], b.static_cat[i], b.static_real[i]) for i in range(6)
    ]


@pytest.mark.parametrize("target", ["cte", "he"])
def test_shipped_default_reproduces_its_recorded_outputs_eager_and_optimised(target):
    fc = models.load_default(target)
    want = REF[f"default_{target}"]
    batch = _batch(f"default_{target}")
    np.testing.assert_allclose(fc.eager_predict_batch(batch), want, atol=TOL, rtol=0)
    np.testing.assert_allclose(fc.predict_batch(batch), want, atol=TOL, rtol=0)
    for i, w in enumerate(_windows(f"default_{target}")):  # single-window path, static cache
        np.testing.assert_allclose(fc.predict(w), want[i], atol=TOL, rtol=0)


def _paper_module():
    spec = ForecastSpec("tft", "cte", 3, 3, 1.0, QUANTILES, FeatureSchema.for_target("cte"))
    torch.manual_seed(0)
    params = ModelParams(hidden_size=160, heads=4, dropout=0.1)
    return build_module("tft", dims_for(spec), params).eval(), spec, params


def test_state160_module_reproduces_recorded_outputs():
    module, _, _ = _paper_module()
    args = [torch.from_numpy(REF[k]) for k in ("y_past", "past_real", "static_cat", "static_real")]
    with torch.inference_mode():
        got = module(*args).numpy()
    np.testing.assert_allclose(got, REF["paper_seed0_raw"], atol=TOL, rtol=0)


def test_state160_optimised_equals_eager_with_and_without_static_cache():
    module, spec, params = _paper_module()
    identity = Normalizer(0.0, 1.0, (0.0, 0.0), (1.0, 1.0), (0.0, 0.0), (1.0, 1.0))
    fc = TorchForecaster(module, spec, identity, params=params)
    eager = fc.eager_predict_batch(_batch())
    np.testing.assert_allclose(eager, REF["paper_seed0_raw"], atol=TOL, rtol=0)
    np.testing.assert_allclose(fc.predict_batch(_batch()), eager, atol=TOL, rtol=0)
    for i, w in enumerate(_windows()):
        np.testing.assert_allclose(fc.predict(w), eager[i], atol=TOL, rtol=0)  # cached
        fc.clear_cache()
        np.testing.assert_allclose(fc.predict(w), eager[i], atol=TOL, rtol=0)  # recomputed


def test_folded_static_selection_equals_the_plain_variable_selection_for_every_category():
    module, _, _ = _paper_module()
    cards = module.dims.static_cardinalities
    grid = torch.cartesian_prod(*[torch.arange(c) for c in cards])  # every category combination
    reals = torch.randn(
        grid.shape[0], module.dims.n_static_real, generator=torch.Generator().manual_seed(1)
    )
    assert module._fold_static  # the shipped layout takes the folded path
    folded = torch.from_numpy(TFTEngine(module).static_contexts(grid.numpy(), reals.numpy()))
    with torch.inference_mode():
        plain = module.static_contexts(grid, reals)
    assert torch.allclose(folded, plain, atol=TOL, rtol=0)
    assert not torch.equal(folded[0], folded[-1])  # the categories do reach the contexts
