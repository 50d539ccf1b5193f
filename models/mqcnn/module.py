"""MQ-CNN (Wen et al. 2017): dilated causal convolution encoder, global and local MLP decoders.

The encoder reads [y, past reals] per step plus the static vector broadcast over time; its last
state and the static vector feed the global MLP, which emits one context per horizon step and one
horizon-agnostic context; the local MLP (shared across steps) maps each step's contexts to Q
quantiles. Shapes: B batch, k context, h horizon, c channels, n decoder neurons, Q quantiles.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from models.config import ModelParams
from models.layers import InputDesc, ModelDims, NonCrossingQuantiles, StaticEmbedding
from models.layers import describe_inputs as _describe
from models.losses import pinball_loss

STATIC_DIM = 4  # per static variable embedding size


def mlp(d_in: int, width: int, layers: int, d_out: int) -> nn.Sequential:
    """``layers`` hidden ReLU layers of ``width`` then a linear map to ``d_out``."""
    mods: list[nn.Module] = []
    for i in range(layers):
        mods += [nn.Linear(d_in if i == 0 else width, width), nn.ReLU()]
    mods.append(nn.Linear(width, d_out))
    return nn.Sequential(*mods)


class MQCNNModule(nn.Module):
    """forward(y_past (B, k), past_real (B, k, P), static_cat (B, C), static_real (B, S))
    -> quantiles (B, h, Q), normalised, non-decreasing along Q."""

    def __init__(self, dims: ModelDims, params: ModelParams) -> None:
        super().__init__()
        c, n = params.channels, params.decoder_neurons
        self.dims, self.h, self.n = dims, dims.horizon, n
        n_static = len(dims.static_cardinalities) + dims.n_static_real
        self.static_emb = StaticEmbedding(dims.static_cardinalities, dims.n_static_real, STATIC_DIM)
        d_static = n_static * STATIC_DIM
        d_in = 1 + dims.n_past_real + d_static
        self.dilations = (1, 2, 4)
        self.convs = nn.ModuleList(
            nn.Conv1d(d_in if i == 0 else c, c, kernel_size=2, dilation=dl)
            for i, dl in enumerate(self.dilations)
        )
        self.global_mlp = mlp(c + d_static, n, params.decoder_layers, (self.h + 1) * n)
        self.local_mlp = mlp(2 * n, n, params.decoder_layers, dims.n_quantiles)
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
        b, k = y_past.shape
        static = self.static_emb(static_cat, static_real).flatten(1)  # (B, d_static)
        x = torch.cat([y_past.unsqueeze(-1), past_real, static.unsqueeze(1).expand(b, k, -1)], -1)
        x = x.transpose(1, 2)  # (B, d_in, k)
        for conv, dl in zip(self.convs, self.dilations, strict=True):
            x = F.relu(conv(F.pad(x, (dl, 0))))  # left padding keeps it causal, length k
        ctx = self.global_mlp(torch.cat([x[:, :, -1], static], -1)).view(b, self.h + 1, self.n)
        agnostic = ctx[:, -1:].expand(b, self.h, self.n)
        raw = self.local_mlp(torch.cat([ctx[:, : self.h], agnostic], -1))  # (B, h, Q)
        return self.quantiles(raw)

    def training_loss(
        self, inputs: dict[str, torch.Tensor], y_future: torch.Tensor
    ) -> torch.Tensor:
        pred = self(
            inputs["y_past"], inputs["past_real"], inputs["static_cat"], inputs["static_real"]
        )
        return pinball_loss(pred, y_future, self.dims.quantiles)
