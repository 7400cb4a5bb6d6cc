"""ABS and ESC of the road cars, evaluated inside the step kernel at the controller rate.

* ABS (per wheel): a three-phase pressure modulator on the wheel's slip ratio
  ``s = (omega r_e - v_x) / |v_x|``. Each wheel has a torque ceiling; the applied brake torque is
  ``min(demand, ceiling)``. Below ``abs_release_slip`` the ceiling is dumped from the applied torque
  at the wheel's full torque per ``abs_dump_time_s``, above ``abs_reapply_slip`` it rises at the
  full torque per ``abs_rise_time_s``, in between it holds: the wheel cycles around the slip of the
  friction peak (about -0.1 to -0.15; passenger-car ABS cycles at up to about 10 Hz).
* ESC: yaw-rate reference of the linear single-track model, ``r_ss = v delta / (L + K_us v^2)``
  (``delta`` the mean road-wheel angle, ``K_us >= 0`` the tires-only understeer gradient), limited
  to the friction the controller assumes, ``|r_ss| <= mu g / v``, then lagged by the car's yaw
  response (first order, ``esc_reference_lag_s``) into ``r_ref``; the dead band on the yaw-rate
  error grows with ``|r_ref|`` (``esc_yaw_deadband_rad_per_s + esc_yaw_deadband_share |r_ref|``),
  so a car that follows its driver is left alone. The body-slip reference is the single-track
  model's steady state at ``r_ref``, ``beta_ref = r_ref (b / v - m a v / (L C_r))`` (kinematic slip
  of the CG less the rear slip angle). The corrective yaw moment is
  ``M = -I_z (k_p e + k_d de/dt) + I_z k_beta (db - sat(db))`` with the yaw-rate error ``e`` beyond
  its dead band and ``db = beta - beta_ref`` beyond its threshold. One wheel is braked: the
  outer front when ``M`` opposes the yaw rate (oversteer), the inner rear when it adds to it
  (understeer), with ``T = |M| r / (t / 2)`` (braking a right wheel turns the car right), rate
  limited; the drive torque is cut while ESC brakes.

The kernel (``suspension_sim.simulator._step_kernel``, cached by numba) compiles these functions and
indices in; numba checks only ``simulator.py`` for changes, so after editing this module delete
``suspension_sim/__pycache__/simulator._step_kernel-*.nb*`` (as after editing ``tire.py`` or ``road.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from suspension_sim.tire import magic_formula, params_array
from suspension_sim.vehicle import GRAVITY_M_PER_S2, Vehicle

# Vehicle-level controller parameters (one row passed to the kernel).
(P_ABS, P_ESC, P_PERIOD_STEPS, P_PERIOD_S, P_RELEASE, P_REAPPLY, P_ABS_VMIN, P_DUMP_PER_S, P_RISE_PER_S, P_ESC_VMIN, P_MU_G,
 P_DEADBAND, P_KP, P_KD, P_BETA_THR, P_KBETA, P_IZ, P_WHEELBASE, P_KUS, P_STEER_RATIO, P_ESC_MAX, P_ESC_RATE, P_HALF_TRACK_F,
 P_HALF_TRACK_R, P_RADIUS_F, P_RADIUS_R, P_MAX_TORQUE, P_DEADBAND_SHARE, P_REF_LAG, P_CG_TO_REAR, P_REAR_SLIP_GAIN, P_NCOLS) = range(32)
# Controller state: ABS torque ceilings and ESC torques per wheel, the tick countdown, the last yaw-rate
# error, the lagged yaw-rate reference.
(S_CAP, S_ESC, S_COUNT, S_EPREV, S_RREF, S_NCOLS) = (0, 4, 8, 9, 10, 11)


def axle_cornering_stiffness_N_per_rad(vehicle: Vehicle) -> tuple[float, float]:
    """Front and rear axle cornering stiffness (two tires each) at the static loads."""
    out = []
    for axle, load in zip((vehicle.front, vehicle.rear), vehicle.static_axle_loads_N()):
        p = params_array(axle.tire)
        h = 1e-4
        fy = magic_formula(p, 0.5 * load, 0.0, np.array([-h, h]))[1]
        out.append(float(abs(fy[1] - fy[0]) / (2.0 * h)) * 2.0)
    return out[0], out[1]


def understeer_gradient_rad_per_m_per_s2(vehicle: Vehicle) -> float:
    """Linear understeer gradient ``K_us = m_f / C_f - m_r / C_r`` (axle masses over cornering
    stiffness, tires only: no load transfer or compliance)."""
    c_f, c_r = axle_cornering_stiffness_N_per_rad(vehicle)
    w_f, w_r = vehicle.static_axle_loads_N()
    return (w_f / c_f - w_r / c_r) / GRAVITY_M_PER_S2


def control_params(vehicle: Vehicle, dt_s: float) -> np.ndarray:
    """The kernel's parameter row (``P_*``) from the vehicle's ``chassis_control`` section."""
    cc, ch = vehicle.chassis_control, vehicle.chassis
    p = np.zeros(P_NCOLS)
    p[P_ABS], p[P_ESC] = float(cc.abs), float(cc.esc)
    steps = max(1, round(cc.period_s / dt_s))
    p[P_PERIOD_STEPS], p[P_PERIOD_S] = steps, steps * dt_s
    p[P_RELEASE], p[P_REAPPLY], p[P_ABS_VMIN] = cc.abs_release_slip, cc.abs_reapply_slip, cc.abs_min_speed_m_per_s
    p[P_DUMP_PER_S], p[P_RISE_PER_S] = 1.0 / cc.abs_dump_time_s, 1.0 / cc.abs_rise_time_s
    p[P_ESC_VMIN], p[P_MU_G] = cc.esc_min_speed_m_per_s, cc.esc_friction_coefficient * GRAVITY_M_PER_S2
    p[P_DEADBAND], p[P_KP], p[P_KD] = cc.esc_yaw_deadband_rad_per_s, cc.esc_yaw_gain_per_s, cc.esc_yaw_derivative_s
    p[P_DEADBAND_SHARE], p[P_REF_LAG] = cc.esc_yaw_deadband_share, cc.esc_reference_lag_s
    p[P_BETA_THR], p[P_KBETA] = cc.esc_slip_threshold_rad, cc.esc_slip_gain_per_s2
    a, b = ch.cg_behind_front_axle_m, ch.wheelbase_m - ch.cg_behind_front_axle_m
    p[P_IZ] = ch.inertia_kg_m2[2] + 2.0 * (vehicle.front.unsprung_mass_kg * a * a + vehicle.rear.unsprung_mass_kg * b * b)
    p[P_WHEELBASE], p[P_KUS] = ch.wheelbase_m, max(understeer_gradient_rad_per_m_per_s2(vehicle), 0.0)
    p[P_STEER_RATIO] = vehicle.steering.ratio
    p[P_ESC_MAX] = cc.esc_max_brake_share * vehicle.brakes.max_torque_Nm
    p[P_ESC_RATE] = p[P_ESC_MAX] / cc.esc_rise_time_s
    p[P_HALF_TRACK_F], p[P_HALF_TRACK_R] = 0.5 * vehicle.front.track_m, 0.5 * vehicle.rear.track_m
    p[P_RADIUS_F], p[P_RADIUS_R] = vehicle.front.tire.unloaded_radius_m, vehicle.rear.tire.unloaded_radius_m
    p[P_MAX_TORQUE] = vehicle.brakes.max_torque_Nm
    p[P_CG_TO_REAR] = b
    p[P_REAR_SLIP_GAIN] = vehicle.total_mass_kg * a / (ch.wheelbase_m * axle_cornering_stiffness_N_per_rad(vehicle)[1])
    return p


def reset_state(state: np.ndarray, params: np.ndarray) -> None:
    """Ceilings at the full brake torque, no ESC torque, a tick at the next step."""
    state[:] = 0.0
    state[S_CAP:S_CAP + 4] = params[P_MAX_TORQUE]


@njit(cache=True)
def esc_update(params: np.ndarray, state: np.ndarray, yaw_rate: float, u: float, v_lat: float, steering_wheel_rad: float) -> None:
    """One ESC tick (module docstring): moves ``state[S_ESC:S_ESC + 4]`` toward the wheel torques of the
    corrective yaw moment; ``u``, ``v_lat`` the chassis velocity along its x and y axes."""
    j, target = -1, 0.0
    if u > params[P_ESC_VMIN]:
        delta = steering_wheel_rad / params[P_STEER_RATIO]
        r_ss = u * delta / (params[P_WHEELBASE] + params[P_KUS] * u * u)
        limit = params[P_MU_G] / u
        r_ss = min(max(r_ss, -limit), limit)
        r_ref = state[S_RREF] + (r_ss - state[S_RREF]) * params[P_PERIOD_S] / (params[P_REF_LAG] + params[P_PERIOD_S])
        state[S_RREF] = r_ref
        e = yaw_rate - r_ref
        de = (e - state[S_EPREV]) / params[P_PERIOD_S]
        state[S_EPREV] = e
        db = params[P_DEADBAND] + params[P_DEADBAND_SHARE] * abs(r_ref)
        e_out = e - min(max(e, -db), db)
        moment = 0.0
        if e_out != 0.0:
            moment = -params[P_IZ] * (params[P_KP] * e_out + params[P_KD] * de)
        beta = np.arctan2(v_lat, u) - r_ref * (params[P_CG_TO_REAR] / u - params[P_REAR_SLIP_GAIN] * u)
        thr = params[P_BETA_THR]
        moment += params[P_IZ] * params[P_KBETA] * (beta - min(max(beta, -thr), thr))
        if moment != 0.0:
            oversteer = moment * yaw_rate < 0.0
            right = moment < 0.0  # braking a right wheel yaws the car to the right
            j = (1 if right else 0) + (0 if oversteer else 2)
            half, radius = (params[P_HALF_TRACK_F], params[P_RADIUS_F]) if oversteer else (params[P_HALF_TRACK_R], params[P_RADIUS_R])
            target = min(abs(moment) * radius / half, params[P_ESC_MAX])
    else:
        state[S_EPREV] = 0.0
        state[S_RREF] = yaw_rate
    step = params[P_ESC_RATE] * params[P_PERIOD_S]
    for i in range(4):
        t = state[S_ESC + i]
        state[S_ESC + i] = t + min(max((target if i == j else 0.0) - t, -step), step)


@njit(cache=True)
def abs_update(params: np.ndarray, state: np.ndarray, i: int, slip: float, vx: float, applied: float, wheel_max: float) -> None:
    """One ABS tick for wheel ``i`` (module docstring): dump, hold or re-apply its torque ceiling."""
    cap = state[S_CAP + i]
    if params[P_ABS] > 0.0 and vx > params[P_ABS_VMIN]:
        if slip < params[P_RELEASE]:
            cap = max(0.0, min(cap, applied) - wheel_max * params[P_DUMP_PER_S] * params[P_PERIOD_S])
        elif slip > params[P_REAPPLY]:
            cap = min(cap + wheel_max * params[P_RISE_PER_S] * params[P_PERIOD_S], params[P_MAX_TORQUE])
        else:
            cap = min(cap, applied)
    else:
        cap = params[P_MAX_TORQUE]
    state[S_CAP + i] = cap
