"""The weights-only part of the static variable selection, for the folded inference form.

Every category's embedding row is fixed, so everything the selection network computes from one
categorical variable alone is a function of weights only: its per-variable GRN output and its
share of the selection GRN's first layer and skip (both linear in the flattened embeddings).
``static_constants`` puts those in one table; models.tft.engine gathers rows from it and runs
GRNs only for the real variables (with C categories, S reals and state d: a (C + S) d -> d
first layer plus C + S per-variable GRNs become S of each). Exactly
``VariableSelection(cat(cat_emb, real_emb))`` in eval mode, up to float rounding.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from models.tft.blocks import CategoryEmbedding, RealEmbedding, VariableSelection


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
    """The weights-only terms of the static selection (read by models.tft.engine)."""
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
