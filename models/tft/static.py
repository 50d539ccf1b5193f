"""The static variable selection in folded form for inference (eval mode).

Every category's embedding row is fixed, so everything the selection network computes from one
categorical variable alone is a function of weights only: its per-variable GRN output and its
share of the selection GRN's first layer and skip (both linear in the flattened embeddings).
``static_selection`` gathers those from one precomputed table (a constant once TorchScript
freezes the module) and runs GRNs only for the real variables; with C categories, S reals and
state d, the hot work drops from a (C + S) d -> d first layer plus C + S per-variable GRNs to
S of each. Exactly ``VariableSelection(cat(cat_emb, real_emb))`` up to float rounding; not used
in training, where dropout sits inside the per-variable GRNs.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from models.tft.blocks import CategoryEmbedding, RealEmbedding, VariableSelection, grouped_tail


def category_groups(cardinalities: tuple[int, ...]) -> torch.Tensor:
    """(N,) int64: the variable index of each row of the shared category table."""
    groups = [torch.full((c,), v, dtype=torch.int64) for v, c in enumerate(cardinalities)]
    return torch.cat(groups) if groups else torch.zeros(1, dtype=torch.int64)


def _category_table(
    vsn: VariableSelection, cat_emb: CategoryEmbedding, groups: torch.Tensor
) -> torch.Tensor:
    """(N, d + V + d): per table row, its selection first-layer term, skip term, GRN output."""
    d, sel, tail = cat_emb.d, vsn.select, vsn.var_grn
    n_vars = sel.skip.weight.shape[0]
    pre, xi = cat_emb.table.weight[:, :d], cat_emb.table.weight[:, d:]  # (N, d)
    w2 = sel.fc2.weight.view(d, n_vars, d).permute(1, 2, 0)[groups]  # (N, d_in, d_out)
    wsk = sel.skip.weight.view(n_vars, n_vars, d).permute(1, 2, 0)[groups]  # (N, d_in, V)
    x = torch.einsum("ri,rio->ro", F.elu(pre), tail.fc1.weight[groups]) + tail.fc1.bias[groups]
    x = torch.einsum("ri,rio->ro", x, tail.gate.weight[groups]) + tail.gate.bias[groups]
    out = F.layer_norm(F.glu(x, -1) + xi, (d,)) * tail.gamma[groups] + tail.beta[groups]
    return torch.cat(
        [torch.einsum("ri,rio->ro", xi, w2), torch.einsum("ri,rio->ro", xi, wsk), out], 1
    )


class StaticConstants(NamedTuple):
    """Weights-only terms of the folded static selection (N table rows, S reals, V variables)."""

    table: torch.Tensor  # (N, d + V + d): per row its first-layer term, skip term, GRN output
    a2: torch.Tensor  # (S, d): the reals' first-layer terms
    c2: torch.Tensor  # (d,): first-layer bias terms
    ask: torch.Tensor  # (S, V): the reals' skip terms
    csk: torch.Tensor  # (V,): skip bias terms


def static_constants(
    vsn: VariableSelection,
    cat_emb: CategoryEmbedding,
    real_emb: RealEmbedding,
    groups: torch.Tensor,
    n_cat: int,
) -> StaticConstants:
    """The weights-only part of ``static_selection`` (models.tft.engine reads it too)."""
    d, sel = cat_emb.d, vsn.select
    n_vars = sel.skip.weight.shape[0]
    table = _category_table(vsn, cat_emb, groups)
    w2 = sel.fc2.weight.view(d, n_vars, d)[:, n_cat:]  # (d_out, S, d_in)
    wsk = sel.skip.weight.view(n_vars, n_vars, d)[:, n_cat:]  # (V, S, d_in)
    w_xi, b_xi = real_emb.w[1], real_emb.b[1]
    a2 = torch.einsum("vi,ovi->vo", w_xi, w2)
    c2 = torch.einsum("vi,ovi->o", b_xi, w2) + sel.fc2.bias
    ask = torch.einsum("vi,wvi->vw", w_xi, wsk)
    csk = torch.einsum("vi,wvi->w", b_xi, wsk) + sel.skip.bias
    return StaticConstants(table, a2, c2, ask, csk)


def static_selection(
    vsn: VariableSelection,
    cat_emb: CategoryEmbedding,
    real_emb: RealEmbedding,
    groups: torch.Tensor,
    codes: torch.Tensor,
    reals: torch.Tensor,
    n_cat: int,
) -> torch.Tensor:
    """codes (B, C) int64, reals (B, S) -> (B, d), the selected static embedding.

    ``n_cat`` = C as a Python int (not ``codes.shape[1]``: a traced input size would keep the
    weights-only slices below out of TorchScript's constant folding)."""
    d, sel = cat_emb.d, vsn.select
    n_vars = sel.skip.weight.shape[0]
    table, a2, c2, ask, csk = static_constants(vsn, cat_emb, real_emb, groups, n_cat)
    w_pre, w_xi, b_pre, b_xi = real_emb.w[0], real_emb.w[1], real_emb.b[0], real_emb.b[1]
    e = F.embedding(codes + cat_emb.offsets, table)  # (B, C, d + V + d)
    s = e[..., :d].sum(1) + reals @ a2 + c2  # (B, d): the selection GRN's first layer
    s = sel.gate(sel.drop(sel.fc1(F.elu(s))))
    w = torch.softmax(
        sel.norm(F.glu(s, -1) + e[..., d : d + n_vars].sum(1) + reals @ ask + csk), -1
    )
    xg = reals.t().unsqueeze(-1)  # (S, B, 1), variables first
    real_out = grouped_tail(
        vsn.var_grn,
        torch.addcmul(b_pre[:, None], xg, w_pre[:, None]),
        torch.addcmul(b_xi[:, None], xg, w_xi[:, None]),
        n_cat,
        n_vars,
    )  # (S, B, d)
    out = (e[..., d + n_vars :] * w[:, :n_cat, None]).sum(1)
    return out + (real_out * w[:, n_cat:].t().unsqueeze(-1)).sum(0)
