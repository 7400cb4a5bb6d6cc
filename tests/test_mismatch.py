"""Component subsets through generation, and ``bench mismatch`` (what each plant mismatch costs the physics baselines)."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest
from typer.testing import CliRunner

from benchmark.cli import app as bench_app
from benchmark.data import config_hash
from benchmark.mismatch import MismatchConfig, overall_rmse, plant_config, plants, run_mismatch
from benchmark.presets import SCENARIOS, BenchScenario, preset
from benchmark.run import run
from datagen.cli import app
from datagen.generate import generate, read_manifest
from scenarios import registry

SCENARIO = registry.names("emergency")[0]


def test_components_change_the_cache_key_and_only_their_truth_is_drawn(tmp_path):
    spec = preset("default").data_spec(SCENARIOS["emergency"])
    one = dataclasses.replace(spec, components=("damper",))
    assert len({config_hash(spec), config_hash(one), config_hash(dataclasses.replace(spec, components=("load_cell",)))}) == 3
    full = generate("emergency", SCENARIO, "compact", 1, tmp_path / "full", workers=1, duration_s=0.3, variation="production")
    damper = generate("emergency", SCENARIO, "compact", 1, tmp_path / "damper", workers=1, duration_s=0.3, variation="production",
                      components=("damper",))
    keys = set(damper.entries[0]["instance_truth"])
    assert keys and all("damper" in k for k in keys)
    assert keys < set(full.entries[0]["instance_truth"])
    assert damper.entries[0]["config_sha256"] != full.entries[0]["config_sha256"]
    assert read_manifest(tmp_path / "damper")["generations"][0]["components"] == ["damper"]
    assert "Only these components of the level vary" in (tmp_path / "damper" / "_DATACARD.md").read_text()


@pytest.mark.parametrize("args, message", [
    (["--components", "damper,brakes"], r"^error: unknown component 'brakes'; valid: all, load_state, tolerances, "),
    (["--components", "damper", "--variation", "none"], r"^error: --components: only with a --variation level other than none"),
])
def test_a_bad_component_is_one_line_and_exit_2(tmp_path, args, message):
    result = CliRunner().invoke(app, ["generate", "--group", "emergency", "--out", str(tmp_path / "ds"), *args])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and re.match(message, lines[0]), result.stderr
    assert not (tmp_path / "ds").exists()


@pytest.mark.slow
def test_mismatch_table_on_a_tiny_setting_and_none_is_the_bench_run_figure(tmp_path):
    scenario = BenchScenario("fishhook", "Fishhook", "emergency", "fishhook", False)
    tiny = dataclasses.replace(preset("smoke"), vehicles=("compact",), duration_s=2.0)
    config = MismatchConfig(scenario, tiny, tmp_path / "mm", tmp_path / "data", workers=1, components=("load_cell",))
    result = run_mismatch(config)
    assert [p["plant"] for p in result["plants"]] == ["none", "production", "worn", "none+load_cell"]
    for row in result["plants"]:
        assert set(row["rmse_N"]) == {"static", "sllm", "ekf"}
        for cell in row["rmse_N"].values():
            assert 0 < cell["low"] <= cell["value"] <= cell["high"]
    assert len({p["dataset"] for p in result["plants"]}) == 4
    (cost,) = result["costs"]
    by = {p["plant"]: p["rmse_N"]["sllm"]["value"] for p in result["plants"]}
    assert cost["increase_N"] == pytest.approx(by["none+load_cell"] - by["none"])
    assert cost["share_of_production"] == pytest.approx(cost["increase_N"] / (by["production"] - by["none"]))
    assert json.loads((tmp_path / "mm" / "mismatch.json").read_text()) == json.loads(json.dumps(result))
    md = (tmp_path / "mm" / "mismatch.md").read_text()
    assert "| none+load_cell |" in md and "need not add up" in md
    plain = dataclasses.replace(plant_config(config, plants()[0]), out=tmp_path / "plain")  # bench run --variation none
    run(plain)
    summary = json.loads((tmp_path / "plain" / "summary.json").read_text())
    assert overall_rmse(summary, "sllm") == result["plants"][0]["rmse_N"]["sllm"]


def test_bench_mismatch_refuses_too_few_seeds():
    result = CliRunner().invoke(bench_app, ["mismatch", "--seeds", "2"])
    assert result.exit_code == 2 and result.stderr.strip().startswith("error: --seeds must be at least 3")
