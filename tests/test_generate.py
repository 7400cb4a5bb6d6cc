"""Generation: files and manifest, no-op reruns, resuming, byte-identical executors, bad input."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from datagen.card import CARD, READING_SNIPPET
from datagen.cli import app
from datagen.dataset import FILE_COLUMNS, FORMAT_VERSION, PARTITIONS, open_dataset, read_run, sha256_file
from datagen.generate import MANIFEST, OLD_MANIFEST, GenerateError, generate, read_manifest
from datagen.schema import COLUMN_NAMES, COLUMNS, SENSORS, column
from scenarios import registry
from suspension_sim import fileio

README = Path(__file__).resolve().parents[1] / "README.md"

SCENARIO = registry.names("emergency")[0]
VEHICLES = "compact,city_car"
SELECTION = {"group": "emergency", "scenario": SCENARIO, "vehicles": VEHICLES, "seeds": 2, "duration_s": 1.0}
RUNS = 4


def _state(root: Path) -> dict[str, tuple[int, str]]:
    """Every file under root: (mtime_ns, sha256)."""
    return {p.relative_to(root).as_posix(): (p.stat().st_mtime_ns, sha256_file(p)) for p in sorted(root.rglob("*")) if p.is_file()}


def _checksums(root: Path) -> dict[str, str]:
    return {k: v[1] for k, v in _state(root).items()}


@pytest.fixture(scope="module")
def first(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("first") / "ds"
    result = generate(**SELECTION, out=root, workers=2)
    assert (result.runs, result.generated, result.skipped) == (RUNS, RUNS, 0)
    assert result.simulated_s == pytest.approx(RUNS * 1.0)
    return root


@pytest.mark.slow
def test_files_and_manifest_checksums_match(first):
    manifest = read_manifest(first)
    files = sorted(p.relative_to(first).as_posix() for p in first.rglob("*.parquet"))
    assert sorted(e["path"] for e in manifest["runs"]) == files and len(files) == RUNS
    for e in manifest["runs"]:
        assert sha256_file(first / e["path"]) == e["sha256"]
        assert e["run_id"] == f"emergency/{SCENARIO}/{e['vehicle']}/{e['seed']}" and e["rows"] == 100
        run = read_run(first / e["path"])
        assert run.meta["seed"] == e["seed"] and run.table.num_rows == e["rows"]
    assert {(e["vehicle"], e["seed"]) for e in manifest["runs"]} == {(v, s) for v in VEHICLES.split(",") for s in (0, 1)}
    assert manifest["generations"][0]["scenario"] == SCENARIO
    assert open_dataset(first).count_rows() == RUNS * 100
    assert not list(first.rglob("*.tmp"))


@pytest.mark.slow
def test_rerun_is_a_no_op(first):
    before = _state(first)
    result = generate(**SELECTION, out=first, workers=2)
    assert (result.generated, result.skipped) == (0, RUNS)
    assert _state(first) == before


@pytest.mark.slow
def test_rerun_finishes_missing_and_damaged_runs_only(first, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(first, root)
    before = _state(root)
    runs = sorted(read_manifest(root)["runs"], key=lambda e: e["run_id"])
    (root / runs[0]["path"]).unlink()
    with open(root / runs[1]["path"], "r+b") as fh:
        fh.truncate(1000)
    stale = (root / runs[2]["path"]).with_name(".run-7.parquet.x1y2z3.tmp.parquet")  # what a killed writer leaves
    shutil.copy(root / runs[2]["path"], stale)
    result = generate(**SELECTION, out=root, workers=2)
    assert (result.generated, result.skipped) == (2, RUNS - 2)
    assert not stale.exists()  # globs such as **/*.parquet would have read it
    after = _state(root)
    assert {k: v[1] for k, v in after.items()} == {k: v[1] for k, v in before.items()}  # same bytes again
    untouched = {runs[2]["path"], runs[3]["path"], MANIFEST, CARD}
    assert all(after[k][0] == before[k][0] for k in untouched)


@pytest.mark.slow
def test_two_generations_give_byte_identical_files(first, tmp_path):
    again = tmp_path / "again"
    generate(**SELECTION, out=again, workers=1)
    assert _checksums(again) == _checksums(first)  # manifest included


@pytest.mark.slow
def test_ray_gives_the_same_bytes_as_the_process_pool(first, tmp_path):
    """A local Ray (the ``test`` extra installs it, so CI runs this; no skip)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = tmp_path / "ray"
        result = generate(**SELECTION, out=on_ray, executor="ray")
        assert result.generated == RUNS
        assert _checksums(on_ray) == _checksums(first)
    finally:
        ray.shutdown()


@pytest.mark.slow
def test_cli_rerun_prints_the_summary_and_scenarios_lists_the_registry(first):
    result = CliRunner().invoke(app, ["generate", "--group", "emergency", "--scenario", SCENARIO, "--vehicles", VEHICLES,
                                      "--seeds", "2", "--duration", "1", "--out", str(first), "--workers", "2"])
    assert result.exit_code == 0, result.output
    assert result.stdout.strip().splitlines()[-1].startswith(f"{RUNS} runs (0 generated, {RUNS} up to date), 0.0 simulated s,")
    listed = json.loads(CliRunner().invoke(app, ["scenarios", "--json"]).stdout)
    assert [s["name"] for s in listed] == registry.names() and all("vehicles" in s for s in listed)
    assert json.loads(CliRunner().invoke(app, ["schema", "--json"]).stdout)[0]["name"] == "run_id"


@pytest.mark.slow
def test_cli_efficiency_times_the_step_before_and_after_and_gives_the_range(tmp_path):
    """``generate --efficiency``: the efficiency over the mean of the full-step rates before and after, within the
    range of the two alone, for the generated vehicle; nothing generated, nothing to divide (one line, no NaN)."""
    args = ["generate", "--group", "emergency", "--scenario", SCENARIO, "--vehicles", "compact", "--seeds", "1", "--duration",
            "0.5", "--workers", "1", "--efficiency"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "ds"), "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    low, high = out["efficiency_range"]
    assert list(out["full_steps_per_cpu_s"]) == ["compact"] and 0.0 < low <= out["efficiency"] <= high < 1.0
    rate = out["full_steps_per_cpu_s"]["compact"]
    assert out["efficiency"] == pytest.approx(0.5 * 1000.0 / rate / out["run_cpu_s"])
    again = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "ds")])
    assert again.exit_code == 0 and again.stdout.strip().splitlines()[-1] == "generation efficiency: no run generated (every run was up to date)"


@pytest.mark.parametrize("args, message", [
    (["--group", "highway"], r"^error: group: unknown 'highway'; valid: normal, emergency, fs, all$"),
    (["--group", "emergency", "--scenario", "moose"], r"^error: scenario: unknown 'moose' in group 'emergency'; valid: "),
    (["--group", "emergency", "--vehicles", "compact,tractor"], r"^error: vehicles: unknown 'tractor'; valid: all, or a comma list of "),
    (["--group", "emergency", "--vehicles", "fs_car"], r"^error: vehicles: 'fs_car' is not meant for any selected scenario"),
    (["--group", "emergency", "--seeds", "0"], r"^error: seeds: must be an int >= 1, got 0$"),
    (["--group", "emergency", "--workers", "0"], r"^error: workers: must be an int >= 1, got 0$"),
    (["--group", "emergency", "--executor", "slurm"], r"^error: executor: unknown 'slurm'; valid: process, ray$"),
    (["--group", "emergency", "--duration", "-1"], r"^error: duration: must be a number > 0, got -1.0$"),
    (["--group", "emergency", "--out", "{file}"], r"^error: out: .*not_a_dir is a file, not a directory$"),
    (["--group", "emergency", "--out", "{file}/sub"], r"^error: out: cannot create .*not_a_dir/sub: "),
])
def test_bad_input_is_one_line_naming_the_field_and_leaves_nothing(tmp_path, args, message):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    args = [a.replace("{file}", str(blocker)) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "ds")]
    result = CliRunner().invoke(app, ["generate", *args])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and re.match(message, lines[0]), result.stderr
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["not_a_dir"] and blocker.read_text() == "x"


def test_corrupt_manifest_is_named(tmp_path):
    root = tmp_path / "ds"
    root.mkdir()
    (root / MANIFEST).write_text("{not json")
    with pytest.raises(GenerateError, match=rf"^{root / MANIFEST}: not a valid manifest .*; delete it to regenerate the data set$"):
        generate(**SELECTION, out=root, workers=1)
    assert sorted(p.name for p in root.iterdir()) == [MANIFEST]


# --- any tool opens a dataset -------------------------------------------------------------------

def _readme_block() -> str:
    text = README.read_text()
    section = text[text.index("## Reading a dataset"):]
    start = section.index("```python\n") + len("```python\n")
    return section[start:section.index("```", start)]


def test_the_four_readers_of_the_readme_give_the_same_rows_and_types(first):
    import polars as pl

    block = _readme_block()
    assert block == READING_SNIPPET  # the README's block is the data card's
    assert 'root = "data/ds"' in block
    with fileio.exclusive_lock(first, "out"):  # .lock is there too, as during a generation
        assert (first / ".lock").exists() and (first / MANIFEST).exists() and (first / CARD).exists()
        namespace: dict = {}
        exec(block.replace('root = "data/ds"', f"root = {str(first)!r}"), namespace)
        df, table, lf, rel = namespace["df"], namespace["table"], namespace["lf"], namespace["rel"]
        by_polars, by_duckdb = lf.collect(), rel.df()
    order = [*FILE_COLUMNS, *PARTITIONS]  # every reader adds the partition keys last
    assert list(df.columns) == table.column_names == by_polars.columns == rel.columns == list(by_duckdb.columns) == order
    # types: the schema's in every reader; partition keys strings, pandas' category
    import pandas as pd

    polars_types = {"float32": pl.Float32, "float64": pl.Float64, "int64": pl.Int64, "string": pl.String}
    duckdb_types = {"float32": "FLOAT", "float64": "DOUBLE", "int64": "BIGINT", "string": "VARCHAR"}
    duck = dict(zip(rel.columns, map(str, rel.types)))
    for name in order:
        col = column(name)
        assert table.schema.field(name).type == col.arrow_type, name
        assert by_polars.schema[name] == polars_types[col.dtype], name
        assert duck[name] == duckdb_types[col.dtype], name
        if name in PARTITIONS:
            assert isinstance(df[name].dtype, pd.CategoricalDtype) and pd.api.types.is_string_dtype(df[name].cat.categories), name
        elif col.dtype == "string":
            assert pd.api.types.is_string_dtype(df[name].dtype), name
        else:
            assert df[name].dtype == col.dtype, name
    # rows: the same as our own reader, value for value
    ref = open_dataset(first).to_table().to_pandas().sort_values(["run_id", "time_s"], ignore_index=True)
    assert len(ref) == RUNS * 100 and list(ref.columns) == list(COLUMN_NAMES)
    for label, frame in (("pandas", df), ("pyarrow", table.to_pandas()), ("polars", by_polars.to_pandas()), ("duckdb", by_duckdb)):
        frame = frame.sort_values(["run_id", "time_s"], ignore_index=True)
        assert len(frame) == len(ref), label
        for name in COLUMN_NAMES:
            assert frame[name].to_numpy().tolist() == ref[name].to_numpy().tolist(), (label, name)


def test_the_data_card_lists_every_column_and_every_sensors_noise(first):
    from datagen.sensors import NoiseConfig

    card = (first / CARD).read_text()
    for c in COLUMNS:
        assert f"| `{c.name}` | {c.dtype} | {c.unit or '-'} | {c.kind} |" in card, c.name
    noise = NoiseConfig()
    for name in SENSORS:
        spec = noise.for_column(name)
        row = next(line for line in card.splitlines() if line.startswith(f"| {column(name).channel} |"))
        assert f"`{name}`" in row and spec.source in row, name
        assert f" {spec.bias_std:.4g} |" in row and f" {spec.resolution:.4g} |" in row and f" {spec.total_std(100.0):.4g} (emergency)" in row
    assert "| emergency | 1000 Hz | 100 Hz | 10 | butterworth low-pass, order 4, zero-phase" in card and "| 40 Hz |" in card
    assert "| compact | compact | double_wishbone / double_wishbone |" in card and f"| {SCENARIO} | emergency |" in card
    assert "## Variation level\n\nproduction: the run drives an as-built instance of its vehicle" in card  # the default level
    assert "Apache-2.0" in card and "## Known limitations" in card and "without enveloping" in card
    assert f"--scenario {SCENARIO} --vehicles {VEHICLES} --seeds 2 --duration 1 --out <this folder>" in card
    assert str(first) not in card and f"| format_version | {FORMAT_VERSION} |" in card  # no paths; byte-identical across roots (test above)


def test_an_older_format_root_is_one_line_and_left_alone(tmp_path):
    root = tmp_path / "old"
    root.mkdir()
    (root / OLD_MANIFEST).write_text('{"format_version": 1, "generations": [], "runs": []}')
    with pytest.raises(GenerateError, match=rf"^out: {re.escape(str(root))} holds a dataset of an older format \(manifest.json, "
                                            rf"the partition keys inside the files\); this version writes format {FORMAT_VERSION}: generate into a new folder"):
        generate(**SELECTION, out=root, workers=1)
    assert sorted(p.name for p in root.iterdir()) == [OLD_MANIFEST]


def test_generation_counts_the_workers_run_cpu_and_keeps_it_out_of_the_manifest(tmp_path):
    """The workers report the CPU seconds of each run; the result sums them per generation (the efficiency's
    denominator), the manifest never sees them; the efficiency is the stepping CPU over the run CPU."""
    from datagen.generate import RUN_CPU_KEY, generation_efficiency

    result = generate("emergency", SCENARIO, "compact", 1, tmp_path / "ds", workers=1, duration_s=0.5)
    assert result.run_cpu_s > 0.0 and result.simulated_s_by_vehicle == (("compact", 0.5),)
    assert result.sim_s_per_run_cpu_s == pytest.approx(0.5 / result.run_cpu_s)
    text = (tmp_path / "ds" / MANIFEST).read_text()
    assert RUN_CPU_KEY not in text and all(RUN_CPU_KEY not in e for e in result.entries)
    rate = 20_000.0  # steps per CPU s: 0.5 simulated s are 500 steps, 0.025 CPU s of stepping alone
    assert generation_efficiency(result, {"compact": rate}) == pytest.approx(500 / rate / result.run_cpu_s)


def test_the_efficiency_divides_by_the_mean_rate_and_its_range_by_each_rate_alone():
    """efficiency_between: 10 simulated s in 2 run CPU s, the step at 10k then 20k steps per CPU s: 10,000 steps cost
    1/1.5 s at the mean rate, so 1/3; over the rate after alone 1/4, before alone 1/2."""
    from datagen.generate import GenerateResult, efficiency_between

    result = GenerateResult(Path("unused"), (), 1, 0, 10.0, 5.0, 2.0, (("compact", 10.0),))
    out = efficiency_between(result, {"compact": 10_000.0}, {"compact": 20_000.0})
    assert out["efficiency"] == pytest.approx(1 / 3) and out["efficiency_range"] == pytest.approx((0.25, 0.5))
    assert out["full_steps_per_cpu_s"] == {"compact": 15_000.0}


def test_the_plan_puts_the_runs_of_one_road_together_longest_first():
    """Runs of one (scenario, seed) share a road: planned one after the other, so a worker's road cache keeps it."""
    from datagen.generate import plan

    tasks = plan("emergency", vehicles="compact,city_car", seeds=3, out="unused")
    durations = [registry.get(t.scenario).duration_s for t in tasks]
    assert durations == sorted(durations, reverse=True)
    roads = [(t.scenario, t.seed) for t in tasks]
    assert all(roads.index(r) == i or roads[i - 1] == r for i, r in enumerate(roads))  # each road's runs contiguous
    assert len(tasks) == len(set(t.run_id for t in tasks)) == 5 * 2 * 3


def test_the_runs_of_one_road_go_to_one_worker_but_the_last_ones_go_alone():
    """road_bundles: the runs of a (scenario, seed) in one executor task, in the plan's order, each run once; the last
    ``workers`` bundles (the shortest runs) are split into single runs, so the workers finish together; one worker
    keeps every bundle whole, and with no more roads than workers every run goes alone."""
    from datagen.generate import plan, road_bundles

    tasks = plan("emergency", vehicles="compact,city_car", seeds=3, out="unused")
    whole = road_bundles(tasks, 1)
    assert [t for b in whole for t in b] == tasks
    assert [len(b) for b in whole] == [2] * 15 and all(len({(t.scenario, t.seed) for t in b}) == 1 for b in whole)
    two = road_bundles(tasks, 2)
    assert [t for b in two for t in b] == tasks
    assert [len(b) for b in two] == [2] * 13 + [1] * 4
    assert road_bundles(tasks[:4], 2) == [(t,) for t in tasks[:4]]


def test_a_failed_run_of_a_bundle_leaves_the_others_to_run(monkeypatch):
    """timed_run_bundle: a run that raises gets its exception as its outcome and the next runs still run; a bundle
    that failed as a whole (its worker died) fails each of its runs."""
    import datagen.generate as gen

    def run(task: str) -> dict[str, str]:
        if task == "bad":
            raise ValueError("diverged")
        return {"run_id": task}

    monkeypatch.setattr(gen, "timed_run_task", run)
    outcomes = gen.timed_run_bundle(("a", "bad", "c"))
    assert outcomes[0] == {"run_id": "a"} and isinstance(outcomes[1], ValueError) and outcomes[2] == {"run_id": "c"}
    died = RuntimeError("worker died")
    pairs = list(gen._unbundle(iter([(("a", "bad", "c"), outcomes), (("d", "e"), died)])))
    assert [t for t, _ in pairs] == ["a", "bad", "c", "d", "e"] and [o for _, o in pairs[3:]] == [died, died]
