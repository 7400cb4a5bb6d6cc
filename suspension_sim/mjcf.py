"""MJCF generator: one vehicle schema in, ``vehicle.xml`` and ``scene.xml`` out (Menagerie style).

Every corner is a real linkage: lower and upper arms on hinges, the upright on a ball joint on the
lower arm, the tie rod (rack-mounted in front, chassis-mounted toe link at the rear) and, for a
pushrod/rocker corner, the pushrod and the rocker as bodies of their own. The loops close with
site-based ``<equality connect>``. The coil-over is a spatial tendon; in ``vehicle.xml`` it carries
the linear spring and a linear damper so that ``scene.xml`` stands in the plain MuJoCo viewer on
wheel-floor contacts. The :class:`~suspension_sim.simulator.Simulator` turns both off and applies
the nonlinear coil-over force (spring, bump stop, damper table) through the ``<c>_coilover``
actuator and the tire forces as external forces, with contacts disabled.

An axle with a ``compliance`` table (:mod:`suspension_sim.elasto`) gets rubber bushings: three slide joints
with stiffness, damping and armature (default classes ``<axle>_bushing_radial`` / ``_axial``) before each
arm's hinge, which takes the torsional rate; and a top-mount body on a slide (class ``<axle>_top_mount``)
that carries the coil-over's upper site. Without one the model is the rigid linkage, byte for byte.

All bodies have identity orientation at the design pose, so every joint axis is written in the
vehicle frame. Right-corner hinge axes are ``-M a`` for the left axis ``a`` (M mirrors y), so the
two sides of a symmetric manoeuvre have equal joint angles; wheel spin is about +Y on both sides.

Where a vehicle's model lives (:func:`model_dir`): a family vehicle unchanged since its file uses the
committed ``suspension_sim/models/mjcf/<name>/``; any other vehicle (a user's file, an edited copy)
gets its model generated on first use into the cache,
``$XDG_CACHE_HOME/wheel_load_lab/mjcf/<name>-<hash>/`` (``~/.cache`` without XDG_CACHE_HOME), the hash
covering the vehicle's parameters and this generator's code, written atomically.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from suspension_sim import elasto, fileio, kinematics
from suspension_sim.elasto import TOP_MOUNT_MASS_KG
from suspension_sim.kinematics import CornerKinematics, design_spin_axis, unit
from suspension_sim.paths import MJCF_DIR, VEHICLES_DIR
from suspension_sim.vehicle import LINK_MASS_SHARE, Axle, Vehicle, VehicleFileError, load_vehicle

CORNERS = ("fl", "fr", "rl", "rr")
TIMESTEP_S = 0.001
EQ_SOLREF = "0.002 1"  # time constant 2 x timestep: the stiffest MuJoCo accepts
EQ_SOLIMP = "0.999 0.9999 0.0001"
LINK_RADIUS_M = 0.008
# LINK_MASS_SHARE (vehicle.py, where the schema's wheel check reads it): the share of a corner's
# unsprung mass on each link body; the upright takes the rest.
RACK_MASS_KG = 1.5
ROCKER_MASS_KG = 0.4
ARM_DAMPING_NM_S_PER_RAD = 0.05  # the "arm" class hinge damping
# Armature of a bushing slide: k / (2 pi f)^2 puts its mode at f or below. A small link on a stiff bushing alone
# is unstable at the 1 ms step, and a light arm on its bushings is a soft anchor for the loop's connect (its
# violation grows as the effective mass falls): at 60 Hz it is as closed as the rigid linkage's under impulsive
# steering. It weighs on the bushing deflection only, far above the body and wheel-hop modes.
BUSHING_MODE_HZ = 60.0
FRONT_VIEW_COLOR = {"chassis": "0.75 0.12 0.12 0.6", "link": "0.7 0.7 0.72 1", "upright": "0.35 0.35 0.4 1",
                    "wheel": "0.08 0.08 0.08 1", "spring": "0.9 0.6 0.1 1"}


@dataclass(frozen=True)
class CornerInfo:
    """Where a corner sits: its axle, side sign and the axle frame's origin in the vehicle frame."""

    name: str
    axle_name: str
    axle: Axle
    side: float  # +1 left, -1 right
    axle_x: float  # x of the axle frame origin in the vehicle frame

    def point(self, p: np.ndarray) -> np.ndarray:
        """Left-corner hardpoint (axle frame) -> this corner's point (vehicle frame)."""
        return np.array([p[0] + self.axle_x, self.side * p[1], p[2]])

    def axis(self, a: np.ndarray) -> np.ndarray:
        """Left-corner rotation axis -> this corner's axis (pseudo-vector mirror for the right)."""
        return a.copy() if self.side > 0 else np.array([-a[0], a[1], -a[2]])


def top_mount_armature_kg(axle: Axle) -> float:
    """Armature of the top-mount slide: the coil-over damper force is explicit in the step, so the mount's
    inertia must keep ``c dt / m`` at 0.5 or below for the damper table's steepest slope ``c``."""
    d = axle.damper
    slopes = [float(np.max(np.diff(f) / np.diff(v))) for v, f in ((d.bump_velocity_m_per_s, d.bump_force_N), (d.rebound_velocity_m_per_s, d.rebound_force_N))]
    return max(0.0, 2.0 * max(slopes) * TIMESTEP_S - TOP_MOUNT_MASS_KG)


def corner_infos(v: Vehicle) -> list[CornerInfo]:
    out = []
    for name in CORNERS:
        axle_name = "front" if name[0] == "f" else "rear"
        out.append(CornerInfo(name, axle_name, v.axles[axle_name], 1.0 if name[1] == "l" else -1.0,
                              0.0 if axle_name == "front" else -v.chassis.wheelbase_m))
    return out


def _fmt(values: np.ndarray | list[float] | float) -> str:
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    return " ".join(f"{0.0 if abs(x) < 5e-13 else x:.6g}" for x in arr)


def wheel_inertia(inertia: tuple[float, float, float], spin: np.ndarray) -> np.ndarray:
    """The schema's wheel inertia ``(Ixx, Iyy, Izz)`` rotated into the wheel body's frame (3 x 3).

    The schema gives it in the wheel's own frame: y along the spin axis (Iyy the spin inertia), x
    horizontal and z in the wheel plane (the diametral inertias). The wheel body keeps the vehicle
    axes, so with camber and toe its spin axis is not a body axis; written about the body axes the
    wheel would be dynamically unbalanced and shake the corner once per revolution.
    """
    y = spin / np.linalg.norm(spin)
    x = np.cross(y, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    rot = np.column_stack([x, y, z])
    return rot @ np.diag(inertia) @ rot.T


def _full(inertia: np.ndarray) -> str:
    """MJCF ``fullinertia`` (Ixx Iyy Izz Ixy Ixz Iyz) of a symmetric 3 x 3 tensor."""
    i = inertia
    return _fmt([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def _rod_inertia(mass: float, a: np.ndarray, b: np.ndarray) -> dict[str, str]:
    """Inertial attributes of a thin rod of ``mass`` from a to b (body frame)."""
    d = b - a
    length = float(np.linalg.norm(d))
    u = d / length
    i_perp = mass * (length**2 / 12.0 + LINK_RADIUS_M**2 / 4.0)
    i_ax = mass * LINK_RADIUS_M**2 / 2.0
    inertia = i_perp * (np.eye(3) - np.outer(u, u)) + i_ax * np.outer(u, u)
    return {"pos": _fmt((a + b) / 2.0), "mass": _fmt(mass), "fullinertia": _full(inertia)}


def _sub(parent: ET.Element, tag: str, **attrs: str) -> ET.Element:
    return ET.SubElement(parent, tag, {k: v for k, v in attrs.items() if v is not None})


class _Builder:
    def __init__(self, v: Vehicle) -> None:
        self.v = v
        self.corners = corner_infos(v)
        self.chassis_pos = np.array([-v.chassis.cg_behind_front_axle_m, 0.0, v.chassis.cg_height_m])
        self.root = ET.Element("mujoco", model=v.name)
        self.tendons: list[ET.Element] = []

    def rel(self, world: np.ndarray, parent_world: np.ndarray) -> str:
        return _fmt(world - parent_world)

    def build(self) -> ET.Element:
        v, root = self.v, self.root
        _sub(root, "compiler", angle="radian", autolimits="true")
        _sub(root, "option", timestep=_fmt(TIMESTEP_S), integrator="implicitfast", gravity="0 0 -9.81")
        self._defaults()
        world = _sub(root, "worldbody")
        chassis = _sub(world, "body", name="chassis", pos=_fmt(self.chassis_pos), childclass=v.name)
        _sub(chassis, "freejoint", name="chassis_free")
        self._chassis_inertial(chassis)
        c = v.chassis
        _sub(chassis, "geom", name="body", type="box", **{"class": "chassis"},
             pos=_fmt([c.cg_behind_front_axle_m - c.wheelbase_m / 2.0, 0.0, 0.0]),
             size=_fmt([c.body_length_m / 2.0, 0.35 * c.body_width_m, 0.25 * c.cg_height_m]))
        _sub(chassis, "site", name="imu", pos="0 0 0", size="0.02", rgba="0 1 0 1")
        self.tendon_root = ET.Element("tendon")
        self.equality = ET.Element("equality")
        self.actuators = ET.Element("actuator")
        self.sensors = ET.Element("sensor")
        rack = self._rack(chassis)
        for corner in self.corners:
            self._corner(chassis, rack, corner)
        _sub(self.equality, "weld", name="chassis_hold", **{"class": v.name}, body1="chassis", active="false")
        for corner in self.corners:
            self._drive(corner)
        # The rack position is imposed (a rigid steering column): the Simulator sets polycoef[0].
        _sub(self.equality, "joint", name="steer", **{"class": v.name}, joint1="rack", polycoef="0 0 0 0 0")
        self._chassis_sensors()
        for el in (self.tendon_root, self.equality, self.actuators, self.sensors):
            root.append(el)
        return root

    def _defaults(self) -> None:
        top = _sub(_sub(self.root, "default"), "default", **{"class": self.v.name})
        _sub(top, "joint", damping="0", armature="0")
        _sub(top, "geom", contype="0", conaffinity="0", group="2")
        _sub(top, "site", group="4", size="0.006")
        _sub(top, "equality", solref=EQ_SOLREF, solimp=EQ_SOLIMP)
        link = _sub(top, "default", **{"class": "link"})
        _sub(link, "geom", type="capsule", size=_fmt(LINK_RADIUS_M), rgba=FRONT_VIEW_COLOR["link"])
        ball = _sub(top, "default", **{"class": "ball"})
        _sub(ball, "joint", type="ball", damping="0.001", armature="1e-5")
        hinge = _sub(top, "default", **{"class": "arm"})
        _sub(hinge, "joint", type="hinge", damping=_fmt(ARM_DAMPING_NM_S_PER_RAD), armature="1e-4")
        rocker = _sub(top, "default", **{"class": "rocker"})
        _sub(rocker, "joint", type="hinge", damping="0.05", armature="0.002")
        wheel = _sub(top, "default", **{"class": "wheel"})
        _sub(wheel, "geom", type="cylinder", contype="1", conaffinity="1", rgba=FRONT_VIEW_COLOR["wheel"], friction="1.0 0.005 0.0001")
        _sub(wheel, "joint", type="hinge", damping="0", armature="0", solreffriction=EQ_SOLREF, solimpfriction=EQ_SOLIMP)
        upright = _sub(top, "default", **{"class": "upright"})
        _sub(upright, "geom", type="capsule", size="0.018", rgba=FRONT_VIEW_COLOR["upright"])
        chassis = _sub(top, "default", **{"class": "chassis"})
        _sub(chassis, "geom", rgba=FRONT_VIEW_COLOR["chassis"])
        spring = _sub(top, "default", **{"class": "coilover"})
        _sub(spring, "tendon", width="0.012", rgba=FRONT_VIEW_COLOR["spring"])
        for axle_name, axle in self.v.axles.items():
            cc = axle.compliance
            if cc is None:
                continue
            for kind, k, c in (("radial", cc.bushing_radial_N_per_m, cc.bushing_radial_damping_N_s_per_m),
                               ("axial", cc.bushing_axial_N_per_m, cc.bushing_axial_damping_N_s_per_m)):
                bushing = _sub(top, "default", **{"class": f"{axle_name}_bushing_{kind}"})
                _sub(bushing, "joint", type="slide", stiffness=_fmt(2.0 * k), damping=_fmt(2.0 * c), armature=_fmt(2.0 * k / (2.0 * np.pi * BUSHING_MODE_HZ) ** 2))
            mount = _sub(top, "default", **{"class": f"{axle_name}_top_mount"})
            _sub(mount, "joint", type="slide", stiffness=_fmt(cc.top_mount_axial_N_per_m), damping=_fmt(cc.top_mount_damping_N_s_per_m),
                 armature=_fmt(top_mount_armature_kg(axle)))

    def _chassis_inertial(self, chassis: ET.Element) -> None:
        """Chassis body mass such that chassis + rack + rockers have the schema's sprung CG."""
        c = self.v.chassis
        extra = []  # (mass, world position) of sprung parts that are bodies of their own
        hp_front = self.v.front.hardpoints
        extra.append((RACK_MASS_KG, np.array([0.0, 0.0, hp_front.tie_rod_inner[2]])))
        for corner in self.corners:
            if corner.axle.suspension == "pushrod_rocker":
                extra.append((ROCKER_MASS_KG, corner.point(corner.axle.hardpoints.array("rocker_pivot"))))
            if corner.axle.compliance is not None:
                extra.append((TOP_MOUNT_MASS_KG, corner.point(corner.axle.hardpoints.array("coilover_chassis"))))
        m_extra = sum(m for m, _ in extra)
        mass = c.sprung_mass_kg - m_extra
        cg = self.chassis_pos + np.array([0.0, c.cg_left_of_centre_m, 0.0])
        moment = c.sprung_mass_kg * cg - sum(m * p for m, p in extra)
        com = moment / mass - self.chassis_pos
        _sub(chassis, "inertial", pos=_fmt(com), mass=_fmt(mass), diaginertia=_fmt(c.inertia_kg_m2))

    def _rack(self, chassis: ET.Element) -> ET.Element:
        hp = self.v.front.hardpoints
        world = np.array([0.0, 0.0, hp.tie_rod_inner[2]])
        self.rack_world = world
        rack = _sub(chassis, "body", name="rack", pos=self.rel(world, self.chassis_pos))
        _sub(rack, "joint", name="rack", type="slide", axis="0 1 0", damping="20", armature="0.5",
             range=_fmt([-self.v.steering.rack_travel_m, self.v.steering.rack_travel_m]))
        half = abs(hp.tie_rod_inner[1])
        _sub(rack, "inertial", pos="0 0 0", mass=_fmt(RACK_MASS_KG), diaginertia=_fmt([0.05, 1e-4, 0.05]))
        _sub(rack, "geom", name="rack", **{"class": "link"}, fromto=_fmt([0, -half, 0, 0, half, 0]), size="0.012")
        return rack

    def _corner(self, chassis: ET.Element, rack: ET.Element, c: CornerInfo) -> None:
        a, hp, n = c.axle, c.axle.hardpoints, c.name
        P = {k: c.point(hp.array(k)) for k in hp.__dataclass_fields__ if getattr(hp, k) is not None}
        m_u = a.unsprung_mass_kg
        pushrod = a.suspension == "pushrod_rocker"
        kin = CornerKinematics(a)
        # Lower arm (hinge on the chassis) carrying the upright and wheel.
        lower = _sub(chassis, "body", name=f"{n}_lower_arm", pos=self.rel(P["lca_front"], self.chassis_pos))
        self._bushings(lower, f"{n}_lower_arm", c, kin.lower_axis)
        _sub(lower, "joint", name=f"{n}_lower_arm", **{"class": "arm"}, axis=_fmt(c.axis(kin.lower_axis)),
             range=_fmt(self._arm_range(kin, a)), **self._torsion(a))
        o = P["lca_front"]
        _sub(lower, "inertial", **self._arm_inertial(m_u * LINK_MASS_SHARE["lower_arm"], P["lca_front"], P["lca_rear"], P["lca_outer"], o))
        for end in ("lca_front", "lca_rear"):
            _sub(lower, "geom", name=f"{n}_{end}_link", **{"class": "link"}, fromto=_fmt(np.concatenate([P[end] - o, P["lca_outer"] - o])))
        if not pushrod:
            _sub(lower, "site", name=f"{n}_coilover_arm", pos=self.rel(P["coilover_arm"], o))
        upright = _sub(lower, "body", name=f"{n}_upright", pos=self.rel(P["lca_outer"], o))
        _sub(upright, "joint", name=f"{n}_lower_ball", **{"class": "ball"})
        uo = P["lca_outer"]
        m_links = m_u * sum(LINK_MASS_SHARE[k] for k in ("lower_arm", "upper_arm", "tie_rod")) + (m_u * LINK_MASS_SHARE["pushrod"] if pushrod else 0.0)
        m_upright = m_u - m_links - m_u * LINK_MASS_SHARE["wheel"]
        spin = c.axis(design_spin_axis(a))
        wc = P["wheel_center"]
        knuckle = wc - 0.06 * spin * c.side
        _sub(upright, "inertial", pos=self.rel(knuckle, uo), mass=_fmt(m_upright), diaginertia=_fmt(np.full(3, m_upright * 0.01)))
        _sub(upright, "geom", name=f"{n}_upright", **{"class": "upright"}, fromto=_fmt(np.concatenate([np.zeros(3), P["uca_outer"] - uo])))
        _sub(upright, "geom", name=f"{n}_steer_arm", **{"class": "link"}, fromto=_fmt(np.concatenate([knuckle - uo, P["tie_rod_outer"] - uo])))
        _sub(upright, "site", name=f"{n}_upper_ball", pos=self.rel(P["uca_outer"], uo))
        _sub(upright, "site", name=f"{n}_tie_rod_ball", pos=self.rel(P["tie_rod_outer"], uo))
        _sub(upright, "site", name=f"{n}_knuckle_imu", pos=self.rel(knuckle, uo), size="0.015", rgba="0 1 0 1")
        wheel = _sub(upright, "body", name=f"{n}_wheel", pos=self.rel(wc, uo))
        _sub(wheel, "joint", name=f"{n}_wheel", **{"class": "wheel"}, axis=_fmt(spin))
        m_w = m_u * LINK_MASS_SHARE["wheel"]
        _sub(wheel, "inertial", pos="0 0 0", mass=_fmt(m_w), fullinertia=_full(wheel_inertia(a.unsprung_inertia_kg_m2, spin)))
        _sub(wheel, "geom", name=f"{n}_tire", **{"class": "wheel"}, zaxis=_fmt(spin),
             size=_fmt([a.tire.unloaded_radius_m, a.tire.width_m / 2.0]))
        _sub(wheel, "site", name=f"{n}_wheel_center", pos="0 0 0")
        if pushrod and a.pushrod_mount == "lower_arm":
            self._pushrod(lower, o, P, c, m_u)
        elif pushrod:
            self._pushrod(upright, uo, P, c, m_u)
        # Upper arm.
        upper = _sub(chassis, "body", name=f"{n}_upper_arm", pos=self.rel(P["uca_front"], self.chassis_pos))
        self._bushings(upper, f"{n}_upper_arm", c, kin.upper_axis)
        _sub(upper, "joint", name=f"{n}_upper_arm", **{"class": "arm"}, axis=_fmt(c.axis(kin.upper_axis)), **self._torsion(a))
        uf = P["uca_front"]
        _sub(upper, "inertial", **self._arm_inertial(m_u * LINK_MASS_SHARE["upper_arm"], P["uca_front"], P["uca_rear"], P["uca_outer"], uf))
        for end in ("uca_front", "uca_rear"):
            _sub(upper, "geom", name=f"{n}_{end}_link", **{"class": "link"}, fromto=_fmt(np.concatenate([P[end] - uf, P["uca_outer"] - uf])))
        _sub(upper, "site", name=f"{n}_upper_arm_ball", pos=self.rel(P["uca_outer"], uf))
        self._connect(f"{n}_upper_ball", f"{n}_upper_arm_ball", f"{n}_upper_ball")
        # Tie rod from the rack (front) or the chassis (rear toe link).
        steered = c.axle_name == "front"
        parent, parent_world = (rack, self.rack_world) if steered else (chassis, self.chassis_pos)
        tri, tro = P["tie_rod_inner"], P["tie_rod_outer"]
        tie = _sub(parent, "body", name=f"{n}_tie_rod", pos=self.rel(tri, parent_world))
        _sub(tie, "joint", name=f"{n}_tie_rod_inner", **{"class": "ball"})
        _sub(tie, "inertial", **_rod_inertia(m_u * LINK_MASS_SHARE["tie_rod"], np.zeros(3), tro - tri))
        _sub(tie, "geom", name=f"{n}_tie_rod", **{"class": "link"}, fromto=_fmt(np.concatenate([np.zeros(3), tro - tri])))
        _sub(tie, "site", name=f"{n}_tie_rod_outer", pos=self.rel(tro, tri))
        self._connect(f"{n}_tie_rod", f"{n}_tie_rod_outer", f"{n}_tie_rod_ball")
        # Rocker and coil-over.
        if pushrod:
            rp = P["rocker_pivot"]
            rocker = _sub(chassis, "body", name=f"{n}_rocker", pos=self.rel(rp, self.chassis_pos))
            _sub(rocker, "joint", name=f"{n}_rocker", **{"class": "rocker"}, axis=_fmt(c.axis(kin.rocker_axis)), range="-0.6 0.6")
            _sub(rocker, "inertial", pos="0 0 0", mass=_fmt(ROCKER_MASS_KG), diaginertia="2e-4 2e-4 2e-4")
            for end in ("pushrod_inner", "coilover_arm"):
                _sub(rocker, "geom", name=f"{n}_rocker_{end}", **{"class": "link"}, fromto=_fmt(np.concatenate([np.zeros(3), P[end] - rp])), size="0.012")
            _sub(rocker, "site", name=f"{n}_rocker_pushrod", pos=self.rel(P["pushrod_inner"], rp))
            _sub(rocker, "site", name=f"{n}_coilover_arm", pos=self.rel(P["coilover_arm"], rp))
            self._connect(f"{n}_pushrod", f"{n}_pushrod_end", f"{n}_rocker_pushrod")
        if a.compliance is None:
            _sub(chassis, "site", name=f"{n}_coilover_chassis", pos=self.rel(P["coilover_chassis"], self.chassis_pos))
        else:
            self._top_mount(chassis, c, P)
        sprung_imu = c.point(np.array([hp.wheel_center[0], hp.lca_front[1], hp.uca_front[2]]))
        _sub(chassis, "site", name=f"{n}_sprung_imu", pos=self.rel(sprung_imu, self.chassis_pos), size="0.015", rgba="0 1 0 1")
        self._coilover(c, kin)
        self._corner_sensors(c, pushrod)

    def _bushings(self, arm: ET.Element, name: str, c: CornerInfo, axis: np.ndarray) -> None:
        """Slide joints of an arm's pivot bushings (:mod:`suspension_sim.elasto`): along the pivot axis and across it."""
        if c.axle.compliance is None:
            return
        across = unit(np.cross(axis, [0.0, 0.0, 1.0]))
        for suffix, kind, u in (("axial", "axial", axis), ("radial_h", "radial", across), ("radial_v", "radial", np.cross(across, axis))):
            mirrored = np.array([u[0], c.side * u[1], u[2]])  # a translation mirrors as a polar vector
            _sub(arm, "joint", name=f"{name}_bushing_{suffix}", **{"class": f"{c.axle_name}_bushing_{kind}"}, axis=_fmt(mirrored))

    def _torsion(self, a: Axle) -> dict[str, str]:
        """Hinge attributes of the bushings' torsional rate and damping (two bushings per arm), none when rigid."""
        cc = a.compliance
        if cc is None:
            return {}
        return {"stiffness": _fmt(2.0 * cc.bushing_torsional_Nm_per_rad), "damping": _fmt(ARM_DAMPING_NM_S_PER_RAD + 2.0 * cc.bushing_torsional_damping_Nm_s_per_rad)}

    def _top_mount(self, chassis: ET.Element, c: CornerInfo, P: dict[str, np.ndarray]) -> None:
        """The top mount: a slide along the coil-over carrying its upper end, preloaded to the design spring force."""
        n, a = c.name, c.axle
        u = unit(P["coilover_chassis"] - P["coilover_arm"])  # up the strut, toward the body
        mount = _sub(chassis, "body", name=f"{n}_top_mount", pos=self.rel(P["coilover_chassis"], self.chassis_pos))
        _sub(mount, "joint", name=f"{n}_top_mount", **{"class": f"{c.axle_name}_top_mount"}, axis=_fmt(u),
             springref=_fmt(elasto.top_mount_spring_reference_m(a)))
        _sub(mount, "inertial", pos="0 0 0", mass=_fmt(TOP_MOUNT_MASS_KG), diaginertia=_fmt(np.full(3, 1e-3)))
        _sub(mount, "site", name=f"{n}_coilover_chassis", pos="0 0 0")

    def _pushrod(self, parent: ET.Element, parent_world: np.ndarray, P: dict[str, np.ndarray], c: CornerInfo, m_u: float) -> None:
        n = c.name
        po, pi = P["pushrod_outer"], P["pushrod_inner"]
        body = _sub(parent, "body", name=f"{n}_pushrod", pos=self.rel(po, parent_world))
        _sub(body, "joint", name=f"{n}_pushrod_outer", **{"class": "ball"})
        _sub(body, "inertial", **_rod_inertia(m_u * LINK_MASS_SHARE["pushrod"], np.zeros(3), pi - po))
        _sub(body, "geom", name=f"{n}_pushrod", **{"class": "link"}, fromto=_fmt(np.concatenate([np.zeros(3), pi - po])), size="0.01")
        _sub(body, "site", name=f"{n}_pushrod_load_cell", pos="0 0 0", zaxis=_fmt(pi - po))
        _sub(body, "site", name=f"{n}_pushrod_end", pos=self.rel(pi, po))

    def _arm_inertial(self, mass: float, front: np.ndarray, rear: np.ndarray, outer: np.ndarray, origin: np.ndarray) -> dict[str, str]:
        """A wishbone as two rods of half the mass each, about the body origin."""
        com = ((front + outer) / 2.0 + (rear + outer) / 2.0) / 2.0 - origin
        inertia = np.zeros((3, 3))
        for a in (front, rear):
            d = outer - a
            length = float(np.linalg.norm(d))
            u = d / length
            m = mass / 2.0
            mid = (a + outer) / 2.0 - origin - com
            inertia += m * length**2 / 12.0 * (np.eye(3) - np.outer(u, u)) + m * (mid @ mid * np.eye(3) - np.outer(mid, mid))
        inertia += mass * LINK_RADIUS_M**2 * np.eye(3)
        return {"pos": _fmt(com), "mass": _fmt(mass), "fullinertia": _full(inertia)}

    def _arm_range(self, kin: CornerKinematics, a: Axle) -> list[float]:
        """Lower-arm joint limits: 1.5 x the wheel travel each way (the bump stop acts first)."""
        return [kin.theta_for_travel(-1.5 * a.wheel_travel_rebound_m), kin.theta_for_travel(1.5 * a.wheel_travel_bump_m)]

    def _connect(self, name: str, site1: str, site2: str) -> None:
        _sub(self.equality, "connect", name=name, **{"class": self.v.name}, site1=site1, site2=site2)

    def _coilover(self, c: CornerInfo, kin: CornerKinematics) -> None:
        a, n = c.axle, c.name
        d = a.damper
        linear_damping = d.bump_force_N[1] / d.bump_velocity_m_per_s[1]
        tendon = _sub(self.tendon_root, "spatial", name=f"{n}_coilover", **{"class": "coilover"},
                      stiffness=_fmt(a.spring_rate_N_per_m), springlength=_fmt(a.spring_free_length_m), damping=_fmt(linear_damping))
        _sub(tendon, "site", site=f"{n}_coilover_chassis")
        _sub(tendon, "site", site=f"{n}_coilover_arm")
        _sub(self.actuators, "general", name=f"{n}_coilover", tendon=f"{n}_coilover", gainprm="1", ctrllimited="false")

    def _drive(self, c: CornerInfo) -> None:
        driven = self.v.drivetrain.driven_axle in ("all", c.axle_name)
        if driven:
            n_driven = 4 if self.v.drivetrain.driven_axle == "all" else 2
            limit = self.v.drivetrain.max_drive_torque_Nm / n_driven
            _sub(self.actuators, "motor", name=f"{c.name}_drive", joint=f"{c.name}_wheel", gear="1", ctrlrange=_fmt([-limit, limit]))

    def _corner_sensors(self, c: CornerInfo, pushrod: bool) -> None:
        n, s = c.name, self.sensors
        _sub(s, "accelerometer", name=f"{n}_sprung_acc", site=f"{n}_sprung_imu")
        _sub(s, "accelerometer", name=f"{n}_unsprung_acc", site=f"{n}_knuckle_imu")
        _sub(s, "gyro", name=f"{n}_unsprung_gyro", site=f"{n}_knuckle_imu")
        _sub(s, "tendonpos", name=f"{n}_damper_length", tendon=f"{n}_coilover")
        _sub(s, "tendonvel", name=f"{n}_damper_velocity", tendon=f"{n}_coilover")
        _sub(s, "actuatorfrc", name=f"{n}_coilover_force", actuator=f"{n}_coilover")
        if pushrod:
            _sub(s, "force", name=f"{n}_pushrod_force", site=f"{n}_pushrod_load_cell")
        if c.axle.compliance is not None:  # the top mount's deflection and its rate: the load cell's force (channels)
            _sub(s, "jointpos", name=f"{n}_top_mount_pos", joint=f"{n}_top_mount")
            _sub(s, "jointvel", name=f"{n}_top_mount_vel", joint=f"{n}_top_mount")
        _sub(s, "jointvel", name=f"{n}_wheel_speed", joint=f"{n}_wheel")
        _sub(s, "jointpos", name=f"{n}_lower_arm_angle", joint=f"{n}_lower_arm")
        _sub(s, "framepos", name=f"{n}_wheel_pos", objtype="site", objname=f"{n}_wheel_center")

    def _chassis_sensors(self) -> None:
        s = self.sensors
        _sub(s, "accelerometer", name="imu_acc", site="imu")
        _sub(s, "gyro", name="imu_gyro", site="imu")
        _sub(s, "velocimeter", name="imu_vel", site="imu")
        _sub(s, "framequat", name="imu_quat", objtype="site", objname="imu")
        _sub(s, "framepos", name="imu_pos", objtype="site", objname="imu")
        _sub(s, "jointpos", name="rack_pos", joint="rack")


def build_vehicle_xml(v: Vehicle) -> str:
    """The ``vehicle.xml`` text for a vehicle (deterministic)."""
    root = _Builder(v).build()
    ET.indent(root, space="  ")
    header = f"<!-- Generated by suspension_sim.mjcf from suspension_sim/models/vehicles/{v.name}.toml; do not edit. -->\n"
    return header + ET.tostring(root, encoding="unicode") + "\n"


def build_scene_xml(v: Vehicle) -> str:
    """A scene with a floor, light and the vehicle included (for the MuJoCo viewer)."""
    root = ET.Element("mujoco", model=f"{v.name} scene")
    _sub(root, "include", file="vehicle.xml")
    _sub(root, "statistic", center=_fmt([-v.chassis.wheelbase_m / 2.0, 0.0, 0.4]), extent="3")
    visual = _sub(root, "visual")
    _sub(visual, "headlight", diffuse="0.6 0.6 0.6", ambient="0.3 0.3 0.3", specular="0 0 0")
    _sub(visual, "global", azimuth="140", elevation="-20")
    asset = _sub(root, "asset")
    _sub(asset, "texture", type="skybox", builtin="gradient", rgb1="0.3 0.5 0.7", rgb2="0 0 0", width="512", height="3072")
    _sub(asset, "texture", type="2d", name="groundplane", builtin="checker", mark="edge", rgb1="0.2 0.3 0.4",
         rgb2="0.1 0.2 0.3", markrgb="0.8 0.8 0.8", width="300", height="300")
    _sub(asset, "material", name="groundplane", texture="groundplane", texuniform="true", texrepeat="5 5", reflectance="0.2")
    world = _sub(root, "worldbody")
    _sub(world, "light", pos="0 0 5", dir="0 0 -1", directional="true")
    _sub(world, "geom", name="floor", size="0 0 0.05", type="plane", material="groundplane", contype="1", conaffinity="1")
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def mjcf_dir(name: str) -> Path:
    return MJCF_DIR / name


def write_mjcf(v: Vehicle, out_dir: Path | None = None) -> Path:
    """Write ``scene.xml`` and ``vehicle.xml`` atomically (vehicle.xml last: it marks a complete folder); return the scene path."""
    out = out_dir or mjcf_dir(v.name)
    for fname, text in (("scene.xml", build_scene_xml(v)), ("vehicle.xml", build_vehicle_xml(v))):
        fileio.atomic_write_text(out / fname, text)
    return out / "scene.xml"


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/wheel_load_lab/mjcf`` (``~/.cache/...`` when XDG_CACHE_HOME is unset, empty or relative)."""
    base = os.environ.get("XDG_CACHE_HOME", "")
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".cache"
    return root / "wheel_load_lab" / "mjcf"


@functools.lru_cache(maxsize=1)
def _generator_digest() -> bytes:
    return hashlib.sha256(Path(__file__).read_bytes() + Path(kinematics.__file__).read_bytes() + Path(elasto.__file__).read_bytes()).digest()


def model_hash(v: Vehicle) -> str:
    """16 hex digits over the vehicle's parameters (not its file path) and this generator's code."""
    params = v.to_dict()
    params.pop("source", None)
    blob = json.dumps(params, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(_generator_digest() + blob).hexdigest()[:16]


def is_family_vehicle(v: Vehicle) -> bool:
    """Whether ``v`` has exactly the parameters of the family file of its name (so the committed MJCF is its model)."""
    path = VEHICLES_DIR / f"{v.name}.toml"
    if not path.is_file():
        return False
    try:
        return load_vehicle(path) == v
    except VehicleFileError:
        return False


def model_dir(v: Vehicle) -> Path:
    """The folder with ``v``'s ``vehicle.xml`` and ``scene.xml``: committed for an unchanged family vehicle, else the
    cache (generated now if missing). Raises OSError or FileSafetyError when the cache cannot be written."""
    committed = mjcf_dir(v.name)
    if (committed / "vehicle.xml").is_file() and is_family_vehicle(v):
        return committed
    out = cache_dir() / f"{v.name}-{model_hash(v)}"
    if not (out / "vehicle.xml").is_file():
        write_mjcf(v, out)
    return out
