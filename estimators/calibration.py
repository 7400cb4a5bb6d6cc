"""Calibrated predictive distributions for every estimator: split-conformal intervals, variance scaling, ensembles.

A :class:`Calibrator` is fitted on *validation* predictions only (``fit(truth, pred, runs)``; it never
sees a test frame) and then applied to any later prediction of the same estimator, batch
(``apply``) or sample by sample (:func:`calibrated_online`). Each wheel is calibrated on its own
(per-wheel, not pooled: front and rear loads have different error scales).

Normalised scores: ``z = (y - mu) / sigma`` with sigma the estimator's own std, or 1 for a point
estimator (static, SLLM, LSTM, PINN, A-PINN), whose intervals then have a constant width per wheel.

How runs enter: residuals inside one run are correlated (one road, one vehicle instance, one set of
sensor biases), so samples are not exchangeable, whole runs are (the validation and test runs are
independent draws of the same protocol). Every validation run therefore gets the same total
weight 1/R, spread evenly over its samples: the score distribution is the average over the R runs
of each run's own score distribution (the pooled-CDF construction of Dunn, Wasserman and Ramdas,
"Distribution-free prediction sets for two-layer hierarchical models", JASA 2022), so a long run
does not dominate and a new exchangeable run is covered at the nominal level on average over its
samples, up to an error of order 1/R.

Across vehicles (``groups``): when the scores come from several held-out vehicles (the
benchmark's cross-vehicle calibration, each vehicle scored by a fit that never saw it), every
vehicle gets the same total weight 1/G and its runs share it equally: the same pooled-CDF
construction one layer up, so the calibration estimates the score distribution of a *new vehicle*
rather than that of one validation car. With a handful of vehicles this is an estimate, not a
finite-sample guarantee (a 95 % guarantee over vehicles needs at least 19 of them).

* ``conformal``: normalised split conformal. For each nominal level p on the grid :data:`GRID`
  (0.001 ... 0.999, holding 0.50, 0.80, 0.90, 0.95 exactly) the half-width multiplier ``q_p`` is the
  weighted quantile of |z| at level ``p (n + 1) / n`` (the finite-sample correction, n validation
  samples; capped at the largest score), and the central interval is ``mu +- sigma q_p``. The
  predictive distribution is the symmetric, non-Gaussian ``mu + sigma Z`` with |Z| distributed as
  the stored quantiles (linear interpolation between grid levels): it gives intervals at any level,
  a CDF (PIT) and quantiles (CRPS by the quantile score).
* ``variance-scaling``: the Gaussian ``N(mu, (s sigma)^2)`` with one factor per wheel,
  ``s^2 = sum_i w_i z_i^2`` (run weights w_i), the minimiser of the weighted validation NLL.

Both methods report the same Gaussian-equivalent std ``s sigma`` (the NLL-optimal Gaussian scale):
that is the ``std`` of a calibrated :class:`estimators.base.Prediction` and what ``online()``
returns; conformal intervals come from the stored quantiles, not from this std.

Ensembles (:func:`ensemble`): the training seeds of one estimator as one equally weighted mixture,
summarised by its first two moments: mean of the means, variance = mean of the variances +
variance of the means (Lakshminarayanan et al. 2017).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy import special, stats

from estimators.base import Prediction
from estimators.online import OnlineEstimator

METHODS = ("conformal", "variance-scaling")
GRID = np.round(np.arange(1, 1000) / 1000.0, 3)  # nominal central-interval levels of the stored conformal quantiles
MIN_STD = 1e-9  # floor of any std (N) so a degenerate prediction cannot divide by zero


class CalibrationError(ValueError):
    """The validation predictions cannot calibrate (empty, mismatched, non-finite); one line."""


class Predictive(Protocol):
    """A per-sample, per-wheel predictive distribution of the wheel loads (arrays of shape (samples, 4))."""

    mean: np.ndarray
    std: np.ndarray  # Gaussian-equivalent std (N)

    def half_width(self, level: float) -> np.ndarray:
        """Half-width (N) of the central ``level`` interval, mean +- half_width."""

    def cdf(self, y: np.ndarray) -> np.ndarray:
        """P(Y <= y) per sample and wheel (the PIT of the truth)."""

    def quantile(self, tau: float) -> np.ndarray:
        """The ``tau`` quantile (N)."""

    def select(self, rows: Any, cols: Any) -> "Predictive":
        """The same distribution restricted to ``rows`` and wheel columns ``cols`` (index or slice)."""


@dataclass(frozen=True)
class GaussianPredictive:
    """N(mean, std^2) per sample and wheel."""

    mean: np.ndarray
    std: np.ndarray

    def half_width(self, level: float) -> np.ndarray:
        return float(stats.norm.ppf(0.5 + level / 2.0)) * self.std

    def cdf(self, y: np.ndarray) -> np.ndarray:
        return 0.5 * (1.0 + special.erf((np.asarray(y, float) - self.mean) / (np.sqrt(2.0) * self.std)))

    def quantile(self, tau: float) -> np.ndarray:
        return self.mean + float(stats.norm.ppf(tau)) * self.std

    def select(self, rows: Any, cols: Any) -> "GaussianPredictive":
        return GaussianPredictive(_take(self.mean, rows, cols), _take(self.std, rows, cols))


@dataclass(frozen=True)
class ConformalPredictive:
    """``mean + scale * Z``, Z symmetric with |Z| quantiles ``q[:, wheel]`` at the central levels ``levels``."""

    mean: np.ndarray
    scale: np.ndarray  # the estimator's own std (N), or ones for a point estimator
    std: np.ndarray  # Gaussian-equivalent std (N)
    levels: np.ndarray  # (L,) increasing, in (0, 1)
    q: np.ndarray  # (L, wheels) non-decreasing per column

    def _multiplier(self, level: float) -> np.ndarray:
        lv = np.concatenate([[0.0], self.levels])
        return np.array([np.interp(level, lv, np.concatenate([[0.0], self.q[:, w]])) for w in range(self.q.shape[1])])

    def half_width(self, level: float) -> np.ndarray:
        return self._multiplier(level) * self.scale

    def cdf(self, y: np.ndarray) -> np.ndarray:
        z = (np.asarray(y, float) - self.mean) / self.scale
        a = np.abs(z)
        g = np.empty_like(a)
        lv = np.concatenate([[0.0], self.levels, [1.0]])
        for w in range(self.q.shape[1]):
            qs = np.concatenate([[0.0], self.q[:, w]])
            g[:, w] = np.interp(a[:, w], qs, lv[:-1], right=1.0)  # |z| beyond the largest stored score: G = 1
        return 0.5 + 0.5 * np.sign(z) * g

    def quantile(self, tau: float) -> np.ndarray:
        return self.mean + np.sign(tau - 0.5) * self._multiplier(abs(2.0 * tau - 1.0)) * self.scale

    def select(self, rows: Any, cols: Any) -> "ConformalPredictive":
        q = self.q[:, _columns(cols)]
        return ConformalPredictive(_take(self.mean, rows, cols), _take(self.scale, rows, cols), _take(self.std, rows, cols),
                                   self.levels, q)


def _columns(cols: Any) -> Any:
    """A wheel index as a one-element list, so selections stay two-dimensional."""
    return [cols] if isinstance(cols, (int, np.integer)) else cols


def _take(a: np.ndarray, rows: Any, cols: Any) -> np.ndarray:
    """``a[rows][:, cols]`` kept two-dimensional."""
    return a[rows][:, _columns(cols)]


def gaussian(pred: Prediction) -> GaussianPredictive:
    """The raw (uncalibrated) predictive distribution of a probabilistic estimator."""
    if pred.std is None:
        raise ValueError("a point prediction has no predictive distribution; calibrate it first")
    return GaussianPredictive(pred.mean, np.maximum(pred.std, MIN_STD))


def run_weights(runs: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
    """(n,) sample weights summing to 1 with every run's samples summing to 1/R (module docstring); with ``groups``
    (one label per sample, e.g. the held-out vehicle) every group sums to 1/G and its runs share that equally."""
    runs = np.asarray(runs).astype(str)
    if groups is None:
        _, inverse, counts = np.unique(runs, return_inverse=True, return_counts=True)
        return 1.0 / (len(counts) * counts[inverse])
    groups = np.asarray(groups).astype(str)
    if len(groups) != len(runs):
        raise CalibrationError(f"calibration: {len(groups)} group labels for {len(runs)} samples")
    _, g_inverse = np.unique(groups, return_inverse=True)
    _, r_inverse, r_counts = np.unique(np.char.add(np.char.add(groups, "\x00"), runs), return_inverse=True, return_counts=True)
    runs_per_group = np.bincount(g_inverse[np.unique(r_inverse, return_index=True)[1]])
    return 1.0 / (len(runs_per_group) * runs_per_group[g_inverse] * r_counts[r_inverse])


def weighted_quantiles(scores: np.ndarray, weights: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Smallest score whose weighted CDF reaches each level (levels above the total weight: the largest score)."""
    order = np.argsort(scores, kind="stable")
    s, cum = scores[order], np.cumsum(weights[order])
    idx = np.searchsorted(cum, np.asarray(levels, float) * cum[-1] * (1.0 - 1e-12), side="left")
    return s[np.minimum(idx, len(s) - 1)]


@dataclass(frozen=True)
class Calibrator:
    """A fitted calibration of one estimator (module docstring): per-wheel factors and, for conformal, quantiles."""

    method: str
    factor: np.ndarray  # (4,) Gaussian-equivalent std = factor * sigma
    levels: np.ndarray  # (L,) conformal levels (empty for variance scaling)
    q: np.ndarray  # (L, 4) conformal |z| quantiles (empty for variance scaling)
    runs: int  # validation runs it was fitted on
    samples: int

    @classmethod
    def fit(cls, truth: np.ndarray, pred: Prediction, runs: Sequence[Any] | np.ndarray, method: str = "conformal",
            groups: Sequence[Any] | np.ndarray | None = None) -> "Calibrator":
        """Calibrate on validation truths (samples, 4), the estimator's validation prediction and each row's run id
        (and, across vehicles, each row's group: :func:`run_weights`)."""
        if method not in METHODS:
            raise CalibrationError(f"unknown calibration method '{method}'; valid: {', '.join(METHODS)}")
        truth = np.asarray(truth, float)
        runs = np.asarray(runs)
        if truth.shape != pred.mean.shape or len(runs) != len(truth):
            raise CalibrationError(f"calibration: truth {truth.shape}, prediction {pred.mean.shape} and {len(runs)} run ids do not match")
        if len(truth) == 0:
            raise CalibrationError("calibration: no validation samples")
        z = (truth - pred.mean) / _scale(pred)
        if not np.isfinite(z).all():
            raise CalibrationError("calibration: the validation truths or predictions are not finite")
        w = run_weights(runs, groups)
        factor = np.maximum(np.sqrt(w @ (z * z)), MIN_STD)
        n_runs = len(np.unique(runs.astype(str)))
        if method == "variance-scaling":
            return cls(method, factor, np.zeros(0), np.zeros((0, truth.shape[1])), n_runs, len(truth))
        corrected = np.minimum(GRID * (len(truth) + 1) / len(truth), 1.0)
        q = np.stack([weighted_quantiles(np.abs(z[:, k]), w, corrected) for k in range(truth.shape[1])], axis=1)
        return cls(method, factor, GRID.copy(), q, n_runs, len(truth))

    def std(self, std: np.ndarray | None) -> np.ndarray:
        """The calibrated Gaussian-equivalent std for the estimator's own std (None: a point estimator)."""
        scale = np.ones_like(self.factor) if std is None else np.maximum(std, MIN_STD)
        return scale * self.factor

    def apply(self, pred: Prediction) -> GaussianPredictive | ConformalPredictive:
        """The calibrated predictive distribution of ``pred`` (a later prediction of the estimator it was fitted on)."""
        scale = _scale(pred)
        std = scale * self.factor
        if self.method == "variance-scaling":
            return GaussianPredictive(pred.mean, std)
        return ConformalPredictive(pred.mean, scale, std, self.levels, self.q)

    def prediction(self, pred: Prediction) -> Prediction:
        """``pred`` with its std replaced by the calibrated Gaussian-equivalent std."""
        return Prediction(pred.mean, _scale(pred) * self.factor)

    def state(self) -> dict[str, Any]:
        return {"method": self.method, "factor": self.factor, "levels": self.levels, "q": self.q, "runs": self.runs,
                "samples": self.samples}

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> "Calibrator":
        return cls(str(state["method"]), np.asarray(state["factor"], float), np.asarray(state["levels"], float),
                   np.asarray(state["q"], float), int(state["runs"]), int(state["samples"]))


def _scale(pred: Prediction) -> np.ndarray:
    return np.ones_like(pred.mean) if pred.std is None else np.maximum(pred.std, MIN_STD)


class CalibratedOnline:
    """An online server whose std is the calibrated one: ``update(row) -> (mean, calibrator.std(std))``."""

    def __init__(self, inner: OnlineEstimator, calibrator: Calibrator) -> None:
        self._inner = inner
        self._calibrator = calibrator

    def update(self, row: Any) -> tuple[np.ndarray, np.ndarray]:
        mean, std = self._inner.update(row)
        return mean, self._calibrator.std(std)

    def reset(self, run_id: str | None = None) -> None:
        self._inner.reset(run_id)


def calibrated_online(estimator: Any, calibrator: Calibrator) -> CalibratedOnline:
    """Sample-by-sample serving of a fitted estimator with its calibrated std (the batch ``Calibrator.std``)."""
    return CalibratedOnline(estimator.online(), calibrator)


def ensemble(predictions: Sequence[Prediction]) -> Prediction:
    """One predictive distribution from several seeds: mean of means, mean of variances + variance of means."""
    if not predictions:
        raise ValueError("ensemble: no predictions")
    means = np.stack([p.mean for p in predictions])
    var = np.stack([np.zeros_like(p.mean) if p.std is None else p.std**2 for p in predictions]).mean(axis=0)
    return Prediction(means.mean(axis=0), np.sqrt(var + means.var(axis=0)))
