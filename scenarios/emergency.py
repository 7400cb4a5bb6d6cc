"""Emergency manoeuvres for the road cars: avoidance, distraction, braking and the NHTSA / FMVSS
open-loop steering tests.

* ``double_lane_change``: ISO 3888-2 obstacle avoidance through its cones, throttle released at
  the lane 1 entry (as the standard asks), closed-loop with a quick, alert driver.
* ``distracted_driving``: lane keeping, the driver looks away and the car drifts right onto a
  rough shoulder over an edge drop; late, the driver jerks the wheel left (overcorrects) and then
  recovers in closed loop: a large roll reversal that unloads wheels without rolling the car.
* ``emergency_braking``: straight-line full braking from 100 km/h (the car's ABS, or a slip limiter
  without it).
* ``fishhook`` (NHTSA) and ``sine_with_dwell`` (FMVSS 126): steering-robot programs with the
  amplitude 6.5 times the steering-wheel angle that gives 0.3 g in a slowly increasing steer at
  80 km/h (13.5 deg/s ramp; linear fit over 0.1-0.375 g, as NHTSA does).

Road classes (ISO 8608), drawn per road seed (:meth:`scenarios.registry.Scenario.road_class_of`):

* :data:`PUBLIC_ROAD` (A 25 %, B 45 %, C 30 %) for the avoidance manoeuvres that happen in
  traffic, ``double_lane_change`` and ``emergency_braking``: motorway to worn secondary road.
* :data:`SHOULDER` (B 20 %, C 50 %, D 30 %) for ``distracted_driving``: the car leaves the lane
  onto an unpaved or broken shoulder; the one random surface covers lane and shoulder, so its class
  is the shoulder's, and the edge drop and potholes come on top.
* :data:`PROVING_GROUND` (A 60 %, B 40 %) for ``fishhook`` and ``sine_with_dwell``: NHTSA and
  FMVSS 126 run them on a proving ground's smooth, uniform pavement.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict

import numpy as np

from scenarios.courses import RoadPath, Straight, cone_positions, iso3888_2_gates, iso3888_2_path
from scenarios.driver import (
    DRIVER_DT_S,
    BrakingDriver,
    DistractedDriver,
    DriverParams,
    OpenLoopDriver,
    PathDriver,
    SpeedController,
    fishhook_program,
    road_wheel_angle_rad,
    sine_with_dwell_program,
)
from scenarios.registry import Scenario, ScenarioRun, draw, front_axle_pose, register, road_for, road_seed
from suspension_sim.road import RoadEvent, RoadSpec
from suspension_sim.simulator import Simulator
from suspension_sim.vehicle import GRAVITY_M_PER_S2, Vehicle

KMH = 1.0 / 3.6
LANE_WIDTH_M = 3.5
ALERT_DRIVER = DriverParams(preview_time_s=0.35, min_lookahead_m=2.0, reaction_delay_s=0.1, max_steering_rate_rad_per_s=15.0,
                            prediction_time_s=0.12)
PUBLIC_ROAD = (("A", 0.25), ("B", 0.45), ("C", 0.30))
SHOULDER = (("B", 0.20), ("C", 0.50), ("D", 0.30))
PROVING_GROUND = (("A", 0.60), ("B", 0.40))
STARTLED_DRIVER = DriverParams(preview_time_s=0.45, min_lookahead_m=2.0, reaction_delay_s=0.05, max_steering_rate_rad_per_s=12.0,
                               prediction_time_s=0.05)


def _straight(length_m: float, x0_m: float = 0.0) -> RoadPath:
    return RoadPath.from_segments([Straight(length_m)], x_m=x0_m)


def _lead_in_start(vehicle: Vehicle, path: RoadPath, s_m: float) -> tuple[float, float, float]:
    x, y, h, _ = path.sample(s_m)
    return front_axle_pose(vehicle, float(x), float(y), float(h))


# --- double lane change ----------------------------------------------------------------------


def _double_lane_change(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    seed = road_seed(rng)
    p = sc.params
    left = bool(rng.integers(2))
    ch = vehicle.chassis
    gates = iso3888_2_gates(ch.body_width_m, left=left)
    margin = draw(rng, p["cone_margin_m"])
    path = iso3888_2_path(gates, ch.cg_behind_front_axle_m, ch.wheelbase_m - ch.cg_behind_front_axle_m, ch.body_width_m,
                          margin, lead_in_m=p["lead_in_m"])
    # Entry speed: the planned path needs the drawn peak lateral acceleration, within the band.
    planned_g = draw(rng, p["planned_lateral_acceleration_g"])
    k_max = float(np.abs(path.curvature_per_m).max())
    speed = float(np.clip(math.sqrt(planned_g * GRAVITY_M_PER_S2 / k_max), *sc.speed_band_m_per_s))
    params = ALERT_DRIVER.sample(rng, 0.1)
    coast = float(path.lateral_error_and_heading(gates[0].x_start_m, 0.0)[2])
    driver = PathDriver(vehicle, path, np.full(path.s_m.shape, speed), params, coast_from_s_m=coast)
    x, y, yaw = _lead_in_start(vehicle, path, p["start_s_m"])
    road = road_for(path.bounds_m(), sc.road_class_of(seed), seed, sc.mu)
    return ScenarioRun(road, x, y, yaw, speed, driver, sc.duration_s,
                       {"entry_speed_m_per_s": speed, "left_first": left, "cone_margin_m": margin,
                        "planned_lateral_acceleration_g": speed**2 * k_max / GRAVITY_M_PER_S2, "road_seed": seed,
                        "driver": params.to_dict(), "gates": [asdict(g) for g in gates],
                        "cones_xy_m": cone_positions(gates).tolist(), "vehicle_width_m": ch.body_width_m})


register(Scenario(
    name="double_lane_change", group="emergency",
    description="ISO 3888-2 obstacle avoidance (moose test) through its cone lanes, throttle released at lane 1.",
    vehicles="road", duration_s=9.0, speed_band_m_per_s=(45.0 * KMH, 65.0 * KMH), road_class=PUBLIC_ROAD, mu=1.0,
    build=_double_lane_change,
    params={"lead_in_m": 50.0, "start_s_m": 5.0, "cone_margin_m": (0.09, 0.11),
            "planned_lateral_acceleration_g": (0.55, 0.65)}))


# --- emergency braking -----------------------------------------------------------------------


def _emergency_braking(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    seed = road_seed(rng)
    p = sc.params
    speed = float(rng.uniform(*sc.speed_band_m_per_s))
    brake_at = draw(rng, p["brake_at_s"])
    params = DriverParams().sample(rng)
    length = speed * brake_at + 100.0
    path = _straight(length)
    driver = BrakingDriver(vehicle, path, np.full(path.s_m.shape, speed), params, brake_at)
    x, y, yaw = _lead_in_start(vehicle, path, 5.0)
    road = road_for(path.bounds_m(), sc.road_class_of(seed), seed, sc.mu, dx_m=0.1)
    return ScenarioRun(road, x, y, yaw, speed, driver, sc.duration_s,
                       {"entry_speed_m_per_s": speed, "brake_at_s": brake_at, "road_seed": seed, "driver": params.to_dict(),
                        "abs": vehicle.chassis_control.abs, "target_slip": driver.limiter.target_slip,
                        "release_slip": driver.limiter.release_slip})


register(Scenario(
    name="emergency_braking", group="emergency",
    description="Straight-line full braking from 100 km/h to a stop (ABS, or a wheel-slip limiter without it).",
    vehicles="road", duration_s=8.0, speed_band_m_per_s=(98.0 * KMH, 102.0 * KMH), road_class=PUBLIC_ROAD, mu=1.0,
    build=_emergency_braking, params={"brake_at_s": (1.5, 2.5)}))


# --- distracted driving ----------------------------------------------------------------------


def _distracted_driving(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    """Lane centre y = 0, right lane edge at -LANE_WIDTH_M / 2 with the edge drop, potholed shoulder."""
    seed = road_seed(rng)
    p = sc.params
    speed = float(rng.uniform(*sc.speed_band_m_per_s))
    params = DriverParams().sample(rng)
    distract_at = draw(rng, p["distract_at_s"])
    drift_radius = draw(rng, p["drift_radius_m"])
    drift = -vehicle.steering.ratio * vehicle.chassis.wheelbase_m / drift_radius
    overcorrect_g = draw(rng, p["overcorrect_lateral_acceleration_g"])
    overcorrect = vehicle.steering.ratio * road_wheel_angle_rad(vehicle, overcorrect_g * GRAVITY_M_PER_S2 / speed**2, speed)
    hold = draw(rng, p["overcorrect_hold_s"])
    jerk = math.radians(draw(rng, p["jerk_rate_deg_per_s"]))
    edge = -0.5 * LANE_WIDTH_M
    track = 0.5 * (vehicle.front.track_m + vehicle.rear.track_m)
    notice = -edge + 0.5 * track + draw(rng, p["wheels_over_edge_m"])
    length = speed * sc.duration_s + 40.0
    path = _straight(length)
    recovery = STARTLED_DRIVER.sample(rng, 0.1)
    driver = DistractedDriver(vehicle, path, np.full(path.s_m.shape, speed), params, distract_at, drift, notice,
                              overcorrect, hold, jerk, recovery)
    depth = draw(rng, p["edge_drop_m"])
    ramp = draw(rng, p["edge_ramp_m"])
    events = [RoadEvent(kind="edge_drop", y_edge_m=edge, side=-1, depth_m=depth, ramp_m=ramp)]
    n_holes = int(p["shoulder_potholes"])
    for xh, yh, lh, dh in zip(rng.uniform(0.3 * length, length, n_holes), rng.uniform(edge - 2.5, edge - 0.6, n_holes),
                              rng.uniform(0.4, 0.9, n_holes), rng.uniform(0.02, 0.05, n_holes)):
        events.append(RoadEvent(kind="pothole", x_m=float(xh), y_m=float(yh), length_m=float(lh), width_m=float(lh),
                                depth_m=float(dh)))
    x, y, yaw = _lead_in_start(vehicle, path, 5.0)
    road = road_for((0.0, length, -8.0, 8.0), sc.road_class_of(seed), seed, sc.mu, dx_m=0.1, events=tuple(events))
    return ScenarioRun(road, x, y, yaw, speed, driver, sc.duration_s,
                       {"entry_speed_m_per_s": speed, "distract_at_s": distract_at, "drift_radius_m": drift_radius,
                        "drift_steering_wheel_angle_rad": drift, "notice_lateral_offset_m": notice,
                        "overcorrect_lateral_acceleration_g": overcorrect_g,
                        "overcorrect_steering_wheel_angle_rad": overcorrect, "overcorrect_hold_s": hold,
                        "jerk_rate_rad_per_s": jerk, "lane_edge_y_m": edge, "edge_drop_m": depth, "edge_ramp_m": ramp,
                        "road_seed": seed, "driver": params.to_dict(), "recovery_driver": recovery.to_dict()})


register(Scenario(
    name="distracted_driving", group="emergency",
    description="Drift onto a rough shoulder over an edge drop, late overcorrection, counter-steer and recovery.",
    vehicles="road", duration_s=16.0, speed_band_m_per_s=(70.0 * KMH, 85.0 * KMH), road_class=SHOULDER, mu=1.0,
    build=_distracted_driving, events=("edge_drop", "pothole"),
    params={"distract_at_s": (2.0, 3.0), "drift_radius_m": (500.0, 800.0), "wheels_over_edge_m": (0.3, 0.6),
            "overcorrect_lateral_acceleration_g": (1.0, 1.2), "overcorrect_hold_s": (0.7, 0.9),
            "jerk_rate_deg_per_s": (400.0, 600.0), "edge_drop_m": (0.05, 0.10), "edge_ramp_m": (0.1, 0.2),
            "shoulder_potholes": 12}))


# --- NHTSA fishhook and FMVSS 126 sine with dwell --------------------------------------------

SIS_SPEED_M_PER_S = 80.0 * KMH
SIS_RATE_RAD_PER_S = math.radians(13.5)
SIS_FIT_G = (0.1, 0.375)


@functools.lru_cache(maxsize=64)
def steering_angle_at_lateral_acceleration(vehicle: Vehicle, lateral_g: float = 0.3, speed_m_per_s: float = SIS_SPEED_M_PER_S,
                                           rate_rad_per_s: float = SIS_RATE_RAD_PER_S) -> float:
    """Steering-wheel angle (rad) that gives ``lateral_g`` in NHTSA's slowly increasing steer:
    a left ramp at ``rate`` from straight running at ``speed`` on a flat road, lateral acceleration
    ``v r`` (steady state), the angle read off a straight-line fit over 0.1-0.375 g."""
    sim = Simulator.from_schema(vehicle, RoadSpec(iso_class=None))
    sim.reset(speed_m_per_s=speed_m_per_s)
    speed = SpeedController(vehicle)
    per_tick = round(DRIVER_DT_S / sim.dt)
    angles, accel = [], []
    t = 0.0
    while True:
        sw = max(0.0, t - 1.0) * rate_rad_per_s
        drive = speed.controls(speed_m_per_s, sim.speed_m_per_s, DRIVER_DT_S, sw)
        sim.set_controls(drive)
        sim.step(per_tick)
        t += DRIVER_DT_S
        rot = sim.data.xmat[sim.chassis_id].reshape(3, 3)
        a_y = sim.speed_m_per_s * float(rot[2] @ sim.data.qvel[3:6]) / GRAVITY_M_PER_S2
        if sw > 0.0:
            angles.append(sw)
            accel.append(a_y)
        if a_y > SIS_FIT_G[1] or sw >= vehicle.steering.max_steering_wheel_angle_rad:
            break
    a, s = np.array(accel), np.array(angles)
    m = (a >= SIS_FIT_G[0]) & (a <= SIS_FIT_G[1])
    if m.sum() < 10:
        raise ValueError(f"vehicle: {vehicle.name} does not reach {SIS_FIT_G[1]} g in the slowly increasing steer")
    slope, intercept = np.polyfit(a[m], s[m], 1)
    return float(slope * lateral_g + intercept)


def _open_loop(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator, program_of) -> ScenarioRun:
    seed = road_seed(rng)
    p = sc.params
    speed = float(rng.uniform(*sc.speed_band_m_per_s))
    direction = 1 if rng.integers(2) else -1
    start = draw(rng, p["steer_at_s"])
    params = DriverParams().sample(rng)
    angle_03g = steering_angle_at_lateral_acceleration(vehicle)
    amplitude = min(p["amplitude_factor"] * angle_03g, math.radians(p["max_amplitude_deg"]))
    program = program_of(amplitude, direction)
    length = speed * sc.duration_s + 40.0
    path = _straight(length)
    driver = OpenLoopDriver(vehicle, path, np.full(path.s_m.shape, speed), params, program, start)
    x, y, yaw = _lead_in_start(vehicle, path, 5.0)
    reach = speed * (sc.duration_s - start)
    road = road_for((0.0, speed * start + reach, -reach, reach), sc.road_class_of(seed), seed, sc.mu, max_width_m=25.6,
                    max_length_m=409.6)
    return ScenarioRun(road, x, y, yaw, speed, driver, sc.duration_s,
                       {"entry_speed_m_per_s": speed, "direction": direction, "steer_at_s": start,
                        "steering_wheel_angle_at_0p3g_rad": angle_03g, "amplitude_rad": amplitude,
                        "program_t_s": list(program.t_s), "program_angle_rad": list(program.angle_rad),
                        "road_seed": seed, "driver": params.to_dict()})


def _fishhook(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    dwell = sc.params["dwell_s"]
    return _open_loop(sc, vehicle, rng, lambda a, d: fishhook_program(a, dwell_s=dwell, direction=d))


def _sine_with_dwell(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    p = sc.params
    return _open_loop(sc, vehicle, rng, lambda a, d: sine_with_dwell_program(a, p["frequency_hz"], p["dwell_s"], direction=d))


register(Scenario(
    name="fishhook", group="emergency",
    description="NHTSA fishhook: 720 deg/s steer to 6.5 x the 0.3 g angle, 250 ms dwell, counter-steer, hold; coasting.",
    vehicles="road", duration_s=8.0, speed_band_m_per_s=(56.0 * KMH, 72.0 * KMH), road_class=PROVING_GROUND, mu=1.0,
    build=_fishhook, params={"steer_at_s": (1.5, 2.0), "amplitude_factor": 6.5, "max_amplitude_deg": 270.0, "dwell_s": 0.25}))

register(Scenario(
    name="sine_with_dwell", group="emergency",
    description="FMVSS 126 sine with dwell: 0.7 Hz, 0.5 s dwell, 6.5 x the 0.3 g angle, from 80 km/h coasting.",
    vehicles="road", duration_s=7.0, speed_band_m_per_s=(79.0 * KMH, 81.0 * KMH), road_class=PROVING_GROUND, mu=1.0,
    build=_sine_with_dwell,
    params={"steer_at_s": (1.5, 2.0), "amplitude_factor": 6.5, "max_amplitude_deg": 270.0, "frequency_hz": 0.7,
            "dwell_s": 0.5}))
