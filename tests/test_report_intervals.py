"""Report cells with bootstrap intervals from the pairs' per-run sums: a tie is not bold, a clear winner is;
the per-manoeuvre table; the JSON round trip through summary.json."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from benchmark import intervals as iv
from benchmark import report
from benchmark import results as res

MANOEUVRES = ("double_lane_change", "fishhook")
RUN_IDS = [f"emergency/{m}/{v}/{k}" for m in MANOEUVRES for v in ("compact", "city_car") for k in range(8)]


def _layout(tmp_path, scales: dict[str, float], seeds=(0, 1, 2)) -> tuple[res.Layout, report.Context, pd.DataFrame]:
    """Pairs whose errors are N(0, (scale x run difficulty)^2), 100 samples per run; the tidy rows to match."""
    rng = np.random.default_rng(5)
    layout = res.Layout(tmp_path)
    (tmp_path / "pairs").mkdir(parents=True)
    difficulty = rng.uniform(50.0, 300.0, len(RUN_IDS))
    run_of_sample = np.repeat(np.array(RUN_IDS), 100)
    rows = []
    for label, scale in scales.items():
        for seed in seeds:
            errors = rng.standard_normal((len(run_of_sample), 4)) * (scale * np.repeat(difficulty, 100))[:, None]
            pr = iv.PairRuns.from_errors(errors, run_of_sample)
            np.savez(layout.pair(label, seed, ".npz"), run_ids=pr.run_ids, run_sse=pr.sse, run_samples=pr.samples, run_max_abs=pr.max_abs)
            for metric, value in (("rmse", np.sqrt(np.mean(errors**2))), ("max_error", np.abs(errors).max())):
                rows.append({"estimator": label, "scenario": "emergency", "split": "runs", "vehicle": res.ALL, "seed": seed,
                             "wheel": res.ALL, "metric": metric, "value": value})
    return layout, report.Context({k: k.upper() for k in scales}, {"emergency": "Emergency Driving"}), res.frame(rows)


def test_a_tie_is_not_bold_and_a_clear_winner_is(tmp_path) -> None:
    layout, ctx, rows = _layout(tmp_path / "tie", {"a": 1.0, "b": 1.0, "c": 1.5})
    summary = report.interval_summary(layout, ctx, "emergency", (0, 1, 2), resamples=1000)
    summary = json.loads(json.dumps(summary, allow_nan=False))  # as summary.json holds it
    ivals = report.interval_index([{"intervals": summary}])
    main = report.tables(rows, ctx, ivals)[0]
    cells = {name: c for name, c in main.rows}
    assert all(c[0].mark == "" for c in cells.values())  # a and b: the paired interval includes zero
    means = rows[rows.metric == "rmse"].groupby("estimator").value.mean()
    for label, name in ctx.titles.items():
        value, interval = cells[name][0].text.split(" ", 1)
        lo, hi = (float(x) for x in interval.strip("[]").split(", "))
        assert value == f"{means[label]:.1f}" and lo < means[label] < hi
    tie = next(c for c in summary["comparisons"] if c["metric"] == "rmse" and c["vehicle"] == c["wheel"] == c["manoeuvre"] == res.ALL)
    assert {tie["best"], tie["runner_up"]} == {"a", "b"} and not tie["significant"]
    assert "**" not in report.to_markdown(main).split("\n", 4)[4].split("|")[2]

    layout, ctx, rows = _layout(tmp_path / "win", {"a": 1.0, "b": 1.15, "c": 1.5})
    ivals = report.interval_index([{"intervals": report.interval_summary(layout, ctx, "emergency", (0, 1, 2), resamples=1000)}])
    main, *rest = report.tables(rows, ctx, ivals)
    assert [c[0].mark for _, c in main.rows] == ["best", "", ""]
    per_manoeuvre = next(t for t in rest if t.title.startswith("RMSE per manoeuvre"))
    assert per_manoeuvre.headers == MANOEUVRES and len(per_manoeuvre.rows) == 3
    assert report.tables(rows, ctx)[0].rows[0][1][0].mark == "best"  # without intervals: the old mean +- std marks
