"""DBPnet-Cal: DBPnet (:mod:`estimators.dbpnet`, unchanged) with an aleatoric head, calibrated on validation runs.

The paper's DBPnet reports only the epistemic spread (weight posterior and NS-Dropout); with the
KL over |D| = 40 000 samples that spread is a small fraction of the error, so its intervals cover
far less than their nominal level. DBPnet-Cal keeps the whole network (DPC encoder, mean-field
Bayesian MLP, NS-Dropout, KL(Q || P) / |D|, physics loss) and widens the Bayesian output layer
from 4 to 8 units: per wheel a mean mu and a log-variance of the observation noise,
``log sigma_a^2 = min(m + softplus(raw - m), 10)`` (a smooth floor m = ``min_log_var``, a cap against overflow).

Likelihood per row (standardised loads), averaged over the K weight samples, then the physics
term of DBPnet on the means, ``+ w_p ||mu - f||^2``, and KL(Q || P) / |D| per mini-batch:

* ``gaussian``: the heteroscedastic Gaussian NLL ``sum_w 1/2 (log sigma_a^2 + (y - mu)^2 / sigma_a^2)``
  (Kendall and Gal 2017). It replaces DBPnet's fixed data weight w_d = 1 / (2 sigma_u^2) by a learned
  sigma_a(x) per row, so ``w_d`` is not used.
* ``beta-nll``: the same NLL with every term weighted by ``stopgrad(sigma_a^(2 beta))`` (Seitzer et
  al. 2022, beta = 0.5 by default), which stops the fit of the mean from starving where the
  learned noise is large.

Predictive distribution: the mixture over the S weight / NS-Dropout draws of N(mu_s, sigma_a,s^2),
``mean = (1/S) sum_s mu_s``, ``var = (1/S) sum_s (mu_s - mean)^2 + (1/S) sum_s sigma_a,s^2``
(epistemic + aleatoric). It is computed exactly through DBPnet's own sample pipeline: every draw s
gives the two points ``mu_s +- sigma_a,s``, whose 2S-point mean and spread are exactly that mean and
variance (the cross terms cancel), so batch and online prediction and DBPnet's std code serve it
unchanged.

Calibration (``calibrate``): variance scaling on the validation runs (:class:`estimators.calibration.Calibrator`,
one factor per wheel, runs weighted equally), fitted after training; ``predict`` and ``online()``
return the scaled std. Without validation frames it is the uncalibrated mixture. Validation is
also DBPnet's early-stopping set, so the factor is fitted on data the model was selected on (a
mild optimism, as for the EKF's validation rescaling). The benchmark's conformal step
(``bench run``) applies on top of this std, like on any estimator's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pandas as pd
import torch
from torch import nn
from torch.nn import functional as F

from datagen.schema import RUN_KEY, TARGETS
from estimators.base import Prediction, ProgressFn, register
from estimators.calibration import CalibratedOnline, Calibrator
from estimators.dbpnet import DBPnet, DBPnetConfig, DBPnetNetwork, OnlineDBPnet
from estimators.features import InputSpec
from estimators.physics import PhysicsFn
from estimators.training import Batch, squared_error
from estimators.variational import sample_var

LIKELIHOODS = ("gaussian", "beta-nll")
MAX_LOG_VAR = 10.0  # cap of log sigma_a^2 (standardised): sigma_a <= 148 target stds


@dataclass(frozen=True)
class DBPnetCalConfig(DBPnetConfig):
    """DBPnet's settings plus the aleatoric likelihood and the validation calibration (``w_d`` unused, see module)."""

    likelihood: str = "gaussian"  # or "beta-nll"
    beta: float = 0.5  # beta of beta-NLL
    min_log_var: float = -9.0  # smooth floor of log sigma_a^2 (standardised): sigma_a >= 0.011 target std
    calibrate: bool = True  # variance scaling on the validation runs


def split_heads(out: torch.Tensor, min_log_var: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(S, B, 8) network outputs -> means (S, B, 4) and log-variances (S, B, 4), floored smoothly and capped at
    :data:`MAX_LOG_VAR` (far outside the training data, e.g. an unseen vehicle, the raw output overflowed exp)."""
    mu, raw = out[..., :4], out[..., 4:]
    return mu, (min_log_var + F.softplus(raw - min_log_var)).clamp(max=MAX_LOG_VAR)


def heteroscedastic_nll(mu: torch.Tensor, log_var: torch.Tensor, target: torch.Tensor, beta: float) -> torch.Tensor:
    """(B,) sum over wheels of 1/2 (log var + (y - mu)^2 / var), weighted by stopgrad(var^beta) for beta > 0,
    averaged over the S samples."""
    nll = 0.5 * (log_var + (target - mu).square() * torch.exp(-log_var))
    if beta > 0.0:
        nll = nll * torch.exp(beta * log_var).detach()
    return nll.sum(dim=-1).mean(dim=0)


def moment_points(out: torch.Tensor, min_log_var: float) -> torch.Tensor:
    """(2S, B, 4) points mu_s +- sigma_a,s whose mean and spread are the mixture's (module docstring)."""
    mu, log_var = split_heads(out, min_log_var)
    sd = torch.exp(0.5 * log_var)
    return torch.cat([mu + sd, mu - sd], dim=0)


@register
class DBPnetCal(DBPnet):
    """DBPnet with a heteroscedastic aleatoric head and validation variance scaling (module docstring)."""

    name = "dbpnet-cal"
    config_class = DBPnetCalConfig
    config: DBPnetCalConfig

    def __init__(self, config: DBPnetCalConfig | None = None, **overrides: Any) -> None:
        super().__init__(config, **overrides)
        if self.config.likelihood not in LIKELIHOODS:
            raise ValueError(f"{self.name}: unknown likelihood '{self.config.likelihood}'; valid: {', '.join(LIKELIHOODS)}")

    def _build(self, n_in: int) -> nn.Module:
        return DBPnetNetwork(n_in, self.config, n_out=8)

    def _draws(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int, generator: torch.Generator | None,
               mode: str) -> torch.Tensor:
        out = super()._draws(x, x_prev, n_samples, generator, mode)
        return out if mode == "train" else moment_points(out, self.config.min_log_var)

    def _sample_loss(self, out: torch.Tensor, batch: Batch) -> torch.Tensor:
        c = self.config
        mu, log_var = split_heads(out, c.min_log_var)
        loss = heteroscedastic_nll(mu, log_var, batch.y, c.beta if c.likelihood == "beta-nll" else 0.0)
        if batch.f is not None:
            loss = loss + c.w_p * squared_error(mu, batch.f)
        return loss

    def _std(self, out: torch.Tensor) -> torch.Tensor:
        """Epistemic + aleatoric std from the moment points (also without Bayesian weights)."""
        return sample_var(out).sqrt_()

    def fit(self, train: pd.DataFrame, val: pd.DataFrame | None = None, progress: ProgressFn | None = None, *,
            physics: PhysicsFn | None = None) -> "DBPnetCal":
        """DBPnet's training with the aleatoric likelihood, then variance scaling on ``val`` (if given and ``calibrate``)."""
        super().fit(train, val, progress, physics=physics)
        self.calibrator_: Calibrator | None = None
        if self.config.calibrate and val is not None and len(val):
            self.calibrator_ = Calibrator.fit(val[list(TARGETS)].to_numpy(float), super().predict(val), val[RUN_KEY].to_numpy(),
                                              "variance-scaling")
        return self

    def predict(self, frames: pd.DataFrame) -> Prediction:
        pred = super().predict(frames)
        return pred if self.calibrator_ is None else self.calibrator_.prediction(pred)

    def online(self, spec: InputSpec | None = None) -> OnlineDBPnet | CalibratedOnline:
        """DBPnet's online predictor, its std scaled as in ``predict``."""
        inner = super().online(spec)
        return inner if self.calibrator_ is None else CalibratedOnline(inner, self.calibrator_)

    def _state(self) -> dict[str, Any]:
        return {**super()._state(), "calibrator": None if self.calibrator_ is None else self.calibrator_.state()}

    def _restore(self, state: dict[str, Any]) -> None:
        super()._restore(state)
        self.calibrator_ = None if state["calibrator"] is None else Calibrator.from_state(state["calibrator"])
