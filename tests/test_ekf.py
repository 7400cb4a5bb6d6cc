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
                nis[r, k] = update(X, P, u[k], y, M, NOISE, math.inf, np.zeros(Y_COLS, dtype=np.int64), 0)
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


def test_gate_rejects_a_gross_strut_outlier(fitted):
    ekf, _, val = fitted
    spiked = val.copy()
    row = len(val) // 3
    spiked.loc[row, "fl_strut_force_N"] += 15000.0
    clean = ekf.predict(val).mean[row]
    loose = EKF(gate_sigma=math.inf)
    loose._restore(ekf._state())
    gated_error = np.abs(ekf.predict(spiked).mean[row] - clean).max()
    loose_error = np.abs(loose.predict(spiked).mean[row] - clean).max()
    assert loose_error > 5000.0 and gated_error < 0.15 * loose_error


def test_reacquires_the_strut_after_a_load_change_the_model_does_not_follow(models):
    """Data from the filter's own model, then an unmodelled, lasting load on the front-left wheel (an impact that
    bends something, cargo that shifts): +12 innovation stds in the true load and, through the force ratio, in the
    strut reading. Without re-acquisition the gate rejects the strut for good and the estimate stays off by the
    whole step; with it the filter takes the strut again after ``reacquire_after`` samples and tracks it (its model
    still pulls the load back towards the quasi-static one, so the error is not quite that of the clean part)."""
    M, dt, steps, k0 = models["compact"], 0.01, 400, 150
    rng = np.random.default_rng(3)
    u = _inputs(rng, steps)
    q_std, r_std = np.sqrt(process_variance(dt, M, NOISE)), np.sqrt(measurement_variance(M, NOISE))
    step_N = 12.0 * np.hypot(NOISE[N_SIG_F] * M[0, M_S], NOISE[N_SIG_S] * M[0, M_S])
    x_true = np.concatenate([[M[i, M_S] + M[i, M_LX] * u[0, U_AX] + M[i, M_LY] * u[0, U_AY] for i in range(4)], np.zeros(4)])
    truth, readings = np.empty(steps), np.empty((steps, Y_COLS))
    for k in range(steps):
        if k:
            x_true = transition(x_true, dt, u[k - 1], u[k], M, NOISE) + rng.normal(0.0, q_std)
        offset = step_N if k >= k0 else 0.0
        readings[k] = measure(x_true, u[k], M) + rng.normal(0.0, r_std)
        readings[k, Y_STRUT] += offset / M[0, M_R0]
        truth[k] = x_true[0] + offset
    errors = {}
    for after in (0, 3):
        rejected = np.zeros(Y_COLS, dtype=np.int64)
        est = np.empty(steps)
        for k in range(steps):
            if k == 0:
                X, P = initial_state(u[k], readings[k], M, NOISE)
            else:
                predict(X, P, dt, u[k - 1], u[k], M, NOISE)
            update(X, P, u[k], readings[k], M, NOISE, 6.0, rejected, after)
            est[k] = X[0]
        errors[after] = np.abs(est - truth)
    before = errors[3][:k0].mean()
    assert np.array_equal(errors[0][:k0], errors[3][:k0])  # nothing changes while nothing is rejected
    assert errors[0][k0 + 50:].mean() > 0.8 * step_N  # locked out for good
    assert errors[3][k0 + 50:].mean() < 0.05 * step_N and np.median(errors[3][k0 + 50:]) < 2.0 * before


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
