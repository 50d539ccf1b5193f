"""Temporal Fusion Transformer (Lim et al. 2021) sized for the monitor's hot path.

Encoder variables per past step: the safety metric y, the P learned-component outputs and a
relative-time input; decoder variables per future step: the relative time only (nothing else is
known in advance). Static variables: the categories and static reals; their variable selection
feeds four static context vectors (selection, enrichment, LSTM h0 and c0).

The forward pass is split in two so the runtime can cache the static part for an episode (its
covariates do not change while taxiing): ``static_contexts`` then ``temporal``. Attention
queries are computed for the h decoder positions only; the decoder's variable selection depends
on nothing but weights; the attention output and gate maps are multiplied into one. The
optimised path (models.tft.engine, NumPy) computes every weights-only part once at load,
including the static selection folded into a category table (models.tft.static).

Shapes: B batch, k context, h horizon, T = k + h, d state size, H heads, Q quantiles.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from models.config import ModelParams
from models.layers import InputDesc, ModelDims, NonCrossingQuantiles
from models.layers import describe_inputs as _describe
from models.losses import pinball_loss
from models.tft.blocks import (
    GRN,
    CategoryEmbedding,
    GroupedGRNTail,
    LSTMLayer,
    RealEmbedding,
    RealVariableSelection,
    VariableSelection,
)
from models.tft.static import category_groups


class TFTModule(nn.Module):
    """forward(y_past (B, k), past_real (B, k, P), static_cat (B, C), static_real (B, S))
    -> quantiles (B, h, Q), normalised target units, non-decreasing along Q."""

    STATIC_SPLIT = True

    def __init__(self, dims: ModelDims, params: ModelParams) -> None:
        super().__init__()
        d, k, h, p = params.hidden_size, dims.context_length, dims.horizon, dims.n_past_real
        drop, heads = params.dropout, params.heads
        self.dims, self.k, self.h, self.d, self.heads, self.dk = dims, k, h, d, heads, d // heads
        n_static = len(dims.static_cardinalities) + dims.n_static_real
        self.static_cat_emb = CategoryEmbedding(dims.static_cardinalities, d)
        self.static_real_emb = RealEmbedding(dims.n_static_real, d)
        self.static_vsn = VariableSelection(n_static, d, drop, context=False)
        # models.tft.engine folds the static selection into a category table when there is a
        # selection GRN (> 1 variable), at least one category and one real
        self._fold_static = (
            n_static > 1 and dims.n_static_real > 0 and n_static > dims.n_static_real
        )
        groups = torch.from_numpy(category_groups(tuple(dims.static_cardinalities)))
        self.register_buffer("cat_groups", groups, persistent=False)
        # four static context GRNs (selection, enrichment, h0, c0) share their input
        self.ctx_fc2 = nn.Linear(d, 4 * d)
        self.ctx_tail = GroupedGRNTail(4, d, drop)
        # encoder variables: relative time (same for every window), y, past reals
        self.enc_vsn = RealVariableSelection(2 + p, 1, d, drop)
        self.dec_emb = RealEmbedding(1, d)
        self.register_buffer("rel_time", torch.arange(-k + 1, h + 1, dtype=torch.float32) / k)
        self.dec_vsn = VariableSelection(1, d, drop, context=False)
        self.encoder = LSTMLayer(d, d)
        self.decoder = LSTMLayer(d, d)
        self.lstm_gate = nn.Linear(d, 2 * d)
        self.lstm_norm = nn.LayerNorm(d)
        self.enrich = GRN(d, d, d, drop, context=True)
        # queries and keys per head, one value projection shared by all heads: one matmul
        self.qkv_proj = nn.Linear(d, 2 * heads * self.dk + self.dk)
        self.attn_out = nn.Linear(self.dk, d)
        self.attn_drop = nn.Dropout(drop)
        self.attn_gate = nn.Linear(d, 2 * d)
        self.attn_norm = nn.LayerNorm(d)
        self.pos_grn = GRN(d, d, d, drop, context=False)
        self.out_gate = nn.Linear(d, 2 * d)
        self.out_norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, dims.n_quantiles)
        self.quantiles = NonCrossingQuantiles(dims.n_quantiles, dims.median_index)
        # decoder position i (absolute k + i) sees positions 0..k+i: additive mask (h, T)
        allowed = torch.arange(k + h)[None, :] <= (torch.arange(h)[:, None] + k)
        self.register_buffer("mask", torch.zeros(h, k + h).masked_fill(~allowed, -1e9))

    def describe_inputs(self) -> tuple[InputDesc, ...]:
        return _describe(self.dims)

    def static_contexts(self, static_cat: torch.Tensor, static_real: torch.Tensor) -> torch.Tensor:
        """(B, C) codes, (B, S) reals -> (B, 4, d): the selection and enrichment contexts
        already through their GRNs' context layers (``enc_vsn.sel_ctx``, ``enrich.ctx``), then
        the LSTM's h0 and c0. Fixed within an episode: the runtime caches it."""
        pc, xc = self.static_cat_emb(static_cat)
        pr, xr = self.static_real_emb(static_real)
        static = self.static_vsn(torch.cat([pc, pr], 1), torch.cat([xc, xr], 1))  # (B, d)
        pre = self.ctx_fc2(static).view(-1, 4, self.d)
        ctx = self.ctx_tail(pre, static.unsqueeze(1))
        # the selection and enrichment contexts enter their GRNs through one linear map each:
        # apply it here, once per episode, instead of on every forecast
        sel = self.enc_vsn.sel_ctx(ctx[:, 0:1])
        enr = F.linear(ctx[:, 1:2], self.enrich.ctx.weight)
        return torch.cat([sel, enr, ctx[:, 2:]], 1)

    def temporal(
        self, y_past: torch.Tensor, past_real: torch.Tensor, ctx: torch.Tensor
    ) -> torch.Tensor:
        """(B, k) metric, (B, k, P) past reals, (B, 4, d) ``static_contexts`` -> (B, h, Q)."""
        b, k, h, d, heads, dk = y_past.shape[0], self.k, self.h, self.d, self.heads, self.dk
        rel = self.rel_time
        enc_x = torch.cat([y_past.unsqueeze(-1), past_real], -1)  # (B, k, 1 + P)
        enc_in = self.enc_vsn(enc_x, rel[:k].unsqueeze(-1), ctx[:, 0:1])  # (B, k, d)
        dpre, dxi = self.dec_emb(rel[k:].unsqueeze(-1))  # (h, 1, d): weights only
        dec_const = self.dec_vsn(dpre, dxi).unsqueeze(0)  # (1, h, d): weights only
        enc_out, hn, cn = self.encoder.run(self.encoder.project(enc_in), ctx[:, 2], ctx[:, 3])
        dec_xp = self.decoder.project(dec_const).expand(b, h, 4 * d)
        dec_out, _, _ = self.decoder.run(dec_xp, hn, cn)
        lstm_out = torch.cat([enc_out, dec_out], 1)  # (B, T, d)
        skip = torch.cat([enc_in, dec_const.expand(b, h, d)], 1)
        temporal = self.lstm_norm(F.glu(self.lstm_gate(lstm_out), -1) + skip)
        enriched = self.enrich.forward_projected(temporal, ctx[:, 1:2])  # (B, T, d)
        # one projection for queries (pre-scaled by 1/sqrt(dk): weights only), keys, value
        hd = heads * dk
        scale = torch.ones_like(self.qkv_proj.bias)
        scale[:hd] = 1.0 / math.sqrt(dk)
        qkv = F.linear(enriched, self.qkv_proj.weight * scale[:, None], self.qkv_proj.bias * scale)
        q = qkv[:, k:, :hd].reshape(b, h, heads, dk).transpose(1, 2)  # (B, H, h, dk)
        kk = qkv[:, :, hd : 2 * hd].reshape(b, k + h, heads, dk).permute(0, 2, 3, 1)
        # the value projection is shared by all heads: mean_H(A_H v) = mean_H(A_H) v
        a = self.attn_drop(torch.softmax(torch.matmul(q, kk) + self.mask, -1)).mean(1)
        attn = torch.matmul(a, qkv[:, :, 2 * hd :])  # (B, h, dk)
        # attn_out then attn_gate: two affine maps, one matrix (weights only)
        gw = self.attn_gate.weight @ self.attn_out.weight  # (2d, dk)
        gb = self.attn_gate.weight @ self.attn_out.bias + self.attn_gate.bias
        x = self.attn_norm(F.glu(F.linear(attn, gw, gb), -1) + enriched[:, k:])
        x = self.pos_grn(x)
        x = self.out_norm(F.glu(self.out_gate(x), -1) + temporal[:, k:])
        return self.quantiles(self.head(x))

    def forward(
        self,
        y_past: torch.Tensor,
        past_real: torch.Tensor,
        static_cat: torch.Tensor,
        static_real: torch.Tensor,
    ) -> torch.Tensor:
        return self.temporal(y_past, past_real, self.static_contexts(static_cat, static_real))

    def training_loss(
        self, inputs: dict[str, torch.Tensor], y_future: torch.Tensor
    ) -> torch.Tensor:
        """Mean pinball loss over (B, h, Q) against ``y_future`` (B, h), normalised units."""
        pred = self(
            inputs["y_past"], inputs["past_real"], inputs["static_cat"], inputs["static_real"]
        )
        return pinball_loss(pred, y_future, self.dims.quantiles)
