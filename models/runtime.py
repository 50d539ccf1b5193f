"""The training side's Forecaster: a torch module plus normalisation, for training, the study
and evaluation (the monitor runs models.inference.NumpyForecaster, without torch).

The optimised path is TorchScript (traced, frozen) for MQ-CNN, Seq2Seq and DeepAR, and the NumPy
forecaster (models.inference: the TFT engine, checked against the plain NumPy path in float64)
for the TFT, whose static contexts are computed once per episode. A traced module is checked
against eager mode when it is built, within ``TRACE_TOL`` relative to 1 + |eager|: four times
the float32 rounding bound of these models at the study's sizes or more (tests/unit/
test_models_numpy.py checks that margin), a thousandth of what a wrongly traced graph moves.
If the check fails the forecaster runs eager and says so in one line (logger ``models``):
never a refused model, never a wrong graph.

Inference runs under ``torch.inference_mode``; the single-window path writes into preallocated
input tensors so the live loop does not allocate per tick beyond the returned array.
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
import torch
from torch import nn

from models.api import ForecastSpec, Window, WindowBatch
from models.inference import MAX_SAMPLE_ROWS, NumpyForecaster
from models.threads import set_threads  # noqa: F401 - torch's pool too, once torch is loaded
from models.windowing import Normalizer

log = logging.getLogger("models")
# |traced - eager| allowed when a TorchScript module is built, relative to 1 + |eager|
TRACE_TOL = 1e-3


class TorchForecaster:
    """A trained module plus everything needed to turn raw windows into quantiles.

    ``predict(window)`` -> (h, Q) and ``predict_batch(batch)`` -> (B, h, Q), target units,
    non-decreasing along Q. ``optimised=True`` traces and freezes the module (TorchScript);
    ``eager_predict_batch`` always runs the plain module (for tests and debugging).
    ``n_samples`` / ``seed`` apply to DeepAR only: sample paths per window and noise seed.
    """

    def __init__(
        self,
        module: nn.Module,
        spec: ForecastSpec,
        normalizer: Normalizer,
        *,
        optimised: bool = True,
        n_samples: int | None = None,
        seed: int = 0,
        meta: dict | None = None,
        params=None,
    ) -> None:
        self.module = module.eval()
        self.params = params  # models.config.ModelParams the module was built with
        self.spec = spec
        self.normalizer = normalizer
        self.meta = dict(meta or {})
        self.kind = spec.kind
        self._stochastic = spec.kind == "deepar"
        self.n_samples = int(n_samples or getattr(module, "n_samples", 0) or 0)
        self._gen = torch.Generator().manual_seed(seed)
        self._seed = seed
        self._names = tuple(d.name for d in module.describe_inputs())
        self._split = bool(getattr(type(module), "STATIC_SPLIT", False))
        n = normalizer
        self._y_mean, self._y_std = float(n.y_mean), float(n.y_std)
        self._past_mean = torch.tensor(n.past_mean, dtype=torch.float32)
        self._past_std = torch.tensor(n.past_std, dtype=torch.float32)
        self._static_mean = torch.tensor(n.static_mean, dtype=torch.float32)
        self._static_std = torch.tensor(n.static_std, dtype=torch.float32)
        k, p = spec.context_length, len(spec.schema.past_real)
        c, s = len(spec.schema.static_cat), len(spec.schema.static_real)
        self._one = {
            "y_past": torch.zeros(1, k),
            "past_real": torch.zeros(1, k, p),
            "static_cat": torch.zeros(1, c, dtype=torch.int64),
            "static_real": torch.zeros(1, s),
        }
        # numpy views sharing the tensors' memory: the hot path normalises in numpy (about 1 us
        # an op where a torch op costs 3 to 5 us) and the tensors see the result for free
        self._np_y = self._one["y_past"].numpy()[0]
        self._np_past = self._one["past_real"].numpy()[0]
        self._np_cat = self._one["static_cat"].numpy()[0]
        self._np_sreal = self._one["static_real"].numpy()[0]
        self._y_mean32, self._y_std32 = np.float32(self._y_mean), np.float32(self._y_std)
        self._past_mean_np, self._past_std_np = self._past_mean.numpy(), self._past_std.numpy()
        self._static_mean_np = self._static_mean.numpy()
        self._static_std_np = self._static_std.numpy()
        self.optimised = None  # TorchScript module (not the TFT)
        self.engine = None  # models.tft.engine.TFTEngine (the TFT)
        self._numpy: NumpyForecaster | None = None  # the TFT's optimised path
        self.note: str | None = None  # why an optimised path is not used
        if optimised and self._split:
            if params is None:  # the TFT's sizes are on the module
                from models.config import ModelParams

                params = self.params = ModelParams(hidden_size=module.d, heads=module.heads)
            self._numpy = NumpyForecaster(
                self.state, spec, normalizer, params, meta=meta, name=f"{spec.kind} {spec.target}"
            )
            self.engine, self.note = self._numpy.engine, self._numpy.note
        elif optimised:
            self.optimised = self._trace()

    @property
    def state(self) -> dict[str, np.ndarray]:
        """The module's weights and buffers as NumPy arrays, by state-dict name (what
        models.artifact saves; a snapshot, not a view)."""
        return {k: v.detach().cpu().numpy().copy() for k, v in self.module.state_dict().items()}

    # -- inputs -------------------------------------------------------------------------
    def _normalise(self, batch: WindowBatch) -> dict[str, torch.Tensor]:
        y = (torch.as_tensor(np.asarray(batch.y_past, np.float32)) - self._y_mean) / self._y_std
        past = torch.as_tensor(np.asarray(batch.past_real, np.float32))
        sreal = torch.as_tensor(np.asarray(batch.static_real, np.float32))
        return {
            "y_past": y,
            "past_real": (past - self._past_mean) / self._past_std,
            "static_cat": torch.as_tensor(np.asarray(batch.static_cat, np.int64)),
            "static_real": (sreal - self._static_mean) / self._static_std,
        }

    def _noise(self, b: int) -> torch.Tensor:
        return torch.randn((b, self.n_samples, self.spec.horizon, 2), generator=self._gen)

    def reseed(self, seed: int | None = None) -> None:
        """Restart DeepAR's noise stream (identical forecasts for identical call sequences)."""
        self._gen.manual_seed(self._seed if seed is None else seed)

    def _args(self, inputs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, ...]:
        if self._stochastic:
            inputs = {**inputs, "noise": self._noise(inputs["y_past"].shape[0])}
        return tuple(inputs[name] for name in self._names)

    def _trace(self):
        """Trace and freeze the module; the result is checked against eager mode once.

        ``check_trace`` (torch's own check) re-traces every method and compares graphs: about
        90 % of a ~2 s load. One comparison of outputs on the example inputs is the check that
        matters (traced == eager within ``TRACE_TOL``, relative to 1 + |eager|) and costs
        milliseconds. On a failure: eager mode, and one line saying so.
        """
        from models.layers import dummy_inputs

        descs = self.module.describe_inputs()
        if self._stochastic:
            descs = self.module.describe_inputs(self.n_samples)
        example = dummy_inputs(descs, 2)
        with torch.inference_mode(), warnings.catch_warnings():
            # shape checks inside nn.RNN are constant for fixed feature sizes; not a problem
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            warnings.simplefilter("ignore", DeprecationWarning)  # trace: still the right tool here
            try:
                frozen = torch.jit.freeze(torch.jit.trace(self.module, example, check_trace=False))
                want = self.module(*example)
                err = float(((frozen(*example) - want).abs() / (1.0 + want.abs())).max())
            except Exception as exc:  # noqa: BLE001 - any failure to trace: run eager
                err, frozen = exc, None
        if frozen is None or not err <= TRACE_TOL:
            what = f"differs from eager by {err:.3g}" if frozen else f"failed ({err})"
            self.note = f"optimised {self.kind} {what}; running eager"
            log.warning("%s", self.note)
            return None
        return frozen

    # -- outputs ------------------------------------------------------------------------
    def _denormalise(self, out: torch.Tensor) -> np.ndarray:
        return (out * self._y_std + self._y_mean).numpy()

    def _run(self, fn, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
        if not self._stochastic:
            return fn(*self._args(inputs))
        b = inputs["y_past"].shape[0]
        chunk = max(1, MAX_SAMPLE_ROWS // max(1, self.n_samples))
        outs = []
        for i in range(0, b, chunk):
            part = {k: v[i : i + chunk] for k, v in inputs.items()}
            outs.append(fn(*self._args(part)))
        return torch.cat(outs, 0)

    def predict_batch(self, batch: WindowBatch, chunk: int = 4096) -> np.ndarray:
        """(B, h, Q) quantiles in target units for a batch of raw windows."""
        if self._numpy is not None:
            return self._numpy.predict_batch(batch, chunk)
        fn = self.optimised if self.optimised is not None else self.module
        with torch.inference_mode():
            inputs = self._normalise(batch)
            b = inputs["y_past"].shape[0]
            outs = [
                self._run(fn, {k: v[i : i + chunk] for k, v in inputs.items()})
                for i in range(0, b, chunk)
            ]
            return self._denormalise(torch.cat(outs, 0))

    def eager_predict_batch(self, batch: WindowBatch) -> np.ndarray:
        """Same as ``predict_batch`` through the plain (untraced) module."""
        with torch.inference_mode():
            return self._denormalise(self._run(self.module, self._normalise(batch)))

    def predict(self, window: Window) -> np.ndarray:
        """(h, Q) quantiles in target units for one raw window."""
        if self._numpy is not None:
            return self._numpy.predict(window)
        one = self._one
        y, past = self._np_y, self._np_past
        np.copyto(y, window.y_past, casting="same_kind")
        np.subtract(y, self._y_mean32, out=y)
        np.divide(y, self._y_std32, out=y)
        np.copyto(past, window.past_real, casting="same_kind")
        np.subtract(past, self._past_mean_np, out=past)
        np.divide(past, self._past_std_np, out=past)
        with torch.inference_mode():
            self._set_static(window.static_cat, window.static_real)
            fn = self.optimised if self.optimised is not None else self.module
            out = fn(*self._args(one))
        return out.numpy()[0] * self._y_std32 + self._y_mean32

    def _set_static(self, cat, real) -> None:
        np.copyto(self._np_cat, cat, casting="unsafe")
        sreal = self._np_sreal
        np.copyto(sreal, real, casting="same_kind")
        np.subtract(sreal, self._static_mean_np, out=sreal)
        np.divide(sreal, self._static_std_np, out=sreal)

    def clear_cache(self) -> None:
        """Forget the cached static contexts (the next predict recomputes them)."""
        if self._numpy is not None:
            self._numpy.clear_cache()
