"""LSTM (Ip et al. 2021 in the paper): sequence-to-one regression of the wheel loads on a causal window.

For the sample at t the network reads the standardised inputs x of the config's input set (:mod:`estimators.features`)
of its run's last W samples, ``x_{t-W+1} .. x_t`` (a run's first sample repeated before its start;
never another run's samples), and maps the last hidden state to the four loads::

    h_k, c_k = LSTM(x_k, h_{k-1}, c_{k-1}),   k = t-W+1 .. t,   h, c start at 0
    u~_t = W_o h_t + b_o        (standardised loads; de-standardised with the training targets)

trained with Adam on the mean squared error of the standardised loads (gradient norm clipped).

One network of window ``window`` and ``hidden_size`` units trains for up to ``max_epochs`` epochs with early
stopping on the validation RMSE (the best epoch's weights are kept), within ``max_minutes``. The window,
hidden size and learning rate are chosen by the benchmark's hyperparameter search on validation, the same
for every learned estimator (:mod:`benchmark.search`). An epoch is ``samples_per_epoch`` windows drawn without replacement (all of them when
there are fewer). Validation frames are ``val`` when given, else every fifth training run (the last
run when there are fewer than five; the training runs themselves when there is only one).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pandas as pd
import torch
from torch import nn

from datagen.schema import RUN_KEY
from estimators.base import Estimator, EstimatorConfig, Prediction, ProgressFn, TrainingProgress, register
from estimators.features import Inputs, Standardizer, make_inputs

PREDICT_CHUNK_ROWS = 4096


@dataclass(frozen=True)
class LSTMConfig(EstimatorConfig):
    """Window, hidden size, optimiser and budget."""

    window: int = 20  # samples (200 ms at 100 Hz)
    hidden_size: int = 64
    lr: float = 3e-3
    batch_size: int = 256
    clip_norm: float = 1.0
    samples_per_epoch: int = 50_000
    max_epochs: int = 30
    max_minutes: float = 4.0
    patience: int = 4  # epochs without a better validation RMSE before stopping
    val_max_rows: int = 20_000  # validation subset (fixed by the seed)


class LSTMNet(nn.Module):
    """One LSTM layer and a linear head on the last hidden state."""

    def __init__(self, n_in: int, hidden: int) -> None:
        super().__init__()
        self.lstm = nn.LSTM(n_in, hidden, batch_first=True)
        self.head = nn.Linear(hidden, 4)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, W, d) -> (B, 4)
        out, _ = self.lstm(x)
        return self.head(out[:, -1])


@dataclass
class _Trial:
    """The network being trained: its optimiser, best validation RMSE and weights."""

    window: int
    hidden: int
    net: LSTMNet
    opt: torch.optim.Optimizer
    epochs: int = 0
    best_rmse: float = math.inf
    best_state: dict[str, torch.Tensor] | None = None
    stale: int = 0


@dataclass(frozen=True)
class _Data:
    """Standardised inputs (N, d) and targets (N, 4) with each run's rows contiguous and in time order.

    ``order`` maps these rows back to the frames' rows, ``first`` is the row of each row's run start:
    the window of row r is rows ``max(r - W + 1 + k, first[r])``, k = 0 .. W-1, gathered per batch
    (no (N, W) index is stored, which would take N W 8 bytes for every window length).
    """

    x: np.ndarray
    y: np.ndarray | None
    order: np.ndarray
    first: np.ndarray

    @classmethod
    def build(cls, x: np.ndarray, y: np.ndarray | None, codes: np.ndarray) -> "_Data":
        order = np.argsort(codes, kind="stable")
        sorted_codes = codes[order]
        start = np.ones(len(order), dtype=bool)
        start[1:] = sorted_codes[1:] != sorted_codes[:-1]
        first = np.maximum.accumulate(np.where(start, np.arange(len(order)), 0))
        return cls(x[order], None if y is None else y[order], order, first)

    def windows(self, rows: np.ndarray, length: int) -> np.ndarray:
        """(len(rows), length, d) inputs, oldest first."""
        index = np.maximum(rows[:, None] + np.arange(1 - length, 1), self.first[rows][:, None])
        return self.x[index]


@register
class LSTM(Estimator):
    """Sequence-to-one LSTM over a causal window (module docstring); deterministic."""

    name: ClassVar[str] = "lstm"
    config_class: ClassVar[type[EstimatorConfig]] = LSTMConfig
    config: LSTMConfig

    @property
    def context_samples(self) -> int:
        """Rows of a run the estimate at t depends on: the window (for :mod:`estimators.online`)."""
        self._check_fitted()
        return self.window_

    def fit(self, train: pd.DataFrame, val: pd.DataFrame | None = None, progress: ProgressFn | None = None) -> "LSTM":
        """Train the network with early stopping on the validation RMSE (module docstring)."""
        cfg = self.config
        self.check_applicable()
        if cfg.window < 1 or cfg.hidden_size < 1:
            raise ValueError(f"lstm: window and hidden_size must be at least 1, got {cfg.window} and {cfg.hidden_size}")
        start = time.monotonic()
        budget_s = 60.0 * cfg.max_minutes
        rng = np.random.default_rng(cfg.seed)
        train, val = _validation(train, val)
        spec = self.input_spec()
        inputs = make_inputs(train, spec, require_targets=True)
        self.x_scaler_ = Standardizer.fit(inputs.x_t)
        self.y_scaler_ = Standardizer.fit(inputs.y)
        data, val_data = self._data(inputs), self._data(make_inputs(val, spec, require_targets=True))
        del inputs  # x_t and x_{t-1}: the standardised copy in data is all training needs
        val_rows = np.sort(rng.permutation(len(val_data.x))[: cfg.val_max_rows])
        best = self._trial(cfg.window, cfg.hidden_size, data.x.shape[1])
        stopped = None
        while stopped is None:
            loss = self._train_epoch(best, data, rng, cfg.samples_per_epoch, start + budget_s)
            rmse = self._val_rmse(best, val_data, val_rows)
            best.epochs += 1
            if rmse < best.best_rmse:
                best.best_rmse, best.best_state, best.stale = rmse, copy.deepcopy(best.net.state_dict()), 0
            else:
                best.stale += 1
            now = time.monotonic()
            stopped = ("max epochs" if best.epochs >= cfg.max_epochs else "early stopping" if best.stale >= cfg.patience
                       else "time budget" if now >= start + budget_s else None)
            if progress is not None:
                progress(TrainingProgress(self.name, best.epochs, cfg.max_epochs, loss, rmse, best.best_rmse, cfg.lr, now - start,
                                          budget_s, stopped))
        if best.best_state is None:
            raise RuntimeError("lstm: training diverged (the validation RMSE is not finite)")
        best.net.load_state_dict(best.best_state)
        self.window_, self.hidden_ = best.window, best.hidden
        self.net_ = best.net.eval()
        self.epochs_ = best.epochs
        self.val_rmse_N_ = best.best_rmse
        return self

    # --- training helpers -----------------------------------------------------------------

    def _data(self, inputs: Inputs) -> _Data:
        y = None if inputs.y is None else self.y_scaler_.transform(inputs.y)
        return _Data.build(self.x_scaler_.transform(inputs.x_t), y, inputs.run_codes)

    def _trial(self, window: int, hidden: int, n_in: int) -> _Trial:
        torch.manual_seed(self.config.seed)
        net = LSTMNet(n_in, hidden).to(self.device())
        return _Trial(window, hidden, net, torch.optim.Adam(net.parameters(), lr=self.config.lr))

    def _train_epoch(self, trial: _Trial, data: _Data, rng: np.random.Generator, samples: int, deadline: float) -> float:
        """One pass over ``samples`` windows drawn without replacement (stops at ``deadline``); mean loss."""
        cfg, dev = self.config, self.device()
        rows = rng.permutation(len(data.x))[:samples]
        trial.net.train()
        total, count = 0.0, 0
        for b in range(0, len(rows), cfg.batch_size):
            batch = rows[b:b + cfg.batch_size]
            x = torch.from_numpy(data.windows(batch, trial.window)).to(dev)
            y = torch.from_numpy(data.y[batch]).to(dev)
            loss = torch.mean((trial.net(x) - y) ** 2)
            trial.opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(trial.net.parameters(), cfg.clip_norm)
            trial.opt.step()
            total += float(loss.detach()) * len(batch)
            count += len(batch)
            if time.monotonic() >= deadline:
                break
        trial.net.eval()
        return total / max(count, 1)

    def _val_rmse(self, trial: _Trial, data: _Data, rows: np.ndarray) -> float:
        pred = self._forward(trial.net, trial.window, data, rows)
        truth = self.y_scaler_.inverse(data.y[rows])
        return float(np.sqrt(np.mean((pred - truth) ** 2)))

    @torch.no_grad()
    def _forward(self, net: LSTMNet, window: int, data: _Data, rows: np.ndarray) -> np.ndarray:
        """Loads (len(rows), 4) in N of ``data``'s rows ``rows``."""
        dev = self.device()
        out = np.empty((len(rows), 4), dtype=np.float64)
        for b in range(0, len(rows), PREDICT_CHUNK_ROWS):
            chunk = rows[b:b + PREDICT_CHUNK_ROWS]
            z = net(torch.from_numpy(data.windows(chunk, window)).to(dev))
            out[b:b + len(chunk)] = self.y_scaler_.inverse(z.cpu().numpy().astype(np.float64))
        return out

    # --- protocol -------------------------------------------------------------------------

    def predict(self, frames: pd.DataFrame) -> Prediction:
        self._check_fitted()
        data = self._data(make_inputs(frames, self.input_spec()))
        out = np.empty((len(data.x), 4))
        out[data.order] = self._forward(self.net_, self.window_, data, np.arange(len(data.x)))
        return Prediction(out)

    def _state(self) -> dict[str, Any]:
        return {"window": self.window_, "hidden": self.hidden_, "net": {k: v.cpu() for k, v in self.net_.state_dict().items()},
                "x_scaler": self.x_scaler_.state(), "y_scaler": self.y_scaler_.state(),
                "epochs": self.epochs_, "val_rmse_N": self.val_rmse_N_}

    def _restore(self, state: dict[str, Any]) -> None:
        self.x_scaler_ = Standardizer.from_state(state["x_scaler"])
        self.y_scaler_ = Standardizer.from_state(state["y_scaler"])
        self.window_, self.hidden_ = int(state["window"]), int(state["hidden"])
        net = LSTMNet(len(self.x_scaler_.mean), self.hidden_)
        net.load_state_dict(state["net"])
        self.net_ = net.to(self.device()).eval()
        self.epochs_ = int(state["epochs"])
        self.val_rmse_N_ = float(state["val_rmse_N"])


def _validation(train: pd.DataFrame, val: pd.DataFrame | None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(training, validation) frames: ``val`` if given, else every fifth training run held out (module docstring)."""
    if val is not None:
        return train, val
    runs = pd.unique(train[RUN_KEY])
    if len(runs) < 2:
        return train, train
    held = set(runs[4::5]) or {runs[-1]}
    mask = train[RUN_KEY].isin(held).to_numpy()
    return train[~mask], train[mask]
