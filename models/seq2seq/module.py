"""Seq2Seq forecaster: CNN encoder over the context, MLP decoder to all h x Q quantiles at once.

Shapes: B batch, k context, h horizon, c channels, n decoder neurons, Q quantiles.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from models.config import ModelParams
from models.layers import InputDesc, ModelDims, NonCrossingQuantiles, StaticEmbedding
from models.layers import describe_inputs as _describe
from models.losses import pinball_loss
from models.mqcnn.module import STATIC_DIM, mlp


class Seq2SeqModule(nn.Module):
    """forward(y_past (B, k), past_real (B, k, P), static_cat (B, C), static_real (B, S))
    -> quantiles (B, h, Q), normalised, non-decreasing along Q."""

    def __init__(self, dims: ModelDims, params: ModelParams) -> None:
        super().__init__()
        c, k = params.channels, dims.context_length
        self.dims, self.h, self.q = dims, dims.horizon, dims.n_quantiles
        n_static = len(dims.static_cardinalities) + dims.n_static_real
        self.static_emb = StaticEmbedding(dims.static_cardinalities, dims.n_static_real, STATIC_DIM)
        self.conv1 = nn.Conv1d(1 + dims.n_past_real, c, kernel_size=3, padding=1)
        self.conv2 = nn.Conv1d(c, c, kernel_size=3, padding=1)
        d_enc = c * k + n_static * STATIC_DIM
        self.decoder = mlp(d_enc, params.decoder_neurons, params.decoder_layers, self.h * self.q)
        self.quantiles = NonCrossingQuantiles(dims.n_quantiles, dims.median_index)

    def describe_inputs(self) -> tuple[InputDesc, ...]:
        return _describe(self.dims)

    def forward(
        self,
        y_past: torch.Tensor,
        past_real: torch.Tensor,
        static_cat: torch.Tensor,
        static_real: torch.Tensor,
    ) -> torch.Tensor:
        b = y_past.shape[0]
        x = torch.cat([y_past.unsqueeze(-1), past_real], -1).transpose(1, 2)  # (B, 1+P, k)
        x = F.relu(self.conv2(F.relu(self.conv1(x))))  # (B, c, k)
        static = self.static_emb(static_cat, static_real).flatten(1)
        raw = self.decoder(torch.cat([x.flatten(1), static], -1)).view(b, self.h, self.q)
        return self.quantiles(raw)

    def training_loss(
        self, inputs: dict[str, torch.Tensor], y_future: torch.Tensor
    ) -> torch.Tensor:
        pred = self(
            inputs["y_past"], inputs["past_real"], inputs["static_cat"], inputs["static_real"]
        )
        return pinball_loss(pred, y_future, self.dims.quantiles)
