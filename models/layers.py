"""Building blocks shared by the four modules: the input description and the quantile head.

Every module takes the same normalised tensors (see :func:`describe_inputs`), so tests, dummy
batches, TorchScript tracing and the runtime build their inputs from one spec.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from models.dims import ModelDims, noncrossing_matrix

__all__ = [
    "ModelDims",
    "InputDesc",
    "describe_inputs",
    "dummy_inputs",
    "StaticEmbedding",
    "NonCrossingQuantiles",
]


class InputDesc(NamedTuple):
    """One model input: ``shape`` uses the string "B" for the batch axis; ``high`` is the
    exclusive upper bound of each integer column (category cardinalities), else None."""

    name: str
    shape: tuple
    dtype: torch.dtype
    high: tuple[int, ...] | None = None


def describe_inputs(dims: ModelDims, use_past_real: bool = True) -> tuple[InputDesc, ...]:
    """The inputs every module's ``forward`` takes, in order, normalised:

    - ``y_past`` (B, k) float32: past safety metric;
    - ``past_real`` (B, k, P) float32: past learned-component outputs (P may be 0 for DeepAR);
    - ``static_cat`` (B, C) int64: category codes;
    - ``static_real`` (B, S) float32: static reals.
    """
    k = dims.context_length
    p = dims.n_past_real if use_past_real else 0
    return (
        InputDesc("y_past", ("B", k), torch.float32),
        InputDesc("past_real", ("B", k, p), torch.float32),
        InputDesc(
            "static_cat",
            ("B", len(dims.static_cardinalities)),
            torch.int64,
            dims.static_cardinalities,
        ),
        InputDesc("static_real", ("B", dims.n_static_real), torch.float32),
    )


def dummy_inputs(
    descs: tuple[InputDesc, ...], batch_size: int, seed: int = 0
) -> tuple[torch.Tensor, ...]:
    """Random tensors matching ``descs`` (category codes within their cardinalities)."""
    gen = torch.Generator().manual_seed(seed)
    out = []
    for d in descs:
        shape = tuple(batch_size if s == "B" else s for s in d.shape)
        if d.dtype == torch.int64:
            cols = [torch.randint(0, hi, shape[:-1] + (1,), generator=gen) for hi in d.high or ()]
            out.append(torch.cat(cols, dim=-1) if cols else torch.zeros(shape, dtype=torch.int64))
        else:
            out.append(torch.randn(shape, generator=gen, dtype=d.dtype))
    return tuple(out)


class StaticEmbedding(nn.Module):
    """Static categories and reals -> one vector per variable.

    ``forward(static_cat (B, C), static_real (B, S)) -> (B, C + S, d)``. Category tables are
    concatenated into one embedding with per-variable offsets (one lookup, no Python loop).
    """

    def __init__(self, cardinalities: tuple[int, ...], n_real: int, d: int) -> None:
        super().__init__()
        offsets = torch.tensor([0, *cardinalities[:-1]], dtype=torch.int64).cumsum(0)
        self.register_buffer(
            "offsets", offsets if cardinalities else torch.zeros(0, dtype=torch.int64)
        )
        self.cat = nn.Embedding(max(1, sum(cardinalities)), d)
        self.real_w = nn.Parameter(torch.randn(n_real, d) * 0.1)
        self.real_b = nn.Parameter(torch.zeros(n_real, d))

    def forward(self, static_cat: torch.Tensor, static_real: torch.Tensor) -> torch.Tensor:
        cat = self.cat(static_cat + self.offsets)
        real = static_real.unsqueeze(-1) * self.real_w + self.real_b
        return torch.cat([cat, real], dim=1)


class NonCrossingQuantiles(nn.Module):
    """Raw head outputs (..., Q) -> quantiles non-decreasing along the last axis.

    The median is free; levels above it add cumulative softplus increments, levels below it
    subtract them, so q_i <= q_{i+1} holds by construction (no sort, no crossing penalty).
    The cumulative sums are one matmul with a fixed signed triangular matrix ``M`` (Q, Q):
    q = raw_m + softplus(raw) @ M, where row m of M is zero.
    """

    def __init__(self, n_quantiles: int, median_index: int) -> None:
        super().__init__()
        m = median_index
        cum = torch.from_numpy(noncrossing_matrix(n_quantiles, m))
        self.register_buffer("cum", cum, persistent=False)
        self.m = m

    def forward(self, raw: torch.Tensor) -> torch.Tensor:
        return raw[..., self.m : self.m + 1] + nn.functional.softplus(raw) @ self.cum
