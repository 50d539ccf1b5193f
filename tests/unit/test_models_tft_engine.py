"""The TFT's NumPy engine (models.tft.engine) computes the module's function: static contexts
and temporal part, for every feature configuration, batch sizes 1 (the live path, np.dot) and
several (np.matmul), with trained-looking (perturbed) weights.

Tolerances: both float32 evaluations (the engine and eager torch) must lie within
LAMBDA * sigma of the float64 function, where sigma is the float32 rounding scale of this
computation at these inputs and weights (tests/unit/f32_bound.py: every product, sum and
function of the forward pass with its own magnitudes, propagated to each output). Any BLAS,
thread count or SIMD level rounds inside it; a wrong fold does not (the mutation test).
"""

import numpy as np
import pytest
import torch
from f32_bound import LAMBDA, assert_float32_close, float64_and_sigma

from models.api import QUANTILES
from models.config import ModelParams
from models.layers import ModelDims, dummy_inputs
from models.registry import build_module
from models.tft.engine import TFTEngine
from models.tft.plain import PlainTFT

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics

torch.set_num_threads(1)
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


def _engine(module) -> TFTEngine:
    """The float32 engine the runtime builds from this module's weights (folded in float64)."""
    state = {k: v.numpy() for k, v in module.state_dict().items()}
    params = ModelParams(hidden_size=module.d, heads=module.heads)
    return TFTEngine(PlainTFT(state, module.dims, params, np.float64)).cast(np.float32)


def _engine_out(engine, inputs):
    y, past, cat, real = (t.numpy() for t in inputs)
    ctx = engine.static_contexts(cat, real)
    x = np.concatenate([y[..., None], past], -1)
    return ctx, engine.temporal(x, ctx)


@pytest.mark.parametrize("cfg", CONFIGS)
@pytest.mark.parametrize("batch_size", [1, 5])
def test_engine_and_eager_are_within_float32_rounding_of_the_function_for_every_configuration(
    cfg, batch_size
):
    module = _module(cfg)
    engine = _engine(module)
    inputs = dummy_inputs(module.describe_inputs(), batch_size, seed=3)
    with torch.inference_mode():
        eager_ctx = module.static_contexts(inputs[2], inputs[3]).numpy()
        eager = module(*inputs).numpy()
    exact_ctx, sigma_ctx = float64_and_sigma(module, *inputs[2:], method="static_contexts")
    exact, sigma = float64_and_sigma(module, *inputs)
    ctx, got = _engine_out(engine, inputs)
    assert_float32_close(ctx, exact_ctx, sigma_ctx, "engine static contexts")
    assert_float32_close(eager_ctx, exact_ctx, sigma_ctx, "eager static contexts")
    assert_float32_close(got, exact, sigma, "engine")
    assert_float32_close(eager, exact, sigma, "eager")
    assert got.dtype == np.float32
    assert (np.diff(got, axis=-1) >= 0).all()  # the non-crossing head survives the rewrite


@pytest.mark.parametrize("noise", [0.2, 0.05])
def test_engine_at_the_study_size_is_within_float32_rounding_of_the_function(noise):
    """State 160: trained-looking weights (noise 0.05) and strongly perturbed ones (0.2, badly
    conditioned: both float32 paths drift ~1e-4 from float64, and sigma grows with them)."""
    module = _module(CONFIGS[0], d=160, heads=4, noise=noise)
    inputs = dummy_inputs(module.describe_inputs(), 1, seed=4)
    with torch.inference_mode():
        eager = module(*inputs).numpy()
    exact, sigma = float64_and_sigma(module, *inputs)
    _, got = _engine_out(_engine(module), inputs)
    assert_float32_close(got, exact, sigma, "engine")
    assert_float32_close(eager, exact, sigma, "eager")


def test_a_wrong_fold_is_outside_the_rounding_tolerance():
    """The tolerance is tight enough to matter: one folded map off by 1e-3 (relative) moves
    the forecast outside LAMBDA * sigma, at the study size and at state 16."""
    for d, heads in ((16, 2), (160, 4)):
        module = _module(CONFIGS[0], d=d, heads=heads, noise=0.05)
        inputs = dummy_inputs(module.describe_inputs(), 1, seed=4)
        exact, sigma = float64_and_sigma(module, *inputs, params=False)
        engine = _engine(module)
        engine.out_w *= np.float32(1 + 1e-3)
        _, got = _engine_out(engine, inputs)
        assert (np.abs(got - exact) > LAMBDA * sigma).any(), d


def test_single_row_path_is_within_rounding_of_the_batched_path_row_by_row():
    """np.dot (one row) and np.matmul (a batch) round differently; each is within LAMBDA *
    sigma of the function, so they differ by at most twice that."""
    module = _module(CONFIGS[0])
    engine = _engine(module)
    inputs = dummy_inputs(module.describe_inputs(), 4, seed=5)
    _, sigma = float64_and_sigma(module, *inputs, params=False)
    _, rows = _engine_out(engine, inputs)
    for i in range(4):
        _, one = _engine_out(engine, [t[i : i + 1] for t in inputs])
        assert_float32_close(one[0], rows[i], sigma[i], f"row {i}", implementations=2)


def test_engine_does_not_modify_its_inputs():
    module = _module(CONFIGS[0])
    engine = _engine(module)
    y, past, cat, real = (t.numpy() for t in dummy_inputs(module.describe_inputs(), 2, seed=6))
    x = np.concatenate([y[..., None], past], -1)
    ctx = engine.static_contexts(cat, real)
    x0, ctx0 = x.copy(), ctx.copy()
    engine.temporal(x, ctx)
    assert np.array_equal(x, x0) and np.array_equal(ctx, ctx0)
