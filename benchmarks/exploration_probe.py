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

from dexwarp_rs import config, demo as demo_mod, engine, train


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

    data = train.load_training_data(args.meshdata, args.trajectories, held_out_count=args.held_out_count,
                                    split_seed=args.split_seed)
    demo = demo_mod.Demo.load(args.demo)
    eng, hand = engine.make_engine(None, {"profile": demo.profile or "physical"})
    ids = dict(zip(data.objects.names, data.objects.register(eng)))
    rng = np.random.default_rng(args.seed)
    episodes = [(n, int(rng.integers(data.trajectory_count(n)))) for n in data.train for _ in range(args.envs_per_object)]
    batch = train.engine_batch(data, ids, episodes, config.EASY_MASS_KG, config.EASY_FRICTION)
    settled = np.asarray(eng.observe(batch)["obj_pose0"])[:, :3]
    print(f"{hand}; {len(episodes)} episodes on {len(data.train)} training objects")
    for sigma in args.sigmas:
        t0 = time.perf_counter()
        noise = rng.normal(0.0, sigma, (len(episodes), config.ACTION_DIM)) if sigma > 0 else np.zeros((len(episodes), config.ACTION_DIM))
        plans, lengths = train.warp_plans(demo, np.tanh(noise), settled, batch["reset_command"])
        r = eng.rollout(dict(batch, plans=plans, lengths=lengths))
        s, h = r["success"].astype(bool), r["held"].astype(bool)
        print(f"sigma {sigma:.2f}: success {s.mean():.3f}  held {h.mean():.3f}  success&held {(s & h).mean():.3f}"
              f"  ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
