"""``dexwarp replay``: the challenge's demo filter (task-spec §7.3 step 5) on the dexwarp engine.

Every trajectory is replayed open-loop: frame 0 is the reset pose, frames 1..69 are the plan, one frame per
control step. Trajectories are canonicalised first, as Isaac's filter did (task-spec §6): with the `challenge`
profile the Euler angles are re-wrapped exactly like Isaac (keeping its 2π jumps); with `physical` they are
unwrapped. With Isaac's labels (``isaac_replay_labels.json``) the report adds the confusion matrix and the
per-trajectory agreement; with Isaac's success traces (``isaac_success_traces.json``) it adds, on Isaac's known
successes, the share reproduced, the object-height RMS difference and the settled-height difference.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import data, objects, paths


@dataclass
class ReplaySet:
    """Episodes of a replay: per episode its object name and trajectory index, and the engine batch."""

    names: list[str]
    traj_index: np.ndarray
    batch: Any


def build(traj_dir: Path, names: list[str], ids: dict[str, int], profile: str, mass: float, friction: float,
          max_per_object: int | None = None) -> ReplaySet:
    from . import engine as engine_mod

    ep_names, idx, seqs, scale, rot = [], [], [], [], []
    for name in names:
        traj = data.load_trajectories(traj_dir / f"{name}.npy").canonicalised(rewrap=profile == "challenge")
        count = len(traj) if max_per_object is None else min(len(traj), max_per_object)
        for b in range(count):
            ep_names.append(name)
            idx.append(b)
            seqs.append(traj.grasp_seqs[b])
            scale.append(traj.obj_scale[b])
            rot.append(traj.obj_rotmat[b])
    batch = engine_mod.Batch.replay([ids[n_] for n_ in ep_names], np.stack(seqs), scale, np.stack(rot), mass,
                                    friction)
    return ReplaySet(ep_names, np.array(idx), batch)


def confusion(ours: np.ndarray, labels: list[str | None]) -> dict[str, Any]:
    """Confusion matrix of our success against Isaac's labels, on labelled (success/failure) episodes."""
    lab = np.array([lbl if lbl in ("success", "failure") else "" for lbl in labels])
    known = lab != ""
    isaac = lab == "success"
    m = {
        "both_success": int(np.sum(known & isaac & ours)), "both_failure": int(np.sum(known & ~isaac & ~ours)),
        "dexwarp_success_isaac_failure": int(np.sum(known & ~isaac & ours)),
        "dexwarp_failure_isaac_success": int(np.sum(known & isaac & ~ours)),
    }
    n = int(known.sum())
    m["labelled"] = n
    m["agreement"] = (m["both_success"] + m["both_failure"]) / n if n else None
    m["isaac_success_rate"] = float(isaac[known].mean()) if n else None
    m["dexwarp_success_rate_on_labelled"] = float(ours[known].mean()) if n else None
    m["isaac_successes_reproduced"] = m["both_success"] / int((known & isaac).sum()) if (known & isaac).any() else None
    return m


DIVERGENCE_M = 0.01  # a height trace "parts" from Isaac's where they differ by more than 1 cm
TRACE_TOLERANCE_M = 0.02  # the bar: height trace within 2 cm RMS of Isaac's
# Isaac "drops the object later" when its height trace ends this far below its own peak: the challenge's success
# latches at the peak, so such an episode counts as a success in both engines while the traces part.
ISAAC_DROP_M = 0.05


def trace_fidelity(rs: ReplaySet, res: dict[str, np.ndarray], traces: dict) -> dict[str, Any]:
    """On Isaac's known successes: reproduced share, object-height RMS (frames 0..69), settled-height error, and
    where the height trace first parts from Isaac's by more than DIVERGENCE_M (frame index; the trace length when
    it never does), for the reproduced and the missed ones. A diverged episode's trace turns NaN where it
    diverged: it parts there, and its RMS is left out of the RMS statistics (counted as ``diverged``).

    Where the reproduced traces part: the RMS up to the frame of Isaac's peak height (before Isaac can drop what
    it lifted), and how many reproduced episodes, and of those how many more than 2 cm off, Isaac drops after
    lifting them (its trace ends more than ISAAC_DROP_M below its peak)."""
    rms, to_peak, drops, settled, reproduced, parted = [], [], [], [], [], []
    rows = res["trace_index"].tolist()
    for i, (name, b) in enumerate(zip(rs.names, rs.traj_index.tolist())):
        tr = traces.get((name, b))
        if tr is None or i not in rows:
            continue
        z = res["trace_obj_pose"][rows.index(i), :, 2]
        isaac_z = np.asarray(tr.object_z)
        k = min(len(z), len(isaac_z))
        err = z[:k] - isaac_z[:k]
        rms.append(float(np.sqrt(np.mean(err ** 2))))
        peak = int(np.argmax(isaac_z[:k]))
        to_peak.append(float(np.sqrt(np.mean(err[:peak + 1] ** 2))))
        drops.append(bool(isaac_z[peak] - isaac_z[k - 1] > ISAAC_DROP_M))
        off = ~(np.abs(err) <= DIVERGENCE_M)  # NaN (diverged) counts as off
        parted.append(int(np.argmax(off)) if off.any() else k)
        settled.append(float(abs(res["settled_pos"][i, 2] - tr.settled_z)))
        reproduced.append(bool(res["success"][i]))
    if not rms:
        return {"episodes": 0}
    rep, drop = np.array(reproduced), np.array(drops)
    rms_a, peak_a, set_a = np.array(rms), np.array(to_peak), np.array(settled)
    finite = np.isfinite(rms_a)
    within = rms_a <= TRACE_TOLERANCE_M
    return {
        "episodes": len(rms), "reproduced": float(rep.mean()),
        "height_rms_m": {"median": float(np.median(rms_a[finite])), "mean": float(rms_a[finite].mean()),
                         "diverged": int((~finite).sum()),
                         "median_on_reproduced": float(np.median(rms_a[rep])) if rep.any() else None,
                         "share_within_2cm_on_reproduced": float(np.mean(within[rep])) if rep.any() else None,
                         "share_within_2cm_to_isaac_peak_on_reproduced":
                             float(np.mean(peak_a[rep] <= TRACE_TOLERANCE_M)) if rep.any() else None},
        "isaac_drops_after_lift": {"reproduced": int(np.sum(rep & drop)),
                                   "reproduced_off_2cm": int(np.sum(rep & drop & ~within)),
                                   "reproduced_off_2cm_all": int(np.sum(rep & ~within))},
        "settled_abs_err_m": {"median": float(np.median(set_a)), "p90": float(np.quantile(set_a, 0.9)),
                              "share_within_2mm": float(np.mean(set_a <= 0.002))},
        "first_frame_off_by_1cm": {
            label: ({"quartiles": [float(q) for q in np.percentile(np.array(parted)[m], [25, 50, 75])],
                     "episodes": int(m.sum())} if m.any() else None)
            for label, m in (("reproduced", rep), ("missed", ~rep))},
    }


# Plan frames with the fingers closed and the object lifting (the demos' lift onset t_l ≈ 34, task-spec §7).
HOLD_FRAMES = slice(36, 56)


def hold_metrics(joints: list[dict[str, Any]], plans: np.ndarray, lengths: np.ndarray, joint_trace: np.ndarray,
                 contact_trace: np.ndarray) -> dict[str, np.ndarray]:
    """How the hand holds the object over HOLD_FRAMES, per episode (NaN where the trace is not finite there):

    * ``finger_gap_rad``: mean over those frames and the driven finger joints of commanded target − position
      (Isaac's fingers stay ≈0.11 rad short, fidelity-notes.md);
    * ``hold_force_N`` / ``hold_depth_m``: median hand–object normal force and deepest penetration
      (``trace_contact`` of either engine).

    ``joints``: ``engine.describe_hand()["joints"]``; ``plans`` (E, L, 12) with ``lengths``; row k of the
    traces (E, L + 1, ·) is the state after plan frame k (row 0: after the warm-up)."""
    driven = [(j, jt["command"]["action"]) for j, jt in enumerate(joints) if jt["kind"] == "revolute"
              and "action" in jt["command"] and jt["command"]["action"] >= 6]
    frames = np.arange(joint_trace.shape[1])[HOLD_FRAMES]
    n = len(joint_trace)
    gap, force, depth = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    for e in range(n):
        f = frames[frames <= lengths[e]]
        if not len(f):
            continue
        if np.all(np.isfinite(joint_trace[e, f])):
            gap[e] = np.mean([plans[e, f - 1, a] - joint_trace[e, f, j] for j, a in driven])
        if np.all(np.isfinite(contact_trace[e, f])):
            force[e], depth[e] = np.median(contact_trace[e, f], axis=0)
    return {"finger_gap_rad": gap, "hold_force_N": force, "hold_depth_m": depth}


def median_where(values: np.ndarray, ok: np.ndarray) -> float:
    """Median (NaN ignored) of ``values`` where ``ok``; NaN when there are none."""
    return float(np.nanmedian(values[ok])) if np.any(ok) else float("nan")


def hold_medians(hold: dict[str, np.ndarray], ok: np.ndarray) -> dict[str, float]:
    """Each of ``hold_metrics``' values as its median over the episodes where ``ok`` (``median_where``)."""
    return {k: median_where(v, ok) for k, v in hold.items()}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="the challenge's demo filter: replay trajectories open-loop",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g3 = paths.graspm3_dir()
    p.add_argument("--hand", help="hand URDF (default: official URDF under $DEXWARP_DATA, else the built-in hand)")
    p.add_argument("--meshdata", default=str(g3 / "meshdata") if g3 else None, help="GraspM3 meshdata folder")
    p.add_argument("--trajectories", default=str(g3 / "trajectories") if g3 else None,
                   help="GraspM3 trajectories folder")
    p.add_argument("--objects", nargs="*", help="object names (default: all in --trajectories)")
    p.add_argument("--labels", help="isaac_replay_labels.json, for agreement with Isaac Gym")
    p.add_argument("--traces", help="isaac_success_traces.json, for height-trace fidelity on Isaac's successes")
    p.add_argument("--profile", default="challenge", choices=("physical", "challenge"))
    p.add_argument("--config", help="JSON file of task-config overrides")
    p.add_argument("--max-per-object", type=int, default=None)
    p.add_argument("--num-threads", type=int, default=None)
    p.add_argument("--json", dest="json_path", help="write the report to this JSON file")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from . import engine as engine_mod

    if not args.meshdata or not args.trajectories:
        raise SystemExit("replay: --meshdata and --trajectories are required (no $DEXWARP_DATA/graspm3 found)")
    traj_dir = Path(args.trajectories)
    names = args.objects or data.list_objects(traj_dir)
    overrides = json.loads(Path(args.config).read_text()) if args.config else {}
    engine, hand_label = engine_mod.make_engine(args.hand, {"profile": args.profile, **overrides})
    objs = objects.from_graspm3(args.meshdata, names)
    ids = dict(zip(objs.names, objs.register(engine)))
    cfg = engine.task_config()
    rs = build(traj_dir, names, ids, args.profile, cfg["object"]["default_mass"], cfg["object"]["default_friction"],
               args.max_per_object)
    traces = data.load_success_traces(args.traces) if args.traces else {}
    record = np.array([(n, b) in traces for n, b in zip(rs.names, rs.traj_index.tolist())], dtype=bool)
    print(f"hand: {hand_label}; profile {args.profile}; {len(rs.names)} trajectories of {len(names)} objects")
    res = engine_mod.rollout_chunks(engine, rs.batch, record=record if record.any() else None,
                                    num_threads=args.num_threads, progress=not args.no_progress, desc="replay")
    success, held = res["success"].astype(bool), res["held"].astype(bool)
    episodes = [{"object": n, "traj_index": int(b), "success": bool(s), "held": bool(h),
                 "final_lift_m": float(fl), "status": r or "ok"}
                for n, b, s, h, fl, r in zip(rs.names, rs.traj_index, success, held, res["final_lift"],
                                              res["status_reason"])]
    labels = data.load_labels(args.labels) if args.labels else None
    per_object = {}
    for name in names:
        m = np.array([n == name for n in rs.names])
        entry = {"episodes": int(m.sum()), "success_rate": float(success[m].mean()), "held_rate": float(held[m].mean())}
        if labels is not None:
            lab = [labels.get(name, int(b)) for b in rs.traj_index[m]]
            known = [x.label for x in lab if x is not None and x.label in ("success", "failure")]
            entry["isaac_success_rate"] = (sum(x == "success" for x in known) / len(known)) if known else None
        per_object[name] = entry
    overall: dict[str, Any] = {"episodes": len(rs.names), "success_rate": float(success.mean()),
                               "held_rate": float(held.mean()), "diverged": int(np.sum(res["status"] != 0)),
                               "agreement_with_labels": None}
    report: dict[str, Any] = {"hand": hand_label, "profile": args.profile, "overall": overall,
                              "per_object": per_object, "episodes": episodes}
    if labels is not None:
        lab = [labels.get(n, int(b)) for n, b in zip(rs.names, rs.traj_index)]
        conf = confusion(success, [x.label if x is not None else None for x in lab])
        overall["agreement_with_labels"] = conf["agreement"]
        report["labels"] = conf
    if traces:
        report["isaac_success_traces"] = trace_fidelity(rs, res, traces)
    print(f"success {overall['success_rate']:.1%}  held {overall['held_rate']:.1%}  "
          f"diverged {overall['diverged']}  ({overall['episodes']} episodes)")
    if labels is not None:
        c = report["labels"]
        print(f"vs Isaac on {c['labelled']} labelled: agreement {c['agreement']:.1%}; Isaac success "
              f"{c['isaac_success_rate']:.1%} vs dexwarp {c['dexwarp_success_rate_on_labelled']:.1%}; "
              f"confusion (both ok {c['both_success']}, both fail {c['both_failure']}, dexwarp-only "
              f"{c['dexwarp_success_isaac_failure']}, isaac-only {c['dexwarp_failure_isaac_success']})")
    if traces and report["isaac_success_traces"]["episodes"]:
        t = report["isaac_success_traces"]
        h = t["height_rms_m"]
        rep_rms = (f" (reproduced: {h['median_on_reproduced'] * 100:.2f} cm, {h['share_within_2cm_on_reproduced']:.0%} "
                   f"within 2 cm)") if h["median_on_reproduced"] is not None else ""
        left_out = f", {h['diverged']} diverged left out" if h["diverged"] else ""
        print(f"on {t['episodes']} Isaac successes: reproduced {t['reproduced']:.1%}; height RMS median "
              f"{h['median'] * 100:.2f} cm{rep_rms}{left_out}; settled |dz| median "
              f"{t['settled_abs_err_m']['median'] * 1000:.2f} mm (within 2 mm: {t['settled_abs_err_m']['share_within_2mm']:.1%})")
        dr = t["isaac_drops_after_lift"]
        if h["share_within_2cm_to_isaac_peak_on_reproduced"] is not None:
            print(f"  reproduced but > 2 cm off ({dr['reproduced_off_2cm_all']}): Isaac drops the object after lifting it "
                  f"in {dr['reproduced_off_2cm']}; up to Isaac's peak height "
                  f"{h['share_within_2cm_to_isaac_peak_on_reproduced']:.0%} of the reproduced are within 2 cm")
        for label, f in t["first_frame_off_by_1cm"].items():
            if f is not None:
                print(f"  {label} ({f['episodes']}): height first > 1 cm off Isaac's at frame "
                      f"{f['quartiles'][1]:.0f} (quartiles {f['quartiles'][0]:.0f}–{f['quartiles'][2]:.0f})")
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(report, indent=1))
    return 0
