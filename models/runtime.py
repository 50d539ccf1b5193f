"""The Forecaster implementation shared by all four kinds: normalisation, eager and optimised
(TorchScript, frozen) inference, the static-context cache and DeepAR's noise.

Inference runs under ``torch.inference_mode``; the single-window path writes into preallocated
input tensors so the live loop does not allocate per tick beyond the returned array.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
from torch import nn

from models.api import ForecastSpec, Window, WindowBatch
from models.windowing import Normalizer

# DeepAR: keep B * n_samples rows per forward under this many (memory and cache friendliness).
MAX_SAMPLE_ROWS = 1 << 18
# largest |optimised - eager| accepted when the traced module is built (normalised units)
TRACE_TOL = 1e-5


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
        self._ctx_key: bytes | None = None
        self._ctx: torch.Tensor | None = None
        self.optimised = None
        if optimised:
            self.optimised = self._trace()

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
        matters (optimised == eager within ``TRACE_TOL``) and costs milliseconds.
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
            if self._split:
                ctx = self.module.static_contexts(example[2], example[3])
                traced = torch.jit.trace_module(
                    self.module,
                    {
                        "forward": example,
                        "static_contexts": (example[2], example[3]),
                        "temporal": (example[0], example[1], ctx),
                    },
                    check_trace=False,
                )
                methods = ["static_contexts", "temporal"]
                frozen = torch.jit.freeze(traced, preserved_attrs=methods)
                # its frozen-linear pass stores weights pre-transposed for a plain matmul,
                # faster here than the (out, in) linear kernel (~5 % of a TFT forecast, 0.03 s
                # to build); only the TFT: it would also move convolutions to oneDNN
                frozen = torch.jit.optimize_for_inference(frozen, other_methods=methods)
            else:
                frozen = torch.jit.freeze(torch.jit.trace(self.module, example, check_trace=False))
            err = float((frozen(*example) - self.module(*example)).abs().max())
            if not err <= TRACE_TOL:  # not an ArtifactError: a program bug, not a bad file
                raise RuntimeError(f"optimised {self.kind} differs from eager by {err:.3g}")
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
        """(h, Q) quantiles in target units for one raw window (the live hot path)."""
        one = self._one
        y, past = self._np_y, self._np_past
        np.copyto(y, window.y_past, casting="same_kind")
        np.subtract(y, self._y_mean32, out=y)
        np.divide(y, self._y_std32, out=y)
        np.copyto(past, window.past_real, casting="same_kind")
        np.subtract(past, self._past_mean_np, out=past)
        np.divide(past, self._past_std_np, out=past)
        cat, real = window.static_cat, window.static_real
        with torch.inference_mode():
            if self._split and self.optimised is not None:
                key = np.asarray(cat).tobytes() + np.asarray(real).tobytes()
                if key != self._ctx_key:  # static covariates are fixed within an episode
                    self._set_static(cat, real)
                    self._ctx = self.optimised.static_contexts(
                        one["static_cat"], one["static_real"]
                    )
                    self._ctx_key = key
                out = self.optimised.temporal(one["y_past"], one["past_real"], self._ctx)
            else:
                self._set_static(cat, real)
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
        self._ctx_key, self._ctx = None, None
