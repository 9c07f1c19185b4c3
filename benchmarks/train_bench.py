"""Training throughput of `dexwarp train`: episodes per second and the share of time in simulation vs learning,
with and without the engine's warm-up reuse and early stop, measured in the same run.

Runs a few iterations of the real trainer on the built-in assets (or --meshdata/--trajectories) once per
variant, each from the same seed, and reports per variant the time spent in the engine (observe + warp +
rollout) and in learning (encode + act + PPO update), episodes/s over the whole iteration and over the
simulation alone, the ratio to the baseline, and whether the run's outcomes are identical to the baseline's
(every per-iteration metric except timings, and the final policy weights, bit for bit):

- `baseline`: `train.warmup_cache = 0`, no early stop: every episode's reset and warm-up simulated twice
  (observe, then rollout from scratch), as before the warm-up cache;
- `reuse`: the warm-up cache (`train.warmup_cache`, default 512): rollouts continue from the worlds observe
  left, and iterations of a rotation window (`train.rotate_every`) observe their episodes from the cache;
- `reuse+early_stop`: also `train.early_stop` (an episode ends once its object rests out of the hand's reach for
  the rest of the plan, `TaskConfig.early_stop`, so `success` and `held` cannot change);
- `baseline+1thread`, `reuse+1thread`, `reuse+early_stop+1thread`: the learner on one torch thread (`train.torch_threads = 1`, the default
  since it was measured here; the others run on torch's default, one per core, as `dexwarp train` did before).
  The PPO update's summation order depends on the thread count, so weights are compared between runs of equal
  thread count only.

Keep it short on shared machines:

    python benchmarks/train_bench.py --objects 4 --envs-per-object 4 --iterations 3
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

TIMING_KEYS = ("sim_seconds", "learn_seconds", "episodes_per_second")
VARIANTS = {
    "baseline": dict(warmup_cache=0, early_stop=False, torch_threads=0),
    "reuse": dict(early_stop=False, torch_threads=0),
    "reuse+early_stop": dict(early_stop=True, torch_threads=0),
    "baseline+1thread": dict(warmup_cache=0, early_stop=False, torch_threads=1),
    "reuse+1thread": dict(early_stop=False, torch_threads=1),
    "reuse+early_stop+1thread": dict(early_stop=True, torch_threads=1),
}


def run_variant(cfg, overrides: dict) -> tuple[list[dict], float, float, dict]:
    """(history, setup seconds, wall seconds of the iterations, final policy weights) of one training run."""
    from dexwarp_rs.learn.train import Trainer

    cfg = copy.deepcopy(cfg)
    cfg.train = dataclasses.replace(cfg.train, **overrides)
    with tempfile.TemporaryDirectory() as out:
        cfg.train.out_dir = out
        t0 = time.perf_counter()
        trainer = Trainer(cfg, progress=False)
        setup = time.perf_counter() - t0
        t1 = time.perf_counter()
        history = trainer.run()
        wall = time.perf_counter() - t1
    return history, setup, wall, {k: v.detach().clone() for k, v in trainer.policy.state_dict().items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--objects", type=int, default=4, help="first N training objects (sorted)")
    p.add_argument("--envs-per-object", type=int, default=4)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--meshdata", default="")
    p.add_argument("--trajectories", default="")
    p.add_argument("--epochs", type=int, help="PPO epochs (default: the config's)")
    p.add_argument("--minibatches", type=int, help="PPO minibatches (default: the config's)")
    p.add_argument(
        "--variants",
        nargs="+",
        choices=list(VARIANTS),
        default=["baseline", "reuse", "reuse+1thread"],
        help="the first is the reference of the ratios",
    )
    p.add_argument("--config", help="a run config TOML to start from")
    p.add_argument("--json", help="write the result here")
    args = p.parse_args(argv)

    import torch

    from dexwarp_rs.core.config import load_config
    from dexwarp_rs.data.episodes import default_sources, episode_files
    from dexwarp_rs.learn.train import TORCH_DEFAULT_THREADS

    cfg = load_config(args.config)
    traj = args.trajectories or str(default_sources()[1])
    names = tuple(list(episode_files(Path(traj)))[: args.objects])
    cfg.train.meshdata, cfg.train.trajectories = args.meshdata, args.trajectories
    cfg.train.objects, cfg.train.held_out, cfg.train.held_out_count = names, (), 0
    cfg.train.envs_per_object = args.envs_per_object
    cfg.train.iterations = args.iterations
    cfg.train.checkpoint_every = 10**6  # only the final checkpoint
    if args.epochs:
        cfg.ppo.epochs = args.epochs
    if args.minibatches:
        cfg.ppo.minibatches = args.minibatches

    variants: dict[str, dict] = {}
    reference: tuple[str, dict] | None = None
    same_threads: dict[int, tuple[str, list, dict]] = {}
    for name in args.variants:
        history, setup, wall, weights = run_variant(cfg, VARIANTS[name])
        sim = sum(m["sim_seconds"] for m in history)
        learn = sum(m["learn_seconds"] for m in history)
        episodes = sum(m["episodes"] for m in history)
        outcome = [{k: v for k, v in m.items() if k not in TIMING_KEYS} for m in history]
        r = {
            "train": {
                k: getattr(cfg.train, k) if k not in VARIANTS[name] else VARIANTS[name][k]
                for k in ("warmup_cache", "early_stop", "torch_threads")
            },
            "episodes": int(episodes),
            "setup_seconds": round(setup, 2),
            "wall_seconds": round(wall, 2),
            "episodes_per_second": round(episodes / wall, 3),
            "sim_seconds": round(sim, 2),
            "sim_episodes_per_second": round(episodes / sim, 3),
            "learn_seconds": round(learn, 2),
            "sim_share": round(sim / (sim + learn), 3),
            "per_iteration": [
                {
                    k: round(m[k], 3)
                    for k in ("sim_seconds", "learn_seconds", "episodes_per_second", "success_rate", "held_rate")
                }
                for m in history
            ],
        }
        threads = VARIANTS[name]["torch_threads"]
        if reference is None:
            reference = (name, r)
        else:
            ref_name, ref = reference
            r["speedup_vs_" + ref_name] = round(r["episodes_per_second"] / ref["episodes_per_second"], 3)
            r["sim_speedup_vs_" + ref_name] = round(r["sim_episodes_per_second"] / ref["sim_episodes_per_second"], 3)
        # Outcomes against the first variant of the same torch thread count (the update's summation order
        # depends on it). NaN-safe, bitwise: repr of every metric, and the weights' bytes.
        if threads in same_threads:
            peer, peer_outcome, peer_weights = same_threads[threads]
            r["identical_metrics_to_" + peer] = repr(outcome) == repr(peer_outcome)
            r["identical_weights_to_" + peer] = all(torch.equal(weights[k], peer_weights[k]) for k in peer_weights)
        else:
            same_threads[threads] = (name, outcome, weights)
        variants[name] = r
    result = {
        "objects": len(names),
        "envs_per_object": args.envs_per_object,
        "iterations": args.iterations,
        "rotate_every": cfg.train.rotate_every,
        "variants": variants,
        "cpu_count": os.cpu_count(),
        "torch_default_threads": TORCH_DEFAULT_THREADS,
    }
    text = json.dumps(result, indent=2)
    if args.json:
        from dexwarp_rs.core.jsonfile import write_json

        write_json(result, args.json)
    print(text)
    print()
    ref_name = args.variants[0]
    print(
        f"{'variant':<18} {'episodes/s':>10} {'sim episodes/s':>15} {'sim share':>9}  vs {ref_name} (all / sim)"
        "  outcomes identical to"
    )
    for name, r in variants.items():
        ratio = f"{r.get('speedup_vs_' + ref_name, 1.0):.2f}× / {r.get('sim_speedup_vs_' + ref_name, 1.0):.2f}×"
        peers = [k.removeprefix("identical_metrics_to_") for k in r if k.startswith("identical_metrics_to_")]
        same = ", ".join(f"{p}: {r['identical_metrics_to_' + p] and r['identical_weights_to_' + p]}" for p in peers)
        print(
            f"{name:<18} {r['episodes_per_second']:>10.3f} {r['sim_episodes_per_second']:>15.3f} "
            f"{r['sim_share']:>9.3f}  {ratio:>22}  {same}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
