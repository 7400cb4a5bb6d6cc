"""Cross-checks of the corner kinematics and the SLLM against MuJoCo and Pinocchio (issue 4).

* **Kinematics**: MuJoCo closes the MJCF's loops itself (:class:`LoopSolver`: Gauss-Newton on the
  ``connect`` residuals and the coil-over tendon lengths, chassis and rack held), over a grid of
  rack travel x damper compression; its site positions are compared with
  :meth:`~suspension_sim.kinematics.CornerKinematics.hardpoints`.
* **States**: open-loop runs of the :class:`~suspension_sim.simulator.Simulator` (static, steady
  cornering, braking, ISO 8608 class C road); a :class:`State` is MuJoCo's data at one instant with
  the forces the simulator applied there (public API only: one step from the saved state, then the
  state restored and ``mj_forward``).
* **Pinocchio** (:class:`PinocchioVehicle`): the same MJCF by ``buildModelAndLegacyConstraintsFromMJCF``
  (the ``connect`` loops become CONTACT_3D constraint models; the inactive rig weld is dropped). Tendons,
  contacts and joint equalities are not imported, so the coil-over force (between its two sites), the
  anti-roll bar, drive, brakes (MuJoCo's friction-loss forces), aero and the tire moments are applied
  by hand (joint damping and armature come with the model). With MuJoCo's accelerations, inverse
  dynamics and least squares on ``J^T lambda = rnea(q, v, a) - tau_known`` over the loop constraints,
  one bilateral 3-D contact per tire (at the contact point) and one generalised force for the
  steering rack's imposed position give the loop and tire forces (the system must have full column
  rank); ``rnea`` with all these as external forces then gives the joint reactions (lower ball joint,
  lower-arm hinge).
* **SLLM exact mode** (:func:`exact_inputs`): kinematics from (x_a, x_d), strut force from the load
  cell or the coil-over, the tire's Fx, Fy and moments as applied, the bodies' d'Alembert loads from
  MuJoCo's accelerations; Fz and the link forces are then compared with Pinocchio's.
* **Estimation mode** (:func:`estimation_error`): the SLLM on the runs' sensor channels alone
  (clean, 1 kHz) against the true tire load.

Conventions: MuJoCo quaternions are (w, x, y, z), Pinocchio's (x, y, z, w); a free joint's MuJoCo
velocity is (linear world, angular local), Pinocchio's (linear local, angular local), and
Pinocchio's free-flyer acceleration is the spatial one, ``R^T a - omega x v``.
"""

from __future__ import annotations

import copy
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from suspension_sim.channels import measurands
from suspension_sim.elasto import rigid
from suspension_sim.mjcf import CORNERS, build_vehicle_xml
from suspension_sim.rawrun import sensor_slices
from suspension_sim.road import RoadSpec
from suspension_sim.simulator import T_CX, T_CY, T_CZ, T_FZ, Controls, Simulator
from suspension_sim.sllm.equilibrium import (
    CornerGeometry,
    CornerLoads,
    LinkForces,
    solve,
)
from suspension_sim.sllm.estimation import wheel_load
from suspension_sim.sllm.model import CornerModel, vehicle_model
from suspension_sim.vehicle import GRAVITY_M_PER_S2, Vehicle

KINEMATIC_POINTS = {  # SLLM hardpoint -> (MuJoCo object type, name suffix)
    "uca_outer": ("site", "upper_ball"), "tie_rod_outer": ("site", "tie_rod_ball"), "wheel_center": ("site", "wheel_center"),
    "lca_outer": ("body", "upright"), "tie_rod_inner": ("body", "tie_rod"), "coilover_arm": ("site", "coilover_arm")}
PUSHROD_POINTS = {"pushrod_outer": ("site", "pushrod_load_cell"), "pushrod_inner": ("site", "rocker_pushrod")}


def compile_model(vehicle: Vehicle) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(build_vehicle_xml(vehicle))


def _chassis_frame(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chassis rotation, position and its design position: vehicle point = R^T (p - x) + x0."""
    b = model.body("chassis").id
    return data.xmat[b].reshape(3, 3).copy(), data.xpos[b].copy(), model.body_pos[b].copy()


# ---------------------------------------------------------------------------------------------
# Kinematics against MuJoCo
# ---------------------------------------------------------------------------------------------


class LoopSolver:
    """Close the MJCF's loops with MuJoCo's kinematics at given rack travel and coil-over lengths."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model, self.data = model, mujoco.MjData(model)
        m = model
        fixed = {m.joint("chassis_free").id, m.joint("rack").id} | {m.joint(f"{c}_wheel").id for c in CORNERS}
        self.dofs = np.array([d for d in range(m.nv) if m.dof_jntid[d] not in fixed])
        self.pairs = [(m.eq_obj1id[e], m.eq_obj2id[e]) for e in range(m.neq) if m.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT]
        self.tendons = [(m.site(f"{c}_coilover_arm").id, m.site(f"{c}_coilover_chassis").id) for c in CORNERS]
        self.rack_adr = m.joint("rack").qposadr[0]

    def _jac(self, site: int) -> np.ndarray:
        jac = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, jac, None, site)
        return jac

    def solve(self, rack: float, lengths: np.ndarray, tol: float = 1e-12, iterations: int = 50) -> mujoco.MjData:
        """Data with every loop closed and coil-over ``i`` of length ``lengths[i]`` (fl, fr, rl, rr)."""
        m, d = self.model, self.data
        d.qpos[self.rack_adr] = rack
        for _ in range(iterations):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)  # the Jacobians need cdof
            res, rows = [], []
            for a, b in self.pairs:
                res.append(d.site_xpos[a] - d.site_xpos[b])
                rows.append(self._jac(a) - self._jac(b))
            for (a, b), target in zip(self.tendons, lengths):
                gap = d.site_xpos[a] - d.site_xpos[b]
                length = np.linalg.norm(gap)
                res.append([length - target])
                rows.append((gap / length) @ (self._jac(a) - self._jac(b)))
            r = np.concatenate([np.ravel(x) for x in res])
            if np.abs(r).max() < tol:
                return d
            jac = np.vstack(rows)[:, self.dofs]
            step = np.zeros(m.nv)
            step[self.dofs] = -np.linalg.lstsq(jac, r, rcond=None)[0]
            mujoco.mj_integratePos(m, d.qpos, step, 1.0)
        raise RuntimeError(f"loops did not close: residual {np.abs(r).max():.3g} m after {iterations} iterations")


def kinematics_error(vehicle: Vehicle, rack_steps: int = 5, travel_steps: int = 7) -> dict[str, float]:
    """Largest distance (m) per corner between SLLM hardpoints and MuJoCo's, over rack x damper travel, on the rigid
    linkage (:func:`suspension_sim.elasto.rigid`: the SLLM's kinematics have no bushings)."""
    vehicle = rigid(vehicle)
    vm = vehicle_model(vehicle)
    solver = LoopSolver(compile_model(vehicle))
    ranges = {}
    for c, cm in vm.corners.items():
        kin = cm.kin
        lo, hi = (kin.design_coilover_length - kin.solve_batch(t).coilover_length[0] for t in
                  (kin.theta_for_travel(-cm.axle.wheel_travel_rebound_m), kin.theta_for_travel(cm.axle.wheel_travel_bump_m)))
        ranges[c] = (lo, hi)
    worst = {c: 0.0 for c in CORNERS}
    travel = vehicle.steering.rack_travel_m
    for rack in np.linspace(-travel, travel, rack_steps):
        for s in np.linspace(0.0, 1.0, travel_steps):
            x_d = {c: lo + s * (hi - lo) for c, (lo, hi) in ranges.items()}
            d = solver.solve(rack, np.array([vm.corners[c].kin.design_coilover_length - x_d[c] for c in CORNERS]))
            for c, cm in vm.corners.items():
                pts = cm.geometry_points(cm.poses(np.array([rack]), np.array([x_d[c]])))
                names = {**KINEMATIC_POINTS, **(PUSHROD_POINTS if cm.pushrod else {})}
                for key, (kind, suffix) in names.items():
                    obj = f"{c}_{suffix}"
                    world = d.site(obj).xpos if kind == "site" else d.body(obj).xpos  # chassis at design: world = vehicle frame
                    err = float(np.linalg.norm(world - cm.axle_offset - pts[key][0]))
                    worst[c] = max(worst[c], err)
    return worst


# ---------------------------------------------------------------------------------------------
# MuJoCo states
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class State:
    """MuJoCo's data at one instant after ``mj_forward`` and ``mj_rnePostConstraint``, with the
    simulator's tire truth (rows fl, fr, rl, rr) and the road normal (world) at each contact."""

    name: str
    model: mujoco.MjModel
    data: mujoco.MjData
    tires: np.ndarray
    normals: np.ndarray


@dataclass
class Run:
    """One open-loop run: its sampled states and the recorded sensors and tire truth (1 kHz)."""

    name: str
    states: list[State] = field(default_factory=list)
    sensordata: list[np.ndarray] = field(default_factory=list)
    tires: list[np.ndarray] = field(default_factory=list)
    steering: list[np.ndarray] = field(default_factory=list)


def _capture(sim: Simulator, name: str) -> State:
    m, d = sim.model, sim.data
    qpos, qvel, time = d.qpos.copy(), d.qvel.copy(), d.time
    sim.step(1)  # the kernel sets the applied forces for (qpos, qvel)
    d.qpos[:], d.qvel[:], d.time = qpos, qvel, time
    mujoco.mj_forward(m, d)
    mujoco.mj_rnePostConstraint(m, d)
    tires = sim.tire_state.copy()
    _, nx, ny, nz = sim.road.query(tires[:, T_CX], tires[:, T_CY])
    return State(name, m, copy.copy(d), tires, np.stack([nx, ny, nz], -1))


def _record(sim: Simulator, run: Run, steps: int, captures: tuple[int, ...] = ()) -> None:
    """Step ``steps`` recording sensors and tires; capture a :class:`State` after each step count in ``captures``."""
    done = 0
    for stop in sorted(set(captures) | {steps}):
        sens, tires = np.zeros((stop - done, sim.model.nsensordata)), np.zeros((stop - done, 4, sim.tire_state.shape[1]))
        sim.step_recording(stop - done, sens, tires)
        run.sensordata.append(sens)
        run.tires.append(tires)
        run.steering.append(np.full(stop - done, sim.controls[0]))
        done = stop
        if stop in captures:
            run.states.append(_capture(sim, f"{run.name}@{sim.time:.2f}s"))


def _cruise_torque(vehicle: Vehicle, speed: float) -> float:
    """Drive torque (N m) balancing aero drag and rolling resistance at ``speed``."""
    a = vehicle.aero
    drag = 0.5 * a.air_density_kg_per_m3 * a.drag_coefficient * a.frontal_area_m2 * speed**2
    tire = vehicle.rear.tire if vehicle.drivetrain.driven_axle == "rear" else vehicle.front.tire
    roll = tire.rolling_resistance * vehicle.total_mass_kg * GRAVITY_M_PER_S2
    return (drag + roll) * tire.unloaded_radius_m


def simulate_runs(vehicle: Vehicle, seconds: float = 1.0) -> list[Run]:
    """Static, steady cornering (~0.4 g), braking (~0.5 g) and class C road runs, three states each.

    The cornering run steers open loop at the neutral-steer angle ``L a_y / v^2`` for ``seconds``
    after a 1 s ramp-in; speeds suit the vehicle (12 m/s for the FS car, 20 m/s otherwise).
    """
    speed = 12.0 if vehicle.vehicle_class == "formula_student" else 20.0
    steps = int(round(seconds / 1e-3))
    runs = []
    sim = Simulator.from_schema(vehicle)
    static = Run("static")
    sim.settle(2.0)
    _record(sim, static, 200, (200,))
    runs.append(static)

    corner = Run("cornering")
    sim.reset(speed_m_per_s=speed)
    sw = vehicle.steering.ratio * vehicle.chassis.wheelbase_m * 0.4 * GRAVITY_M_PER_S2 / speed**2
    sim.set_controls(Controls(steering_wheel_angle_rad=sw, drive_torque_Nm=1.3 * _cruise_torque(vehicle, speed)))
    _record(sim, corner, 1000 + steps, tuple(1000 + steps * k // 3 for k in (1, 2, 3)))
    runs.append(corner)

    brake = Run("braking")
    sim.reset(speed_m_per_s=speed)
    sim.set_controls(Controls(brake_torque_Nm=0.5 * vehicle.total_mass_kg * GRAVITY_M_PER_S2 * vehicle.front.hardpoints.wheel_center[2]))
    _record(sim, brake, steps, tuple(steps * k // 3 for k in (1, 2, 3)))
    runs.append(brake)

    rough_sim = Simulator.from_schema(vehicle, RoadSpec(iso_class="C", length_m=256.0, width_m=12.8, seed=1))
    rough = Run("rough_road")
    rough_sim.reset(speed_m_per_s=speed)
    rough_sim.set_controls(Controls(drive_torque_Nm=_cruise_torque(vehicle, speed)))
    _record(rough_sim, rough, 500 + steps, tuple(500 + steps * k // 3 for k in (1, 2, 3)))
    runs.append(rough)
    return runs


# ---------------------------------------------------------------------------------------------
# Pinocchio
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PinocchioResult:
    """Pinocchio's forces at one state, world frame: per corner the tire force (4, 3), the forces on
    the knuckle from the upper arm, tie rod and lower ball joint, and the chassis force on the lower
    arm (dicts corner -> (3,))."""

    tire_force: np.ndarray
    links: dict[str, dict[str, np.ndarray]]


class PinocchioVehicle:
    """The vehicle's MJCF in Pinocchio, driven by MuJoCo states (module docstring)."""

    def __init__(self, vehicle: Vehicle, mj_model: mujoco.MjModel) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "vehicle.xml"
            path.write_text(build_vehicle_xml(vehicle))
            self.model, constraints = pin.buildModelAndLegacyConstraintsFromMJCF(str(path))
        self.mj = mj_model
        self.data = self.model.createData()
        self.loops = [c for c in constraints if c.type == pin.ContactType.CONTACT_3D]
        n_connect = sum(mj_model.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT for e in range(mj_model.neq))
        if len(self.loops) != n_connect:
            raise RuntimeError(f"Pinocchio imported {len(self.loops)} loop constraints, MuJoCo has {n_connect}")
        pm = self.model
        self.joint_id = {pm.names[j]: j for j in range(1, pm.njoints)}
        self.wheel_joint = {c: self.joint_id[f"{c}_wheel"] for c in CORNERS}

    # --- state conversion ---------------------------------------------------------------------

    def state(self, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pinocchio (q, v, a) of a MuJoCo state (quaternion order and free-joint frames converted)."""
        pm, m = self.model, self.mj
        q, v, a = np.zeros(pm.nq), np.zeros(pm.nv), np.zeros(pm.nv)
        for name, j in self.joint_id.items():
            jm, mj = pm.joints[j], m.joint(name)
            qa, da, iq, iv = mj.qposadr[0], mj.dofadr[0], jm.idx_q, jm.idx_v
            kind = m.jnt_type[mj.id]
            if kind == mujoco.mjtJoint.mjJNT_FREE:
                rot = d.xmat[m.jnt_bodyid[mj.id]].reshape(3, 3)
                w, vl = d.qvel[da + 3:da + 6], rot.T @ d.qvel[da:da + 3]
                q[iq:iq + 3], q[iq + 3:iq + 6], q[iq + 6] = d.qpos[qa:qa + 3], d.qpos[qa + 4:qa + 7], d.qpos[qa + 3]
                v[iv:iv + 3], v[iv + 3:iv + 6] = vl, w
                a[iv:iv + 3], a[iv + 3:iv + 6] = rot.T @ d.qacc[da:da + 3] - np.cross(w, vl), d.qacc[da + 3:da + 6]
            elif kind == mujoco.mjtJoint.mjJNT_BALL:
                q[iq:iq + 3], q[iq + 3] = d.qpos[qa + 1:qa + 4], d.qpos[qa]
                v[iv:iv + 3], a[iv:iv + 3] = d.qvel[da:da + 3], d.qacc[da:da + 3]
            else:
                q[iq], v[iv], a[iv] = d.qpos[qa], d.qvel[da], d.qacc[da]
        return q, v, a

    # --- forces ------------------------------------------------------------------------------

    def _point_jacobian(self, joint: int, point: np.ndarray) -> np.ndarray:
        """Linear (3, nv) and angular (3, nv) world Jacobians of a point fixed to ``joint``."""
        jac = pin.getJointJacobian(self.model, self.data, joint, pin.LOCAL_WORLD_ALIGNED)
        r = point - self.data.oMi[joint].translation
        return np.vstack([jac[:3] + np.cross(jac[3:].T, r).T, jac[3:]])

    def _body_joint(self, body: int) -> int:
        return self.joint_id[self.mj.joint(self.mj.body_jntadr[body]).name]

    def known_loads(self, st: State) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]]:
        """Joint-space forces and external point loads (joint, point, force, moment; world) MuJoCo applied
        at ``st``, the tire forces excepted (the tire moments about the contact point are included)."""
        m, d = self.mj, st.data
        tau = -self.model.damping * self.state(d)[1]
        loads = []
        for c in CORNERS:  # coil-over: F along the line of its sites, + pushes them apart
            arm, base = m.site(f"{c}_coilover_arm"), m.site(f"{c}_coilover_chassis")
            gap = d.site_xpos[arm.id] - d.site_xpos[base.id]
            force = d.actuator(f"{c}_coilover").force[0] * gap / np.linalg.norm(gap)
            loads.append((self._body_joint(arm.bodyid[0]), d.site_xpos[arm.id].copy(), force, np.zeros(3)))
            loads.append((self._body_joint(base.bodyid[0]), d.site_xpos[base.id].copy(), -force, np.zeros(3)))
        for k in range(m.nu):  # drive motors act on single joints
            if m.actuator_trntype[k] == mujoco.mjtTrn.mjTRN_JOINT:
                self._add_joint(tau, m.actuator_trnid[k, 0], d.actuator_force[k])
        for row in range(d.nefc):  # brakes: MuJoCo's friction-loss forces (their Jacobian row is the dof's unit vector)
            if d.efc_type[row] == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF:
                self._add_joint(tau, m.dof_jntid[int(d.efc_id[row])], d.efc_force[row])
            elif d.efc_type[row] != mujoco.mjtConstraint.mjCNSTR_EQUALITY:
                raise RuntimeError(f"state {st.name}: constraint type {d.efc_type[row]} is active (a joint limit?)")
        for j in range(m.njnt):  # anti-roll bars
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and d.qfrc_applied[m.jnt_dofadr[j]] != 0.0:
                self._add_joint(tau, j, d.qfrc_applied[m.jnt_dofadr[j]])
        chassis = m.body("chassis").id
        loads.append((self._body_joint(chassis), d.xipos[chassis].copy(), d.xfrc_applied[chassis, :3].copy(),
                      d.xfrc_applied[chassis, 3:].copy()))
        for i, c in enumerate(CORNERS):
            wheel = m.body(f"{c}_wheel").id
            f = d.xfrc_applied[wheel]
            contact = st.tires[i, T_CX:T_CZ + 1]
            loads.append((self.wheel_joint[c], contact, np.zeros(3), f[3:] - np.cross(contact - d.xipos[wheel], f[:3])))
        return tau, loads

    def _add_joint(self, tau: np.ndarray, mj_joint: int, value: float) -> None:
        tau[self.model.joints[self.joint_id[self.mj.joint(mj_joint).name]].idx_v] += value

    def solve(self, st: State) -> PinocchioResult:
        """Loop and tire forces by least squares on the inverse dynamics, joint reactions by ``rnea``."""
        pm, pd = self.model, self.data
        q, v, a = self.state(st.data)
        pin.forwardKinematics(pm, pd, q, v, a)
        pin.computeJointJacobians(pm, pd, q)
        tau_known, loads = self.known_loads(st)
        rhs = pin.rnea(pm, pd, q, v, a) - tau_known
        for joint, point, force, moment in loads:
            jac = self._point_jacobian(joint, point)
            rhs -= jac[:3].T @ force + jac[3:].T @ moment
        tires = []
        for i, c in enumerate(CORNERS):
            j = self.wheel_joint[c]
            place = pin.SE3(np.eye(3), pd.oMi[j].rotation.T @ (st.tires[i, T_CX:T_CZ + 1] - pd.oMi[j].translation))
            tires.append(pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, pm, j, place, 0, pin.SE3.Identity(),
                                                  pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))
        models = pin.StdVec_RigidConstraintModel()
        for cm in (*self.loops, *tires):
            models.append(cm)
        datas = pin.StdVec_RigidConstraintData()
        for cm in models:
            datas.append(cm.createData())
        for cm, cd in zip(models, datas):
            cm.calc(pm, pd, cd)
        columns = np.hstack([pin.getConstraintsJacobian(pm, pd, models, datas).T, self._joint_equality_columns(st)])
        lam, _, rank, _ = np.linalg.lstsq(columns, rhs, rcond=None)
        if rank < columns.shape[1]:
            raise RuntimeError(f"state {st.name}: constraint and tire forces not identifiable (rank {rank} < {columns.shape[1]})")
        # World forces on joint1 of each constraint (LOCAL: rotate by joint1's contact frame).
        forces = []
        for k, cm in enumerate(self.loops):
            frame = pd.oMi[cm.joint1_id] * cm.joint1_placement
            forces.append((cm.joint1_id, cm.joint2_id, frame.translation, frame.rotation @ lam[3 * k:3 * k + 3],
                           (pd.oMi[cm.joint2_id] * cm.joint2_placement).translation))
        tire_force = lam[3 * len(self.loops):3 * len(self.loops) + 12].reshape(4, 3)
        fext = pin.StdVec_Force()
        for _ in range(pm.njoints):
            fext.append(pin.Force.Zero())
        for joint, point, force, moment in loads:
            self._add_force(fext, joint, point, force, moment)
        for j1, j2, p1, f1, p2 in forces:
            self._add_force(fext, j1, p1, f1, np.zeros(3))
            self._add_force(fext, j2, p2, -f1, np.zeros(3))
        for i, c in enumerate(CORNERS):
            self._add_force(fext, self.wheel_joint[c], st.tires[i, T_CX:T_CZ + 1], tire_force[i], np.zeros(3))
        pin.rnea(pm, pd, q, v, a, fext)
        links = {}
        for c in CORNERS:
            upright, lower, tie, upper = (self.joint_id[f"{c}_{n}"] for n in ("lower_ball", "lower_arm", "tie_rod_inner", "upper_arm"))

            def on_knuckle(other: int) -> np.ndarray:
                return next(f if j1 == upright else -f for j1, j2, _, f, _ in forces if {j1, j2} == {upright, other})

            links[c] = {"upper": on_knuckle(upper), "tie_rod": on_knuckle(tie),
                        "lower_ball": pd.oMi[upright].rotation @ pd.f[upright].linear,
                        "hinge": pd.oMi[lower].rotation @ pd.f[lower].linear}
        return PinocchioResult(tire_force, links)

    def _joint_equality_columns(self, st: State) -> np.ndarray:
        """One unknown generalised force per active MuJoCo joint equality that fixes a joint (the
        steering rack's imposed position), which Pinocchio does not import."""
        m, cols = self.mj, []
        for e in range(m.neq):
            if m.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT and st.data.eq_active[e]:
                if m.eq_obj2id[e] >= 0:
                    raise RuntimeError(f"equality {m.equality(e).name}: a joint coupling is not supported")
                col = np.zeros(self.model.nv)
                self._add_joint(col, m.eq_obj1id[e], 1.0)
                cols.append(col)
        return np.array(cols).reshape(-1, self.model.nv).T

    def _add_force(self, fext: pin.StdVec_Force, joint: int, point: np.ndarray, force: np.ndarray, moment: np.ndarray) -> None:
        """Add a world force at a world point (and a world moment) to ``fext[joint]`` (joint frame)."""
        o = self.data.oMi[joint]
        r = o.rotation.T
        fext[joint] = fext[joint] + pin.Force(r @ force, r @ (np.cross(point - o.translation, force) + moment))


# ---------------------------------------------------------------------------------------------
# SLLM exact mode
# ---------------------------------------------------------------------------------------------


def _body_loads(m: mujoco.MjModel, d: mujoco.MjData, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """D = sum m (a - g) and H = dH/dt about the composite centre of mass of bodies ``names`` (world)."""
    ids = [m.body(n).id for n in names]
    masses = np.array([m.body_mass[i] for i in ids])
    com = masses @ np.array([d.xipos[i] for i in ids]) / masses.sum()
    force, moment = np.zeros(3), np.zeros(3)
    acc, vel = np.zeros(6), np.zeros(6)
    for i, mass in zip(ids, masses):
        mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_BODY, i, acc, 0)  # (alpha, a - g) at the CoM
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, i, vel, 0)
        rot = d.ximat[i].reshape(3, 3)
        inertia = rot @ np.diag(m.body_inertia[i]) @ rot.T
        f = mass * acc[3:]
        force += f
        moment += inertia @ acc[:3] + np.cross(vel[:3], inertia @ vel[:3]) + np.cross(d.xipos[i] - com, f)
    return force, moment


def _hinge_torque(m: mujoco.MjModel, d: mujoco.MjData, joint: str) -> float:
    """Torque on a hinge's child besides the bodies' inertia: applied + passive - armature x qacc."""
    dof = m.joint(joint).dofadr[0]
    return float(d.qfrc_applied[dof] + d.qfrc_passive[dof] - m.dof_armature[dof] * d.qacc[dof])


def exact_inputs(cm: CornerModel, st: State) -> tuple[CornerGeometry, CornerLoads]:
    """Geometry and exact-mode loads of one corner at ``st`` (module docstring), corner frame."""
    m, d = st.model, st.data
    rot, x, x0 = _chassis_frame(m, d)

    def vec(w: np.ndarray) -> np.ndarray:
        return (rot.T @ w)[None]

    def point(p: np.ndarray) -> np.ndarray:
        return vec(p - x) + x0 - cm.axle_offset

    c, i = cm.name, CORNERS.index(cm.name)
    x_a = np.array([d.qpos[m.joint("rack").qposadr[0]]])
    x_d = np.array([cm.kin.design_coilover_length - d.ten_length[m.tendon(f"{c}_coilover").id]])
    poses = cm.poses(x_a, x_d)
    contact = st.tires[i, T_CX:T_CZ + 1]
    geom = cm.geometry(poses, point(contact))
    wheel = m.body(f"{c}_wheel").id
    f = d.xfrc_applied[wheel]
    normal = st.normals[i]
    strut = d.sensor(f"{c}_pushrod_force").data[2] if cm.pushrod else d.actuator(f"{c}_coilover").force[0]
    knuckle = _body_loads(m, d, (f"{c}_upright", f"{c}_wheel"))
    lower, upper, tie = (_body_loads(m, d, (f"{c}_{n}",)) for n in ("lower_arm", "upper_arm", "tie_rod"))
    push = _body_loads(m, d, (f"{c}_pushrod",)) if cm.pushrod else (np.zeros(3), np.zeros(3))
    loads = CornerLoads(
        strut_force=np.array([strut]), fz_direction=vec(normal), fz_moment=np.zeros((1, 3)),
        tire_force=vec(f[:3] - (f[:3] @ normal) * normal), tire_moment=vec(f[3:] - np.cross(contact - d.xipos[wheel], f[:3])),
        knuckle_force=vec(knuckle[0]), knuckle_moment=vec(knuckle[1]),
        lower_arm_force=vec(lower[0]), lower_arm_moment=vec(lower[1]),
        lower_arm_torque=np.array([_hinge_torque(m, d, f"{c}_lower_arm")]),
        upper_arm_force=vec(upper[0]), upper_arm_moment=vec(upper[1]),
        upper_arm_torque=np.array([_hinge_torque(m, d, f"{c}_upper_arm")]),
        tie_rod_force=vec(tie[0]), tie_rod_moment=vec(tie[1]),
        strut_link_force=vec(push[0]), strut_link_moment=vec(push[1]))
    return geom, loads


# ---------------------------------------------------------------------------------------------
# Estimation mode and the summary
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Recording:
    """A crosscheck run as the :class:`suspension_sim.channels.SensorRecord` that :func:`measurands` reads."""

    sensordata: np.ndarray
    sensor_slices: dict[str, slice]
    controls: np.ndarray


def run_channels(vehicle: Vehicle, run: Run) -> dict[str, np.ndarray]:
    """The dataset's sensor channels of a run, noise-free at 1 kHz (:func:`suspension_sim.channels.measurands`)."""
    steering = np.concatenate(run.steering)
    controls = np.zeros((len(steering), 3))
    controls[:, 0] = steering
    return measurands(_Recording(np.concatenate(run.sensordata), sensor_slices(run.states[0].model), controls), vehicle)


def estimation_error(vehicle: Vehicle, runs: list[Run]) -> dict[str, dict[str, float]]:
    """RMS error of estimation-mode Fz against the truth, % of the static load, per run and corner."""
    static = np.concatenate(runs[0].tires)[:, :, T_FZ].mean(axis=0)
    out = {}
    for run in runs:
        err = wheel_load(vehicle, run_channels(vehicle, run)) - np.concatenate(run.tires)[:, :, T_FZ]
        out[run.name] = {c: float(100.0 * np.sqrt(np.mean(err[:, i] ** 2)) / static[i]) for i, c in enumerate(CORNERS)}
    return out


@dataclass(frozen=True)
class CornerAgreement:
    """Worst agreement of one corner over the grid and the sampled states (module docstring).

    Tire loads in % of max(|Fz|, 10 % of the corner's static load), link forces (upper arm at s1,
    tie rod at s2, lower ball joint, lower-arm hinge) in % of max(|F|, the same floor), so a link
    that carries almost nothing is judged against the corner's load; estimation mode: the largest
    RMS error of the runs in % of the static load.
    """

    kinematics_mm: float
    pinocchio_vs_mujoco_static_pct: float
    pinocchio_vs_mujoco_dynamic_pct: float
    sllm_vs_pinocchio_fz_pct: float
    sllm_vs_pinocchio_links_pct: float
    estimation_rms_pct: float


def _pct(value: float, reference: float, floor: float) -> float:
    return float(100.0 * abs(value - reference) / max(abs(reference), floor))


def crosscheck(vehicle: Vehicle) -> dict[str, CornerAgreement]:
    """Kinematics, Pinocchio vs MuJoCo, SLLM exact mode vs Pinocchio, estimation mode; per corner.

    All on the rigid linkage (:func:`suspension_sim.elasto.rigid`): the SLLM and Pinocchio's import know no
    bushings, top mounts or drop links (joint stiffness, the mount's body between coil-over and chassis)."""
    vehicle = rigid(vehicle)
    vm = vehicle_model(vehicle)
    kin = kinematics_error(vehicle)
    runs = simulate_runs(vehicle)
    pv = PinocchioVehicle(vehicle, runs[0].states[0].model)
    static = runs[0].states[0].tires[:, T_FZ]
    worst = {c: {"static": 0.0, "dynamic": 0.0, "fz": 0.0, "links": 0.0} for c in CORNERS}
    for run in runs:
        for st in run.states:
            res = pv.solve(st)
            rot = _chassis_frame(st.model, st.data)[0]
            for i, c in enumerate(CORNERS):
                floor = 0.1 * static[i]
                fz_pin = float(res.tire_force[i] @ st.normals[i])
                w = worst[c]
                key = "static" if run.name == "static" else "dynamic"
                w[key] = max(w[key], _pct(fz_pin, st.tires[i, T_FZ], floor))
                sllm = solve(*exact_inputs(vm.corners[c], st))
                w["fz"] = max(w["fz"], _pct(float(sllm.fz[0]), fz_pin, floor))
                for name, force in _sllm_links(sllm).items():
                    ref = rot.T @ res.links[c][name]
                    w["links"] = max(w["links"], float(100.0 * np.linalg.norm(force[0] - ref) / max(np.linalg.norm(ref), floor)))
    est = estimation_error(vehicle, runs)
    return {c: CornerAgreement(1e3 * kin[c], w["static"], w["dynamic"], w["fz"], w["links"],
                               max(e[c] for e in est.values())) for c, w in worst.items()}


def _sllm_links(f: LinkForces) -> dict[str, np.ndarray]:
    return {"upper": f.upper, "tie_rod": f.tie_rod, "lower_ball": f.lower_ball, "hinge": f.hinge_front + f.hinge_rear}
