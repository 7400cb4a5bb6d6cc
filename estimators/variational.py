"""Mean-field variational inference shared by B-PINN and DBPnet: K training samples, S prediction samples, KL.

:class:`VariationalEstimator` is a :class:`estimators.training.PhysicsInformedEstimator` whose
network holds a :class:`estimators.bayes.BayesMLP`: each mini-batch averages its loss over K
weight samples and adds ``KL(Q || P) / |D|`` once; prediction draws S weight samples, and the
standardised std is their spread (:func:`sample_var`). Networks without stochastic layers (the
"w/o Bayesian" ablation) use one sample everywhere and no std. Nothing here is registered.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from estimators.base import EstimatorConfig
from estimators.bayes import BayesMLP
from estimators.training import NetConfig, PhysicsInformedEstimator


@dataclass(frozen=True)
class VIConfig(NetConfig):
    """Mean-field variational inference: prior, initial rho, K training and S prediction samples."""

    prior_std: float = 1.0
    rho0: float = -5.0  # initial sigma = ln(1 + e^-5) = 0.0067, about a tenth of a typical |mu| at initialisation (B-PINN; DBPnet: its own)
    train_samples: int = 2  # K
    predict_samples: int = 32  # S
    val_samples: int = 4  # weight samples for the early-stopping RMSE
    patience: int = 12  # the validation RMSE of S = val_samples weight draws is noisy: 6 stopped B-PINN 3 % short


def sample_var(out: torch.Tensor) -> torch.Tensor:
    """(1/S) sum_s (out_s - mean)^2 over the sample axis 0 (written out: torch.var over dim 0 is ~20x slower on CPU)."""
    return (out - out.mean(dim=0)).square().mean(dim=0)


class VariationalEstimator(PhysicsInformedEstimator):
    """K weight samples per mini-batch, S at prediction, KL(Q || P) / |D| once per mini-batch."""

    probabilistic = True
    config_class: ClassVar[type[EstimatorConfig]] = VIConfig
    config: VIConfig

    def _bayes_mlp(self) -> BayesMLP:
        """The Bayesian part of the network (holds the weights whose KL is taken)."""
        return self.net_.mlp

    def _stochastic(self) -> bool:
        return self._bayes_mlp().stochastic

    def _regulariser(self, n_train: int) -> torch.Tensor:
        return self._bayes_mlp().kl() / n_train

    def _train_samples(self) -> int:
        return self.config.train_samples if self._stochastic() else 1

    def _predict_samples(self) -> int:
        return self.config.predict_samples if self._stochastic() else 1

    def _val_samples(self) -> int:
        return self.config.val_samples if self._stochastic() else 1

    def _std(self, out: torch.Tensor) -> torch.Tensor | None:
        """Algorithm 1, Phase III: sigma^2 = (1/S) sum_s (u~(s) - mu)^2."""
        return sample_var(out).sqrt_() if self._stochastic() else None
