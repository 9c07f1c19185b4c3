"""Demonstration files: the ``Demo`` format, its verification in the engine and the choice among candidates.

A demo (method.md §1) is one successful grasp-and-lift, stored as its commanded actions u_1..u_T (the
trajectory's frames 1..T; frame 0 is its reset pose), the object position o₀ after the reset warm-up, the lift
onset t_ℓ (the first frame at which the verification replay shows the object risen more than 2 cm; 1-based into
the actions) and the wrist offset c. ``verify`` replays candidates (``Candidate``: a full command sequence on an
object) in the engine and ``pick`` keeps one it verifies (success ∧ held); ``pick_demo`` (``dexwarp pick-demo``)
makes the candidates. The file is JSON, human readable, with a content hash (``identity``) that checkpoints
record.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import _native
from ..core import engine as engine_mod
from ..core import paths
from ..core.engine import COMMAND_DIM
from . import scripted

DEMO_FORMAT = "dexwarp-demo-v1"
LIFT_RISE = 0.02  # m: lift onset = first frame with the object risen > 2 cm (method.md §1)
BUILTIN_DEMO_RELPATH = Path("demo/builtin_demo.json")


@dataclass
class Demo:
    """One verified demonstration. Arrays are float64; ``actions`` is (T, 12) absolute commands."""

    actions: np.ndarray
    reset_command: np.ndarray
    object_pos: np.ndarray
    lift_onset: int
    wrist_offset: np.ndarray
    object: str = ""
    scale: float = 0.0
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    source: str = ""
    hand: str = ""
    profile: str = ""
    verification: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.actions = _array(self.actions, (None, COMMAND_DIM), "actions")
        self.reset_command = _array(self.reset_command, (COMMAND_DIM,), "reset_command")
        self.object_pos = _array(self.object_pos, (3,), "object_pos")
        self.wrist_offset = _array(self.wrist_offset, (3,), "wrist_offset")
        self.rotation = _array(self.rotation, (3, 3), "rotation")
        t = self.actions.shape[0]
        if t < 2:
            raise ValueError(f"actions: a demo needs at least 2 frames, got {t}")
        if not isinstance(self.lift_onset, (int, np.integer)) or not 2 <= int(self.lift_onset) <= t:
            raise ValueError(f"lift_onset: expected an integer in 2..{t} (1-based frame), got {self.lift_onset!r}")
        self.lift_onset = int(self.lift_onset)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, np.ndarray):
                d[k] = v.tolist()
        return {"format": DEMO_FORMAT, **d}

    def identity(self) -> str:
        """sha256 of the numbers that define the warp (actions, reset, o₀, t_ℓ, c)."""
        h = hashlib.sha256()
        for a in (self.actions, self.reset_command, self.object_pos, self.wrist_offset):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(str(self.lift_onset).encode())
        return h.hexdigest()

    def save(self, path: str | os.PathLike[str]) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Demo:
        path = Path(path)
        try:
            raw = json.loads(path.read_text())
        except OSError as exc:
            raise OSError(f"{path}: cannot read demo file ({exc})") from exc
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not a JSON demo file ({exc})") from exc
        if not isinstance(raw, dict) or raw.get("format") != DEMO_FORMAT:
            raise ValueError(f"{path}: 'format' must be {DEMO_FORMAT!r}")
        raw = dict(raw)
        raw.pop("format")
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise ValueError(f"{path}: unknown demo field(s) {unknown}")
        for key in ("actions", "reset_command", "object_pos", "lift_onset", "wrist_offset"):
            if key not in raw:
                raise ValueError(f"{path}: missing field {key!r}")
        try:
            return cls(**raw)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc


def _array(value: Any, shape: tuple[int | None, ...], name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: not a numeric array ({exc})") from exc
    if arr.ndim != len(shape) or any(e is not None and s != e for s, e in zip(arr.shape, shape)):
        raise ValueError(f"{name}: expected shape {tuple('T' if e is None else e for e in shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def builtin_demo_path() -> Path:
    return paths.assets_dir() / BUILTIN_DEMO_RELPATH


def load(path: str | os.PathLike[str] | None = None) -> Demo:
    """The demo at ``path``, or the project's built-in demo (``assets/demo/builtin_demo.json``)."""
    return Demo.load(path if path is not None else builtin_demo_path())


def lift_onset(object_z: np.ndarray, settled_z: float, rise: float = LIFT_RISE) -> int | None:
    """First frame (1-based: entry k of ``object_z`` is after control step k, entry 0 after warm-up) at which the
    object has risen more than ``rise`` above ``settled_z``; None if it never does."""
    above = np.nonzero(np.asarray(object_z)[1:] - settled_z > rise)[0]
    return int(above[0]) + 1 if above.size else None


@dataclass
class Candidate:
    """A sequence to verify: (70, 12) commands (frame 0 = reset) for object ``object`` at scale/rotation."""

    object: str
    seq: np.ndarray
    scale: float
    rotation: np.ndarray
    source: str


def verify(
    engine: _native.Engine,
    object_ids: dict[str, int],
    cands: list[Candidate],
    mass: float,
    friction: float,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Replay every candidate (frames 1.. as the plan, frame 0 as the reset) and return, per candidate, the
    outcome and its lift onset."""
    n = len(cands)
    batch = engine_mod.Batch.replay(
        [object_ids[c.object] for c in cands],
        np.stack([c.seq for c in cands]),
        [c.scale for c in cands],
        np.stack([c.rotation for c in cands]),
        mass,
        friction,
    )
    res = engine_mod.rollout_chunks(
        engine, batch, record=np.ones(n, dtype=bool), progress=progress, desc="verifying candidates"
    )
    out = []
    for i in range(n):
        z = res["trace_obj_pose"][i, :, 2]
        settled = float(res["settled_pos"][i, 2])
        out.append(
            {
                "success": bool(res["success"][i]),
                "held": bool(res["held"][i]),
                "final_lift_m": float(res["final_lift"][i]),
                "max_lift_m": float(res["max_lift"][i]),
                "status": str(res["status_reason"][i] or "ok"),
                "lift_onset": lift_onset(z, settled),
                "settled_pos": res["settled_pos"][i].tolist(),
            }
        )
    return out


def pick(
    engine: _native.Engine,
    object_ids: dict[str, int],
    cands: list[Candidate],
    hand_label: str,
    profile: str,
    mass: float,
    friction: float,
    progress: bool = True,
    rank: Callable[[Demo], float] | None = None,
) -> tuple[Demo | None, list[dict[str, Any]]]:
    """Verify candidates and keep the best verified one (success ∧ held, lift onset found). Best = the
    largest final lift, or with `rank` the highest rank(demo) (ties: the larger final lift); the chosen
    demo's rank is recorded in its verification as ``rank``. The demo is None when no candidate verifies."""
    outcomes = verify(engine, object_ids, cands, mass, friction, progress)
    ok = [
        i
        for i, o in enumerate(outcomes)
        if o["success"] and o["held"] and o["lift_onset"] is not None and o["lift_onset"] >= 2
    ]
    if not ok:
        return None, outcomes

    def make(i: int) -> Demo:
        c, o = cands[i], outcomes[i]
        return Demo(
            actions=c.seq[1:],
            reset_command=c.seq[0],
            object_pos=np.array(o["settled_pos"]),
            lift_onset=o["lift_onset"],
            wrist_offset=scripted.WRIST_OFFSET.copy(),
            object=c.object,
            scale=c.scale,
            rotation=c.rotation,
            source=c.source,
            hand=paths.portable_label(hand_label),
            profile=profile,
            verification={k: o[k] for k in ("success", "held", "final_lift_m", "max_lift_m")}
            | {"candidates": len(cands), "verified": len(ok), "mass": mass, "friction": friction},
        )

    scores = {i: rank(make(i)) for i in ok} if rank is not None else {}
    for i, v in scores.items():
        outcomes[i]["rank"] = v
    best = max(ok, key=lambda i: (scores.get(i, 0.0), outcomes[i]["final_lift_m"]))
    demo = make(best)
    if rank is not None:
        demo.verification["rank"] = scores[best]
    return demo, outcomes
