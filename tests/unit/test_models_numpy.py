"""The torch-free inference (models.<kind>.plain, models.inference) computes the torch modules'
functions: all four kinds, several feature configurations, trained-looking weights.

Tolerance: the NumPy float32 evaluation and the torch float32 one must each lie within
LAMBDA * sigma of the float64 function, sigma being the float32 rounding scale of that
computation at those inputs (tests/unit/f32_bound.py); DeepAR with the same noise, its
quantiles bounded through the worst of the window's sample paths. With their own generators
(NumPy's default_rng, torch's) DeepAR's quantiles agree to the Monte-Carlo error of N samples
(distribution-free order-statistic bounds, below).

Also here: the optimised TFT path's load-time check and what happens when it fails.
"""

import copy
import logging
import subprocess
import sys

import numpy as np
import pytest
import torch
from f32_bound import LAMBDA, assert_float32_close, float64_and_sigma, forecaster_float64_and_sigma

import models
from models import inference
from models.api import QUANTILES, FeatureSchema, ForecastSpec
from models.artifact import dims_for, load, save
from models.config import ModelParams
from models.dims import ModelDims
from models.inference import CHECK_TOL, NumpyForecaster, plain_model
from models.layers import dummy_inputs
from models.registry import build_module
from models.runtime import TorchForecaster
from models.synthetic import make_dataset
from models.tft.engine import TFTEngine
from models.windowing import Normalizer, Part, make_windows

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics
torch.set_num_threads(1)

CONFIGS = [
    # (k, h, n_past_real, cardinalities, n_static_real): the study's layout first
    (9, 3, 2, (3, 4), 2),
    (3, 1, 0, (5,), 0),
    (10, 5, 1, (), 3),
    (6, 2, 2, (2, 2, 2), 1),
]
PARAMS = {
    "tft": ModelParams(hidden_size=16, heads=2),
    "mqcnn": ModelParams(channels=8, decoder_layers=2, decoder_neurons=8),
    "seq2seq": ModelParams(channels=8, decoder_layers=2, decoder_neurons=8),
    "deepar-gru-t": ModelParams(cell="gru", hidden_size=8, rnn_layers=2, n_samples=200),
    "deepar-lstm-gauss": ModelParams(
        cell="lstm", hidden_size=8, rnn_layers=2, n_samples=200, likelihood="gaussian"
    ),
}


def _module(kind: str, cfg, noise: float = 0.1):
    k, h, p, cards, s = cfg
    torch.manual_seed(0)
    dims = ModelDims(k, h, QUANTILES, p, cards, s)
    module = build_module(kind.split("-")[0], dims, PARAMS[kind])
    with torch.no_grad():  # move every weight off its initial value (trained-looking)
        for prm in module.parameters():
            prm.add_(torch.randn_like(prm) * noise)
    return module.eval(), dims


def _state(module):
    return {k: v.numpy() for k, v in module.state_dict().items()}


@pytest.mark.parametrize("cfg", CONFIGS)
@pytest.mark.parametrize("kind", sorted(PARAMS))
def test_plain_numpy_model_is_within_float32_rounding_of_the_function(kind, cfg):
    module, dims = _module(kind, cfg)
    base = kind.split("-")[0]
    descs = module.describe_inputs(16) if base == "deepar" else module.describe_inputs()
    inputs = dummy_inputs(descs, 2, seed=1)  # DeepAR: 16 sample paths, the same noise for both
    exact, sigma = float64_and_sigma(module, *inputs, params=False)
    with torch.inference_mode():
        eager = module(*inputs).numpy()
    plain = plain_model(base, _state(module), dims, PARAMS[kind], np.float32)
    got = plain(*(x.numpy() for x in inputs))
    assert got.dtype == np.float32 and got.shape == eager.shape
    assert_float32_close(got, exact, sigma, f"NumPy {kind}")
    assert_float32_close(eager, exact, sigma, f"torch {kind}")
    assert (np.diff(got, axis=-1) >= 0).all()


@pytest.mark.parametrize("kind", ["tft", "mqcnn", "seq2seq", "deepar"])
def test_numpy_forecaster_is_within_rounding_of_the_torch_forecaster_on_raw_windows(kind):
    """The whole forecaster (z-scored inputs, model, target units) on a dataset's windows."""
    ds = make_dataset(3, 40, seed=4)
    schema = FeatureSchema.for_target("cte")
    spec = ForecastSpec(kind, "cte", 3, 3, 1.0, QUANTILES, schema)
    params = PARAMS["deepar-gru-t" if kind == "deepar" else kind]
    torch.manual_seed(0)
    module = build_module(kind, dims_for(spec), params).eval()
    norm = Normalizer.fit(ds, schema)
    batch = make_windows(ds, schema, 9, 3, Part.TEST).batch(slice(0, 3))
    fc = NumpyForecaster(_state(module), spec, norm, params, n_samples=16)
    if kind == "deepar":  # the same noise into both: draw it once, feed it to the torch module
        noise = fc._noise(3)
        fc._noise = lambda b: noise[:b]
        y, past, cat, real = fc._normalise(batch)
        got = fc.predict_batch(batch)
        ins = [torch.from_numpy(a) for a in (y, cat, real, noise)]
        exact, sigma = float64_and_sigma(module, *ins, params=False)
        exact = exact * norm.y_std + norm.y_mean  # normalised -> target units, then rounding
        sigma = sigma * norm.y_std + 4 * 2.0**-24 * np.abs(exact) / LAMBDA
    else:
        got = fc.predict_batch(batch)
        exact, sigma = forecaster_float64_and_sigma(module, norm, batch)
        tfc = TorchForecaster(module, spec, norm, params=params)
        assert_float32_close(tfc.eager_predict_batch(batch), exact, sigma, f"torch {kind}")
    assert_float32_close(got, exact, sigma, f"NumPy {kind}")


def _deepar_quantiles(module, inputs, levels) -> np.ndarray:
    module = copy.deepcopy(module)
    module.levels = torch.tensor(levels, dtype=torch.float32)  # the buffer, other levels
    with torch.no_grad():
        return module(*inputs).numpy()


def test_deepar_numpy_and_torch_generators_agree_to_the_monte_carlo_error():
    """NumPy's generator and torch's draw different standard normals; the sample q-quantile's
    rank among N draws is Binomial(N, q), so two independent estimates differ by less than the
    spread between the levels q -+ 6 sqrt(2 q (1 - q) / N) of either sample (P(fail) ~ 1e-9,
    whatever the distribution)."""
    n = 4000
    module, dims = _module("deepar-gru-t", CONFIGS[0])
    y, cat, real, _ = dummy_inputs(module.describe_inputs(n), 2, seed=2)
    plain = plain_model("deepar", _state(module), dims, PARAMS["deepar-gru-t"], np.float32)
    rng = np.random.default_rng(0)
    noise_np = rng.standard_normal((2, n, dims.horizon, 2), np.float32)
    mine = plain(y.numpy(), cat.numpy(), real.numpy(), noise_np)  # (B, h, Q)
    gen = torch.Generator().manual_seed(0)
    theirs_noise = torch.randn((2, n, dims.horizon, 2), generator=gen)
    for i, q in enumerate(QUANTILES):
        half = 6.0 * np.sqrt(2 * q * (1 - q) / n)
        lo, hi = max(0.0, q - half), min(1.0, q + half)
        band = _deepar_quantiles(module, (y, cat, real, theirs_noise), [lo, hi])
        assert (band[..., 0] <= mine[..., i]).all() and (mine[..., i] <= band[..., 1]).all(), q


# -- the optimised TFT path: its load-time check and the fallback ------------------------


def _shipped_engine_error(target: str) -> float:
    fc = models.load_default(target, optimised=False)
    plain64 = plain_model("tft", fc.state, fc.dims, fc.params, np.float64)
    y, past, cat, real = inference.example_inputs(fc.spec, 2)
    engine = TFTEngine(plain64)
    got = engine.temporal(
        np.concatenate([y[..., None], past], -1), engine.static_contexts(cat, real)
    )
    want = plain64(y, past, cat, real)
    return float(np.max(np.abs(got - want) / (1 + np.abs(want))))


@pytest.mark.parametrize("target", ["cte", "he"])
def test_the_float64_check_has_orders_of_magnitude_of_room_on_the_shipped_models(target):
    """Rule: CHECK_TOL is far above float64 rounding of a correct engine (so a good model is
    never refused, on any machine) and far below a wrong fold (next test)."""
    assert _shipped_engine_error(target) <= CHECK_TOL / 1e3


def _wrong_fold(monkeypatch, exc: Exception | None = None):
    real_init = TFTEngine._init

    def init(self, plain):
        if exc is not None:
            raise exc
        real_init(self, plain)
        self.head_b = self.head_b + 1e-6  # a folded bias off by one part in a million

    monkeypatch.setattr(TFTEngine, "_init", init)


@pytest.mark.parametrize("failure", ["wrong", "raises"])
def test_a_failed_check_runs_the_plain_path_and_says_so_in_one_line(failure, monkeypatch, caplog):
    _wrong_fold(monkeypatch, RuntimeError("boom") if failure == "raises" else None)
    with caplog.at_level(logging.WARNING, logger="models"):
        fc = models.load_default("cte")
    assert fc.path == "plain" and fc.engine is None
    assert ("differs from the plain path" if failure == "wrong" else "failed to build") in fc.note
    (record,) = [r for r in caplog.records if r.name == "models"]
    assert "\n" not in record.getMessage() and "running the plain path" in record.getMessage()
    # the model still serves, through the plain path, with its outputs
    ref = models.load_default("cte", optimised=False)
    k, p = fc.spec.context_length, len(fc.spec.schema.past_real)
    batch = make_windows(make_dataset(2, 40, seed=5), fc.spec.schema, k, fc.spec.horizon, Part.TEST)
    b = batch.batch(slice(0, 4))
    assert np.array_equal(fc.predict_batch(b), ref.predict_batch(b))
    assert fc.predict_batch(b).shape == (4, fc.spec.horizon, len(QUANTILES)) and p > 0


def test_the_fallback_line_reaches_stderr_without_any_logging_set_up(tmp_path):
    code = (
        "import models.tft.engine as e\n"
        "def bad(self, plain):\n    raise RuntimeError('boom')\n"
        "e.TFTEngine._init = bad\n"
        "import models\nfc = models.load_default('he')\nprint(fc.path)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip() == "plain"
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "running the plain path" in lines[0] and "tft_he" in lines[0]


@pytest.mark.parametrize("kind", ["mqcnn", "seq2seq", "deepar"])
def test_the_trace_check_tolerance_is_above_float32_rounding_at_the_paper_sizes(kind):
    """Rule: TRACE_TOL (models/runtime.py) exceeds twice LAMBDA sigma, relative to 1 + |out|,
    at the study's sizes with trained-looking weights: a good trace always passes."""
    from models.config import PRESETS
    from models.runtime import TRACE_TOL

    torch.manual_seed(0)
    dims = ModelDims(9, 3, QUANTILES, 2, (3, 4), 2)
    module = build_module(kind, dims, PRESETS[kind]["paper"]).eval()
    with torch.no_grad():
        for prm in module.parameters():
            prm.add_(torch.randn_like(prm) * 0.1)
    descs = module.describe_inputs(16) if kind == "deepar" else module.describe_inputs()
    exact, sigma = float64_and_sigma(module, *dummy_inputs(descs, 1, seed=1), params=False)
    assert (2 * LAMBDA * sigma / (1 + np.abs(exact))).max() <= TRACE_TOL / 4


def test_a_failed_trace_check_runs_eager_and_says_so(monkeypatch, caplog):
    def broken(*a, **k):
        raise RuntimeError("trace broke")

    monkeypatch.setattr(torch.jit, "trace", broken)
    module, dims = _module("mqcnn", CONFIGS[0])
    spec = ForecastSpec("mqcnn", "cte", 3, 3, 1.0, QUANTILES, FeatureSchema.for_target("cte"))
    norm = Normalizer.fit(make_dataset(2, 40, seed=1), spec.schema)
    with caplog.at_level(logging.WARNING, logger="models"):
        fc = TorchForecaster(module, spec, norm, params=PARAMS["mqcnn"])
    assert fc.optimised is None and "running eager" in fc.note
    assert len([r for r in caplog.records if r.name == "models"]) == 1


def test_save_of_a_numpy_forecaster_needs_no_torch_module(tmp_path):
    fc = models.load_default("he")
    back = load(save(fc, tmp_path / "he.npz"))
    assert back.meta["weights_sha256"] == fc.meta["weights_sha256"] and back.path == "optimised"
