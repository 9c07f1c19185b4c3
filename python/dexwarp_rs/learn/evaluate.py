"""`dexwarp eval`: deterministic evaluation of a trained warp policy (method.md §6).

One rollout per object and trajectory index, with the mean action tanh(μ(o)), in chunks of
`EvalConfig.chunk` episodes so memory does not grow with the object count. Tracks:

* easy: mass 20 g, friction 20 (the training physics: the engine's `object.default_mass` / `default_friction`,
  which the checkpoint's task config or `--task-config` may move, unless `evaluate.easy_mass` / `easy_friction`
  are set);
* hard: per episode mass ~ U[20, 200] g and friction ~ U[1, 20], drawn once for the whole episode list
  from `EvalConfig.seed` (so the draws do not depend on the chunk size).

Each chunk is observed once (reset + warm-up) and rolled out twice: with the policy's warp and with the
zero action, the no-warp replay of the demo, which is the baseline in the same report. Objects are
labelled train / held_out from the checkpoint's recorded split (anything else: "unseen").

`--baseline-only` rolls out the no-warp replay alone: how hard the objects are for the checkpoint's demo
before any policy acts, also in another physics (`--profile`, which a policy is never evaluated in: it runs
in the profile it was trained in). Its report has "no_warp_baseline" and no policy tracks.

Objects: by default the checkpoint's own (the split it trained on and held out, from the folders and mesh
files it recorded: `checkpoint_sources`); or `--meshdata`/`--trajectories`, or mesh files (`--mesh`, or
`meshes` of the `[evaluate]` table of the checkpoint's or `--config`'s run config): each normalised,
decomposed (cached) and given episodes as the built-in shapes are (`shapes.mesh_objects`); with meshes, only
they are evaluated unless `--objects` names more.

Outputs: eval.json, per_object.csv and per_object.png (success per object, one bar group each) in --out
(and the JSON also at --json):
    {"easy": {"episodes", "success_rate", "held_rate", "diverged", "object_mean_success_rate",
              "by_split": {"train": {...}, "held_out": {...}, "unseen": {...}}},
     "hard": {...},
     "no_warp_baseline": {"easy": {...}, "hard": {...}},
     "per_object": {name: {"split", "trajectories", "easy": {...}, "hard": {...}, "no_warp_baseline": {...}}},
     "easy_physics": {"mass", "friction"},
     "checkpoint", "iteration", "data", "encoder", "demo", "hand", "profile", "task_config", "evaluate",
     "baseline_only"}
"checkpoint" and "data" are `paths.portable` references (reports are committed and read elsewhere).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .. import _native
from ..core import engine as engine_mod
from ..core import paths
from ..core.config import ACTION_DIM, EvalConfig, RunConfig, load_config
from ..core.jsonfile import write_json
from ..data import shapes
from ..data.demo import Demo
from ..data.episodes import (
    Observed,
    TrainingData,
    default_sources,
    hard_draws,
    load_training_data,
    observe,
    replay,
)
from .checkpoint import checkpoint_file, demo_from_record, load_checkpoint, recorded_file
from .encoder import EmbeddingCache, FrozenPointEncoder, load_encoder
from .policy import WarpPolicy

__all__ = [
    "TRACKS",
    "TrainedPolicy",
    "load_policy",
    "policy_actions",
    "track_physics",
    "evaluate",
    "summarise",
    "write_per_object_csv",
    "success_chart",
    "write_success_chart",
    "register",
]

TRACKS = ("easy", "hard")


def track_physics(
    track: str, n: int, cfg: EvalConfig, easy: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(mass (n,), friction (n,)) of a track's n episodes (method.md §6). `easy`: the engine's easy-track
    (mass, friction) (`engine_mod.easy_physics`), used where `cfg.easy_mass` / `cfg.easy_friction` are unset."""
    if track == "easy":
        mass, friction = cfg.easy_mass, cfg.easy_friction
        if mass is None or friction is None:
            if easy is None:
                raise ValueError(
                    "track_physics: evaluate.easy_mass / easy_friction are unset: pass the engine's (easy=)"
                )
            mass = easy[0] if mass is None else mass
            friction = easy[1] if friction is None else friction
        return np.full(n, float(mass)), np.full(n, float(friction))
    if track == "hard":
        return hard_draws(np.random.default_rng(cfg.seed), n, cfg.hard_mass_range, cfg.hard_friction_range)
    raise ValueError(f"track: {track!r} is not one of {list(TRACKS)}")


@dataclass
class TrainedPolicy:
    """A checkpoint or exported model ready to act (`load_policy`): its record, run config, frozen encoder,
    demo, policy (in eval mode), the hand it runs with on this machine and the engine's TaskConfig overrides."""

    path: Path  # the file read (`checkpoint_file`)
    checkpoint: dict
    config: RunConfig
    encoder: FrozenPointEncoder
    demo: Demo
    policy: WarpPolicy
    hand: str
    task_config: dict[str, Any]

    @property
    def profile(self) -> str:
        return self.checkpoint.get("profile") or "physical"

    def make_engine(self, profile: str | None = None) -> tuple[_native.Engine, str]:
        """(engine, hand label): the checkpoint's profile (or `profile`) with `task_config` over it."""
        return engine_mod.make_engine(self.hand, {"profile": profile or self.profile, **self.task_config})


def load_policy(
    checkpoint: str | os.PathLike[str],
    *,
    encoder: str | os.PathLike[str] | None = None,
    hand: str | None = None,
    task_config: str | os.PathLike[str] | None = None,
) -> TrainedPolicy:
    """The policy of a checkpoint or exported model (a file, or a folder holding one: `checkpoint_file`) as
    `dexwarp eval` runs it. `encoder`: the weights if moved since training (their identity is checked);
    `hand`: a hand URDF instead of the recorded one; `task_config`: a TaskConfig overrides file instead of the
    checkpoint's (it may not set the profile, which is the checkpoint's)."""
    path = checkpoint_file(checkpoint)
    ckpt = load_checkpoint(path, allow_model=True)
    cfg = RunConfig.from_dict(ckpt["config"], source=f"checkpoint {checkpoint}")
    frozen = load_encoder(Path(encoder) if encoder else paths.locate_encoder(ckpt["encoder"]["path"]))
    if frozen.identity != ckpt["encoder"]["identity"]:
        raise ValueError(f"encoder {frozen.source} is not the one {checkpoint} was trained with")
    demo = demo_from_record(ckpt["demo"])
    policy = WarpPolicy(cfg.policy, frozen.latent_dim)
    policy.load_state_dict(ckpt["policy"])
    policy.eval()
    # The hand the policy was trained with (recorded in the checkpoint) unless `hand` says otherwise: its
    # label names it on this machine; hand_path (a reference, or absolute in older checkpoints) is the fallback.
    hand = hand or paths.locate_hand(ckpt.get("hand", ""))
    if hand is None and recorded_file(ckpt.get("hand_path")) is not None:
        hand = str(recorded_file(ckpt["hand_path"]))
    if hand is None:
        raise FileNotFoundError(
            f"{checkpoint} was trained with {ckpt.get('hand')!r}, which is not on this machine: pass --hand"
        )
    overrides = engine_mod.read_task_config(task_config) if task_config else dict(ckpt.get("task_config", {}))
    if "profile" in overrides:
        raise ValueError(
            f"{task_config}: sets 'profile'; the profile is the checkpoint's ({ckpt.get('profile') or 'physical'})"
        )
    return TrainedPolicy(path, ckpt, cfg, frozen, demo, policy, hand, overrides)


def policy_actions(policy: WarpPolicy, embed: EmbeddingCache, observed: Observed) -> np.ndarray:
    """The deterministic actions tanh(μ(o)) (N, 12) of observed episodes (`episodes.observe`), float64."""
    pose = torch.as_tensor(observed.pose, dtype=torch.get_default_dtype())
    emb = embed(observed.episodes).to(pose.dtype)
    return policy.mean_action(pose, emb).double().numpy()


def _rates(success: np.ndarray, held: np.ndarray, diverged: np.ndarray) -> dict[str, Any]:
    n = int(success.size)
    return {
        "episodes": n,
        "success_rate": float(success.mean()) if n else float("nan"),
        "held_rate": float(held.mean()) if n else float("nan"),
        "diverged": int(diverged.sum()),
    }


def summarise(
    episodes: list[tuple[str, int]], outcome: dict[str, np.ndarray], split: dict[str, str]
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """(overall, per object) rates of one track and policy from per-episode success / held / diverged."""
    names = np.array([name for name, _ in episodes])
    s, h, d = outcome["success"], outcome["held"], outcome["diverged"]
    per_object = {}
    for name in dict.fromkeys(names.tolist()):
        m = names == name
        per_object[name] = _rates(s[m], h[m], d[m])
    overall = _rates(s, h, d)
    overall["object_mean_success_rate"] = (
        float(np.mean([v["success_rate"] for v in per_object.values()])) if per_object else float("nan")
    )
    by_split = {}
    for label in ("train", "held_out", "unseen"):
        m = np.array([split.get(n, "unseen") == label for n in names], dtype=bool)
        if m.any():
            by_split[label] = _rates(s[m], h[m], d[m])
    overall["by_split"] = by_split
    return overall, per_object


def evaluate(
    policy: WarpPolicy | None,
    embed: EmbeddingCache,
    demo: Demo,
    data: TrainingData,
    engine: _native.Engine,
    object_ids: dict[str, int],
    cfg: EvalConfig,
    tracks: Iterable[str] = TRACKS,
    split: dict[str, str] | None = None,
    baseline: bool = True,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the evaluation; returns the report dict (see the module docstring) without file metadata.
    `policy=None`: the no-warp baseline only (`baseline` must be true)."""
    from tqdm import tqdm

    cfg.validate()
    split = split or {}
    episodes = []
    for name in data.objects.names:
        count = data.trajectory_count(name)
        if cfg.max_trajectories:
            count = min(count, cfg.max_trajectories)
        episodes += [(name, t) for t in range(count)]
    if not episodes:
        raise ValueError("evaluate: no episodes (no objects with trajectories)")
    if policy is None and not baseline:
        raise ValueError("evaluate: nothing to roll out (no policy and baseline=False)")
    if policy is not None:
        policy.eval()
    easy = engine_mod.easy_physics(engine, cfg.easy_mass, cfg.easy_friction)
    report: dict[str, Any] = {"no_warp_baseline": {}, "easy_physics": {"mass": easy[0], "friction": easy[1]}}
    per_object: dict[str, dict[str, Any]] = {
        name: {
            "split": split.get(name, "unseen"),
            "trajectories": sum(1 for n, _ in episodes if n == name),
            "no_warp_baseline": {},
        }
        for name in dict.fromkeys(n for n, _ in episodes)
    }
    variants = (("policy",) if policy is not None else ()) + (("no_warp",) if baseline else ())
    for track in tracks:
        mass, friction = track_physics(track, len(episodes), cfg, easy)
        out = {v: {k: np.zeros(len(episodes), dtype=bool) for k in ("success", "held", "diverged")} for v in variants}
        bar = tqdm(total=len(episodes), desc=f"eval {track}", unit="ep", disable=not progress)
        for start in range(0, len(episodes), cfg.chunk):
            sl = slice(start, min(start + cfg.chunk, len(episodes)))
            chunk = episodes[sl]
            observed = observe(engine, data, object_ids, chunk, mass[sl], friction[sl])
            actions = {"no_warp": np.zeros((len(chunk), ACTION_DIM))}
            if policy is not None:
                actions["policy"] = policy_actions(policy, embed, observed)
            for v in variants:
                res = replay(engine, demo, observed, actions[v])
                diverged = np.asarray(res["status"]) != 0
                out[v]["success"][sl] = np.asarray(res["success"], dtype=bool) & ~diverged
                out[v]["held"][sl] = np.asarray(res["held"], dtype=bool) & ~diverged
                out[v]["diverged"][sl] = diverged
            bar.update(len(chunk))
        bar.close()
        if policy is not None:
            overall, objs = summarise(episodes, out["policy"], split)
            report[track] = overall
            for name, r in objs.items():
                per_object[name][track] = r
        if baseline:
            overall, objs = summarise(episodes, out["no_warp"], split)
            report["no_warp_baseline"][track] = overall
            for name, r in objs.items():
                per_object[name]["no_warp_baseline"][track] = r
    report["per_object"] = per_object
    return report


def write_per_object_csv(report: dict[str, Any], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["object", "split", "track", "policy", "episodes", "success_rate", "held_rate", "diverged"])
        for name, obj in report["per_object"].items():
            for track in TRACKS:
                for label, rates in (("warp", obj.get(track)), ("no_warp", obj["no_warp_baseline"].get(track))):
                    if rates is not None:
                        w.writerow(
                            [
                                name,
                                obj["split"],
                                track,
                                label,
                                rates["episodes"],
                                f"{rates['success_rate']:.6f}",
                                f"{rates['held_rate']:.6f}",
                                rates["diverged"],
                            ]
                        )
    os.replace(tmp, path)


# Bar series of the per-object chart: (track, "warp" = the policy or "no_warp" = the baseline, legend label, colour).
_CHART_SERIES = (
    ("easy", "warp", "easy: policy", "#1f77b4"),
    ("easy", "no_warp", "easy: no-warp baseline", "#aec7e8"),
    ("hard", "warp", "hard: policy", "#d62728"),
    ("hard", "no_warp", "hard: no-warp baseline", "#ff9896"),
)
_SPLIT_COLOURS = {
    "train": ("black", "black"),
    "held_out": ("#d62728", "red"),
    "unseen": ("#7f7f7f", "grey"),
}  # (colour, its name)


def success_chart(report: dict[str, Any]) -> Any:
    """A matplotlib Figure of the report's per-object success rates: one group of horizontal bars per object
    (the policy and the no-warp baseline on each evaluated track; horizontal so that 60 long GraspM3 names
    stay readable), object names coloured by split. Built on the Agg canvas directly, so it never switches
    the caller's pyplot backend."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    per_object = report.get("per_object")
    if not isinstance(per_object, dict) or not per_object:
        raise ValueError("report: 'per_object' must be a non-empty dict of object → rates")
    names = list(per_object)
    series = []
    for track, variant, label, colour in _CHART_SERIES:
        rates = [
            (obj.get(track) if variant == "warp" else obj.get("no_warp_baseline", {}).get(track))
            for obj in per_object.values()
        ]
        if any(r is not None for r in rates):
            series.append((label, colour, [float("nan") if r is None else float(r["success_rate"]) for r in rates]))
    if not series:
        raise ValueError(f"report: no per-object rates for any track of {list(TRACKS)}")
    height = 0.8 / len(series)
    longest = max(len(n) for n in names)
    fig = Figure(figsize=(6.0 + 0.055 * longest, 1.4 + 0.1 * len(series) * len(names)), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    y = np.arange(len(names))
    for i, (label, colour, values) in enumerate(series):
        ax.barh(y + (i - (len(series) - 1) / 2) * height, values, height, label=label, color=colour)
    ax.set_yticks(y, names, fontsize=7)
    for tick, obj in zip(ax.get_yticklabels(), per_object.values()):
        tick.set_color(_SPLIT_COLOURS.get(obj.get("split", "unseen"), ("black", ""))[0])
    ax.set_ylim(len(names) - 0.5, -0.5)  # the report's object order, top to bottom
    ax.set_xlim(0.0, 1.0)
    splits = [s for s in _SPLIT_COLOURS if any(obj.get("split", "unseen") == s for obj in per_object.values())]
    ax.set_xlabel(
        f"success rate (iteration {report.get('iteration', '?')}; names: "
        + ", ".join(f"{_SPLIT_COLOURS[s][1]} = {s}" for s in splits)
        + ")",
        fontsize=8,
    )
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def write_success_chart(report: dict[str, Any], path: Path) -> None:
    """`success_chart` as a PNG at `path` (written atomically)."""
    fig = success_chart(report)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png")
    os.replace(tmp, path)


def checkpoint_sources(ckpt: dict, where: str | os.PathLike[str]) -> tuple[str, str, tuple[str, ...]]:
    """(meshdata, trajectories, mesh files) a checkpoint was trained on, on this machine: what `dexwarp eval`
    rolls out when its command line names no objects' source, so that a GraspM3 model is not silently
    evaluated on the built-in shapes. "" for the built-in folders (as `load_training_data` takes them);
    checkpoints older than the `data` record evaluate the built-in objects, as they always did."""
    record = ckpt.get("data") or {}

    def here(ref: str, what: str, flag: str) -> Path:
        found = recorded_file(ref)
        if found is None:
            raise FileNotFoundError(
                f"{where}: the checkpoint was trained on {what} {ref}, which is not on this machine; pass {flag}"
            )
        return found

    builtin = [p.resolve() for p in default_sources()]
    folders = []
    for key in ("meshdata", "trajectories"):
        found = here(record[key], key, f"--{key} (or set DEXWARP_DATA)") if record.get(key) else None
        folders.append("" if found is None or found.resolve() in builtin else str(found))
    meshes = tuple(str(here(r["path"], "the mesh file", "--mesh")) for r in record.get("meshes") or ())
    return folders[0], folders[1], meshes


def checkpoint_objects(ckpt: dict, meshes: tuple[str, ...]) -> tuple[str, ...]:
    """The objects of a checkpoint's split (trained on and held out) that come from its trajectory folder:
    `load_training_data`'s names (mesh files, named by stem, are added by it after them)."""
    from_meshes = {Path(m).stem for m in meshes}
    split = list(ckpt["split"]["train"]) + list(ckpt["split"]["held_out"])
    return tuple(n for n in split if n not in from_meshes)


# ------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------
def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "eval",
        help="evaluate a trained policy (easy / hard track, vs the no-warp baseline)",
        description="Deterministic evaluation (method.md §6): one rollout per object and trajectory index. "
        "Without --meshdata/--trajectories/--mesh: the objects the checkpoint was trained on and held out, "
        "from the folders (or mesh files) it recorded.",
    )
    p.add_argument(
        "--checkpoint",
        required=True,
        metavar="PT",
        help="a checkpoint written by `dexwarp train`, an exported model, or a folder holding one",
    )
    p.add_argument("--meshdata", metavar="DIR", help="GraspM3-layout meshdata folder (default: the checkpoint's)")
    p.add_argument("--trajectories", metavar="DIR", help="trajectory folder, <object>.npy (default: the checkpoint's)")
    p.add_argument("--objects", nargs="+", metavar="NAME", help="only these objects")
    shapes.add_mesh_arguments(p, "evaluate")
    p.add_argument("--config", metavar="TOML", help="a run config whose [evaluate] table replaces the checkpoint's")
    p.add_argument(
        "--task-config",
        metavar="JSON",
        help="TaskConfig overrides for the engine (default: the ones the checkpoint was trained with)",
    )
    p.add_argument("--track", choices=("easy", "hard", "both"), default="both")
    p.add_argument("--json", metavar="OUT", help="also write the report JSON here")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="folder for eval.json, per_object.csv and per_object.png (default: <checkpoint folder>/eval)",
    )
    p.add_argument("--chunk", type=int, help="episodes per engine call (evaluate.chunk)")
    p.add_argument(
        "--max-trajectories", type=int, help="trajectory indices per object (evaluate.max_trajectories; 0 = all)"
    )
    p.add_argument("--seed", type=int, help="hard-track draws (evaluate.seed)")
    p.add_argument("--encoder", metavar="PT", help="encoder weights, if moved since training (identity is checked)")
    p.add_argument("--hand", metavar="URDF", help="hand URDF (default: the one the checkpoint was trained with)")
    p.add_argument("--no-baseline", action="store_true", help="skip the no-warp baseline")
    p.add_argument(
        "--baseline-only",
        action="store_true",
        help="roll out the no-warp replay of the checkpoint's demo alone (no policy; needs --out)",
    )
    p.add_argument(
        "--profile",
        choices=engine_mod.PROFILES,
        help="with --baseline-only: the physics profile (default: the checkpoint's)",
    )
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_run_eval)


def _run_eval(args: argparse.Namespace) -> int:
    if args.baseline_only and args.no_baseline:
        raise ValueError("--baseline-only and --no-baseline exclude each other: nothing would be rolled out")
    if args.profile and not args.baseline_only:
        raise ValueError(
            "--profile: a policy is evaluated in the profile it was trained in; "
            "another profile only with --baseline-only"
        )
    if args.baseline_only and not args.out:
        raise ValueError("--baseline-only needs --out: the checkpoint's own eval/ folder holds its policy's report")
    trained = load_policy(args.checkpoint, encoder=args.encoder, hand=args.hand, task_config=args.task_config)
    ckpt, cfg, encoder, demo, policy = trained.checkpoint, trained.config, trained.encoder, trained.demo, trained.policy
    base = load_config(args.config).evaluate if args.config else cfg.evaluate
    overrides = {
        "chunk": args.chunk,
        "max_trajectories": args.max_trajectories,
        "seed": args.seed,
        "meshes": tuple(args.meshes) if args.meshes else None,
        "mesh_scale": args.mesh_scale,
        "mesh_up": args.mesh_up,
    }
    ecfg = dataclasses.replace(base, **{k: v for k, v in overrides.items() if v is not None})
    ecfg.validate()
    meshdata, trajectories, names = args.meshdata or "", args.trajectories or "", tuple(args.objects or ())
    meshes = tuple(ecfg.meshes)
    if not (args.meshdata or args.trajectories or meshes):
        # The report records these as `data` (portable references), not in its `evaluate` table.
        meshdata, trajectories, meshes = checkpoint_sources(ckpt, args.checkpoint)
        if not names:
            names = checkpoint_objects(ckpt, meshes)
    data = load_training_data(
        meshdata,
        trajectories,
        names,
        canonicalise=cfg.train.canonicalise,
        meshes=meshes,
        mesh_scale=ecfg.mesh_scale,
        mesh_up=ecfg.mesh_up,
    )
    task_config = trained.task_config
    profile = args.profile or trained.profile
    engine, hand_label = trained.make_engine(profile)
    object_ids = dict(zip(data.objects.names, data.objects.register(engine)))
    split = {n: "train" for n in ckpt["split"]["train"]} | {n: "held_out" for n in ckpt["split"]["held_out"]}
    tracks = TRACKS if args.track == "both" else (args.track,)
    report = evaluate(
        None if args.baseline_only else policy,
        EmbeddingCache(encoder, data),
        demo,
        data,
        engine,
        object_ids,
        ecfg,
        tracks,
        split,
        baseline=not args.no_baseline,
        progress=not args.quiet,
    )
    report.update(  # paths as paths.portable references: reports are committed and read on other machines
        checkpoint=paths.portable(args.checkpoint),
        iteration=int(ckpt["iteration"]),
        data={"meshdata": paths.portable(data.meshdata), "trajectories": paths.portable(data.trajectories)}
        | ({"meshes": [paths.portable(m) for m in data.meshes]} if data.meshes else {}),
        encoder=ckpt["encoder"]["identity"],
        demo=ckpt["demo"]["identity"],
        hand=paths.portable_label(hand_label),
        profile=profile,
        task_config=task_config,
        evaluate=dataclasses.asdict(ecfg),
        baseline_only=bool(args.baseline_only),
    )
    out_dir = Path(args.out) if args.out else trained.path.resolve().parent / "eval"
    write_json(report, out_dir / "eval.json")
    write_per_object_csv(report, out_dir / "per_object.csv")
    write_success_chart(report, out_dir / "per_object.png")
    if args.json:
        write_json(report, Path(args.json))
    for track in tracks:
        parts = []
        for label, r in (("policy", report.get(track)), ("no-warp baseline", report["no_warp_baseline"].get(track))):
            if r is not None:
                part = f"{label}: success {r['success_rate']:.3f}, held {r['held_rate']:.3f} over {r['episodes']}"
                parts.append(part + "".join(f"; {k} {v['success_rate']:.3f}" for k, v in r["by_split"].items()))
        print(f"{track} ({profile}): " + " | ".join(parts))
    print(f"wrote {out_dir / 'eval.json'}, {out_dir / 'per_object.csv'} and {out_dir / 'per_object.png'}")
    return 0
