"""What each sensor measures: the noise-free channels and the truth of a run at 1 kHz.

Suspension travel is the coil-over compression from its design length (the trimmed static
length), + bump; the strut force is the pushrod's axial force (the load-cell site's z axis runs
along the pushrod) on a pushrod corner, the force through the top mount on a double wishbone with one
(its spring and damper on the mount's deflection, as a load cell between mount and body reads it) and
the coil-over force on a rigid double wishbone, + compression.
Keys are the dataset's column names (:mod:`datagen.schema`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from suspension_sim.elasto import top_mount_force_N
from suspension_sim.mjcf import CORNERS
from suspension_sim.rawrun import RawRun
from suspension_sim.simulator import (
    T_ALPHA,
    T_CX,
    T_CY,
    T_CZ,
    T_FX,
    T_FY,
    T_FZ,
    T_KAPPA,
    T_MZ,
)
from suspension_sim.trim import design_coilover_length_m
from suspension_sim.vehicle import Vehicle


class SensorRecord(Protocol):
    """What :func:`measurands` reads of a run: a :class:`RawRun` or any recording with these arrays."""

    sensordata: np.ndarray
    sensor_slices: dict[str, slice]
    controls: np.ndarray


def measurands(raw: SensorRecord, vehicle: Vehicle, plant: Vehicle | None = None) -> dict[str, np.ndarray]:
    """The true value of every measured channel at 1 kHz, keyed by its (noisy) column name.

    ``plant`` is the car the run simulated (an as-built instance, :mod:`suspension_sim.variation`; default
    ``vehicle``): its top mount, if it has one, carries the strut force; travel is from ``vehicle``'s design length."""
    plant = vehicle if plant is None else plant
    sd, sl = raw.sensordata, raw.sensor_slices

    def s(name: str) -> np.ndarray:
        return sd[:, sl[name]]

    out: dict[str, np.ndarray] = {"steering_wheel_angle_rad": raw.controls[:, 0]}
    for c in CORNERS:
        axle_name = "front" if c[0] == "f" else "rear"
        axle = plant.axles[axle_name]
        for kind in ("sprung", "unsprung"):
            acc = s(f"{c}_{kind}_acc")
            for i, a in enumerate("xyz"):
                out[f"{c}_{kind}_acc_{a}_m_per_s2"] = acc[:, i]
        out[f"{c}_susp_travel_m"] = design_coilover_length_m(vehicle, axle_name) - s(f"{c}_damper_length")[:, 0]
        out[f"{c}_susp_vel_m_per_s"] = -s(f"{c}_damper_velocity")[:, 0]
        if axle.suspension == "pushrod_rocker":
            out[f"{c}_strut_force_N"] = s(f"{c}_pushrod_force")[:, 2]
        elif axle.compliance is not None:
            out[f"{c}_strut_force_N"] = top_mount_force_N(axle, s(f"{c}_top_mount_pos")[:, 0], s(f"{c}_top_mount_vel")[:, 0])
        else:
            out[f"{c}_strut_force_N"] = s(f"{c}_coilover_force")[:, 0]
        out[f"{c}_wheel_speed_rad_per_s"] = s(f"{c}_wheel_speed")[:, 0]
    out["vehicle_speed_m_per_s"] = s("imu_vel")[:, 0]
    out["rack_pos_m"] = s("rack_pos")[:, 0]
    for kind, unit in (("acc", "m_per_s2"), ("gyro", "rad_per_s")):
        v = s(f"imu_{kind}")
        for i, a in enumerate("xyz"):
            out[f"imu_{kind}_{a}_{unit}"] = v[:, i]
    return out


def truth(raw: RawRun) -> dict[str, np.ndarray]:
    """Tire truth and vehicle state at 1 kHz, keyed by column name (``_fz_sampled`` excluded)."""
    out: dict[str, np.ndarray] = {}
    for i, c in enumerate(CORNERS):
        t = raw.tires[:, i, :]
        for name, j in (("fz_N", T_FZ), ("fx_N", T_FX), ("fy_N", T_FY), ("mz_Nm", T_MZ), ("slip_ratio", T_KAPPA),
                        ("slip_angle_rad", T_ALPHA), ("contact_x_m", T_CX), ("contact_y_m", T_CY), ("contact_z_m", T_CZ)):
            out[f"{c}_{name}"] = t[:, j]
    for i, a in enumerate("xyz"):
        out[f"pos_{a}_m"] = raw.chassis_pos[:, i]
    w, x, y, z = (raw.chassis_quat[:, k] for k in range(4))
    out["roll_rad"] = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    out["pitch_rad"] = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    out["yaw_rad"] = np.unwrap(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
    body_vel = np.einsum("nji,nj->ni", _rotation(raw.chassis_quat), raw.chassis_vel)  # R^T v (world -> chassis)
    for i, a in enumerate("xyz"):
        out[f"vel_{a}_m_per_s"] = body_vel[:, i]
    out["drive_torque_Nm"] = raw.controls[:, 1]
    out["brake_torque_Nm"] = raw.controls[:, 2]
    return out


def _rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) w x y z (body -> world)."""
    w, x, y, z = (q[:, k] for k in range(4))
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)
