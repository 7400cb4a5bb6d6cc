"""Rerun recordings of a run: the vehicle in 3D on its road, the tire forces, truth against estimates.

Entity tree (timeline ``time``, seconds since the start of the run; the 3D at ``rate_3d_hz``):

* ``world/road`` (Mesh3D, static): a strip of the road surface around the driven path, coloured by
  the height about the mean of each cross-section (the roughness); ``world/path`` the driven path
  (chassis origin on the road); ``world/cones`` the cones of a lane change (the run's
  ``params["cones_xy_m"]``);
* ``world/car/chassis``, ``world/car/rack`` and ``world/car/<c>/<part>`` (part: lower_arm,
  upper_arm, upright, wheel, tie_rod, pushrod, rocker) hold the MJCF geoms (boxes, capsules,
  cylinders) in the body frame, posed over time by a Transform3D from ``mj_kinematics`` of the
  recorded qpos; a wheel turns magenta while it is off the ground; ``world/car/<c>/coilover`` is a
  capsule between its two sites;
* ``world/tires/<c>/fz`` (Arrows3D) the vertical load at the contact point, along the road normal,
  coloured blue (unloaded) - green (static load) - red (twice static), absent while the wheel is
  airborne; ``world/tires/<c>/fxy`` the horizontal tire force (Fx, Fy), same scale;
* ``loads/<c>/truth`` the estimation target ``<c>_fz_N`` of the frames, ``loads/<c>/truth_1khz``
  the instantaneous 1 kHz load (with a raw run), ``loads/<c>/<estimator>/mean`` and, for a
  probabilistic estimator, ``.../upper`` and ``.../lower`` (mean +- 2 std);
* ``sensors/<corner|chassis>/<channel>/<column>/{noisy,clean}`` every sensor column of the frames;
* ``vehicle/{speed_m_per_s, steering_wheel_angle_rad, drive_torque_Nm, brake_torque_Nm}``.

Everything is sent by columns (``send_columns``); the file is written to a temporary name and
renamed. The default blueprint opens the 3D view beside the four wheel-load plots.

:func:`check_recording_support` writes a tiny recording with that blueprint and every kind of entity
above in about a second: the commands call it before they simulate or train, so a rerun-sdk that
cannot write a recording fails at once, in one line. Optional viewer settings are used where the
installed rerun-sdk has them (tested for the feature, not the version): the time panel starts
playing in a loop where ``TimePanel`` takes ``play_state`` (0.44 and older).
"""

from __future__ import annotations

import inspect
import tempfile
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb

from datagen.dataset import run_id
from datagen.schema import SENSORS, clean_name, column
from suspension_sim.fileio import atomic_path
from suspension_sim.mjcf import CORNERS, build_vehicle_xml
from suspension_sim.rawrun import RawRun
from suspension_sim.road import Road
from suspension_sim.simulator import T_CX, T_CZ, T_FX, T_FY, T_FZ
from suspension_sim.variation import Instance
from suspension_sim.vehicle import Vehicle, load_vehicle

APPLICATION_ID = "wheel_load_lab"
TIMELINE = "time"
RATE_3D_HZ = 100.0
EYE_OFFSET_WHEELBASES = (-2.4, 2.0, 1.2)  # start of the chase camera, chassis frame, in wheelbases
CHASSIS_ALPHA = 80  # the body box is see-through, so the suspension shows
ARROW_M_AT_STATIC = 0.8  # arrow length of a tire carrying its static load
ROAD_MARGIN_M = 4.0  # road strip beyond the path's ends
ROAD_SIDE_M = 1.5  # road strip beyond the wheels on each side
ROAD_SPACING_M = 0.1  # road mesh spacing (along the path it grows to stay under ROAD_MAX_VERTICES)
ROAD_MAX_VERTICES = 200_000
PATH_RADIUS_M = 0.02
ARROW_RADIUS_M = 0.03
COILOVER_RADIUS_M = 0.022
WHEEL_RGBA = (25, 25, 25, 255)
LIFTED_RGBA = (230, 0, 230, 255)
COILOVER_RGBA = (230, 150, 25, 255)
CONE_RGBA = (255, 110, 0, 255)
CONE_HEIGHT_M = 0.5
CONE_RADIUS_M = 0.15
AXIS_RGB = {"x": (214, 39, 40), "y": (44, 160, 44), "z": (31, 119, 180)}
ESTIMATOR_RGB = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75), (227, 119, 194),
                 (23, 190, 207), (188, 189, 34), (127, 127, 127), (214, 39, 40))
Estimate = tuple[np.ndarray, np.ndarray | None]


class RecordingUnsupported(RuntimeError):
    """The installed rerun-sdk cannot write this project's recordings (the message is one line)."""


def check_recording_support() -> None:
    """Write a tiny recording (the full blueprint, a 3D view, every entity kind, a series per
    sensor) to a temporary folder; raise :class:`RecordingUnsupported` in one line if it fails."""
    try:
        with tempfile.TemporaryDirectory(prefix="wheel-load-lab-rerun-check-") as tmp:
            _probe(Path(tmp) / "check.rrd")
    except Exception as exc:  # whatever the SDK raises, no recording can be written
        version = getattr(rr, "__version__", "?")
        what = " ".join(f"{type(exc).__name__}: {exc}".split())
        raise RecordingUnsupported(f"rerun-sdk {version} cannot write a recording ({what}); "
                                   "the tested versions are in requirements/constraints.txt") from exc


def _probe(path: Path) -> None:
    n = 3
    t = np.arange(n) * 0.01
    columns: dict[str, np.ndarray] = {"time_s": t, **{f"{c}_fz_N": np.full(n, 3000.0) for c in CORNERS}}
    for name in SENSORS:
        columns[name] = columns[clean_name(name)] = np.zeros(n)
    columns |= {source: np.zeros(n) for _, source in VEHICLE_SERIES}
    frames = pd.DataFrame(columns)
    mean = np.full((n, len(CORNERS)), 3000.0)
    record_predictions(path, None, frames, {"probe": (mean, np.ones_like(mean)), "point": (mean, None)})
    rec = rr.RecordingStream(APPLICATION_ID, recording_id="check")
    rec.save(path.with_name("3d.rrd"), default_blueprint=_blueprint(frames.columns, _chase_eye(np.array([-5.0, 4.0, 2.0]), np.zeros(3))))
    try:
        index = [rr.TimeColumn(TIMELINE, duration=t)]
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        model = mujoco.MjModel.from_xml_string(_PROBE_XML)
        for arch in _geoms(model, 1) + _geoms(model, 1, colored=False):
            rec.log("world/car/chassis", arch, static=True)
        quats = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        rec.send_columns("world/car/chassis", indexes=index, columns=rr.Transform3D.columns(
            translation=np.zeros((n, 3)), quaternion=quats))
        rec.send_columns("world/car/chassis", indexes=index, columns=rr.Cylinders3D.columns(
            colors=np.tile(np.array(WHEEL_RGBA, dtype=np.uint8), (n, 1))))
        rec.log("world/car/fl/coilover", rr.Capsules3D.from_fields(radii=COILOVER_RADIUS_M, colors=COILOVER_RGBA), static=True)
        rec.send_columns("world/car/fl/coilover", indexes=index, columns=rr.Capsules3D.columns(
            lengths=np.ones(n), translations=np.zeros((n, 3)), quaternions=_z_to(np.tile([0.0, 0.0, 1.0], (n, 1)))))
        rec.log("world/tires/fl/fz", rr.Arrows3D.from_fields(radii=ARROW_RADIUS_M, colors=(230, 150, 25)), static=True)
        rec.send_columns("world/tires/fl/fz", indexes=index, columns=rr.Arrows3D.columns(
            origins=np.zeros((n, 3)), vectors=np.ones((n, 3)), colors=_load_colors(np.ones(n))))
        rec.log("world/path", rr.LineStrips3D([np.zeros((2, 3))], radii=PATH_RADIUS_M, colors=(240, 240, 240)), static=True)
        rec.log("world/cones", _cone_mesh(), static=True)
        rec.log("world/cones", rr.InstancePoses3D(translations=np.zeros((2, 3))), static=True)
        rec.log("world/road", rr.Mesh3D(vertex_positions=np.eye(3, dtype=np.float32), vertex_normals=np.eye(3, dtype=np.float32),
                                        vertex_colors=np.zeros((3, 3), dtype=np.uint8),
                                        triangle_indices=np.array([[0, 1, 2]], dtype=np.uint32)), static=True)
        rec.flush()
    finally:
        rec.disconnect()


_PROBE_XML = """<mujoco><worldbody><body name="chassis"><freejoint/><geom type="box" size=".1 .1 .1"/>
<geom type="capsule" size=".05 .1"/><geom type="cylinder" size=".05 .1"/></body></worldbody></mujoco>"""


def record_run(path: str | Path, run: RawRun, frames: pd.DataFrame | None = None, rate_3d_hz: float = RATE_3D_HZ,
               vehicle: Vehicle | None = None, instance: Instance | None = None) -> Path:
    """One simulated run: 3D, loads and sensors; ``frames`` default to ``sensors.sample(run)``.

    ``vehicle``: the run's nominal vehicle (default: loaded by the run's vehicle name; pass it for a vehicle from a file);
    ``instance``: the as-built instance the run drove (``suspension_sim.variation``; its car is drawn in 3D, its load
    cells' errors go into the sensors), None for the nominal car."""
    vehicle = vehicle or load_vehicle(run.vehicle_name)
    if frames is None:
        from datagen.sensors import sample

        frames = pd.DataFrame(sample(run, vehicle, instance_truth=instance.truth if instance else None,
                                     plant=instance.vehicle if instance else None).columns)
    return record_predictions(path, run, frames, {}, rate_3d_hz=rate_3d_hz, vehicle=instance.vehicle if instance else vehicle)


def record_predictions(path: str | Path, run: RawRun | None, frames: pd.DataFrame,
                       predictions: Mapping[str, Estimate | Any], time_s: np.ndarray | None = None,
                       rate_3d_hz: float = RATE_3D_HZ, vehicle: Vehicle | None = None) -> Path:
    """Write truth against estimates of one test run (and the vehicle in 3D when ``run`` is given).

    ``frames``: the run's dataset rows (columns of :mod:`datagen.dataset`; ``<c>_fz_N``
    required, every sensor column present is plotted); ``predictions``: estimator name ->
    ``(mean, std)`` of shape (len(frames), 4) in N, columns fl, fr, rl, rr (std None when
    deterministic; an object with ``.mean`` and ``.std`` such as ``estimators.base.Prediction``
    also works); ``time_s``: the frames' times (default: their ``time_s`` column); ``vehicle``: the run's
    vehicle for the 3D view (default: loaded by the run's vehicle name). Returns ``path``.
    """
    path = Path(path)
    n = len(frames)
    t = np.asarray(frames["time_s"] if time_s is None else time_s, dtype=float)
    if t.shape != (n,):
        raise ValueError(f"record: time_s has shape {t.shape}, expected ({n},) like the frames")
    estimates = {name: _estimate(name, p, n) for name, p in predictions.items()}
    missing = [f"{c}_fz_N" for c in CORNERS if f"{c}_fz_N" not in frames]
    if missing:
        raise ValueError(f"record: frames lack the truth column {missing[0]!r}")
    title = run_id(run.group, run.scenario_name, run.vehicle_name, run.seed) if run is not None else _frames_title(frames)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=title)
    with atomic_path(path) as tmp:
        scene = _Scene(run, rate_3d_hz, vehicle) if run is not None else None
        rec.save(tmp, default_blueprint=_blueprint(frames.columns, None if scene is None else scene.start_eye()))
        try:
            rec.send_recording_name(title)
            if scene is not None:
                scene.log(rec)
                _log_raw_loads(rec, run)
            _log_loads(rec, t, frames, estimates)
            _log_sensors(rec, t, frames)
            _log_vehicle(rec, t, frames)
            rec.flush()
        finally:
            rec.disconnect()  # closes the file
    return path


def _estimate(name: str, p: Estimate | Any, n: int) -> Estimate:
    mean, std = (p.mean, p.std) if hasattr(p, "mean") else p
    mean = np.asarray(mean, dtype=float)
    if mean.shape != (n, len(CORNERS)):
        raise ValueError(f"record: prediction {name!r}: mean has shape {mean.shape}, expected ({n}, 4)")
    if std is not None:
        std = np.asarray(std, dtype=float)
        if std.shape != mean.shape:
            raise ValueError(f"record: prediction {name!r}: std has shape {std.shape}, expected ({n}, 4)")
    return mean, std


def _frames_title(frames: pd.DataFrame) -> str:
    """The frames' run id when they hold one run (dataset frames carry ``run_id``)."""
    if "run_id" in frames and frames["run_id"].nunique() == 1:
        return str(frames["run_id"].iloc[0])
    return "frames"


# --- time series ------------------------------------------------------------------------------


def _series(rec: rr.RecordingStream, entity: str, t: np.ndarray, values: np.ndarray, name: str,
            color: tuple[int, ...], width: float) -> None:
    """One scalar series (N,) by columns, styled by a static SeriesLines."""
    rec.log(entity, rr.SeriesLines(names=name, colors=color, widths=width), static=True)
    rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))


def _log_loads(rec: rr.RecordingStream, t: np.ndarray, frames: pd.DataFrame, estimates: dict[str, Estimate]) -> None:
    for i, c in enumerate(CORNERS):
        _series(rec, f"loads/{c}/truth", t, frames[f"{c}_fz_N"].to_numpy(), "truth", (0, 0, 0), 2.5)
        for k, (name, (mean, std)) in enumerate(estimates.items()):
            rgb = ESTIMATOR_RGB[k % len(ESTIMATOR_RGB)]
            _series(rec, f"loads/{c}/{name}/mean", t, mean[:, i], name, rgb, 2.0)
            if std is not None:
                _series(rec, f"loads/{c}/{name}/upper", t, mean[:, i] + 2.0 * std[:, i], f"{name} +2 sd", (*rgb, 140), 1.0)
                _series(rec, f"loads/{c}/{name}/lower", t, mean[:, i] - 2.0 * std[:, i], f"{name} -2 sd", (*rgb, 140), 1.0)


def _log_raw_loads(rec: rr.RecordingStream, run: RawRun) -> None:
    for i, c in enumerate(CORNERS):
        _series(rec, f"loads/{c}/truth_1khz", run.time_s, run.tires[:, i, T_FZ], "truth 1 kHz", (150, 150, 150), 1.0)


def _sensor_entity(name: str) -> str:
    col = column(name)
    return f"sensors/{col.corner or 'chassis'}/{col.channel}/{name}"


def _log_sensors(rec: rr.RecordingStream, t: np.ndarray, frames: pd.DataFrame) -> None:
    for name in (s for s in SENSORS if s in frames):
        axis = next((a for a in "xyz" if f"_{a}_" in name), None)
        rgb = AXIS_RGB.get(axis, (31, 119, 180))
        entity = _sensor_entity(name)
        _series(rec, f"{entity}/noisy", t, frames[name].to_numpy(), f"{name} noisy", (*rgb, 110), 1.0)
        twin = clean_name(name)
        if twin in frames:
            _series(rec, f"{entity}/clean", t, frames[twin].to_numpy(), f"{name} clean", rgb, 2.0)


VEHICLE_SERIES = (("speed_m_per_s", "vel_x_m_per_s"), ("steering_wheel_angle_rad", "steering_wheel_angle_clean_rad"),
                  ("drive_torque_Nm", "drive_torque_Nm"), ("brake_torque_Nm", "brake_torque_Nm"))


def _log_vehicle(rec: rr.RecordingStream, t: np.ndarray, frames: pd.DataFrame) -> None:
    for entity, source in VEHICLE_SERIES:
        if source in frames:
            _series(rec, f"vehicle/{entity}", t, frames[source].to_numpy(), entity, (31, 119, 180), 2.0)


# --- 3D -----------------------------------------------------------------------------------------


def load_model(vehicle: Vehicle | str) -> mujoco.MjModel:
    """The vehicle's model (a vehicle, or a name to load) as ``scenarios.runner.simulate`` compiles it (from the schema)."""
    return mujoco.MjModel.from_xml_string(build_vehicle_xml(load_vehicle(vehicle) if isinstance(vehicle, str) else vehicle))


def _entity(body: str) -> str:
    corner, _, part = body.partition("_")
    return f"world/car/{corner}/{part}" if corner in CORNERS else f"world/car/{body}"


def _xyzw(q: np.ndarray) -> np.ndarray:
    """MuJoCo quaternions (..., 4) w x y z -> Rerun's x y z w."""
    return q[..., [1, 2, 3, 0]]


def _z_to(d: np.ndarray) -> np.ndarray:
    """Quaternions (x y z w) turning +z onto the unit vectors d (N, 3)."""
    q = np.column_stack([-d[:, 1], d[:, 0], np.zeros(len(d)), 1.0 + d[:, 2]])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _geoms(model: mujoco.MjModel, body: int, colored: bool = True) -> list[rr.AsComponents]:
    """The body's geoms in its frame: boxes, capsules and cylinders (all the generator writes).

    ``colored=False`` leaves the colours out, for a body whose colour is logged over time (a
    static component would hide the temporal one)."""
    ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
    out: list[rr.AsComponents] = []
    for kind, arch in ((mujoco.mjtGeom.mjGEOM_BOX, rr.Boxes3D), (mujoco.mjtGeom.mjGEOM_CAPSULE, rr.Capsules3D),
                       (mujoco.mjtGeom.mjGEOM_CYLINDER, rr.Cylinders3D)):
        sel = [g for g in ids if model.geom_type[g] == kind]
        if not sel:
            continue
        pos, quat, size = model.geom_pos[sel], model.geom_quat[sel], model.geom_size[sel]
        colors = np.round(model.geom_rgba[sel] * 255).astype(np.uint8) if colored else None
        quats = _xyzw(quat)
        if arch is rr.Boxes3D:  # the chassis body
            if colors is not None:
                colors[:, 3] = np.minimum(colors[:, 3], CHASSIS_ALPHA)
            out.append(rr.Boxes3D(half_sizes=size, centers=pos, quaternions=quats, colors=colors, fill_mode="solid"))
        elif arch is rr.Capsules3D:
            axis = np.stack([_rotate(q, np.array([0.0, 0.0, 1.0])) for q in quat])
            out.append(rr.Capsules3D(lengths=2.0 * size[:, 1], radii=size[:, 0], translations=pos - axis * size[:, 1:2],
                                     quaternions=quats, colors=colors))
        else:
            out.append(rr.Cylinders3D(lengths=2.0 * size[:, 1], radii=size[:, 0], centers=pos, quaternions=quats,
                                      colors=colors, fill_mode="solid"))
    return out


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, v, q)
    return out


class _Scene:
    """Poses of the raw run replayed at ``rate_hz`` and the static scene (road, path, cones)."""

    def __init__(self, run: RawRun, rate_hz: float, vehicle: Vehicle | None = None) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"record: rate_3d_hz must be > 0, got {rate_hz!r}")
        self.run = run
        self.model = model = load_model(vehicle or run.vehicle_name)
        if run.qpos.shape[1] != model.nq:
            raise ValueError(f"record: run qpos has {run.qpos.shape[1]} columns, the {run.vehicle_name} model nq = {model.nq}")
        dt = float(np.median(np.diff(run.time_s))) if len(run.time_s) > 1 else 1.0 / rate_hz
        step = max(1, round(1.0 / (rate_hz * dt)))
        self.rows = np.arange(0, len(run.time_s), step)
        self.t = np.asarray(run.time_s, dtype=float)[self.rows]
        data = mujoco.MjData(model)
        f = len(self.rows)
        self.xpos = np.empty((f, model.nbody, 3))
        self.xquat = np.empty((f, model.nbody, 4))
        self.xmat = np.empty((f, model.nbody, 9))
        self.site = np.empty((f, model.nsite, 3))
        for k, row in enumerate(self.rows):
            data.qpos[:] = run.qpos[row]
            mujoco.mj_kinematics(model, data)
            self.xpos[k], self.xquat[k], self.xmat[k], self.site[k] = data.xpos, data.xquat, data.xmat, data.site_xpos
        self.road = Road(run.road_spec)

    def index(self) -> list[rr.TimeColumn]:
        return [rr.TimeColumn(TIMELINE, duration=self.t)]

    def log(self, rec: rr.RecordingStream) -> None:
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._log_bodies(rec)
        self._log_coilovers(rec)
        self._log_tires(rec)
        self._log_road(rec)

    def start_eye(self) -> rrb.EyeControls3D:
        """A chase camera behind and left of the car's start, tracking the chassis."""
        chassis = self.model.body("chassis").id
        p, m = self.xpos[0, chassis], self.xmat[0, chassis].reshape(3, 3)
        wheels = self.xpos[0, [self.model.body(f"{c}_wheel").id for c in CORNERS]]
        wheelbase = float(np.linalg.norm(wheels[:2].mean(axis=0) - wheels[2:].mean(axis=0)))
        return _chase_eye(p + m @ (wheelbase * np.array(EYE_OFFSET_WHEELBASES)), p)

    def _log_bodies(self, rec: rr.RecordingStream) -> None:
        m = self.model
        for b in range(1, m.nbody):
            entity = _entity(m.body(b).name)
            for arch in _geoms(m, b, colored=not m.body(b).name.endswith("_wheel")):
                rec.log(entity, arch, static=True)
            rec.send_columns(entity, indexes=self.index(), columns=rr.Transform3D.columns(
                translation=self.xpos[:, b], quaternion=_xyzw(self.xquat[:, b])))
        airborne = self.run.tires[self.rows, :, T_FZ] <= 0.0
        for i, c in enumerate(CORNERS):
            colors = np.where(airborne[:, i, None], LIFTED_RGBA, WHEEL_RGBA).astype(np.uint8)
            rec.send_columns(f"world/car/{c}/wheel", indexes=self.index(), columns=rr.Cylinders3D.columns(colors=colors))

    def _log_coilovers(self, rec: rr.RecordingStream) -> None:
        for c in CORNERS:
            a = self.site[:, self.model.site(f"{c}_coilover_chassis").id]
            d = self.site[:, self.model.site(f"{c}_coilover_arm").id] - a
            length = np.linalg.norm(d, axis=1)
            entity = f"world/car/{c}/coilover"
            rec.log(entity, rr.Capsules3D.from_fields(radii=COILOVER_RADIUS_M, colors=COILOVER_RGBA), static=True)
            rec.send_columns(entity, indexes=self.index(), columns=rr.Capsules3D.columns(
                lengths=length, translations=a, quaternions=_z_to(d / length[:, None])))

    def _log_tires(self, rec: rr.RecordingStream) -> None:
        tires = self.run.tires[self.rows]
        static = np.asarray(self.run.static_fz_N, dtype=float)
        scale = ARROW_M_AT_STATIC / float(np.mean(static))
        for i, c in enumerate(CORNERS):
            p = tires[:, i, T_CX:T_CZ + 1]
            _, nx, ny, nz = self.road.query(p[:, 0], p[:, 1])
            normal = np.column_stack([nx, ny, nz])
            wheel = self.model.body(f"{c}_wheel").id
            spin = self.model.jnt_axis[self.model.joint(f"{c}_wheel").id]
            axle = np.einsum("fij,j->fi", self.xmat[:, wheel].reshape(-1, 3, 3), spin)
            ex = np.cross(axle, normal)
            ex /= np.linalg.norm(ex, axis=1, keepdims=True)
            ey = np.cross(normal, ex)
            fz = tires[:, i, T_FZ]
            colors = _load_colors(fz / static[i])
            base = f"world/tires/{c}"
            rec.log(f"{base}/fz", rr.Arrows3D.from_fields(radii=ARROW_RADIUS_M), static=True)
            rec.send_columns(f"{base}/fz", indexes=self.index(), columns=rr.Arrows3D.columns(
                origins=p, vectors=normal * (scale * fz)[:, None], colors=colors))
            horizontal = ex * tires[:, i, T_FX, None] + ey * tires[:, i, T_FY, None]
            rec.log(f"{base}/fxy", rr.Arrows3D.from_fields(radii=ARROW_RADIUS_M, colors=(230, 150, 25)), static=True)
            rec.send_columns(f"{base}/fxy", indexes=self.index(), columns=rr.Arrows3D.columns(
                origins=p, vectors=scale * horizontal))

    def _log_road(self, rec: rr.RecordingStream) -> None:
        chassis = self.model.body("chassis").id
        xy = self.xpos[:, chassis, :2]
        m = self.xmat[:, chassis]
        yaw = np.unwrap(np.arctan2(m[:, 3], m[:, 0]))
        wheels = [self.model.body(f"{c}_wheel").id for c in CORNERS]
        local = np.einsum("ji,wj->wi", m[0].reshape(3, 3), self.xpos[0, wheels] - self.xpos[0, chassis])
        half_width = float(np.max(np.abs(local[:, 1]))) + ROAD_SIDE_M
        rec.log("world/road", _road_mesh(self.road, xy, yaw, half_width), static=True)
        z = self.road.height(xy[:, 0], xy[:, 1]) + 0.005
        rec.log("world/path", rr.LineStrips3D([np.column_stack([xy, z])], radii=PATH_RADIUS_M, colors=(240, 240, 240)),
                static=True)
        cones = np.asarray(self.run.params.get("cones_xy_m", []), dtype=float).reshape(-1, 2)
        if len(cones):
            rec.log("world/cones", _cone_mesh(), static=True)
            rec.log("world/cones", rr.InstancePoses3D(translations=np.column_stack(
                [cones, self.road.height(cones[:, 0], cones[:, 1])])), static=True)


def _cone_mesh(segments: int = 16) -> rr.Mesh3D:
    """A traffic cone (apex up, base at z = 0), to be placed by instance poses."""
    a = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.column_stack([CONE_RADIUS_M * np.cos(a), CONE_RADIUS_M * np.sin(a), np.zeros(segments)])
    vertices = np.vstack([ring, [[0.0, 0.0, CONE_HEIGHT_M]]])
    k = np.arange(segments)
    sides = np.column_stack([k, (k + 1) % segments, np.full(segments, segments)])
    return rr.Mesh3D(vertex_positions=vertices, triangle_indices=sides, albedo_factor=CONE_RGBA)


def _load_colors(ratio: np.ndarray) -> np.ndarray:
    """Blue (no load) - green (static) - red (twice static and more), as (N, 3) uint8."""
    stops = np.array([[40, 90, 230], [40, 190, 60], [230, 40, 40]], dtype=float)
    u = np.clip(ratio, 0.0, 2.0)
    return np.column_stack([np.interp(u, [0.0, 1.0, 2.0], stops[:, k]) for k in range(3)]).astype(np.uint8)


def _road_mesh(road: Road, xy: np.ndarray, yaw: np.ndarray, half_width: float) -> rr.Mesh3D:
    """The road surface in a strip of ``half_width`` around the path ``xy``, extended at both ends."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    s, first = np.unique(s, return_index=True)
    xy, yaw = xy[first], yaw[first]
    length = float(s[-1])
    n_lat = 2 * round(half_width / ROAD_SPACING_M) + 1
    ds = max(ROAD_SPACING_M, (length + 2.0 * ROAD_MARGIN_M) / (ROAD_MAX_VERTICES / n_lat))
    sq = np.arange(-ROAD_MARGIN_M, length + ROAD_MARGIN_M + 0.5 * ds, ds)
    inside = np.clip(sq, 0.0, length)
    heading = np.interp(inside, s, yaw)
    beyond = sq - inside  # < 0 before the start, > 0 past the end: straight on along the end heading
    cx = np.interp(inside, s, xy[:, 0]) + beyond * np.cos(heading)
    cy = np.interp(inside, s, xy[:, 1]) + beyond * np.sin(heading)
    v = np.linspace(-half_width, half_width, n_lat)
    x = cx[:, None] - np.sin(heading)[:, None] * v[None, :]
    y = cy[:, None] + np.cos(heading)[:, None] * v[None, :]
    z, nx, ny, nz = road.query(x, y)
    dz = z - z.mean(axis=1, keepdims=True)
    spread = max(3.0 * float(dz.std()), 1e-3)
    u = np.clip(dz / spread, -1.0, 1.0).ravel()
    stops = np.array([[70, 80, 100], [135, 135, 135], [205, 190, 155]], dtype=float)
    colors = np.column_stack([np.interp(u, [-1.0, 0.0, 1.0], stops[:, k]) for k in range(3)]).astype(np.uint8)
    rows, cols = len(sq), n_lat
    a = (np.arange(rows - 1)[:, None] * cols + np.arange(cols - 1)[None, :]).ravel()
    tri = np.concatenate([np.column_stack([a, a + cols, a + 1]), np.column_stack([a + 1, a + cols, a + cols + 1])])
    return rr.Mesh3D(vertex_positions=np.column_stack([x.ravel(), y.ravel(), z.ravel()]).astype(np.float32),
                     vertex_normals=np.column_stack([nx.ravel(), ny.ravel(), nz.ravel()]).astype(np.float32),
                     vertex_colors=colors, triangle_indices=tri.astype(np.uint32))


# --- blueprint ----------------------------------------------------------------------------------


def _chase_eye(position: np.ndarray, target: np.ndarray) -> rrb.EyeControls3D:
    return rrb.EyeControls3D(position=position, look_target=target, eye_up=[0.0, 0.0, 1.0], tracking_entity="/world/car/chassis")


def _time_panel(playing: bool) -> rrb.TimePanel:
    """The collapsed time panel on the run's timeline, playing in a loop where this rerun-sdk's
    ``TimePanel`` takes ``play_state`` and ``loop_mode`` (play_state went in 0.45)."""
    wanted = {"play_state": "playing", "loop_mode": "all"} if playing else {}
    accepted = inspect.signature(rrb.TimePanel).parameters
    return rrb.TimePanel(state="collapsed", timeline=TIMELINE, **{k: v for k, v in wanted.items() if k in accepted})


def _blueprint(frames: Collection[str], eye: rrb.EyeControls3D | None) -> rrb.Blueprint:
    """3D view (with a raw run: ``eye`` its start camera) beside the four wheel-load plots; sensors
    and vehicle in tabs below. ``frames``: the column names of the recorded frames."""
    loads = rrb.Grid(*(rrb.TimeSeriesView(name=f"{c} wheel load (N)", origin=f"/loads/{c}",
                                          plot_legend=rrb.PlotLegend(visible=c == CORNERS[0]))  # one legend for all four
                       for c in CORNERS), grid_columns=2)
    groups: dict[str, list[str]] = {}
    for name in (s for s in SENSORS if s in frames):
        group, channel = _sensor_entity(name).split("/")[1:3]
        if channel not in groups.setdefault(group, []):
            groups[group].append(channel)
    tabs = [rrb.Grid(*(rrb.TimeSeriesView(name=ch, origin=f"/sensors/{g}/{ch}") for ch in chans),
                     name=f"sensors {g}") for g, chans in groups.items()]
    tabs.insert(0, rrb.Grid(*(rrb.TimeSeriesView(name=e, origin=f"/vehicle/{e}") for e, src in VEHICLE_SERIES
                              if src in frames), name="vehicle"))
    right = rrb.Vertical(loads, rrb.Tabs(*tabs), row_shares=[3, 2])
    if eye is None:
        layout: rrb.Container = right
    else:
        view = rrb.Spatial3DView(name="vehicle 3D", origin="/world", eye_controls=eye, line_grid=rrb.LineGrid3D(visible=False))
        layout = rrb.Horizontal(view, right, column_shares=[1, 1])
    return rrb.Blueprint(layout, _time_panel(playing=eye is not None), collapse_panels=True)
