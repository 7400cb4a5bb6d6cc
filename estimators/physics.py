"""The physics-loss term: wheel loads f(x; lambda) from the SLLM for every training sample.

The physics residual of the paper's loss is ``F_phy(u~, x; lambda) = u~ - f(x; lambda)``, with f the
suspension linkage-level model (SLLM) in its estimation mode: the wheel load from the measured
channels alone (rack travel, damper travel and velocity, knuckle acceleration, strut force) and
the vehicle's parameters lambda (masses, hardpoints, spring and damper). f does not depend on the
network weights, so :func:`physics_loads` evaluates it once per training sample before the
epochs; ``L_p = ||u~ - f||^2`` then costs one subtraction per step, with exactly the gradient of
evaluating f inside the step.

A physics function has the signature ``physics_fz(batch: PhysicsBatch) -> Tensor (B, 4)`` (N,
wheel order fl, fr, rl, rr). Frames may mix vehicles: rows are grouped by their ``vehicle``
column, each group evaluated with its own vehicle's parameters, and the results put back in
row order. Where the physics cannot be evaluated (no vehicle column, an unknown vehicle, a
missing channel, a failing or non-finite result) :class:`PhysicsUndefinedError` says which
vehicle, run and row.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch

from datagen.schema import RUN_KEY, VEHICLE_KEY
from estimators.vehicles import vehicle as named_vehicle
from suspension_sim.vehicle import Vehicle

CHUNK_ROWS = 1 << 14  # rows per physics call: bounds the SLLM's memory (fit peak 330 MiB at 489 000 rows; 720 at 1 << 16)


class PhysicsUndefinedError(ValueError):
    """The physics loss cannot be evaluated on these frames; the message names the cause."""


class Channels(Mapping[str, torch.Tensor]):
    """The numeric frame columns as (B,) float64 tensors, converted when first read."""

    def __init__(self, frames: pd.DataFrame) -> None:
        self._frames = frames
        self._names = tuple(str(c) for c, dtype in frames.dtypes.items() if pd.api.types.is_numeric_dtype(dtype))
        self._cache: dict[str, torch.Tensor] = {}

    def __getitem__(self, name: str) -> torch.Tensor:
        if name not in self._cache:
            if name not in self._names:
                raise KeyError(name)
            self._cache[name] = torch.from_numpy(self._frames[name].to_numpy(dtype=np.float64, copy=True))
        return self._cache[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


@dataclass(frozen=True)
class PhysicsBatch:
    """B samples of one vehicle: its raw numeric channels by column name, (B,) float64 each, and its parameters."""

    channels: Mapping[str, torch.Tensor]
    vehicle: Vehicle
    rows: int

    def __len__(self) -> int:
        return self.rows


PhysicsFn = Callable[[PhysicsBatch], torch.Tensor]


def sllm_physics() -> PhysicsFn:
    """The SLLM's differentiable wheel load (``suspension_sim.sllm.torch``) as a physics function."""
    try:
        from suspension_sim.sllm.torch import physics_fz
    except ImportError as exc:
        raise PhysicsUndefinedError(f"physics loss: the SLLM torch module is not available ({exc})") from None
    return physics_fz


MEMO_ENTRIES = 4  # frames whose SLLM loads a process keeps: a search's trials and a worker's fits share their frames
_MEMO: OrderedDict[str, np.ndarray] = OrderedDict()


def physics_loads(frames: pd.DataFrame, physics: PhysicsFn | None = None,
                  vehicles: Mapping[str, Vehicle] | None = None) -> np.ndarray:
    """f(x; lambda) for every row, (N, 4) float64 in N, each row with its own vehicle's parameters.

    The SLLM's (``physics`` None) loads are a pure function of the frames' numeric columns, their vehicle
    column and those vehicles' parameters: they are kept for the last :data:`MEMO_ENTRIES` frames, keyed by a
    BLAKE2 digest of exactly those, so every fit on the same training frames (a search's trials, the seeds)
    evaluates the SLLM once per process."""
    fn = physics if physics is not None else sllm_physics()
    if VEHICLE_KEY not in frames.columns:
        raise PhysicsUndefinedError(f"physics loss: frames have no {VEHICLE_KEY!r} column to take the parameters lambda from")
    names = frames[VEHICLE_KEY].to_numpy()
    models = {str(name): _vehicle(str(name), vehicles) for name in pd.unique(names)}
    key = _memo_key(frames, models) if physics is None else None
    if key is not None and key in _MEMO:
        _MEMO.move_to_end(key)
        return _MEMO[key].copy()
    out = np.empty((len(frames), 4))
    for name, vehicle in models.items():
        rows = np.flatnonzero(names == name)
        for start in range(0, len(rows), CHUNK_ROWS):
            chunk = rows[start:start + CHUNK_ROWS]
            out[chunk] = _evaluate(fn, frames.iloc[chunk], vehicle)
    if key is not None:
        _MEMO[key] = out.copy()
        while len(_MEMO) > MEMO_ENTRIES:
            _MEMO.popitem(last=False)
    return out


def _memo_key(frames: pd.DataFrame, models: Mapping[str, Vehicle]) -> str:
    """Digest of what the SLLM's loads depend on: every numeric column (name, dtype, values in row order), the
    vehicle column and the parameters of each vehicle."""
    digest = hashlib.blake2b(digest_size=20)
    for name, dtype in frames.dtypes.items():
        if pd.api.types.is_numeric_dtype(dtype):
            digest.update(f"{name}:{dtype}:".encode())
            digest.update(np.ascontiguousarray(frames[name].to_numpy()).tobytes())
    digest.update("\x00".join(map(str, frames[VEHICLE_KEY].to_numpy())).encode())
    digest.update(repr(sorted(models.items())).encode())
    return digest.hexdigest()


def _vehicle(name: str, vehicles: Mapping[str, Vehicle] | None) -> Vehicle:
    if vehicles is not None and name in vehicles:
        return vehicles[name]
    try:
        return named_vehicle(name)
    except (OSError, ValueError) as exc:
        raise PhysicsUndefinedError(f"physics loss: no parameters for vehicle {name!r} ({exc})") from None


def _evaluate(fn: PhysicsFn, part: pd.DataFrame, vehicle: Vehicle) -> np.ndarray:
    where = f"vehicle {vehicle.name!r}"
    try:
        with torch.no_grad():
            fz = fn(PhysicsBatch(Channels(part), vehicle, len(part)))
    except KeyError as exc:
        raise PhysicsUndefinedError(f"physics loss: {where}: frames lack channel {exc.args[0]!r}") from None
    except (ValueError, RuntimeError) as exc:
        raise PhysicsUndefinedError(f"physics loss: {where}: {exc}") from None
    fz = fz.detach().to("cpu", torch.float64).numpy()
    if fz.shape != (len(part), 4):
        raise PhysicsUndefinedError(f"physics loss: {where}: physics returned shape {fz.shape}, expected ({len(part)}, 4)")
    bad = ~np.isfinite(fz).all(axis=1)
    if bad.any():
        row = part.index[int(np.argmax(bad))]
        run = part[RUN_KEY].iloc[int(np.argmax(bad))] if RUN_KEY in part.columns else "?"
        raise PhysicsUndefinedError(f"physics loss: {where}: non-finite wheel load in {int(bad.sum())} rows "
                                    f"(first: run {run!r}, row {row})")
    return fz
