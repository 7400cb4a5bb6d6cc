"""Vehicles from anywhere: a user's TOML file (copies of shipped vehicles under another name) in every
command that takes a vehicle, its MJCF generated into the cache, generation keyed by the vehicle's
name with the file's SHA-256, the benchmark on chosen vehicles and on a user's dataset, and
estimators from other packages (``module:Class`` and the entry-point group)."""

from __future__ import annotations

import dataclasses
import json
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from benchmark import presets
from benchmark.presets import Budget, DataSpec, Preset
from benchmark.splits import SplitConfig
from datagen.dataset import METADATA_KEY, read_run, run_path, sha256_file
from datagen.generate import MANIFEST, GenerateError, generate, plan, read_manifest
from suspension_sim.mjcf import MJCF_DIR, cache_dir, model_dir
from suspension_sim.paths import VEHICLES_DIR
from suspension_sim.vehicle import load_vehicle, unregister_vehicle

runner = CliRunner()
SCENARIO = "emergency_braking"  # the cheapest scenario to realise
TINY = Preset("tiny", "issue 15 tests: three 1 s runs per vehicle", vehicles=("compact",), fs_vehicles=("fs_car",),
              data_seeds=3, duration_s=1.0, seeds=1, budget=Budget(max_epochs=1, max_minutes=0.05),
              split=SplitConfig(seed=0, test_fraction=0.34, val_fraction=0.34), workers=1)
OWN_NAMES = ("own_car", "own_fs_car")


def own_vehicle(folder: Path, name: str = "own_car", base: str = "compact", edit: tuple[str, str] | None = None) -> Path:
    """A copy of a shipped vehicle under another name (optionally with one text edit), in ``folder``."""
    text = (VEHICLES_DIR / f"{base}.toml").read_text().replace(f'name = "{base}"', f'name = "{name}"', 1)
    if edit is not None:
        assert edit[0] in text
        text = text.replace(*edit, 1)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.fixture(autouse=True)
def _own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """Every test writes its MJCF cache under its own folder, and leaves no vehicle registered behind."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    yield
    for name in OWN_NAMES:
        unregister_vehicle(name)


def _one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1, text
    return lines[0]


# --- the model of a vehicle that is not in the family --------------------------------------------

def test_a_family_vehicle_uses_the_committed_mjcf_and_any_other_one_the_cache(tmp_path: Path) -> None:
    compact = load_vehicle("compact")
    assert model_dir(compact) == MJCF_DIR / "compact"
    assert model_dir(load_vehicle(own_vehicle(tmp_path / "a", "compact"))) == MJCF_DIR / "compact"  # same parameters
    edited = load_vehicle(own_vehicle(tmp_path / "b", "compact", edit=("sprung_mass_kg = 1227.0", "sprung_mass_kg = 1200.0")))
    folder = model_dir(edited)  # the name of a family vehicle, other parameters: never its committed model
    assert folder.parent == cache_dir() == tmp_path / "xdg" / "wheel_load_lab" / "mjcf"
    assert folder.name.startswith("compact-") and (folder / "vehicle.xml").is_file() and (folder / "scene.xml").is_file()
    assert model_dir(edited) == folder and not list(folder.glob(".*tmp*"))  # generated once, atomically


def test_without_a_writable_cache_the_model_is_built_in_memory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from suspension_sim.simulator import Simulator

    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))  # a file where the cache folder should be
    sim = Simulator(load_vehicle(own_vehicle(tmp_path, "own_car")))
    sim.step(5)
    assert np.isfinite(sim.tire_state).all()


def test_build_of_a_vehicle_file_writes_its_cache_folder_not_the_package(tmp_path: Path) -> None:
    from datagen.cli import app

    path = own_vehicle(tmp_path, "own_car")
    result = runner.invoke(app, ["build", str(path)])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"model of {path} in {cache_dir()}/own_car-") and not (MJCF_DIR / "own_car").exists()


def test_perf_kc_and_trim_take_a_vehicle_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from datagen.cli import app
    from suspension_sim import kc, perf, trim

    measure = perf.measure
    monkeypatch.setattr(perf, "measure", lambda v: measure(v, steps=20, repeats=1))
    monkeypatch.setattr(kc, "write_report", lambda v, out, table=None: [Path(out) / f"{v.name}.csv"])
    monkeypatch.setattr(trim, "trim_free_lengths", lambda v: v)
    monkeypatch.setattr(trim, "static_coilover_lengths_m", lambda v: {"front": 0.3, "rear": 0.3})
    path = own_vehicle(tmp_path, "own_car")
    result = runner.invoke(app, ["perf", "--vehicle", str(path), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["vehicle"] == "own_car"
    assert runner.invoke(app, ["kc", str(path), "--out", str(tmp_path / "kc")]).stdout.splitlines()[0] == f"wrote {tmp_path / 'kc' / 'own_car.csv'}"
    assert runner.invoke(app, ["trim", str(path)]).stdout.startswith("front: spring_free_length_m ")
    missing = runner.invoke(app, ["perf", "--vehicle", str(tmp_path / "nope.toml")])
    assert missing.exit_code == 2 and _one_line(missing.stderr) == f"error: {tmp_path / 'nope.toml'}: no such vehicle file"


def test_record_takes_a_vehicle_file(tmp_path: Path) -> None:
    from datagen.cli import app
    from datagen.record import RecordingUnsupported, check_recording_support

    try:
        check_recording_support()
    except RecordingUnsupported as exc:
        pytest.skip(str(exc))
    path = own_vehicle(tmp_path, "own_car")
    out = tmp_path / "own.rrd"
    result = runner.invoke(app, ["record", "--scenario", SCENARIO, "--vehicle", str(path), "--duration", "0.3", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.is_file() and out.stat().st_size > 0


# --- generation: keyed by name, file SHA-256 recorded, never mixed ---------------------------------

@pytest.fixture(scope="module")
def own_dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(vehicle file, dataset root): 'own_car' (a compact copy) and the compact, emergency braking, 3 seeds of 1 s
    (the runs split needs a run per part in every (vehicle, scenario))."""
    root = tmp_path_factory.mktemp("own")
    path = own_vehicle(root / "cars", "own_car")
    generate("emergency", SCENARIO, [str(path), "compact"], seeds=3, out=root / "data", workers=1, duration_s=1.0)
    return path, root / "data"


def test_a_vehicle_file_is_keyed_by_its_name_with_its_sha256_recorded(own_dataset: tuple[Path, Path]) -> None:
    path, root = own_dataset
    manifest = read_manifest(root)
    own = [e for e in manifest["runs"] if e["vehicle"] == "own_car"]
    assert [e["run_id"] for e in own] == [f"emergency/{SCENARIO}/own_car/{s}" for s in (0, 1, 2)]
    assert {e["vehicle_sha256"] for e in own} == {sha256_file(path)}
    meta = read_run(run_path(root, "emergency", SCENARIO, "own_car", 0)).meta
    assert meta["vehicle_sha256"] == sha256_file(path) and meta["vehicle_params"]["name"] == "own_car"
    assert str(path) not in json.dumps(manifest)  # no machine-specific paths in the manifest
    again = generate("emergency", SCENARIO, [str(path), "compact"], seeds=3, out=root, workers=1, duration_s=1.0)
    assert again.generated == 0  # a rerun finds every run up to date


def test_two_files_of_one_name_never_mix(own_dataset: tuple[Path, Path], tmp_path: Path) -> None:
    path, root = own_dataset
    other = own_vehicle(tmp_path / "other", "own_car", edit=("sprung_mass_kg = 1227.0", "sprung_mass_kg = 1200.0"))
    with pytest.raises(GenerateError) as info:  # runs of 'own_car' from the first file stay in the data set
        generate("emergency", "fishhook", [str(other)], seeds=1, out=root, workers=1, duration_s=1.0)
    message = _one_line(str(info.value))
    assert message.startswith(f"vehicles: 'own_car': {other} (sha256 {sha256_file(other)[:12]}) is not the file the runs of "
                              f"'own_car' in {root} came from (sha256 {sha256_file(path)[:12]}")
    with pytest.raises(GenerateError, match=r"^vehicles: two different files of the vehicle 'own_car': "):
        plan("emergency", SCENARIO, [str(path), str(other)], out=root)
    assert len(read_manifest(root)["runs"]) == 6  # nothing was generated


def test_workers_receive_the_vehicle_not_its_file(tmp_path: Path) -> None:
    from datagen.generate import _run_process

    path = own_vehicle(tmp_path, "own_car")
    (task,) = plan("emergency", SCENARIO, [str(path)], out=tmp_path / "data", duration_s=0.5)
    assert task.vehicle == "own_car" and task.loaded == load_vehicle(path)
    path.unlink()  # a worker (a spawned process here; a Ray node) need not see the file
    ((_, entry),) = list(_run_process([task], 1))
    assert not isinstance(entry, BaseException), entry
    assert entry["vehicle"] == "own_car" and (tmp_path / "data" / entry["path"]).is_file()


def test_generate_cli_takes_vehicle_files_and_bad_ones_are_one_line(tmp_path: Path) -> None:
    from datagen.cli import app

    bad = own_vehicle(tmp_path, "own_car", edit=("sprung_mass_kg = 1227.0", "sprung_mass_kg = -1.0"))
    result = runner.invoke(app, ["generate", "--group", "emergency", "--vehicles", str(bad), "--out", str(tmp_path / "d")])
    assert result.exit_code == 2 and _one_line(result.stderr) == f"error: vehicles: {bad}: chassis.sprung_mass_kg: must be positive, got -1.0"
    fs = own_vehicle(tmp_path / "fs", "own_fs_car", base="fs_car")
    result = runner.invoke(app, ["generate", "--group", "emergency", "--vehicles", str(fs), "--out", str(tmp_path / "d")])
    assert result.exit_code == 2 and _one_line(result.stderr).startswith("error: vehicles: 'own_fs_car' is not meant for any selected scenario")


# --- the benchmark: chosen vehicles, a user's dataset ---------------------------------------------

def test_the_dataset_folder_hash_covers_a_vehicle_files_content_not_its_path(tmp_path: Path) -> None:
    from benchmark.data import config_hash

    a = own_vehicle(tmp_path / "a", "own_car")
    b = own_vehicle(tmp_path / "b", "own_car")  # the same bytes elsewhere
    c = own_vehicle(tmp_path / "c", "own_car", edit=("sprung_mass_kg = 1227.0", "sprung_mass_kg = 1200.0"))

    def spec(*vehicles: Path | str) -> DataSpec:
        return DataSpec("emergency", SCENARIO, tuple(str(v) for v in vehicles), 2, 1.0)

    assert config_hash(spec(a)) == config_hash(spec(b)) != config_hash(spec(c))
    assert config_hash(spec("compact")) == config_hash(DataSpec("emergency", SCENARIO, ("compact",), 2, 1.0))


def test_bench_run_on_chosen_vehicles_reaches_the_estimators(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from benchmark.cli import app

    monkeypatch.setitem(presets.PRESETS, "tiny", TINY)
    fs = own_vehicle(tmp_path / "cars", "own_fs_car", base="fs_car", edit=("sprung_mass_kg = 248.0", "sprung_mass_kg = 230.0"))
    out = tmp_path / "out"
    args = ["run", "--scenario", "fs-figure8", "--preset", "tiny", "--estimators", "static", "--out", str(out),
            "--data-dir", str(tmp_path / "data"), "--vehicles", str(fs)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dataset"]["spec"]["vehicles"] == [str(fs)]
    manifest = read_manifest(Path(summary["dataset"]["root"]))
    assert {e["vehicle"] for e in manifest["runs"]} == {"own_fs_car"}
    assert load_vehicle("own_fs_car") == load_vehicle(fs)  # registered from the runs for the estimators
    from estimators.static import schema_wheel_loads_N

    front = load_vehicle(fs).static_axle_loads_N()[0] / 2.0
    assert schema_wheel_loads_N("own_fs_car")[0] == pytest.approx(front)  # the file's masses, not the fs_car's
    wrong = runner.invoke(app, [*args[:-1], "compact"])
    assert wrong.exit_code == 2
    assert _one_line(wrong.stderr) == "error: --vehicles: no Formula Student car among compact for the scenario 'fs-figure8'"


def test_bench_run_scores_a_users_dataset(own_dataset: tuple[Path, Path], tmp_path: Path) -> None:
    from benchmark.cli import app

    _, source = own_dataset
    data = tmp_path / "mine"
    shutil.copytree(source, data)
    unregister_vehicle("own_car")
    for with_manifest in (True, False):
        if not with_manifest:
            (data / MANIFEST).unlink()  # runs from the files' own metadata then
        out = tmp_path / f"out-{with_manifest}"
        result = runner.invoke(app, ["run", "--data", str(data), "--preset", "smoke", "--estimators", "static,sllm", "--out", str(out)])
        assert result.exit_code == 0, result.output
        splits = json.loads((out / "splits.json").read_text())
        assert sorted(splits["train"] + splits["val"] + splits["test"]) == sorted(e["run_id"] for e in read_manifest(source)["runs"])
        assert splits["test"] and not (set(splits["train"]) & set(splits["test"]))
        summary = json.loads((out / "summary.json").read_text())
        assert summary["dataset"]["generated_runs"] == 0 and summary["scenario"]["name"] == "data"
    assert load_vehicle("own_car").name == "own_car"  # from the runs' stored parameters: no file needed


def test_bench_run_data_errors_are_one_line(own_dataset: tuple[Path, Path], tmp_path: Path) -> None:
    from benchmark.cli import app

    _, source = own_dataset

    def bench(data: Path, *extra: str) -> str:
        result = runner.invoke(app, ["run", "--data", str(data), "--preset", "smoke", "--estimators", "static",
                                     "--out", str(tmp_path / "out"), *extra])
        assert result.exit_code == 2, result.output
        return _one_line(result.stderr)

    assert bench(tmp_path / "none") == f"error: data: {tmp_path / 'none'}: no such dataset directory"
    assert bench(source, "--scenario", "normal") == f"error: --scenario: {source} has no runs of 'normal' (its groups: emergency)"
    assert bench(source, "--vehicles", "compact") == "error: --vehicles: not with --data (the dataset's own vehicles are scored)"
    data = tmp_path / "mine"
    shutil.copytree(source, data)
    victim = run_path(data, "emergency", SCENARIO, "compact", 1)
    victim.unlink()
    assert bench(data) == f"error: data: {victim}: run 'emergency/{SCENARIO}/compact/1' of {data / MANIFEST} is missing"
    table = pq.read_table(run_path(data, "emergency", SCENARIO, "compact", 0))
    pq.write_table(table.drop_columns(["fl_fz_N"]).replace_schema_metadata(table.schema.metadata), victim)
    assert bench(data).startswith(f"error: {victim}: schema mismatch: column 'fl_fz_N' missing")
    victim.unlink()
    (data / MANIFEST).unlink()
    moved = run_path(data, "emergency", SCENARIO, "compact", 7)
    moved.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(run_path(data, "emergency", SCENARIO, "compact", 0), moved)
    assert bench(data).startswith(f"error: data: {moved}: holds run 'emergency/{SCENARIO}/compact/0', which belongs at ")
    assert json.loads(pq.read_schema(moved).metadata[METADATA_KEY])["seed"] == 0


# --- estimators from other packages -----------------------------------------------------------

PLUGIN = '''
import numpy as np
from estimators.base import Estimator, Prediction


class MeanLoad(Estimator):
    """The training mean of each wheel load."""

    name = "{name}"

    def fit(self, train, val=None, progress=None):
        self.mean_ = train[["fl_fz_N", "fr_fz_N", "rl_fz_N", "rr_fz_N"]].to_numpy().mean(axis=0)
        return self

    def predict(self, frames):
        return Prediction(np.tile(self.mean_, (len(frames), 1)))

    def _state(self):
        return {{"mean": self.mean_}}

    def _restore(self, state):
        self.mean_ = np.asarray(state["mean"])


class NotOne:
    name = "not_one"
'''


@pytest.fixture
def plugin_registry(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    """A private copy of the estimator registry and a folder on sys.path for plug-in modules."""
    from estimators import base

    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))
    monkeypatch.setattr(base, "_entry_points_loaded", False)
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    (tmp_path / "site").mkdir()
    return tmp_path / "site"


def test_an_estimator_from_another_package_runs_with_module_class(plugin_registry: Path, own_dataset: tuple[Path, Path],
                                                                   tmp_path: Path) -> None:
    from benchmark.cli import app
    from estimators import base

    (plugin_registry / "own_plugin_cli.py").write_text(PLUGIN.format(name="mean_load"))
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", "--data", str(own_dataset[1]), "--preset", "smoke", "--estimators", "static,own_plugin_cli:MeanLoad",
                                 "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "mean_load" in base.available()
    from benchmark import results as res

    assert set(res.read(out / res.PARQUET_NAME)["estimator"]) == {f"{e}{v}" for e in ("static", "mean_load") for v in ("", "+conformal", "+scaled")}
    assert "mean_load" in (out / "report.md").read_text()


@pytest.mark.parametrize(("spec", "message"), [
    ("own_plugin_bad:NotOne", "error: estimator own_plugin_bad:NotOne: <class 'own_plugin_bad.NotOne'> is not a subclass of "
                              "estimators.base.Estimator"),
    ("own_plugin_bad:Missing", "error: estimator own_plugin_bad:Missing: module 'own_plugin_bad' has no 'Missing'"),
    ("own_plugin_taken:MeanLoad", "error: estimator own_plugin_taken:MeanLoad: the name 'static' is taken by estimators.static:StaticLoad"),
    ("own_plugin_name:MeanLoad", "error: estimator own_plugin_name:MeanLoad: MeanLoad.name must be a string matching"),
    ("no_such_module_xyz:Est", "error: estimator no_such_module_xyz:Est: cannot import 'no_such_module_xyz' (ModuleNotFoundError: "),
])
def test_a_bad_plugin_is_one_line(plugin_registry: Path, spec: str, message: str) -> None:
    from benchmark.cli import app

    (plugin_registry / "own_plugin_bad.py").write_text(PLUGIN.format(name="ok_name"))
    (plugin_registry / "own_plugin_taken.py").write_text(PLUGIN.format(name="static"))
    (plugin_registry / "own_plugin_name.py").write_text(PLUGIN.format(name="../escape"))
    result = runner.invoke(app, ["run", "--preset", "smoke", "--estimators", spec])
    assert result.exit_code == 2
    assert _one_line(result.stderr).startswith(message)


def test_the_entry_point_group_registers_installed_plugins(plugin_registry: Path) -> None:
    from estimators import base

    (plugin_registry / "own_plugin_ep.py").write_text(PLUGIN.format(name="ep_mean"))
    info = plugin_registry / "own_plugin_ep-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: own-plugin-ep\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent(f"""\
        [{base.PLUGIN_GROUP}]
        ep_mean = own_plugin_ep:MeanLoad
        """))
    assert base.available()[-1] == "ep_mean" and base.get("ep_mean").__module__ == "own_plugin_ep"
    est = base.create("ep_mean")
    assert dataclasses.asdict(est.config) == {"seed": 0, "device": "cpu", "inputs": "full"}
