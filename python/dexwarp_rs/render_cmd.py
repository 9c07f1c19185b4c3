"""``dexwarp render``: one episode of the rapier engine as an animated GIF (the command; drawing is
``fidelity.render``'s).

Without ``--checkpoint`` the episode is a GraspM3 replay, or a built-in shape or a mesh file (``--mesh``) with
the scripted grasp (``crosscheck.make_scenario``). With ``--checkpoint`` it is the trained policy's episode
beside the no-warp replay of its demo (``dexwarp_rs.render_policy``).

This module stays free of torch, so that ``dexwarp render --help`` and the scripted episodes load fast: like
``cli`` with the tool modules, it imports ``render_policy`` (which needs ``learn``, hence torch) only when a
``--checkpoint`` is given.
"""

from __future__ import annotations

import argparse
import importlib
import math
from pathlib import Path

from .core.engine import PROFILES
from .core.jsonfile import write_json
from .data import shapes
from .fidelity import render
from .fidelity.crosscheck import make_scenario

POLICY_MODULE = "dexwarp_rs.render_policy"  # the --checkpoint half, imported when it runs


def register(subparsers: argparse._SubParsersAction) -> None:
    """Adds ``dexwarp render``."""
    p = subparsers.add_parser(
        "render",
        help="draw one episode of the rapier engine as an animated GIF",
        description="Simulates one episode in the rapier engine with its trace recorded and writes an "
        "animated GIF: MuJoCo's offscreen renderer when an OpenGL platform works (MUJOCO_GL=egl or "
        "osmesa), else a matplotlib plot of the palm path and the object trajectory. The episode is a "
        "GraspM3 replay (the data folder's, or --meshdata/--trajectories), a built-in shape or a mesh "
        "file (--mesh) with a scripted grasp; with --checkpoint, the trained policy's episode drawn beside "
        "the no-warp replay of its demo (two panels, 'policy' and 'no warp', each with its outcome).",
    )
    p.add_argument("--hand", help="hand URDF (default: the official URDF from the data folder, else the built-in hand)")
    p.add_argument("--meshdata", help="GraspM3-layout meshdata folder (with --trajectories)")
    p.add_argument("--trajectories", help="GraspM3 trajectories folder (with --meshdata)")
    p.add_argument("--object", help="object name (default: the first object)")
    shapes.add_mesh_arguments(p, None)
    p.add_argument(
        "--checkpoint",
        metavar="MODEL",
        help="a training checkpoint or an exported model (file, or a folder such as models/graspm3-sample/): "
        "draw its policy's episode beside the no-warp one",
    )
    p.add_argument("--encoder", metavar="PT", help="with --checkpoint: encoder weights, if moved since training")
    p.add_argument("--episode", type=int, default=0, help="trajectory / episode index of that object (default 0)")
    p.add_argument(
        "--profile",
        choices=PROFILES,
        help="physics profile (default physical; with --checkpoint, the checkpoint's)",
    )
    p.add_argument("--mass", type=float, help="object mass in kg (default: the config's)")
    p.add_argument("--friction", type=float, help="object friction (default: the config's)")
    p.add_argument(
        "--backend",
        choices=("auto", "mujoco", "matplotlib"),
        default="auto",
        help="drawing backend (default: MuJoCo when OpenGL works, else matplotlib)",
    )
    p.add_argument(
        "--size",
        default=f"{render.DEFAULT_SIZE[0]}x{render.DEFAULT_SIZE[1]}",
        help="frame size WxH in pixels (of each panel)",
    )
    p.add_argument("--fps", type=float, default=render.DEFAULT_FPS, help="GIF frame rate (default: 20, real time)")
    p.add_argument("--out", required=True, help="output GIF path")
    p.add_argument("--json", metavar="OUT", help="also write the episodes' outcomes as JSON here")
    p.set_defaults(func=main)


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--size: expected WxH, e.g. 480x360, got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise SystemExit(f"--size: each side must be in 16..4096 pixels, got {text!r}")
    return w, h


def check_args(args: argparse.Namespace) -> tuple[int, int]:
    """The options both halves share, checked; returns the panel size."""
    size = parse_size(args.size)
    if not (math.isfinite(args.fps) and args.fps > 0):
        raise SystemExit(f"--fps: expected a positive number, got {args.fps}")
    if args.episode < 0:
        raise SystemExit(f"--episode: expected >= 0, got {args.episode}")
    if args.mesh and (args.object or args.meshdata or args.trajectories):
        raise SystemExit("--mesh: the mesh is the object; leave out --object, --meshdata and --trajectories")
    if (args.meshdata is None) != (args.trajectories is None):
        raise SystemExit("--trajectories and --meshdata go together (give both or neither)")
    if args.encoder and not args.checkpoint:
        raise SystemExit("--encoder: only with --checkpoint")
    return size


def main(args: argparse.Namespace) -> int:
    size = check_args(args)
    if args.checkpoint:
        return int(importlib.import_module(POLICY_MODULE).main(args, size))
    try:
        scenario = make_scenario(
            hand=args.hand,
            meshdata=args.meshdata,
            trajectories=args.trajectories,
            object_names=[args.object] if args.object else None,
            max_episodes=args.episode + 1,
            profile=args.profile or "physical",
            mass=args.mass,
            friction=args.friction,
            first_object_only=True,
            meshes=[args.mesh] if args.mesh else (),
            mesh_scale=args.mesh_scale,
            mesh_up=args.mesh_up,
        )
    except (ValueError, FileNotFoundError, KeyError) as exc:
        raise SystemExit(f"dexwarp render: {exc}") from exc
    index = args.episode
    if index >= len(scenario.episodes):
        raise SystemExit(f"--episode: {scenario.objects.names[0]} has only {len(scenario.episodes)} episodes")
    row = render.render_episode(scenario, index, Path(args.out), backend=args.backend, size=size, fps=args.fps)
    print(
        f"{row['episode']}: {render.outcome_text(row)} final lift {float(row['final_lift']):.3f} m; "
        + render.drawn_with(row, args.out)
    )
    if args.json:
        write_json({"source": scenario.source, "out": args.out, **row}, args.json)
    return 0
