"""The forecaster the monitor runs: all four kinds in NumPy, from an artifact's weights, no torch.

``NumpyForecaster(state, spec, normalizer, params)`` turns raw windows into quantiles:
z-score the inputs, run the kind's plain NumPy model (models.<kind>.plain) or, for the TFT, the
optimised engine (models.tft.engine) with its static contexts cached per episode, and map the
outputs back to target units.

The TFT's optimised path is checked against the plain path when it is built, in float64 on
example inputs: there rounding is ~1e-15 of the outputs (measured; float64 is 2^29 times finer
than float32), while a fold that is wrong moves them by far more than ``CHECK_TOL``, on every
machine alike. If the check fails, or building the engine raises, the forecaster runs the plain
path and says so in one line (logger ``models``, on stderr when nothing else is configured):
never a refused model, never a wrong engine. ``path`` says which runs; ``note`` why.

DeepAR draws its noise from a seeded NumPy generator (``numpy.random.default_rng(seed)``);
``reseed`` restarts it, so identical call sequences give identical forecasts.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import numpy as np

from models.api import ForecastSpec, Window, WindowBatch
from models.config import ModelParams
from models.dims import ModelDims
from models.windowing import Normalizer

log = logging.getLogger("models")

# |optimised - plain| allowed in float64, relative to 1 + |plain| (normalised units): float64
# rounding of these networks is ~1e-15 of that; any mistake in the folded weights is >> 1e-9.
CHECK_TOL = 1e-9
# DeepAR: keep B * n_samples rows per forward under this many (memory and cache friendliness).
MAX_SAMPLE_ROWS = 1 << 18

PLAIN = {
    "tft": "models.tft.plain:PlainTFT",
    "mqcnn": "models.mqcnn.plain:PlainMQCNN",
    "seq2seq": "models.seq2seq.plain:PlainSeq2Seq",
    "deepar": "models.deepar.plain:PlainDeepAR",
}


def dims_for(spec: ForecastSpec) -> ModelDims:
    s = spec.schema
    return ModelDims(
        spec.context_length,
        spec.horizon,
        tuple(spec.quantiles),
        len(s.past_real),
        tuple(s.static_cat_cardinality),
        len(s.static_real),
    )


def plain_model(kind: str, state: Mapping[str, np.ndarray], dims: ModelDims, params, dtype):
    """The kind's plain NumPy model on ``state`` in ``dtype``."""
    import importlib

    mod, cls = PLAIN[kind].split(":")
    return getattr(importlib.import_module(mod), cls)(state, dims, params, dtype)


def example_inputs(spec: ForecastSpec, batch: int, seed: int = 0):
    """Normalised-looking inputs (standard normal reals, codes within their cardinalities)."""
    rng = np.random.default_rng(seed)
    k, s = spec.context_length, spec.schema
    y = rng.standard_normal((batch, k))
    past = rng.standard_normal((batch, k, len(s.past_real)))
    cat = np.stack(
        [rng.integers(0, c, batch) for c in s.static_cat_cardinality], -1
    ) if s.static_cat_cardinality else np.zeros((batch, 0), np.int64)  # fmt: skip
    real = rng.standard_normal((batch, len(s.static_real)))
    return y, past, cat.astype(np.int64), real


class NumpyForecaster:
    """A trained model's weights plus everything needed to turn raw windows into quantiles.

    ``predict(window)`` -> (h, Q) and ``predict_batch(batch)`` -> (B, h, Q), target units,
    float32, non-decreasing along Q. ``plain_predict_batch`` always runs the plain path.
    ``n_samples`` / ``seed`` apply to DeepAR only: sample paths per window and noise seed.
    ``state`` (the weights by state-dict name) is what models.artifact saves.
    """

    def __init__(
        self,
        state: Mapping[str, np.ndarray],
        spec: ForecastSpec,
        normalizer: Normalizer,
        params: ModelParams,
        *,
        optimised: bool = True,
        n_samples: int | None = None,
        seed: int = 0,
        meta: dict | None = None,
        name: str = "model",
    ) -> None:
        self.state = dict(state)
        self.spec, self.kind, self.params = spec, spec.kind, params
        self.normalizer = normalizer
        self.meta = dict(meta or {})
        self.name = name
        self.dims = dims_for(spec)
        self._stochastic = spec.kind == "deepar"
        self.n_samples = int(n_samples or params.n_samples) if self._stochastic else 0
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self.plain = plain_model(spec.kind, state, self.dims, params, np.float32)
        n = normalizer
        f32 = np.float32
        self._y_mean, self._y_std = f32(n.y_mean), f32(n.y_std)
        self._past_mean = np.asarray(n.past_mean, f32)
        self._past_std = np.asarray(n.past_std, f32)
        self._static_mean = np.asarray(n.static_mean, f32)
        self._static_std = np.asarray(n.static_std, f32)
        k, p = spec.context_length, len(spec.schema.past_real)
        # the TFT's engine reads one (1, k, 1 + P) array: y, then the past reals
        self._np_x = np.zeros((1, k, 1 + p), f32)
        self._x_mean = np.array([n.y_mean, *n.past_mean], f32)
        self._x_std = np.array([n.y_std, *n.past_std], f32)
        self._cat = np.zeros((1, len(spec.schema.static_cat)), np.int64)
        self._sreal = np.zeros((1, len(spec.schema.static_real)), f32)
        self._ctx_key: bytes | None = None
        self._ctx: np.ndarray | None = None  # cached static contexts (the TFT)
        self.engine = None  # models.tft.engine.TFTEngine, float32 (the TFT, optimised)
        self.path, self.note = "plain", None
        if optimised:
            self.use_optimised()

    # -- the optimised path and its check -------------------------------------------------
    def use_optimised(self) -> None:
        """Build and check the optimised path (the TFT's engine; the other kinds have none):
        on success it runs from now on, else the plain path stays and ``note`` says why (also
        logged, one line)."""
        if self.kind != "tft" or self.engine is not None:
            return
        self.engine, self.note = self._build_engine()
        self.path = "optimised" if self.engine is not None else "plain"
        self.clear_cache()
        if self.note:
            log.warning("%s: %s", self.name, self.note)

    def _build_engine(self):
        """(float32 engine, None) if the float64 engine equals the float64 plain path on
        example inputs within CHECK_TOL, else (None, why)."""
        from models.tft.engine import TFTEngine

        try:
            plain64 = plain_model("tft", self.state, self.dims, self.params, np.float64)
            engine64 = TFTEngine(plain64)
            y, past, cat, real = example_inputs(self.spec, 2)
            want = plain64(y, past, cat, real)
            got = engine64.temporal(
                np.concatenate([y[..., None], past], -1), engine64.static_contexts(cat, real)
            )
            err = float(np.max(np.abs(got - want) / (1.0 + np.abs(want))))
        except Exception as exc:  # noqa: BLE001 - any failure to build: run the plain path
            return (
                None,
                f"optimised TFT path failed to build ({type(exc).__name__}: {exc}); running the plain path",
            )
        if not err <= CHECK_TOL:
            return None, (
                f"optimised TFT path differs from the plain path by {err:.3g} in float64 "
                f"(> {CHECK_TOL:g}); running the plain path"
            )
        return engine64.cast(np.float32), None

    # -- inputs -------------------------------------------------------------------------
    def _normalise(self, batch: WindowBatch):
        f32 = np.float32
        y = (np.asarray(batch.y_past, f32) - self._y_mean) / self._y_std
        past = (np.asarray(batch.past_real, f32) - self._past_mean) / self._past_std
        real = (np.asarray(batch.static_real, f32) - self._static_mean) / self._static_std
        return y, past, np.asarray(batch.static_cat, np.int64), real

    def reseed(self, seed: int | None = None) -> None:
        """Restart DeepAR's noise stream (identical forecasts for identical call sequences)."""
        self._rng = np.random.default_rng(self._seed if seed is None else seed)

    def _noise(self, b: int) -> np.ndarray:
        return self._rng.standard_normal((b, self.n_samples, self.spec.horizon, 2), np.float32)

    def _run_plain(self, y, past, cat, real) -> np.ndarray:
        if not self._stochastic:
            return self.plain(y, past, cat, real)
        step = max(1, MAX_SAMPLE_ROWS // max(1, self.n_samples))
        outs = [
            self.plain(y[i : i + step], cat[i : i + step], real[i : i + step], self._noise(len(y[i : i + step])))
            for i in range(0, len(y), step)
        ]  # fmt: skip
        return np.concatenate(outs, 0)

    def _run(self, y, past, cat, real) -> np.ndarray:
        if self.engine is None:
            return self._run_plain(y, past, cat, real)
        ctx = self.engine.static_contexts(cat, real)
        return self.engine.temporal(np.concatenate([y[..., None], past], -1), ctx)

    # -- outputs ------------------------------------------------------------------------
    def predict_batch(self, batch: WindowBatch, chunk: int = 4096) -> np.ndarray:
        """(B, h, Q) quantiles in target units for a batch of raw windows."""
        y, past, cat, real = self._normalise(batch)
        outs = [
            self._run(y[i : i + chunk], past[i : i + chunk], cat[i : i + chunk], real[i : i + chunk])
            for i in range(0, len(y), chunk)
        ]  # fmt: skip
        out = np.concatenate(outs, 0) if outs else np.zeros((0, *self.out_shape), np.float32)
        return out * self._y_std + self._y_mean

    def plain_predict_batch(self, batch: WindowBatch) -> np.ndarray:
        """``predict_batch`` through the plain path (for tests and debugging)."""
        return self._run_plain(*self._normalise(batch)) * self._y_std + self._y_mean

    @property
    def out_shape(self) -> tuple[int, int]:
        return self.spec.horizon, len(self.spec.quantiles)

    def predict(self, window: Window) -> np.ndarray:
        """(h, Q) quantiles in target units for one raw window (the live hot path)."""
        if self.engine is not None:
            return self._predict_engine(window)
        batch = WindowBatch(
            np.asarray(window.y_past)[None],
            np.asarray(window.past_real)[None],
            np.asarray(window.static_cat)[None],
            np.asarray(window.static_real)[None],
        )
        return self.predict_batch(batch)[0]

    def _predict_engine(self, window: Window) -> np.ndarray:
        """The TFT: static contexts cached per episode (its covariates do not change while
        taxiing), the temporal part through the engine, no allocation beyond the result's."""
        x = self._np_x
        np.copyto(x[0, :, 0], window.y_past, casting="same_kind")
        np.copyto(x[0, :, 1:], window.past_real, casting="same_kind")
        np.subtract(x, self._x_mean, out=x)
        np.divide(x, self._x_std, out=x)
        cat, real = window.static_cat, window.static_real
        key = np.asarray(cat).tobytes() + np.asarray(real).tobytes()
        if key != self._ctx_key:
            np.copyto(self._cat[0], cat, casting="unsafe")
            sreal = self._sreal[0]
            np.copyto(sreal, real, casting="same_kind")
            np.subtract(sreal, self._static_mean, out=sreal)
            np.divide(sreal, self._static_std, out=sreal)
            self._ctx = self.engine.static_contexts(self._cat, self._sreal)
            self._ctx_key = key
        out = self.engine.temporal(x, self._ctx)[0]
        out *= self._y_std
        out += self._y_mean
        return out

    def clear_cache(self) -> None:
        """Forget the cached static contexts (the next predict recomputes them)."""
        self._ctx_key, self._ctx = None, None
