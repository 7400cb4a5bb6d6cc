"""What each plant-model mismatch costs the physics baselines (``bench mismatch``).

The estimators' model is the ideal plant (``--variation none``, :func:`suspension_sim.variation.ideal_plant`). A
*plant* here is the car the data are generated with: ``none``, ``production``, ``worn``, and ``none`` plus one
component of :data:`suspension_sim.variation.COMPONENTS` at its production draws (``variation="production",
components=(c,)``). Each plant's dataset is generated (cached, :func:`benchmark.data.ensure_dataset`) and the
estimators are scored on it by the ``bench run`` machinery (:func:`benchmark.run.run`: the same split, fits on
train/val, test RMSE over every wheel and the bootstrap 95 % interval over test runs x training seeds of
:mod:`benchmark.intervals`), so a plant's figure is the one ``bench run --variation LEVEL`` reports on that data.

The cost of a component is the SLLM's RMSE with it switched on alone minus its RMSE at ``none``; its share is that
over the production-minus-none increase. The shares need not add up to 1: the mismatches interact (one can mask or
amplify another), and every component alone is scored on its own draws.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark import presets
from benchmark.data import DEFAULT_CACHE
from benchmark.presets import BenchScenario, Preset
from benchmark.run import Display, PlainDisplay, RunConfig, run
from suspension_sim import fileio
from suspension_sim.variation import COMPONENTS

ESTIMATORS = ("static", "sllm", "ekf")
REFERENCE = "sllm"  # whose error the components' costs are of
MISMATCH_FORMAT = 1


@dataclass(frozen=True)
class Plant:
    """The car a dataset drives: a variation level, optionally with only some components varying."""

    name: str
    variation: str
    components: tuple[str, ...] | None = None


def plants(components: Sequence[str] = COMPONENTS) -> tuple[Plant, ...]:
    """``none``, ``production``, ``worn``, then ``none`` + each component alone (its production draws)."""
    return (Plant("none", "none"), Plant("production", "production"), Plant("worn", "worn"),
            *(Plant(f"none+{c}", "production", (c,)) for c in components))


@dataclass(frozen=True)
class MismatchConfig:
    scenario: BenchScenario
    preset: Preset  # its data_seeds and vehicles size every plant's dataset
    out: Path
    cache: Path = DEFAULT_CACHE
    workers: int | None = None  # generation runs at a time (None: the preset's)
    components: tuple[str, ...] = COMPONENTS  # the one-at-a-time plants
    estimators: tuple[str, ...] = ESTIMATORS
    seeds: tuple[int, ...] = (0,)  # training seeds (the physics baselines do not depend on them)


def plant_config(config: MismatchConfig, plant: Plant) -> RunConfig:
    """The ``bench run`` of one plant: its own output folder under ``<out>/plants/``."""
    preset = dataclasses.replace(config.preset, variation=plant.variation, components=plant.components)
    return RunConfig("run", (config.scenario,), preset, presets.candidates(list(config.estimators)), config.seeds, "runs",
                     config.out / "plants" / plant.name, config.cache, workers=config.workers)


def overall_rmse(summary: dict[str, Any], estimator: str) -> dict[str, float]:
    """The estimator's RMSE over every test sample and wheel with its interval (``summary.json`` ``intervals``)."""
    for cell in (summary.get("intervals") or {}).get("cells", []):
        if (cell["estimator"], cell["metric"], cell["vehicle"], cell["wheel"], cell["manoeuvre"]) == (estimator, "rmse", "all", "all", "all"):
            return {k: float(cell[k]) for k in ("value", "low", "high")}
    raise KeyError(f"summary.json: no overall rmse interval of {estimator!r}")


def run_mismatch(config: MismatchConfig, display: Display | None = None) -> dict[str, Any]:
    """Score every plant and write ``mismatch.json`` and ``mismatch.md`` under ``config.out``; returns the JSON."""
    display = display or PlainDisplay()
    rows = []
    for plant in plants(config.components):
        display.log(f"[mismatch] plant {plant.name}")
        rc = plant_config(config, plant)
        run(rc, display)
        summary = json.loads((rc.out / "summary.json").read_text())
        rows.append({"plant": plant.name, "variation": plant.variation, "components": plant.components,
                     "dataset": summary["dataset"]["config_hash"], "test_runs": summary["split_counts"]["test"],
                     "rmse_N": {e: overall_rmse(summary, e) for e in config.estimators}})
    result = {"format": MISMATCH_FORMAT, "scenario": config.scenario.name, "preset": config.preset.name,
              "vehicles": config.preset.vehicles, "data_seeds": config.preset.data_seeds, "training_seeds": list(config.seeds),
              "interval": "95 % bootstrap over test runs x training seeds (benchmark.intervals)",
              "plants": rows, "costs": costs(rows)}
    fileio.atomic_write_text(config.out / "mismatch.json", json.dumps(result, indent=1) + "\n")
    fileio.atomic_write_text(config.out / "mismatch.md", markdown(result))
    return result


def costs(rows: list[dict[str, Any]], reference: str = REFERENCE) -> list[dict[str, Any]]:
    """Per one-component plant: the reference's RMSE increase over ``none`` and its share of production's increase."""
    by = {r["plant"]: r["rmse_N"][reference]["value"] for r in rows}
    total = by["production"] - by["none"]
    return [{"component": r["components"][0], "plant": r["plant"], "increase_N": by[r["plant"]] - by["none"],
             "share_of_production": (by[r["plant"]] - by["none"]) / total if total != 0 else math.nan}
            for r in rows if r["components"] is not None]


def markdown(result: dict[str, Any]) -> str:
    """The two tables: RMSE [95 % interval] per plant and estimator; the SLLM's increase per component."""
    estimators = list(result["plants"][0]["rmse_N"])
    titles = [presets.TITLES.get(e, e) for e in estimators]
    lines = [f"RMSE of the wheel load (N) [95 % interval], scenario {result['scenario']}, preset {result['preset']} "
             f"({result['data_seeds']} runs per vehicle and manoeuvre; training seeds {result['training_seeds']}).\n",
             "| plant | test runs | " + " | ".join(titles) + " |", "|---|---:|" + "---:|" * len(titles)]
    for r in result["plants"]:
        cells = [f"{c['value']:.0f} [{c['low']:.0f}, {c['high']:.0f}]" for c in (r["rmse_N"][e] for e in estimators)]
        lines.append(f"| {r['plant']} | {r['test_runs']} | " + " | ".join(cells) + " |")
    lines += ["", f"{presets.TITLES.get(REFERENCE, REFERENCE)} RMSE increase over `none` with one mismatch switched on alone "
              "(share of the production-minus-none increase; the shares need not add up to 100 %: the mismatches interact).\n",
              "| component | increase (N) | share of production |", "|---|---:|---:|"]
    for c in result["costs"]:
        share = "n/a" if math.isnan(c["share_of_production"]) else f"{100 * c['share_of_production']:.0f} %"
        lines.append(f"| {c['component']} | {c['increase_N']:+.0f} | {share} |")
    return "\n".join(lines) + "\n"
