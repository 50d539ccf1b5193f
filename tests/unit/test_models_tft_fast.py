"""The TFT's fast inference path computes the same function as before and as eager mode.

``data/tft_reference.npz`` holds six windows and the eager outputs of the shipped defaults and
of a seed-0 state-160 TFT, recorded with the module code before the inference rewrite (commit
d717e27): the reparametrised module (contexts projected once per episode, variables-first
grouped GRNs, folded attention maps) must reproduce them, eager and optimised.
The shipped cte model's windows and outputs were re-recorded when it was replaced (stop 9:
h = 5, k = 10, oriented inputs), with its eager outputs from the code of that commit; the
shipped he model's likewise (issue 12: h = 2, k = 6, heading-oriented inputs), and the cte
model's outputs again when it was retrained (2026-12-22: same windows and inputs). Both are the
raw models: the shipped files' split-conformal calibration (models/calibration.py, tested
there) is an additive shift on top.

Tolerances: the recorded outputs are one float32 evaluation (on the machine that recorded
them), ours another; each lies within LAMBDA * sigma of the float64 function (sigma: the float32
rounding scale of this computation at these inputs, tests/unit/f32_bound.py), so they differ by
at most 2 LAMBDA sigma. The same bound holds between any two of our own paths.
"""

from pathlib import Path

import numpy as np
import pytest
import torch
from f32_bound import assert_float32_close, float64_and_sigma, forecaster_float64_and_sigma

import models
from models.api import QUANTILES, FeatureSchema, ForecastSpec, Window, WindowBatch
from models.artifact import dims_for, load_torch
from models.config import ModelParams
from models.registry import build_module
from models.runtime import TorchForecaster
from models.tft.engine import TFTEngine
from models.tft.plain import PlainTFT
from models.windowing import Normalizer

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics

torch.set_num_threads(1)
REF = np.load(Path(__file__).parent / "data" / "tft_reference.npz")


_FIELDS = ("y_past", "past_real", "static_cat", "static_real")


def _batch(model: str = "") -> WindowBatch:
    """The six reference windows; a model with its own window and inputs (the shipped cte model:
    k = 10, five past inputs; the he model: k = 6, five) has its own, under
    ``default_<target>_<field>``."""
    pre = f"{model}_" if model and f"{model}_y_past" in REF.files else ""
    return WindowBatch(*(REF[pre + f] for f in _FIELDS))


def _windows(model: str = ""):
    b = _batch(model)
    return [
        Window(b.y_past[i], b.past_real[i], b.static_cat[i], b.static_real[i]) for i in range(6)
    ]


@pytest.mark.parametrize("target", ["cte", "he"])
def test_shipped_default_reproduces_its_recorded_outputs_eager_and_optimised(target):
    fc = models.load_default(target, calibrated=False)  # the raw model (calibration: a shift)
    tfc = load_torch(f"default:{target}")  # the same weights in the torch module, for sigma
    n = 3  # of the six windows: sigma costs ~1 s a window
    want = REF[f"default_{target}"][:n]
    batch = WindowBatch(*(x[:n] for x in _batch(f"default_{target}")))
    _, sigma = forecaster_float64_and_sigma(tfc.module, tfc.normalizer, batch)

    def close(got, what, rows=slice(None)):
        assert_float32_close(got, want[rows], sigma[rows], what, implementations=2)

    close(tfc.eager_predict_batch(batch), "eager torch")
    close(fc.plain_predict_batch(batch), "plain NumPy")
    close(fc.predict_batch(batch), "optimised")
    assert fc.path == "optimised"
    for i, w in enumerate(_windows(f"default_{target}")[:n]):  # single window, static cache
        close(fc.predict(w), f"window {i}", i)


def _engine(module) -> TFTEngine:
    state = {k: v.numpy() for k, v in module.state_dict().items()}
    params = ModelParams(hidden_size=module.d, heads=module.heads)
    return TFTEngine(PlainTFT(state, module.dims, params, np.float64)).cast(np.float32)


def _paper_module():
    spec = ForecastSpec("tft", "cte", 3, 3, 1.0, QUANTILES, FeatureSchema.for_target("cte"))
    torch.manual_seed(0)
    params = ModelParams(hidden_size=160, heads=4, dropout=0.1)
    return build_module("tft", dims_for(spec), params).eval(), spec, params


def _ref_args(n: int = 6):
    return [torch.from_numpy(REF[k][:n]) for k in _FIELDS]


def test_state160_module_reproduces_recorded_outputs():
    module, _, _ = _paper_module()
    args = _ref_args(2)  # two of the six windows: sigma at state 160 costs ~1 s a window
    _, sigma = float64_and_sigma(module, *args, params=False)
    with torch.inference_mode():
        got = module(*args).numpy()
    want = REF["paper_seed0_raw"][:2]
    assert_float32_close(got, want, sigma, "eager vs recorded", implementations=2)


def test_state160_optimised_equals_eager_with_and_without_static_cache():
    module, spec, params = _paper_module()
    identity = Normalizer(0.0, 1.0, (0.0, 0.0), (1.0, 1.0), (0.0, 0.0), (1.0, 1.0))
    fc = TorchForecaster(module, spec, identity, params=params)
    batch = WindowBatch(*(REF[k][:2] for k in _FIELDS))
    _, sigma = float64_and_sigma(module, *_ref_args(2), params=False)
    eager = fc.eager_predict_batch(batch)
    assert_float32_close(eager, REF["paper_seed0_raw"][:2], sigma, "eager", implementations=2)
    assert_float32_close(fc.predict_batch(batch), eager, sigma, "batch", implementations=2)
    for i, w in enumerate(_windows()[:2]):
        got = fc.predict(w)  # cached
        assert_float32_close(got, eager[i], sigma[i], "cached", implementations=2)
        fc.clear_cache()
        got = fc.predict(w)  # recomputed
        assert_float32_close(got, eager[i], sigma[i], "recomputed", implementations=2)


def test_folded_static_selection_equals_the_plain_variable_selection_for_every_category():
    module, _, _ = _paper_module()
    cards = module.dims.static_cardinalities
    grid = torch.cartesian_prod(*[torch.arange(c) for c in cards])  # every category combination
    reals = torch.randn(
        grid.shape[0], module.dims.n_static_real, generator=torch.Generator().manual_seed(1)
    )
    assert module._fold_static  # the shipped layout takes the folded path
    folded = torch.from_numpy(_engine(module).static_contexts(grid.numpy(), reals.numpy()))
    with torch.inference_mode():
        plain = module.static_contexts(grid, reals)
    # sigma of 4 of the 160 state components of each context (all would take minutes)
    some = (slice(None), slice(None), slice(0, 160, 40))
    _, sigma = float64_and_sigma(
        module, grid, reals, method="static_contexts", params=False, select=lambda c: c[some]
    )
    got, want = folded.numpy()[some], plain.numpy()[some]
    assert_float32_close(got, want, sigma, "folded", implementations=2)
    assert not torch.equal(folded[0], folded[-1])  # the categories do reach the contexts
