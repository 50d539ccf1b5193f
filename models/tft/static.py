"""The weights-only part of the static variable selection, for the folded inference form.

Every category's embedding row is fixed, so everything the selection network computes from one
categorical variable alone is a function of weights only: its per-variable GRN output and its
share of the selection GRN's first layer and skip (both linear in the flattened embeddings).
``static_constants`` puts those in one table; models.tft.engine gathers rows from it and runs
GRNs only for the real variables (with C categories, S reals and state d: a (C + S) d -> d
first layer plus C + S per-variable GRNs become S of each). Exactly the plain
``VariableSelection(cat(cat_emb, real_emb))`` (models.tft.plain), up to float rounding.
NumPy only (the parts come from models.tft.plain).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from models.np_ops import elu, glu, layer_norm


def category_groups(cardinalities: tuple[int, ...]) -> np.ndarray:
    """(N,) int64: the variable index of each row of the shared category table."""
    groups = [np.full(c, v, np.int64) for v, c in enumerate(cardinalities)]
    return np.concatenate(groups) if groups else np.zeros(1, np.int64)


def _category_table(vsn, cat_emb, groups: np.ndarray) -> np.ndarray:
    """(N, d + V + d): per table row, its selection first-layer term, skip term, GRN output."""
    d, sel, tail = cat_emb.d, vsn.select, vsn.var_grn
    n_vars = sel.skip.weight.shape[0]
    pre, xi = cat_emb.table[:, :d], cat_emb.table[:, d:]  # (N, d)
    w2 = sel.fc2.weight.reshape(d, n_vars, d).transpose(1, 2, 0)[groups]  # (N, d_in, d_out)
    wsk = sel.skip.weight.reshape(n_vars, n_vars, d).transpose(1, 2, 0)[groups]  # (N, d_in, V)
    x = np.einsum("ri,rio->ro", elu(pre), tail.fc1.weight[groups]) + tail.fc1.bias[groups]
    x = np.einsum("ri,rio->ro", x, tail.gate.weight[groups]) + tail.gate.bias[groups]
    out = layer_norm(glu(x) + xi) * tail.gamma[groups] + tail.beta[groups]
    return np.concatenate(
        [np.einsum("ri,rio->ro", xi, w2), np.einsum("ri,rio->ro", xi, wsk), out], 1
    )


class StaticConstants(NamedTuple):
    """Weights-only terms of the folded static selection (N table rows, S reals, V variables)."""

    table: np.ndarray  # (N, d + V + d): per row its first-layer term, skip term, GRN output
    a2: np.ndarray  # (S, d): the reals' first-layer terms
    c2: np.ndarray  # (d,): first-layer bias terms
    ask: np.ndarray  # (S, V): the reals' skip terms
    csk: np.ndarray  # (V,): skip bias terms


def static_constants(vsn, cat_emb, real_emb, groups: np.ndarray, n_cat: int) -> StaticConstants:
    """The weights-only terms of the static selection (read by models.tft.engine)."""
    d, sel = cat_emb.d, vsn.select
    n_vars = sel.skip.weight.shape[0]
    table = _category_table(vsn, cat_emb, groups)
    w2 = sel.fc2.weight.reshape(d, n_vars, d)[:, n_cat:]  # (d_out, S, d_in)
    wsk = sel.skip.weight.reshape(n_vars, n_vars, d)[:, n_cat:]  # (V, S, d_in)
    w_xi, b_xi = real_emb.w[1], real_emb.b[1]
    a2 = np.einsum("vi,ovi->vo", w_xi, w2)
    c2 = np.einsum("vi,ovi->o", b_xi, w2) + sel.fc2.bias
    ask = np.einsum("vi,wvi->vw", w_xi, wsk)
    csk = np.einsum("vi,wvi->w", b_xi, wsk) + sel.skip.bias
    return StaticConstants(table, a2, c2, ask, csk)
