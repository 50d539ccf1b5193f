"""Shape contracts of the four modules over several feature configurations, and the quantile
ordering they promise."""

import pytest
import torch
from f32_bound import assert_float32_close, float64_and_sigma

from models.api import QUANTILES
from models.config import PRESETS
from models.layers import ModelDims, NonCrossingQuantiles, dummy_inputs
from models.registry import build_module

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics

torch.set_num_threads(1)

KINDS = ("tft", "mqcnn", "seq2seq", "deepar")
CONFIGS = [
    # (k, h, n_past_real, cardinalities, n_static_real)
    (9, 3, 2, (3, 4), 2),
    (3, 1, 0, (5,), 0),
    (10, 5, 1, (), 3),
    (6, 2, 2, (2, 2, 2), 1),
]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("cfg", CONFIGS)
def test_module_output_is_batch_by_horizon_by_quantiles_and_never_crosses(kind, cfg):
    k, h, p, cards, s = cfg
    dims = ModelDims(k, h, QUANTILES, p, cards, s)
    module = build_module(kind, dims, PRESETS[kind]["tiny"]).eval()
    descs = module.describe_inputs()
    for batch_size in (1, 4):
        inputs = dummy_inputs(descs, batch_size, seed=batch_size)
        for d, t in zip(descs, inputs, strict=True):
            assert t.dtype == d.dtype
            assert t.shape[0] == batch_size
        with torch.no_grad():
            out = module(*inputs)
        assert out.shape == (batch_size, h, len(QUANTILES))
        assert torch.isfinite(out).all()
        assert (out.diff(dim=-1) >= 0).all()


@pytest.mark.parametrize("kind", ("tft", "mqcnn", "seq2seq"))
def test_direct_models_declare_the_shared_four_inputs(kind):
    dims = ModelDims(9, 3, QUANTILES, 2, (3, 4), 2)
    module = build_module(kind, dims, PRESETS[kind]["tiny"])
    names = [d.name for d in module.describe_inputs()]
    assert names == ["y_past", "past_real", "static_cat", "static_real"]


def test_deepar_sees_target_and_static_only():
    dims = ModelDims(9, 3, QUANTILES, 2, (3, 4), 2)
    module = build_module("deepar", dims, PRESETS["deepar"]["tiny"])
    names = [d.name for d in module.describe_inputs()]
    assert "past_real" not in names
    assert names[:3] == ["y_past", "static_cat", "static_real"]


def test_non_crossing_head_orders_arbitrary_raw_outputs():
    head = NonCrossingQuantiles(7, 3)
    raw = torch.randn(50, 3, 7) * 30
    out = head(raw)
    assert (out.diff(dim=-1) >= 0).all()
    assert (head(torch.zeros(1, 1, 7)).diff(dim=-1) > 0).all()  # distinct levels by default
    assert torch.equal(out[..., 3], raw[..., 3])  # the median is free


def test_tft_static_split_equals_full_forward():
    dims = ModelDims(9, 3, QUANTILES, 2, (3, 4), 2)
    module = build_module("tft", dims, PRESETS["tft"]["tiny"]).eval()
    x = dummy_inputs(module.describe_inputs(), 3)
    with torch.no_grad():
        ctx = module.static_contexts(x[2], x[3])
        assert ctx.shape == (3, 4, PRESETS["tft"]["tiny"].hidden_size)
        split = module.temporal(x[0], x[1], ctx).numpy()
        full = module(*x).numpy()
    # the same operations, twice: each evaluation within LAMBDA sigma of the float64 function
    # (MKL may round a product differently with the operands' memory alignment)
    _, sigma = float64_and_sigma(module, *x, params=False)
    assert_float32_close(split, full, sigma, "static split", implementations=2)
