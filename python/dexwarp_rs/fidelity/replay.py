"""``dexwarp replay``: the challenge's demo filter (task-spec §7.3 step 5) on the dexwarp engine.

Every trajectory is replayed open-loop: frame 0 is the reset pose, frames 1..69 are the plan, one frame per
control step. Trajectories are canonicalised first, as Isaac's filter did (task-spec §6): with the `challenge`
profile the Euler angles are re-wrapped exactly like Isaac (keeping its 2π jumps); with `physical` they are
unwrapped. With Isaac's labels (``isaac_replay_labels.json``) the report adds the confusion matrix and the
per-trajectory agreement; with Isaac's success traces (``isaac_success_traces.json``) it adds, on Isaac's known
successes, the share reproduced, the object-height RMS difference and the settled-height difference.

With labels the report also gives the success and failure recalls, the balanced accuracy, the AUC of the final
and the maximum lift against the labels, the Spearman correlation of per-object success rates (objects with at
least 5 labels), the success rates by first-piece surface share, the in-grasp statistics of
``grasp_stats`` on Isaac's successes (next to Isaac's own, from ``isaac_success_states.npz``) and the success
rates on the commanded-geometry subsets of ``isaac-failure-features.md``. ``--save-states`` writes every
replayed episode's states in the layout of ``isaac_success_states.npz``; ``--half A|B`` replays a fixed half of
the objects (``grasp_stats.object_half``: choose settings on A, report both); ``--stride N`` every N-th
labelled trajectory.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core import engine as engine_mod
from ..core import paths
from ..core.jsonfile import write_json
from ..data import graspm3, objects
from . import grasp_stats


@dataclass
class ReplaySet:
    """Episodes of a replay: per episode its object name and trajectory index, and the engine batch;
    ``canon_phi`` the canonicalisation angle (``graspm3.canonical_yaw`` of the raw trajectory) per episode."""

    names: list[str]
    traj_index: np.ndarray
    batch: engine_mod.Batch
    canon_phi: np.ndarray | None = None

    def subset(self, idx: np.ndarray) -> ReplaySet:
        """The episodes ``idx`` (indices into this set), in that order."""
        idx = np.asarray(idx, dtype=np.int64)
        batch = engine_mod.Batch(**{k: v[idx] for k, v in self.batch.as_dict().items()})
        return ReplaySet(
            [self.names[i] for i in idx],
            self.traj_index[idx],
            batch,
            None if self.canon_phi is None else self.canon_phi[idx],
        )


def build(
    traj_dir: Path,
    names: list[str],
    ids: dict[str, int],
    profile: str,
    mass: float,
    friction: float,
    max_per_object: int | None = None,
) -> ReplaySet:
    ep_names, idx, seqs, scale, rot, phi = [], [], [], [], [], []
    for name in names:
        raw = graspm3.load_trajectories(traj_dir / f"{name}.npy")
        traj = raw.canonicalised(rewrap=profile == "challenge")
        yaw = graspm3.canonical_yaw(raw.grasp_seqs)
        count = len(traj) if max_per_object is None else min(len(traj), max_per_object)
        for b in range(count):
            ep_names.append(name)
            idx.append(b)
            seqs.append(traj.grasp_seqs[b])
            scale.append(traj.obj_scale[b])
            rot.append(traj.obj_rotmat[b])
            phi.append(yaw[b])
    batch = engine_mod.Batch.replay([ids[n_] for n_ in ep_names], np.stack(seqs), scale, np.stack(rot), mass, friction)
    return ReplaySet(ep_names, np.array(idx), batch, np.array(phi))


def confusion(ours: np.ndarray, labels: list[str | None]) -> dict[str, Any]:
    """Confusion matrix of our success against Isaac's labels, on labelled (success/failure) episodes."""
    lab = np.array([lbl if lbl in ("success", "failure") else "" for lbl in labels])
    known = lab != ""
    isaac = lab == "success"
    m: dict[str, Any] = {
        "both_success": int(np.sum(known & isaac & ours)),
        "both_failure": int(np.sum(known & ~isaac & ~ours)),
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
TRACE_TOLERANCE_M = 0.02  # the issue's bar: height trace within 2 cm RMS of Isaac's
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
        rms.append(float(np.sqrt(np.mean(err**2))))
        peak = int(np.argmax(isaac_z[:k]))
        to_peak.append(float(np.sqrt(np.mean(err[: peak + 1] ** 2))))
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
        "episodes": len(rms),
        "reproduced": float(rep.mean()),
        "height_rms_m": {
            "median": float(np.median(rms_a[finite])),
            "mean": float(rms_a[finite].mean()),
            "diverged": int((~finite).sum()),
            "median_on_reproduced": float(np.median(rms_a[rep])) if rep.any() else None,
            "share_within_2cm_on_reproduced": float(np.mean(within[rep])) if rep.any() else None,
            "share_within_2cm_to_isaac_peak_on_reproduced": float(np.mean(peak_a[rep] <= TRACE_TOLERANCE_M))
            if rep.any()
            else None,
        },
        "isaac_drops_after_lift": {
            "reproduced": int(np.sum(rep & drop)),
            "reproduced_off_2cm": int(np.sum(rep & drop & ~within)),
            "reproduced_off_2cm_all": int(np.sum(rep & ~within)),
        },
        "settled_abs_err_m": {
            "median": float(np.median(set_a)),
            "p90": float(np.quantile(set_a, 0.9)),
            "share_within_2mm": float(np.mean(set_a <= 0.002)),
        },
        "first_frame_off_by_1cm": {
            label: (
                {
                    "quartiles": [float(q) for q in np.percentile(np.array(parted)[m], [25, 50, 75])],
                    "episodes": int(m.sum()),
                }
                if m.any()
                else None
            )
            for label, m in (("reproduced", rep), ("missed", ~rep))
        },
    }


# Plan frames with the fingers closed and the object lifting (the demos' lift onset t_l ≈ 34, task-spec §7).
HOLD_FRAMES = slice(36, 56)


def hold_metrics(
    joints: list[dict[str, Any]],
    plans: np.ndarray,
    lengths: np.ndarray,
    joint_trace: np.ndarray,
    contact_trace: np.ndarray,
) -> dict[str, np.ndarray]:
    """How the hand holds the object over HOLD_FRAMES, per episode (NaN where the trace is not finite there):

    * ``finger_gap_rad``: mean over those frames and the driven finger joints of commanded target − position
      (Isaac's fingers stay ≈0.11 rad short, fidelity-notes.md);
    * ``hold_force_N`` / ``hold_depth_m``: median hand–object normal force and deepest penetration
      (``trace_contact`` of either engine).

    ``joints``: ``engine.describe_hand()["joints"]``; ``plans`` (E, L, 12) with ``lengths``; row k of the
    traces (E, L + 1, ·) is the state after plan frame k (row 0: after the warm-up)."""
    driven = [
        (j, jt["command"]["action"])
        for j, jt in enumerate(joints)
        if jt["kind"] == "revolute" and "action" in jt["command"] and jt["command"]["action"] >= 6
    ]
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


# --- states in the layout of isaac_success_states.npz -------------------------------------------------------------
STATE_FRAMES = grasp_stats.FRAMES  # frames 0..69: row 0 = after the warm-up, row t = after control step t
TARGET_NAMES = (
    "x",
    "y",
    "z",
    "roll",
    "pitch",
    "yaw",
    "thumb_cmc_yaw",
    "thumb_cmc_pitch",
    "index_mcp",
    "middle_mcp",
    "ring_mcp",
    "pinky_mcp",
)


def hand_layout(hand: dict[str, Any], cfg: dict[str, Any]) -> dict[str, np.ndarray]:
    """The engine's joint order and command mapping as the npz's arrays: ``dof_names``, ``target_dof`` (the
    joint each of the 12 command components drives), the coupled joints, the clamp limits of the targets
    (virtual joints ±``hand.wrist_target_limit``, fingers their joint limits: ``scene.rs`` joint_targets),
    ``wrist_z_offset`` and ``hand_root_pos``, all read from the engine."""
    joints = hand["joints"]
    target_dof = np.full(len(TARGET_NAMES), -1, dtype=np.int8)
    coupled, src, ratio = [], [], []
    lower, upper = np.empty(len(joints), dtype=np.float32), np.empty(len(joints), dtype=np.float32)
    lim = float(cfg["hand"]["wrist_target_limit"])
    for j, jt in enumerate(joints):
        cmd = jt["command"]
        if "action" in cmd:
            target_dof[int(cmd["action"])] = j
        else:
            coupled.append(j)
            src.append(int(cmd["coupled"]))
            ratio.append(float(cmd["ratio"]))
        wrist = "action" in cmd and int(cmd["action"]) < grasp_stats.NUM_WRIST
        lower[j], upper[j] = (-lim, lim) if wrist else (jt["lower"], jt["upper"])
    if np.any(target_dof < 0):
        raise ValueError(f"hand: command components {np.flatnonzero(target_dof < 0).tolist()} drive no joint")
    if target_dof[: grasp_stats.NUM_WRIST].tolist() != list(range(grasp_stats.NUM_WRIST)):
        # grasp_stats reads the hand base pose from DOFs 0..5 (Isaac's order)
        raise ValueError(
            f"hand: the wrist commands drive joints {target_dof[: grasp_stats.NUM_WRIST].tolist()}, "
            f"expected the first {grasp_stats.NUM_WRIST} joints in order"
        )
    return {
        "dof_names": np.array([jt["name"] for jt in joints]),
        "target_names": np.array(TARGET_NAMES),
        "target_dof": target_dof,
        "coupled_dof": np.array(coupled, dtype=np.int8),
        "coupled_src_dof": np.array(src, dtype=np.int8),
        "coupled_ratio": np.array(ratio, dtype=np.float32),
        "dof_lower": lower,
        "dof_upper": upper,
        "wrist_z_offset": np.array(cfg["scene"]["wrist_z_offset"], dtype=np.float32),
        "hand_root_pos": np.array(cfg["scene"]["hand_root"], dtype=np.float32),
    }


def applied_targets(
    layout: dict[str, np.ndarray],
    reset_command: np.ndarray,
    plans: np.ndarray,
    lengths: np.ndarray,
    frames: int = STATE_FRAMES,
) -> np.ndarray:
    """(E, frames, 12) the targets the engine applies: row 0 the reset command (held during the warm-up), row t
    plan frame t − 1; the wrist z offset added to z and each component clamped to its joint's target limits
    (as the engine does). Rows past an episode's plan are NaN."""
    cmd = np.concatenate([reset_command[:, None], plans], axis=1)[:, :frames].astype(np.float64)
    cmd[..., 2] += float(layout["wrist_z_offset"])
    dof = layout["target_dof"].astype(np.int64)
    cmd = np.clip(cmd, layout["dof_lower"][dof].astype(np.float64), layout["dof_upper"][dof].astype(np.float64))
    out = np.full((len(cmd), frames, cmd.shape[2]), np.nan)
    out[:, : cmd.shape[1]] = cmd
    rows = np.arange(frames)
    out[rows[None, :] > np.asarray(lengths)[:, None]] = np.nan
    return out


def _frames(trace: np.ndarray, frames: int = STATE_FRAMES) -> np.ndarray:
    """A trace (R, S, ·) as exactly ``frames`` rows: cut, or padded with NaN (an episode shorter than the plan)."""
    out = np.full((trace.shape[0], frames, trace.shape[2]), np.nan)
    k = min(frames, trace.shape[1])
    out[:, :k] = trace[:, :k]
    return out


def engine_states(
    rs: ReplaySet, res: dict[str, Any], layout: dict[str, np.ndarray], labels: graspm3.ReplayLabels | None
) -> dict[str, np.ndarray]:
    """The recorded episodes' states in the layout of ``isaac_success_states.npz`` (``../shared/data/README.md``),
    rows in episode order. The engine's ``trace_joint_pos`` is already in Isaac's DOF order (``dof_names``).
    Rows after a divergence are NaN (the engine's traces), and so are frames an episode did not reach.
    Added: ``label`` (Isaac's label, "" where none), ``success``, ``status``, ``max_lift``, ``final_lift``."""
    rows = np.asarray(res.get("trace_index", np.zeros(0, dtype=np.int64)), dtype=np.int64)
    order = np.argsort(rows, kind="stable")
    rows = rows[order]
    b = rs.batch
    pose = _frames(res["trace_obj_pose"][order]) if len(rows) else np.zeros((0, STATE_FRAMES, 7))
    joints = _frames(res["trace_joint_pos"][order]) if len(rows) else np.zeros((0, STATE_FRAMES, 17))
    lab = [labels.get(rs.names[i], int(rs.traj_index[i])) if labels is not None else None for i in rows]
    out = {
        "object": np.array([rs.names[i] for i in rows], dtype=str),
        "traj_index": rs.traj_index[rows].astype(np.int32),
        "dof_pos": joints.astype(np.float32),
        "target": applied_targets(layout, b.reset_command[rows], b.plans[rows], b.lengths[rows]).astype(np.float32),
        "obj_pos": pose[..., 0:3].astype(np.float32),
        "obj_quat": pose[..., 3:7].astype(np.float32),
        **layout,
        "label": np.array([x.label if x is not None else "" for x in lab], dtype=str),
        "success": res["success"][rows].astype(bool),
        "status": res["status"][rows].astype(np.uint8),
        "max_lift": res["max_lift"][rows].astype(np.float32),
        "final_lift": res["final_lift"][rows].astype(np.float32),
    }
    if rs.canon_phi is not None:
        out["canon_phi"] = rs.canon_phi[rows].astype(np.float32)
    return out


def save_states(path: str | Path, states: dict[str, np.ndarray], meta: dict[str, Any]) -> Path:
    """Write ``engine_states`` to an .npz (no pickle needed to read it), with ``meta`` as JSON."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, allow_pickle=False, **states, meta=np.array(json.dumps(meta)))
    return path


# --- label metrics, per-object correlates ------------------------------------------------------------------------
SHARE_EDGES = (0.2, 0.45, 0.7)
SHARE_BINS = ("<0.2", "0.2-0.45", "0.45-0.7", ">=0.7")
MIN_LABELS_PER_OBJECT = 5


def piece0_area_share(pieces: list[np.ndarray] | tuple[np.ndarray, ...]) -> float:
    """Surface area of the first convex piece (the friction-20 one in `challenge`) over the summed area of all
    pieces (each piece's convex hull, which is the piece: CoACD pieces are convex)."""
    from scipy.spatial import ConvexHull

    areas = [ConvexHull(np.asarray(p, dtype=np.float64)).area for p in pieces]
    return float(areas[0] / sum(areas))


def label_report(
    rs: ReplaySet, res: dict[str, Any], labels: graspm3.ReplayLabels, shares: dict[str, float]
) -> dict[str, Any]:
    """On the labelled (success/failure) episodes: ``grasp_stats.label_metrics``, AUC of final and max lift,
    Spearman of per-object success rates (objects with >= MIN_LABELS_PER_OBJECT labels) and the success rates
    by first-piece surface share."""
    lab = [labels.get(n, int(b)) for n, b in zip(rs.names, rs.traj_index)]
    known = np.array([x is not None and x.label in ("success", "failure") for x in lab])
    isaac = np.array([x is not None and x.label == "success" for x in lab])
    ours = res["success"].astype(bool)
    out = grasp_stats.label_metrics(ours[known], isaac[known])
    out["auc"] = {
        "final_lift": grasp_stats.auc(res["final_lift"][known], isaac[known]),
        "max_lift": grasp_stats.auc(res["max_lift"][known], isaac[known]),
    }
    names = np.array(rs.names)
    objs = [o for o in dict.fromkeys(rs.names) if int(np.sum(known & (names == o))) >= MIN_LABELS_PER_OBJECT]
    rate_i = np.array([isaac[known & (names == o)].mean() for o in objs])
    rate_o = np.array([ours[known & (names == o)].mean() for o in objs])
    out["per_object_spearman"] = {
        "rho": grasp_stats.spearman(rate_o, rate_i) if objs else None,
        "objects": len(objs),
        "min_labels": MIN_LABELS_PER_OBJECT,
    }
    bins = []
    share_bin = {o: int(np.searchsorted(SHARE_EDGES, v, side="right")) for o, v in shares.items()}
    ep_bin = np.array([share_bin.get(n, -1) for n in rs.names])
    for k, name in enumerate(SHARE_BINS):
        m = known & (ep_bin == k)
        bins.append(
            {
                "piece0_area_share": name,
                "objects": len({n for n, b in zip(rs.names, ep_bin) if b == k}),
                "labelled": int(m.sum()),
                "isaac_success_rate": float(isaac[m].mean()) if m.any() else None,
                "dexwarp_success_rate": float(ours[m].mean()) if m.any() else None,
            }
        )
    out["by_piece0_area_share"] = bins
    return out


def grasp_comparison(
    engine_st: dict[str, np.ndarray], isaac_st: dict[str, np.ndarray] | None, pairs: list[tuple[str, int]]
) -> dict[str, Any]:
    """``grasp_stats`` of the engine's states on ``pairs`` (Isaac's successes replayed here), of the reproduced
    ones among them, and Isaac's own on the same pairs (those in its states file)."""
    eng = grasp_stats.select_pairs(engine_st, pairs)
    out: dict[str, Any] = {"pairs": len(pairs), "dexwarp": grasp_stats.grasp_stats(eng) if len(eng["object"]) else None}
    rep = [p for p, ok in zip(zip(eng["object"].tolist(), eng["traj_index"].tolist()), eng["success"]) if ok]
    eng_rep = grasp_stats.select_pairs(engine_st, rep)
    out["dexwarp_reproduced"] = grasp_stats.grasp_stats(eng_rep) if rep else None
    if isaac_st is not None:
        isa = grasp_stats.select_pairs(isaac_st, pairs)
        out["isaac"] = grasp_stats.grasp_stats(isa) if len(isa["object"]) else None
        # the object in the hand at the grasp frame, this engine against Isaac, on the episodes both have
        both = list(zip(isa["object"].tolist(), isa["traj_index"].tolist()))
        if both:
            mine = grasp_stats.select_pairs(engine_st, both)
            d = grasp_stats.object_in_hand_difference(mine, isa)
            ok = np.asarray(mine["success"], dtype=bool)
            out["object_in_hand_34_vs_isaac"] = {
                "episodes": len(both),
                "position_mm": grasp_stats.finite_median(d["position_mm"]),
                "angle_deg": grasp_stats.finite_median(d["angle_deg"]),
                "position_mm_reproduced": grasp_stats.finite_median(d["position_mm"], ok),
                "angle_deg_reproduced": grasp_stats.finite_median(d["angle_deg"], ok),
            }
    return out


def failure_features(
    rs: ReplaySet, idx: np.ndarray, objs: objects.ObjectSet, hand: dict[str, Any], cfg: dict[str, Any]
) -> list[dict[str, Any]]:
    """``grasp_stats.commanded_contacts`` of episodes ``idx``: the commanded trajectory (frame 0 the reset pose,
    then the plan) against the object's CoACD pieces at rest, (0, 0, table − min_z) with the episode's
    (canonicalised) rotation and scale; min_z from the surface samples (``graspm3.spawn_min_z``)."""
    b = rs.batch
    top = float(cfg["scene"]["table_size"][2])
    planes: dict[str, Any] = {}
    out = []
    for i in np.asarray(idx, dtype=np.int64):
        name = rs.names[i]
        k = objs.index(name)
        if name not in planes:
            planes[name] = grasp_stats.piece_planes(objs.pieces[k])
        scale, rot = float(b.scale[i]), b.rotation[i]
        pos = np.array([0.0, 0.0, top - graspm3.spawn_min_z(objs.surface_points[k], rot, scale)])
        cmds = np.concatenate([b.reset_command[i][None], b.plans[i, : b.lengths[i]]])
        out.append(
            grasp_stats.commanded_contacts(
                hand, cmds, float(cfg["scene"]["wrist_z_offset"]), planes[name], scale, pos, rot
            )
        )
    return out


def subset_report(features: list[dict[str, Any]], ours: np.ndarray, isaac: np.ndarray) -> dict[str, Any]:
    """Per subset of ``grasp_stats.FAILURE_SUBSETS``: its size, Isaac's and the engine's success rates."""
    masks = {"all": np.ones(len(features), dtype=bool), **grasp_stats.subset_masks(features)}
    desc = {"all": "all labelled", **dict(grasp_stats.FAILURE_SUBSETS)}
    return {
        k: {
            "description": desc[k],
            "n": int(m.sum()),
            "isaac_success_rate": float(isaac[m].mean()) if m.any() else None,
            "dexwarp_success_rate": float(ours[m].mean()) if m.any() else None,
        }
        for k, m in masks.items()
    }


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="the challenge's demo filter: replay trajectories open-loop",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    g3 = paths.graspm3_dir()
    p.add_argument("--hand", help="hand URDF (default: official URDF under $DEXWARP_DATA, else the built-in hand)")
    p.add_argument("--meshdata", default=str(g3 / "meshdata") if g3 else None, help="GraspM3 meshdata folder")
    p.add_argument(
        "--trajectories", default=str(g3 / "trajectories") if g3 else None, help="GraspM3 trajectories folder"
    )
    p.add_argument("--objects", nargs="*", help="object names (default: all in --trajectories)")
    p.add_argument("--labels", help="isaac_replay_labels.json, for agreement with Isaac Gym")
    p.add_argument("--traces", help="isaac_success_traces.json, for height-trace fidelity on Isaac's successes")
    p.add_argument("--profile", default="challenge", choices=engine_mod.PROFILES)
    p.add_argument("--config", help="JSON file of task-config overrides")
    p.add_argument("--max-per-object", type=int, default=None)
    p.add_argument(
        "--half",
        choices=("A", "B", "all"),
        default="all",
        help="replay only a fixed half of the objects (grasp_stats.object_half over every object in "
        "--trajectories: sorted, permuted with --half-seed, A = the first half): choose settings "
        "on A, report on both",
    )
    p.add_argument("--half-seed", type=int, default=grasp_stats.HALF_SEED, help="seed of --half's permutation")
    p.add_argument(
        "--stride",
        type=int,
        default=1,
        help="replay every STRIDE-th episode: of the labelled (success/failure) ones with --labels, "
        "as benchmarks/fidelity_sweep.py does, else of all",
    )
    p.add_argument(
        "--save-states",
        help="write every replayed episode's states to this .npz, in the layout of "
        "isaac_success_states.npz (frames 0..69, NaN where not simulated)",
    )
    p.add_argument(
        "--isaac-states",
        default=str(g3 / "isaac_success_states.npz") if g3 else None,
        help="Isaac's recorded states (isaac_success_states.npz): its in-grasp statistics next to "
        "ours (skipped when the file is missing)",
    )
    p.add_argument(
        "--no-failure-features",
        action="store_true",
        help="skip the commanded-geometry subsets of isaac-failure-features.md (forward kinematics "
        "of every labelled episode)",
    )
    p.add_argument("--num-threads", type=int, default=None)
    p.add_argument("--json", dest="json_path", help="write the report to this JSON file")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def select_objects(
    all_names: list[str], requested: list[str] | None, half: str, seed: int
) -> tuple[list[str], list[str] | None]:
    """The objects to replay: ``requested`` (default all), restricted to ``half`` "A" or "B" of
    ``grasp_stats.object_half(all_names, seed)`` (the halves of the whole folder, so they do not depend on
    ``requested``); also that half's names (None for "all")."""
    names = list(requested or all_names)
    if half == "all":
        return names, None
    if half not in ("A", "B"):
        raise ValueError(f"--half: expected A, B or all, got {half!r}")
    half_a, half_b = grasp_stats.object_half(all_names, seed=seed)
    chosen = half_a if half == "A" else half_b
    names = [n for n in names if n in set(chosen)]
    if not names:
        raise SystemExit(f"replay: no object of --objects is in half {half}")
    return names, chosen


def select_episodes(rs: ReplaySet, labels: graspm3.ReplayLabels | None, stride: int) -> ReplaySet:
    """Every ``stride``-th episode: of the labelled (success/failure) ones when there are labels (the
    selection of ``benchmarks/fidelity_sweep.py --stride``), else of all; ``stride`` 1 keeps everything."""
    if stride < 1:
        raise ValueError(f"--stride: must be >= 1, got {stride}")
    if stride == 1:
        return rs
    if labels is not None:
        lab = [labels.get(n, int(b)) for n, b in zip(rs.names, rs.traj_index)]
        idx = np.array(
            [i for i, x in enumerate(lab) if x is not None and x.label in ("success", "failure")], dtype=np.int64
        )
    else:
        idx = np.arange(len(rs.names))
    return rs.subset(idx[::stride])


def run(args: argparse.Namespace) -> int:
    if not args.meshdata or not args.trajectories:
        raise SystemExit("replay: --meshdata and --trajectories are required (no $DEXWARP_DATA/graspm3 found)")
    traj_dir = Path(args.trajectories)
    all_names = graspm3.list_objects(traj_dir)
    names, half_names = select_objects(all_names, args.objects, args.half, args.half_seed)
    overrides = engine_mod.read_task_config(args.config)
    engine, hand_label = engine_mod.make_engine(args.hand, {"profile": args.profile, **overrides})
    objs = objects.from_graspm3(args.meshdata, names)
    ids = dict(zip(objs.names, objs.register(engine)))
    cfg = engine.task_config()
    hand = engine.describe_hand()
    labels = graspm3.load_labels(args.labels) if args.labels else None
    rs = build(
        traj_dir,
        names,
        ids,
        args.profile,
        cfg["object"]["default_mass"],
        cfg["object"]["default_friction"],
        args.max_per_object,
    )
    rs = select_episodes(rs, labels, args.stride)
    traces = graspm3.load_success_traces(args.traces) if args.traces else {}
    lab = [labels.get(n, int(b)) if labels is not None else None for n, b in zip(rs.names, rs.traj_index)]
    isaac_ok = np.array([x is not None and x.label == "success" for x in lab], dtype=bool)
    # Traces of Isaac's successes feed the height-trace and in-grasp comparisons; --save-states needs every one.
    record = np.array([(n, b) in traces for n, b in zip(rs.names, rs.traj_index.tolist())], dtype=bool) | isaac_ok
    if args.save_states:
        record[:] = True
    print(
        f"hand: {hand_label}; profile {args.profile}; {len(rs.names)} trajectories of {len(names)} objects"
        + (f" (half {args.half})" if half_names is not None else "")
        + (
            f" (--stride {args.stride}: every {args.stride}-th {'labelled ' if labels is not None else ''}one)"
            if args.stride > 1
            else ""
        )
    )
    res = engine_mod.rollout_chunks(
        engine,
        rs.batch,
        record=record if record.any() else None,
        num_threads=args.num_threads,
        progress=not args.no_progress,
        desc="replay",
    )
    success, held = res["success"].astype(bool), res["held"].astype(bool)
    episodes = [
        {
            "object": n,
            "traj_index": int(b),
            "success": bool(s),
            "held": bool(h),
            "final_lift_m": float(fl),
            "max_lift_m": float(ml),
            "status": r or "ok",
            **({"isaac_label": x.label if x is not None else None} if labels is not None else {}),
        }
        for n, b, s, h, fl, ml, r, x in zip(
            rs.names, rs.traj_index, success, held, res["final_lift"], res["max_lift"], res["status_reason"], lab
        )
    ]
    ep_names = np.array(rs.names)
    per_object = {}
    for name in dict.fromkeys(rs.names):
        m = ep_names == name
        entry: dict[str, Any] = {
            "episodes": int(m.sum()),
            "success_rate": float(success[m].mean()),
            "held_rate": float(held[m].mean()),
        }
        if labels is not None:
            known = [x.label for x, mi in zip(lab, m) if mi and x is not None and x.label in ("success", "failure")]
            entry["isaac_success_rate"] = (sum(x == "success" for x in known) / len(known)) if known else None
        per_object[name] = entry
    overall: dict[str, Any] = {
        "episodes": len(rs.names),
        "success_rate": float(success.mean()),
        "held_rate": float(held.mean()),
        "diverged": int(np.sum(res["status"] != 0)),
        "agreement_with_labels": None,
    }
    report: dict[str, Any] = {
        "hand": hand_label,
        "profile": args.profile,
        "selection": {
            "half": args.half,
            "half_seed": args.half_seed,
            "stride": args.stride,
            "max_per_object": args.max_per_object,
            "objects": len(names),
            **({"half_objects": half_names} if half_names is not None else {}),
        },
        "overall": overall,
        "per_object": per_object,
        "episodes": episodes,
    }
    layout = hand_layout(hand, cfg)
    states = engine_states(rs, res, layout, labels) if "trace_index" in res else None
    if labels is not None:
        conf = confusion(success, [x.label if x is not None else None for x in lab])
        shares = {name: piece0_area_share(objs.pieces[objs.index(name)]) for name in names}
        conf.update(label_report(rs, res, labels, shares))
        overall["agreement_with_labels"] = conf["agreement"]
        report["labels"] = conf
        pairs = [(n, int(b)) for n, b, ok in zip(rs.names, rs.traj_index, isaac_ok) if ok]
        isaac_states = None
        if args.isaac_states and Path(args.isaac_states).is_file():
            isaac_states = grasp_stats.load_states(args.isaac_states)
        if states is not None and pairs:
            report["grasp_stats"] = grasp_comparison(states, isaac_states, pairs)
            report["grasp_stats"]["isaac_states_file"] = (
                paths.portable(args.isaac_states) if isaac_states is not None else None
            )
        if not args.no_failure_features:
            labelled = np.flatnonzero([x is not None and x.label in ("success", "failure") for x in lab])
            feats = failure_features(rs, labelled, objs, hand, cfg)
            report["failure_subsets"] = subset_report(feats, success[labelled], isaac_ok[labelled])
    if traces:
        report["isaac_success_traces"] = trace_fidelity(rs, res, traces)
    if args.save_states:
        assert states is not None, "the trace is recorded whenever --save-states is given"
        meta = {
            "source": f"dexwarp replay, profile {args.profile}",
            "hand": hand_label,
            "config_overrides": overrides,
            "frames": "t = 0..69; t = 0 the state after the warm-up, t >= 1 after replay step t; target[t] the "
            "target applied in that step (target[0]: the reset target), wrist z offset added, clamped",
            "nan": "rows after a divergence and frames an episode did not reach are NaN",
            "label": "Isaac's label from --labels ('' where none)",
            "units": "metres, radians; quaternions xyzw",
        }
        save_states(args.save_states, states, meta)
        report["states_file"] = args.save_states
    print_report(report)
    if args.json_path:
        write_json(report, args.json_path, indent=1)
    return 0


def _fmt(v: float | None, spec: str = ".3f", scale: float = 1.0) -> str:
    return "–" if v is None else format(v * scale, spec)


def print_report(report: dict[str, Any]) -> None:
    """The summary lines of a replay report."""
    overall = report["overall"]
    print(
        f"success {overall['success_rate']:.1%}  held {overall['held_rate']:.1%}  "
        f"diverged {overall['diverged']}  ({overall['episodes']} episodes)"
    )
    c = report.get("labels")
    if c is not None and c["labelled"]:
        print(
            f"vs Isaac on {c['labelled']} labelled: agreement {c['agreement']:.1%}; Isaac success "
            f"{c['isaac_success_rate']:.1%} vs dexwarp {c['dexwarp_success_rate_on_labelled']:.1%}; "
            f"confusion (both ok {c['both_success']}, both fail {c['both_failure']}, dexwarp-only "
            f"{c['dexwarp_success_isaac_failure']}, isaac-only {c['dexwarp_failure_isaac_success']})"
        )
        sp = c["per_object_spearman"]
        print(
            f"  success recall {_fmt(c['success_recall'])}, failure recall {_fmt(c['failure_recall'])}, balanced "
            f"accuracy {_fmt(c['balanced_accuracy'])}; AUC final lift {_fmt(c['auc']['final_lift'])}, max lift "
            f"{_fmt(c['auc']['max_lift'])}; per-object Spearman {_fmt(sp['rho'])} ({sp['objects']} objects "
            f"with >= {sp['min_labels']} labels)"
        )
        print(
            "  by first-piece area share: "
            + "; ".join(
                f"{b['piece0_area_share']} ({b['objects']} obj, {b['labelled']}): Isaac "
                f"{_fmt(b['isaac_success_rate'], '.2f')} / dexwarp {_fmt(b['dexwarp_success_rate'], '.2f')}"
                for b in c["by_piece0_area_share"]
            )
        )
    gs = report.get("grasp_stats")
    if gs is not None:
        cols = [(k, gs.get(k)) for k in ("dexwarp", "dexwarp_reproduced", "isaac")]
        cols = [(k, v) for k, v in cols if v is not None]
        print(
            f"  in-grasp statistics on {gs['pairs']} Isaac successes: "
            + " | ".join(f"{k} (n {v['episodes']}, held {v['held']})" for k, v in cols)
        )
        for key, label, spec, scale in (
            ("rotation_34_40_deg", "rotation 34→40 (deg, held)", ".1f", 1.0),
            ("rotation_in_hand_34_40_deg", "  in the hand (deg)", ".1f", 1.0),
            ("slip_in_hand_34_40_mm", "slip in the hand 34→40 (mm, held)", ".1f", 1.0),
            ("rel_z_34_40_mm", "object z − hand z 34→40 (mm, held)", ".1f", 1.0),
            ("late_slip_share", "|Δ rel z| 40→69 ≥ 2 cm (share)", ".2f", 1.0),
            ("late_slip_share_3d", "  3-D in the hand (share)", ".2f", 1.0),
            ("finger_gap_34_rad", "finger gap at 34 (rad, median)", ".3f", 1.0),
            ("in_contact_gap_34_rad", "  in-contact fingers (rad)", ".3f", 1.0),
            ("fingers_stopped_34_share", "fingers stopped short at 34 (share)", ".2f", 1.0),
            ("closure_shift_20_34_mm", "object moved 20→34 (mm, median)", ".1f", 1.0),
            ("closure_overshoot_share", "fingers ahead of moving targets (share)", ".3f", 1.0),
            ("wrist_rotation_error_34_rad", "wrist off its target at 34 (rad)", ".4f", 1.0),
            ("wrist_z_error_34_mm", "  wrist pushed up at 34 (mm)", "+.2f", 1.0),
            ("wrist_rotation_error_lift_rad", "  wrist off its target 40→69 (rad, held)", ".4f", 1.0),
        ):
            print(f"    {label:40s} " + "  ".join(f"{_fmt(v[key], spec, scale):>8s}" for _, v in cols))
        print(
            f"    {'finger gap at 40/50/60/69 (rad, held)':40s} "
            + "  ".join(
                "/".join(_fmt(v["finger_gap_held_rad"][str(f)], ".3f") for f in (40, 50, 60, 69)) for _, v in cols
            )
        )
        print(
            f"    {'finger lead over moving targets p10/p90':40s} "
            + "  ".join(
                "/".join(_fmt(x, "+.3f") for x in (v["closure_lead_rad_p10_p90"] or [None] * 2)) for _, v in cols
            )
        )
        d = gs.get("object_in_hand_34_vs_isaac")
        if d is not None:
            print(
                f"    object in the hand at 34, dexwarp vs Isaac ({d['episodes']}): {_fmt(d['position_mm'], '.1f')} mm, "
                f"{_fmt(d['angle_deg'], '.1f')} deg (reproduced: {_fmt(d['position_mm_reproduced'], '.1f')} mm, "
                f"{_fmt(d['angle_deg_reproduced'], '.1f')} deg)"
            )
    fs = report.get("failure_subsets")
    if fs is not None:
        print(
            "  commanded-geometry subsets (n: Isaac / dexwarp success): "
            + "; ".join(
                f"{k} ({v['n']}: {_fmt(v['isaac_success_rate'], '.2f')} / {_fmt(v['dexwarp_success_rate'], '.2f')})"
                for k, v in fs.items()
            )
        )
    t = report.get("isaac_success_traces")
    if t and t["episodes"]:
        h = t["height_rms_m"]
        rep_rms = (
            (
                f" (reproduced: {h['median_on_reproduced'] * 100:.2f} cm, {h['share_within_2cm_on_reproduced']:.0%} "
                f"within 2 cm)"
            )
            if h["median_on_reproduced"] is not None
            else ""
        )
        left_out = f", {h['diverged']} diverged left out" if h["diverged"] else ""
        print(
            f"on {t['episodes']} Isaac successes: reproduced {t['reproduced']:.1%}; height RMS median "
            f"{h['median'] * 100:.2f} cm{rep_rms}{left_out}; settled |dz| median "
            f"{t['settled_abs_err_m']['median'] * 1000:.2f} mm (within 2 mm: {t['settled_abs_err_m']['share_within_2mm']:.1%})"
        )
        dr = t["isaac_drops_after_lift"]
        if h["share_within_2cm_to_isaac_peak_on_reproduced"] is not None:
            print(
                f"  reproduced but > 2 cm off ({dr['reproduced_off_2cm_all']}): Isaac drops the object after lifting it "
                f"in {dr['reproduced_off_2cm']}; up to Isaac's peak height "
                f"{h['share_within_2cm_to_isaac_peak_on_reproduced']:.0%} of the reproduced are within 2 cm"
            )
        for label, f in t["first_frame_off_by_1cm"].items():
            if f is not None:
                print(
                    f"  {label} ({f['episodes']}): height first > 1 cm off Isaac's at frame "
                    f"{f['quartiles'][1]:.0f} (quartiles {f['quartiles'][0]:.0f}–{f['quartiles'][2]:.0f})"
                )
    if report.get("states_file"):
        print(f"states of {overall['episodes']} episodes written to {report['states_file']}")
