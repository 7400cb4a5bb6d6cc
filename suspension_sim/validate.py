"""Vehicle validation checks: static loads, loop closure, wheel rates.

* static: tire loads sum to the model's weight (0.1 %), front/rear axle loads equal
  ``m g b / L`` and ``m g a / L`` from the schema's CG (1 %), left equals right (0.5 %), or, for a
  sprung CG off the centre line (a laden instance), the loads' moment about the centre line
  ``sum Fz_i y_i`` equals ``m_s g y_cg`` (0.5 % of ``m g`` times half the track);
* loop closure: the largest ``connect`` violation at rest (0.05 mm) and over 10 s at 20 m/s on an
  ISO 8608 class C road (0.2 mm);
* wheel rate: the chassis lifted clear of the road and welded to the world, the opposite arm
  locked, a vertical force at the wheel centre stepped through five levels around the load that
  holds the corner at design height (:func:`design_corner_load_N`); the slope of force against wheel-centre height must equal the rate from the hardpoints,
  ``k MR^2 + F_s dMR/dz + k_arb (dtheta/dz)^2`` (3 %), with bushings, top mount and drop links
  (:mod:`suspension_sim.elasto`): ``k`` the coil spring in series with the top mount, ``k_arb`` the
  bar in series with its drop links, plus the bushings' torsional rate ``2 k_t ((dtheta_l/dz)^2 +
  (dtheta_u/dz)^2)`` in parallel. The loop-closure checks run on the model with its bushings.

:func:`corner_frequencies` gives the ride and wheel-hop figures of the model READMEs from the
compiled model's effective unsprung mass (:func:`effective_unsprung_mass_kg`).

``in_memory`` builds the model from the schema without writing MJCF (for as-built instances,
:mod:`suspension_sim.variation`); else a non-family vehicle's MJCF goes to the cache.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from suspension_sim import elasto
from suspension_sim.control import SpeedController
from suspension_sim.kinematics import CornerKinematics
from suspension_sim.mjcf import mjcf_dir
from suspension_sim.road import RoadSpec
from suspension_sim.simulator import T_CY, T_FZ, Simulator
from suspension_sim.vehicle import GRAVITY_M_PER_S2, Vehicle


@dataclass(frozen=True)
class Check:
    name: str
    value: float
    limit: float
    unit: str

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.value) and abs(self.value) <= self.limit)

    def to_dict(self) -> dict[str, object]:
        return {**asdict(self), "passed": self.passed}


def _pct(value: float, reference: float) -> float:
    return 100.0 * (value - reference) / reference


SETTLE_MORE_S = 12  # further 1 s settles, at most, until the loads carry the weight within 0.01 %


def _simulator(vehicle: Vehicle, road: RoadSpec | None = None, in_memory: bool = False) -> Simulator:
    return Simulator.from_schema(vehicle, road) if in_memory else Simulator(vehicle, road)


def static_checks(vehicle: Vehicle, in_memory: bool = False) -> list[Check]:
    sim = _simulator(vehicle, in_memory=in_memory)
    weight = sim.total_mass_kg * GRAVITY_M_PER_S2
    sim.settle(3.0)
    for _ in range(SETTLE_MORE_S):  # a laden instance drops far from its design height and settles slower
        if abs(sim.tire_state[:, T_FZ].sum() - weight) <= 1e-4 * weight:
            break
        sim.settle(1.0)
    fz = sim.tire_state[:, T_FZ]
    front_ref, rear_ref = vehicle.static_axle_loads_N()
    left, right = fz[0] + fz[2], fz[1] + fz[3]
    c = vehicle.chassis
    if c.cg_left_of_centre_m == 0.0:
        lateral = Check("static_left_right_load_error", _pct(left, right), 0.5, "%")
    else:
        moment = float(fz @ sim.tire_state[:, T_CY] - sim.data.qpos[1] * fz.sum())
        half_track = (vehicle.front.track_m + vehicle.rear.track_m) / 4.0
        expected = c.sprung_mass_kg * GRAVITY_M_PER_S2 * c.cg_left_of_centre_m
        lateral = Check("static_lateral_moment_error", 100.0 * (moment - expected) / (weight * half_track), 0.5, "%")
    return [
        Check("static_total_load_error", _pct(fz.sum(), weight), 0.1, "%"),
        Check("static_front_axle_load_error", _pct(fz[0] + fz[1], front_ref), 1.0, "%"),
        Check("static_rear_axle_load_error", _pct(fz[2] + fz[3], rear_ref), 1.0, "%"),
        lateral,
        Check("loop_violation_static", 1e3 * sim.loop_violation_m(), 0.05, "mm"),
    ]


def rough_road_check(vehicle: Vehicle, speed_m_per_s: float = 20.0, duration_s: float = 10.0, seed: int = 0, in_memory: bool = False) -> Check:
    """Largest loop violation driving straight at ``speed`` on an ISO class C road."""
    road = RoadSpec(iso_class="C", length_m=512.0, width_m=12.8, seed=seed)
    sim = _simulator(vehicle, road, in_memory)
    sim.reset(speed_m_per_s=speed_m_per_s)
    driver = SpeedController(vehicle)
    worst = 0.0
    steps_per_update = 10
    for _ in range(int(duration_s / (sim.dt * steps_per_update))):
        sim.set_controls(driver.controls(speed_m_per_s, sim.speed_m_per_s, sim.dt * steps_per_update))
        sim.step(steps_per_update)
        worst = max(worst, sim.loop_violation_m())
    return Check("loop_violation_rough_road", 1e3 * worst, 0.2, "mm")


def measured_wheel_rate(vehicle: Vehicle, axle: str, levels_m: tuple[float, ...] = (-0.008, -0.004, 0.0, 0.004, 0.008),
                        in_memory: bool = False) -> float:
    """Wheel rate (N/m) of the left corner of ``axle`` on a virtual rig (module docstring).

    The opposite lower arm is locked at its design angle, as a single-wheel bump with the other
    wheel on the ground, so the anti-roll bar twists by the pushed arm's angle alone.
    """
    left, right = ("fl", "fr") if axle == "front" else ("rl", "rr")
    sim = _simulator(vehicle, in_memory=in_memory)
    m, d = sim.model, sim.data
    d.qpos[2] += 0.5  # lift the car clear of the road, then hold it there
    mujoco.mj_forward(m, d)
    sim.hold_chassis(True)
    lock = m.joint(f"{right}_lower_arm").id
    m.jnt_range[lock] = [-1e-9, 1e-9]
    m.jnt_solref[lock] = [2.0 * m.opt.timestep, 1.0]
    upright, wheel = m.body(f"{left}_upright").id, m.body(f"{left}_wheel").id
    expected = expected_wheel_rate(vehicle, axle)
    preload = design_corner_load_N(vehicle, axle)
    z0 = float(d.xpos[wheel, 2])
    forces, heights = [], []
    for dz in levels_m:
        force = preload + expected * dz
        for _ in range(8):  # re-apply the force at the current wheel centre while settling
            lever = d.xpos[wheel] - d.xipos[upright]
            d.xfrc_applied[upright, 0:3] = [0.0, 0.0, force]
            d.xfrc_applied[upright, 3:6] = np.cross(lever, [0.0, 0.0, force])
            sim.step(150)
        forces.append(force)
        heights.append(float(d.xpos[wheel, 2]) - z0)
    return float(np.polyfit(heights, forces, 1)[0])


def design_corner_load_N(vehicle: Vehicle, axle: str) -> float:
    """Vertical wheel force that holds a corner at its design height: coil-over force there times the motion ratio,
    plus the unsprung weight (the corner's static load for the trimmed nominal car; less than it for a laden instance)."""
    a = vehicle.axles[axle]
    kin = CornerKinematics(a, steered=axle == "front")
    coil = a.spring_rate_N_per_m * (a.spring_free_length_m - kin.solve(0.0).coilover_length) + a.damper.gas_force_N
    return coil * kin.motion_ratio() + a.unsprung_mass_kg * GRAVITY_M_PER_S2


def expected_wheel_rate(vehicle: Vehicle, axle: str, dz: float = 1e-3) -> float:
    """Single-wheel rate at design from the hardpoint kinematics (N/m).

    Virtual work on the corner: ``F_w = F_s MR(z)`` with the spring force ``F_s`` and the motion
    ratio ``MR = -dL/dz``, so ``dF_w/dz = k MR^2 + F_s dMR/dz`` (the second term: the spring's
    preload and the damper's gas force times the change of its installation ratio), plus
    ``k_arb (dtheta/dz)^2`` from the anti-roll bar with the other arm held.
    """
    a = vehicle.axles[axle]
    kin = CornerKinematics(a, steered=axle == "front")
    mr = kin.motion_ratio()
    design = kin.solve(0.0).coilover_length
    preload = a.spring_rate_N_per_m * (a.spring_free_length_m - design) + a.damper.gas_force_N
    lengths = [kin.solve(kin.theta_for_travel(h)).coilover_length for h in (-dz, 0.0, dz)]
    dmr_dz = -(lengths[2] - 2.0 * lengths[1] + lengths[0]) / dz**2
    return (elasto.series_spring_rate_N_per_m(a) * mr**2 + preload * dmr_dz + elasto.effective_arb_Nm_per_rad(a) * kin.lower_arm_rate() ** 2
            + elasto.bushing_wheel_rate_N_per_m(a, steered=axle == "front"))


def wheel_rate_checks(vehicle: Vehicle, in_memory: bool = False) -> list[Check]:
    out = []
    for axle in ("front", "rear"):
        measured = measured_wheel_rate(vehicle, axle, in_memory=in_memory)
        out.append(Check(f"wheel_rate_error_{axle}", _pct(measured, expected_wheel_rate(vehicle, axle)), 3.0, "%"))
    return out


def effective_unsprung_mass_kg(vehicle: Vehicle, corner: str = "fl", model: mujoco.MjModel | None = None) -> float:
    """Vertical mass at the wheel centre of ``corner`` in the compiled MJCF, chassis and rack held (kg).

    ``1 / m = J P J^T`` with ``J`` the vertical row of the wheel centre's Jacobian and ``P`` the
    mobility of the corner's joints under its closed loops, ``P = M^-1 - M^-1 G^T (G M^-1 G^T)^-1 G M^-1``
    (``M`` the joint-space inertia with the joint armatures, ``G`` the Jacobian of the corner's
    ``connect`` constraints). It is the wheel, the upright and the share of the arms, tie rod and
    pushrod that moves with the wheel centre: less than ``unsprung_mass_kg``, as the links pivot on
    the chassis. The wheel spins freely (its spin inertia does not count). Bushings and top mounts are held
    (their joints left out): the figure is the rigid linkage's.
    """
    if model is None:
        model = mujoco.MjModel.from_xml_path(str(mjcf_dir(vehicle.name) / "vehicle.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # qpos0 is the design pose
    dofs = [i for i in range(model.nv) if (name := model.joint(model.dof_jntid[i]).name).startswith(f"{corner}_")
            and "_bushing_" not in name and not name.endswith("_top_mount")]
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    rows = []
    for e in range(model.neq):
        if model.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT and model.equality(e).name.startswith(f"{corner}_"):
            pair = []
            for site in (model.eq_obj1id[e], model.eq_obj2id[e]):
                mujoco.mj_jacSite(model, data, jacp, jacr, site)
                pair.append(jacp.copy())
            rows.append(pair[0] - pair[1])
    g = np.vstack(rows)[:, dofs]
    wheel = model.body(f"{corner}_wheel").id
    mujoco.mj_jacBody(model, data, jacp, jacr, wheel)
    j = jacp[2, dofs]
    minv = np.linalg.inv(full[np.ix_(dofs, dofs)])
    gm = g @ minv
    mobility = minv - gm.T @ np.linalg.solve(gm @ g.T, gm)
    return float(1.0 / (j @ mobility @ j))


@dataclass(frozen=True)
class CornerFrequencies:
    """Quarter-car figures of one axle's corner (the model README's rows)."""

    wheel_rate_N_per_m: float  # k MR^2 at design (spring only: no bar, no preload term)
    tire_rate_N_per_m: float
    ride_rate_N_per_m: float  # wheel rate in series with the tire
    unsprung_mass_kg: float  # effective, at the wheel centre (effective_unsprung_mass_kg)
    sprung_mass_kg: float  # the corner's static load / g less the effective unsprung mass
    ride_frequency_hz: float  # sqrt(ride rate / sprung mass) / 2 pi
    wheel_hop_frequency_hz: float  # sqrt((wheel rate + tire rate) / unsprung mass) / 2 pi
    damping_ratio_bump: float  # low-speed damper slope x MR^2 / (2 sqrt(ride rate x sprung mass))
    damping_ratio_rebound: float


def corner_frequencies(vehicle: Vehicle, axle: str, model: mujoco.MjModel | None = None) -> CornerFrequencies:
    """Ride and wheel-hop frequencies and damping ratios of ``axle`` with the model's effective unsprung mass."""
    a = vehicle.axles[axle]
    mr = CornerKinematics(a, steered=axle == "front").motion_ratio()
    k_wheel, k_tire = a.spring_rate_N_per_m * mr**2, a.tire.vertical_stiffness_N_per_m
    k_ride = k_wheel * k_tire / (k_wheel + k_tire)
    m_u = effective_unsprung_mass_kg(vehicle, "fl" if axle == "front" else "rl", model)
    m_s = vehicle.static_axle_loads_N()[0 if axle == "front" else 1] / 2.0 / GRAVITY_M_PER_S2 - m_u
    d = a.damper
    zeta = [forces[1] / vel[1] * mr**2 / (2.0 * np.sqrt(k_ride * m_s))
            for vel, forces in ((d.bump_velocity_m_per_s, d.bump_force_N), (d.rebound_velocity_m_per_s, d.rebound_force_N))]
    return CornerFrequencies(k_wheel, k_tire, k_ride, m_u, m_s, float(np.sqrt(k_ride / m_s) / (2.0 * np.pi)),
                             float(np.sqrt((k_wheel + k_tire) / m_u) / (2.0 * np.pi)), float(zeta[0]), float(zeta[1]))


def validate_vehicle_model(vehicle: Vehicle, in_memory: bool = False) -> list[Check]:
    """All checks of one vehicle (nominal or an as-built instance), in table order."""
    return static_checks(vehicle, in_memory) + [rough_road_check(vehicle, in_memory=in_memory)] + wheel_rate_checks(vehicle, in_memory)


def pinocchio_checks(vehicle: Vehicle) -> list[Check]:
    """Per corner (:func:`suspension_sim.crosscheck.crosscheck`): SLLM kinematics vs MuJoCo's loop
    closure (0.1 mm), Pinocchio vs MuJoCo tire load static (0.1 %) and dynamic (1 %), SLLM exact mode
    vs Pinocchio tire load and link forces (0.5 %)."""
    from suspension_sim.crosscheck import crosscheck

    out = []
    for c, a in crosscheck(vehicle).items():
        out += [Check(f"{c}_kinematics_error", a.kinematics_mm, 0.1, "mm"),
                Check(f"{c}_pinocchio_vs_mujoco_fz_static", a.pinocchio_vs_mujoco_static_pct, 0.1, "%"),
                Check(f"{c}_pinocchio_vs_mujoco_fz_dynamic", a.pinocchio_vs_mujoco_dynamic_pct, 1.0, "%"),
                Check(f"{c}_sllm_vs_pinocchio_fz", a.sllm_vs_pinocchio_fz_pct, 0.5, "%"),
                Check(f"{c}_sllm_vs_pinocchio_links", a.sllm_vs_pinocchio_links_pct, 0.5, "%")]
    return out
