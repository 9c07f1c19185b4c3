"""The Python face of the rapier rollout engine (``dexwarp_rs._native.Engine``).

* ``make_engine(hand, config)`` resolves the hand (an explicit URDF; else the official URDF under
  ``$DEXWARP_DATA``; else the built-in hand, see ``paths.resolve_hand``) and returns the engine with a label
  saying which hand it simulates, so every report can say so.
* ``Batch`` holds the arrays of a batch of episodes (docs/architecture.md "Engine"), validates their shapes and
  pads ragged plans.
* ``rollout_chunks`` runs a batch in chunks so memory stays bounded whatever the episode count, with a progress
  bar, and concatenates the results.

Result keys, value conventions (NaN for what a diverged episode could not measure, NaN rows padding traces) and
the episode protocol are the engine's: docs/architecture.md "Engine" and ``crates/warp-core/src/rollout.rs``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from .. import _native
from . import paths

COMMAND_DIM = 12
DEFAULT_CHUNK = 256  # episodes per native call: large enough to keep every core busy, small enough for memory

# What makes a run's engine: `make_engine` or a stand-in with its signature, (hand, config) → (engine, hand label).
EngineFactory = Callable[..., tuple[_native.Engine, str]]


def make_engine(hand: str | os.PathLike[str] | None = None,
                config: dict[str, Any] | None = None) -> tuple[_native.Engine, str]:
    """An engine for ``hand`` (None → official URDF if present, else the built-in hand) with TaskConfig
    overrides ``config`` (nested dict, see ``dexwarp_rs.default_task_config()``). Returns (engine, hand label)."""
    path, label = paths.resolve_hand(hand)
    engine = _native.Engine(str(path), json.dumps(config or {}))
    return engine, label


@dataclass
class Batch:
    """N episodes: object ids, scale, rotation (N,3,3), reset command (N,12), plans (N,L,12) with lengths (N,),
    mass (N,) and friction (N,). Plans may be given as a list of (L_i, 12) arrays; they are padded with each
    plan's last frame."""

    object_id: np.ndarray
    scale: np.ndarray
    rotation: np.ndarray
    reset_command: np.ndarray
    plans: np.ndarray
    lengths: np.ndarray
    mass: np.ndarray
    friction: np.ndarray

    def __post_init__(self) -> None:
        if isinstance(self.plans, (list, tuple)):
            self.plans, self.lengths = pad_plans(self.plans)
        self.object_id = np.asarray(self.object_id, dtype=np.int64)
        n = self.object_id.shape[0] if self.object_id.ndim == 1 else -1
        if n < 0:
            raise ValueError(f"batch['object_id']: expected shape (N,), got {self.object_id.shape}")
        for name, trailing in (("scale", ()), ("rotation", (3, 3)), ("reset_command", (COMMAND_DIM,)),
                               ("mass", ()), ("friction", ())):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n, *trailing):
                raise ValueError(f"batch[{name!r}]: expected shape {(n, *trailing)}, got {arr.shape}")
            setattr(self, name, arr)
        self.plans = np.asarray(self.plans, dtype=np.float64)
        if self.plans.ndim != 3 or self.plans.shape[0] != n or self.plans.shape[2] != COMMAND_DIM:
            raise ValueError(f"batch['plans']: expected shape ({n}, L, {COMMAND_DIM}), got {self.plans.shape}")
        self.lengths = np.asarray(self.lengths, dtype=np.int64)
        if self.lengths.shape != (n,):
            raise ValueError(f"batch['lengths']: expected shape ({n},), got {self.lengths.shape}")

    @classmethod
    def replay(cls, object_id: Sequence[int], seqs: np.ndarray, scale: Sequence[float], rotation: np.ndarray,
               mass: float, friction: float) -> Batch:
        """Open-loop replays of full command sequences (N, T, 12): frame 0 is the reset pose, frames 1..T−1 the
        plan (the challenge's demo filter, task-spec §7.3), every episode at the same mass and friction."""
        seqs = np.asarray(seqs, dtype=np.float64)
        if seqs.ndim != 3 or seqs.shape[1] < 2 or seqs.shape[2] != COMMAND_DIM:
            raise ValueError(f"seqs: expected shape (N, T >= 2, {COMMAND_DIM}), got {seqs.shape}")
        n = seqs.shape[0]
        return cls(object_id=np.asarray(object_id, dtype=np.int64), scale=np.asarray(scale, dtype=np.float64),
                   rotation=np.asarray(rotation, dtype=np.float64), reset_command=seqs[:, 0], plans=seqs[:, 1:],
                   lengths=np.full(n, seqs.shape[1] - 1, dtype=np.int64), mass=np.full(n, mass),
                   friction=np.full(n, friction))

    def __len__(self) -> int:
        return int(self.object_id.shape[0])

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def slice(self, start: int, stop: int) -> Batch:
        d = {k: v[start:stop] for k, v in self.as_dict().items()}
        used = int(d["lengths"].max()) if len(d["lengths"]) else 0
        d["plans"] = d["plans"][:, : max(used, 1)]
        return Batch(**d)

    @staticmethod
    def concat(batches: Sequence[Batch]) -> Batch:
        plans, lengths = pad_plans([p[:l] for b in batches for p, l in zip(b.plans, b.lengths)])
        d = {f.name: np.concatenate([getattr(b, f.name) for b in batches])
             for f in fields(Batch) if f.name not in ("plans", "lengths")}
        return Batch(plans=plans, lengths=lengths, **d)


def pad_plans(plans: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Stack ragged (L_i, 12) plans into (N, L_max, 12), padding with each plan's last frame."""
    arrs = [np.asarray(p, dtype=np.float64) for p in plans]
    for i, a in enumerate(arrs):
        if a.ndim != 2 or a.shape[1] != COMMAND_DIM or a.shape[0] < 1:
            raise ValueError(f"plans[{i}]: expected shape (L >= 1, {COMMAND_DIM}), got {a.shape}")
    lengths = np.array([a.shape[0] for a in arrs], dtype=np.int64)
    out = np.empty((len(arrs), int(lengths.max()) if arrs else 1, COMMAND_DIM))
    for i, a in enumerate(arrs):
        out[i, : len(a)] = a
        out[i, len(a):] = a[-1]
    return out, lengths


def _concat_results(parts: list[dict[str, Any]], starts: list[int]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in parts[0]:
        vals = [p[key] for p in parts]
        if key == "trace_index":
            out[key] = np.concatenate([np.asarray(v) + s for v, s in zip(vals, starts)])
        elif key.startswith("trace_"):
            # Chunks hold traces of different lengths: pad with NaN rows, as the engine pads within a chunk
            # (a padding row is not a simulated state).
            steps = max(v.shape[1] for v in vals)
            padded = [np.pad(v, ((0, 0), (0, steps - v.shape[1]), (0, 0)), constant_values=np.nan) for v in vals]
            out[key] = np.concatenate(padded)
        elif isinstance(vals[0], list):
            out[key] = [x for v in vals for x in v]
        else:
            out[key] = np.concatenate(vals)
    return out


def rollout_chunks(engine: _native.Engine, batch: Batch, record: np.ndarray | None = None, early_stop: bool = False,
                   chunk: int = DEFAULT_CHUNK, num_threads: int | None = None, progress: bool = True,
                   desc: str = "rollout", observe_only: bool = False) -> dict[str, Any]:
    """Roll out (or, with ``observe_only``, reset + warm up) ``batch`` in chunks of ``chunk`` episodes and return
    the concatenated result dict (docs/architecture.md); ``trace_index`` refers to the whole batch."""
    from tqdm.auto import tqdm

    n = len(batch)
    if record is not None:
        record = np.asarray(record, dtype=bool)
        if record.shape != (n,):
            raise ValueError(f"record: expected shape ({n},), got {record.shape}")
    parts, starts = [], []
    with tqdm(total=n, desc=desc, unit="ep", disable=not progress, dynamic_ncols=True) as bar:
        for start in range(0, n, chunk):
            stop = min(n, start + chunk)
            part = batch.slice(start, stop).as_dict()
            if observe_only:
                res = engine.observe(part, num_threads=num_threads)
            else:
                rec = None if record is None else record[start:stop]
                res = engine.rollout(part, record=rec, early_stop=early_stop, num_threads=num_threads)
            parts.append(res)
            starts.append(start)
            bar.update(stop - start)
            if not observe_only:
                bar.set_postfix(success=f"{np.mean(np.concatenate([p['success'] for p in parts])):.1%}")
    if not parts:
        raise ValueError("batch: no episodes")
    return _concat_results(parts, starts)
