"""`dexwarp train`: one-step PPO of the warp policy over every training object in parallel (method.md §5).

One iteration, for the episodes of this rank (every training object × `envs_per_object` envs):

    engine.observe(batch)                    reset + warm-up → palm pose, object pose (settled); the engine
                                             keeps each world after warm-up (train.warmup_cache)
    obs = poses + frozen embedding           the embedding of the object's cloud at the episode's scale
    ã ~ π(· | obs), a = tanh(ã)              one decision per episode
    plans = warp_plans(demo, a, settled object position, reset command)
    engine.rollout(batch + plans)            open-loop replay from the kept worlds → success, held
    r = reward(success, held)                success ∧ held by default (§3)
    PPO update                               gradients / KL / advantage statistics all-reduced across ranks

Episodes: env e of object j in iteration i replays trajectory pool_j[(w·E + e) mod |pool_j|], w = i //
rotate_every (trajectory rotation, §5): the reset pose, scale and rotation of that trajectory.

Outputs in `out_dir`: metrics.csv, tb/ (TensorBoard), success.png, config.toml, checkpoint.pt (latest,
written atomically; weights, optimiser, learning rate, RNG states, iteration, config, demo and encoder
identity, train / held-out split; the demo, encoder, hand and data files as `paths.portable` references,
so a checkpoint holds no absolute path of this machine). `--resume checkpoint.pt` continues exactly where
it stopped.

The two halves of an episode, `observe` (reset + warm-up → what the policy sees) and `replay` (warp the
demo by an action → open-loop rollout), and the run set-up `setup_run` are shared by training, evaluation
and the Gymnasium environments (`gym_env`).

Launch scaling with torchrun: `torchrun --nproc_per_node N -m dexwarp_rs.cli train ...`; the episodes of
each iteration are split into N contiguous shards; only rank 0 writes files.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import logging
import math
import os
import random
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import torch.distributed as dist

from . import paths
from .config import ACTION_DIM, ConfigError, RunConfig, load_config
from .encoder import FrozenPointEncoder, load_encoder
from .policy import WarpPolicy, pose_observation
from .ppo import PPO, RolloutBatch, world

__all__ = [
    "CHECKPOINT_FORMAT",
    "warp_plans",
    "TrainingData",
    "load_training_data",
    "episode_schedule",
    "episode_reward",
    "engine_batch",
    "Observed",
    "observe",
    "replay",
    "EmbeddingCache",
    "RunSetup",
    "setup_run",
    "recorded_file",
    "Trainer",
    "load_checkpoint",
    "export_model",
    "register",
]

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "dexwarp-checkpoint/1"
CHECKPOINT_FILE = "checkpoint.pt"
MODEL_FORMAT = "dexwarp-model/1"
MODEL_FILE = "model.pt"


# ------------------------------------------------------------------------------------------------
# The demonstration (files: dexwarp_rs.demo)
# ------------------------------------------------------------------------------------------------
def warp_plans(demo: Any, actions: np.ndarray, object_pos: np.ndarray, reset_command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(plans (N, L, 12), lengths (N,)): `dexwarp_rs.warp_plans` of the demo for N actions (method.md §2–3)."""
    import dexwarp_rs

    return dexwarp_rs.warp_plans(
        demo.actions,
        demo.object_pos,
        demo.lift_onset,
        demo.wrist_offset,
        np.ascontiguousarray(actions, dtype=np.float64),
        np.ascontiguousarray(object_pos, dtype=np.float64),
        np.ascontiguousarray(reset_command, dtype=np.float64),
    )


DEMO_RECORD_FIELDS = ("identity", "path", "content")


def demo_record(demo: Any, path: str | os.PathLike[str]) -> dict:
    """What a checkpoint keeps of its demo: identity, file and the whole content (to rebuild it if moved).
    The file is recorded as a `paths.portable` reference: checkpoints are shipped to other machines."""
    return {"identity": demo.identity(), "path": paths.portable(path), "content": demo.to_json()}


def demo_from_record(record: dict) -> Any:
    """The checkpoint's demo: its file when that still holds the same demo, else the stored copy.
    `path` is a `paths.portable` reference, or an absolute path in checkpoints written before references."""
    from . import demo as demo_mod

    if not isinstance(record, dict):
        raise ValueError(f"checkpoint: demo record must be a dict, got {type(record).__name__}")
    missing = [k for k in DEMO_RECORD_FIELDS if k not in record]
    if missing:
        raise ValueError(f"checkpoint: demo record lacks field(s) {missing}")
    path = paths.resolve_ref(record["path"])  # None: a $DEXWARP_DATA reference on a machine without the data
    if path is not None and path.is_file():
        try:
            d = demo_mod.load(path)
        except (OSError, ValueError):
            d = None
        if d is not None and d.identity() == record["identity"]:
            return d
        log.warning("demo %s changed or is unreadable; using the copy stored in the checkpoint", path)
    content = dict(record["content"])
    content.pop("format", None)
    d = demo_mod.Demo(**content)
    if d.identity() != record["identity"]:
        raise ValueError(f"checkpoint: the stored demo does not match its identity {record['identity'][:12]}")
    return d


# ------------------------------------------------------------------------------------------------
# Objects and their trajectories
# ------------------------------------------------------------------------------------------------
@dataclass
class TrainingData:
    """The object set, each object's trajectories (reset command, scale, rotation) and the split."""

    objects: Any  # objects.ObjectSet
    reset_command: dict[str, np.ndarray]  # name → (B, 12): frame 0 of each trajectory
    scale: dict[str, np.ndarray]  # name → (B,)
    rotation: dict[str, np.ndarray]  # name → (B, 3, 3)
    train: tuple[str, ...]
    held_out: tuple[str, ...]
    meshdata: str
    trajectories: str

    def trajectory_count(self, name: str) -> int:
        return int(self.scale[name].shape[0])


def default_sources() -> tuple[Path, Path]:
    """(meshdata, episodes) of the built-in objects: assets/objects/{meshdata,episodes}."""
    root = paths.assets_dir() / "objects"
    return root / "meshdata", root / "episodes"


def _episode_files(folder: Path) -> dict[str, Path]:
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
    from . import data, shapes

    if path.suffix == ".npy":
        t = data.load_trajectories(path)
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
) -> TrainingData:
    """Objects with both meshdata and a trajectory (or episode) file; empty paths = the built-in objects.

    `names` empty = every object with a trajectory file. `held_out` objects are loaded but not trained on;
    without an explicit `held_out` or `names`, `held_out_count` objects are held out: the last names (sorted)
    when `split_seed` is -1, else a seeded random draw by object (`held_out_split`).
    """
    from . import objects

    builtin_mesh, builtin_traj = default_sources()
    mesh_dir = Path(meshdata) if meshdata else builtin_mesh
    traj_dir = Path(trajectories) if trajectories else builtin_traj
    files = _episode_files(traj_dir)
    if names:
        missing = [n for n in names if n not in files]
        if missing:
            raise ValueError(f"objects: no trajectory file in {traj_dir} for {missing}")
        chosen = list(names) + [n for n in held_out if n not in names]
    else:
        chosen = list(files)
    if not chosen:
        raise ValueError(f"{traj_dir}: no trajectory files (<object>.npy or <object>.npz)")
    unknown = [n for n in held_out if n not in files]
    if unknown:
        raise ValueError(f"train.held_out: no trajectory file in {traj_dir} for {unknown}")
    if held_out:
        held = tuple(held_out)
    elif held_out_count and not names:  # an explicit object list is used as given
        if held_out_count >= len(chosen):
            raise ValueError(f"train.held_out_count: {held_out_count} would leave no training object of {len(chosen)}")
        held = held_out_split(chosen, held_out_count, split_seed)
    else:
        held = ()
    object_set = objects.from_graspm3(mesh_dir, chosen) if meshdata else objects.builtin(chosen)
    reset, scale, rot = {}, {}, {}
    for name in chosen:
        reset[name], scale[name], rot[name] = _read_episodes(files[name], canonicalise)
    train = tuple(n for n in chosen if n not in held)
    return TrainingData(object_set, reset, scale, rot, train, held, str(mesh_dir.resolve()), str(traj_dir.resolve()))


def held_out_split(names: list[str] | tuple[str, ...], count: int, seed: int) -> tuple[str, ...]:
    """`count` held-out objects of `names`: the last ones sorted (seed -1), else drawn by a seeded
    permutation of the sorted names, so a split depends on the seed and the set of names only."""
    ordered = sorted(names)
    if seed < 0:
        return tuple(ordered[len(ordered) - count :])
    pick = np.random.default_rng(seed).permutation(len(ordered))[:count]
    return tuple(ordered[i] for i in sorted(pick))


def episode_schedule(train: tuple[str, ...], counts: dict[str, int], iteration: int, envs_per_object: int, rotate_every: int, pool: int) -> list[tuple[str, int]]:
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


def engine_batch(data: TrainingData, object_ids: dict[str, int], episodes: list[tuple[str, int]], mass: np.ndarray | float, friction: np.ndarray | float) -> dict[str, np.ndarray]:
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


@dataclass
class Observed:
    """One `observe` of a list of episodes: what the policy sees of them (with the embeddings of an
    `EmbeddingCache`) and what `replay` needs to warp and replay the demo for them."""

    episodes: list[tuple[str, int]]
    batch: dict[str, np.ndarray]  # the engine batch (engine_batch), no plans
    pose: np.ndarray  # (N, 14) pose_observation of the warm-up palm and object poses
    settled: np.ndarray  # (N, 3) settled object positions: where each warped track is anchored (§2)


def observe(engine: Any, data: TrainingData, object_ids: dict[str, int], episodes: list[tuple[str, int]], mass: np.ndarray | float, friction: np.ndarray | float, num_threads: int | None = None) -> Observed:
    """Reset + warm-up of `episodes` (engine.observe): the first half of an episode, shared by training,
    evaluation and the Gymnasium environment so that all three see and replay exactly the same thing.

    The engine keeps the world after each warm-up (its warm-up cache, `train.warmup_cache` entries), so
    `replay` of these episodes continues from it instead of simulating the reset and warm-up again, with
    bitwise the results of a rollout from scratch; an episode observed again (a later iteration of its
    rotation window) is not warmed up again either."""
    batch = engine_batch(data, object_ids, episodes, mass, friction)
    obs = engine.observe(batch, num_threads=num_threads)
    pose = pose_observation(obs["palm_pose0"], obs["obj_pose0"])
    settled = np.asarray(obs["obj_pose0"], dtype=np.float64)[:, :3].copy()
    return Observed(list(episodes), batch, pose, settled)


def replay(engine: Any, demo: Any, observed: Observed, actions: np.ndarray, num_threads: int | None = None, early_stop: bool = False) -> dict[str, Any]:
    """The second half: warp the demo by `actions` (N, 12) ∈ [−1, 1] at the observed settled positions and
    replay the plans open loop (engine.rollout, from the worlds `observe` left in the engine's warm-up
    cache); the engine's result (success, held, status, ...). `early_stop`: the engine's early stop
    (`train.early_stop`)."""
    actions = np.asarray(actions, dtype=np.float64)
    if actions.shape != (len(observed.episodes), ACTION_DIM):
        raise ValueError(f"actions: expected shape ({len(observed.episodes)}, {ACTION_DIM}), got {actions.shape}")
    plans, lengths = warp_plans(demo, actions, observed.settled, observed.batch["reset_command"])
    return engine.rollout(dict(observed.batch, plans=plans, lengths=lengths), early_stop=early_stop, num_threads=num_threads)


class EmbeddingCache:
    """The frozen embedding of each (object, trajectory) cloud at the trajectory's scale, computed once."""

    def __init__(self, encoder: FrozenPointEncoder, data: TrainingData):
        self.encoder = encoder
        self.data = data
        self._cache: dict[tuple[str, int], torch.Tensor] = {}

    def __call__(self, episodes: list[tuple[str, int]]) -> torch.Tensor:
        missing = [e for e in dict.fromkeys(episodes) if e not in self._cache]
        if missing:
            clouds = np.stack([self.data.objects.point_cloud(name, n=self.encoder.num_points, scale=float(self.data.scale[name][t])) for name, t in missing])
            for key, row in zip(missing, self.encoder.embed(clouds)):
                self._cache[key] = row
        return torch.stack([self._cache[e] for e in episodes])


def episode_reward(result: dict[str, np.ndarray], kind: str) -> np.ndarray:
    """r ∈ {0, 1} per episode: "success", "held" or "success_and_held" (§3). Diverged episodes give 0."""
    success = np.asarray(result["success"], dtype=bool)
    held = np.asarray(result["held"], dtype=bool)
    r = {"success": success, "held": held, "success_and_held": success & held}[kind]
    ok = np.asarray(result.get("status", np.zeros(len(r), np.uint8))) == 0
    return (r & ok).astype(np.float64)


# ------------------------------------------------------------------------------------------------
# Checkpoints
# ------------------------------------------------------------------------------------------------
def atomic_torch_save(obj: Any, path: Path) -> None:
    """Write through a temporary file and `os.replace`, so a crash never leaves a truncated checkpoint."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | os.PathLike[str], allow_model: bool = False) -> dict:
    """A training checkpoint; with `allow_model`, also an exported model (`export_model`: the same record
    without optimiser and RNG states, enough to evaluate but not to resume)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # several torch/pickle error types for a foreign or corrupt file
        raise ValueError(f"{path}: not a readable checkpoint: {e}") from None
    fmt = ckpt.get("format") if isinstance(ckpt, dict) else None
    if fmt == MODEL_FORMAT and not allow_model:
        raise ValueError(f"{path}: an exported model (no optimiser or RNG state) cannot be resumed; resume from the run's {CHECKPOINT_FILE}")
    if fmt not in (CHECKPOINT_FORMAT, MODEL_FORMAT):
        raise ValueError(f"{path}: not a dexwarp checkpoint (expected format {CHECKPOINT_FORMAT!r})")
    return ckpt


def recorded_file(ref: str | os.PathLike[str] | None) -> Path | None:
    """The file or folder a checkpoint records (`encoder.path`, `hand_path`, `data.*`, `demo.path`: a
    `paths.portable` reference, or an absolute path in checkpoints written before references) on this
    machine, when it exists there; else None."""
    if not ref:
        return None
    path = paths.resolve_ref(ref)
    return path if path is not None and path.exists() else None


# What an exported model keeps of a checkpoint: everything evaluation reads, no optimiser or RNG state.
MODEL_KEYS = ("iteration", "policy", "lr", "config", "demo", "encoder", "split", "data", "hand", "hand_path", "profile", "world_size", "versions")
# The run's files shipped next to an exported model.
RUN_FILES = ("config.toml", "metrics.csv", "success.png", "train.log")


def export_model(checkpoint: str | os.PathLike[str], out_dir: str | os.PathLike[str]) -> Path:
    """Write `out_dir/model.pt` (the checkpoint's weights and records without optimiser and RNG states: a
    third of the size) and copy the run's config, metrics, curve and log beside it."""
    ckpt = load_checkpoint(checkpoint)
    model = {k: ckpt[k] for k in MODEL_KEYS if k in ckpt}
    model["format"] = MODEL_FORMAT
    model["exported_from"] = {"checkpoint": Path(checkpoint).name, "iteration": int(ckpt["iteration"])}
    out = Path(out_dir)
    path = out / MODEL_FILE
    atomic_torch_save(model, path)
    run_dir = Path(checkpoint).resolve().parent
    for name in RUN_FILES:
        if (run_dir / name).is_file():
            shutil.copyfile(run_dir / name, out / name)
    return path


def _numpy_state_to_plain(state: dict) -> dict:
    """numpy's legacy MT19937 state with its key array as a list (checkpoints load with weights_only)."""
    inner = dict(state["state"], key=[int(k) for k in state["state"]["key"]])
    return dict(state, state=inner)


def _numpy_state_from_plain(state: dict) -> dict:
    inner = dict(state["state"], key=np.asarray(state["state"]["key"], dtype=np.uint32))
    return dict(state, state=inner)


def _rng_state(action_generator: torch.Generator) -> dict:
    return {
        "torch": torch.get_rng_state(),
        "numpy": _numpy_state_to_plain(np.random.get_state(legacy=False)),
        "python": random.getstate(),
        "action": action_generator.get_state(),
    }


def _set_rng_state(state: dict, action_generator: torch.Generator) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(_numpy_state_from_plain(state["numpy"]))
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    action_generator.set_state(state["action"])


# ------------------------------------------------------------------------------------------------
# The trainer
# ------------------------------------------------------------------------------------------------
CSV_FIELDS = (
    "iteration", "episodes", "success_rate", "held_rate", "reward_mean", "diverged",
    "policy_loss", "value_loss", "kl", "kl_analytic", "kl_k3", "clip_fraction", "grad_norm",
    "lr", "sigma_mean", "adv_mean", "adv_std", "nonfinite_skips", "nonfinite_skips_total",
    "rotation_window", "sim_seconds", "learn_seconds", "episodes_per_second",
)  # fmt: skip


@dataclass
class RunSetup:
    """What a run simulates (`setup_run`): shared by `Trainer` and `gym_env`, so both simulate the same thing."""

    data: TrainingData
    demo: Any
    demo_path: str  # the demo file on this machine (recorded in checkpoints as a portable reference)
    encoder: FrozenPointEncoder
    engine: Any
    object_ids: dict[str, int]  # object name → engine id, every object of `data` registered
    hand_path: Path
    hand_label: str
    profile: str


def setup_run(cfg: RunConfig, resume: dict | None = None, engine_factory: Callable[..., Any] | None = None) -> RunSetup:
    """Load the data, demo and encoder of a run config (from the checkpoint's records when resuming) and make
    its engine with every object registered.

    Hand: train.hand, else the hand the demo was verified with (method.md §1: the demo must lift its object
    in this engine), else paths.resolve_hand's default. Profile: train.profile or the demo's.
    """
    from . import demo as demo_mod

    tc = cfg.train
    data = load_training_data(tc.meshdata, tc.trajectories, tc.objects, tc.held_out, tc.held_out_count, tc.canonicalise, tc.split_seed)
    if resume is not None and list(resume["split"]["train"]) != list(data.train):
        raise ValueError(f"resume: the checkpoint trained on {resume['split']['train']}, the data now gives {list(data.train)}")

    if resume is not None:
        demo = demo_from_record(resume["demo"])
        # The file on this machine: a portable reference resolved here (it is made portable again on save).
        here = paths.resolve_ref(resume["demo"]["path"])
        demo_path = str(here) if here is not None else str(resume["demo"]["path"])
    else:
        demo_path = str(tc.demo or demo_mod.builtin_demo_path())
        demo = demo_mod.load(demo_path)

    if tc.encoder:
        enc_path = tc.encoder
    elif resume is not None:
        enc_path = paths.locate_encoder(resume["encoder"]["path"])
    else:
        enc_path = paths.builtin_encoder()
    encoder = load_encoder(enc_path)
    if resume is not None and encoder.identity != resume["encoder"]["identity"]:
        raise ValueError(f"encoder {enc_path} is not the one the checkpoint was trained with (identity {encoder.identity[:12]} vs {resume['encoder']['identity'][:12]})")

    if engine_factory is None:
        from . import engine as engine_mod

        engine_factory = engine_mod.make_engine
    demo_hand = paths.locate_hand(getattr(demo, "hand", ""))  # verified with it (method.md §1)
    hand_path, _ = paths.resolve_hand(tc.hand or demo_hand)
    profile = tc.profile or getattr(demo, "profile", "") or "physical"
    engine, hand_label = engine_factory(str(hand_path), {"profile": profile})
    engine.set_warmup_cache(tc.warmup_cache)
    if getattr(demo, "hand", "") and (demo_hand is None or Path(demo_hand).resolve() != Path(hand_path).resolve()):
        log.warning("the demo was verified with %s but training simulates %s", demo.hand, hand_label)
    object_ids = dict(zip(data.objects.names, data.objects.register(engine)))
    return RunSetup(data, demo, demo_path, encoder, engine, object_ids, hand_path, hand_label, profile)


class Trainer:
    """Holds everything of one run; `run()` trains up to `cfg.train.iterations`."""

    def __init__(
        self,
        cfg: RunConfig,
        resume: dict | None = None,
        progress: bool = True,
        lr_override: float | None = None,
        engine_factory: Callable[..., Any] | None = None,
    ):
        self.cfg = cfg.validate()
        self.rank, self.world_size = world()
        self.device = _device(cfg.train.device)
        self.progress = progress and self.rank == 0
        tc = cfg.train
        self.out_dir = Path(tc.out_dir)

        # Data, demo, encoder, engine: from the checkpoint's record when resuming.
        setup = setup_run(cfg, resume, engine_factory)
        self.data, self.demo, self.demo_path, self.encoder = setup.data, setup.demo, setup.demo_path, setup.encoder
        self.engine, self.object_ids = setup.engine, setup.object_ids
        self.hand_path, self.hand_label, self.profile = setup.hand_path, setup.hand_label, setup.profile
        self.embed = EmbeddingCache(self.encoder, self.data)

        torch.manual_seed(tc.seed)
        np.random.seed(tc.seed)
        random.seed(tc.seed)
        self.policy = WarpPolicy(cfg.policy, self.encoder.latent_dim).to(self.device)
        self.ppo = PPO(self.policy, cfg.ppo, seed=tc.seed)
        # Action noise: independent per rank (each rank samples its own episodes).
        self.action_generator = torch.Generator().manual_seed(int(np.random.SeedSequence([tc.seed, self.rank]).generate_state(1)[0]))
        self.iteration = 0
        if resume is not None:
            self._restore(resume)
        if lr_override is not None:
            self.ppo.set_lr(lr_override)
        per_rank = len(self._episodes(self.iteration))
        if 0 < tc.warmup_cache < per_rank:
            log.warning("train.warmup_cache = %d < %d episodes per iteration: part of the warm-ups are simulated twice", tc.warmup_cache, per_rank)

    def _restore(self, ckpt: dict) -> None:
        self.policy.load_state_dict(ckpt["policy"])
        self.ppo.load_state_dict(ckpt["ppo"])
        self.iteration = int(ckpt["iteration"])
        states = ckpt["rng"]
        if len(states) != self.world_size:
            log.warning("resume: the checkpoint was written by %d ranks, this run has %d; action noise is re-seeded (not an exact continuation)", len(states), self.world_size)
        else:
            _set_rng_state(states[self.rank], self.action_generator)

    # -- episodes ----------------------------------------------------------------------------------
    def _episodes(self, iteration: int) -> list[tuple[str, int]]:
        tc = self.cfg.train
        counts = {n: self.data.trajectory_count(n) for n in self.data.train}
        all_eps = episode_schedule(self.data.train, counts, iteration, tc.envs_per_object, tc.rotate_every, tc.trajectory_pool)
        if len(all_eps) < self.world_size:
            raise ValueError(f"{len(all_eps)} episodes per iteration cannot be shared by {self.world_size} ranks")
        shards = np.array_split(np.arange(len(all_eps)), self.world_size)
        return [all_eps[i] for i in shards[self.rank]]

    # -- one iteration -----------------------------------------------------------------------------
    def step(self) -> dict[str, float]:
        tc = self.cfg.train
        episodes = self._episodes(self.iteration)
        t0 = time.perf_counter()
        observed = observe(self.engine, self.data, self.object_ids, episodes, tc.mass, tc.friction, num_threads=tc.num_threads or None)
        t1 = time.perf_counter()
        pose = torch.as_tensor(observed.pose, dtype=torch.get_default_dtype()).to(self.device)
        emb = self.embed(episodes).to(self.device, pose.dtype)
        sample = self.policy.act(pose, emb, generator=self.action_generator)
        t2 = time.perf_counter()
        result = replay(self.engine, self.demo, observed, sample.action.double().cpu().numpy(), num_threads=tc.num_threads or None, early_stop=tc.early_stop)
        reward = episode_reward(result, tc.reward)
        t3 = time.perf_counter()
        metrics = self.ppo.update(RolloutBatch.from_sample(pose, emb, sample, torch.as_tensor(reward, dtype=pose.dtype).to(self.device)))
        t4 = time.perf_counter()

        counts = torch.tensor(
            [len(episodes), float(np.sum(result["success"])), float(np.sum(result["held"])), float(reward.sum()), float(np.sum(np.asarray(result["status"]) != 0))],
            dtype=torch.float64,
            device=self.device,
        )
        timing = torch.tensor([t1 - t0 + t3 - t2, t2 - t1 + t4 - t3], dtype=torch.float64, device=self.device)
        if self.world_size > 1:
            dist.all_reduce(counts)
            dist.all_reduce(timing, op=dist.ReduceOp.MAX)
        n = counts[0].item()
        sim, learn = timing.tolist()
        self.iteration += 1
        return dict(
            metrics,
            iteration=float(self.iteration),
            episodes=n,
            success_rate=counts[1].item() / n,
            held_rate=counts[2].item() / n,
            reward_mean=counts[3].item() / n,
            diverged=counts[4].item(),
            rotation_window=float((self.iteration - 1) // tc.rotate_every),
            sim_seconds=sim,
            learn_seconds=learn,
            episodes_per_second=n / max(sim + learn, 1e-9),
        )

    # -- files -------------------------------------------------------------------------------------
    def checkpoint(self) -> dict:
        states = [_rng_state(self.action_generator)]
        if self.world_size > 1:
            gathered: list[Any] = [None] * self.world_size
            dist.all_gather_object(gathered, states[0])
            states = gathered
        return {
            "format": CHECKPOINT_FORMAT,
            "iteration": self.iteration,
            "policy": self.policy.state_dict(),
            "ppo": self.ppo.state_dict(),
            "lr": self.ppo.lr,
            "rng": states,
            "config": self.cfg.to_dict(),
            "demo": demo_record(self.demo, self.demo_path),
            # Files as paths.portable references (checkpoints and models are shipped; readers resolve_ref them).
            "encoder": {"path": paths.portable(self.encoder.source), "identity": self.encoder.identity, "latent_dim": self.encoder.latent_dim},
            "split": {"train": list(self.data.train), "held_out": list(self.data.held_out)},
            "data": {"meshdata": paths.portable(self.data.meshdata), "trajectories": paths.portable(self.data.trajectories)},
            "hand": paths.portable_label(self.hand_label),
            "hand_path": paths.portable(self.hand_path),
            "profile": self.profile,
            "world_size": self.world_size,
            "versions": {"torch": str(torch.__version__), "numpy": str(np.__version__)},
        }

    def save_checkpoint(self) -> Path | None:
        ckpt = self.checkpoint()  # collective when distributed: every rank calls it
        if self.rank != 0:
            return None
        path = self.out_dir / CHECKPOINT_FILE
        atomic_torch_save(ckpt, path)
        return path

    def run(self) -> list[dict[str, float]]:
        from tqdm import tqdm

        tc = self.cfg.train
        logger = _MetricsLog(self.out_dir, self.iteration, enabled=self.rank == 0)
        if self.rank == 0:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            (self.out_dir / "config.toml").write_text(self.cfg.to_toml())
        history: list[dict[str, float]] = []
        bar = tqdm(total=tc.iterations, initial=self.iteration, desc="train", unit="it", disable=not self.progress)
        try:
            while self.iteration < tc.iterations:
                m = self.step()
                history.append(m)
                logger.write(m)
                bar.update(1)
                bar.set_postfix(success=f"{m['success_rate']:.3f}", kl=f"{m['kl']:.4f}", lr=f"{m['lr']:.1e}", eps_s=f"{m['episodes_per_second']:.1f}")
                if self.iteration % tc.checkpoint_every == 0 or self.iteration == tc.iterations:
                    self.save_checkpoint()
                    logger.plot()
        finally:
            bar.close()
            logger.close()
        return history


class _MetricsLog:
    """metrics.csv (rows beyond a resumed iteration are dropped), TensorBoard scalars and success.png."""

    def __init__(self, out_dir: Path, start_iteration: int, enabled: bool):
        self.enabled = enabled
        self.out_dir = out_dir
        self.rows: list[dict[str, str]] = []
        self.writer = None
        if not enabled:
            return
        out_dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = out_dir / "metrics.csv"
        if start_iteration > 0 and self.csv_path.is_file():
            with self.csv_path.open(newline="") as fh:
                self.rows = [r for r in csv.DictReader(fh) if float(r["iteration"]) <= start_iteration]
        with self.csv_path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, CSV_FIELDS)
            w.writeheader()
            w.writerows(self.rows)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(out_dir / "tb"), purge_step=start_iteration + 1 if start_iteration else None)
        except ImportError:  # tensorboard is a declared dependency; keep training if an install lacks it
            log.warning("tensorboard is not installed: no TensorBoard logs")

    def write(self, m: dict[str, float]) -> None:
        if not self.enabled:
            return
        row = {k: f"{m[k]:.6g}" if k != "iteration" else str(int(m[k])) for k in CSV_FIELDS}
        self.rows.append(row)
        with self.csv_path.open("a", newline="") as fh:
            csv.DictWriter(fh, CSV_FIELDS).writerow(row)
        if self.writer is not None:
            step = int(m["iteration"])
            for k in CSV_FIELDS[1:]:
                if math.isfinite(m[k]):
                    self.writer.add_scalar(f"train/{k}", m[k], step)
            self.writer.flush()

    def plot(self) -> None:
        if not self.enabled or not self.rows:
            return
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        it = [int(r["iteration"]) for r in self.rows]
        fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
        for key, label, style in (("success_rate", "success", "-"), ("held_rate", "held", "-"), ("reward_mean", "reward", "--")):
            ax.plot(it, [float(r[key]) for r in self.rows], style, label=label)
        ax.set_xlabel("iteration")
        ax.set_ylabel("rate (sampled actions)")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
        ax.set_title("dexwarp train")
        fig.tight_layout()
        tmp = self.out_dir / ".success.png.tmp"
        fig.savefig(tmp, format="png")
        plt.close(fig)
        os.replace(tmp, self.out_dir / "success.png")

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


# ------------------------------------------------------------------------------------------------
# Distributed launch (torchrun)
# ------------------------------------------------------------------------------------------------
def _device(name: str) -> torch.device:
    """cpu, or this rank's GPU (torchrun's LOCAL_RANK) for "cuda"."""
    if name == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise ValueError("train.device = 'cuda' but torch sees no CUDA device")
    return torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))


def _init_distributed(device: str) -> bool:
    """Join the process group torchrun describes (WORLD_SIZE > 1): gloo for CPU networks, NCCL for GPUs.
    Returns whether this call initialised it."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1 or dist.is_initialized():
        return False
    if device == "cuda":
        torch.cuda.set_device(_device(device))
    dist.init_process_group("nccl" if device == "cuda" else "gloo")
    return True


# ------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------
def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the warp policy with one-step PPO",
        description="Train the warp policy (method.md §4–5). With no arguments: the built-in objects, hand, demo and encoder.",
    )
    p.add_argument("--config", metavar="TOML", help="run config (tables [policy], [ppo], [train], ...)")
    p.add_argument("--out", metavar="DIR", help="output directory (train.out_dir, default runs/train)")
    p.add_argument("--resume", metavar="CHECKPOINT", help="continue a run exactly from its checkpoint")
    p.add_argument("--iterations", type=int, help="total iterations (train.iterations); with --resume, extends the run")
    p.add_argument("--envs-per-object", type=int, help="train.envs_per_object")
    p.add_argument("--meshdata", metavar="DIR", help="GraspM3-layout meshdata folder (train.meshdata)")
    p.add_argument("--trajectories", metavar="DIR", help="trajectories: GraspM3 <object>.npy or built-in <object>.npz (train.trajectories)")
    p.add_argument("--objects", nargs="+", metavar="NAME", help="training objects (train.objects)")
    p.add_argument("--held-out", nargs="+", metavar="NAME", help="objects kept out of training (train.held_out)")
    p.add_argument("--demo", metavar="JSON", help="demo file (train.demo)")
    p.add_argument("--encoder", metavar="PT", help="encoder weights (train.encoder)")
    p.add_argument("--hand", metavar="URDF", help="hand URDF (train.hand)")
    p.add_argument("--seed", type=int, help="train.seed")
    p.add_argument("--device", choices=("cpu", "cuda"), help="where the networks run (train.device)")
    p.add_argument("--lr", type=float, help="set the learning rate now (e.g. on resume: the rate the controller settled on)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_train)

    e = subparsers.add_parser(
        "export-model",
        help="write a run's checkpoint as a model to ship (weights, config, log; no optimiser state)",
        description="Write OUT/model.pt from a training checkpoint (without optimiser and RNG states) and copy the run's "
        "config.toml, metrics.csv, success.png and train.log beside it. `dexwarp eval --checkpoint OUT/model.pt` evaluates it.",
    )
    e.add_argument("checkpoint", metavar="CHECKPOINT", help="a run's checkpoint.pt")
    e.add_argument("out", metavar="OUT", help="folder to write (created)")
    e.set_defaults(func=_run_export)


def _run_export(args: argparse.Namespace) -> int:
    path = export_model(args.checkpoint, args.out)
    print(f"wrote {path} ({path.stat().st_size / 2**20:.1f} MiB)")
    return 0


def _cli_config(args: argparse.Namespace, resume: dict | None) -> RunConfig:
    if resume is not None:
        if args.config:
            raise ConfigError("--config and --resume: a resumed run keeps its checkpoint's config")
        cfg = RunConfig.from_dict(resume["config"], source=f"checkpoint {args.resume}")
        # --encoder stays allowed: weights that moved are accepted when their identity matches.
        fixed = {"meshdata": args.meshdata, "trajectories": args.trajectories, "objects": args.objects, "held_out": args.held_out, "demo": args.demo, "envs_per_object": args.envs_per_object, "seed": args.seed}
        given = [k for k, v in fixed.items() if v is not None]
        if given:
            raise ConfigError(f"--resume: {', '.join('--' + g.replace('_', '-') for g in given)} cannot change a resumed run")
    else:
        cfg = load_config(args.config)
    overrides = {
        "out_dir": args.out,
        "iterations": args.iterations,
        "envs_per_object": args.envs_per_object,
        "meshdata": args.meshdata,
        "trajectories": args.trajectories,
        "objects": tuple(args.objects) if args.objects else None,
        "held_out": tuple(args.held_out) if args.held_out else None,
        "demo": args.demo,
        "encoder": args.encoder,
        "hand": args.hand,
        "seed": args.seed,
        "device": args.device,
    }
    cfg.train = dataclasses.replace(cfg.train, **{k: v for k, v in overrides.items() if v is not None})
    return cfg.validate()


def _run_train(args: argparse.Namespace) -> int:
    resume = load_checkpoint(args.resume) if args.resume else None
    cfg = _cli_config(args, resume)
    started_dist = _init_distributed(cfg.train.device)
    try:
        trainer = Trainer(cfg, resume=resume, progress=not args.quiet, lr_override=args.lr)
        if trainer.rank == 0:
            tc = cfg.train
            print(
                f"dexwarp train: {len(trainer.data.train)} objects × {tc.envs_per_object} envs = "
                f"{len(trainer.data.train) * tc.envs_per_object} episodes per iteration on {trainer.world_size} rank(s), "
                f"{tc.iterations} iterations (from {trainer.iteration}); held out: {', '.join(trainer.data.held_out) or 'none'}\n"
                f"  hand: {trainer.hand_label}; profile {trainer.profile}; demo: {paths.portable(trainer.demo_path)}; "
                f"encoder {trainer.encoder.identity[:12]} ({paths.portable(trainer.encoder.source)}); lr {trainer.ppo.lr:.2e}; out: {tc.out_dir}"
            )
        start = time.perf_counter()
        history = trainer.run()
        if trainer.rank == 0:
            took = time.perf_counter() - start
            if history:
                last = history[-1]
                print(f"trained {trainer.iteration} iterations ({len(history)} now, {took:.0f} s): success {last['success_rate']:.3f}, held {last['held_rate']:.3f}, lr {last['lr']:.2e}")
            print(f"checkpoint: {Path(cfg.train.out_dir) / CHECKPOINT_FILE}")
        return 0
    finally:
        if started_dist:
            dist.destroy_process_group()
