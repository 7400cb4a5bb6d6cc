"""``bench perf``: the paper's running-time table and more, measured side by side in one process.

Per estimator (trained on the preset's ``emergency`` training split, under the preset's budget):

* training wall time, with the epochs trained and the stop reason (:class:`estimators.base.FitRecord`);
* training memory: the peak resident set size during ``fit`` above the one before it
  (``/proc/self/statm`` sampled every 5 ms by a thread, so torch's allocations count, which
  tracemalloc does not see, and the fit runs at full speed, which it does not under tracemalloc).
  Memory an earlier fit freed but the allocator kept is reused without growing the RSS, so a later
  estimator can show less than it would alone; the process's ``resource.getrusage`` high-water
  mark is reported once;
* inference: microseconds per sample in batches (wall and CPU) and single-sample latency
  (:mod:`benchmark.speed_estimators`).

Then the simulator (full vehicle vs bare ``mj_step``, real-time factor:
:func:`suspension_sim.perf.measure`) and dataset generation (:func:`measure_generation`): the
preset's ``emergency`` runs of its vehicles at ``GENERATION_DURATIONS_S`` on one worker, their
efficiency (simulated s per worker CPU s over the full-step rate of the same vehicles measured
here, :func:`datagen.generate.generation_efficiency`), and the wall-clock rate on
``SCALING_WORKERS`` local processes and Ray workers against one worker, beside the machine's ceiling for
that speedup (:func:`datagen.generate.step_scaling`: the full step's rate per CPU second with every worker
stepping at once over its rate alone, times the workers). The 1-minute load average
is recorded: on a shared machine wall times include waiting for a core.
"""

from __future__ import annotations

import math
import os
import resource
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pandas as pd
from rich.table import Table

import estimators
from benchmark.data import ensure_dataset
from benchmark.presets import SCENARIOS, TITLES, Preset, candidates
from benchmark.run import VERSIONED, estimator_config
from benchmark.splits import make_split
from datagen.generate import GenerateError
from suspension_sim.provenance import versions

PERF_SCENARIO = "emergency"
GENERATION_DURATIONS_S = (20.0, 5.0)  # run lengths of the efficiency figures (issue 17: >= 0.8 and >= 0.6)
SCALING_WORKERS = 2
SCALING_SEEDS = 3  # the scaling job: 3 seeds of every manoeuvre per vehicle, so a worker's start-up (imports, numba's cache) is spread over its runs as in a dataset
RSS_SAMPLE_S = 0.005
_PAGE = os.sysconf("SC_PAGE_SIZE")


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * _PAGE


@contextmanager
def peak_rss() -> Iterator[dict[str, int]]:
    """Yields a dict that holds, after the block, ``peak_bytes`` above the RSS at its start."""
    out = {"peak_bytes": 0}
    base = _rss_bytes()
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(RSS_SAMPLE_S):
            out["peak_bytes"] = max(out["peak_bytes"], _rss_bytes() - base)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        yield out
    finally:
        stop.set()
        thread.join()
        out["peak_bytes"] = max(out["peak_bytes"], _rss_bytes() - base)


def measure_training(name: str, preset: Preset, train: pd.DataFrame, val: pd.DataFrame | None) -> tuple[dict[str, Any], Any]:
    """Train ``name`` once (seed 0): wall and CPU time, peak RSS growth; returns the fitted estimator too."""
    (cand,) = candidates([name])
    est = estimators.create(name, **estimator_config(cand, preset, 0))
    with peak_rss() as rss:
        c0, t0 = time.process_time(), time.perf_counter()
        est.fit(train, val)
        fit_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    record = est.fit_record_  # epochs and stop reason: a training time means little without them
    return {"train_s": fit_s, "train_cpu_s": cpu_s, "train_peak_rss_MiB": rss["peak_bytes"] / 2**20,
            "train_epochs": None if record is None else record.epochs,
            "stop_reason": None if record is None else record.stop_reason}, est


def measure_all(names: list[str], preset: Preset, vehicle: str, cache: Path, log: Callable[[str], None]) -> dict[str, Any]:
    """Every measurement of ``bench perf`` as one JSON-able dict."""
    from benchmark.speed_estimators import measure_inference
    from suspension_sim.perf import measure
    from suspension_sim.vehicle import load_vehicle, vehicle_names

    load_average = os.getloadavg()[0]
    dataset = ensure_dataset(preset.data_spec(SCENARIOS[PERF_SCENARIO]), cache, preset.workers, log)
    split = make_split(dataset.runs, "runs", preset.split)
    train, test = dataset.frames(split.train), dataset.frames(split.test)
    val = dataset.frames(split.val) if split.val else None
    rows = []
    for name in names:
        log(f"timing {name}")
        training, est = measure_training(name, preset, train, val)
        rows.append({"estimator": name, **training, **measure_inference(est, test)})
    log(f"timing the simulator ({vehicle})")
    sim = measure(load_vehicle(vehicle)).to_dict()
    generation = measure_generation(preset.vehicles or tuple(vehicle_names()), log)
    return {"preset": preset.name, "scenario": PERF_SCENARIO, "dataset": dataset.config_hash, "train_samples": len(train),
            "test_samples": len(test), "estimators": rows, "simulator": sim, "generation": generation,
            "process_max_rss_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "load_average_start": load_average, "versions": versions(VERSIONED, interpreter=True)}


def measure_generation(vehicles: tuple[str, ...], log: Callable[[str], None], durations_s: tuple[float, ...] = GENERATION_DURATIONS_S,
                       workers: int = SCALING_WORKERS) -> dict[str, Any]:
    """Generation efficiency per run length (one worker) and the wall-clock scaling to ``workers`` processes and Ray workers.

    One seed of every ``emergency`` manoeuvre per vehicle; the full-step rates (per CPU second) are measured
    here before and after each timing, and its efficiency divides by their mean (``efficiency``: over the CPU
    inside the runs, ``efficiency_range`` over each rate alone, :func:`datagen.generate.efficiency_between`;
    ``efficiency_worker_cpu``: over all of the worker's CPU, its start-up included).
    Scaling: simulated s per wall s on ``workers`` workers over one worker process, the same job of
    ``SCALING_SEEDS`` seeds of the longest runs; Ray is started before its timing (its workers start within it, as
    the pool's processes do)."""
    from datagen.generate import efficiency_between, measure_throughput, ray_session, step_rates, step_scaling

    selection = ",".join(vehicles)
    log(f"timing the full step of {selection}")
    before = step_rates(vehicles)
    first_rates = before
    runs: dict[str, Any] = {}
    for duration in durations_s:
        log(f"timing dataset generation ({PERF_SCENARIO}, {selection}, {duration:g} s runs, 1 worker)")
        tp = measure_throughput(PERF_SCENARIO, vehicles=selection, seeds=1, workers=1, duration_s=duration)
        log(f"timing the full step of {selection} again")
        after = step_rates(vehicles)
        eff = efficiency_between(tp.result, before, after)
        efficiency = eff["efficiency"]
        whole = efficiency * tp.result.run_cpu_s / tp.worker_cpu_s if tp.worker_cpu_s > 0 else math.nan
        runs[f"{duration:g}"] = {**tp.to_dict(), "duration_s": duration, "full_steps_per_cpu_s": eff["full_steps_per_cpu_s"],
                                 "efficiency": None if math.isnan(efficiency) else efficiency,
                                 "efficiency_range": None if math.isnan(efficiency) else eff["efficiency_range"],
                                 "efficiency_worker_cpu": None if math.isnan(whole) else whole}
        before = after
    longest = max(durations_s)
    job = {"vehicles": selection, "seeds": SCALING_SEEDS, "duration_s": longest}
    log(f"timing dataset generation on 1 worker ({SCALING_SEEDS} seeds, {longest:g} s runs)")
    single = measure_throughput(PERF_SCENARIO, workers=1, **job)
    one = single.sim_s_per_wall_s
    log(f"timing dataset generation on {workers} processes ({SCALING_SEEDS} seeds, {longest:g} s runs)")
    pool = measure_throughput(PERF_SCENARIO, workers=workers, **job)
    scaling: dict[str, Any] = {"workers": workers, "duration_s": longest, "seeds": SCALING_SEEDS,
                               "one_worker": single.to_dict(),
                               "process": {**pool.to_dict(), "speedup": pool.sim_s_per_wall_s / one}}
    log(f"timing the full step of {vehicles[0]} on 1 and on {workers} processes at once (the machine's scaling ceiling)")
    scaling["step_ceiling"] = step_scaling(vehicles[0], workers)
    log(f"timing dataset generation on {workers} Ray workers ({SCALING_SEEDS} seeds, {longest:g} s runs)")
    try:
        with ray_session(None, workers):
            ray = measure_throughput(PERF_SCENARIO, workers=workers, executor="ray", **job)
        scaling["ray"] = {**ray.to_dict(), "speedup": ray.sim_s_per_wall_s / one}
    except GenerateError as exc:  # no ray extra, or Ray cannot start here
        scaling["ray"] = {"error": str(exc)}
    return {"group": PERF_SCENARIO, "vehicles": selection, "full_steps_per_cpu_s": first_rates, "runs": runs, "scaling": scaling}


def _efficiencies(run: dict[str, Any]) -> str:
    """"runs (low-high) / worker": the efficiency over the run CPU with its range over the rates before and after
    alone, and over the worker CPU."""
    if run.get("efficiency") is None:
        return "-"
    low, high = run.get("efficiency_range") or (run["efficiency"], run["efficiency"])
    whole = "-" if run.get("efficiency_worker_cpu") is None else f"{run['efficiency_worker_cpu']:.2f}"
    return f"{run['efficiency']:.2f} ({low:.2f}-{high:.2f}) / {whole}"


def tables(result: dict[str, Any]) -> list[Table]:
    est = Table("Method", "Train. time (s)", "Train. CPU (s)", "Train. memory (MiB)", "Inf. time (µs/sample)",
                "Inf. CPU (µs/sample)", "Latency (ms, median / p99)", "Latency CPU (ms, median / p99)",
                title=f"Running time and memory ({result['preset']} preset, {result['train_samples']} training samples, "
                      f"load average {result['load_average_start']:.1f})")
    for r in result["estimators"]:
        est.add_row(TITLES.get(r["estimator"], r["estimator"]), f"{r['train_s']:.2f}", f"{r['train_cpu_s']:.2f}",
                    f"{r['train_peak_rss_MiB']:.1f}", f"{r['inference_us_per_sample']:.2f}", f"{r['inference_cpu_us_per_sample']:.2f}",
                    f"{1e3 * r['latency_s']:.3f} / {1e3 * r['latency_p99_s']:.3f}",
                    f"{1e3 * r['latency_cpu_s']:.3f} / {1e3 * r['latency_cpu_p99_s']:.3f}")
    s = result["simulator"]
    sim = Table("vehicle", "full (steps/s)", "bare mj_step (steps/s)", "ratio", "real-time factor", "full (steps/CPU-s)",
                "bare (steps/CPU-s)", title="Simulator")
    sim.add_row(s["vehicle"], f"{s['full_steps_per_s']:,.0f}", f"{s['bare_steps_per_s']:,.0f}", f"{s['ratio']:.2f}",
                f"{s['real_time_factor']:.1f}x", f"{s['full_steps_per_cpu_s']:,.0f}", f"{s['bare_steps_per_cpu_s']:,.0f}")
    g = result["generation"]
    gen = Table("runs of", "workers", "runs", "simulated (s)", "wall (s)", "sim-s per wall-s", "sim-s per run CPU-s",
                "efficiency: runs (range) / worker", "speedup", "load average",
                title=f"Dataset generation ({g['group']}: {g['vehicles']}; efficiency: sim-s per run CPU-s, or per worker CPU-s "
                      "with its start-up, over the full step's steps per CPU-s / 1000, measured before and after: their mean, "
                      "and each alone for the range)")
    rows = [(f"{d} s", r, _efficiencies(r), "") for d, r in g["runs"].items()]
    sc = g["scaling"]
    rows.append((f"{sc['duration_s']:g} s, scaling job", sc["one_worker"], "", "1.00x"))
    rows += [(f"{sc['duration_s']:g} s, {kind}", sc[kind], "", f"{sc[kind]['speedup']:.2f}x") for kind in ("process", "ray")
             if "speedup" in sc.get(kind, {})]
    for label, r, eff, speedup in rows:
        gen.add_row(label, str(r["workers"]), str(r["runs"]), f"{r['simulated_s']:.1f}", f"{r['wall_s']:.1f}", f"{r['sim_s_per_wall_s']:.2f}",
                    f"{r['sim_s_per_run_cpu_s']:.2f}", eff, speedup, f"{r['load_average']:.1f}")
    ceiling = sc.get("step_ceiling")
    if ceiling is not None:
        gen.add_row(f"full step alone / {ceiling['workers']} at once", str(ceiling["workers"]), "", "", "", "", "", "",
                    f"{ceiling['speedup_ceiling']:.2f}x (ceiling)", "")
    for table in (est, sim, gen):  # the row names (first column) are never cut or wrapped
        first = table.columns[0]
        first.no_wrap, first.min_width = True, max(len(str(c)) for c in [first.header, *first.cells])
    return [est, sim, gen]
