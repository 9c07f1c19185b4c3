"""Rollout throughput: dexwarp's rapier engine against MuJoCo on the same scenes and plans.

Both engines run the same episodes (``dexwarp_rs.fidelity.crosscheck.make_scenario``: GraspM3 replays when the data
folder is there, else the built-in shapes with scripted grasps) with fixed-length episodes (no early stop):
2 + 120 warm-up + 6 × plan-length physics steps each. A "physics step" is 1/120 s of simulated time in both
engines, so steps per second compare simulated seconds per wall second; MuJoCo subdivides each into
``mjmodel.MJ_SUBSTEPS`` steps of 1/720 s (its own ``mj_step`` count is printed separately).

Printed: physics steps per second per core and episodes per second for both (one thread each; MuJoCo is
``mj_step`` in a Python loop with the per-step effort clamp, its model compilation timed apart; MuJoCo runs
twice, as the cross-check's model with its noslip friction pass and with MuJoCo's soft friction, its cheapest
stable configuration), dexwarp's scaling from 1 to all cores (``num_threads``), its end-to-end episodes/s
with early termination on all cores, and, last, ``ratio dexwarp/mujoco per core: X.XX`` against the faster
of the two MuJoCo runs.

Usage: python benchmarks/rollout_bench.py [--episodes 8] [--mujoco-episodes 8] [--threads 1,2] [--config JSON] [...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    from dexwarp_rs.fidelity import crosscheck, mjepisode, mjmodel

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=8, help="dexwarp episodes per measurement (default 8)")
    parser.add_argument(
        "--mujoco-episodes",
        type=int,
        default=None,
        help="MuJoCo episodes (default: the same as --episodes; they are slower to build)",
    )
    parser.add_argument("--threads", help="comma-separated thread counts for the scaling run (default 1..all cores)")
    parser.add_argument("--hand")
    parser.add_argument("--meshdata")
    parser.add_argument("--trajectories")
    parser.add_argument("--objects", help="comma-separated object names")
    parser.add_argument("--profile", choices=("physical", "challenge"), default="physical")
    parser.add_argument(
        "--noslip-iterations",
        type=int,
        default=mjmodel.NOSLIP_ITERATIONS,
        metavar="N",
        help="the MuJoCo model's noslip sweeps (default: the cross-check's); MuJoCo is also timed "
        "with 0, its soft friction",
    )
    parser.add_argument(
        "--config",
        default="{}",
        help='JSON task-config overrides for both engines, e.g. \'{"solver": {"substeps": 4, "pgs_iterations": 16}}\'',
    )
    parser.add_argument("--json", metavar="PATH", help="also write the measured figures here")
    args = parser.parse_args(argv)

    cores = os.cpu_count() or 1
    threads = [int(t) for t in args.threads.split(",")] if args.threads else list(range(1, cores + 1))
    if args.episodes < 1 or any(t < 1 for t in threads):
        raise SystemExit("--episodes and --threads must be positive")
    n_mj = args.mujoco_episodes or args.episodes
    names = [n.strip() for n in args.objects.split(",")] if args.objects else None
    scenario = crosscheck.make_scenario(
        hand=args.hand,
        meshdata=args.meshdata,
        trajectories=args.trajectories,
        object_names=names,
        max_episodes=max(args.episodes, n_mj),
        profile=args.profile,
        config=json.loads(args.config),
        noslip_iterations=args.noslip_iterations,
    )
    episodes = scenario.episodes[: args.episodes]
    batch = scenario.batch(episodes)
    print(
        f"scenes: {scenario.source}; {len(episodes)} dexwarp / {min(n_mj, len(scenario.episodes))} MuJoCo "
        f"episodes; hand: {scenario.hand_label}; profile: {args.profile}; overrides {args.config}; {cores} cores"
    )

    # dexwarp, one thread, fixed length
    scenario.engine.rollout(scenario.batch(episodes[:1]), num_threads=1)  # warm caches
    res, t_dw = _timed(lambda: scenario.engine.rollout(batch, early_stop=False, num_threads=1))
    steps_dw = int(np.sum(res["steps"]))
    sps_dw = steps_dw / t_dw
    print(
        f"dexwarp (1 thread): {steps_dw} physics steps in {t_dw:.2f} s: {sps_dw:,.0f} steps/s per core, "
        f"{len(episodes) / t_dw:.2f} episodes/s"
    )

    # MuJoCo, one thread, fixed length: the cross-check's model, and with MuJoCo's soft friction (no noslip
    # pass, its cheapest stable configuration: the ratio on the last line is against the faster of the two)
    mj_eps = scenario.episodes[:n_mj]
    sps_mj: dict[int, float] = {}
    mj_report: dict[str, dict] = {}
    for noslip in dict.fromkeys((scenario.noslip_iterations, 0)):
        t_build = t_sim = 0.0
        steps_mj = substeps_mj = 0
        for e in mj_eps:
            scene, tb = _timed(lambda e=e, noslip=noslip: scenario.mujoco_scene(e, noslip_iterations=noslip))
            r, ts = _timed(lambda e=e, scene=scene: mjepisode.run_scene(scene, scenario.objects, e))
            t_build += tb
            t_sim += ts
            steps_mj += int(r["steps"])
            substeps_mj += int(r["mj_steps"])
        sps_mj[noslip] = steps_mj / t_sim
        mj_report[f"noslip_{noslip}"] = {
            "episodes": len(mj_eps),
            "physics_steps": steps_mj,
            "mj_steps": substeps_mj,
            "seconds": round(t_sim, 3),
            "steps_per_second_per_core": round(sps_mj[noslip], 1),
            "compile_ms_per_episode": round(t_build / len(mj_eps) * 1e3, 1),
        }
        print(
            f"MuJoCo, noslip iterations {noslip} (1 thread): {steps_mj} physics steps ({substeps_mj} mj_step of "
            f"{scenario.task_config['timing']['physics_dt'] / mjmodel.MJ_SUBSTEPS * 1e3:.3f} ms) in {t_sim:.2f} s: "
            f"{sps_mj[noslip]:,.0f} steps/s per core ({substeps_mj / t_sim:,.0f} mj_step/s, "
            f"{t_sim / substeps_mj * 1e6:.1f} µs each), {len(mj_eps) / t_sim:.2f} episodes/s; "
            f"+ model compilation {t_build / len(mj_eps) * 1e3:.0f} ms per episode "
            f"({len(mj_eps) / (t_sim + t_build):.2f} episodes/s with it)"
        )

    # dexwarp scaling
    base = None
    scaling: dict[str, float] = {}
    for k in threads:
        _, t = _timed(lambda k=k: scenario.engine.rollout(batch, early_stop=False, num_threads=k))
        eps = len(episodes) / t
        base = base or eps
        scaling[str(k)] = round(eps, 3)
        print(
            f"dexwarp {k} thread(s): {eps:.2f} episodes/s ({eps / base:.2f}× of 1 thread, {steps_dw / t:,.0f} steps/s)"
        )

    # dexwarp end to end, early termination, all cores
    res_es, t_es = _timed(lambda: scenario.engine.rollout(batch, early_stop=True, num_threads=max(threads)))
    print(
        f"dexwarp end-to-end with early stop ({max(threads)} threads): {len(episodes) / t_es:.2f} episodes/s "
        f"({int(np.sum(res_es['steps']))} of {steps_dw} physics steps simulated)"
    )

    for noslip, sps in sps_mj.items():
        print(f"ratio dexwarp/mujoco (noslip iterations {noslip}) per core: {sps_dw / sps:.2f}")
    print(f"ratio dexwarp/mujoco per core: {sps_dw / max(sps_mj.values()):.2f}")
    if args.json:
        report = {
            "scenes": scenario.source,
            "profile": args.profile,
            "config": json.loads(args.config),
            "cores": cores,
            "dexwarp": {
                "episodes": len(episodes),
                "physics_steps": steps_dw,
                "seconds": round(t_dw, 3),
                "steps_per_second_per_core": round(sps_dw, 1),
                "episodes_per_second_by_threads": scaling,
                "early_stop_episodes_per_second": round(len(episodes) / t_es, 3),
            },
            "mujoco": mj_report,
            "ratio_per_core": {k: round(sps_dw / v["steps_per_second_per_core"], 3) for k, v in mj_report.items()},
            "ratio_per_core_vs_faster_mujoco": round(sps_dw / max(sps_mj.values()), 3),
        }
        from dexwarp_rs.core.jsonfile import write_json

        write_json(report, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
