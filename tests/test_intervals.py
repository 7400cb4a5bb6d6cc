"""benchmark.intervals: the two-level bootstrap against analytic intervals, and the paired best-vs-runner-up test."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from benchmark.intervals import PairRuns, RunStats, cell_interval, compare, stack

Z = stats.norm.ppf(0.975)


def _stats(errors: np.ndarray) -> RunStats:
    """RunStats of errors shaped (seeds, runs, samples)."""
    return RunStats((errors**2).sum(axis=-1), np.full(errors.shape[:2], float(errors.shape[-1])), np.abs(errors).max(axis=-1))


def test_rmse_interval_over_runs_matches_the_analytic_interval() -> None:
    """iid N(0, s^2) errors, 60 runs of 50 samples: the RMSE is sqrt of the mean of the per-run mean squares, so
    its normal interval is +- z sd(per-run mean square) / (sqrt(R) 2 RMSE) (delta method), ~ s / sqrt(2 N)."""
    sigma, runs, samples = 40.0, 60, 50
    for seed in range(3):
        errors = np.random.default_rng(seed).normal(0.0, sigma, (1, runs, samples))
        cell = cell_interval(_stats(errors), "rmse", resamples=4000)
        ms = np.mean(errors[0] ** 2, axis=-1)
        analytic = 2 * Z * ms.std(ddof=1) / np.sqrt(runs) / (2 * np.sqrt(ms.mean()))
        assert cell.value == pytest.approx(np.sqrt(np.mean(errors**2)))
        assert (cell.high - cell.low) == pytest.approx(analytic, rel=0.10)
        assert (cell.high - cell.low) == pytest.approx(2 * Z * sigma / np.sqrt(2 * runs * samples), rel=0.25)
        assert cell.low < cell.value < cell.high


def test_seed_spread_enters_the_interval() -> None:
    """Seeds with their own error scale and runs long enough that the run spread vanishes: the interval
    is that of a mean over seeds, 2 z sd / sqrt(S) (population sd, the bootstrap's plug-in)."""
    rng = np.random.default_rng(2)
    scales = rng.lognormal(np.log(100.0), 0.2, 40)
    errors = rng.normal(0.0, 1.0, (1, 30, 4000)) * scales[:, None, None]
    cell = cell_interval(_stats(errors), "rmse", resamples=4000)
    per_seed = np.sqrt(np.mean(errors**2, axis=(1, 2)))
    assert cell.value == pytest.approx(per_seed.mean())
    assert (cell.high - cell.low) == pytest.approx(2 * Z * per_seed.std() / np.sqrt(len(scales)), rel=0.10)


def test_max_error_is_the_largest_and_a_deterministic_estimator_has_a_run_interval() -> None:
    errors = np.random.default_rng(3).standard_t(4, (1, 40, 200)) * 10.0
    st = _stats(np.repeat(errors, 3, axis=0))  # three seeds, identical: no seed spread
    cell = cell_interval(st, "max_error")
    assert cell.value == pytest.approx(np.abs(errors).max()) and cell.high == pytest.approx(cell.value)
    assert cell.low < cell.value
    rmse = cell_interval(st, "rmse")
    assert rmse.high - rmse.low > 0


def test_paired_difference_excludes_zero_only_for_a_clearly_better_estimator() -> None:
    rng = np.random.default_rng(4)
    scale = rng.uniform(20.0, 200.0, (1, 50, 1))  # runs differ a lot in difficulty
    base = rng.normal(0.0, 1.0, (3, 50, 100)) * scale
    better = _stats(base)
    worse = _stats(1.05 * base + rng.normal(0.0, 2.0, base.shape))
    c = compare({"a": worse, "b": better}, "rmse")
    assert c is not None and (c.best, c.runner_up) == ("b", "a")
    assert c.significant and c.difference.low > 0
    assert not cell_interval(better, "rmse").high < cell_interval(worse, "rmse").low  # unpaired intervals overlap
    tie = compare({"a": better, "b": _stats(rng.normal(0.0, 1.0, base.shape) * scale)}, "rmse")  # same error law
    assert tie is not None and not tie.significant and tie.difference.low <= 0 <= tie.difference.high
    assert compare({"a": better}, "rmse") is None
    with pytest.raises(ValueError, match="different"):
        compare({"a": better, "b": _stats(base[:, :10])}, "rmse")


def test_pair_runs_from_samples() -> None:
    errors = np.array([[1.0, -2.0], [3.0, 0.0], [-4.0, 1.0], [0.5, 0.5]])
    pr = PairRuns.from_errors(errors, np.array(["r2", "r2", "r1", "r0"]))
    assert pr.run_ids.tolist() == ["r2", "r1", "r0"]  # the frames' order
    assert pr.sse.tolist() == [[10.0, 4.0], [16.0, 1.0], [0.25, 0.25]] and pr.samples.tolist() == [2.0, 1.0, 1.0]
    sse, count, max_abs = pr.stats(np.array([True, True, False]))
    assert sse.tolist() == [14.0, 17.0] and count.tolist() == [4.0, 2.0] and max_abs.tolist() == [3.0, 4.0]
    st = stack([pr, pr], wheel=1)
    assert st.sse.shape == (2, 3) and st.max_abs[0].tolist() == [2.0, 1.0, 0.5]
    assert cell_interval(stack([pr]), "rmse").value == pytest.approx(np.sqrt(np.mean(errors**2)))
