"""SLLM equilibrium of one corner (paper eqs. (2)-(25)), batched, for numpy or torch arrays.

Free bodies: the knuckle (upright and wheel: the paper's unsprung mass; brake and drive torques
act between its two parts and cancel) and the lower arm. Where the strut (coil-over or pushrod)
acts on the lower arm, that arm carries three forces and is no two-force member, so it enters as
a body of its own on a hinge: a ball joint at l1 (3 reactions) and a radial bearing at l2 (2,
perpendicular to the hinge axis), the hinge's 5 reactions. Unknowns x (12):

    F_u1, F_u2   upper-arm legs, force on the knuckle along u1->s1 and u2->s1   (eq. 2)
    F_t          tie rod, along t->s2
    F_z          tire load along the closure direction d_z at the contact point
    R_s (3)      lower ball joint s3: force of the lower arm on the knuckle
    R_l1 (3)     chassis on the lower arm at l1;   R_l2 (2) chassis on the lower arm at l2

Equations (12), d'Alembert form with D = m (a - g) = m x (specific force) and H = dH/dt about the
centre of mass (``I beta`` plus the gyroscopic term):

    knuckle    sum F = D_k                                  (eq. 24)
               sum (r - g_k) x F + sum M = H_k              (eq. 25, moments about the CG)
    lower arm  sum F = D_la
               sum (r - l1) x F + tau_la a_l = H_la + (g_la - l1) x D_la

Known loads: the strut force F_p along p2->p1 (measured; + compression) on the lower arm, or on
the knuckle for a pushrod on the upright; the tire's horizontal force and moments at the contact
point; the hinge torque tau_la (anti-roll bar). A link with mass is still solved along its
direction, plus the end load its own inertia needs: a ball-ended rod a->b (tie rod, pushrod)
puts K = -(N_a x e) / L on the body at b, N_a = H + (g - a) x D its inertial moment about a; the
upper arm (hinge axis a_u through u1) adds k n at s1 normal to its plane, from its moment
balance about the axis. Massless links (the paper's assumption) have K = 0.

The system is square and solved exactly (``linalg.solve``). Closure for the tire force: exact
mode passes Fx, Fy and the moments as known loads and d_z = the road normal; estimation mode folds
them into d_z = n + mu_x x_r + mu_y y_r and the moment per newton (:mod:`suspension_sim.sllm.estimation`).
Every function takes ``xp`` (numpy or torch): one formulation, two array libraries.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from types import ModuleType
from typing import Any

import numpy as np

from suspension_sim.kinematics import cross3

Array = Any  # numpy.ndarray or torch.Tensor, (N, 3) or (N,)


@dataclass(frozen=True)
class CornerGeometry:
    """Hardpoints (N, 3), corner frame: the paper's s1, s2, s3, u1, u2, t, l1, l2, p1 (strut, lower)
    and p2 (strut, upper); the contact point, the centres of mass of the knuckle, lower and upper
    arm, and the unit hinge axes of the lower and upper arm."""

    s1: Array
    s2: Array
    s3: Array
    u1: Array
    u2: Array
    t: Array
    l1: Array
    l2: Array
    p1: Array
    p2: Array
    contact: Array
    g_knuckle: Array
    g_lower_arm: Array
    g_upper_arm: Array
    lower_axis: Array
    upper_axis: Array
    strut_on_knuckle: bool = False


@dataclass(frozen=True)
class CornerLoads:
    """Known loads (N, 3) or (N,), corner frame (module docstring): D = m (a - g), H = dH/dt."""

    strut_force: Array  # F_p, + compression (N,)
    fz_direction: Array  # d_z: the tire force per newton of F_z
    fz_moment: Array  # tire moment about the contact point per newton of F_z
    tire_force: Array  # known tire force at the contact point
    tire_moment: Array  # known tire moment about the contact point
    knuckle_force: Array
    knuckle_moment: Array
    lower_arm_force: Array
    lower_arm_moment: Array
    lower_arm_torque: Array  # about the lower hinge axis, on the arm (N,)
    upper_arm_force: Array
    upper_arm_moment: Array
    upper_arm_torque: Array  # about the upper hinge axis, on the arm (N,)
    tie_rod_force: Array
    tie_rod_moment: Array
    strut_link_force: Array  # the pushrod's own D and H (zero for a coil-over)
    strut_link_moment: Array


@dataclass(frozen=True)
class LinkForces:
    """Solved forces: magnitudes (N,) and vectors (N, 3), corner frame.

    ``upper``, ``tie_rod``, ``lower_ball``: forces on the knuckle at s1, s2, s3; ``strut``: on its
    body at p1; ``hinge_front``/``hinge_rear``: chassis on the lower arm at l1/l2; ``fz`` the tire load.
    """

    fz: Array
    f_u1: Array
    f_u2: Array
    f_t: Array
    upper: Array
    tie_rod: Array
    lower_ball: Array
    strut: Array
    hinge_front: Array
    hinge_rear: Array


def map_arrays(obj: Any, fn: Any) -> Any:
    """``obj`` (a geometry, loads or forces dataclass) with ``fn`` applied to every array field."""
    return replace(obj, **{f.name: fn(getattr(obj, f.name)) for f in fields(obj) if not isinstance(getattr(obj, f.name), bool)})


def cross(a: Array, b: Array, xp: ModuleType) -> Array:
    """``a x b`` over the last axis (same shapes); numpy through :func:`~suspension_sim.kinematics.cross3`."""
    return cross3(a, b) if xp is np else xp.linalg.cross(a, b)


def dot(a: Array, b: Array) -> Array:
    return (a * b).sum(-1)


def unit(a: Array) -> Array:
    return a / dot(a, a)[..., None] ** 0.5


def rod_end_load(a: Array, b: Array, force: Array, moment: Array, xp: ModuleType) -> Array:
    """Transverse load K a ball-ended rod a->b with centre of mass at its middle puts on the body at b."""
    d = b - a
    length = dot(d, d) ** 0.5
    n_a = moment + cross(0.5 * d, force, xp)
    return -cross(n_a, d / length[..., None], xp) / length[..., None]


def _upper_arm_load(g: CornerGeometry, loads: CornerLoads, xp: ModuleType) -> Array:
    """Load k n of the upper arm's own inertia at s1, normal to the arm's plane (module docstring)."""
    e1, e2 = unit(g.s1 - g.u1), unit(g.s1 - g.u2)
    normal = unit(cross(e1, e2, xp))
    n_u1 = loads.upper_arm_moment + cross(g.g_upper_arm - g.u1, loads.upper_arm_force, xp)
    lever = dot(g.upper_axis, cross(g.s1 - g.u1, normal, xp))
    k = -(dot(g.upper_axis, n_u1) - loads.upper_arm_torque) / lever
    return k[..., None] * normal


def _basis(like: Array, xp: ModuleType) -> list[Array]:
    zero, one = xp.zeros_like(like[..., 0]), xp.ones_like(like[..., 0])
    return [xp.stack([one, zero, zero], -1), xp.stack([zero, one, zero], -1), xp.stack([zero, zero, one], -1)]


def _radial_basis(axis: Array, xp: ModuleType) -> tuple[Array, Array]:
    """Two unit vectors perpendicular to ``axis`` (the l2 bearing's reaction directions)."""
    ex, _, ez = _basis(axis, xp)
    ref = xp.where((xp.abs(axis[..., 2]) < 0.9)[..., None], ez, ex)
    b1 = unit(cross(axis, ref, xp))
    return b1, cross(axis, b1, xp)


def assemble(g: CornerGeometry, loads: CornerLoads, xp: ModuleType = np) -> tuple[Array, Array, dict[str, Array]]:
    """The stacked system ``A x = b`` (N, 12, 12), (N, 12) and the known link loads it used."""
    e1, e2, e_t = unit(g.s1 - g.u1), unit(g.s1 - g.u2), unit(g.s2 - g.t)
    e_p = unit(g.p1 - g.p2)
    k_u = _upper_arm_load(g, loads, xp)
    k_t = rod_end_load(g.t, g.s2, loads.tie_rod_force, loads.tie_rod_moment, xp)
    strut = loads.strut_force[..., None] * e_p + rod_end_load(g.p2, g.p1, loads.strut_link_force, loads.strut_link_moment, xp)
    zero = xp.zeros_like(g.s1)
    rk, rl = g.g_knuckle, g.l1  # moment reference points

    def column(fk: Array = zero, at_k: Array | None = None, mk: Array = zero, fl: Array = zero, at_l: Array | None = None) -> Array:
        """Equation column of a unit load: force fk on the knuckle at at_k (plus moment mk), fl on the lower arm at at_l."""
        m_k = mk if at_k is None else mk + cross(at_k - rk, fk, xp)
        m_l = zero if at_l is None else cross(at_l - rl, fl, xp)
        return xp.concatenate([fk, m_k, fl, m_l], -1)

    cols = [column(e1, g.s1), column(e2, g.s1), column(e_t, g.s2),
            column(loads.fz_direction, g.contact, loads.fz_moment)]
    cols += [column(e, g.s3, fl=-e, at_l=g.s3) for e in _basis(g.s1, xp)]
    cols += [column(fl=e, at_l=g.l1) for e in _basis(g.s1, xp)]
    cols += [column(fl=b, at_l=g.l2) for b in _radial_basis(g.lower_axis, xp)]
    a = xp.stack(cols, -2).mT  # stacked as rows (contiguous), then transposed: columns are unknowns

    known_k = column(k_u, g.s1) + column(k_t, g.s2) + column(loads.tire_force, g.contact, loads.tire_moment)
    strut_col = column(strut, g.p1) if g.strut_on_knuckle else column(fl=strut, at_l=g.p1)
    inertial = xp.concatenate([loads.knuckle_force, loads.knuckle_moment, loads.lower_arm_force,
                               loads.lower_arm_moment + cross(g.g_lower_arm - rl, loads.lower_arm_force, xp)
                               - loads.lower_arm_torque[..., None] * g.lower_axis], -1)
    b = inertial - known_k - strut_col
    return a, b, {"upper": k_u, "tie_rod": k_t, "strut": strut}


def solve(g: CornerGeometry, loads: CornerLoads, xp: ModuleType = np) -> LinkForces:
    """Link forces and tire load of a batch of corner states (module docstring)."""
    a, b, known = assemble(g, loads, xp)
    x = xp.linalg.solve(a, b[..., None])[..., 0]
    f_u1, f_u2, f_t, fz = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    b1, b2 = _radial_basis(g.lower_axis, xp)
    return LinkForces(
        fz=fz, f_u1=f_u1, f_u2=f_u2, f_t=f_t,
        upper=f_u1[..., None] * unit(g.s1 - g.u1) + f_u2[..., None] * unit(g.s1 - g.u2) + known["upper"],
        tie_rod=f_t[..., None] * unit(g.s2 - g.t) + known["tie_rod"],
        lower_ball=x[..., 4:7], strut=known["strut"], hinge_front=x[..., 7:10],
        hinge_rear=x[..., 10:11] * b1 + x[..., 11:12] * b2)
