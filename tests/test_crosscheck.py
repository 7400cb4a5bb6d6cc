"""Pinocchio vs MuJoCo tire loads, SLLM exact mode vs Pinocchio, estimation mode vs truth, per vehicle."""

from __future__ import annotations

import json
from functools import lru_cache

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from typer.testing import CliRunner

from datagen.cli import app
from suspension_sim.crosscheck import (
    CornerAgreement,
    PinocchioVehicle,
    crosscheck,
    simulate_runs,
)
from suspension_sim.vehicle import load_vehicle, vehicle_names


@lru_cache(maxsize=None)
def _agreement(name: str) -> dict[str, CornerAgreement]:
    return crosscheck(load_vehicle(name))


def test_family_covers_both_suspension_types(family):
    assert {a.suspension for v in family.values() for a in v.axles.values()} == {"double_wishbone", "pushrod_rocker"}


@pytest.mark.parametrize("name", vehicle_names())
def test_pinocchio_tire_loads_match_mujoco(name):
    for corner, a in _agreement(name).items():
        assert a.pinocchio_vs_mujoco_static_pct < 0.1, corner
        assert a.pinocchio_vs_mujoco_dynamic_pct < 1.0, corner


@pytest.mark.parametrize("name", vehicle_names())
def test_sllm_exact_mode_matches_pinocchio_tire_load_and_link_forces(name):
    for corner, a in _agreement(name).items():
        assert a.sllm_vs_pinocchio_fz_pct < 0.5, corner
        assert a.sllm_vs_pinocchio_links_pct < 0.5, corner
        assert a.kinematics_mm < 0.1, corner


@pytest.mark.parametrize("name", vehicle_names())
def test_sllm_estimation_mode_error_on_simulated_runs(name):
    for corner, a in _agreement(name).items():
        assert a.estimation_rms_pct < 5.0, corner


def test_pinocchio_state_conversion_reproduces_mujoco_frames_and_velocities(family):
    """Quaternion order and the free joint's velocity frames: every site's position and velocity agree."""
    run = simulate_runs(family["fs_car"], seconds=0.3)[1]  # cornering: the chassis yaws
    st = run.states[-1]
    m, d = st.model, st.data
    pv = PinocchioVehicle(family["fs_car"], m)
    q, v, _ = pv.state(d)
    pin.forwardKinematics(pv.model, pv.data, q, v)
    pin.updateFramePlacements(pv.model, pv.data)
    vel = np.zeros(6)
    for s in range(m.nsite):
        frame = pv.model.getFrameId(m.site(s).name, pin.OP_FRAME)
        np.testing.assert_allclose(pv.data.oMf[frame].translation, d.site_xpos[s], atol=1e-12)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, s, vel, 0)
        pin_vel = pin.getFrameVelocity(pv.model, pv.data, frame, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(pin_vel.linear, vel[3:], atol=1e-9)
        np.testing.assert_allclose(pin_vel.angular, vel[:3], atol=1e-9)


def test_validate_cli_adds_the_per_corner_rows(monkeypatch):
    monkeypatch.setattr("suspension_sim.validate.validate_vehicle_model", lambda vehicle, in_memory=False: [])
    monkeypatch.setattr("suspension_sim.crosscheck.crosscheck", lambda vehicle: _agreement(vehicle.name))
    result = CliRunner().invoke(app, ["validate", "fs_car", "--pinocchio", "--json"])
    assert result.exit_code == 0, result.output
    (report,) = json.loads(result.output)
    names = {c["name"] for c in report["checks"]}
    assert {"fl_kinematics_error", "rr_pinocchio_vs_mujoco_fz_dynamic", "fr_sllm_vs_pinocchio_links"} <= names
    assert len(names) == 20 and report["passed"]
