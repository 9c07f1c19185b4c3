"""The one episode pipeline: which episodes a run replays, what the policy sees of them, and their outcome.

An episode is an (object, trajectory index) pair of a run's ``TrainingData``: the trajectory's frame 0 is the
reset pose, its scale and rotation place the object (task-spec §6). Every caller that warps the demo
(``dexwarp train``, ``dexwarp eval``, the Gymnasium environments, ``dexwarp pick-demo --rank-by transfer``)
runs it through the two halves here, so all of them see and replay exactly the same thing:

    observed = observe(engine, data, ids, episodes, mass, friction)   reset + warm-up (engine.observe) →
                                                                      observed.pose (N, 14), observed.settled (N, 3)
    result = replay(engine, demo, observed, actions)                  warp the demo by actions (N, 12) at the
                                                                      settled positions → engine.rollout
    reward = episode_reward(result, kind)                             r ∈ {0, 1} (method.md §3)

``episode_schedule`` is ``dexwarp train``'s episode list of one iteration (trajectory rotation, method.md §5);
``load_training_data`` reads a run's objects and trajectories and its train / held-out split; mesh files join
them with generated episodes (``shapes.mesh_objects``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import _native
from ..core import engine as engine_mod
from ..core import paths
from ..core.config import ACTION_DIM, TRAIN_DYNAMICS
from . import graspm3, objects, shapes
from .demo import Demo

__all__ = [
    "TrainingData",
    "default_sources",
    "episode_files",
    "load_training_data",
    "held_out_split",
    "episode_schedule",
    "engine_batch",
    "pose_observation",
    "Observed",
    "observe",
    "warp_plans",
    "replay",
    "episode_reward",
]


# ------------------------------------------------------------------------------------------------
# Objects and their trajectories
# ------------------------------------------------------------------------------------------------
@dataclass
class TrainingData:
    """The object set, each object's trajectories (reset command, scale, rotation) and the split."""

    objects: objects.ObjectSet
    reset_command: dict[str, np.ndarray]  # name → (B, 12): frame 0 of each trajectory
    scale: dict[str, np.ndarray]  # name → (B,)
    rotation: dict[str, np.ndarray]  # name → (B, 3, 3)
    train: tuple[str, ...]
    held_out: tuple[str, ...]
    meshdata: str
    trajectories: str
    meshes: tuple[str, ...] = ()  # the mesh files among the objects (``shapes.mesh_objects``), resolved

    def trajectory_count(self, name: str) -> int:
        return int(self.scale[name].shape[0])


def default_sources() -> tuple[Path, Path]:
    """(meshdata, episodes) of the built-in objects: assets/objects/{meshdata,episodes}."""
    root = paths.assets_dir() / "objects"
    return root / "meshdata", root / "episodes"


def episode_files(folder: Path) -> dict[str, Path]:
    """name → file: GraspM3 trajectories `<name>.npy` and built-in episode files `<name>.npz` (shapes)."""
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: trajectories folder does not exist")
    files: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix in (".npy", ".npz"):
            if p.stem in files:
                raise ValueError(f"{folder}: both {files[p.stem].name} and {p.name} describe object {p.stem!r}")
            files[p.stem] = p
    return files


def _read_episodes(path: Path, canonicalise: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(reset commands (B, 12), scales (B,), rotations (B, 3, 3)) of one object's trajectory / episode file."""
    if path.suffix == ".npy":
        t = graspm3.load_trajectories(path)
        if canonicalise:
            t = t.canonicalised()
        return t.grasp_seqs[:, 0].copy(), t.obj_scale.copy(), t.obj_rotmat.copy()  # frame 0 = reset pose (task-spec §6)
    e = shapes.load_episodes(path)
    return e.reset_command.copy(), e.obj_scale.copy(), e.obj_rotmat.copy()


def load_training_data(
    meshdata: str,
    trajectories: str,
    names: tuple[str, ...] = (),
    held_out: tuple[str, ...] = (),
    held_out_count: int = 0,
    canonicalise: bool = False,
    split_seed: int = -1,
    meshes: Sequence[str | os.PathLike[str]] = (),
    mesh_scale: float = 1.0,
    mesh_up: str = "stable",
) -> TrainingData:
    """Objects with both meshdata and a trajectory (or episode) file; empty paths = the built-in objects;
    plus the mesh files `meshes` (named by stem, episodes generated: `shapes.mesh_objects` with `mesh_scale`
    and `mesh_up`), after them.

    `names` empty = every object with a trajectory file, or with `meshes`, none (the meshes only). `held_out`
    objects (of either kind) are loaded but not trained on; without an explicit `held_out`, `names` or
    `meshes`, `held_out_count` objects are held out: the last names (sorted) when `split_seed` is -1, else a
    seeded random draw by object (`held_out_split`).
    """
    builtin_mesh, builtin_traj = default_sources()
    mesh_dir = Path(meshdata) if meshdata else builtin_mesh
    traj_dir = Path(trajectories) if trajectories else builtin_traj
    mesh_set = shapes.mesh_objects(meshes, mesh_scale, mesh_up) if meshes else None
    mesh_names = mesh_set.objects.names if mesh_set is not None else ()
    file_held = [n for n in held_out if n not in mesh_names]
    if names or file_held or mesh_set is None:
        files = episode_files(traj_dir)
    else:
        files = {}
    if names:
        missing = [n for n in names if n not in files]
        if missing:
            raise ValueError(f"objects: no trajectory file in {traj_dir} for {missing}")
        chosen = list(names) + [n for n in file_held if n not in names]
    elif mesh_set is not None:
        chosen = list(file_held)
    else:
        chosen = list(files)
    if not chosen and mesh_set is None:
        raise ValueError(f"{traj_dir}: no trajectory files (<object>.npy or <object>.npz)")
    unknown = [n for n in file_held if n not in files]
    if unknown:
        raise ValueError(f"train.held_out: no trajectory file in {traj_dir} and no mesh file for {unknown}")
    clash = [n for n in mesh_names if n in chosen]
    if clash:
        raise ValueError(
            f"meshes: {[str(f) for f, n in zip(mesh_set.files, mesh_names) if n in clash]} would be "  # type: ignore[union-attr]
            f"named like the objects {clash} of {traj_dir}; rename the file(s)"
        )
    every = chosen + list(mesh_names)
    if held_out:
        held = tuple(held_out)
    elif held_out_count and not names and mesh_set is None:  # an explicit object list is used as given
        if held_out_count >= len(every):
            raise ValueError(f"train.held_out_count: {held_out_count} would leave no training object of {len(every)}")
        held = held_out_split(every, held_out_count, split_seed)
    else:
        held = ()
    sets = []
    if chosen:
        sets.append(objects.from_graspm3(mesh_dir, chosen) if meshdata else objects.builtin(chosen))
    reset, scale, rot = {}, {}, {}
    for name in chosen:
        reset[name], scale[name], rot[name] = _read_episodes(files[name], canonicalise)
    if mesh_set is not None:
        sets.append(mesh_set.objects)
        for name, e in mesh_set.episodes.items():
            reset[name], scale[name], rot[name] = e.reset_command.copy(), e.obj_scale.copy(), e.obj_rotmat.copy()
    object_set = sets[0] if len(sets) == 1 else objects.ObjectSet.concat(sets)
    train = tuple(n for n in every if n not in held)
    mesh_files = tuple(str(f.resolve()) for f in mesh_set.files) if mesh_set is not None else ()
    return TrainingData(
        object_set, reset, scale, rot, train, held, str(mesh_dir.resolve()), str(traj_dir.resolve()), mesh_files
    )


def held_out_split(names: list[str] | tuple[str, ...], count: int, seed: int) -> tuple[str, ...]:
    """`count` held-out objects of `names`: the last ones sorted (seed -1), else drawn by a seeded
    permutation of the sorted names, so a split depends on the seed and the set of names only."""
    ordered = sorted(names)
    if seed < 0:
        return tuple(ordered[len(ordered) - count :])
    pick = np.random.default_rng(seed).permutation(len(ordered))[:count]
    return tuple(ordered[i] for i in sorted(pick))


def episode_schedule(
    train: tuple[str, ...], counts: dict[str, int], iteration: int, envs_per_object: int, rotate_every: int, pool: int
) -> list[tuple[str, int]]:
    """The global episode list of one iteration: (object, trajectory index), object-major.

    Env e of an object with pool size P = min(pool or B, B) replays index (w·E + e) mod P in rotation
    window w = iteration // rotate_every, so every rotation moves each env to trajectories it has not
    replayed recently and the pool is covered over training (§5).
    """
    window = iteration // rotate_every
    out = []
    for name in train:
        size = counts[name] if pool == 0 else min(pool, counts[name])
        for e in range(envs_per_object):
            out.append((name, (window * envs_per_object + e) % size))
    return out


def hard_draws(
    rng: np.random.Generator, n: int, mass_range: Sequence[float], friction_range: Sequence[float]
) -> tuple[np.ndarray, np.ndarray]:
    """(mass (n,), friction (n,)) of n hard-track episodes (method.md §6: each uniform over its range), mass
    drawn first: the one sampling of the hard track that evaluation, training and the Gymnasium task share."""
    (m_lo, m_hi), (f_lo, f_hi) = mass_range, friction_range
    return rng.uniform(m_lo, m_hi, size=n), rng.uniform(f_lo, f_hi, size=n)


def training_physics(
    rng: np.random.Generator,
    n: int,
    dynamics: str,
    hard_share: float,
    easy: tuple[float, float],
    mass_range: Sequence[float],
    friction_range: Sequence[float],
) -> tuple[np.ndarray, np.ndarray]:
    """(mass (n,), friction (n,)) of n training episodes under ``train.dynamics``: "easy" = ``easy`` for all;
    "hard" = hard-track draws for all; "mix" = each episode hard with probability ``hard_share``. The hard
    draws are made for all n whatever the mask, so an episode's draw does not depend on the others' luck."""
    mass, friction = np.full(n, float(easy[0])), np.full(n, float(easy[1]))
    if dynamics == "easy":
        return mass, friction
    if dynamics not in TRAIN_DYNAMICS:
        raise ValueError(f"dynamics: {dynamics!r} is not one of {list(TRAIN_DYNAMICS)}")
    hard = np.ones(n, dtype=bool) if dynamics == "hard" else rng.random(n) < hard_share
    m, f = hard_draws(rng, n, mass_range, friction_range)
    mass[hard], friction[hard] = m[hard], f[hard]
    return mass, friction


def engine_batch(
    data: TrainingData,
    object_ids: dict[str, int],
    episodes: list[tuple[str, int]],
    mass: np.ndarray | float,
    friction: np.ndarray | float,
) -> dict[str, np.ndarray]:
    """The engine batch (docs/architecture.md) of (object, trajectory index) episodes; no plans yet."""
    n = len(episodes)
    return {
        "object_id": np.array([object_ids[name] for name, _ in episodes], dtype=np.int64),
        "scale": np.array([data.scale[name][t] for name, t in episodes], dtype=np.float64),
        "rotation": np.stack([data.rotation[name][t] for name, t in episodes]).astype(np.float64),
        "reset_command": np.stack([data.reset_command[name][t] for name, t in episodes]).astype(np.float64),
        "mass": np.broadcast_to(np.asarray(mass, dtype=np.float64), (n,)).copy(),
        "friction": np.broadcast_to(np.asarray(friction, dtype=np.float64), (n,)).copy(),
    }


# ------------------------------------------------------------------------------------------------
# The two halves of an episode
# ------------------------------------------------------------------------------------------------
def pose_observation(palm_pose: np.ndarray, obj_pose: np.ndarray) -> np.ndarray:
    """(N, 14) = [palm position, palm quaternion xyzw, object position, object quaternion xyzw].

    Quaternions are put in the w ≥ 0 hemisphere: q and −q are the same rotation, and the policy should
    see one observation per pose.
    """
    parts = []
    for name, pose in (("palm_pose", palm_pose), ("obj_pose", obj_pose)):
        pose = np.asarray(pose, dtype=np.float64)
        if pose.ndim != 2 or pose.shape[1] != 7:
            raise ValueError(f"{name}: expected shape (N, 7), got {pose.shape}")
        if not np.all(np.isfinite(pose)):
            bad = np.flatnonzero(~np.all(np.isfinite(pose), axis=1))
            raise ValueError(f"{name}: non-finite values in episodes {bad[:10].tolist()}")
        quat = pose[:, 3:7] * np.where(pose[:, 6:7] < 0.0, -1.0, 1.0)
        parts += [pose[:, :3], quat]
    if parts[0].shape[0] != parts[2].shape[0]:
        raise ValueError(
            f"palm_pose and obj_pose: different episode counts {parts[0].shape[0]} and {parts[2].shape[0]}"
        )
    return np.concatenate(parts, axis=1)


@dataclass
class Observed:
    """One `observe` of a list of episodes: what the policy sees of them (with the embeddings of the
    learning side's `EmbeddingCache`) and what `replay` needs to warp and replay the demo for them."""

    episodes: list[tuple[str, int]]
    batch: dict[str, np.ndarray]  # the engine batch (engine_batch), no plans
    pose: np.ndarray  # (N, 14) pose_observation of the warm-up palm and object poses
    settled: np.ndarray  # (N, 3) settled object positions: where each warped track is anchored (§2)


def observe(
    engine: _native.Engine,
    data: TrainingData,
    object_ids: dict[str, int],
    episodes: list[tuple[str, int]],
    mass: np.ndarray | float | None,
    friction: np.ndarray | float | None,
    num_threads: int | None = None,
) -> Observed:
    """Reset + warm-up of `episodes` (engine.observe): the first half of an episode, shared by training,
    evaluation and the Gymnasium environment so that all three see and replay exactly the same thing.
    `mass` / `friction` None: the engine's easy-track defaults (`engine_mod.easy_physics`).

    The engine keeps the world after each warm-up (its warm-up cache, `train.warmup_cache` entries), so
    `replay` of these episodes continues from it instead of simulating the reset and warm-up again, with
    bitwise the results of a rollout from scratch; an episode observed again (a later iteration of its
    rotation window) is not warmed up again either."""
    if mass is None or friction is None:
        default_mass, default_friction = engine_mod.easy_physics(engine)
        mass = default_mass if mass is None else mass
        friction = default_friction if friction is None else friction
    batch = engine_batch(data, object_ids, episodes, mass, friction)
    obs = engine.observe(batch, num_threads=num_threads)
    pose = pose_observation(obs["palm_pose0"], obs["obj_pose0"])
    settled = np.asarray(obs["obj_pose0"], dtype=np.float64)[:, :3].copy()
    return Observed(list(episodes), batch, pose, settled)


def warp_plans(
    demo: Demo, actions: np.ndarray, object_pos: np.ndarray, reset_command: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(plans (N, L, 12), lengths (N,)): `dexwarp_rs.warp_plans` of the demo for N actions (method.md §2–3)."""
    return _native.warp_plans(
        demo.actions,
        demo.object_pos,
        demo.lift_onset,
        demo.wrist_offset,
        np.ascontiguousarray(actions, dtype=np.float64),
        np.ascontiguousarray(object_pos, dtype=np.float64),
        np.ascontiguousarray(reset_command, dtype=np.float64),
    )


def replay(
    engine: _native.Engine,
    demo: Demo,
    observed: Observed,
    actions: np.ndarray,
    num_threads: int | None = None,
    early_stop: bool = False,
    record: bool = False,
) -> dict[str, Any]:
    """The second half: warp the demo by `actions` (N, 12) ∈ [−1, 1] at the observed settled positions and
    replay the plans open loop (engine.rollout, from the worlds `observe` left in the engine's warm-up
    cache); the engine's result (success, held, status, ...). `early_stop`: the engine's early stop
    (`train.early_stop`); `record`: with every episode's trace (`trace_*`, `dexwarp render`)."""
    actions = np.asarray(actions, dtype=np.float64)
    if actions.shape != (len(observed.episodes), ACTION_DIM):
        raise ValueError(f"actions: expected shape ({len(observed.episodes)}, {ACTION_DIM}), got {actions.shape}")
    plans, lengths = warp_plans(demo, actions, observed.settled, observed.batch["reset_command"])
    return engine.rollout(
        dict(observed.batch, plans=plans, lengths=lengths),
        record=np.ones(len(observed.episodes), dtype=bool) if record else None,
        early_stop=early_stop,
        num_threads=num_threads,
    )


def episode_reward(result: dict[str, np.ndarray], kind: str) -> np.ndarray:
    """r ∈ {0, 1} per episode: "success", "held" or "success_and_held" (§3). Diverged episodes give 0."""
    success = np.asarray(result["success"], dtype=bool)
    held = np.asarray(result["held"], dtype=bool)
    r = {"success": success, "held": held, "success_and_held": success & held}[kind]
    ok = np.asarray(result.get("status", np.zeros(len(r), np.uint8))) == 0
    return (r & ok).astype(np.float64)
