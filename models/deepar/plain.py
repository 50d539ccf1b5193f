"""DeepAR's NumPy inference: models.deepar.module.DeepARModule in eval mode, torch-free.

``forward(y_past (B, k), static_cat (B, C), static_real (B, S), noise (B, N, h, 2))
-> (B, h, Q)``: N ancestral sample paths per window from the standard-normal ``noise`` (the
runtime draws it from a seeded NumPy generator), quantiles read off the samples by linear
interpolation (numpy.quantile's default, torch.quantile's too). Given the same noise, the
same function as the torch module; with their own generators the two agree to the Monte-Carlo
error of N samples (tests/unit/test_models_numpy.py).
"""

from __future__ import annotations

import numpy as np

from models.config import ModelParams
from models.dims import ModelDims
from models.np_ops import RNN, Linear, State, StaticEmbedding, softplus

MIN_NU = 2.5  # as models.deepar.module
MIN_SIGMA = 1e-3


class PlainDeepAR:
    def __init__(self, state: State, dims: ModelDims, params: ModelParams, dtype) -> None:
        self.dtype, self.h = np.dtype(dtype), dims.horizon
        self.student_t = params.likelihood == "student_t"
        self.static_emb = StaticEmbedding(state, "static_emb.", dtype)
        self.rnn = RNN(state, "rnn.", params.rnn_layers, params.cell == "lstm", dtype)
        self.proj = Linear(state, "proj.", dtype)
        self.levels = np.asarray(state["levels"], np.float64)  # the quantile levels

    def _params(self, out: np.ndarray):
        raw = self.proj(out)
        return raw[..., 0], softplus(raw[..., 1]) + MIN_SIGMA, softplus(raw[..., 2]) + MIN_NU

    def _inputs(self, y: np.ndarray, static: np.ndarray) -> np.ndarray:
        t = y.shape[1]
        s = np.broadcast_to(static[:, None], (static.shape[0], t, static.shape[1]))
        return np.concatenate([y[..., None], s], -1).astype(self.dtype)

    def __call__(self, y_past, static_cat, static_real, noise) -> np.ndarray:
        b, n = y_past.shape[0], noise.shape[1]
        static = self.static_emb(static_cat, static_real).reshape(b, -1)
        out, state = self.rnn(self._inputs(y_past, static))
        mu, sigma, nu = self._params(out[:, -1])
        if self.rnn.lstm:  # one batch of B * N paths: each window's state N times
            state = (np.repeat(state[0], n, 1), np.repeat(state[1], n, 1))
        else:
            state = np.repeat(state, n, 1)
        static_n = np.repeat(static, n, 0)
        mu, sigma, nu = (np.repeat(p, n, 0) for p in (mu, sigma, nu))
        z = noise.reshape(b * n, self.h, 2).astype(self.dtype)
        paths = np.empty((b * n, self.h), self.dtype)
        for i in range(self.h):
            eps = z[:, i, 0]
            if self.student_t:
                c = 2.0 / (9.0 * nu)
                chi = nu * np.maximum(1.0 - c + z[:, i, 1] * np.sqrt(c), 0.05) ** 3
                eps = eps * np.sqrt(nu / chi)
            y = mu + sigma * eps
            paths[:, i] = y
            if i + 1 < self.h:
                out, state = self.rnn(self._inputs(y[:, None], static_n), state)
                mu, sigma, nu = self._params(out[:, -1])
        q = np.quantile(paths.reshape(b, n, self.h), self.levels, axis=1)  # (Q, B, h)
        return np.ascontiguousarray(q.transpose(1, 2, 0), dtype=self.dtype)
