"""The TFT's plain NumPy inference: models.tft.module.TFTModule in eval mode, layer for layer,
on the weights of its state dict (torch-free). The runtime's reference path and fallback; the
optimised path (models.tft.engine) is built from it and checked against it at load.

Attribute names follow the torch module (``enc_vsn.sel_fc2.weight`` etc.) so the engine reads
the same weights under the same names. Shapes: B batch, k context, h horizon, T = k + h,
d state, V variables, Q quantiles.
"""

from __future__ import annotations

import numpy as np

from models.config import ModelParams
from models.dims import ModelDims
from models.np_ops import (
    LayerNorm,
    Linear,
    NonCrossing,
    State,
    elu,
    glu,
    layer_norm,
    sigmoid,
    softmax,
    take,
)


class GroupedLinear:
    """G independent maps, weight (G, in, out), bias (G, out): (..., G, in) -> (..., G, out)."""

    def __init__(self, state: State, prefix: str, dtype) -> None:
        self.weight = take(state, prefix + "weight", dtype)
        self.bias = take(state, prefix + "bias", dtype)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        # (..., G, in) -> (G, ..., in) @ (G, in, out) -> back
        xg = np.moveaxis(x, -2, 0)
        y = np.matmul(xg.reshape(xg.shape[0], -1, xg.shape[-1]), self.weight)
        y = y.reshape(xg.shape[:-1] + (self.weight.shape[2],))
        return np.moveaxis(y, 0, -2) + self.bias


class GRN:
    """LayerNorm(skip(a) + GLU(gate(fc1(ELU(fc2 a + ctx c)))))."""

    def __init__(self, state: State, prefix: str, dtype, context: bool) -> None:
        self.fc2 = Linear(state, prefix + "fc2.", dtype)
        self.ctx = Linear(state, prefix + "ctx.", dtype, bias=False) if context else None
        self.fc1 = Linear(state, prefix + "fc1.", dtype)
        self.gate = Linear(state, prefix + "gate.", dtype)
        self.skip = (
            Linear(state, prefix + "skip.", dtype) if prefix + "skip.weight" in state else None
        )
        self.norm = LayerNorm(state, prefix + "norm.", dtype)

    def __call__(self, a: np.ndarray, context: np.ndarray | None = None) -> np.ndarray:
        x = self.fc2(a)
        if self.ctx is not None and context is not None:
            x = x + self.ctx(context)
        return self._tail(a, x)

    def forward_projected(self, a: np.ndarray, ctx_proj: np.ndarray) -> np.ndarray:
        return self._tail(a, self.fc2(a) + ctx_proj)

    def _tail(self, a: np.ndarray, x: np.ndarray) -> np.ndarray:
        x = glu(self.gate(self.fc1(elu(x))))
        skip = a if self.skip is None else self.skip(a)
        return self.norm(x + skip)


class GroupedGRNTail:
    """(pre, skip) (..., G, d) -> LayerNorm_g(skip + GLU(gate(fc1(ELU(pre))))) * gamma + beta."""

    def __init__(self, state: State, prefix: str, dtype) -> None:
        self.fc1 = GroupedLinear(state, prefix + "fc1.", dtype)
        self.gate = GroupedLinear(state, prefix + "gate.", dtype)
        self.gamma = take(state, prefix + "gamma", dtype)
        self.beta = take(state, prefix + "beta", dtype)
        self.d = self.gamma.shape[-1]

    def __call__(self, pre: np.ndarray, skip: np.ndarray) -> np.ndarray:
        x = glu(self.gate(self.fc1(elu(pre))))
        return layer_norm(x + skip) * self.gamma + self.beta


class RealEmbedding:
    """V reals (..., V) -> (pre, xi), each (..., V, d)."""

    def __init__(self, state: State, prefix: str, dtype) -> None:
        self.w = take(state, prefix + "w", dtype)  # (2, V, d)
        self.b = take(state, prefix + "b", dtype)

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = x[..., None]
        return x * self.w[0] + self.b[0], x * self.w[1] + self.b[1]


class CategoryEmbedding:
    """C codes (..., C) -> (pre, xi), each (..., C, d): one table, per-variable offsets."""

    def __init__(self, state: State, prefix: str, dtype, d: int) -> None:
        self.offsets = np.asarray(state[prefix + "offsets"], np.int64)
        self.table = take(state, prefix + "table.weight", dtype)  # (N, 2d)
        self.d = d

    def __call__(self, codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e = self.table[np.asarray(codes, np.int64) + self.offsets]
        return e[..., : self.d], e[..., self.d :]


class VariableSelection:
    """Softmax-weighted sum of per-variable GRN outputs: (pre, xi) (..., V, d) -> (..., d)."""

    def __init__(self, state: State, prefix: str, dtype, n_vars: int) -> None:
        self.select = GRN(state, prefix + "select.", dtype, False) if n_vars > 1 else None
        self.var_grn = GroupedGRNTail(state, prefix + "var_grn.", dtype)

    def __call__(self, pre: np.ndarray, xi: np.ndarray) -> np.ndarray:
        processed = self.var_grn(pre, xi)
        if self.select is None:
            return processed[..., 0, :]
        w = softmax(self.select(xi.reshape(xi.shape[:-2] + (-1,))))
        return np.sum(processed * w[..., None], axis=-2)


class RealVariableSelection:
    """models.tft.blocks.RealVariableSelection (folded form, first ``n_const`` variables the
    same for every window): ``(x (B, T, V - nc), const (T, nc), ctx_proj (B, 1, d)) -> (B, T, d)``."""

    def __init__(self, state: State, prefix: str, dtype, n_vars: int, n_const: int) -> None:
        self.n_vars, self.n_const = n_vars, n_const
        self.emb = RealEmbedding(state, prefix + "emb.", dtype)
        self.d = self.emb.w.shape[-1]
        self.var_grn = GroupedGRNTail(state, prefix + "var_grn.", dtype)
        self.sel_fc2 = GroupedLinear(state, prefix + "sel_fc2.", dtype)
        self.sel_ctx = Linear(state, prefix + "sel_ctx.", dtype, bias=False)
        self.sel_fc1 = Linear(state, prefix + "sel_fc1.", dtype)
        self.sel_gate = Linear(state, prefix + "sel_gate.", dtype)
        self.sel_skip = GroupedLinear(state, prefix + "sel_skip.", dtype)
        self.sel_norm = LayerNorm(state, prefix + "sel_norm.", dtype)

    def folded_constants(self, const: np.ndarray):
        """(a_sel (V, d), a_skip (V, V), const_out (nc, T, d), const_sel (T, d), const_skip
        (T, V)): the weights-only terms for the constant inputs ``const`` (T, nc)."""
        nc = self.n_const
        w_pre, w_xi = self.emb.w[0], self.emb.w[1]
        b_pre, b_xi = self.emb.b[0], self.emb.b[1]
        fc2, skip = self.sel_fc2, self.sel_skip
        a_sel = np.einsum("vi,vio->vo", w_xi, fc2.weight)
        c_sel = np.einsum("vi,vio->o", b_xi, fc2.weight) + fc2.bias.sum(0)
        a_skip = np.einsum("vi,vio->vo", w_xi, skip.weight)
        c_skip = np.einsum("vi,vio->o", b_xi, skip.weight) + skip.bias.sum(0)
        cx = const.T[..., None]  # (nc, T, 1)
        const_out = self._grn_tail(
            b_pre[:nc, None] + cx * w_pre[:nc, None], b_xi[:nc, None] + cx * w_xi[:nc, None], 0, nc
        )
        const_sel = const @ a_sel[:nc] + c_sel
        const_skip = const @ a_skip[:nc] + c_skip
        return a_sel, a_skip, const_out, const_sel, const_skip

    def __call__(self, x: np.ndarray, const: np.ndarray, ctx_proj: np.ndarray) -> np.ndarray:
        nc, d, nv = self.n_const, self.d, self.n_vars
        w_pre, w_xi = self.emb.w[0], self.emb.w[1]
        b_pre, b_xi = self.emb.b[0], self.emb.b[1]
        a_sel, a_skip, const_out, const_sel, const_skip = self.folded_constants(const)
        b, n_t = x.shape[0], x.shape[1]
        xg = x.reshape(b * n_t, nv - nc).T[..., None]  # (V - nc, B T, 1)
        var_out = self._grn_tail(
            b_pre[nc:, None] + xg * w_pre[nc:, None], b_xi[nc:, None] + xg * w_xi[nc:, None], nc, nv
        )
        s = x @ a_sel[nc:] + const_sel + ctx_proj
        s = self.sel_gate(self.sel_fc1(elu(s)))
        w = softmax(self.sel_norm(glu(s) + x @ a_skip[nc:] + const_skip))
        wd = w[..., nc:].reshape(b * n_t, nv - nc).T[..., None]
        out = np.sum(var_out * wd, axis=0).reshape(b, n_t, d)
        return out + np.sum(const_out.transpose(1, 0, 2) * w[..., :nc, None], axis=-2)

    def _grn_tail(self, pre: np.ndarray, skip: np.ndarray, g0: int, g1: int) -> np.ndarray:
        t = self.var_grn
        x = elu(pre) @ t.fc1.weight[g0:g1] + t.fc1.bias[g0:g1, None]
        x = x @ t.gate.weight[g0:g1] + t.gate.bias[g0:g1, None]
        x = layer_norm(glu(x) + skip)
        return t.beta[g0:g1, None] + x * t.gamma[g0:g1, None]


class LSTMLayer:
    """models.tft.blocks.LSTMLayer (gates i, f, g, o; g = 2 sigmoid(z) - 1)."""

    def __init__(self, state: State, prefix: str, dtype) -> None:
        self.w_ih = take(state, prefix + "w_ih", dtype)  # (d_in, 4d)
        self.w_hh = take(state, prefix + "w_hh", dtype)
        self.bias = take(state, prefix + "bias", dtype)

    def project(self, x: np.ndarray) -> np.ndarray:
        return x @ self.w_ih + self.bias

    def run(self, xp: np.ndarray, h: np.ndarray, c: np.ndarray):
        outs = []
        for t in range(xp.shape[1]):
            i, f, g, o = np.split(sigmoid(xp[:, t] + h @ self.w_hh), 4, axis=1)
            c = f * c + i * (2.0 * g - 1.0)
            h = o * np.tanh(c)
            outs.append(h)
        return np.stack(outs, 1), h, c


class PlainTFT:
    """``forward(y_past (B, k), past_real (B, k, P), static_cat (B, C), static_real (B, S))
    -> (B, h, Q)``, normalised units; ``static_contexts`` and ``temporal`` as the module's."""

    def __init__(self, state: State, dims: ModelDims, params: ModelParams, dtype) -> None:
        d, k, h = params.hidden_size, dims.context_length, dims.horizon
        self.dims, self.dtype = dims, np.dtype(dtype)
        self.k, self.h, self.d, self.heads, self.dk = k, h, d, params.heads, d // params.heads
        n_static = len(dims.static_cardinalities) + dims.n_static_real
        self.n_static = n_static
        self._fold_static = (
            n_static > 1 and dims.n_static_real > 0 and n_static > dims.n_static_real
        )
        self.static_cat_emb = CategoryEmbedding(state, "static_cat_emb.", dtype, d)
        self.static_real_emb = RealEmbedding(state, "static_real_emb.", dtype)
        self.static_vsn = VariableSelection(state, "static_vsn.", dtype, n_static)
        self.ctx_fc2 = Linear(state, "ctx_fc2.", dtype)
        self.ctx_tail = GroupedGRNTail(state, "ctx_tail.", dtype)
        self.enc_vsn = RealVariableSelection(state, "enc_vsn.", dtype, 2 + dims.n_past_real, 1)
        self.dec_emb = RealEmbedding(state, "dec_emb.", dtype)
        self.dec_vsn = VariableSelection(state, "dec_vsn.", dtype, 1)
        self.rel_time = take(state, "rel_time", dtype)  # (T,): (-k + 1 .. h) / k
        self.encoder = LSTMLayer(state, "encoder.", dtype)
        self.decoder = LSTMLayer(state, "decoder.", dtype)
        self.lstm_gate = Linear(state, "lstm_gate.", dtype)
        self.lstm_norm = LayerNorm(state, "lstm_norm.", dtype)
        self.enrich = GRN(state, "enrich.", dtype, context=True)
        self.qkv_proj = Linear(state, "qkv_proj.", dtype)
        self.attn_out = Linear(state, "attn_out.", dtype)
        self.attn_gate = Linear(state, "attn_gate.", dtype)
        self.attn_norm = LayerNorm(state, "attn_norm.", dtype)
        self.pos_grn = GRN(state, "pos_grn.", dtype, context=False)
        self.out_gate = Linear(state, "out_gate.", dtype)
        self.out_norm = LayerNorm(state, "out_norm.", dtype)
        self.head = Linear(state, "head.", dtype)
        self.quantiles = NonCrossing(dims.n_quantiles, dims.median_index, dtype)
        self.mask = take(state, "mask", dtype)  # (h, T): -1e9 where position > k + i
        self.cat_groups = np.concatenate(
            [np.full(c, v, np.int64) for v, c in enumerate(dims.static_cardinalities)]
            or [np.zeros(1, np.int64)]
        )

    def static_contexts(self, static_cat: np.ndarray, static_real: np.ndarray) -> np.ndarray:
        """(B, C) codes, (B, S) reals -> (B, 4, d): selection and enrichment contexts through
        their GRNs' context maps, then the LSTM's h0 and c0."""
        pc, xc = self.static_cat_emb(static_cat)
        pr, xr = self.static_real_emb(np.asarray(static_real, self.dtype))
        static = self.static_vsn(np.concatenate([pc, pr], 1), np.concatenate([xc, xr], 1))
        pre = self.ctx_fc2(static).reshape(-1, 4, self.d)
        ctx = self.ctx_tail(pre, static[:, None])
        sel = self.enc_vsn.sel_ctx(ctx[:, 0:1])
        enr = self.enrich.ctx(ctx[:, 1:2])
        return np.concatenate([sel, enr, ctx[:, 2:]], 1)

    def decoder_constant(self) -> np.ndarray:
        """(h, d): the decoder's selected input (relative time only: weights only)."""
        dpre, dxi = self.dec_emb(self.rel_time[self.k :, None])
        return self.dec_vsn(dpre, dxi)

    def temporal(self, y_past: np.ndarray, past_real: np.ndarray, ctx: np.ndarray) -> np.ndarray:
        b, k, h, d, heads, dk = y_past.shape[0], self.k, self.h, self.d, self.heads, self.dk
        rel = self.rel_time
        enc_x = np.concatenate([y_past[..., None], past_real], -1).astype(self.dtype)
        enc_in = self.enc_vsn(enc_x, rel[:k, None], ctx[:, 0:1])
        dec_const = self.decoder_constant()[None]  # (1, h, d)
        enc_out, hn, cn = self.encoder.run(self.encoder.project(enc_in), ctx[:, 2], ctx[:, 3])
        dec_xp = np.broadcast_to(self.decoder.project(dec_const), (b, h, 4 * d))
        dec_out, _, _ = self.decoder.run(dec_xp, hn, cn)
        lstm_out = np.concatenate([enc_out, dec_out], 1)
        skip = np.concatenate([enc_in, np.broadcast_to(dec_const, (b, h, d))], 1)
        temporal = self.lstm_norm(glu(self.lstm_gate(lstm_out)) + skip)
        enriched = self.enrich.forward_projected(temporal, ctx[:, 1:2])
        hd = heads * dk
        scale = np.ones_like(self.qkv_proj.bias)
        scale[:hd] = 1.0 / np.sqrt(dk)
        qkv = enriched @ (self.qkv_proj.weight * scale[:, None]).T + self.qkv_proj.bias * scale
        q = qkv[:, k:, :hd].reshape(b, h, heads, dk).transpose(0, 2, 1, 3)
        kk = qkv[:, :, hd : 2 * hd].reshape(b, k + h, heads, dk).transpose(0, 2, 3, 1)
        a = softmax(q @ kk + self.mask).mean(1)
        attn = a @ qkv[:, :, 2 * hd :]
        gw = self.attn_gate.weight @ self.attn_out.weight
        gb = self.attn_gate.weight @ self.attn_out.bias + self.attn_gate.bias
        x = self.attn_norm(glu(attn @ gw.T + gb) + enriched[:, k:])
        x = self.pos_grn(x)
        x = self.out_norm(glu(self.out_gate(x)) + temporal[:, k:])
        return self.quantiles(self.head(x))

    def __call__(self, y_past, past_real, static_cat, static_real) -> np.ndarray:
        ctx = self.static_contexts(static_cat, static_real)
        return self.temporal(y_past, past_real, ctx)


__all__ = ["PlainTFT"]
