"""K&C report: every gradient against an analytic case, the shipped vehicles' values against the
kinematics and against plausible ranges, files written, the CLI (table and --json)."""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from datagen.cli import app
from suspension_sim import elasto, kc
from suspension_sim.kinematics import CornerKinematics
from suspension_sim.validate import expected_wheel_rate
from suspension_sim.vehicle import Hardpoints, Vehicle, load_vehicle, vehicle_names

DEG = 180.0 / math.pi
ROAD_CARS = [n for n in vehicle_names() if n != "fs_car"]
TRACK = 1.56  # the hand-built axles: wheel centre at y = 0.78, z = 0.30, no static camber or toe


def _g(vehicle: Vehicle) -> dict[tuple[str, str], kc.Gradient]:
    return {(g.axle, g.name): g for g in kc.gradients(vehicle)}


def _axle(base, lca, uca, tie_rod, incline: float = 0.0):
    """A hand-built left corner: lower and upper arm (pivot (y, z), ball (x, y, z)), pivots along x, tilted by
    ``incline`` (rad, + front end down) in side view about each axis' midpoint; tie rod (inner, outer)."""
    (ly, lz), lball = lca
    (uy, uz), uball = uca
    dz = 0.17 * math.tan(incline)
    hp = Hardpoints(lca_front=(0.17, ly, lz - dz), lca_rear=(-0.17, ly, lz + dz), lca_outer=lball,
                    uca_front=(0.13, uy, uz - dz * 13 / 17), uca_rear=(-0.13, uy, uz + dz * 13 / 17), uca_outer=uball,
                    tie_rod_inner=tie_rod[0], tie_rod_outer=tie_rod[1], wheel_center=(0.0, TRACK / 2, 0.30),
                    coilover_arm=(0.0, 0.55, 0.16), coilover_chassis=(0.0, 0.52, 0.48))
    return dataclasses.replace(base, hardpoints=hp, track_m=TRACK, static_camber_rad=0.0, static_toe_rad=0.0)


# Equal, parallel, horizontal arms (a parallelogram in front view), kingpin vertical, and a tie rod
# parallel to and as long as the lower arm (inner point on the lower pivot axis): the upright translates.
PARALLELOGRAM = dict(lca=((0.30, 0.15), (0.0, 0.70, 0.15)), uca=((0.30, 0.45), (0.0, 0.70, 0.45)),
                     tie_rod=((-0.12, 0.30, 0.15), (-0.12, 0.70, 0.15)))
# Short-long arms converging inboard, kingpin with caster and inclination.
SLA = dict(lca=((0.30, 0.15), (0.0, 0.70, 0.13)), uca=((0.38, 0.44), (-0.02, 0.66, 0.47)),
           tie_rod=((-0.13, 0.32, 0.17), (-0.13, 0.66, 0.17)))


@pytest.fixture(scope="module")
def parallelogram(family) -> Vehicle:
    v = family["compact"]
    return dataclasses.replace(v, front=_axle(v.front, **PARALLELOGRAM), rear=_axle(v.rear, **PARALLELOGRAM))


def _line_intersection(p1, p2, q1, q2) -> np.ndarray:
    a = np.array([[p2[0] - p1[0], q1[0] - q2[0]], [p2[1] - p1[1], q1[1] - q2[1]]])
    s, _ = np.linalg.solve(a, np.subtract(q1, p1))
    return np.asarray(p1) + s * np.subtract(p2, p1)


def test_parallel_equal_arms(parallelogram) -> None:
    """No camber or toe change; the wheel leans with the body (roll camber -1 left, +1 right); roll centre on
    the ground; the contact patch moves on the arm's circle; kingpin vertical through the ball joints."""
    g = _g(parallelogram)
    for axle in ("front", "rear"):
        for name in ("bump camber", "bump steer", "roll steer", "caster", "kingpin inclination", "mechanical trail",
                     "half-track change", "roll centre height", "camber", "toe"):
            assert g[axle, name].left == pytest.approx(0.0, abs=1e-6) and g[axle, name].right == pytest.approx(0.0, abs=1e-6), name
        assert (g[axle, "roll camber"].left, g[axle, "roll camber"].right) == pytest.approx((-1.0, 1.0), abs=1e-6)
        assert g[axle, "scrub radius"].left == pytest.approx(80.0, abs=1e-6)  # contact patch y 0.78, kingpin y 0.70
        assert g[axle, "front-view swing arm"].left is None  # parallel arms: the instant centre at infinity
        sweep = kc.parallel_travel(parallelogram, axle, samples=11)
        z = 1e-3 * sweep["wheel_travel_mm"]
        for side in kc.SIDES:
            assert np.allclose(sweep[f"{side}_camber_deg"], 0.0, atol=1e-9) and np.allclose(sweep[f"{side}_toe_deg"], 0.0, atol=1e-9)
            assert np.allclose(sweep[f"{side}_half_track_change_mm"], 1e3 * (np.sqrt(0.4**2 - z**2) - 0.4), atol=1e-6)
        roll = kc.roll_travel(parallelogram, axle, samples=11)
        assert np.allclose(roll["left_camber_to_ground_deg"], -roll["roll_angle_deg"], atol=1e-9)
        assert np.allclose(roll["right_camber_to_ground_deg"], roll["roll_angle_deg"], atol=1e-9)


def test_converging_arms_roll_centre_and_kingpin(family) -> None:
    v = family["compact"]
    v = dataclasses.replace(v, front=_axle(v.front, **SLA))
    g = _g(v)
    ic = _line_intersection((0.30, 0.15), (0.70, 0.13), (0.38, 0.44), (0.66, 0.47))  # front view (y, z)
    cp = np.array([TRACK / 2, 0.0])
    height = cp[1] + (ic[1] - cp[1]) * (0.0 - cp[0]) / (ic[0] - cp[0])
    assert g["front", "roll centre height"].left == pytest.approx(1e3 * height, rel=1e-9)
    assert g["front", "front-view swing arm"].left == pytest.approx(1e3 * np.hypot(*(ic - [TRACK / 2, 0.30])), rel=1e-9)
    k = np.subtract((-0.02, 0.66, 0.47), (0.0, 0.70, 0.13))
    assert g["front", "caster"].left == pytest.approx(DEG * math.atan2(-k[0], k[2]), rel=1e-9)
    assert g["front", "kingpin inclination"].left == pytest.approx(DEG * math.atan2(-k[1], k[2]), rel=1e-9)
    ground = np.array((0.0, 0.70, 0.13)) + k * (-0.13 / k[2])
    assert g["front", "scrub radius"].left == pytest.approx(1e3 * (TRACK / 2 - ground[1]), rel=1e-9)
    assert g["front", "mechanical trail"].left == pytest.approx(1e3 * ground[0], rel=1e-9)
    # the velocity view of the same instant centre: the contact patch moves normal to the line to it
    assert g["front", "half-track change"].left * TRACK / 2 == pytest.approx(1e3 * height, rel=0.03)
    sweep = kc.parallel_travel(v, "front", samples=11)
    assert sweep["roll_centre_height_mm"][5] == pytest.approx(1e3 * height, rel=1e-9)


def test_roll_gradients_follow_from_the_single_wheel_ones(family) -> None:
    """Opposite travel of a mirrored axle: roll steer = bump steer x track/2, roll camber = -+ (bump camber x track/2 + 1)."""
    for name in ("compact", "fs_car"):
        v = family[name]
        g = _g(v)
        for axle, a in v.axles.items():
            half = a.track_m / 2 / DEG
            assert g[axle, "roll steer"].left == pytest.approx(g[axle, "bump steer"].left * half, rel=1e-3)
            assert g[axle, "roll steer"].right == pytest.approx(g[axle, "roll steer"].left, rel=1e-6)
            assert g[axle, "roll camber"].right == pytest.approx(g[axle, "bump camber"].left * half + 1.0, rel=1e-3)
            assert g[axle, "roll camber"].left == pytest.approx(-g[axle, "roll camber"].right, rel=1e-6)


@pytest.mark.parametrize("incline_deg", [3.0, -2.0])
def test_anti_dive_and_anti_squat_from_inclined_pivots(family, incline_deg: float) -> None:
    """Pivot axes tilted by alpha in side view: the side-view instant centre is at infinity along them, every
    upright point moves at dx/dz = tan(alpha), so anti-dive = 100 bias tan(alpha) L / h (rear: the opposite tilt)."""
    base = family["compact"]
    alpha = math.radians(incline_deg)
    front, rear = _axle(base.front, **SLA, incline=alpha), _axle(base.rear, **SLA, incline=-alpha)
    v = dataclasses.replace(base, front=front, rear=rear, drivetrain=dataclasses.replace(base.drivetrain, driven_axle="rear"))
    g = _g(v)
    lever = v.chassis.wheelbase_m / v.chassis.cg_height_m
    bias = v.brakes.front_bias
    assert g["front", "anti-dive (braking)"].left == pytest.approx(100 * bias * math.tan(alpha) * lever, rel=1e-9)
    assert g["front", "anti-lift (drive)"].left is None  # not driven
    assert g["rear", "anti-lift (braking)"].left == pytest.approx(100 * (1 - bias) * math.tan(alpha) * lever, rel=1e-9)
    assert g["rear", "anti-squat (drive)"].left == pytest.approx(100 * math.tan(alpha) * lever, rel=1e-9)
    assert g["front", "side-view swing arm"].left is None
    # A tilted parallelogram whose tie rod lies along the tilted lower arm: the upright translates, so the solved
    # wheel centre and contact patch move along that slope, and the swing-arm value is the kinematic one.
    t = math.tan(alpha)
    tie_rod = ((-0.12, 0.30, 0.15 + 0.12 * t), (-0.12, 0.70, 0.15 + 0.12 * t))
    tilted = _axle(base.front, **{**PARALLELOGRAM, "tie_rod": tie_rod}, incline=alpha)
    kin = CornerKinematics(tilted, steered=True)
    lo, hi = (kin.solve(kin.theta_for_travel(s)).points["wheel_center"] for s in (-1e-3, 1e-3))
    assert (hi[0] - lo[0]) / (hi[2] - lo[2]) == pytest.approx(t, rel=1e-6)
    v = dataclasses.replace(v, front=tilted)
    assert _g(v)["front", "anti-dive (braking)"].left == pytest.approx(100 * bias * t * lever, rel=1e-9)
    sweep = kc.parallel_travel(v, "front", samples=5)
    assert sweep["left_wheel_centre_x_change_mm"] == pytest.approx(t * sweep["wheel_travel_mm"], rel=1e-6)


def test_ackermann_percentage() -> None:
    inner = np.array([10.0, 20.0, 30.0])
    track, wheelbase = 1.5, 2.6
    ideal = np.degrees(np.arctan(1.0 / (1.0 / np.tan(np.radians(inner)) + track / wheelbase)))
    assert kc.ackermann_pct(inner, ideal, track, wheelbase) == pytest.approx(100.0)
    assert kc.ackermann_pct(inner, inner, track, wheelbase) == pytest.approx(0.0)
    assert kc.ackermann_pct(inner, inner + 1.0, track, wheelbase).max() < 0.0  # anti-Ackermann
    assert np.isnan(kc.ackermann_pct(np.array([0.5]), np.array([0.5]), track, wheelbase)).all()


def test_parallel_steer_is_zero_ackermann(parallelogram) -> None:
    """A steering arm along x and a lateral tie rod steer both wheels alike to first order: about 0 %."""
    r = kc.rack_travel(parallelogram, samples=21)
    small = np.abs(r["mean_steer_deg"]) < 8.0
    assert np.nanmax(np.abs(r["ackermann_pct"][small])) < 3.0


@pytest.mark.parametrize("name", vehicle_names())
def test_design_values_match_the_kinematics(family, name):
    v = family[name]
    g = _g(v)
    for axle_name, axle in v.axles.items():
        kin = CornerKinematics(axle, steered=axle_name == "front")
        t = kc.parallel_travel(v, axle_name, samples=21)
        mid = 10
        assert t["wheel_travel_mm"][mid] == pytest.approx(0.0, abs=1e-9)
        assert g[axle_name, "motion ratio"].left == pytest.approx(kin.motion_ratio(), rel=1e-6)
        assert t["left_motion_ratio"][mid] == pytest.approx(kin.motion_ratio(), rel=1e-6)
        assert 1e3 * g[axle_name, "single-wheel rate"].left == pytest.approx(expected_wheel_rate(v, axle_name), rel=0.01)
        bar = elasto.effective_arb_Nm_per_rad(axle) * kin.lower_arm_rate() ** 2
        assert 1e3 * t["left_ride_rate_N_per_mm"][mid] == pytest.approx(expected_wheel_rate(v, axle_name) - bar, rel=0.01)
        for side in kc.SIDES:
            assert t[f"{side}_camber_deg"][mid] == pytest.approx(DEG * axle.static_camber_rad, abs=1e-7)
            assert t[f"{side}_toe_deg"][mid] == pytest.approx(DEG * axle.static_toe_rad, abs=1e-7)
            assert np.all(np.abs(t[f"{side}_camber_deg"]) < 8.0) and np.all(np.abs(t[f"{side}_toe_deg"]) < 1.2)
            assert np.all((t[f"{side}_motion_ratio"] > 0.3) & (t[f"{side}_motion_ratio"] < 1.5))
            assert np.all(t[f"{side}_ride_rate_N_per_mm"] >= 0.0)
        assert np.all((t["roll_centre_height_mm"] > -150) & (t["roll_centre_height_mm"] < 400))
        roll = kc.roll_travel(v, axle_name, samples=21)
        assert roll["roll_centre_height_mm"][mid] == pytest.approx(t["roll_centre_height_mm"][mid], abs=1e-6)
        assert roll["roll_centre_lateral_mm"][mid] == pytest.approx(0.0, abs=1e-6)
        assert np.allclose(roll["left_wheel_travel_mm"], -roll["right_wheel_travel_mm"], atol=1e-6)
    r = kc.rack_travel(v, samples=21)
    gain = CornerKinematics(v.front, steered=True).steer_gain()
    assert np.all(np.diff(r["left_steer_deg"]) * np.sign(gain) > 0.0) and np.all(np.diff(r["right_steer_deg"]) * np.sign(gain) > 0.0)
    assert r["left_toe_deg"][10] == pytest.approx(DEG * v.front.static_toe_rad, abs=1e-7)
    assert r["right_steer_deg"][10] == pytest.approx(-r["left_steer_deg"][10], abs=1e-9)  # mirror image


@pytest.mark.parametrize("name", ROAD_CARS)
def test_road_cars_are_plausible(family, name):
    g = _g(family[name])
    for side in ("left", "right"):
        value = {k: getattr(row, side) for k, row in g.items()}
        assert 0.0 <= value["front", "roll centre height"] <= 150.0
        assert 0.0 <= value["rear", "roll centre height"] <= 200.0
        assert 0.0 <= value["front", "anti-dive (braking)"] <= 40.0
        assert 0.0 <= value["front", "caster"] <= 8.0 and 5.0 <= value["front", "kingpin inclination"] <= 16.0
        assert -30.0 <= value["front", "scrub radius"] <= 90.0 and -5.0 <= value["front", "mechanical trail"] <= 40.0
        assert 0.0 <= value["front", "Ackermann"] <= 110.0
        for axle in ("front", "rear"):
            assert -40.0 <= value[axle, "bump camber"] < 0.0  # camber gain: negative in bump
            assert abs(value[axle, "bump steer"]) < 3.0 and abs(value[axle, "roll steer"]) < 0.1
            assert 0.3 < abs(value[axle, "roll camber"]) < 1.0  # less than the body's roll
            assert 0.0 <= value[axle, "half-track change"] < 250.0
    assert g["front", "roll camber"].right > 0.0 > g["front", "roll camber"].left  # the outer wheel in a left turn gains camber


@pytest.mark.slow
def test_report_files_for_both_suspension_types(family, tmp_path):
    names = {v.front.suspension: n for n, v in family.items()}
    stems = ("front_parallel_travel", "rear_parallel_travel", "front_roll_travel", "rear_roll_travel", "front_rack_travel")
    for suspension, name in names.items():
        out = tmp_path / suspension
        paths = kc.write_report(family[name], out)
        assert sorted(p.name for p in paths) == sorted([f"{s}.{ext}" for s in stems for ext in ("csv", "png")] + ["gradients.json", "gradients.csv"])
        for p in paths:
            if p.suffix == ".png":
                assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
            elif p.name.startswith("gradients"):
                continue
            else:
                rows = list(csv.reader(p.open()))
                assert rows[0][0] in ("wheel_travel_mm", "roll_angle_deg", "rack_travel_mm") and len(rows) == kc.SAMPLES + 1
                assert any(k.startswith("left_") for k in rows[0]) and any(k.startswith("right_") for k in rows[0])
                body = np.array([[float(x) if x else np.nan for x in r] for r in rows[1:]])
                assert np.isfinite(body[:, 0]).all() and np.isfinite(body).mean() > 0.95
        table = json.loads((out / "gradients.json").read_text())
        assert table["vehicle"] == name and {g["axle"] for g in table["gradients"]} == {"front", "rear"}


@pytest.mark.slow
def test_kc_cli_table_and_json(tmp_path):
    result = CliRunner().invoke(app, ["kc", "compact", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "front_rack_travel.png").is_file() and "roll centre height" in result.stdout
    result = CliRunner().invoke(app, ["kc", "compact", "--out", str(tmp_path / "j"), "--json"])
    assert result.exit_code == 0, result.output
    table = json.loads(result.stdout)  # stdout is the JSON alone; the files written go to stderr
    assert "wrote" in result.stderr
    rows = {(g["axle"], g["name"]): g for g in table["gradients"]}
    assert rows["front", "bump steer"]["unit"] == "deg/m" and rows["front", "Ackermann"]["unit"] == "%"
    assert rows["front", "lateral force compliance steer"]["unit"] == "deg/kN" and rows["rear", "longitudinal compliance"]["left"] > 0.0
    assert rows["rear", "roll centre height"]["left"] == pytest.approx(_g(load_vehicle("compact"))["rear", "roll centre height"].left)


@pytest.mark.slow
def test_kc_cli_variation_none_is_rigid_and_production_compliant(tmp_path):
    """``--variation none`` tests the ideal plant (rigid linkage: no compliance steer), ``production`` an as-built
    instance with the TOML's bushings (their rates scaled by the drawn factor)."""
    steer = {}
    for level in ("none", "production"):
        result = CliRunner().invoke(app, ["kc", "compact", "--out", str(tmp_path / level), "--json", "--variation", level, "--seed", "2"])
        assert result.exit_code == 0, result.output
        rows = {(g["axle"], g["name"]): g for g in json.loads(result.stdout)["gradients"]}
        steer[level] = [rows[axle, "lateral force compliance steer"]["left"] for axle in ("front", "rear")]
    for rigid, built in zip(steer["none"], steer["production"]):
        assert abs(built) > 0.01 and abs(rigid) < 0.05 * abs(built), steer
