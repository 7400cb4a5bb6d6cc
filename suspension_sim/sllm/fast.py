"""The estimation-mode SLLM of one sample, compiled: :func:`wheel_load_one` (numba ``@njit``), for online serving.

The same equations as :func:`suspension_sim.sllm.estimation.wheel_load`, in the same order, on scalars
and 3-vectors instead of (N, 3) arrays: per corner the coil-over root find of
:meth:`~suspension_sim.kinematics.CornerKinematics.theta_for_compression` (safeguarded Newton, 60
iterations, tolerance ``THETA_TOL_RAD``, compressions beyond the bracket clipped), the three RSSR
closures of :meth:`~suspension_sim.kinematics.CornerKinematics.solve_batch`, then the contact plane,
the friction-ratio closure and the knuckle and lower-arm equilibrium (12 x 12, LAPACK ``gesv``). No
state is kept between samples (no warm start), so a sample's loads do not depend on the ones before.
The numpy/torch code is the reference: this one agrees with it to rounding (``tests/test_sllm.py``).

:class:`FastSLLM` packs a vehicle's parameters lambda (from :func:`~suspension_sim.sllm.model.vehicle_model`)
into flat arrays once; ``wheel_load`` then costs one compiled call per sample. A linkage that cannot
close gives NaN loads (the caller reports it). Everything the kernels read from other modules (the
channel layout, the root find's tolerance) is passed in as data, so numba's on-disk cache, which is
only invalidated when this file changes, cannot keep a stale copy.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from suspension_sim.kinematics import THETA_TOL_RAD
from suspension_sim.mjcf import CORNERS
from suspension_sim.sllm.estimation import CHANNELS
from suspension_sim.sllm.model import vehicle_model
from suspension_sim.vehicle import Vehicle

# hardpoints of the left corner (kinematics), rows of ``points``
POINT_NAMES = ("lca_front", "lca_rear", "lca_outer", "uca_front", "uca_rear", "uca_outer", "tie_rod_inner", "tie_rod_outer",
               "wheel_center", "coilover_chassis", "coilover_arm", "pushrod_outer", "pushrod_inner", "rocker_pivot")
LCA_F, LCA_R, LCA_O, UCA_F, UCA_R, UCA_O, TRI, TRO, WC, CO_CH, CO_ARM, PR_O, PR_I, RK_PIV = range(len(POINT_NAMES))
# vectors, rows of ``vectors``: kinematic axes (left corner), the corner model's (MJCF, own side) axes and centres of mass
K_LOW, K_UP, K_ROCK, SPIN0, OFFSET, M_LOW, M_UP, WAX0, COM_K, COM_LA, COM_UA, D_LCA_O, D_LCA_F, D_UCA_F = range(14)
N_VECTORS = 14
# scalars, columns of ``scalars``
(KING_L, TR_L, PR_L, L_DES, TH_LO, TH_HI, RATE, STEERED, PUSH_MODE, SIDE, M_K, M_LA, M_UA, M_TR, M_STRUT, I_SPIN, R_LOADED,
 ARB, ROLL_RES, R0, AXLE, ON_KNUCKLE, OTHER) = range(23)
N_SCALARS = 23
PUSH_NONE, PUSH_LOWER_ARM, PUSH_UPRIGHT = 0, 1, 2
# vehicle-level parameters, entries of ``params``
M_TOT, HALF_RHO_A, CD, CL, FRONT_SHARE, REAR_SHARE, CG_H, WHEELBASE, DRIVE_FRONT, FRONT_BIAS, THETA_TOL = range(11)
# channel layout, entries of ``layout``: positions in CHANNELS (passed in, not frozen into the cached kernel)
CH_RACK, CH_SPEED, CH_IMU_ACC, CH_GYRO, CH_CORNER, CH_PER_CORNER = range(6)
CORNER_CHANNELS = ("susp_travel_m", "strut_force_N", "wheel_speed_rad_per_s", *(f"{kind}_acc_{a}_m_per_s2" for kind in ("sprung", "unsprung")
                                                                                 for a in "xyz"))
NEWTON_ITERATIONS = 60
NEWTON_STEP_RAD = 1e-7


class FastSLLM:
    """A vehicle's SLLM parameters as flat arrays for :func:`wheel_load_one`."""

    def __init__(self, vehicle: Vehicle) -> None:
        vm = vehicle_model(vehicle)
        self.points = np.full((4, len(POINT_NAMES), 3), np.nan)
        self.vectors = np.zeros((4, N_VECTORS, 3))
        self.scalars = np.zeros((4, N_SCALARS))
        for i, c in enumerate(CORNERS):
            cm = vm.corners[c]
            kin = cm.kin
            for j, name in enumerate(POINT_NAMES):
                if name in kin.p:
                    self.points[i, j] = kin.p[name]
            vec, sc = self.vectors[i], self.scalars[i]
            vec[K_LOW], vec[K_UP], vec[SPIN0] = kin.lower_axis, kin.upper_axis, kin.spin_axis0
            vec[OFFSET], vec[M_LOW], vec[M_UP], vec[WAX0] = cm.axle_offset, cm.lower_axis, cm.upper_axis, cm.wheel_axis0
            vec[COM_K], vec[COM_LA], vec[COM_UA] = cm.knuckle.com, cm.lower_arm.com, cm.upper_arm.com
            vec[D_LCA_O], vec[D_LCA_F], vec[D_UCA_F] = cm.design["lca_outer"], cm.design["lca_front"], cm.design["uca_front"]
            sc[KING_L], sc[TR_L], sc[L_DES] = kin.kingpin_length, kin.tie_rod_length, kin.design_coilover_length
            if kin.pushrod:
                vec[K_ROCK], sc[PR_L] = kin.rocker_axis, kin.pushrod_length
                sc[PUSH_MODE] = PUSH_LOWER_ARM if cm.axle.pushrod_mount == "lower_arm" else PUSH_UPRIGHT
            sc[TH_LO], sc[TH_HI] = kin.theta_range()
            sc[RATE] = kin._compression_rate()
            sc[STEERED], sc[SIDE] = float(kin.steered), float(cm.side)
            sc[M_K], sc[M_LA], sc[M_UA], sc[M_TR] = cm.knuckle.mass, cm.lower_arm.mass, cm.upper_arm.mass, cm.tie_rod.mass
            sc[M_STRUT] = cm.strut_link.mass if cm.strut_link is not None else 0.0
            sc[I_SPIN], sc[R_LOADED], sc[ARB] = cm.spin_inertia, cm.loaded_radius, cm.axle.anti_roll_bar_Nm_per_rad
            sc[ROLL_RES], sc[R0] = cm.axle.tire.rolling_resistance, cm.axle.tire.unloaded_radius_m
            sc[AXLE], sc[ON_KNUCKLE] = float(cm.axle_name == "rear"), float(cm.strut_on_knuckle)
            sc[OTHER] = CORNERS.index(c[0] + ("r" if c[1] == "l" else "l"))
        v, aero = vehicle, vehicle.aero
        static = v.static_axle_loads_N()
        front_share, rear_share = (load / sum(static) for load in static)
        self.params = np.array([vm.total_mass_kg, 0.5 * aero.air_density_kg_per_m3 * aero.frontal_area_m2, aero.drag_coefficient,
                                aero.lift_coefficient, front_share, rear_share, v.chassis.cg_height_m, v.chassis.wheelbase_m,
                                {"front": 1.0, "rear": 0.0, "all": 0.5}[v.drivetrain.driven_axle], v.brakes.front_bias, THETA_TOL_RAD])
        self.layout = channel_layout()

    def wheel_load(self, channels: np.ndarray) -> np.ndarray:
        """Tire loads (4,) in N (fl, fr, rl, rr) of one sample, ``channels`` (float64) in :data:`CHANNELS` order."""
        return wheel_load_one(self.points, self.vectors, self.scalars, self.params, self.layout, channels)


def channel_layout() -> np.ndarray:
    """Where the kernel finds its inputs in :data:`CHANNELS` (checked contiguous: xyz, and per corner in ``CORNER_CHANNELS`` order)."""
    first = CHANNELS.index(f"{CORNERS[0]}_{CORNER_CHANNELS[0]}")
    per_corner = len(CORNER_CHANNELS)
    for i, c in enumerate(CORNERS):
        for j, name in enumerate(CORNER_CHANNELS):
            if CHANNELS.index(f"{c}_{name}") != first + per_corner * i + j:
                raise ValueError(f"SLLM channels: {c}_{name} is not where the compiled SLLM reads it")
    starts = [CHANNELS.index(n) for n in ("rack_pos_m", "vehicle_speed_m_per_s", "imu_acc_x_m_per_s2", "imu_gyro_x_rad_per_s")]
    for start, kind in zip(starts[2:], ("imu_acc", "imu_gyro"), strict=True):
        unit = "m_per_s2" if kind == "imu_acc" else "rad_per_s"
        if [CHANNELS.index(f"{kind}_{a}_{unit}") for a in "xyz"] != [start, start + 1, start + 2]:
            raise ValueError(f"SLLM channels: {kind} x, y, z are not contiguous")
    return np.array([*starts, first, per_corner], dtype=np.int64)


@njit(cache=True, error_model="numpy")
def _dot(a: np.ndarray, b: np.ndarray) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, error_model="numpy")
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True, error_model="numpy")
def _unit(a: np.ndarray) -> np.ndarray:
    return a / math.sqrt(_dot(a, a))


@njit(cache=True, error_model="numpy")
def _norm(a: np.ndarray) -> float:
    return math.sqrt(_dot(a, a))


@njit(cache=True, error_model="numpy")
def _rotate_about(o: np.ndarray, u: np.ndarray, p: np.ndarray, t: float) -> np.ndarray:
    """Rodrigues: ``p`` turned by ``t`` about the axis through ``o`` along unit ``u``."""
    r = p - o
    c, s = math.cos(t), math.sin(t)
    return o + r * c + _cross(u, r) * s + u * _dot(u, r) * (1.0 - c)


@njit(cache=True, error_model="numpy")
def _skew(u: np.ndarray) -> np.ndarray:
    k = np.zeros((3, 3))
    k[0, 1], k[0, 2] = -u[2], u[1]
    k[1, 0], k[1, 2] = u[2], -u[0]
    k[2, 0], k[2, 1] = -u[1], u[0]
    return k


@njit(cache=True, error_model="numpy")
def _rssr(o: np.ndarray, u: np.ndarray, p0: np.ndarray, q: np.ndarray, length: float, t_ref: float) -> float:
    """Root of ``A sin t + B cos t + C = 0`` nearest ``t_ref`` (NaN if the linkage cannot close)."""
    r = p0 - o
    r_par = _dot(r, u) * u
    r_perp = r - r_par
    w = o + r_par - q
    a = 2.0 * _dot(w, _cross(u, r_perp))
    b = 2.0 * _dot(w, r_perp)
    c = _dot(w, w) + _dot(r_perp, r_perp) - length * length
    amp = math.hypot(a, b)
    if amp < abs(c) or amp == 0.0:
        return np.nan
    phase = math.atan2(a, b)
    delta = math.acos(min(max(-c / amp, -1.0), 1.0))
    best, best_err = np.nan, np.inf
    for root in (phase + delta, phase - delta):
        wrapped = (root - t_ref + math.pi) % (2.0 * math.pi) - math.pi + t_ref
        err = abs(wrapped - t_ref)
        if err < best_err:
            best, best_err = wrapped, err
    return best


@njit(cache=True, error_model="numpy")
def _pose(p: np.ndarray, vec: np.ndarray, sc: np.ndarray, theta: float, rack: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Left-corner pose at lower-arm angle ``theta`` and rack travel ``rack``: points (rows of ``POINT_NAMES``; the
    strut's at CO_ARM and PR_O/PR_I), the upright rotation and the upper-arm angle."""
    out = p.copy()
    lca = _rotate_about(p[LCA_F], vec[K_LOW], p[LCA_O], theta)
    phi = _rssr(p[UCA_F], vec[K_UP], p[UCA_O], lca, sc[KING_L], theta)
    uca = _rotate_about(p[UCA_F], vec[K_UP], p[UCA_O], phi)
    kingpin = _unit(uca - lca)
    a = _unit(p[UCA_O] - p[LCA_O])
    k = _skew(_cross(a, kingpin))
    r1 = np.eye(3) + k + (k @ k) / (1.0 + _dot(a, kingpin))
    tro1 = lca + r1 @ (p[TRO] - p[LCA_O])
    tri = p[TRI].copy()
    if sc[STEERED] > 0.0:
        tri[1] += rack
    psi = _rssr(lca, kingpin, tro1, tri, sc[TR_L], 0.0)
    kk = _skew(kingpin)
    rot = (np.eye(3) + math.sin(psi) * kk + (1.0 - math.cos(psi)) * (kk @ kk)) @ r1
    for j in (UCA_O, TRO, WC):
        out[j] = lca + rot @ (p[j] - p[LCA_O])
    out[LCA_O], out[UCA_O], out[TRI] = lca, uca, tri
    mode = int(sc[PUSH_MODE])
    if mode != PUSH_NONE:
        if mode == PUSH_LOWER_ARM:
            po = _rotate_about(p[LCA_F], vec[K_LOW], p[PR_O], theta)
        else:
            po = lca + rot @ (p[PR_O] - p[LCA_O])
        chi = _rssr(p[RK_PIV], vec[K_ROCK], p[PR_I], po, sc[PR_L], 0.0)
        out[PR_O] = po
        out[PR_I] = _rotate_about(p[RK_PIV], vec[K_ROCK], p[PR_I], chi)
        out[CO_ARM] = _rotate_about(p[RK_PIV], vec[K_ROCK], p[CO_ARM], chi)
    else:
        out[CO_ARM] = _rotate_about(p[LCA_F], vec[K_LOW], p[CO_ARM], theta)
    return out, rot, phi


@njit(cache=True, error_model="numpy")
def _coilover_length(p: np.ndarray, vec: np.ndarray, sc: np.ndarray, theta: float, rack: float) -> float:
    mode = int(sc[PUSH_MODE])
    if mode == PUSH_NONE:
        arm = _rotate_about(p[LCA_F], vec[K_LOW], p[CO_ARM], theta)
    elif mode == PUSH_LOWER_ARM:
        po = _rotate_about(p[LCA_F], vec[K_LOW], p[PR_O], theta)
        chi = _rssr(p[RK_PIV], vec[K_ROCK], p[PR_I], po, sc[PR_L], 0.0)
        arm = _rotate_about(p[RK_PIV], vec[K_ROCK], p[CO_ARM], chi)
    else:
        arm = _pose(p, vec, sc, theta, rack)[0][CO_ARM]
    return _norm(arm - p[CO_CH])


@njit(cache=True, error_model="numpy")
def _theta_for_compression(p: np.ndarray, vec: np.ndarray, sc: np.ndarray, x_d: float, rack: float, tol: float) -> float:
    """Lower-arm angle whose coil-over is ``x_d`` shorter than at design, the bracket's end beyond it (``clip=True``)."""
    target = sc[L_DES] - x_d
    lo, hi = sc[TH_LO], sc[TH_HI]
    f_lo = _coilover_length(p, vec, sc, lo, rack) - target
    f_hi = _coilover_length(p, vec, sc, hi, rack) - target
    target = min(max(target, target + f_hi), target + f_lo)
    theta = min(max((sc[L_DES] - target) / sc[RATE], lo), hi)
    for _ in range(NEWTON_ITERATIONS):
        f = _coilover_length(p, vec, sc, theta, rack) - target
        if f > 0.0:
            lo = theta
        else:
            hi = theta
        df = (_coilover_length(p, vec, sc, theta + NEWTON_STEP_RAD, rack) - target - f) / NEWTON_STEP_RAD
        step = theta - f / (df if df < 0.0 else -1.0)
        new = step if lo <= step <= hi else 0.5 * (lo + hi)
        if abs(new - theta) < tol:
            return new
        theta = new
    return theta


@njit(cache=True, error_model="numpy")
def _mirror(a: np.ndarray, side: float) -> np.ndarray:
    """A point or vector of the left corner on this corner's side (y negated on the right)."""
    if side > 0.0:
        return a.copy()
    return np.array([a[0], -a[1], a[2]])


@njit(cache=True, error_model="numpy")
def _column(out: np.ndarray, fk: np.ndarray, at_k: np.ndarray, mk: np.ndarray, fl: np.ndarray, at_l: np.ndarray,
            rk: np.ndarray, rl: np.ndarray) -> None:
    """Add the equation column of a unit load (force fk at at_k plus moment mk on the knuckle, fl at at_l on the lower arm)."""
    m_k = mk + _cross(at_k - rk, fk)
    m_l = _cross(at_l - rl, fl)
    out[0:3] += fk
    out[3:6] += m_k
    out[6:9] += fl
    out[9:12] += m_l


@njit(cache=True, error_model="numpy")
def wheel_load_one(points: np.ndarray, vectors: np.ndarray, scalars: np.ndarray, params: np.ndarray, layout: np.ndarray,
                   ch: np.ndarray) -> np.ndarray:
    """Estimation-mode tire loads (4,) in N of one sample (module docstring; :class:`FastSLLM` packs the arguments)."""
    zero3 = np.zeros(3)
    rack = ch[layout[CH_RACK]]
    corner0, per_corner, imu, gyro0 = layout[CH_CORNER], layout[CH_PER_CORNER], layout[CH_IMU_ACC], layout[CH_GYRO]
    poses = np.empty((4, points.shape[1], 3))
    rots = np.empty((4, 3, 3))
    thetas, phis = np.empty(4), np.empty(4)
    wc = np.empty((4, 3))
    for i in range(4):
        p, vec, sc = points[i], vectors[i], scalars[i]
        x_a = sc[SIDE] * rack
        theta = _theta_for_compression(p, vec, sc, ch[corner0 + per_corner * i], x_a, params[THETA_TOL])
        pose, rot, phi = _pose(p, vec, sc, theta, x_a)
        for j in range(points.shape[1]):
            poses[i, j] = _mirror(pose[j], sc[SIDE])
        rots[i] = rot if sc[SIDE] > 0.0 else np.diag(np.array([1.0, -1.0, 1.0])) @ rot @ np.diag(np.array([1.0, -1.0, 1.0]))
        thetas[i], phis[i] = theta, phi
        wc[i] = poses[i, WC] + vec[OFFSET] - np.array([0.0, 0.0, sc[R_LOADED]])
    n = _unit(_cross(wc[1] - wc[2], wc[0] - wc[3]))  # fr - rl, fl - rr
    ex = np.array([1.0, 0.0, 0.0])
    x_r = _unit(ex - _dot(ex, n) * n)
    y_r = _cross(n, x_r)
    speed = ch[layout[CH_SPEED]]
    f_aero = np.array([-params[HALF_RHO_A] * params[CD] * speed * abs(speed), 0.0, params[HALF_RHO_A] * params[CL] * speed * speed])
    f_imu = ch[imu:imu + 3].copy()
    gyro = ch[gyro0:gyro0 + 3].copy()
    total = params[M_TOT] * f_imu - f_aero
    fz_tot, fx_tot, fy_tot = _dot(total, n), _dot(total, x_r), _dot(total, y_r)
    transfer = params[CG_H] / params[WHEELBASE] * fx_tot
    x_front = params[DRIVE_FRONT] if fx_tot > 0.0 else params[FRONT_BIAS]
    axle_fz = (params[FRONT_SHARE] * fz_tot - transfer, params[REAR_SHARE] * fz_tot + transfer)
    axle_fx = (x_front * fx_tot, (1.0 - x_front) * fx_tot)
    axle_fy = (params[FRONT_SHARE] * fy_tot, params[REAR_SHARE] * fy_tot)
    omega_dot = _dot(f_imu, x_r)
    fz = np.empty(4)
    for i in range(4):
        vec, sc, pts, rot = vectors[i], scalars[i], poses[i], rots[i]
        base = corner0 + per_corner * i
        arb = -sc[ARB] * (thetas[i] - thetas[int(sc[OTHER])])
        axis = rot @ vec[WAX0]
        down = -n + _dot(n, axis) * axis
        contact = pts[WC] + sc[R_LOADED] * down / _norm(down)
        pushrod = int(sc[PUSH_MODE]) != PUSH_NONE
        s1, s2, s3, u1, u2, t = pts[UCA_O], pts[TRO], pts[LCA_O], pts[UCA_F], pts[UCA_R], pts[TRI]
        l1, l2 = pts[LCA_F], pts[LCA_R]
        p1, p2 = (pts[PR_O], pts[PR_I]) if pushrod else (pts[CO_ARM], pts[CO_CH])
        g_k = s3 + rot @ (vec[COM_K] - vec[D_LCA_O])
        g_la = _rotate_about(vec[D_LCA_F], vec[M_LOW], vec[COM_LA], thetas[i])
        g_ua = _rotate_about(vec[D_UCA_F], vec[M_UP], vec[COM_UA], phis[i])
        low_axis, up_axis = vec[M_LOW], vec[M_UP]
        axle = int(sc[AXLE])
        direction = n + (axle_fx[axle] / axle_fz[axle]) * x_r + (axle_fy[axle] / axle_fz[axle]) * y_r
        omega = ch[base + 2]
        roll = -sc[ROLL_RES] * sc[R0] * math.tanh(omega / 2.0)
        f_knuckle = rot @ ch[base + 6:base + 9].copy()
        f_link = 0.5 * (f_knuckle + ch[base + 3:base + 6])
        knuckle_force = sc[M_K] * f_knuckle
        knuckle_moment = sc[I_SPIN] * ((omega_dot / sc[R_LOADED]) * axis + _cross(gyro, omega * axis))
        lower_force, upper_force, tie_force, strut_link_force = sc[M_LA] * f_link, sc[M_UA] * f_link, sc[M_TR] * f_link, sc[M_STRUT] * f_link
        # assemble (equilibrium.assemble): unit loads of the 12 unknowns as columns
        e1, e2, e_t, e_p = _unit(s1 - u1), _unit(s1 - u2), _unit(s2 - t), _unit(p1 - p2)
        normal = _unit(_cross(e1, e2))
        n_u1 = _cross(g_ua - u1, upper_force)
        lever = _dot(up_axis, _cross(s1 - u1, normal))
        k_u = (-(_dot(up_axis, n_u1) - 0.0) / lever) * normal
        d = s2 - t
        length = math.sqrt(_dot(d, d))
        k_t = -_cross(_cross(0.5 * d, tie_force), d / length) / length
        d = p1 - p2
        length = math.sqrt(_dot(d, d))
        strut = ch[base + 1] * e_p + -_cross(_cross(0.5 * d, strut_link_force), d / length) / length
        a = np.zeros((12, 12))
        cols = np.zeros((12, 12))  # row j: column j of A
        _column(cols[0], e1, s1, zero3, zero3, l1, g_k, l1)
        _column(cols[1], e2, s1, zero3, zero3, l1, g_k, l1)
        _column(cols[2], e_t, s2, zero3, zero3, l1, g_k, l1)
        _column(cols[3], direction, contact, roll * axis, zero3, l1, g_k, l1)
        for j in range(3):
            e = np.zeros(3)
            e[j] = 1.0
            _column(cols[4 + j], e, s3, zero3, -e, s3, g_k, l1)
            _column(cols[7 + j], zero3, g_k, zero3, e, l1, g_k, l1)
        ref = np.array([0.0, 0.0, 1.0]) if abs(low_axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        b1 = _unit(_cross(low_axis, ref))
        _column(cols[10], zero3, g_k, zero3, b1, l2, g_k, l1)
        _column(cols[11], zero3, g_k, zero3, _cross(low_axis, b1), l2, g_k, l1)
        a[:, :] = cols.T
        known = np.zeros(12)
        _column(known, k_u, s1, zero3, zero3, l1, g_k, l1)
        _column(known, k_t, s2, zero3, zero3, l1, g_k, l1)
        strut_col = np.zeros(12)
        if sc[ON_KNUCKLE] > 0.0:
            _column(strut_col, strut, p1, zero3, zero3, l1, g_k, l1)
        else:
            _column(strut_col, zero3, g_k, zero3, strut, p1, g_k, l1)
        b = np.empty(12)
        b[0:3], b[3:6], b[6:9] = knuckle_force, knuckle_moment, lower_force
        b[9:12] = _cross(g_la - l1, lower_force) - arb * low_axis
        b = b - known - strut_col
        if not np.isfinite(a).all() or not np.isfinite(b).all():
            fz[i] = np.nan
        else:
            fz[i] = np.linalg.solve(a, b)[3]
    return fz
