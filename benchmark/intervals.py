"""95 % intervals of the table cells: a two-level bootstrap over test runs and training seeds.

A cell is the mean over training seeds of a metric computed over the test runs. Its sampling
spread has two sources: which runs happen to be in the test split (roads, manoeuvre draws,
sensor errors) and which training seeds were drawn. Each bootstrap replicate resamples both,
independently and with replacement: the test runs (``R`` of them, multinomial counts ``w``) and
the seeds (``S``, counts ``v``), and recomputes the cell from the per-run sufficient statistics
(:class:`RunStats`) of every seed::

    RMSE_s*     = sqrt( sum_r w_r sse_sr / sum_r w_r n_r )       (sum of squared errors, samples)
    MaxError_s* = max_{r: w_r > 0} max_sr                         (largest absolute error)
    cell*       = sum_s v_s metric_s* / S

The interval is the percentile interval of ``cell*`` (``scipy.stats.bootstrap`` resamples one
level of independent samples, so the two-level resampling is written here with numpy). A
deterministic estimator (every seed the same) gets the run spread alone.

Best against runner-up: the difference of the two cells with the *same* run and seed resamples
in every replicate (paired per test run), so the spread the two share cancels; "best" is only
claimed when that difference's interval excludes zero.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

LEVEL = 0.95
RESAMPLES = 2000
SEED = 0  # the bootstrap's own generator: the same tables from the same predictions
STATISTICS = ("rmse", "max_error")


@dataclass(frozen=True)
class RunStats:
    """Per (training seed, test run) sufficient statistics of one estimator; arrays of shape (seeds, runs)."""

    sse: np.ndarray  # sum of squared errors over the run's samples and wheels (N^2)
    count: np.ndarray  # squared errors summed (samples x wheels)
    max_abs: np.ndarray  # largest absolute error in the run (N)

    def __post_init__(self) -> None:
        shapes = {np.shape(self.sse), np.shape(self.count), np.shape(self.max_abs)}
        if len(shapes) != 1 or len(next(iter(shapes))) != 2:
            raise ValueError(f"run stats: sse, count and max_abs need one (seeds, runs) shape, got {sorted(shapes)}")


@dataclass(frozen=True)
class Interval:
    """A cell: its value (mean over seeds on all test runs) and the bootstrap interval."""

    value: float
    low: float
    high: float
    level: float = LEVEL

    @property
    def half_width(self) -> float:
        return 0.5 * (self.high - self.low)

    def excludes_zero(self) -> bool:
        return self.low > 0.0 or self.high < 0.0

    def to_dict(self) -> dict[str, float]:
        return {"value": self.value, "low": self.low, "high": self.high, "level": self.level}


@dataclass(frozen=True)
class Comparison:
    """The best row against the runner-up in one column: ``difference`` = runner-up - best (> 0: best is lower)."""

    best: str
    runner_up: str
    difference: Interval

    @property
    def significant(self) -> bool:
        return self.difference.excludes_zero()

    def to_dict(self) -> dict[str, object]:
        return {"best": self.best, "runner_up": self.runner_up, "difference": self.difference.to_dict(),
                "significant": self.significant}


def resample_weights(runs: int, seeds: int, resamples: int = RESAMPLES,
                     seed: int = SEED) -> tuple[np.ndarray, np.ndarray]:
    """Bootstrap counts: (resamples, runs) for the test runs and (resamples, seeds) for the training seeds."""
    if runs < 1 or seeds < 1:
        raise ValueError(f"bootstrap: needs >= 1 test run and seed, got {runs} runs and {seeds} seeds")
    rng = np.random.default_rng(seed)
    w = rng.multinomial(runs, np.full(runs, 1.0 / runs), size=resamples).astype(float)
    v = rng.multinomial(seeds, np.full(seeds, 1.0 / seeds), size=resamples).astype(float)
    return w, v


def per_seed(stats: RunStats, statistic: str, w: np.ndarray) -> np.ndarray:
    """The statistic of every seed under run weights ``w`` (resamples, runs): (resamples, seeds)."""
    if statistic == "rmse":
        return np.sqrt((w @ stats.sse.T) / (w @ stats.count.T))
    if statistic == "max_error":
        present = w[:, None, :] > 0  # (resamples, 1, runs)
        return np.where(present, stats.max_abs[None, :, :], -np.inf).max(axis=-1)
    raise ValueError(f"unknown statistic '{statistic}'; valid: {', '.join(STATISTICS)}")


def replicates(stats: RunStats, statistic: str, w: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The cell in every replicate: mean over resampled seeds of the statistic on resampled runs."""
    return (per_seed(stats, statistic, w) * v).sum(axis=1) / v.sum(axis=1)


def point(stats: RunStats, statistic: str) -> float:
    """The cell itself: every run once, every seed once."""
    ones = np.ones((1, stats.sse.shape[1]))
    return float(per_seed(stats, statistic, ones).mean())


def _percentile(value: float, draws: np.ndarray, level: float) -> Interval:
    lo, hi = np.quantile(draws, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return Interval(float(value), float(lo), float(hi), level)


def cell_interval(stats: RunStats, statistic: str, level: float = LEVEL, resamples: int = RESAMPLES,
                  seed: int = SEED) -> Interval:
    """The cell's value and its two-level bootstrap interval (module docstring)."""
    w, v = resample_weights(stats.sse.shape[1], stats.sse.shape[0], resamples, seed)
    return _percentile(point(stats, statistic), replicates(stats, statistic, w, v), level)


def compare(stats: Mapping[str, RunStats], statistic: str, level: float = LEVEL, resamples: int = RESAMPLES,
            seed: int = SEED) -> Comparison | None:
    """Best (lowest cell) against runner-up with the paired interval of their difference; None with < 2 rows.

    Every row holds the same test runs and training seeds in the same order: each replicate applies
    one run resample and one seed resample to both rows (seed ``i`` of one paired with seed ``i``
    of the other)."""
    if len(stats) < 2:
        return None
    shapes = {s.sse.shape for s in stats.values()}
    if len(shapes) != 1:
        raise ValueError(f"bootstrap: the rows hold different (seeds, test runs): {sorted(shapes)}")
    seeds, runs = shapes.pop()
    values = {k: point(s, statistic) for k, s in stats.items()}
    best, runner_up = sorted(values, key=lambda k: values[k])[:2]
    w, v = resample_weights(runs, seeds, resamples, seed)
    diff = replicates(stats[runner_up], statistic, w, v) - replicates(stats[best], statistic, w, v)
    return Comparison(best, runner_up, _percentile(values[runner_up] - values[best], diff, level))


@dataclass(frozen=True)
class PairRuns:
    """One (estimator, training seed) pair's errors summed per test run (rows) and wheel (columns)."""

    run_ids: np.ndarray  # (runs,) in the order of the test frames
    sse: np.ndarray  # (runs, wheels) sum of squared errors (N^2)
    samples: np.ndarray  # (runs,) samples of the run
    max_abs: np.ndarray  # (runs, wheels) largest absolute error (N)

    @classmethod
    def from_errors(cls, errors: np.ndarray, run_ids: np.ndarray) -> PairRuns:
        """From the errors (samples, wheels) and each sample's run id (runs in order of first appearance)."""
        err = np.asarray(errors, float)
        order, first, idx = np.unique(np.asarray(run_ids).astype(str), return_index=True, return_inverse=True)
        rank = np.argsort(np.argsort(first))  # unique() sorts by name; keep the frames' order
        idx = rank[idx]
        n = len(order)
        sse = np.stack([np.bincount(idx, weights=err[:, j] ** 2, minlength=n) for j in range(err.shape[1])], axis=1)
        max_abs = np.full((n, err.shape[1]), -np.inf)
        np.maximum.at(max_abs, idx, np.abs(err))
        return cls(order[np.argsort(first)], sse, np.bincount(idx, minlength=n).astype(float), max_abs)

    def stats(self, rows: np.ndarray | slice = slice(None), wheel: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sse, count, max_abs) per selected run, for one wheel or the wheels pooled."""
        sse, mx, n = self.sse[rows], self.max_abs[rows], self.samples[rows]
        if wheel is None:
            return sse.sum(axis=1), n * sse.shape[1], mx.max(axis=1)
        return sse[:, wheel], n.copy(), mx[:, wheel]


def stack(pairs: list[PairRuns], rows: np.ndarray | slice = slice(None), wheel: int | None = None) -> RunStats:
    """The :class:`RunStats` of one estimator over its seeds (every pair holds the same test runs)."""
    if any(not np.array_equal(p.run_ids, pairs[0].run_ids) for p in pairs):
        raise ValueError("bootstrap: the pairs of one estimator hold different test runs")
    parts = [p.stats(rows, wheel) for p in pairs]
    return RunStats(*(np.stack([q[k] for q in parts]) for k in range(3)))
