"""The EKF (estimators.ekf): Jacobians, consistency on its own model, accuracy on simulated data, save/load."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from datagen.schema import TARGETS
from estimators.ekf import (
    EKF,
    M_J,
    M_LX,
    M_LY,
    M_R0,
    M_S,
    N_SIG_F,
    N_SIG_S,
    STATE,
    U_AU,
    U_AX,
    U_AY,
    U_COLS,
    U_V,
    Y_COLS,
    Y_STRUT,
    ekf_vehicle_params,
    initial_state,
    measure,
    measure_jacobian,
    measurement_variance,
    predict,
    process_variance,
    transition,
    transition_jacobian,
    update,
)
from estimators.static import StaticLoad
from suspension_sim.kinematics import CornerKinematics
from suspension_sim.vehicle import GRAVITY_M_PER_S2, load_vehicle

NOISE = np.array([0.05, 0.2, 0.02, 1e-4, 1e-6])  # tau, sigma_F, sigma_s, sigma_x, q_x


@pytest.fixture(scope="module")
def models() -> dict[str, np.ndarray]:
    return {name: ekf_vehicle_params(load_vehicle(name)) for name in ("compact", "fs_car")}


def _inputs(rng: np.random.Generator, n: int, dt: float = 0.01) -> np.ndarray:
    """Smooth chassis accelerations, knuckle accelerations around g, damper velocities (n, U_COLS)."""
    u = np.empty((n, U_COLS))
    a = np.zeros(2)
    for k in range(n):
        a = 0.98 * a + rng.normal(0.0, 0.6, 2)
        u[k, U_AX], u[k, U_AY] = a
    u[:, U_AU:U_AU + 4] = GRAVITY_M_PER_S2 + rng.normal(0.0, 4.0, (n, 4))
    u[:, U_V:U_V + 4] = rng.normal(0.0, 0.1, (n, 4))
    return u


def _state(rng: np.random.Generator, M: np.ndarray) -> np.ndarray:
    return np.concatenate([M[:, M_S] * rng.uniform(0.6, 1.4, 4), rng.uniform(-0.03, 0.03, 4)])


# --- the model ------------------------------------------------------------------------------------

def test_load_transfer_conserves_the_total_load_and_follows_the_motion_ratio(models):
    for name, M in models.items():
        v = load_vehicle(name)
        assert M[:, M_S].sum() == pytest.approx(v.total_mass_kg * GRAVITY_M_PER_S2, rel=1e-9)
        assert abs(M[:, M_LX].sum()) < 1e-9 and abs(M[:, M_LY].sum()) < 1e-9 and abs(M[:, M_J].sum()) < 1e-9
        assert M[0, M_LX] < 0 < M[2, M_LX] and M[0, M_LY] < 0 < M[1, M_LY]  # braking loads the front, left turn the right
    compact = load_vehicle("compact")  # double wishbone: the force ratio is the coil-over motion ratio
    assert models["compact"][0, M_R0] == pytest.approx(CornerKinematics(compact.front).motion_ratio(), rel=2e-3)


def test_jacobians_match_finite_differences(models):
    rng = np.random.default_rng(0)
    for M in models.values():
        for _ in range(5):
            X, u, u_prev = _state(rng, M), _inputs(rng, 1)[0], _inputs(rng, 1)[0]
            H = measure_jacobian(X, u, M)
            F = transition_jacobian(0.01, NOISE)
            steps = np.concatenate([np.full(4, 1e-2), np.full(4, 1e-7)])
            for j in range(STATE):
                d = np.zeros(STATE)
                d[j] = steps[j]
                dh = (measure(X + d, u, M) - measure(X - d, u, M)) / (2 * steps[j])
                df = (transition(X + d, 0.01, u_prev, u, M, NOISE) - transition(X - d, 0.01, u_prev, u, M, NOISE)) / (2 * steps[j])
                np.testing.assert_allclose(H[:, j], dh, rtol=1e-5, atol=1e-6 * np.abs(H).max())
                np.testing.assert_allclose(F[:, j], df, rtol=1e-6, atol=1e-9)
            assert np.all(np.diag(H[Y_STRUT:, 4:]) != 0.0)  # the strut rows depend on the travels (nonlinear)


def test_nees_and_nis_are_chi_square_on_data_from_its_own_model(models):
    """Monte Carlo runs of the process and measurement model; the filter with the same Q and R."""
    rng = np.random.default_rng(1)
    runs, steps, dt = 40, 300, 0.01
    for M in models.values():
        nees, nis = np.empty((runs, steps)), np.empty((runs, steps))
        q_std, r_std = np.sqrt(process_variance(dt, M, NOISE)), np.sqrt(measurement_variance(M, NOISE))
        for r in range(runs):
            u = _inputs(rng, steps)
            x_true = np.concatenate([[M[i, M_S] + M[i, M_LX] * u[0, U_AX] + M[i, M_LY] * u[0, U_AY] for i in range(4)],
                                     np.zeros(4)])
            x_true[:4] += rng.normal(0.0, NOISE[N_SIG_F] * M[:, M_S])
            for k in range(steps):
                if k:
                    x_true = transition(x_true, dt, u[k - 1], u[k], M, NOISE) + rng.normal(0.0, q_std)
                y = measure(x_true, u[k], M) + rng.normal(0.0, r_std)
                if k == 0:
                    X, P = initial_state(u[k], y, M, NOISE)
                else:
                    predict(X, P, dt, u[k - 1], u[k], M, NOISE)
                nis[r, k] = update(X, P, u[k], y, M, NOISE, math.inf, np.zeros(Y_COLS, dtype=np.int64), 0, False)
                e = X - x_true
                nees[r, k] = e @ np.linalg.solve(P, e)
        for eps, dof in ((nees, STATE), (nis, Y_COLS)):
            lo, hi = stats.chi2.ppf([0.025, 0.975], dof * runs) / runs
            per_step = eps.mean(axis=0)
            assert np.mean((per_step > lo) & (per_step < hi)) > 0.9
            assert eps.mean() == pytest.approx(dof, rel=0.05)


# --- fitted on simulated runs ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def fitted(simulated_frames) -> tuple[EKF, pd.DataFrame, pd.DataFrame]:
    train, val = simulated_frames
    return EKF().fit(train), train, val  # tuned on the training runs alone: val is unseen


def test_beats_the_static_load_and_reports_a_calibrated_std(fitted, rmse):
    ekf, train, val = fitted
    pred = ekf.predict(val)
    floor = rmse(StaticLoad().fit(train).predict(val).mean, val)
    assert rmse(pred.mean, val) < 0.25 * floor
    z = (pred.mean - val[list(TARGETS)].to_numpy()) / pred.std
    assert 0.7 < np.sqrt(np.mean(z**2)) < 1.4
    tuned = ekf.tuned()
    assert set(tuned["noise"]) == set(train["vehicle"]) and tuned["strut_noise_factor"] in ekf.config.strut_noise_grid


def test_gate_bounds_the_pull_of_a_gross_strut_outlier(fitted):
    """A one-sample spike on the front-left strut. Without a gate the estimate follows it in proportion; the
    robust update's pull is the gate's whatever the spike's size (bounded influence); the skipping gate ignores it."""
    ekf, _, val = fitted
    row = len(val) // 3
    clean = ekf.predict(val).mean[row]

    def pull(est: EKF, spike_N: float) -> float:
        spiked = val.copy()
        spiked.loc[row, "fl_strut_force_N"] += spike_N
        return float(np.abs(est.predict(spiked).mean[row] - clean).max())

    loose, skipping = EKF(gate_sigma=math.inf), EKF(robust=False)
    for est in (loose, skipping):
        est._restore(ekf._state())
    assert pull(loose, 15000.0) > 5000.0 and pull(loose, 30000.0) > 1.9 * pull(loose, 15000.0)
    assert pull(ekf, 30000.0) == pytest.approx(pull(ekf, 15000.0), rel=1e-6) and pull(ekf, 15000.0) < 0.7 * pull(loose, 15000.0)
    assert pull(skipping, 15000.0) < 0.15 * pull(loose, 15000.0)


def _own_model_run(M: np.ndarray, steps: int, offset_N: np.ndarray, seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inputs, readings and the true front-left load of a run from the filter's own model, with ``offset_N[k]``
    added to the true front-left load and, through the force ratio, to its strut reading (a load the model does
    not foresee)."""
    dt, rng = 0.01, np.random.default_rng(seed)
    u = _inputs(rng, steps)
    q_std, r_std = np.sqrt(process_variance(dt, M, NOISE)), np.sqrt(measurement_variance(M, NOISE))
    x_true = np.concatenate([[M[i, M_S] + M[i, M_LX] * u[0, U_AX] + M[i, M_LY] * u[0, U_AY] for i in range(4)], np.zeros(4)])
    truth, readings = np.empty(steps), np.empty((steps, Y_COLS))
    for k in range(steps):
        if k:
            x_true = transition(x_true, dt, u[k - 1], u[k], M, NOISE) + rng.normal(0.0, q_std)
        readings[k] = measure(x_true, u[k], M) + rng.normal(0.0, r_std)
        readings[k, Y_STRUT] += offset_N[k] / M[0, M_R0]
        truth[k] = x_true[0] + offset_N[k]
    return u, readings, truth


def _filtered(M: np.ndarray, u: np.ndarray, readings: np.ndarray, after: int, robust: bool) -> np.ndarray:
    """The front-left load estimate of the gated filter (``reacquire_after`` = ``after``) over a run."""
    rejected, est = np.zeros(Y_COLS, dtype=np.int64), np.empty(len(u))
    for k in range(len(u)):
        if k == 0:
            X, P = initial_state(u[k], readings[k], M, NOISE)
        else:
            predict(X, P, 0.01, u[k - 1], u[k], M, NOISE)
        update(X, P, u[k], readings[k], M, NOISE, 6.0, rejected, after, robust)
        est[k] = X[0]
    return est


def _impact_N(M: np.ndarray, sigmas: float) -> float:
    return sigmas * np.hypot(NOISE[N_SIG_F] * M[0, M_S], NOISE[N_SIG_S] * M[0, M_S])


def test_reacquires_the_strut_after_a_load_change_the_model_does_not_follow(models):
    """Data from the filter's own model, then an unmodelled, lasting load on the front-left wheel (an impact that
    bends something, cargo that shifts): +12 innovation stds in the true load and, through the force ratio, in the
    strut reading. Without re-acquisition the skipping gate rejects the strut for good and the estimate stays off
    by the whole step; with it the filter takes the strut again after ``reacquire_after`` samples and tracks it
    (its model still pulls the load back towards the quasi-static one, so the error is not quite that of the clean
    part); the robust (clipped) update tracks it too."""
    M, steps, k0 = models["compact"], 400, 150
    step_N = _impact_N(M, 12.0)
    u, readings, truth = _own_model_run(M, steps, np.where(np.arange(steps) >= k0, step_N, 0.0))
    errors = {(after, robust): np.abs(_filtered(M, u, readings, after, robust) - truth)
              for after, robust in ((0, False), (3, False), (3, True))}
    before = errors[3, False][:k0].mean()
    assert np.array_equal(errors[0, False][:k0], errors[3, False][:k0])  # nothing changes while nothing is rejected
    assert errors[0, False][k0 + 50:].mean() > 0.8 * step_N  # locked out for good
    for key in ((3, False), (3, True)):
        assert errors[key][k0 + 50:].mean() < 0.05 * step_N and np.median(errors[key][k0 + 50:]) < 2.0 * before


def test_robust_update_follows_a_short_impact_the_skipping_gate_misses(models):
    """A pothole strike: +20 innovation stds on the front-left load for two samples (shorter than
    ``reacquire_after``), in the true load and in the strut reading. The skipping gate holds the estimate at the
    prediction through it, so its error at the peak is the whole impact; the clipped update moves the estimate towards it
    by up to the gate at each sample, and the estimate never overshoots the true load."""
    M, steps, k0 = models["compact"], 300, 150
    impact_N = _impact_N(M, 20.0)
    u, readings, truth = _own_model_run(M, steps, np.where((np.arange(steps) >= k0) & (np.arange(steps) < k0 + 2), impact_N, 0.0))
    skipping = np.abs(_filtered(M, u, readings, 3, False) - truth)[k0:k0 + 2].max()
    robust_est = _filtered(M, u, readings, 3, True)
    robust = np.abs(robust_est - truth)[k0:k0 + 2].max()
    assert skipping > 0.9 * impact_N
    assert robust < 0.85 * skipping
    assert np.all(robust_est[k0:k0 + 2] < truth[k0:k0 + 2])


def test_max_error_within_the_static_floor_on_unseen_runs(fitted):
    ekf, train, val = fitted
    truth = val[list(TARGETS)].to_numpy()
    floor = np.abs(StaticLoad().fit(train).predict(val).mean - truth).max()
    assert np.abs(ekf.predict(val).mean - truth).max() <= floor


@pytest.mark.slow
def test_pushrod_car_at_20_hz_with_the_dataset_sensor_model(run_frames, rmse):
    """A Formula Student car (pushrod corners) on the FS ellipse through the dataset's sensor model (20 Hz,
    anti-alias filter, noise, bias and spikes)."""
    train = pd.concat([run_frames("fs_car", "fs_ellipse", 1, 16.0), run_frames("fs_car", "fs_ellipse", 2, 16.0)],
                      ignore_index=True)
    test = run_frames("fs_car", "fs_ellipse", 3, 9.0)
    ekf = EKF().fit(train)
    floor = rmse(StaticLoad().fit(train).predict(test).mean, test)
    assert rmse(ekf.predict(test).mean, test) < 0.2 * floor
