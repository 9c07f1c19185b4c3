"""``dexwarp render --checkpoint MODEL``: a trained policy's episode drawn beside the no-warp replay of its demo.

The policy, its demo and encoder are read as ``dexwarp eval`` reads them (``evaluate.load_policy``), and the
episode runs through the one episode pipeline (``data.episodes``): ``observe`` (reset + warm-up, what the
policy sees), the policy's deterministic action tanh(μ(o)) (``evaluate.policy_actions``) and the zero action
(the no-warp baseline), and ``replay`` of both warped plans with their traces recorded. ``fidelity.render``
draws the two recorded episodes side by side, labelled "policy" and "no warp" with their outcomes.

Objects: as ``dexwarp render`` without a checkpoint: the data folder's GraspM3 set when it has one, else the
built-in shapes (``--meshdata``/``--trajectories`` name others), or one mesh file (``--mesh``, its episodes
generated as ``dexwarp eval --mesh`` generates them). Physics: the checkpoint's profile and TaskConfig
overrides, the easy track's mass and friction unless ``--mass`` / ``--friction`` say otherwise.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .core import paths
from .core.jsonfile import write_json
from .data.episodes import default_sources, episode_files, load_training_data, observe, replay
from .fidelity import render
from .fidelity.crosscheck import default_graspm3
from .learn.encoder import EmbeddingCache
from .learn.evaluate import load_policy, policy_actions

LABELS = ("policy", "no warp")  # the two panels, left to right
KEYS = ("policy", "no_warp")  # their entries in the JSON


def main(args: argparse.Namespace, size: tuple[int, int]) -> int:
    """``dexwarp render`` with ``--checkpoint`` (``render_cmd.main`` has checked the shared options)."""
    try:
        trained = load_policy(args.checkpoint, encoder=args.encoder, hand=args.hand)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        raise SystemExit(f"dexwarp render: {exc}") from exc
    if args.profile and args.profile != trained.profile:
        raise SystemExit(f"--profile: with --checkpoint the profile is the checkpoint's ({trained.profile})")
    chosen, platform = render.choose_backend(args.backend)
    meshdata, trajectories = args.meshdata, args.trajectories
    if not args.mesh and meshdata is None:
        found_traj, found_mesh = default_graspm3()
        if found_traj is not None:
            meshdata, trajectories = str(found_mesh), str(found_traj)
    try:
        if args.mesh or args.object:
            names: tuple[str, ...] = (args.object,) if args.object else ()
        else:  # the first object, as without a checkpoint
            names = tuple(list(episode_files(Path(trajectories) if trajectories else default_sources()[1]))[:1])
        data = load_training_data(
            meshdata or "",
            trajectories or "",
            names,
            canonicalise=trained.config.train.canonicalise,
            meshes=[args.mesh] if args.mesh else (),
            mesh_scale=args.mesh_scale,
            mesh_up=args.mesh_up,
        )
    except (ValueError, FileNotFoundError, KeyError) as exc:
        raise SystemExit(f"dexwarp render: {exc}") from exc
    name = data.objects.names[0]
    if args.episode >= data.trajectory_count(name):
        raise SystemExit(f"--episode: {name} has only {data.trajectory_count(name)} episodes")
    engine, hand_label = trained.make_engine()
    ids = dict(zip(data.objects.names, data.objects.register(engine)))
    episode = (name, args.episode)
    # Both rows are the same episode: one warm-up (the engine's warm-up cache), two plans.
    observed = observe(engine, data, ids, [episode, episode], args.mass, args.friction)
    action = policy_actions(trained.policy, EmbeddingCache(trained.encoder, data), observed)[0]
    actions = np.stack([action, np.zeros_like(action)])
    result = replay(engine, trained.demo, observed, actions, record=True)
    drawn = render.draw_rollout(
        engine,
        observed.batch,
        result,
        Path(args.out),
        labels=LABELS,
        backend=chosen,
        platform=platform,
        size=size,
        fps=args.fps,
    )
    rows = dict(zip(KEYS, drawn["episodes"]))
    label = f"{name}#{args.episode}"
    print(
        f"{label}: "
        + "; ".join(f"{text}: {render.outcome_text(rows[key])}" for text, key in zip(LABELS, KEYS))
        + f"; {render.drawn_with(drawn, args.out)}"
    )
    if args.json:
        write_json(
            {
                "checkpoint": paths.portable(trained.path),
                "iteration": int(trained.checkpoint["iteration"]),
                "episode": label,
                "object": name,
                "trajectory": args.episode,
                "hand": paths.portable_label(hand_label),
                "action": action,
                "out": args.out,
                "backend": drawn["backend"],
                "gl_platform": drawn["gl_platform"],
                "frames": drawn["frames"],
                "episodes": rows,
            },
            args.json,
        )
    return 0
