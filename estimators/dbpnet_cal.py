"""DBPnet-Cal: DBPnet (:mod:`estimators.dbpnet`, unchanged) with an aleatoric head, calibrated on validation runs.

The paper's DBPnet reports only the epistemic spread (weight posterior and NS-Dropout); with the
KL over |D| = 40 000 samples that spread is a small fraction of the error, so its intervals cover
far less than their nominal level. DBPnet-Cal keeps the whole network (DPC encoder, mean-field
Bayesian MLP, NS-Dropout, KL(Q || P) / |D|, physics loss) and widens the Bayesian output layer
from 4 to 8 units: per wheel a location mu and the log of the squared scale of the observation noise,
``log s^2 = min(m + softplus(raw - m), 10)`` (a smooth floor m = ``min_log_var``, a cap against overflow).

Likelihood per row (standardised loads), averaged over the K weight samples, then the physics
term of DBPnet on the means, ``+ w_p ||mu - f||^2``, and KL(Q || P) / |D| per mini-batch:

* ``gaussian``: the heteroscedastic Gaussian NLL ``sum_w 1/2 (log s^2 + (y - mu)^2 / s^2)``
  (Kendall and Gal 2017), noise variance ``sigma_a^2 = s^2``. It replaces DBPnet's fixed data weight
  w_d = 1 / (2 sigma_u^2) by a learned s(x) per row, so ``w_d`` is not used.
* ``beta-nll``: the same NLL with every term weighted by ``stopgrad(s^(2 beta))`` (Seitzer et
  al. 2022, beta = 0.5 by default), which stops the fit of the mean from starving where the
  learned noise is large.
* ``student-t``: the NLL of a Student-t with location mu, scale s and ``nu`` degrees of freedom
  (``torch.distributions.StudentT``), heavy-tailed, so single large errors (a pothole, a kerb strike)
  pull the mean and the scale far less than under the Gaussian (the t is a Gaussian whose precision
  is Gamma-distributed). ``nu`` is fixed by the config (default 5), not learned, and must exceed 2
  so that the noise variance ``sigma_a^2 = nu / (nu - 2) s^2`` exists.

Training clips every mini-batch's gradient to the norm ``clip_norm`` (default 1.0; None: off) before
Adam's step. Where the learned scale s is near its floor, one large error gives a gradient of
(y - mu)^2 / s^2, thousands of times the usual: on the default normal data, unclipped, the training
loss jumped within one epoch on all three seeds (seed 0: from -8.9 to 9.7e5) and never recovered, and
early stopping kept the epoch-3-to-5 models (a 136 N seed). Clipped, the same fit (seed 2) trains on without a jump and its
best validation RMSE falls from 84.0 to 76.5 N in 14 epochs.

Predictive distribution: the mixture over the S weight / NS-Dropout draws of the noise distribution
around mu_s, ``mean = (1/S) sum_s mu_s``, ``var = (1/S) sum_s (mu_s - mean)^2 + (1/S) sum_s sigma_a,s^2``
(epistemic + aleatoric, sigma_a^2 the noise *variance* above, for the t ``nu / (nu - 2) s^2``). It is
computed exactly through DBPnet's own sample pipeline: every draw s gives the two points
``mu_s +- sigma_a,s``, whose 2S-point mean and spread are exactly that mean and variance (the cross
terms cancel), so batch and online prediction and DBPnet's std code serve it unchanged.
``Prediction.std`` carries only these two moments and everything downstream (the benchmark's
intervals, NLL, variance scaling) reads it as a Gaussian: for the t head that is the Gaussian of the
t-mixture's variance, wider than the t in the centre and thinner in the far tails (nu = 5: its 50 %
interval is 1.19x the t's, its 99 % interval 0.83x); the benchmark's conformal step, which takes the
shape from validation scores, corrects that.

Validation, split by runs (:func:`split_validation_runs`): the validation runs are grouped by
(vehicle, scenario), shuffled within each group by the config's seed and dealt alternately, half to
DBPnet's early stopping and half to the calibration, so the scale is fitted on runs the model was
never selected on. With one validation run both use it (``val_split_.shared``). ``val_split_``
records which runs did what; the split does not depend on ``calibrate``, so ``calibrate=False``
trains the identical network. (The benchmark's hyperparameter search, :mod:`benchmark.search`, and its
conformal step still read every validation run.)

Calibration (``calibrate``): variance scaling on the calibration runs (:class:`estimators.calibration.Calibrator`,
one factor per wheel, runs weighted equally), fitted after training; ``predict`` and ``online()``
return the scaled std. Without validation frames it is the uncalibrated mixture. The benchmark's
conformal step (``bench run``) applies on top of this std, like on any estimator's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import nn
from torch.nn import functional as F

from datagen.schema import RUN_KEY, TARGETS, VEHICLE_KEY
from estimators.base import Prediction, ProgressFn, register
from estimators.calibration import CalibratedOnline, Calibrator
from estimators.dbpnet import DBPnet, DBPnetConfig, DBPnetNetwork, OnlineDBPnet
from estimators.features import InputSpec
from estimators.physics import PhysicsFn
from estimators.training import Batch, squared_error
from estimators.variational import sample_var
from suspension_sim.seeding import name_key

LIKELIHOODS = ("gaussian", "beta-nll", "student-t")
MAX_LOG_VAR = 10.0  # cap of log s^2 (standardised): s <= 148 target stds
STRATA = (VEHICLE_KEY, "scenario")  # validation runs are split within each of these groups (those the frames have)


@dataclass(frozen=True)
class DBPnetCalConfig(DBPnetConfig):
    """DBPnet's settings plus the aleatoric likelihood and the validation calibration (``w_d`` unused, see module)."""

    likelihood: str = "gaussian"  # or "beta-nll", "student-t"
    beta: float = 0.5  # beta of beta-NLL
    nu: float = 5.0  # degrees of freedom of the student-t likelihood, fixed, > 2 (the noise variance nu / (nu - 2) s^2)
    min_log_var: float = -9.0  # smooth floor of log s^2 (standardised): s >= 0.011 target std
    calibrate: bool = True  # variance scaling on the calibration half of the validation runs
    clip_norm: float | None = 1.0  # largest gradient norm of a mini-batch step (None: no clipping), module docstring


@dataclass(frozen=True)
class ValidationSplit:
    """Validation run ids used for early stopping and for the variance scale (disjoint unless ``shared``)."""

    early_stopping: tuple[str, ...]
    calibration: tuple[str, ...]

    @property
    def shared(self) -> bool:
        """Both use the same runs (the fallback for a single validation run)."""
        return self.early_stopping == self.calibration

    def state(self) -> dict[str, list[str]]:
        return {"early_stopping": list(self.early_stopping), "calibration": list(self.calibration)}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> "ValidationSplit":
        return cls(tuple(map(str, state["early_stopping"])), tuple(map(str, state["calibration"])))


def split_validation_runs(val: pd.DataFrame, seed: int) -> ValidationSplit:
    """Deal the runs of ``val`` to early stopping and calibration (module docstring), deterministically from ``seed``.

    Runs are grouped by the :data:`STRATA` columns ``val`` has, shuffled within each group, and the
    concatenated groups are dealt alternately (first to early stopping), so every group sends about
    half its runs to each side and odd groups alternate which side gets the extra run."""
    strata = [c for c in STRATA if c in val.columns]
    runs = val[[RUN_KEY, *strata]].astype(str).drop_duplicates(RUN_KEY).sort_values([*strata, RUN_KEY])
    ids = runs[RUN_KEY].tolist()
    if len(ids) == 1:
        return ValidationSplit(tuple(ids), tuple(ids))
    rng = np.random.default_rng([name_key("dbpnet-cal validation split"), seed])
    groups = runs.groupby(strata, sort=True)[RUN_KEY] if strata else [(None, runs[RUN_KEY])]
    dealt = [run for _, group in groups for run in rng.permutation(group.to_numpy())]
    return ValidationSplit(tuple(sorted(dealt[0::2])), tuple(sorted(dealt[1::2])))


def split_heads(out: torch.Tensor, min_log_var: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(S, B, 8) network outputs -> locations (S, B, 4) and log squared scales (S, B, 4), floored smoothly and capped
    at :data:`MAX_LOG_VAR` (far outside the training data, e.g. an unseen vehicle, the raw output overflowed exp)."""
    mu, raw = out[..., :4], out[..., 4:]
    return mu, (min_log_var + F.softplus(raw - min_log_var)).clamp(max=MAX_LOG_VAR)


def heteroscedastic_nll(mu: torch.Tensor, log_var: torch.Tensor, target: torch.Tensor, beta: float) -> torch.Tensor:
    """(B,) sum over wheels of 1/2 (log var + (y - mu)^2 / var), weighted by stopgrad(var^beta) for beta > 0,
    averaged over the S samples."""
    nll = 0.5 * (log_var + (target - mu).square() * torch.exp(-log_var))
    if beta > 0.0:
        nll = nll * torch.exp(beta * log_var).detach()
    return nll.sum(dim=-1).mean(dim=0)


def student_t_nll(mu: torch.Tensor, log_var: torch.Tensor, target: torch.Tensor, nu: float) -> torch.Tensor:
    """(B,) sum over wheels of -log t_nu(y; mu, s) with s^2 = exp(log_var), averaged over the S samples."""
    t = torch.distributions.StudentT(torch.tensor(nu, dtype=mu.dtype, device=mu.device), mu, torch.exp(0.5 * log_var),
                                     validate_args=False)
    return -t.log_prob(target).sum(dim=-1).mean(dim=0)


def variance_factor(likelihood: str, nu: float) -> float:
    """Noise variance over s^2: nu / (nu - 2) for the Student-t, 1 for the Gaussian likelihoods."""
    return nu / (nu - 2.0) if likelihood == "student-t" else 1.0


def moment_points(out: torch.Tensor, min_log_var: float, var_factor: float = 1.0) -> torch.Tensor:
    """(2S, B, 4) points mu_s +- sigma_a,s, sigma_a^2 = ``var_factor`` s^2, whose mean and spread are the mixture's
    (module docstring)."""
    mu, log_var = split_heads(out, min_log_var)
    sd = torch.exp(0.5 * log_var) * var_factor**0.5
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
        if not self.config.nu > 2.0:
            raise ValueError(f"{self.name}: nu must exceed 2 (the Student-t's variance exists only then), got {self.config.nu}")
        if self.config.clip_norm is not None and not self.config.clip_norm > 0.0:
            raise ValueError(f"{self.name}: clip_norm must be positive or None, got {self.config.clip_norm}")

    def _build(self, n_in: int) -> nn.Module:
        return DBPnetNetwork(n_in, self.config, n_out=8)

    def _draws(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int, generator: torch.Generator | None,
               mode: str) -> torch.Tensor:
        out = super()._draws(x, x_prev, n_samples, generator, mode)
        c = self.config
        return out if mode == "train" else moment_points(out, c.min_log_var, variance_factor(c.likelihood, c.nu))

    def _sample_loss(self, out: torch.Tensor, batch: Batch) -> torch.Tensor:
        c = self.config
        mu, log_var = split_heads(out, c.min_log_var)
        if c.likelihood == "student-t":
            loss = student_t_nll(mu, log_var, batch.y, c.nu)
        else:
            loss = heteroscedastic_nll(mu, log_var, batch.y, c.beta if c.likelihood == "beta-nll" else 0.0)
        if batch.f is not None:
            loss = loss + c.w_p * squared_error(mu, batch.f)
        return loss

    def _before_step(self) -> None:
        if self.config.clip_norm is not None:
            nn.utils.clip_grad_norm_(self.net_.parameters(), self.config.clip_norm)

    def _std(self, out: torch.Tensor) -> torch.Tensor:
        """Epistemic + aleatoric std from the moment points (also without Bayesian weights)."""
        return sample_var(out).sqrt_()

    def fit(self, train: pd.DataFrame, val: pd.DataFrame | None = None, progress: ProgressFn | None = None, *,
            physics: PhysicsFn | None = None) -> "DBPnetCal":
        """DBPnet's training with the aleatoric likelihood and early stopping on one half of the ``val`` runs, then
        variance scaling on the other half (if ``calibrate``); the split is ``val_split_`` (module docstring)."""
        self.val_split_: ValidationSplit | None = None
        stop_val = cal_val = None
        if val is not None and len(val):
            self.val_split_ = split_validation_runs(val, self.config.seed)
            runs = val[RUN_KEY].astype(str)
            stop_val = val[runs.isin(self.val_split_.early_stopping).to_numpy()]
            cal_val = val[runs.isin(self.val_split_.calibration).to_numpy()]
        super().fit(train, stop_val, progress, physics=physics)
        self.calibrator_: Calibrator | None = None
        if self.config.calibrate and cal_val is not None:
            self.calibrator_ = Calibrator.fit(cal_val[list(TARGETS)].to_numpy(float), super().predict(cal_val),
                                              cal_val[RUN_KEY].to_numpy(), "variance-scaling")
        return self

    def predict(self, frames: pd.DataFrame) -> Prediction:
        pred = super().predict(frames)
        return pred if self.calibrator_ is None else self.calibrator_.prediction(pred)

    def online(self, spec: InputSpec | None = None) -> OnlineDBPnet | CalibratedOnline:
        """DBPnet's online predictor, its std scaled as in ``predict``."""
        inner = super().online(spec)
        return inner if self.calibrator_ is None else CalibratedOnline(inner, self.calibrator_)

    def _state(self) -> dict[str, Any]:
        return {**super()._state(), "calibrator": None if self.calibrator_ is None else self.calibrator_.state(),
                "val_split": None if self.val_split_ is None else self.val_split_.state()}

    def _restore(self, state: dict[str, Any]) -> None:
        super()._restore(state)
        self.calibrator_ = None if state["calibrator"] is None else Calibrator.from_state(state["calibrator"])
        self.val_split_ = None if state["val_split"] is None else ValidationSplit.from_state(state["val_split"])
