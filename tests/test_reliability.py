"""Issue 16, nothing silently wrong: one test per failure the reliability pass found (``item<N>``).

Names new with the fix are imported inside the tests, so that on the code before it each test
fails on its own assertion rather than all of them on an import.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import torch
from typer.testing import CliRunner

from benchmark import presets
from benchmark.data import ensure_dataset
from benchmark.presets import BenchScenario, Budget, Preset
from benchmark.run import RunConfig, run
from benchmark.splits import SplitConfig
from datagen.dataset import read_run, run_path, sha256_file
from datagen.generate import MANIFEST, GenerateError, generate, read_manifest
from datagen.schema import DatasetError
from suspension_sim.paths import MJCF_DIR, TIRES_DIR, VEHICLES_DIR
from suspension_sim.vehicle import VehicleFileError, load_vehicle

REPO = Path(__file__).resolve().parents[1]
SCENARIO = "emergency_braking"  # the cheapest scenario to realise
TINY = Preset("tiny", "issue 16 tests: one vehicle, three 1 s runs", vehicles=("compact",), fs_vehicles=("fs_car",),
              data_seeds=3, duration_s=1.0, seeds=1, budget=Budget(max_epochs=1, max_minutes=0.05),
              split=SplitConfig(seed=0, test_fraction=0.34, val_fraction=0.34), workers=1)
TINY_SCENARIO = BenchScenario("emergency", "Emergency Driving", "emergency", SCENARIO, False)
runner = CliRunner()


def _config(out: Path, cache: Path, preset: Preset = TINY, scenario: BenchScenario = TINY_SCENARIO,
            names: tuple[str, ...] = ("static",)) -> RunConfig:
    return RunConfig("run", (scenario,), preset, presets.candidates(list(names)), tuple(range(preset.seeds)), "runs", out, cache)


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), **extra}


def _one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1, text
    return lines[0]


class _Quiet:
    """A benchmark display that keeps its lines."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def log(self, message: str) -> None:
        self.lines.append(message)

    def generation(self, description):
        from contextlib import nullcontext

        return nullcontext(None)

    def training(self, description):
        from contextlib import nullcontext

        return nullcontext(None)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, Path, list[str]]:
    """A finished tiny benchmark (static estimator): (out, cache, its log lines)."""
    root = tmp_path_factory.mktemp("tiny")
    display = _Quiet()
    run(_config(root / "out", root / "data"), display)
    return root / "out", root / "data", display.lines


def _dataset_copy(tiny, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the tiny benchmark's dataset cache: (cache, dataset root)."""
    _, cache, _ = tiny
    copy = tmp_path / "data"
    shutil.copytree(cache, copy)
    (root,) = [p for p in copy.iterdir() if p.is_dir()]
    return copy, root


# --- 1. a simulation that blows up is not saved as a normal run ---------------------------------

def _stiff_models(tmp_path: Path) -> Path:
    """A models folder with the compact and 'stiff': the compact with 2 kg unsprung corners (and wheels to
    match) on 25 MN/m tires."""
    models = tmp_path / "models"
    shutil.copytree(TIRES_DIR, models / "tires")
    (models / "vehicles").mkdir()
    text = (VEHICLES_DIR / "compact.toml").read_text()
    (models / "vehicles" / "compact.toml").write_text(text)
    stiff = re.sub(r"(?m)^unsprung_mass_kg = [0-9.]+", "unsprung_mass_kg = 2.0", text)
    # A wheel inertia the 1.1 kg wheel body can have (k = 0.2 m; the schema rejects k > the tire radius).
    stiff = re.sub(r"(?m)^unsprung_inertia_kg_m2 = \[[0-9., ]+\]", "unsprung_inertia_kg_m2 = [0.026, 0.044, 0.026]", stiff)
    stiff = re.sub(r"(?m)^vertical_stiffness_N_per_m = [0-9.]+", "vertical_stiffness_N_per_m = 25000000.0", stiff)
    (models / "vehicles" / "stiff.toml").write_text(stiff.replace('name = "compact"', 'name = "stiff"', 1))
    return models


def test_item1_a_diverged_simulation_raises_one_line_naming_the_run(tmp_path, monkeypatch):
    from scenarios.runner import simulate

    monkeypatch.chdir(tmp_path)  # MuJoCo's default warning handler appends to ./MUJOCO_LOG.TXT

    stiff = load_vehicle(_stiff_models(tmp_path) / "vehicles" / "stiff.toml")  # passes validation
    with pytest.raises(Exception) as info:
        simulate(stiff, SCENARIO, 0, duration_s=1.0)
    from suspension_sim.simulator import DivergedRunError

    assert isinstance(info.value, DivergedRunError)
    message = _one_line(str(info.value))
    assert message.startswith(f"run emergency/{SCENARIO}/stiff/0 diverged in the settle: MuJoCo warnings ")
    assert "mjWARN_BADQACC" in message


def test_item1_generate_writes_the_good_runs_and_exits_nonzero_naming_the_diverged_one(tmp_path):
    out = tmp_path / "ds"
    result = subprocess.run([sys.executable, "-m", "datagen.cli", "generate", "--group", "emergency", "--scenario", SCENARIO,
                             "--vehicles", "compact,stiff", "--duration", "1", "--out", str(out), "--workers", "1"],
                            capture_output=True, text=True, env=_env(WHEEL_LOAD_LAB_MODELS=str(_stiff_models(tmp_path))),
                            timeout=300, cwd=tmp_path, check=False)
    assert result.returncode == 2, result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]  # MuJoCo may print its own warnings
    assert len(errors) == 1 and result.stderr.strip().splitlines()[-1] == errors[0]
    line = errors[0]
    assert re.match(rf"^error: 1 of 2 runs failed and were not written: run emergency/{SCENARIO}/stiff/0 diverged in the settle: ", line)
    runs = read_manifest(out)["runs"]
    assert [e["run_id"] for e in runs] == [f"emergency/{SCENARIO}/compact/0"]  # the other run finished
    assert read_run(out / runs[0]["path"], sha256=runs[0]["sha256"]).table.num_rows == 100
    assert not run_path(out, "emergency", SCENARIO, "stiff", 0).exists()


# --- 2. a results folder cannot run code -------------------------------------------------------

class _Payload:
    """Unpickling this creates ``marker``."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_item2_a_model_file_with_a_pickle_payload_is_refused_and_never_runs(tmp_path):
    from estimators.base import Estimator
    from estimators.static import StaticLoad

    marker = tmp_path / "pwned"
    for i, blob in enumerate([{"name": "static", "config": {"seed": 0, "device": "cpu"}, "state": _Payload(marker)},
                              {"header": "{}", "tensors": {"t0": _Payload(marker)}}]):
        path = tmp_path / "models" / f"static-seed{i}.pt"
        path.parent.mkdir(exist_ok=True)
        torch.save(blob, path)
        with pytest.raises(ValueError) as info:
            Estimator.load(path)
        assert not marker.exists(), "the pickle payload ran"
        message = _one_line(str(info.value))
        assert message.startswith(f"{path}: refused: ") and type(info.value).__name__ == "ModelFileError"
    with open(tmp_path / "plain.pt", "wb") as fh:  # a bare pickle, no torch container at all
        pickle.dump(_Payload(marker), fh)
    with pytest.raises(ValueError, match="refused"):
        Estimator.load(tmp_path / "plain.pt")
    assert not marker.exists()
    # what save writes is plain tensors and JSON: it loads with weights_only=True, and round-trips exactly
    est = StaticLoad().fit(pd.DataFrame({"vehicle": ["compact"], "run_id": ["r"]}))
    saved = est.save(tmp_path / "ok.pt")
    blob = torch.load(saved, weights_only=True)
    assert set(blob) == {"header", "tensors"} and json.loads(blob["header"])["name"] == "static"
    assert Estimator.load(saved).loads_ == est.loads_


def test_item2_the_benchmark_trains_again_instead_of_loading_a_swapped_model(tiny, tmp_path):
    out_src, cache, _ = tiny
    out = tmp_path / "out"
    shutil.copytree(out_src, out)
    marker = tmp_path / "pwned"
    torch.save({"name": "static", "config": {}, "state": _Payload(marker)}, out / "models" / "static-seed0.pt")
    display = _Quiet()
    run(_config(out, cache), display)
    assert not marker.exists()
    assert any("static seed 0: not reused (static-seed0.pt is missing or changed" in line for line in display.lines)


# --- 3. bench run locks --out -------------------------------------------------------------------

HOLD = """
import fcntl, json, os, sys
os.makedirs(sys.argv[1], exist_ok=True)
with open(os.path.join(sys.argv[1], ".lock"), "w") as fh:  # the protocol of suspension_sim.fileio.exclusive_lock
    fcntl.flock(fh, fcntl.LOCK_EX)
    fh.write(json.dumps({"pid": os.getpid(), "command": "holder of the test"}))
    fh.flush()
    print("held", flush=True)
    sys.stdin.readline()
"""


def test_item3_a_second_bench_into_the_same_out_fails_at_once_naming_the_holder(tmp_path):
    out, cache = tmp_path / "out", tmp_path / "data"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=_env())
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(Exception) as info:
            run(_config(out, cache), _Quiet())
        assert type(info.value).__name__ == "LockedError"
        assert _one_line(str(info.value)) == f"out: {out} is in use by pid {holder.pid} (holder of the test)"
        assert not (cache.exists() and any(cache.iterdir()))  # it failed before the dataset step
    finally:
        holder.kill()
        holder.wait()


# --- 4. two generations into one folder keep every run -----------------------------------------

def test_item4_two_generations_at_once_into_one_folder_keep_both_in_the_manifest(tmp_path):
    out = tmp_path / "ds"
    args = [sys.executable, "-m", "datagen.cli", "generate", "--group", "emergency", "--scenario", SCENARIO,
            "--seeds", "2", "--duration", "2", "--out", str(out), "--workers", "1", "--vehicles"]
    procs = [subprocess.Popen([*args, v], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(), cwd=tmp_path)
             for v in ("compact", "city_car")]
    results = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], results
    runs = read_manifest(out)["runs"]
    assert sorted(e["run_id"] for e in runs) == sorted(f"emergency/{SCENARIO}/{v}/{s}" for v in ("compact", "city_car") for s in (0, 1))
    assert all(sha256_file(out / e["path"]) == e["sha256"] for e in runs)
    assert len(read_manifest(out)["generations"]) == 2


# --- 5. the manifest's path is not trusted -----------------------------------------------------

def test_item5_a_manifest_path_pointing_at_another_run_is_not_followed(tiny, tmp_path):
    cache, root = _dataset_copy(tiny, tmp_path)
    manifest = json.loads((root / MANIFEST).read_text())
    by_seed = {e["seed"]: e for e in manifest["runs"]}
    by_seed[2]["path"] = by_seed[0]["path"]  # run 2's entry points at run 0's file
    (root / MANIFEST).write_text(json.dumps(manifest))
    dataset = ensure_dataset(TINY.data_spec(TINY_SCENARIO), cache, log=lambda m: None)
    frames = dataset.frames([by_seed[2]["run_id"]])
    assert set(frames["run_id"]) == {by_seed[2]["run_id"]} and set(frames["seed"]) == {2}
    assert read_manifest(root)["runs"][2]["path"] == run_path(".", "emergency", SCENARIO, "compact", 2).as_posix()


def test_item5_a_file_holding_another_run_is_caught_and_regenerated(tiny, tmp_path):
    cache, root = _dataset_copy(tiny, tmp_path)
    manifest = json.loads((root / MANIFEST).read_text())
    by_seed = {e["seed"]: e for e in manifest["runs"]}
    shutil.copy(root / by_seed[0]["path"], root / by_seed[2]["path"])  # run 0's file under run 2's name ...
    by_seed[2]["sha256"] = by_seed[0]["sha256"]  # ... with a matching checksum
    (root / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=rf"holds run '{re.escape(by_seed[0]['run_id'])}', expected '{re.escape(by_seed[2]['run_id'])}'"):
        read_run(root / by_seed[2]["path"], run_id=by_seed[2]["run_id"])
    dataset = ensure_dataset(TINY.data_spec(TINY_SCENARIO), cache, log=lambda m: None)
    assert dataset.generated == 1
    assert set(dataset.frames([by_seed[2]["run_id"]])["run_id"]) == {by_seed[2]["run_id"]}


# --- 6. read_run verifies the file -------------------------------------------------------------

def _flip_in_column(path: Path, column: str) -> None:
    meta = pq.ParquetFile(path).metadata
    index = meta.schema.to_arrow_schema().get_field_index(column)
    chunk = meta.row_group(0).column(index)
    offset = chunk.data_page_offset + chunk.total_compressed_size - 9  # inside the page's values, past its header
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x10
    path.write_bytes(bytes(data))


def test_item6_a_flipped_byte_in_a_run_file_is_an_error_never_other_numbers(tiny, tmp_path):
    _, root = _dataset_copy(tiny, tmp_path)
    entry = read_manifest(root)["runs"][0]
    path = root / entry["path"]
    _flip_in_column(path, "fr_contact_y_m")
    with pytest.raises(DatasetError, match=rf"^{re.escape(str(path))}: not a readable Parquet run file \(.*[Cc]hecksum"):
        read_run(path)  # the page checksum
    with pytest.raises(DatasetError, match=rf"^{re.escape(str(path))}: checksum mismatch"):
        read_run(path, sha256=entry["sha256"])  # the manifest's SHA-256


# --- 8. one line instead of a traceback ---------------------------------------------------------

def test_item8_a_binary_vehicle_file_is_one_line_also_for_the_vehicles_command(tmp_path, monkeypatch):
    from datagen import cli
    from suspension_sim import vehicle

    folder = tmp_path / "vehicles"
    folder.mkdir()
    shutil.copy(VEHICLES_DIR / "compact.toml", folder)
    (folder / "junk.toml").write_bytes(bytes(range(256)) * 4)
    with pytest.raises(VehicleFileError, match=rf"^{re.escape(str(folder / 'junk.toml'))}: not a UTF-8 text file"):
        load_vehicle(folder / "junk.toml")
    monkeypatch.setattr(vehicle, "VEHICLES_DIR", folder)
    result = runner.invoke(cli.app, ["vehicles"])
    assert result.exit_code == 2 and "junk.toml: not a UTF-8 text file" in _one_line(result.stderr)


@pytest.fixture
def tiny_cli(monkeypatch):
    """``bench run --preset smoke --scenario emergency`` made the tiny preset and scenario (for the CLI)."""
    monkeypatch.setitem(presets.PRESETS, "smoke", TINY)
    monkeypatch.setitem(presets.SCENARIOS, "emergency", TINY_SCENARIO)


def _bench(out: Path, cache: Path, *extra: str):
    from benchmark.cli import app

    return runner.invoke(app, ["run", "--scenario", "emergency", "--preset", "smoke", "--estimators", "static",
                               "--out", str(out), "--data-dir", str(cache), *extra])


def test_item8_bench_out_on_a_file_or_read_only_folder_fails_before_the_dataset_step(tmp_path, tiny_cli, read_only_dir):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = _bench(blocker, tmp_path / "data")
    assert result.exit_code == 2 and _one_line(result.stderr) == f"error: out: {blocker} is a file, not a directory"
    ro = read_only_dir(tmp_path / "ro")
    result = _bench(ro, tmp_path / "data")
    assert result.exit_code == 2 and _one_line(result.stderr).startswith(f"error: out: {ro} is not writable (")
    assert not (tmp_path / "data").exists() or not any((tmp_path / "data").iterdir())  # no dataset was generated


def test_item8_a_read_only_dataset_cache_is_one_line(tmp_path, tiny_cli, read_only_dir):
    ro = read_only_dir(tmp_path / "cache")
    result = _bench(tmp_path / "out", ro)
    assert result.exit_code == 2 and _one_line(result.stderr).startswith(f"error: data-dir: {ro} is not writable (")


def test_item8_validate_of_a_vehicle_without_its_mjcf_generates_it_into_the_cache(tmp_path, monkeypatch):
    """Since issue 15 a vehicle without a committed MJCF gets one generated into the cache, no error."""
    from datagen import cli
    from suspension_sim import validate

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(validate, "validate_vehicle_model", validate.static_checks)  # the model is the point, not every check
    path = tmp_path / "newcar.toml"
    path.write_text((VEHICLES_DIR / "compact.toml").read_text().replace('name = "compact"', 'name = "newcar"', 1))
    assert not (MJCF_DIR / "newcar").exists()
    result = runner.invoke(cli.app, ["validate", str(path), "--json"])
    assert result.exit_code == 0, result.output
    assert [r["vehicle"] for r in json.loads(result.stdout)] == ["newcar"]
    (folder,) = (tmp_path / "cache" / "wheel_load_lab" / "mjcf").iterdir()
    assert folder.name.startswith("newcar-") and (folder / "vehicle.xml").is_file() and not (MJCF_DIR / "newcar").exists()


def test_item8_a_manifest_entry_without_run_id_is_one_line_naming_the_manifest(tiny, tmp_path):
    _, root = _dataset_copy(tiny, tmp_path)
    manifest = json.loads((root / MANIFEST).read_text())
    del manifest["runs"][1]["run_id"]
    (root / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(GenerateError) as info:
        generate("emergency", SCENARIO, "compact", 3, out=root, workers=1, duration_s=1.0)
    assert _one_line(str(info.value)) == (f"{root / MANIFEST}: not a valid manifest (run entry 1 has no 'run_id'); "
                                          "delete it to regenerate the data set")


def test_item8_a_truncated_pair_file_is_trained_again(tiny, tmp_path):
    from benchmark import results as res

    out_src, cache, _ = tiny
    out = tmp_path / "out"
    shutil.copytree(out_src, out)
    rows = out / "pairs" / "static-seed0.parquet"
    with open(rows, "r+b") as fh:
        fh.truncate(100)
    display = _Quiet()
    table = run(_config(out, cache), display)
    assert any("static seed 0: not reused (static-seed0.parquet is missing or changed" in line for line in display.lines)
    assert any("static seed 0: fit reused, scoring again" in line for line in display.lines)  # its model is intact: not trained again
    pd.testing.assert_frame_equal(res.read(rows), res.read(out_src / "pairs" / "static-seed0.parquet"))
    pd.testing.assert_frame_equal(table, res.read(out_src / res.PARQUET_NAME))
    display = _Quiet()
    run(_config(out, cache), display)  # and the pair is whole again: reused
    assert any("static seed 0: reused" in line for line in display.lines)


# --- 9. spin-outs are flagged ------------------------------------------------------------------

def test_item9_spun_runs_are_flagged_in_manifest_and_metadata_and_counted_by_the_benchmark(tmp_path):
    no_esc = tmp_path / "sports_coupe_no_esc.toml"  # with its ESC the sports coupe holds the road too
    no_esc.write_text((VEHICLES_DIR / "sports_coupe.toml").read_text().replace('name = "sports_coupe"', 'name = "sports_coupe_no_esc"')
                      .replace("esc = true", "esc = false"))
    preset = Preset("spin", "issue 16 test", vehicles=("compact", str(no_esc)), fs_vehicles=("fs_car",), data_seeds=2,
                    duration_s=None, seeds=1, budget=Budget(max_epochs=1, max_minutes=0.05),
                    split=SplitConfig(seed=0, test_fraction=0.5, val_fraction=0.0), workers=2,
                    variation="none")  # the nominal cars: which of them spins is the physics this test pins
    scenario = BenchScenario("emergency", "Emergency Driving", "emergency", "sine_with_dwell", False)
    kept = run(_config(tmp_path / "kept", tmp_path / "data", preset, scenario), _Quiet())
    (root,) = [p for p in (tmp_path / "data").iterdir() if p.is_dir()]
    runs = {e["run_id"]: e for e in read_manifest(root)["runs"]}
    spun = sorted(r for r, e in runs.items() if e["spun"])
    assert spun == [f"emergency/sine_with_dwell/sports_coupe_no_esc/{s}" for s in (0, 1)]  # 50 deg body slip; the compact holds
    for e in runs.values():
        meta = read_run(root / e["path"]).meta
        assert meta["spun"] == e["spun"] and (meta["max_body_slip_rad"] > np.radians(30)) == e["spun"]
    summary = json.loads((tmp_path / "kept" / "summary.json").read_text())
    assert summary["spun_runs"]["count"] == 2 and summary["spun_runs"]["kept"] is True
    assert summary["spun_runs"]["run_ids"] == spun and "2 runs spun out" in (tmp_path / "kept" / "report.md").read_text()
    splits = json.loads((tmp_path / "kept" / "splits.json").read_text())
    assert set(spun) <= set(splits["train"] + splits["test"]) and len(kept)
    dropped = replace_preset(preset, keep_spun=False)
    run(_config(tmp_path / "dropped", tmp_path / "data", dropped, scenario), _Quiet())
    splits = json.loads((tmp_path / "dropped" / "splits.json").read_text())
    assert {r.split("/")[2] for r in splits["train"] + splits["test"]} == {"compact"}
    assert json.loads((tmp_path / "dropped" / "summary.json").read_text())["spun_runs"]["count"] == 2


def replace_preset(preset: Preset, **changes) -> Preset:
    import dataclasses

    return dataclasses.replace(preset, **changes)


# --- 10. names inside files are not paths ------------------------------------------------------

def test_item10_a_vehicle_name_or_tire_with_a_path_is_rejected_and_build_writes_nothing_outside(tmp_path):
    from datagen import cli

    text = (VEHICLES_DIR / "compact.toml").read_text()
    escape = tmp_path / "escaped"
    name = os.path.relpath(escape, MJCF_DIR)  # ../../../../tmp/.../escaped
    path = tmp_path / "x.toml"
    path.write_text(text.replace('name = "compact"', f'name = "{name}"', 1))
    result = runner.invoke(cli.app, ["build", str(path)])
    assert result.exit_code == 2 and not escape.exists()
    assert _one_line(result.stderr) == f"error: {path}: name: {name!r} is not a vehicle name (^[a-z0-9_]+$)"
    tire = tmp_path / "tire.toml"
    tire.write_text(text.replace('tire = "passenger_mf52"', 'tire = "../tires/passenger_mf52"', 1))
    with pytest.raises(VehicleFileError, match=r"front\.tire: '\.\./tires/passenger_mf52' is not a tire name"):
        load_vehicle(tire)
    other = tmp_path / "other.toml"
    other.write_text(text)
    with pytest.raises(VehicleFileError, match=r"name: 'compact' must equal the file name 'other'$"):
        load_vehicle(other)
    with pytest.raises(VehicleFileError, match=r"^unknown vehicle '\.\./vehicles/compact'"):
        load_vehicle("../vehicles/compact")
