"""``sllm-residual``: the SLLM's estimate plus a learned correction, with a heteroscedastic uncertainty.

Beyond the paper: the grey-box baseline an engineer would build first. The physics estimate
``f(x; lambda)`` of the SLLM (:mod:`estimators.physics`, the ``sllm`` estimator's loads) is kept, and a
small MLP learns what it misses::

    u~(x) = f(x; lambda) + r(x),      [r, s] = MLP([x_t, f(x; lambda)])   (standardised residual units)

on the paper's inputs x_t (:mod:`estimators.features`) and the four SLLM loads as extra inputs. The
network's second head gives the residual's standard deviation ``sigma(x) = softplus(s) + sigma_min``
per wheel, and the loss is the Gaussian negative log-likelihood of the true residual ``u - f``,
``sum_w (r - (u - f))^2 / (2 sigma^2) + log sigma`` (Nix and Weigend 1994): the predictive std is
the learned, input-dependent (aleatoric) spread of the SLLM's error. The residual is standardised
by its training mean and std, so the network starts at the SLLM plus the mean residual.

Training is the shared loop of :class:`estimators.training.PhysicsInformedEstimator` (Adam, epoch
budget with early stopping on the validation RMSE, ``fit_record_``); the RMSE of the residual is the
RMSE of the wheel loads, since both add the same f. The SLLM term is part of the estimate, not a
loss, so ``physics_loss`` must stay False; ``fit`` always uses the SLLM itself (no stand-in physics:
prediction uses it too).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pandas as pd
import torch
from torch import nn
from torch.nn import functional as F

from estimators.base import EstimatorConfig, ProgressFn, register
from estimators.bayes import BayesMLP
from estimators.features import Inputs, make_inputs
from estimators.online import RowReader
from estimators.physics import physics_loads
from estimators.sllm import SLLMOnline
from estimators.training import Batch, NetConfig, PhysicsInformedEstimator
from suspension_sim.sllm.estimation import CHANNELS


@dataclass(frozen=True)
class SLLMResidualConfig(NetConfig):
    """A smaller network than the PINNs' (it learns a correction), no physics loss, the std floor."""

    hidden: tuple[int, ...] = (64, 64)
    physics_loss: bool = False  # must stay False (module docstring)
    min_std: float = 1e-3  # sigma_min, standardised residual units


def residual_nll(out: torch.Tensor, target: torch.Tensor, min_std: float) -> torch.Tensor:
    """(B,) Gaussian NLL of ``target`` (B, 4) under the (S, B, 8) output [mean, raw std], summed over wheels, mean over S."""
    mean, sigma = out[..., :4], F.softplus(out[..., 4:]) + min_std
    z = (mean - target) / sigma
    return (0.5 * z.square() + torch.log(sigma)).sum(dim=-1).mean(dim=0)


@register
class SLLMResidual(PhysicsInformedEstimator):
    """SLLM estimate + MLP correction trained on the SLLM's residual, heteroscedastic std (module docstring)."""

    name = "sllm-residual"
    required_channels: ClassVar[tuple[str, ...]] = CHANNELS  # the SLLM's, strut forces included: n/a without load cells
    probabilistic = True
    config_class: ClassVar[type[EstimatorConfig]] = SLLMResidualConfig
    config: SLLMResidualConfig

    def fit(self, train: pd.DataFrame, val: pd.DataFrame | None = None,
            progress: ProgressFn | None = None) -> "SLLMResidual":
        """Train the correction on ``train``'s SLLM residual; early stopping on ``val`` if given."""
        if self.config.physics_loss:
            raise ValueError("sllm-residual: physics_loss must be False (the SLLM is the base of the estimate, not a loss)")
        super().fit(train, val, progress)
        return self

    def _inputs(self, frames: pd.DataFrame, require_targets: bool) -> tuple[Inputs, np.ndarray]:
        """[x_t, f] as inputs (x_{t-1} is not used), the residual u - f as target, f as the base of the estimate."""
        inputs = make_inputs(frames, self.input_spec(), require_targets=require_targets)
        f = physics_loads(frames)
        x = np.concatenate([inputs.x_t, f.astype(np.float32)], axis=1)
        y = None if inputs.y is None else (inputs.y - f).astype(np.float32)
        return Inputs(x, x, y, inputs.run_codes), f

    def _build(self, n_in: int) -> nn.Module:
        return BayesMLP(n_in, self.config.hidden, 8, bayesian=False, activation=self.config.activation)

    def _forward(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int, generator: torch.Generator | None,
                 training: bool) -> torch.Tensor:
        return self.net_(x)

    def _sample_loss(self, out: torch.Tensor, batch: Batch) -> torch.Tensor:
        return residual_nll(out, batch.y, self.config.min_std)

    def _mean(self, out: torch.Tensor) -> torch.Tensor:
        return out[..., :4].mean(dim=0)

    def _std(self, out: torch.Tensor) -> torch.Tensor:
        """The learned residual std sigma(x), standardised."""
        return (F.softplus(out[..., 4:]) + self.config.min_std).mean(dim=0)

    def _online(self) -> "SLLMResidualOnline":
        """The hook of :func:`estimators.online.online`: the compiled one-sample SLLM plus the MLP on one row."""
        return SLLMResidualOnline(self)


class SLLMResidualOnline:
    """One row: f from the compiled SLLM (:class:`estimators.sllm.SLLMOnline`), [x_t, f] standardised in float32 as
    ``predict`` does, the MLP in inference mode; ``f + r`` and sigma in N, the numbers ``predict`` gives for that row."""

    def __init__(self, estimator: SLLMResidual) -> None:
        estimator.net_.eval()
        self._net = estimator.net_
        self._std_of = estimator._std
        self._sllm = SLLMOnline(estimator.name)
        self._device = estimator.device()
        self._reader = RowReader(estimator.name, estimator.input_spec().columns)
        width = len(self._reader.columns)
        self._x = np.empty(width + 4, dtype=np.float32)
        self._x_mean = estimator.x_scaler_.mean.astype(np.float32)
        self._x_scale = estimator.x_scaler_.scale.astype(np.float32)
        self._y_mean, self._y_scale = estimator.y_scaler_.mean, estimator.y_scaler_.scale
        self._width = width

    def update(self, row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        self._x[:self._width] = self._reader.read(row)
        f = self._sllm.loads(row)
        self._x[self._width:] = f
        z = (self._x - self._x_mean) / self._x_scale
        with torch.inference_mode():
            out = self._net(torch.from_numpy(z).view(1, -1).to(self._device))
            mean = out[..., :4].mean(dim=0)[0].double().cpu().numpy()
            std = self._std_of(out)[0].double().cpu().numpy()
        return mean * self._y_scale + self._y_mean + f, std * self._y_scale

    def reset(self, run_id: str | None = None) -> None:
        """Nothing to forget: every estimate reads its own sample only."""
