"""Provenance: the installed versions that decide an output, for its metadata."""

from __future__ import annotations

import functools
import platform
import sys
from collections.abc import Sequence
from importlib import metadata


def versions(packages: Sequence[str], interpreter: bool = False) -> dict[str, str]:
    """Installed version of each distribution in ``packages``, keyed by its name with ``-`` as ``_``
    ('not installed' where absent); with ``interpreter`` also the Python version and the platform."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()} if interpreter else {}
    for name in packages:
        out[name.replace("-", "_")] = _installed_version(name)
    return out


@functools.lru_cache(maxsize=None)
def _installed_version(name: str) -> str:
    """A distribution's installed version, read once per process (every run file asks: a read costs about 3 ms)."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"
