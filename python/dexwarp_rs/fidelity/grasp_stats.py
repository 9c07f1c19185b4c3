"""In-grasp statistics of grasp-and-lift replays, computed the same way for any engine.

Input is the layout of ``../shared/data/graspm3/isaac_success_states.npz`` (``../shared/data/README.md``):
``dof_pos`` (N, T, 17) in Isaac's DOF order, ``target`` (N, T, 12) the applied targets, ``obj_pos`` (N, T, 3),
``obj_quat`` (N, T, 4) xyzw, ``target_dof`` (12,) the DOF each target drives; T = 70, frame 0 = the state after
the warm-up, frame t = the state after control step t. ``dexwarp replay --save-states`` writes the engine's
replays in this layout, so both engines go through the functions below (numpy only: no engine import).

Definitions (``isaac-physx.md`` §4). Frames: grasp G = 34 (the lift starts after it), settle S = 40, end E = 69.

* Hand base pose: p = (x, y, z) + hand root (0, 0, 0.6), R = Rx(roll)·Ry(pitch)·Rz(yaw) from the 6 wrist DOFs
  (the virtual joints have zero origins, ``o6-hand.md``). The 0.0025 m wrist z offset is part of the *target*,
  not of the pose: the DOF value already includes it.
* ``rel_z`` = object z − hand base z (world axis, as ``isaac-physx.md`` computes it).
* Object in the hand: p_h = Rᵀ (p_obj − p), R_h = Rᵀ R_obj (the object pose in the hand base frame).
* held: rel_z[E] − rel_z[G] > −0.2 m (the object did not fall 20 cm behind the hand).
* rotation G → S: the angle of R_obj[G]ᵀ R_obj[S] (world frame; the §4 figure), and in the hand, the angle of
  R_h[G]ᵀ R_h[S]; degrees.
* slip G → S: |p_h[S] − p_h[G]| in mm, the object's displacement in the hand base frame (both the hand's motion
  and its rotation taken out); also rel_z[S] − rel_z[G] in mm.
* late slip: |rel_z[E] − rel_z[S]| ≥ 2 cm (``isaac-physx.md``'s figure), and the 3-D version
  |p_h[E] − p_h[S]| ≥ 2 cm; shares over the episodes with a finite state at S and E.
* finger gap: target − position of the 6 driven finger DOFs (``target[:, :, 6:]`` against
  ``dof_pos[:, :, target_dof[6:]]``), rad. Per episode the median over the 6; the figure is the median over
  episodes (frame G over all episodes, later frames over the held ones, as §4); also the median pooled over all
  6 × N values at G, and at G the mean over the in-contact fingers (gap > 0.01 rad) per episode, median over
  episodes (episodes with no such finger are left out).
* closure (frames C = 20 → G, where the demos close the fingers): the object's world displacement
  |p_obj[G] − p_obj[C]| in mm; the share of the 6 driven fingers stopped short at G (gap > 0.01 rad), mean over
  episodes; and how the fingers follow their moving targets: at every frame C < f ≤ G where a driven finger's
  target moved by > 0.05 rad, its lead (q − target) along the target's motion (> 0: ahead of it, < 0: behind,
  stopped by a contact or lagging), pooled p10 / p90 and the share ahead by > 0.05 rad.
* the wrist's yield (the hand pushed off its target by the squeeze): at G, the angle between R(q[3:6]) and
  R(target[3:6]) in rad and the height error q[2] − target[2] in mm (> 0: the hand is pushed up, the object
  pressed onto the table); during the lift, each episode's median of that angle over frames S … E (isaac-physx.md
  §4's wrist errors).
* the object in the hand at G, one engine against another on the same episodes (``object_in_hand_difference``):
  |p_h,a − p_h,b| in mm and the angle of R_h,aᵀ R_h,b in degrees.

Medians and shares skip NaN (a diverged engine episode is NaN from its divergence on, and is never "held").

Also here, as numpy: the label metrics of ``dexwarp replay`` (recalls, AUC, Spearman), the fixed object halves
(``object_half``) and the commanded-geometry features of ``isaac-failure-features.md`` (palm normal, hand forward
kinematics from ``engine.describe_hand()``, finger contacts with the object's convex pieces).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dexwarp_rs._native import NUM_COMMANDS, NUM_JOINTS, NUM_WRIST_COMMANDS

GRASP_FRAME = 34
SETTLE_FRAME = 40
END_FRAME = 69
FRAMES = END_FRAME + 1
GAP_FRAMES = (34, 35, 40, 50, 60, 69)
HELD_DROP_M = 0.2
LATE_SLIP_M = 0.02
IN_CONTACT_GAP_RAD = 0.01
CLOSURE_FRAME = 20  # the closure window C → G: the demos close their fingers from frame ≈ 25 on
CLOSURE_MOTION_RAD = 0.05  # a target that moved more than this in one frame is a moving target
CLOSURE_LEAD_RAD = 0.05  # a finger this far ahead of its moving target overshoots it
HAND_ROOT = (0.0, 0.0, 0.6)
NUM_DOFS = NUM_JOINTS
NUM_TARGETS = NUM_COMMANDS
NUM_WRIST = NUM_WRIST_COMMANDS

STATE_ARRAYS = {"dof_pos": NUM_DOFS, "target": NUM_TARGETS, "obj_pos": 3, "obj_quat": 4}


# --- rotations ---------------------------------------------------------------------------------------------------
def euler_xyz_to_matrix(angles: np.ndarray) -> np.ndarray:
    """R = Rx(a)·Ry(b)·Rz(c) for angles (..., 3) → (..., 3, 3), equal to ``_native.euler_xyz_to_matrix`` but
    NaN-tolerant: state files pad the frames a diverged episode never reached with NaN, which the native kernel
    rejects as bad input (``tests/test_grasp_stats.py`` checks the two agree on finite angles)."""
    a = np.asarray(angles, dtype=np.float64)
    ca, sa = np.cos(a[..., 0]), np.sin(a[..., 0])
    cb, sb = np.cos(a[..., 1]), np.sin(a[..., 1])
    cc, sc = np.cos(a[..., 2]), np.sin(a[..., 2])
    r = np.empty(a.shape[:-1] + (3, 3))
    r[..., 0, 0] = cb * cc
    r[..., 0, 1] = -cb * sc
    r[..., 0, 2] = sb
    r[..., 1, 0] = ca * sc + sa * sb * cc
    r[..., 1, 1] = ca * cc - sa * sb * sc
    r[..., 1, 2] = -sa * cb
    r[..., 2, 0] = sa * sc - ca * sb * cc
    r[..., 2, 1] = sa * cc + ca * sb * sc
    r[..., 2, 2] = ca * cb
    return r


def quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) xyzw (normalised here: float32 files are not exactly
    unit)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def rotation_angle(r: np.ndarray) -> np.ndarray:
    """Angle (rad) of rotation matrices (..., 3, 3): atan2(sin, cos) from the skew part and the trace (arccos of
    the trace alone loses precision near 0)."""
    cos = (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0
    skew = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    return np.arctan2(np.linalg.norm(skew, axis=-1) / 2.0, cos)


# --- states ------------------------------------------------------------------------------------------------------
def check_states(arrays: Mapping[str, Any], where: str = "states") -> dict[str, np.ndarray]:
    """The arrays this module reads, validated and as float64: ``dof_pos``, ``target``, ``obj_pos``, ``obj_quat``
    (N, T >= 70, ·) and ``target_dof`` (12,) integer DOF indices. ``where`` names the source in errors."""
    out: dict[str, np.ndarray] = {}
    n: int | None = None
    t = 0
    for key, width in STATE_ARRAYS.items():
        if key not in arrays:
            raise ValueError(f"{where}: missing array {key!r} (has {sorted(map(str, arrays))})")
        a = np.asarray(arrays[key])
        if a.dtype.kind not in "fiu":
            raise ValueError(f"{where}: {key!r} must be numeric, got dtype {a.dtype}")
        if a.ndim != 3 or a.shape[2] != width:
            raise ValueError(f"{where}: {key!r} must have shape (N, T, {width}), got {a.shape}")
        if n is None:
            n, t = a.shape[:2]
        elif a.shape[:2] != (n, t):
            raise ValueError(f"{where}: {key!r} has shape {a.shape}, expected ({n}, {t}, {width}) like 'dof_pos'")
        out[key] = a.astype(np.float64)
    if t < FRAMES:
        raise ValueError(f"{where}: states need {FRAMES} frames (0..{END_FRAME}), got {t}")
    if "target_dof" not in arrays:
        raise ValueError(f"{where}: missing array 'target_dof' (has {sorted(map(str, arrays))})")
    td = np.asarray(arrays["target_dof"])
    if td.shape != (NUM_TARGETS,) or td.dtype.kind not in "iu" or td.min() < 0 or td.max() >= NUM_DOFS:
        raise ValueError(f"{where}: 'target_dof' must be {NUM_TARGETS} DOF indices in 0..{NUM_DOFS - 1}, got {td!r}")
    out["target_dof"] = td.astype(np.int64)
    return out


def load_states(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of a states file (``isaac_success_states.npz`` or ``dexwarp replay --save-states``), the
    state arrays checked (``check_states``, errors name the file); strings stay strings."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: states file does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            raw = {k: z[k] for k in z.files}
    except (ValueError, OSError) as exc:
        raise ValueError(f"{path}: not a readable .npz states file ({exc})") from exc
    raw.update(check_states(raw, str(path)))
    for key in ("object", "traj_index"):
        if key not in raw:
            raise ValueError(f"{path}: missing array {key!r}")
        if raw[key].shape != (raw["dof_pos"].shape[0],):
            raise ValueError(f"{path}: {key!r} must have shape ({raw['dof_pos'].shape[0]},), got {raw[key].shape}")
    return raw


def hand_base_pose(dof_pos: np.ndarray, hand_root: Sequence[float] = HAND_ROOT) -> tuple[np.ndarray, np.ndarray]:
    """Hand base position (..., 3) and rotation (..., 3, 3) from the wrist DOFs (..., >= 6)."""
    q = np.asarray(dof_pos, dtype=np.float64)
    return q[..., 0:3] + np.asarray(hand_root, dtype=np.float64), euler_xyz_to_matrix(q[..., 3:6])


def object_in_hand(
    states: Mapping[str, np.ndarray], hand_root: Sequence[float] = HAND_ROOT
) -> tuple[np.ndarray, np.ndarray]:
    """The object's position (N, T, 3) and rotation (N, T, 3, 3) in the hand base frame."""
    p, r = hand_base_pose(states["dof_pos"], hand_root)
    d = np.asarray(states["obj_pos"], dtype=np.float64) - p
    rt = np.swapaxes(r, -1, -2)
    return np.einsum("...ij,...j->...i", rt, d), rt @ quat_xyzw_to_matrix(states["obj_quat"])


def finger_gap(states: Mapping[str, np.ndarray]) -> np.ndarray:
    """(N, T, 6) driven-finger gap target − position (rad)."""
    dof = np.asarray(states["target_dof"])[NUM_WRIST:]
    return np.asarray(states["target"])[..., NUM_WRIST:] - np.asarray(states["dof_pos"])[..., dof]


def _nanmedian_rows(a: np.ndarray) -> np.ndarray:
    """Median over the last axis per row, NaN for rows with a NaN (a partly diverged frame is not measured)."""
    out = np.median(a, axis=-1)
    return np.where(np.all(np.isfinite(a), axis=-1), out, np.nan)


def per_episode(states: Mapping[str, Any], hand_root: Sequence[float] = HAND_ROOT) -> dict[str, np.ndarray]:
    """Per-episode quantities (N,) of the module docstring (NaN where a state used is not finite)."""
    s = check_states(states)
    g, st, e = GRASP_FRAME, SETTLE_FRAME, END_FRAME
    base_p, base_r = hand_base_pose(s["dof_pos"], hand_root)
    rel_z = s["obj_pos"][..., 2] - base_p[..., 2]
    p_h, r_h = object_in_hand(s, hand_root)
    r_obj = quat_xyzw_to_matrix(s["obj_quat"])

    def angle(r: np.ndarray, a: int, b: int) -> np.ndarray:
        return np.degrees(rotation_angle(np.swapaxes(r[:, a], -1, -2) @ r[:, b]))

    with np.errstate(invalid="ignore"):
        drop = rel_z[:, e] - rel_z[:, g]
        gap = finger_gap(s)
        gap_g = gap[:, g]
        gap_g_ok = np.all(np.isfinite(gap_g), axis=1)
        contact = gap_g > IN_CONTACT_GAP_RAD
        n_contact = contact.sum(axis=1)
        in_contact = np.where(
            n_contact > 0, np.where(contact, gap_g, 0.0).sum(axis=1) / np.maximum(n_contact, 1), np.nan
        )
        in_contact[~gap_g_ok] = np.nan
        late_z = np.abs(rel_z[:, e] - rel_z[:, st])
        late_3d = np.linalg.norm(p_h[:, e] - p_h[:, st], axis=-1)
        out = {
            "held": drop > -HELD_DROP_M,  # NaN compares False: a diverged episode is not held
            "rel_z_drop_m": drop,
            "rotation_deg": angle(r_obj, g, st),
            "rotation_in_hand_deg": angle(r_h, g, st),
            "rotation_to_end_deg": angle(r_obj, g, e),
            "slip_mm": 1e3 * np.linalg.norm(p_h[:, st] - p_h[:, g], axis=-1),
            "rel_z_slip_mm": 1e3 * (rel_z[:, st] - rel_z[:, g]),
            "late_slip_z_m": late_z,
            "late_slip_3d_m": late_3d,
            "gap_in_contact_rad": in_contact,
            "closing_rise_mm": 1e3 * (s["obj_pos"][:, g, 2] - s["obj_pos"][:, 0, 2]),
        }
        for f in GAP_FRAMES:
            out[f"gap_rad_{f}"] = _nanmedian_rows(gap[:, f])
        out["gap_pooled_rad_34"] = gap_g  # (N, 6): pooled over episodes and fingers in ``summarize``
        c = CLOSURE_FRAME
        out["closure_shift_mm"] = 1e3 * np.linalg.norm(s["obj_pos"][:, g] - s["obj_pos"][:, c], axis=-1)
        out["fingers_stopped_34"] = np.where(gap_g_ok, contact.mean(axis=1), np.nan)
        out["closure_lead_rad"] = closure_lead(s)  # (N, G − C, 6), NaN where the target did not move
        # the hand base's rotation against its target's, R(q[3:6]) against R(target[3:6]) (N, T)
        wrist_angle = rotation_angle(np.swapaxes(base_r, -1, -2) @ euler_xyz_to_matrix(s["target"][..., 3:6]))
        out["wrist_rotation_error_34_rad"] = wrist_angle[:, g]
        out["wrist_z_error_34_mm"] = 1e3 * (s["dof_pos"][:, g, 2] - s["target"][:, g, 2])
        out["wrist_rotation_error_lift_rad"] = np.median(wrist_angle[:, st : e + 1], axis=1)  # NaN if one is
    return out


def closure_lead(states: Mapping[str, np.ndarray]) -> np.ndarray:
    """(N, G − C, 6) lead of the driven fingers over their moving targets at frames C + 1 … G (module docs):
    (q − target) · sign(Δtarget), NaN where the target moved by ≤ CLOSURE_MOTION_RAD in that frame."""
    target = np.asarray(states["target"], dtype=np.float64)[..., NUM_WRIST:]
    c, g = CLOSURE_FRAME, GRASP_FRAME
    step = target[:, c + 1 : g + 1] - target[:, c:g]
    lead = -finger_gap(states)[:, c + 1 : g + 1] * np.sign(step)  # the gap is target − q
    return np.where(np.abs(step) > CLOSURE_MOTION_RAD, lead, np.nan)


def object_in_hand_difference(
    a: Mapping[str, Any], b: Mapping[str, Any], frame: int = GRASP_FRAME, hand_root: Sequence[float] = HAND_ROOT
) -> dict[str, np.ndarray]:
    """Per episode, how far apart two states dicts of the same episodes (same order) put the object in the hand
    at ``frame``: ``position_mm`` |p_h,a − p_h,b| and ``angle_deg`` of R_h,aᵀ R_h,b (NaN where either is not
    finite)."""
    pa, ra = object_in_hand(check_states(a, "a"), hand_root)
    pb, rb = object_in_hand(check_states(b, "b"), hand_root)
    if pa.shape != pb.shape:
        raise ValueError(f"object_in_hand_difference: {pa.shape[0]} episodes against {pb.shape[0]}")
    with np.errstate(invalid="ignore"):
        return {
            "position_mm": 1e3 * np.linalg.norm(pa[:, frame] - pb[:, frame], axis=-1),
            "angle_deg": np.degrees(rotation_angle(np.swapaxes(ra[:, frame], -1, -2) @ rb[:, frame])),
        }


def finite_median(v: np.ndarray, mask: np.ndarray | None = None) -> float | None:
    """The median of the finite values of ``v`` (where ``mask``), None when there are none."""
    v = np.asarray(v, dtype=np.float64)
    if mask is not None:
        v = v[mask]
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def _mean(v: np.ndarray) -> float | None:
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(np.mean(v)) if v.size else None


def _quantiles(v: np.ndarray, mask: np.ndarray | None = None) -> list[float] | None:
    v = np.asarray(v, dtype=np.float64)
    if mask is not None:
        v = v[mask]
    v = v[np.isfinite(v)]
    return [float(x) for x in np.percentile(v, [10, 90])] if v.size else None


def _share(v: np.ndarray, threshold: float) -> tuple[float | None, int]:
    v = np.asarray(v, dtype=np.float64)
    ok = np.isfinite(v)
    return (float(np.mean(v[ok] >= threshold)) if ok.any() else None), int(ok.sum())


def summarize(ep: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """The figures of ``isaac-physx.md`` §4 from ``per_episode``'s arrays (medians over held episodes unless
    said otherwise; p10 / p90 as ``*_p10_p90``)."""
    held = np.asarray(ep["held"], dtype=bool)
    late_z, n_late = _share(ep["late_slip_z_m"], LATE_SLIP_M)
    late_3d, _ = _share(ep["late_slip_3d_m"], LATE_SLIP_M)
    pooled = np.asarray(ep["gap_pooled_rad_34"], dtype=np.float64)
    out: dict[str, Any] = {
        "episodes": int(held.size),
        "held": int(held.sum()),
        "rotation_34_40_deg": finite_median(ep["rotation_deg"], held),
        "rotation_34_40_deg_p10_p90": _quantiles(ep["rotation_deg"], held),
        "rotation_in_hand_34_40_deg": finite_median(ep["rotation_in_hand_deg"], held),
        "rotation_34_69_deg": finite_median(ep["rotation_to_end_deg"], held),
        "slip_in_hand_34_40_mm": finite_median(ep["slip_mm"], held),
        "slip_in_hand_34_40_mm_p10_p90": _quantiles(ep["slip_mm"], held),
        "rel_z_34_40_mm": finite_median(ep["rel_z_slip_mm"], held),
        "late_slip_share": late_z,
        "late_slip_share_3d": late_3d,
        "late_slip_episodes": n_late,
        "finger_gap_34_rad": finite_median(ep[f"gap_rad_{GRASP_FRAME}"]),
        "finger_gap_34_pooled_rad": finite_median(pooled.reshape(-1)),
        "in_contact_gap_34_rad": finite_median(ep["gap_in_contact_rad"]),
        "in_contact_gap_34_rad_p10_p90": _quantiles(ep["gap_in_contact_rad"]),
        "finger_gap_held_rad": {str(f): finite_median(ep[f"gap_rad_{f}"], held) for f in GAP_FRAMES},
        "closing_rise_0_34_mm": finite_median(ep["closing_rise_mm"]),
        "closure_shift_20_34_mm": finite_median(ep["closure_shift_mm"]),
        "closure_shift_20_34_mm_p10_p90": _quantiles(ep["closure_shift_mm"]),
        "fingers_stopped_34_share": _mean(ep["fingers_stopped_34"]),
        "closure_lead_rad_p10_p90": _quantiles(np.asarray(ep["closure_lead_rad"]).reshape(-1)),
        "closure_overshoot_share": _share(np.asarray(ep["closure_lead_rad"]).reshape(-1), CLOSURE_LEAD_RAD)[0],
        "wrist_rotation_error_34_rad": finite_median(ep["wrist_rotation_error_34_rad"]),
        "wrist_rotation_error_34_rad_p10_p90": _quantiles(ep["wrist_rotation_error_34_rad"]),
        "wrist_z_error_34_mm": finite_median(ep["wrist_z_error_34_mm"]),
        "wrist_z_error_34_mm_p10_p90": _quantiles(ep["wrist_z_error_34_mm"]),
        "wrist_rotation_error_lift_rad": finite_median(ep["wrist_rotation_error_lift_rad"], held),
    }
    return out


def grasp_stats(states: Mapping[str, Any], hand_root: Sequence[float] = HAND_ROOT) -> dict[str, Any]:
    """``summarize(per_episode(states))``: the in-grasp statistics of a states file's episodes."""
    return summarize(per_episode(states, hand_root))


PER_EPISODE_ARRAYS = (
    "object",
    "traj_index",
    "split",
    "preproc_row",
    "canon_phi",
    "dof_pos",
    "target",
    "obj_pos",
    "obj_quat",
    "label",
    "success",
    "status",
    "max_lift",
    "final_lift",
)


def select_pairs(states: Mapping[str, Any], pairs: Sequence[tuple[str, int]]) -> dict[str, Any]:
    """The rows of a states dict (with ``object`` and ``traj_index``) for the ``pairs`` (object, traj_index) it
    has, in that order: the per-episode arrays (PER_EPISODE_ARRAYS) are indexed, the rest (names, limits,
    ``target_dof``) kept."""
    index = {(str(o), int(b)): i for i, (o, b) in enumerate(zip(states["object"], states["traj_index"]))}
    rows = np.array([index[(str(o), int(b))] for o, b in pairs if (str(o), int(b)) in index], dtype=np.int64)
    return {k: (np.asarray(v)[rows] if k in PER_EPISODE_ARRAYS else v) for k, v in states.items()}


# --- label metrics -----------------------------------------------------------------------------------------------
def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n with ties given their average rank."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="mergesort")
    xs = x[order]
    ranks = np.empty(len(x))
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and xs[j + 1] == xs[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return ranks


def auc(score: np.ndarray, positive: np.ndarray) -> float | None:
    """P(score of a positive > score of a negative), ties counting ½ (Mann–Whitney). NaN scores (a diverged
    episode) rank below every finite one: the engine reports no outcome there, and counts it a failure."""
    s = np.asarray(score, dtype=np.float64)
    y = np.asarray(positive, dtype=bool)
    if s.shape != y.shape:
        raise ValueError(f"auc: score {s.shape} and labels {y.shape} differ in shape")
    npos, nneg = int(y.sum()), int((~y).sum())
    if npos == 0 or nneg == 0:
        return None
    finite = np.isfinite(s)
    s = np.where(finite, s, (s[finite].min() - 1.0) if finite.any() else 0.0)
    r = rankdata(s)
    return float((r[y].sum() - npos * (npos + 1) / 2) / (npos * nneg))


def spearman(a: np.ndarray, b: np.ndarray) -> float | None:
    """Spearman rank correlation (average ranks for ties); None below 3 points or for a constant input."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"spearman: expected two equal 1-D arrays, got {a.shape} and {b.shape}")
    if len(a) < 3:
        return None
    ra, rb = rankdata(a), rankdata(b)
    if ra.std() == 0 or rb.std() == 0:
        return None
    return float(np.corrcoef(ra, rb)[0, 1])


def label_metrics(ours: np.ndarray, isaac_success: np.ndarray) -> dict[str, Any]:
    """Success recall (Isaac successes that succeed here), failure recall (Isaac failures that fail here), their
    mean (balanced accuracy) and the agreement, on labelled episodes only."""
    o, y = np.asarray(ours, dtype=bool), np.asarray(isaac_success, dtype=bool)
    if o.shape != y.shape:
        raise ValueError(f"label_metrics: outcomes {o.shape} and labels {y.shape} differ in shape")
    sr = float(o[y].mean()) if y.any() else None
    fr = float((~o[~y]).mean()) if (~y).any() else None
    return {
        "labelled": int(y.size),
        "isaac_successes": int(y.sum()),
        "success_recall": sr,
        "failure_recall": fr,
        "balanced_accuracy": (sr + fr) / 2 if sr is not None and fr is not None else None,
        "agreement": float(np.mean(o == y)) if y.size else None,
    }


def ensemble_metrics(outcomes: np.ndarray, isaac_success: np.ndarray) -> dict[str, Any]:
    """How K runs of the same labelled replays (rows of ``outcomes``, K × N, e.g. the engine under K solver
    settings that change only its numerics) agree with each other and, voting, with Isaac's labels.

    ``self_agreement``: the pairwise per-replay agreements (mean, min); ``unanimous_share``: the replays every
    run agrees on; ``vote_auc``: the AUC of the share of runs that succeed (a success probability, ties ½);
    ``majority``: ``label_metrics`` of more than half the runs succeeding; ``isaac_success_rate``: Isaac's success
    rate where all runs succeed, where all fail, and where they split. A replay whose outcome flips under a
    numerics-only change is one no single run can be trusted to predict."""
    o = np.asarray(outcomes, dtype=bool)
    y = np.asarray(isaac_success, dtype=bool)
    if o.ndim != 2 or o.shape[0] < 2 or o.shape[1:] != y.shape:
        raise ValueError(f"ensemble_metrics: expected outcomes (K >= 2, {y.size}) for {y.size} labels, got {o.shape}")
    k = o.shape[0]
    pairs = [float(np.mean(o[i] == o[j])) for i in range(k) for j in range(i + 1, k)]
    vote = o.mean(axis=0)
    all_ok, all_fail = vote == 1.0, vote == 0.0
    split = ~(all_ok | all_fail)

    def rate(mask: np.ndarray) -> float | None:
        return float(y[mask].mean()) if mask.any() else None

    return {
        "runs": k,
        "self_agreement": {"mean": float(np.mean(pairs)), "min": float(np.min(pairs))},
        "unanimous_share": float(np.mean(~split)),
        "vote_auc": auc(vote, y),
        "majority": label_metrics(vote > 0.5, y),
        "isaac_success_rate": {"all_succeed": rate(all_ok), "all_fail": rate(all_fail), "split": rate(split)},
    }


# --- fixed object halves -----------------------------------------------------------------------------------------
HALF_SEED = 0


def object_half(names: Sequence[str], seed: int = HALF_SEED) -> tuple[list[str], list[str]]:
    """Split objects into two fixed halves (A, B): sort the names, permute them with
    ``numpy.random.default_rng(seed)``, A = the first ⌊n/2⌋, B = the rest (each returned sorted). Settings are
    chosen on A and reported on both, so B is a held-out check. The result depends on the set of names only."""
    ordered = sorted(set(map(str, names)))
    perm = np.random.default_rng(seed).permutation(len(ordered))
    k = len(ordered) // 2
    return sorted(ordered[i] for i in perm[:k]), sorted(ordered[i] for i in perm[k:])


# --- commanded-geometry features (isaac-failure-features.md) -----------------------------------------------------
GRASP_FRAME_COMMANDED = 33  # isaac-failure-features.md: "grasp frame g = 33" of the commanded trajectory
PRE_CLOSURE_FRAME = 25  # "a link inside the object before the closure (frame < 25)"
SIDE_GRASP_NZ = -0.3
TOP_DOWN_NZ = -0.7
FINGERS = ("thumb", "index", "middle", "ring", "pinky")


def palm_normal_z(euler: np.ndarray) -> np.ndarray:
    """z of the palm normal for wrist Euler angles (..., 3): the palm faces the hand base's +x (``o6-hand.md``),
    so it is R[2, 0]; −1 = palm down (top-down grasp)."""
    return euler_xyz_to_matrix(euler)[..., 2, 0]


def _quat_xyzw_matrix_single(q: Sequence[float]) -> np.ndarray:
    return quat_xyzw_to_matrix(np.asarray(q, dtype=np.float64))


def _axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotations (..., 3, 3) about a unit axis (3,) by angles (...)."""
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.asarray(angle, dtype=np.float64)[..., None, None]
    return np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * (kx @ kx)


def hand_fk(
    hand: Mapping[str, Any], q: np.ndarray, hand_root: Sequence[float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """World poses of every link for joint positions q (..., J) in the order of ``hand["joints"]``
    (``engine.describe_hand()``): link position (..., L, 3) and rotation (..., L, 3, 3). A joint places its child
    at parent · origin(pos, quat) · motion(axis, q) (URDF; the engine builds its joints so, ``scene.rs``); the
    first link sits at ``hand["root_pos"]``."""
    joints, links = hand["joints"], hand["links"]
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1] != len(joints):
        raise ValueError(f"hand_fk: q has {q.shape[-1]} joint values, the hand has {len(joints)} joints")
    root = np.asarray(hand_root if hand_root is not None else hand["root_pos"], dtype=np.float64)
    lead = q.shape[:-1]
    pos = np.full(lead + (len(links), 3), np.nan)
    rot = np.full(lead + (len(links), 3, 3), np.nan)
    children = {int(j["child"]) for j in joints}
    for li in range(len(links)):
        if li not in children:
            pos[..., li, :] = root
            rot[..., li, :, :] = np.eye(3)
    pending = list(range(len(joints)))
    while pending:  # joints may be listed in any order: place a child once its parent is placed
        progressed = False
        for ji in list(pending):
            j = joints[ji]
            par, ch = int(j["parent"]), int(j["child"])
            if np.isnan(rot[(0,) * len(lead) + (par, 0, 0)]):
                continue
            r0 = _quat_xyzw_matrix_single(j["quat_xyzw"])
            p0 = np.asarray(j["pos"], dtype=np.float64)
            axis = np.asarray(j["axis"], dtype=np.float64)
            rp, pp = rot[..., par, :, :], pos[..., par, :]
            r_origin = rp @ r0
            p_origin = pp + np.einsum("...ij,j->...i", rp, p0)
            if j["kind"] == "revolute":
                rot[..., ch, :, :] = r_origin @ _axis_rotation(axis, q[..., ji])
                pos[..., ch, :] = p_origin
            elif j["kind"] == "prismatic":
                rot[..., ch, :, :] = r_origin
                pos[..., ch, :] = (
                    p_origin + np.einsum("...ij,j->...i", r_origin, axis / np.linalg.norm(axis)) * q[..., ji, None]
                )
            else:
                raise ValueError(f"hand_fk: joint {j['name']!r} has unknown kind {j['kind']!r}")
            pending.remove(ji)
            progressed = True
        if not progressed:
            raise ValueError(f"hand_fk: joints {[joints[i]['name'] for i in pending]} do not connect to the root")
    return pos, rot


def command_joint_positions(hand: Mapping[str, Any], commands: np.ndarray, wrist_z_offset: float) -> np.ndarray:
    """Joint positions (..., J) that a 12-D command (..., 12) asks for: driven joints at their action (wrist z +
    ``wrist_z_offset``), coupled joints at ratio × their driver, fingers clamped to their limits (the commanded
    geometry: what a perfectly stiff drive would reach)."""
    c = np.array(commands, dtype=np.float64)
    c[..., 2] += wrist_z_offset
    joints = hand["joints"]
    q = np.zeros(c.shape[:-1] + (len(joints),))
    for ji, j in enumerate(joints):
        cmd = j["command"]
        if "action" in cmd:
            q[..., ji] = c[..., int(cmd["action"])]
    for ji, j in enumerate(joints):
        cmd = j["command"]
        if "coupled" in cmd:
            q[..., ji] = float(cmd["ratio"]) * q[..., int(cmd["coupled"])]
    for ji, j in enumerate(joints):
        if not ("action" in j["command"] and int(j["command"]["action"]) < NUM_WRIST):
            q[..., ji] = np.clip(q[..., ji], float(j["lower"]), float(j["upper"]))
    return q


def _box_points(half: np.ndarray) -> np.ndarray:
    """A box's 8 corners and a 3 × 3 grid on each face (54 points): where a box first enters a convex piece."""
    g = np.linspace(-1.0, 1.0, 3)
    pts = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = np.meshgrid(g, g)
            p = np.zeros((9, 3))
            p[:, axis] = sign
            others = [k for k in range(3) if k != axis]
            p[:, others[0]], p[:, others[1]] = u.ravel(), v.ravel()
            pts.append(p)
    return np.unique(np.concatenate(pts), axis=0) * half


def link_sample_points(hand: Mapping[str, Any]) -> list[np.ndarray]:
    """Per link, points (P, 3) in the link frame that stand for its colliders: a hull's vertices, a box's
    corners and face grid (other primitives: their centre). Empty for links without colliders."""
    out = []
    for link in hand["links"]:
        pts = []
        for c in link["colliders"]:
            r = _quat_xyzw_matrix_single(c["quat_xyzw"])
            p0 = np.asarray(c["pos"], dtype=np.float64)
            if c["type"] == "hull":
                local = np.asarray(c["points"], dtype=np.float64)
            elif c["type"] == "box":
                local = _box_points(np.asarray(c["half_extents"], dtype=np.float64))
            else:
                local = np.zeros((1, 3))
            pts.append(local @ r.T + p0)
        out.append(np.concatenate(pts) if pts else np.zeros((0, 3)))
    return out


def piece_planes(pieces: Sequence[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Convex pieces (each (V_i, 3), in the object's unscaled frame) for the inside test: per piece its facet
    planes (F_i, 4) [n, d] with n·x + d <= 0 inside (scipy's hull), and bounding spheres (centres (K, 3), radii
    (K,)) that skip the pieces a point cloud cannot reach."""
    from scipy.spatial import ConvexHull

    pieces = [np.asarray(p, dtype=np.float64) for p in pieces]
    centres = np.array([(p.min(axis=0) + p.max(axis=0)) / 2 for p in pieces])
    radii = np.array([np.linalg.norm(p - c, axis=1).max() for p, c in zip(pieces, centres)])
    return [ConvexHull(p).equations for p in pieces], centres, radii


def piece_depths(
    points: np.ndarray, planes: tuple[list[np.ndarray], np.ndarray, np.ndarray], scale: float
) -> np.ndarray:
    """Penetration depth (P, K) of points (P, 3), given in the object frame, in each piece of ``piece_planes``
    scaled by ``scale``: −(max facet distance), > 0 inside; −inf for a piece whose bounding sphere no point
    reaches (the point is outside it)."""
    eq, centres, radii = planes
    out = np.full((len(points), len(eq)), -np.inf)
    near = np.linalg.norm(points[:, None, :] - scale * centres[None], axis=-1) <= scale * radii[None]  # (P, K)
    for k in np.flatnonzero(near.any(axis=0)):
        rows = near[:, k]
        out[rows, k] = -(points[rows] @ eq[k][:, :3].T + eq[k][:, 3] * scale).max(axis=1)
    return out


def finger_of(link_name: str) -> str | None:
    """Which finger a link belongs to (by name), None for the palm and the virtual links."""
    for f in FINGERS:
        if f in link_name:
            return f
    return None


def commanded_contacts(
    hand: Mapping[str, Any],
    commands: np.ndarray,
    wrist_z_offset: float,
    planes: tuple[list[np.ndarray], np.ndarray, np.ndarray],
    scale: float,
    obj_pos: np.ndarray,
    obj_rot: np.ndarray,
    last_frame: int = GRASP_FRAME_COMMANDED,
    pre_frame: int = PRE_CLOSURE_FRAME,
) -> dict[str, Any]:
    """Finger contacts of one commanded trajectory with a resting object (isaac-failure-features.md, "FK contact
    model"): frames 1..``last_frame`` are swept with the commanded joint positions; a finger touches once a
    sample point (``link_sample_points``) of one of its links lies inside a convex piece; its contact piece is
    the deepest one at that first frame.

    ``commands`` (T, 12); ``planes``: ``piece_planes`` of the object's pieces, placed at world =
    ``obj_rot`` · (``scale`` · v) + ``obj_pos``. Returns ``fingers`` {finger: piece index or None}, ``thumb``,
    ``n_fingers``, ``n_on_piece0``, ``inside_before`` (any link, palm included, inside a piece at a frame <
    ``pre_frame``) and ``palm_normal_z`` at ``last_frame``."""
    commands = np.asarray(commands, dtype=np.float64)
    frames = np.arange(1, last_frame + 1)
    lpos, lrot = hand_fk(hand, command_joint_positions(hand, commands[frames], wrist_z_offset))
    samples = link_sample_points(hand)
    links = [li for li in range(len(samples)) if len(samples[li])]
    pts = np.concatenate([samples[li] for li in links])
    owner = np.concatenate([np.full(len(samples[li]), k) for k, li in enumerate(links)])
    starts = np.cumsum([0] + [len(samples[li]) for li in links[:-1]])
    rot_t = np.asarray(obj_rot, dtype=np.float64)
    finger = np.array([finger_of(hand["links"][li]["name"]) or "" for li in links])
    # every frame at once: world points (F, P, 3) of the links, in the object frame
    world = np.einsum("fpij,pj->fpi", lrot[:, links][:, owner], pts) + lpos[:, links][:, owner]
    local = (world - obj_pos) @ rot_t  # Rᵀ (x − p), row-wise
    d = piece_depths(local.reshape(-1, 3), planes, scale).reshape(len(frames), len(pts), -1)
    depth = np.maximum.reduceat(d, starts, axis=1)  # (F, links, K)
    hit = depth.max(axis=2) > 0  # (F, links)
    inside_before = bool(hit[frames < pre_frame].any())
    piece_of: dict[str, int] = {}
    for f in FINGERS:
        mine = hit & (finger == f)[None, :]
        if mine.any():
            fi = int(np.argmax(mine.any(axis=1)))  # the first frame one of its links is inside
            piece_of[f] = int(np.argmax(depth[fi, mine[fi]].max(axis=0)))
    fingers = {f: piece_of.get(f) for f in FINGERS}
    return {
        "fingers": fingers,
        "thumb": fingers["thumb"] is not None,
        "n_fingers": sum(v is not None for v in fingers.values()),
        "n_on_piece0": sum(v == 0 for v in fingers.values()),
        "inside_before": inside_before,
        "palm_normal_z": float(palm_normal_z(commands[last_frame, 3:6])),
    }


FAILURE_SUBSETS = (
    ("at_most_2_fingers", "≤ 2 fingers reach the object"),
    ("no_thumb", "thumb does not touch"),
    ("no_opposition", "≤ 2 fingers or no thumb"),
    ("no_finger_on_piece0", "no finger on the friction-20 piece"),
    ("all_5_on_piece0", "all 5 fingers on the friction-20 piece"),
    ("inside_before_closure", f"a link inside the object before frame {PRE_CLOSURE_FRAME}"),
    ("side_grasp", f"palm normal z ≥ {SIDE_GRASP_NZ}"),
    ("top_down", f"palm normal z < {TOP_DOWN_NZ}"),
)


def subset_masks(features: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """Boolean masks (E,) of the subsets of FAILURE_SUBSETS from per-episode ``commanded_contacts`` results."""
    f = list(features)
    n_f = np.array([x["n_fingers"] for x in f])
    thumb = np.array([x["thumb"] for x in f], dtype=bool)
    on0 = np.array([x["n_on_piece0"] for x in f])
    nz = np.array([x["palm_normal_z"] for x in f])
    return {
        "at_most_2_fingers": n_f <= 2,
        "no_thumb": ~thumb,
        "no_opposition": (n_f <= 2) | ~thumb,
        "no_finger_on_piece0": on0 == 0,
        "all_5_on_piece0": on0 == 5,
        "inside_before_closure": np.array([x["inside_before"] for x in f], dtype=bool),
        "side_grasp": nz >= SIDE_GRASP_NZ,
        "top_down": nz < TOP_DOWN_NZ,
    }
