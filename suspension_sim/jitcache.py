"""Numba kernels cached on disk that cannot run stale when a kernel they call changes.

Numba's ``cache=True`` stamps a cached kernel with its own source file only, but a kernel that
calls ``@njit`` functions of other modules compiles their code into its own machine code: after
editing such a callee, the cache would still load the old compiled caller. :func:`cached_njit`
is ``njit(cache=True)`` whose cache stamp (the locator's ``get_source_stamp``, which numba
compares with the stamp in the cache index and recompiles on a mismatch) also holds the SHA-256
of the source file of every jitted function the kernel references, transitively
(:func:`dependency_files`). The cache stays where numba puts it (``__pycache__`` next to the
source, else the user-wide numba cache dir); ``NUMBA_CACHE_DIR`` is honoured as in numba, but
``NUMBA_CACHE_LOCATOR_CLASSES`` replaces these locators and with them the dependency stamp.

Callees are found by name in the kernel's globals (``f(...)`` or ``module.f(...)``) when the
kernel is decorated, so they must be imported at the top of its module, as everywhere here.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import types
from collections.abc import Callable, Iterator
from typing import Any

from numba import njit
from numba.core.caching import CompileResultCacheImpl, FunctionCache, InTreeCacheLocator, UserProvidedCacheLocator, UserWideCacheLocator
from numba.extending import is_jitted


def _code_names(code: types.CodeType) -> Iterator[str]:
    """Global and attribute names a code object and the code objects nested in it use."""
    yield from code.co_names
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from _code_names(const)


def _called_jitted(py_func: Callable[..., Any]) -> Iterator[Any]:
    """The jitted functions (numba dispatchers) ``py_func`` names in its globals, directly or as ``module.name``."""
    names = set(_code_names(py_func.__code__))
    for name in sorted(names):
        obj = py_func.__globals__.get(name)
        if is_jitted(obj):
            yield obj
        elif isinstance(obj, types.ModuleType):
            yield from (getattr(obj, attr) for attr in sorted(names) if is_jitted(getattr(obj, attr, None)))


def dependency_files(py_func: Callable[..., Any]) -> tuple[str, ...]:
    """Absolute source files of every jitted function ``py_func`` calls, transitively, its own file excluded (sorted)."""
    own = os.path.abspath(inspect.getfile(py_func))
    seen: set[int] = set()
    files: set[str] = set()
    todo = [py_func]
    while todo:
        fn = todo.pop()
        for dispatcher in _called_jitted(fn):
            callee = dispatcher.py_func
            if id(callee) in seen:
                continue
            seen.add(id(callee))
            files.add(os.path.abspath(inspect.getfile(callee)))
            todo.append(callee)
    return tuple(sorted(files - {own}))


def dependency_stamp(py_func: Callable[..., Any]) -> tuple[tuple[str, str], ...]:
    """(file name, SHA-256 of its text) of every :func:`dependency_files` entry: changes with any callee's source."""
    out = []
    for path in dependency_files(py_func):
        with open(path, "rb") as f:
            out.append((os.path.basename(path), hashlib.sha256(f.read()).hexdigest()))
    return tuple(out)


class _DependencyStamp:
    """Locator mixin: numba's stamp of the kernel's own file plus :func:`dependency_stamp`."""

    def __init__(self, py_func: Callable[..., Any], py_file: str) -> None:
        super().__init__(py_func, py_file)  # type: ignore[call-arg]
        self._dependencies = dependency_stamp(py_func)

    def get_source_stamp(self) -> Any:
        return (super().get_source_stamp(), self._dependencies)  # type: ignore[misc]


class _UserProvidedLocator(_DependencyStamp, UserProvidedCacheLocator):
    """``NUMBA_CACHE_DIR``, when set."""


class _InTreeLocator(_DependencyStamp, InTreeCacheLocator):
    """``__pycache__`` next to the source."""


class _UserWideLocator(_DependencyStamp, UserWideCacheLocator):
    """The user-wide numba cache dir, when the source tree is read-only."""


class _DependencyCacheImpl(CompileResultCacheImpl):
    _locator_classes = [_UserProvidedLocator, _InTreeLocator, _UserWideLocator]


class DependencyFunctionCache(FunctionCache):
    """numba's on-disk function cache with the dependency stamp (module docstring)."""

    _impl_class = _DependencyCacheImpl


def cached_njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``njit(cache=True, **options)`` whose cache is invalidated when a jitted callee's source changes (module docstring)."""

    def decorate(fn: Callable[..., Any]) -> Any:
        dispatcher = njit(cache=False, **options)(fn)
        dispatcher._cache = DependencyFunctionCache(dispatcher.py_func)  # what numba's enable_caching() sets, with our stamp
        return dispatcher

    return decorate
