"""Training losses: pinball (quantile) loss and the DeepAR likelihoods' negative log-likelihood."""

from __future__ import annotations

import math

import torch


def pinball_loss(
    pred: torch.Tensor, target: torch.Tensor, quantiles: tuple[float, ...]
) -> torch.Tensor:
    """Mean quantile loss QL(y, y_hat, q) = q (y - y_hat)_+ + (1 - q)(y_hat - y)_+.

    ``pred`` (B, h, Q), ``target`` (B, h); averaged over B, h and Q.
    """
    q = torch.tensor(quantiles, dtype=pred.dtype, device=pred.device)
    diff = target.unsqueeze(-1) - pred
    return torch.maximum(q * diff, (q - 1.0) * diff).mean()


def gaussian_nll(y: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Mean negative log-likelihood of ``y`` under N(mu, sigma^2); all shapes equal."""
    z = (y - mu) / sigma
    return (0.5 * z * z + torch.log(sigma) + 0.5 * math.log(2 * math.pi)).mean()


def student_t_nll(
    y: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor, nu: torch.Tensor
) -> torch.Tensor:
    """Mean negative log-likelihood of ``y`` under a location-scale Student-t (nu dof)."""
    z = (y - mu) / sigma
    log_norm = (
        torch.lgamma((nu + 1) / 2)
        - torch.lgamma(nu / 2)
        - 0.5 * torch.log(nu * math.pi)
        - torch.log(sigma)
    )
    return -(log_norm - (nu + 1) / 2 * torch.log1p(z * z / nu)).mean()
