"""`dexwarp train`: one-step PPO of the warp policy over every training object in parallel (method.md §5).

One iteration, for the episodes of this rank (every training object × `envs_per_object` envs):

    engine.observe(batch)                    reset + warm-up → palm pose, object pose (settled); the engine
                                             keeps each world after warm-up (train.warmup_cache)
    obs = poses + frozen embedding           the embedding of the object's cloud at the episode's scale
    ã ~ π(· | obs), a = tanh(ã)              one decision per episode
    plans = episodes.warp_plans(demo, a, settled object position, reset command)
    engine.rollout(batch + plans)            open-loop replay from the kept worlds → success, held
    r = reward(success, held)                success ∧ held by default (§3)
    PPO update                               gradients / KL / advantage statistics all-reduced across ranks

Episodes: env e of object j in iteration i replays trajectory pool_j[(w·E + e) mod |pool_j|], w = i //
rotate_every (trajectory rotation, §5): the reset pose, scale and rotation of that trajectory.

Objects: the built-in ones (or `train.meshdata` / `train.trajectories`) and mesh files (`train.meshes`,
`--mesh`: episodes generated as for the built-in shapes, `shapes.mesh_objects`). Physics: the engine's, with the
TaskConfig overrides of `train.task_config` (`--task-config`); mass and friction are its `object.default_mass` /
`default_friction` unless `train.mass` / `train.friction` are set.

Outputs in `out_dir`: metrics.csv, tb/ (TensorBoard), success.png, config.toml, checkpoint.pt (latest,
written atomically; its contents: `checkpoint`). `--resume checkpoint.pt` continues exactly where it stopped,
also after a SIGKILL at any point: the checkpoint holds every RNG and optimiser state, and metrics.csv is cut
back to the checkpoint's iterations (tests/test_resume_after_kill.py).

The two halves of an episode, `episodes.observe` (reset + warm-up → what the policy sees) and
`episodes.replay` (warp the demo by an action → open-loop rollout), and the run set-up `setup_run` here are
shared by training, evaluation and the Gymnasium environments (`gym_env`).

Launch scaling with torchrun: `torchrun --nproc_per_node N -m dexwarp_rs.cli train ...`; the episodes of
each iteration are split into N contiguous shards; only rank 0 writes files.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import logging
import math
import os
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from .. import _native
from ..core import engine as engine_mod
from ..core import paths
from ..core.config import TRAIN_DYNAMICS, ConfigError, RunConfig, load_config
from ..core.engine import EngineFactory
from ..data import demo as demo_mod
from ..data import shapes
from ..data.demo import Demo
from ..data.episodes import (
    TrainingData,
    episode_reward,
    episode_schedule,
    load_training_data,
    observe,
    replay,
    training_physics,
)
from .checkpoint import (
    CHECKPOINT_FILE,
    CHECKPOINT_FORMAT,
    atomic_torch_save,
    atomic_write_text,
    checkpoint_file,
    demo_from_record,
    demo_record,
    export_model,
    load_checkpoint,
    recorded_file,
)
from .encoder import EmbeddingCache, FrozenPointEncoder, load_encoder
from .policy import WarpPolicy
from .ppo import PPO, RolloutBatch, world

__all__ = [
    "CSV_FIELDS",
    "RunSetup",
    "setup_run",
    "Trainer",
    "register",
]

log = logging.getLogger(__name__)
# torch's own thread count at import, for train.torch_threads = 0.
TORCH_DEFAULT_THREADS = torch.get_num_threads()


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
    demo: Demo
    demo_path: str  # the demo file on this machine (recorded in checkpoints as a portable reference)
    encoder: FrozenPointEncoder
    engine: _native.Engine
    object_ids: dict[str, int]  # object name → engine id, every object of `data` registered
    hand_path: Path
    hand_label: str
    profile: str
    task_config: dict  # the TaskConfig overrides of the engine beyond the profile (train.task_config)


def mesh_records(files: tuple[str, ...]) -> list[dict[str, str]]:
    """What a checkpoint keeps of a run's mesh files: each as a `paths.portable` reference and its content hash."""
    return [{"path": paths.portable(f), "sha256": hashlib.sha256(Path(f).read_bytes()).hexdigest()} for f in files]


def _run_meshes(cfg: RunConfig, resume: dict | None) -> tuple[str, ...]:
    """The run's mesh files: train.meshes, or when resuming the checkpoint's records where they are on this
    machine (`recorded_file`, as `dexwarp eval` finds them), else the config's path as typed (relative to where
    the run started)."""
    records = (resume or {}).get("data", {}).get("meshes")
    if not records:
        return tuple(cfg.train.meshes)
    here = [recorded_file(r["path"]) for r in records]
    return tuple(str(h) if h is not None and h.is_file() else m for h, m in zip(here, cfg.train.meshes))


def setup_run(cfg: RunConfig, resume: dict | None = None, engine_factory: EngineFactory | None = None) -> RunSetup:
    """Load the data, demo and encoder of a run config (from the checkpoint's records when resuming) and make
    its engine with every object registered.

    Hand: train.hand, else the hand the demo was verified with (method.md §1: the demo must lift its object
    in this engine), else paths.resolve_hand's default. Profile: train.profile or the demo's.
    """
    tc = cfg.train
    data = load_training_data(
        tc.meshdata,
        tc.trajectories,
        tc.objects,
        tc.held_out,
        tc.held_out_count,
        tc.canonicalise,
        tc.split_seed,
        _run_meshes(cfg, resume),
        tc.mesh_scale,
        tc.mesh_up,
    )
    if resume is not None and list(resume["split"]["train"]) != list(data.train):
        raise ValueError(
            f"resume: the checkpoint trained on {resume['split']['train']}, the data now gives {list(data.train)}"
        )
    if resume is not None and resume.get("data", {}).get("meshes"):
        recorded = [r["sha256"] for r in resume["data"]["meshes"]]
        changed = [f for f, r, now in zip(data.meshes, recorded, mesh_records(data.meshes)) if r != now["sha256"]]
        if changed:
            raise ValueError(f"resume: mesh file(s) {changed} changed since the checkpoint was written")

    if resume is not None:
        demo = demo_from_record(resume["demo"])
        # The file on this machine: a portable reference resolved here (it is made portable again on save).
        here = paths.resolve_ref(resume["demo"]["path"])
        demo_path = str(here) if here is not None else str(resume["demo"]["path"])
    else:
        demo_path = str(tc.demo or demo_mod.builtin_demo_path())
        demo = demo_mod.load(demo_path)

    enc_path: str | Path
    if tc.encoder:
        enc_path = tc.encoder
    elif resume is not None:
        enc_path = paths.locate_encoder(resume["encoder"]["path"])
    else:
        enc_path = paths.builtin_encoder()
    encoder = load_encoder(enc_path)
    if resume is not None and encoder.identity != resume["encoder"]["identity"]:
        raise ValueError(
            f"encoder {enc_path} is not the one the checkpoint was trained with (identity {encoder.identity[:12]} vs {resume['encoder']['identity'][:12]})"
        )

    if engine_factory is None:
        engine_factory = engine_mod.make_engine
    demo_hand = paths.locate_hand(getattr(demo, "hand", ""))  # verified with it (method.md §1)
    hand_path, _ = paths.resolve_hand(tc.hand or demo_hand)
    profile = tc.profile or getattr(demo, "profile", "") or "physical"
    # TaskConfig overrides: the checkpoint's when resuming (the physics a run started with), else the file's.
    overrides = (
        dict(resume["task_config"])
        if resume is not None and "task_config" in resume
        else engine_mod.read_task_config(tc.task_config)
    )
    if "profile" in overrides:
        raise ConfigError(
            f"{tc.task_config or 'the task config'}: sets 'profile'; choose it with train.profile (--config) instead"
        )
    engine, hand_label = engine_factory(str(hand_path), {"profile": profile, **overrides})
    engine.set_warmup_cache(tc.warmup_cache)
    if getattr(demo, "hand", "") and (demo_hand is None or Path(demo_hand).resolve() != Path(hand_path).resolve()):
        log.warning("the demo was verified with %s but training simulates %s", demo.hand, hand_label)
    object_ids = dict(zip(data.objects.names, data.objects.register(engine)))
    return RunSetup(data, demo, demo_path, encoder, engine, object_ids, hand_path, hand_label, profile, overrides)


class Trainer:
    """Holds everything of one run; `run()` trains up to `cfg.train.iterations`."""

    def __init__(
        self,
        cfg: RunConfig,
        resume: dict | None = None,
        progress: bool = True,
        lr_override: float | None = None,
        engine_factory: EngineFactory | None = None,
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
        self.task_config = setup.task_config
        # Training physics: train.mass / train.friction, unset = the engine's easy-track defaults.
        self.mass, self.friction = engine_mod.easy_physics(self.engine, tc.mass, tc.friction)
        self.embed = EmbeddingCache(self.encoder, self.data)

        torch.set_num_threads(tc.torch_threads or TORCH_DEFAULT_THREADS)
        torch.manual_seed(tc.seed)
        np.random.seed(tc.seed)
        random.seed(tc.seed)
        self.policy = WarpPolicy(cfg.policy, self.encoder.latent_dim).to(self.device)
        self.ppo = PPO(self.policy, cfg.ppo, seed=tc.seed)
        # Action noise: independent per rank (each rank samples its own episodes).
        self.action_generator = torch.Generator().manual_seed(
            int(np.random.SeedSequence([tc.seed, self.rank]).generate_state(1)[0])
        )
        self.iteration = 0
        if resume is not None:
            self._restore(resume)
        elif tc.init_from:
            self._init_from(tc.init_from)
        if lr_override is not None:
            self.ppo.set_lr(lr_override)
        per_rank = len(self._episodes(self.iteration))
        if 0 < tc.warmup_cache < per_rank:
            log.warning(
                "train.warmup_cache = %d < %d episodes per iteration: part of the warm-ups are simulated twice",
                tc.warmup_cache,
                per_rank,
            )

    def _init_from(self, source: str) -> None:
        """Start from the actor and critic of a model or checkpoint (train.init_from). Its encoder must be this
        run's (the projection reads its embedding) and its [policy] networks this run's shape; a model trained
        on another demo is warned about (its warps edit that demo)."""
        path = checkpoint_file(source)
        init = load_checkpoint(path, allow_model=True)
        if init["encoder"]["identity"] != self.encoder.identity:
            raise ValueError(
                f"train.init_from {source}: trained with encoder {init['encoder']['identity'][:12]}, this run uses "
                f"{self.encoder.identity[:12]} ({self.encoder.source})"
            )
        theirs = RunConfig.from_dict(init["config"], source=f"train.init_from {source}").policy
        mine = self.cfg.policy
        shape = ("hidden_sizes", "activation", "projection_dim", "shared_projection")
        differ = [k for k in shape if getattr(theirs, k) != getattr(mine, k)]
        if differ:
            raise ValueError(
                f"train.init_from {source}: its networks differ from this run's [policy] in "
                + ", ".join(f"{k} ({getattr(theirs, k)!r} vs {getattr(mine, k)!r})" for k in differ)
            )
        self.policy.load_state_dict(init["policy"])
        if init["demo"]["identity"] != self.demo.identity():
            log.warning(
                "train.init_from %s was trained on another demo than this run's: its warps edit that one", source
            )

    def _restore(self, ckpt: dict) -> None:
        self.policy.load_state_dict(ckpt["policy"])
        self.ppo.load_state_dict(ckpt["ppo"])
        self.iteration = int(ckpt["iteration"])
        states = ckpt["rng"]
        if len(states) != self.world_size:
            log.warning(
                "resume: the checkpoint was written by %d ranks, this run has %d; action noise is re-seeded (not an exact continuation)",
                len(states),
                self.world_size,
            )
        else:
            _set_rng_state(states[self.rank], self.action_generator)

    # -- episodes ----------------------------------------------------------------------------------
    def _episodes(self, iteration: int) -> list[tuple[str, int]]:
        tc = self.cfg.train
        counts = {n: self.data.trajectory_count(n) for n in self.data.train}
        all_eps = episode_schedule(
            self.data.train, counts, iteration, tc.envs_per_object, tc.rotate_every, tc.trajectory_pool
        )
        if len(all_eps) < self.world_size:
            raise ValueError(f"{len(all_eps)} episodes per iteration cannot be shared by {self.world_size} ranks")
        shards = np.array_split(np.arange(len(all_eps)), self.world_size)
        return [all_eps[i] for i in shards[self.rank]]

    def physics(self, iteration: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(mass, friction) of this rank's n episodes of `iteration` under `train.dynamics`, drawn from
        (seed, iteration, rank) alone, so that a resumed run draws what the uninterrupted one would have."""
        tc, ec = self.cfg.train, self.cfg.evaluate
        rng = np.random.default_rng([tc.seed, iteration, self.rank])
        return training_physics(
            rng, n, tc.dynamics, tc.hard_share, (self.mass, self.friction), ec.hard_mass_range, ec.hard_friction_range
        )

    # -- one iteration -----------------------------------------------------------------------------
    def step(self) -> dict[str, float]:
        tc = self.cfg.train
        episodes = self._episodes(self.iteration)
        mass, friction = self.physics(self.iteration, len(episodes))
        t0 = time.perf_counter()
        observed = observe(
            self.engine,
            self.data,
            self.object_ids,
            episodes,
            mass,
            friction,
            num_threads=tc.num_threads or None,
        )
        t1 = time.perf_counter()
        pose = torch.as_tensor(observed.pose, dtype=torch.get_default_dtype()).to(self.device)
        emb = self.embed(episodes).to(self.device, pose.dtype)
        sigma = self.policy.scheduled_sigma(self.iteration)
        if sigma is not None:
            self.policy.set_sigma(sigma)
        sample = self.policy.act(pose, emb, generator=self.action_generator)
        t2 = time.perf_counter()
        result = replay(
            self.engine,
            self.demo,
            observed,
            sample.action.double().cpu().numpy(),
            num_threads=tc.num_threads or None,
            early_stop=tc.early_stop,
        )
        reward = episode_reward(result, tc.reward)
        t3 = time.perf_counter()
        metrics = self.ppo.update(
            RolloutBatch.from_sample(pose, emb, sample, torch.as_tensor(reward, dtype=pose.dtype).to(self.device))
        )
        t4 = time.perf_counter()

        counts = torch.tensor(
            [
                len(episodes),
                float(np.sum(result["success"])),
                float(np.sum(result["held"])),
                float(reward.sum()),
                float(np.sum(np.asarray(result["status"]) != 0)),
            ],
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
            "config": self.cfg.recorded().to_dict(),  # data paths as $DEXWARP_DATA references
            "demo": demo_record(self.demo, self.demo_path),
            # Files as paths.portable references (checkpoints and models are shipped; readers resolve_ref them).
            "encoder": {
                "path": paths.portable(self.encoder.source),
                "identity": self.encoder.identity,
                "latent_dim": self.encoder.latent_dim,
            },
            "split": {"train": list(self.data.train), "held_out": list(self.data.held_out)},
            "data": {
                "meshdata": paths.portable(self.data.meshdata),
                "trajectories": paths.portable(self.data.trajectories),
            }
            | ({"meshes": mesh_records(self.data.meshes)} if self.data.meshes else {}),
            "task_config": self.task_config,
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
            # Temporaries of a run killed while writing (atomic writes never leave a half file in place).
            for stale in (*self.out_dir.glob(f".{CHECKPOINT_FILE}.tmp*"), *self.out_dir.glob(".*.tmp")):
                stale.unlink(missing_ok=True)
            atomic_write_text(self.out_dir / "config.toml", self.cfg.recorded().to_toml())
        history: list[dict[str, float]] = []
        bar = tqdm(total=tc.iterations, initial=self.iteration, desc="train", unit="it", disable=not self.progress)
        try:
            while self.iteration < tc.iterations:
                m = self.step()
                history.append(m)
                logger.write(m)
                bar.update(1)
                bar.set_postfix(
                    success=f"{m['success_rate']:.3f}",
                    kl=f"{m['kl']:.4f}",
                    lr=f"{m['lr']:.1e}",
                    eps_s=f"{m['episodes_per_second']:.1f}",
                )
                if self.iteration % tc.checkpoint_every == 0 or self.iteration == tc.iterations:
                    self.save_checkpoint()
                    logger.plot()
        finally:
            bar.close()
            logger.close()
        return history


def _resumed_rows(csv_path: Path, start_iteration: int) -> list[dict[str, str]]:
    """The rows of iterations 1..start_iteration of a run's metrics.csv: the ones its checkpoint covers. Rows
    beyond it (written before a kill, after the last checkpoint) and a row cut short by the kill are dropped."""
    rows: dict[int, dict[str, str]] = {}
    if csv_path.is_file():
        with csv_path.open(newline="") as fh:
            for r in csv.DictReader(fh):
                if any(r.get(k) in (None, "") for k in CSV_FIELDS) or None in r:
                    continue  # cut short (or overlong) by a kill mid-write
                try:
                    it = int(r["iteration"])
                except ValueError:
                    continue
                if 1 <= it <= start_iteration:
                    rows[it] = {k: r[k] for k in CSV_FIELDS}
    missing = [i for i in range(1, start_iteration + 1) if i not in rows]
    if missing:
        log.warning("%s lacks the rows of iterations %s of the resumed run", csv_path, missing)
    return [rows[i] for i in sorted(rows)]


class _MetricsLog:
    """metrics.csv (on resume, exactly the rows the checkpoint covers: `_resumed_rows`), TensorBoard scalars
    and success.png."""

    def __init__(self, out_dir: Path, start_iteration: int, enabled: bool):
        self.enabled = enabled
        self.out_dir = out_dir
        self.rows: list[dict[str, str]] = []
        self.writer = None
        if not enabled:
            return
        out_dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = out_dir / "metrics.csv"
        if start_iteration > 0:
            self.rows = _resumed_rows(self.csv_path, start_iteration)
        # Rewritten atomically: a run killed here keeps the file it had.
        tmp = self.csv_path.with_name(f".{self.csv_path.name}.tmp")
        with tmp.open("w", newline="") as fh:
            w = csv.DictWriter(fh, CSV_FIELDS)
            w.writeheader()
            w.writerows(self.rows)
        os.replace(tmp, self.csv_path)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(
                str(out_dir / "tb"), purge_step=start_iteration + 1 if start_iteration else None
            )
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
        for key, label, style in (
            ("success_rate", "success", "-"),
            ("held_rate", "held", "-"),
            ("reward_mean", "reward", "--"),
        ):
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
    p.add_argument(
        "--trajectories",
        metavar="DIR",
        help="trajectories: GraspM3 <object>.npy or built-in <object>.npz (train.trajectories)",
    )
    p.add_argument("--objects", nargs="+", metavar="NAME", help="training objects (train.objects)")
    p.add_argument("--held-out", nargs="+", metavar="NAME", help="objects kept out of training (train.held_out)")
    shapes.add_mesh_arguments(p, "train")
    p.add_argument(
        "--task-config",
        metavar="JSON",
        help="TaskConfig overrides for the engine, as `dexwarp replay --config` (train.task_config)",
    )
    p.add_argument(
        "--dynamics",
        choices=TRAIN_DYNAMICS,
        help="training physics (train.dynamics): easy, hard (every episode at the hard track's mass and friction "
        "draws) or mix (a --hard-share of the episodes hard)",
    )
    p.add_argument(
        "--hard-share", type=float, metavar="P", help="hard episodes' share with --dynamics mix (train.hard_share)"
    )
    p.add_argument("--demo", metavar="JSON", help="demo file (train.demo)")
    p.add_argument(
        "--init-from",
        metavar="MODEL",
        help="start from a model's or checkpoint's policy weights, a new run (train.init_from; fine-tuning)",
    )
    p.add_argument("--encoder", metavar="PT", help="encoder weights (train.encoder)")
    p.add_argument("--hand", metavar="URDF", help="hand URDF (train.hand)")
    p.add_argument("--seed", type=int, help="train.seed")
    p.add_argument("--device", choices=("cpu", "cuda"), help="where the networks run (train.device)")
    p.add_argument(
        "--lr", type=float, help="set the learning rate now (e.g. on resume: the rate the controller settled on)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_train)

    e = subparsers.add_parser(
        "export-model",
        help="write a run's checkpoint as a model to ship (weights, config, log; no optimiser state)",
        description="Write OUT/model.pt from a training checkpoint (without optimiser and RNG states) and its config.toml "
        "(data folders as $DEXWARP_DATA references), and copy the run's metrics.csv, success.png and train.log beside it. `dexwarp eval --checkpoint OUT/model.pt` evaluates it.",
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
        fixed = {
            "meshdata": args.meshdata,
            "trajectories": args.trajectories,
            "objects": args.objects,
            "held_out": args.held_out,
            "demo": args.demo,
            "envs_per_object": args.envs_per_object,
            "seed": args.seed,
            "mesh": args.meshes,
            "mesh_scale": args.mesh_scale,
            "mesh_up": args.mesh_up,
            "task_config": args.task_config,
            "dynamics": args.dynamics,
            "hard_share": args.hard_share,
            "init_from": args.init_from,
        }
        given = [k for k, v in fixed.items() if v is not None]
        if given:
            raise ConfigError(
                f"--resume: {', '.join('--' + g.replace('_', '-') for g in given)} cannot change a resumed run"
            )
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
        "meshes": tuple(args.meshes) if args.meshes else None,
        "mesh_scale": args.mesh_scale,
        "mesh_up": args.mesh_up,
        "task_config": args.task_config,
        "dynamics": args.dynamics,
        "hard_share": args.hard_share,
        "demo": args.demo,
        "init_from": args.init_from,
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
            tc, ec = cfg.train, cfg.evaluate
            physics = f"mass {trainer.mass:g} kg, friction {trainer.friction:g}"
            if tc.dynamics != "easy":
                hard = f"mass U{list(ec.hard_mass_range)} kg, friction U{list(ec.hard_friction_range)}"
                share = "every episode" if tc.dynamics == "hard" else f"{tc.hard_share:.0%} of the episodes"
                physics += f"; dynamics {tc.dynamics}: {share} at {hard}"
            init = f", weights of {tc.init_from}" if tc.init_from and resume is None else ""
            print(
                f"dexwarp train: {len(trainer.data.train)} objects × {tc.envs_per_object} envs = "
                f"{len(trainer.data.train) * tc.envs_per_object} episodes per iteration on {trainer.world_size} rank(s), "
                f"{tc.iterations} iterations (from {trainer.iteration}{init}); held out: {', '.join(trainer.data.held_out) or 'none'}\n"
                f"  hand: {trainer.hand_label}; profile {trainer.profile}; {physics}; demo: {paths.portable(trainer.demo_path)}; "
                f"encoder {trainer.encoder.identity[:12]} ({paths.portable(trainer.encoder.source)}); lr {trainer.ppo.lr:.2e}; out: {tc.out_dir}"
            )
        start = time.perf_counter()
        history = trainer.run()
        if trainer.rank == 0:
            took = time.perf_counter() - start
            if history:
                last = history[-1]
                print(
                    f"trained {trainer.iteration} iterations ({len(history)} now, {took:.0f} s): success {last['success_rate']:.3f}, held {last['held_rate']:.3f}, lr {last['lr']:.2e}"
                )
            print(f"checkpoint: {Path(cfg.train.out_dir) / CHECKPOINT_FILE}")
        return 0
    finally:
        if started_dist:
            dist.destroy_process_group()
