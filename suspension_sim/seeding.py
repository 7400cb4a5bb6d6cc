"""Seeds of a run's independent random streams.

Each random draw of a run (sensor noise, the as-built vehicle instance, ...) comes from
``numpy.random.default_rng(run_entropy(stream, vehicle, scenario, seed, ...))``: reproducible
from the run id (vehicle, scenario, seed) and independent across runs that share a seed but not a
vehicle or a scenario, across streams, and across the extra keys (e.g. a channel name). Draws
that a manoeuvre wants shared per seed (the road) do not use it.
"""

from __future__ import annotations

import zlib


def name_key(name: str) -> int:
    """A stable 32-bit integer for a name (CRC-32 of its UTF-8 bytes; Python's ``hash`` is salted)."""
    return zlib.crc32(name.encode())


def run_entropy(stream: int, vehicle: str, scenario: str, seed: int, *extra: str | int) -> list[int]:
    """Entropy for ``numpy.random.default_rng`` (a ``SeedSequence`` pool) of one stream of one run."""
    if seed < 0:
        raise ValueError(f"seed: must be >= 0, got {seed}")
    keys = [name_key(k) if isinstance(k, str) else int(k) for k in extra]
    return [int(stream), name_key(vehicle), name_key(scenario), int(seed), *keys]
