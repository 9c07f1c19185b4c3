"""Three-way fidelity: dexwarp (rapier), the MuJoCo cross-check and Isaac Gym's labels on the same replays.

Draws a balanced sample of labelled GraspM3 trajectories (PER Isaac successes and PER Isaac failures, seeded),
replays them in MuJoCo (the `dexwarp crosscheck` model) and in dexwarp under each task-config override, and prints
for each engine the share of Isaac's successes it reproduces, the share of Isaac's failures it lifts anyway, its
agreement with Isaac and with MuJoCo, and how it holds the objects it lifts (``replay.hold_metrics``: finger gap,
hand–object force and penetration while lifting, medians over its successes). On a balanced sample, agreement with
Isaac = (reproduced + 1 − lifted failures) / 2.

    python benchmarks/three_way.py '[{}, {"contact": {"natural_frequency": 480}}]' --per 60
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from dexwarp_rs.core import paths
from dexwarp_rs.data import graspm3
from dexwarp_rs.fidelity import crosscheck, mjmodel, replay


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("configs", nargs="?", default="[{}]", help="JSON list of task-config overrides for dexwarp")
    ap.add_argument("--profile", default="challenge", choices=("physical", "challenge"))
    ap.add_argument("--per", type=int, default=60, help="Isaac successes and Isaac failures drawn (each)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--noslip-iterations",
        type=int,
        default=mjmodel.NOSLIP_ITERATIONS,
        metavar="N",
        help="the MuJoCo model's noslip sweeps (0: MuJoCo's soft friction; `dexwarp crosscheck --help`)",
    )
    args = ap.parse_args()
    g3 = paths.graspm3_dir()
    if g3 is None:
        raise SystemExit("no GraspM3 data: set $DEXWARP_DATA")
    labels = graspm3.load_labels(g3 / "isaac_replay_labels.json")
    sc = crosscheck.make_scenario(max_episodes=10**6, profile=args.profile, noslip_iterations=args.noslip_iterations)
    lab = []
    for e in sc.episodes:
        x = labels.get(sc.objects.names[e.object_index], e.traj_index)
        lab.append(x.label if x is not None else None)
    rng = np.random.default_rng(args.seed)
    succ = [i for i, x in enumerate(lab) if x == "success"]
    fail = [i for i, x in enumerate(lab) if x == "failure"]
    pick = sorted(
        rng.choice(succ, args.per, replace=False).tolist() + rng.choice(fail, args.per, replace=False).tolist()
    )
    eps = [sc.episodes[i] for i in pick]
    isaac = np.array([lab[i] == "success" for i in pick])
    mj = [sc.run_mujoco(e, record=True) for e in eps]
    ms = np.array([m["success"] for m in mj], dtype=bool)
    print(
        f"{len(eps)} labelled replays ({args.per} Isaac successes, {args.per} failures), profile {args.profile}, "
        f"MuJoCo noslip iterations {sc.noslip_iterations}"
    )
    plans = np.stack([e.plan for e in eps])
    lengths = np.array([len(e.plan) for e in eps])

    def line(
        name: str, ok: np.ndarray, joints: list, joint_trace: np.ndarray, contact_trace: np.ndarray, extra: str = ""
    ) -> None:
        hold = replay.hold_medians(replay.hold_metrics(joints, plans, lengths, joint_trace, contact_trace), ok)
        print(
            f"{name}: Isaac successes reproduced {ok[isaac].mean():.3f}, Isaac failures lifted {ok[~isaac].mean():.3f}, "
            f"agreement with Isaac {np.mean(ok == isaac):.3f}{extra}; while lifting: finger gap "
            f"{hold['finger_gap_rad']:.4f} rad, hand-object force {hold['hold_force_N']:.0f} N, penetration "
            f"{1e3 * hold['hold_depth_m']:.1f} mm",
            flush=True,
        )

    joints, rows = sc.hand_desc["joints"], plans.shape[1] + 1
    line(
        "MuJoCo",
        ms,
        joints,
        crosscheck.stacked_trace(mj, "trace_joint_pos", rows, len(joints)),
        crosscheck.stacked_trace(mj, "trace_contact", rows, 2),
        f", diverged {sum(m['status'] != 0 for m in mj)}",
    )
    for override in json.loads(args.configs):
        eng, ids = sc.engine_variant(override)
        res = eng.rollout(crosscheck.episode_batch(eps, ids), record=np.ones(len(eps), dtype=bool))
        ok = res["success"].astype(bool)
        line(
            f"dexwarp {json.dumps(override)}",
            ok,
            eng.describe_hand()["joints"],
            res["trace_joint_pos"],
            res["trace_contact"],
            f", agreement with MuJoCo {np.mean(ok == ms):.3f}, diverged {int(np.sum(res['status'] != 0))}",
        )


if __name__ == "__main__":
    main()
