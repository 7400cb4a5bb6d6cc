"""Error and uncertainty metrics of wheel-load predictions, and their rows of the results table.

Every metric pools its inputs: called on (samples, 4) arrays it covers all samples and all four
wheels at once, which is the report's definition (e.g. RMSE = sqrt of the mean squared error over
all test samples and all four wheels).

* ``rmse``: sqrt(mean((y - mu)^2)); ``max_error``: max |y - mu|.
* ``nll``: mean Gaussian negative log-likelihood, 0.5 log(2 pi sigma^2) + (y - mu)^2 / (2 sigma^2)
  (nats per sample and wheel).
* ``crps``: mean continuous ranked probability score of N(mu, sigma^2), closed form
  sigma [z (2 Phi(z) - 1) + 2 phi(z) - 1/sqrt(pi)], z = (y - mu)/sigma (N).
* ``coverage_<p>``: fraction of truths inside the central p % interval mu +- z_p sigma,
  ``width_<p>`` its mean width 2 z_p sigma (N), at p = 50, 80, 90, 95.
* ``ece``: expected calibration error, the mean over the nominal levels 5, 10, ..., 95 % of
  |observed coverage - nominal| of the central intervals.
* ``pit``: probability integral transform F(y) of every truth (a histogram of it is flat when
  calibrated).

A calibrated (non-Gaussian) predictive distribution (:mod:`estimators.calibration`) is scored the
same way through its own intervals and quantiles: coverage and width from its central intervals,
PIT from its CDF, CRPS by the quantile score, CRPS = 2 int_0^1 QS_tau d tau with the pinball loss
QS_tau = (1{y < q_tau} - tau)(q_tau - y), by the midpoint rule on :data:`CRPS_QUANTILES` levels,
and the NLL of its Gaussian-equivalent std.
* ``nees``: normalised estimation error squared (y - mu)^T P^-1 (y - mu) per sample with the
  diagonal covariance P = diag(sigma^2), averaged over samples; its expected value for a
  consistent filter is the number of wheels pooled (4 for all, 1 per wheel).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from scipy import special, stats

from benchmark.results import ALL
from estimators.calibration import GaussianPredictive, Predictive
from suspension_sim.mjcf import CORNERS

COVERAGE_LEVELS = (0.50, 0.80, 0.90, 0.95)
ECE_LEVELS = tuple(round(0.05 * k, 2) for k in range(1, 20))  # 5 %, 10 %, ..., 95 %: the reliability diagram's levels
CRPS_QUANTILES = 200  # midpoint levels of the quantile-score CRPS of a non-Gaussian predictive distribution
PIT_BINS = 20
POINT_METRICS = ("rmse", "max_error")
PROBABILISTIC_METRICS = ("nll", "crps", "ece", *(f"{k}_{round(100 * p)}" for p in COVERAGE_LEVELS for k in ("coverage", "width")))
# Estimators that are recursive state estimators: NEES (filter consistency) is theirs alone.
FILTERS = frozenset({"ekf"})


def rmse(truth: np.ndarray, mean: np.ndarray) -> float:
    err = np.asarray(mean, float) - np.asarray(truth, float)
    return float(np.sqrt(np.mean(err**2)))


def max_error(truth: np.ndarray, mean: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(mean, float) - np.asarray(truth, float))))


def gaussian_nll(truth: np.ndarray, mean: np.ndarray, std: np.ndarray) -> float:
    var = np.asarray(std, float) ** 2
    err2 = (np.asarray(truth, float) - np.asarray(mean, float)) ** 2
    return float(np.mean(0.5 * np.log(2.0 * np.pi * var) + err2 / (2.0 * var)))


def crps_gaussian(truth: np.ndarray, mean: np.ndarray, std: np.ndarray) -> float:
    sigma = np.asarray(std, float)
    z = (np.asarray(truth, float) - np.asarray(mean, float)) / sigma
    crps = sigma * (z * special.erf(z / np.sqrt(2.0)) + 2.0 * stats.norm.pdf(z) - 1.0 / np.sqrt(np.pi))
    return float(np.mean(crps))


def interval_z(level: float) -> float:
    """Half-width in standard deviations of the central ``level`` interval of a Gaussian."""
    return float(stats.norm.ppf(0.5 + level / 2.0))


def coverage(truth: np.ndarray, mean: np.ndarray, std: np.ndarray, level: float) -> tuple[float, float]:
    """(fraction of truths inside the central ``level`` interval of N(mean, std^2), its mean width in N)."""
    return interval_coverage(truth, GaussianPredictive(np.asarray(mean, float), np.asarray(std, float)), level)


def interval_coverage(truth: np.ndarray, dist: Predictive, level: float) -> tuple[float, float]:
    """(fraction of truths inside the central ``level`` interval of ``dist``, its mean width in N)."""
    half = dist.half_width(level)
    inside = np.abs(np.asarray(truth, float) - dist.mean) <= half
    return float(np.mean(inside)), float(np.mean(2.0 * half))


def reliability(truth: np.ndarray, dist: Predictive, levels: Sequence[float] = ECE_LEVELS) -> np.ndarray:
    """Observed coverage of the central interval at each nominal level (the reliability diagram)."""
    return np.array([interval_coverage(truth, dist, p)[0] for p in levels])


def ece(truth: np.ndarray, dist: Predictive, levels: Sequence[float] = ECE_LEVELS) -> float:
    """Mean over ``levels`` of |observed - nominal coverage|."""
    return float(np.mean(np.abs(reliability(truth, dist, levels) - np.asarray(levels, float))))


def pit(truth: np.ndarray, dist: Predictive) -> np.ndarray:
    """F(y) of every truth under its predictive distribution."""
    return dist.cdf(np.asarray(truth, float))


def pit_histogram(truth: np.ndarray, dist: Predictive, bins: int = PIT_BINS) -> np.ndarray:
    """Counts of the PIT values in ``bins`` equal bins of [0, 1]."""
    return np.histogram(np.clip(pit(truth, dist), 0.0, 1.0), bins=bins, range=(0.0, 1.0))[0]


def crps_quantile(truth: np.ndarray, dist: Predictive, n: int = CRPS_QUANTILES) -> float:
    """Mean CRPS by the quantile score, 2 int_0^1 QS_tau d tau, midpoint rule on ``n`` levels (module docstring)."""
    y = np.asarray(truth, float)
    total = np.zeros_like(y)
    for tau in (np.arange(n) + 0.5) / n:
        q = dist.quantile(float(tau))
        total += ((y < q).astype(float) - tau) * (q - y)
    return float(np.mean(2.0 * total / n))


def crps(truth: np.ndarray, dist: Predictive) -> float:
    """Mean CRPS: closed form for a Gaussian, the quantile score otherwise."""
    if isinstance(dist, GaussianPredictive):
        return crps_gaussian(truth, dist.mean, dist.std)
    return crps_quantile(truth, dist)


def nees(truth: np.ndarray, mean: np.ndarray, std: np.ndarray) -> float:
    """Mean over samples of the NEES with a diagonal covariance; 1-D inputs are one wheel."""
    z2 = ((np.asarray(truth, float) - np.asarray(mean, float)) / np.asarray(std, float)) ** 2
    return float(np.mean(z2.sum(axis=-1) if z2.ndim == 2 else z2))


def metric_names(estimator: str, probabilistic: bool) -> tuple[str, ...]:
    """The metrics reported for an estimator (registry name) of the given kind."""
    names = POINT_METRICS
    if probabilistic:
        names += PROBABILISTIC_METRICS
        if estimator in FILTERS:
            names += ("nees",)
    return names


def evaluate(truth: np.ndarray, mean: np.ndarray, std: np.ndarray | None, names: Sequence[str],
             dist: Predictive | None = None) -> dict[str, float]:
    """``names`` metrics of one slice of predictions; ``dist`` (default N(mean, std^2)) for the uncertainty metrics."""
    values: dict[str, float] = {}
    if dist is None and std is not None:
        dist = GaussianPredictive(np.asarray(mean, float), np.asarray(std, float))
    for name in names:
        if name == "rmse":
            values[name] = rmse(truth, mean)
        elif name == "max_error":
            values[name] = max_error(truth, mean)
        elif dist is None:
            raise ValueError(f"metric '{name}' needs a standard deviation (a probabilistic estimator)")
        elif name == "nll":
            values[name] = gaussian_nll(truth, mean, dist.std)
        elif name == "crps":
            values[name] = crps(truth, dist)
        elif name == "ece":
            values[name] = ece(truth, dist)
        elif name.startswith(("coverage_", "width_")):
            level = int(name.split("_")[1]) / 100.0
            cov, width = interval_coverage(truth, dist, level)
            values[name] = cov if name.startswith("coverage_") else width
        elif name == "nees":
            values[name] = nees(truth, mean, dist.std)
        else:
            raise ValueError(f"unknown metric '{name}'; valid: {', '.join(POINT_METRICS + PROBABILISTIC_METRICS + ('nees',))}")
    return values


def score(truth: np.ndarray, mean: np.ndarray, std: np.ndarray | None, vehicles: np.ndarray,
          names: Sequence[str], dist: Predictive | None = None, **keys: Any) -> list[dict[str, Any]]:
    """Results-table rows: every metric for all test vehicles pooled and each one, all wheels pooled and each.

    ``truth``, ``mean``, ``std``: (samples, 4) in wheel order fl, fr, rl, rr; ``vehicles``: (samples,)
    vehicle names; ``dist``: a calibrated predictive distribution (default N(mean, std^2));
    ``keys``: the remaining columns (estimator, scenario, split, seed).
    """
    if dist is None and std is not None:
        dist = GaussianPredictive(np.asarray(mean, float), np.asarray(std, float))
    rows = []
    for vehicle, sel in _vehicle_slices(vehicles):
        for wheel, cols in [(ALL, slice(None))] + [(w, [i]) for i, w in enumerate(CORNERS)]:
            t, m = truth[sel][:, cols], mean[sel][:, cols]
            d = None if dist is None else dist.select(sel, cols)
            for metric, value in evaluate(t, m, None if d is None else d.std, names, d).items():
                rows.append({**keys, "vehicle": vehicle, "wheel": wheel, "metric": metric, "value": value})
    return rows


def _vehicle_slices(vehicles: np.ndarray) -> Iterator[tuple[str, np.ndarray | slice]]:
    yield ALL, slice(None)
    names = np.asarray(vehicles)
    unique = sorted(set(names.tolist()))
    if len(unique) > 1:
        for v in unique:
            yield v, names == v


def grouped_rmse(truth: np.ndarray, mean: np.ndarray, groups: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(group names sorted, RMSE per group pooled over the four wheels (N), samples per group)."""
    labels = np.asarray(groups).astype(str)
    names = sorted(set(labels.tolist()))
    err2 = ((np.asarray(mean, float) - np.asarray(truth, float)) ** 2).mean(axis=-1)
    rmse_ = np.array([np.sqrt(err2[labels == n].mean()) for n in names])
    return names, rmse_, np.array([int((labels == n).sum()) for n in names])


def bin_edges(values: np.ndarray, step: float) -> np.ndarray:
    """Edges from 0 in steps of ``step`` up to the first edge at or above ``max(values)`` (at least one bin)."""
    top = float(np.max(values)) if len(values) else 0.0
    return step * np.arange(max(1, int(np.ceil(top / step))) + 1)


def binned_errors(truth: np.ndarray, mean: np.ndarray, x: np.ndarray, edges: np.ndarray) -> dict[str, np.ndarray]:
    """RMSE and mean absolute error (N, pooled over the wheels) and samples per bin of ``x``; bins [e_i, e_i+1),
    the last one closed, values beyond the edges in the end bins; empty bins nan."""
    idx = np.clip(np.searchsorted(edges, np.asarray(x, float), side="right") - 1, 0, len(edges) - 2)
    err = np.asarray(mean, float) - np.asarray(truth, float)
    n = len(edges) - 1
    count = np.bincount(idx, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        mse = np.bincount(idx, weights=(err**2).mean(axis=-1), minlength=n) / count
        mae = np.bincount(idx, weights=np.abs(err).mean(axis=-1), minlength=n) / count
    return {"rmse": np.sqrt(mse), "mae": mae, "count": count}
