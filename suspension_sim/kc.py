"""Kinematics and compliance (K&C) report from the hardpoints, in the form of an Adams Car / CarSim
K&C report: degrees and mm, left and right wheels, parallel and opposite (roll) wheel travel of each
axle and rack travel of the steered axle, plus a table of gradients at design position.

Everything comes from the RSSR corner kinematics (:class:`~suspension_sim.kinematics.CornerKinematics`,
hardpoints as functions of lower-arm angle and rack travel). The model's right corner is the mirror
image of the left one (y -> -y): it is solved as a left corner at the mirrored rack travel and
mirrored back.

Conventions (ISO 8855 axes: X forward, Y left, Z up; every quantity per wheel unless it says axle):

* wheel travel: vertical wheel-centre displacement from design, + bump (jounce);
* roll angle (opposite travel): body roll ``phi = atan((z_R - z_L) / track)``, + right side down
  (the body's roll in a left turn); left wheel in rebound, right in bump;
* camber (deg): negative when the wheel top leans inboard, each wheel in its own sense; toe (deg):
  + toe-in; road-wheel (steer) angle (deg): + to the left (ISO), both wheels;
* caster (deg): + kingpin top rearward; kingpin inclination (deg): + top inboard; scrub radius (mm):
  + when the kingpin meets the ground inboard of the contact patch; mechanical trail (mm): + when it
  meets the ground ahead of the contact patch;
* contact patch: the wheel centre plus the loaded radius along the wheel plane's downward direction;
  half-track change (mm/m): the contact patch's lateral displacement, + outboard, per metre of wheel
  travel (Adams Car's "half track change" as a gradient); wheel-centre x change (mm/m): the wheel
  centre's longitudinal displacement, + forward, per metre of travel;
* bump steer (deg/m) and bump camber (deg/m): toe and camber change per metre of wheel travel;
* roll steer (deg/deg): road-wheel angle (+ left) per degree of roll (+ right side down): positive
  front = roll oversteer, positive rear = roll understeer; roll camber (deg/deg): camber (as above)
  relative to the ground per degree of roll, so a wheel that stays parallel to the body has -1 left
  and +1 right (the right wheel is the outer one in a left turn);
* instant centres: the arms' instant axis is the intersection line of the upper and lower arm planes
  (each through its pivot axis and ball joint); the front-view instant centre is where it pierces the
  transverse plane through the wheel centre, the side-view one where it pierces the longitudinal plane
  through the wheel centre;
* roll centre (mm, axle): the intersection of the lines from each contact patch through its front-view
  instant centre (height above the design ground plane; on the centre line in parallel travel);
* anti-dive / anti-lift / anti-squat (%, axle), from the side-view swing arm: ``tan(theta)`` is the
  slope of the side-view path (``dx/dz``, + forward in bump) of the contact patch for braking (outboard
  brakes: the brake torque is reacted in the upright) or of the wheel centre for drive (inboard drive,
  driveshafts: the torque is reacted by the body); with the brake (drive) share ``s`` of the axle, the CG
  height ``h`` and wheelbase ``L``: front anti-dive (braking) ``= 100 s tan(theta) L/h`` with
  ``tan(theta) = dx/dz``; rear anti-lift (braking) and rear anti-squat (drive) use ``tan(theta) = -dx/dz``;
  front anti-lift (drive) uses ``dx/dz`` of the wheel centre. Drive share: 1 for the driven axle, 0.5
  each for all-wheel drive (the schema splits the torque equally); a non-driven axle has none (null);
* Ackermann (%, front): ``100 (d_i - d_o) / (d_i - d_o,ideal)`` with the inner and outer road-wheel
  angles ``d_i``, ``d_o`` at a rack travel, from straight ahead (the static toe taken out), and the ideal
  ``cot d_o,ideal = cot d_i + track / L``
  (100 %: true Ackermann, 0 %: parallel steer, < 0: anti-Ackermann);
* motion ratio ``MR = -dL/dz`` (coil-over length L); wheel rates (N/mm) of ``F_w = F_s(L) MR +
  c k_arb theta dtheta/dz`` (virtual work, spring and bump stop as in the simulator; with compliance the
  spring in series with the top mount, the bar with its drop links, and the bushings' torsion
  ``2 k_t (theta_l dtheta_l/dz + theta_u dtheta_u/dz)`` added): ride rate in
  parallel travel (bar untwisted, c = 0), single-wheel rate with the other arm held (c = 1), wheel rate
  in roll (c = 2); roll stiffness (N m/deg, axle, suspension only) ``k_roll track^2 / 2``.

Compliance (:func:`compliance_gradients`), as on a K&C rig, on the compiled MuJoCo model with its bushings,
top mounts and drop links (:mod:`suspension_sim.elasto`): the body lifted clear of the road and held, every
wheel loaded at its contact patch with its static load, the rack held (the steering wheel clamped); then
each load case applied to all four contact patches at once, the same ISO direction on both sides (parallel
lateral force as in a left turn: + Y, toward the turn centre), by central difference about zero:

* lateral force ``F_y`` (+ left): compliance steer (deg/kN, road-wheel angle + left: negative = steer
  away from the force, understeer on a front axle), compliance camber (deg/kN, camber as above: the
  left wheel, pushed outboard at the ground, leans its top inboard, negative; the right one positive)
  and lateral wheel-centre compliance (mm/kN, + in the force's direction);
* longitudinal force ``F_x`` at the contact patch, per kN of braking force (``-X``; the brake torque is
  reacted in the upright): braking compliance steer (deg/kN, toe change, + toe-in) and longitudinal
  wheel-centre compliance (mm/kN, + rearward, recession);
* aligning torque ``M_z`` (+ about + Z, nose left): compliance steer (deg/kN m, road-wheel angle + left).

A rigid vehicle (no ``compliance`` table) has gradients near zero: only the loop closure's stiffness.

Derivatives are central differences in the lower-arm angle (divided by the wheel-centre rise).
:func:`write_report` writes one CSV and one multi-panel PNG (matplotlib, object-oriented: no backend is
switched) per sweep, and the gradient table as ``gradients.json`` and ``gradients.csv``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from matplotlib.figure import Figure

from suspension_sim import elasto
from suspension_sim.fileio import atomic_write, atomic_write_text
from suspension_sim.kinematics import CornerKinematics, unit
from suspension_sim.mjcf import CORNERS
from suspension_sim.vehicle import Axle, Vehicle

D_THETA_RAD = 1e-5
SAMPLES = 41
ACKERMANN_RACK_FRACTION = 0.5  # the gradient table's Ackermann: at half the rack stroke, left turn
SIDES = ("left", "right")
DEG = 180.0 / math.pi

# Per-wheel quantities of a corner state, in the conventions of the module docstring.
WHEEL_QUANTITIES = ("camber_deg", "toe_deg", "steer_deg", "caster_deg", "kpi_deg", "scrub_radius_mm", "trail_mm",
                    "contact_y_mm", "wheel_centre_x_mm")


@dataclass(frozen=True)
class Corner:
    """Solved states of one wheel (arrays over samples), in the axle frame of that wheel's own side."""

    q: dict[str, np.ndarray]  # WHEEL_QUANTITIES and the travel ("travel_mm")
    contact: np.ndarray  # (N, 3) tire contact point, m, axle frame (y mirrored for a right wheel)
    wheel_centre: np.ndarray  # (N, 3)
    fv_ic: np.ndarray  # (N, 3) front-view instant centre, homogeneous (Y, Z, W) in the plane x = x_wc
    sv_ic: np.ndarray  # (N, 3) side-view instant centre, homogeneous (X, Z, W) in the plane y = y_wc


def _instant_centre(n_u: np.ndarray, a_u: np.ndarray, n_l: np.ndarray, a_l: np.ndarray, axis: int, at: np.ndarray) -> np.ndarray:
    """Where the intersection line of planes (n_u, a_u) and (n_l, a_l) pierces the plane ``p[axis] = at``:
    homogeneous (U, V, W) over the two other coordinates (W = 0: at infinity, in direction (U, V))."""
    i, j = [k for k in range(3) if k != axis]
    c_u = np.einsum("ni,ni->n", n_u, a_u) - n_u[:, axis] * at
    c_l = np.einsum("ni,ni->n", n_l, a_l) - n_l[:, axis] * at
    w = n_u[:, i] * n_l[:, j] - n_u[:, j] * n_l[:, i]
    u = c_u * n_l[:, j] - n_u[:, j] * c_l
    v = n_u[:, i] * c_l - c_u * n_l[:, i]
    return np.stack([u, v, w], -1)


def _toward(ic: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Direction (N, 2) from the 2-D points ``p`` toward the homogeneous points ``ic`` (finite or not)."""
    return ic[:, :2] - p * ic[:, 2:3]


def _contact_radius(axle: Axle) -> float:
    """Loaded radius such that the design contact patch lies on the ground (z = 0) under static camber."""
    return axle.hardpoints.wheel_center[2] / math.cos(axle.static_camber_rad)


def corner_states(kin: CornerKinematics, theta: np.ndarray, rack: np.ndarray, side: str = "left") -> Corner:
    """Corner states at lower-arm angles ``theta`` and rack travels ``rack`` (m, + left) of the ``side`` wheel."""
    theta = np.atleast_1d(np.asarray(theta, float))
    rack = np.broadcast_to(np.atleast_1d(np.asarray(rack, float)), theta.shape)
    mirror = side == "right"
    poses = kin.solve_batch(theta, -rack if mirror else rack)
    p = poses.points
    wc, s = p["wheel_center"], poses.spin_axis
    down = unit(np.array([0.0, 0.0, -1.0]) + s[:, 2:3] * s)  # the wheel plane's downward direction
    cp = wc + _contact_radius(kin.axle) * down
    k = unit(p["uca_outer"] - p["lca_outer"])  # kingpin axis, upward
    ground = p["lca_outer"] + k * ((cp[:, 2] - p["lca_outer"][:, 2]) / k[:, 2])[:, None]  # meets the contact patch's plane
    n_u = np.cross(p["uca_front"] - p["uca_rear"], p["uca_outer"] - p["uca_rear"])
    n_l = np.cross(p["lca_front"] - p["lca_rear"], p["lca_outer"] - p["lca_rear"])
    fv = _instant_centre(n_u, p["uca_rear"], n_l, p["lca_rear"], 0, wc[:, 0])
    sv = _instant_centre(n_u, p["uca_rear"], n_l, p["lca_rear"], 1, wc[:, 1])
    steer = np.arctan2(-s[:, 0], s[:, 1])
    z0 = kin.p["wheel_center"][2]
    q = {"camber_deg": DEG * -np.arcsin(s[:, 2]), "toe_deg": DEG * -steer, "steer_deg": DEG * (-steer if mirror else steer),
         "caster_deg": DEG * np.arctan2(-k[:, 0], k[:, 2]), "kpi_deg": DEG * np.arctan2(-k[:, 1], k[:, 2]),
         "scrub_radius_mm": 1e3 * (cp[:, 1] - ground[:, 1]), "trail_mm": 1e3 * (ground[:, 0] - cp[:, 0]),
         "contact_y_mm": 1e3 * cp[:, 1], "wheel_centre_x_mm": 1e3 * wc[:, 0], "travel_mm": 1e3 * (wc[:, 2] - z0)}
    if mirror:  # the right wheel's points in the axle frame
        flip = np.array([1.0, -1.0, 1.0])
        cp, wc, fv = cp * flip, wc * flip, fv * np.array([-1.0, 1.0, 1.0])
    return Corner(q, cp, wc, fv, sv)


def _rates(kin: CornerKinematics, theta: np.ndarray, rack: np.ndarray, side: str = "left") -> tuple[Corner, dict[str, np.ndarray]]:
    """The corner states and d(quantity)/d(wheel travel) of every quantity (per m of travel)."""
    mid = corner_states(kin, theta, rack, side)
    lo, hi = corner_states(kin, theta - D_THETA_RAD, rack, side), corner_states(kin, theta + D_THETA_RAD, rack, side)
    dz = 1e-3 * (hi.q["travel_mm"] - lo.q["travel_mm"])
    d = {key: (hi.q[key] - lo.q[key]) / dz for key in WHEEL_QUANTITIES}
    return mid, d


def _spring_force(kin: CornerKinematics, length: np.ndarray) -> np.ndarray:
    """Coil-over spring and bump-stop force (N, + compression) at coil-over length ``length``; with a top mount
    the spring's design preload plus the series rate of spring and mount (:mod:`suspension_sim.elasto`)."""
    a = kin.axle
    stop = kin.design_coilover_length - a.bump_stop_gap_m
    if a.compliance is None:
        spring = a.spring_rate_N_per_m * np.maximum(0.0, a.spring_free_length_m - length)
    else:
        spring = np.maximum(0.0, elasto.design_coilover_preload_N(a) + elasto.series_spring_rate_N_per_m(a) * (kin.design_coilover_length - length))
    return spring + a.bump_stop_rate_N_per_m * np.maximum(0.0, stop - length)


def _upper_arm_angle(kin: CornerKinematics, uca_outer: np.ndarray) -> np.ndarray:
    """Upper-arm angle (rad) from design about its pivot axis, of the ball joint positions (N, 3)."""
    u, o = kin.upper_axis, kin.p["uca_front"]
    r0 = kin.p["uca_outer"] - o
    r0 = r0 - (r0 @ u) * u
    r = uca_outer - o
    r = r - (r @ u)[:, None] * u
    return np.arctan2(np.cross(r0, r) @ u, r @ r0)


def spring_terms(kin: CornerKinematics, theta: np.ndarray, rack: np.ndarray, bar: float) -> dict[str, np.ndarray]:
    """Motion ratio and wheel rate (N/m) at ``theta``; ``bar``: the anti-roll bar's twist per unit of this arm's
    angle (0 parallel travel, 1 the other arm held, 2 opposite travel). With compliance the bar has its drop links
    in series and both arms' bushings add their torsion ``2 k_t theta`` (virtual work, as the bar)."""
    h = D_THETA_RAD
    th = [theta + k * h for k in (-2, -1, 0, 1, 2)]
    poses = [kin.solve_batch(t, rack) for t in th]
    z = [p.points["wheel_center"][:, 2] for p in poses]
    length = [p.coilover_length for p in poses]
    k_arb = elasto.effective_arb_Nm_per_rad(kin.axle)
    cc = kin.axle.compliance
    k_t = 0.0 if cc is None else 2.0 * cc.bushing_torsional_Nm_per_rad
    upper = [_upper_arm_angle(kin, p.points["uca_outer"]) for p in poses] if k_t else []

    def force(i: int) -> np.ndarray:  # at sample i in 1..3, by its neighbours
        dz = z[i + 1] - z[i - 1]
        mr = -(length[i + 1] - length[i - 1]) / dz
        torsion = 0.0
        if k_t:
            torsion = k_t * (th[i] * (2.0 * h) + upper[i] * (upper[i + 1] - upper[i - 1])) / dz
        return _spring_force(kin, length[i]) * mr + bar * k_arb * th[i] * (2.0 * h) / dz + torsion

    dz = z[3] - z[1]
    return {"motion_ratio": -(length[3] - length[1]) / dz, "wheel_rate_N_per_m": (force(3) - force(1)) / dz}


def _thetas(kin: CornerKinematics, travel_m: np.ndarray) -> np.ndarray:
    return np.array([kin.theta_for_travel(float(t)) if t != 0.0 else 0.0 for t in travel_m])


def _kin(vehicle: Vehicle, axle: str) -> CornerKinematics:
    return CornerKinematics(vehicle.axles[axle], steered=axle == "front")


def _line_y0(p: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Height where the 2-D lines p + t e (front view: y, z) cross y = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return p[:, 1] - p[:, 0] * e[:, 1] / e[:, 0]


def _intersect(p1: np.ndarray, e1: np.ndarray, p2: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """Intersection (N, 2) of the 2-D lines p1 + s e1 and p2 + t e2 (nan where parallel)."""
    det = e1[:, 0] * -e2[:, 1] - e1[:, 1] * -e2[:, 0]
    r = p2 - p1
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (r[:, 0] * -e2[:, 1] - r[:, 1] * -e2[:, 0]) / det
    return p1 + s[:, None] * e1


def roll_centre(left: Corner, right: Corner) -> np.ndarray:
    """Roll centre (N, 2): (y, z) in m, the intersection of the contact patch to front-view instant centre lines."""
    pl, pr = left.contact[:, 1:], right.contact[:, 1:]
    el, er = unit(_toward(left.fv_ic, pl)), unit(_toward(right.fv_ic, pr))
    rc = _intersect(pl, el, pr, er)
    symmetric = (np.abs(pl[:, 0] + pr[:, 0]) < 1e-12) & (np.abs(pl[:, 1] - pr[:, 1]) < 1e-12) & (np.abs(el[:, 1] * er[:, 0] + el[:, 0] * er[:, 1]) < 1e-12)
    return np.where(symmetric[:, None], np.stack([np.zeros(len(pl)), _line_y0(pl, el)], -1), rc)


def side_view_slope(c: Corner, point: str) -> np.ndarray:
    """``dx/dz`` (+ forward in bump) of the side-view path of the contact patch or wheel centre about the side-view IC."""
    p = (c.contact if point == "contact" else c.wheel_centre)[:, [0, 2]]
    x, z, w = c.sv_ic.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return (z - p[:, 1] * w) / (p[:, 0] * w - x)


def _drive_share(vehicle: Vehicle, axle: str) -> float | None:
    driven = vehicle.drivetrain.driven_axle
    return 0.5 if driven == "all" else 1.0 if driven == axle else None


def anti_features(vehicle: Vehicle, axle: str, c: Corner) -> dict[str, np.ndarray | None]:
    """Anti-dive / anti-lift / anti-squat (%) of ``axle`` at the corner states ``c`` (module docstring)."""
    lever = vehicle.chassis.wheelbase_m / vehicle.chassis.cg_height_m
    sign = 1.0 if axle == "front" else -1.0
    brake = vehicle.brakes.front_bias if axle == "front" else 1.0 - vehicle.brakes.front_bias
    drive = _drive_share(vehicle, axle)
    braking = 100.0 * brake * sign * side_view_slope(c, "contact") * lever
    driving = None if drive is None else 100.0 * drive * sign * side_view_slope(c, "wheel_centre") * lever
    if axle == "front":
        return {"anti_dive_braking_pct": braking, "anti_lift_drive_pct": driving}
    return {"anti_lift_braking_pct": braking, "anti_squat_drive_pct": driving}


def ackermann_pct(inner_deg: np.ndarray, outer_deg: np.ndarray, track_m: float, wheelbase_m: float) -> np.ndarray:
    """Ackermann percentage of inner/outer road-wheel angle magnitudes (deg, from straight ahead); nan below 1 deg."""
    di, do = np.radians(np.abs(inner_deg)), np.radians(np.abs(outer_deg))
    with np.errstate(divide="ignore", invalid="ignore"):
        ideal = np.arctan(1.0 / (1.0 / np.tan(di) + track_m / wheelbase_m))
        pct = 100.0 * (di - do) / (di - ideal)
    return np.where(np.degrees(di) > 1.0, pct, np.nan)


def _both(kin: CornerKinematics, theta_l: np.ndarray, theta_r: np.ndarray, rack: np.ndarray) -> tuple[Corner, Corner, dict, dict]:
    left, dl = _rates(kin, theta_l, rack, "left")
    right, dr = _rates(kin, theta_r, rack, "right")
    return left, right, dl, dr


def _sided(table: dict[str, np.ndarray], key: str, left: np.ndarray, right: np.ndarray) -> None:
    table[f"left_{key}"], table[f"right_{key}"] = left, right


def parallel_travel(vehicle: Vehicle, axle: str, samples: int = SAMPLES) -> dict[str, np.ndarray]:
    """Both wheels of ``axle`` in bump together (heave) over the axle's travel, rack centred: one row per travel."""
    kin, a = _kin(vehicle, axle), vehicle.axles[axle]
    travel = np.linspace(-a.wheel_travel_rebound_m, a.wheel_travel_bump_m, samples)
    theta, rack = _thetas(kin, travel), np.zeros(samples)
    left, right, dl, dr = _both(kin, theta, theta, rack)
    out: dict[str, np.ndarray] = {"wheel_travel_mm": 1e3 * travel}
    for key in ("camber_deg", "toe_deg", "caster_deg", "kpi_deg", "scrub_radius_mm", "trail_mm"):
        _sided(out, key, left.q[key], right.q[key])
    y0 = 1e3 * _design_contact_y(kin)
    _sided(out, "half_track_change_mm", left.q["contact_y_mm"] - y0, right.q["contact_y_mm"] - y0)
    _sided(out, "wheel_centre_x_change_mm", left.q["wheel_centre_x_mm"] - 1e3 * kin.p["wheel_center"][0],
           right.q["wheel_centre_x_mm"] - 1e3 * kin.p["wheel_center"][0])
    _sided(out, "bump_steer_deg_per_m", dl["toe_deg"], dr["toe_deg"])
    _sided(out, "bump_camber_deg_per_m", dl["camber_deg"], dr["camber_deg"])
    out["roll_centre_height_mm"] = 1e3 * roll_centre(left, right)[:, 1]
    springs = spring_terms(kin, theta, rack, 0.0)
    _sided(out, "motion_ratio", springs["motion_ratio"], springs["motion_ratio"])
    _sided(out, "ride_rate_N_per_mm", 1e-3 * springs["wheel_rate_N_per_m"], 1e-3 * springs["wheel_rate_N_per_m"])
    for key, value in anti_features(vehicle, axle, left).items():
        if value is not None:
            out[key] = value
    return out


def _design_contact_y(kin: CornerKinematics) -> float:
    return float(corner_states(kin, np.zeros(1), np.zeros(1)).contact[0, 1])


def roll_travel(vehicle: Vehicle, axle: str, samples: int = SAMPLES) -> dict[str, np.ndarray]:
    """Opposite wheel travel of ``axle`` (left rebound, right bump for + roll), rack centred: one row per roll angle."""
    kin, a = _kin(vehicle, axle), vehicle.axles[axle]
    stroke = min(a.wheel_travel_bump_m, a.wheel_travel_rebound_m)
    phi = np.linspace(-1.0, 1.0, samples) * math.atan(2.0 * stroke / a.track_m)
    s = 0.5 * a.track_m * np.tan(phi)
    rack = np.zeros(samples)
    theta_l, theta_r = _thetas(kin, -s), _thetas(kin, s)
    left, right = corner_states(kin, theta_l, rack, "left"), corner_states(kin, theta_r, rack, "right")
    out: dict[str, np.ndarray] = {"roll_angle_deg": DEG * phi}
    _sided(out, "wheel_travel_mm", left.q["travel_mm"], right.q["travel_mm"])
    _sided(out, "camber_to_ground_deg", left.q["camber_deg"] - DEG * phi, right.q["camber_deg"] + DEG * phi)
    _sided(out, "camber_deg", left.q["camber_deg"], right.q["camber_deg"])
    _sided(out, "toe_deg", left.q["toe_deg"], right.q["toe_deg"])
    _sided(out, "steer_deg", left.q["steer_deg"], right.q["steer_deg"])
    rc = roll_centre(left, right)
    out["roll_centre_height_mm"], out["roll_centre_lateral_mm"] = 1e3 * rc[:, 1], 1e3 * rc[:, 0]
    springs_l, springs_r = spring_terms(kin, theta_l, rack, 2.0), spring_terms(kin, theta_r, rack, 2.0)
    _sided(out, "roll_wheel_rate_N_per_mm", 1e-3 * springs_l["wheel_rate_N_per_m"], 1e-3 * springs_r["wheel_rate_N_per_m"])
    return out


def rack_travel(vehicle: Vehicle, samples: int = SAMPLES) -> dict[str, np.ndarray]:
    """The front axle over the rack stroke (m, + left), both wheels at design height: one row per rack travel."""
    kin = _kin(vehicle, "front")
    rack = np.linspace(-vehicle.steering.rack_travel_m, vehicle.steering.rack_travel_m, samples)
    zero = np.zeros(samples)
    left, right = corner_states(kin, zero, rack, "left"), corner_states(kin, zero, rack, "right")
    out: dict[str, np.ndarray] = {"rack_travel_mm": 1e3 * rack}
    for key in ("steer_deg", "toe_deg", "camber_deg", "scrub_radius_mm", "trail_mm"):
        _sided(out, key, left.q[key], right.q[key])
    design = corner_states(kin, np.zeros(1), np.zeros(1)).q["steer_deg"][0]  # the left wheel's static angle (toe)
    dl, dr = left.q["steer_deg"] - design, right.q["steer_deg"] + design
    turning_left = dl + dr > 0.0
    inner, outer = np.where(turning_left, dl, dr), np.where(turning_left, dr, dl)
    out["ackermann_pct"] = ackermann_pct(inner, outer, vehicle.front.track_m, vehicle.chassis.wheelbase_m)
    out["mean_steer_deg"] = 0.5 * (dl + dr)
    return out


# ---------------------------------------------------------------------------------------------
# The gradient table at design position
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Gradient:
    axle: str
    name: str
    unit: str
    left: float | None
    right: float | None
    definition: str

    def to_dict(self) -> dict[str, Any]:
        return {"axle": self.axle, "name": self.name, "unit": self.unit, "left": self.left, "right": self.right,
                "definition": self.definition}


def _f(x: Any) -> float | None:
    if x is None:
        return None
    v = float(np.asarray(x).ravel()[0])
    return v + 0.0 if math.isfinite(v) else None  # + 0.0: no negative zero


def _swing_arm(ic: np.ndarray, point: np.ndarray) -> float | None:
    """Length (mm) from a 2-D point to a homogeneous instant centre; None beyond 1 km (parallel arms: at infinity)."""
    u, v, w = ic
    if abs(w) * 1e6 <= math.hypot(u, v):
        return None
    return 1e3 * math.hypot(u / w - point[0], v / w - point[1])


def gradients(vehicle: Vehicle) -> list[Gradient]:
    """The K&C gradients of both axles at design position (per wheel; axle quantities give both sides the same)."""
    rows: list[Gradient] = []
    zero = np.zeros(1)
    for axle in ("front", "rear"):
        kin, a = _kin(vehicle, axle), vehicle.axles[axle]
        left, right, dl, dr = _both(kin, zero, zero, zero)

        def add(name: str, unit: str, lv: Any, rv: Any, definition: str) -> None:
            rows.append(Gradient(axle, name, unit, _f(lv), _f(rv), definition))

        def wheel(name: str, unit: str, key: str, definition: str) -> None:
            add(name, unit, left.q[key], right.q[key], definition)

        wheel("camber", "deg", "camber_deg", "static camber, negative top inboard")
        wheel("toe", "deg", "toe_deg", "static toe, + toe-in")
        add("bump steer", "deg/m", dl["toe_deg"], dr["toe_deg"], "d(toe)/d(wheel travel), + toe-in in bump")
        add("bump camber", "deg/m", dl["camber_deg"], dr["camber_deg"], "d(camber)/d(wheel travel)")
        h = 1e-3  # roll angle step (rad): opposite travel of +-track/2 tan(h)
        s = 0.5 * a.track_m * math.tan(h)
        lo_l, lo_r = corner_states(kin, _thetas(kin, np.array([s])), zero, "left"), corner_states(kin, _thetas(kin, np.array([-s])), zero, "right")
        hi_l, hi_r = corner_states(kin, _thetas(kin, np.array([-s])), zero, "left"), corner_states(kin, _thetas(kin, np.array([s])), zero, "right")
        step = 2.0 * h * DEG
        add("roll steer", "deg/deg", (hi_l.q["steer_deg"] - lo_l.q["steer_deg"]) / step, (hi_r.q["steer_deg"] - lo_r.q["steer_deg"]) / step,
            "d(road-wheel angle, + left)/d(roll, + right side down)")
        add("roll camber", "deg/deg", (hi_l.q["camber_deg"] - lo_l.q["camber_deg"]) / step - 1.0,
            (hi_r.q["camber_deg"] - lo_r.q["camber_deg"]) / step + 1.0, "d(camber to ground)/d(roll, + right side down)")
        wheel("caster", "deg", "caster_deg", "+ kingpin top rearward")
        wheel("kingpin inclination", "deg", "kpi_deg", "+ kingpin top inboard")
        wheel("scrub radius", "mm", "scrub_radius_mm", "+ kingpin meets the ground inboard of the contact patch")
        wheel("mechanical trail", "mm", "trail_mm", "+ kingpin meets the ground ahead of the contact patch")
        add("half-track change", "mm/m", dl["contact_y_mm"], dr["contact_y_mm"], "d(contact patch y, + outboard)/d(wheel travel)")
        add("wheel-centre x change", "mm/m", dl["wheel_centre_x_mm"], dr["wheel_centre_x_mm"], "d(wheel centre x, + forward)/d(wheel travel)")
        rc = roll_centre(left, right)[0]
        add("roll centre height", "mm", 1e3 * rc[1], 1e3 * rc[1], "axle: above the ground, from the front-view instant centres")
        swing = _swing_arm(left.fv_ic[0], left.wheel_centre[0, 1:])
        add("front-view swing arm", "mm", swing, swing, "wheel centre to front-view instant centre (null: at infinity)")
        swing = _swing_arm(left.sv_ic[0], left.wheel_centre[0, [0, 2]])
        add("side-view swing arm", "mm", swing, swing, "wheel centre to side-view instant centre (null: at infinity)")
        for key, value in anti_features(vehicle, axle, left).items():
            name, _, kind = key.removesuffix("_pct").rpartition("_")
            label = f"{name.replace('_', '-')} ({kind})"
            share = (vehicle.brakes.front_bias if axle == "front" else 1 - vehicle.brakes.front_bias) if kind == "braking" else _drive_share(vehicle, axle)
            add(label, "%", value, value, f"axle: {'brake' if kind == 'braking' else 'drive'} share {share:g}, CG height and wheelbase"
                if value is not None else "axle: not driven")
        ride = spring_terms(kin, zero, zero, 0.0)
        single = spring_terms(kin, zero, zero, 1.0)
        roll = spring_terms(kin, zero, zero, 2.0)
        add("motion ratio", "-", ride["motion_ratio"], ride["motion_ratio"], "-d(coil-over length)/d(wheel travel)")
        add("ride rate", "N/mm", 1e-3 * ride["wheel_rate_N_per_m"], 1e-3 * ride["wheel_rate_N_per_m"], "parallel travel, bar untwisted")
        add("single-wheel rate", "N/mm", 1e-3 * single["wheel_rate_N_per_m"], 1e-3 * single["wheel_rate_N_per_m"], "other wheel held")
        k_roll = float(roll["wheel_rate_N_per_m"][0]) * a.track_m**2 / 2.0 / DEG
        add("roll stiffness", "N m/deg", k_roll, k_roll, "axle, suspension only: roll wheel rate x track^2 / 2")
        if axle == "front":
            r = ACKERMANN_RACK_FRACTION * vehicle.steering.rack_travel_m
            r = r if kin.steer_gain() > 0 else -r  # a left turn
            cl, cr = corner_states(kin, zero, np.array([r]), "left"), corner_states(kin, zero, np.array([r]), "right")
            design = corner_states(kin, zero, zero).q["steer_deg"]
            di, do = cl.q["steer_deg"] - design, cr.q["steer_deg"] + design  # from straight ahead (static toe out)
            pct = ackermann_pct(di, do, a.track_m, vehicle.chassis.wheelbase_m)
            add("Ackermann", "%", pct, pct, f"axle: at rack travel {1e3 * r:+.1f} mm (left turn; inner {_f(di):.2f} deg, outer {_f(do):.2f} deg)")
            add("Ackermann road-wheel angle", "deg", di, do, "left (inner), right (outer), from straight ahead")
            gain = DEG * 1e-3 * kin.steer_gain()
            add("steering gain", "deg/mm", gain, gain, "road-wheel angle per rack travel at centre")
    return rows


# ---------------------------------------------------------------------------------------------
# Compliance on the rig
# ---------------------------------------------------------------------------------------------

COMPLIANCE_FORCE_N = 1000.0  # +- this force (and +- COMPLIANCE_TORQUE_NM) about zero
COMPLIANCE_TORQUE_NM = 100.0
RIG_SETTLE_STEPS = 150  # steps between re-applying the loads at the moved contact patches
RIG_SETTLE_PASSES = 8


def _rig_state(sim: Any) -> np.ndarray:
    """Per corner (4, 4): road-wheel angle (rad, + left), camber (rad, per wheel), wheel centre x and y (m), body frame."""
    d = sim.data
    rot = d.xmat[sim.chassis_id].reshape(3, 3)
    out = np.zeros((4, 4))
    for i, c in enumerate(CORNERS):
        wheel = sim.model.body(f"{c}_wheel").id
        s = rot.T @ (d.xmat[wheel].reshape(3, 3) @ sim.model.jnt_axis[sim.model.joint(f"{c}_wheel").id])
        side = 1.0 if c[1] == "l" else -1.0
        wc = rot.T @ (d.xpos[wheel] - d.xpos[sim.chassis_id])
        out[i] = [math.atan2(-s[0], s[1]), -side * math.asin(s[2]), wc[0], wc[1]]
    return out


def _rig_response(sim: Any, vehicle: Vehicle, force: np.ndarray, torque_z: float) -> np.ndarray:
    """The rig state with the static load plus ``force`` (body frame, N) and ``torque_z`` (N m) at every contact patch."""
    d = sim.data
    front, rear = vehicle.static_axle_loads_N()
    rot = d.xmat[sim.chassis_id].reshape(3, 3)
    for _ in range(RIG_SETTLE_PASSES):
        for i, c in enumerate(CORNERS):
            axle = vehicle.front if c[0] == "f" else vehicle.rear
            fz = (front if c[0] == "f" else rear) / 2.0
            upright, wheel = sim.model.body(f"{c}_upright").id, sim.model.body(f"{c}_wheel").id
            spin = d.xmat[wheel].reshape(3, 3) @ sim.model.jnt_axis[sim.model.joint(f"{c}_wheel").id]
            down = unit(np.array([0.0, 0.0, -1.0]) + spin[2] * spin)
            patch = d.xpos[wheel] + _contact_radius(axle) * down
            f = rot @ (force + np.array([0.0, 0.0, fz]))
            d.xfrc_applied[upright, 0:3] = f
            d.xfrc_applied[upright, 3:6] = np.cross(patch - d.xipos[upright], f) + rot @ np.array([0.0, 0.0, torque_z])
        sim.step(RIG_SETTLE_STEPS)
    return _rig_state(sim)


def compliance_gradients(vehicle: Vehicle, force_N: float = COMPLIANCE_FORCE_N, torque_Nm: float = COMPLIANCE_TORQUE_NM) -> list[Gradient]:
    """Compliance steer, camber and wheel-centre compliance of both axles on the rig (module docstring)."""
    from suspension_sim.simulator import Simulator

    sim = Simulator(vehicle)
    sim.data.qpos[2] += 0.5  # clear of the road: the rig's pads carry the wheels
    mujoco.mj_forward(sim.model, sim.data)
    sim.hold_chassis(True)
    cases = {"fy": (np.array([0.0, force_N, 0.0]), 0.0), "fx": (np.array([-force_N, 0.0, 0.0]), 0.0),
             "mz": (np.zeros(3), torque_Nm)}
    delta = {}
    for key, (f, t) in cases.items():
        plus = _rig_response(sim, vehicle, f, t)
        minus = _rig_response(sim, vehicle, -f, -t)
        delta[key] = (plus - minus) / 2.0
    kn, knm = 1e-3 * force_N, 1e-3 * torque_Nm
    rows: list[Gradient] = []
    for axle, (il, ir) in (("front", (0, 1)), ("rear", (2, 3))):
        def add(name: str, unit_: str, key: str, col: int, scale: float, definition: str) -> None:
            rows.append(Gradient(axle, name, unit_, _f(scale * delta[key][il, col]), _f(scale * delta[key][ir, col]), definition))

        add("lateral force compliance steer", "deg/kN", "fy", 0, DEG / kn, "d(road-wheel angle, + left)/d(F_y at the contact patch, + left)")
        add("lateral force compliance camber", "deg/kN", "fy", 1, DEG / kn, "d(camber, negative top inboard)/d(F_y, + left)")
        add("lateral compliance", "mm/kN", "fy", 3, 1e3 / kn, "d(wheel-centre y)/d(F_y, + left)")
        rows.append(Gradient(axle, "braking force compliance steer", "deg/kN", _f(-DEG / kn * delta["fx"][il, 0]), _f(DEG / kn * delta["fx"][ir, 0]),
                             "d(toe, + in)/d(braking force at the contact patch)"))  # toe: - steer on the left, + on the right
        add("longitudinal compliance", "mm/kN", "fx", 2, -1e3 / kn, "d(wheel-centre recession, + rearward)/d(braking force at the contact patch)")
        add("aligning torque compliance steer", "deg/kN m", "mz", 0, DEG / knm, "d(road-wheel angle, + left)/d(M_z, + about +Z), steering wheel held")
    return rows


# ---------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------

_LABELS = {"camber_deg": "camber (deg)", "toe_deg": "toe, + in (deg)", "steer_deg": "road-wheel angle, + left (deg)",
           "caster_deg": "caster (deg)", "kpi_deg": "kingpin inclination (deg)", "scrub_radius_mm": "scrub radius (mm)",
           "trail_mm": "mechanical trail (mm)", "half_track_change_mm": "half-track change, + out (mm)",
           "wheel_centre_x_change_mm": "wheel-centre x change, + fwd (mm)", "bump_steer_deg_per_m": "bump steer (deg/m)",
           "bump_camber_deg_per_m": "bump camber (deg/m)", "roll_centre_height_mm": "roll-centre height (mm)",
           "roll_centre_lateral_mm": "roll-centre y, + left (mm)", "motion_ratio": "motion ratio (-)",
           "ride_rate_N_per_mm": "ride rate (N/mm)", "roll_wheel_rate_N_per_mm": "wheel rate in roll (N/mm)",
           "anti_dive_braking_pct": "anti-dive, braking (%)", "anti_lift_drive_pct": "anti-lift, drive (%)",
           "anti_lift_braking_pct": "anti-lift, braking (%)", "anti_squat_drive_pct": "anti-squat, drive (%)",
           "wheel_travel_mm": "wheel travel, + bump (mm)", "camber_to_ground_deg": "camber to ground (deg)",
           "ackermann_pct": "Ackermann (%)", "mean_steer_deg": "mean road-wheel angle (deg)"}
_X_LABELS = {"wheel_travel_mm": "wheel travel, + bump (mm)", "roll_angle_deg": "roll angle, + right side down (deg)",
             "rack_travel_mm": "rack travel, + left (mm)"}


def _panels(table: dict[str, np.ndarray]) -> list[tuple[str, dict[str, np.ndarray]]]:
    """(quantity, {side or "axle": values}) in table order, sides merged into one panel."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for key in list(table)[1:]:
        side, _, rest = key.partition("_")
        if side in SIDES:
            out.setdefault(rest, {})[side] = table[key]
        else:
            out.setdefault(key, {})["axle"] = table[key]
    return list(out.items())


def plot_sheet(table: dict[str, np.ndarray], title: str) -> Figure:
    """A multi-panel sheet: one panel per quantity, left and right wheels, the design position marked."""
    x_key = next(iter(table))
    x = table[x_key]
    design = int(np.argmin(np.abs(x)))
    panels = _panels(table)
    cols = 4
    rows = -(-len(panels) // cols)
    fig = Figure(figsize=(4.0 * cols, 2.9 * rows + 0.6), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    styles = {"left": ("tab:blue", "-", "left"), "right": ("tab:red", "--", "right"), "axle": ("black", "-", "axle")}
    for ax, (key, series) in zip(axes.flat, panels):
        for side, y in series.items():
            color, ls, label = styles[side]
            ax.plot(x, y, color=color, ls=ls, lw=1.4, label=label)
            if np.isfinite(y[design]):
                ax.plot(x[design], y[design], "o", color=color, ms=5, mfc="white", zorder=3)
        ax.axvline(x[design], color="0.6", lw=0.8, ls=":")
        ax.set_xlabel(_X_LABELS.get(x_key, x_key), fontsize=8)
        ax.set_ylabel(_LABELS.get(key, key), fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
        if len(series) > 1:
            ax.legend(fontsize=7, loc="best")
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(f"{title}   (o: design position)", fontsize=11)
    return fig


def _csv_text(table: dict[str, np.ndarray]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    keys = list(table)
    writer.writerow(keys)
    for row in np.column_stack([table[k] for k in keys]):
        writer.writerow([f"{v:.6g}" if np.isfinite(v) else "" for v in row])
    return buf.getvalue()


def gradient_table(vehicle: Vehicle) -> dict[str, Any]:
    """The gradient table as a JSON-ready object (``suspension-sim kc --json``): the kinematic gradients, then the
    compliance ones from the rig (:func:`compliance_gradients`)."""
    rows = gradients(vehicle) + compliance_gradients(vehicle)
    return {"vehicle": vehicle.name, "gradients": [g.to_dict() for g in rows],
            "conventions": "ISO 8855 axes; per wheel, left and right; see suspension_sim/kc.py for every definition"}


def sweeps(vehicle: Vehicle, samples: int = SAMPLES) -> dict[str, tuple[str, dict[str, np.ndarray]]]:
    """Every sweep of the report: file stem -> (title, table)."""
    out = {}
    for axle in ("front", "rear"):
        out[f"{axle}_parallel_travel"] = (f"{vehicle.name}: {axle} axle, parallel wheel travel", parallel_travel(vehicle, axle, samples))
        out[f"{axle}_roll_travel"] = (f"{vehicle.name}: {axle} axle, opposite wheel travel (roll)", roll_travel(vehicle, axle, samples))
    out["front_rack_travel"] = (f"{vehicle.name}: front axle, rack travel", rack_travel(vehicle, samples))
    return out


def write_report(vehicle: Vehicle, out_dir: str | Path, table: dict[str, Any] | None = None) -> list[Path]:
    """Write ``<sweep>.{csv,png}`` for each of :func:`sweeps` and ``gradients.{json,csv}`` to ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for stem, (title, data) in sweeps(vehicle).items():
        paths.append(atomic_write_text(out / f"{stem}.csv", _csv_text(data)))
        fig = plot_sheet(data, title)
        paths.append(atomic_write(out / f"{stem}.png", lambda tmp, fig=fig: fig.savefig(tmp, dpi=100, format="png")))
    table = table or gradient_table(vehicle)
    paths.append(atomic_write_text(out / "gradients.json", json.dumps(table, indent=2) + "\n"))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["axle", "name", "unit", "left", "right", "definition"])
    for g in table["gradients"]:
        writer.writerow([g["axle"], g["name"], g["unit"], "" if g["left"] is None else f"{g['left']:.6g}",
                         "" if g["right"] is None else f"{g['right']:.6g}", g["definition"]])
    paths.append(atomic_write_text(out / "gradients.csv", buf.getvalue()))
    return paths
