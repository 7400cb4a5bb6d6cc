"""The numba disk cache of a kernel follows the source of the kernels it calls (suspension_sim.jitcache)."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from numba.core.caching import NullCache
from numba.extending import is_jitted

from suspension_sim.jitcache import DependencyFunctionCache, dependency_files, dependency_stamp

ROOT = Path(__file__).resolve().parents[1]
CALLEE = "from numba import njit\n\n\n@njit(cache=True)\ndef value():\n    return {}\n"
CALLERS = textwrap.dedent("""\
    from numba import njit

    from callee import value
    from suspension_sim.jitcache import cached_njit


    @cached_njit()
    def tracked():
        return value()


    @njit(cache=True)
    def plain():
        return value()
    """)


def _run(pkg: Path) -> tuple[int, int]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(pkg), str(ROOT)])}
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", "import callers; print(callers.tracked(), callers.plain())"],
                         env=env, capture_output=True, text=True, check=True, cwd=pkg)
    tracked, plain = out.stdout.split()
    return int(tracked), int(plain)


def test_cached_kernel_recompiles_when_a_callee_in_another_file_changes(tmp_path: Path) -> None:
    (tmp_path / "callee.py").write_text(CALLEE.format(1))
    (tmp_path / "callers.py").write_text(CALLERS)
    assert _run(tmp_path) == (1, 1)  # compiled and written to the disk cache
    (tmp_path / "callee.py").write_text(CALLEE.format(2))  # only the callee's file changes
    tracked, plain = _run(tmp_path)
    assert tracked == 2, "cached_njit served the stale kernel"
    assert plain == 1, "numba's own cache=True now follows callees: cached_njit may be retired"


def test_dependency_stamp_changes_with_the_callee_text(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "callee.py").write_text(CALLEE.format(1))
    (tmp_path / "callers.py").write_text(CALLERS)
    monkeypatch.syspath_prepend(str(tmp_path))
    callers = importlib.import_module("callers")
    try:
        assert dependency_files(callers.tracked.py_func) == (str(tmp_path / "callee.py"),)
        before = dependency_stamp(callers.tracked.py_func)
        (tmp_path / "callee.py").write_text(CALLEE.format(3))
        assert dependency_stamp(callers.tracked.py_func) != before
    finally:
        sys.modules.pop("callers", None)
        sys.modules.pop("callee", None)


def test_every_cached_kernel_that_calls_another_file_tracks_it() -> None:
    """The simulator kernel compiles in the tire, road and chassis-control kernels; any such kernel must use cached_njit."""
    from suspension_sim import simulator

    names = {Path(p).name for p in dependency_files(simulator._step_kernel.py_func)}
    assert {"tire.py", "road.py", "chassis_control.py"} <= names
    checked = 0
    for path in sorted([*(ROOT / "suspension_sim").rglob("*.py"), *(ROOT / "scenarios").rglob("*.py")]):
        if "njit" not in path.read_text():
            continue
        module = importlib.import_module(".".join(path.relative_to(ROOT).with_suffix("").parts))
        for obj in vars(module).values():
            if is_jitted(obj) and obj.__module__ == module.__name__ and not isinstance(obj._cache, NullCache):
                checked += 1
                if dependency_files(obj.py_func):
                    assert isinstance(obj._cache, DependencyFunctionCache), f"{module.__name__}.{obj.__name__}: use cached_njit"
    assert checked >= 21
