"""``dexwarp crosscheck``: the same episodes in the rapier engine and in MuJoCo, an independent second opinion.

Both engines run exactly the same inputs: the MuJoCo scene (``mjmodel``, every modelling choice documented there)
is generated from what the rapier engine simulates (``engine.describe_hand()``, the object hulls the engine
registered, its task configuration), and the MuJoCo side runs the engine's episode protocol (``mjepisode``) with
the engine's own task rules (joint targets, spawn position, success latch, held rule, friction combination). A
difference between the two engines is therefore a difference of physics, not of inputs.

``make_scenario`` builds the engine and the episodes (GraspM3 replays, or the built-in shapes with scripted
grasps); ``run_crosscheck`` runs them in both engines (optionally through a ``mujoco_cache.MujocoCache``) and
``compare`` reports per-episode success / held agreement and the distribution of final object-position
differences.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import _native
from ..core import engine as engine_mod
from ..core import paths
from ..core.jsonfile import write_json
from ..data import graspm3, objects, scripted, shapes
from ..data.objects import ObjectSet
from . import replay
from .mjepisode import Episode, MujocoScene, mujoco_scene, run_scene
from .mjmodel import MJ_SUBSTEPS, NOSLIP_ITERATIONS, check_noslip_iterations
from .mujoco_cache import MujocoCache

# --------------------------------------------------------------------------------------------------------
# Both engines on the same episodes
# --------------------------------------------------------------------------------------------------------


def graspm3_replays(
    trajectories_dir, object_names: Sequence[str], max_episodes: int, *, mass: float, friction: float, rewrap: bool
) -> list[Episode]:
    """The challenge's demo-filter replays (task-spec §7.3): canonicalised trajectories (Euler angles re-wrapped
    as the challenge does when ``rewrap``, else kept continuous), frame 0 as the reset command and frames
    1..69 as the plan; up to ``max_episodes`` in total, spread over the objects (trajectory 0 of every object
    first, then trajectory 1, ...). ``object_index`` of an episode is its object's position in
    ``object_names``."""
    per_object = [
        graspm3.load_trajectories(Path(trajectories_dir) / f"{name}.npy").canonicalised(rewrap=rewrap)
        for name in object_names
    ]
    episodes: list[Episode] = []
    depth = 0
    while len(episodes) < max_episodes and any(depth < len(t) for t in per_object):
        for k, (name, traj) in enumerate(zip(object_names, per_object)):
            if depth < len(traj) and len(episodes) < max_episodes:
                seq = traj.grasp_seqs[depth]
                episodes.append(
                    Episode(
                        f"{name}#{depth}",
                        k,
                        float(traj.obj_scale[depth]),
                        traj.obj_rotmat[depth].copy(),
                        seq[0].copy(),
                        seq[1:].copy(),
                        mass,
                        friction,
                        traj_index=depth,
                    )
                )
        depth += 1
    return episodes


def builtin_episodes(
    object_set: ObjectSet,
    max_episodes: int,
    *,
    mass: float,
    friction: float,
    per_object: Sequence[shapes.Episodes] | None = None,
) -> list[Episode]:
    """Episodes on the built-in shapes (no GraspM3 data needed): each object's shipped reset poses, scales and
    rotations (``shapes``; or ``per_object``, e.g. ``shapes.mesh_objects``' episodes of mesh files, one per
    object of ``object_set``) with the first scripted side-grasp candidate (``scripted``) as the plan (frames
    1..69); spread over the objects like ``graspm3_replays``."""
    if per_object is None:
        per_object = [shapes.load_builtin_episodes(name) for name in object_set.names]
    elif len(per_object) != len(object_set.names):
        raise ValueError(f"per_object: {len(per_object)} episode sets for {len(object_set.names)} objects")
    params = scripted.DEFAULT_GRID[0]
    episodes: list[Episode] = []
    depth = 0
    while len(episodes) < max_episodes and any(depth < len(e) for e in per_object):
        for k, (name, eps) in enumerate(zip(object_set.names, per_object)):
            if depth < len(eps) and len(episodes) < max_episodes:
                seq = scripted.candidate(
                    eps.reset_command[depth],
                    object_set.surface_points[k],
                    float(eps.obj_scale[depth]),
                    eps.obj_rotmat[depth],
                    params,
                )
                episodes.append(
                    Episode(
                        f"{name}#{depth}",
                        k,
                        float(eps.obj_scale[depth]),
                        eps.obj_rotmat[depth].copy(),
                        seq[0].copy(),
                        seq[1:].copy(),
                        mass,
                        friction,
                    )
                )
        depth += 1
    return episodes


@dataclass
class Scenario:
    """The same episodes for both engines: the rapier engine with its objects registered, its hand description
    and effective task config, the object set as the engine simulates it (``simulated_objects``) and the
    episodes."""

    engine: _native.Engine
    hand_label: str
    hand_desc: dict[str, Any]
    task_config: dict[str, Any]
    objects: ObjectSet
    engine_ids: list[int]
    episodes: list[Episode]
    source: str
    noslip_iterations: int = NOSLIP_ITERATIONS  # the MuJoCo side's friction (mjmodel's docstring)
    hand_path: str | os.PathLike[str] | None = (
        None  # the hand given to make_scenario (None: paths.resolve_hand's default)
    )
    # the object set as registered with the engine (raw pieces, before simplifying)
    registered_objects: ObjectSet | None = None

    def batch(self, episodes: Sequence[Episode] | None = None) -> dict[str, np.ndarray]:
        return episode_batch(self.episodes if episodes is None else episodes, self.engine_ids)

    def engine_variant(self, overrides: dict[str, Any]) -> tuple[_native.Engine, list[int]]:
        """A rapier engine of the same hand and objects with ``overrides`` merged over the scenario's task
        config, and the objects' ids in it: with ``{}`` it simulates exactly what ``engine`` does. (Registering
        ``objects``, the simplified hulls, instead would re-simplify them and change some outcomes.)"""
        if self.registered_objects is None:
            raise ValueError(
                "engine_variant: the scenario does not hold the objects it registered (make_scenario does)"
            )
        engine, _ = engine_mod.make_engine(self.hand_path, _merged(self.task_config, overrides))
        return engine, self.registered_objects.register(engine)

    def mujoco_scene(self, episode: Episode, noslip_iterations: int | None = None) -> MujocoScene:
        """``episode``'s MuJoCo scene (``mujoco_scene``), with the scenario's noslip sweeps unless given."""
        noslip = self.noslip_iterations if noslip_iterations is None else noslip_iterations
        return mujoco_scene(
            self.engine,
            self.objects,
            episode,
            noslip_iterations=noslip,
            hand_desc=self.hand_desc,
            task_config=self.task_config,
        )

    def run_mujoco(self, episode: Episode, record: bool = False) -> dict[str, Any]:
        """``episode`` in the scenario's MuJoCo model: ``run_episode``'s result dict."""
        return run_scene(self.mujoco_scene(episode), self.objects, episode, record)


def default_graspm3() -> tuple[Path, Path] | tuple[None, None]:
    """(trajectories, meshdata) of the data folder's GraspM3 set (``paths.graspm3_dir()``) when it has both,
    else (None, None): the episodes ``make_scenario`` takes when none are named."""
    root = paths.graspm3_dir()
    if root is not None and (root / "trajectories").is_dir() and (root / "meshdata").is_dir():
        return root / "trajectories", root / "meshdata"
    return None, None


def make_scenario(
    *,
    hand=None,
    meshdata=None,
    trajectories=None,
    object_names: Sequence[str] | None = None,
    max_episodes: int = 8,
    profile: str = "physical",
    config: dict[str, Any] | None = None,
    mass: float | None = None,
    friction: float | None = None,
    first_object_only: bool = False,
    noslip_iterations: int = NOSLIP_ITERATIONS,
    meshes: Sequence[str | os.PathLike[str]] = (),
    mesh_scale: float = 1.0,
    mesh_up: str = "stable",
) -> Scenario:
    """Builds the engine and the episodes. GraspM3 replays when ``trajectories`` and ``meshdata`` are given
    (or found in the data folder, ``paths.graspm3_dir()``), else the built-in shapes with scripted plans.
    ``object_names`` picks objects (default: every object with both files; all built-in shapes);
    ``first_object_only`` keeps the first of them; ``noslip_iterations`` is the MuJoCo side's (0: MuJoCo's
    soft friction). ``meshes``: mesh files instead (``shapes.mesh_objects`` with ``mesh_scale`` and
    ``mesh_up``: the objects and episodes ``--mesh`` gives train and eval), with scripted plans as the
    built-in shapes have; errors name the file."""
    if max_episodes < 1:
        raise ValueError(f"max_episodes: expected >= 1, got {max_episodes}")
    check_noslip_iterations(noslip_iterations)
    if (trajectories is None) != (meshdata is None):
        raise ValueError("--trajectories and --meshdata go together (give both or neither)")
    if meshes and (trajectories is not None or object_names):
        raise ValueError("meshes: give mesh files or objects (object_names, trajectories), not both")
    if trajectories is None and not meshes:
        trajectories, meshdata = default_graspm3()
    overrides = dict(config or {})
    overrides["profile"] = profile
    engine, hand_label = engine_mod.make_engine(hand, overrides)
    task_config = engine.task_config()
    mass = float(task_config["object"]["default_mass"] if mass is None else mass)
    friction = float(task_config["object"]["default_friction"] if friction is None else friction)
    if meshes:
        mesh_set = shapes.mesh_objects(meshes, mesh_scale, mesh_up)
        objs = mesh_set.objects
        objs = objs.subset(objs.names[:1]) if first_object_only else objs
        per_object = [mesh_set.episodes[name] for name in objs.names]
        episodes = builtin_episodes(objs, max_episodes, mass=mass, friction=friction, per_object=per_object)
        source = f"mesh files with scripted grasps ({', '.join(paths.portable(f) for f in mesh_set.files)})"
    elif trajectories is not None:
        names = (
            list(object_names)
            if object_names
            else [n for n in graspm3.list_objects(trajectories) if (Path(meshdata) / n / "coacd").is_dir()]
        )
        if not names:
            raise FileNotFoundError(f"{trajectories}: no object has both a trajectory file and meshdata in {meshdata}")
        names = names[:1] if first_object_only else names
        objs = objects.from_graspm3(meshdata, names)
        episodes = graspm3_replays(
            trajectories, names, max_episodes, mass=mass, friction=friction, rewrap=profile == "challenge"
        )
        source = f"GraspM3 replays ({paths.portable(trajectories)})"
    else:
        objs = objects.builtin(list(object_names) if object_names else None)
        objs = objs.subset(objs.names[:1]) if first_object_only else objs
        episodes = builtin_episodes(objs, max_episodes, mass=mass, friction=friction)
        source = f"built-in shapes with scripted grasps ({objs.source})"
    used = sorted({e.object_index for e in episodes})
    objs = objs.subset([objs.names[i] for i in used])
    remap = {old: new for new, old in enumerate(used)}
    episodes = [replace(e, object_index=remap[e.object_index]) for e in episodes]
    ids = objs.register(engine)
    return Scenario(
        engine,
        hand_label,
        engine.describe_hand(),
        task_config,
        simulated_objects(engine, objs, ids),
        ids,
        episodes,
        source,
        noslip_iterations,
        hand,
        objs,
    )


def _merged(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``overrides`` applied section by section (nested dicts merge, other values replace)."""
    out = dict(base)
    for key, value in overrides.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def simulated_objects(engine: _native.Engine, objs: ObjectSet, ids: Sequence[int]) -> ObjectSet:
    """``objs`` (an ``objects.ObjectSet`` registered with ``engine`` under ``ids``) with each object's pieces
    replaced by the hulls the engine simulates (``engine.object_hulls``: simplified to ``object.hull_budget``),
    so MuJoCo collides with the same geometry and sums the same mass properties."""
    hulls = tuple(tuple(engine.object_hulls(i)) for i in ids)
    return ObjectSet(objs.names, hulls, objs.surface_points, objs.source, objs.file_scale)


def episode_batch(episodes: Sequence[Episode], engine_ids: Sequence[int]) -> dict[str, np.ndarray]:
    """The rapier engine's batch dict (docs/architecture.md) for ``episodes``; plans padded with their last
    frame."""
    n = len(episodes)
    length = max(len(e.plan) for e in episodes)
    plans = np.empty((n, length, 12))
    for i, e in enumerate(episodes):
        plans[i, : len(e.plan)] = e.plan
        plans[i, len(e.plan) :] = e.plan[-1]
    return {
        "object_id": np.array([engine_ids[e.object_index] for e in episodes], dtype=np.int64),
        "scale": np.array([e.scale for e in episodes]),
        "rotation": np.stack([e.rotation for e in episodes]),
        "reset_command": np.stack([e.reset_command for e in episodes]),
        "plans": plans,
        "lengths": np.array([len(e.plan) for e in episodes], dtype=np.int64),
        "mass": np.array([e.mass for e in episodes]),
        "friction": np.array([e.friction for e in episodes]),
    }


def _quantiles(x: np.ndarray) -> dict[str, float]:
    if len(x) == 0:
        return {"median": math.nan, "p90": math.nan, "max": math.nan}
    return {"median": float(np.median(x)), "p90": float(np.quantile(x, 0.9)), "max": float(np.max(x))}


def compare(labels: Sequence[str], rapier: dict[str, Any], mujoco: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-episode agreement of the two engines and the distribution of their differences.

    Episodes that diverged in either engine count as failed there (success = held = False) and are left
    out of the position statistics."""
    n = len(labels)
    r_ok = np.asarray(rapier["status"]) == 0
    m_ok = np.array([m["status"] == 0 for m in mujoco], dtype=bool)
    r_success = np.asarray(rapier["success"], dtype=bool) & r_ok
    r_held = np.asarray(rapier["held"], dtype=bool) & r_ok
    m_success = np.array([bool(m["success"]) for m in mujoco], dtype=bool) & m_ok
    m_held = np.array([bool(m["held"]) for m in mujoco], dtype=bool) & m_ok
    both = r_ok & m_ok
    final_r = np.asarray(rapier["final_obj_pos"], dtype=float)
    final_m = np.array([m["final_obj_pos"] for m in mujoco])
    settled_r = np.asarray(rapier["settled_pos"], dtype=float)
    settled_m = np.array([m["settled_pos"] for m in mujoco])
    final_diff = np.linalg.norm(final_r - final_m, axis=1)
    settle_dz = np.abs(settled_r[:, 2] - settled_m[:, 2])
    episodes = []
    for i in range(n):
        episodes.append(
            {
                "episode": labels[i],
                "rapier": {
                    "success": bool(r_success[i]),
                    "held": bool(r_held[i]),
                    "final_lift": float(rapier["final_lift"][i]),
                    "success_step": int(rapier["success_step"][i]),
                    "status_reason": rapier["status_reason"][i],
                },
                "mujoco": {
                    "success": bool(m_success[i]),
                    "held": bool(m_held[i]),
                    "final_lift": float(mujoco[i]["final_lift"]),
                    "success_step": int(mujoco[i]["success_step"]),
                    "status_reason": mujoco[i]["status_reason"],
                    "warnings": mujoco[i]["warnings"],
                },
                "final_pos_diff": float(final_diff[i]) if both[i] else None,
                "settled_dz": float(settle_dz[i]) if both[i] else None,
            }
        )
    return {
        "episodes": n,
        "success_agreement": float(np.mean(r_success == m_success)) if n else math.nan,
        "held_agreement": float(np.mean(r_held == m_held)) if n else math.nan,
        "success_rate": {
            "rapier": float(np.mean(r_success)) if n else math.nan,
            "mujoco": float(np.mean(m_success)) if n else math.nan,
        },
        "held_rate": {
            "rapier": float(np.mean(r_held)) if n else math.nan,
            "mujoco": float(np.mean(m_held)) if n else math.nan,
        },
        "success_only_rapier": int(np.sum(r_success & ~m_success)),
        "success_only_mujoco": int(np.sum(m_success & ~r_success)),
        "diverged": {"rapier": int(np.sum(~r_ok)), "mujoco": int(np.sum(~m_ok))},
        "final_pos_diff_m": _quantiles(final_diff[both]),
        "settled_dz_m": _quantiles(settle_dz[both]),
        "per_episode": episodes,
    }


def agreement_split(report: dict[str, Any], flags: Sequence[bool]) -> dict[str, dict[str, float]]:
    """Success agreement of ``compare``'s per-episode records on the episodes where ``flags`` is true and on
    the others (NaN for an empty group)."""
    mask = np.asarray(flags, dtype=bool)
    if mask.shape != (len(report["per_episode"]),):
        raise ValueError(f"flags: expected {len(report['per_episode'])} episode flags, got shape {mask.shape}")
    agree = np.array([e["rapier"]["success"] == e["mujoco"]["success"] for e in report["per_episode"]], dtype=bool)
    return {
        name: {"episodes": int(m.sum()), "success_agreement": float(agree[m].mean()) if m.any() else math.nan}
        for name, m in (("flagged", mask), ("others", ~mask))
    }


def has_euler_jump(episode: Episode) -> bool:
    """Whether the episode's commands (reset frame, then the plan) change a wrist Euler angle by more than π
    between two frames: the challenge's re-wrapped replays (task-spec §11.7), where the wrist spins a full turn
    through the grasp and the outcome hangs on details no two engines share."""
    return bool(graspm3.euler_jumps(np.vstack([episode.reset_command[None], episode.plan])[None]).any())


def stacked_trace(mujoco: Sequence[dict[str, Any]], key: str, rows: int, cols: int) -> np.ndarray:
    """The MuJoCo episodes' recorded ``key`` traces as one (E, rows, cols) array like the engine's, NaN after
    the row where an episode stopped (it diverged)."""
    out = np.full((len(mujoco), rows, cols), np.nan)
    for k, m in enumerate(mujoco):
        trace = np.asarray(m[key], dtype=float).reshape(-1, cols)[:rows]
        out[k, : len(trace)] = trace
    return out


def lifting_summary(
    joints: list[dict[str, Any]], batch: dict[str, np.ndarray], rapier: dict[str, Any], mujoco: Sequence[dict[str, Any]]
) -> dict[str, dict[str, float]]:
    """How each engine holds what it lifts (``replay.hold_metrics``: finger gap, hand–object normal force and
    deepest penetration over the hold frames), medians over that engine's successes; both runs recorded."""
    plans, lengths = batch["plans"], batch["lengths"]
    rows = plans.shape[1] + 1
    traces = {
        "rapier": (
            np.asarray(rapier["success"], dtype=bool) & (np.asarray(rapier["status"]) == 0),
            rapier["trace_joint_pos"],
            rapier["trace_contact"],
        ),
        "mujoco": (
            np.array([bool(m["success"]) and m["status"] == 0 for m in mujoco], dtype=bool),
            stacked_trace(mujoco, "trace_joint_pos", rows, len(joints)),
            stacked_trace(mujoco, "trace_contact", rows, 2),
        ),
    }
    return {
        engine: replay.hold_medians(replay.hold_metrics(joints, plans, lengths, joint_trace, contact_trace), ok)
        for engine, (ok, joint_trace, contact_trace) in traces.items()
    }


def format_report(report: dict[str, Any]) -> str:
    fp, sz = report["final_pos_diff_m"], report["settled_dz_m"]
    lines = [
        f"episodes: {report['episodes']}",
        f"success agreement: {report['success_agreement']:.1%}  (rapier {report['success_rate']['rapier']:.1%}, "
        f"MuJoCo {report['success_rate']['mujoco']:.1%}; only rapier {report['success_only_rapier']}, "
        f"only MuJoCo {report['success_only_mujoco']})",
        f"held agreement:    {report['held_agreement']:.1%}  (rapier {report['held_rate']['rapier']:.1%}, "
        f"MuJoCo {report['held_rate']['mujoco']:.1%})",
        f"diverged: rapier {report['diverged']['rapier']}, MuJoCo {report['diverged']['mujoco']}",
        f"final object position difference [mm]: median {1e3 * fp['median']:.1f}, p90 {1e3 * fp['p90']:.1f}, "
        f"max {1e3 * fp['max']:.1f}",
        f"settled height difference [mm]: median {1e3 * sz['median']:.2f}, p90 {1e3 * sz['p90']:.2f}, "
        f"max {1e3 * sz['max']:.2f}",
    ]
    split = report.get("euler_jump_split")
    if split and split["flagged"]["episodes"]:
        j, o = split["flagged"], split["others"]
        lines.append(
            f"plans with a 2π Euler jump (re-wrapped replays): {j['episodes']} episodes, success agreement "
            f"{j['success_agreement']:.1%}; the other {o['episodes']}: {o['success_agreement']:.1%}"
        )
    lift = report.get("while_lifting")
    if lift:
        r, m = lift["rapier"], lift["mujoco"]
        lines.append(
            f"while lifting (medians over each engine's successes): hand-object force rapier "
            f"{r['hold_force_N']:.0f} N / MuJoCo {m['hold_force_N']:.0f} N, penetration "
            f"{1e3 * r['hold_depth_m']:.1f} / {1e3 * m['hold_depth_m']:.1f} mm, finger gap "
            f"{r['finger_gap_rad']:.4f} / {m['finger_gap_rad']:.4f} rad"
        )
    return "\n".join(lines)


def run_crosscheck(scenario: Scenario, *, progress: bool = True, cache: MujocoCache | None = None) -> dict[str, Any]:
    """Runs every episode of ``scenario`` in both engines and compares them (``compare``), adding how each
    engine holds what it lifts (``lifting_summary``) and the agreement on plans with and without a 2π Euler
    jump (``has_euler_jump``). ``cache`` (a ``MujocoCache``) reuses MuJoCo episodes already run
    with the same inputs and stores the others."""
    from tqdm import tqdm

    batch = scenario.batch()
    rapier = scenario.engine.rollout(batch, record=np.ones(len(scenario.episodes), dtype=bool))
    mujoco = []
    for episode in tqdm(scenario.episodes, desc="MuJoCo", unit="episode", disable=not progress, file=sys.stderr):
        mujoco.append(
            scenario.run_mujoco(episode, record=True) if cache is None else cache.run(scenario, episode, True)
        )
    report = compare([e.label for e in scenario.episodes], rapier, mujoco)
    report["while_lifting"] = lifting_summary(scenario.hand_desc["joints"], batch, rapier, mujoco)
    report["euler_jump_split"] = agreement_split(report, [has_euler_jump(e) for e in scenario.episodes])
    report.update(
        source=scenario.source,
        hand=scenario.hand_label,
        profile=scenario.task_config.get("profile"),
        mujoco_step=scenario.task_config["timing"]["physics_dt"] / MJ_SUBSTEPS,
        mujoco_noslip_iterations=scenario.noslip_iterations,
    )
    if cache is not None:
        report["mujoco_cache"] = {"folder": str(cache.folder), "reused": cache.hits, "run": cache.misses}
    return report


def register(subparsers: argparse._SubParsersAction) -> None:
    """Adds ``dexwarp crosscheck``."""
    p = subparsers.add_parser(
        "crosscheck",
        help="run the same episodes in the rapier engine and in MuJoCo and compare the outcomes",
        description="Builds every episode's scene in both engines from the engine's own hand description, "
        "object pieces and task config, runs the same plans (GraspM3 replays: frames 1..69 after "
        "the reset frame 0; without data, the built-in shapes with scripted grasps), and reports "
        "per-episode success / held agreement and the distribution of final object-position "
        "differences.",
    )
    p.add_argument("--hand", help="hand URDF (default: the official URDF from the data folder, else the built-in hand)")
    p.add_argument("--meshdata", help="GraspM3-layout meshdata folder (with --trajectories)")
    p.add_argument("--trajectories", help="GraspM3 trajectories folder (with --meshdata)")
    p.add_argument("--objects", help="comma-separated object names (default: all)")
    p.add_argument("--max-episodes", type=int, default=8, help="episodes in total (default: 8)")
    p.add_argument("--profile", choices=engine_mod.PROFILES, default="physical", help="physics profile")
    p.add_argument(
        "--config", help='JSON overrides of the task config, e.g. \'{"contact": {"natural_frequency": 300}}\''
    )
    p.add_argument("--mass", type=float, help="object mass in kg (default: the config's)")
    p.add_argument("--friction", type=float, help="object friction (default: the config's)")
    p.add_argument(
        "--noslip-iterations",
        type=int,
        default=NOSLIP_ITERATIONS,
        metavar="N",
        help=f"MuJoCo noslip sweeps per step (default {NOSLIP_ITERATIONS}: friction that sticks inside its "
        "cone, as PhysX's and rapier's; 0: MuJoCo's soft friction, which creeps)",
    )
    p.add_argument(
        "--mujoco-cache",
        metavar="DIR",
        help="reuse MuJoCo episodes run before with exactly the same model, plan and task parameters "
        "(and store new ones): a sweep of rapier-only settings (contact, solver) runs MuJoCo once",
    )
    p.add_argument("--json", metavar="PATH", help="also write the full report (with every episode) as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    config = json.loads(args.config) if args.config else None
    if config is not None and not isinstance(config, dict):
        raise SystemExit("--config: expected a JSON object of overrides")
    names = [n.strip() for n in args.objects.split(",") if n.strip()] if args.objects else None
    try:
        scenario = make_scenario(
            hand=args.hand,
            meshdata=args.meshdata,
            trajectories=args.trajectories,
            object_names=names,
            max_episodes=args.max_episodes,
            profile=args.profile,
            config=config,
            mass=args.mass,
            friction=args.friction,
            noslip_iterations=args.noslip_iterations,
        )
    except (ValueError, FileNotFoundError, KeyError) as exc:
        raise SystemExit(f"dexwarp crosscheck: {exc}") from exc
    cache = None
    if args.mujoco_cache:
        try:
            cache = MujocoCache(args.mujoco_cache)
        except OSError as exc:
            raise SystemExit(f"dexwarp crosscheck: {exc}") from exc
    report = run_crosscheck(scenario, progress=not args.no_progress, cache=cache)
    print(
        f"{report['source']}; hand: {report['hand']}; profile: {report['profile']}; MuJoCo noslip iterations: "
        f"{report['mujoco_noslip_iterations']}"
    )
    if cache is not None:
        c = report["mujoco_cache"]
        print(f"MuJoCo cache {c['folder']}: {c['reused']} episodes reused, {c['run']} run")
    print(format_report(report))
    if args.json:
        print(f"report written to {write_json(report, args.json)}")
    return 0
