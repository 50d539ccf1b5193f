"""MQ-CNN's NumPy inference: models.mqcnn.module.MQCNNModule in eval mode, torch-free.

``forward(y_past (B, k), past_real (B, k, P), static_cat (B, C), static_real (B, S))
-> (B, h, Q)``, normalised units.
"""

from __future__ import annotations

import numpy as np

from models.config import ModelParams
from models.dims import ModelDims
from models.np_ops import NonCrossing, State, StaticEmbedding, conv1d, mlp, relu, run_mlp, take

DILATIONS = (1, 2, 4)  # as MQCNNModule


class PlainMQCNN:
    def __init__(self, state: State, dims: ModelDims, params: ModelParams, dtype) -> None:
        self.dtype, self.h, self.n = np.dtype(dtype), dims.horizon, params.decoder_neurons
        self.static_emb = StaticEmbedding(state, "static_emb.", dtype)
        self.convs = [
            (take(state, f"convs.{i}.weight", dtype), take(state, f"convs.{i}.bias", dtype))
            for i in range(len(DILATIONS))
        ]
        self.global_mlp = mlp(state, "global_mlp.", params.decoder_layers, dtype)
        self.local_mlp = mlp(state, "local_mlp.", params.decoder_layers, dtype)
        self.quantiles = NonCrossing(dims.n_quantiles, dims.median_index, dtype)

    def __call__(self, y_past, past_real, static_cat, static_real) -> np.ndarray:
        b, k = y_past.shape
        static = self.static_emb(static_cat, static_real).reshape(b, -1)
        x = np.concatenate(
            [
                y_past[..., None],
                past_real,
                np.broadcast_to(static[:, None], (b, k, static.shape[1])),
            ],
            -1,
        ).astype(self.dtype)
        x = x.transpose(0, 2, 1)  # (B, d_in, k)
        for (w, bias), dl in zip(self.convs, DILATIONS, strict=True):
            x = relu(conv1d(x, w, bias, dl, 0, dl))  # left padding: causal, length k
        ctx = run_mlp(self.global_mlp, np.concatenate([x[:, :, -1], static], -1))
        ctx = ctx.reshape(b, self.h + 1, self.n)
        agnostic = np.broadcast_to(ctx[:, -1:], (b, self.h, self.n))
        raw = run_mlp(self.local_mlp, np.concatenate([ctx[:, : self.h], agnostic], -1))
        return self.quantiles(raw)
