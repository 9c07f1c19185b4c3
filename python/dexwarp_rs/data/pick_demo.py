"""``dexwarp pick-demo``: replay candidate demonstrations and keep one the engine verifies.

Candidates (``demo.Candidate``) are GraspM3 trajectories when ``--trajectories``/``--meshdata`` are given,
otherwise scripted side grasps (``scripted``) on a built-in object. ``demo.pick`` keeps the verified candidate
with the largest final lift, or with ``--rank-by transfer`` the one whose no-warp replay (``transfer_rank``,
through the episode pipeline of ``episodes``) succeeds most often on the training objects of a run config.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import _native
from ..core import config
from ..core import engine as engine_mod
from . import episodes, graspm3, objects, scripted, shapes
from .demo import Candidate, Demo, builtin_demo_path, pick

# `dexwarp pick-demo --help`: what a demo is and how the command picks one.
DESCRIPTION = """Demonstration files and ``dexwarp pick-demo``.

A demo (method.md §1) is one successful grasp-and-lift, stored as its commanded actions u_1..u_T (the
trajectory's frames 1..T; frame 0 is its reset pose), the object position o₀ after the reset warm-up, the lift
onset t_ℓ (the first frame at which the verification replay shows the object risen more than 2 cm; 1-based into
the actions) and the wrist offset c. ``pick-demo`` replays candidates in the engine and keeps one the engine
verifies (success ∧ held): GraspM3 trajectories when ``--trajectories``/``--meshdata`` are given, otherwise
scripted candidates (``scripted.py``) on a built-in object. The file is JSON, human readable, with a content
hash (``identity``) that checkpoints record.
"""


def transfer_rank(
    engine: _native.Engine,
    run_config: str | None,
    meshdata: str | None,
    trajectories: str | None,
    episodes_per_object: int,
    mass: float,
    friction: float,
) -> Callable[[Demo], float]:
    """rank(demo) = the share of the no-warp replays of `demo` that succeed and hold on the training objects of
    a run config (its [train] objects and split; default: `dexwarp train`'s), trajectory indices
    0..episodes_per_object−1 of each: a demo meant for warping should already work beyond its own object."""
    tc = config.load_config(run_config).train
    tdata = episodes.load_training_data(
        meshdata or tc.meshdata,
        trajectories or tc.trajectories,
        tc.objects,
        tc.held_out,
        tc.held_out_count,
        tc.canonicalise,
        tc.split_seed,
    )
    ids = {n: i for i, n in enumerate(engine.object_names())}  # the candidates' objects are registered already
    new = [n for n in tdata.objects.names if n not in ids]
    if new:
        ids |= dict(zip(new, tdata.objects.subset(new).register(engine)))
    eps = [(n, k) for n in tdata.train for k in range(min(episodes_per_object, tdata.trajectory_count(n)))]
    observed = episodes.observe(engine, tdata, ids, eps, mass, friction)

    def rank(demo: Demo) -> float:
        r = episodes.replay(engine, demo, observed, np.zeros((len(eps), config.ACTION_DIM)))
        return float(np.mean(np.asarray(r["success"], bool) & np.asarray(r["held"], bool)))

    return rank


# --- CLI -------------------------------------------------------------------------------------------------------
def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "pick-demo",
        help="replay candidate demonstrations and keep one the engine verifies",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--hand", help="hand URDF (default: official URDF under $DEXWARP_DATA, else the built-in hand)")
    p.add_argument("--trajectories", help="GraspM3 trajectories folder (candidates = its trajectories)")
    p.add_argument("--meshdata", help="GraspM3 meshdata folder (with --trajectories)")
    p.add_argument("--objects", nargs="*", help="object names to draw candidates from (default: a bottle)")
    p.add_argument("--max-candidates", type=int, default=256)
    p.add_argument("--profile", default="physical", choices=engine_mod.PROFILES)
    p.add_argument(
        "--out",
        default=None,
        help="demo file to write (default: assets/demo/builtin_demo.json for the built-in objects, else ./demo.json)",
    )
    p.add_argument(
        "--rank-by",
        choices=("lift", "transfer"),
        default="lift",
        help="which verified candidate to keep: the largest final lift, or the one whose no-warp replay "
        "succeeds most often on the training objects of --transfer-config (default: dexwarp train's)",
    )
    p.add_argument("--transfer-config", metavar="TOML", help="run config whose [train] objects rank --rank-by transfer")
    p.add_argument(
        "--transfer-episodes", type=int, default=2, help="trajectory indices per object for --rank-by transfer"
    )
    p.add_argument("--json", dest="json_path", help="write the candidates' outcomes to this JSON file")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def _graspm3_candidates(args: argparse.Namespace) -> tuple[list[Candidate], objects.ObjectSet]:
    names = args.objects or [n for n in graspm3.list_objects(args.trajectories) if "bottle" in n][:1]
    if not names:
        raise SystemExit("--objects: no object given and no bottle in the trajectories folder")
    objs = objects.from_graspm3(args.meshdata, names)
    cands = []
    for name in names:
        traj = graspm3.load_trajectories(Path(args.trajectories) / f"{name}.npy")
        traj = traj.canonicalised(rewrap=args.profile == "challenge")
        for b in range(len(traj)):
            cands.append(
                Candidate(
                    name,
                    traj.grasp_seqs[b],
                    float(traj.obj_scale[b]),
                    traj.obj_rotmat[b],
                    f"GraspM3 {name} trajectory {b} (canonicalised)",
                )
            )
    return cands[: args.max_candidates], objs


def _builtin_candidates(
    args: argparse.Namespace, finger_upper: np.ndarray
) -> tuple[list[Candidate], objects.ObjectSet]:
    objs = objects.builtin()
    names = args.objects or [n for n in objs.names if "bottle" in n][:1]
    objs = objs.subset(names)
    cands = []
    for name in names:
        eps = shapes.load_builtin_episodes(name)
        for k in range(len(eps)):
            if not scripted.is_upright(eps.obj_rotmat[k]):
                continue
            seqs, grid = scripted.candidates(
                eps.reset_command[k],
                objs.surface_points[objs.index(name)],
                float(eps.obj_scale[k]),
                eps.obj_rotmat[k],
                finger_upper=finger_upper,
            )
            for seq, prm in zip(seqs, grid):
                cands.append(
                    Candidate(
                        name,
                        seq,
                        float(eps.obj_scale[k]),
                        eps.obj_rotmat[k],
                        f"scripted side grasp on built-in {name}, episode {k}, {prm}",
                    )
                )
    return cands[: args.max_candidates], objs


def run(args: argparse.Namespace) -> int:
    engine, hand_label = engine_mod.make_engine(args.hand, {"profile": args.profile})
    use_graspm3 = args.trajectories is not None
    if use_graspm3 != (args.meshdata is not None):
        raise SystemExit("--trajectories and --meshdata go together")
    finger_upper = engine_mod.finger_limits(engine.describe_hand())[1]  # the limits of the hand simulated
    cands, objs = _graspm3_candidates(args) if use_graspm3 else _builtin_candidates(args, finger_upper)
    ids = dict(zip(objs.names, objs.register(engine)))
    cfg = engine.task_config()
    mass, friction = cfg["object"]["default_mass"], cfg["object"]["default_friction"]
    print(f"hand: {hand_label}; profile {args.profile}; {len(cands)} candidates on {', '.join(objs.names)}")
    rank = None
    if args.rank_by == "transfer":
        rank = transfer_rank(
            engine, args.transfer_config, args.meshdata, args.trajectories, args.transfer_episodes, mass, friction
        )
    demo, outcomes = pick(engine, ids, cands, hand_label, args.profile, mass, friction, not args.no_progress, rank)
    if args.json_path:
        Path(args.json_path).write_text(
            json.dumps(
                {
                    "kept": demo.source if demo else None,
                    "candidates": [{"source": c.source, **o} for c, o in zip(cands, outcomes)],
                },
                indent=1,
            )
        )
    if demo is None:
        best = max(outcomes, key=lambda o: o["max_lift_m"])
        raise SystemExit(
            f"pick-demo: none of the {len(cands)} candidates lifted and held its object (best max "
            f"lift {best['max_lift_m']:.3f} m); try other objects, trajectories or --max-candidates"
        )
    out = Path(args.out) if args.out else (builtin_demo_path() if not use_graspm3 else Path("demo.json"))
    demo.save(out)
    v = demo.verification
    ranked = f"; no-warp success on the transfer objects {v['rank']:.3f}" if "rank" in v else ""
    print(
        f"kept: {demo.source}\n  verified {v['verified']}/{v['candidates']} candidates; lift onset t_l = "
        f"{demo.lift_onset}; final lift {v['final_lift_m']:.3f} m{ranked}\n  wrote {out}"
    )
    return 0
