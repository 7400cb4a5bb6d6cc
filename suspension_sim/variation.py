"""As-built vehicle instances: the car a run drives, drawn from the nominal (as-drawn) vehicle.

A run at ``--variation production`` or ``worn`` drives an *instance* of the nominal vehicle, drawn
from the run's own stream ``default_rng(run_entropy(INSTANCE_STREAM, vehicle, scenario, seed))``
(:func:`instance_for_run`). The instance's values are ground truth: they go into the run's metadata
and the manifest, never to an estimator (estimators read the nominal TOML). ``none`` is the ideal
plant (:func:`ideal_plant`), the car as drawn: the nominal TOML with a rigid linkage, no ABS or ESC
and the drive torque on the wheel motors (reaction on the upright). The components are the
mismatches between that model and the car as built; production and worn switch them all on.

Components (each draws from its own child stream, so switching one off leaves the others' draws):

* ``load_state``: occupants (driver always, 0 to seats-1 passengers), luggage and fuel as point
  masses at the :class:`~suspension_sim.vehicle.Loading` positions, replacing the nominal driver and
  fuel; sprung mass, CG (x, y, z) and the diagonal inertia follow (parallel-axis theorem about the
  new CG; products of inertia dropped, the schema has principal axes), kept within the gross mass.
* ``tolerances``: per axle (the schema mirrors left and right) every hardpoint but the wheel
  centre, spring rate, spring load at design height (ride height, through the free length),
  damper force scale, anti-roll-bar rate, tyre vertical stiffness through inflation pressure
  (MF 6.1 ``Cz = Cz0 (1 + PFZ1 dp / p0)``), unsprung mass and tyre friction (MF ``pdx1``, ``pdy1``).
* ``damper``: seal friction (smoothed Coulomb) and gas force; the spring free length is shortened
  by ``F_gas / k`` (the OE spring is designed for the gas force, so ride height stays).
* ``load_cell``: per corner gain, zero offset, thermal drift and lateral cross-talk of the strut
  load cell (applied in ``datagen.sensors``), drawn here, rated at ``LOAD_CELL_RANGE`` x the static
  strut force.
* ``elastokinematics``: the TOML's ``[<axle>.compliance]`` (bushings, top mount, drop links;
  :mod:`suspension_sim.elasto`), with the bushing rates scaled by ``<axle>_bushing_rate_scale``
  (hardness spread; aged rubber at ``worn``); a rigid axle stays rigid.
* ``driveline``: half-shafts from a chassis-mounted differential (``drivetrain.half_shafts``, the
  drive reaction on the body); nothing is drawn.
* ``chassis_control``: the TOML's ABS and ESC (``[chassis_control]``; a car without them, as the
  FS car, has none); nothing is drawn.

The distributions are data (:class:`LevelSpec`, one per level, each with its source); README
"Vehicle variation" tabulates them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, fields

import numpy as np

from suspension_sim.elasto import rigid
from suspension_sim.seeding import run_entropy
from suspension_sim.trim import design_coilover_length_m
from suspension_sim.vehicle import Axle, Hardpoints, Vehicle, VehicleFileError, validate_vehicle

INSTANCE_STREAM = 0x1B57  # separates the instance draw from the other streams of a run
LEVELS = ("none", "production", "worn")
COMPONENTS = ("load_state", "tolerances", "damper", "load_cell", "elastokinematics", "driveline", "chassis_control")
LOAD_CELL_RANGE = 3.0  # rated force of a strut load cell / its static force (own choice: room for 3 g bumps)
CORNER_AXLES = (("fl", "front"), ("fr", "front"), ("rl", "rear"), ("rr", "rear"))
Truth = dict[str, float | int | str]


class VariationError(ValueError):
    """An instance cannot be built (unknown level or component, payload over the gross mass); one line."""


@dataclass(frozen=True)
class Uniform:
    """A value drawn uniformly from [low, high]; ``source`` says where the band comes from."""

    low: float
    high: float
    source: str

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class LevelSpec:
    """The distributions of one variation level (README "Vehicle variation" lists them with sources)."""

    name: str
    components: tuple[str, ...]
    occupant_kg: Uniform
    luggage_fraction: Uniform  # of Loading.max_luggage_kg
    fuel_fraction: Uniform  # of Loading.fuel_capacity_kg
    hardpoint_offset_m: Uniform  # per coordinate of each hardpoint
    spring_rate_scale: Uniform
    spring_load_scale: Uniform  # spring force at the design length (sets ride height)
    damper_force_scale: Uniform
    anti_roll_bar_scale: Uniform
    tire_pressure_fraction: Uniform  # dp / p0
    tire_pressure_sensitivity: float  # PFZ1 of Cz = Cz0 (1 + PFZ1 dp / p0)
    unsprung_mass_scale: Uniform
    tire_friction_scale: Uniform
    damper_friction_N: Uniform
    damper_gas_fraction: Uniform  # gas force / the static coil-over force as drawn
    load_cell_gain: Uniform
    load_cell_offset_fraction: Uniform  # zero offset / rated force
    load_cell_zero_tc_per_K: Uniform  # zero drift / rated force per kelvin
    load_cell_temperature_rise_K: Uniform  # over the run, first order
    load_cell_time_constant_s: Uniform
    load_cell_crosstalk: Uniform  # measured strut force per N of tyre lateral force
    bushing_rate_scale: Uniform


_OCCUPANT = Uniform(50.0, 110.0, "Hybrid III 5th-pct female 50 kg to above the 95th-pct male 100 kg; US mean male 89.8 kg (reference 2.1)")
_FUEL = Uniform(0.1, 1.0, "own choice: a tenth to a full tank")
PRODUCTION = LevelSpec(
    name="production",
    components=COMPONENTS,
    occupant_kg=_OCCUPANT,
    luggage_fraction=Uniform(0.0, 1.0, "own choice: empty to the boot limit"),
    fuel_fraction=_FUEL,
    hardpoint_offset_m=Uniform(-0.001, 0.001, "issue 12 (about +-1 mm); Holden VY body points +-1.5 mm, damper brackets +-0.5 mm (reference 1.1)"),
    spring_rate_scale=Uniform(0.95, 1.05, "coil spring rate grade 1 +-5 % (GB/T 1239.2, reference 1.3)"),
    spring_load_scale=Uniform(0.95, 1.05, "load at a set height, same band as the rate (GB/T 1239.2, reference 1.3)"),
    damper_force_scale=Uniform(0.90, 1.10, "OE damper dyno bands +-10..16 % (Lada 2115 factory manual, reference 1.4)"),
    anti_roll_bar_scale=Uniform(0.95, 1.05, "own estimate: torsion rate ~ d^4, +-1.2 % bar diameter (no source found, reference 1.3)"),
    tire_pressure_fraction=Uniform(-0.12, 0.04, "own estimate from about -0.3..+0.1 bar on 2.1-2.4 bar placards: loss 0.07 bar/month, "
                                   "27 % of cars with a tyre 0.55 bar low (NHTSA, reference 1.6)"),
    tire_pressure_sensitivity=0.88,  # PFZ1 0.882 (MF 6.1 example tyre, reference 1.5)
    unsprung_mass_scale=Uniform(0.97, 1.03, "own estimate (tyre and wheel mass spread, reference 1.7, is across fitments)"),
    tire_friction_scale=Uniform(0.95, 1.05, "own estimate (tyre temperature and age change stiffness 5-10 %, TRL RR25, reference 1.5)"),
    damper_friction_N=Uniform(20.0, 55.0, "damper friction <= 55 N at low speed (damper requirement text, reference 4)"),
    damper_gas_fraction=Uniform(0.03, 0.20, "twin-tube 3.4-6.9 bar to monotube 25 bar on a 20 mm rod: 0.1-0.8 kN (derived, reference 4), "
                                "on a 4 kN passenger-car strut (own scaling, so a light car gets a small damper)"),
    load_cell_gain=Uniform(0.99, 1.01, "own estimate for a calibrated cell (uncalibrated sensitivity +-20 %, non-linearity 0.2 % FS, reference 5)"),
    load_cell_offset_fraction=Uniform(-0.005, 0.005, "own estimate after taring (zero balance +-0.05 mV/V of 1.5 mV/V, reference 5)"),
    load_cell_zero_tc_per_K=Uniform(-5e-5, 5e-5, "zero temperature effect 0.05 % FS per 10 K (Octogon FRB, HBM, reference 5)"),
    load_cell_temperature_rise_K=Uniform(0.0, 30.0, "own estimate: the top mount warms with the damper over a drive"),
    load_cell_time_constant_s=Uniform(60.0, 600.0, "own estimate: thermal time constant of a strut top"),
    load_cell_crosstalk=Uniform(-0.02, 0.02, "raw cross-talk 1-5 % per channel (Humanetics, reference 5); lower end for a strut cell"),
    bushing_rate_scale=Uniform(0.90, 1.10, "bush hardness +-5 Shore A (reference 1.1), about +-10 % rate (own conversion)"),
)
WORN = dataclasses.replace(
    PRODUCTION,
    name="worn",
    hardpoint_offset_m=Uniform(-0.0015, 0.0015, "Holden VY body-point repair target +-1.5 mm (reference 1.1)"),
    spring_load_scale=Uniform(0.90, 1.00, "own estimate: spring sag, up to the grade-2 band -10 % (reference 1.3)"),
    damper_force_scale=Uniform(0.60, 0.90, "own estimate: worn dampers; foaming costs up to 50 % (reference 4)"),
    tire_pressure_fraction=Uniform(-0.25, 0.0, "0.55 bar low on 2.1-2.4 bar placards: a quarter of cars (NHTSA, reference 1.6)"),
    tire_friction_scale=Uniform(0.85, 1.0, "own estimate: hardened, worn tyres (age hardening +5 % stiffness, TRL RR25, reference 1.5)"),
    damper_friction_N=Uniform(55.0, 150.0, "damper friction <= 150 N with 300-1200 N side load (damper requirement text, reference 4)"),
    damper_gas_fraction=Uniform(0.01, 0.10, "own estimate: gas partly lost (half the production band)"),
    load_cell_gain=Uniform(0.97, 1.03, "own estimate: a cell out of calibration"),
    load_cell_offset_fraction=Uniform(-0.02, 0.02, "own estimate: untared zero (zero balance up to 3 % FS, reference 5)"),
    load_cell_zero_tc_per_K=Uniform(-5e-4, 5e-4, "own estimate: ten times the data-sheet zero drift (a drifting, aged cell)"),
    load_cell_crosstalk=Uniform(-0.05, 0.05, "raw cross-talk up to 5 % per channel (Humanetics, reference 5)"),
    bushing_rate_scale=Uniform(0.75, 0.85, "aged bushes: >= 20 % stiffness decay means replace (Tesla service manual, reference 1.7)"),
)
SPECS = {"production": PRODUCTION, "worn": WORN}


@dataclass(frozen=True)
class Instance:
    """One as-built car: ``vehicle`` is what the simulator drives, ``truth`` the drawn values (flat, JSON-able, SI keys)."""

    level: str
    vehicle: Vehicle
    truth: Truth


def instance_rng(vehicle: str, scenario: str, seed: int) -> np.random.Generator:
    """The run's instance stream (``suspension_sim.seeding.run_entropy``)."""
    return np.random.default_rng(run_entropy(INSTANCE_STREAM, vehicle, scenario, seed))


def instance_for_run(nominal: Vehicle, level: str, scenario: str, seed: int, components: Collection[str] | None = None) -> Instance:
    """The instance a run (vehicle, scenario, seed) drives at ``level``."""
    return draw_instance(nominal, level, instance_rng(nominal.name, scenario, seed), components)


def check_level(level: str) -> str:
    if level not in LEVELS:
        raise VariationError(f"variation: got {level!r}; valid: {', '.join(LEVELS)}")
    return level


def draw_instance(nominal: Vehicle, level: str, rng: np.random.Generator, components: Collection[str] | None = None) -> Instance:
    """Draw an as-built instance of ``nominal`` at ``level``; ``components`` (None: all of the level's) picks which vary."""
    check_level(level)
    unknown = sorted(set(components or ()) - set(COMPONENTS))
    if unknown:
        raise VariationError(f"components: unknown {unknown[0]!r}; valid: {', '.join(COMPONENTS)}")
    ideal = ideal_plant(nominal)
    if level == "none":
        return Instance(level, ideal, {})
    spec = SPECS[level]
    active = set(spec.components if components is None else components) & set(spec.components)
    streams = dict(zip(COMPONENTS, rng.spawn(len(COMPONENTS))))
    vehicle, truth = ideal, {}
    for name in _APPLY:  # each component draws from its own child stream; the load state fits the as-built masses
        if name in active:
            args = (vehicle, spec, streams[name], nominal) if name in _FROM_NOMINAL else (vehicle, spec, streams[name])
            vehicle, part = _APPLY[name](*args)
            truth.update(part)
    try:
        validate_vehicle(vehicle)
    except VehicleFileError as exc:
        raise VariationError(f"{level} instance of {nominal.name}: {exc}") from None
    return Instance(level, vehicle, truth)


def ideal_plant(nominal: Vehicle) -> Vehicle:
    """The car as drawn: rigid linkage, no ABS or ESC, drive torque on the wheel motors (the plant before issue 12)."""
    return dataclasses.replace(rigid(nominal), chassis_control=dataclasses.replace(nominal.chassis_control, abs=False, esc=False),
                               drivetrain=dataclasses.replace(nominal.drivetrain, half_shafts=False))


# --- load state ---

def loaded_vehicle(v: Vehicle, occupants_kg: Sequence[float], luggage_kg: float = 0.0, fuel_kg: float | None = None) -> tuple[Vehicle, Truth]:
    """``v`` with occupants (``occupants_kg[i]`` on seat i, seat 0 the driver, replacing the nominal one), luggage and
    fuel as point masses on the sprung body; CG by the moment balance, inertia by the parallel-axis theorem.

    Raises :class:`VariationError` if the loading does not fit the seats, boot, tank or gross mass."""
    ld = v.loading
    if ld is None:
        raise VariationError(f"{v.source or v.name}: loading: missing table (needed to vary the load state; or use --variation none)")
    fuel = ld.nominal_fuel_kg if fuel_kg is None else fuel_kg
    if not 1 <= len(occupants_kg) <= len(ld.seat_positions_m):
        raise VariationError(f"{v.name}: occupants: {len(occupants_kg)} for {len(ld.seat_positions_m)} seats (the driver is seat 0)")
    if not 0.0 <= luggage_kg <= ld.max_luggage_kg:
        raise VariationError(f"{v.name}: luggage {luggage_kg:.1f} kg outside [0, loading.max_luggage_kg = {ld.max_luggage_kg}]")
    if not 0.0 <= fuel <= ld.fuel_capacity_kg:
        raise VariationError(f"{v.name}: fuel {fuel:.1f} kg outside [0, loading.fuel_capacity_kg = {ld.fuel_capacity_kg}]")
    points = [(occupants_kg[0] - ld.nominal_driver_kg, ld.seat_positions_m[0])]
    points += [(m, p) for m, p in zip(occupants_kg[1:], ld.seat_positions_m[1:])]
    points += [(luggage_kg, ld.boot_position_m), (fuel - ld.nominal_fuel_kg, ld.fuel_tank_position_m)]
    payload = sum(m for m, _ in points)
    total = v.total_mass_kg + payload
    if total > ld.gross_vehicle_mass_kg + 1e-9:
        raise VariationError(f"{v.name}: loading: {total:.1f} kg laden exceeds loading.gross_vehicle_mass_kg = {ld.gross_vehicle_mass_kg}")
    c = v.chassis
    body = np.array([-c.cg_behind_front_axle_m, c.cg_left_of_centre_m, c.cg_height_m])
    m_sprung = c.sprung_mass_kg + payload
    cg = (c.sprung_mass_kg * body + sum(m * np.asarray(p) for m, p in points)) / m_sprung
    inertia = np.diag(c.inertia_kg_m2) + _point_inertia(c.sprung_mass_kg, body - cg)
    for m, p in points:
        inertia += _point_inertia(m, np.asarray(p) - cg)
    diag = tuple(float(x) for x in np.diag(inertia))
    chassis = dataclasses.replace(c, sprung_mass_kg=float(m_sprung), cg_behind_front_axle_m=float(-cg[0]),
                                  cg_left_of_centre_m=float(cg[1]), cg_height_m=float(cg[2]), inertia_kg_m2=diag)
    truth: Truth = {"payload_kg": float(payload), "occupant_count": len(occupants_kg), "driver_kg": float(occupants_kg[0]),
                    "passengers_kg": float(sum(occupants_kg[1:])), "luggage_kg": float(luggage_kg), "fuel_kg": float(fuel),
                    "total_mass_kg": float(total), "sprung_mass_kg": float(m_sprung),
                    "sprung_cg_behind_front_axle_m": float(-cg[0]), "sprung_cg_left_of_centre_m": float(cg[1]),
                    "sprung_cg_height_m": float(cg[2]), "sprung_ixx_kg_m2": diag[0], "sprung_iyy_kg_m2": diag[1], "sprung_izz_kg_m2": diag[2]}
    return dataclasses.replace(v, chassis=chassis), truth


def _point_inertia(mass: float, d: np.ndarray) -> np.ndarray:
    """Inertia of a point mass at offset ``d`` from the reference point: m (|d|^2 E - d d^T)."""
    return mass * (float(d @ d) * np.eye(3) - np.outer(d, d))


def _load_state(v: Vehicle, spec: LevelSpec, rng: np.random.Generator) -> tuple[Vehicle, Truth]:
    """Driver, 0 to seats-1 passengers, luggage and fuel; luggage, then passengers, then fuel are cut to fit the gross mass."""
    ld = v.loading
    if ld is None:
        raise VariationError(f"{v.source or v.name}: loading: missing table (needed to vary the load state; or use --variation none)")
    seats = len(ld.seat_positions_m)
    occupants = [spec.occupant_kg.draw(rng) for _ in range(seats)]
    count = 1 + int(rng.integers(0, seats))
    luggage = spec.luggage_fraction.draw(rng) * ld.max_luggage_kg
    fuel = spec.fuel_fraction.draw(rng) * ld.fuel_capacity_kg
    base = v.total_mass_kg - ld.nominal_driver_kg - ld.nominal_fuel_kg + fuel
    while True:
        room = ld.gross_vehicle_mass_kg - base - sum(occupants[:count])
        if room >= 0.0 or count == 1:
            break
        count -= 1
    fuel = max(fuel + min(room, 0.0), 0.0)
    luggage = min(luggage, max(room, 0.0))
    return loaded_vehicle(v, occupants[:count], luggage, fuel)


# --- production tolerances ---

def _tolerances(v: Vehicle, spec: LevelSpec, rng: np.random.Generator) -> tuple[Vehicle, Truth]:
    truth: Truth = {}
    axles = {}
    for axle_name, a in v.axles.items():
        p = f"{axle_name}_"
        offsets = {}
        for f in fields(Hardpoints):
            point = getattr(a.hardpoints, f.name)
            if point is None or f.name == "wheel_center":
                continue
            d = [spec.hardpoint_offset_m.draw(rng) for _ in range(3)]
            offsets[f.name] = tuple(x + dx for x, dx in zip(point, d))
            truth.update({f"{p}{f.name}_d{axis}_m": dx for axis, dx in zip("xyz", d)})
        s = {key: getattr(spec, key).draw(rng) for key in ("spring_rate_scale", "spring_load_scale", "damper_force_scale",
                                                         "anti_roll_bar_scale", "tire_pressure_fraction", "unsprung_mass_scale",
                                                         "tire_friction_scale")}
        k = a.spring_rate_N_per_m * s["spring_rate_scale"]
        design = design_coilover_length_m(v, axle_name)
        free = design + s["spring_load_scale"] * a.spring_rate_N_per_m * (a.spring_free_length_m - design) / k
        cz_scale = 1.0 + spec.tire_pressure_sensitivity * s["tire_pressure_fraction"]
        t = a.tire
        tire = dataclasses.replace(t, vertical_stiffness_N_per_m=t.vertical_stiffness_N_per_m * cz_scale,
                                   pdx1=t.pdx1 * s["tire_friction_scale"], pdy1=t.pdy1 * s["tire_friction_scale"])
        d = a.damper
        damper = dataclasses.replace(d, bump_force_N=tuple(x * s["damper_force_scale"] for x in d.bump_force_N),
                                     rebound_force_N=tuple(x * s["damper_force_scale"] for x in d.rebound_force_N))
        m_u = a.unsprung_mass_kg * s["unsprung_mass_scale"]
        axles[axle_name] = dataclasses.replace(
            a, hardpoints=dataclasses.replace(a.hardpoints, **offsets), spring_rate_N_per_m=k, spring_free_length_m=free,
            anti_roll_bar_Nm_per_rad=a.anti_roll_bar_Nm_per_rad * s["anti_roll_bar_scale"], tire=tire, damper=damper,
            unsprung_mass_kg=m_u, unsprung_inertia_kg_m2=tuple(x * s["unsprung_mass_scale"] for x in a.unsprung_inertia_kg_m2))
        truth.update({p + key: value for key, value in s.items()})
        truth[f"{p}tire_vertical_stiffness_scale"] = cz_scale
        truth[f"{p}spring_free_length_m"] = free
    return _with_axles(v, axles), truth


def _with_axles(v: Vehicle, axles: dict[str, Axle]) -> Vehicle:
    return dataclasses.replace(v, front=axles["front"], rear=axles["rear"])


# --- damper seal friction and gas force ---

def _damper(v: Vehicle, spec: LevelSpec, rng: np.random.Generator) -> tuple[Vehicle, Truth]:
    truth: Truth = {}
    axles = {}
    for axle_name, a in v.axles.items():
        friction, gas = spec.damper_friction_N.draw(rng), spec.damper_gas_fraction.draw(rng) * static_strut_force_N(v, axle_name)
        damper = dataclasses.replace(a.damper, friction_N=friction, gas_force_N=gas)
        axles[axle_name] = dataclasses.replace(a, damper=damper, spring_free_length_m=a.spring_free_length_m - gas / a.spring_rate_N_per_m)
        truth.update({f"{axle_name}_damper_friction_N": friction, f"{axle_name}_damper_gas_force_N": gas})
    return _with_axles(v, axles), truth


# --- strut load cell ---

def static_strut_force_N(v: Vehicle, axle: str) -> float:
    """Spring force at the design length, ``k (L0 - L_design) + F_gas``: the static strut force as drawn."""
    a = v.axles[axle]
    return a.spring_rate_N_per_m * (a.spring_free_length_m - design_coilover_length_m(v, axle)) + a.damper.gas_force_N


def _load_cell(v: Vehicle, spec: LevelSpec, rng: np.random.Generator) -> tuple[Vehicle, Truth]:
    truth: Truth = {}
    for corner, axle in CORNER_AXLES:
        rated = LOAD_CELL_RANGE * abs(static_strut_force_N(v, axle))
        p = f"{corner}_load_cell_"
        truth[p + "rated_N"] = rated
        truth[p + "gain"] = spec.load_cell_gain.draw(rng)
        truth[p + "offset_N"] = spec.load_cell_offset_fraction.draw(rng) * rated
        truth[p + "drift_N"] = spec.load_cell_zero_tc_per_K.draw(rng) * rated * spec.load_cell_temperature_rise_K.draw(rng)
        truth[p + "drift_time_constant_s"] = spec.load_cell_time_constant_s.draw(rng)
        truth[p + "crosstalk"] = spec.load_cell_crosstalk.draw(rng)
    return v, truth


def load_cell_reading_N(force_N: np.ndarray, lateral_force_N: np.ndarray, time_s: np.ndarray, truth: Truth, corner: str) -> np.ndarray:
    """What a strut load cell reads: ``g (F + c F_y) + F_0 + D (1 - exp(-t / tau))`` (gain, cross-talk from the tyre's
    lateral force, zero offset, first-order thermal zero drift); ``force_N`` itself if ``truth`` has no load cell."""
    p = f"{corner}_load_cell_"
    if p + "gain" not in truth:
        return force_N
    g, c, f0, drift, tau = (float(truth[p + k]) for k in ("gain", "crosstalk", "offset_N", "drift_N", "drift_time_constant_s"))
    return g * (force_N + c * lateral_force_N) + f0 + drift * -np.expm1(-(time_s - time_s[0]) / tau)


# --- elastokinematics, driveline, chassis control: the nominal car's parts the ideal plant leaves out ---

_BUSHING_RATES = ("bushing_radial_N_per_m", "bushing_axial_N_per_m", "bushing_torsional_Nm_per_rad")


def _elastokinematics(v: Vehicle, spec: LevelSpec, rng: np.random.Generator, nominal: Vehicle) -> tuple[Vehicle, Truth]:
    """The nominal compliance, on the nominal (compliant-trimmed) spring free length, with the bushing rates scaled by
    ``<axle>_bushing_rate_scale`` (drawn for a rigid axle too). Applied first: the other components vary this car."""
    truth: Truth = {}
    axles = {}
    for axle_name, a in v.axles.items():
        scale = spec.bushing_rate_scale.draw(rng)
        truth[f"{axle_name}_bushing_rate_scale"] = scale
        n = nominal.axles[axle_name]
        c = n.compliance
        if c is not None:
            c = dataclasses.replace(c, **{name: getattr(c, name) * scale for name in _BUSHING_RATES})
        axles[axle_name] = dataclasses.replace(a, compliance=c, spring_free_length_m=n.spring_free_length_m)
    return _with_axles(v, axles), truth


def _driveline(v: Vehicle, spec: LevelSpec, rng: np.random.Generator, nominal: Vehicle) -> tuple[Vehicle, Truth]:
    return dataclasses.replace(v, drivetrain=dataclasses.replace(v.drivetrain, half_shafts=nominal.drivetrain.half_shafts)), {}


def _chassis_control(v: Vehicle, spec: LevelSpec, rng: np.random.Generator, nominal: Vehicle) -> tuple[Vehicle, Truth]:
    return dataclasses.replace(v, chassis_control=nominal.chassis_control), {}


Draw = Callable[[Vehicle, LevelSpec, np.random.Generator], tuple[Vehicle, Truth]]
Restore = Callable[[Vehicle, LevelSpec, np.random.Generator, Vehicle], tuple[Vehicle, Truth]]  # ... and the nominal car
_APPLY: dict[str, Draw | Restore] = {  # in the order applied
    "elastokinematics": _elastokinematics, "tolerances": _tolerances, "damper": _damper, "load_state": _load_state,
    "load_cell": _load_cell, "driveline": _driveline, "chassis_control": _chassis_control,
}
_FROM_NOMINAL = frozenset({"elastokinematics", "driveline", "chassis_control"})

