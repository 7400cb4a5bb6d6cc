"""The one dataset column schema: names, dtypes, units, kinds and corners of every column.

Column names (SI units):

* the unit is the last token: ``fl_fz_N``, ``fl_susp_travel_m``, ``imu_gyro_z_rad_per_s``,
  ``fl_sprung_acc_x_m_per_s2`` (``/`` is written ``_per_``, a power as a trailing digit);
  dimensionless columns carry no unit token (``fl_slip_ratio``);
* a measured channel has the plain name (it is the noisy sensor reading); its noise-free twin
  inserts ``_clean`` before the unit token: ``fl_susp_travel_m`` -> ``fl_susp_travel_clean_m``;
* corner columns start with the corner (``fl``, ``fr``, ``rl``, ``rr``); axes are the chassis
  axes (ISO 8855: x forward, y left, z up).

Kinds: ``key`` (identifies the run and sample), ``sensor`` (noisy reading), ``sensor_clean``
(the same reading, anti-alias filtered and decimated, without sensor errors), ``truth``
(simulator ground truth: tire forces and slips, contact point) and ``state`` (vehicle state and
driver commands). Truth and state pass through the same anti-alias filter as the sensors, so
targets and inputs are aligned; ``<c>_fz_sampled_N`` is the unfiltered load at the sample instant.
"""

from __future__ import annotations

from dataclasses import dataclass

import pyarrow as pa

from suspension_sim.mjcf import CORNERS, TIMESTEP_S

KINDS = ("key", "sensor", "sensor_clean", "truth", "state")
# The key columns rows are looked up by: defined here once, checked to be key columns of the schema below.
RUN_KEY = "run_id"
VEHICLE_KEY = "vehicle"
SCENARIO_KEY = "scenario"
TIME_KEY = "time_s"
RAW_RATE_HZ = 1.0 / TIMESTEP_S  # the simulator's step rate

_UNIT_TOKENS = {"": "", "1": "", "s": "s", "m": "m", "m/s": "m_per_s", "m/s^2": "m_per_s2", "rad": "rad",
                "rad/s": "rad_per_s", "N": "N", "N m": "Nm"}
_DTYPES = {"string": pa.string(), "int64": pa.int64(), "float32": pa.float32(), "float64": pa.float64()}


class DatasetError(ValueError):
    """Bad dataset input or file; the message is one line naming the file or the field."""


@dataclass(frozen=True)
class Column:
    """One dataset column: its name (with unit token), Arrow dtype, SI unit and role."""

    name: str
    dtype: str  # key of _DTYPES
    unit: str  # SI unit ("1": dimensionless, "": not a quantity)
    kind: str  # one of KINDS
    corner: str | None  # fl, fr, rl, rr or None for vehicle-level columns
    channel: str  # physical quantity family, e.g. "sprung_acc"; sensors look their noise up by it
    description: str

    @property
    def arrow_type(self) -> pa.DataType:
        return _DTYPES[self.dtype]

    def field(self) -> pa.Field:
        meta = {"unit": self.unit, "kind": self.kind, "corner": self.corner or "", "channel": self.channel,
                "description": self.description}
        return pa.field(self.name, self.arrow_type, nullable=False, metadata=meta)

    def to_dict(self) -> dict[str, str | None]:
        return {"name": self.name, "dtype": self.dtype, "unit": self.unit, "kind": self.kind, "corner": self.corner,
                "channel": self.channel, "description": self.description}


def _name(base: str, unit: str, clean: bool = False) -> str:
    token = _UNIT_TOKENS[unit]
    parts = [base] + (["clean"] if clean else []) + ([token] if token else [])
    return "_".join(parts)


def clean_name(name: str) -> str:
    """The noise-free twin of sensor column ``name`` (``_clean`` before the unit token)."""
    col = column(name)
    if col.kind != "sensor":
        raise DatasetError(f"column {name!r}: only sensor columns have a clean twin (kind is {col.kind!r})")
    return _CLEAN[name]


def _build() -> tuple[tuple[Column, ...], dict[str, str]]:
    cols: list[Column] = []
    clean_cols: list[Column] = []
    clean: dict[str, str] = {}

    def key(base: str, dtype: str, unit: str, desc: str) -> None:
        cols.append(Column(_name(base, unit), dtype, unit, "key", None, base, desc))

    def sensor(base: str, unit: str, corner: str | None, channel: str, desc: str) -> None:
        noisy = _name(base, unit)
        cols.append(Column(noisy, "float32", unit, "sensor", corner, channel, desc))
        clean_cols.append(Column(_name(base, unit, clean=True), "float32", unit, "sensor_clean", corner, channel,
                                 f"{desc} (anti-alias filtered and decimated, no sensor errors)"))
        clean[noisy] = clean_cols[-1].name

    def other(kind: str, base: str, unit: str, corner: str | None, channel: str, desc: str) -> None:
        cols.append(Column(_name(base, unit), "float64", unit, kind, corner, channel, desc))

    key(RUN_KEY, "string", "", "run identifier <group>/<scenario>/<vehicle>/<seed>")
    key(VEHICLE_KEY, "string", "", "vehicle name")
    key(SCENARIO_KEY, "string", "", "scenario name")
    key("group", "string", "", "scenario group")
    key("seed", "int64", "", "run seed")
    key("time", "float64", "s", "time since the start of the manoeuvre")
    sensor("steering_wheel_angle", "rad", None, "steering_wheel_angle", "steering-wheel angle, + left")
    for c in CORNERS:
        for axis in "xyz":
            sensor(f"{c}_sprung_acc_{axis}", "m/s^2", c, "sprung_acc", f"sprung-mass (chassis above the corner) specific force, chassis {axis}")
        for axis in "xyz":
            sensor(f"{c}_unsprung_acc_{axis}", "m/s^2", c, "unsprung_acc", f"unsprung-mass (knuckle) specific force, knuckle {axis}")
        sensor(f"{c}_susp_travel", "m", c, "susp_travel", "damper compression from the static (design) length, + bump")
        sensor(f"{c}_susp_vel", "m/s", c, "susp_vel", "damper compression rate, + bump")
        sensor(f"{c}_strut_force", "N", c, "strut_force", "pushrod axial force (pushrod corner) or coil-over force (double wishbone), + compression")
        sensor(f"{c}_wheel_speed", "rad/s", c, "wheel_speed", "wheel angular speed about its axle, + rolling forward")
    sensor("vehicle_speed", "m/s", None, "vehicle_speed", "speed over ground along the chassis x axis at the IMU")
    sensor("rack_pos", "m", None, "rack_pos", "steering-rack displacement from centre, + left")
    for axis in "xyz":
        sensor(f"imu_acc_{axis}", "m/s^2", None, "imu_acc", f"chassis IMU specific force, chassis {axis}")
    for axis in "xyz":
        sensor(f"imu_gyro_{axis}", "rad/s", None, "imu_gyro", f"chassis IMU angular rate about chassis {axis}")
    cols.extend(clean_cols)
    for c in CORNERS:
        other("truth", f"{c}_fz", "N", c, "fz", "vertical tire load, anti-alias filtered like the inputs (the estimation target)")
        other("truth", f"{c}_fz_sampled", "N", c, "fz", "vertical tire load, the 1 kHz value at the sample instant (unfiltered)")
        other("truth", f"{c}_fx", "N", c, "fx", "longitudinal tire force, contact frame")
        other("truth", f"{c}_fy", "N", c, "fy", "lateral tire force, contact frame")
        other("truth", f"{c}_mz", "N m", c, "mz", "tire self-aligning moment")
        other("truth", f"{c}_slip_ratio", "1", c, "slip_ratio", "longitudinal slip ratio (relaxed)")
        other("truth", f"{c}_slip_angle", "rad", c, "slip_angle", "slip angle (relaxed)")
        for axis in "xyz":
            other("truth", f"{c}_contact_{axis}", "m", c, "contact", f"tire contact point, world {axis}")
    for axis in "xyz":
        other("state", f"pos_{axis}", "m", None, "pos", f"chassis frame origin (sprung CG), world {axis}")
    other("state", "roll", "rad", None, "attitude", "chassis roll angle (Z-Y-X Euler)")
    other("state", "pitch", "rad", None, "attitude", "chassis pitch angle (Z-Y-X Euler)")
    other("state", "yaw", "rad", None, "attitude", "chassis yaw angle (Z-Y-X Euler, unwrapped)")
    for axis in "xyz":
        other("state", f"vel_{axis}", "m/s", None, "vel", f"sprung-CG velocity, chassis {axis}")
    other("state", "drive_torque", "N m", None, "control", "driver drive-torque command (total at the driven wheels)")
    other("state", "brake_torque", "N m", None, "control", "driver brake-torque command (total at all wheels)")
    return tuple(cols), clean


COLUMNS, _CLEAN = _build()
_BY_NAME = {c.name: c for c in COLUMNS}
COLUMN_NAMES = tuple(c.name for c in COLUMNS)
KEYS = tuple(c.name for c in COLUMNS if c.kind == "key")
if not {RUN_KEY, VEHICLE_KEY, SCENARIO_KEY, TIME_KEY} <= set(KEYS):
    raise AssertionError(f"schema: RUN_KEY, VEHICLE_KEY, SCENARIO_KEY and TIME_KEY must be key columns, got {KEYS}")
SENSORS = tuple(c.name for c in COLUMNS if c.kind == "sensor")
TARGETS = tuple(f"{c}_fz_N" for c in CORNERS)
# The paper's input vector x per corner, in a fixed order (noisy channels; clean_name() for twins).
SENSOR_INPUTS: dict[str, tuple[str, ...]] = {
    c: ("steering_wheel_angle_rad",
        *(f"{c}_sprung_acc_{a}_m_per_s2" for a in "xyz"),
        *(f"{c}_unsprung_acc_{a}_m_per_s2" for a in "xyz"),
        f"{c}_susp_travel_m", f"{c}_susp_vel_m_per_s", f"{c}_strut_force_N")
    for c in CORNERS}
SCHEMA = pa.schema([c.field() for c in COLUMNS])


def column(name: str) -> Column:
    """The schema entry of column ``name``."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise DatasetError(f"column {name!r}: unknown; see `suspension-sim schema` for the {len(COLUMNS)} columns") from None


def columns(kind: str | None = None, corner: str | None = None) -> tuple[Column, ...]:
    """Schema entries filtered by kind and/or corner."""
    if kind is not None and kind not in KINDS:
        raise DatasetError(f"kind {kind!r}: unknown; valid: {', '.join(KINDS)}")
    return tuple(c for c in COLUMNS if (kind is None or c.kind == kind) and (corner is None or c.corner == corner))


def schema_table() -> list[dict[str, str | None]]:
    """The schema as rows (name, dtype, unit, kind, corner, channel, description)."""
    return [c.to_dict() for c in COLUMNS]


def units() -> dict[str, str]:
    return {c.name: c.unit for c in COLUMNS}
