"""The rollout engine from Python: result shapes and dtypes, errors naming the offending key, the GIL released
during a rollout, determinism, chunked rollouts (``dexwarp_rs.core.engine``)."""

from __future__ import annotations

import json
import sys
import threading
import time

import numpy as np
import pytest

import dexwarp_rs
from dexwarp_rs.core import engine as engine_mod

BOX_HALF = 0.03


def box_corners(h: float = BOX_HALF) -> np.ndarray:
    return np.array([[sx * h, sy * h, sz * h] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


def parked(x: float = 0.0) -> np.ndarray:
    """The open hand 25 cm to the +y side of the table centre, palm towards −y (as in the Rust tests)."""
    return np.array([x, 0.25, 0.15, 0.0, 0.0, -np.pi / 2, 0.0, 0.29, 0.08, 0.05, 0.0, 0.0])


def push_plan(x: float, length: int) -> np.ndarray:
    """The palm sweeping towards the box (contact for the longer plans)."""
    start = parked(x)
    start[2] = 0.005
    plan = np.repeat(start[None], length, axis=0)
    plan[:, 1] = 0.25 - 0.006 * np.arange(1, length + 1)
    return plan


@pytest.fixture(scope="module")
def engine():
    e, label = engine_mod.make_engine(None, {})
    assert isinstance(label, str) and label
    assert e.register_object("box", [box_corners()], box_corners()) == 0
    return e


def make_batch(lengths=(5, 3, 4), xs=None) -> engine_mod.Batch:
    n = len(lengths)
    xs = xs if xs is not None else np.linspace(-0.02, 0.02, n)
    plans = [push_plan(x, l) for x, l in zip(xs, lengths)]
    return engine_mod.Batch(
        object_id=np.zeros(n, dtype=np.int64),
        scale=np.ones(n),
        rotation=np.repeat(np.eye(3)[None], n, axis=0),
        reset_command=np.stack([p[0] for p in plans]),
        plans=plans,
        lengths=None,
        mass=np.full(n, 0.02),
        friction=np.full(n, 20.0),
    )


def test_rollout_result_keys_shapes_and_dtypes(engine):
    batch = make_batch()
    res = engine.rollout(batch.as_dict(), record=np.array([True, False, True]))
    n = 3
    expect = {
        "success": ((n,), np.bool_),
        "held": ((n,), np.bool_),
        "success_step": ((n,), np.int64),
        "max_lift": ((n,), np.float64),
        "final_lift": ((n,), np.float64),
        "settled_pos": ((n, 3), np.float64),
        "final_obj_pos": ((n, 3), np.float64),
        "final_obj_quat": ((n, 4), np.float64),
        "palm_pose0": ((n, 7), np.float64),
        "obj_pose0": ((n, 7), np.float64),
        "steps": ((n,), np.int64),
        "status": ((n,), np.uint8),
        "trace_index": ((2,), np.int64),
        "trace_palm_pose": ((2, 6, 7), np.float64),
        "trace_obj_pose": ((2, 6, 7), np.float64),
        "trace_joint_pos": ((2, 6, 17), np.float64),
        "trace_contact": ((2, 6, 2), np.float64),
    }
    assert set(res) == set(expect) | {"status_reason"}
    for key, (shape, dtype) in expect.items():
        assert res[key].shape == shape, key
        assert res[key].dtype == dtype, key
    assert res["status_reason"] == ["", "", ""]
    assert list(res["trace_index"]) == [0, 2]
    cfg = engine.task_config()["timing"]
    warm = cfg["steps_before_object"] + cfg["warmup_steps"]
    assert list(res["steps"]) == [warm + cfg["steps_per_control"] * l for l in (5, 3, 4)]
    # Row 0 of a trace is the observation; the 4-frame plan's trace is padded with one NaN row.
    np.testing.assert_array_equal(res["trace_obj_pose"][:, 0], res["obj_pose0"][[0, 2]])
    assert np.isnan(res["trace_palm_pose"][1, 5]).all() and np.isfinite(res["trace_palm_pose"][1, :5]).all()
    # Quaternions are xyzw and unit.
    np.testing.assert_allclose(np.linalg.norm(res["final_obj_quat"], axis=1), 1.0, atol=1e-9)
    # No record → no trace keys.
    assert not any(k.startswith("trace") for k in engine.rollout(batch.as_dict()))


def test_observe_is_the_reset_and_warm_up(engine):
    batch = make_batch()
    obs = engine.observe({k: v for k, v in batch.as_dict().items() if k not in ("plans", "lengths")})
    res = engine.rollout(batch.as_dict())
    assert set(obs) == {"palm_pose0", "obj_pose0", "settled_height", "status", "status_reason", "steps"}
    np.testing.assert_array_equal(obs["palm_pose0"], res["palm_pose0"])
    np.testing.assert_array_equal(obs["settled_height"], res["settled_pos"][:, 2])
    # A box of half height 3 cm rests on the table top at z = 0.6.
    np.testing.assert_allclose(obs["settled_height"], 0.6 + BOX_HALF, atol=5e-4)
    # Palm = base link: command xyz + (0, 0, 0.6025) (task-spec §2).
    np.testing.assert_allclose(obs["palm_pose0"][:, :3], batch.reset_command[:, :3] + [0, 0, 0.6025], atol=1e-5)


def test_any_float_dtype_is_accepted(engine):
    batch = make_batch().as_dict()
    f32 = {k: (v.astype(np.float32) if v.dtype == np.float64 else v.astype(np.int32)) for k, v in batch.items()}
    res64, res32 = engine.rollout(batch), engine.rollout(f32)
    np.testing.assert_allclose(res32["settled_pos"], res64["settled_pos"], atol=1e-4)


@pytest.mark.parametrize(
    "mutate, exc, needle",
    [
        (
            lambda b: b.update(plans=b["plans"][:, :, :10]),
            ValueError,
            "batch['plans']: expected (N, L, 12) with N = 3, got (3, 5, 10)",
        ),
        (lambda b: b.update(plans=b["plans"][0]), ValueError, "batch['plans']"),
        (lambda b: b.update(rotation=b["rotation"][:2]), ValueError, "batch['rotation']"),
        (lambda b: b.update(reset_command=b["reset_command"][:, :6]), ValueError, "batch['reset_command']"),
        (lambda b: b.update(mass=b["mass"][:1]), ValueError, "batch['mass']"),
        (lambda b: b.pop("friction"), ValueError, "missing key 'friction'"),
        (lambda b: b.update(masss=b["mass"]), ValueError, "unknown key 'masss'"),
        (
            lambda b: b.update(object_id=b["object_id"].astype(float)),
            ValueError,
            "batch['object_id']: expected an integer array",
        ),
        (lambda b: b.update(object_id=b["object_id"] + 5), ValueError, "object_id[0]"),
        (lambda b: b.update(lengths=b["lengths"] + 10), ValueError, "batch['lengths'][0]"),
        (lambda b: b["plans"].__setitem__((1, 2, 4), np.nan), ValueError, "plans[1][2]"),
        (lambda b: b["scale"].__setitem__(2, -1.0), ValueError, "scale[2]"),
        (lambda b: b["rotation"].__setitem__((0, 0, 0), 2.0), ValueError, "rotation[0]"),
    ],
)
def test_errors_name_the_offending_key(engine, mutate, exc, needle):
    b = {k: v.copy() for k, v in make_batch().as_dict().items()}
    mutate(b)
    with pytest.raises(exc) as err:
        engine.rollout(b)
    assert needle in str(err.value)


def test_argument_errors(engine):
    b = make_batch().as_dict()
    with pytest.raises(ValueError, match=r"record: expected \(N,\) with N = 3"):
        engine.rollout(b, record=np.ones(2, dtype=bool))
    with pytest.raises(ValueError, match="record: expected a bool array"):
        engine.rollout(b, record=np.ones(3))
    with pytest.raises(ValueError, match="num_threads"):
        engine.rollout(b, num_threads=0)
    with pytest.raises(ValueError, match=r"pieces\[0\]"):
        engine.register_object("flat", [np.zeros((4, 3))], box_corners())
    with pytest.raises(ValueError, match="already registered"):
        engine.register_object("box", [box_corners()], box_corners())
    assert engine.object_names() == ["box"]


def test_config_and_hand_errors():
    urdf = str(engine_mod.paths.resolve_hand(None)[0])
    with pytest.raises(ValueError, match=r"config\.contact.*natural_frequncy"):
        dexwarp_rs.Engine(urdf, json.dumps({"contact": {"natural_frequncy": 1}}))
    with pytest.raises(ValueError, match=r"config\.timing\.physics_dt"):
        dexwarp_rs.Engine(urdf, json.dumps({"timing": {"physics_dt": 0}}))
    with pytest.raises(OSError, match="no_such_hand.urdf"):
        dexwarp_rs.Engine("/nonexistent/no_such_hand.urdf")
    with pytest.raises(ValueError, match="profile"):
        dexwarp_rs.default_task_config("isaac")


def test_default_task_config_lists_every_section_and_profiles_differ():
    phys, chal = dexwarp_rs.default_task_config(), dexwarp_rs.default_task_config("challenge")
    assert set(phys) == {
        "profile",
        "timing",
        "scene",
        "object",
        "criteria",
        "hand",
        "hand_model",
        "contact",
        "solver",
        "divergence",
        "quirks",
        "early_stop",
    }
    assert phys["timing"] == {
        "physics_dt": 1 / 120,
        "steps_per_control": 6,
        "steps_before_object": 2,
        "warmup_steps": 120,
    }
    assert phys["object"]["default_mass"] == 0.02 and phys["object"]["default_friction"] == 20.0
    assert not phys["quirks"]["friction_first_piece_only"] and chal["quirks"]["friction_first_piece_only"]
    # the quirks differ, and challenge's surface contacts (task.rs SURFACE_*): 600 Hz contacts, 1 N·m fingers;
    # both arm the fingers (rapier needs it, task.rs FINGER_ARMATURE)
    assert {k for k in phys if phys[k] != chal[k]} == {"profile", "quirks", "contact", "hand_model"}
    diff = {k: (phys["contact"][k], v) for k, v in chal["contact"].items() if phys["contact"][k] != v}
    assert diff == {"natural_frequency": (120.0, 600.0), "static_natural_frequency": (120.0, 600.0)}
    pf, cf = phys["hand_model"].pop("finger_drive"), chal["hand_model"].pop("finger_drive")
    assert phys["hand_model"] == chal["hand_model"] and (pf["max_force"], cf["max_force"]) == (500.0, 1.0)
    assert {k: v for k, v in pf.items() if k != "max_force"} == {k: v for k, v in cf.items() if k != "max_force"}
    assert pf["armature"] > 0
    assert phys["contact"]["friction_in_bias_pass"] and phys["contact"]["friction_model"] == "simplified"
    # The engine reports the effective configuration: defaults + overrides.
    e, _ = engine_mod.make_engine(None, {"profile": "challenge", "contact": {"natural_frequency": 200.0}})
    cfg = e.task_config()
    assert cfg["quirks"] == chal["quirks"] and cfg["contact"]["natural_frequency"] == 200.0


def test_describe_hand_is_the_simulated_hand(engine):
    h = engine.describe_hand()
    assert len(h["joints"]) == 17 and h["joints"][0]["name"] == "virtual_joint_x"
    assert h["wrist_offset"] == pytest.approx([0, 0, 0.6025])
    assert h["link_linear_damping"] == 50.0
    assert {j["max_force"] for j in h["joints"]} == {1000.0, 500.0}
    assert {j["friction"] for j in h["joints"]} == {0.0}  # the challenge's asset: no joint friction
    f, _ = engine_mod.make_engine(None, {"hand_model": {"finger_drive": {"friction": 2.5}}})
    assert [j["friction"] for j in f.describe_hand()["joints"]] == [0.0] * 6 + [2.5] * 11


def test_object_hulls_are_the_simulated_pieces():
    """The engine hands back each piece as it simulates it: a fitting hull unchanged, a larger one cut down to
    ``object.hull_budget`` of its own vertices that still spans it (support ≥ 0.6 of the sphere's in every
    sampled direction)."""
    e, _ = engine_mod.make_engine(None, {"object": {"hull_budget": 16}})
    rng = np.random.default_rng(3)
    ball = rng.normal(size=(400, 3))
    ball /= np.linalg.norm(ball, axis=1, keepdims=True)
    interior = 0.2 * ball[:50]  # inside points never survive as hull vertices
    oid = e.register_object("box+ball", [box_corners(), np.vstack([ball, interior])], box_corners())
    box, sphere = e.object_hulls(oid)
    assert sorted(map(tuple, box)) == sorted(map(tuple, box_corners()))
    assert sphere.shape[1] == 3 and 4 <= len(sphere) <= 16
    # every hull vertex is one of the given surface points (a subset: the hull is contained in the piece)
    dist = np.linalg.norm(sphere[:, None] - ball[None], axis=2).min(axis=1)
    assert dist.max() < 1e-12
    # a 16-vertex hull of the unit sphere still reaches most of it: every direction's support ≥ 0.6
    support = (ball @ sphere.T).max(axis=1)
    assert support.min() > 0.6
    with pytest.raises(ValueError, match="object_id"):
        e.object_hulls(1)
    with pytest.raises(ValueError, match="object_id"):
        e.object_hulls(-1)


def test_rollout_releases_the_gil(engine):
    """A handshake, not a timing: a Python thread counts while the main thread is inside `rollout`.

    With a 60 s switch interval the interpreter never forces the main thread to give up the GIL, so between
    reading the counter and entering the native call the other thread cannot run; the count can only move
    while the call runs if the call itself releases the GIL. The counting thread hands the GIL back at
    every `time.sleep(0)`, so the main thread gets it back as soon as the call returns."""
    batch = make_batch(lengths=(20,) * 2, xs=np.array([-0.02, 0.02])).as_dict()
    count = 0
    stop, running = threading.Event(), threading.Event()

    def counter():
        nonlocal count
        running.set()
        while not stop.is_set():
            count += 1
            time.sleep(0)  # releases the GIL

    interval = sys.getswitchinterval()
    t = threading.Thread(target=counter)
    try:
        sys.setswitchinterval(60.0)
        t.start()
        running.wait()
        before = count
        engine.rollout(batch, num_threads=1)
        during = count - before
    finally:
        stop.set()
        t.join()
        sys.setswitchinterval(interval)
    assert during > 0, "no Python thread ran while rollout was running: the GIL was held"


def test_results_are_deterministic_across_runs_and_thread_counts(engine):
    batch = make_batch(lengths=(45, 45, 45, 45), xs=np.array([-0.02, 0.0, 0.015, 0.03])).as_dict()
    runs = [engine.rollout(batch, record=np.ones(4, dtype=bool), num_threads=t) for t in (1, 2, 1)]
    for other in runs[1:]:
        for key, value in runs[0].items():
            if isinstance(value, list):
                assert value == other[key]
            else:
                np.testing.assert_array_equal(value, other[key], err_msg=key)
    # The pushes touched the box (so the check covers contact, not just free motion).
    assert (np.abs(runs[0]["final_obj_pos"][:, 1] - runs[0]["settled_pos"][:, 1]) > 0.01).any()


def test_rollout_chunks_equals_one_call(engine):
    batch = make_batch(lengths=(5, 3, 4, 6, 2), xs=np.linspace(-0.02, 0.02, 5))
    record = np.array([True, False, False, True, True])
    whole = engine.rollout(batch.as_dict(), record=record)
    chunked = engine_mod.rollout_chunks(engine, batch, record=record, chunk=2, progress=False)
    assert set(whole) == set(chunked)
    for key in whole:
        if isinstance(whole[key], list):
            assert whole[key] == chunked[key]
        else:
            np.testing.assert_array_equal(whole[key], chunked[key], err_msg=key)
    obs = engine_mod.rollout_chunks(engine, batch, chunk=3, progress=False, observe_only=True)
    np.testing.assert_array_equal(obs["palm_pose0"], whole["palm_pose0"])


def test_batch_pads_ragged_plans_with_their_last_frame():
    batch = make_batch(lengths=(2, 4))
    assert batch.plans.shape == (2, 4, 12) and list(batch.lengths) == [2, 4]
    np.testing.assert_array_equal(batch.plans[0, 2:], np.repeat(batch.plans[0, 1:2], 2, axis=0))
    with pytest.raises(ValueError, match=r"batch\['rotation'\]"):
        engine_mod.Batch(
            object_id=[0],
            scale=[1.0],
            rotation=np.eye(3),
            reset_command=np.zeros((1, 12)),
            plans=[np.zeros((1, 12))],
            lengths=None,
            mass=[0.02],
            friction=[20.0],
        )
