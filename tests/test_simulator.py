"""Full-vehicle simulation: robustness, static equilibrium, loop closure, wheel rate, driving."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from suspension_sim import elasto
from suspension_sim.control import SpeedController
from suspension_sim.mjcf import CORNERS, mjcf_dir
from suspension_sim.road import RoadSpec
from suspension_sim.simulator import T_FX, T_FY, T_FZ, TIRE_COLUMNS, Controls, Simulator
from suspension_sim.validate import effective_unsprung_mass_kg, rough_road_check, static_checks, wheel_rate_checks
from suspension_sim.vehicle import GRAVITY_M_PER_S2, vehicle_names


def _warnings(sim: Simulator) -> int:
    return int(sum(w.number for w in sim.data.warning))


@pytest.mark.parametrize("name", vehicle_names())
def test_survives_noisy_controls_without_warnings(family, name):
    v = family[name]
    sim = Simulator(v, RoadSpec(iso_class="B", length_m=128.0, width_m=12.8, seed=3))
    sim.reset(speed_m_per_s=10.0)
    rng = np.random.default_rng(0)
    for _ in range(200):  # 2 s, controls changed every 10 ms
        sim.set_controls(Controls(steering_wheel_angle_rad=rng.uniform(-0.5, 0.5) * v.steering.max_steering_wheel_angle_rad * 0.3,
                                  drive_torque_Nm=rng.uniform(0.0, 0.5) * v.drivetrain.max_drive_torque_Nm,
                                  brake_torque_Nm=rng.uniform(0.0, 0.2) * v.brakes.max_torque_Nm))
        sim.step(10)
    assert _warnings(sim) == 0
    assert np.all(np.isfinite(sim.data.qpos)) and np.all(np.isfinite(sim.data.qvel))
    assert np.all(sim.tire_state[:, T_FZ] >= 0.0)
    assert sim.loop_violation_m() < 2e-4


@pytest.mark.parametrize("name", vehicle_names())
def test_static_loads_and_loop_closure_at_rest(family, name):
    for check in static_checks(family[name]):
        assert check.passed, check


@pytest.mark.parametrize("name", vehicle_names())
def test_loop_closure_on_a_class_c_road_at_20_m_per_s(family, name):
    check = rough_road_check(family[name])
    assert check.passed, check


@pytest.mark.parametrize("name", vehicle_names())
def test_wheel_rate_matches_spring_rate_times_motion_ratio_squared(family, name):
    for check in wheel_rate_checks(family[name]):
        assert check.passed, check


@pytest.mark.parametrize("name", ["fs_car", "compact", "large_suv"])
def test_straight_at_20_m_per_s_holds_speed_and_heading(family, name):
    v = family[name]
    sim = Simulator(v)
    sim.reset(speed_m_per_s=20.0)
    driver = SpeedController(v)
    speeds, yaws = [], []
    for _ in range(1000):  # 10 s at the 100 Hz driver rate
        sim.set_controls(driver.controls(20.0, sim.speed_m_per_s, 0.01))
        sim.step(10)
        speeds.append(sim.speed_m_per_s)
        yaws.append(sim.yaw_rad)
    speeds = np.array(speeds[100:])  # after the first second
    assert np.max(np.abs(speeds - 20.0)) < 0.5
    assert np.max(np.abs(np.degrees(yaws))) < 0.5


@pytest.mark.parametrize("name", vehicle_names())
def test_truth_loads_are_steady_at_30_m_per_s_on_a_smooth_road(family, name):
    """No once-per-revolution shake: the wheels are balanced about their cambered and toed spin axes."""
    v = family[name]
    sim = Simulator(v, RoadSpec(iso_class=None, length_m=512.0, width_m=12.8))
    sim.reset(speed_m_per_s=30.0)
    driver = SpeedController(v)
    sensors, tires = np.zeros((10, sim.model.nsensordata)), np.zeros((10, 4, len(TIRE_COLUMNS)))
    fz = []
    for k in range(500):  # 3 s to settle, then 2 s (25 to 50 wheel revolutions) measured
        sim.set_controls(driver.controls(30.0, sim.speed_m_per_s, 0.01))
        sim.step_recording(10, sensors, tires)
        if k >= 300:
            fz.append(tires[:, :, T_FZ].copy())
    std = np.concatenate(fz).std(axis=0)
    assert np.all(std < 1.0), f"truth-load std per wheel {np.round(std, 2)} N"


@pytest.mark.parametrize(("name", "corner"), [("midsize_sedan", "fl"), ("fs_car", "rr")])
def test_effective_unsprung_mass_is_the_mass_of_the_wheel_hop(family, name, corner):
    """A free vibration of the corner on a vertical spring at the wheel centre (chassis welded, no
    gravity, no coil-over) has the frequency sqrt(k / m_eff); the bushings' torsion (a road car's) is a
    spring in parallel, their slides are far stiffer."""
    model = mujoco.MjModel.from_xml_path(str(mjcf_dir(name) / "vehicle.xml"))
    model.opt.gravity[:] = 0.0
    model.opt.timestep = 2e-4
    model.tendon_stiffness[:] = 0.0
    model.tendon_damping[:] = 0.0
    model.dof_damping[:] = 0.0
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    hold = model.equality("chassis_hold").id
    chassis = model.body("chassis").id
    data.eq_active[hold] = 1
    model.eq_data[hold, 3:6] = -data.xmat[chassis].reshape(3, 3).T @ data.xpos[chassis]
    model.eq_data[hold, 6:11] = [1.0, 0.0, 0.0, 0.0, 1.0]
    wheel = model.body(f"{corner}_wheel").id
    z0, k = data.xpos[wheel, 2], 2.5e5
    data.qvel[model.joint(f"{corner}_lower_arm").dofadr[0]] = 0.05
    z = np.zeros(10000)
    for i in range(len(z)):
        data.xfrc_applied[wheel, 2] = -k * (data.xpos[wheel, 2] - z0)
        mujoco.mj_step(model, data)
        z[i] = data.xpos[wheel, 2] - z0
    up = np.flatnonzero((z[:-1] < 0.0) & (z[1:] >= 0.0))
    frequency = (len(up) - 1) / ((up[-1] - up[0]) * model.opt.timestep)
    m_eff = effective_unsprung_mass_kg(family[name], corner)
    k_bushings = elasto.bushing_wheel_rate_N_per_m(family[name].axles["front" if corner[0] == "f" else "rear"], steered=corner[0] == "f")
    assert (k + k_bushings) / (2.0 * np.pi * frequency) ** 2 == pytest.approx(m_eff, rel=5e-3)
    assert 0.85 * family[name].axles["front" if corner[0] == "f" else "rear"].unsprung_mass_kg < m_eff


def test_braked_car_stands_on_a_grade_and_tires_carry_the_slope_force(family):
    """Equilibrium on a 6 % grade: the tire forces balance m g exactly, the car does not creep."""
    v = family["compact"]
    grade = 0.06
    sim = Simulator(v, RoadSpec(iso_class=None, elevation=((-200.0, -200.0 * grade), (200.0, 200.0 * grade))))
    sim.reset()
    sim.settle(4.0)
    x0 = sim.data.qpos[0]
    sim.set_controls(Controls(brake_torque_Nm=v.brakes.max_torque_Nm))
    sim.step(2000)
    assert abs(sim.data.qpos[0] - x0) < 1e-3
    theta = np.arctan(grade)
    t = sim.tire_state
    # The tire forces as applied (world frame): with toe (static and compliance steer) each tire's Fx and Fy
    # are not along the slope and across it, and the standing tires carry lateral preloads of opposite sign.
    f = sim.data.xfrc_applied[[sim.model.body(f"{c}_wheel").id for c in CORNERS], :3]
    weight = sim.total_mass_kg * GRAVITY_M_PER_S2
    np.testing.assert_allclose(f.sum(axis=0), [0.0, 0.0, weight], atol=2e-3 * weight)
    assert t[:, T_FZ].sum() == pytest.approx(weight * np.cos(theta), rel=2e-3)  # the truth loads, along the road normal
    assert t[:, T_FX].sum() == pytest.approx(weight * np.sin(theta), rel=0.05)  # pushing up the slope


def test_positive_steering_turns_left_and_loads_the_right_wheels(family):
    v = family["fs_car"]
    sim = Simulator(v)
    sim.reset(speed_m_per_s=12.0)
    sim.set_controls(Controls(steering_wheel_angle_rad=0.5, drive_torque_Nm=100.0))
    sim.step(3000)
    assert sim.yaw_rad > 0.3
    fz = sim.tire_state[:, T_FZ]
    assert fz[1] > fz[0] and fz[3] > fz[2]
    assert sim.tire_state[:, T_FY].sum() > 0.0  # the side force points into the turn (left)


def test_drive_torque_accelerates_as_newton_says(family):
    v = family["compact"]
    sim = Simulator(v)
    sim.reset(speed_m_per_s=5.0)
    torque = 1000.0
    sim.set_controls(Controls(drive_torque_Nm=torque))
    sim.step(500)
    v0, t0 = sim.speed_m_per_s, sim.time
    sim.step(1000)
    accel = (sim.speed_m_per_s - v0) / (sim.time - t0)
    radius = v.front.hardpoints.wheel_center[2]
    expected = torque / radius / sim.total_mass_kg
    # Rolling resistance, drag and wheel inertia take a few per cent.
    assert 0.85 * expected < accel < 1.0 * expected


def test_pulls_away_from_standstill_and_stops_again(family):
    v = family["fs_car"]
    sim = Simulator(v)
    sim.settle(1.0)
    sim.set_controls(Controls(drive_torque_Nm=400.0))
    sim.step(2000)
    moving = sim.speed_m_per_s
    assert moving > 3.0
    sim.set_controls(Controls(brake_torque_Nm=v.brakes.max_torque_Nm))
    sim.step(3000)
    assert abs(sim.speed_m_per_s) < 0.01
    assert np.all(np.isfinite(sim.tire_state))


@pytest.mark.parametrize("name", ["compact", "fs_car"])
def test_settle_to_tolerance_comes_to_rest_with_the_static_loads_of_the_fixed_settle(name):
    """Settling until every |qvel| and |qacc| is within tolerance stops early, at rest, and gives the tire
    loads of the fixed 2 s settle within 0.1 %; they carry the car's weight."""
    from scenarios.runner import SETTLE_ACCELERATION_TOL, SETTLE_S, SETTLE_VELOCITY_TOL
    from suspension_sim.vehicle import load_vehicle

    vehicle = load_vehicle(name)
    fixed = Simulator(vehicle, RoadSpec(iso_class=None))
    assert fixed.settle(SETTLE_S) == pytest.approx(SETTLE_S)
    settled = Simulator(vehicle, RoadSpec(iso_class=None))
    t = settled.settle(SETTLE_S, SETTLE_VELOCITY_TOL, SETTLE_ACCELERATION_TOL)
    assert 0.0 < t < SETTLE_S and settled.at_rest(SETTLE_VELOCITY_TOL, SETTLE_ACCELERATION_TOL)
    assert np.abs(settled.data.qvel).max() < SETTLE_VELOCITY_TOL
    assert not Simulator(vehicle, RoadSpec(iso_class=None)).at_rest(SETTLE_VELOCITY_TOL, SETTLE_ACCELERATION_TOL)  # design pose: not at rest
    fz, fz_fixed = settled.tire_state[:, T_FZ], fixed.tire_state[:, T_FZ]
    np.testing.assert_allclose(fz, fz_fixed, rtol=1e-3)
    assert fz.sum() == pytest.approx(settled.total_mass_kg * GRAVITY_M_PER_S2, rel=0.01)


@pytest.mark.parametrize("name", ["compact", "fs_car"])
def test_damping_the_chassis_while_it_settles_reaches_the_same_rest_sooner(name):
    """Damping on the chassis's free joint (the runner's SETTLE_DAMPING_N_S_PER_M) is a force on a velocity that is
    zero at rest: the car comes to rest in less time than without it, with the loads of a long fixed settle
    (within 0.05 %), and the model's damping is its own again afterwards."""
    from scenarios.runner import SETTLE_ACCELERATION_TOL, SETTLE_DAMPING_N_S_PER_M, SETTLE_S, SETTLE_VELOCITY_TOL
    from suspension_sim.vehicle import load_vehicle

    vehicle = load_vehicle(name)
    long = Simulator(vehicle, RoadSpec(iso_class=None))
    long.settle(6.0)
    plain = Simulator(vehicle, RoadSpec(iso_class=None))
    t_plain = plain.settle(SETTLE_S, SETTLE_VELOCITY_TOL, SETTLE_ACCELERATION_TOL)
    damped = Simulator(vehicle, RoadSpec(iso_class=None))
    own = damped.model.dof_damping.copy()
    t_damped = damped.settle(SETTLE_S, SETTLE_VELOCITY_TOL, SETTLE_ACCELERATION_TOL, SETTLE_DAMPING_N_S_PER_M)
    assert t_damped < 0.8 * t_plain and damped.at_rest(SETTLE_VELOCITY_TOL, SETTLE_ACCELERATION_TOL)
    np.testing.assert_array_equal(damped.model.dof_damping, own)
    np.testing.assert_allclose(damped.tire_state[:, T_FZ], long.tire_state[:, T_FZ], rtol=5e-4)


def test_scalar_clip_is_numpy_clip_bit_for_bit() -> None:
    """set_controls limits the driver's inputs with _clip: the same floats as np.clip, signed zeros and NaN included."""
    from suspension_sim.simulator import _clip

    values = [math.nan, -0.0, 0.0, -1.0, 1.0, 0.5, -2.0, 2.0, math.inf, -math.inf, 5e-324]
    bounds = [-1.0, -0.0, 0.0, 1.0]
    for v in values:
        for lo in bounds:
            for hi in (b for b in bounds if b >= lo):
                assert repr(_clip(v, lo, hi)) == repr(float(np.clip(v, lo, hi))), (v, lo, hi)
