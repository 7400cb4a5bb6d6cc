"""Corner kinematics from hardpoints by RSSR sub-mechanisms (paper, Section III-B "RSSR").

A point ``p0`` on a link turning about a revolute axis (point ``o``, unit direction ``u``) by an
angle ``t`` must stay at distance ``l`` from a sphere centre ``q`` (the other link's ball joint):

    p(t) = o + r_par + r_perp cos t + (u x r_perp) sin t,      |p(t) - q| = l,

which expands to the paper's closure equation ``A sin t + B cos t + C = 0`` with

    A = 2 w.(u x r_perp),  B = 2 w.r_perp,  C = |w|^2 + |r_perp|^2 - l^2,   w = o + r_par - q.

It closes iff ``A^2 + B^2 >= C^2``. The same equation in the paper's own RSSR frame (common
perpendicular ``h0`` of the two axes, crank radii ``h1``, ``h3``, offsets ``s0``, ``s3`` along the
axes, twist ``alpha30``) is :func:`rssr_paper_coefficients`; the paper's C has ``s_s`` where
``s_3`` belongs (derivation there), and :func:`rssr_paper_frame` maps any spatial RSSR into it.

A left corner is driven by the lower-arm angle ``theta`` (positive lifts the wheel) and the rack
travel; three RSSR closures follow in turn, as the paper's three coloured sub-mechanisms: the
upper arm (upper ball joint at fixed distance from the lower one), the upright's rotation about
the kingpin axis (tie rod length) and, for a pushrod corner, the rocker (pushrod length). The
paper's hardpoints as functions of rack travel ``x_a`` and damper compression ``x_d``
(:meth:`CornerKinematics.hardpoints`) take ``theta`` from ``x_d`` by a 1-D root find on the
coil-over length. Every solver is vectorised over a batch (leading axis N).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy.optimize import brentq

UPRIGHT_POINTS = ("uca_outer", "lca_outer", "tie_rod_outer", "wheel_center")
THETA_TOL_RAD = 1e-13
TRAVEL_MARGIN = 1.6  # the x_d root find brackets theta over 1.6 x the schema's wheel travel


class AxleGeometry(Protocol):
    """What the kinematics read of an axle; :class:`suspension_sim.vehicle.Axle` is one (the schema
    sits above this module, which knows only geometry). ``hardpoints`` is a dataclass of left-corner
    points (m, axle frame) with ``array(name)``."""

    @property
    def hardpoints(self) -> Any: ...

    @property
    def suspension(self) -> str: ...

    @property
    def pushrod_mount(self) -> str | None: ...

    @property
    def static_camber_rad(self) -> float: ...

    @property
    def static_toe_rad(self) -> float: ...

    @property
    def wheel_travel_bump_m(self) -> float: ...

    @property
    def wheel_travel_rebound_m(self) -> float: ...


class GeometryError(ValueError):
    """A linkage cannot close; ``field`` names the hardpoint whose loop fails."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (broadcast): the products and differences of ``np.cross``, bit for bit,
    without its axis shuffling (the one-sample SLLM calls it thousands of times)."""
    a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2]
    b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1], -1)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _skew(u: np.ndarray) -> np.ndarray:
    z = np.zeros_like(u[..., 0])
    return np.stack([np.stack([z, -u[..., 2], u[..., 1]], -1),
                     np.stack([u[..., 2], z, -u[..., 0]], -1),
                     np.stack([-u[..., 1], u[..., 0], z], -1)], -2)


def rotation_matrix(u: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Rodrigues rotation by angle ``t`` about unit axis ``u`` (both may carry a batch axis)."""
    k = _skew(np.asarray(u, dtype=float))
    t = np.asarray(t, dtype=float)[..., None, None]
    return np.eye(3) + np.sin(t) * k + (1.0 - np.cos(t)) * (k @ k)


def rotate_about(o: np.ndarray, u: np.ndarray, p: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """``p`` turned by ``t`` about the axis through ``o`` along unit ``u`` (Rodrigues, on vectors)."""
    r = p - o
    t = np.asarray(t, dtype=float)[..., None]
    return o + r * np.cos(t) + cross3(u, r) * np.sin(t) + u * _dot(u, r)[..., None] * (1.0 - np.cos(t))


def _rssr_abc(o: np.ndarray, u: np.ndarray, p0: np.ndarray, q: np.ndarray, l: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r = p0 - o
    r_par = _dot(r, u)[..., None] * u
    r_perp = r - r_par
    w = o + r_par - q
    a = 2.0 * _dot(w, cross3(u, r_perp))
    b = 2.0 * _dot(w, r_perp)
    c = _dot(w, w) + _dot(r_perp, r_perp) - l * l
    return a, b, c


def rssr_coefficients(o: np.ndarray, u: np.ndarray, p0: np.ndarray, q: np.ndarray, l: float) -> tuple[float, float, float]:
    """Coefficients (A, B, C) of ``A sin t + B cos t + C = 0`` (module docstring)."""
    a, b, c = _rssr_abc(o, u, p0, q, l)
    return float(a), float(b), float(c)


def rssr_solve_batch(o: np.ndarray, u: np.ndarray, p0: np.ndarray, q: np.ndarray, l: float,
                     t_ref: np.ndarray | float, field: str) -> np.ndarray:
    """Roots of the RSSR closure nearest ``t_ref`` (the design assembly branch), batched."""
    a, b, c = _rssr_abc(o, u, p0, q, l)
    amp = np.hypot(a, b)
    bad = (amp < np.abs(c)) | (amp == 0.0)
    if np.any(bad):
        i = int(np.flatnonzero(np.atleast_1d(bad))[0])
        ci, ai = np.atleast_1d(np.abs(c))[i], np.atleast_1d(amp)[i]
        raise GeometryError(field, f"linkage cannot close (|C| = {ci:.3g} > sqrt(A^2+B^2) = {ai:.3g}, sample {i})")
    phase = np.arctan2(a, b)  # A sin t + B cos t = amp cos(t - phase)
    delta = np.arccos(np.clip(-c / amp, -1.0, 1.0))
    t_ref = np.asarray(t_ref, dtype=float)
    roots = np.stack([phase + delta, phase - delta], -1)
    roots = (roots - t_ref[..., None] + np.pi) % (2.0 * np.pi) - np.pi + t_ref[..., None]
    pick = np.argmin(np.abs(roots - t_ref[..., None]), axis=-1)
    return np.take_along_axis(roots, pick[..., None], -1)[..., 0]


def rssr_solve(o: np.ndarray, u: np.ndarray, p0: np.ndarray, q: np.ndarray, l: float, t_ref: float, field: str) -> float:
    """The root of the RSSR closure nearest ``t_ref`` (the assembly branch of the design pose)."""
    return float(rssr_solve_batch(o, u, p0, q, l, t_ref, field))


@dataclass(frozen=True)
class RSSRFrame:
    """A spatial RSSR in the paper's frame (Fig. "RSSR"): origin A' on the input axis z1, x from
    D' (on the output axis z3) to A', ``h0 = |A'D'|``, z3 = (0, sin alpha30, cos alpha30).

    B = (h1 cos theta1, h1 sin theta1, s0) on the input crank, C = D' + R(z3, -theta0) (h3 x) + s3 z3
    on the output crank, coupler length ``l = |BC|``.
    """

    h0: float
    h1: float
    h3: float
    s0: float
    s3: float
    alpha30: float
    theta1: float
    theta0: float
    l: float


def rssr_paper_frame(o1: np.ndarray, u1: np.ndarray, b: np.ndarray, o3: np.ndarray, u3: np.ndarray, c: np.ndarray) -> RSSRFrame:
    """Express the RSSR with input axis (o1, u1) carrying ball ``b`` and output axis (o3, u3)
    carrying ball ``c`` in the paper's frame. Parallel axes (alpha30 = 0) put A' at the foot of
    ``b`` on the input axis."""
    z1, z3 = unit(np.asarray(u1, float)), unit(np.asarray(u3, float))
    w0 = o1 - o3
    cross = np.cross(z1, z3)
    if np.linalg.norm(cross) < 1e-9:
        a_foot = o1 + np.dot(b - o1, z1) * z1
        d_foot = o3 + np.dot(a_foot - o3, z3) * z3
    else:  # closest points of the two axis lines
        k = np.dot(z1, z3)
        d1, d3 = np.dot(z1, w0), np.dot(z3, w0)
        den = 1.0 - k * k
        a_foot = o1 + (k * d3 - d1) / den * z1
        d_foot = o3 + (d3 - k * d1) / den * z3
    gap = a_foot - d_foot
    h0 = float(np.linalg.norm(gap))
    x = gap / h0 if h0 > 1e-12 else unit(cross)
    y = np.cross(z1, x)
    alpha = float(np.arctan2(np.dot(z3, y), np.dot(z3, z1)))
    rb = b - a_foot
    s0 = float(np.dot(rb, z1))
    rb_perp = rb - s0 * z1
    rc = c - d_foot
    s3 = float(np.dot(rc, z3))
    rc_perp = rc - s3 * z3
    theta1 = float(np.arctan2(np.dot(rb_perp, y), np.dot(rb_perp, x)))
    theta0 = float(np.arctan2(-np.dot(rc_perp, np.cross(z3, x)), np.dot(rc_perp, x)))
    return RSSRFrame(h0, float(np.linalg.norm(rb_perp)), float(np.linalg.norm(rc_perp)), s0, s3, alpha, theta1, theta0,
                     float(np.linalg.norm(b - c)))


def rssr_paper_coefficients(f: RSSRFrame, theta1: float | np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's (A, B, C) of ``A sin theta0 + B cos theta0 + C = 0`` at input angle ``theta1``.

    Expanding ``|B - C|^2 = l^2`` with B, C of :class:`RSSRFrame` and dividing by ``2 h1 h3``:

        A = cos a30 sin t1 - s0 sin a30 / h1,     B = -(h0 / h1 + cos t1),
        C = (h1^2 - l^2 + h3^2 + h0^2 + s3^2 + s0^2 - 2 s3 s0 cos a30) / (2 h1 h3)
            + (h0 cos t1 - s3 sin a30 sin t1) / h3

    (the paper prints ``s_s`` for the ``s_3`` in C's first numerator).
    """
    t1 = np.asarray(f.theta1 if theta1 is None else theta1, dtype=float)
    ca, sa = np.cos(f.alpha30), np.sin(f.alpha30)
    a = ca * np.sin(t1) - f.s0 * sa / f.h1
    b = -(f.h0 / f.h1 + np.cos(t1))
    c = ((f.h1**2 - f.l**2 + f.h3**2 + f.h0**2 + f.s3**2 + f.s0**2 - 2.0 * f.s3 * f.s0 * ca) / (2.0 * f.h1 * f.h3)
         + (f.h0 * np.cos(t1) - f.s3 * sa * np.sin(t1)) / f.h3)
    return a, b, c


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector ``a`` onto unit vector(s) ``b``: I + K + K^2 / (1 + a.b)."""
    k = _skew(np.cross(a, b))
    return np.eye(3) + k + (k @ k) / (1.0 + _dot(a, b))[..., None, None]


@dataclass(frozen=True)
class CornerPose:
    """Solved left-corner geometry in the axle frame."""

    points: dict[str, np.ndarray]
    upright_rotation: np.ndarray
    spin_axis: np.ndarray
    lower_arm_angle: float
    upper_arm_angle: float
    rocker_angle: float
    coilover_length: float

    @property
    def camber(self) -> float:
        """Camber angle (rad), negative when the wheel top leans inboard."""
        return float(-np.arcsin(self.spin_axis[2]))

    @property
    def steer(self) -> float:
        """Road-wheel steer angle about +Z (rad), positive to the left."""
        return float(np.arctan2(-self.spin_axis[0], self.spin_axis[1]))


@dataclass(frozen=True)
class CornerPoses:
    """A batch of solved left-corner poses: points (N, 3), rotations (N, 3, 3), angles (N,)."""

    points: dict[str, np.ndarray]
    upright_rotation: np.ndarray
    spin_axis: np.ndarray
    lower_arm_angle: np.ndarray
    upper_arm_angle: np.ndarray
    rocker_angle: np.ndarray
    coilover_length: np.ndarray

    def __len__(self) -> int:
        return len(self.lower_arm_angle)

    @property
    def camber(self) -> np.ndarray:
        return -np.arcsin(self.spin_axis[:, 2])

    @property
    def steer(self) -> np.ndarray:
        return np.arctan2(-self.spin_axis[:, 0], self.spin_axis[:, 1])

    def pose(self, i: int) -> CornerPose:
        return CornerPose({k: v[i] for k, v in self.points.items()}, self.upright_rotation[i], self.spin_axis[i],
                          float(self.lower_arm_angle[i]), float(self.upper_arm_angle[i]), float(self.rocker_angle[i]),
                          float(self.coilover_length[i]))


def design_spin_axis(axle: AxleGeometry) -> np.ndarray:
    """Left wheel's spin axis (pointing left) from static camber and toe-in."""
    g, toe = axle.static_camber_rad, axle.static_toe_rad
    return np.array([np.sin(toe) * np.cos(g), np.cos(toe) * np.cos(g), -np.sin(g)])


class CornerKinematics:
    """Left-corner kinematics of one axle as a function of lower-arm angle and rack travel."""

    def __init__(self, axle: AxleGeometry, steered: bool = False) -> None:
        self.axle = axle
        self.steered = steered
        hp = axle.hardpoints
        self.p = {name: hp.array(name) for name in hp.__dataclass_fields__ if getattr(hp, name) is not None}
        p = self.p
        self.lower_axis = self._axis(p["lca_front"], p["lca_rear"], "lca_rear")
        self.upper_axis = self._axis(p["uca_front"], p["uca_rear"], "uca_rear")
        self.kingpin_length = self._length("uca_outer", "lca_outer")
        self.tie_rod_length = self._length("tie_rod_inner", "tie_rod_outer")
        self.spin_axis0 = design_spin_axis(axle)
        self.pushrod = axle.suspension == "pushrod_rocker"
        if self.pushrod:
            self.rocker_axis = self._axis(p["rocker_axis"], p["rocker_pivot"], "rocker_axis")
            self.pushrod_length = self._length("pushrod_outer", "pushrod_inner")
        self.design_coilover_length = self._length("coilover_chassis", "coilover_arm")
        self.lower_arm_radius = float(np.linalg.norm(np.cross(p["lca_outer"] - p["lca_front"], self.lower_axis)))

    def _axis(self, a: np.ndarray, b: np.ndarray, field: str) -> np.ndarray:
        d = a - b
        if np.linalg.norm(d) < 1e-3:
            raise GeometryError(field, "axis points coincide (need >= 1 mm apart)")
        return unit(d)

    def _length(self, a: str, b: str) -> float:
        length = float(np.linalg.norm(self.p[a] - self.p[b]))
        if length < 1e-3:
            raise GeometryError(b, f"link {a}-{b} has zero length")
        return length

    def solve_batch(self, theta: np.ndarray | float, rack: np.ndarray | float = 0.0) -> CornerPoses:
        """Poses at lower-arm angles ``theta`` (rad) and rack travels ``rack`` (m, +Y), broadcast to (N,)."""
        theta, rack = (np.atleast_1d(np.asarray(x, dtype=float)) for x in np.broadcast_arrays(theta, rack))
        p = self.p
        lca = rotate_about(p["lca_front"], self.lower_axis, p["lca_outer"], theta)
        phi = rssr_solve_batch(p["uca_front"], self.upper_axis, p["uca_outer"], lca, self.kingpin_length, theta, "uca_outer")
        uca = rotate_about(p["uca_front"], self.upper_axis, p["uca_outer"], phi)
        kingpin = unit(uca - lca)
        r1 = _align(unit(p["uca_outer"] - p["lca_outer"]), kingpin)
        tro1 = lca + np.einsum("nij,j->ni", r1, p["tie_rod_outer"] - p["lca_outer"])
        shift = np.stack([np.zeros_like(rack), rack if self.steered else np.zeros_like(rack), np.zeros_like(rack)], -1)
        tri = p["tie_rod_inner"] + shift
        psi = rssr_solve_batch(lca, kingpin, tro1, tri, self.tie_rod_length, np.zeros_like(theta), "tie_rod_outer")
        rot = rotation_matrix(kingpin, psi) @ r1
        pts = {name: lca + np.einsum("nij,j->ni", rot, p[name] - p["lca_outer"]) for name in UPRIGHT_POINTS}
        pts["lca_outer"], pts["uca_outer"], pts["tie_rod_inner"] = lca, uca, tri
        for name in ("lca_front", "lca_rear", "uca_front", "uca_rear", "coilover_chassis"):
            pts[name] = np.broadcast_to(p[name], lca.shape).copy()
        chi = np.zeros_like(theta)
        if self.pushrod:
            if self.axle.pushrod_mount == "lower_arm":
                po = rotate_about(p["lca_front"], self.lower_axis, p["pushrod_outer"], theta)
            else:
                po = lca + np.einsum("nij,j->ni", rot, p["pushrod_outer"] - p["lca_outer"])
            chi = rssr_solve_batch(p["rocker_pivot"], self.rocker_axis, p["pushrod_inner"], po, self.pushrod_length,
                                   np.zeros_like(theta), "pushrod_inner")
            pts["pushrod_outer"] = po
            pts["pushrod_inner"] = rotate_about(p["rocker_pivot"], self.rocker_axis, p["pushrod_inner"], chi)
            pts["coilover_arm"] = rotate_about(p["rocker_pivot"], self.rocker_axis, p["coilover_arm"], chi)
        else:
            pts["coilover_arm"] = rotate_about(p["lca_front"], self.lower_axis, p["coilover_arm"], theta)
        length = np.linalg.norm(pts["coilover_arm"] - p["coilover_chassis"], axis=-1)
        spin = np.einsum("nij,j->ni", rot, self.spin_axis0)
        return CornerPoses(pts, rot, spin, theta, phi, chi, length)

    def solve(self, theta: float, rack: float = 0.0) -> CornerPose:
        """Pose at lower-arm angle ``theta`` (rad) and rack travel ``rack`` (m, +Y)."""
        return self.solve_batch(theta, rack).pose(0)

    def theta_range(self) -> tuple[float, float]:
        """Lower-arm angles bracketing the x_d root find: TRAVEL_MARGIN x the schema's wheel travel."""
        return (-TRAVEL_MARGIN * self.axle.wheel_travel_rebound_m / self.lower_arm_radius,
                TRAVEL_MARGIN * self.axle.wheel_travel_bump_m / self.lower_arm_radius)

    def theta_for_compression(self, x_d: np.ndarray | float, rack: np.ndarray | float = 0.0, clip: bool = False,
                              iterations: int = 60) -> np.ndarray:
        """Lower-arm angles whose coil-over is ``x_d`` (m, + bump) shorter than at design.

        Safeguarded Newton on ``L(theta) = L_design - x_d`` (L falls monotonically with theta over
        the bracket :meth:`theta_range`); out-of-bracket steps bisect. A compression outside the
        bracket raises :class:`GeometryError`, or with ``clip`` is taken at the bracket's end.
        """
        x_d, rack = (np.atleast_1d(np.asarray(x, dtype=float)) for x in np.broadcast_arrays(x_d, rack))
        target = self.design_coilover_length - x_d
        lo_t, hi_t = self.theta_range()
        lo, hi = np.full_like(x_d, lo_t), np.full_like(x_d, hi_t)
        f_lo = self.coilover_length(lo, rack) - target
        f_hi = self.coilover_length(hi, rack) - target
        outside = (f_lo < 0.0) | (f_hi > 0.0)
        if clip:
            target = np.clip(target, target + f_hi, target + f_lo)
            f_lo, f_hi = self.coilover_length(lo, rack) - target, self.coilover_length(hi, rack) - target
        elif np.any(outside):
            i = int(np.flatnonzero(outside)[0])
            raise GeometryError("coilover_arm", f"damper compression x_d = {x_d[i]:.4g} m (sample {i}) lies outside the "
                                f"travel range [{x_d[i] - f_lo[i]:.4g}, {x_d[i] - f_hi[i]:.4g}] m")
        theta = (self.design_coilover_length - target) / self._compression_rate()
        theta = np.clip(theta, lo, hi)
        h = 1e-7
        for _ in range(iterations):
            f = self.coilover_length(theta, rack) - target
            lo, hi = np.where(f > 0.0, theta, lo), np.where(f > 0.0, hi, theta)
            df = (self.coilover_length(theta + h, rack) - target - f) / h
            step = theta - f / np.where(df < 0.0, df, -1.0)
            inside = (step >= lo) & (step <= hi)
            new = np.where(inside, step, 0.5 * (lo + hi))
            if np.max(np.abs(new - theta)) < THETA_TOL_RAD:
                return new
            theta = new
        return theta

    def coilover_length(self, theta: np.ndarray, rack: np.ndarray) -> np.ndarray:
        """Coil-over length at ``theta`` (N,); only a pushrod on the upright needs the whole pose."""
        p = self.p
        if not self.pushrod:
            arm = rotate_about(p["lca_front"], self.lower_axis, p["coilover_arm"], theta)
        elif self.axle.pushrod_mount == "lower_arm":
            po = rotate_about(p["lca_front"], self.lower_axis, p["pushrod_outer"], theta)
            chi = rssr_solve_batch(p["rocker_pivot"], self.rocker_axis, p["pushrod_inner"], po, self.pushrod_length,
                                   np.zeros_like(theta), "pushrod_inner")
            arm = rotate_about(p["rocker_pivot"], self.rocker_axis, p["coilover_arm"], chi)
        else:
            return self.solve_batch(theta, rack).coilover_length
        return np.linalg.norm(arm - p["coilover_chassis"], axis=-1)

    def _compression_rate(self, dt: float = 1e-5) -> float:
        """-dL/dtheta at design (m/rad)."""
        zero = np.zeros(1)
        return float((self.coilover_length(zero - dt, zero) - self.coilover_length(zero + dt, zero))[0] / (2.0 * dt))

    def hardpoints(self, x_a: np.ndarray | float, x_d: np.ndarray | float, clip: bool = False) -> CornerPoses:
        """The paper's hardpoints u1(x_a, x_d), ... : poses at rack travel ``x_a`` and damper compression
        ``x_d`` (``clip``: see :meth:`theta_for_compression`)."""
        return self.solve_batch(self.theta_for_compression(x_d, x_a, clip), x_a)

    def wheel_z(self, theta: float, rack: float = 0.0) -> float:
        return float(self.solve(theta, rack).points["wheel_center"][2])

    def theta_for_travel(self, dz: float, rack: float = 0.0) -> float:
        """Lower-arm angle that lifts the wheel centre by ``dz`` from design (positive = bump)."""
        z0 = self.wheel_z(0.0, rack)
        lo, hi = sorted((0.0, 1.3 * dz / self.lower_arm_radius))
        return float(brentq(lambda t: self.wheel_z(t, rack) - z0 - dz, lo - 1e-3, hi + 1e-3, xtol=THETA_TOL_RAD))

    def motion_ratio(self, dz: float = 1e-4) -> float:
        """Coil-over compression per unit of vertical wheel-centre travel at design, MR = -dL/dz."""
        lo = self.solve(self.theta_for_travel(-dz)).coilover_length
        hi = self.solve(self.theta_for_travel(dz)).coilover_length
        return float(-(hi - lo) / (2.0 * dz))

    def lower_arm_rate(self, dz: float = 1e-4) -> float:
        """d(theta)/dz of the lower arm at design (rad/m)."""
        return float((self.theta_for_travel(dz) - self.theta_for_travel(-dz)) / (2.0 * dz))

    def steer_gain(self, dr: float = 1e-4) -> float:
        """d(road-wheel steer angle)/d(rack travel) at design (rad/m)."""
        return float((self.solve(0.0, dr).steer - self.solve(0.0, -dr).steer) / (2.0 * dr))


def check_closure(axle: AxleGeometry, samples: int = 21) -> None:
    """Raise :class:`GeometryError` if any loop fails to close over the axle's wheel travel."""
    kin = CornerKinematics(axle)
    lo, hi = -axle.wheel_travel_rebound_m / kin.lower_arm_radius, axle.wheel_travel_bump_m / kin.lower_arm_radius
    kin.solve_batch(np.linspace(1.2 * lo, 1.2 * hi, samples))
