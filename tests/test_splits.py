"""benchmark.splits: whole runs only, no run shared, no test vehicle in training."""

from __future__ import annotations

import itertools

import pandas as pd
import pytest

from benchmark.splits import SPLITS, SplitConfig, SplitError, check_kind, make_split, vehicle_folds


def _runs(vehicles: list[str], scenarios: list[str], seeds: int) -> pd.DataFrame:
    rows = [{"run_id": f"g/{s}/{v}/{k}", "vehicle": v, "scenario": s, "seed": k}
            for v, s, k in itertools.product(vehicles, scenarios, range(seeds))]
    return pd.DataFrame(rows)


RUNS = _runs(["city_car", "compact", "pickup", "minivan"], ["a", "b"], 5)


@pytest.mark.parametrize("kind", SPLITS)
def test_parts_are_disjoint_and_cover_the_runs(kind: str) -> None:
    split = make_split(RUNS, kind, SplitConfig(seed=3))
    parts = [set(split.train), set(split.val), set(split.test)]
    assert all(not (a & b) for a, b in itertools.combinations(parts, 2))
    assert set.union(*parts) == set(RUNS.run_id)
    assert split.train and split.test


def test_runs_split_is_stratified_by_vehicle_and_scenario() -> None:
    """Every (vehicle, scenario) has runs in every part, in the fractions asked; ragged strata too."""
    runs = pd.concat([_runs(["city_car", "compact"], ["a", "b"], 9), _runs(["pickup"], ["a"], 4)], ignore_index=True)
    runs = runs[~((runs.vehicle == "compact") & (runs.scenario == "b") & runs.seed.isin([0, 1, 2, 3]))]  # 5 of its 9 seeds
    split = make_split(runs, "runs", SplitConfig(seed=2, test_fraction=1 / 3, val_fraction=1 / 3))
    part = {r: p for p in ("train", "val", "test") for r in split.part(p)}
    assert set(part) == set(runs.run_id) and len(part) == len(runs)
    for (vehicle, scenario), g in runs.groupby(["vehicle", "scenario"]):
        counts = pd.Series([part[r] for r in g.run_id]).value_counts()
        assert set(counts.index) == {"train", "val", "test"}, (vehicle, scenario)
        if len(g) == 9:
            assert counts.to_dict() == {"train": 3, "val": 3, "test": 3}
    full = runs[runs.vehicle != "pickup"]
    full = full[~((full.vehicle == "compact") & (full.scenario == "b"))]
    by_id = full.set_index("run_id")
    for p in ("val", "test"):  # on the full grid whole seeds are held out: one road per seed, never in training
        held = {int(by_id.loc[r, "seed"]) for r in split.part(p) if r in by_id.index}
        assert not held & {int(by_id.loc[r, "seed"]) for r in split.train if r in by_id.index}
    assert make_split(runs, "runs", SplitConfig(seed=2, test_fraction=1 / 3, val_fraction=1 / 3)) == split


def test_runs_split_holds_out_seeds_of_the_same_vehicles() -> None:
    split = make_split(RUNS, "runs", SplitConfig(seed=0, test_fraction=0.2, val_fraction=0.2))
    by_id = RUNS.set_index("run_id")
    train_seeds = set(by_id.loc[list(split.train), "seed"])
    assert set(by_id.loc[list(split.test), "seed"]) == set(split.test_seeds)
    assert not train_seeds & set(split.test_seeds) and not train_seeds & set(split.val_seeds)
    assert len(split.test_seeds) == 1 and len(split.val_seeds) == 1
    assert set(by_id.loc[list(split.test), "vehicle"]) == set(by_id.loc[list(split.train), "vehicle"])


def test_unseen_vehicle_split_shares_no_vehicle() -> None:
    split = make_split(RUNS, "unseen-vehicle", SplitConfig(seed=1, test_fraction=0.25))
    by_id = RUNS.set_index("run_id")
    test_vehicles = set(by_id.loc[list(split.test), "vehicle"])
    assert test_vehicles == set(split.test_vehicles) and len(test_vehicles) == 1
    assert not test_vehicles & set(by_id.loc[list(split.train) + list(split.val), "vehicle"])
    assert len(split.test) == 2 * 5  # every run of the test vehicle


def test_unseen_vehicle_split_validates_on_a_vehicle_no_fit_has_seen() -> None:
    """Validation and test are exchangeable by vehicle: each holds whole vehicles, training has neither."""
    split = make_split(RUNS, "unseen-vehicle", SplitConfig(seed=1, test_fraction=0.25, val_fraction=0.25))
    by_id = RUNS.set_index("run_id")
    vehicles = {p: set(by_id.loc[list(split.part(p)), "vehicle"]) for p in ("train", "val", "test")}
    assert vehicles["val"] == set(split.val_vehicles) and len(vehicles["val"]) == 1
    assert not vehicles["val"] & vehicles["test"] and not vehicles["train"] & (vehicles["val"] | vehicles["test"])
    assert len(split.val) == 2 * 5 and len(split.train) == 2 * 2 * 5 and split.val_seeds == ()
    named = make_split(RUNS, "unseen-vehicle", SplitConfig(test_vehicles=("pickup",), val_vehicles=("city_car",)))
    assert named.val_vehicles == ("city_car",) and named.test_vehicles == ("pickup",)
    assert make_split(RUNS, "unseen-vehicle", SplitConfig(seed=1, val_fraction=0.0)).val == ()
    with pytest.raises(SplitError, match="validation vehicle 'pickup' is not a training vehicle"):
        make_split(RUNS, "unseen-vehicle", SplitConfig(test_vehicles=("pickup",), val_vehicles=("pickup",)))
    with pytest.raises(SplitError, match="leave none for training"):
        make_split(RUNS, "unseen-vehicle", SplitConfig(test_vehicles=("pickup",), val_vehicles=("city_car", "compact", "minivan")))


def test_unseen_vehicle_split_of_two_vehicles_validates_by_seed() -> None:
    """Two vehicles leave none to validate on: the training vehicle's validation seeds validate instead."""
    runs = _runs(["city_car", "compact"], ["a"], 6)
    split = make_split(runs, "unseen-vehicle", SplitConfig(seed=0, test_fraction=0.5, val_fraction=1 / 3))
    by_id = runs.set_index("run_id")
    assert split.val_vehicles == () and len(split.val_seeds) == 2 and len(split.test) == 6
    assert set(by_id.loc[list(split.val), "vehicle"]) == set(by_id.loc[list(split.train), "vehicle"])
    assert set(by_id.loc[list(split.val), "seed"]) == set(split.val_seeds)


def test_cross_vehicle_folds_hold_out_every_other_non_test_vehicle_once() -> None:
    runs = _runs(["city_car", "compact", "pickup", "minivan", "sedan"], ["a", "b"], 3)
    split = make_split(runs, "unseen-vehicle", SplitConfig(test_vehicles=("pickup",), val_vehicles=("compact",)))
    folds = vehicle_folds(runs, split)
    assert [f.val_vehicles for f in folds] == [("city_car",), ("minivan",), ("sedan",)]
    by_id = runs.set_index("run_id")
    for fold in folds:
        assert set(by_id.loc[list(fold.val), "vehicle"]) == set(fold.val_vehicles) and len(fold.val) == 6
        assert set(by_id.loc[list(fold.train), "vehicle"]) == {"city_car", "compact", "minivan", "sedan"} - set(fold.val_vehicles)
        assert set(fold.train) | set(fold.val) == set(split.train) | set(split.val)  # never a test run
    two = make_split(runs, "unseen-vehicle", SplitConfig(test_vehicles=("pickup",), val_vehicles=("compact", "sedan")))
    assert [f.val_vehicles for f in vehicle_folds(runs, two)] == [("city_car", "minivan")]
    assert vehicle_folds(runs, make_split(runs, "runs", SplitConfig())) == ()  # validation by seed: nothing to rotate
    assert vehicle_folds(_runs(["a", "b"], ["x"], 6), make_split(_runs(["a", "b"], ["x"], 6), "unseen-vehicle", SplitConfig())) == ()


def test_named_test_vehicles_and_reproducibility() -> None:
    config = SplitConfig(seed=7, test_vehicles=("pickup",))
    a, b = make_split(RUNS, "unseen-vehicle", config), make_split(RUNS, "unseen-vehicle", config)
    assert a == b and a.test_vehicles == ("pickup",)
    with pytest.raises(SplitError, match="valid: city_car, compact, minivan, pickup"):
        make_split(RUNS, "unseen-vehicle", SplitConfig(test_vehicles=("bus",)))


def test_impossible_splits_fail_with_one_line() -> None:
    with pytest.raises(SplitError, match="at least 2 vehicles"):
        make_split(_runs(["fs_car"], ["a"], 3), "unseen-vehicle", SplitConfig())
    with pytest.raises(SplitError, match=r"^split 'runs': stratum \(vehicle b, scenario x\) has 2 run\(s\), fewer than the 3 parts"):
        make_split(pd.concat([_runs(["a"], ["x"], 3), _runs(["b"], ["x"], 2)]), "runs", SplitConfig())
    no_val = make_split(_runs(["a", "b"], ["x"], 2), "runs", SplitConfig(val_fraction=0.0))
    assert len(no_val.train) == len(no_val.test) == 2 and not no_val.val
    with pytest.raises(SplitError, match="valid: runs, unseen-vehicle"):
        check_kind("by-time")
