"""The benchmark end to end (`bench run --scenario emergency --preset smoke`, every registered
estimator), its tables against the tidy file, resume, and one-line errors for bad names."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import estimators
from benchmark import report, uncertainty
from benchmark import results as res
from benchmark.cli import app
from benchmark.presets import PRESETS, TITLES, Budget
from benchmark.run import ENSEMBLE_SEED
from estimators.base import STOP_REASONS

runner = CliRunner()


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[str], Path, str]:
    root = tmp_path_factory.mktemp("bench")
    out = root / "out"
    args = ["run", "--scenario", "emergency", "--preset", "smoke", "--out", str(out), "--data-dir", str(root / "data"), "--json",
            "--ensemble"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, f"{result.output}\n{result.exception!r}"
    assert json.loads(result.stdout) == json.loads((out / "summary.json").read_text())  # --json: stdout is the summary alone
    return args, out, result.output


def _expected_cells(results: pd.DataFrame, metric: str, vehicle: str = res.ALL, wheel: str = res.ALL) -> dict[str, str]:
    """estimator label -> 'mean ± std' over seeds (ddof = 1), computed here from the tidy rows."""
    sel = results[(results.metric == metric) & (results.vehicle == vehicle) & (results.wheel == wheel)]
    cells = {}
    for label, g in sel.groupby("estimator"):
        v = g.sort_values("seed").value.to_numpy()
        cells[label] = f"{v.mean():.3f}" if len(v) == 1 else f"{v.mean():.3f} ± {np.std(v, ddof=1):.3f}"
    return cells


def _markdown_table(text: str, title: str) -> dict[str, list[str]]:
    block = text.split(f"### {title}\n", 1)[1].strip("\n").split("\n\n", 1)[0]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in block.splitlines()[2:]]
    return {r[0]: r[1:] for r in rows}


def _plain(cell: str) -> str:
    return re.sub(r"\*\*|</?u>", "", cell)


@pytest.mark.slow
def test_outputs(smoke: tuple[list[str], Path, str]) -> None:
    _, out, _ = smoke
    names = estimators.available()
    preset = PRESETS["smoke"]
    table = res.read(out / res.PARQUET_NAME)
    pd.testing.assert_frame_equal(table, res.read(out / res.CSV_NAME))
    assert list(table.columns) == list(res.COLUMNS)
    trained = table[table.seed >= 0]
    assert sorted(trained.estimator.unique()) == sorted({*names, *(n + s for n in names for s in uncertainty.CALIBRATIONS.values())})
    assert set(table.seed) == set(range(preset.seeds)) | {ENSEMBLE_SEED} and set(table.scenario) == {"emergency"}
    assert set(table.metric) <= set(res.METRICS)
    for name in names:
        for seed in range(preset.seeds):
            assert (out / "models" / f"{name}-seed{seed}.pt").is_file()
        kinds = set(table[table.estimator == name].metric)
        assert ("crps" in kinds) == estimators.get(name).probabilistic
        assert {"coverage_95", "width_95", "ece"} <= set(table[table.estimator == f"{name}+conformal"].metric)  # every estimator gets intervals
    ensembles = set(table[table.seed == ENSEMBLE_SEED].estimator)
    assert "dbpnet-ensemble" in ensembles and "dbpnet-ensemble+conformal" in ensembles
    assert not ensembles & {"static-ensemble", "sllm-ensemble", "ekf-ensemble"}  # their seeds change nothing
    splits = json.loads((out / "splits.json").read_text())
    parts = [set(splits[p]) for p in ("train", "val", "test")]
    assert parts[0] and parts[2] and not (parts[0] & parts[1] or parts[0] & parts[2] or parts[1] & parts[2])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == list(range(preset.seeds)) and summary["versions"]["torch"]
    assert summary["dataset"]["content_hash"] == splits["dataset"]["content_hash"]
    assert len(summary["timing"]["pairs"]) == len(names) * preset.seeds
    text = (out / "report.md").read_text()
    for _, path in summary["plots"]:
        assert (out / path).is_file() and f"]({path})" in text
    assert {Path(p).name for _, p in summary["plots"]} == {"window.png", "errors.png", "rmse_by_manoeuvre.png",
                                                           "rmse_by_lateral_acceleration.png", "learning_curves.png",
                                                           "reliability.png", "pit.png"}
    learned = {n for n in names if "max_epochs" in estimators.get(n).config_class.__dataclass_fields__}
    records = {(r["label"], r["seed"]): r["fit_record"] for r in summary["training"]}
    assert set(records) == {(n, s) for n in names for s in range(preset.seeds)}
    assert {label for (label, _), r in records.items() if r is not None} == learned
    for (label, seed), r in records.items():
        pair = json.loads((out / "pairs" / f"{label}-seed{seed}.json").read_text())
        assert pair["fit_record"] == r and (r is None or (r["stop_reason"] in STOP_REASONS and len(r["val_rmse_N"]) == r["epochs"]))
    assert "## Training" in text and ("**Warning: the wall-clock cap" in text) == any(
        r is not None and r["stop_reason"] == "time_cap" for r in records.values())
    assert "ddof = 1" in text
    rows = {(m["estimator"], m["vehicle"], m["wheel"], m["metric"]): m for m in summary["metrics"]}
    rmse = _expected_cells(table, "rmse")
    for name in names:
        assert f"{rows[name, res.ALL, res.ALL, 'rmse']['mean']:.3f}" == rmse[name].split(" ")[0]
    manoeuvres = summary["by_manoeuvre"]
    assert manoeuvres["manoeuvres"] == sorted({run.split("/")[1] for run in splits["test"]})  # run id: group/scenario/vehicle/seed
    assert len(manoeuvres["manoeuvres"]) > 1 and set(manoeuvres["rmse"]) == {TITLES.get(n, n) for n in names}
    assert sum(summary["by_lateral_acceleration"]["samples"]) == summary["split_counts"]["test_samples"]
    assert summary["intervals"]["test_runs"] == len(splits["test"]) and summary["intervals"]["manoeuvres"] == manoeuvres["manoeuvres"]
    for name in names:  # per-sample predictions: every test sample with its run id and time; the RMSE recomputes from them
        pred = pd.read_parquet(out / "predictions" / f"{name}-seed0.parquet")
        assert len(pred) == summary["split_counts"]["test_samples"] and set(pred.run_id) == set(splits["test"])
        assert ("fl_fz_std_N" in pred.columns) == estimators.get(name).probabilistic
        err = np.stack([pred[f"{c}_fz_pred_N"] - pred[f"{c}_fz_N"] for c in ("fl", "fr", "rl", "rr")])
        seed0 = table[(table.estimator == name) & (table.seed == 0) & (table.metric == "rmse") & (table.vehicle == res.ALL)
                      & (table.wheel == res.ALL)].value.iloc[0]
        assert np.sqrt(np.mean(err**2)) == pytest.approx(seed0, rel=1e-9)


@pytest.mark.slow
def test_tables_match_the_tidy_file(smoke: tuple[list[str], Path, str]) -> None:
    """Error cells: the tidy file's mean over seeds [its interval]; bold only where summary.json's paired test is significant."""
    _, out, printed = smoke
    table = res.read(out / res.CSV_NAME)
    text = (out / "report.md").read_text()
    summary = json.loads((out / "summary.json").read_text())
    md = _markdown_table(text, "Force prediction error (N)")
    rmse, max_err = _expected_cells(table, "rmse"), _expected_cells(table, "max_error")
    for label in table[table.seed >= 0].estimator.unique():
        if "+" in label:  # calibrated variants: the raw row's mean, only in the uncertainty table
            assert TITLES.get(label, label) not in md
            continue
        row = md[TITLES.get(label, label)]
        for cell, expected in zip(row, (rmse[label], max_err[label])):
            value, lo, hi = (float(x) for x in re.findall(r"[-\d.]+", _plain(cell)))
            assert f"{value:.1f}" == f"{float(expected.split(' ')[0]):.1f}" and lo <= value <= hi
            printed_row = next(line for line in printed.splitlines() if line.strip("│ ").startswith(TITLES.get(label, label) + " "))
            assert _plain(cell).split(" [")[0] in printed_row
    for k, metric in enumerate(("rmse", "max_error")):
        test = next(c for c in summary["intervals"]["comparisons"]
                    if c["metric"] == metric and c["vehicle"] == c["wheel"] == c["manoeuvre"] == res.ALL)
        bold = {name for name, cells in md.items() if cells[k].startswith("**")}
        assert bold == ({TITLES.get(test["best"], test["best"])} if test["significant"] else set())
    per_wheel = _markdown_table(text, "RMSE (N) per wheel")
    fl = _expected_cells(table, "rmse", wheel="fl")
    trained = {k for k in table.estimator.unique() if "+" not in k and not k.endswith("-ensemble")}  # pairs, not variants
    assert all(_plain(per_wheel[TITLES.get(k, k)][0]).startswith(f"{float(v.split(' ')[0]):.1f} [") for k, v in fl.items() if k in trained)
    per_manoeuvre = _markdown_table(text, "RMSE per manoeuvre (N)")
    assert len(per_manoeuvre) == len({k for k in table.estimator.unique() if "+" not in k})  # the pairs and their ensembles


@pytest.mark.slow
def test_resume_reuses_finished_pairs(smoke: tuple[list[str], Path, str]) -> None:
    args, out, _ = smoke
    name = estimators.available()[0]
    before = res.read(out / res.PARQUET_NAME)
    (out / "pairs" / f"{name}-seed0.json").unlink()  # as if the run stopped while this pair trained
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    reused = set(re.findall(r"\] (\S+) seed (\d+): reused", result.output))
    expected = {(n, str(k)) for n in estimators.available() for k in range(PRESETS["smoke"].seeds)} - {(name, "0")}
    assert reused == expected
    after = res.read(out / res.PARQUET_NAME)
    keep = before.estimator != name
    pd.testing.assert_frame_equal(before[keep].reset_index(drop=True), after[after.estimator != name].reset_index(drop=True))


@pytest.mark.slow
def test_unseen_vehicle_calibrates_across_held_out_vehicles(tmp_path: Path) -> None:
    """Three vehicles: one tested, one validating, one fold; every pair is trained once more on the fold (never on a
    test run) and gets +xv-conformal rows from the pooled held-out scores, the seed ensembles too. Switching the folds
    off rescores the pairs without training them; switching them on again reuses the stored folds."""
    names = ["static", "ekf", "bpinn"]
    args = ["run", "--scenario", "emergency", "--preset", "smoke", "--split", "unseen-vehicle", "--vehicles",
            "city_car,compact,sports_coupe", "--estimators", ",".join(names), "--seeds", "2", "--ensemble",
            "--out", str(tmp_path / "out"), "--data-dir", str(tmp_path / "data")]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, f"{result.output}\n{result.exception!r}"
    out = tmp_path / "out"
    splits = json.loads((out / "splits.json").read_text())
    held = {run.split("/")[2] for run in splits["test"]} | set(splits["val_vehicles"])
    fold_vehicle = ({"city_car", "compact", "sports_coupe"} - held).pop()
    assert [f["val_vehicles"] for f in splits["cross_vehicle_folds"]] == [[fold_vehicle]]
    table = res.read(out / res.PARQUET_NAME)
    for name in names:
        for seed in (0, 1):
            record = json.loads((out / "pairs" / f"{name}-seed{seed}.fold-{fold_vehicle}.json").read_text())
            assert not set(record["fold"]["train"]) & set(splits["test"])
            assert {run.split("/")[2] for run in record["fold"]["train"]} == set(splits["val_vehicles"])  # the split's validating car trains the fold
            assert {run.split("/")[2] for run in record["fold"]["val"]} == {fold_vehicle}
            cal = uncertainty.load_calibrators(out / "pairs" / f"{name}-seed{seed}{uncertainty.SUFFIX}")
            assert cal[uncertainty.CROSS_VEHICLE].runs == len(splits["val"]) + len(record["fold"]["val"])
        rows = table[(table.estimator == f"{name}+xv-conformal") & (table.vehicle == res.ALL) & (table.wheel == res.ALL)]
        assert {"coverage_95", "width_95", "crps", "ece"} <= set(rows.metric) and set(rows.seed) == {0, 1}
    assert "bpinn-ensemble+xv-conformal" in set(table.estimator)
    off = runner.invoke(app, [*args, "--no-cross-vehicle"])
    assert off.exit_code == 0, off.output
    rescored = set(re.findall(r"\] (\S+) seed (\d): fit reused, scoring again", off.output))
    assert rescored == {(n, k) for n in names for k in "01"} and "trained" not in off.output
    assert not res.read(out / res.PARQUET_NAME).estimator.str.endswith("+xv-conformal").any()
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    assert set(re.findall(r"\] (\S+) seed \d fold \S+: reused", again.output)) == set(names) and "trained" not in again.output
    pd.testing.assert_frame_equal(res.read(out / res.PARQUET_NAME), table)


@pytest.mark.parametrize(("args", "valid"), [
    (["run", "--scenario", "rally"], "valid: normal, emergency, fs-figure8, fs-ellipse, all"),
    (["run", "--preset", "huge"], "valid: smoke, default, paper"),
    (["run", "--split", "by-time"], "valid: runs, unseen-vehicle"),
    (["run", "--estimators", "kalman"], "valid: all, "),
    (["run", "--estimators", "static,kalman"], "error: unknown estimator 'kalman'; valid: all, "),
    (["perf", "--estimators", "lstm,,nope"], "error: unknown estimator 'nope'; valid: all, "),
    (["ablation", "--split", "by-time"], "error: unknown split 'by-time'; valid: runs, unseen-vehicle"),
    (["ablation", "--scenario", "fs-ellipse"], "valid: normal, emergency"),
    (["run", "--executor", "dask"], "valid: process, ray"),
    (["run", "--workers", "0"], "workers: must be an int >= 1"),
    (["run", "--ray-address", "10.0.0.1:6379"], "ray-address: only with --executor ray"),
    (["run", "--inputs", "gps"], "error: unknown input set 'gps'; valid: full, paper, no-load-cell"),
    (["run", "--search-trials", "-1"], "error: --search-trials must be at least 0, got -1"),
])
def test_bad_names_exit_with_one_line(args: list[str], valid: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and valid in lines[0]


def test_marks_and_na_cells() -> None:
    rows = [{"estimator": e, "scenario": "normal", "split": "runs", "vehicle": res.ALL, "seed": s, "wheel": res.ALL,
             "metric": "rmse", "value": v} for e, vals in {"a": (1.0, 3.0), "b": (2.0, 2.0), "c": (5.0, 5.0)}.items()
            for s, v in enumerate(vals)]
    rows.append({**rows[0], "metric": "crps", "value": 1.0})
    ctx = report.Context({"a": "A", "b": "B", "c": "C"}, {"normal": "Normal Driving"})
    main, *_, unc = report.tables(res.frame(rows), ctx)
    cells = {name: c for name, c in main.rows}
    assert cells["A"][0] == report.Cell("2.000 ± 1.414", "best") and cells["B"][0] == report.Cell("2.000 ± 0.000", "best")
    assert cells["C"][0].mark == "second"
    assert {name: c[1].text for name, c in unc.rows} == {"A": "1.000", "B": "n/a", "C": "n/a"}
    assert "**2.000 ± 1.414**" in report.to_markdown(main) and "<u>5.000 ± 0.000</u>" in report.to_markdown(main)


def _fs_record_args(root: Path) -> list[str]:
    return ["run", "--scenario", "fs-figure8", "--preset", "smoke", "--estimators", "static", "--seeds", "1",
            "--out", str(root / "out"), "--data-dir", str(root / "data"), "--record"]


def test_record_comes_last_and_its_failure_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import benchmark.run as bench_run

    args, out = _fs_record_args(tmp_path), tmp_path / "out"
    ok = runner.invoke(app, args)
    assert ok.exit_code == 0, f"{ok.output}\n{ok.exception!r}"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["recording"] and (out / summary["recording"]).is_file() and "recording_error" not in summary
    for name in ("report.md", "summary.json"):
        (out / name).unlink()

    def broken(*args, **kwargs):
        assert (out / "report.md").is_file() and (out / "summary.json").is_file()  # written before the recording
        raise OSError("disk full\nwhile writing the recording")

    monkeypatch.setattr(bench_run, "_record", broken)
    failed = runner.invoke(app, args)
    assert failed.exit_code == 1, failed.output
    lines = failed.stderr.strip().splitlines()
    assert lines == ["error: recording failed: [fs-figure8] OSError: disk full while writing the recording"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["recording"] is None and summary["recording_error"] == "OSError: disk full while writing the recording"
    assert (out / "report.md").is_file() and summary["plots"]
    assert all((out / path).is_file() for _, path in summary["plots"])


def test_an_unusable_rerun_fails_before_any_work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from datagen import record

    def unsupported() -> None:
        raise record.RecordingUnsupported("rerun-sdk 9.9 cannot write a recording (TypeError: moved)")

    monkeypatch.setattr(record, "check_recording_support", unsupported)
    result = runner.invoke(app, _fs_record_args(tmp_path))
    assert result.exit_code == 1
    assert result.stderr.strip().splitlines() == ["error: rerun-sdk 9.9 cannot write a recording (TypeError: moved)"]
    assert not (tmp_path / "data").exists() and not (tmp_path / "out").exists()


@pytest.mark.slow
def test_parallel_runs_match_the_serial_run(tmp_path: Path, recording_display) -> None:
    """Generation and pairs on 2 local processes, then one after another here, then on a local Ray: the same
    results table (every pair seeded on its own, epoch-bound: the smoke preset's minute cap lifted)."""
    from benchmark import presets
    from benchmark.run import RunConfig, run

    preset = dataclasses.replace(PRESETS["smoke"], vehicles=("compact",), duration_s=3.0,
                                 budget=Budget(max_epochs=1, max_minutes=None))
    names = ["static", "sllm", "ekf", "lstm", "bpinn", "dbpnet"]

    def bench(out: str, names: list[str], **execution) -> tuple[pd.DataFrame, list[str]]:
        lines = recording_display()
        config = RunConfig("run", presets.scenarios("emergency"), preset, presets.candidates(names), (0, 1), "runs",
                           tmp_path / out, tmp_path / "data", **execution)
        return run(config, lines), lines.lines

    parallel, lines = bench("parallel", names, workers=2)
    assert any("training 12 pairs on 2 local processes" in line for line in lines)
    serial, lines = bench("serial", names)
    assert not any("local processes" in line for line in lines)
    pd.testing.assert_frame_equal(parallel, serial)
    summary = json.loads((tmp_path / "parallel" / "summary.json").read_text())
    assert summary["timing"]["workers"] == 2 and summary["timing"]["executor"] == "process"
    again, lines = bench("parallel", names, workers=2)  # resume: every pair reused, nothing sent to a worker
    assert sum("reused" in line for line in lines) == 12 and not any("local processes" in line for line in lines)
    pd.testing.assert_frame_equal(again, serial)
    if importlib.util.find_spec("ray") is not None:
        on_ray, lines = bench("ray", names[:3], executor="ray", workers=2)
        assert any("training 6 pairs on Ray (local, 2 at a time)" in line for line in lines)
        base = serial.estimator.str.split("+").str[0]  # the candidates and their calibrated variants
        pd.testing.assert_frame_equal(on_ray, serial[base.isin(names[:3])].reset_index(drop=True))
