"""SLLM equilibrium: numpy and torch agree, gradients check, the paper's two-force case, the estimator."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pandas as pd
import pytest
import torch

from datagen.schema import clean_name
from estimators.physics import PhysicsUndefinedError
from estimators.sllm import SLLMEstimator
from suspension_sim.crosscheck import run_channels, simulate_runs
from suspension_sim.mjcf import CORNERS
from suspension_sim.simulator import T_FZ
from suspension_sim.sllm import CornerLoads, link_forces, vehicle_model
from suspension_sim.sllm.equilibrium import cross, unit
from suspension_sim.sllm.estimation import CHANNELS, wheel_load
from suspension_sim.sllm.fast import FastSLLM
from suspension_sim.sllm.torch import link_forces as torch_link_forces
from suspension_sim.sllm.torch import physics_residual, to_torch
from suspension_sim.vehicle import vehicle_names


def _inputs(vehicle, corner: str, n: int, seed: int = 0):
    """Geometry over the rack and damper travel and random loads of a static-corner scale."""
    rng = np.random.default_rng(seed)
    cm = vehicle_model(vehicle).corners[corner]
    x_a = rng.uniform(-0.5, 0.5, n) * vehicle.steering.rack_travel_m
    x_d = rng.uniform(-0.4, 0.4, n) * cm.axle.wheel_travel_bump_m * 0.6
    poses = cm.poses(x_a, x_d)
    wc = cm.geometry_points(poses)["wheel_center"]
    geom = cm.geometry(poses, wc - np.array([0.0, 0.0, cm.loaded_radius]))
    w = 9.81 * vehicle.total_mass_kg / 4.0

    def vec(scale: float) -> np.ndarray:
        return rng.normal(scale=scale, size=(n, 3))

    loads = CornerLoads(
        strut_force=w * rng.uniform(0.8, 1.6, n), fz_direction=np.array([0.0, 0.0, 1.0]) + vec(0.1), fz_moment=vec(0.01),
        tire_force=vec(0.3 * w), tire_moment=vec(5.0), knuckle_force=vec(50.0), knuckle_moment=vec(5.0),
        lower_arm_force=vec(5.0), lower_arm_moment=vec(0.5), lower_arm_torque=rng.normal(scale=50.0, size=n),
        upper_arm_force=vec(5.0), upper_arm_moment=vec(0.5), upper_arm_torque=rng.normal(scale=0.1, size=n),
        tie_rod_force=vec(2.0), tie_rod_moment=vec(0.1), strut_link_force=vec(2.0), strut_link_moment=vec(0.1))
    return geom, loads


@pytest.mark.parametrize("name", vehicle_names())
def test_numpy_and_torch_agree(family, name):
    for corner in ("fl", "rr"):
        geom, loads = _inputs(family[name], corner, 64)
        ref = link_forces(geom, loads)
        out = torch_link_forces(to_torch(geom), to_torch(loads))
        for f in fields(ref):
            a, b = getattr(ref, f.name), getattr(out, f.name).numpy()
            assert np.abs(a - b).max() <= 1e-6 * np.abs(a).max(), f.name


def test_torch_gradients_check(family):
    for name in ("fs_car", next(n for n in vehicle_names() if family[n].front.suspension == "double_wishbone")):
        geom, loads = (to_torch(x) for x in _inputs(family[name], "fl", 3, seed=1))
        leaves = (loads.strut_force.clone().requires_grad_(), loads.knuckle_force.clone().requires_grad_(),
                  loads.fz_direction.clone().requires_grad_(), geom.s1.clone().requires_grad_(), geom.p1.clone().requires_grad_())

        def fz(strut, knuckle, direction, s1, p1):
            return torch_link_forces(replace(geom, s1=s1, p1=p1),
                                     replace(loads, strut_force=strut, knuckle_force=knuckle, fz_direction=direction)).fz

        assert torch.autograd.gradcheck(fz, leaves)
        fz_pred = torch.zeros(3, dtype=torch.float64, requires_grad=True)
        residual = physics_residual(fz_pred, geom, loads)
        residual.sum().backward()
        assert torch.equal(fz_pred.grad, torch.ones(3, dtype=torch.float64))


def test_solution_satisfies_both_free_bodies(family):
    for name in vehicle_names():
        geom, loads = _inputs(family[name], "fr", 16, seed=2)
        f = link_forces(geom, loads)
        g = geom
        tire = f.fz[:, None] * loads.fz_direction + loads.tire_force
        strut = f.strut if g.strut_on_knuckle else 0.0 * f.strut
        force_k = f.upper + f.tie_rod + f.lower_ball + tire + strut
        np.testing.assert_allclose(force_k, loads.knuckle_force, atol=1e-7)
        moment_k = (cross(g.s1 - g.g_knuckle, f.upper, np) + cross(g.s2 - g.g_knuckle, f.tie_rod, np)
                    + cross(g.s3 - g.g_knuckle, f.lower_ball, np) + cross(g.contact - g.g_knuckle, tire, np)
                    + f.fz[:, None] * loads.fz_moment + loads.tire_moment + cross(g.p1 - g.g_knuckle, strut, np))
        np.testing.assert_allclose(moment_k, loads.knuckle_moment, atol=1e-7)
        on_arm = f.strut - strut
        force_l = -f.lower_ball + f.hinge_front + f.hinge_rear + on_arm
        np.testing.assert_allclose(force_l, loads.lower_arm_force, atol=1e-7)
        np.testing.assert_allclose((f.hinge_rear * g.lower_axis).sum(1), 0.0, atol=1e-7)


def test_lower_arm_without_strut_is_the_papers_two_force_a_arm(family):
    """Strut on the knuckle, massless links: the paper's six unknowns F_u1, F_u2, F_t, F_l1, F_l2, F_z."""
    name = next(n for n in vehicle_names() if family[n].front.suspension == "double_wishbone")
    geom, loads = _inputs(family[name], "fl", 8, seed=4)
    geom = replace(geom, strut_on_knuckle=True)
    zero3, zero = np.zeros_like(loads.tire_force), np.zeros_like(loads.strut_force)
    loads = replace(loads, lower_arm_force=zero3, lower_arm_moment=zero3, lower_arm_torque=zero, upper_arm_force=zero3,
                    upper_arm_moment=zero3, upper_arm_torque=zero, tie_rod_force=zero3, tie_rod_moment=zero3,
                    strut_link_force=zero3, strut_link_moment=zero3)
    f = link_forces(geom, loads)
    g = geom
    for i in range(len(zero)):
        dirs = [unit(g.s1[i] - g.u1[i]), unit(g.s1[i] - g.u2[i]), unit(g.s2[i] - g.t[i]), unit(g.s3[i] - g.l1[i]),
                unit(g.s3[i] - g.l2[i]), loads.fz_direction[i]]
        at = [g.s1[i], g.s1[i], g.s2[i], g.s3[i], g.s3[i], g.contact[i]]
        cg = g.g_knuckle[i]
        a = np.array([np.concatenate([d, np.cross(p - cg, d)]) for d, p in zip(dirs, at)]).T  # eq. 24, 25
        a[3:, 5] += loads.fz_moment[i]
        strut = loads.strut_force[i] * unit(g.p1[i] - g.p2[i])
        b = np.concatenate([loads.knuckle_force[i] - loads.tire_force[i] - strut,
                            loads.knuckle_moment[i] - np.cross(g.contact[i] - cg, loads.tire_force[i]) - loads.tire_moment[i]
                            - np.cross(g.p1[i] - cg, strut)])
        x = np.linalg.solve(a, b)
        assert f.fz[i] == pytest.approx(x[5], rel=1e-9)
        np.testing.assert_allclose(f.lower_ball[i], x[3] * dirs[3] + x[4] * dirs[4], rtol=1e-9, atol=1e-6)
        assert [f.f_u1[i], f.f_u2[i], f.f_t[i]] == pytest.approx(list(x[:3]), rel=1e-9, abs=1e-6)


@pytest.fixture(scope="module")
def fs_frames(family) -> pd.DataFrame:
    vehicle = family["fs_car"]
    parts = []
    for run in simulate_runs(vehicle, seconds=0.3)[:3]:
        frame = pd.DataFrame(run_channels(vehicle, run))
        for c_i, c in enumerate(CORNERS):
            frame[f"{c}_fz_N"] = np.concatenate(run.tires)[:, c_i, T_FZ]
        parts.append(frame)
    frames = pd.concat(parts, ignore_index=True)
    frames["vehicle"] = vehicle.name
    return frames


def test_estimator_predicts_the_simulated_loads(fs_frames):
    pred = SLLMEstimator().fit(fs_frames).predict(fs_frames)
    truth = fs_frames[[f"{c}_fz_N" for c in CORNERS]].to_numpy()
    assert np.abs(pred.mean - truth).max() < 0.1 * truth.mean()
    assert np.sqrt(((pred.mean - truth) ** 2).mean()) < 0.02 * truth.mean()


def test_estimator_reads_clean_twins_and_names_a_missing_column(fs_frames):
    clean = fs_frames.rename(columns={c: clean_name(c) for c in CHANNELS})
    est = SLLMEstimator(clean_channels=True).fit(clean)
    np.testing.assert_allclose(est.predict(clean).mean, SLLMEstimator().fit(fs_frames).predict(fs_frames).mean, rtol=1e-12)
    with pytest.raises(ValueError, match="fl_strut_force_N"):
        SLLMEstimator().fit(fs_frames.drop(columns=["fl_strut_force_N"]))


@pytest.mark.parametrize("mount", ["lower_arm", "upright"])
def test_compiled_one_sample_sllm_matches_the_batch_equations(family, fs_frames, mount):
    """The online path (numba, one sample) against the numpy wheel load, pushrod corners on either mount and a road car."""
    fs = family["fs_car"]
    vehicles = [replace(fs, front=replace(fs.front, pushrod_mount=mount), rear=replace(fs.rear, pushrod_mount=mount)), family["compact"]]
    channels = {c: fs_frames[c].to_numpy(dtype=float) for c in CHANNELS}
    rows = fs_frames[list(CHANNELS)].to_numpy(dtype=np.float64)[::7]
    for vehicle in vehicles:
        ref = wheel_load(vehicle, channels)[::7]
        fast = FastSLLM(vehicle)
        got = np.stack([fast.wheel_load(np.ascontiguousarray(r)) for r in rows])
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-6)


def test_online_sample_the_sllm_cannot_evaluate_is_one_clear_error(fs_frames):
    """All-zero channels: no contact plane (the IMU's total force is zero); online says so in one line, as predict does."""
    est = SLLMEstimator().fit(fs_frames)
    row = {**{c: 0.0 for c in CHANNELS}, "vehicle": "fs_car", "run_id": "r0", "time_s": 0.0}
    with pytest.raises(PhysicsUndefinedError, match="sllm online: run 'r0': non-finite wheel load") as err:
        est.online().update(row)
    assert "\n" not in str(err.value)
    with pytest.raises(PhysicsUndefinedError, match="non-finite wheel load"):
        est.predict(pd.DataFrame([row]))
