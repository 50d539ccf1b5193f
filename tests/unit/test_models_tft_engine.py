"""The TFT's NumPy engine (models.tft.engine) computes the module's function: static contexts
and temporal part equal eager mode within 1e-5 for every feature configuration, batch sizes 1
(the live path, np.dot) and several (np.matmul), with trained-looking (perturbed) weights."""

import copy

import numpy as np
import pytest
import torch

from models.api import QUANTILES
from models.config import ModelParams
from models.layers import ModelDims, dummy_inputs
from models.registry import build_module
from models.tft.engine import TFTEngine

torch.set_num_threads(1)
TOL = 1e-5
CONFIGS = [
    # (k, h, n_past_real, cardinalities, n_static_real): the shipped layout first
    (9, 3, 2, (3, 4), 2),
    (3, 1, 0, (5,), 0),  # no static reals: the static selection is not folded
    (10, 5, 1, (), 3),  # no categories: not folded either
    (6, 2, 2, (2, 2, 2), 1),
]


def _module(cfg, d=16, heads=2, seed=0, noise=0.2):
    k, h, p, cards, s = cfg
    torch.manual_seed(seed)
    dims = ModelDims(k, h, QUANTILES, p, cards, s)
    module = build_module("tft", dims, ModelParams(hidden_size=d, heads=heads, dropout=0.1))
    with torch.no_grad():  # move every bias, gain and embedding off its initial value
        for prm in module.parameters():
            prm.add_(torch.randn_like(prm) * noise)
    return module.eval()


def _engine_out(engine, inputs):
    y, past, cat, real = (t.numpy() for t in inputs)
    ctx = engine.static_contexts(cat, real)
    x = np.concatenate([y[..., None], past], -1)
    return ctx, engine.temporal(x, ctx)


@pytest.mark.parametrize("cfg", CONFIGS)
@pytest.mark.parametrize("batch_size", [1, 5])
def test_engine_equals_eager_module_for_every_feature_configuration(cfg, batch_size):
    module = _module(cfg)
    engine = TFTEngine(module)
    inputs = dummy_inputs(module.describe_inputs(), batch_size, seed=3)
    with torch.inference_mode():
        want_ctx = module.static_contexts(inputs[2], inputs[3]).numpy()
        want = module(*inputs).numpy()
    ctx, got = _engine_out(engine, inputs)
    np.testing.assert_allclose(ctx, want_ctx, atol=TOL, rtol=0)
    np.testing.assert_allclose(got, want, atol=TOL, rtol=0)
    assert got.dtype == np.float32
    assert (np.diff(got, axis=-1) >= 0).all()  # the non-crossing head survives the rewrite


def test_engine_at_the_study_size_is_as_close_to_float64_as_eager_float32():
    """State 160 with strongly perturbed weights: both float32 paths drift from the float64
    function by ~1e-4 (conditioning, not the rewrite); the engine must drift no more."""
    module = _module(CONFIGS[0], d=160, heads=4)
    inputs = dummy_inputs(module.describe_inputs(), 3, seed=4)
    with torch.inference_mode():
        eager = module(*inputs).numpy()
        m64 = copy.deepcopy(module).double()
        exact = m64(inputs[0].double(), inputs[1].double(), inputs[2], inputs[3].double()).numpy()
    _, got = _engine_out(TFTEngine(module), inputs)
    assert np.abs(got - exact).max() <= 1.5 * np.abs(eager - exact).max() + 1e-6


def test_engine_at_the_study_size_equals_eager_within_1e5():
    module = _module(CONFIGS[0], d=160, heads=4, noise=0.05)
    inputs = dummy_inputs(module.describe_inputs(), 3, seed=4)
    with torch.inference_mode():
        want = module(*inputs).numpy()
    _, got = _engine_out(TFTEngine(module), inputs)
    np.testing.assert_allclose(got, want, atol=TOL, rtol=0)


def test_single_row_path_equals_the_batched_path_row_by_row():
    module = _module(CONFIGS[0])
    engine = TFTEngine(module)
    inputs = dummy_inputs(module.describe_inputs(), 4, seed=5)
    _, rows = _engine_out(engine, inputs)
    for i in range(4):
        _, one = _engine_out(engine, [t[i : i + 1] for t in inputs])
        np.testing.assert_allclose(one[0], rows[i], atol=1e-6, rtol=0)


def test_engine_does_not_modify_its_inputs():
    module = _module(CONFIGS[0])
    engine = TFTEngine(module)
    y, past, cat, real = (t.numpy() for t in dummy_inputs(module.describe_inputs(), 2, seed=6))
    x = np.concatenate([y[..., None], past], -1)
    ctx = engine.static_contexts(cat, real)
    x0, ctx0 = x.copy(), ctx.copy()
    engine.temporal(x, ctx)
    assert np.array_equal(x, x0) and np.array_equal(ctx, ctx0)
