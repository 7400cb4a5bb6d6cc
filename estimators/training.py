"""The training and prediction loop shared by the neural physics-informed estimators (PINN, A-PINN, B-PINN, DBPnet).

:class:`PhysicsInformedEstimator`: the config's input set from :mod:`estimators.features` (standardised with
statistics of the training frames, loads standardised by the training targets' mean and std),
physics loads f(x; lambda) from :mod:`estimators.physics` once per training sample, Adam, the
learning rate halved when the monitored loss stalls, early stopping on the validation RMSE when
validation frames are given (the best epoch's weights are kept), a ``max_epochs`` /
``max_minutes`` budget (the time limit is checked after every mini-batch, so a fit stopped by it is
not reproducible to the bit; one stopped by epochs is), and the protocol's per-epoch ``progress``
callback (:class:`estimators.base.TrainingProgress`). Subclasses define the network, its forward
pass and the per-sample loss. :class:`MLPEstimator` is the deterministic MLP with the PINN loss
``w_d ||u~ - u||^2 + w_p ||u~ - f||^2`` that PINN and A-PINN register.

Nothing here is registered, so importing this module leaves the registry's (the paper's table)
order alone.
"""

from __future__ import annotations

import copy
import math
import time
from abc import abstractmethod
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pandas as pd
import torch
from torch import nn

from estimators.base import Estimator, EstimatorConfig, Prediction, ProgressFn, TrainingProgress
from estimators.bayes import BayesMLP
from estimators.features import Inputs, Standardizer, make_inputs
from estimators.physics import PhysicsFn, physics_loads

PREDICT_CHUNK_ROWS = 1024  # rows per forward pass in predict: (S, rows, width) activations near the L2 cache


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads, then restore the previous count."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@dataclass(frozen=True)
class NetConfig(EstimatorConfig):
    """Network, optimiser and budget shared by the neural physics-informed estimators."""

    hidden: tuple[int, ...] = (64, 64, 64)
    activation: str = "relu"
    physics_loss: bool = True  # add the physics term (False: data only)
    lr: float = 3e-3
    batch_size: int = 512
    max_epochs: int = 100
    max_minutes: float = 4.0
    patience: int = 6  # epochs without a better validation RMSE before stopping
    lr_patience: int = 2  # epochs without improvement before the learning rate is halved
    val_max_rows: int = 20000  # validation subset (fixed by the seed) for early stopping


@dataclass(frozen=True)
class PINNConfig(NetConfig):
    """Loss weights of ``w_d L_d / |B| + w_p L_p / |B|``."""

    w_d: float = 10.0  # = 1 / (2 sigma_u^2): sigma_u = 0.22 target std (PINN and A-PINN see only w_p / w_d; DBPnet: its own)
    w_p: float = 1.0


@dataclass(frozen=True)
class Batch:
    """Standardised mini-batch: inputs, targets, physics loads (or None) and importance weights (or None)."""

    x: torch.Tensor
    x_prev: torch.Tensor
    y: torch.Tensor
    f: torch.Tensor | None
    weights: torch.Tensor | None


class PhysicsInformedEstimator(Estimator):
    """Shared fit/predict loop of the neural physics-informed estimators (module docstring)."""

    config_class: ClassVar[type[EstimatorConfig]] = NetConfig
    config: NetConfig

    # --- what a subclass defines ----------------------------------------------------------

    @abstractmethod
    def _build(self, n_in: int) -> nn.Module:
        """The network (deterministic given the config and the torch seed)."""

    @abstractmethod
    def _forward(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int, generator: torch.Generator | None,
                 training: bool) -> torch.Tensor:
        """(S, B, 4) standardised loads; S = 1 for deterministic networks."""

    @abstractmethod
    def _sample_loss(self, out: torch.Tensor, batch: Batch) -> torch.Tensor:
        """(B,) loss of each row of the batch, averaged over the S = K samples in ``out``."""

    def _regulariser(self, n_train: int) -> torch.Tensor:
        """Term added once per mini-batch (the KL(Q || P) / |D| of the Bayesian networks)."""
        return torch.zeros((), device=self.device())

    def _train_samples(self) -> int:
        return 1

    def _predict_samples(self) -> int:
        return 1

    def _std(self, out: torch.Tensor) -> torch.Tensor | None:
        """Standardised predictive std from the (S, B, 4) samples; None for deterministic estimators."""
        return None

    # --- fit ------------------------------------------------------------------------------

    def fit(self, train: pd.DataFrame, val: pd.DataFrame | None = None, progress: ProgressFn | None = None, *,
            physics: PhysicsFn | None = None) -> "PhysicsInformedEstimator":
        """Train on ``train``; early stopping on ``val`` if given. ``physics`` replaces the SLLM (tests)."""
        cfg = self.config
        self.check_applicable()
        start = time.monotonic()
        budget_s = 60.0 * cfg.max_minutes
        torch.manual_seed(cfg.seed)
        rng = np.random.default_rng(cfg.seed)
        dev = self.device()
        gen = torch.Generator(device=dev).manual_seed(cfg.seed)
        inputs = make_inputs(train, self.input_spec(), require_targets=True)
        self.x_scaler_ = Standardizer.fit(inputs.x_t)
        self.y_scaler_ = Standardizer.fit(inputs.y)
        f = self.y_scaler_.transform(physics_loads(train, physics)) if cfg.physics_loss else None
        data = self._tensors(inputs, f)
        val_data = self._val_tensors(val, rng) if val is not None and len(val) else None
        self.net_ = self._build(inputs.x_t.shape[1]).to(dev)
        self._on_built(data)
        optimiser = torch.optim.Adam(self.net_.parameters(), lr=cfg.lr)
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimiser, factor=0.5, patience=cfg.lr_patience)
        n = len(inputs)
        best, best_state, stale, history = math.inf, None, 0, []
        for epoch in range(1, cfg.max_epochs + 1):
            self.net_.train()
            total, rows, out_of_time = 0.0, 0, False
            for idx, weights in self._batches(epoch, data, gen):
                batch = Batch(data["x"][idx], data["x_prev"][idx], data["y"][idx],
                              None if data["f"] is None else data["f"][idx], weights)
                out = self._forward(batch.x, batch.x_prev, self._train_samples(), gen, training=True)
                per_row = self._sample_loss(out, batch)
                if weights is not None:
                    per_row = per_row * weights
                loss = per_row.mean() + self._regulariser(n)
                optimiser.zero_grad(set_to_none=True)
                loss.backward()
                optimiser.step()
                total += float(loss.detach()) * len(idx)
                rows += len(idx)
                if time.monotonic() - start > budget_s:
                    out_of_time = True
                    break
            train_loss = total / max(rows, 1)
            val_rmse = self._val_rmse(val_data) if val_data is not None else None
            monitored = val_rmse if val_rmse is not None else train_loss
            scheduler.step(monitored)
            if monitored < best:
                best, stale = monitored, 0
                best_state = copy.deepcopy(self.net_.state_dict())
            else:
                stale += 1
            stopped = ("time budget" if out_of_time else
                       "early stopping" if val_data is not None and stale >= cfg.patience else
                       "max epochs" if epoch == cfg.max_epochs else None)
            history.append({"epoch": epoch, "train_loss": train_loss, "val_rmse_N": val_rmse,
                            "lr": optimiser.param_groups[0]["lr"], "elapsed_s": time.monotonic() - start})
            if progress is not None:
                progress(TrainingProgress(self.name, epoch, cfg.max_epochs, train_loss, val_rmse,
                                          best if val_rmse is not None else None, optimiser.param_groups[0]["lr"],
                                          time.monotonic() - start, budget_s, stopped))
            if stopped is not None:
                break
        if best_state is not None:
            self.net_.load_state_dict(best_state)
        self.net_.eval()
        self.history_ = history
        return self

    def _on_built(self, data: dict[str, torch.Tensor | None]) -> None:
        """Hook after the network exists (A-PINN sets up its sampler here)."""

    def _tensors(self, inputs: Inputs, f: np.ndarray | None) -> dict[str, torch.Tensor | None]:
        dev = self.device()
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).to(dev)  # noqa: E731
        return {"x": t(self.x_scaler_.transform(inputs.x_t)), "x_prev": t(self.x_scaler_.transform(inputs.x_prev)),
                "y": t(self.y_scaler_.transform(inputs.y)), "f": None if f is None else t(f)}

    def _val_tensors(self, val: pd.DataFrame, rng: np.random.Generator) -> dict[str, torch.Tensor | None]:
        inputs = make_inputs(val, self.input_spec(), require_targets=True)
        keep = np.sort(rng.choice(len(inputs), self.config.val_max_rows, replace=False)) \
            if len(inputs) > self.config.val_max_rows else np.arange(len(inputs))
        sub = Inputs(inputs.x_t[keep], inputs.x_prev[keep], inputs.y[keep], inputs.run_codes[keep])
        data = self._tensors(sub, None)
        data["y_N"] = torch.from_numpy(sub.y.astype(np.float64))
        return data

    def _batches(self, epoch: int, data: dict[str, torch.Tensor | None],
                 gen: torch.Generator) -> Iterator[tuple[torch.Tensor, torch.Tensor | None]]:
        """Mini-batch rows of one epoch (a random permutation) and their loss weights (None: equal)."""
        n = len(data["x"])
        order = torch.randperm(n, generator=gen, device=gen.device)
        for s in range(0, n, self.config.batch_size):
            yield order[s:s + self.config.batch_size], None

    def _val_rmse(self, data: dict[str, torch.Tensor | None]) -> float:
        mean, _ = self._predict_tensors(data["x"], data["x_prev"], self._val_samples())
        err = self.y_scaler_.inverse(mean) - data["y_N"].numpy()
        return float(np.sqrt(np.mean(err * err)))

    def _val_samples(self) -> int:
        return 1

    # --- predict --------------------------------------------------------------------------

    def predict(self, frames: pd.DataFrame) -> Prediction:
        """Mean (and std for probabilistic estimators) of the four wheel loads in N."""
        self._check_fitted()
        inputs = make_inputs(frames, self.input_spec())
        dev = self.device()
        x = torch.from_numpy(self.x_scaler_.transform(inputs.x_t)).to(dev)
        xp = torch.from_numpy(self.x_scaler_.transform(inputs.x_prev)).to(dev)
        mean, std = self._predict_tensors(x, xp, self._predict_samples())
        scale = self.y_scaler_.scale
        return Prediction(self.y_scaler_.inverse(mean), None if std is None else std * scale)

    def _predict_tensors(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Standardised mean and std (float64 arrays) in chunks, with a generator seeded from the config."""
        self.net_.eval()
        gen = torch.Generator(device=x.device).manual_seed(self.config.seed + 1)
        means, stds = [], []
        with torch.inference_mode():
            for s in range(0, len(x), PREDICT_CHUNK_ROWS):
                out = self._forward(x[s:s + PREDICT_CHUNK_ROWS], x_prev[s:s + PREDICT_CHUNK_ROWS], n_samples, gen,
                                    training=False)
                means.append(out.mean(dim=0).double().cpu())
                std = self._std(out)
                if std is not None:
                    stds.append(std.double().cpu())
        mean = torch.cat(means).numpy() if means else np.zeros((0, 4))
        return mean, torch.cat(stds).numpy() if stds else None

    # --- save / load ----------------------------------------------------------------------

    def _state(self) -> dict[str, Any]:
        return {"x_scaler": self.x_scaler_.state(), "y_scaler": self.y_scaler_.state(),
                "net": {k: v.detach().cpu().clone() for k, v in self.net_.state_dict().items()},
                "history": list(self.history_)}

    def _restore(self, state: dict[str, Any]) -> None:
        self.x_scaler_ = Standardizer.from_state(state["x_scaler"])
        self.y_scaler_ = Standardizer.from_state(state["y_scaler"])
        self.net_ = self._build(len(self.x_scaler_.mean)).to(self.device())
        self.net_.load_state_dict(state["net"])
        self.net_.eval()
        self.history_ = list(state["history"])


def squared_error(out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(B,) sum over wheels of (out - target)^2, averaged over the S samples of ``out`` (S, B, 4)."""
    return (out - target).square().sum(dim=-1).mean(dim=0)


def pinn_loss(out: torch.Tensor, batch: Batch, w_d: float, w_p: float) -> torch.Tensor:
    """(B,) ``w_d ||u~ - u||^2 + w_p ||u~ - f||^2`` per row (physics term only where the batch has f)."""
    loss = w_d * squared_error(out, batch.y)
    if batch.f is not None:
        loss = loss + w_p * squared_error(out, batch.f)
    return loss


class MLPEstimator(PhysicsInformedEstimator):
    """Deterministic MLP trained on ``w_d L_d / |B| + w_p L_p / |B|`` (the PINN of the paper's baselines)."""

    config_class: ClassVar[type[EstimatorConfig]] = PINNConfig
    config: PINNConfig

    def _build(self, n_in: int) -> nn.Module:
        return BayesMLP(n_in, self.config.hidden, 4, bayesian=False, activation=self.config.activation)

    def _forward(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int, generator: torch.Generator | None,
                 training: bool) -> torch.Tensor:
        return self.net_(x)

    def _sample_loss(self, out: torch.Tensor, batch: Batch) -> torch.Tensor:
        return pinn_loss(out, batch, self.config.w_d, self.config.w_p)
