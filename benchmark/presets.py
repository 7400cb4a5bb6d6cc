"""Benchmark scenarios, presets (dataset size, seeds, training budgets) and the ablation variants.

A preset fixes everything a run depends on except the command-line selections; its dataset part
(:class:`DataSpec`) is hashed to name the cached dataset folder.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from benchmark.splits import SplitConfig


@dataclass(frozen=True)
class BenchScenario:
    """A column of the paper's table: a scenario group, or one scenario of it."""

    name: str
    title: str
    group: str
    scenario: str | None  # None: every scenario of the group
    fs: bool  # Formula Student manoeuvres: driven by the preset's fs_vehicles


SCENARIOS: dict[str, BenchScenario] = {s.name: s for s in (
    BenchScenario("normal", "Normal Driving", "normal", None, False),
    BenchScenario("emergency", "Emergency Driving", "emergency", None, False),
    BenchScenario("fs-figure8", "Figure-8", "fs", "skidpad_figure8", True),
    BenchScenario("fs-ellipse", "Asymmetric Ellipse", "fs", "fs_ellipse", True),
)}
ALL_SCENARIOS = "all"


@dataclass(frozen=True)
class DataSpec:
    """What :func:`datagen.generate.generate` is asked for; its hash keys the dataset cache."""

    group: str
    scenario: str | None
    vehicles: tuple[str, ...] | None  # None: every vehicle
    seeds: int
    duration_s: float | None
    variation: str = "production"  # suspension_sim.variation.LEVELS: the as-built instance each run drives
    components: tuple[str, ...] | None = None  # suspension_sim.variation.COMPONENTS that vary; None: all of the level's (not hashed)


@dataclass(frozen=True)
class Budget:
    """Training budget, passed to every estimator whose config has the field.

    The budget is ``max_epochs`` (with early stopping on validation after ``patience`` epochs without a better
    validation RMSE, the same for every learned estimator: most fits stop before the budget); ``max_minutes`` is
    only a wall-clock safety net per fit, generous enough that it never binds on a 2-core machine: a fit it stops
    is recorded as ``time_cap`` and the report warns about it. None leaves a field at each config's default.
    """

    max_epochs: int | None
    max_minutes: float | None
    patience: int | None = None

    def fields(self) -> dict[str, Any]:
        return {k: v for k, v in (("max_epochs", self.max_epochs), ("max_minutes", self.max_minutes), ("patience", self.patience))
                if v is not None}


@dataclass(frozen=True)
class Candidate:
    """One row of a results table: an estimator with config overrides, under a label."""

    label: str  # file names and the results table's estimator column
    estimator: str  # registry name
    title: str  # the table's row heading
    overrides: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    vehicles: tuple[str, ...] | None  # road-car scenarios (normal, emergency); None: all vehicles
    fs_vehicles: tuple[str, ...]  # Formula Student scenarios
    data_seeds: int  # runs per (vehicle, scenario)
    duration_s: float | None  # None: each scenario's own length
    seeds: int  # training seeds
    budget: Budget
    split: SplitConfig
    workers: int | None = None  # processes for the generation, the searches, the fits and the scoring; None: one per core
    overrides: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()  # estimator -> config fields, beyond the budget
    keep_spun: bool = True  # keep runs that spun out (manifest ``spun``) in the splits; counted in the summary either way
    variation: str = "production"  # the datasets' --variation level (suspension_sim.variation.LEVELS)
    search_trials: int = 0  # Optuna trials per learned estimator on validation (benchmark.search); 0: the configs' defaults
    search_budget: Budget | None = None  # training budget of one trial; None: ``budget``
    search_runs_per_stratum: int | None = None  # a trial trains on this many training runs per (vehicle, scenario); None: all
    components: tuple[str, ...] | None = None  # the datasets' variation components (DataSpec.components); None: all of the level's

    def overrides_for(self, estimator: str) -> dict[str, Any]:
        return dict(dict(self.overrides).get(estimator, ()))

    def data_spec(self, scenario: BenchScenario) -> DataSpec:
        vehicles = self.fs_vehicles if scenario.fs else self.vehicles
        return DataSpec(scenario.group, scenario.scenario, vehicles, self.data_seeds, self.duration_s, self.variation, self.components)


PRESETS: dict[str, Preset] = {p.name: p for p in (
    Preset("smoke", "tests and CI: every estimator on a tiny dataset with tiny budgets (minutes end to end)",
           vehicles=("compact", "sports_coupe"), fs_vehicles=("fs_car",), data_seeds=3, duration_s=5.0, seeds=2,
           budget=Budget(max_epochs=1, max_minutes=2.0), split=SplitConfig(seed=0, test_fraction=0.34, val_fraction=0.34),
           workers=1, search_trials=2),
    Preset("default", "the README quick start: one group, four vehicles, 9 runs per (vehicle, scenario) at each manoeuvre's own length "
           "split 3/3/3, epoch budgets with early stopping (patience 8 for every learned estimator), 6 search trials per learned estimator "
           "(6 epochs on one training run per (vehicle, scenario), scored on every validation run)",
           vehicles=("city_car", "compact", "midsize_sedan", "sports_coupe"), fs_vehicles=("fs_car",), data_seeds=9,
           duration_s=None, seeds=3, budget=Budget(max_epochs=60, max_minutes=10.0, patience=8),
           split=SplitConfig(seed=0, test_fraction=1 / 3, val_fraction=1 / 3),
           search_trials=6, search_budget=Budget(max_epochs=6, max_minutes=10.0, patience=8), search_runs_per_stratum=1),
    Preset("paper", "the paper's protocol: every vehicle, 5 training seeds, full budgets",
           vehicles=None, fs_vehicles=("fs_car",), data_seeds=10, duration_s=None, seeds=5,
           budget=Budget(max_epochs=200, max_minutes=30.0, patience=12), split=SplitConfig(seed=0, test_fraction=0.2, val_fraction=0.1),
           search_trials=20, search_budget=Budget(max_epochs=50, max_minutes=10.0, patience=12)),
)}

TITLES = {"static": "Static load", "sllm": "SLLM", "ekf": "EKF", "lstm": "LSTM", "bpinn": "B-PINN",
          "apinn": "A-PINN", "pinn": "PINN", "dbpnet": "DBPnet", "sllm-residual": "SLLM + residual NN", "dbpnet-cal": "DBPnet-Cal"}

ABLATION = (
    Candidate("dbpnet-no-physics-loss", "dbpnet", "w/o Physics Loss", (("physics_loss", False),)),
    Candidate("dbpnet-no-bayesian", "dbpnet", "w/o Bayesian", (("bayesian", False),)),
    Candidate("dbpnet-no-dpc", "dbpnet", "w/o DPC", (("dpc", False),)),
    Candidate("dbpnet", "dbpnet", "Full Model"),
    Candidate("sllm-residual", "sllm-residual", "SLLM + residual NN (grey-box reference)"),
)


def candidates(names: list[str]) -> tuple[Candidate, ...]:
    """One plain candidate per registry name."""
    return tuple(Candidate(n, n, TITLES.get(n, n)) for n in names)


def one_of(kind: str, name: str, valid: list[str]) -> str:
    """``name`` if it is one of ``valid``; else ValueError with one line listing them."""
    if name not in valid:
        raise ValueError(f"unknown {kind} '{name}'; valid: {', '.join(valid)}")
    return name


def preset(name: str) -> Preset:
    return PRESETS[one_of("preset", name, list(PRESETS))]


def scenarios(name: str) -> tuple[BenchScenario, ...]:
    """The benchmark scenarios of a ``--scenario`` value (a name or ``all``)."""
    one_of("scenario", name, [*SCENARIOS, ALL_SCENARIOS])
    return tuple(SCENARIOS.values()) if name == ALL_SCENARIOS else (SCENARIOS[name],)
