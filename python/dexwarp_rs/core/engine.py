"""The Python face of the rapier rollout engine (``dexwarp_rs._native.Engine``).

* ``make_engine(hand, config)`` resolves the hand (an explicit URDF; else the official URDF under
  ``$DEXWARP_DATA``; else the built-in hand, see ``paths.resolve_hand``) and returns the engine with a label
  saying which hand it simulates, so every report can say so.
* ``Batch`` holds the arrays of a batch of episodes (docs/architecture.md "Engine"), validates their shapes and
  pads ragged plans.
* ``rollout_chunks`` runs a batch in chunks so memory stays bounded whatever the episode count, with a progress
  bar, and concatenates the results.
* The constants and defaults that cross the Rust/Python boundary, named once here from the engine:
  ``COMMAND_DIM`` / ``WRIST_COMMANDS`` / ``NUM_JOINTS`` (``_native.NUM_COMMANDS`` ...), ``PROFILES``,
  ``command_limits`` / ``finger_limits`` (the joint limits of the commands, from ``describe_hand()``),
  ``easy_physics`` (the easy-track and training mass and friction: ``task_config()["object"]``),
  ``read_task_config`` (a JSON file of TaskConfig overrides, as ``dexwarp replay --config`` / ``dexwarp train
  --task-config`` take).

Result keys, value conventions (NaN for what a diverged episode could not measure, NaN rows padding traces) and
the episode protocol are the engine's: docs/architecture.md "Engine" and ``crates/warp-core/src/rollout.rs``.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from .. import _native
from . import paths

# The command layout (docs/architecture.md): the engine's, named once for the whole package.
COMMAND_DIM: int = _native.NUM_COMMANDS  # 12: [x, y, z, roll, pitch, yaw, 6 finger targets]
WRIST_COMMANDS: int = _native.NUM_WRIST_COMMANDS  # 6: the virtual wrist joints lead the command
NUM_JOINTS: int = _native.NUM_JOINTS  # 17: the hand's DOFs in Isaac order
PROFILES: tuple[str, ...] = tuple(_native.PROFILES)  # ("physical", "challenge"): warp_core::task::Profile
DEFAULT_CHUNK = 256  # episodes per native call: large enough to keep every core busy, small enough for memory

# What makes a run's engine: `make_engine` or a stand-in with its signature, (hand, config) → (engine, hand label).
EngineFactory = Callable[..., tuple[_native.Engine, str]]


def make_engine(
    hand: str | os.PathLike[str] | None = None, config: dict[str, Any] | None = None
) -> tuple[_native.Engine, str]:
    """An engine for ``hand`` (None → official URDF if present, else the built-in hand) with TaskConfig
    overrides ``config`` (nested dict, see ``dexwarp_rs.default_task_config()``). Returns (engine, hand label)."""
    path, label = paths.resolve_hand(hand)
    engine = _native.Engine(str(path), json.dumps(config or {}))
    return engine, label


def command_limits(hand: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(lower (12,), upper (12,)): the limits of the joint each command drives, from ``engine.describe_hand()``
    (the joint whose ``command`` is ``{"action": i}``), so no limit of the hand is restated in Python."""
    lower, upper = np.full(COMMAND_DIM, np.nan), np.full(COMMAND_DIM, np.nan)
    for joint in hand["joints"]:
        i = joint["command"].get("action")
        if i is not None:
            lower[i], upper[i] = float(joint["lower"]), float(joint["upper"])
    if np.isnan(lower).any():
        missing = np.flatnonzero(np.isnan(lower)).tolist()
        raise ValueError(f"hand {hand.get('source', '?')}: no joint is driven by command(s) {missing}")
    return lower, upper


@functools.lru_cache(maxsize=8)
def _default_hand_limits(hand: str | None) -> tuple[np.ndarray, np.ndarray]:
    engine, _ = make_engine(hand)
    return command_limits(engine.describe_hand())


def finger_limits(hand: dict[str, Any] | str | os.PathLike[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(lower (6,), upper (6,)) of the finger commands 6..11: from a ``describe_hand()`` dict, or of the hand
    ``make_engine(hand)`` simulates (None: the default hand, ``paths.resolve_hand``)."""
    if isinstance(hand, dict):
        lower, upper = command_limits(hand)
    else:
        lower, upper = _default_hand_limits(None if hand is None else str(hand))
    return lower[WRIST_COMMANDS:].copy(), upper[WRIST_COMMANDS:].copy()


def easy_physics(
    engine: _native.Engine, mass: float | None = None, friction: float | None = None
) -> tuple[float, float]:
    """(mass kg, friction) of the easy track and of training: ``mass`` / ``friction`` when given, else the
    engine's ``object.default_mass`` / ``object.default_friction`` (TaskConfig, task-spec §5.2: 20 g and 20),
    which a task config override (``--task-config``) moves like every other engine constant."""
    obj = engine.task_config()["object"]
    return (
        float(obj["default_mass"]) if mass is None else float(mass),
        float(obj["default_friction"]) if friction is None else float(friction),
    )


def read_task_config(path: str | os.PathLike[str] | None) -> dict[str, Any]:
    """The TaskConfig overrides in a JSON file (``{}`` for None or ""): a JSON object such as
    ``{"object": {"default_mass": 0.05}}``; the engine checks the keys and values when it is made."""
    if not path:
        return {}
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"task config {path} does not exist") from None
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable JSON file of task-config overrides ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: task-config overrides must be a JSON object, got {type(data).__name__}")
    return data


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
        for name, trailing in (
            ("scale", ()),
            ("rotation", (3, 3)),
            ("reset_command", (COMMAND_DIM,)),
            ("mass", ()),
            ("friction", ()),
        ):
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
    def replay(
        cls,
        object_id: Sequence[int],
        seqs: np.ndarray,
        scale: Sequence[float],
        rotation: np.ndarray,
        mass: float,
        friction: float,
    ) -> Batch:
        """Open-loop replays of full command sequences (N, T, 12): frame 0 is the reset pose, frames 1..T−1 the
        plan (the challenge's demo filter, task-spec §7.3), every episode at the same mass and friction."""
        seqs = np.asarray(seqs, dtype=np.float64)
        if seqs.ndim != 3 or seqs.shape[1] < 2 or seqs.shape[2] != COMMAND_DIM:
            raise ValueError(f"seqs: expected shape (N, T >= 2, {COMMAND_DIM}), got {seqs.shape}")
        n = seqs.shape[0]
        return cls(
            object_id=np.asarray(object_id, dtype=np.int64),
            scale=np.asarray(scale, dtype=np.float64),
            rotation=np.asarray(rotation, dtype=np.float64),
            reset_command=seqs[:, 0],
            plans=seqs[:, 1:],
            lengths=np.full(n, seqs.shape[1] - 1, dtype=np.int64),
            mass=np.full(n, mass),
            friction=np.full(n, friction),
        )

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
        d = {
            f.name: np.concatenate([getattr(b, f.name) for b in batches])
            for f in fields(Batch)
            if f.name not in ("plans", "lengths")
        }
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
        out[i, len(a) :] = a[-1]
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


def rollout_chunks(
    engine: _native.Engine,
    batch: Batch,
    record: np.ndarray | None = None,
    early_stop: bool = False,
    chunk: int = DEFAULT_CHUNK,
    num_threads: int | None = None,
    progress: bool = True,
    desc: str = "rollout",
    observe_only: bool = False,
) -> dict[str, Any]:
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
