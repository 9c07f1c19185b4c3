"""``warp_plan`` / ``warp_plans`` against an independent NumPy + scipy implementation of method.md §2–3.

The reference below is written from the spec, not from the Rust code: scipy for every rotation, a brute
force search for the nearest Euler triple, scipy rotation vectors for the SLERP.
"""

from __future__ import annotations

import glob
import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

import dexwarp_rs as dw
from _support import need_data

# The constants of method.md §2–3 and o6-hand.md, restated here on purpose (the test must not read them
# from the code under test).
POSITION_SCALE, ROTATION_SCALE, FINGER_SCALE = 0.05, 1.57, 1.0
FINGER_LOWER = np.zeros(6)
FINGER_UPPER = np.array([1.36, 0.58, 1.60, 1.60, 1.60, 1.60])
STILL = 1e-6
REACH_M, REACH_RAD, SETTLE = 0.01, 0.1, 10
WRIST_OFFSET = np.array([0.0, 0.0, 0.6025])
LIFT_ONSET = 34  # GraspM3: the lift starts after frame 34 (task-spec §7.2)

TRAJECTORIES = "graspm3/trajectories"  # inside the reference-data folder
ACTIONS = arrays(np.float64, (12,), elements=st.floats(-1.0, 1.0))


# --------------------------------------------------------------------------------------------- reference
def nearest_triple(rot, previous):
    """The Euler triple of `rot` nearest `previous` (Euclidean), by brute force over both families."""
    a, b, c = Rotation.from_matrix(rot).as_euler("XYZ")
    best, best_d = None, np.inf
    for fam in (np.array([a, b, c]), np.array([a + np.pi, np.pi - b, c + np.pi])):
        k0 = np.round((previous - fam) / (2 * np.pi))
        for dk in itertools.product((-1, 0, 1), repeat=3):
            cand = fam + 2 * np.pi * (k0 + np.array(dk))
            d = np.linalg.norm(cand - previous)
            if d < best_d - 1e-12:
                best, best_d = cand, d
    return best


def reference_track(demo, o0, t_l, c, action, o):
    """method.md §2: positions x′ (T,3), rotations R̂ (T,3,3), fingers q′ (T,6)."""
    demo = np.asarray(demo, np.float64)
    T = len(demo)
    dp = POSITION_SCALE * action[:3]
    r_delta = Rotation.from_euler("XYZ", ROTATION_SCALE * action[3:6]).as_matrix()
    dq = FINGER_SCALE * action[6:]
    p_rel = demo[:, :3] + c - o0
    p_hat = np.empty((T, 3))
    p_hat[: t_l - 1] = p_rel[: t_l - 1] @ r_delta.T + dp
    p_hat[t_l - 1 :] = p_hat[t_l - 2] + (p_rel[t_l - 1 :] - p_rel[t_l - 2])
    positions = p_hat + o - c
    rotations = r_delta @ Rotation.from_euler("XYZ", demo[:, 3:6]).as_matrix()

    q = demo[:, 6:]
    t_g = t_l - 1
    q1, qg = q[0], q[t_g - 1]
    q_star = np.clip(qg + dq, FINGER_LOWER, FINGER_UPPER)
    moving = np.abs(qg - q1) >= STILL
    fingers = np.empty((T, 6))
    lam = (q_star - q1)[moving] / (qg - q1)[moving]
    fingers[:, moving] = q1[moving] + lam * (q[:, moving] - q1[moving])
    if moving.any():
        profile = np.clip(((q[:, moving] - q1[moving]) / (qg - q1)[moving]).mean(axis=1), 0.0, 1.0)
    else:
        profile = np.arange(T) / (t_g - 1)
    fingers[:, ~moving] = q1[~moving] + profile[:, None] * (q_star - q1)[~moving]
    fingers[t_g - 1 :] = q_star
    return positions, rotations, fingers


def reference_plan(demo, o0, t_l, c, action, o, reset):
    """method.md §3: reach (frames k/n, k = 1..n) ‖ track ‖ settle, one continuous Euler chain."""
    positions, rotations, fingers = reference_track(demo, o0, t_l, c, action, o)
    x0 = reset[:3]
    r0 = Rotation.from_euler("XYZ", reset[3:6])
    rel = r0.inv() * Rotation.from_matrix(rotations[0])
    angle = rel.magnitude()
    n = max(int(np.ceil(np.linalg.norm(positions[0] - x0) / REACH_M - 1e-9)), int(np.ceil(angle / REACH_RAD - 1e-9)), 0)
    s = np.arange(1, n + 1) / max(n, 1)
    reach_pos = x0 + s[:, None] * (positions[0] - x0)
    reach_rot = np.zeros((0, 3, 3))
    if n:
        reach_rot = (r0 * Rotation.from_rotvec(s[:, None] * rel.as_rotvec())).as_matrix()
    all_pos = np.concatenate([reach_pos, positions])
    all_rot = np.concatenate([reach_rot, rotations])
    all_fingers = np.concatenate([np.repeat(fingers[:1], n, axis=0), fingers])
    prev = reset[3:6]
    angles = []
    for r in all_rot:
        prev = nearest_triple(r, prev)
        angles.append(prev)
    plan = np.concatenate([all_pos, np.array(angles), all_fingers], axis=1)
    return np.concatenate([plan, np.repeat(plan[-1:], SETTLE, axis=0)]), n


def assert_plans_agree(got, want, tol=1e-9):
    assert got.shape == want.shape
    np.testing.assert_allclose(got[:, :3], want[:, :3], rtol=0, atol=tol)
    np.testing.assert_allclose(got[:, 6:], want[:, 6:], rtol=0, atol=tol)
    # Euler triples: equal where well conditioned; the same rotation everywhere.
    regular = np.abs(np.cos(want[:, 4])) > 1e-4
    np.testing.assert_allclose(got[regular, 3:6], want[regular, 3:6], rtol=0, atol=tol)
    np.testing.assert_allclose(
        Rotation.from_euler("XYZ", got[:, 3:6]).as_matrix(),
        Rotation.from_euler("XYZ", want[:, 3:6]).as_matrix(),
        atol=tol,
    )


# ------------------------------------------------------------------------------------------------ demos
def synthetic_demo():
    """A GraspM3-shaped demo for the tests that need no data: approach, closure over frames 25–31 with the
    ring finger still, a 35-frame lift; the reset pose 20 cm back."""
    t = np.arange(1, 70)
    approach = (np.minimum(t, 33) - 1) / 32
    s = np.clip((t - 25) / 6, 0, 1)
    s = s * s * (3 - 2 * s)
    d = np.zeros((69, 12))
    d[:, 0] = 0.15 * (1 - approach)
    d[:, 1] = 0.12 * (1 - approach) - 0.05
    d[:, 2] = 0.10 * (1 - approach) + 0.06 + np.maximum(t - 34, 0) * 0.0084
    d[:, 3] = 3.0 + 0.2 * approach
    d[:, 4] = -0.4 + 0.3 * approach
    d[:, 5] = 0.8 - 0.5 * approach
    open_, grasp = np.array([0.0, 0.29, 0.08, 0.05, 0.2, 0.0]), np.array([1.3, 0.45, 0.9, 1.0, 0.2, 1.1])
    d[:, 6:] = open_ + s[:, None] * (grasp - open_)
    reset = d[0].copy()
    reset[:3] += [0.1, 0.15, 0.05]
    reset[3:6] += [0.3, -0.2, 0.1]
    return d, np.array([0.0, 0.0, 0.65]), reset


@pytest.fixture(scope="module")
def graspm3():
    """A real GraspM3 trajectory (float32, as shipped): demo = frames 1..69, reset = frame 0."""
    files = sorted(glob.glob(str(need_data(TRAJECTORIES, "GraspM3 trajectories") / "*.npy")))
    assert files, "no trajectory files in the GraspM3 sample"
    seqs = np.load(files[0], allow_pickle=True).item()["grasp_seqs"]
    assert seqs.dtype == np.float32 and seqs.shape[1:] == (70, 12)
    traj = seqs[0]
    # The object sits at the trajectory origin's xy on the table (z = 0.6); o₀'s height only shifts p̃.
    return traj[1:], np.array([0.0, 0.0, 0.66]), traj[0]


def call_plan(demo, o0, action, o, reset, t_l=LIFT_ONSET, c=WRIST_OFFSET):
    return dw.warp_plan(demo, o0, t_l, c, action, o, reset)


# ------------------------------------------------------------------------------------------------ tests
@settings(max_examples=60, deadline=None)
@given(ACTIONS, arrays(np.float64, (2,), elements=st.floats(-0.1, 0.1)))
def test_real_trajectory_matches_reference(graspm3, action, xy):
    demo, o0, reset = graspm3
    o = np.array([xy[0], xy[1], 0.64])
    got = call_plan(demo, o0, action, o, reset)
    want, _ = reference_plan(demo, o0, LIFT_ONSET, WRIST_OFFSET, action, o, reset.astype(np.float64))
    assert_plans_agree(got, want)


def test_many_real_trajectories_match_reference():
    """The first two objects and every 6th one: their first two trajectories plus up to two whose fingers
    include one that does not move (|q_g − q₁| < 1e-6, e.g. the ring finger), 3 random actions each."""
    all_files = sorted(glob.glob(str(need_data(TRAJECTORIES, "GraspM3 trajectories") / "*.npy")))
    assert all_files, "no trajectory files in the GraspM3 sample"
    files = sorted(set(all_files[:2]) | set(all_files[::6]))
    o0 = np.array([0.0, 0.0, 0.66])
    rng = np.random.default_rng(11)
    checked = still_checked = 0
    for f in files:
        seqs = np.load(f, allow_pickle=True).item()["grasp_seqs"]
        q = seqs[:, 1:, 6:].astype(np.float64)
        still = np.nonzero(np.any(np.abs(q[:, LIFT_ONSET - 2] - q[:, 0]) < STILL, axis=1))[0]
        for b in [0, 1, *still[:2]]:
            demo, reset = seqs[b, 1:], seqs[b, 0]
            for action in rng.uniform(-1, 1, (3, 12)):
                o = np.array([*rng.uniform(-0.1, 0.1, 2), 0.65])
                got = call_plan(demo, o0, action, o, reset)
                want, _ = reference_plan(demo, o0, LIFT_ONSET, WRIST_OFFSET, action, o, reset.astype(np.float64))
                assert_plans_agree(got, want)
            checked += 1
            still_checked += int(b in still)
    assert still_checked > 0, "no GraspM3 trajectory with a still finger was checked"
    print(f"{checked} trajectories checked, {still_checked} with a finger that does not move")


def test_real_trajectory_zero_action_reproduces_the_demo(graspm3):
    demo, o0, reset = graspm3
    plan = call_plan(demo, o0, np.zeros(12), o0, reset)
    _, n = reference_plan(demo, o0, LIFT_ONSET, WRIST_OFFSET, np.zeros(12), o0, reset.astype(np.float64))
    assert len(plan) == n + 69 + SETTLE
    track = plan[n : n + 69]
    d = demo.astype(np.float64)
    # Wrist: the demo's commands (its Euler angles too: the chain follows the demo's own unwrapped angles).
    np.testing.assert_allclose(track[:, :6], d[:, :6], rtol=0, atol=1e-9)
    # Fingers: the demo's up to t_g, then held at q* = clip(q_g) (float32 1.36 lies 1.4e-8 above the limit).
    t_g = LIFT_ONSET - 1
    np.testing.assert_allclose(track[: t_g - 1, 6:], d[: t_g - 1, 6:], atol=1e-6)
    q_star = np.clip(d[t_g - 1, 6:], FINGER_LOWER, FINGER_UPPER)
    np.testing.assert_array_equal(track[t_g - 1 :, 6:], np.broadcast_to(q_star, (69 - t_g + 1, 6)))
    # Lift (frames ≥ t_ℓ): rises by the demo's 8.4 mm per frame.
    np.testing.assert_allclose(np.diff(track[LIFT_ONSET - 1 :, 2]), np.diff(d[LIFT_ONSET - 1 :, 2]), atol=1e-12)


def test_real_trajectory_reach_steps_are_bounded(graspm3):
    demo, o0, reset = graspm3
    rng = np.random.default_rng(7)
    for action in rng.uniform(-1, 1, (20, 12)):
        plan = call_plan(demo, o0, action, o0, reset)
        poses = np.concatenate([reset[None].astype(np.float64), plan])
        n = len(plan) - 69 - SETTLE
        step = np.linalg.norm(np.diff(poses[: n + 1, :3], axis=0), axis=1)
        r = Rotation.from_euler("XYZ", poses[: n + 1, 3:6])
        turn = (r[:-1].inv() * r[1:]).magnitude() if n else np.zeros(0)
        assert np.all(step <= REACH_M + 1e-9) and np.all(turn <= REACH_RAD + 1e-9)
        # No Euler jump anywhere in the plan (the virtual rotary joints are unlimited). Away from gimbal lock
        # the Euler rates are at most 2·|ω| / |cos pitch|, and no frame here turns by more than 0.15 rad.
        turns = (
            Rotation.from_euler("XYZ", poses[:-1, 3:6]).inv() * Rotation.from_euler("XYZ", poses[1:, 3:6])
        ).magnitude()
        assert turns.max() < 0.15
        regular = (np.abs(np.cos(poses[:-1, 4])) > 0.3) & (np.abs(np.cos(poses[1:, 4])) > 0.3)
        assert np.all(np.abs(np.diff(poses[:, 3:6], axis=0))[regular] < 1.0)


@settings(max_examples=40, deadline=None)
@given(ACTIONS)
def test_synthetic_demo_matches_reference(action):
    demo, o0, reset = synthetic_demo()
    o = o0 + [0.03, -0.02, 0.0]
    got = call_plan(demo, o0, action, o, reset)
    want, _ = reference_plan(demo, o0, LIFT_ONSET, WRIST_OFFSET, action, o, reset)
    assert_plans_agree(got, want)


def test_no_moving_finger_ramps_linearly():
    demo, o0, reset = synthetic_demo()
    demo[:, 6:] = 0.1
    action = np.zeros(12)
    action[6:] = 0.5
    got = call_plan(demo, o0, action, o0, reset)
    want, _ = reference_plan(demo, o0, LIFT_ONSET, WRIST_OFFSET, action, o0, reset)
    assert_plans_agree(got, want)


def test_batch_equals_single_calls():
    demo, o0, reset = synthetic_demo()
    rng = np.random.default_rng(3)
    n = 64
    actions = rng.uniform(-1, 1, (n, 12))
    objects = o0 + np.column_stack([rng.uniform(-0.1, 0.1, (n, 2)), np.zeros(n)])
    resets = np.repeat(reset[None], n, axis=0)
    resets[:, :3] += rng.uniform(-0.1, 0.1, (n, 3))
    for threads in (1, 2, None):
        plans, lengths = dw.warp_plans(
            demo, o0, LIFT_ONSET, WRIST_OFFSET, actions, objects, resets, num_threads=threads
        )
        assert plans.dtype == np.float64 and lengths.dtype == np.int64
        assert plans.shape == (n, lengths.max(), 12)
        for i in range(n):
            single = call_plan(demo, o0, actions[i], objects[i], resets[i])
            assert lengths[i] == len(single)
            np.testing.assert_array_equal(plans[i, : lengths[i]], single)
            np.testing.assert_array_equal(
                plans[i, lengths[i] :], np.repeat(single[-1:], plans.shape[1] - lengths[i], 0)
            )
    empty, empty_len = dw.warp_plans(
        demo, o0, LIFT_ONSET, WRIST_OFFSET, np.zeros((0, 12)), np.zeros((0, 3)), np.zeros((0, 12))
    )
    assert empty.shape == (0, 0, 12) and empty_len.shape == (0,)


def test_float32_inputs_are_accepted():
    demo, o0, reset = synthetic_demo()
    a = np.linspace(-1, 1, 12)
    got = call_plan(demo.astype(np.float32), o0.astype(np.float32), a.astype(np.float32), o0, reset.astype(np.float32))
    want = call_plan(
        demo.astype(np.float32).astype(np.float64),
        o0.astype(np.float32).astype(np.float64),
        a.astype(np.float32).astype(np.float64),
        o0,
        reset.astype(np.float32).astype(np.float64),
    )
    np.testing.assert_array_equal(got, want)


def _bad(**override):
    demo, o0, reset = synthetic_demo()
    args = dict(
        demo_actions=demo,
        demo_object_pos=o0,
        lift_onset=LIFT_ONSET,
        wrist_offset=WRIST_OFFSET,
        action=np.zeros(12),
        object_pos=o0,
        reset_command=reset,
    )
    args.update(override)
    return lambda: dw.warp_plan(**args)


def _bad_batch(**override):
    demo, o0, reset = synthetic_demo()
    args = dict(
        demo_actions=demo,
        demo_object_pos=o0,
        lift_onset=LIFT_ONSET,
        wrist_offset=WRIST_OFFSET,
        actions=np.zeros((3, 12)),
        object_pos=np.repeat(o0[None], 3, 0),
        reset_command=np.repeat(reset[None], 3, 0),
    )
    args.update(override)
    return lambda: dw.warp_plans(**args)


def _with(a, index, value):
    a = np.array(a, dtype=np.float64)
    a[index] = value
    return a


@pytest.mark.parametrize(
    "call, match",
    [
        (_bad(demo_actions=np.zeros((69, 11))), r"^demo_actions: expected shape \(N, 12\), got \(69, 11\)"),
        (_bad(demo_actions=np.zeros((1, 12))), r"^demo_actions: needs at least 2 frames"),
        (_bad(demo_actions=_with(synthetic_demo()[0], (5, 3), np.nan)), r"^demo_actions: element \(5, 3\) is NaN"),
        (_bad(demo_object_pos=np.zeros(2)), r"^demo_object_pos: expected shape \(3,\)"),
        (_bad(lift_onset=1), r"^lift_onset: must be in 2..=69"),
        (_bad(lift_onset=70), r"^lift_onset: must be in 2..=69"),
        (_bad(lift_onset=-3), r"^lift_onset: must be in 2..=69.*got -3"),
        (_bad(wrist_offset=[0, 0, np.inf]), r"^wrist_offset: element \(2,\) is inf"),
        (_bad(action=_with(np.zeros(12), 4, 1.0001)), r"^action: element 4 is 1.0001, outside \[-1, 1\]"),
        (_bad(action=_with(np.zeros(12), 0, np.nan)), r"^action: element \(0,\) is NaN"),
        (_bad(action=np.zeros(11)), r"^action: expected shape \(12,\)"),
        (_bad(object_pos=np.zeros((1, 3))), r"^object_pos: expected shape \(3,\), got \(1, 3\)"),
        (_bad(reset_command=_with(synthetic_demo()[2], 7, -np.inf)), r"^reset_command: element \(7,\) is -inf"),
        (_bad_batch(actions=_with(np.zeros((3, 12)), (2, 11), -2.0)), r"^actions\[2\]: element 11 is -2"),
        (_bad_batch(actions=np.zeros(12)), r"^actions: expected shape \(N, 12\), got \(12,\)"),
        (_bad_batch(object_pos=np.zeros((2, 3))), r"^object_pos: has 2 rows but actions has 3"),
        (_bad_batch(reset_command=np.zeros((4, 12))), r"^reset_command: has 4 rows but actions has 3"),
        (_bad_batch(object_pos=_with(np.zeros((3, 3)), (1, 1), np.nan)), r"^object_pos: element \(1, 1\) is NaN"),
        (_bad_batch(num_threads=0), r"^num_threads: must be at least 1"),
        (_bad_batch(num_threads=-1), r"^num_threads: must be at least 1"),
        (_bad_batch(lift_onset=0), r"^lift_onset: "),
    ],
)
def test_errors_name_the_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()
