"""Estimation mode: the SLLM's known loads from sensor channels alone (dataset columns :data:`CHANNELS`).

Per corner the kinematics takes ``rack_pos_m`` (x_a) and ``<c>_susp_travel_m`` (x_d; a reading
beyond the kinematic range, 1.6 x the schema's travel, e.g. a sensor spike, is taken at its end);
the strut force is ``<c>_strut_force_N``. The closure for what no sensor measures:

* tire force direction: every tire has the friction ratios of its axle, taken from the vehicle's
  total tire force ``F = M f_imu - F_aero`` (IMU specific force, aero drag and lift from
  ``vehicle_speed_m_per_s``) in road axes (n the normal of the plane through the four contact
  points from the kinematics; x_r, y_r the chassis x and y in that plane). Axle shares: lateral
  by the static load split (steady-state yaw balance), longitudinal by the driven axle in traction
  and the brake bias in braking; axle loads with the static split plus the longitudinal transfer
  ``-/+ (h/L) F_x``. So ``d_z = n + mu_x x_r + mu_y y_r``, ``mu = axle force / axle load``;
* tire moments: the rolling resistance ``-f_r R0 tanh(omega/2)`` per newton about the wheel axle
  (the simulator's tire law, ``<c>_wheel_speed_rad_per_s``); the aligning moment is neglected;
* contact point: the wheel centre minus the design loaded radius, down the wheel plane;
* knuckle: D_k = m_k R_u f_k from the knuckle accelerometer ``<c>_unsprung_acc_*`` (knuckle axes,
  R_u the upright's rotation); H_k = I_s (omega_dot a + Omega x omega a), the wheel's spin
  acceleration (omega_dot = a_x / r from the IMU's longitudinal specific force) and its gyroscopic
  moment in the chassis rotation Omega (``imu_gyro_*``); the upright's own rotation is neglected;
* links: D = m f with f the mean of the sprung (``<c>_sprung_acc_*``) and knuckle specific forces
  (the links span chassis and knuckle), H = 0; the anti-roll-bar torque from both sides' lower-arm
  angles. Joint damping and armature are neglected.

The geometry is numpy (sensor data, no gradient); the loads follow ``xp``, so the torch wheel load
is differentiable in the channels.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import ModuleType
from typing import Any

import numpy as np

from suspension_sim.kinematics import cross3
from suspension_sim.mjcf import CORNERS
from suspension_sim.sllm.equilibrium import CornerGeometry, CornerLoads, cross, dot, map_arrays, solve, unit
from suspension_sim.sllm.model import VehicleModel, vehicle_model
from suspension_sim.vehicle import Vehicle

Channels = Mapping[str, Any]  # column name -> (N,) numpy array or torch tensor
CHANNELS = ("rack_pos_m", "vehicle_speed_m_per_s", *(f"imu_acc_{a}_m_per_s2" for a in "xyz"),
            *(f"imu_gyro_{a}_rad_per_s" for a in "xyz"),
            *(f"{c}_{name}" for c in CORNERS for name in (
                "susp_travel_m", "strut_force_N", "wheel_speed_rad_per_s", *(f"{kind}_acc_{a}_m_per_s2" for kind in ("sprung", "unsprung") for a in "xyz"))))


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy().astype(float) if hasattr(x, "detach") else np.asarray(x, dtype=float)


def _vector(col: Callable[[str], Any], prefix: str, unit_token: str, xp: ModuleType) -> Any:
    return xp.stack([col(f"{prefix}_{a}_{unit_token}") for a in "xyz"], -1)


def _contact_normal(vm: VehicleModel, poses: dict[str, Any]) -> np.ndarray:
    """Normal (N, 3) of the plane through the four contact points (cross product of the diagonals)."""
    pts = {}
    for c, cm in vm.corners.items():
        wc = cm.geometry_points(poses[c])["wheel_center"]
        pts[c] = wc + cm.axle_offset - np.array([0.0, 0.0, cm.loaded_radius])
    n = cross3(pts["fr"] - pts["rl"], pts["fl"] - pts["rr"])
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def corner_inputs(vehicle: Vehicle, channels: Channels, xp: ModuleType = np) -> dict[str, tuple[CornerGeometry, CornerLoads]]:
    """Geometry and estimation-mode loads of every corner (module docstring)."""
    vm = vehicle_model(vehicle)
    v = vehicle
    ref = channels["rack_pos_m"]
    if xp is np:
        to_xp = np.asarray

        def col(name: str) -> Any:
            return np.asarray(channels[name], dtype=float)
    else:
        def to_xp(a: np.ndarray) -> Any:
            a = np.ascontiguousarray(a)
            return xp.as_tensor(a if a.flags.writeable else a.copy(), dtype=ref.dtype, device=ref.device)

        col = channels.__getitem__
    poses = {c: cm.poses(_numpy(ref), _numpy(channels[f"{c}_susp_travel_m"]), clip=True) for c, cm in vm.corners.items()}
    n_np = _contact_normal(vm, poses)
    n = to_xp(n_np)
    ex = to_xp(np.broadcast_to([1.0, 0.0, 0.0], n_np.shape))
    x_r = unit(ex - dot(ex, n)[..., None] * n)
    y_r = cross(n, x_r, xp)
    speed = col("vehicle_speed_m_per_s")
    aero = v.aero
    half_rho_a = 0.5 * aero.air_density_kg_per_m3 * aero.frontal_area_m2
    zero = speed * 0.0
    f_aero = xp.stack([-half_rho_a * aero.drag_coefficient * speed * xp.abs(speed), zero,
                       half_rho_a * aero.lift_coefficient * speed * speed], -1)
    f_imu = _vector(col, "imu_acc", "m_per_s2", xp)
    total = vm.total_mass_kg * f_imu - f_aero
    fz_tot, fx_tot, fy_tot = dot(total, n), dot(total, x_r), dot(total, y_r)
    front_share, rear_share = (load / sum(v.static_axle_loads_N()) for load in v.static_axle_loads_N())
    transfer = v.chassis.cg_height_m / v.chassis.wheelbase_m * fx_tot
    drive_front = {"front": 1.0, "rear": 0.0, "all": 0.5}[v.drivetrain.driven_axle]
    x_front = xp.where(fx_tot > 0.0, zero + drive_front, zero + v.brakes.front_bias)
    axle = {"front": (front_share * fz_tot - transfer, x_front * fx_tot, front_share * fy_tot),
            "rear": (rear_share * fz_tot + transfer, (1.0 - x_front) * fx_tot, rear_share * fy_tot)}
    omega_dot = dot(f_imu, x_r)
    gyro = _vector(col, "imu_gyro", "rad_per_s", xp)
    theta = {c: poses[c].lower_arm_angle for c in CORNERS}
    out = {}
    for c, cm in vm.corners.items():
        other = c[0] + ("r" if c[1] == "l" else "l")
        arb = -cm.axle.anti_roll_bar_Nm_per_rad * (theta[c] - theta[other])
        rot_np = cm.upright_rotation(poses[c])
        axis_np = cm.wheel_axis(poses[c])
        pts = cm.geometry_points(poses[c])
        down = -n_np + dot(n_np, axis_np)[..., None] * axis_np
        contact = pts["wheel_center"] + cm.loaded_radius * down / np.linalg.norm(down, axis=-1, keepdims=True)
        geom = map_arrays(cm.geometry(poses[c], contact), to_xp)
        rot, axis = to_xp(rot_np), to_xp(axis_np)
        fz_axle, fx_axle, fy_axle = axle[cm.axle_name]
        direction = n + (fx_axle / fz_axle)[..., None] * x_r + (fy_axle / fz_axle)[..., None] * y_r
        tire = cm.axle.tire
        omega = col(f"{c}_wheel_speed_rad_per_s")
        roll = -tire.rolling_resistance * tire.unloaded_radius_m * xp.tanh(omega / 2.0)
        f_knuckle = (rot @ _vector(col, f"{c}_unsprung_acc", "m_per_s2", xp)[..., None])[..., 0]
        f_link = 0.5 * (f_knuckle + _vector(col, f"{c}_sprung_acc", "m_per_s2", xp))
        none = xp.zeros_like(f_knuckle)
        strut_mass = cm.strut_link.mass if cm.strut_link is not None else 0.0
        loads = CornerLoads(
            strut_force=col(f"{c}_strut_force_N"), fz_direction=direction, fz_moment=roll[..., None] * axis,
            tire_force=none, tire_moment=none,
            knuckle_force=cm.knuckle.mass * f_knuckle,
            knuckle_moment=cm.spin_inertia * ((omega_dot / cm.loaded_radius)[..., None] * axis
                                              + cross(gyro, omega[..., None] * axis, xp)),
            lower_arm_force=cm.lower_arm.mass * f_link, lower_arm_moment=none, lower_arm_torque=to_xp(arb),
            upper_arm_force=cm.upper_arm.mass * f_link, upper_arm_moment=none, upper_arm_torque=zero,
            tie_rod_force=cm.tie_rod.mass * f_link, tie_rod_moment=none,
            strut_link_force=strut_mass * f_link, strut_link_moment=none)
        out[c] = (geom, loads)
    return out


def wheel_load(vehicle: Vehicle, channels: Channels, xp: ModuleType = np) -> Any:
    """Estimation-mode tire loads (N, 4), N, columns fl, fr, rl, rr."""
    inputs = corner_inputs(vehicle, channels, xp)
    return xp.stack([solve(*inputs[c], xp=xp).fz for c in CORNERS], -1)
