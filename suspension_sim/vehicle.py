"""Vehicle parameter schema: one TOML file per vehicle, loaded into validated dataclasses.

Frames (ISO 8855): X forward, Y left, Z up. Hardpoints are given for the LEFT corner of each axle
in that axle's frame: origin on the ground below the axle centre line at design ride height, so
``wheel_center = (0, track/2, loaded radius)``; the right corner is the mirror image (y -> -y).
The front axle frame sits at the vehicle origin, the rear one at x = -wheelbase.

Every length is in m, mass in kg, force in N, angle in rad, rate in N/m unless the field name
says otherwise. A malformed file raises :class:`VehicleFileError` with one line naming the file
and the field.

An optional ``[loading]`` table (:class:`Loading`: seats, boot, fuel tank, gross mass) says where
an as-built instance's payload goes (:mod:`suspension_sim.variation`); a file without it can only
run at ``--variation none``.

Names are identifiers, never paths: a vehicle's ``name`` matches :data:`NAME_PATTERN`
(``^[a-z0-9_]+$``) and a vehicle file's ``name`` equals its file stem, so nothing derived from a
name (``models/mjcf/<name>``, ``models/tires/<tire>.toml``) can leave its folder. Paths are taken
only where a path is meant: :func:`load_vehicle` takes one ending in ``.toml``, and an axle's
``tire`` is a registered tire name, a path ending in ``.toml`` or ``.tir`` (relative to the vehicle
file's folder), or an inline table of the tire parameters.

A process can make a vehicle that is not in the family loadable by name (:func:`register_vehicle`:
a user's file, or the parameters stored with a dataset), so code that only has a run's vehicle
name (the estimators) finds its parameters.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

import numpy as np

from suspension_sim.kinematics import GeometryError, check_closure
from suspension_sim.paths import TIRES_DIR, VEHICLES_DIR
from suspension_sim.tire import TireParams, load_tire
from suspension_sim.tirfile import is_tire_path, load_tire_file

Vec3 = tuple[float, float, float]
SUSPENSION_TYPES = ("double_wishbone", "pushrod_rocker")
PUSHROD_MOUNTS = ("lower_arm", "upright")
DRIVEN_AXLES = ("front", "rear", "all")
GRAVITY_M_PER_S2 = 9.81
NAME_PATTERN = re.compile(r"^[a-z0-9_]+$")  # vehicle and tire names
# Share of a corner's unsprung mass on each body of the MJCF corner (suspension_sim.mjcf); the
# upright takes the rest. Here because the schema's wheel check needs the wheel body's mass.
LINK_MASS_SHARE = {"lower_arm": 0.06, "upper_arm": 0.04, "tie_rod": 0.015, "pushrod": 0.015, "wheel": 0.55}


class VehicleFileError(ValueError):
    """A vehicle file is malformed; the message is one line: ``<file>: <field>: <problem>``."""


@dataclass(frozen=True)
class Chassis:
    """Sprung mass (with driver) and the body's size."""

    sprung_mass_kg: float
    inertia_kg_m2: Vec3  # principal inertia about the sprung CG, vehicle axes (Ixx, Iyy, Izz)
    cg_behind_front_axle_m: float  # a: horizontal distance of the sprung CG behind the front axle
    cg_height_m: float  # height of the sprung CG above the ground at design ride height
    wheelbase_m: float
    body_width_m: float  # overall width w (ISO 3888-2 cone lanes are sized from it)
    body_length_m: float
    cg_left_of_centre_m: float = 0.0  # lateral offset of the sprung CG (an as-built instance's payload; 0 as drawn)


@dataclass(frozen=True)
class Loading:
    """Where a car's payload sits and how much it may carry (vehicle frame: x forward of the front axle, y left, z up).

    The chassis' sprung mass is the car in running order (EU convention): ``nominal_driver_kg`` on
    seat 0 and ``nominal_fuel_kg`` in the tank. An as-built instance (:mod:`suspension_sim.variation`)
    adds occupants, luggage and fuel as point masses at these positions, up to ``gross_vehicle_mass_kg``.
    """

    seat_positions_m: tuple[Vec3, ...]  # occupant CG per seat; seat 0 is the driver's
    boot_position_m: Vec3  # CG of the luggage
    max_luggage_kg: float
    fuel_tank_position_m: Vec3
    fuel_capacity_kg: float
    gross_vehicle_mass_kg: float  # technically permissible maximum laden mass
    nominal_driver_kg: float = 75.0  # driver in the sprung mass (EU mass in running order)
    nominal_fuel_kg: float = 0.0  # fuel in the sprung mass


@dataclass(frozen=True)
class Hardpoints:
    """Left-corner hardpoints in the axle frame at design ride height (m).

    The paper's knuckle points: s1 = ``uca_outer``, s2 = ``tie_rod_outer``, s3 = ``lca_outer``;
    p2/p1 = ``coilover_chassis``/``coilover_arm``. ``coilover_arm`` sits on the lower arm for a
    double wishbone and on the rocker for a pushrod/rocker corner. ``tie_rod_inner`` is on the
    steering rack for a steered axle and on the chassis (toe link) otherwise.
    """

    uca_front: Vec3
    uca_rear: Vec3
    uca_outer: Vec3
    lca_front: Vec3
    lca_rear: Vec3
    lca_outer: Vec3
    tie_rod_inner: Vec3
    tie_rod_outer: Vec3
    wheel_center: Vec3
    coilover_chassis: Vec3
    coilover_arm: Vec3
    pushrod_outer: Vec3 | None = None
    pushrod_inner: Vec3 | None = None
    rocker_pivot: Vec3 | None = None
    rocker_axis: Vec3 | None = None  # a second point on the rocker's rotation axis

    def array(self, name: str) -> np.ndarray:
        value = getattr(self, name)
        return np.array(value, dtype=float)


@dataclass(frozen=True)
class Damper:
    """Nonlinear damper: piecewise-linear force-velocity tables, separate bump and rebound, plus seal
    friction and gas force.

    Velocities are the damper's compression (bump) or extension (rebound) speed, >= 0, starting
    at 0; forces are the resisting force magnitudes. Beyond the last point the last slope holds.
    Seal friction is a smoothed Coulomb force ``F_f tanh(v / v_s)`` against the motion; the gas
    force is the constant preload ``p A_rod`` pushing the ends apart. Both are 0 as drawn.
    """

    bump_velocity_m_per_s: tuple[float, ...]
    bump_force_N: tuple[float, ...]
    rebound_velocity_m_per_s: tuple[float, ...]
    rebound_force_N: tuple[float, ...]
    friction_N: float = 0.0
    friction_velocity_m_per_s: float = 0.01  # v_s of the tanh
    gas_force_N: float = 0.0

    def force(self, compression_velocity_m_per_s: np.ndarray | float) -> np.ndarray:
        """Damper force along the coil-over, positive when it pushes the ends apart (in bump)."""
        v = np.asarray(compression_velocity_m_per_s, dtype=float)
        bump = _extrapolated_interp(v, self.bump_velocity_m_per_s, self.bump_force_N)
        rebound = _extrapolated_interp(-v, self.rebound_velocity_m_per_s, self.rebound_force_N)
        return np.where(v >= 0.0, bump, -rebound) + self.gas_force_N + self.friction_N * np.tanh(v / self.friction_velocity_m_per_s)

    def table(self) -> np.ndarray:
        """Signed (velocity, force) table over rebound and bump, for the compiled kernel."""
        rv = -np.array(self.rebound_velocity_m_per_s[:0:-1])
        rf = -np.array(self.rebound_force_N[:0:-1])
        v = np.concatenate([rv, self.bump_velocity_m_per_s])
        f = np.concatenate([rf, self.bump_force_N])
        return np.stack([v, f], axis=1)


def _extrapolated_interp(x: np.ndarray, xp: tuple[float, ...], fp: tuple[float, ...]) -> np.ndarray:
    slope = (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    inside = np.interp(x, xp, fp)
    return np.where(x > xp[-1], fp[-1] + slope * (x - xp[-1]), inside)


@dataclass(frozen=True)
class Compliance:
    """Elastokinematics of one axle's corners (a ``[front.compliance]`` / ``[rear.compliance]`` table;
    absent: the rigid linkage of rod ends).

    Rubber bushings sit at both chassis pivots (front, rear) of each control arm: ``radial`` across
    the pivot axis, ``axial`` along it, ``torsional`` about it (rates per bushing; the two bushings of
    an arm act in parallel, and the torsional rate adds ``k_t (dtheta/dz)^2`` per arm to the wheel rate).
    The top mount is an axial spring and damper in series between the body and the coil-over's upper end;
    the drop links are the anti-roll bar's links to the lower arms, in series with the bar.
    """

    bushing_radial_N_per_m: float
    bushing_axial_N_per_m: float
    bushing_torsional_Nm_per_rad: float
    bushing_radial_damping_N_s_per_m: float
    bushing_axial_damping_N_s_per_m: float
    bushing_torsional_damping_Nm_s_per_rad: float
    top_mount_axial_N_per_m: float
    top_mount_damping_N_s_per_m: float
    drop_link_N_per_m: float
    # The spring free length of the rigid linkage (elasto.rigid, the ideal plant of --variation none): the TOML's value from
    # before issue 12, kept so that none reproduces those runs (the trim of today's rigid model differs by < 0.5 mm).
    rigid_spring_free_length_m: float | None = None


@dataclass(frozen=True)
class Axle:
    """One axle: suspension type, corner geometry, masses, spring, damper, bar and tire."""

    suspension: str
    track_m: float
    unsprung_mass_kg: float  # one corner: wheel, tire, hub, brake, upright and link share
    unsprung_inertia_kg_m2: Vec3  # wheel and tire about the wheel centre, wheel axes: (diametral, spin, diametral)
    spring_rate_N_per_m: float
    spring_free_length_m: float
    bump_stop_gap_m: float  # coil-over compression from design before the bump stop touches
    bump_stop_rate_N_per_m: float
    wheel_travel_bump_m: float
    wheel_travel_rebound_m: float
    anti_roll_bar_Nm_per_rad: float  # torsion rate on the difference of the two lower-arm angles
    static_camber_rad: float  # negative: top of the wheel leans inboard
    static_toe_rad: float  # positive: toe-in
    tire: TireParams
    damper: Damper
    hardpoints: Hardpoints
    pushrod_mount: str | None = None
    compliance: Compliance | None = None  # None: rigid pivots, top mount and drop links


@dataclass(frozen=True)
class Steering:
    """Rack-and-pinion steering driven from the steering-wheel angle."""

    ratio: float  # steering-wheel angle / mean road-wheel angle near centre
    rack_travel_m: float  # rack stroke each way from centre
    max_steering_wheel_angle_rad: float


@dataclass(frozen=True)
class Drivetrain:
    """Driven axle, torque and speed limits; ``half_shafts``: the drive torque comes through half-shafts from a
    chassis-mounted differential (reaction on the body), else from a motor at the wheel hinge (reaction on the upright)."""

    driven_axle: str
    max_drive_torque_Nm: float  # total at the driven wheels, split equally
    max_wheel_speed_rad_per_s: float
    half_shafts: bool = True


@dataclass(frozen=True)
class Brakes:
    max_torque_Nm: float  # total at all four wheels
    front_bias: float  # share of the brake torque on the front axle


@dataclass(frozen=True)
class Aero:
    """Aerodynamic force at the centre of pressure: F = 0.5 rho C A v^2 (drag back, lift up)."""

    drag_coefficient: float
    lift_coefficient: float  # negative for downforce
    frontal_area_m2: float
    cp_behind_front_axle_m: float
    cp_height_m: float
    air_density_kg_per_m3: float = 1.2


@dataclass(frozen=True)
class ChassisControl:
    """ABS and ESC of a production car (``[chassis_control]``; absent: neither, as on the FS car).

    ABS: per-wheel three-phase brake-torque modulation on the slip ratio at ``period_s``: dump at
    ``abs_dump_time_s`` (full to zero) below ``abs_release_slip``, re-apply at ``abs_rise_time_s``
    above ``abs_reapply_slip``, hold in between; off below ``abs_min_speed_m_per_s``.
    ESC: yaw-rate reference of the linear single-track model, body-slip threshold, one braked
    wheel, drive torque cut while it acts (:mod:`suspension_sim.chassis_control`).
    """

    abs: bool = False
    esc: bool = False
    period_s: float = 0.005
    abs_release_slip: float = -0.2
    abs_reapply_slip: float = -0.1
    abs_dump_time_s: float = 0.04
    abs_rise_time_s: float = 0.2
    abs_min_speed_m_per_s: float = 2.0
    esc_min_speed_m_per_s: float = 5.0
    esc_friction_coefficient: float = 0.9  # the friction the yaw-rate reference assumes: |r_ref| <= mu g / v
    esc_yaw_deadband_rad_per_s: float = 0.05
    esc_yaw_deadband_share: float = 0.2  # ... plus this share of |r_ref|
    esc_reference_lag_s: float = 0.15  # first-order lag of the steady-state yaw-rate reference
    esc_yaw_gain_per_s: float = 10.0  # yaw moment I_z k_p (r - r_ref)
    esc_yaw_derivative_s: float = 0.05  # ... plus I_z k_d d(r - r_ref)/dt
    esc_slip_threshold_rad: float = 0.07
    esc_slip_gain_per_s2: float = 40.0  # ... plus I_z k_beta (|beta| - threshold)
    esc_max_brake_share: float = 0.3  # ESC torque on one wheel, as a share of brakes.max_torque_Nm
    esc_rise_time_s: float = 0.15  # ESC torque from zero to its maximum


@dataclass(frozen=True)
class Vehicle:
    name: str
    vehicle_class: str
    description: str
    chassis: Chassis
    front: Axle
    rear: Axle
    steering: Steering
    drivetrain: Drivetrain
    brakes: Brakes
    aero: Aero
    loading: Loading | None = None  # None: the car carries no payload variation (a user file without a [loading] table)
    source: str = field(default="", compare=False)
    chassis_control: ChassisControl = ChassisControl()

    @property
    def axles(self) -> dict[str, Axle]:
        return {"front": self.front, "rear": self.rear}

    @property
    def total_mass_kg(self) -> float:
        return self.chassis.sprung_mass_kg + 2.0 * (self.front.unsprung_mass_kg + self.rear.unsprung_mass_kg)

    def static_axle_loads_N(self) -> tuple[float, float]:
        """Front and rear axle loads at rest from the schema's masses: m g b / L and m g a / L."""
        c, L = self.chassis, self.chassis.wheelbase_m
        moment_about_front = c.sprung_mass_kg * c.cg_behind_front_axle_m + 2.0 * self.rear.unsprung_mass_kg * L
        rear = GRAVITY_M_PER_S2 * moment_about_front / L
        return GRAVITY_M_PER_S2 * self.total_mass_kg - rear, rear

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (for Parquet metadata and JSON); tires as full parameter tables."""
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------------

_TABLE_TYPES = {Chassis, Hardpoints, Damper, Steering, Drivetrain, Brakes, Aero, Loading, Compliance, ChassisControl}


# --- names and paths: load_vehicle, resolve_vehicle_path, vehicle_names, the in-process registrations ---

_REGISTERED: dict[str, Vehicle] = {}


def load_vehicle(path_or_name: str | Path) -> Vehicle:
    """Load ``suspension_sim/models/vehicles/<name>.toml`` (by name) or a TOML file (by path) and validate it.

    A name given to :func:`register_vehicle` in this process returns that vehicle instead."""
    if isinstance(path_or_name, str) and path_or_name in _REGISTERED:
        return _REGISTERED[path_or_name]
    path = resolve_vehicle_path(path_or_name)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise VehicleFileError(f"{path}: not valid TOML: {' '.join(str(exc).split())}") from None
    except UnicodeDecodeError as exc:
        raise VehicleFileError(f"{path}: not a UTF-8 text file (byte {exc.start}): not a vehicle TOML") from None
    except OSError as exc:
        raise VehicleFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    vehicle = vehicle_from_dict(raw, source=str(path), base_dir=path.parent)
    if vehicle.name != path.stem:
        raise VehicleFileError(f"{path}: name: {vehicle.name!r} must equal the file name {path.stem!r}")
    return vehicle


def is_vehicle_path(path_or_name: str | Path) -> bool:
    """Whether a vehicle reference is meant as a file (it ends in ``.toml``) rather than a name."""
    return Path(path_or_name).suffix == ".toml"


def resolve_vehicle_path(path_or_name: str | Path) -> Path:
    if is_vehicle_path(path_or_name):
        path = Path(path_or_name).expanduser()
        if not path.is_file():
            raise VehicleFileError(f"{path}: no such vehicle file")
        return path
    candidate = VEHICLES_DIR / f"{path_or_name}.toml"
    if not NAME_PATTERN.match(str(path_or_name)) or not candidate.is_file():
        raise VehicleFileError(f"unknown vehicle '{path_or_name}'; valid: {', '.join(vehicle_names())}, or a path to a .toml file")
    return candidate


def vehicle_names() -> list[str]:
    """Names of the vehicles in ``suspension_sim/models/vehicles``, sorted."""
    return sorted(p.stem for p in VEHICLES_DIR.glob("*.toml"))


def register_vehicle(vehicle: Vehicle) -> None:
    """Make ``load_vehicle(vehicle.name)`` return ``vehicle`` in this process (ahead of a family file of that name)."""
    _REGISTERED[vehicle.name] = vehicle


def unregister_vehicle(name: str) -> None:
    _REGISTERED.pop(name, None)


def vehicle_from_params(params: dict[str, Any], source: str = "<vehicle parameters>") -> Vehicle:
    """The vehicle of a ``Vehicle.to_dict()`` (as stored with every dataset run, tires as full tables), validated."""

    def clean(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items() if v is not None}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value

    if not isinstance(params, dict):
        raise VehicleFileError(f"{source}: expected a table of vehicle parameters, got {type(params).__name__}")
    raw = clean(params)
    raw.pop("source", None)
    return vehicle_from_dict(raw, source=source)


def vehicle_from_dict(raw: dict[str, Any], source: str = "<dict>", base_dir: str | Path | None = None) -> Vehicle:
    """Build and validate a :class:`Vehicle` from the nested dict of a TOML file (tire paths relative to ``base_dir``)."""
    data = dict(raw)
    axles = {}
    for axle_name in ("front", "rear"):
        table = _require_table(data, axle_name, source, "")
        axles[axle_name] = _build_axle(table, source, axle_name, base_dir)
    values: dict[str, Any] = {"front": axles["front"], "rear": axles["rear"], "source": source}
    top_hints = get_type_hints(Vehicle)
    for f in fields(Vehicle):
        if f.name in values:
            continue
        if f.name not in data:
            if f.default is not dataclasses.MISSING:
                continue
            raise VehicleFileError(f"{source}: {f.name}: missing")
        hint = top_hints[f.name]
        table_type = next((a for a in (hint, *get_args(hint)) if a in _TABLE_TYPES), None)
        if table_type is not None:
            values[f.name] = _build_table(table_type, _require_table(data, f.name, source, ""), source, f.name)
        else:
            values[f.name] = _coerce(data[f.name], hint, source, f.name)
    unknown = set(data) - {f.name for f in fields(Vehicle)}
    if unknown:
        raise VehicleFileError(f"{source}: {sorted(unknown)[0]}: unknown field")
    vehicle = Vehicle(**values)
    validate_vehicle(vehicle)
    return vehicle


def _require_table(data: dict[str, Any], key: str, source: str, prefix: str) -> dict[str, Any]:
    if key not in data:
        raise VehicleFileError(f"{source}: {prefix}{key}: missing table")
    table = data[key]
    if not isinstance(table, dict):
        raise VehicleFileError(f"{source}: {prefix}{key}: expected a table")
    return table


def _build_axle(table: dict[str, Any], source: str, name: str, base_dir: str | Path | None = None) -> Axle:
    table = dict(table)
    ref = table.pop("tire", None)
    overrides = table.pop("tire_overrides", {})
    try:
        tire = _axle_tire(ref, source, name, base_dir)
        if overrides:
            tire = TireParams.from_dict({**dataclasses.asdict(tire), **overrides}, source=f"{source}: {name}.tire_overrides")
    except VehicleFileError:
        raise
    except ValueError as exc:
        raise VehicleFileError(" ".join(str(exc).split())) from None
    table["tire"] = tire
    return _build_table(Axle, table, source, name)


def _axle_tire(ref: Any, source: str, name: str, base_dir: str | Path | None) -> TireParams:
    """An axle's ``tire``: a registered name, a .toml/.tir path (relative to ``base_dir``) or an inline table."""
    if isinstance(ref, dict):
        return TireParams.from_dict(ref, source=f"{source}: {name}.tire")
    if not isinstance(ref, str):
        raise VehicleFileError(f"{source}: {name}.tire: missing (name of a file in suspension_sim/models/tires, or a path to a .toml or .tir file)")
    if is_tire_path(ref):
        try:
            return load_tire_file(ref, base_dir)
        except ValueError as exc:
            raise VehicleFileError(f"{source}: {name}.tire: {' '.join(str(exc).split())}") from None
    if not NAME_PATTERN.match(ref):
        raise VehicleFileError(f"{source}: {name}.tire: {ref!r} is not a tire name ({NAME_PATTERN.pattern}, "
                               "the stem of a file in suspension_sim/models/tires) nor a path ending in .toml or .tir")
    tire_path = TIRES_DIR / f"{ref}.toml"
    if not tire_path.is_file():
        valid = ", ".join(sorted(p.stem for p in TIRES_DIR.glob("*.toml")))
        raise VehicleFileError(f"{source}: {name}.tire: unknown tire '{ref}'; valid: {valid}, or a path to a .toml or .tir file")
    return load_tire(tire_path)


def _build_table(cls: type, table: dict[str, Any], source: str, prefix: str) -> Any:
    hints = get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    unknown = set(table) - known
    if unknown:
        raise VehicleFileError(f"{source}: {prefix}.{sorted(unknown)[0]}: unknown field")
    values = {}
    for f in fields(cls):
        key = f"{prefix}.{f.name}"
        if f.name not in table:
            if f.default is not dataclasses.MISSING:
                continue
            raise VehicleFileError(f"{source}: {key}: missing")
        hint = hints[f.name]
        value = table[f.name]
        if get_origin(hint) is not None and type(None) in get_args(hint) and set(get_args(hint)) & _TABLE_TYPES:
            hint = next(a for a in get_args(hint) if a in _TABLE_TYPES)  # an optional table
        if hint in _TABLE_TYPES:
            if not isinstance(value, dict):
                raise VehicleFileError(f"{source}: {key}: expected a table")
            values[f.name] = _build_table(hint, value, source, key)
        elif hint is TireParams:
            values[f.name] = value
        else:
            values[f.name] = _coerce(value, hint, source, key)
    return cls(**values)


def _coerce(value: Any, hint: Any, source: str, key: str) -> Any:
    """Check a TOML value against a field's type hint and convert lists to tuples."""
    origin, args = get_origin(hint), get_args(hint)
    if origin is type(None) or hint is type(None):
        return None
    if args and type(None) in args:  # Optional[X]
        inner = next(a for a in args if a is not type(None))
        return _coerce(value, inner, source, key)
    if hint is bool:
        if not isinstance(value, bool):
            raise VehicleFileError(f"{source}: {key}: expected true or false, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise VehicleFileError(f"{source}: {key}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise VehicleFileError(f"{source}: {key}: must be finite, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise VehicleFileError(f"{source}: {key}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise VehicleFileError(f"{source}: {key}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], source, key) for v in value)
        if len(value) != len(args):
            raise VehicleFileError(f"{source}: {key}: expected {len(args)} numbers, got {len(value)}")
        return tuple(_coerce(v, a, source, key) for v, a in zip(value, args))
    raise TypeError(f"unsupported schema type {hint} for {key}")


def validate_vehicle(v: Vehicle) -> None:
    """Physical plausibility: positive masses and rates, consistent tables, closable linkages."""
    src = v.source or v.name
    fail = _Failer(src)
    if not NAME_PATTERN.match(v.name):
        fail("name", f"{v.name!r} is not a vehicle name ({NAME_PATTERN.pattern})")
    c = v.chassis
    for name in ("sprung_mass_kg", "cg_height_m", "wheelbase_m", "body_width_m", "body_length_m"):
        fail.positive(f"chassis.{name}", getattr(c, name))
    fail.inertia("chassis.inertia_kg_m2", c.inertia_kg_m2)
    if not 0.0 < c.cg_behind_front_axle_m < c.wheelbase_m:
        fail("chassis.cg_behind_front_axle_m", f"must lie between the axles (0, {c.wheelbase_m}), got {c.cg_behind_front_axle_m}")
    for axle_name, axle in v.axles.items():
        _validate_axle(fail, axle_name, axle)
    fail.positive("steering.ratio", v.steering.ratio)
    fail.positive("steering.rack_travel_m", v.steering.rack_travel_m)
    fail.positive("steering.max_steering_wheel_angle_rad", v.steering.max_steering_wheel_angle_rad)
    fail.choice("drivetrain.driven_axle", v.drivetrain.driven_axle, DRIVEN_AXLES)
    fail.positive("drivetrain.max_drive_torque_Nm", v.drivetrain.max_drive_torque_Nm)
    fail.positive("drivetrain.max_wheel_speed_rad_per_s", v.drivetrain.max_wheel_speed_rad_per_s)
    fail.positive("brakes.max_torque_Nm", v.brakes.max_torque_Nm)
    if not 0.0 <= v.brakes.front_bias <= 1.0:
        fail("brakes.front_bias", f"must lie in [0, 1], got {v.brakes.front_bias}")
    fail.non_negative("aero.drag_coefficient", v.aero.drag_coefficient)
    fail.positive("aero.frontal_area_m2", v.aero.frontal_area_m2)
    fail.positive("aero.air_density_kg_per_m3", v.aero.air_density_kg_per_m3)
    cc = v.chassis_control
    for name in ("period_s", "abs_dump_time_s", "abs_rise_time_s", "esc_friction_coefficient", "esc_max_brake_share", "esc_rise_time_s"):
        fail.positive(f"chassis_control.{name}", getattr(cc, name))
    for name in ("abs_min_speed_m_per_s", "esc_min_speed_m_per_s", "esc_yaw_deadband_rad_per_s", "esc_yaw_deadband_share",
                 "esc_reference_lag_s", "esc_yaw_gain_per_s",
                 "esc_yaw_derivative_s", "esc_slip_threshold_rad", "esc_slip_gain_per_s2"):
        fail.non_negative(f"chassis_control.{name}", getattr(cc, name))
    if not -1.0 < cc.abs_release_slip < cc.abs_reapply_slip < 0.0:
        fail("chassis_control.abs_release_slip", f"needs -1 < abs_release_slip < abs_reapply_slip < 0, got {cc.abs_release_slip}, {cc.abs_reapply_slip}")
    if abs(c.cg_left_of_centre_m) >= c.body_width_m / 2.0:
        fail("chassis.cg_left_of_centre_m", f"must lie within the body (|y| < {c.body_width_m / 2.0}), got {c.cg_left_of_centre_m}")
    if v.loading is not None:
        _validate_loading(fail, v, v.loading)


def _validate_loading(fail: "_Failer", v: Vehicle, ld: Loading) -> None:
    if not ld.seat_positions_m:
        fail("loading.seat_positions_m", "needs at least the driver's seat")
    for key in ("fuel_capacity_kg", "gross_vehicle_mass_kg", "nominal_driver_kg"):
        fail.positive(f"loading.{key}", getattr(ld, key))
    fail.non_negative("loading.max_luggage_kg", ld.max_luggage_kg)
    if not 0.0 <= ld.nominal_fuel_kg <= ld.fuel_capacity_kg:
        fail("loading.nominal_fuel_kg", f"must lie in [0, fuel_capacity_kg = {ld.fuel_capacity_kg}], got {ld.nominal_fuel_kg}")
    if ld.nominal_driver_kg + ld.nominal_fuel_kg >= v.chassis.sprung_mass_kg:
        fail("loading.nominal_driver_kg", "driver and fuel must be part of chassis.sprung_mass_kg")
    if v.total_mass_kg > ld.gross_vehicle_mass_kg + 1e-9:
        fail("loading.gross_vehicle_mass_kg", f"{ld.gross_vehicle_mass_kg} kg is below the car's mass in running order {v.total_mass_kg:.1f} kg")


def _validate_axle(fail: "_Failer", name: str, a: Axle) -> None:
    fail.choice(f"{name}.suspension", a.suspension, SUSPENSION_TYPES)
    for key in ("track_m", "unsprung_mass_kg", "spring_rate_N_per_m", "spring_free_length_m",
                "bump_stop_rate_N_per_m", "wheel_travel_bump_m", "wheel_travel_rebound_m"):
        fail.positive(f"{name}.{key}", getattr(a, key))
    fail.non_negative(f"{name}.bump_stop_gap_m", a.bump_stop_gap_m)
    fail.non_negative(f"{name}.anti_roll_bar_Nm_per_rad", a.anti_roll_bar_Nm_per_rad)
    fail.non_negative(f"{name}.damper.friction_N", a.damper.friction_N)
    fail.positive(f"{name}.damper.friction_velocity_m_per_s", a.damper.friction_velocity_m_per_s)
    fail.non_negative(f"{name}.damper.gas_force_N", a.damper.gas_force_N)
    fail.inertia(f"{name}.unsprung_inertia_kg_m2", a.unsprung_inertia_kg_m2)
    m_wheel = a.unsprung_mass_kg * LINK_MASS_SHARE["wheel"]
    gyration = math.sqrt(a.unsprung_inertia_kg_m2[1] / m_wheel)
    if gyration > a.tire.unloaded_radius_m:
        fail(f"{name}.unsprung_inertia_kg_m2", f"spin inertia {a.unsprung_inertia_kg_m2[1]} kg m^2 on the {m_wheel:.4g} kg wheel body "
             f"({LINK_MASS_SHARE['wheel']} x unsprung_mass_kg) is a radius of gyration of {gyration:.3f} m, more than the tire "
             f"radius {a.tire.unloaded_radius_m} m (a wheel and tire has about 0.6-0.8 x its radius)")
    for key in ("static_camber_rad", "static_toe_rad"):
        if abs(getattr(a, key)) > 0.1:
            fail(f"{name}.{key}", f"must be within +-0.1 rad, got {getattr(a, key)}")
    d = a.damper
    for side in ("bump", "rebound"):
        vel, force = getattr(d, f"{side}_velocity_m_per_s"), getattr(d, f"{side}_force_N")
        key = f"{name}.damper.{side}"
        if len(vel) != len(force) or len(vel) < 2:
            fail(f"{key}_force_N", "velocity and force tables need the same length, at least 2")
        if vel[0] != 0.0 or force[0] != 0.0:
            fail(f"{key}_velocity_m_per_s", "tables must start at (0, 0)")
        if any(b <= a_ for a_, b in zip(vel, vel[1:])):
            fail(f"{key}_velocity_m_per_s", "velocities must increase strictly")
        if any(b < a_ for a_, b in zip(force, force[1:])):
            fail(f"{key}_force_N", "forces must not decrease with velocity")
    hp = a.hardpoints
    pushrod_fields = ("pushrod_outer", "pushrod_inner", "rocker_pivot", "rocker_axis")
    if a.suspension == "pushrod_rocker":
        fail.choice(f"{name}.pushrod_mount", a.pushrod_mount, PUSHROD_MOUNTS)
        for key in pushrod_fields:
            if getattr(hp, key) is None:
                fail(f"{name}.hardpoints.{key}", "missing (needed by a pushrod_rocker suspension)")
    else:
        if a.pushrod_mount is not None:
            fail(f"{name}.pushrod_mount", "only for a pushrod_rocker suspension")
        for key in pushrod_fields:
            if getattr(hp, key) is not None:
                fail(f"{name}.hardpoints.{key}", "only for a pushrod_rocker suspension")
    wc = hp.wheel_center
    if abs(wc[1] - a.track_m / 2.0) > 1e-3:
        fail(f"{name}.hardpoints.wheel_center", f"y = {wc[1]} must equal track_m/2 = {a.track_m / 2.0}")
    if not 0.5 * a.tire.unloaded_radius_m < wc[2] <= a.tire.unloaded_radius_m:
        fail(f"{name}.hardpoints.wheel_center", f"z = {wc[2]} must be the loaded tire radius (<= {a.tire.unloaded_radius_m})")
    for f in fields(Hardpoints):
        p = getattr(hp, f.name)
        if p is not None and p[1] < 0.0:
            fail(f"{name}.hardpoints.{f.name}", "left-corner hardpoints need y >= 0")
    installed = float(np.linalg.norm(hp.array("coilover_chassis") - hp.array("coilover_arm")))
    if a.spring_free_length_m <= installed:
        fail(f"{name}.spring_free_length_m", f"{a.spring_free_length_m} must exceed the installed length {installed:.4f} (the spring carries load)")
    try:
        check_closure(a)
    except GeometryError as exc:
        fail(f"{name}.hardpoints.{exc.field}", str(exc))
    if a.compliance is not None:
        for f in fields(Compliance):
            check = fail.non_negative if "_damping_" in f.name else fail.positive
            if getattr(a.compliance, f.name) is not None:
                check(f"{name}.compliance.{f.name}", getattr(a.compliance, f.name))


class _Failer:
    def __init__(self, source: str) -> None:
        self.source = source

    def __call__(self, key: str, problem: str) -> None:
        raise VehicleFileError(f"{self.source}: {key}: {problem}")

    def positive(self, key: str, value: float) -> None:
        if not value > 0.0:
            self(key, f"must be positive, got {value}")

    def non_negative(self, key: str, value: float) -> None:
        if not value >= 0.0:
            self(key, f"must not be negative, got {value}")

    def choice(self, key: str, value: str | None, valid: tuple[str, ...]) -> None:
        if value not in valid:
            self(key, f"got {value!r}; valid: {', '.join(valid)}")

    def inertia(self, key: str, value: Vec3) -> None:
        ixx, iyy, izz = value
        if min(value) <= 0.0:
            self(key, f"principal inertias must be positive, got {value}")
        if ixx + iyy < izz or iyy + izz < ixx or izz + ixx < iyy:
            self(key, f"violates the triangle inequality: {value}")
