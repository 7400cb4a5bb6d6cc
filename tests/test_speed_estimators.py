"""``bench perf``'s inference timing: the figures it reports and its warm-up (no speed asserted here)."""

from __future__ import annotations

import pytest

import estimators
from benchmark.speed_estimators import LATENCY_WARMUP_ROWS, measure_inference


def test_latency_is_timed_after_the_warm_up_rows_with_median_and_p99(small_frames):
    train, val = small_frames
    est = estimators.create("static").fit(train, val)
    result = measure_inference(est, val, max_rows=200, repeats=1, latency_rows=40)
    assert result["latency_samples"] == 40 and result["inference_samples"] == 200
    for key in ("latency_s", "latency_cpu_s"):
        assert 0.0 < result[key] <= result[key.replace("_s", "_p99_s")]
    with pytest.raises(ValueError, match=f"at least {LATENCY_WARMUP_ROWS + 1} rows"):
        measure_inference(est, val.iloc[:LATENCY_WARMUP_ROWS])
