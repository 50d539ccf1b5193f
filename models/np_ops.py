"""NumPy building blocks of the forecasters' inference, torch-free: each is the function of the
torch layer of the same name in eval mode (dropout off), on weights read from a state dict.

Every block takes its arrays in the dtype it is given (float32 to run, float64 where the
runtime checks the optimised TFT against the plain one), so one code path serves both.
Layouts follow torch's: ``Linear.weight`` is (out, in), ``GroupedLinear.weight`` (G, in, out),
``Conv1d.weight`` (out, in, kernel); shapes are in each docstring.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

State = Mapping[str, np.ndarray]


def take(state: State, key: str, dtype) -> np.ndarray:
    """``state[key]`` as a contiguous array of ``dtype`` (integer buffers keep their type)."""
    a = state[key]
    if np.issubdtype(a.dtype, np.integer):
        return np.ascontiguousarray(a)
    return np.ascontiguousarray(a, dtype=dtype)


def sigmoid(x: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(-x)) as (1 + tanh(x / 2)) / 2: no overflow for large |x|."""
    return 0.5 + 0.5 * np.tanh(0.5 * x)


def elu(x: np.ndarray) -> np.ndarray:
    """ELU (alpha 1) as max(x, expm1(min(x, 0))): expm1(x) >= x everywhere."""
    return np.maximum(x, np.expm1(np.minimum(x, 0.0)))


def relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def softplus(x: np.ndarray) -> np.ndarray:
    """log(1 + exp(x)) without overflow (torch returns x itself above 20: the same to within
    float32 rounding, exp(-20) = 2e-9)."""
    return np.logaddexp(0.0, x)


def glu(x: np.ndarray) -> np.ndarray:
    """torch's GLU over the last axis: first half * sigmoid(second half)."""
    half = x.shape[-1] // 2
    return x[..., :half] * sigmoid(x[..., half:])


def softmax(x: np.ndarray, axis: int = -1) -> np.ndarray:
    e = np.exp(x - np.max(x, axis=axis, keepdims=True))
    return e / np.sum(e, axis=axis, keepdims=True)


def layer_norm(x: np.ndarray, eps: float = 1e-5) -> np.ndarray:
    """Normalise over the last axis (biased variance, eps inside the root), no affine."""
    xc = x - np.mean(x, axis=-1, keepdims=True)
    var = np.mean(xc * xc, axis=-1, keepdims=True)
    return xc / np.sqrt(var + eps)


class Linear:
    """nn.Linear: (..., in) -> (..., out); ``bias`` may be absent (``bias=False`` layers)."""

    def __init__(self, state: State, prefix: str, dtype, bias: bool = True) -> None:
        self.weight = take(state, prefix + "weight", dtype)  # (out, in)
        self.bias = take(state, prefix + "bias", dtype) if bias else None
        self.w_t = np.ascontiguousarray(self.weight.T)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        y = x @ self.w_t
        if self.bias is not None:
            y = y + self.bias
        return y


class LayerNorm:
    """nn.LayerNorm over the last axis (eps 1e-5)."""

    def __init__(self, state: State, prefix: str, dtype, eps: float = 1e-5) -> None:
        self.weight = take(state, prefix + "weight", dtype)
        self.bias = take(state, prefix + "bias", dtype)
        self.eps = eps

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return layer_norm(x, self.eps) * self.weight + self.bias


def mlp(state: State, prefix: str, layers: int, dtype) -> list[Linear]:
    """models.mqcnn.module.mlp: ``layers`` hidden ReLU layers then a linear map (Sequential
    indices 0, 2, ..., 2 * layers)."""
    return [Linear(state, f"{prefix}{2 * i}.", dtype) for i in range(layers + 1)]


def run_mlp(layers: list[Linear], x: np.ndarray) -> np.ndarray:
    for i, lin in enumerate(layers):
        x = lin(x)
        if i + 1 < len(layers):
            x = relu(x)
    return x


def conv1d(x: np.ndarray, w: np.ndarray, b: np.ndarray, left: int, right: int, dilation: int):
    """nn.Conv1d (stride 1) after zero padding ``left``/``right``: x (B, C_in, L), w (C_out,
    C_in, K), b (C_out,) -> (B, C_out, L + left + right - dilation (K - 1)); one matrix product
    per kernel tap."""
    bsz, c_in, n = x.shape
    xp = np.zeros((bsz, n + left + right, c_in), x.dtype)
    xp[:, left : left + n] = x.transpose(0, 2, 1)
    k = w.shape[2]
    n_out = n + left + right - dilation * (k - 1)
    out = xp[:, 0:n_out] @ np.ascontiguousarray(w[:, :, 0].T)
    for j in range(1, k):
        out += xp[:, j * dilation : j * dilation + n_out] @ np.ascontiguousarray(w[:, :, j].T)
    out += b
    return out.transpose(0, 2, 1)


class StaticEmbedding:
    """models.layers.StaticEmbedding: (static_cat (B, C), static_real (B, S)) -> (B, C + S, D)."""

    def __init__(self, state: State, prefix: str, dtype) -> None:
        self.offsets = take(state, prefix + "offsets", dtype).astype(np.int64)
        self.table = take(state, prefix + "cat.weight", dtype)
        self.real_w = take(state, prefix + "real_w", dtype)
        self.real_b = take(state, prefix + "real_b", dtype)

    def __call__(self, static_cat: np.ndarray, static_real: np.ndarray) -> np.ndarray:
        cat = self.table[np.asarray(static_cat, np.int64) + self.offsets]
        real = static_real[..., None] * self.real_w + self.real_b
        return np.concatenate([cat, real], axis=1)


class NonCrossing:
    """models.layers.NonCrossingQuantiles: raw (..., Q) -> non-decreasing quantiles."""

    def __init__(self, n_quantiles: int, median_index: int, dtype) -> None:
        from models.dims import noncrossing_matrix

        self.m = median_index
        self.cum = noncrossing_matrix(n_quantiles, median_index).astype(dtype)

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        return raw[..., self.m : self.m + 1] + softplus(raw) @ self.cum


class RNN:
    """nn.GRU / nn.LSTM (batch_first, unidirectional, eval): ``(x (B, T, in), state) ->
    (out (B, T, H), state)``; state (L, B, H) for the GRU, a pair of them for the LSTM, None
    for zeros. Gate orders as torch: GRU r, z, n; LSTM i, f, g, o."""

    def __init__(self, state: State, prefix: str, layers: int, lstm: bool, dtype) -> None:
        self.lstm, self.layers = lstm, layers
        self.w_ih, self.w_hh, self.b_ih, self.b_hh = [], [], [], []
        for i in range(layers):
            self.w_ih.append(np.ascontiguousarray(take(state, f"{prefix}weight_ih_l{i}", dtype).T))
            self.w_hh.append(np.ascontiguousarray(take(state, f"{prefix}weight_hh_l{i}", dtype).T))
            self.b_ih.append(take(state, f"{prefix}bias_ih_l{i}", dtype))
            self.b_hh.append(take(state, f"{prefix}bias_hh_l{i}", dtype))
        self.hidden = self.w_hh[0].shape[0]

    def __call__(self, x: np.ndarray, state=None):
        b, n_t = x.shape[0], x.shape[1]
        hid = self.hidden
        if state is None:
            zeros = np.zeros((self.layers, b, hid), x.dtype)
            state = (zeros, zeros.copy()) if self.lstm else zeros
        hs, cs = [], []
        for layer in range(self.layers):
            h = (state[0] if self.lstm else state)[layer]
            c = state[1][layer] if self.lstm else None
            xp = x @ self.w_ih[layer] + self.b_ih[layer]  # (B, T, G H)
            out = np.empty((b, n_t, hid), x.dtype)
            for t in range(n_t):
                hp = h @ self.w_hh[layer] + self.b_hh[layer]
                if self.lstm:
                    z = xp[:, t] + hp
                    i, f = sigmoid(z[:, :hid]), sigmoid(z[:, hid : 2 * hid])
                    g, o = np.tanh(z[:, 2 * hid : 3 * hid]), sigmoid(z[:, 3 * hid :])
                    c = f * c + i * g
                    h = o * np.tanh(c)
                else:
                    xt = xp[:, t]
                    r = sigmoid(xt[:, :hid] + hp[:, :hid])
                    z = sigmoid(xt[:, hid : 2 * hid] + hp[:, hid : 2 * hid])
                    n = np.tanh(xt[:, 2 * hid :] + r * hp[:, 2 * hid :])
                    h = n + z * (h - n)  # (1 - z) n + z h
                out[:, t] = h
            x = out
            hs.append(h)
            cs.append(c)
        if self.lstm:
            return x, (np.stack(hs), np.stack(cs))
        return x, np.stack(hs)
