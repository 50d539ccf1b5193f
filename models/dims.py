"""Sizes fixed by the data (no torch): shared by the torch modules and the NumPy inference."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ModelDims:
    """Sizes fixed by the data: context k, horizon h, quantile levels, feature counts."""

    context_length: int
    horizon: int
    quantiles: tuple[float, ...]
    n_past_real: int
    static_cardinalities: tuple[int, ...]
    n_static_real: int

    @property
    def n_quantiles(self) -> int:
        return len(self.quantiles)

    @property
    def median_index(self) -> int:
        """Index of the 0.5 level (the anchor of the non-crossing head)."""
        return min(range(len(self.quantiles)), key=lambda i: abs(self.quantiles[i] - 0.5))


def noncrossing_matrix(n_quantiles: int, median_index: int):
    """The signed triangular (Q, Q) matrix M of the non-crossing head: q = raw_m +
    softplus(raw) @ M; row m is zero, levels above m add increments, levels below subtract."""
    import numpy as np

    m = median_index
    cum = np.zeros((n_quantiles, n_quantiles), np.float32)
    for j in range(n_quantiles):
        for i in range(n_quantiles):
            if m < i <= j:
                cum[i, j] = 1.0
            elif j <= i < m:
                cum[i, j] = -1.0
    return cum
