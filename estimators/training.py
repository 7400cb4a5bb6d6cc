"""The training and prediction loop shared by the neural physics-informed estimators (PINN, A-PINN, B-PINN, DBPnet).

:class:`PhysicsInformedEstimator`: the config's input set from :mod:`estimators.features` (standardised with
statistics of the training frames, loads standardised by the training targets' mean and std),
physics loads f(x; lambda) from :mod:`estimators.physics` once per training sample, Adam, the
learning rate halved when the monitored loss stalls, and the protocol's per-epoch ``progress``
callback (:class:`estimators.base.TrainingProgress`). Subclasses define the network, its forward
pass and the per-sample loss. :class:`MLPEstimator` is the deterministic MLP with the PINN loss
``w_d ||u~ - u||^2 + w_p ||u~ - f||^2`` that PINN and A-PINN register.

Budgets are epochs (:class:`EpochMonitor`, shared with the LSTM and ``sllm-residual``): early stopping
after ``patience`` epochs without a better validation RMSE (the best epoch's weights are kept),
``max_epochs`` at most, and ``max_minutes`` only as a wall-clock safety net, checked after every
mini-batch. Nothing before the stop depends on ``max_epochs``, ``max_minutes`` or the clock (the
learning-rate schedule reacts to the monitored loss, not to the budget), and every fit runs on
``threads`` torch threads (1 by default: reductions split over another thread count round
differently), so a fit that stops on ``converged`` or ``epoch_budget`` is bit-reproducible on a
machine and a larger budget that is not reached gives the identical model. A fit stopped by
``time_cap`` is not reproducible; its :class:`estimators.base.FitRecord` says so.

Nothing here is registered, so importing this module leaves the registry's (the paper's table)
order alone.
"""

from __future__ import annotations

import copy
import math
import time
from abc import abstractmethod
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pandas as pd
import torch
from torch import nn

from estimators.base import Estimator, EstimatorConfig, FitRecord, Prediction, ProgressFn, TrainingProgress
from estimators.bayes import BayesMLP
from estimators.features import Inputs, Standardizer, make_inputs
from estimators.online import BufferedOnline, NetForward, NetOnline, context_samples
from estimators.physics import PhysicsFn, physics_loads

PREDICT_CHUNK_ROWS = 1024  # rows per forward pass in predict: (S, rows, width) activations near the L2 cache
CURVE_TRAIN_ROWS = 5000  # training rows (fixed by the seed) of the learning curve's training RMSE: a few % of an epoch


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads, then restore the previous count."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


class EpochMonitor:
    """Epoch budget, early stopping and the learning curve of one fit (module docstring).

    After each epoch :meth:`end_epoch` takes the epoch's numbers; the monitored value is the
    validation RMSE when there is one (early stopping after ``patience`` epochs without a strictly
    lower value), else the training loss (no early stopping). The best epoch's state is kept.
    The stop reason of an epoch that ran to its end is ``converged``, else ``epoch_budget`` at
    ``max_epochs``, else ``time_cap`` once ``max_minutes`` have passed; an epoch cut short by the
    time cap (``cut``) is always ``time_cap``.
    """

    def __init__(self, max_epochs: int, patience: int, max_minutes: float, validation: bool) -> None:
        if max_epochs < 1:
            raise ValueError(f"max_epochs must be at least 1, got {max_epochs}")
        if patience < 1:
            raise ValueError(f"patience must be at least 1, got {patience}")
        self.max_epochs = max_epochs
        self.patience = patience if validation else None
        self.budget_s = 60.0 * max_minutes
        self.start = time.monotonic()
        self.best, self.best_epoch, self.best_state, self.stale = math.inf, 0, None, 0
        self.stop_reason: str | None = None
        self._curves: dict[str, list[Any]] = {"train_loss": [], "train_rmse_N": [], "val_rmse_N": [], "lr": []}

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self.start

    @property
    def epochs(self) -> int:
        return len(self._curves["lr"])

    def out_of_time(self) -> bool:
        """The wall-clock safety net is spent."""
        return self.elapsed_s > self.budget_s

    def end_epoch(self, train_loss: float, train_rmse_N: float | None, val_rmse_N: float | None, lr: float,
                  state: Callable[[], Any], cut: bool = False) -> str | None:
        """Record an epoch; keep ``state()`` (deep-copied) if it is the best so far; the stop reason, or None."""
        for key, value in zip(self._curves, (train_loss, train_rmse_N, val_rmse_N, lr), strict=True):
            self._curves[key].append(value)
        monitored = val_rmse_N if self.patience is not None else train_loss
        if monitored is not None and monitored < self.best:
            self.best, self.best_epoch, self.stale = monitored, self.epochs, 0
            self.best_state = copy.deepcopy(state())
        else:
            self.stale += 1
        if cut:
            self.stop_reason = "time_cap"
        elif self.patience is not None and self.stale >= self.patience:
            self.stop_reason = "converged"
        elif self.epochs >= self.max_epochs:
            self.stop_reason = "epoch_budget"
        elif self.out_of_time():
            self.stop_reason = "time_cap"
        return self.stop_reason

    def progress(self, name: str, lr: float) -> TrainingProgress:
        """The last epoch's report for the ``progress`` callback."""
        val = self._curves["val_rmse_N"][-1]
        return TrainingProgress(name, self.epochs, self.max_epochs, self._curves["train_loss"][-1], val,
                                self.best if self.patience is not None else None, lr, self.elapsed_s, self.budget_s,
                                self.stop_reason)

    def record(self) -> FitRecord:
        if self.stop_reason is None:
            raise RuntimeError("EpochMonitor.record: the fit has not stopped")
        if self.best_epoch == 0:
            raise RuntimeError("training diverged: no epoch gave a finite validation RMSE (or, without validation, training loss)")
        curves = {k: tuple(None if v is None else float(v) for v in vs) for k, vs in self._curves.items()}
        return FitRecord(self.stop_reason, self.epochs, self.best_epoch, self.max_epochs, self.patience, self.elapsed_s,
                         **curves)


@dataclass(frozen=True)
class NetConfig(EstimatorConfig):
    """Network, optimiser and budget shared by the neural physics-informed estimators."""

    hidden: tuple[int, ...] = (64, 64, 64)
    activation: str = "relu"
    physics_loss: bool = True  # add the physics term (False: data only)
    lr: float = 3e-3
    batch_size: int = 512
    max_epochs: int = 100
    max_minutes: float = 10.0  # wall-clock safety net (stop reason ``time_cap``); the budget is max_epochs
    patience: int = 6  # epochs without a better validation RMSE before stopping (``converged``)
    lr_patience: int = 2  # epochs without improvement before the learning rate is halved
    val_max_rows: int = 20000  # validation subset (fixed by the seed) for early stopping
    threads: int = 1  # torch threads of the fit (the result depends on the count, not on the machine's load)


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

    def _mean(self, out: torch.Tensor) -> torch.Tensor:
        """Standardised (B, 4) mean of the network's (S, B, width) output."""
        return out.mean(dim=0)

    def _std(self, out: torch.Tensor) -> torch.Tensor | None:
        """Standardised predictive std from the (S, B, width) output; None for deterministic estimators."""
        return None

    def _inputs(self, frames: pd.DataFrame, require_targets: bool) -> tuple[Inputs, np.ndarray | None]:
        """Model inputs and targets of ``frames`` and the loads (N, (rows, 4)) the network's estimate is added to
        (None: the network estimates the loads themselves)."""
        return make_inputs(frames, self.input_spec(), require_targets=require_targets), None

    # --- fit ------------------------------------------------------------------------------

    def fit(self, train: pd.DataFrame, val: pd.DataFrame | None = None, progress: ProgressFn | None = None, *,
            physics: PhysicsFn | None = None) -> "PhysicsInformedEstimator":
        """Train on ``train``; early stopping on ``val`` if given. ``physics`` replaces the SLLM (tests)."""
        with torch_threads(self.config.threads):
            return self._fit(train, val, progress, physics)

    def _fit(self, train: pd.DataFrame, val: pd.DataFrame | None, progress: ProgressFn | None,
             physics: PhysicsFn | None) -> "PhysicsInformedEstimator":
        cfg = self.config
        self.check_applicable()
        has_val = val is not None and len(val) > 0
        monitor = EpochMonitor(cfg.max_epochs, cfg.patience, cfg.max_minutes, has_val)
        torch.manual_seed(cfg.seed)
        rng = np.random.default_rng(cfg.seed)
        dev = self.device()
        gen = torch.Generator(device=dev).manual_seed(cfg.seed)
        inputs, _ = self._inputs(train, True)
        self.x_scaler_ = Standardizer.fit(inputs.x_t)
        self.y_scaler_ = Standardizer.fit(inputs.y)
        f = self.y_scaler_.transform(physics_loads(train, physics)) if cfg.physics_loss else None
        data = self._tensors(inputs, f)
        val_data = self._eval_tensors(self._inputs(val, True)[0], rng, cfg.val_max_rows) if has_val else None
        train_eval = self._eval_tensors(inputs, rng, CURVE_TRAIN_ROWS)
        self.net_ = self._build(inputs.x_t.shape[1]).to(dev)
        self._on_built(data)
        optimiser = torch.optim.Adam(self.net_.parameters(), lr=cfg.lr)
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimiser, factor=0.5, patience=cfg.lr_patience)
        n = len(inputs)
        while monitor.stop_reason is None:
            self.net_.train()
            total, rows, cut = 0.0, 0, False
            for idx, weights in self._batches(monitor.epochs + 1, data, gen):
                batch = Batch(data["x"][idx], data["x_prev"][idx], data["y"][idx],
                              None if data["f"] is None else data["f"][idx], weights)
                out = self._forward(batch.x, batch.x_prev, self._train_samples(), gen, training=True)
                per_row = self._sample_loss(out, batch)
                if weights is not None:
                    per_row = per_row * weights
                loss = per_row.mean() + self._regulariser(n)
                optimiser.zero_grad(set_to_none=True)
                loss.backward()
                self._before_step()
                optimiser.step()
                total += float(loss.detach()) * len(idx)
                rows += len(idx)
                if monitor.out_of_time():
                    cut = rows < n
                    break
            train_loss = total / max(rows, 1)
            val_rmse = self._eval_rmse(val_data) if val_data is not None else None
            scheduler.step(val_rmse if val_rmse is not None else train_loss)
            lr = optimiser.param_groups[0]["lr"]
            monitor.end_epoch(train_loss, self._eval_rmse(train_eval), val_rmse, lr, self.net_.state_dict, cut)
            if progress is not None:
                progress(monitor.progress(self.name, lr))
        if monitor.best_state is not None:
            self.net_.load_state_dict(monitor.best_state)
        self.net_.eval()
        self.fit_record_ = monitor.record()
        return self

    def _on_built(self, data: dict[str, torch.Tensor | None]) -> None:
        """Hook after the network exists (A-PINN sets up its sampler here)."""

    def _before_step(self) -> None:
        """Hook between a mini-batch's backward pass and the optimiser step (DBPnet-Cal clips the gradient here)."""

    def _tensors(self, inputs: Inputs, f: np.ndarray | None) -> dict[str, torch.Tensor | None]:
        dev = self.device()
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).to(dev)  # noqa: E731
        return {"x": t(self.x_scaler_.transform(inputs.x_t)), "x_prev": t(self.x_scaler_.transform(inputs.x_prev)),
                "y": t(self.y_scaler_.transform(inputs.y)), "f": None if f is None else t(f)}

    def _eval_tensors(self, inputs: Inputs, rng: np.random.Generator, max_rows: int) -> dict[str, torch.Tensor | None]:
        """At most ``max_rows`` rows of ``inputs`` (chosen by ``rng``) with their loads in N, for :meth:`_eval_rmse`."""
        keep = np.sort(rng.choice(len(inputs), max_rows, replace=False)) if len(inputs) > max_rows else np.arange(len(inputs))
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

    def _eval_rmse(self, data: dict[str, torch.Tensor | None]) -> float:
        """RMSE (N) of the mean prediction (``_val_samples`` draws) on rows of :meth:`_eval_tensors`."""
        mean, _ = self._predict_tensors(data["x"], data["x_prev"], self._val_samples())
        err = self.y_scaler_.inverse(mean) - data["y_N"].numpy()
        return float(np.sqrt(np.mean(err * err)))

    def _val_samples(self) -> int:
        return 1

    # --- predict --------------------------------------------------------------------------

    def predict(self, frames: pd.DataFrame) -> Prediction:
        """Mean (and std for probabilistic estimators) of the four wheel loads in N."""
        self._check_fitted()
        inputs, offset = self._inputs(frames, False)
        dev = self.device()
        x = torch.from_numpy(self.x_scaler_.transform(inputs.x_t)).to(dev)
        xp = torch.from_numpy(self.x_scaler_.transform(inputs.x_prev)).to(dev)
        mean, std = self._predict_tensors(x, xp, self._predict_samples())
        loads = self.y_scaler_.inverse(mean)
        return Prediction(loads if offset is None else loads + offset, None if std is None else std * self.y_scaler_.scale)

    def _predict_tensors(self, x: torch.Tensor, x_prev: torch.Tensor, n_samples: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Standardised mean and std (float64 arrays) in chunks, with a generator seeded from the config."""
        self.net_.eval()
        gen = torch.Generator(device=x.device).manual_seed(self.config.seed + 1)
        means, stds = [], []
        with torch.inference_mode():
            for s in range(0, len(x), PREDICT_CHUNK_ROWS):
                out = self._forward(x[s:s + PREDICT_CHUNK_ROWS], x_prev[s:s + PREDICT_CHUNK_ROWS], n_samples, gen,
                                    training=False)
                means.append(self._mean(out).double().cpu())
                std = self._std(out)
                if std is not None:
                    stds.append(std.double().cpu())
        mean = torch.cat(means).numpy() if means else np.zeros((0, 4))
        return mean, torch.cat(stds).numpy() if stds else None

    def _online(self) -> NetOnline | BufferedOnline:
        """One row at a time, no DataFrame (:class:`estimators.online.NetOnline`) through :meth:`_online_forward`;
        a subclass with a ``predict`` or model inputs (``_inputs``) of its own is served by its ``predict``
        (:class:`estimators.online.BufferedOnline`)."""
        if type(self).predict is not PhysicsInformedEstimator.predict or type(self)._inputs is not PhysicsInformedEstimator._inputs:
            return BufferedOnline(self, context_samples(self))
        return NetOnline(self, self._online_forward(), self.input_spec().columns)

    def _online_forward(self) -> NetForward:
        """``_forward`` of one standardised row as ``predict`` calls it: the generator reseeded per row, so a
        stochastic network draws what ``predict`` draws for its first chunk (a subclass may precompute the draws)."""
        self.net_.eval()
        gen = torch.Generator(device=self.device())
        seed, samples = self.config.seed + 1, self._predict_samples()

        def forward(x: torch.Tensor, x_prev: torch.Tensor) -> torch.Tensor:
            return self._forward(x, x_prev, samples, gen.manual_seed(seed), training=False)

        return forward

    # --- save / load ----------------------------------------------------------------------

    def _state(self) -> dict[str, Any]:
        return {"x_scaler": self.x_scaler_.state(), "y_scaler": self.y_scaler_.state(),
                "net": {k: v.detach().cpu().clone() for k, v in self.net_.state_dict().items()},
                "fit_record": self.fit_record_.to_dict()}

    def _restore(self, state: dict[str, Any]) -> None:
        self.x_scaler_ = Standardizer.from_state(state["x_scaler"])
        self.y_scaler_ = Standardizer.from_state(state["y_scaler"])
        self.net_ = self._build(len(self.x_scaler_.mean)).to(self.device())
        self.net_.load_state_dict(state["net"])
        self.net_.eval()
        self.fit_record_ = FitRecord.from_dict(state["fit_record"])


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
