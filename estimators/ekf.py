"""Extended Kalman filter (EKF, Ribeiro 2004 in the paper): the four wheel loads from the suspension sensors.

State (8): ``X = [F_fl, F_fr, F_rl, F_rr, x_fl, x_fr, x_rl, x_rr]``, the wheel loads F (N) and the
coil-over travels x (m, + bump). Inputs u per sample: a_x, a_y, the mean of the four sprung-mass
accelerometers (specific force, chassis axes); a_u,i, the knuckle's vertical specific force; v_i,
the damper compression rate of corner i. Below, j is the other corner of i's axle.

Process over ``dt = t_k - t_{k-1}`` (the dynamic load ``F - Fbar`` is a first-order Gauss-Markov
process around the quasi-static load ``Fbar``; the travel integrates the damper velocity)::

    F_i' = Fbar_i(u_k) + phi (F_i - Fbar_i(u_{k-1})) + w_F,    phi = exp(-dt / tau)
    x_i' = x_i + dt (v_i,k-1 + v_i,k) / 2 + w_x
    Fbar_i(u) = S_i + L_i a_x + Y_i a_y

S_i is the static load; ``L_i = -/+ m h / (2 l)`` on the front/rear wheels (longitudinal load
transfer: total mass m, CG height h, wheelbase l); ``Y_i = -/+ zeta m h / t`` on the left/right
wheels (lateral load transfer, zeta the axle's share of the roll stiffness ``k_w t^2 / 2 + k_bar
(dtheta/dz)^2 t^2``, k_w the spring's wheel rate, t the track). ``w_F ~ N(0, (1 - phi^2) (sigma_F
S_i)^2)`` keeps the dynamic part's variance at ``(sigma_F S_i)^2``; ``w_x ~ N(0, q_x dt)``.

Measurements: the travel sensor, ``y = x_i + v_x``, and the strut load cell, ``y = h_i(X) + v_s``::

    h_i(X) = (F_i - m_u,i a_u,i - k_i (z(x_i) - z(x_j)) - J_i a_y) / R_i(x_i)

the vertical balance of the unsprung mass: the wheel load is the strut force through the force
ratio R_i(x) (the coil-over motion ratio, or the wheel load per unit pushrod force of a pushrod
corner), plus the unsprung mass's vertical inertia, plus the anti-roll bar (wheel rate ``k_i = k_bar
(dtheta/dz)^2`` on the wheel-travel difference; z(x) is the wheel travel at coil-over travel x),
plus the load the links carry from the lateral tire forces (roll-centre transfer): by virtual work
``J_i = -/+ (m_axle / 2) dy_c/dz`` on the left/right wheel, dy_c/dz the contact point's lateral
motion per unit wheel travel and m_axle a_y / 2 each tire's side force. R(x) and z(x) are quadratic
fits of the corner kinematics (:class:`suspension_sim.kinematics.CornerKinematics`) over the wheel
travel. ``v_s ~ N(0, (sigma_s S_i / R_i(0))^2)``, ``v_x ~ N(0, sigma_x^2)``.

Jacobians: ``dX'/dX = diag(phi I_4, I_4)``; the travel rows of H are unit rows; strut row i has
``dh_i/dF_i = 1 / R_i``, ``dh_i/dx_i = -(k_i z'(x_i) + h_i R_i'(x_i)) / R_i``, ``dh_i/dx_j = k_i z'(x_j) /
R_i``. The eight measurements are processed one at a time (R is diagonal), each linearised at the
current estimate. One whose innovation exceeds ``gate_sigma`` standard deviations (a sensor spike, or an impact
the process model cannot foresee) pulls only as far as the gate: its innovation is clipped to ``gate_sigma sqrt(s)``
(a Huber-type robust update; ``robust`` False skips it instead, which held the estimate at the prediction
through the peak of a pothole strike and gave the EKF a larger MaxError than the static floor's).
Re-acquisition: once a measurement has violated the gate ``reacquire_after`` samples in a row, the
filter, not the sensor, is taken to be wrong (a manoeuvre or an input the process model does not
follow: lift-off, a spin, an accelerometer driven off by an impact): the variance of the state the
measurement reads (the wheel load for a strut row, the travel for a travel row) is inflated by the
innovation squared, in state units, and the measurement is used, so the estimate goes back to the
sensor and its std says how unsure it is. A run starts from ``F ~ N(Fbar(u_0), (sigma_F S)^2)`` (the stationary dynamic part) and a
broad prior on x around its first travel reading.

Tuning (``fit``; the training frames carry the true loads): sigma_F and tau from the variance and
the lag-one correlation of ``(F - Fbar) / S``; sigma_s from the spread (1.4826 MAD) of the strut
model's residual; sigma_x and q_x from the lag-zero and lag-one covariance of the travel
integration's residual (``var = q_x dt + 2 sigma_x^2``, ``cov_1 = -sigma_x^2``; sigma_x at least 1 um); then the multiplier
of sigma_s from ``strut_noise_grid`` with the lowest RMSE on the validation frames (the training
frames when there are none); last ``std_scale``, the RMS of the normalised error there, so that the
reported ``std = std_scale sqrt(P_ii)`` matches the errors. The filter runs on the CPU (numba).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from numba import njit

from datagen.schema import RUN_KEY, TIME_KEY, VEHICLE_KEY
from estimators.base import Estimator, EstimatorConfig, Prediction, ProgressFn, TrainingProgress, register
from estimators.features import InputSpec, check_columns, make_inputs
from estimators.online import OnlineEstimator, check_finite
from estimators.vehicles import derived
from suspension_sim.kinematics import CornerKinematics, CornerPose, unit
from suspension_sim.mjcf import CORNERS
from suspension_sim.vehicle import GRAVITY_M_PER_S2, Axle, Vehicle

# Columns of the per-corner model table M (4, M_COLS).
M_S, M_LX, M_LY, M_MU, M_R0, M_R1, M_R2, M_Z1, M_Z2, M_KARB, M_J, M_PARTNER, M_COLS = range(13)
# Entries of the noise vector.
N_TAU, N_SIG_F, N_SIG_S, N_SIG_X, N_Q_X, N_COLS = range(6)
# Entries of the input vector u and the measurement vector y.
U_AX, U_AY, U_AU, U_V, U_COLS = 0, 1, 2, 6, 10
Y_TRAVEL, Y_STRUT, Y_COLS = 0, 4, 8
STATE = 8

ACC_X = tuple(f"{c}_sprung_acc_x_m_per_s2" for c in CORNERS)
ACC_Y = tuple(f"{c}_sprung_acc_y_m_per_s2" for c in CORNERS)
UNSPRUNG_Z = tuple(f"{c}_unsprung_acc_z_m_per_s2" for c in CORNERS)
VELOCITY = tuple(f"{c}_susp_vel_m_per_s" for c in CORNERS)
TRAVEL = tuple(f"{c}_susp_travel_m" for c in CORNERS)
STRUT = tuple(f"{c}_strut_force_N" for c in CORNERS)
TRAVEL_SAMPLES = 9  # kinematic poses over the wheel travel for the fits of R(x) and z(x)
TRAVEL_PRIOR_M = 0.05  # std of a run's initial travel about its first reading (broad: the reading then updates it)
MIN_TRAVEL_NOISE_M = 1e-6  # sigma_x where the travel residual shows no negative lag-one covariance
EKF_INPUTS = (*ACC_X, *ACC_Y, *UNSPRUNG_Z, *VELOCITY, *TRAVEL, *STRUT)  # every channel the filter reads


# ---------------------------------------------------------------------------------------------
# The vehicle model: per-corner parameters from the schema and the corner kinematics
# ---------------------------------------------------------------------------------------------

def _corner_fits(axle: Axle) -> tuple[np.ndarray, np.ndarray, float]:
    """Quadratic R(x) = r0 + r1 x + r2 x^2 and z(x) = z1 x + z2 x^2 of the left corner, and dy_c/dz."""
    kin = CornerKinematics(axle)
    length0 = kin.solve(0.0).coilover_length
    h = 1e-4

    def pose(z: float) -> CornerPose:
        return kin.solve(kin.theta_for_travel(z))

    def ratio(z: float) -> float:
        lo, mid, hi = pose(z - h), pose(z), pose(z + h)
        if kin.pushrod:  # power balance of the two-force pushrod: F_wheel dz = -F_p u . dp_outer
            u = unit(mid.points["pushrod_outer"] - mid.points["pushrod_inner"])
            return float(-u @ (hi.points["pushrod_outer"] - lo.points["pushrod_outer"]) / (2.0 * h))
        return float(-(hi.coilover_length - lo.coilover_length) / (2.0 * h))

    radius = axle.hardpoints.wheel_center[2]

    def contact_y(z: float) -> float:
        p = pose(z)
        return float(p.points["wheel_center"][1] - radius * math.sin(p.camber))

    zs = np.linspace(-axle.wheel_travel_rebound_m, axle.wheel_travel_bump_m, TRAVEL_SAMPLES)
    xs = np.array([length0 - pose(z).coilover_length for z in zs])
    r_fit = np.polyfit(xs, [ratio(z) for z in zs], 2)[::-1]
    z_fit = np.linalg.lstsq(np.column_stack([xs, xs**2]), zs, rcond=None)[0]
    dyc_dz = (contact_y(h) - contact_y(-h)) / (2.0 * h)
    return r_fit, z_fit, dyc_dz


def ekf_vehicle_params(vehicle: Vehicle) -> np.ndarray:
    """The per-corner model table M (4, M_COLS) of the module docstring."""
    c = vehicle.chassis
    m = vehicle.total_mass_kg
    radius = {a: vehicle.axles[a].hardpoints.wheel_center[2] for a in ("front", "rear")}
    h = (c.sprung_mass_kg * c.cg_height_m + 2.0 * sum(vehicle.axles[a].unsprung_mass_kg * radius[a] for a in radius)) / m
    loads = dict(zip(("front", "rear"), vehicle.static_axle_loads_N()))
    roll, bar, fits = {}, {}, {}
    for name, axle in vehicle.axles.items():
        kin = CornerKinematics(axle)
        arm_rate = kin.lower_arm_rate()
        bar[name] = axle.anti_roll_bar_Nm_per_rad * arm_rate**2
        roll[name] = axle.spring_rate_N_per_m * kin.motion_ratio() ** 2 * axle.track_m**2 / 2.0 + bar[name] * axle.track_m**2
        fits[name] = _corner_fits(axle)
    table = np.zeros((4, M_COLS))
    for i, corner in enumerate(CORNERS):
        name = "front" if corner[0] == "f" else "rear"
        axle = vehicle.axles[name]
        side = 1.0 if corner[1] == "l" else -1.0
        r_fit, z_fit, dyc_dz = fits[name]
        zeta = roll[name] / (roll["front"] + roll["rear"])
        row = table[i]
        row[M_S] = loads[name] / 2.0
        row[M_LX] = (-1.0 if name == "front" else 1.0) * m * h / (2.0 * c.wheelbase_m)
        row[M_LY] = -side * zeta * m * h / axle.track_m
        row[M_MU] = axle.unsprung_mass_kg
        row[M_R0], row[M_R1], row[M_R2] = r_fit
        row[M_Z1], row[M_Z2] = z_fit
        row[M_KARB] = bar[name]
        row[M_J] = -side * loads[name] / GRAVITY_M_PER_S2 / 2.0 * dyc_dz
        row[M_PARTNER] = i ^ 1
    return table


# ---------------------------------------------------------------------------------------------
# The filter (compiled): process, measurements, their Jacobians, predict, update, whole runs
# ---------------------------------------------------------------------------------------------

@njit(cache=True)
def quasi_static_load(M: np.ndarray, u: np.ndarray, i: int) -> float:
    """Fbar_i(u) = S_i + L_i a_x + Y_i a_y."""
    return M[i, M_S] + M[i, M_LX] * u[U_AX] + M[i, M_LY] * u[U_AY]


@njit(cache=True)
def transition(X: np.ndarray, dt: float, u_prev: np.ndarray, u: np.ndarray, M: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The noise-free process f(X, u) over dt."""
    phi = math.exp(-dt / noise[N_TAU])
    out = np.empty(STATE)
    for i in range(4):
        out[i] = quasi_static_load(M, u, i) + phi * (X[i] - quasi_static_load(M, u_prev, i))
        out[4 + i] = X[4 + i] + 0.5 * dt * (u_prev[U_V + i] + u[U_V + i])
    return out


@njit(cache=True)
def transition_jacobian(dt: float, noise: np.ndarray) -> np.ndarray:
    """dX'/dX = diag(phi I_4, I_4)."""
    F = np.eye(STATE)
    phi = math.exp(-dt / noise[N_TAU])
    for i in range(4):
        F[i, i] = phi
    return F


@njit(cache=True)
def process_variance(dt: float, M: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Diagonal of Q over dt."""
    phi = math.exp(-dt / noise[N_TAU])
    q = np.empty(STATE)
    for i in range(4):
        q[i] = (1.0 - phi * phi) * (noise[N_SIG_F] * M[i, M_S]) ** 2
        q[4 + i] = noise[N_Q_X] * dt
    return q


@njit(cache=True)
def measurement_variance(M: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Diagonal of R: travel sensors, then strut load cells."""
    r = np.empty(Y_COLS)
    for i in range(4):
        r[Y_TRAVEL + i] = noise[N_SIG_X] ** 2
        r[Y_STRUT + i] = (noise[N_SIG_S] * M[i, M_S] / M[i, M_R0]) ** 2
    return r


@njit(cache=True)
def measure_row(X: np.ndarray, u: np.ndarray, M: np.ndarray, row: int) -> tuple[float, np.ndarray]:
    """Measurement ``row`` of h(X, u) and its Jacobian row dh_row/dX."""
    H = np.zeros(STATE)
    if row < Y_STRUT:
        H[4 + row] = 1.0
        return X[4 + row], H
    i = row - Y_STRUT
    j = int(M[i, M_PARTNER])
    xi, xj = X[4 + i], X[4 + j]
    ratio = M[i, M_R0] + M[i, M_R1] * xi + M[i, M_R2] * xi * xi
    d_ratio = M[i, M_R1] + 2.0 * M[i, M_R2] * xi
    z_i = M[i, M_Z1] * xi + M[i, M_Z2] * xi * xi
    z_j = M[i, M_Z1] * xj + M[i, M_Z2] * xj * xj
    dz_i = M[i, M_Z1] + 2.0 * M[i, M_Z2] * xi
    dz_j = M[i, M_Z1] + 2.0 * M[i, M_Z2] * xj
    k = M[i, M_KARB]
    value = (X[i] - M[i, M_MU] * u[U_AU + i] - k * (z_i - z_j) - M[i, M_J] * u[U_AY]) / ratio
    H[i] = 1.0 / ratio
    H[4 + i] = -(k * dz_i + value * d_ratio) / ratio
    H[4 + j] = k * dz_j / ratio
    return value, H


@njit(cache=True)
def measure(X: np.ndarray, u: np.ndarray, M: np.ndarray) -> np.ndarray:
    """h(X, u): the eight predicted readings (travels, then strut forces)."""
    y = np.empty(Y_COLS)
    for r in range(Y_COLS):
        y[r] = measure_row(X, u, M, r)[0]
    return y


@njit(cache=True)
def measure_jacobian(X: np.ndarray, u: np.ndarray, M: np.ndarray) -> np.ndarray:
    """dh/dX (8, 8)."""
    H = np.empty((Y_COLS, STATE))
    for r in range(Y_COLS):
        H[r] = measure_row(X, u, M, r)[1]
    return H


@njit(cache=True)
def initial_state(u: np.ndarray, y: np.ndarray, M: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Prior of a run's first sample: F ~ N(Fbar(u), (sigma_F S)^2), x ~ N(travel reading, TRAVEL_PRIOR_M^2)."""
    X = np.empty(STATE)
    P = np.zeros((STATE, STATE))
    for i in range(4):
        X[i] = quasi_static_load(M, u, i)
        X[4 + i] = y[Y_TRAVEL + i]
        P[i, i] = (noise[N_SIG_F] * M[i, M_S]) ** 2
        P[4 + i, 4 + i] = TRAVEL_PRIOR_M**2
    return X, P


@njit(cache=True)
def predict(X: np.ndarray, P: np.ndarray, dt: float, u_prev: np.ndarray, u: np.ndarray, M: np.ndarray,
            noise: np.ndarray) -> None:
    """Time update in place: X <- f(X, u), P <- F P F^T + Q."""
    X[:] = transition(X, dt, u_prev, u, M, noise)
    F = transition_jacobian(dt, noise)
    q = process_variance(dt, M, noise)
    for a in range(STATE):
        for b in range(STATE):
            P[a, b] *= F[a, a] * F[b, b]
        P[a, a] += q[a]


@njit(cache=True)
def update(X: np.ndarray, P: np.ndarray, u: np.ndarray, y: np.ndarray, M: np.ndarray, noise: np.ndarray,
           gate_sigma: float, rejected: np.ndarray, reacquire_after: int, robust: bool) -> float:
    """Sequential measurement update in place, with the gate and re-acquisition (module docstring); ``rejected``
    (8,) counts each measurement's consecutive skips (updated in place; ``reacquire_after`` 0: never re-acquire).
    Returns the NIS of the accepted measurements."""
    r = measurement_variance(M, noise)
    nis = 0.0
    for row in range(Y_COLS):
        value, H = measure_row(X, u, M, row)
        PH = P @ H
        s = H @ PH + r[row]
        innovation = y[row] - value
        if innovation * innovation > gate_sigma * gate_sigma * s:
            rejected[row] += 1
            if reacquire_after <= 0 or rejected[row] < reacquire_after:
                if not robust:
                    continue
                innovation = math.copysign(gate_sigma * math.sqrt(s), innovation)  # Huber: at most the gate's pull
            else:
                state = row - Y_STRUT if row >= Y_STRUT else 4 + row  # the state this reading measures, gain H[state]
                P[state, state] += (innovation / H[state]) ** 2
                PH = P @ H
                s = H @ PH + r[row]
                rejected[row] = 0
        else:
            rejected[row] = 0
        nis += innovation * innovation / s
        K = PH / s
        X += K * innovation
        P -= np.outer(K, PH)
        P[:] = 0.5 * (P + P.T)
    return nis


@njit(cache=True)
def filter_runs(order: np.ndarray, starts: np.ndarray, run_models: np.ndarray, models: np.ndarray, noises: np.ndarray,
                t: np.ndarray, U: np.ndarray, Y: np.ndarray, gate_sigma: float, reacquire_after: int, robust: bool, mean: np.ndarray,
                var: np.ndarray) -> None:
    """Filter every run: rows ``order[starts[r]:starts[r + 1]]`` of run r in time order, with the model and noise
    ``models[run_models[r]]``, ``noises[run_models[r]]``; writes the posterior wheel loads and their variances (rows, 4)."""
    for r in range(len(starts) - 1):
        M = models[run_models[r]]
        noise = noises[run_models[r]]
        X = np.empty(STATE)
        P = np.empty((STATE, STATE))
        rejected = np.zeros(Y_COLS, dtype=np.int64)
        for n in range(starts[r], starts[r + 1]):
            k = order[n]
            if n == starts[r]:
                X, P = initial_state(U[k], Y[k], M, noise)
            else:
                prev = order[n - 1]
                predict(X, P, t[k] - t[prev], U[prev], U[k], M, noise)
            update(X, P, U[k], Y[k], M, noise, gate_sigma, rejected, reacquire_after, robust)
            for i in range(4):
                mean[k, i] = X[i]
                var[k, i] = P[i, i]


# ---------------------------------------------------------------------------------------------
# Frames -> filter inputs
# ---------------------------------------------------------------------------------------------

_INDEX = {name: j for j, name in enumerate(EKF_INPUTS)}


def _arrays(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inputs U (n, 10) and measurements Y (n, 8), float64, from rows x (n, 24) of the :data:`EKF_INPUTS`."""
    def cols(names: tuple[str, ...]) -> np.ndarray:
        return x[:, [_INDEX[n] for n in names]].astype(np.float64)

    U = np.empty((len(x), U_COLS))
    U[:, U_AX] = cols(ACC_X).mean(axis=1)
    U[:, U_AY] = cols(ACC_Y).mean(axis=1)
    U[:, U_AU:U_AU + 4] = cols(UNSPRUNG_Z)
    U[:, U_V:U_V + 4] = cols(VELOCITY)
    return U, np.concatenate([cols(TRAVEL), cols(STRUT)], axis=1)


def row_arrays(row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """U (10,) and Y (8,) of one sample given as column -> value (values rounded to float32 like frames)."""
    x = np.array([[row[n] for n in EKF_INPUTS]], dtype=np.float32)
    U, Y = _arrays(x)
    return U[0], Y[0]


@dataclass(frozen=True)
class _Runs:
    """Frames prepared for :func:`filter_runs`: rows grouped by run, each run's vehicle, inputs."""

    order: np.ndarray
    starts: np.ndarray
    vehicles: tuple[str, ...]  # per run
    time: np.ndarray
    U: np.ndarray
    Y: np.ndarray
    truth: np.ndarray | None

    def run_rows(self) -> list[np.ndarray]:
        return [self.order[a:b] for a, b in zip(self.starts[:-1], self.starts[1:])]


def _prepare(frames: pd.DataFrame, require_targets: bool = False) -> _Runs:
    check_columns(frames, (VEHICLE_KEY, TIME_KEY), "key")
    inputs = make_inputs(frames, InputSpec(columns=EKF_INPUTS), require_targets=require_targets)
    codes = inputs.run_codes
    order = np.argsort(codes, kind="stable")
    counts = np.bincount(codes, minlength=int(codes.max()) + 1 if len(codes) else 0)
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    vehicle = frames[VEHICLE_KEY].to_numpy()
    vehicles = tuple(str(vehicle[order[s]]) for s in starts[:-1])
    U, Y = _arrays(inputs.x_t)
    truth = None if inputs.y is None else inputs.y.astype(np.float64)
    return _Runs(order.astype(np.int64), starts, vehicles, frames[TIME_KEY].to_numpy(dtype=np.float64), U, Y, truth)


# ---------------------------------------------------------------------------------------------
# Tuning from the true loads
# ---------------------------------------------------------------------------------------------

def _robust_std(e: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(e - np.median(e))))


def moment_noise(runs: _Runs, models: dict[str, np.ndarray], vehicle: str | None = None) -> np.ndarray:
    """tau, sigma_F, sigma_s, sigma_x, q_x from the runs of ``vehicle`` (None: all) and their true loads."""
    dyn, strut, taus, travel_cov, qs = [], [], [], [], []
    for rows, name in zip(runs.run_rows(), runs.vehicles):
        if vehicle is not None and name != vehicle:
            continue
        M = models[name]
        U, Y, F, t = runs.U[rows], runs.Y[rows], runs.truth[rows], runs.time[rows]
        fbar = M[:, M_S] + U[:, [U_AX]] * M[:, M_LX] + U[:, [U_AY]] * M[:, M_LY]
        d = (F - fbar) / M[:, M_S]
        dyn.append(d.ravel())
        x = Y[:, Y_TRAVEL:Y_TRAVEL + 4]
        z = M[:, M_Z1] * x + M[:, M_Z2] * x * x
        ratio = M[:, M_R0] + M[:, M_R1] * x + M[:, M_R2] * x * x
        wheel = (ratio * Y[:, Y_STRUT:Y_STRUT + 4] + M[:, M_MU] * U[:, U_AU:U_AU + 4]
                 + M[:, M_KARB] * (z - z[:, M[:, M_PARTNER].astype(int)]) + M[:, M_J] * U[:, [U_AY]])
        strut.append(((wheel - F) / M[:, M_S]).ravel())
        if len(rows) < 3:
            continue
        dt = np.diff(t)
        rho = float(np.sum(d[1:] * d[:-1]) / max(np.sum(d[:-1] ** 2), 1e-300))
        taus.append(-float(np.median(dt)) / math.log(min(max(rho, 1e-3), 1.0 - 1e-6)))
        e = np.diff(x, axis=0) - 0.5 * dt[:, None] * (U[1:, U_V:U_V + 4] + U[:-1, U_V:U_V + 4])
        e = np.where(np.abs(e) > 6.0 * max(_robust_std(e.ravel()), 1e-12), 0.0, e)  # drop the spikes
        var, cov = float(np.mean(e**2)), float(np.mean(e[1:] * e[:-1]))
        travel_cov.append(cov)
        qs.append(max(var + 2.0 * cov, 0.0) / float(np.median(dt)))
    if not taus:
        raise ValueError(f"ekf: fit needs a run of 3 or more samples{'' if vehicle is None else ' of ' + vehicle}")
    noise = np.empty(N_COLS)
    noise[N_TAU] = float(np.median(taus))
    noise[N_SIG_F] = math.sqrt(float(np.mean(np.concatenate(dyn) ** 2)))
    noise[N_SIG_S] = max(_robust_std(np.concatenate(strut)), 1e-4)
    noise[N_SIG_X] = max(math.sqrt(max(-float(np.median(travel_cov)), 0.0)), MIN_TRAVEL_NOISE_M)
    noise[N_Q_X] = max(float(np.median(qs)), 1e-10)
    return noise


def run_filter(runs: _Runs, models: dict[str, np.ndarray], noises: dict[str, np.ndarray],
               gate_sigma: float, reacquire_after: int, robust: bool) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean and variance (rows, 4) of every row; model and noise by vehicle name."""
    names = sorted(set(runs.vehicles))
    stack = np.stack([models[n] for n in names]) if names else np.zeros((0, 4, M_COLS))
    noise = np.stack([noises[n] for n in names]) if names else np.zeros((0, N_COLS))
    run_models = np.array([names.index(v) for v in runs.vehicles], dtype=np.int64)
    n = len(runs.time)
    mean, var = np.empty((n, 4)), np.empty((n, 4))
    filter_runs(runs.order, runs.starts, run_models, stack, noise, runs.time, runs.U, runs.Y, gate_sigma, reacquire_after, robust, mean, var)
    return mean, var


# ---------------------------------------------------------------------------------------------
# The estimator
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class EKFConfig(EstimatorConfig):
    """Tuning grid, outlier gate, re-acquisition and time budget (``device`` is unused: the filter runs on the CPU)."""

    strut_noise_grid: tuple[float, ...] = (1.0, 0.5, 2.0, 0.25, 4.0)  # multipliers of sigma_s, tried in this order
    gate_sigma: float = 6.0  # innovation gate in standard deviations (math.inf: none)
    reacquire_after: int = 3  # consecutive gate violations of a measurement before it is re-acquired (0: never)
    robust: bool = True  # a violation below that count pulls as far as the gate (Huber) instead of being skipped
    max_minutes: float = 5.0  # the grid stops (best so far kept) once the budget is spent


NOISE_NAMES = ("tau_s", "sigma_F", "sigma_s", "sigma_x_m", "q_x_m2_per_s")


@register
class EKF(Estimator):
    """Extended Kalman filter on the wheel-load / coil-over-travel state (module docstring); probabilistic.

    Noise parameters are tuned per training vehicle; a vehicle no training run has seen gets the
    parameters pooled over all training runs (sigma_F and sigma_s are relative to the static load,
    so they carry over between vehicles).
    """

    name: ClassVar[str] = "ekf"
    config_class: ClassVar[type[EstimatorConfig]] = EKFConfig
    probabilistic: ClassVar[bool] = True
    required_channels: ClassVar[tuple[str, ...]] = EKF_INPUTS  # the strut load cells among them: n/a without them
    config: EKFConfig

    def fit(self, train: pd.DataFrame, val: pd.DataFrame | None = None, progress: ProgressFn | None = None) -> "EKF":
        """Noise moments on ``train``, strut-noise multiplier and std scale on ``val`` (else ``train``)."""
        cfg = self.config
        self.check_applicable()
        start = time.monotonic()
        budget_s = 60.0 * cfg.max_minutes
        runs = _prepare(train, require_targets=True)
        tune = runs if val is None else _prepare(val, require_targets=True)
        trained = sorted(set(runs.vehicles))
        models = {name: derived(name, ekf_vehicle_params) for name in sorted(set(trained) | set(tune.vehicles))}
        pooled = moment_noise(runs, models)
        base = {name: moment_noise(runs, models, name) for name in trained}
        base.update({name: pooled for name in models if name not in base})
        best: tuple[float, float, np.ndarray, np.ndarray] | None = None
        grid = cfg.strut_noise_grid or (1.0,)
        for n, factor in enumerate(grid, start=1):
            mean, var = run_filter(tune, models, {k: _scaled(v, factor) for k, v in base.items()}, cfg.gate_sigma,
                                   cfg.reacquire_after, cfg.robust)
            rmse = float(np.sqrt(np.mean((mean - tune.truth) ** 2)))
            if best is None or rmse < best[0]:
                best = (rmse, factor, mean, var)
            elapsed = time.monotonic() - start
            stopped = "epoch_budget" if n == len(grid) else ("time_cap" if elapsed > budget_s else None)
            if progress is not None:
                progress(TrainingProgress(self.name, n, len(grid), math.nan, rmse, best[0], math.nan, elapsed, budget_s, stopped))
            if stopped:
                break
        _, factor, mean, var = best
        self.strut_noise_factor_ = factor
        self.noise_ = {name: _scaled(base[name], factor) for name in trained}
        self.pooled_noise_ = _scaled(pooled, factor)
        self.std_scale_ = float(np.sqrt(np.mean((mean - tune.truth) ** 2 / var)))
        self.models_ = {name: models[name] for name in trained}
        return self

    def _vehicle(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Model table and noise of a vehicle: fitted ones, else from its parameters and the pooled noise."""
        if name in self.models_:
            return self.models_[name], self.noise_[name]
        return derived(name, ekf_vehicle_params), self.pooled_noise_

    def predict(self, frames: pd.DataFrame) -> Prediction:
        self._check_fitted()
        runs = _prepare(frames)
        parts = {name: self._vehicle(name) for name in set(runs.vehicles)}
        mean, var = run_filter(runs, {k: v[0] for k, v in parts.items()}, {k: v[1] for k, v in parts.items()},
                               self.config.gate_sigma, self.config.reacquire_after, self.config.robust)
        return Prediction(mean, self.std_scale_ * np.sqrt(var))

    def tuned(self) -> dict[str, Any]:
        """The tuned parameters by name: per training vehicle and pooled (sigma_F, sigma_s relative to S)."""
        self._check_fitted()
        return {"noise": {k: dict(zip(NOISE_NAMES, map(float, v))) for k, v in self.noise_.items()},
                "pooled_noise": dict(zip(NOISE_NAMES, map(float, self.pooled_noise_))),
                "strut_noise_factor": self.strut_noise_factor_, "std_scale": self.std_scale_}

    def _online(self) -> "EKFOnline":
        return EKFOnline(self)

    def _state(self) -> dict[str, Any]:
        return {"noise": {k: v.copy() for k, v in self.noise_.items()}, "pooled_noise": self.pooled_noise_.copy(),
                "strut_noise_factor": self.strut_noise_factor_, "std_scale": self.std_scale_,
                "models": {k: v.copy() for k, v in self.models_.items()}}

    def _restore(self, state: dict[str, Any]) -> None:
        self.noise_ = {k: np.asarray(v, dtype=np.float64) for k, v in state["noise"].items()}
        self.pooled_noise_ = np.asarray(state["pooled_noise"], dtype=np.float64)
        self.strut_noise_factor_ = float(state["strut_noise_factor"])
        self.std_scale_ = float(state["std_scale"])
        self.models_ = {k: np.asarray(v, dtype=np.float64) for k, v in state["models"].items()}


def _scaled(noise: np.ndarray, strut_factor: float) -> np.ndarray:
    out = noise.copy()
    out[N_SIG_S] *= strut_factor
    return out


@dataclass
class _RunFilter:
    """One run's filter state between samples."""

    model: np.ndarray
    noise: np.ndarray
    X: np.ndarray
    P: np.ndarray
    time_s: float
    u: np.ndarray
    rejected: np.ndarray  # (8,) consecutive skips per measurement


class EKFOnline(OnlineEstimator):
    """Sample-by-sample EKF: one predict/update per row and run, the same compiled steps as ``predict``."""

    def __init__(self, ekf: EKF) -> None:
        ekf._check_fitted()
        self.ekf = ekf
        self._runs: dict[str, _RunFilter] = {}

    def update(self, row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray | None]:
        est = self.ekf
        check_finite(est.name, row, (*EKF_INPUTS, TIME_KEY))  # before the state is touched
        run, t = str(row[RUN_KEY]), float(row[TIME_KEY])
        U, Y = row_arrays(row)
        state = self._runs.get(run)
        if state is None:
            model, noise = est._vehicle(str(row[VEHICLE_KEY]))
            X, P = initial_state(U, Y, model, noise)
            state = self._runs[run] = _RunFilter(model, noise, X, P, t, U, np.zeros(Y_COLS, dtype=np.int64))
        else:
            if not t > state.time_s:
                raise ValueError(f"ekf online: run {run!r}: time {t} does not follow {state.time_s}")
            predict(state.X, state.P, t - state.time_s, state.u, U, state.model, state.noise)
            state.time_s, state.u = t, U
        update(state.X, state.P, U, Y, state.model, state.noise, est.config.gate_sigma, state.rejected, est.config.reacquire_after,
               est.config.robust)
        return state.X[:4].copy(), est.std_scale_ * np.sqrt(np.diag(state.P)[:4])

    def reset(self, run_id: str | None = None) -> None:
        if run_id is None:
            self._runs.clear()
        else:
            self._runs.pop(run_id, None)
