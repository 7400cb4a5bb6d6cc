"""Elastokinematics: what the axles' :class:`~suspension_sim.vehicle.Compliance` adds to the rigid linkage.

* Bushings: each control arm hangs on two rubber bushings (front and rear pivot). In the MJCF
  (:mod:`suspension_sim.mjcf`) the arm body gets three slide joints at its front pivot, along the pivot
  axis (rate ``2 k_axial``, the bushings in parallel) and across it (``2 k_radial`` each way), before its
  hinge, which gets the torsional rate ``2 k_t``. Twisting both bushings of an arm by its angle adds
  ``2 k_t (dtheta/dz)^2`` to the wheel rate (:func:`bushing_wheel_rate_N_per_m`). The conical (cardanic)
  rates are taken rigid: an arm's bushings do not let it tilt about an axis across its pivot axis.
* Top mount: a body of :data:`TOP_MOUNT_MASS_KG` on a slide joint along the coil-over, between the body
  and the coil-over's upper end, with the axial rate and damping. Its spring reference is set so that it
  carries the coil-over's design preload at zero deflection (the design ride height stays). The coil-over
  spring and the mount act in series: ``k = k_s k_m / (k_s + k_m)`` (:func:`series_spring_rate_N_per_m`).
  The strut load cell sits in the mount: it reads the force through it.
* Drop links: each link of rate ``k_l`` acts at the lever ``r`` from the lower arm's pivot axis
  (:func:`drop_link_lever_m`), an angular rate ``k_l r^2`` on the arm; both links in series with the bar
  give ``1 / k_eff = 1 / k_arb + 2 / (k_l r^2)`` (:func:`effective_arb_Nm_per_rad`). The link deflection
  is ``k_eff twist / (k_l r)``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from suspension_sim.kinematics import CornerKinematics
from suspension_sim.vehicle import Axle, Vehicle

TOP_MOUNT_MASS_KG = 1.0  # mount, bearing and upper spring seat (sprung)


def is_rigid(vehicle: Vehicle) -> bool:
    return vehicle.front.compliance is None and vehicle.rear.compliance is None


def rigid(vehicle: Vehicle) -> Vehicle:
    """The vehicle with every bushing, top mount and drop link rigid (the rod-end linkage), on the rigid linkage's spring
    free lengths (``compliance.rigid_spring_free_length_m``, where given; the compliant car's trim would sit it lower)."""
    return dataclasses.replace(vehicle, front=_rigid_axle(vehicle.front), rear=_rigid_axle(vehicle.rear))


def _rigid_axle(axle: Axle) -> Axle:
    c = axle.compliance
    free = axle.spring_free_length_m if c is None or c.rigid_spring_free_length_m is None else c.rigid_spring_free_length_m
    return dataclasses.replace(axle, compliance=None, spring_free_length_m=free)


def drop_link_lever_m(axle: Axle) -> float:
    """Distance of the drop link's lower end from the lower arm's pivot axis: at the coil-over's seat on the
    lower arm of a double wishbone, at the ball joint otherwise (m)."""
    kin = CornerKinematics(axle)
    p = kin.p["coilover_arm"] if axle.suspension == "double_wishbone" else kin.p["lca_outer"]
    return float(np.linalg.norm(np.cross(p - kin.p["lca_front"], kin.lower_axis)))


def effective_arb_Nm_per_rad(axle: Axle) -> float:
    """Anti-roll bar rate on the lower-arm angle difference with both drop links in series (N m/rad)."""
    k = axle.anti_roll_bar_Nm_per_rad
    if axle.compliance is None or k == 0.0:
        return k
    k_link = axle.compliance.drop_link_N_per_m * drop_link_lever_m(axle) ** 2
    return 1.0 / (1.0 / k + 2.0 / k_link)


def series_spring_rate_N_per_m(axle: Axle) -> float:
    """Coil spring and top mount in series along the coil-over (N/m)."""
    k = axle.spring_rate_N_per_m
    if axle.compliance is None:
        return k
    k_m = axle.compliance.top_mount_axial_N_per_m
    return k * k_m / (k + k_m)


def arm_rates(axle: Axle, steered: bool = False, dz: float = 1e-4) -> tuple[float, float]:
    """d(theta)/dz of the lower and the upper arm at design (rad/m)."""
    kin = CornerKinematics(axle, steered=steered)
    poses = [kin.solve(kin.theta_for_travel(h)) for h in (-dz, dz)]
    r = [p.points["uca_outer"] - kin.p["uca_front"] for p in poses]
    u = kin.upper_axis
    r = [x - (x @ u) * u for x in r]
    upper = float(np.arctan2(u @ np.cross(r[0], r[1]), r[0] @ r[1]) / (2.0 * dz))
    return kin.lower_arm_rate(), upper


def bushing_wheel_rate_N_per_m(axle: Axle, steered: bool = False) -> float:
    """The bushings' torsional rate at the wheel: ``2 k_t ((dtheta_l/dz)^2 + (dtheta_u/dz)^2)`` (N/m)."""
    if axle.compliance is None:
        return 0.0
    lower, upper = arm_rates(axle, steered)
    return 2.0 * axle.compliance.bushing_torsional_Nm_per_rad * (lower**2 + upper**2)


def design_coilover_preload_N(axle: Axle) -> float:
    """Spring force at the design coil-over length (N, + compression)."""
    hp = axle.hardpoints
    length = float(np.linalg.norm(hp.array("coilover_chassis") - hp.array("coilover_arm")))
    return axle.spring_rate_N_per_m * max(0.0, axle.spring_free_length_m - length)


def top_mount_spring_reference_m(axle: Axle) -> float:
    """The top-mount slide position of zero mount force: it carries the design preload at zero deflection (m)."""
    assert axle.compliance is not None
    return -design_coilover_preload_N(axle) / axle.compliance.top_mount_axial_N_per_m


def top_mount_force_N(axle: Axle, position_m: np.ndarray, velocity_m_per_s: np.ndarray) -> np.ndarray:
    """Force through the top mount (N, + compression) at its slide position and velocity: ``k (q - q_ref) + c dq/dt``."""
    cc = axle.compliance
    assert cc is not None
    return cc.top_mount_axial_N_per_m * (position_m - top_mount_spring_reference_m(axle)) + cc.top_mount_damping_N_s_per_m * velocity_m_per_s
