"""Full-vehicle simulation: the vehicle's MJCF, tire and coil-over force elements, road, controls.

The MJCF is the committed one for a family vehicle, else generated into the cache on first use
(:func:`suspension_sim.mjcf.model_dir`), or compiled from the schema in memory when the cache cannot
be written.

Each step runs ``mj_step1`` (kinematics and velocities at time t), one compiled kernel that reads
MuJoCo's arrays in place and writes the applied forces, then ``mj_step2``. The kernel computes:

* per tire, the contact on the road surface below the wheel: radial deflection ``d = R0 - r``
  along the wheel plane, vertical load ``Fz = max(0, kz d + cz d')`` (no adhesion; it is the
  ground-truth wheel load), first-order relaxation of longitudinal and lateral slip
  (``sigma du/dt + |Vx| u = -V_slip``, integrated implicitly, so the tire is a stiff spring at
  standstill), the Magic Formula combined-slip forces at the ISO inclination angle
  ``gamma = asin(a . n)`` (a the left-pointing spin axis: positive when the top leans right), a low-speed slip-velocity damping that fades
  out above ``low_speed_m_per_s``, and rolling resistance ``-f_r Fz R0`` about the axle;
* per corner, the coil-over force ``max(0, k (L0 - L)) + bump stop + damper table(v) + F_gas
  + F_f tanh(v / v_s)`` (v = -dL/dt, the compression speed; gas preload and smoothed-Coulomb seal friction) on
  the tendon actuator, and the anti-roll bar torque ``-k_arb (theta_l - theta_r)`` on the lower arms
  (``k_arb`` with the compliant drop links in series, :func:`~suspension_sim.elasto.effective_arb_Nm_per_rad`);
* aerodynamic drag and lift at the centre of pressure; brake torque as joint dry friction
  (``dof_frictionloss``) on the wheel hinge, so a braked car stands still and the brake reaction
  stays on the upright (anti-dive and anti-lift from the suspension geometry);
* drive torque through half-shafts from a chassis-mounted differential (``drivetrain.half_shafts``):
  ``+T a`` on the wheel about its spin axis ``a`` and ``-T a`` on the chassis body, none on the
  upright (the wheel motors of the MJCF stay at zero). The suspension links then carry only the
  tire's longitudinal force at the wheel centre, not the drive torque, so anti-squat and jacking
  come from the link geometry seen from the wheel centre (inboard drive), as on a car with a
  body-mounted differential. Without half-shafts the torque is on the wheel motor (hinge between
  upright and wheel), its reaction on the upright (outboard drive, the ideal plant of
  ``--variation none``). Cut above the maximum wheel speed and while ESC brakes;
* ABS and ESC (:mod:`suspension_sim.chassis_control`) at their controller rate: the brake torque
  of each wheel is ``min(driver share + ESC torque, ABS ceiling)``.

Right-side tires are evaluated as mirror images of the left ones, so conicity and ply-steer
offsets of the Magic Formula set cancel on a symmetric car, as on a well-aligned real one.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from suspension_sim.chassis_control import P_ESC, P_MAX_TORQUE, P_PERIOD_STEPS, S_CAP, S_COUNT, S_ESC, S_NCOLS, abs_update, control_params, esc_update, reset_state
from suspension_sim.elasto import effective_arb_Nm_per_rad
from suspension_sim.fileio import FileSafetyError
from suspension_sim.jitcache import cached_njit
from suspension_sim.kinematics import CornerKinematics
from suspension_sim.mjcf import CORNERS, build_vehicle_xml, corner_infos, model_dir
from suspension_sim.road import Road, RoadSpec, road_query
from suspension_sim.tire import magic_formula, mf_forces, params_array
from suspension_sim.vehicle import Vehicle

SETTLE_CHECK_S = 0.05  # how often Simulator.settle checks for rest
SETTLE_GYRATION_M2 = 0.5  # m^2: Simulator.settle's rotational damping of the chassis per unit of its translational

# Columns of the per-tire truth array (Simulator.tire_state), SI units.
TIRE_COLUMNS = ("fz_N", "fx_N", "fy_N", "mz_Nm", "kappa", "alpha_rad", "contact_x_m", "contact_y_m",
                "contact_z_m", "deflection_m", "vx_m_per_s", "vy_m_per_s", "omega_rad_per_s", "coilover_force_N",
                "road_z_m", "mu", "brake_torque_Nm", "drive_torque_Nm", "abs_active", "esc_brake_torque_Nm")
(T_FZ, T_FX, T_FY, T_MZ, T_KAPPA, T_ALPHA, T_CX, T_CY, T_CZ, T_DEFL, T_VX, T_VY, T_OMEGA, T_COIL,
 T_ROADZ, T_MU, T_BRAKE, T_DRIVE, T_ABS, T_ESC) = range(len(TIRE_COLUMNS))

# Columns of the per-corner constant parameter table passed to the kernel.
(C_KZ, C_CZ, C_R0, C_SIGX, C_SIGY, C_VLOW, C_CLOWX, C_CLOWY, C_FR, C_K, C_L0, C_LBS, C_KBS, C_ARB,
 C_BRAKE_SHARE, C_DRIVE_SHARE, C_WMAX, C_DFRIC, C_DVS, C_DGAS, C_NCOLS) = range(21)
# Columns of the vehicle-level parameter row.
(V_HALF_RHO_CDA, V_HALF_RHO_CLA, V_CP_X, V_CP_Z, V_DT, V_HALF_SHAFTS, V_NCOLS) = range(7)
# Rows of the integer index table (one column per corner).
(X_WHEEL_BODY, X_WHEEL_DOF, X_LOWER_QADR, X_LOWER_DOF, X_TENDON, X_COIL_ACT, X_DRIVE_ACT, X_NROWS) = range(8)


class DivergedRunError(RuntimeError):
    """A simulation blew up (a MuJoCo warning, non-finite state, static loads that do not carry the
    weight); the message is one line naming the run."""


def warning_counts(data: mujoco.MjData) -> dict[str, int]:
    """MuJoCo's warning counters by name (``mjWARN_BADQACC``: NaN, Inf or huge accelerations, ...)."""
    return {mujoco.mjtWarning(i).name: int(data.warning[i].number) for i in range(len(data.warning))}


def raised_warnings(data: mujoco.MjData) -> dict[str, int]:
    """The warnings that fired at least once since the last ``mj_resetData``."""
    return {name: n for name, n in warning_counts(data).items() if n}


@dataclass(frozen=True)
class Controls:
    """Driver inputs: steering-wheel angle (rad, + left), total drive and brake torque (N m)."""

    steering_wheel_angle_rad: float = 0.0
    drive_torque_Nm: float = 0.0
    brake_torque_Nm: float = 0.0


@cached_njit()
def _vel_at(cvel: np.ndarray, ref: np.ndarray, body: int, p: np.ndarray, out: np.ndarray) -> None:
    """Linear velocity (world) of the point ``p`` fixed to ``body``."""
    w0, w1, w2 = cvel[body, 0], cvel[body, 1], cvel[body, 2]
    r0, r1, r2 = p[0] - ref[0], p[1] - ref[1], p[2] - ref[2]
    out[0] = cvel[body, 3] + w1 * r2 - w2 * r1
    out[1] = cvel[body, 4] + w2 * r0 - w0 * r2
    out[2] = cvel[body, 5] + w0 * r1 - w1 * r0


@cached_njit()
def _step_kernel(xpos, xmat, cvel, subtree_com, qpos, ten_length, ten_velocity, xfrc, qfrc, ctrl, frictionloss,
                 idx, cpar, vpar, tires, spin_local, dampers, slip_state, out, controls, chassis, mu,
                 grid, x0, y0, inv_dx, elev_z, elev_x0, elev_inv_dx, events, ccpar, ccstate):
    """All applied forces of one step (module docstring); writes xfrc, qfrc, ctrl, frictionloss, out."""
    dt = vpar[V_DT]
    ref = subtree_com[chassis]
    v = np.empty(3)
    p = np.empty(3)
    m = xmat[chassis]
    tick = ccstate[S_COUNT] <= 0.0
    if tick:  # the ABS / ESC controller rate
        ccstate[S_COUNT] = ccpar[P_PERIOD_STEPS]
    if tick and ccpar[P_ESC] > 0.0:
        _vel_at(cvel, ref, chassis, xpos[chassis], v)
        yaw_rate = cvel[chassis, 0] * m[2] + cvel[chassis, 1] * m[5] + cvel[chassis, 2] * m[8]
        esc_update(ccpar, ccstate, yaw_rate, v[0] * m[0] + v[1] * m[3] + v[2] * m[6], v[0] * m[1] + v[1] * m[4] + v[2] * m[7],
                   controls[0])
    ccstate[S_COUNT] -= 1.0
    esc_on = False
    for i in range(4):
        if ccstate[S_ESC + i] > 0.0:
            esc_on = True
    react0 = react1 = react2 = 0.0
    for i in range(4):
        b = idx[X_WHEEL_BODY, i]
        c0, c1, c2 = xpos[b, 0], xpos[b, 1], xpos[b, 2]
        s0, s1, s2 = spin_local[i, 0], spin_local[i, 1], spin_local[i, 2]
        ax0 = xmat[b, 0] * s0 + xmat[b, 1] * s1 + xmat[b, 2] * s2
        ax1 = xmat[b, 3] * s0 + xmat[b, 4] * s1 + xmat[b, 5] * s2
        ax2 = xmat[b, 6] * s0 + xmat[b, 7] * s1 + xmat[b, 8] * s2
        r0 = cpar[i, C_R0]
        px, py = c0, c1
        zr, n0, n1, n2 = 0.0, 0.0, 0.0, 1.0
        r = r0
        d0 = d1 = 0.0
        d2 = -1.0
        for _ in range(2):
            zr, n0, n1, n2 = road_query(grid, x0, y0, inv_dx, elev_z, elev_x0, elev_inv_dx, events, px, py)
            na = n0 * ax0 + n1 * ax1 + n2 * ax2
            d0, d1, d2 = -n0 + na * ax0, -n1 + na * ax1, -n2 + na * ax2
            dn = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            d0, d1, d2 = d0 / dn, d1 / dn, d2 / dn
            # Distance along d from the centre to the road's tangent plane at (px, py, zr).
            r = (n0 * (c0 - px) + n1 * (c1 - py) + n2 * (c2 - zr)) / -(n0 * d0 + n1 * d1 + n2 * d2)
            px, py = c0 + r * d0, c1 + r * d1
        p[0], p[1], p[2] = c0 + r * d0, c1 + r * d1, c2 + r * d2
        deflection = r0 - r
        _vel_at(cvel, ref, b, xpos[b], v)
        # Contact frame: ex along the wheel heading on the road, ey lateral, n the road normal.
        e0, e1, e2 = ax1 * n2 - ax2 * n1, ax2 * n0 - ax0 * n2, ax0 * n1 - ax1 * n0
        en = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        e0, e1, e2 = e0 / en, e1 / en, e2 / en
        l0, l1, l2 = n1 * e2 - n2 * e1, n2 * e0 - n0 * e2, n0 * e1 - n1 * e0
        vx = v[0] * e0 + v[1] * e1 + v[2] * e2
        vy = v[0] * l0 + v[1] * l1 + v[2] * l2
        omega = cvel[b, 0] * ax0 + cvel[b, 1] * ax1 + cvel[b, 2] * ax2
        fz = 0.0
        fx = fy = mz = 0.0
        kappa = alpha = 0.0
        re = r0
        if deflection > 0.0:
            rate = -(v[0] * n0 + v[1] * n1 + v[2] * n2)
            fz = cpar[i, C_KZ] * deflection + cpar[i, C_CZ] * rate
            if fz < 0.0:
                fz = 0.0
            re = r0 - deflection / 3.0
        vsx = vx - omega * re
        avx = abs(vx)
        if fz > 0.0:
            ux = (slip_state[i, 0] - dt * vsx) / (1.0 + dt * avx / cpar[i, C_SIGX])
            uy = (slip_state[i, 1] - dt * vy) / (1.0 + dt * avx / cpar[i, C_SIGY])
            slip_state[i, 0], slip_state[i, 1] = ux, uy
            kappa = ux / cpar[i, C_SIGX]
            alpha = np.arctan(uy / cpar[i, C_SIGY])
            gamma = np.arcsin(min(1.0, max(-1.0, n0 * ax0 + n1 * ax1 + n2 * ax2)))
            if i % 2 == 0:
                fx, fy, mz = mf_forces(tires[i], fz, kappa, alpha, gamma, mu)
            else:  # right tires are mounted mirror-image: F_y(a, g) = -F_y,left(-a, -g)
                fx, fy, mz = mf_forces(tires[i], fz, kappa, -alpha, -gamma, mu)
                fy, mz = -fy, -mz
            w = 1.0 - avx / cpar[i, C_VLOW]
            if w > 0.0:
                fx -= w * cpar[i, C_CLOWX] * vsx
                fy -= w * cpar[i, C_CLOWY] * vy
        else:
            slip_state[i, 0] = 0.0
            slip_state[i, 1] = 0.0
        f0 = fx * e0 + fy * l0 + fz * n0
        f1 = fx * e1 + fy * l1 + fz * n1
        f2 = fx * e2 + fy * l2 + fz * n2
        my = -cpar[i, C_FR] * fz * r0 * np.tanh(omega / 2.0)
        q0, q1, q2 = p[0] - c0, p[1] - c1, p[2] - c2
        xfrc[b, 0], xfrc[b, 1], xfrc[b, 2] = f0, f1, f2
        xfrc[b, 3] = q1 * f2 - q2 * f1 + my * ax0 + mz * n0
        xfrc[b, 4] = q2 * f0 - q0 * f2 + my * ax1 + mz * n1
        xfrc[b, 5] = q0 * f1 - q1 * f0 + my * ax2 + mz * n2
        # Coil-over: spring, bump stop and damper along the tendon (positive pushes the ends apart).
        t = idx[X_TENDON, i]
        length = ten_length[t]
        force = cpar[i, C_K] * (cpar[i, C_L0] - length)
        if force < 0.0:  # a coil spring unseats instead of pulling
            force = 0.0
        if length < cpar[i, C_LBS]:
            force += cpar[i, C_KBS] * (cpar[i, C_LBS] - length)
        vc = -ten_velocity[t]
        force += _damper(dampers, i, vc)
        if cpar[i, C_DGAS] != 0.0 or cpar[i, C_DFRIC] != 0.0:  # gas preload and smoothed Coulomb seal friction
            force += cpar[i, C_DGAS] + cpar[i, C_DFRIC] * np.tanh(vc / cpar[i, C_DVS])
        ctrl[idx[X_COIL_ACT, i]] = force
        # Brakes (driver demand and ESC, limited by the ABS ceiling) and drive (half-shaft or wheel motor).
        demand = controls[2] * cpar[i, C_BRAKE_SHARE] + ccstate[S_ESC + i]
        brake = min(demand, ccstate[S_CAP + i])
        if tick:  # on wheel speed against the wheel-centre speed, as ABS sees it (a lifted wheel too)
            abs_update(ccpar, ccstate, i, -vsx / max(avx, 1e-3), vx, brake, ccpar[P_MAX_TORQUE] * cpar[i, C_BRAKE_SHARE])
        frictionloss[idx[X_WHEEL_DOF, i]] = brake
        drive = 0.0
        if idx[X_DRIVE_ACT, i] >= 0 and not esc_on and abs(omega) < cpar[i, C_WMAX]:  # rev limiter; ESC cuts the drive
            drive = controls[1] * cpar[i, C_DRIVE_SHARE]
        if vpar[V_HALF_SHAFTS] > 0.0:  # +drive about the spin axis on the wheel, its reaction on the chassis (not the upright)
            xfrc[b, 3] += drive * ax0
            xfrc[b, 4] += drive * ax1
            xfrc[b, 5] += drive * ax2
            react0 -= drive * ax0
            react1 -= drive * ax1
            react2 -= drive * ax2
        elif idx[X_DRIVE_ACT, i] >= 0:  # the wheel-hinge motor: its reaction on the upright
            ctrl[idx[X_DRIVE_ACT, i]] = drive
        row = out[i]
        row[T_FZ], row[T_FX], row[T_FY], row[T_MZ] = fz, fx, fy, mz
        row[T_KAPPA], row[T_ALPHA] = kappa, alpha
        row[T_CX], row[T_CY], row[T_CZ] = p[0], p[1], p[2]
        row[T_DEFL], row[T_VX], row[T_VY], row[T_OMEGA] = deflection, vx, vy, omega
        row[T_COIL], row[T_ROADZ], row[T_MU] = force, zr, mu
        row[T_BRAKE], row[T_DRIVE], row[T_ESC] = brake, drive, ccstate[S_ESC + i]
        row[T_ABS] = 1.0 if brake < demand else 0.0
    # Anti-roll bars, front (corners 0, 1) and rear (2, 3).
    for a in range(2):
        il, ir = 2 * a, 2 * a + 1
        twist = qpos[idx[X_LOWER_QADR, il]] - qpos[idx[X_LOWER_QADR, ir]]
        k = cpar[il, C_ARB]
        qfrc[idx[X_LOWER_DOF, il]] = -k * twist
        qfrc[idx[X_LOWER_DOF, ir]] = k * twist
    # Aerodynamics at the centre of pressure (chassis axes: xmat rows are world components).
    hx0, hx1, hx2 = m[0], m[3], m[6]
    hz0, hz1, hz2 = m[2], m[5], m[8]
    pc = xpos[chassis]
    cx = pc[0] + vpar[V_CP_X] * hx0 + vpar[V_CP_Z] * hz0
    cy = pc[1] + vpar[V_CP_X] * hx1 + vpar[V_CP_Z] * hz1
    cz = pc[2] + vpar[V_CP_X] * hx2 + vpar[V_CP_Z] * hz2
    p[0], p[1], p[2] = cx, cy, cz
    _vel_at(cvel, ref, chassis, p, v)
    u = v[0] * hx0 + v[1] * hx1 + v[2] * hx2
    drag = -vpar[V_HALF_RHO_CDA] * u * abs(u)
    lift = vpar[V_HALF_RHO_CLA] * u * u
    f0 = drag * hx0 + lift * hz0
    f1 = drag * hx1 + lift * hz1
    f2 = drag * hx2 + lift * hz2
    com = xpos[chassis]
    q0, q1, q2 = cx - com[0], cy - com[1], cz - com[2]
    xfrc[chassis, 0], xfrc[chassis, 1], xfrc[chassis, 2] = f0, f1, f2
    xfrc[chassis, 3] = q1 * f2 - q2 * f1 + react0
    xfrc[chassis, 4] = q2 * f0 - q0 * f2 + react1
    xfrc[chassis, 5] = q0 * f1 - q1 * f0 + react2


@cached_njit()
def _damper(tables: np.ndarray, i: int, v: float) -> float:
    """Signed damper force from corner ``i``'s table (rows: velocity, force; NaN-padded)."""
    vel = tables[i, 0]
    frc = tables[i, 1]
    n = 0
    while n < vel.shape[0] and not np.isnan(vel[n]):
        n += 1
    if v <= vel[0]:
        return frc[0] + (frc[1] - frc[0]) / (vel[1] - vel[0]) * (v - vel[0])
    if v >= vel[n - 1]:
        return frc[n - 1] + (frc[n - 1] - frc[n - 2]) / (vel[n - 1] - vel[n - 2]) * (v - vel[n - 1])
    k = 1
    while vel[k] < v:
        k += 1
    s = (v - vel[k - 1]) / (vel[k] - vel[k - 1])
    return frc[k - 1] + s * (frc[k] - frc[k - 1])


@functools.lru_cache(maxsize=16)
def schema_model(vehicle: Vehicle) -> mujoco.MjModel:
    """The vehicle's model compiled from the MJCF its schema builds in memory, once per process and vehicle
    content (an as-built instance's runs, its settle and its scenario's calibration drives share it). A
    :class:`Simulator` edits its model: give it a copy (``copy.deepcopy``)."""
    return mujoco.MjModel.from_xml_string(build_vehicle_xml(vehicle))


def compile_model(vehicle: Vehicle) -> mujoco.MjModel:
    """The vehicle's MuJoCo model from its MJCF folder (:func:`~suspension_sim.mjcf.model_dir`); from the schema
    in memory if that folder cannot be written or its file does not compile."""
    try:
        return mujoco.MjModel.from_xml_path(str(model_dir(vehicle) / "vehicle.xml"))
    except (OSError, FileSafetyError, ValueError):
        return mujoco.MjModel.from_xml_string(build_vehicle_xml(vehicle))


class Simulator:
    """One vehicle on one road: build, settle to static equilibrium, step with controls, read out.

    ``tire_state`` holds the true tire forces of the last step (columns ``TIRE_COLUMNS``, rows
    ``CORNERS``; the applied brake and drive torque, ABS and ESC activity per wheel included);
    ``control_state`` the ABS / ESC controller state (:mod:`suspension_sim.chassis_control`);
    ``sensor(name)`` reads any named MuJoCo sensor of the model.
    """

    def __init__(self, vehicle: Vehicle, road: Road | RoadSpec | None = None, model: mujoco.MjModel | None = None) -> None:
        self.vehicle = vehicle
        if model is None:
            model = compile_model(vehicle)
        self.model = model
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        # A bad acceleration must not be hidden by MuJoCo resetting the state: keep it and its warning counter.
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        model.tendon_stiffness[:] = 0.0
        model.tendon_damping[:] = 0.0
        self.data = mujoco.MjData(model)
        if road is None:
            road = RoadSpec(iso_class=None, seed=0)
        self.road = road if isinstance(road, Road) else Road(road)
        self.dt = float(model.opt.timestep)
        self.chassis_id = model.body("chassis").id
        self.steer_eq = model.equality("steer").id
        self.hold_eq = model.equality("chassis_hold").id
        kin_front = CornerKinematics(vehicle.front, steered=True)
        self.rack_per_steering_wheel_rad = 1.0 / (vehicle.steering.ratio * kin_front.steer_gain())
        self._build_tables()
        self.controls = np.zeros(4)
        self.tire_state = np.zeros((4, len(TIRE_COLUMNS)))
        self.slip_state = np.zeros((4, 2))
        self._pairs = [(model.site(model.eq_obj1id[e]).id, model.site(model.eq_obj2id[e]).id)
                       for e in range(model.neq) if model.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT]
        self.reset()

    @classmethod
    def from_schema(cls, vehicle: Vehicle, road: Road | RoadSpec | None = None) -> "Simulator":
        """Build the MJCF in memory from the schema instead of loading the committed file (:func:`schema_model`)."""
        return cls(vehicle, road, copy.deepcopy(schema_model(vehicle)))

    def _build_tables(self) -> None:
        m, v = self.model, self.vehicle
        idx = np.full((X_NROWS, 4), -1, dtype=np.int64)
        cpar = np.zeros((4, C_NCOLS))
        tires, dampers, spin = [], [], np.zeros((4, 3))
        driven = [c for c in CORNERS if v.drivetrain.driven_axle in ("all", "front" if c[0] == "f" else "rear")]
        for i, info in enumerate(corner_infos(v)):
            n, a = info.name, info.axle
            wheel_joint = m.joint(f"{n}_wheel")
            lower = m.joint(f"{n}_lower_arm")
            idx[X_WHEEL_BODY, i] = m.body(f"{n}_wheel").id
            idx[X_WHEEL_DOF, i] = wheel_joint.dofadr[0]
            idx[X_LOWER_QADR, i] = lower.qposadr[0]
            idx[X_LOWER_DOF, i] = lower.dofadr[0]
            idx[X_TENDON, i] = m.tendon(f"{n}_coilover").id
            idx[X_COIL_ACT, i] = m.actuator(f"{n}_coilover").id
            if n in driven:
                idx[X_DRIVE_ACT, i] = m.actuator(f"{n}_drive").id
                cpar[i, C_DRIVE_SHARE] = 1.0 / len(driven)
            spin[i] = m.jnt_axis[wheel_joint.id]
            t = a.tire
            tp = params_array(t)
            tires.append(tp)
            design_length = float(np.linalg.norm(a.hardpoints.array("coilover_chassis") - a.hardpoints.array("coilover_arm")))
            static_fz = self._static_corner_load(info.axle_name)
            m_wheel = float(m.body_subtreemass[idx[X_WHEEL_BODY, i]])
            kx = _slip_stiffness(tp, static_fz, "kappa") / t.relaxation_length_long_m
            ky = _slip_stiffness(tp, static_fz, "alpha") / t.relaxation_length_lat_m
            inertia = float(m.dof_armature[idx[X_WHEEL_DOF, i]] + spin[i] @ _body_inertia_tensor(m, idx[X_WHEEL_BODY, i]) @ spin[i])
            m_spin = inertia / t.unloaded_radius_m**2
            cpar[i, C_KZ] = t.vertical_stiffness_N_per_m
            cpar[i, C_CZ] = t.vertical_damping_N_s_per_m
            cpar[i, C_R0] = t.unloaded_radius_m
            cpar[i, C_SIGX] = t.relaxation_length_long_m
            cpar[i, C_SIGY] = t.relaxation_length_lat_m
            cpar[i, C_VLOW] = t.low_speed_m_per_s
            cpar[i, C_CLOWX] = 1.4 * np.sqrt(kx * m_spin)
            cpar[i, C_CLOWY] = 1.4 * np.sqrt(ky * (m_wheel + 0.25 * a.unsprung_mass_kg))
            cpar[i, C_FR] = t.rolling_resistance
            cpar[i, C_K] = a.spring_rate_N_per_m
            cpar[i, C_L0] = a.spring_free_length_m
            cpar[i, C_LBS] = design_length - a.bump_stop_gap_m
            cpar[i, C_KBS] = a.bump_stop_rate_N_per_m
            cpar[i, C_ARB] = effective_arb_Nm_per_rad(a)  # the drop links in series with the bar
            bias = v.brakes.front_bias if info.axle_name == "front" else 1.0 - v.brakes.front_bias
            cpar[i, C_BRAKE_SHARE] = bias / 2.0
            cpar[i, C_WMAX] = v.drivetrain.max_wheel_speed_rad_per_s
            dampers.append(a.damper.table())
            cpar[i, C_DFRIC] = a.damper.friction_N
            cpar[i, C_DVS] = a.damper.friction_velocity_m_per_s
            cpar[i, C_DGAS] = a.damper.gas_force_N
        width = max(len(t) for t in dampers)
        self._dampers = np.full((4, 2, width), np.nan)
        for i, t in enumerate(dampers):
            self._dampers[i, 0, : len(t)] = t[:, 0]
            self._dampers[i, 1, : len(t)] = t[:, 1]
        aero = v.aero
        vpar = np.zeros(V_NCOLS)
        vpar[V_HALF_RHO_CDA] = 0.5 * aero.air_density_kg_per_m3 * aero.drag_coefficient * aero.frontal_area_m2
        vpar[V_HALF_RHO_CLA] = 0.5 * aero.air_density_kg_per_m3 * aero.lift_coefficient * aero.frontal_area_m2
        vpar[V_CP_X] = v.chassis.cg_behind_front_axle_m - aero.cp_behind_front_axle_m
        vpar[V_CP_Z] = aero.cp_height_m - v.chassis.cg_height_m
        vpar[V_DT] = self.dt
        vpar[V_HALF_SHAFTS] = float(v.drivetrain.half_shafts)
        self._idx, self._cpar, self._vpar = idx, cpar, vpar
        self._ccpar = control_params(v, self.dt)
        self.control_state = np.zeros(S_NCOLS)
        self._tires = np.stack(tires)
        self._spin = spin

    def _static_corner_load(self, axle_name: str) -> float:
        front, rear = self.vehicle.static_axle_loads_N()
        return (front if axle_name == "front" else rear) / 2.0

    def _kernel_args(self) -> tuple:
        d = self.data
        return (d.xpos, d.xmat, d.cvel, d.subtree_com, d.qpos, d.ten_length, d.ten_velocity, d.xfrc_applied,
                d.qfrc_applied, d.ctrl, self.model.dof_frictionloss, self._idx, self._cpar, self._vpar, self._tires,
                self._spin, self._dampers, self.slip_state, self.tire_state, self.controls, self.chassis_id,
                float(self.road.mu), *self.road.kernel_args(), self._ccpar, self.control_state)

    # --- state ------------------------------------------------------------------------------

    def reset(self, x_m: float = 0.0, y_m: float = 0.0, yaw_rad: float = 0.0, speed_m_per_s: float = 0.0) -> None:
        """Design pose at (x, y) on the road surface, heading ``yaw``, rolling at ``speed``."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        pos0 = m.body_pos[self.chassis_id].copy()
        cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
        rot = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        z_road = float(self.road.height(x_m, y_m))
        d.qpos[0:3] = np.array([x_m, y_m, z_road]) + rot @ pos0
        d.qpos[3:7] = [np.cos(yaw_rad / 2.0), 0.0, 0.0, np.sin(yaw_rad / 2.0)]
        d.qvel[0:3] = rot @ np.array([speed_m_per_s, 0.0, 0.0])
        for i, info in enumerate(corner_infos(self.vehicle)):
            loaded_radius = info.axle.hardpoints.wheel_center[2]
            d.qvel[self._idx[X_WHEEL_DOF, i]] = speed_m_per_s / loaded_radius
        self.slip_state[:] = 0.0
        self.tire_state[:] = 0.0
        reset_state(self.control_state, self._ccpar)
        self.controls[:] = 0.0
        d.ctrl[:] = 0.0
        m.eq_data[self.steer_eq, 0] = 0.0
        mujoco.mj_forward(m, d)

    def set_controls(self, controls: Controls) -> None:
        """Apply driver inputs (held until changed); the rack follows the steering wheel."""
        v = self.vehicle
        sw = _clip(controls.steering_wheel_angle_rad, -v.steering.max_steering_wheel_angle_rad, v.steering.max_steering_wheel_angle_rad)
        self.controls[0] = sw
        self.controls[1] = _clip(controls.drive_torque_Nm, -v.drivetrain.max_drive_torque_Nm, v.drivetrain.max_drive_torque_Nm)
        self.controls[2] = _clip(controls.brake_torque_Nm, 0.0, v.brakes.max_torque_Nm)
        travel = v.steering.rack_travel_m
        self.model.eq_data[self.steer_eq, 0] = _clip(sw * self.rack_per_steering_wheel_rad, -travel, travel)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps of ``dt`` with the current controls."""
        m, d = self.model, self.data
        args = self._kernel_args()
        step1, step2, kernel = mujoco.mj_step1, mujoco.mj_step2, _step_kernel
        for _ in range(n):
            step1(m, d)
            kernel(*args)
            step2(m, d)

    def step_recording(self, n: int, sensors: np.ndarray, tires: np.ndarray, qpos: np.ndarray | None = None,
                       qvel: np.ndarray | None = None) -> None:
        """Advance ``n`` steps, writing each step's rows into the buffers (all at the same instant).

        Row k holds the state at the start of step k (``qpos``, ``qvel`` if given: as many leading
        generalised velocities as ``qvel`` has columns) and what step k evaluated there: the sensor
        readings and the tire truth.
        """
        m, d = self.model, self.data
        args = self._kernel_args()
        step1, step2, kernel = mujoco.mj_step1, mujoco.mj_step2, _step_kernel
        sensordata, truth = d.sensordata, self.tire_state
        record_state = qpos is not None and qvel is not None
        position, velocity = d.qpos, d.qvel[: qvel.shape[1]] if qvel is not None else d.qvel  # views, read each step
        for k in range(n):
            if record_state:
                qpos[k] = position
                qvel[k] = velocity
            step1(m, d)
            kernel(*args)
            step2(m, d)
            sensors[k] = sensordata
            tires[k] = truth

    def settle(self, duration_s: float = 3.0, velocity_tol: float | None = None, acceleration_tol: float | None = None,
               damping_N_s_per_m: float = 0.0) -> float:
        """Stand still, brakes on, until the suspension comes to rest (static equilibrium); the time it took (s).

        Without tolerances for ``duration_s``. With them until :meth:`at_rest` (checked every
        ``SETTLE_CHECK_S``), at most ``duration_s``: a car that is not at rest by then stands as it
        would after the fixed time. ``damping_N_s_per_m`` adds viscous damping to the chassis's free
        joint while it settles (N s/m on its translations; times ``SETTLE_GYRATION_M2`` in N m s/rad on its
        rotations), integrated implicitly by MuJoCo: it changes the way to rest, not the rest state
        (a force proportional to a velocity that is zero there), and shortens it.
        """
        self.set_controls(Controls(brake_torque_Nm=self.vehicle.brakes.max_torque_Nm))
        m = self.model
        first = m.jnt_dofadr[m.body_jntadr[self.chassis_id]]  # the free joint: 3 translations, then 3 rotations
        free = slice(first, first + 6)
        undamped = m.dof_damping[free].copy()
        m.dof_damping[free] += np.repeat([damping_N_s_per_m, damping_N_s_per_m * SETTLE_GYRATION_M2], 3)
        try:
            return self._settle_steps(duration_s, velocity_tol, acceleration_tol)
        finally:
            m.dof_damping[free] = undamped
            self.set_controls(Controls())

    def _settle_steps(self, duration_s: float, velocity_tol: float | None, acceleration_tol: float | None) -> float:
        total = int(round(duration_s / self.dt))
        if velocity_tol is None and acceleration_tol is None:
            self.step(total)
            done = total
        else:
            chunk, done = max(1, int(round(SETTLE_CHECK_S / self.dt))), 0
            while done < total:
                n = min(chunk, total - done)
                self.step(n)
                done += n
                if self.at_rest(velocity_tol, acceleration_tol):
                    break
        return done * self.dt

    def at_rest(self, velocity_tol: float | None, acceleration_tol: float | None) -> bool:
        """Every generalised velocity ``|qvel|`` (m/s, rad/s) and acceleration ``|qacc|`` of the last step within
        its tolerance (None: not checked)."""
        d = self.data
        return ((velocity_tol is None or float(np.abs(d.qvel).max()) < velocity_tol)
                and (acceleration_tol is None or float(np.abs(d.qacc).max()) < acceleration_tol))

    def hold_chassis(self, hold: bool) -> None:
        """Weld the chassis to the world where it stands (for rig tests such as the wheel rate)."""
        d, e = self.data, self.hold_eq
        d.eq_active[e] = 1 if hold else 0
        if hold:  # weld data: anchor, pose of body2 (world) in body1 (chassis), torque scale
            q = d.xquat[self.chassis_id]
            rot = d.xmat[self.chassis_id].reshape(3, 3)
            self.model.eq_data[e, 0:3] = 0.0
            self.model.eq_data[e, 3:6] = -rot.T @ d.xpos[self.chassis_id]
            self.model.eq_data[e, 6:10] = [q[0], -q[1], -q[2], -q[3]]
            self.model.eq_data[e, 10] = 1.0

    # --- read-out ---------------------------------------------------------------------------

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def speed_m_per_s(self) -> float:
        """Forward speed of the chassis (its velocity along its own x axis)."""
        d = self.data
        return float(d.qvel[0:3] @ d.xmat[self.chassis_id].reshape(3, 3)[:, 0])

    @property
    def yaw_rad(self) -> float:
        w, x, y, z = self.data.qpos[3:7].tolist()  # Python floats: the same IEEE arithmetic, less overhead
        return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))  # numpy's atan2: math.atan2 differs in the last bit

    def sensor(self, name: str) -> np.ndarray:
        return self.data.sensor(name).data.copy()

    def loop_violation_m(self) -> float:
        """Largest distance between the two sites of any closed-loop ``connect`` (m)."""
        x = self.data.site_xpos
        return max(float(np.linalg.norm(x[a] - x[b])) for a, b in self._pairs)

    @property
    def total_mass_kg(self) -> float:
        return float(self.model.body_subtreemass[self.chassis_id])


def _clip(value: float, low: float, high: float) -> float:
    """``float(np.clip(value, low, high))`` of one scalar without numpy's call overhead, bit for bit: NaN stays NaN
    and a tie keeps ``value`` (``np.clip(-0.0, 0.0, 1.0)`` is ``-0.0``)."""
    v = low if value < low else value
    return float(high if v > high else v)


def _body_inertia_tensor(model: mujoco.MjModel, body: int) -> np.ndarray:
    """A body's inertia tensor about its centre of mass in the body frame (3 x 3)."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.body_iquat[body])
    rot = rot.reshape(3, 3)
    return rot @ np.diag(model.body_inertia[body]) @ rot.T


def _slip_stiffness(p: np.ndarray, fz: float, which: str) -> float:
    """dF/d(slip) at zero slip (N per unit slip or per rad), by central difference."""
    h = 1e-4
    if which == "kappa":
        fp, fm = magic_formula(p, fz, h, 0.0)[0], magic_formula(p, fz, -h, 0.0)[0]
    else:
        fp, fm = magic_formula(p, fz, 0.0, h)[1], magic_formula(p, fz, 0.0, -h)[1]
    return float(abs(fp - fm) / (2.0 * h))
