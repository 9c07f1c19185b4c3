"""Learning, training and evaluation settings: dataclasses loadable from TOML.

Every constant of the method is named once here with its source; the other learning modules read
them from these dataclasses and never repeat a number. "§n" refers to ``../shared/docs/method.md``,
"task-spec §n" to ``../shared/docs/task-spec.md``.

A TOML file holds up to one table per dataclass (``[encoder]``, ``[pretrain]``, ``[policy]``,
``[ppo]``, ``[train]``, ``[evaluate]``); a missing table or key keeps its default, an unknown one is
an error that names it. ``RunConfig.to_toml()`` writes a file that loads back to an equal config. A file
field may name the reference data as ``$DEXWARP_DATA/<rel>`` (``PATH_FIELDS``); loading resolves it on this
machine, and ``RunConfig.recorded()`` is the config as checkpoints write it, with such references.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import paths
from .engine import COMMAND_DIM

__all__ = [
    "ConfigError",
    "EncoderConfig",
    "PretrainConfig",
    "PolicyConfig",
    "PPOConfig",
    "TrainConfig",
    "EvalConfig",
    "RunConfig",
    "REWARD_KINDS",
    "KL_ESTIMATORS",
    "load_config",
]

# ------------------------------------------------------------------------------------------------
# Constants of the method and the task, each with its source.
# ------------------------------------------------------------------------------------------------
ACTION_DIM = COMMAND_DIM  # §2: the warp action a ∈ [−1, 1]¹², one component per command (the engine's 12)
POSE_OBS_DIM = 14  # §4: palm pose (3 + 4) and object pose (3 + 4), quaternions xyzw
NUM_POINTS = 512  # §4: fixed-index subsample of 512 points of the object cloud
PROJECTION_DIM = 128  # §4: trained linear projection of the frozen embedding to z ∈ R¹²⁸
HIDDEN_SIZES = (1024, 1024, 512, 512)  # §4: actor and critic MLP widths
INIT_SIGMA = 0.8  # §4: σ of the tanh-squashed Gaussian at initialisation
CLIP_EPS = 0.2  # §5: PPO clipping threshold ε
VALUE_COEF = 2.0  # §5: value loss coefficient c_v
MAX_GRAD_NORM = 1.0  # §5: gradient-norm clip
KL_TARGET = 0.016  # §5: target KL of the adaptive learning-rate controller
LR_FACTOR = 1.5  # §5: divide above 2× target, multiply below target / 2
LR_MIN, LR_MAX = 1e-5, 1e-2  # §5: learning-rate bounds
LR_INIT = 3e-4  # §5: initial (default) learning rate
# The easy track's and training's mass (20 g) and friction (20) are the engine's TaskConfig
# `object.default_mass` / `object.default_friction` (task-spec §5.2): `engine.easy_physics` reads them, so a
# task-config override moves train, eval and replay alike. The hard track exists only here (Python):
HARD_MASS_RANGE_KG = (0.02, 0.2)  # §6 / task-spec §9: hard track mass ~ U[20, 200] g per episode
HARD_FRICTION_RANGE = (1.0, 20.0)  # §6 / task-spec §9: hard track friction ~ U[1, 20] per episode
OBJ_SCALE_RANGE = (0.05, 0.126)  # task-spec §0: GraspM3 `obj_scale` range (normalised meshes, diagonal ≈ 2)

REWARD_KINDS = ("success", "held", "success_and_held")  # §3: train on success ∧ held by default
# The physics of training episodes (ours, issue 14 §3; the paper trained on the easy track only, §6).
TRAIN_DYNAMICS = ("easy", "hard", "mix")
KL_ESTIMATORS = ("analytic", "k3")


# The fields that name files or folders (section, key). A config may give any of them as a
# `$DEXWARP_DATA/<rel>` reference (the data folder on the machine that reads it, core/paths.py); recorded
# configs write paths inside the data folder so (`RunConfig.recorded`).
PATH_FIELDS = (
    ("train", "meshdata"),
    ("train", "trajectories"),
    ("train", "demo"),
    ("train", "encoder"),
    ("train", "init_from"),
    ("train", "hand"),
    ("train", "task_config"),
    ("train", "meshes"),
    ("evaluate", "meshes"),
)


class ConfigError(ValueError):
    """A configuration value or file is invalid; the message names the field (``section.key``) and file."""


# ------------------------------------------------------------------------------------------------
# The dataclasses
# ------------------------------------------------------------------------------------------------
@dataclass
class EncoderConfig:
    """The PointNet auto-encoder (§4: pretrained on object clouds, then frozen)."""

    num_points: int = NUM_POINTS
    # Per-point shared MLP widths; the last one is the latent (embedding) size.
    point_mlp: tuple[int, ...] = (64, 128, 256)
    decoder_hidden: tuple[int, ...] = (256, 256)
    # Clouds are in metres in the object frame; GraspM3 objects are 0.1–0.25 m across (OBJ_SCALE_RANGE
    # × diagonal 2), so ×10 brings coordinates to O(1) for the network without discarding the size,
    # which matters for grasping (the DexRep unit-ball normalisation would).
    coordinate_scale: float = 10.0

    @property
    def latent_dim(self) -> int:
        return self.point_mlp[-1]

    def validate(self) -> None:
        _positive_int(self, "num_points")
        _positive_ints(self, "point_mlp")
        _positive_ints(self, "decoder_hidden", allow_empty=True)
        _positive_float(self, "coordinate_scale")


@dataclass
class PretrainConfig:
    """Auto-encoder pretraining (`dexwarp pretrain-encoder`)."""

    epochs: int = 300
    batch_size: int = 32
    lr: float = 1e-3
    seed: int = 0
    # Each cloud is seen at scales drawn from the GraspM3 range, so the encoder covers every size the
    # policy will meet even when an object set has one scale per object.
    scale_range: tuple[float, float] = OBJ_SCALE_RANGE
    # Random rotations of the object frame: the policy sees clouds in the object's local frame, which is
    # fixed per object, so rotations only augment the small shape set.
    rotate: bool = True

    def validate(self) -> None:
        _positive_int(self, "epochs")
        _positive_int(self, "batch_size")
        _positive_float(self, "lr")
        _nonneg_int(self, "seed")
        _range(self, "scale_range", lo=0.0, strict_lo=True)


@dataclass
class PolicyConfig:
    """Actor and critic (§4)."""

    hidden_sizes: tuple[int, ...] = HIDDEN_SIZES
    activation: str = "elu"  # §4: ELU
    projection_dim: int = PROJECTION_DIM
    # One projection per network keeps actor and critic fully separate (§4: "separate MLPs"): the value
    # loss, weighted c_v = 2, cannot reshape the features the actor reads.
    shared_projection: bool = False
    init_sigma: float = INIT_SIGMA
    # A falling σ instead of a learned one (0 = learned, method.md §4): σ is then not a trained parameter but
    # falls log-linearly from init_sigma at iteration 0 to sigma_final at sigma_decay_iterations and stays there,
    # so exploration narrows as the policy's mean improves (the learned σ barely moves in 300 iterations,
    # docs/results.md).
    sigma_final: float = 0.0
    sigma_decay_iterations: int = 0
    # ε inside log(1 − tanh(ã)² + ε) of the tanh Jacobian (the value used by cleanrl's SAC).
    tanh_eps: float = 1e-6
    # Orthogonal init gains (cleanrl ppo_continuous_action): √2 hidden, 0.01 actor head, 1.0 critic head.
    hidden_gain: float = math.sqrt(2.0)
    actor_head_gain: float = 0.01
    critic_head_gain: float = 1.0
    projection_gain: float = 1.0  # a linear map without activation: unit gain

    def validate(self) -> None:
        _positive_ints(self, "hidden_sizes")
        if self.activation not in ACTIVATIONS:
            raise ConfigError(f"policy.activation: {self.activation!r} is not one of {sorted(ACTIVATIONS)}")
        _positive_int(self, "projection_dim")
        _positive_float(self, "init_sigma")
        _nonneg_float(self, "sigma_final")  # 0 = a learned σ
        _nonneg_int(self, "sigma_decay_iterations")
        if self.sigma_final > 0.0 and self.sigma_decay_iterations == 0:
            raise ConfigError("policy.sigma_final > 0 needs policy.sigma_decay_iterations >= 1")
        _positive_float(self, "tanh_eps")
        for name in ("hidden_gain", "actor_head_gain", "critic_head_gain", "projection_gain"):
            _positive_float(self, name)


ACTIVATIONS = ("elu", "relu", "tanh")


@dataclass
class PPOConfig:
    """One-step PPO (§5)."""

    clip_eps: float = CLIP_EPS
    value_coef: float = VALUE_COEF
    max_grad_norm: float = MAX_GRAD_NORM
    lr_init: float = LR_INIT
    adaptive_lr: bool = True
    kl_target: float = KL_TARGET
    lr_factor: float = LR_FACTOR
    lr_min: float = LR_MIN
    lr_max: float = LR_MAX
    # Which KL drives the controller: "analytic" = exact KL(π_old ‖ π_new) of the Gaussians over ã
    # (equal to the KL of the squashed policies, tanh being a bijection; rl_games' choice), "k3" = the
    # sample estimator mean((ρ − 1) − log ρ) (Schulman; cleanrl's approx_kl). Both are logged.
    kl_estimator: str = "analytic"
    epochs: int = 5
    minibatches: int = 2
    adam_eps: float = 1e-5  # cleanrl
    adv_eps: float = 1e-8  # Â = (A − mean) / (std + adv_eps), cleanrl

    def validate(self) -> None:
        for name in ("clip_eps", "value_coef", "max_grad_norm", "kl_target", "adam_eps", "adv_eps"):
            _positive_float(self, name)
        _positive_float(self, "lr_min")
        _positive_float(self, "lr_max")
        if not self.lr_min <= self.lr_max:
            raise ConfigError(f"ppo.lr_min ({self.lr_min}) must not exceed ppo.lr_max ({self.lr_max})")
        _positive_float(self, "lr_init")
        if not self.lr_min <= self.lr_init <= self.lr_max:
            raise ConfigError(
                f"ppo.lr_init ({self.lr_init}) must lie in [lr_min, lr_max] = [{self.lr_min}, {self.lr_max}]"
            )
        if not self.lr_factor > 1.0:
            raise ConfigError(f"ppo.lr_factor must be > 1, got {self.lr_factor}")
        if self.kl_estimator not in KL_ESTIMATORS:
            raise ConfigError(f"ppo.kl_estimator: {self.kl_estimator!r} is not one of {list(KL_ESTIMATORS)}")
        _positive_int(self, "epochs")
        _positive_int(self, "minibatches")


@dataclass
class TrainConfig:
    """`dexwarp train`. Empty paths mean the built-in assets."""

    # Data. meshdata/trajectories "" = the built-in objects in assets/objects.
    meshdata: str = ""
    trajectories: str = ""
    objects: tuple[str, ...] = ()  # names to use ("" = every object with trajectories)
    held_out: tuple[str, ...] = ()  # objects never trained on (evaluated as held-out)
    # When `held_out` and `objects` are empty: hold out this many objects (the last names, sorted), so a run reports
    # train vs held-out objects. With the 28 built-in shapes the default keeps 24 for training.
    held_out_count: int = 4
    # How those `held_out_count` objects are chosen: -1 = the last names in sorted order (the built-in default
    # run); a seed ≥ 0 = a seeded random draw by object (the GraspM3 run, numpy default_rng(split_seed)).
    split_seed: int = -1
    demo: str = ""  # "" = assets/demo/builtin_demo.json
    encoder: str = ""  # "" = assets/encoder/pointnet_encoder.pt
    # A model or checkpoint whose actor and critic weights the run starts from (fine-tuning: other objects,
    # physics or a σ schedule); "" = freshly initialised. Iteration, optimiser and lr are the new run's own.
    init_from: str = ""
    # "" = the hand the demo was verified with (method.md §1), else paths.resolve_hand's default
    # (official URDF if present, else the built-in hand).
    hand: str = ""
    profile: str = ""  # engine physics profile ("physical" / "challenge"); "" = the demo's
    # GraspM3 trajectories as the challenge evaluates them: raw (bc_env_infer does not canonicalise,
    # task-spec §6; the paper disabled it). True = rotated to x = 0 as the challenge's replay filter did.
    canonicalise: bool = False
    # Scale of a run: every training object in parallel each iteration (§5). The defaults are sized for
    # `dexwarp train` on the built-in objects on a 2-core CPU: 24 objects × 2 envs = 48 episodes per
    # iteration, 25 iterations, ≈ 1200 episodes in a few minutes.
    iterations: int = 25
    envs_per_object: int = 2
    # Trajectory rotation (§5): env e of an object uses trajectory index pool[(w·E + e) mod |pool|] in
    # rotation window w = iteration // rotate_every; the pool is the first `trajectory_pool` indices
    # (0 = all). The paper: indices 0–3 rotated every 500 iterations, then 0–19 every 100.
    rotate_every: int = 5
    trajectory_pool: int = 0
    reward: str = "success_and_held"  # §3
    # Training physics = the easy track (§6; the paper trained on easy physics only). Unset = the engine's
    # `object.default_mass` / `object.default_friction` (20 g, 20; engine.easy_physics); a number overrides it.
    mass: float | None = None
    friction: float | None = None
    # Dynamics randomisation (ours; the paper's hard-track score falls because training saw easy physics
    # only): "easy" = every episode at mass / friction above; "hard" = each episode's mass and friction drawn
    # uniformly from the hard track's ranges (evaluate.hard_mass_range / hard_friction_range); "mix" = each
    # episode hard with probability `hard_share`, else easy. Drawn from (seed, iteration, rank), so a resumed
    # run draws what the uninterrupted one would have. Hard episodes change every iteration, so their warm-ups
    # are not reused across iterations.
    dynamics: str = "easy"
    hard_share: float = 0.5
    # A JSON file of TaskConfig overrides (the format of `dexwarp replay --config`, e.g.
    # {"object": {"default_mass": 0.05}}) for the run's engine; "" = none. The profile is `profile`'s. The
    # overrides are recorded in the checkpoint, which `--resume` and `dexwarp eval` use.
    task_config: str = ""
    # Mesh files (OBJ, STL, PLY, GLB, ...) as extra objects, named by file stem (docs/architecture.md "data"):
    # normalised, CoACD-decomposed (cached under paths.cache_dir()), episodes generated as for the built-in
    # shapes. With meshes and no `objects`, the run uses the meshes only; `objects` adds objects of `meshdata`.
    meshes: tuple[str, ...] = ()
    mesh_scale: float = 1.0  # metres per mesh-file unit (0.001 for a file in millimetres)
    # How the meshes rest on the table in their episodes: "stable" = on their most stable face (like the
    # built-in irregular shapes), "+z" (as modelled) or another axis, "all" = GraspM3's up-axis proportions.
    mesh_up: str = "stable"
    seed: int = 0
    # Where the networks live: "cpu", or "cuda" (each torchrun rank on GPU LOCAL_RANK, NCCL collectives).
    # The engine always runs on the CPU.
    device: str = "cpu"
    out_dir: str = "runs/train"
    # Rayon threads of the engine (0 = every core). Results do not depend on it; it lets a long run leave
    # cores free for other work.
    num_threads: int = 0
    # Worlds after warm-up the engine keeps (`Engine(warmup_cache=...)`, rollout.rs "Warm-up reuse"): the
    # rollout of an observed episode continues from its cached warm-up instead of simulating it again, and
    # an episode replayed in a later iteration of its rotation window is not warmed up again. Results are
    # bitwise identical. ≥ the episodes of an iteration (per rank) for full reuse; 90–200 kB each with the
    # built-in objects; 0 = off.
    warmup_cache: int = 512
    # torch's intra-op threads for the learner (encoder, policy, PPO update); 0 = torch's default (one per
    # core). The learner is small, and torch's threads spin against the engine's for the same cores: one is
    # the fastest here (docs/performance.md). The update's float summation order depends on it, so runs are
    # bitwise reproducible for a given value only.
    torch_threads: int = 1
    # Stop an episode once its object rests out of the hand's reach for the rest of the plan
    # (TaskConfig.early_stop, rollout.rs): nothing can move it again, so success and held are those of the
    # full episode (crates/warp-core/tests/engine_batch.rs, tests/test_warmup_reuse.py).
    early_stop: bool = True
    checkpoint_every: int = 10  # iterations; the last iteration is always checkpointed

    def validate(self) -> None:
        _positive_int(self, "iterations")
        _positive_int(self, "envs_per_object")
        _positive_int(self, "rotate_every")
        _nonneg_int(self, "trajectory_pool")
        _nonneg_int(self, "held_out_count")
        if not isinstance(self.split_seed, int) or self.split_seed < -1:
            raise ConfigError(f"train.split_seed: expected -1 (sorted) or a seed >= 0, got {self.split_seed!r}")
        _nonneg_int(self, "num_threads")
        _nonneg_int(self, "warmup_cache")
        _nonneg_int(self, "torch_threads")
        if self.reward not in REWARD_KINDS:
            raise ConfigError(f"train.reward: {self.reward!r} is not one of {list(REWARD_KINDS)}")
        _optional_positive_float(self, "mass")
        _optional_positive_float(self, "friction")
        if self.dynamics not in TRAIN_DYNAMICS:
            raise ConfigError(f"train.dynamics: {self.dynamics!r} is not one of {list(TRAIN_DYNAMICS)}")
        share = self.hard_share
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0.0 <= share <= 1.0:
            raise ConfigError(f"train.hard_share: expected a number in [0, 1], got {share!r}")
        _mesh_fields(self)
        _nonneg_int(self, "seed")
        _positive_int(self, "checkpoint_every")
        if self.device not in ("cpu", "cuda"):
            raise ConfigError(f"train.device: {self.device!r} is not 'cpu' or 'cuda'")
        if self.profile not in ("", "physical", "challenge"):
            raise ConfigError(f"train.profile: {self.profile!r} is not one of '', 'physical', 'challenge'")
        overlap = set(self.objects) & set(self.held_out)
        if overlap:
            raise ConfigError(f"train.objects and train.held_out share {sorted(overlap)}")


@dataclass
class EvalConfig:
    """`dexwarp eval` (§6)."""

    chunk: int = 256  # episodes per engine call: memory is bounded by this, not by the object count
    # Unset = the engine's `object.default_mass` / `object.default_friction` (as train.mass / train.friction).
    easy_mass: float | None = None
    easy_friction: float | None = None
    hard_mass_range: tuple[float, float] = HARD_MASS_RANGE_KG
    hard_friction_range: tuple[float, float] = HARD_FRICTION_RANGE
    seed: int = 0  # hard-track draws
    max_trajectories: int = 0  # per object (0 = every trajectory index)
    # Mesh files to evaluate (as train.meshes): with meshes and no `dexwarp eval --objects`, only the meshes.
    meshes: tuple[str, ...] = ()
    mesh_scale: float = 1.0
    mesh_up: str = "stable"

    def validate(self) -> None:
        _positive_int(self, "chunk")
        _optional_positive_float(self, "easy_mass")
        _optional_positive_float(self, "easy_friction")
        _mesh_fields(self)
        _range(self, "hard_mass_range", lo=0.0, strict_lo=True)
        _range(self, "hard_friction_range", lo=0.0, strict_lo=True)
        _nonneg_int(self, "seed")
        _nonneg_int(self, "max_trajectories")


@dataclass
class RunConfig:
    """Everything a training run depends on; stored in every checkpoint."""

    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    evaluate: EvalConfig = field(default_factory=EvalConfig)

    def validate(self) -> RunConfig:
        for f in dataclasses.fields(self):
            getattr(self, f.name).validate()
        return self

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {f.name: _section_to_dict(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def recorded(self) -> RunConfig:
        """This config as checkpoints and a run's config.toml record it: the file fields (`PATH_FIELDS`)
        inside the reference-data folder as `$DEXWARP_DATA/...` references (`paths.data_ref`), so a model
        shipped to another machine names the data it was trained on there; `from_dict` resolves them."""
        return self._map_paths(paths.data_ref)

    def _map_paths(self, fn: typing.Callable[[str], str]) -> RunConfig:
        out = self
        for section, key in PATH_FIELDS:
            sec = getattr(out, section)
            value = getattr(sec, key)
            new = tuple(fn(v) for v in value) if isinstance(value, tuple) else fn(value)
            out = dataclasses.replace(out, **{section: dataclasses.replace(sec, **{key: new})})
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> RunConfig:
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected a table of sections, got {type(data).__name__}")
        sections = {f.name: f for f in dataclasses.fields(cls)}
        kwargs = {}
        for name, value in data.items():
            if name not in sections:
                raise ConfigError(f"{source}: unknown section '{name}' (known: {', '.join(sections)})")
            section_type = typing.get_type_hints(cls)[name]
            kwargs[name] = _section_from_dict(section_type, value, name, source)
        # `$DEXWARP_DATA/...` references (recorded configs) name the files on this machine.
        cfg = cls(**kwargs)._map_paths(paths.resolve_data_ref)
        try:
            return cfg.validate()
        except ConfigError as e:
            raise ConfigError(f"{source}: {e}") from None

    def to_toml(self) -> str:
        lines: list[str] = []
        for name, section in self.to_dict().items():
            lines.append(f"[{name}]")
            for key, value in section.items():
                if value is not None:  # TOML has no null: an unset optional is a missing key
                    lines.append(f"{key} = {_toml_value(value)}")
            lines.append("")
        return "\n".join(lines)


def load_config(path: str | Path | None) -> RunConfig:
    """The config in a TOML file (None: the defaults). Unknown sections or keys are errors naming them."""
    if path is None:
        return RunConfig().validate()
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    return RunConfig.from_dict(data, source=str(path))


# ------------------------------------------------------------------------------------------------
# Conversion helpers
# ------------------------------------------------------------------------------------------------
def _section_to_dict(section: Any) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


def _section_from_dict(section_type: type, data: Any, section: str, source: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: [{section}] must be a table, got {type(data).__name__}")
    hints = typing.get_type_hints(section_type)
    known = {f.name for f in dataclasses.fields(section_type)}
    kwargs = {}
    for key, value in data.items():
        if key not in known:
            raise ConfigError(f"{source}: unknown key '{section}.{key}' (known: {', '.join(sorted(known))})")
        kwargs[key] = _coerce(value, hints[key], f"{section}.{key}", source)
    return section_type(**kwargs)


def _coerce(value: Any, annotation: Any, name: str, source: str) -> Any:
    """`value` as type `annotation` (int → float allowed, list → tuple); anything else is an error."""
    origin = typing.get_origin(annotation)
    if origin is tuple:
        args = typing.get_args(annotation)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: {name} must be an array, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{name}[{i}]", source) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{source}: {name} must have {len(args)} elements, got {len(value)}")
        return tuple(_coerce(v, a, f"{name}[{i}]", source) for i, (v, a) in enumerate(zip(value, args)))
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(members) != 1 or len(typing.get_args(annotation)) != 2:
            raise ConfigError(f"{source}: {name}: union types other than X | None are not supported in configs")
        return None if value is None else _coerce(value, members[0], name, source)
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: {name} must be true or false, got {value!r}")
        return value
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: {name} must be an integer, got {value!r}")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: {name} must be a number, got {value!r}")
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: {name} must be a string, got {value!r}")
        return value
    raise ConfigError(f"{source}: {name}: unsupported field type {annotation!r}")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"cannot write non-finite number {value} to TOML")
        return repr(value)  # shortest round-tripping form, always with '.' or 'e'
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
        return f'"{escaped}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ConfigError(f"cannot write {type(value).__name__} to TOML")


# ------------------------------------------------------------------------------------------------
# Validation helpers: each names the offending field.
# ------------------------------------------------------------------------------------------------
def _section_name(obj: Any) -> str:
    return {
        EncoderConfig: "encoder",
        PretrainConfig: "pretrain",
        PolicyConfig: "policy",
        PPOConfig: "ppo",
        TrainConfig: "train",
        EvalConfig: "evaluate",
    }.get(type(obj), type(obj).__name__)


def _positive_int(obj: Any, name: str) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
        raise ConfigError(f"{_section_name(obj)}.{name} must be a positive integer, got {v!r}")


def _nonneg_int(obj: Any, name: str) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise ConfigError(f"{_section_name(obj)}.{name} must be a non-negative integer, got {v!r}")


def _positive_ints(obj: Any, name: str, allow_empty: bool = False) -> None:
    v = getattr(obj, name)
    if (
        not isinstance(v, tuple)
        or (not v and not allow_empty)
        or any(isinstance(x, bool) or not isinstance(x, int) or x <= 0 for x in v)
    ):
        raise ConfigError(f"{_section_name(obj)}.{name} must be a list of positive integers, got {v!r}")


def _positive_float(obj: Any, name: str) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ConfigError(f"{_section_name(obj)}.{name} must be a positive finite number, got {v!r}")


def _nonneg_float(obj: Any, name: str) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise ConfigError(f"{_section_name(obj)}.{name} must be a non-negative finite number, got {v!r}")


def _optional_positive_float(obj: Any, name: str) -> None:
    if getattr(obj, name) is not None:
        _positive_float(obj, name)


def _mesh_fields(obj: Any) -> None:
    meshes = obj.meshes
    if not isinstance(meshes, tuple) or not all(isinstance(m, str) and m for m in meshes):
        raise ConfigError(f"{_section_name(obj)}.meshes must be a list of mesh file paths, got {meshes!r}")
    _positive_float(obj, "mesh_scale")
    up = obj.mesh_up
    if not isinstance(up, str) or not (up in ("stable", "all") or re.fullmatch(r"[+-][xyz]", up)):
        raise ConfigError(f"{_section_name(obj)}.mesh_up must be 'stable', 'all' or an axis such as '+z', got {up!r}")


def _range(obj: Any, name: str, lo: float, strict_lo: bool) -> None:
    v = getattr(obj, name)
    ok = isinstance(v, tuple) and len(v) == 2 and all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)
    if ok:
        ok = (v[0] > lo if strict_lo else v[0] >= lo) and v[0] <= v[1]
    if not ok:
        raise ConfigError(
            f"{_section_name(obj)}.{name} must be [low, high] with {lo} {'<' if strict_lo else '<='} low <= high, got {v!r}"
        )
