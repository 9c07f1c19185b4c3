"""Training throughput of `dexwarp train`: episodes per second and the share of time in simulation vs learning.

Runs a few iterations of the real trainer on the built-in assets (or --meshdata/--trajectories) and
reports, per iteration and in total, the time spent in the engine (observe + warp + rollout) and in
learning (encode + act + PPO update). Keep it short on shared machines:

    python benchmarks/train_bench.py --objects 4 --envs-per-object 4 --iterations 3
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--objects", type=int, default=4, help="first N training objects (sorted)")
    p.add_argument("--envs-per-object", type=int, default=4)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--meshdata", default="")
    p.add_argument("--trajectories", default="")
    p.add_argument("--epochs", type=int, help="PPO epochs (default: the config's)")
    p.add_argument("--minibatches", type=int, help="PPO minibatches (default: the config's)")
    p.add_argument("--config", help="a run config TOML to start from")
    p.add_argument("--json", help="write the result here")
    args = p.parse_args(argv)

    from dexwarp_rs.config import load_config
    from dexwarp_rs.train import Trainer, _episode_files, default_sources

    cfg = load_config(args.config)
    traj = args.trajectories or str(default_sources()[1])
    names = tuple(list(_episode_files(__import__("pathlib").Path(traj)))[: args.objects])
    with tempfile.TemporaryDirectory() as out:
        cfg.train.meshdata, cfg.train.trajectories = args.meshdata, args.trajectories
        cfg.train.objects, cfg.train.held_out, cfg.train.held_out_count = names, (), 0
        cfg.train.envs_per_object = args.envs_per_object
        cfg.train.iterations = args.iterations
        cfg.train.checkpoint_every = 10**6  # only the final checkpoint
        cfg.train.out_dir = out
        if args.epochs:
            cfg.ppo.epochs = args.epochs
        if args.minibatches:
            cfg.ppo.minibatches = args.minibatches
        t0 = time.perf_counter()
        trainer = Trainer(cfg, progress=False)
        setup = time.perf_counter() - t0
        t1 = time.perf_counter()
        history = trainer.run()
        wall = time.perf_counter() - t1
    sim = sum(m["sim_seconds"] for m in history)
    learn = sum(m["learn_seconds"] for m in history)
    episodes = sum(m["episodes"] for m in history)
    result = {
        "objects": len(names),
        "envs_per_object": args.envs_per_object,
        "iterations": args.iterations,
        "episodes": int(episodes),
        "setup_seconds": round(setup, 2),
        "wall_seconds": round(wall, 2),
        "episodes_per_second": round(episodes / wall, 3),
        "sim_seconds": round(sim, 2),
        "learn_seconds": round(learn, 2),
        "sim_share": round(sim / (sim + learn), 3),
        "learn_share": round(learn / (sim + learn), 3),
        "per_iteration": [{k: round(m[k], 3) for k in ("sim_seconds", "learn_seconds", "episodes_per_second", "success_rate")} for m in history],
        "cpu_count": os.cpu_count(),
        "torch_threads": __import__("torch").get_num_threads(),
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
