"""Train/validation/test splits by whole runs (never by time inside a run).

* ``runs``: whole runs, stratified by (vehicle, scenario): every stratum has runs in train,
  validation and test (a stratum with fewer than 3 runs is an error). Inside a stratum the runs
  are ordered by one permutation of all the seeds, shared by every stratum, and the first
  ``round(test_fraction n)`` (at least 1) go to test, the next ``round(val_fraction n)`` (at
  least 1; none when ``val_fraction`` is 0, and then 2 runs suffice) to validation, the rest to
  training. A seed fixes the road realisation and the
  scenario's random parameters, so on a full grid (every stratum has every seed) this holds out
  whole seeds: the validation and test runs drive roads no training run has seen.
* ``unseen-vehicle``: held-out vehicles. Every run of a test vehicle is in the test split, every
  run of a validation vehicle in validation, and neither appears in training: selection, early
  stopping and calibration see a car no fit has seen, as the test does (validation and test are
  exchangeable by vehicle). ``round(val_fraction n)`` (at least 1) of the vehicles left after the
  test vehicles validate, as long as one is left to train on; with fewer than 3 vehicles
  validation takes the training vehicles' runs with the validation seeds instead.

Cross-vehicle folds (:func:`vehicle_folds`, ``unseen-vehicle`` with validation vehicles): the
validation role rotates over the vehicles that are not tested. Each fold validates on another group
of them (as many as the split's validation vehicles) and trains on the rest, so every non-test
vehicle is once scored by a fit that never saw it; the split itself is the first fold. The
benchmark calibrates on the pooled scores of every fold (``+xv-conformal``).

Membership is a pure function of the run list and :class:`SplitConfig` (its ``seed`` draws the
held-out seeds and vehicles).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

SPLITS = ("runs", "unseen-vehicle")
PARTS = ("train", "val", "test")


class SplitError(ValueError):
    """The runs cannot be split as asked; the message is one line."""


@dataclass(frozen=True)
class SplitConfig:
    """How much to hold out: fractions of the seeds (and vehicles), at least one each where possible."""

    seed: int = 0
    test_fraction: float = 0.2
    val_fraction: float = 0.2
    test_vehicles: tuple[str, ...] = ()  # unseen-vehicle: these, else drawn with test_fraction
    val_vehicles: tuple[str, ...] = ()  # unseen-vehicle: these, else drawn with val_fraction


@dataclass(frozen=True)
class Split:
    """Run ids per part, each sorted."""

    kind: str
    train: tuple[str, ...]
    val: tuple[str, ...]
    test: tuple[str, ...]
    val_seeds: tuple[int, ...]
    test_seeds: tuple[int, ...]
    test_vehicles: tuple[str, ...]
    val_vehicles: tuple[str, ...] = ()

    def part(self, name: str) -> tuple[str, ...]:
        return {"train": self.train, "val": self.val, "test": self.test}[name]

    def to_dict(self) -> dict[str, Any]:
        """The record (``splits.json``, and hashed into every pair's fingerprint); ``val_vehicles`` only where validation holds out vehicles."""
        return {"kind": self.kind, "val_seeds": list(self.val_seeds), "test_seeds": list(self.test_seeds),
                "test_vehicles": list(self.test_vehicles), **({"val_vehicles": list(self.val_vehicles)} if self.val_vehicles else {}),
                **{p: list(self.part(p)) for p in PARTS}}


@dataclass(frozen=True)
class Fold:
    """One rotation of the validation role (module docstring): its validation vehicles, training and validation run ids."""

    val_vehicles: tuple[str, ...]
    train: tuple[str, ...]
    val: tuple[str, ...]

    @property
    def name(self) -> str:
        return "+".join(self.val_vehicles)

    def to_dict(self) -> dict[str, Any]:
        return {"val_vehicles": list(self.val_vehicles), "train": list(self.train), "val": list(self.val)}


def vehicle_folds(runs: pd.DataFrame, split: Split) -> tuple[Fold, ...]:
    """The folds of ``split`` besides itself (module docstring), for the runs it was made from; () where validation
    does not hold out vehicles or a fold would leave no vehicle to train on."""
    if split.kind != "unseen-vehicle" or not split.val_vehicles:
        return ()
    ids = runs["run_id"].astype(str).to_numpy()
    vehicle = runs["vehicle"].astype(str).to_numpy()
    kept = set(split.train) | set(split.val)
    pool = sorted({v for i, v in zip(ids, vehicle) if i in kept})
    rest = [v for v in pool if v not in split.val_vehicles]
    k = len(split.val_vehicles)
    groups = [tuple(rest[i:i + k]) for i in range(0, len(rest), k)]
    if any(len(group) >= len(pool) for group in groups):
        return ()
    return tuple(Fold(group, tuple(sorted(i for i, v in zip(ids, vehicle) if i in kept and v not in group)),
                      tuple(sorted(i for i, v in zip(ids, vehicle) if i in kept and v in group))) for group in groups)


def check_kind(kind: str) -> str:
    if kind not in SPLITS:
        raise SplitError(f"unknown split '{kind}'; valid: {', '.join(SPLITS)}")
    return kind


def make_split(runs: pd.DataFrame, kind: str, config: SplitConfig) -> Split:
    """Split ``runs`` (one row per run with columns run_id, vehicle, seed) into train/val/test."""
    check_kind(kind)
    rng = np.random.default_rng(config.seed)
    seeds = sorted(int(s) for s in runs["seed"].unique())
    vehicles = sorted(str(v) for v in runs["vehicle"].unique())
    if kind == "runs":
        part = _stratified(runs, config, rng)
        test_seeds = tuple(sorted({int(k) for k in runs["seed"][part == "test"]}))
        val_seeds = tuple(sorted({int(k) for k in runs["seed"][part == "val"]}))
        test_vehicles: tuple[str, ...] = ()
        val_vehicles: tuple[str, ...] = ()
    else:
        if len(vehicles) < 2:
            raise SplitError(f"split 'unseen-vehicle' needs at least 2 vehicles; the dataset has {vehicles}")
        test_vehicles = _test_vehicles(vehicles, config, rng)
        val_vehicles = _val_vehicles(len(vehicles), [v for v in vehicles if v not in test_vehicles], config, rng)
        test_seeds = ()
        vehicle = runs["vehicle"].astype(str)
        if val_vehicles or config.val_fraction <= 0:
            val_seeds: tuple[int, ...] = ()
            is_val = vehicle.isin(val_vehicles)
        else:
            val_seeds = _held_out(seeds, config, rng)[1] if len(seeds) >= 2 else ()
            is_val = runs["seed"].isin(val_seeds)
        part = np.where(vehicle.isin(test_vehicles), "test", np.where(is_val, "val", "train"))
    ids = runs["run_id"].astype(str).to_numpy()
    members = {p: tuple(sorted(ids[part == p])) for p in PARTS}
    if not members["train"] or not members["test"]:
        raise SplitError(f"split '{kind}' left the train or test part empty ({len(ids)} runs)")
    return Split(kind, members["train"], members["val"], members["test"], tuple(val_seeds), tuple(test_seeds), test_vehicles,
                 val_vehicles)


def _stratified(runs: pd.DataFrame, config: SplitConfig, rng: np.random.Generator) -> np.ndarray:
    """The part of every run of the ``runs`` split (module docstring)."""
    seeds = sorted(int(k) for k in runs["seed"].unique())
    rank = {seed: i for i, seed in enumerate(seeds[i] for i in rng.permutation(len(seeds)))}
    part = np.full(len(runs), "train", dtype=object)
    scenario = runs["scenario"] if "scenario" in runs.columns else pd.Series("", index=runs.index)
    parts = PARTS if config.val_fraction > 0 else ("train", "test")
    for (vehicle, name), rows in runs.groupby([runs["vehicle"].astype(str), scenario.astype(str)], sort=True).indices.items():
        n = len(rows)
        if n < len(parts):
            raise SplitError(f"split 'runs': stratum (vehicle {vehicle}, scenario {name}) has {n} run(s), fewer than the "
                             f"{len(parts)} parts ({', '.join(parts)}); generate more seeds")
        n_test = min(n - len(parts) + 1, max(1, round(config.test_fraction * n)))
        n_val = min(n - 1 - n_test, max(1, round(config.val_fraction * n))) if config.val_fraction > 0 else 0
        order = rows[np.argsort([rank[int(k)] for k in runs["seed"].to_numpy()[rows]], kind="stable")]
        part[order[:n_test]] = "test"
        part[order[n_test:n_test + n_val]] = "val"
    return part.astype(str)


def _held_out(seeds: Sequence[int], config: SplitConfig, rng: np.random.Generator) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(test seeds, validation seeds): at least one test seed, one validation seed when 3 or more."""
    n = len(seeds)
    n_test = min(n - 1, max(1, round(config.test_fraction * n)))
    n_val = min(n - 1 - n_test, max(1, round(config.val_fraction * n))) if n >= 3 else 0
    order = [seeds[i] for i in rng.permutation(n)]
    return tuple(sorted(order[:n_test])), tuple(sorted(order[n_test:n_test + n_val]))


def _test_vehicles(vehicles: Sequence[str], config: SplitConfig, rng: np.random.Generator) -> tuple[str, ...]:
    return _held_out_vehicles(config.test_vehicles, vehicles, config.test_fraction, len(vehicles), rng,
                              "test vehicle '{}' is not in the dataset", "the test vehicles")


def _val_vehicles(n: int, rest: Sequence[str], config: SplitConfig, rng: np.random.Generator) -> tuple[str, ...]:
    """The validation vehicles among the ``rest`` left after the test vehicles, of ``n`` (module docstring); () to validate by seed."""
    if not config.val_vehicles and (config.val_fraction <= 0 or len(rest) < 2):
        return ()
    return _held_out_vehicles(config.val_vehicles, rest, config.val_fraction, n, rng,
                              "validation vehicle '{}' is not a training vehicle of the dataset", "the test and validation vehicles")


def _held_out_vehicles(named: Sequence[str], pool: Sequence[str], fraction: float, n: int, rng: np.random.Generator,
                       not_in_pool: str, held: str) -> tuple[str, ...]:
    """``named`` (each in ``pool``), else ``round(fraction n)`` of ``pool`` (at least 1) drawn by ``rng``; one is always left to train on."""
    if named:
        missing = [v for v in named if v not in pool]
        if missing:
            raise SplitError(f"{not_in_pool.format(missing[0])}; valid: {', '.join(pool)}")
        if len(set(named)) >= len(pool):
            raise SplitError(f"split 'unseen-vehicle': {held} leave none for training")
        return tuple(sorted(named))
    k = min(len(pool) - 1, max(1, round(fraction * n)))
    return tuple(sorted(pool[i] for i in rng.permutation(len(pool))[:k]))
