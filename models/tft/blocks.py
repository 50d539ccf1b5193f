"""TFT building blocks: grouped linear maps, gated residual networks, variable selection.

Every variable's embedding is affine in its raw value (a real) or a table row (a category), and
the first GRN layer is linear too, so each variable enters as two vectors: ``xi`` (its
embedding, the residual path) and ``pre`` (the first GRN layer's pre-activation). Composing the
two linear maps into one is an exact reparametrisation of Lim et al.'s "embed, then GRN" that
halves the per-variable work on the hot path. All per-variable GRNs of a selection network run
as one grouped GRN (weights (G, in, out)), never as a Python loop over variables.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn


class GroupedLinear(nn.Module):
    """G independent linear maps: (..., G, i) -> (..., G, o) in one batched matmul."""

    def __init__(self, groups: int, d_in: int, d_out: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(d_in)
        self.weight = nn.Parameter(torch.empty(groups, d_in, d_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.zeros(groups, d_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # baddbmm over a (G, N, i) view: einsum's equation handling costs more than the
        # arithmetic at batch size 1 (about 50 vs 40 us for 4 x (160 -> 320) here)
        g, i = self.weight.shape[0], self.weight.shape[1]
        y = torch.baddbmm(self.bias.unsqueeze(1), x.reshape(-1, g, i).transpose(0, 1), self.weight)
        return y.transpose(0, 1).reshape(x.shape[:-1] + (self.weight.shape[2],))


class GRN(nn.Module):
    """Gated residual network: LayerNorm(skip(a) + GLU(W1 ELU(W2 a + W3 c))).

    ``forward(a (..., i), context (..., d) or None) -> (..., o)``; the context must broadcast
    against ``a``'s leading axes after projection.
    """

    def __init__(self, d_in: int, d_hidden: int, d_out: int, dropout: float, context: bool) -> None:
        super().__init__()
        self.fc2 = nn.Linear(d_in, d_hidden)
        self.ctx = nn.Linear(d_hidden, d_hidden, bias=False) if context else None
        self.fc1 = nn.Linear(d_hidden, d_hidden)
        self.drop = nn.Dropout(dropout)
        self.gate = nn.Linear(d_hidden, 2 * d_out)
        self.skip = nn.Linear(d_in, d_out) if d_in != d_out else None
        self.norm = nn.LayerNorm(d_out)

    def forward(self, a: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        x = self.fc2(a)
        if self.ctx is not None and context is not None:
            x = x + self.ctx(context)
        return self._tail(a, x)

    def forward_projected(self, a: torch.Tensor, ctx_proj: torch.Tensor) -> torch.Tensor:
        """``forward(a, c)`` given ``ctx_proj = self.ctx(c)`` (cached per episode)."""
        return self._tail(a, self.fc2(a) + ctx_proj)

    def _tail(self, a: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        x = self.fc1(F.elu(x))
        x = F.glu(self.gate(self.drop(x)), dim=-1)
        skip = a if self.skip is None else self.skip(a)
        return self.norm(x + skip)


class GroupedGRNTail(nn.Module):
    """The rest of G GRNs after their first layer: (pre, skip) (..., G, d) -> (..., G, d).

    out = LayerNorm_g(skip + GLU(W1 ELU(pre))), one affine LayerNorm per group.
    """

    def __init__(self, groups: int, d: int, dropout: float) -> None:
        super().__init__()
        self.fc1 = GroupedLinear(groups, d, d)
        self.gate = GroupedLinear(groups, d, 2 * d)
        self.drop = nn.Dropout(dropout)
        self.gamma = nn.Parameter(torch.ones(groups, d))
        self.beta = nn.Parameter(torch.zeros(groups, d))
        self.d = d

    def forward(self, pre: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = F.glu(self.gate(self.drop(self.fc1(F.elu(pre)))), dim=-1)
        return F.layer_norm(x + skip, (self.d,)) * self.gamma + self.beta


class RealEmbedding(nn.Module):
    """V real scalars (..., V) -> (pre, xi), each (..., V, d): affine per variable."""

    def __init__(self, n_vars: int, d: int) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.randn(2, n_vars, d) * 0.3)
        self.b = nn.Parameter(torch.zeros(2, n_vars, d))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = x.unsqueeze(-1)
        return x * self.w[0] + self.b[0], x * self.w[1] + self.b[1]


class CategoryEmbedding(nn.Module):
    """C category codes (..., C) -> (pre, xi), each (..., C, d): one table, per-variable offsets."""

    def __init__(self, cardinalities: tuple[int, ...], d: int) -> None:
        super().__init__()
        offsets = torch.tensor([0, *cardinalities[:-1]], dtype=torch.int64).cumsum(0)
        self.register_buffer("offsets", offsets[: len(cardinalities)])
        self.table = nn.Embedding(max(1, sum(cardinalities)), 2 * d)
        self.d = d

    def forward(self, codes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        e = self.table(codes + self.offsets)
        return e[..., : self.d], e[..., self.d :]


class VariableSelection(nn.Module):
    """Softmax-weighted sum of per-variable GRN outputs; weights from a context-aware GRN over
    the flattened embeddings.

    ``forward(pre (..., V, d), xi (..., V, d), context (..., d) or None) -> (..., d)``.
    """

    def __init__(self, n_vars: int, d: int, dropout: float, context: bool) -> None:
        super().__init__()
        self.select = GRN(n_vars * d, d, n_vars, dropout, context) if n_vars > 1 else None
        self.var_grn = GroupedGRNTail(n_vars, d, dropout)

    def forward(
        self, pre: torch.Tensor, xi: torch.Tensor, context: torch.Tensor | None = None
    ) -> torch.Tensor:
        processed = self.var_grn(pre, xi)
        if self.select is None:
            return processed.squeeze(-2)
        w = torch.softmax(self.select(xi.flatten(-2), context), dim=-1)
        return (processed * w.unsqueeze(-1)).sum(-2)


class FoldedSelection(NamedTuple):
    """Weights-only terms of ``RealVariableSelection`` (V variables, T steps, state d)."""

    a_sel: torch.Tensor  # (V, d): each variable's share of the selection GRN's first layer
    a_skip: torch.Tensor  # (V, V): ... and of its skip
    const_out: torch.Tensor  # (n_const, T, d): the constant variables' GRN outputs
    const_sel: torch.Tensor  # (T, d): first-layer terms of the constants, biases included
    const_skip: torch.Tensor  # (T, V): skip terms of the constants, biases included


class RealVariableSelection(nn.Module):
    """Variable selection over V real scalars whose first ``n_const`` variables are the same for
    every window (e.g. relative time, shape (T, n_const)), written in folded form.

    The selection GRN reads the flattened embeddings xi = x w + b (V * d values), but its first
    layer and skip are linear, so they equal x @ (w W) + (b W + c): a (V -> d) map computed from
    weights only (models.tft.engine computes it once at load). The constant variables'
    per-variable GRN outputs depend on weights only as well and fold the same way. Exactly the
    function of ``VariableSelection(RealEmbedding(x))``, with (V - n_const) per-variable GRNs
    and a V-wide first layer on the hot path instead of a V * d-wide one.

    ``forward(x (B, T, V - n_const), const (T, n_const), ctx_proj (B, 1, d)) -> (B, T, d)``
    where ``ctx_proj = sel_ctx(context)``.
    """

    def __init__(self, n_vars: int, n_const: int, d: int, dropout: float) -> None:
        super().__init__()
        self.n_vars, self.n_const, self.d = n_vars, n_const, d
        self.emb = RealEmbedding(n_vars, d)
        self.var_grn = GroupedGRNTail(n_vars, d, dropout)
        self.sel_fc2 = GroupedLinear(n_vars, d, d)  # rows of the (V*d, d) first layer
        self.sel_ctx = nn.Linear(d, d, bias=False)
        self.sel_fc1 = nn.Linear(d, d)
        self.sel_drop = nn.Dropout(dropout)
        self.sel_gate = nn.Linear(d, 2 * n_vars)
        self.sel_skip = GroupedLinear(n_vars, d, n_vars)
        self.sel_norm = nn.LayerNorm(n_vars)

    def folded_constants(self, const: torch.Tensor) -> FoldedSelection:
        """The weights-only terms for constant inputs ``const`` (T, n_const) (models.tft.engine
        computes them once at load)."""
        nc = self.n_const
        w_pre, w_xi = self.emb.w[0], self.emb.w[1]  # (V, d)
        b_pre, b_xi = self.emb.b[0], self.emb.b[1]
        a_sel = torch.einsum("vi,vio->vo", w_xi, self.sel_fc2.weight)  # (V, d)
        c_sel = torch.einsum("vi,vio->o", b_xi, self.sel_fc2.weight) + self.sel_fc2.bias.sum(0)
        a_skip = torch.einsum("vi,vio->vo", w_xi, self.sel_skip.weight)  # (V, V)
        c_skip = torch.einsum("vi,vio->o", b_xi, self.sel_skip.weight) + self.sel_skip.bias.sum(0)
        cx = const.t().unsqueeze(-1)  # (nc, T, 1)
        const_out = self._grn_tail(
            torch.addcmul(b_pre[:nc, None], cx, w_pre[:nc, None]),
            torch.addcmul(b_xi[:nc, None], cx, w_xi[:nc, None]),
            0,
            nc,
        )  # (nc, T, d)
        const_sel = const @ a_sel[:nc] + c_sel  # (T, d)
        const_skip = const @ a_skip[:nc] + c_skip  # (T, V)
        return FoldedSelection(a_sel, a_skip, const_out, const_sel, const_skip)

    def forward(self, x: torch.Tensor, const: torch.Tensor, ctx_proj: torch.Tensor) -> torch.Tensor:
        """``ctx_proj`` (B, 1, d) is ``self.sel_ctx(context)``, cached per episode by the caller.

        The data variables' GRNs run variables-first, (V - n_const, B T, d), so each grouped
        layer is one ``baddbmm`` with no layout copies.
        """
        nc, d = self.n_const, self.d
        w_pre, w_xi = self.emb.w[0], self.emb.w[1]  # (V, d)
        b_pre, b_xi = self.emb.b[0], self.emb.b[1]
        a_sel, a_skip, const_out, const_sel, const_skip = self.folded_constants(const)
        # data-dependent terms
        b, n_t = x.shape[0], x.shape[1]
        xg = x.reshape(b * n_t, self.n_vars - nc).t().unsqueeze(-1)  # (V - nc, B T, 1)
        var_out = self._grn_tail(
            torch.addcmul(b_pre[nc:, None], xg, w_pre[nc:, None]),
            torch.addcmul(b_xi[nc:, None], xg, w_xi[nc:, None]),
            nc,
            self.n_vars,
        )  # (V - nc, B T, d)
        s = x @ a_sel[nc:] + const_sel + ctx_proj
        s = self.sel_gate(self.sel_drop(self.sel_fc1(F.elu(s))))
        w = torch.softmax(self.sel_norm(F.glu(s, -1) + x @ a_skip[nc:] + const_skip), -1)
        wd = w[..., nc:].reshape(b * n_t, self.n_vars - nc).t().unsqueeze(-1)  # (V - nc, B T, 1)
        out = (var_out * wd).sum(0).view(b, n_t, d)
        return out + (const_out.transpose(0, 1) * w[..., :nc].unsqueeze(-1)).sum(-2)

    def _grn_tail(self, pre: torch.Tensor, skip: torch.Tensor, g0: int, g1: int) -> torch.Tensor:
        """``var_grn`` restricted to groups g0..g1-1, variables-first: (G, N, d) -> (G, N, d)."""
        t = self.var_grn
        x = torch.baddbmm(t.fc1.bias[g0:g1, None], F.elu(pre), t.fc1.weight[g0:g1])
        x = torch.baddbmm(t.gate.bias[g0:g1, None], t.drop(x), t.gate.weight[g0:g1])
        x = F.layer_norm(F.glu(x, -1) + skip, (t.d,))
        return torch.addcmul(t.beta[g0:g1, None], x, t.gamma[g0:g1, None])


class LSTMLayer(nn.Module):
    """One LSTM layer unrolled over a short sequence (k + h <= a few dozen steps).

    Standard LSTM maths with the cell candidate written as g = 2 sigmoid(z_g) - 1 (= tanh(z_g/2),
    the same function family as tanh(z_g) up to a factor 2 in the learned weights), so one
    sigmoid covers all four gates: each step is one addmm, one sigmoid and four pointwise ops.
    The input projection of all steps is one matmul before the loop (a constant when the inputs
    are, as for the decoder). At batch size 1 this is about twice as fast as the library kernel,
    whose per-call set-up dominates on 3 to 9 steps.
    ``run(xp (B, T, 4d), h0 (B, d), c0 (B, d)) -> (out (B, T, d), h (B, d), c (B, d))``.
    """

    def __init__(self, d_in: int, d: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(d)
        self.w_ih = nn.Parameter(torch.empty(d_in, 4 * d).uniform_(-bound, bound))
        self.w_hh = nn.Parameter(torch.empty(d, 4 * d).uniform_(-bound, bound))
        bias = torch.zeros(4 * d)
        bias[d : 2 * d] = 1.0  # forget-gate bias 1: remember by default
        self.bias = nn.Parameter(bias)

    def project(self, x: torch.Tensor) -> torch.Tensor:
        """Input projection (..., T, d_in) -> (..., T, 4d); gate order i, f, g, o."""
        return x @ self.w_ih + self.bias

    def run(
        self, xp: torch.Tensor, h: torch.Tensor, c: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Recurrence over projected inputs ``xp`` (B, T, 4d)."""
        outs = []
        for x_t in xp.unbind(1):
            i, f, g, o = torch.sigmoid(torch.addmm(x_t, h, self.w_hh)).chunk(4, 1)
            # c = f c + i (2 g - 1)
            c = torch.addcmul(torch.addcmul(-i, i, g, value=2.0), f, c)
            h = o * torch.tanh(c)
            outs.append(h)
        return torch.stack(outs, 1), h, c
