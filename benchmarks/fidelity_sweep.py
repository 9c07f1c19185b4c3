"""Fidelity sweep: per task-config override, how the engine's replays agree with Isaac Gym's labels.

Replays every `stride`-th Isaac-labelled GraspM3 trajectory (canonicalised like Isaac's filter) for each config
and prints the per-trajectory agreement, the share of Isaac's known successes reproduced, the success rate, and
how the hand holds the object (``replay.hold_metrics`` over plan frames 36–55: how far the driven finger joints
stay short of their targets, Isaac's ≈0.11 rad per the fidelity notes, and the hand–object normal force and
deepest penetration from `trace_contact`; medians over the episodes that succeed here).

    python benchmarks/fidelity_sweep.py '[{}, {"solver": {"substeps": 8}}]' --stride 2 --half A --json sweep.json

Besides the agreement it prints the balanced accuracy (mean of the recalls of Isaac's successes and failures) and
the AUC of the final lift against Isaac's labels (how well the engine *ranks* grasps, whatever its threshold),
and each config's per-replay success agreement with the first config (``self_agreement``): with numerics-only
overrides (more sweeps, substeps, a shorter step) it is the engine's agreement with itself, the noise floor any
per-replay agreement with Isaac is read against.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

from dexwarp_rs.core import engine, paths
from dexwarp_rs.core.jsonfile import write_json
from dexwarp_rs.data import graspm3, objects
from dexwarp_rs.fidelity import grasp_stats, replay


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("configs", help="JSON list of task-config overrides (merged over the profile's defaults)")
    ap.add_argument("--profile", default="challenge", choices=("physical", "challenge"))
    ap.add_argument("--stride", type=int, default=1, help="use every STRIDE-th labelled trajectory")
    ap.add_argument("--hand", default=None)
    ap.add_argument("--objects", default=None, help="comma-separated object names (default: all)")
    ap.add_argument("--json", dest="json_path", default=None, help="write every row's figures to this JSON file")
    ap.add_argument(
        "--half",
        default="all",
        choices=("A", "B", "all"),
        help="the fixed seeded half of the objects (grasp_stats.object_half): settings are chosen on A",
    )
    ap.add_argument(
        "--ensemble-json",
        default=None,
        help="with two or more configs: write grasp_stats.ensemble_metrics of all of them (their per-replay "
        "agreement with each other and their vote against Isaac's labels) to this JSON file",
    )
    args = ap.parse_args()
    g3 = paths.graspm3_dir()
    if g3 is None:
        raise SystemExit("no GraspM3 data: set $DEXWARP_DATA")
    labels = graspm3.load_labels(g3 / "isaac_replay_labels.json")
    names = graspm3.list_objects(g3 / "trajectories")
    if args.objects:
        names = [n for n in names if n in set(args.objects.split(","))]
    if args.half != "all":
        names = grasp_stats.object_half(names)[0 if args.half == "A" else 1]
    rows = []
    first_ok = None
    for override in json.loads(args.configs):
        cfg = {"profile": args.profile, **override}
        eng, hand = engine.make_engine(args.hand, cfg)
        objs = objects.from_graspm3(g3 / "meshdata", names)
        ids = dict(zip(objs.names, objs.register(eng)))
        # The replayed mass and friction are the engine's (task-spec §5.2), so `object` overrides apply.
        rs = replay.build(g3 / "trajectories", names, ids, args.profile, *engine.easy_physics(eng))
        lab = [labels.get(n, int(b)) for n, b in zip(rs.names, rs.traj_index)]
        sel = np.array([i for i, x in enumerate(lab) if x is not None and x.label in ("success", "failure")])
        sel = sel[:: args.stride]
        batch = {k: v[sel] for k, v in rs.batch.as_dict().items()}
        t0 = time.perf_counter()
        res = eng.rollout(batch, record=np.ones(len(sel), dtype=bool))
        ok = res["success"].astype(bool)
        first_ok = ok if first_ok is None else first_ok
        self_agreement = float(np.mean(ok == first_ok))
        isaac = np.array([lab[i].label == "success" for i in sel])
        conf = replay.confusion(ok, [lab[i].label for i in sel])
        # An episode that diverged before its first control step has no trace: traces are indexed by trace_index.
        ti = res["trace_index"]
        hold = replay.hold_medians(
            replay.hold_metrics(
                eng.describe_hand()["joints"],
                batch["plans"][ti],
                batch["lengths"][ti],
                res["trace_joint_pos"],
                res["trace_contact"],
            ),
            ok[ti],
        )
        lm = grasp_stats.label_metrics(ok, isaac)
        fail_recall, balanced = lm["failure_recall"], lm["balanced_accuracy"]
        auc = grasp_stats.auc(res["final_lift"], isaac)
        print(
            f"{json.dumps(override)}: n={conf['labelled']} agreement={conf['agreement']:.3f} "
            f"balanced={balanced:.3f} failures_reproduced={fail_recall:.3f} auc_final_lift={auc:.3f} "
            f"isaac_successes_reproduced={conf['isaac_successes_reproduced']:.3f} "
            f"success={conf['dexwarp_success_rate_on_labelled']:.3f} "
            f"finger_gap_rad={hold['finger_gap_rad']:.4f} hold_force_N={hold['hold_force_N']:.0f} "
            f"hold_depth_mm={1e3 * hold['hold_depth_m']:.1f} self_agreement={self_agreement:.3f} "
            f"diverged={int(np.sum(res['status'] != 0))} ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
        rows.append(
            {
                "override": override,
                "half": args.half,
                "stride": args.stride,
                **conf,
                "failure_recall": fail_recall,
                "balanced_accuracy": balanced,
                "auc_final_lift": auc,
                "self_agreement": self_agreement,
                **hold,
                "diverged": int(np.sum(res["status"] != 0)),
                # per replay, in the selection's order: what an ensemble of configs or a plot needs
                "replays": [f"{rs.names[i]}:{int(rs.traj_index[i])}" for i in sel],
                "isaac_success": isaac.astype(int).tolist(),
                "success": ok.astype(int).tolist(),
                "final_lift": np.asarray(res["final_lift"], dtype=float).round(5).tolist(),
            }
        )
        if args.json_path:
            write_json(rows, args.json_path, indent=1)
        reasons = Counter(r.split(":")[0] for r, s in zip(res["status_reason"], res["status"]) if s != 0)
        if reasons:
            print("  diverged because: " + "; ".join(f"{n}× {r}" for r, n in reasons.most_common(3)), flush=True)
    if len(rows) > 1:
        ens = grasp_stats.ensemble_metrics(np.array([r["success"] for r in rows]), np.array(rows[0]["isaac_success"]))
        rate = {k: "-" if v is None else f"{v:.3f}" for k, v in ens["isaac_success_rate"].items()}
        print(
            f"ensemble of the {len(rows)} configs: self_agreement={ens['self_agreement']['mean']:.3f} "
            f"(min {ens['self_agreement']['min']:.3f}) unanimous={ens['unanimous_share']:.3f} "
            f"vote_auc={ens['vote_auc']:.3f} majority_balanced={ens['majority']['balanced_accuracy']:.3f} "
            f"isaac_success_where_all_succeed={rate['all_succeed']} all_fail={rate['all_fail']} split={rate['split']}",
            flush=True,
        )
        if args.ensemble_json:
            write_json({"overrides": [r["override"] for r in rows], **ens}, args.ensemble_json)


if __name__ == "__main__":
    main()
