"""Demo files, scripted candidates, the shipped demo's verification, and the replay report's confusion matrix."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexwarp_rs.core import engine, paths
from dexwarp_rs.data import demo, objects, pick_demo, scripted, shapes
from dexwarp_rs.fidelity import replay


def small_demo(**kw) -> demo.Demo:
    base = dict(
        actions=np.arange(24.0).reshape(2, 12),
        reset_command=np.zeros(12),
        object_pos=[0, 0, 0.65],
        lift_onset=2,
        wrist_offset=[0, 0, 0.6025],
    )
    base.update(kw)
    return demo.Demo(**base)


def test_demo_file_round_trip_keeps_numbers_and_identity(tmp_path):
    d = small_demo(object="x", verification={"success": True})
    back = demo.Demo.load(d.save(tmp_path / "d.json"))
    np.testing.assert_array_equal(back.actions, d.actions)
    assert back.lift_onset == 2 and back.object == "x" and back.verification == {"success": True}
    assert back.identity() == d.identity()
    assert small_demo(lift_onset=2, actions=d.actions + 1e-9).identity() != d.identity()


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(actions=np.zeros((2, 11))), "actions"),
        (dict(object_pos=[0, np.nan, 0]), "object_pos"),
        (dict(lift_onset=3), "lift_onset"),
        (dict(lift_onset=1), "lift_onset"),
    ],
)
def test_bad_demo_fields_are_named(kw, field):
    with pytest.raises(ValueError, match=field):
        small_demo(**kw)


def test_malformed_demo_files_name_the_file(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json"):
        demo.Demo.load(p)
    raw = small_demo().to_json()
    del raw["lift_onset"]
    p.write_text(json.dumps(raw))
    with pytest.raises(ValueError, match="lift_onset"):
        demo.Demo.load(p)
    raw = small_demo().to_json() | {"surprise": 1}
    p.write_text(json.dumps(raw))
    with pytest.raises(ValueError, match="surprise"):
        demo.Demo.load(p)


def test_lift_onset_is_the_first_frame_risen_more_than_2cm():
    z = np.array([0.70, 0.70, 0.715, 0.7201, 0.80])
    assert demo.lift_onset(z, 0.70) == 3
    assert demo.lift_onset(np.full(5, 0.70), 0.70) is None


def test_scripted_candidate_has_graspm3_timing():
    objs = objects.builtin(["bottle_small"])
    eps = shapes.load_builtin_episodes("bottle_small")
    k = next(i for i in range(len(eps)) if scripted.is_upright(eps.obj_rotmat[i]))
    params = scripted.DEFAULT_GRID[0]
    seq = scripted.candidate(
        eps.reset_command[k], objs.surface_points[0], float(eps.obj_scale[k]), eps.obj_rotmat[k], params
    )
    assert seq.shape == (scripted.FRAMES, 12)
    np.testing.assert_array_equal(seq[0], eps.reset_command[k])
    lift = np.diff(seq[scripted.LIFT_START - 1 :, 2])
    np.testing.assert_allclose(lift, scripted.LIFT_PER_FRAME, atol=1e-12)
    assert np.all(np.abs(np.diff(seq[: scripted.LIFT_START, 2])) < 0.02)  # no jump before the lift
    assert np.max(np.abs(np.diff(seq[:, 3:6], axis=0))) < np.pi / 2  # Euler targets continuous
    closed = seq[scripted.CLOSED_FRAME, 6:12]
    np.testing.assert_allclose(seq[-1, 6:12], closed)
    assert np.all(closed >= seq[scripted.CONTACT_FRAME, 6:12] - 1e-12)
    # Side grasp at the grasp frame: palm normal (+x of the base link) and fingers (+z) horizontal, thumb axis
    # (y) vertical, and the object's vertical axis in front of the palm, in the fingers' plane.
    r = engine_rotation(seq[scripted.CONTACT_FRAME, 3:6])
    assert abs(r[2, 0]) < 1e-9 and abs(r[2, 2]) < 1e-9 and abs(abs(r[2, 1]) - 1) < 1e-9
    base = seq[scripted.CONTACT_FRAME, :3] + scripted.WRIST_OFFSET - [0, 0, scripted.TABLE_TOP_Z]
    in_hand = r.T @ (np.array([0.0, 0.0, base[2]]) - base)  # the axis point at the palm's height
    assert in_hand[0] > 0 and abs(in_hand[1]) < 1e-9


def engine_rotation(angles):
    import dexwarp_rs

    return dexwarp_rs.euler_xyz_to_matrix(np.asarray(angles))


def test_shipped_demo_lifts_and_holds_its_object_on_the_builtin_hand():
    d = demo.load()
    eng, label = engine.make_engine(str(shapes_hand()), {"profile": d.profile or "physical"})
    objs = objects.builtin([d.object])
    ids = dict(zip(objs.names, objs.register(eng)))
    cand = demo.Candidate(d.object, np.vstack([d.reset_command, d.actions]), d.scale, d.rotation, d.source)
    (out,) = demo.verify(eng, ids, [cand], 0.02, 20.0, progress=False)
    assert out["success"] and out["held"], out
    assert out["lift_onset"] == d.lift_onset
    np.testing.assert_allclose(out["settled_pos"], d.object_pos, atol=1e-9)


def test_contact_trace_is_zero_before_the_grasp_and_carries_the_object_while_held():
    d = demo.load()
    eng, _ = engine.make_engine(str(shapes_hand()), {"profile": d.profile or "physical"})
    objs = objects.builtin([d.object])
    (oid,) = objs.register(eng)
    seq = np.vstack([d.reset_command, d.actions])[None]
    b = engine.Batch.replay([oid], seq, [d.scale], d.rotation[None], 0.02, 20.0)
    res = eng.rollout(b.as_dict(), record=np.array([True]))
    assert res["held"][0]
    force, depth = res["trace_contact"][0, :, 0], res["trace_contact"][0, :, 1]
    assert np.all(np.isfinite(force)) and np.all(force >= 0) and np.all(depth >= 0)
    # the hand starts away from the object (the demo's reset pose)
    assert force[0] == 0 and depth[0] == 0
    # held in the air, the contacts alone carry the weight: |Σf| = m·g and every contact force lies in its
    # friction cone, |f| ≤ sqrt(1 + μ²)·f_n, so Σ f_n ≥ m·g / sqrt(1 + μ²)
    held = slice(len(force) - 5, len(force))
    assert np.all(force[held] >= 0.02 * 9.81 / np.sqrt(1 + 20.0**2)), force[held]


def shapes_hand():
    return paths.builtin_hand_urdf()


def test_confusion_counts_only_labelled_episodes():
    ours = np.array([True, True, False, False, True])
    labels = ["success", "failure", "success", "failure", "unknown"]
    c = replay.confusion(ours, labels)
    assert (
        c["both_success"],
        c["dexwarp_success_isaac_failure"],
        c["dexwarp_failure_isaac_success"],
        c["both_failure"],
        c["labelled"],
    ) == (1, 1, 1, 1, 4)
    assert c["agreement"] == 0.5 and c["isaac_successes_reproduced"] == 0.5


def test_replay_batch_splits_reset_and_plan():
    seqs = np.arange(2 * 5 * 12, dtype=np.float64).reshape(2, 5, 12)
    b = engine.Batch.replay([0, 1], seqs, [0.1, 0.2], np.stack([np.eye(3)] * 2), 0.02, 20.0)
    np.testing.assert_array_equal(b.reset_command, seqs[:, 0])
    np.testing.assert_array_equal(b.plans, seqs[:, 1:])
    assert b.lengths.tolist() == [4, 4] and b.mass.tolist() == [0.02, 0.02]
    with pytest.raises(ValueError, match="seqs"):
        engine.Batch.replay([0], seqs[:1, :1], [0.1], np.eye(3)[None], 0.02, 20.0)


def test_pick_keeps_the_best_ranked_verified_candidate():
    d = demo.load()
    eng, label = engine.make_engine(str(shapes_hand()), {"profile": d.profile or "physical"})
    objs = objects.builtin([d.object])
    ids = dict(zip(objs.names, objs.register(eng)))
    good = demo.Candidate(d.object, np.vstack([d.reset_command, d.actions]), d.scale, d.rotation, "good")
    still = np.vstack([d.reset_command] * (len(d.actions) + 1))  # never moves: cannot verify
    cands = [
        good,
        demo.Candidate(d.object, still, d.scale, d.rotation, "still"),
        demo.Candidate(d.object, good.seq, d.scale, d.rotation, "good again"),
    ]
    ranks = {"good": 0.1, "good again": 0.7}
    kept, outcomes = demo.pick(
        eng, ids, cands, label, "physical", 0.02, 20.0, progress=False, rank=lambda dm: ranks[dm.source]
    )
    assert kept.source == "good again" and kept.verification["rank"] == 0.7
    assert "rank" not in outcomes[1] and outcomes[0]["rank"] == 0.1  # only verified candidates are ranked
    plain, _ = demo.pick(eng, ids, cands, label, "physical", 0.02, 20.0, progress=False)
    assert plain.source == "good" and "rank" not in plain.verification  # ties on lift: the first


def test_shipped_demo_records_its_transfer_rank():
    d = demo.load()
    if "rank" not in d.verification:
        pytest.fail("the shipped demo was not picked with --rank-by transfer")
    eng, _ = engine.make_engine(str(shapes_hand()), {"profile": d.profile or "physical"})
    rank = pick_demo.transfer_rank(eng, None, None, None, 2, 0.02, 20.0)
    assert rank(d) == pytest.approx(d.verification["rank"], abs=1e-12)


def test_trace_fidelity_against_isaac_height_traces():
    from types import SimpleNamespace

    frames = 70
    isaac = np.full(frames, 0.65)
    isaac[35:] += 0.3 * np.linspace(0, 1, frames - 35)  # Isaac lifts from frame 35
    ours_ok = isaac + 0.001  # 1 mm off all along: reproduced
    ours_miss = np.full(frames, 0.65)  # never lifts: parts at the first frame 1 cm above 0.65
    first_off = int(np.argmax(np.abs(ours_miss - isaac) > replay.DIVERGENCE_M))
    rs = replay.ReplaySet(["a", "a", "b"], np.array([0, 1, 0]), None)
    pose = np.zeros((3, frames, 7))
    pose[0, :, 2], pose[1, :, 2], pose[2, :, 2] = ours_ok, ours_miss, ours_ok
    res = {
        "trace_index": np.array([0, 1, 2]),
        "trace_obj_pose": pose,
        "success": np.array([True, False, True]),
        "settled_pos": np.array([[0, 0, 0.6505], [0, 0, 0.65], [0, 0, 0.65]]),
    }
    traces = {
        ("a", 0): SimpleNamespace(object_z=isaac, settled_z=0.65),
        ("a", 1): SimpleNamespace(object_z=isaac, settled_z=0.65),
    }  # ("b", 0) has no Isaac trace
    t = replay.trace_fidelity(rs, res, traces)
    assert t["episodes"] == 2 and t["reproduced"] == 0.5
    assert t["height_rms_m"]["median_on_reproduced"] == pytest.approx(0.001)
    assert t["height_rms_m"]["share_within_2cm_on_reproduced"] == 1.0
    assert t["isaac_drops_after_lift"] == {"reproduced": 0, "reproduced_off_2cm": 0, "reproduced_off_2cm_all": 0}
    assert t["settled_abs_err_m"]["share_within_2mm"] == 1.0
    assert t["first_frame_off_by_1cm"]["reproduced"] == {"quartiles": [70.0, 70.0, 70.0], "episodes": 1}
    assert t["first_frame_off_by_1cm"]["missed"]["quartiles"] == [float(first_off)] * 3 and 35 < first_off < 40
    assert t["height_rms_m"]["diverged"] == 0
    # a diverged episode (NaN from frame 20 on) parts from Isaac there and stays out of the RMS statistics
    pose[1, 20:, 2] = np.nan
    t = replay.trace_fidelity(rs, res, traces)
    assert t["first_frame_off_by_1cm"]["missed"]["quartiles"] == [20.0] * 3
    assert t["height_rms_m"]["diverged"] == 1 and t["height_rms_m"]["median"] == pytest.approx(0.001)


def test_trace_fidelity_separates_objects_isaac_drops_after_lifting():
    from types import SimpleNamespace

    frames = 70
    lift = np.full(frames, 0.65)
    lift[35:] += 0.3 * np.linspace(0, 1, frames - 35)
    dropped = lift.copy()
    dropped[60:] = 0.65  # Isaac lifts 0.22 m (success latched), then drops it at frame 60
    lagging = lift.copy()
    lagging[35:] -= 0.1 * np.linspace(0, 1, frames - 35)  # Isaac's object slides 10 cm down in the hand
    rs = replay.ReplaySet(["a", "a", "a"], np.array([0, 1, 2]), None)
    pose = np.zeros((3, frames, 7))
    pose[:, :, 2] = lift  # dexwarp lifts all three the whole way
    res = {
        "trace_index": np.array([0, 1, 2]),
        "trace_obj_pose": pose,
        "success": np.array([True, True, True]),
        "settled_pos": np.tile([0.0, 0.0, 0.65], (3, 1)),
    }
    traces = {
        ("a", 0): SimpleNamespace(object_z=lift, settled_z=0.65),
        ("a", 1): SimpleNamespace(object_z=dropped, settled_z=0.65),
        ("a", 2): SimpleNamespace(object_z=lagging, settled_z=0.65),
    }
    t = replay.trace_fidelity(rs, res, traces)
    rms = [np.sqrt(np.mean((lift - z) ** 2)) for z in (lift, dropped, lagging)]
    assert rms[0] == 0 and rms[1] > 0.02 and rms[2] > 0.02
    assert t["height_rms_m"]["share_within_2cm_on_reproduced"] == pytest.approx(1 / 3)
    # up to Isaac's peak the dropped one matches exactly; the lagging one is off before its peak too
    assert t["height_rms_m"]["share_within_2cm_to_isaac_peak_on_reproduced"] == pytest.approx(2 / 3)
    assert t["isaac_drops_after_lift"] == {"reproduced": 1, "reproduced_off_2cm": 1, "reproduced_off_2cm_all": 2}


def test_hold_metrics_on_synthetic_traces():
    # one driven finger joint (joint 1, action 6), one coupled joint and one wrist joint that must be ignored
    joints = [
        {"kind": "prismatic", "command": {"action": 0}},
        {"kind": "revolute", "command": {"action": 6}},
        {"kind": "revolute", "command": {"coupled_to": 1, "ratio": 1.2}},
    ]
    frames = 70
    plans = np.zeros((3, frames - 1, 12))
    plans[:, :, 6] = 1.0  # finger target 1 rad all along
    q = np.zeros((3, frames, 3))
    q[:, :, 1] = 0.9  # 0.1 rad short
    q[:, :, 0] = 5.0  # the wrist is not a finger
    contact = np.zeros((3, frames, 2))
    contact[:, replay.HOLD_FRAMES, 0] = np.arange(20)  # median of 0..19 = 9.5
    contact[:, replay.HOLD_FRAMES, 1] = 0.002
    lengths = np.array([frames - 1, frames - 1, 30])  # episode 2 ends before the hold frames
    q[1, 40, 1] = np.nan  # episode 1 diverged inside them
    m = replay.hold_metrics(joints, plans, lengths, q, contact)
    assert m["finger_gap_rad"][0] == pytest.approx(0.1) and np.isnan(m["finger_gap_rad"][1:]).all()
    assert m["hold_force_N"][0] == m["hold_force_N"][1] == 9.5 and np.isnan(m["hold_force_N"][2])
    assert m["hold_depth_m"][0] == 0.002
    ok = np.array([True, True, False])
    assert replay.median_where(m["finger_gap_rad"], ok) == pytest.approx(0.1)
    assert np.isnan(replay.median_where(m["hold_force_N"], np.zeros(3, dtype=bool)))
