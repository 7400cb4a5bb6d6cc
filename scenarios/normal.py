"""Normal driving for the road cars: urban, rural, highway, hilly and rough-road runs.

Every run is closed-loop path following with a speed profile: the manoeuvre's cruise speed
(drawn from its band), local caps (speed bumps), the curvature limit ``v <= sqrt(a_y / |k|)``
with a comfortable lateral acceleration (the lower of the manoeuvre's and 40 % of the car's
lateral capability), and gentle acceleration and braking limits.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from scenarios.courses import Arc, Clothoid, RoadPath, Segment, Straight, lane_change_offsets, segment_length_m
from scenarios.driver import DriverParams, PathDriver, Stop, lateral_limit_m_per_s2, speed_profile
from scenarios.registry import Scenario, ScenarioRun, draw, front_axle_pose, register, road_for, road_seed
from suspension_sim.road import RoadEvent, RoadSpec
from suspension_sim.vehicle import Vehicle

KMH = 1.0 / 3.6
HIGHWAY_LANE_WIDTH_M = 3.75
LANE_OFFSET_M = (-0.2, 0.2)
COMFORT_SHARE = 0.4  # of the car's lateral capability


def _comfort_lateral(vehicle: Vehicle, manoeuvre_m_per_s2: float) -> float:
    return min(manoeuvre_m_per_s2, COMFORT_SHARE * lateral_limit_m_per_s2(vehicle))


def _start(vehicle: Vehicle, path: RoadPath) -> tuple[float, float, float]:
    return front_axle_pose(vehicle, float(path.x_m[0]), float(path.y_m[0]), float(path.heading_rad[0]))


def _bend(radius_m: float, angle_rad: float, transition_m: float) -> list[Segment]:
    """Clothoid in, arc, clothoid out: a road bend turning ``angle_rad`` (+ left)."""
    k = math.copysign(1.0 / radius_m, angle_rad)
    arc = max(abs(angle_rad) - transition_m * abs(k), 0.05) * radius_m
    return [Clothoid(transition_m, 0.0, k), Arc(radius_m, math.copysign(arc / radius_m, angle_rad)), Clothoid(transition_m, k, 0.0)]


def _run(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator, path: RoadPath, cap: np.ndarray | float, a_lat: float,
         accel: float, decel: float, start_speed: float, road: RoadSpec, stops: tuple[Stop, ...] = (), **extra) -> ScenarioRun:
    """The closed-loop run on ``path`` with a sampled driver who keeps a drawn offset in the lane."""
    params = replace(DriverParams().sample(rng), lane_offset_m=draw(rng, LANE_OFFSET_M))
    profile = speed_profile(path, cap, a_lat, accel, decel, start_speed)
    driver = PathDriver(vehicle, path, profile, params, stops)
    x, y, yaw = _start(vehicle, path)
    return ScenarioRun(road, x, y, yaw, start_speed, driver, sc.duration_s,
                       {"start_speed_m_per_s": start_speed, "lateral_limit_m_per_s2": a_lat, "road_seed": road.seed,
                        "driver": params.to_dict(), "path_length_m": path.length_m, **extra})


# --- urban -----------------------------------------------------------------------------------


def _urban(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    seed = road_seed(rng)
    p = sc.params
    cruise = float(rng.uniform(*sc.speed_band_m_per_s))
    radius = draw(rng, p["turn_radius_m"])
    transition = p["turn_transition_m"]
    blocks = [(0.0, draw(rng, p["first_block_m"]))]  # (start, end) arc length of each straight block
    segs: list[Segment] = [Straight(blocks[0][1])]
    turns = []
    for _ in range(int(p["junctions"])):
        turns.append(1.0 if rng.integers(2) else -1.0)
        segs += _bend(radius, turns[-1] * 0.5 * math.pi, transition)
        start = sum(map(segment_length_m, segs))
        segs.append(Straight(draw(rng, p["block_m"])))
        blocks.append((start, start + segs[-1].length_m))
    path = RoadPath.from_segments(segs)
    # Stop lines 2 m before some of the junctions (each junction follows a block).
    stops = tuple(Stop(end - 2.0, draw(rng, p["stop_dwell_s"])) for _, end in blocks[:-1] if rng.random() < p["stop_share"])
    cap = np.full(path.s_m.shape, cruise)
    events, bumps = [], []
    for i, (b0, b1) in enumerate(blocks):
        along_x = abs(math.sin(float(path.sample(0.5 * (b0 + b1))[2]))) < 1e-6  # the bump profile runs along x
        if not along_x or b1 - b0 < 40.0 or (i > 0 and rng.random() > p["bump_share"]):
            continue
        s_b = float(rng.uniform(b0 + 15.0, b1 - 20.0))
        xb, yb, hb, _ = path.sample(s_b)
        length, height = draw(rng, p["bump_length_m"]), draw(rng, p["bump_height_m"])
        x_start = float(xb) if math.cos(float(hb)) > 0 else float(xb) - length
        events.append(RoadEvent(kind="speed_bump", x_start_m=x_start, length_m=length, height_m=height,
                                y_min_m=float(yb) - 4.0, y_max_m=float(yb) + 4.0))
        cap[(path.s_m > s_b - 12.0) & (path.s_m < s_b + length + 3.0)] = p["bump_speed_m_per_s"]
        bumps.append({"s_m": s_b, "length_m": length, "height_m": height})
    a_lat = _comfort_lateral(vehicle, draw(rng, p["lateral_acceleration_m_per_s2"]))
    road = road_for(path.bounds_m(), sc.road_class_of(seed), seed, sc.mu, events=tuple(events), side_margin_m=15.0,
                    max_length_m=204.8)
    return _run(sc, vehicle, rng, path, cap, a_lat, 1.5, 2.5, cruise, road, stops, cruise_speed_m_per_s=cruise,
                turn_radius_m=radius, turns=turns, stop_lines=[{"s_m": s.s_m, "dwell_s": s.dwell_s} for s in stops],
                speed_bumps=bumps)


register(Scenario(
    name="urban", group="normal",
    description="City blocks at 30-50 km/h: junction turns, stop lines, speed bumps, ISO class B road.",
    vehicles="road", duration_s=40.0, speed_band_m_per_s=(30.0 * KMH, 50.0 * KMH), road_class="B", mu=1.0, build=_urban,
    events=("speed_bump",),
    params={"first_block_m": (90.0, 120.0), "block_m": (70.0, 110.0), "junctions": 3, "turn_radius_m": (9.0, 12.0),
            "turn_transition_m": 5.0,
            "stop_share": 0.6, "stop_dwell_s": (1.0, 3.0), "bump_share": 0.6, "bump_length_m": (3.0, 4.0),
            "bump_height_m": (0.05, 0.08), "bump_speed_m_per_s": 20.0 * KMH, "lateral_acceleration_m_per_s2": (2.5, 3.0)}))


# --- rural -----------------------------------------------------------------------------------


def _rural(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    seed = road_seed(rng)
    p = sc.params
    cruise = float(rng.uniform(*sc.speed_band_m_per_s))
    segs: list[Segment] = [Straight(draw(rng, p["straight_m"]))]
    side = 1.0 if rng.integers(2) else -1.0
    while sum(map(segment_length_m, segs)) < cruise * sc.duration_s + 100.0:
        segs += _bend(draw(rng, p["bend_radius_m"]), side * draw(rng, p["bend_angle_rad"]), draw(rng, p["transition_m"]))
        segs.append(Straight(draw(rng, p["straight_m"])))
        side = -side
    path = RoadPath.from_segments(segs)
    a_lat = _comfort_lateral(vehicle, draw(rng, p["lateral_acceleration_m_per_s2"]))
    road = road_for(path.bounds_m(), sc.road_class_of(seed), seed, sc.mu, dx_m=0.1, max_length_m=409.6)
    return _run(sc, vehicle, rng, path, cruise, a_lat, 1.5, 2.5, cruise, road, cruise_speed_m_per_s=cruise)


register(Scenario(
    name="rural", group="normal",
    description="Winding two-lane rural road at 60-90 km/h: bends of 80-300 m radius with clothoid transitions, class C.",
    vehicles="road", duration_s=40.0, speed_band_m_per_s=(60.0 * KMH, 90.0 * KMH), road_class="C", mu=1.0, build=_rural,
    params={"straight_m": (30.0, 120.0), "bend_radius_m": (80.0, 300.0), "bend_angle_rad": (0.3, 1.0),
            "transition_m": (20.0, 40.0), "lateral_acceleration_m_per_s2": (3.0, 3.5)}))


# --- highway ---------------------------------------------------------------------------------


def _highway(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    seed = road_seed(rng)
    p = sc.params
    cruise = float(rng.uniform(*sc.speed_band_m_per_s))
    total = cruise * sc.duration_s + 200.0
    segs: list[Segment] = [Straight(draw(rng, p["straight_m"]))]
    side = 1.0 if rng.integers(2) else -1.0
    while sum(map(segment_length_m, segs)) < total:
        segs += _bend(draw(rng, p["bend_radius_m"]), side * draw(rng, p["bend_angle_rad"]), 80.0)
        segs.append(Straight(draw(rng, p["straight_m"])))
        side = -side
    base = RoadPath.from_segments(segs, ds_m=0.25)
    changes, s0, lane = [], 0.0, 0.0
    for _ in range(int(p["lane_changes"])):
        s0 += cruise * draw(rng, p["lane_change_gap_s"])
        length = cruise * draw(rng, p["lane_change_duration_s"])
        dy = HIGHWAY_LANE_WIDTH_M if lane == 0.0 else -HIGHWAY_LANE_WIDTH_M
        changes.append((s0, s0 + length, dy))
        lane += dy
        s0 += length
    path = base.offset(lane_change_offsets(base.s_m, tuple(changes)))
    a_lat = _comfort_lateral(vehicle, draw(rng, p["lateral_acceleration_m_per_s2"]))
    road = road_for(path.bounds_m(), sc.road_class_of(seed), seed, sc.mu, dx_m=0.1, max_length_m=409.6, max_width_m=25.6)
    return _run(sc, vehicle, rng, path, cruise, a_lat, 1.0, 2.0, cruise, road, cruise_speed_m_per_s=cruise,
                lane_changes=[{"s_start_m": a, "s_end_m": b, "dy_m": d} for a, b, d in changes])


register(Scenario(
    name="highway", group="normal",
    description="Motorway at 100-130 km/h: large-radius bends and lane changes, ISO class A road.",
    vehicles="road", duration_s=40.0, speed_band_m_per_s=(100.0 * KMH, 130.0 * KMH), road_class="A", mu=1.0,
    build=_highway,
    params={"straight_m": (200.0, 400.0), "bend_radius_m": (1000.0, 2500.0), "bend_angle_rad": (0.05, 0.15),
            "lane_changes": 2, "lane_change_gap_s": (4.0, 8.0), "lane_change_duration_s": (4.0, 6.0),
            "lateral_acceleration_m_per_s2": (1.5, 2.0)}))


# --- hilly -----------------------------------------------------------------------------------


def _hilly(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    """Climb along +x, a switchback (two hairpins) on a level saddle, then a descent.

    The elevation is a function of x only, so the hairpins (which run back along -x) sit on a
    level stretch that covers their x range; the grades are on the legs along +x.
    """
    seed = road_seed(rng)
    p = sc.params
    cruise = float(rng.uniform(*sc.speed_band_m_per_s))
    r_hair = draw(rng, p["hairpin_radius_m"])
    back = draw(rng, p["switchback_m"])
    climb = draw(rng, p["climb_m"])
    bend = draw(rng, p["bend_radius_m"])
    angle = draw(rng, p["bend_angle_rad"])
    segs: list[Segment] = [Straight(0.4 * climb), *_bend(bend, angle, 15.0), *_bend(bend, -angle, 15.0), Straight(0.3 * climb),
                           *_bend(r_hair, math.pi, 6.0), Straight(back), *_bend(r_hair, -math.pi, 6.0),
                           Straight(draw(rng, p["descent_m"]))]
    path = RoadPath.from_segments(segs)
    n_climb = 4
    x_hair = float(path.sample(sum(map(segment_length_m, segs[:8])))[0])  # segs[8]: the first hairpin starts
    saddle = (x_hair - back - 15.0, x_hair + r_hair + 15.0)
    up, down = draw(rng, p["grade_up"]), draw(rng, p["grade_down"])
    x0 = float(path.x_m[0])
    xs = np.linspace(x0 + 20.0, saddle[0], n_climb)
    zs = np.concatenate([[0.0], np.cumsum(np.diff(xs) * up * rng.uniform(0.6, 1.4, n_climb - 1))])
    top = float(zs[-1])
    x_end = float(path.x_m.max())
    xd = np.linspace(saddle[1], x_end + 10.0, n_climb)
    zd = top - np.concatenate([[0.0], np.cumsum(np.diff(xd) * down * rng.uniform(0.6, 1.4, n_climb - 1))])
    elevation = tuple((float(x), float(z)) for x, z in zip(np.concatenate([[x0 - 30.0], xs, xd]), np.concatenate([[0.0], zs, zd])))
    a_lat = _comfort_lateral(vehicle, draw(rng, p["lateral_acceleration_m_per_s2"]))
    road = road_for(path.bounds_m(), sc.road_class_of(seed), seed, sc.mu, dx_m=0.1, elevation=elevation, side_margin_m=15.0,
                    max_length_m=409.6)
    return _run(sc, vehicle, rng, path, cruise, a_lat, 1.5, 2.5, cruise, road, cruise_speed_m_per_s=cruise,
                hairpin_radius_m=r_hair, grade_up=up, grade_down=down, elevation_xz_m=[list(e) for e in elevation])


register(Scenario(
    name="hilly", group="normal",
    description="Hill road: climbing grades, bends, a two-hairpin switchback on a saddle, descent; class B.",
    vehicles="road", duration_s=45.0, speed_band_m_per_s=(45.0 * KMH, 70.0 * KMH), road_class="B", mu=1.0, build=_hilly,
    params={"climb_m": (150.0, 220.0), "switchback_m": (40.0, 60.0), "hairpin_radius_m": (10.0, 14.0),
            "descent_m": (150.0, 220.0), "bend_radius_m": (60.0, 120.0), "bend_angle_rad": (0.3, 0.5),
            "grade_up": (0.05, 0.08), "grade_down": (0.05, 0.08), "lateral_acceleration_m_per_s2": (2.5, 3.0)}))


# --- rough road ------------------------------------------------------------------------------


def _rough_road(sc: Scenario, vehicle: Vehicle, rng: np.random.Generator) -> ScenarioRun:
    seed = road_seed(rng)
    p = sc.params
    cruise = float(rng.uniform(*sc.speed_band_m_per_s))
    side = 1.0 if rng.integers(2) else -1.0
    segs: list[Segment] = [Straight(draw(rng, p["straight_m"])), *_bend(draw(rng, p["bend_radius_m"]), side * 0.4, 15.0),
                           Straight(draw(rng, p["straight_m"])), *_bend(draw(rng, p["bend_radius_m"]), -side * 0.4, 15.0),
                           Straight(cruise * sc.duration_s)]
    path = RoadPath.from_segments(segs)
    n = int(p["potholes"])
    s_h = np.sort(rng.uniform(20.0, min(path.length_m, cruise * sc.duration_s), n))
    half_track = 0.25 * (vehicle.front.track_m + vehicle.rear.track_m)
    lateral = np.where(rng.random(n) < 0.5, half_track, -half_track) + rng.uniform(-0.2, 0.2, n)
    xh, yh, hh, _ = path.sample(s_h)
    events = []
    for x, y, h, d, size, depth in zip(xh, yh, hh, lateral, rng.uniform(*p["pothole_size_m"], n), rng.uniform(*p["pothole_depth_m"], n)):
        events.append(RoadEvent(kind="pothole", x_m=float(x - d * math.sin(h)), y_m=float(y + d * math.cos(h)),
                                length_m=float(size), width_m=float(size), depth_m=float(depth)))
    a_lat = _comfort_lateral(vehicle, 2.5)
    road = road_for(path.bounds_m(), sc.road_class_of(seed), seed, sc.mu, events=tuple(events), max_length_m=307.2,
                    max_width_m=25.6)
    return _run(sc, vehicle, rng, path, cruise, a_lat, 1.0, 2.0, cruise, road, cruise_speed_m_per_s=cruise,
                potholes=[{"x_m": e.x_m, "y_m": e.y_m, "size_m": e.length_m, "depth_m": e.depth_m} for e in events])


register(Scenario(
    name="rough_road", group="normal",
    description="Broken road at 20-40 km/h: ISO class D surface with potholes in the wheel tracks.",
    vehicles="road", duration_s=30.0, speed_band_m_per_s=(20.0 * KMH, 40.0 * KMH), road_class="D", mu=0.9,
    build=_rough_road, events=("pothole",),
    params={"straight_m": (40.0, 80.0), "bend_radius_m": (80.0, 150.0), "potholes": 14, "pothole_size_m": (0.4, 0.9),
            "pothole_depth_m": (0.03, 0.07)}))
