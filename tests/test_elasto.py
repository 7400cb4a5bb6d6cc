"""Elastokinematics: bushings, top mount and drop links (suspension_sim.elasto) on the rig and on the road."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from suspension_sim import elasto
from suspension_sim.channels import measurands
from suspension_sim.kc import compliance_gradients
from suspension_sim.mjcf import CORNERS, build_vehicle_xml, mjcf_dir
from suspension_sim.rawrun import sensor_slices
from suspension_sim.road import RoadSpec
from suspension_sim.simulator import T_COIL, Simulator
from suspension_sim.vehicle import VehicleFileError, load_vehicle, vehicle_names

ROAD_CARS = [n for n in vehicle_names() if n != "fs_car"]
# The README's ranges (suspension_sim/models/mjcf/README.md, "Compliance (K&C rig)"): (axle, gradient) -> (low, high), per wheel,
# the left wheel's sign (the right one mirrors camber and toe, not steer or compliance).
RANGES = {("front", "lateral force compliance steer"): (0.05, 0.30), ("rear", "lateral force compliance steer"): (0.05, 0.30),
          ("front", "lateral force compliance camber"): (-0.50, -0.05), ("rear", "lateral force compliance camber"): (-0.50, -0.05),
          ("front", "longitudinal compliance"): (0.3, 4.0), ("rear", "longitudinal compliance"): (0.3, 4.0),
          ("front", "aligning torque compliance steer"): (0.5, 1.5), ("rear", "aligning torque compliance steer"): (0.5, 1.5)}


def _table(vehicle) -> dict[tuple[str, str], tuple[float, float]]:
    return {(g.axle, g.name): (g.left, g.right) for g in compliance_gradients(vehicle)}


@pytest.mark.parametrize("name", ["compact", pytest.param("sports_coupe", marks=pytest.mark.slow), pytest.param("pickup", marks=pytest.mark.slow)])
def test_bushings_give_compliance_steer_of_the_readme_sign_and_size(family, name):
    """On the rig: the compliant car's gradients lie in the README's ranges, the same car made rigid has none
    (only the jacking of the rigid linkage moves its camber), and the two sides mirror each other."""
    v = family[name]
    compliant, rigid = _table(v), _table(elasto.rigid(v))
    for key, (lo, hi) in RANGES.items():
        left, right = compliant[key]
        assert lo <= left <= hi, (key, left)
        mirrored = -right if "camber" in key[1] else right
        assert mirrored == pytest.approx(left, rel=1e-3, abs=1e-4), (key, left, right)
    for key in [k for k in RANGES if "steer" in k[1]] + [(a, "longitudinal compliance") for a in ("front", "rear")]:
        assert abs(rigid[key][0]) < 0.05 * abs(compliant[key][0]), (key, rigid[key], compliant[key])


def test_stiffer_bushings_give_less_compliance(family):
    v = family["compact"]
    stiff = dataclasses.replace(v.front.compliance, bushing_radial_N_per_m=2.0 * v.front.compliance.bushing_radial_N_per_m,
                                bushing_axial_N_per_m=2.0 * v.front.compliance.bushing_axial_N_per_m)
    base, doubled = _table(v), _table(dataclasses.replace(v, front=dataclasses.replace(v.front, compliance=stiff)))
    key = ("front", "longitudinal compliance")
    assert doubled[key][0] == pytest.approx(base[key][0] / 2.0, rel=0.15)
    key = ("front", "lateral force compliance steer")
    assert 0.3 < doubled[key][0] / base[key][0] < 0.7
    assert doubled[("rear", "longitudinal compliance")][0] == pytest.approx(base[("rear", "longitudinal compliance")][0], rel=1e-3)


def test_loops_stay_closed_on_the_rig_under_load(family):
    """With 2 kN lateral force and 200 N m aligning torque at every contact patch the bushings deflect, the loops do not open."""
    v = family["midsize_sedan"]
    sim = Simulator(v)
    sim.data.qpos[2] += 0.5
    mujoco.mj_forward(sim.model, sim.data)
    sim.hold_chassis(True)
    from suspension_sim.kc import _rig_response

    _rig_response(sim, v, np.array([0.0, 2000.0, 0.0]), 200.0)
    bushing = sim.model.joint("fl_lower_arm_bushing_radial_h")
    assert abs(sim.data.qpos[bushing.qposadr[0]]) > 1e-4  # the bushing moved (> 0.1 mm)
    assert sim.loop_violation_m() < 5e-5


def _run(vehicle, road: RoadSpec, seconds: float) -> tuple[dict[str, np.ndarray], np.ndarray, Simulator]:
    sim = Simulator(vehicle, road)
    sim.reset(speed_m_per_s=0.0 if road.iso_class is None else 20.0)
    if road.iso_class is None:
        sim.settle(2.0)
    n = int(seconds / sim.dt)
    sensors = np.empty((n, sim.model.nsensordata))
    tires = np.empty((n, 4, sim.tire_state.shape[1]))
    sim.step_recording(n, sensors, tires)

    class Recording:
        sensordata = sensors
        sensor_slices = {}
        controls = np.zeros((n, 3))

    Recording.sensor_slices = sensor_slices(sim.model)
    return measurands(Recording, vehicle), tires[:, :, T_COIL], sim


def test_strut_load_cell_reads_the_top_mount(family):
    """At rest the load cell in the top mount carries the coil-over force (less the mount's weight); on a rough
    road the series spring filters it: the two differ by more than 1 % of the dynamic force, yet follow each other."""
    v = family["midsize_sedan"]
    static, coil, sim = _run(v, RoadSpec(iso_class=None, seed=0), 0.2)
    for i, c in enumerate(CORNERS):
        up = sim.model.jnt_axis[sim.model.joint(f"{c}_top_mount").id][2]  # the mount's weight along the strut
        assert static[f"{c}_strut_force_N"][-1] == pytest.approx(coil[-1, i] - elasto.TOP_MOUNT_MASS_KG * 9.81 * up, rel=5e-4)
        assert static[f"{c}_strut_force_N"][-1] != pytest.approx(coil[-1, i], rel=1e-4)
    rough, coil, _ = _run(v, RoadSpec(iso_class="C", length_m=256.0, width_m=12.8, seed=2), 3.0)
    cell = rough["fl_strut_force_N"][500:]
    spring = coil[500:, 0]
    dynamic = spring - spring.mean()
    assert np.std(cell - spring) > 0.01 * np.std(dynamic)
    assert np.corrcoef(cell, spring)[0, 1] > 0.98


def test_rigid_vehicle_keeps_the_rigid_model(family):
    """No compliance table: no bushing or top-mount joint, the coil-over's end on the body, the unchanged ARB rate
    (the fs_car's committed model, rod ends, is the generator's output: tests/test_mjcf.py)."""
    v = family["midsize_sedan"]
    rigid_xml = build_vehicle_xml(elasto.rigid(v))
    assert "bushing" not in rigid_xml and "top_mount" not in rigid_xml
    compliant = mujoco.MjModel.from_xml_path(str(mjcf_dir(v.name) / "vehicle.xml"))
    rigid = mujoco.MjModel.from_xml_string(rigid_xml)
    assert compliant.nv - rigid.nv == 4 * (2 * 3 + 1)  # three bushing slides per arm, one top mount per corner
    assert compliant.body_subtreemass[0] == pytest.approx(rigid.body_subtreemass[0])
    assert elasto.effective_arb_Nm_per_rad(elasto.rigid(v).front) == v.front.anti_roll_bar_Nm_per_rad
    assert elasto.effective_arb_Nm_per_rad(v.front) < v.front.anti_roll_bar_Nm_per_rad
    assert family["fs_car"].front.compliance is None and family["fs_car"].rear.compliance is None


@pytest.mark.parametrize("name", ROAD_CARS)
def test_road_cars_have_a_compliance_table(family, name):
    v = family[name]
    assert v.front.compliance is not None and v.rear.compliance is not None
    assert 0.0 < elasto.bushing_wheel_rate_N_per_m(v.front, steered=True) < 0.15 * v.front.spring_rate_N_per_m


def test_a_bad_compliance_value_fails_with_one_line(tmp_path):
    text = open(load_vehicle("compact").source).read()
    path = tmp_path / "compact.toml"
    path.write_text(text.replace("bushing_axial_N_per_m = 250000.0", "bushing_axial_N_per_m = -1.0", 1))
    with pytest.raises(VehicleFileError, match=r"front\.compliance\.bushing_axial_N_per_m: must be positive") as exc:
        load_vehicle(path)
    assert "\n" not in str(exc.value)
    path.write_text(text.replace("drop_link_N_per_m = 2000000.0", "drop_link_N_per_m = 2000000.0\nbushing_conical = 1.0", 1))
    with pytest.raises(VehicleFileError, match=r"front\.compliance\.bushing_conical: unknown field"):
        load_vehicle(path)
