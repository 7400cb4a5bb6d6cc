"""B-PINN (Yang, Meng and Karniadakis 2021): a Bayesian PINN fitted by mean-field variational inference.

The network's weights have the mean-field Gaussian posterior of :class:`estimators.bayes.BayesLinear`
(no DPC, no NS-Dropout). The likelihood is the paper's physics-informed Gaussian likelihood
P(D | theta) = P(D_u | theta) P(D_f | theta): the measured loads ``u ~ N(u~(x; theta), sigma_u^2)``
and the physics residual ``u~ - f(x; lambda) ~ N(0, sigma_f^2)`` per wheel (:mod:`estimators.physics`),
with sigma_u, sigma_f learned by maximising the ELBO (type-II maximum likelihood) or fixed
(``learn_noise=False``). Per mini-batch B the loss is the negative ELBO over |D|:

    (1/K) sum_k (1/|B|) sum_B [ sum_w (u~ - u)^2 / (2 sigma_u^2) + log sigma_u
                              + sum_w (u~ - f)^2 / (2 sigma_f^2) + log sigma_f ] + KL(Q || P) / |D|,

with K weight samples theta^(k) = mu + ln(1 + exp(rho)) eps per mini-batch (eq. vi_loss by Monte
Carlo). Prediction draws S weight samples; ``std`` is the total predictive standard deviation
``sqrt(var_S(u~) + sigma_u^2)``: the spread of the S networks (epistemic) plus the learned
observation noise (aleatoric), i.e. the predictive distribution of a new measured load. What
B-PINN shares with DBPnet (K training samples, S prediction samples, the KL term) is
:class:`estimators.variational.VariationalEstimator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from estimators.base import register
from estimators.bayes import BayesMLP
from estimators.online import NetForward
from estimators.training import Batch
from estimators.variational import VariationalEstimator, VIConfig, sample_var


@dataclass(frozen=True)
class BPINNConfig(VIConfig):
    """Observation and residual noise (standardised load units) of the physics-informed likelihood."""

    sigma_u: float = 0.1  # initial (or fixed) std of the measured loads
    sigma_f: float = 0.3  # initial (or fixed) std of the physics residual
    learn_noise: bool = True


class BPINNNetwork(nn.Module):
    """The Bayesian MLP and the log noise scales log sigma_u, log sigma_f (one per wheel)."""

    def __init__(self, mlp: BayesMLP, sigma_u: float, sigma_f: float, learn_noise: bool) -> None:
        super().__init__()
        self.mlp = mlp
        self.log_sigma_u = nn.Parameter(torch.full((4,), math.log(sigma_u)), requires_grad=learn_noise)
        self.log_sigma_f = nn.Parameter(torch.full((4,), math.log(sigma_f)), requires_grad=learn_noise)


def gaussian_nll(out: torch.Tensor, target: torch.Tensor, log_sigma: torch.Tensor) -> torch.Tensor:
    """(B,) sum over wheels of (out - target)^2 / (2 sigma^2) + log sigma, averaged over the S samples."""
    z = (out - target) * torch.exp(-log_sigma)
    return (0.5 * z.square() + log_sigma).sum(dim=-1).mean(dim=0)


@register
class BPINN(VariationalEstimator):
    """Bayesian PINN by mean-field VI with a Gaussian likelihood on data and physics residual."""

    name = "bpinn"
    config_class = BPINNConfig
    config: BPINNConfig

    def _build(self, n_in: int) -> nn.Module:
        c = self.config
        mlp = BayesMLP(n_in, c.hidden, 4, bayesian=True, activation=c.activation, prior_std=c.prior_std, rho0=c.rho0)
        return BPINNNetwork(mlp, c.sigma_u, c.sigma_f, c.learn_noise)

    def _forward(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int, generator: torch.Generator | None,
                 training: bool) -> torch.Tensor:
        return self.net_.mlp(x, n_samples, generator)

    def _sample_loss(self, out: torch.Tensor, batch: Batch) -> torch.Tensor:
        loss = gaussian_nll(out, batch.y, self.net_.log_sigma_u)
        if batch.f is not None:
            loss = loss + gaussian_nll(out, batch.f, self.net_.log_sigma_f)
        return loss

    def _std(self, out: torch.Tensor) -> torch.Tensor:
        """Total predictive std: sqrt(var over the S samples + sigma_u^2) (module docstring)."""
        return torch.sqrt(sample_var(out) + torch.exp(2.0 * self.net_.log_sigma_u))

    def _online_forward(self) -> NetForward:
        """The S weight sets of ``predict`` (its generator, seeded from the config) drawn once: one row is
        S small matmuls, no per-row draws."""
        self.net_.eval()
        gen = torch.Generator(device=self.device()).manual_seed(self.config.seed + 1)
        with torch.inference_mode():
            draws = self.net_.mlp.draw(self._predict_samples(), gen)
        mlp = self.net_.mlp
        return lambda x, x_prev: mlp.forward_drawn(x, draws)
