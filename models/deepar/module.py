"""DeepAR (Salinas et al. 2020): autoregressive RNN with a parametric likelihood.

As in the study, DeepAR sees the target and the static covariates only (no learned-component
outputs). Each step's input is [y_{t-1}, static vector]; the RNN output parameterises a Gaussian
or Student-t for y_t. Training maximises the likelihood over the whole window (teacher forcing);
forecasting draws N ancestral sample paths for all B windows as ONE batch (B * N rows) and reads
the quantiles off the samples.

The module is pure: the standard-normal noise comes in as an input (``noise`` (B, N, h, 2)), so
the eager and TorchScript paths give identical samples for the same noise. Student-t draws use
t = z * sqrt(nu / X) with X ~ chi^2(nu) from the Wilson-Hilferty approximation
X = nu (1 - 2/(9 nu) + z2 sqrt(2/(9 nu)))^3 (accurate for nu >= 2; nu is kept >= 2.5).
Shapes: B batch, k context, h horizon, H hidden, L layers, N samples, Q quantiles.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from models.config import ModelParams
from models.layers import InputDesc, ModelDims, StaticEmbedding
from models.losses import gaussian_nll, student_t_nll
from models.mqcnn.module import STATIC_DIM

MIN_NU = 2.5
MIN_SIGMA = 1e-3


class DeepARModule(nn.Module):
    """forward(y_past (B, k), static_cat (B, C), static_real (B, S), noise (B, N, h, 2))
    -> quantiles (B, h, Q), normalised, non-decreasing along Q."""

    def __init__(self, dims: ModelDims, params: ModelParams) -> None:
        super().__init__()
        self.dims, self.h, self.n_samples = dims, dims.horizon, params.n_samples
        self.student_t = params.likelihood == "student_t"
        self.lstm = params.cell == "lstm"
        n_static = len(dims.static_cardinalities) + dims.n_static_real
        self.static_emb = StaticEmbedding(dims.static_cardinalities, dims.n_static_real, STATIC_DIM)
        d_in = 1 + n_static * STATIC_DIM
        rnn = nn.LSTM if self.lstm else nn.GRU
        drop = params.dropout if params.rnn_layers > 1 else 0.0
        self.rnn = rnn(d_in, params.hidden_size, params.rnn_layers, batch_first=True, dropout=drop)
        self.proj = nn.Linear(params.hidden_size, 3)
        self.register_buffer("levels", torch.tensor(dims.quantiles, dtype=torch.float32))

    def describe_inputs(self, n_samples: int | None = None) -> tuple[InputDesc, ...]:
        n = self.n_samples if n_samples is None else n_samples
        return (
            InputDesc("y_past", ("B", self.dims.context_length), torch.float32),
            InputDesc(
                "static_cat",
                ("B", len(self.dims.static_cardinalities)),
                torch.int64,
                self.dims.static_cardinalities,
            ),
            InputDesc("static_real", ("B", self.dims.n_static_real), torch.float32),
            InputDesc("noise", ("B", n, self.h, 2), torch.float32),
        )

    def _params(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        raw = self.proj(out)
        mu = raw[..., 0]
        sigma = F.softplus(raw[..., 1]) + MIN_SIGMA
        nu = F.softplus(raw[..., 2]) + MIN_NU
        return mu, sigma, nu

    def _inputs(self, y: torch.Tensor, static: torch.Tensor) -> torch.Tensor:
        """(B', T) lagged targets and (B', d_s) static -> (B', T, 1 + d_s) RNN inputs."""
        t = y.shape[1]
        return torch.cat([y.unsqueeze(-1), static.unsqueeze(1).expand(-1, t, -1)], -1)

    def forward(
        self,
        y_past: torch.Tensor,
        static_cat: torch.Tensor,
        static_real: torch.Tensor,
        noise: torch.Tensor,
    ) -> torch.Tensor:
        b, n = y_past.shape[0], noise.shape[1]
        static = self.static_emb(static_cat, static_real).flatten(1)  # (B, d_s)
        out, state = self.rnn(self._inputs(y_past, static))
        mu, sigma, nu = self._params(out[:, -1])  # (B,) each: the first future step
        # one batch of B * N paths: repeat each window's state N times
        if self.lstm:
            state = (state[0].repeat_interleave(n, 1), state[1].repeat_interleave(n, 1))
        else:
            state = state.repeat_interleave(n, 1)
        static_n = static.repeat_interleave(n, 0)
        mu, sigma, nu = (p.repeat_interleave(n, 0) for p in (mu, sigma, nu))
        z = noise.reshape(b * n, self.h, 2)
        samples = []
        for i in range(self.h):
            eps = z[:, i, 0]
            if self.student_t:
                c = 2.0 / (9.0 * nu)
                chi = nu * torch.clamp(1.0 - c + z[:, i, 1] * torch.sqrt(c), min=0.05) ** 3
                eps = eps * torch.sqrt(nu / chi)
            y = mu + sigma * eps  # (B * N,)
            samples.append(y)
            if i + 1 < self.h:
                out, state = self.rnn(self._inputs(y.unsqueeze(1), static_n), state)
                mu, sigma, nu = self._params(out[:, -1])
        paths = torch.stack(samples, 1).view(b, n, self.h)
        return torch.quantile(paths, self.levels, dim=1).permute(1, 2, 0)  # (B, h, Q)

    def training_loss(
        self, inputs: dict[str, torch.Tensor], y_future: torch.Tensor
    ) -> torch.Tensor:
        """Mean NLL of y_1..y_{k+h-1} given the previous step, over the whole window."""
        static = self.static_emb(inputs["static_cat"], inputs["static_real"]).flatten(1)
        z = torch.cat([inputs["y_past"], y_future], 1)
        out, _ = self.rnn(self._inputs(z[:, :-1], static))
        mu, sigma, nu = self._params(out)
        if self.student_t:
            return student_t_nll(z[:, 1:], mu, sigma, nu)
        return gaussian_nll(z[:, 1:], mu, sigma)
