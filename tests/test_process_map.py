"""datagen.generate.process_map: a pool worker busy on a task ends with the process that started it."""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SCRIPT = '''
import os, sys, time
from pathlib import Path


def task(path):
    Path(path).write_text(str(os.getpid()))
    time.sleep(120)


if __name__ == "__main__":
    from datagen.generate import process_map
    for _ in process_map(task, [sys.argv[1]], 1, order=str):
        pass
'''


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped by whoever adopted it, does not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's prctl")
def test_a_busy_worker_ends_when_its_parent_is_killed(tmp_path: Path) -> None:
    script, marker = tmp_path / "pool.py", tmp_path / "worker.pid"
    script.write_text(SCRIPT)
    parent = subprocess.Popen([sys.executable, str(script), str(marker)], cwd=tmp_path)
    try:
        deadline = time.monotonic() + 60
        while not (marker.exists() and marker.read_text()) and time.monotonic() < deadline:
            assert parent.poll() is None, "the pool process ended early"
            time.sleep(0.1)
        worker = int(marker.read_text())
        assert _alive(worker)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 10
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(worker), "the worker went on with its task after its parent was killed"
    finally:
        parent.kill()
        if marker.exists() and marker.read_text() and _alive(int(marker.read_text())):
            os.kill(int(marker.read_text()), signal.SIGKILL)


def test_step_scaling_times_every_worker_in_one_window(monkeypatch: pytest.MonkeyPatch) -> None:
    """The scaling ceiling of ``bench perf``: one rate per process and round, and the ratio the mean rate together
    over the mean alone (no speed is asserted)."""
    from datagen import generate

    monkeypatch.setattr(generate, "STEP_START_S", 4.0)
    r = generate.step_scaling("compact", 2, seconds=0.3, rounds=1)
    assert len(r["alone_steps_per_cpu_s"]) == 1 and len(r["together_steps_per_cpu_s"]) == 2
    assert all(rate > 0 for rate in [*r["alone_steps_per_cpu_s"], *r["together_steps_per_cpu_s"]])
    assert r["ratio"] == pytest.approx(sum(r["together_steps_per_cpu_s"]) / 2 / r["alone_steps_per_cpu_s"][0])
    assert r["speedup_ceiling"] == pytest.approx(2 * r["ratio"])


WARM_SCRIPT = '''
import sys


def probe(_):
    """What a worker holds when its first task starts: the runner and pandas imported, the step's kernel loaded."""
    from suspension_sim.simulator import _step_kernel
    return "scenarios.runner" in sys.modules and "pandas" in sys.modules, len(_step_kernel.signatures)


if __name__ == "__main__":
    from datagen.generate import process_map, warm_worker
    init = warm_worker if sys.argv[1] == "warm" else None
    print([r for _, r in process_map(probe, [0], 1, order=str, initializer=init)][0])
'''


@pytest.mark.parametrize("start", ["warm", "cold"])
def test_a_warmed_worker_has_the_runner_and_the_kernels_before_its_first_run(tmp_path: Path, start: str) -> None:
    """datagen.generate.warm_worker, the pool's initializer: a run's imports (pandas too) and numba kernels are loaded before the first
    task (so no run's CPU holds them); a worker started without it has none of them."""
    script = tmp_path / "warm.py"
    script.write_text(WARM_SCRIPT)
    out = subprocess.run([sys.executable, str(script), start], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    imported, kernels = ast.literal_eval(out.stdout.strip().splitlines()[-1])
    assert (imported, kernels >= 1) == ((True, True) if start == "warm" else (False, False))


def test_a_failing_warm_up_leaves_the_worker_to_its_first_run() -> None:
    """warm_worker is best effort: a car it cannot build raises nothing (an initializer's exception would break the
    whole pool; the first run meets the failure itself and reports it as its own one-line error)."""
    from types import SimpleNamespace

    from datagen.generate import warm_worker

    assert warm_worker(SimpleNamespace(name="not a vehicle")) is None


def test_a_process_late_for_its_window_still_steps_and_says_how_late() -> None:
    """suspension_sim.perf.steps_per_cpu_s_in_window: a window that ended before the process was ready (a loaded
    machine) still gives a rate, over one chunk of its own, and the lateness that tells it apart."""
    import time as clock

    from suspension_sim.perf import steps_per_cpu_s_in_window
    from suspension_sim.vehicle import load_vehicle

    rate, late = steps_per_cpu_s_in_window(load_vehicle("compact"), clock.time() - 10.0, 0.1, chunk=200)
    assert rate > 0 and late >= 10.0
