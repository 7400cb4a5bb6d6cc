"""estimators.calibration and the uncertainty metrics: conformal coverage on a synthetic heteroscedastic problem,
run weighting, the metric functions against hand-computed values, and calibrated online serving."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import integrate, stats

import estimators
from benchmark import metrics
from datagen.schema import RUN_KEY, TARGETS, VEHICLE_KEY
from estimators.base import Prediction
from estimators.calibration import (
    GRID,
    CalibrationError,
    Calibrator,
    ConformalPredictive,
    GaussianPredictive,
    calibrated_online,
    ensemble,
    run_weights,
    weighted_quantiles,
)

LEVELS = (0.50, 0.80, 0.90, 0.95)


def _heteroscedastic(rng: np.random.Generator, runs: int, per_run: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """y = 3 sin(2 pi x) + sigma(x) e per wheel, sigma(x) = 0.2 + 2 x, e Student-t (5 dof) with a per-run offset.

    Returns truth, the exact mean, the true sigma and the run id of every sample."""
    x = rng.uniform(0.0, 1.0, size=(runs * per_run, 4))
    sigma = 0.2 + 2.0 * x * np.array([1.0, 1.0, 0.5, 0.5])
    offset = np.repeat(rng.normal(0.0, 0.3, size=(runs, 4)), per_run, axis=0)  # correlated within a run
    e = (rng.standard_t(5, size=x.shape) + offset) / math.sqrt(5 / 3 + 0.09)
    mean = 3.0 * np.sin(2 * np.pi * x)
    return mean + sigma * e, mean, sigma, np.repeat(np.arange(runs), per_run)


@pytest.mark.parametrize("normalised", [True, False], ids=["own-std", "point-estimator"])
def test_conformal_reaches_nominal_coverage_on_heteroscedastic_data(normalised: bool) -> None:
    rng = np.random.default_rng(0)
    y_val, mu_val, s_val, runs_val = _heteroscedastic(rng, 300, 40)
    y_test, mu_test, s_test, _ = _heteroscedastic(rng, 300, 40)
    # the estimator's own std is wrong by a factor 3 (too confident), but has the right shape
    std_val, std_test = (s_val / 3.0, s_test / 3.0) if normalised else (None, None)
    cal = Calibrator.fit(y_val, Prediction(mu_val, std_val), runs_val, "conformal")
    dist = cal.apply(Prediction(mu_test, std_test))
    assert isinstance(dist, ConformalPredictive)
    for level in LEVELS:
        cov, _ = metrics.interval_coverage(y_test, dist, level)
        assert cov == pytest.approx(level, abs=0.02), level
    raw = GaussianPredictive(mu_test, std_test) if normalised else None
    if raw is not None:
        assert metrics.interval_coverage(y_test, raw, 0.90)[0] < 0.6  # what calibration repaired
        # normalised scores adapt the width to sigma(x); the point version cannot, so it is wider on average
        point = Calibrator.fit(y_val, Prediction(mu_val), runs_val).apply(Prediction(mu_test))
        assert metrics.interval_coverage(y_test, dist, 0.9)[1] < metrics.interval_coverage(y_test, point, 0.9)[1]


def test_variance_scaling_repairs_a_gaussian_std_off_by_a_factor() -> None:
    rng = np.random.default_rng(1)
    sigma = rng.uniform(50.0, 300.0, size=(40_000, 4))
    mean = rng.normal(3000.0, 400.0, size=sigma.shape)
    truth = mean + sigma * rng.normal(size=sigma.shape)
    runs = np.repeat(np.arange(400), 100)
    cal = Calibrator.fit(truth[:20_000], Prediction(mean[:20_000], sigma[:20_000] * 0.25), runs[:20_000], "variance-scaling")
    np.testing.assert_allclose(cal.factor, 4.0, rtol=0.03)
    dist = cal.apply(Prediction(mean[20_000:], sigma[20_000:] * 0.25))
    assert isinstance(dist, GaussianPredictive)
    for level in LEVELS:
        assert metrics.interval_coverage(truth[20_000:], dist, level)[0] == pytest.approx(level, abs=0.01)


def test_every_run_weighs_the_same_and_the_finite_sample_correction() -> None:
    w = run_weights(np.array(["a"] * 3 + ["b"]))
    np.testing.assert_allclose(w, [1 / 6, 1 / 6, 1 / 6, 1 / 2])
    # a long run of small scores does not dominate: the median lies in the short run's larger scores
    scores = np.array([0.1, 0.1, 0.1, 5.0])
    assert weighted_quantiles(scores, w, np.array([0.5, 0.51]))[1] == 5.0
    # unweighted: the ceil((n + 1) p)-th smallest score, as split conformal prescribes
    z = np.arange(1.0, 20.0)  # 19 scores: the 90 % quantile is the ceil(20 * 0.9) = 18th
    truth = np.zeros((19, 4))
    cal = Calibrator.fit(truth + z[:, None], Prediction(truth), np.arange(19), "conformal")
    assert cal.q[np.flatnonzero(np.isclose(GRID, 0.90))[0]].tolist() == [18.0] * 4
    assert cal.q[-1].tolist() == [19.0] * 4  # beyond n / (n + 1): capped at the largest score


def test_every_group_weighs_the_same_then_every_run_in_it() -> None:
    # vehicle a: runs r1 (2 samples), r2 (1 sample); vehicle b: run r3 (3 samples)
    runs = np.array(["r1", "r1", "r2", "r3", "r3", "r3"])
    groups = np.array(["a", "a", "a", "b", "b", "b"])
    np.testing.assert_allclose(run_weights(runs, groups), [1 / 8, 1 / 8, 1 / 4, 1 / 6, 1 / 6, 1 / 6])
    np.testing.assert_allclose(run_weights(runs), [1 / 6, 1 / 6, 1 / 3, 1 / 9, 1 / 9, 1 / 9])
    with pytest.raises(CalibrationError, match="5 group labels for 6 samples"):
        run_weights(runs, groups[:5])


def test_cross_vehicle_conformal_covers_a_new_vehicle_as_the_held_out_vehicles_grow() -> None:
    """Vehicles differ in error scale (lognormal, sd 0.5 of the log), drawn once per vehicle of 10 runs of 50
    samples. Calibrated on G held-out vehicles pooled (each weighing the same), 95 % intervals cover a new
    vehicle at 95 % on average with G = 20; one validation vehicle undercovers on average (0.88 here): the
    benchmark's single validation car is one draw of this spread."""
    rng = np.random.default_rng(11)

    def vehicle(name: str) -> tuple[np.ndarray, np.ndarray]:
        scale = np.exp(rng.normal(0.0, 0.5))
        runs = np.repeat([f"{name}/{r}" for r in range(10)], 50)
        return scale * rng.standard_normal((len(runs), 4)), runs

    mean_coverage = {}
    for g in (1, 20):
        coverage = []
        for trial in range(200):
            held_out = [vehicle(f"v{trial}-{k}") for k in range(g)]
            y, runs = np.concatenate([v[0] for v in held_out]), np.concatenate([v[1] for v in held_out])
            cal = Calibrator.fit(y, Prediction(np.zeros_like(y)), runs, "conformal", groups=np.repeat(np.arange(g), 500))
            test, _ = vehicle(f"t{trial}")
            coverage.append(metrics.interval_coverage(test, cal.apply(Prediction(np.zeros_like(test))), 0.95)[0])
        mean_coverage[g] = np.mean(coverage)
    assert mean_coverage[20] == pytest.approx(0.95, abs=0.02)
    assert mean_coverage[1] < 0.92
    # without groups a long vehicle would dominate; with them each vehicle weighs 1/3 whatever its length
    y = np.concatenate([np.full((900, 4), 1.0), np.full((50, 4), 2.0), np.full((50, 4), 3.0)])
    runs = np.arange(1000)
    groups = np.repeat([0, 1, 2], [900, 50, 50])
    level = np.flatnonzero(np.isclose(GRID, 0.50))[0]
    assert Calibrator.fit(y, Prediction(np.zeros_like(y)), runs, "conformal", groups=groups).q[level, 0] == 2.0
    assert Calibrator.fit(y, Prediction(np.zeros_like(y)), runs, "conformal").q[level, 0] == 1.0


def test_calibrator_refuses_bad_validation_input_in_one_line() -> None:
    good = Prediction(np.zeros((3, 4)))
    for truth, pred, runs, method, match in [
        (np.zeros((3, 4)), good, [0, 1, 2], "isotonic", "unknown calibration method"),
        (np.zeros((2, 4)), good, [0, 1, 2], "conformal", "do not match"),
        (np.full((3, 4), np.nan), good, [0, 1, 2], "conformal", "not finite"),
    ]:
        with pytest.raises(CalibrationError, match=match) as info:
            Calibrator.fit(truth, pred, runs, method)
        assert "\n" not in str(info.value)


def test_calibrator_state_round_trip() -> None:
    rng = np.random.default_rng(2)
    truth, pred = rng.normal(size=(50, 4)), Prediction(np.zeros((50, 4)), np.ones((50, 4)))
    cal = Calibrator.fit(truth, pred, np.repeat(np.arange(5), 10))
    back = Calibrator.from_state(cal.state())
    np.testing.assert_array_equal(back.q, cal.q)
    np.testing.assert_array_equal(back.factor, cal.factor)
    assert (back.method, back.runs, back.samples) == ("conformal", 5, 50)


def test_coverage_width_and_ece_by_hand() -> None:
    dist = GaussianPredictive(np.zeros((4, 1)), np.ones((4, 1)))
    z90 = stats.norm.ppf(0.95)
    truth = np.array([[0.0], [1.0], [z90 - 1e-9], [z90 + 1e-6]])
    assert metrics.interval_coverage(truth, dist, 0.90) == pytest.approx((0.75, 2 * z90))
    # |z| = 0, 1, 1.645-, 1.645+: the central p interval holds |z| <= z_p; hand count per level
    expected = []
    for p in metrics.ECE_LEVELS:
        zp = stats.norm.ppf(0.5 + p / 2)
        expected.append(abs(np.mean(np.abs(truth[:, 0]) <= zp) - p))
    assert metrics.ece(truth, dist) == pytest.approx(float(np.mean(expected)))
    # a perfectly calibrated Gaussian: ECE near 0
    rng = np.random.default_rng(3)
    y = rng.normal(size=(100_000, 1))
    assert metrics.ece(y, GaussianPredictive(np.zeros_like(y), np.ones_like(y))) < 0.005
    # by hand on two levels: coverage 1/4 at 50 % and 3/4 at 90 % -> (0.25 + 0.15) / 2
    assert metrics.ece(truth, dist, (0.5, 0.9)) == pytest.approx(0.2)


@pytest.mark.parametrize(("y", "mu", "sigma"), [(0.0, 0.0, 1.0), (1.3, -0.2, 0.7), (-250.0, 100.0, 80.0)])
def test_gaussian_crps_closed_form_and_quantile_score_match_the_integral(y: float, mu: float, sigma: float) -> None:
    cdf = stats.norm(mu, sigma).cdf
    lo, hi = min(y, mu) - 12 * sigma, max(y, mu) + 12 * sigma
    integral = integrate.quad(lambda x: cdf(x) ** 2, lo, y, limit=200)[0] + integrate.quad(lambda x: (1 - cdf(x)) ** 2, y, hi, limit=200)[0]
    dist = GaussianPredictive(np.array([[mu]]), np.array([[sigma]]))
    assert metrics.crps(np.array([[y]]), dist) == pytest.approx(integral, rel=1e-6)
    assert metrics.crps_quantile(np.array([[y]]), dist, n=2000) == pytest.approx(integral, rel=2e-3)


def test_conformal_distribution_pit_quantiles_and_crps_are_consistent() -> None:
    rng = np.random.default_rng(4)
    truth = rng.normal(size=(20_000, 4))
    cal = Calibrator.fit(truth, Prediction(np.zeros_like(truth)), np.repeat(np.arange(200), 100))
    test = rng.normal(size=(20_000, 4))
    dist = cal.apply(Prediction(np.zeros_like(test)))
    counts = metrics.pit_histogram(test, dist)
    assert counts.sum() == test.size and np.all(np.abs(counts / test.size - 1 / metrics.PIT_BINS) < 0.01)  # flat
    np.testing.assert_allclose(dist.quantile(0.975)[0], stats.norm.ppf(0.975), atol=0.05)
    np.testing.assert_allclose(dist.cdf(dist.quantile(0.8))[0], 0.8, atol=2e-3)
    gauss = GaussianPredictive(np.zeros_like(test), np.ones_like(test))
    assert metrics.crps(test, dist) == pytest.approx(metrics.crps(test, gauss), rel=0.01)


def test_ensemble_is_the_moment_matched_mixture() -> None:
    a = Prediction(np.array([[1.0, 2.0, 3.0, 4.0]]), np.full((1, 4), 2.0))
    b = Prediction(np.array([[3.0, 2.0, 3.0, 4.0]]), np.full((1, 4), 1.0))
    m = ensemble([a, b])
    np.testing.assert_allclose(m.mean, [[2.0, 2.0, 3.0, 4.0]])
    np.testing.assert_allclose(m.std, np.sqrt([[2.5 + 1.0, 2.5, 2.5, 2.5]]))  # (4 + 1) / 2 + var of the means
    point = ensemble([Prediction(a.mean), Prediction(b.mean)])
    np.testing.assert_allclose(point.std[0, 0], 1.0)


def test_online_returns_the_calibrated_std_of_the_batch(small_frames) -> None:
    train, val = small_frames
    est = estimators.create("static").fit(train, val)
    runs = val[RUN_KEY].unique()
    cal_frames, other = val[val[RUN_KEY] == runs[0]], val[val[RUN_KEY] != runs[0]]
    cal = Calibrator.fit(cal_frames[list(TARGETS)].to_numpy(), est.predict(cal_frames), cal_frames[RUN_KEY].to_numpy())
    frames = other.head(30)
    batch = cal.prediction(est.predict(frames))
    server = calibrated_online(est, cal)
    rows = [server.update(r) for r in frames.to_dict("records")]
    np.testing.assert_allclose(np.stack([s for _, s in rows]), batch.std, rtol=1e-12)
    np.testing.assert_allclose(np.stack([m for m, _ in rows]), batch.mean, rtol=1e-12)


class _Spy:
    """A stand-in estimator: mean 0, std 1 per wheel; records the runs of every frame it is asked to predict."""

    def __init__(self) -> None:
        self.seen: list[set[str]] = []

    def predict(self, frames: pd.DataFrame) -> Prediction:
        self.seen.append(set(frames[RUN_KEY]))
        return Prediction(np.zeros((len(frames), 4)), np.ones((len(frames), 4)))


def _frames(rng: np.random.Generator, prefix: str, runs: int, per_run: int, scale: float) -> pd.DataFrame:
    df = pd.DataFrame(rng.normal(0.0, scale, size=(runs * per_run, 4)), columns=list(TARGETS))
    df[RUN_KEY] = np.repeat([f"{prefix}{i}" for i in range(runs)], per_run)
    df[VEHICLE_KEY] = "compact"
    return df


def test_the_benchmark_calibration_step_reads_validation_only(tmp_path) -> None:
    from benchmark import run, uncertainty

    rng = np.random.default_rng(5)
    val, test = _frames(rng, "val", 20, 50, 2.0), _frames(rng, "test", 20, 50, 2.0)
    spy = _Spy()
    keys = {"estimator": "spy", "scenario": "normal", "split": "runs", "seed": 0}
    pred = Prediction(np.zeros((len(test), 4)), np.ones((len(test), 4)))
    rows = run._calibrated_rows(spy, val, test, pred, tmp_path / "a.npz", keys)
    assert spy.seen == [set(val[RUN_KEY])]  # the estimator predicted the validation runs only
    cal = uncertainty.load_calibrators(tmp_path / "a.npz")
    expected = Calibrator.fit(val[list(TARGETS)].to_numpy(), Prediction(np.zeros((len(val), 4)), np.ones((len(val), 4))),
                              val[RUN_KEY].to_numpy())
    np.testing.assert_array_equal(cal["conformal"].q, expected.q)
    # other test truths: the same calibrators and interval widths, other coverage
    wild = test.copy()
    wild[list(TARGETS)] *= 10.0
    rows_wild = run._calibrated_rows(_Spy(), val, wild, pred, tmp_path / "b.npz", keys)
    np.testing.assert_array_equal(uncertainty.load_calibrators(tmp_path / "b.npz")["conformal"].q, cal["conformal"].q)
    value = {(r["estimator"], r["metric"]): r["value"] for r in rows if r["vehicle"] == "all" and r["wheel"] == "all"}
    wild_value = {(r["estimator"], r["metric"]): r["value"] for r in rows_wild if r["vehicle"] == "all" and r["wheel"] == "all"}
    assert value["spy+conformal", "width_95"] == wild_value["spy+conformal", "width_95"]
    assert value["spy+conformal", "coverage_95"] == pytest.approx(0.95, abs=0.03)
    assert wild_value["spy+conformal", "coverage_95"] < 0.5
    assert ("spy", "coverage_95") not in value  # the raw rows are the pair's own, not repeated here


def test_seed_ensembles_skip_identical_seeds_and_two_seed_point_estimators(tmp_path) -> None:
    from benchmark import uncertainty

    rng = np.random.default_rng(6)
    truth, runs = rng.normal(size=(200, 4)), np.repeat(np.arange(10), 20)

    def pairs(name: str, preds: list[Prediction]) -> list:
        return [uncertainty.save_pair(tmp_path / f"{name}{k}.npz", {}, p, p, {}) for k, p in enumerate(preds)]

    same = Prediction(np.zeros((200, 4)))
    assert uncertainty.ensemble_variants("static", pairs("s", [same, same]), truth, runs) == {}
    points = [Prediction(rng.normal(size=(200, 4))) for _ in range(3)]
    assert uncertainty.ensemble_variants("pinn", pairs("p", points[:2]), truth, runs) == {}
    three = uncertainty.ensemble_variants("pinn", pairs("q", points), truth, runs)
    assert set(three) == {"pinn-ensemble", "pinn-ensemble+conformal", "pinn-ensemble+scaled"}
    probabilistic = [Prediction(p.mean, np.ones((200, 4))) for p in points[:2]]
    assert "lstm-ensemble+conformal" in uncertainty.ensemble_variants("lstm", pairs("b", probabilistic), truth, runs)


def test_seed_ensembles_calibrate_across_vehicles_on_each_folds_ensemble(tmp_path) -> None:
    from benchmark import uncertainty

    rng = np.random.default_rng(7)
    truth, runs = rng.normal(size=(200, 4)), np.repeat(np.arange(10), 20)
    preds = [Prediction(rng.normal(size=(200, 4)), np.ones((200, 4))) for _ in range(2)]
    paths = [uncertainty.save_pair(tmp_path / f"pair{k}.npz", {}, p, p, {}) for k, p in enumerate(preds)]
    fold_truth, fold_runs = 3.0 * rng.normal(size=(100, 4)), np.repeat([f"f{r}" for r in range(5)], 20)
    fold_preds = [Prediction(rng.normal(size=(100, 4)), np.ones((100, 4))) for _ in range(2)]
    folds = [[uncertainty.save_fold(tmp_path / f"fold{k}.npz", fold_truth, p, fold_runs) for k, p in enumerate(fold_preds)]]
    dists = uncertainty.ensemble_variants("lstm", paths, truth, runs, folds)
    assert set(dists) == {"lstm-ensemble", "lstm-ensemble+conformal", "lstm-ensemble+scaled", "lstm-ensemble+xv-conformal"}
    f32 = [Prediction(p.mean.astype(np.float32).astype(float), p.std) for p in fold_preds]  # the fold files are float32
    expected = uncertainty.fit_cross_vehicle([(truth, ensemble(preds), runs),
                                              (fold_truth.astype(np.float32).astype(float), ensemble(f32), fold_runs)])
    xv = dists["lstm-ensemble+xv-conformal"]
    np.testing.assert_allclose(xv.q, expected.q, rtol=1e-5)  # the pairs' stored predictions are float32 too
    assert xv.half_width(0.95).mean() > dists["lstm-ensemble+conformal"].half_width(0.95).mean()  # the wider fold vehicle counts
