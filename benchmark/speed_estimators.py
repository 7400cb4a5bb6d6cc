"""Inference speed of a fitted estimator: microseconds per sample in batches, and single-sample latency.

* Batched: ``predict`` on up to ``max_rows`` rows of the frames (pandas to numpy included), best
  of ``repeats`` after one warm-up, on ``threads`` intra-op threads (default one core, the
  paper-style target). Wall time and the process CPU time of the same call are both reported:
  on a shared machine the wall time includes waiting for a core, the CPU time does not.
* Latency: one new sample at a time through :func:`estimators.online.online` (the estimator's own
  online server where it has one, e.g. DBPnet keeps x_{t-1} itself), the rows given as dicts as a
  data logger would hand them over; after ``LATENCY_WARMUP_ROWS`` untimed rows (compiled kernels
  loaded, first-call allocations), the median and the 99th percentile over the next ``latency_rows``
  rows of the run(s), of the wall time and of the thread's CPU time (``time.thread_time``: on a
  shared machine the wall time's tail is mostly waiting for a core, the CPU time's is the server's
  own). Issue 17's target: every estimator's CPU p99 <= 1 ms.

``bench perf`` calls :func:`measure_inference`; training time and memory are measured there.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pandas as pd

from estimators.base import Estimator
from estimators.online import online
from estimators.training import torch_threads

LATENCY_WARMUP_ROWS = 10


def measure_inference(estimator: Estimator, frames: pd.DataFrame, threads: int = 1, max_rows: int = 20000,
                      repeats: int = 3, latency_rows: int = 2000) -> dict[str, Any]:
    """Batched us/sample (wall and CPU) and single-sample latency (s) of a fitted estimator on ``frames``."""
    if len(frames) < LATENCY_WARMUP_ROWS + 1:
        raise ValueError(f"measure_inference: need at least {LATENCY_WARMUP_ROWS + 1} rows, got {len(frames)}")
    rows = frames.iloc[:max_rows]
    with torch_threads(threads):
        estimator.predict(rows.iloc[:256])  # warm-up: lazy initialisation, allocator, caches
        best_wall, best_cpu = np.inf, np.inf
        for _ in range(repeats):
            c0, t0 = time.process_time(), time.perf_counter()
            estimator.predict(rows)
            best_wall = min(best_wall, time.perf_counter() - t0)
            best_cpu = min(best_cpu, time.process_time() - c0)
        server = online(estimator)
        records = frames.iloc[:LATENCY_WARMUP_ROWS + latency_rows].to_dict("records")
        for record in records[:LATENCY_WARMUP_ROWS]:
            server.update(record)
        latencies, cpu = [], []
        for record in records[LATENCY_WARMUP_ROWS:]:
            c0, t0 = time.thread_time(), time.perf_counter()
            server.update(record)
            latencies.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
    n = len(rows)
    return {"inference_us_per_sample": 1e6 * best_wall / n, "inference_cpu_us_per_sample": 1e6 * best_cpu / n,
            "inference_samples": n, "inference_threads": threads, "latency_s": float(np.median(latencies)),
            "latency_p99_s": float(np.percentile(latencies, 99)), "latency_cpu_s": float(np.median(cpu)),
            "latency_cpu_p99_s": float(np.percentile(cpu, 99)), "latency_samples": len(latencies)}
