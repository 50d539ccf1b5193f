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
                )
                return torch.jit.freeze(traced, preserved_attrs=["static_contexts", "temporal"])
            return torch.jit.freeze(torch.jit.trace(self.module, example))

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
        with torch.inference_mode():
            one["y_past"][0].copy_(torch.from_numpy(np.asarray(window.y_past, np.float32)))
            one["y_past"].sub_(self._y_mean).div_(self._y_std)
            one["past_real"][0].copy_(torch.from_numpy(np.asarray(window.past_real, np.float32)))
            one["past_real"].sub_(self._past_mean).div_(self._past_std)
            cat = np.asarray(window.static_cat, np.int64)
            real = np.asarray(window.static_real, np.float32)
            if self._split and self.optimised is not None:
                key = cat.tobytes() + real.tobytes()
                if key != self._ctx_key:  # static covariates are fixed within an episode
                    one["static_cat"][0].copy_(torch.from_numpy(cat))
                    one["static_real"][0].copy_(torch.from_numpy(real))
                    one["static_real"].sub_(self._static_mean).div_(self._static_std)
                    self._ctx = self.optimised.static_contexts(
                        one["static_cat"], one["static_real"]
                    )
                    self._ctx_key = key
                out = self.optimised.temporal(one["y_past"], one["past_real"], self._ctx)
            else:
                one["static_cat"][0].copy_(torch.from_numpy(cat))
                one["static_real"][0].copy_(torch.from_numpy(real))
                one["static_real"].sub_(self._static_mean).div_(self._static_std)
                fn = self.optimised if self.optimised is not None else self.module
                out = fn(*self._args(one))
            return self._denormalise(out[0])

    def clear_cache(self) -> None:
        """Forget the cached static contexts (the next predict recomputes them)."""
        self._ctx_key, self._ctx = None, None
