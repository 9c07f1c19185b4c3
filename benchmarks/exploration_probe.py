"""How often do sampled warps of the demo still lift their object? (sizing the policy's initial σ)

At initialisation the actor's mean is ≈ 0 (head gain 0.01), so the first iterations sample a = tanh(ã),
ã ~ N(0, σ²). This replays, for each σ, one such random warp per (training object, env) on the easy track and
prints the success, held and success ∧ held (the reward) rates; σ = 0 is the no-warp replay of the demo.

    python benchmarks/exploration_probe.py --meshdata $G/meshdata --trajectories $G/trajectories \\
        --demo models/graspm3-sample/demo.json --sigmas 0 0.8 0.3 0.15
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dexwarp_rs.core import config, engine
from dexwarp_rs.data import demo as demo_mod
from dexwarp_rs.data import episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshdata", default="")
    ap.add_argument("--trajectories", default="")
    ap.add_argument("--demo", required=True)
    ap.add_argument("--held-out-count", type=int, default=12)
    ap.add_argument("--split-seed", type=int, default=0)
    ap.add_argument("--envs-per-object", type=int, default=2)
    ap.add_argument("--sigmas", type=float, nargs="+", default=[0.0, 0.8, 0.3])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    data = episodes.load_training_data(
        args.meshdata, args.trajectories, held_out_count=args.held_out_count, split_seed=args.split_seed
    )
    demo = demo_mod.Demo.load(args.demo)
    eng, hand = engine.make_engine(None, {"profile": demo.profile or "physical"})
    ids = dict(zip(data.objects.names, data.objects.register(eng)))
    rng = np.random.default_rng(args.seed)
    eps = [(n, int(rng.integers(data.trajectory_count(n)))) for n in data.train for _ in range(args.envs_per_object)]
    observed = episodes.observe(eng, data, ids, eps, *engine.easy_physics(eng))  # the easy track (TaskConfig)
    print(f"{hand}; {len(eps)} episodes on {len(data.train)} training objects")
    for sigma in args.sigmas:
        t0 = time.perf_counter()
        noise = (
            rng.normal(0.0, sigma, (len(eps), config.ACTION_DIM))
            if sigma > 0
            else np.zeros((len(eps), config.ACTION_DIM))
        )
        r = episodes.replay(eng, demo, observed, np.tanh(noise))
        s, h = r["success"].astype(bool), r["held"].astype(bool)
        print(
            f"sigma {sigma:.2f}: success {s.mean():.3f}  held {h.mean():.3f}  success&held {(s & h).mean():.3f}"
            f"  ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
