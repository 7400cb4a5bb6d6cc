"""Formula Student test tracks for the FS car: the figure-8 skidpad and the asymmetric ellipse.

* ``skidpad_figure8``: entry along the tangent, two laps clockwise, two counter-clockwise, exit;
  the driver holds the speed ``v = sqrt(a_y R)`` that gives the drawn steady lateral acceleration
  (about 1.4 g) on the 9.125 m centre line of the 3 m track.
* ``fs_ellipse``: two laps of the asymmetric ellipse (high-speed corner, low-speed corner, long
  straight, slalom) at a racing pace: the speed profile uses a drawn share of the car's lateral
  limit, full acceleration and hard braking.
"""

from __future__ import annotations

import math

import numpy as np

from scenarios.courses import SKIDPAD_RADIUS_M, asymmetric_ellipse, skidpad_figure8
from scenarios.driver import DriverParams, PathDriver, lateral_limit_m_per_s2, speed_profile
from scenarios.registry import Scenario, ScenarioRun, draw, front_axle_pose, register, road_for, road_seed
from suspension_sim.vehicle import GRAVITY_M_PER_S2, Vehicle

RACE_DRIVER = DriverParams(preview_time_s=0.5, min_lookahead_m=3.0, reaction_delay_s=0.12, max_steering_rate_rad_per_s=8.0,
                           prediction_time_s=0.12)


def _skidpad(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    seed = road_seed(rng)
    p = sc.params
    a_y = draw(rng, p["lateral_acceleration_g"]) * GRAVITY_M_PER_S2
    radius = SKIDPAD_RADIUS_M + draw(rng, p["line_offset_m"])
    speed = float(np.clip(math.sqrt(a_y * radius), *sc.speed_band_m_per_s))
    path, laps = skidpad_figure8(entry_m=p["entry_m"], radius_m=radius)
    params = RACE_DRIVER.sample(rng, 0.1)
    driver = PathDriver(vehicle, path, np.full(path.s_m.shape, speed), params)
    x, y, yaw = front_axle_pose(vehicle, float(path.x_m[0]), float(path.y_m[0]), 0.0)
    road = road_for(path.bounds_m(), sc.road_class_of(seed), seed, sc.mu, margin_m=15.0)
    return ScenarioRun(road, x, y, yaw, speed, driver, sc.duration_s,
                       {"target_lateral_acceleration_m_per_s2": a_y, "radius_m": radius, "speed_m_per_s": speed,
                        "laps_s_m": {k: list(v) for k, v in laps.items()}, "road_seed": seed, "driver": params.to_dict()})


register(Scenario(
    name="skidpad_figure8", group="fs",
    description="FS figure-8 skidpad: two laps clockwise, two counter-clockwise at ~1.4 g, then exit.",
    vehicles="fs", duration_s=26.0, speed_band_m_per_s=(9.0, 13.0), road_class="A", mu=1.0, build=_skidpad,
    params={"lateral_acceleration_g": (1.3, 1.45), "line_offset_m": (-0.2, 0.2), "entry_m": 15.0}))


def _ellipse(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    seed = road_seed(rng)
    p = sc.params
    share = draw(rng, p["lateral_limit_share"])
    path, spans = asymmetric_ellipse(laps=int(p["laps"]))
    start = float(rng.uniform(*sc.speed_band_m_per_s))
    a_lat = share * lateral_limit_m_per_s2(vehicle)
    profile = speed_profile(path, p["top_speed_m_per_s"], a_lat, p["accel_m_per_s2"], p["decel_m_per_s2"], start)
    params = RACE_DRIVER.sample(rng, 0.1)
    driver = PathDriver(vehicle, path, profile, params)
    x, y, yaw = front_axle_pose(vehicle, float(path.x_m[0]), float(path.y_m[0]), float(path.heading_rad[0]))
    road = road_for(path.bounds_m(), sc.road_class_of(seed), seed, sc.mu, margin_m=15.0)
    lap_time = float(np.sum(np.diff(path.s_m) / np.maximum(profile[1:], 1.0))) / int(p["laps"])
    return ScenarioRun(road, x, y, yaw, start, driver, sc.duration_s,
                       {"lateral_limit_share": share, "lateral_limit_m_per_s2": a_lat, "start_speed_m_per_s": start,
                        "planned_lap_time_s": lap_time, "features_s_m": {k: list(v) for k, v in spans.items()},
                        "road_seed": seed, "driver": params.to_dict()})


register(Scenario(
    name="fs_ellipse", group="fs",
    description="FS asymmetric ellipse: high- and low-speed corners, long straight, slalom; two laps at racing pace.",
    vehicles="fs", duration_s=34.0, speed_band_m_per_s=(10.0, 14.0), road_class="A", mu=1.0, build=_ellipse,
    params={"lateral_limit_share": (0.65, 0.75), "laps": 2, "top_speed_m_per_s": 25.0, "accel_m_per_s2": 6.0,
            "decel_m_per_s2": 8.0}))
