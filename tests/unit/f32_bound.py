"""The float32 rounding error of a torch computation, for tolerances that hold on any machine
(any BLAS, thread count, SIMD level or summation order), from the computation itself.

Run the computation in float64 inside :class:`Float32Bound`. Every floating-point operation adds
a zero-valued "tap" to its result, scaled by the rounding error that evaluating the operation in
float32 can add (u = 2^-24; Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed.):

- a dot, matrix or batched product, a convolution, an einsum, of inner length n (+1 for a
  bias): n + 2 roundings (the products, the partial sums, the bias), each at most u M in size,
  where M = |a|.|b| + |bias| bounds every partial sum, in any summation order (blocked,
  pairwise, split over threads, with or without FMA): scale sqrt(n + 2) u M;
- a sum or mean of n terms: sqrt(n + 1) u sum|x_i|;
- +, -, *, /: u M (one rounding); sqrt: u |result|;
- exp, expm1, tanh, log, log1p, softplus, elu, powers: 8 u |result| (libm and SIMD kernels are
  accurate to a few ulp; softplus may be log1p(exp(x)) or max(x, 0) + log1p(exp(-|x|)));
  sigmoid: 8 u absolute (it may be computed as (1 + tanh(x / 2)) / 2, whose error is absolute);
- indexing, reshapes, concatenation, max, relu, clamp: exact;
- every parameter rounded once more (2 u |p|): weights that an implementation derives from
  the parameters in float64 and rounds to float32 (models/tft/engine.py's folded maps).

LayerNorm, softmax, GLU, GRU and LSTM are decomposed into those operations here, so their taps are
the taps of their parts.

``M`` is the magnitude that the rounding of an operation scales with: |x| after a nonlinear
operation, and along a chain of linear maps (products, a bias or gain parameter added or
multiplied) the same maps applied to magnitudes, M(x W1 + b1) W2 = (M(x) |W1| + |b1|) |W2|. An
implementation that multiplies consecutive linear maps into one (x (W1 W2)) or folds a gain
into the next map therefore stays inside the scale: its terms are bounded by the same M.

Model (Higham and Mary, "A new approach to probabilistic rounding error analysis", SIAM J. Sci.
Comput. 41, 2019): the rounding errors are independent, mean zero and bounded as above. The
output error is then, to first order, a sum of independent bounded terms (d out / d tap) * delta,
and Hoeffding's inequality gives |fl32(f) - f| <= LAMBDA * sigma with probability at least
1 - 2 exp(-LAMBDA^2 / 2), sigma^2 = sum (d out / d tap * scale)^2 (reverse-mode autograd, one
pass per output element). The worst-case bound (sum |d out / d tap| * n u M) is 100 to 400 times
the errors seen in practice for these networks and would catch no mistake; LAMBDA * sigma is 10
to 300 times them. A wrong fold or a missing term moves the outputs by far more (see the
mutation tests in test_models_tft_engine.py).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from rounding import U32
from torch.overrides import TorchFunctionMode

_STRUCT = {
    "reshape", "view", "transpose", "permute", "t", "unsqueeze", "squeeze", "flatten", "expand",
    "expand_as", "contiguous", "clone", "__getitem__", "chunk", "unbind", "split", "cat", "stack",
    "repeat_interleave", "pad", "dropout", "narrow", "select", "index_select", "embedding",
    "detach", "to", "double", "repeat", "flip", "__get__", "movedim", "swapaxes",
}  # fmt: skip
_META = {
    "dim", "size", "numel", "__len__", "__bool__", "item", "__setitem__", "tolist", "numpy",
    "__format__", "__repr__", "__iter__", "stride", "is_contiguous", "__index__", "__int__",
    "__float__", "type", "__eq__", "__ne__", "__lt__", "__le__", "__gt__", "__ge__", "__and__",
    "__or__", "__invert__", "eq", "ne", "lt", "le", "gt", "ge", "logical_not", "argmax",
    "argmin", "argsort", "sign", "isfinite", "isnan", "all", "any", "new_zeros", "data_ptr",
    "requires_grad_", "__hash__", "get_device", "element_size", "untyped_storage", "storage_offset",
}  # fmt: skip
_FACTORY = {
    "zeros", "ones", "zeros_like", "ones_like", "full", "full_like", "arange", "tensor",
    "empty", "empty_like", "linspace", "eye", "as_tensor", "randn", "rand", "randint", "cumsum_",
}  # fmt: skip
_EXACT = {"relu", "clamp", "clamp_min", "clamp_max", "maximum", "minimum", "max", "min", "abs",
          "where", "masked_fill", "neg", "__neg__"}  # fmt: skip
_TRANSCENDENTAL = {"exp", "expm1", "tanh", "log", "log1p", "softplus", "pow", "__pow__", "elu"}
_ADD = {"add", "__add__", "__radd__", "sub", "__sub__", "__rsub__", "__iadd__", "__isub__", "rsub"}
_MUL = {"mul", "__mul__", "__rmul__", "__imul__"}
_DIV = {"div", "__truediv__", "__itruediv__", "__rtruediv__", "__rdiv__"}
_REDUCE = {"sum", "mean"}
_PRODUCT = {"matmul", "__matmul__", "__rmatmul__", "mm", "bmm", "linear", "addmm", "baddbmm",
            "einsum", "conv1d", "addcmul"}  # fmt: skip


def _is_param(t) -> bool:
    return isinstance(t, torch.nn.Parameter)


def _is_float(t) -> bool:
    return isinstance(t, torch.Tensor) and t.is_floating_point()


class Float32Bound(TorchFunctionMode):
    """Taps every floating-point operation of a float64 forward pass (see the module doc)."""

    def __init__(self) -> None:
        super().__init__()
        self.taps: list[torch.Tensor] = []
        self._mag: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}  # id -> (tensor, M)
        self.quantile_inputs: list[torch.Tensor] = []
        self.scales: list[torch.Tensor] = []

    # -- magnitudes ---------------------------------------------------------------------
    def mag(self, x):
        if isinstance(x, torch.Tensor):
            if not x.is_floating_point():
                return x
            hit = self._mag.get(id(x))
            if hit is not None and hit[0] is x:
                return hit[1]
            return x.detach().abs()
        if isinstance(x, float | int) and not isinstance(x, bool):
            return abs(x)
        return x

    def mags(self, args):
        """``args`` with every float tensor (also inside lists) replaced by its magnitude, and
        everything else (dims, sizes, indices) as is: the arguments of the same operation on
        magnitudes."""
        if isinstance(args, dict):
            return {k: self.mags(v) for k, v in args.items()}
        if isinstance(args, list | tuple):
            return type(args)(self.mags(v) for v in args)
        return self.mag(args) if isinstance(args, torch.Tensor) else args

    def _set(self, out, m) -> None:
        if isinstance(out, torch.Tensor) and out.is_floating_point():
            self._mag[id(out)] = (out, m.detach())
        elif isinstance(out, list | tuple):
            for o, mm in zip(out, m, strict=True):
                self._set(o, mm)

    def _tap(self, out: torch.Tensor, scale: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        """``out`` + a zero tap of rounding scale ``scale``; ``m`` is the result's magnitude."""
        tap = torch.zeros_like(out, requires_grad=True)
        with torch._C.DisableTorchFunction():
            res = out + tap
        self.taps.append(tap)
        self.scales.append(scale.detach().expand_as(out).clone())
        self._set(res, m)
        return res

    # -- dispatch -----------------------------------------------------------------------
    def __torch_function__(self, func, types, args=(), kwargs=None):
        return self.call(func, *args, **(kwargs or {}))

    def call(self, func, *args, **kwargs):
        name = getattr(func, "__name__", "")
        with torch._C.DisableTorchFunction():
            if name in _META:
                return func(*args, **kwargs)
            if name in _FACTORY:
                return func(*args, **kwargs)
        handler = getattr(self, f"_op_{name}", None)
        if handler is not None:
            return handler(*args, **kwargs)
        with torch._C.DisableTorchFunction():
            out = func(*args, **kwargs)
            floats = isinstance(out, torch.Tensor) and out.is_floating_point()
            if name in _STRUCT:
                m = func(*self.mags(args), **self.mags(kwargs))
                self._set(out, m)
                return out
            if not floats and not isinstance(out, list | tuple):
                return out
            if name in _EXACT:
                self._set(out, out.detach().abs())
                return out
            if name in _TRANSCENDENTAL:
                return self._tap(out, 8 * U32 * out.detach().abs(), out.detach().abs())
            if name == "sigmoid":
                return self._tap(out, torch.full_like(out, 8 * U32), out.detach().abs())
            if name == "sqrt":
                return self._tap(out, U32 * out.detach().abs(), out.detach().abs())
            if name in _ADD or name in _MUL:
                # a bias or gain (a parameter) continues a linear chain; anything else restarts M
                a, b = args[0], args[1]
                if not (_is_param(a) or _is_param(b)):
                    return self._tap(out, U32 * out.detach().abs(), out.detach().abs())
                if name in _ADD:
                    m = self.mag(a) + abs(kwargs.get("alpha", 1)) * self.mag(b)
                else:
                    m = self.mag(a) * self.mag(b)
                return self._tap(out, U32 * m, m)
            if name in _DIV:
                a, b = args[0], args[1]
                if _is_float(b) or name in (
                    "__rtruediv__",
                    "__rdiv__",
                ):  # by a computed value: M restarts
                    return self._tap(out, U32 * out.detach().abs(), out.detach().abs())
                m = self.mag(a) / abs(b)
                return self._tap(out, U32 * m, m)
            if name in _REDUCE:
                x = args[0]
                m = func(self.mag(x), *args[1:], **kwargs)
                n = max(1, x.numel() // max(1, out.numel()))
                return self._tap(out, math.sqrt(n + 1) * U32 * m, m)
            if name in _PRODUCT:
                m = func(*self.mags(args), **self.mags(kwargs))
                if name == "addcmul":
                    m = self.mag(args[0]) + abs(kwargs.get("value", 1)) * self.mag(
                        args[1]
                    ) * self.mag(args[2])
                n = self._inner(name, args) + 1
                return self._tap(out, math.sqrt(n + 1) * U32 * m, m)
        raise NotImplementedError(f"Float32Bound: no rounding model for {name!r}")

    @staticmethod
    def _inner(name: str, args) -> int:
        if name in ("addmm", "baddbmm"):
            return args[1].shape[-1]
        if name == "addcmul":
            return 1
        if name == "conv1d":
            w = args[1]
            return w.shape[1] * w.shape[2]
        if name == "einsum":
            eq, ops = args[0], args[1:]
            if len(ops) == 1 and isinstance(ops[0], list | tuple):
                ops = ops[0]
            lhs, out = eq.replace(" ", "").split("->")
            sizes = {}
            for term, op in zip(lhs.split(","), ops, strict=True):
                sizes.update(zip(term, op.shape, strict=True))
            return math.prod(s for c, s in sizes.items() if c not in out)
        return args[0].shape[-1]

    # -- composite operations, decomposed into tapped parts ------------------------------
    def _op_layer_norm(self, x, shape, weight=None, bias=None, eps=1e-5):
        dims = tuple(range(-len(shape), 0))
        mean = self.call(torch.mean, x, dims, keepdim=True)
        xc = self.call(torch.sub, x, mean)
        var = self.call(torch.mean, self.call(torch.mul, xc, xc), dims, keepdim=True)
        r = self.call(torch.sqrt, self.call(torch.add, var, eps))
        y = self.call(torch.div, xc, r)
        if weight is not None:
            y = self.call(torch.mul, y, weight)
        if bias is not None:
            y = self.call(torch.add, y, bias)
        return y

    def _op_softmax(self, x, dim, *args, **kwargs):
        with torch._C.DisableTorchFunction():
            top = x.detach().amax(dim, keepdim=True)
        e = self.call(torch.exp, self.call(torch.sub, x, top))
        return self.call(torch.div, e, self.call(torch.sum, e, dim, keepdim=True))

    def _op_glu(self, x, dim=-1):
        a, b = self.call(torch.chunk, x, 2, dim)
        return self.call(torch.mul, a, self.call(torch.sigmoid, b))

    def _op_quantile(self, x, q, dim=None, keepdim=False, **kwargs):
        self.quantile_inputs.append(x)
        with torch._C.DisableTorchFunction():
            out = torch.quantile(x, q, dim=dim, keepdim=keepdim, **kwargs)
        return self._tap(out, 4 * U32 * out.detach().abs(), out.detach().abs())

    def _rnn(self, x, hx, weights, has_bias, layers, lstm: bool, batch_first: bool):
        if not batch_first:
            x = self.call(torch.transpose, x, 0, 1)
        per = 4 if has_bias else 2
        hs, cs = [], []
        for layer in range(layers):
            w_ih, w_hh = weights[per * layer], weights[per * layer + 1]
            b_ih = weights[per * layer + 2] if has_bias else None
            b_hh = weights[per * layer + 3] if has_bias else None
            if lstm:
                h, c = hx[0][layer], hx[1][layer]
            else:
                h = hx[layer]
            xp = self.call(F.linear, x, w_ih, b_ih)  # (B, T, G H)
            outs = []
            for t in range(x.shape[1]):
                hp = self.call(F.linear, h, w_hh, b_hh)
                xt = self.call(torch.select, xp, 1, t)
                if lstm:
                    z = self.call(torch.add, xt, hp)
                    i, f, g, o = self.call(torch.chunk, z, 4, -1)
                    i, f, o = (self.call(torch.sigmoid, v) for v in (i, f, o))
                    g = self.call(torch.tanh, g)
                    c = self.call(torch.add, self.call(torch.mul, f, c), self.call(torch.mul, i, g))
                    h = self.call(torch.mul, o, self.call(torch.tanh, c))
                else:
                    xr, xz, xn = self.call(torch.chunk, xt, 3, -1)
                    hr, hz, hn = self.call(torch.chunk, hp, 3, -1)
                    r = self.call(torch.sigmoid, self.call(torch.add, xr, hr))
                    z = self.call(torch.sigmoid, self.call(torch.add, xz, hz))
                    n = self.call(torch.tanh, self.call(torch.add, xn, self.call(torch.mul, r, hn)))
                    # (1 - z) n + z h, as h' = n + z (h - n)
                    h = self.call(torch.add, n, self.call(torch.mul, z, self.call(torch.sub, h, n)))
                outs.append(h)
            x = self.call(torch.stack, outs, 1)
            hs.append(h)
            if lstm:
                cs.append(c)
        out = x if batch_first else self.call(torch.transpose, x, 0, 1)
        h_n = self.call(torch.stack, hs, 0)
        if lstm:
            return out, h_n, self.call(torch.stack, cs, 0)
        return out, h_n

    def _op_gru(self, x, hx, weights, has_bias, layers, dropout, train, bidir, batch_first):
        assert not bidir and not train
        return self._rnn(x, hx, weights, has_bias, layers, False, batch_first)

    def _op_lstm(self, x, hx, weights, has_bias, layers, dropout, train, bidir, batch_first):
        assert not bidir and not train
        return self._rnn(x, hx, weights, has_bias, layers, True, batch_first)

    # -- the bound ----------------------------------------------------------------------
    def sigma(self, out: torch.Tensor, params=()) -> np.ndarray:
        """Per element of ``out``: sqrt(sum over taps and elements (d out / d tap * scale)^2
        + sum over parameters (d out / d p * 2 u |p|)^2)."""
        params = [p for p in params if p.requires_grad]
        taps = self.taps + params
        scales = self.scales + [2 * U32 * p.detach().abs() for p in params]
        n = out.numel()
        basis = torch.eye(n, dtype=out.dtype).reshape((n, *out.shape))
        size = sum(t.numel() for t in taps)
        rows = max(1, int(2e7 // max(1, size)))  # keep each batch of gradients ~160 MB
        var = torch.zeros(n, dtype=torch.float64)
        for r0 in range(0, n, rows):
            # one batched reverse pass: row i is the gradient of output element r0 + i
            grads = torch.autograd.grad(
                out, taps, basis[r0 : r0 + rows], retain_graph=True, allow_unused=True,
                is_grads_batched=True,
            )  # fmt: skip
            for g, sc in zip(grads, scales, strict=True):
                if g is not None:
                    var[r0 : r0 + rows] += ((g * sc) ** 2).reshape(g.shape[0], -1).sum(1)
        var = var.numpy()
        return np.sqrt(var).reshape(tuple(out.shape))


def float64_and_sigma(
    module, *inputs, method: str = "forward", params: bool = True, select=None
) -> tuple[np.ndarray, np.ndarray]:
    """``module.<method>(*inputs)`` in float64 (a float64 copy of ``module``, float inputs
    converted) and the float32 rounding scale sigma of each output element (module doc).
    ``params=False`` leaves out the one-time rounding of the parameters (0.01 % of sigma for
    the TFT at state 160, and a third of the time). ``select``: a function of the output
    (e.g. a slice) to keep, when sigma of every element would cost too much."""
    import copy

    m64 = copy.deepcopy(module).double()
    args = [x.double() if _is_float(x) else x for x in inputs]
    mode = Float32Bound()
    with mode:
        out = getattr(m64, method)(*args)
        if select is not None:
            out = select(out)
    prm = list(m64.parameters()) if params else []
    if mode.quantile_inputs:  # DeepAR: quantiles of sample paths
        (paths,) = mode.quantile_inputs  # (B, N, h), quantiles taken over N
        # The sample quantile is 1-Lipschitz in the sup norm of the samples (an order statistic
        # or an interpolation between two): its error is at most the largest error of the
        # window's paths at that step, plus the interpolation's own rounding.
        q = out.detach().numpy()
        worst_path = mode.sigma(paths, prm).max(1)[..., None]  # (B, h, 1)
        return q, worst_path + 4 * U32 * np.abs(q) / LAMBDA
    return out.detach().numpy(), mode.sigma(out, prm)


# |fl32(f) - f| <= LAMBDA * sigma with probability >= 1 - 2 exp(-LAMBDA^2 / 2) = 1 - 2.5e-14 per
# element (Hoeffding's inequality for a sum of independent, mean-zero, bounded terms).
LAMBDA = 8.0


def assert_float32_close(got, exact, sigma, what: str, implementations: int = 1) -> None:
    """``got`` (a float32 evaluation, or the difference of ``implementations`` = 2 of them)
    within LAMBDA * sigma of ``exact``, elementwise."""
    err = np.abs(np.asarray(got, np.float64) - exact)
    tol = implementations * LAMBDA * sigma
    worst = np.unravel_index(np.argmax(err / tol), err.shape)
    assert (err <= tol).all(), (
        f"{what}: |error| {err[worst]:.3g} > {tol[worst]:.3g} (= {implementations} x "
        f"{LAMBDA} sigma, float32 rounding analysis) at {worst}"
    )


def forecaster_float64_and_sigma(module, normalizer, batch, params: bool = False):
    """A forecaster's whole computation on raw windows ``batch`` (models.api.WindowBatch):
    z-score inputs, ``module``, outputs back to target units; in float64, with the float32
    rounding scale of each (B, h, Q) output (the normalisation's roundings included)."""
    import copy

    n = normalizer
    m64 = copy.deepcopy(module).double()

    def t(x):
        return torch.as_tensor(np.asarray(x, np.float64))

    mode = Float32Bound()
    with mode:
        y = (t(batch.y_past) - float(n.y_mean)) / float(n.y_std)
        past = (t(batch.past_real) - t(n.past_mean)) / t(n.past_std)
        sreal = (t(batch.static_real) - t(n.static_mean)) / t(n.static_std)
        cat = torch.as_tensor(np.asarray(batch.static_cat, np.int64))
        args = {"y_past": y, "past_real": past, "static_cat": cat, "static_real": sreal}
        names = [d.name for d in m64.describe_inputs()]
        out = m64(*(args[k] for k in names)) * float(n.y_std) + float(n.y_mean)
    prm = list(m64.parameters()) if params else []
    return out.detach().numpy(), mode.sigma(out, prm)
