"""dexwarp_rs.fidelity.grasp_stats: in-grasp statistics (isaac-physx.md §4) on Isaac's recorded states and on synthetic
states with known answers, the label metrics against scipy, the fixed object halves, and the commanded-geometry
contact model on hand-made scenes.

The reference-data test is skipped with its reason without ../shared/data and fails under
DEXWARP_REQUIRE_DATA=1 (``_support.skip_without_data``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from scipy.stats import mannwhitneyu, spearmanr

from _support import skip_without_data
from dexwarp_rs import _native
from dexwarp_rs.core import paths
from dexwarp_rs.fidelity import grasp_stats as gs

ISAAC_TARGET_DOF = np.array([0, 1, 2, 3, 4, 5, 14, 15, 6, 8, 12, 10])


def isaac_states_path():
    g3 = paths.graspm3_dir()
    path = None if g3 is None else g3 / "isaac_success_states.npz"
    if path is None or not path.is_file():
        skip_without_data("isaac_success_states.npz not found (set $DEXWARP_DATA or provide ../shared/data)")
    return path


def static_states(n: int = 1, frames: int = gs.FRAMES) -> dict[str, np.ndarray]:
    """A hand at rest at the root with its object 10 cm in front, zero finger gap, identity orientations."""
    q = np.zeros((n, frames, gs.NUM_DOFS))
    quat = np.zeros((n, frames, 4))
    quat[..., 3] = 1.0
    pos = np.zeros((n, frames, 3))
    pos[..., :] = (0.1, 0.0, 0.6)
    target = np.zeros((n, frames, gs.NUM_TARGETS))
    return {"dof_pos": q, "target": target, "obj_pos": pos, "obj_quat": quat, "target_dof": ISAAC_TARGET_DOF}


def set_hand(states: dict[str, np.ndarray], t: slice | int, pos: np.ndarray, rot: np.ndarray) -> None:
    """Put the hand base at world pose (pos, rot) in frames ``t`` (through the wrist DOFs)."""
    states["dof_pos"][:, t, 0:3] = np.asarray(pos) - np.asarray(gs.HAND_ROOT)
    states["dof_pos"][:, t, 3:6] = Rotation.from_matrix(rot).as_euler("XYZ")


def set_object(states: dict[str, np.ndarray], t: slice | int, pos: np.ndarray, rot: np.ndarray) -> None:
    states["obj_pos"][:, t] = pos
    states["obj_quat"][:, t] = Rotation.from_matrix(rot).as_quat()  # scipy: xyzw


# --- Isaac's recorded successes --------------------------------------------------------------------------------------
def test_reproduces_isaac_physx_section_4_figures():
    z = np.load(isaac_states_path())
    stats = gs.grasp_stats(dict(z))
    assert stats["episodes"] == 280 and stats["held"] == 246
    assert round(stats["rotation_34_40_deg"], 1) == 11.3
    assert round(stats["finger_gap_34_rad"], 3) == 0.055
    assert round(stats["finger_gap_34_pooled_rad"], 3) == 0.057
    assert round(stats["late_slip_share"], 2) == 0.21
    assert round(stats["in_contact_gap_34_rad"], 2) == 0.13
    assert [round(x, 2) for x in stats["in_contact_gap_34_rad_p10_p90"]] == [0.08, 0.23]
    assert [round(stats["finger_gap_held_rad"][str(f)], 3) for f in (35, 40, 50, 60, 69)] == [
        0.056,
        0.038,
        0.031,
        0.029,
        0.023,
    ]
    assert round(stats["rotation_34_69_deg"], 1) == 18.3
    assert round(stats["rel_z_34_40_mm"], 1) == -3.8
    assert round(stats["closing_rise_0_34_mm"], 1) == 1.7

    # The same figures by the isaac-physx.md §4 snippet, computed independently of the module.
    q, tg, p, qu = z["dof_pos"], z["target"], z["obj_pos"], z["obj_quat"]
    rel_z = p[..., 2] - (q[..., 2] + 0.6)
    held = rel_z[:, 69] - rel_z[:, 34] > -0.2
    rot = np.degrees(2 * np.arccos(np.clip(np.abs((qu[:, 34] * qu[:, 40]).sum(-1)), 0, 1)))
    gap = tg[:, :, 6:] - q[:, :, z["target_dof"][6:]]
    late = np.abs(rel_z[:, 69] - rel_z[:, 40]) >= 0.02
    assert stats["rotation_34_40_deg"] == pytest.approx(np.median(rot[held]), abs=0.01)
    assert stats["finger_gap_34_rad"] == pytest.approx(np.median(np.median(gap[:, 34], axis=1)), abs=1e-6)
    assert stats["late_slip_share"] == pytest.approx(late.mean())
    # The in-hand quantities by scipy's rotations: the object position in the hand base frame.
    hand_r = Rotation.from_euler("XYZ", q[..., 3:6].reshape(-1, 3).astype(float)).as_matrix().reshape(280, 70, 3, 3)
    p_h = np.einsum("ntji,ntj->nti", hand_r, p - (q[..., 0:3] + [0, 0, 0.6]))
    assert stats["slip_in_hand_34_40_mm"] == pytest.approx(
        1e3 * np.median(np.linalg.norm(p_h[:, 40] - p_h[:, 34], axis=-1)[held]), rel=1e-5
    )
    late_3d = np.linalg.norm(p_h[:, 69] - p_h[:, 40], axis=-1) >= 0.02
    assert stats["late_slip_share_3d"] == pytest.approx(late_3d.mean())
    # The closure (frames 20 → 34): Isaac moves the object a median 9.3 mm, 70% of its driven fingers are stopped
    # short at the grasp frame, and a tenth of the fingers that follow a moving target run ahead of it.
    assert round(stats["closure_shift_20_34_mm"], 1) == 9.3
    assert stats["closure_shift_20_34_mm"] == pytest.approx(
        1e3 * np.median(np.linalg.norm(p[:, 34] - p[:, 20], axis=-1)), rel=1e-9
    )
    assert round(stats["fingers_stopped_34_share"], 2) == 0.70
    assert stats["fingers_stopped_34_share"] == pytest.approx((gap[:, 34] > 0.01).mean())
    assert round(stats["closure_overshoot_share"], 2) == 0.10
    assert [round(x, 2) for x in stats["closure_lead_rad_p10_p90"]] == [-0.24, 0.05]
    # The wrist's yield (isaac-physx.md §4): at the grasp frame the squeeze turns the hand 0.036 rad off its target
    # and pushes it up 1.3 mm; during the lift the per-trajectory median is 0.012 rad.
    assert round(stats["wrist_rotation_error_34_rad"], 3) == 0.036
    assert [round(x, 3) for x in stats["wrist_rotation_error_34_rad_p10_p90"]] == [0.009, 0.125]
    assert round(stats["wrist_z_error_34_mm"], 1) == 1.3
    assert round(stats["wrist_rotation_error_lift_rad"], 3) == 0.012
    hand_target_r = Rotation.from_euler("XYZ", tg[:, 34, 3:6].astype(float)).as_matrix()
    off = Rotation.from_matrix(np.swapaxes(hand_r[:, 34], -1, -2) @ hand_target_r).magnitude()
    assert stats["wrist_rotation_error_34_rad"] == pytest.approx(np.median(off), rel=1e-5)
    assert stats["wrist_z_error_34_mm"] == pytest.approx(1e3 * np.median(q[:, 34, 2] - tg[:, 34, 2]), rel=1e-5)


# --- synthetic states with known answers -----------------------------------------------------------------------------
def test_known_rotation_about_an_axis_is_measured_in_degrees():
    s = static_states()
    r = Rotation.from_rotvec(np.radians(25.0) * np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5]))
    set_object(s, slice(gs.SETTLE_FRAME, None), (0.1, 0.0, 0.6), r.as_matrix())
    ep = gs.per_episode(s)
    assert ep["rotation_deg"][0] == pytest.approx(25.0, abs=1e-9)
    assert ep["rotation_in_hand_deg"][0] == pytest.approx(25.0, abs=1e-9)
    assert ep["slip_mm"][0] == pytest.approx(0.0, abs=1e-9)


def test_known_slip_in_a_rotated_hand_is_measured_in_the_hand_frame():
    s = static_states()
    hand_r = Rotation.from_euler("XYZ", [0.3, -1.1, 2.0]).as_matrix()
    hand_p = np.array([0.05, -0.02, 0.75])
    set_hand(s, slice(None), hand_p, hand_r)
    offset = np.array([0.0, 0.01, 0.08])  # object in the hand frame
    d = np.array([0.003, -0.004, 0.0])  # slip in the hand frame between 34 and 40: 5 mm
    set_object(s, slice(None), hand_p + hand_r @ offset, hand_r)
    set_object(s, slice(gs.SETTLE_FRAME, None), hand_p + hand_r @ (offset + d), hand_r)
    ep = gs.per_episode(s)
    assert ep["slip_mm"][0] == pytest.approx(5.0, abs=1e-9)
    assert ep["rotation_deg"][0] == pytest.approx(0.0, abs=1e-6)
    # rel_z is the world-z part of the same displacement
    assert ep["rel_z_slip_mm"][0] == pytest.approx(1e3 * (hand_r @ d)[2], abs=1e-9)


def test_object_moving_rigidly_with_a_turning_hand_has_no_in_hand_rotation_or_slip():
    s = static_states()
    offset = np.array([0.02, 0.0, 0.09])
    turn = Rotation.from_rotvec([0.0, 0.0, np.radians(40.0)]).as_matrix()
    lift = np.array([0.0, 0.0, 0.3])
    for t, (p, r) in enumerate(
        [(np.array([0.0, 0.0, 0.7]), np.eye(3))] * gs.SETTLE_FRAME
        + [(np.array([0.0, 0.0, 0.7]) + lift, turn)] * (gs.FRAMES - gs.SETTLE_FRAME)
    ):
        set_hand(s, t, p, r)
        set_object(s, t, p + r @ offset, r)
    ep = gs.per_episode(s)
    assert ep["rotation_deg"][0] == pytest.approx(40.0, abs=1e-6)  # the world-frame figure sees the hand's turn
    assert ep["rotation_in_hand_deg"][0] == pytest.approx(0.0, abs=1e-6)
    assert ep["slip_mm"][0] == pytest.approx(0.0, abs=1e-6)
    assert ep["late_slip_3d_m"][0] == pytest.approx(0.0, abs=1e-9)
    assert bool(ep["held"][0])


def test_late_slip_and_held_thresholds():
    s = static_states(3)
    s["obj_pos"][0, gs.END_FRAME :, 2] -= 0.019  # below the 2 cm late slip
    s["obj_pos"][1, gs.END_FRAME :, 2] -= 0.021  # late slip, still held
    s["obj_pos"][2, gs.END_FRAME :, 2] -= 0.25  # fell more than 20 cm behind the hand: not held
    ep = gs.per_episode(s)
    assert ep["held"].tolist() == [True, True, False]
    stats = gs.summarize(ep)
    assert stats["late_slip_share"] == pytest.approx(2 / 3)
    assert stats["late_slip_share_3d"] == pytest.approx(2 / 3)
    assert stats["held"] == 2


def test_finger_gap_median_and_in_contact_mean():
    s = static_states(2)
    gaps = np.array([[0.2, 0.1, 0.0, 0.005, 0.3, 0.02], [0.0] * 6])
    driven = ISAAC_TARGET_DOF[6:]
    s["target"][:, gs.GRASP_FRAME, 6:] = 0.5
    s["dof_pos"][:, gs.GRASP_FRAME, driven] = 0.5 - gaps
    ep = gs.per_episode(s)
    assert ep["gap_rad_34"] == pytest.approx([np.median(gaps[0]), 0.0])
    assert ep["gap_in_contact_rad"][0] == pytest.approx(np.mean([0.2, 0.1, 0.3, 0.02]))
    assert math.isnan(ep["gap_in_contact_rad"][1])  # no finger short of its target by > 0.01: left out
    stats = gs.summarize(ep)
    assert stats["in_contact_gap_34_rad"] == pytest.approx(np.mean([0.2, 0.1, 0.3, 0.02]))
    assert stats["finger_gap_34_pooled_rad"] == pytest.approx(np.median(gaps))


def test_closure_shift_stopped_fingers_and_lead_over_moving_targets():
    s = static_states(2)
    c, g = gs.CLOSURE_FRAME, gs.GRASP_FRAME
    s["obj_pos"][0, c + 1 :] += (0.003, 0.004, 0.0)  # moved 5 mm during the closure
    driven = ISAAC_TARGET_DOF[6:]
    ramp = np.clip(np.arange(gs.FRAMES) - c, 0, 10) * 0.1  # 0.1 rad per frame over frames c+1 .. c+10
    s["target"][:, :, 6:] = ramp[None, :, None]
    s["target"][:, :, 6 + 5] = 1.0 - ramp[None, :]  # the last finger opens
    s["dof_pos"][:, :, driven] = s["target"][:, :, 6:]
    s["dof_pos"][0, c + 2 : c + 4, driven[0]] += 0.08  # ahead of its closing target for two frames
    s["dof_pos"][0, c + 5, driven[1]] -= 0.2  # behind it once (a contact)
    s["dof_pos"][1, c + 3, driven[5]] -= 0.06  # ahead of its opening target once
    gaps_g = np.array([0.2, 0.0, 0.0, 0.0, 0.02, 0.0])
    s["dof_pos"][0, g, driven] = s["target"][0, g, 6:] - gaps_g  # at the grasp frame, two fingers stopped short
    ep = gs.per_episode(s)
    assert ep["closure_shift_mm"] == pytest.approx([5.0, 0.0])
    assert ep["fingers_stopped_34"] == pytest.approx([2 / 6, 0.0])
    lead = ep["closure_lead_rad"]
    assert lead.shape == (2, g - c, 6)
    moving = np.isfinite(lead)
    assert moving.sum() == 2 * 10 * 6  # frames c+1 .. c+10, every finger, both episodes; the rest NaN
    stats = gs.summarize(ep)
    assert stats["closure_shift_20_34_mm"] == pytest.approx(2.5)
    assert stats["fingers_stopped_34_share"] == pytest.approx(1 / 6)
    assert stats["closure_overshoot_share"] == pytest.approx(3 / 120)  # 0.08, 0.08 and the opening 0.06
    expected = np.zeros(120)
    expected[:4] = [0.08, 0.08, -0.2, 0.06]
    assert stats["closure_lead_rad_p10_p90"] == pytest.approx(list(np.percentile(expected, [10, 90])))


def test_wrist_yield_is_the_hand_base_off_its_target():
    s = static_states(2)
    g, st = gs.GRASP_FRAME, gs.SETTLE_FRAME
    s["target"][:, :, 3:6] = (0.2, -0.1, 0.3)  # a turned hand that follows its target everywhere ...
    s["dof_pos"][:, :, 3:6] = (0.2, -0.1, 0.3)
    off = Rotation.from_euler("XYZ", (0.2, -0.1, 0.3)) * Rotation.from_rotvec([0.0, 0.03, 0.04])
    s["dof_pos"][0, g, 3:6] = off.as_euler("XYZ")  # ... but at the grasp frame, 0.05 rad off it
    s["dof_pos"][0, g, 2] = 0.002  # and pushed up 2 mm
    s["target"][1, g, 2] = 0.001  # the other sits 1 mm below its target
    s["target"][:, st:, 5] += 2 * np.pi  # an Euler jump of the target is no error
    s["dof_pos"][1, st + 3 :, 3] += 0.01  # during the lift, 0.01 rad off in 27 of its 30 frames
    ep = gs.per_episode(s)
    assert ep["wrist_rotation_error_34_rad"] == pytest.approx([0.05, 0.0], abs=1e-9)
    assert ep["wrist_z_error_34_mm"] == pytest.approx([2.0, -1.0])
    assert ep["wrist_rotation_error_lift_rad"] == pytest.approx([0.0, 0.01], abs=1e-9)
    stats = gs.summarize(ep)
    assert stats["wrist_rotation_error_34_rad"] == pytest.approx(0.025)
    assert stats["wrist_z_error_34_mm"] == pytest.approx(0.5)


def test_object_in_hand_difference_is_measured_in_the_hand_frame():
    a = static_states(1)
    hand_r = Rotation.from_rotvec([0.0, 0.0, np.pi / 2]).as_matrix()
    set_hand(a, slice(None), [0.0, 0.0, 0.7], hand_r)
    b = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in a.items()}
    # b's object sits 3 mm further along the hand's x axis and turned 10° about the hand's z axis
    b["obj_pos"][0, gs.GRASP_FRAME] += hand_r @ [0.003, 0.0, 0.0]
    set_object(
        b,
        gs.GRASP_FRAME,
        b["obj_pos"][0, gs.GRASP_FRAME],
        hand_r @ Rotation.from_rotvec([0, 0, np.radians(10)]).as_matrix(),
    )
    set_object(a, gs.GRASP_FRAME, a["obj_pos"][0, gs.GRASP_FRAME], hand_r)
    d = gs.object_in_hand_difference(a, b)
    assert d["position_mm"] == pytest.approx([3.0])
    assert d["angle_deg"] == pytest.approx([10.0])
    with pytest.raises(ValueError, match="episodes"):
        gs.object_in_hand_difference(a, static_states(2))


def test_nan_episode_is_not_held_and_is_left_out_of_medians_and_shares():
    s = static_states(2)
    s["obj_pos"][1, 50:] = np.nan  # a diverged episode
    s["dof_pos"][1, 50:] = np.nan
    ep = gs.per_episode(s)
    assert ep["held"].tolist() == [True, False]
    stats = gs.summarize(ep)
    assert stats["late_slip_episodes"] == 1 and stats["late_slip_share"] == 0.0
    assert stats["finger_gap_held_rad"]["69"] == 0.0


def random_rotation(draw_vec) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(draw_vec)).as_matrix()


vec3 = st.tuples(*[st.floats(-2.0, 2.0, allow_nan=False)] * 3)


@settings(max_examples=40, deadline=None)
@given(hand_rv=vec3, obj_rv=vec3, slip=vec3, spin=vec3, g_rv=vec3, g_t=vec3)
def test_rotation_and_slip_are_invariant_to_a_common_rigid_transform(hand_rv, obj_rv, slip, spin, g_rv, g_t):
    s = static_states()
    hand_r0 = random_rotation(hand_rv)
    offset = np.array([0.03, -0.01, 0.09])
    for t in range(gs.FRAMES):
        hp = np.array([0.0, 0.1, 0.7 + 0.004 * t])
        hr = random_rotation(np.asarray(spin) * t / gs.FRAMES) @ hand_r0
        d = np.asarray(slip) * 0.01 * (t >= gs.SETTLE_FRAME) + np.asarray(slip)[::-1] * 0.01 * (t >= gs.END_FRAME)
        orot = random_rotation(np.asarray(obj_rv) * (t >= gs.SETTLE_FRAME))
        set_hand(s, t, hp, hr)
        set_object(s, t, hp + hr @ (offset + d), hr @ orot)
    g_r, g_p = random_rotation(g_rv), np.asarray(g_t) * 0.1
    moved = {k: v.copy() for k, v in s.items()}
    base_p, base_r = gs.hand_base_pose(s["dof_pos"])
    new_r = np.einsum("ij,ntjk->ntik", g_r, base_r)
    moved["dof_pos"][..., 0:3] = np.einsum("ij,ntj->nti", g_r, base_p) + g_p - np.asarray(gs.HAND_ROOT)
    moved["dof_pos"][..., 3:6] = Rotation.from_matrix(new_r.reshape(-1, 3, 3)).as_euler("XYZ").reshape(1, -1, 3)
    moved["obj_pos"] = np.einsum("ij,ntj->nti", g_r, s["obj_pos"]) + g_p
    obj_r = Rotation.from_quat(s["obj_quat"].reshape(-1, 4)).as_matrix()
    moved["obj_quat"] = Rotation.from_matrix(g_r @ obj_r).as_quat().reshape(1, -1, 4)
    a, b = gs.per_episode(s), gs.per_episode(moved)
    for key in ("rotation_deg", "rotation_in_hand_deg", "rotation_to_end_deg", "slip_mm", "late_slip_3d_m"):
        assert b[key][0] == pytest.approx(a[key][0], abs=1e-6), key
    # the in-hand slip is the slip that was put in
    assert a["slip_mm"][0] == pytest.approx(1e3 * np.linalg.norm(np.asarray(slip) * 0.01), abs=1e-6)


@settings(max_examples=30, deadline=None)
@given(angles=vec3)
def test_euler_matrix_is_intrinsic_xyz(angles):
    expected = Rotation.from_euler("XYZ", angles).as_matrix()
    assert np.allclose(gs.euler_xyz_to_matrix(np.asarray(angles)), expected, atol=1e-12)
    q = Rotation.from_euler("XYZ", angles).as_quat()
    assert np.allclose(gs.quat_xyzw_to_matrix(q), expected, atol=1e-12)
    # the same kernel as the native one, which differs only in rejecting NaN
    assert np.allclose(
        gs.euler_xyz_to_matrix(np.asarray([angles])), _native.euler_xyz_to_matrix(np.asarray([angles])), atol=1e-12
    )


def test_euler_matrix_passes_the_nan_rows_of_unreached_frames_through():
    a = np.array([[0.1, 0.2, 0.3], [np.nan, np.nan, np.nan]])
    r = gs.euler_xyz_to_matrix(a)
    assert np.all(np.isfinite(r[0])) and np.all(np.isnan(r[1]))


# --- bad input -------------------------------------------------------------------------------------------------------
def test_missing_or_misshapen_arrays_name_the_file_and_field(tmp_path):
    s = static_states(2)
    bad = tmp_path / "no_quat.npz"
    np.savez(
        bad, object=np.array(["a", "b"]), traj_index=np.array([0, 1]), **{k: v for k, v in s.items() if k != "obj_quat"}
    )
    with pytest.raises(ValueError, match=r"no_quat\.npz.*'obj_quat'"):
        gs.load_states(bad)
    s2 = dict(s, target=s["target"][:, :, :11])
    with pytest.raises(ValueError, match=r"'target' must have shape \(N, T, 12\)"):
        gs.per_episode(s2)
    with pytest.raises(ValueError, match="70 frames"):
        gs.per_episode({k: (v[:, :50] if v.ndim == 3 else v) for k, v in s.items()})
    with pytest.raises(ValueError, match="'target_dof'"):
        gs.per_episode(dict(s, target_dof=np.arange(11)))
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        gs.load_states(tmp_path / "missing.npz")


# --- label metrics ---------------------------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.booleans()), min_size=2, max_size=40))
def test_auc_equals_mann_whitney_u(pairs):
    score = np.array([p[0] for p in pairs], dtype=float)  # small integers: many ties
    y = np.array([p[1] for p in pairs])
    got = gs.auc(score, y)
    if y.all() or not y.any():
        assert got is None
        return
    u = mannwhitneyu(score[y], score[~y]).statistic
    assert got == pytest.approx(u / (y.sum() * (~y).sum()))


def test_auc_ranks_nan_scores_lowest():
    assert gs.auc(np.array([np.nan, 0.1, 0.3]), np.array([False, False, True])) == 1.0
    assert gs.auc(np.array([np.nan, 0.1, 0.3]), np.array([True, False, False])) == 0.0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 6)), min_size=3, max_size=30))
def test_spearman_matches_scipy(pairs):
    a = np.array([p[0] for p in pairs], dtype=float)
    b = np.array([p[1] for p in pairs], dtype=float)
    got = gs.spearman(a, b)
    if a.std() == 0 or b.std() == 0:
        assert got is None
    else:
        assert got == pytest.approx(spearmanr(a, b).statistic, abs=1e-12)


def test_label_metrics():
    ours = np.array([1, 1, 0, 1, 0, 0, 1], dtype=bool)
    isaac = np.array([1, 1, 1, 0, 0, 0, 0], dtype=bool)
    m = gs.label_metrics(ours, isaac)
    assert m["success_recall"] == pytest.approx(2 / 3)
    assert m["failure_recall"] == pytest.approx(2 / 4)
    assert m["balanced_accuracy"] == pytest.approx((2 / 3 + 2 / 4) / 2)
    assert m["agreement"] == pytest.approx(4 / 7)


def test_ensemble_metrics_on_a_hand_counted_example():
    isaac = np.array([1, 1, 0, 0, 1, 0], dtype=bool)
    runs = np.array(
        [
            [1, 1, 0, 1, 0, 0],
            [1, 0, 0, 1, 0, 0],
            [1, 1, 0, 0, 0, 1],
        ],
        dtype=bool,
    )
    m = gs.ensemble_metrics(runs, isaac)
    # pairs (0,1): 5/6, (0,2): 4/6, (1,2): 3/6
    assert m["self_agreement"]["mean"] == pytest.approx((5 + 4 + 3) / 18)
    assert m["self_agreement"]["min"] == pytest.approx(3 / 6)
    # unanimous: replays 0 (all succeed), 2 and 4 (all fail)
    assert m["unanimous_share"] == pytest.approx(3 / 6)
    assert m["isaac_success_rate"] == {"all_succeed": 1.0, "all_fail": 0.5, "split": pytest.approx(1 / 3)}
    # majority (> half of 3): replays 0, 1, 3 succeed
    assert m["majority"] == gs.label_metrics(np.array([1, 1, 0, 1, 0, 0], dtype=bool), isaac)
    # votes 1, 2/3, 0 (Isaac successes) against 0, 2/3, 1/3 (failures): 3 + 2.5 + 0.5 of 9 pairs, ties ½
    assert m["vote_auc"] == pytest.approx(6 / 9)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=2, max_size=40), st.integers(2, 5))
def test_identical_runs_are_unanimous_and_vote_as_one(pairs, k):
    ours, isaac = (np.array(v, dtype=bool) for v in zip(*pairs))
    m = gs.ensemble_metrics(np.tile(ours, (k, 1)), isaac)
    assert m["self_agreement"] == {"mean": 1.0, "min": 1.0}
    assert m["unanimous_share"] == 1.0
    assert m["isaac_success_rate"]["split"] is None
    assert m["majority"] == gs.label_metrics(ours, isaac)
    assert m["vote_auc"] == gs.auc(ours.astype(float), isaac)


def test_ensemble_metrics_rejects_a_single_run_or_mismatched_shapes():
    with pytest.raises(ValueError, match="K >= 2"):
        gs.ensemble_metrics(np.ones((1, 3), dtype=bool), np.ones(3, dtype=bool))
    with pytest.raises(ValueError, match="for 4 labels"):
        gs.ensemble_metrics(np.ones((2, 3), dtype=bool), np.ones(4, dtype=bool))


# --- object halves ---------------------------------------------------------------------------------------------------
def test_object_half_is_a_fixed_seeded_split():
    names = [f"obj{i:02d}" for i in range(60)]
    a, b = gs.object_half(names)
    assert len(a) == len(b) == 30 and not set(a) & set(b) and set(a) | set(b) == set(names)
    assert gs.object_half(list(reversed(names))) == (a, b)  # input order does not matter
    perm = np.random.default_rng(0).permutation(60)
    assert a == sorted(sorted(names)[i] for i in perm[:30])
    assert gs.object_half(names, seed=1) != (a, b)


# --- commanded geometry ----------------------------------------------------------------------------------------------
def test_palm_normal_z():
    assert gs.palm_normal_z(np.zeros(3)) == pytest.approx(0.0)  # palm faces +x: a side grasp
    assert gs.palm_normal_z(np.array([0.0, math.pi / 2, 0.0])) == pytest.approx(-1.0)  # +x turned to −z: top-down
    assert gs.palm_normal_z(np.array([0.0, -math.pi / 2, 0.0])) == pytest.approx(1.0)
    # a yaw about the hand's own z (after the pitch) tips the palm normal by that angle
    assert gs.palm_normal_z(np.array([0.0, -math.pi / 2, 0.3])) == pytest.approx(math.cos(0.3))


TOY_HAND = {
    "root_pos": [0.0, 0.0, 0.6],
    "links": [
        {"name": "root", "colliders": []},
        {"name": "palm", "colliders": []},
        {
            "name": "thumb_tip",
            "colliders": [
                {
                    "type": "hull",
                    "pos": [0, 0, 0],
                    "quat_xyzw": [0, 0, 0, 1],
                    "points": [[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]],
                }
            ],
        },
        {
            "name": "index_tip",
            "colliders": [
                {"type": "box", "pos": [0, 0, 0.05], "quat_xyzw": [0, 0, 0, 1], "half_extents": [0.005, 0.005, 0.005]}
            ],
        },
    ],
    "joints": [
        {
            "name": "x",
            "kind": "prismatic",
            "parent": 0,
            "child": 1,
            "pos": [0, 0, 0],
            "quat_xyzw": [0, 0, 0, 1],
            "axis": [1, 0, 0],
            "lower": -5,
            "upper": 5,
            "command": {"action": 0},
        },
        {
            "name": "thumb",
            "kind": "revolute",
            "parent": 1,
            "child": 2,
            "pos": [0, 0.1, 0],
            "quat_xyzw": [0, 0, 0, 1],
            "axis": [0, 0, 1],
            "lower": 0,
            "upper": 1,
            "command": {"action": 6},
        },
        {
            "name": "index",
            "kind": "revolute",
            "parent": 1,
            "child": 3,
            "pos": [0, -0.1, 0],
            "quat_xyzw": [0, 0, 0, 1],
            "axis": [1, 0, 0],
            "lower": 0,
            "upper": 2,
            "command": {"coupled": 1, "ratio": 2.0},
        },
    ],
}


def test_hand_fk_places_links_by_origin_and_motion():
    q = np.array([0.2, 0.5, 1.0])
    pos, rot = gs.hand_fk(TOY_HAND, q)
    assert np.allclose(pos[1], [0.2, 0.0, 0.6])
    assert np.allclose(pos[2], [0.2, 0.1, 0.6]) and np.allclose(rot[2], Rotation.from_rotvec([0, 0, 0.5]).as_matrix())
    assert np.allclose(rot[3], Rotation.from_rotvec([1.0, 0, 0]).as_matrix())
    # the coupled joint follows ratio × its driver and is clamped to its limits
    qc = gs.command_joint_positions(TOY_HAND, np.array([0.1, 0, 0, 0, 0, 0, 0.8, 0, 0, 0, 0, 0]), 0.0)
    assert np.allclose(qc, [0.1, 0.8, 1.6])
    qc = gs.command_joint_positions(TOY_HAND, np.array([0.1, 0, 0, 0, 0, 0, 1.5, 0, 0, 0, 0, 0]), 0.0)
    assert np.allclose(qc, [0.1, 1.0, 2.0])


def cube(half: float) -> np.ndarray:
    return np.array([[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)])


def toy_commands(x: float) -> np.ndarray:
    c = np.zeros((40, 12))
    c[:, 0] = x
    return c


def test_commanded_contacts_find_the_pieces_the_links_enter():
    # piece 0: a cube around the thumb tip at (0, 0.1, 0.6); piece 1: a cube around the index box at (0, −0.1, 0.65)
    pieces = [cube(0.02) + [0, 0.1, 0], cube(0.02) + [0, -0.1, 0.05]]
    planes = gs.piece_planes(pieces)
    at = np.array([0.0, 0.0, 0.6])
    c = gs.commanded_contacts(TOY_HAND, toy_commands(0.0), 0.0, planes, 1.0, at, np.eye(3))
    assert c["fingers"]["thumb"] == 0 and c["fingers"]["index"] == 1
    assert c["n_fingers"] == 2 and c["n_on_piece0"] == 1 and c["thumb"] and c["inside_before"]
    # the same scene scaled ×2 about the object origin: the thumb piece moves to y = 0.2, out of reach
    c = gs.commanded_contacts(TOY_HAND, toy_commands(0.0), 0.0, planes, 2.0, at, np.eye(3))
    assert c["fingers"]["thumb"] is None
    # the hand commanded 1 m away touches nothing
    c = gs.commanded_contacts(TOY_HAND, toy_commands(1.0), 0.0, planes, 1.0, at, np.eye(3))
    assert c["n_fingers"] == 0 and not c["thumb"] and not c["inside_before"]
    # the object turned half a turn about z swaps the pieces
    c = gs.commanded_contacts(
        TOY_HAND, toy_commands(0.0), 0.0, planes, 1.0, at, Rotation.from_rotvec([0, 0, math.pi]).as_matrix()
    )
    assert c["fingers"]["thumb"] is None and c["fingers"]["index"] is None  # the cubes now sit at the wrong z/y
    masks = gs.subset_masks([c, gs.commanded_contacts(TOY_HAND, toy_commands(0.0), 0.0, planes, 1.0, at, np.eye(3))])
    assert masks["at_most_2_fingers"].tolist() == [True, True]
    assert masks["no_thumb"].tolist() == [True, False]
    assert masks["no_finger_on_piece0"].tolist() == [True, False]
    assert masks["side_grasp"].tolist() == [True, True]  # zero wrist angles: the palm faces +x


def test_contacts_only_count_up_to_the_grasp_frame():
    pieces = [cube(0.02) + [0.5, 0.1, 0]]
    c_ = toy_commands(0.0)
    c_[gs.GRASP_FRAME_COMMANDED + 1 :, 0] = 0.5  # reaches the piece only after the grasp frame
    c = gs.commanded_contacts(TOY_HAND, c_, 0.0, gs.piece_planes(pieces), 1.0, np.array([0, 0, 0.6]), np.eye(3))
    assert c["n_fingers"] == 0
    c_[gs.PRE_CLOSURE_FRAME :, 0] = 0.5  # from frame 25 on: touching, but not before the closure
    c = gs.commanded_contacts(TOY_HAND, c_, 0.0, gs.piece_planes(pieces), 1.0, np.array([0, 0, 0.6]), np.eye(3))
    assert c["thumb"] and not c["inside_before"]
