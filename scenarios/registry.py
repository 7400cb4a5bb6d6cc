"""Manoeuvre registry: every scenario by name, tagged with its group.

A :class:`Scenario` is data (what the manoeuvre is, which vehicles it is for, duration, speed
band, road class, friction and its own parameters) plus a small ``build`` function that, given a
vehicle and a seeded ``numpy.random.Generator``, realises one run as a :class:`ScenarioRun`: the
road, the start pose and speed, the driver and the realised parameters. ``Scenario.realise``
seeds the generator with ``default_rng(seed)``; the road seed is its first draw, so one seed
gives the same road to every vehicle.

Road class: a fixed ISO 8608 class (or None: flat), or a distribution over classes, ((class,
probability), ...), from which each road draws its class with a generator seeded by
(:data:`ROAD_CLASS_STREAM`, scenario name, road seed) (:meth:`Scenario.road_class_of`):
reproducible from the seed, shared by every vehicle of that seed like the rest of the road,
independent across manoeuvres, and without shifting the manoeuvre's other draws.

Vehicle sets: ``"road"`` is every vehicle of the family that is not a Formula Student car,
``"fs"`` every one that is (``vehicle_class == "formula_student"``); an explicit tuple names them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from scenarios.driver import VehicleState
from suspension_sim.road import ISO_GD_N0_M3, RoadEvent, RoadSpec
from suspension_sim.seeding import name_key
from suspension_sim.simulator import Controls
from suspension_sim.vehicle import Vehicle, load_vehicle, vehicle_names

GROUPS = ("normal", "emergency", "fs")
VEHICLE_SETS = ("road", "fs")
FS_VEHICLE_CLASS = "formula_student"
ROAD_CLASS_STREAM = 0x2C1A  # separates the road-class draw from the road seed's other uses
RoadClass = str | None | tuple[tuple[str, float], ...]  # fixed class, flat, or ((class, probability), ...)


class Driver(Protocol):
    def controls(self, state: VehicleState) -> Controls: ...


@dataclass(frozen=True)
class ScenarioRun:
    """One realised run: road, start pose of the vehicle frame (front-axle centre on the ground,
    m, rad), entry speed, driver, duration and the realised parameters (JSON-able)."""

    road: RoadSpec
    x_m: float
    y_m: float
    yaw_rad: float
    speed_m_per_s: float
    driver: Driver
    duration_s: float
    params: dict[str, Any]


@dataclass(frozen=True)
class Scenario:
    """A manoeuvre: ``build(scenario, vehicle, rng) -> ScenarioRun``; ``params`` holds its own
    settings (numbers, or (low, high) ranges drawn per run); ``road_class`` a class, None or a
    distribution over classes (module docstring)."""

    name: str
    group: str
    description: str
    vehicles: str | tuple[str, ...]
    duration_s: float
    speed_band_m_per_s: tuple[float, float]
    road_class: RoadClass
    mu: float
    build: Callable[[Scenario, Vehicle, np.random.Generator], ScenarioRun] = field(repr=False, compare=False)
    events: tuple[str, ...] = ()  # kinds of road events the manoeuvre places
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.group not in GROUPS:
            raise ValueError(f"group: must be one of {', '.join(GROUPS)}, got {self.group!r}")
        if isinstance(self.vehicles, str) and self.vehicles not in VEHICLE_SETS:
            raise ValueError(f"vehicles: must be one of {', '.join(VEHICLE_SETS)} or a tuple of names, got {self.vehicles!r}")
        if not self.duration_s > 0.0:
            raise ValueError(f"duration_s: must be > 0, got {self.duration_s!r}")
        lo, hi = self.speed_band_m_per_s
        if not 0.0 <= lo <= hi:
            raise ValueError(f"speed_band_m_per_s: needs 0 <= low <= high, got {self.speed_band_m_per_s!r}")
        check_road_class(self.road_class)

    def meant_for(self, vehicle: Vehicle) -> bool:
        if isinstance(self.vehicles, tuple):
            return vehicle.name in self.vehicles
        is_fs = vehicle.vehicle_class == FS_VEHICLE_CLASS
        return is_fs if self.vehicles == "fs" else not is_fs

    def vehicle_names(self) -> list[str]:
        """The family's vehicles this manoeuvre is meant for."""
        return [n for n in vehicle_names() if self.meant_for(load_vehicle(n))]

    def realise(self, vehicle: Vehicle, seed: int, duration_s: float | None = None) -> ScenarioRun:
        """The run of ``vehicle`` with ``seed`` (optionally shortened or lengthened)."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed: must be an int >= 0, got {seed!r}")
        if not self.meant_for(vehicle):
            raise ValueError(f"vehicle: {self.name} is meant for {self.vehicles!r}, not {vehicle.name!r}")
        if duration_s is not None and not duration_s > 0.0:
            raise ValueError(f"duration_s: must be > 0, got {duration_s!r}")
        run = self.build(self, vehicle, np.random.default_rng(int(seed)))
        duration = run.duration_s if duration_s is None else float(duration_s)
        return replace(run, duration_s=duration, params={**run.params, "duration_s": duration})

    def road_class_of(self, road_seed: int) -> str | None:
        """The ISO class of the road with ``road_seed``: fixed, or drawn from the distribution (module docstring)."""
        if not isinstance(self.road_class, tuple):
            return self.road_class
        classes, probs = zip(*self.road_class, strict=True)
        rng = np.random.default_rng([ROAD_CLASS_STREAM, name_key(self.name), int(road_seed)])
        return str(rng.choice(classes, p=probs))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (for ``suspension-sim scenarios`` and dataset metadata)."""
        return {"name": self.name, "group": self.group, "description": self.description,
                "vehicles": self.vehicles if isinstance(self.vehicles, str) else list(self.vehicles),
                "duration_s": self.duration_s, "speed_band_m_per_s": list(self.speed_band_m_per_s),
                "road_class": dict(self.road_class) if isinstance(self.road_class, tuple) else self.road_class, "mu": self.mu, "events": list(self.events),
                "params": {k: list(v) if isinstance(v, tuple) else v for k, v in self.params.items()}}


_REGISTRY: dict[str, Scenario] = {}


def register(scenario: Scenario) -> Scenario:
    """Add a scenario; a name already taken raises ValueError."""
    if scenario.name in _REGISTRY:
        raise ValueError(f"name: scenario {scenario.name!r} is already registered")
    _REGISTRY[scenario.name] = scenario
    return scenario


def get(name: str) -> Scenario:
    if name not in _REGISTRY:
        raise ValueError(f"unknown scenario {name!r}; valid: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name]


def names(group: str | None = None) -> list[str]:
    """Registered scenario names (of one group), sorted."""
    if group is not None and group not in GROUPS:
        raise ValueError(f"unknown group {group!r}; valid: {', '.join(GROUPS)}")
    return sorted(n for n, s in _REGISTRY.items() if group is None or s.group == group)


def groups() -> tuple[str, ...]:
    return GROUPS


def draw(rng: np.random.Generator, value: Any) -> Any:
    """A parameter's realisation: a (low, high) tuple is drawn uniformly, anything else is kept."""
    if isinstance(value, tuple) and len(value) == 2:
        return float(rng.uniform(value[0], value[1]))
    return value


# --- helpers shared by the manoeuvre builders -------------------------------------------------


def check_road_class(road_class: RoadClass) -> None:
    """A class of ISO 8608, None, or ((class, probability), ...) with distinct classes and probabilities summing to 1."""
    pairs = road_class if isinstance(road_class, tuple) else ((road_class, 1.0),) if road_class is not None else ()
    classes = [c for c, _ in pairs]
    if any(c not in ISO_GD_N0_M3 for c in classes) or len(set(classes)) != len(classes):
        raise ValueError(f"road_class: needs distinct classes of {', '.join(ISO_GD_N0_M3)}, got {road_class!r}")
    probs = np.array([p for _, p in pairs], dtype=float)
    if isinstance(road_class, tuple) and (not road_class or (probs < 0).any() or abs(probs.sum() - 1.0) > 1e-9):
        raise ValueError(f"road_class: probabilities must be >= 0 and sum to 1, got {road_class!r}")


def road_for(bounds_m: tuple[float, float, float, float], iso_class: str | None, seed: int, mu: float,
             dx_m: float = 0.05, events: tuple[RoadEvent, ...] = (), elevation: tuple[tuple[float, float], ...] = (),
             margin_m: float = 30.0, side_margin_m: float = 10.0, max_length_m: float = 819.2,
             max_width_m: float = 51.2) -> RoadSpec:
    """A road whose random grid covers ``bounds_m`` = (x_min, x_max, y_min, y_max) plus margins,
    up to ``max_length_m`` x ``max_width_m`` (beyond that the periodic surface repeats). Grid sides
    are whole multiples of 128 cells, at least 102.4 m long (the ISO band starts at 0.01 c/m)."""
    x0, x1, y0, y1 = bounds_m
    block = 128 * dx_m
    length = min(max(np.ceil((x1 - x0 + 2.0 * margin_m) / block) * block, np.ceil(102.4 / block) * block), max_length_m)
    width = min(np.ceil((y1 - y0 + 2.0 * side_margin_m) / block) * block, max_width_m)
    return RoadSpec(iso_class=iso_class, length_m=float(length), width_m=float(width), dx_m=dx_m, seed=seed, mu=mu,
                    events=tuple(events), elevation=tuple(elevation), x_origin_m=float(x0 - margin_m),
                    y_origin_m=float(0.5 * (y0 + y1) - 0.5 * width))


def road_seed(rng: np.random.Generator) -> int:
    """The road realisation's seed: the run generator's first draw."""
    return int(rng.integers(2**31 - 1))


def front_axle_pose(vehicle: Vehicle, x_m: float, y_m: float, yaw_rad: float) -> tuple[float, float, float]:
    """Pose of the vehicle frame (front-axle centre, what ``Simulator.reset`` places) for the
    sprung CG at (x, y) heading ``yaw``."""
    a = vehicle.chassis.cg_behind_front_axle_m
    return float(x_m + a * np.cos(yaw_rad)), float(y_m + a * np.sin(yaw_rad)), float(yaw_rad)
