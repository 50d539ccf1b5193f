"""Seq2Seq's NumPy inference: models.seq2seq.module.Seq2SeqModule in eval mode, torch-free.

``forward(y_past (B, k), past_real (B, k, P), static_cat (B, C), static_real (B, S))
-> (B, h, Q)``, normalised units.
"""

from __future__ import annotations

import numpy as np

from models.config import ModelParams
from models.dims import ModelDims
from models.np_ops import NonCrossing, State, StaticEmbedding, conv1d, mlp, relu, run_mlp, take


class PlainSeq2Seq:
    def __init__(self, state: State, dims: ModelDims, params: ModelParams, dtype) -> None:
        self.dtype, self.h, self.q = np.dtype(dtype), dims.horizon, dims.n_quantiles
        self.static_emb = StaticEmbedding(state, "static_emb.", dtype)
        self.conv1 = take(state, "conv1.weight", dtype), take(state, "conv1.bias", dtype)
        self.conv2 = take(state, "conv2.weight", dtype), take(state, "conv2.bias", dtype)
        self.decoder = mlp(state, "decoder.", params.decoder_layers, dtype)
        self.quantiles = NonCrossing(dims.n_quantiles, dims.median_index, dtype)

    def __call__(self, y_past, past_real, static_cat, static_real) -> np.ndarray:
        b = y_past.shape[0]
        x = np.concatenate([y_past[..., None], past_real], -1).astype(self.dtype)
        x = x.transpose(0, 2, 1)  # (B, 1 + P, k)
        x = relu(conv1d(relu(conv1d(x, *self.conv1, 1, 1, 1)), *self.conv2, 1, 1, 1))
        static = self.static_emb(static_cat, static_real).reshape(b, -1)
        raw = run_mlp(self.decoder, np.concatenate([x.reshape(b, -1), static], -1))
        return self.quantiles(raw.reshape(b, self.h, self.q))
