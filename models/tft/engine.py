"""The TFT's temporal forward pass in NumPy: the optimised single-window path of the monitor.

Why not TorchScript: at batch size 1 the forward is about 200 small operations. A frozen
TorchScript graph pays 1.5 to 3 us of dispatch per operation, and this build's MKL takes about
twice as long as NumPy's OpenBLAS for the (1..12) x 160 matrix products (measured: 10 vs 4.8 us
for (1, 160) @ (160, 640)); NumPy's per-operation cost is 0.5 to 1 us. The engine computes exactly
``TFTModule.temporal`` in eval mode (dropout off), with weights-only algebra done once here:

- every GRN's ``fc1`` and ``gate`` are affine maps with nothing between them (Lim et al.'s GRN
  applies ELU before ``fc1`` only), so they are multiplied into one (d -> 2d) map;
- the sigmoid halves of GLU gates and all LSTM gates run as ``tanh(z / 2)``, the scale folded
  into their weights (exact: a power of two);
- the encoder's constant variable (relative time), the decoder's whole input path and the
  attention output maps are weights-only and computed here once.

The engine is built from the plain NumPy TFT (models.tft.plain) in float64, so the weights-only
algebra is done in float64 and rounded once; ``cast`` gives the float32 engine that runs. The
runtime checks the float64 engine against the float64 plain path when it is built (see
models.inference) and caches the static contexts per episode.

Shapes: B batch, k context, h horizon, T = k + h, d state, G data variables, Q quantiles.
"""

from __future__ import annotations

import copy

import numpy as np

from models.tft.plain import GRN, GroupedGRNTail, LSTMLayer, PlainTFT
from models.tft.static import static_constants

_F32 = np.float32
_HALF = np.float32(0.5)
_ZERO = np.float32(0.0)


def _np(t: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(t, dtype=np.float64)


def _glu_weights(w: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An (in, 2o) map followed by GLU -> the same map halved, for ``_glu``."""
    return _np(w * 0.5), _np(b * 0.5)


def _grn_tail_weights(fc1_w, fc1_b, gate_w, gate_b) -> tuple[np.ndarray, np.ndarray]:
    """fc1 then gate (both (in, out) layout, optional leading group axis) as one GLU map."""
    w = fc1_w @ gate_w
    b = (fc1_b[..., None, :] @ gate_w)[..., 0, :] + gate_b
    return _glu_weights(w, b)


def _linear_t(lin) -> tuple[np.ndarray, np.ndarray]:
    """A Linear (weight (out, in)) -> (in, out) weight and bias."""
    return _np(lin.weight.T), _np(lin.bias)


class _LN:
    """LayerNorm over the last axis (biased variance, eps inside the root, as torch); the two
    means are matrix-vector products (cheaper than ``np.add.reduce`` at these sizes). The gain
    and bias broadcast against the input: (d,), or (G, 1, d) for one LayerNorm per group."""

    def __init__(self, weight: np.ndarray, bias: np.ndarray, eps: float) -> None:
        self.g, self.b = _np(weight), _np(bias)
        d = weight.shape[-1]
        self.mean = np.full((d, 1), 1.0 / d)
        self.eps = np.float64(eps)

    @classmethod
    def of(cls, norm) -> _LN:
        return cls(norm.weight, norm.bias, norm.eps)

    def __call__(self, x: np.ndarray, affine: bool = True) -> np.ndarray:
        xc = x - x @ self.mean
        var = (xc * xc) @ self.mean
        var += self.eps
        np.sqrt(var, out=var)
        xc /= var
        if affine:
            xc *= self.g
            xc += self.b
        return xc


def _glu(z: np.ndarray, half: int) -> np.ndarray:
    """torch's GLU (value half first, gate half second) of a pre-halved map's output (see
    ``_glu_weights``): value * sigmoid(gate) = (value / 2) * (1 + tanh(gate / 2))."""
    g = np.tanh(z[..., half:])
    g += 1.0
    g *= z[..., :half]
    return g


def _elu(x: np.ndarray) -> np.ndarray:
    """ELU as max(x, expm1(min(x, 0))) (expm1(x) >= x everywhere): the same values, half the
    time of ``np.where``."""
    m = np.minimum(x, _ZERO)
    np.expm1(m, out=m)
    np.maximum(x, m, out=m)
    return m


def _softmax_(u: np.ndarray) -> np.ndarray:
    """Softmax over the last axis, in place."""
    u -= np.maximum.reduce(u, -1, keepdims=True)
    np.exp(u, out=u)
    u /= np.add.reduce(u, -1, keepdims=True)
    return u


def _embed(xg: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """RealEmbedding's affine map, variables first: xg (G, N, 1), w and b (G, d) -> (G, N, d)."""
    y = xg * w[:, None]
    y += b[:, None]
    return y


class _GRN:
    """A context-free or pre-projected-context GRN with identity skip (d -> d)."""

    def __init__(self, grn: GRN) -> None:
        assert grn.skip is None, "engine GRNs have d_in == d_out"
        self.w2, self.b2 = _linear_t(grn.fc2)
        self.w, self.b = _grn_tail_weights(
            grn.fc1.weight.T, grn.fc1.bias, grn.gate.weight.T, grn.gate.bias
        )
        self.norm = _LN.of(grn.norm)
        self.d = self.w2.shape[1]

    def __call__(self, a: np.ndarray, ctx: np.ndarray | None = None) -> np.ndarray:
        x = a @ self.w2
        x += self.b2
        if ctx is not None:
            x += ctx
        z = _elu(x) @ self.w
        z += self.b
        y = _glu(z, self.d)
        y += a
        return self.norm(y)


class _GroupedTail:
    """GroupedGRNTail restricted to groups g0..g1-1, variables first:
    (pre (G, N, d), skip (G or 1, N, d)) -> LayerNorm_g(skip + GLU(W ELU(pre))) (G, N, d)."""

    def __init__(self, tail: GroupedGRNTail, g0: int, g1: int) -> None:
        sl = slice(g0, g1)
        self.w, b = _grn_tail_weights(
            tail.fc1.weight[sl], tail.fc1.bias[sl], tail.gate.weight[sl], tail.gate.bias[sl]
        )
        self.b = b[:, None, :]
        self.norm = _LN(tail.gamma[sl, None], tail.beta[sl, None], 1e-5)  # layer_norm's eps
        self.d = tail.d

    def __call__(self, pre: np.ndarray, skip: np.ndarray) -> np.ndarray:
        z = np.matmul(_elu(pre), self.w)
        z += self.b
        y = _glu(z, self.d)
        y += skip
        return self.norm(y)


def _gates_oifg(t: np.ndarray) -> np.ndarray:
    """LSTMLayer's gate columns (..., 4d) in order i, f, g, o -> o, i, f, g."""
    i, f, g, o = np.split(t, 4, axis=-1)
    return np.concatenate([o, i, f, g], -1)


class _LSTM:
    """LSTMLayer's recurrence with gates reordered o, i, f, g (sigmoids contiguous) and one tanh
    of the pre-halved pre-activation: sigmoid(z) = (1 + tanh(z / 2)) / 2 and the cell candidate
    is tanh(z_g / 2) already (see LSTMLayer). The cell state sits after g in one buffer so that
    [i, f] * [g, c] is one multiply."""

    def __init__(self, layer: LSTMLayer) -> None:
        self.w_ih, self.bias = (
            _np(_gates_oifg(layer.w_ih * 0.5)),
            _np(_gates_oifg(layer.bias * 0.5)),
        )
        self.w_hh = _np(_gates_oifg(layer.w_hh * 0.5))
        self.d = self.w_hh.shape[0]

    def project(self, x: np.ndarray) -> np.ndarray:
        xp = x @ self.w_ih
        xp += self.bias
        return xp

    def run(self, xp: np.ndarray, h: np.ndarray, c: np.ndarray, out: np.ndarray) -> np.ndarray:
        """xp (B, n, 4d) projected inputs; h, c (B, d) initial state; writes each step's h into
        ``out[:, t]`` (B, n, d) and returns the final cell state (the final h is out[:, -1])."""
        d, b, dt = self.d, h.shape[0], self.w_hh.dtype
        z = np.empty((b, 5 * d), dt)  # o, i, f, g, c
        z[:, 4 * d :] = c
        pre, sig, o = z[:, : 4 * d], z[:, : 3 * d], z[:, :d]
        i_f, g_c, cell = z[:, d : 3 * d], z[:, 3 * d :], z[:, 4 * d :]
        prod = np.empty((b, 2 * d), dt)
        ig, fc = prod[:, :d], prod[:, d:]
        th = np.empty((b, d), dt)
        mm = np.dot if b == 1 else np.matmul  # np.dot wants a contiguous ``out``
        half, w_hh = _HALF, self.w_hh
        for t in range(xp.shape[1]):
            mm(h, w_hh, out=pre)
            pre += xp[:, t]
            np.tanh(pre, out=pre)
            sig *= half
            sig += half
            np.multiply(i_f, g_c, out=prod)  # [i g, f c]
            np.add(ig, fc, out=cell)
            np.tanh(cell, out=th)
            h = out[:, t]
            np.multiply(o, th, out=h)
        return cell.copy()


class TFTEngine:
    """``temporal(x (B, k, G), ctx (B, 4, d)) -> (B, h, Q)`` in normalised units, where x holds
    the encoder's data variables in the module's order (y, then the past reals) and ctx is
    ``static_contexts``. Equal to the plain TFT's ``temporal`` within float rounding.

    Built from a ``PlainTFT`` (float64 for the weights-only algebra; any other is converted),
    in float64; ``cast(np.float32)`` is the engine that runs."""

    def __init__(self, plain: PlainTFT) -> None:
        if plain.dtype != np.float64:
            raise ValueError("TFTEngine folds weights in float64: build it from a float64 PlainTFT")
        self.dtype = np.dtype(np.float64)
        self._init(plain)

    def cast(self, dtype) -> TFTEngine:
        """A copy with every array (and the plain TFT behind it) in ``dtype``."""
        dtype = np.dtype(dtype)
        out = copy.copy(self)
        out.__dict__ = _cast(self.__dict__, dtype)
        out.dtype = dtype
        return out

    def _init(self, m: PlainTFT) -> None:
        self.k, self.h, self.d, self.heads, self.dk = m.k, m.h, m.d, m.heads, m.dk
        self._module = m
        self._init_static(m)
        k = m.k
        enc = m.enc_vsn
        nc = enc.n_const
        rel = m.rel_time
        a_sel, a_skip, const_out, const_sel, const_skip = enc.folded_constants(rel[:k, None])
        self.nc = nc
        # data variables' embeddings (G, d) and their grouped GRN tails
        self.w_pre, self.b_pre = _np(enc.emb.w[0][nc:]), _np(enc.emb.b[0][nc:])
        self.w_xi, self.b_xi = _np(enc.emb.w[1][nc:]), _np(enc.emb.b[1][nc:])
        self.var_grn = _GroupedTail(enc.var_grn, nc, enc.n_vars)
        # selection GRN: one map for its first layer and skip, then fc1 * gate
        self.sel_a = _np(np.concatenate([a_sel[nc:], a_skip[nc:]], 1))  # (G, d + V)
        self.sel_const = _np(const_sel)  # (k, d), + the per-episode context
        self.skip_const = _np(const_skip)  # (k, V)
        self.sel_w, self.sel_b = _grn_tail_weights(
            enc.sel_fc1.weight.T, enc.sel_fc1.bias, enc.sel_gate.weight.T, enc.sel_gate.bias
        )
        self.n_vars = enc.n_vars
        self.sel_norm = _LN.of(enc.sel_norm)
        self.const_out = _np(const_out.transpose(1, 0, 2))  # (k, nc, d)
        # LSTMs; the decoder's input is weights only
        self.encoder, self.decoder = _LSTM(m.encoder), _LSTM(m.decoder)
        self.dec_const = _np(m.decoder_constant())  # (h, d)
        self.dec_xp = self.decoder.project(self.dec_const)  # (h, 4d)
        self.lstm_w, self.lstm_b = _glu_weights(m.lstm_gate.weight.T, m.lstm_gate.bias)
        self.lstm_norm = _LN.of(m.lstm_norm)
        self.enrich = _GRN(m.enrich)
        # attention: queries pre-scaled by 1/sqrt(dk); output map folded into its gate
        hd = m.heads * m.dk
        scale = np.ones_like(m.qkv_proj.bias)
        scale[:hd] = 1.0 / float(m.dk) ** 0.5
        self.qkv_w = _np((m.qkv_proj.weight * scale[:, None]).T)
        self.qkv_b = _np(m.qkv_proj.bias * scale)
        self.mask = _np(m.mask)  # (h, T)
        gw = m.attn_gate.weight @ m.attn_out.weight  # (2d, dk)
        gb = m.attn_gate.weight @ m.attn_out.bias + m.attn_gate.bias
        self.attn_w, self.attn_b = _glu_weights(gw.T, gb)
        self.attn_norm = _LN.of(m.attn_norm)
        self.pos = _GRN(m.pos_grn)
        self.out_w, self.out_b = _glu_weights(m.out_gate.weight.T, m.out_gate.bias)
        self.out_norm = _LN.of(m.out_norm)
        # out_norm's affine feeds the head only: folded into it
        hw, hb = m.head.weight.T, m.head.bias
        self.head_w = _np(m.out_norm.weight[:, None] * hw)
        self.head_b = _np(m.out_norm.bias @ hw + hb)
        self.q_m, self.q_cum = m.quantiles.m, _np(m.quantiles.cum)

    def _init_static(self, m) -> None:
        """Static selection in folded form (models.tft.static), then the four context GRNs."""
        self.fold_static = bool(m._fold_static)
        if self.fold_static:
            n_cat = len(m.dims.static_cardinalities)
            c = static_constants(
                m.static_vsn, m.static_cat_emb, m.static_real_emb, m.cat_groups, n_cat
            )
            sel = m.static_vsn.select
            self.st_n_cat, self.st_n_vars = n_cat, sel.skip.weight.shape[0]
            self.st_offsets = m.static_cat_emb.offsets.astype(np.int64)
            self.st_table = _np(c.table)
            self.st_a = _np(np.concatenate([c.a2, c.ask], 1))  # (S, d + V)
            self.st_c = _np(np.concatenate([c.c2, c.csk]))
            self.st_w, self.st_b = _grn_tail_weights(
                sel.fc1.weight.T, sel.fc1.bias, sel.gate.weight.T, sel.gate.bias
            )
            self.st_norm = _LN.of(sel.norm)
            emb = m.static_real_emb
            self.st_w_pre, self.st_b_pre = _np(emb.w[0]), _np(emb.b[0])
            self.st_w_xi, self.st_b_xi = _np(emb.w[1]), _np(emb.b[1])
            self.st_real_grn = _GroupedTail(m.static_vsn.var_grn, n_cat, self.st_n_vars)
        self.ctx_w2, self.ctx_b2 = _linear_t(m.ctx_fc2)
        self.ctx_grn = _GroupedTail(m.ctx_tail, 0, 4)
        self.ctx_sel = _np(m.enc_vsn.sel_ctx.weight.T)
        self.ctx_enr = _np(m.enrich.ctx.weight.T)

    def static_contexts(self, codes: np.ndarray, reals: np.ndarray) -> np.ndarray:
        """codes (B, C) int64, reals (B, S) float32 normalised -> (B, 4, d), exactly
        ``TFTModule.static_contexts`` (the selection and enrichment contexts through their
        GRNs' context layers, then the LSTM's h0 and c0)."""
        if not self.fold_static:  # no categories or a single variable: the plain path
            return self._module.static_contexts(codes, reals).astype(self.dtype)
        d, nv, nc = self.d, self.st_n_vars, self.st_n_cat
        e = self.st_table[codes + self.st_offsets]  # (B, C, d + V + d)
        s = reals @ self.st_a
        s += self.st_c
        s += np.add.reduce(e[..., : d + nv], 1)  # (B, d + V): first layer, skip
        z = _elu(s[:, :d]) @ self.st_w
        z += self.st_b
        u = _glu(z, nv)
        u += s[:, d:]
        u = _softmax_(self.st_norm(u))  # (B, V) selection weights
        xg = reals.T[:, :, None]  # (S, B, 1)
        real_out = self.st_real_grn(
            _embed(xg, self.st_w_pre, self.st_b_pre), _embed(xg, self.st_w_xi, self.st_b_xi)
        )  # (S, B, d)
        static = np.add.reduce(e[..., d + nv :] * u[:, :nc, None], 1)
        static += np.add.reduce(real_out * u[:, nc:].T[:, :, None], 0)  # (B, d)
        pre = (static @ self.ctx_w2 + self.ctx_b2).reshape(-1, 4, d).transpose(1, 0, 2)
        ctx = self.ctx_grn(pre, static[None])  # (4, B, d)
        out = np.empty((static.shape[0], 4, d), self.dtype)
        np.matmul(ctx[0], self.ctx_sel, out=out[:, 0])
        np.matmul(ctx[1], self.ctx_enr, out=out[:, 1])
        out[:, 2:] = ctx[2:].transpose(1, 0, 2)
        return out

    def _enc_vsn(self, x: np.ndarray, ctx_sel: np.ndarray) -> np.ndarray:
        """x (B, k, G), ctx_sel (B, 1, d) -> (B, k, d), the selected encoder input."""
        b, k, g = x.shape
        d, nc = self.d, self.nc
        xg = x.reshape(b * k, g).T[:, :, None]  # (G, N, 1)
        y = self.var_grn(
            _embed(xg, self.w_pre, self.b_pre), _embed(xg, self.w_xi, self.b_xi)
        )  # (G, N, d)
        s = x @ self.sel_a  # (B, k, d + V)
        s1 = s[..., :d] + self.sel_const
        s1 += ctx_sel
        z = _elu(s1) @ self.sel_w
        z += self.sel_b
        nv = self.n_vars
        u = _glu(z, nv)
        u += s[..., d:]
        u += self.skip_const
        u = _softmax_(self.sel_norm(u))  # (B, k, V) selection weights
        wd = u[..., nc:].reshape(b * k, g).T[:, :, None]  # (G, N, 1)
        y *= wd
        out = np.add.reduce(y, 0).reshape(b, k, d)
        out += np.matmul(u[..., None, :nc], self.const_out)[..., 0, :]
        return out

    def temporal(self, x: np.ndarray, ctx: np.ndarray) -> np.ndarray:
        """x (B, k, G) float32 normalised, ctx (B, 4, d) -> quantiles (B, h, Q)."""
        b = x.shape[0]
        k, h, d, heads, dk = self.k, self.h, self.d, self.heads, self.dk
        n_t = k + h
        enc_in = self._enc_vsn(x, ctx[:, 0:1])
        lstm_out = np.empty((b, n_t, d), self.dtype)
        c = self.encoder.run(self.encoder.project(enc_in), ctx[:, 2], ctx[:, 3], lstm_out)
        # the decoder's inputs are the same for every row: (1, h, 4d) broadcasts in run()
        self.decoder.run(self.dec_xp[None], lstm_out[:, k - 1], c, lstm_out[:, k:])
        z = lstm_out @ self.lstm_w
        z += self.lstm_b
        t = _glu(z, d)
        t[:, :k] += enc_in
        t[:, k:] += self.dec_const
        temporal = self.lstm_norm(t)  # (B, T, d)
        enriched = self.enrich(temporal, ctx[:, 1:2])
        hd = heads * dk
        qkv = enriched @ self.qkv_w
        qkv += self.qkv_b  # (B, T, 2 hd + dk)
        q = qkv[:, k:, :hd].reshape(b, h, heads, dk).transpose(0, 2, 1, 3)  # (B, H, h, dk)
        keys = qkv[:, :, hd : 2 * hd].reshape(b, n_t, heads, dk).transpose(0, 2, 3, 1)
        sc = np.matmul(q, keys)  # (B, H, h, T)
        sc += self.mask
        a = np.add.reduce(_softmax_(sc), 1)
        a *= self.dtype.type(1.0 / heads)  # (B, h, T): mean over heads
        attn = np.matmul(a, qkv[:, :, 2 * hd :])  # (B, h, dk)
        z = attn @ self.attn_w
        z += self.attn_b
        y = _glu(z, d)
        y += enriched[:, k:]
        y = self.pos(self.attn_norm(y))
        z = y @ self.out_w
        z += self.out_b
        y = _glu(z, d)
        y += temporal[:, k:]
        raw = self.out_norm(y, affine=False) @ self.head_w
        raw += self.head_b
        sp = np.logaddexp(_ZERO, raw) @ self.q_cum
        sp += raw[..., self.q_m : self.q_m + 1]
        return sp


def _cast(value, dtype):
    """``value`` with every floating array inside (dicts, lists, tuples, engine parts) in
    ``dtype``; integer arrays and other values as they are."""
    if isinstance(value, np.ndarray):
        return value.astype(dtype) if np.issubdtype(value.dtype, np.floating) else value
    if isinstance(value, np.floating):
        return dtype.type(value)
    if isinstance(value, dict):
        return {k: _cast(v, dtype) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_cast(v, dtype) for v in value)
    if isinstance(value, PlainTFT):
        return value  # the unfolded fallback for static contexts: kept in float64
    if hasattr(value, "__dict__") and type(value).__module__ == __name__:
        out = copy.copy(value)
        out.__dict__ = _cast(value.__dict__, dtype)
        return out
    return value
