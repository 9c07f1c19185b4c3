"""A folder of MuJoCo cross-check episodes, so a sweep of the rapier engine's settings runs MuJoCo once.

The MuJoCo side of ``dexwarp crosscheck`` is a pure function of what it is given: the episode's model
(``mjmodel.build_model`` of the hand description, the physical task parameters ``mjmodel.TaskParams``, the
object's pieces, the episode's scale, rotation, mass, friction, the engine's friction combination and the noslip
sweeps), the commands, the spawn height, and the engine's task rules that ``mjepisode.run_episode`` calls (joint
targets, spawn position, success latch, held rule). Rapier-only settings (``contact`` but its friction rule,
``solver``, ``divergence`` ...) change none of them, and MuJoCo runs on one thread, 1.4× slower per core than the
engine (README "Speed"), so re-running it for every rapier variant is most of a sweep's time (README "Against
MuJoCo"). Each entry's key hashes those inputs (not the model, which would cost a model build per hit) plus
the MuJoCo version and the source of ``mjmodel.py`` and ``mjepisode.py``, so a change to the MuJoCo model or
protocol code invalidates every entry; a setting that does reach MuJoCo changes the key and the episode runs again.
The engine's rules enter the key through what they give for this episode (the joint targets of its commands, its
spawn position, the combined frictions of its pieces) and, for the success and held rules, through the
``criteria`` they read. A hit therefore returns exactly what a fresh run would.

Entries are ``<key>.npz`` files (no pickles), written atomically; an entry that cannot be read is run again
and rewritten, with a warning naming the file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import warnings
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .. import _native
from ..data import graspm3
from ..data.objects import ObjectSet
from . import mjepisode, mjmodel
from .mjepisode import Episode

CACHE_FORMAT = 2  # bump when the stored layout or the key changes (2: the engine's rules in the key)
_JSON_FIELDS = ("warnings",)  # dict-valued result fields, stored as JSON text


def _source_digest() -> str:
    """The hash of the code a MuJoCo episode runs: the model (``mjmodel``) and the protocol (``mjepisode``)."""
    h = hashlib.sha256()
    for module in (mjmodel, mjepisode):
        h.update(Path(str(module.__file__)).read_bytes())
    return h.hexdigest()


class Scenario(Protocol):
    """What the cache reads of a ``crosscheck.Scenario`` (``crosscheck`` imports this module, not the reverse)."""

    engine: _native.Engine
    hand_desc: dict[str, Any]
    task_config: dict[str, Any]
    objects: ObjectSet
    noslip_iterations: int

    def run_mujoco(self, episode: Episode, record: bool = False) -> dict[str, Any]: ...


class MujocoCache:
    """MuJoCo episode results under ``folder`` (created if missing), keyed by ``key``."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise NotADirectoryError(f"--mujoco-cache {self.folder}: exists and is not a folder")
        self.folder.mkdir(parents=True, exist_ok=True)
        self._salt = f"{CACHE_FORMAT}|{_mujoco_version()}|{_source_digest()}"
        self.hits = 0
        self.misses = 0

    def key(self, scenario: Scenario, episode: Episode, record: bool) -> str:
        """The hash of everything ``scenario.run_mujoco(episode, record)`` reads: the inputs of its model
        (``mjmodel.build_model`` is a function of the hand description, the physical task parameters, the
        object's pieces, the episode's scale / rotation / mass / friction, the combined frictions and the noslip
        sweeps, and its code is in the salt), the spawn height and position, the commands and their joint
        targets, the criteria of the success and held rules and whether the run records."""
        engine, config = scenario.engine, scenario.task_config
        params = mjmodel.TaskParams.from_config(config)
        min_z = graspm3.spawn_min_z(
            scenario.objects.surface_points[episode.object_index], episode.rotation, episode.scale
        )
        # what the engine's rules give for this episode (module docstring)
        others = (params.hand_friction, params.table_friction, params.ground_friction)
        combined = [
            engine.combine_friction(mu, other)
            for mu in (float(episode.friction), params.other_pieces_friction)
            for other in others
        ]
        targets = engine.joint_targets(np.vstack([episode.reset_command[None], episode.plan]))
        h = hashlib.sha256(self._salt.encode())
        for text in (
            json.dumps(dataclasses.asdict(params), sort_keys=True, default=list),
            json.dumps(config["criteria"], sort_keys=True, default=list),
            json.dumps(scenario.hand_desc, sort_keys=True, default=list),
            repr(
                (
                    float(episode.scale),
                    float(episode.mass),
                    float(episode.friction),
                    int(scenario.noslip_iterations),
                    float(min_z),
                    bool(record),
                    combined,
                    engine.episode_steps(len(episode.plan)),
                )
            ),
        ):
            h.update(text.encode())
            h.update(b"\0")
        for array in (
            *scenario.objects.pieces[episode.object_index],
            episode.reset_command,
            episode.plan,
            episode.rotation,
            targets,
            engine.spawn_position(float(min_z)),
        ):
            array = np.ascontiguousarray(array, dtype=np.float64)
            h.update(repr(array.shape).encode())
            h.update(array.tobytes())
        return h.hexdigest()

    def run(self, scenario: Scenario, episode: Episode, record: bool) -> dict[str, Any]:
        """``scenario.run_mujoco(episode, record)``: the stored result when there is one, else run and stored."""
        key = self.key(scenario, episode, record)
        result = self.get(key)
        if result is None:
            result = scenario.run_mujoco(episode, record=record)
            self.put(key, result)
        return result

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.npz"

    def get(self, key: str) -> dict[str, Any] | None:
        """The stored result, or None (not stored, or unreadable: warned and treated as missing)."""
        path = self.path(key)
        if not path.exists():
            self.misses += 1
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                out: dict[str, Any] = {}
                for name in z.files:
                    value = z[name]
                    if name in _JSON_FIELDS:
                        out[name] = json.loads(str(value))
                    elif value.ndim == 0:
                        out[name] = value.item()
                    else:
                        out[name] = value
        except Exception as exc:  # a truncated or foreign file: run the episode again
            warnings.warn(f"MuJoCo cache entry {path} is unreadable ({exc}); running the episode again", stacklevel=2)
            self.misses += 1
            return None
        self.hits += 1
        return out

    def put(self, key: str, result: dict[str, Any]) -> None:
        arrays: dict[str, Any] = {}
        for name, value in result.items():
            if name in _JSON_FIELDS:
                arrays[name] = np.array(json.dumps(value, sort_keys=True))
            else:
                arrays[name] = np.asarray(value)
                if arrays[name].dtype == object:
                    raise TypeError(f"MuJoCo result field {name!r} of type {type(value).__name__} cannot be cached")
        path = self.path(key)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)


def _mujoco_version() -> str:
    return mjmodel.import_mujoco().__version__
