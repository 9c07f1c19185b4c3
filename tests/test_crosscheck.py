"""The MuJoCo cross-check: its model pieces against independent computations, the MuJoCo scene's sanity
(free-space wrist tracking, settle height against the rapier engine) and ``dexwarp crosscheck`` on a few
episodes. The task's rules the MuJoCo side takes from the engine are checked in tests/test_mujoco_rules.py."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _support import need_data
from dexwarp_rs import _native
from dexwarp_rs.core import paths
from dexwarp_rs.data import graspm3
from dexwarp_rs.fidelity import crosscheck as xc
from dexwarp_rs.fidelity import mjepisode as mje
from dexwarp_rs.fidelity import mjmodel as mjm
from dexwarp_rs.fidelity.mujoco_cache import MujocoCache

# ------------------------------------------------------------------------------------------------------------
# Test doubles: a two-joint "hand" (one slide, one hinge, then a coupled hinge), small enough that its dynamics
# have closed forms, in the scene of a built-in-hand engine's task config (physical profile: 1/120 s steps,
# 1 m table 0.6 m high, hand friction 1, "max" friction combination). The toy's scenes only step physics;
# whatever runs the task's rules (run_episode) uses the built-in hand itself.
# ------------------------------------------------------------------------------------------------------------


@functools.cache
def builtin_engine(overrides: str = "{}") -> _native.Engine:
    """An engine of the built-in hand with the task-config ``overrides`` (JSON text), made once per overrides."""
    return _native.Engine(str(paths.builtin_hand_urdf()), overrides)


def cube(half: float, centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    c = np.asarray(centre, dtype=float)
    return np.array([[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)]) + c


def box_points(hx: float, hy: float, hz: float) -> np.ndarray:
    return np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])


def toy_hand(slide_kp=4e4, slide_kd=80.0, slide_fmax=1000.0) -> dict:
    """root → slide x (command 0) → body A (10 g) → hinge y (command 8) → body B → coupled hinge (0.5×) → C."""

    def link(name, mass, colliders=()):
        return {
            "name": name,
            "mass": mass,
            "com": [0, 0, 0],
            "inertia": [[1e-5, 0, 0], [0, 1e-5, 0], [0, 0, 1e-5]],
            "colliders": list(colliders),
        }

    def joint(name, kind, parent, child, pos, axis, lo, hi, limited, kp, kd, fmax, command):
        return {
            "name": name,
            "kind": kind,
            "parent": parent,
            "child": child,
            "pos": pos,
            "quat_xyzw": [0, 0, 0, 1],
            "axis": axis,
            "lower": lo,
            "upper": hi,
            "limited": limited,
            "stiffness": kp,
            "damping": kd,
            "max_force": fmax,
            "armature": 0.0,
            "friction": 0.0,
            "command": command,
        }

    box = {"pos": [0, 0, 0], "quat_xyzw": [0, 0, 0, 1], "type": "box", "half_extents": [0.01, 0.01, 0.01]}
    return {
        "source": "toy",
        "root_pos": [0, 0, 0.6],
        "wrist_offset": [0, 0, 0.6025],
        "link_linear_damping": 50.0,
        "link_angular_damping": 1.0,
        "links": [link("root", 0.0), link("a", 0.01, [box]), link("b", 0.005), link("c", 0.005)],
        "joints": [
            joint(
                "slide",
                "prismatic",
                0,
                1,
                [0, 0, 0],
                [1, 0, 0],
                -5,
                5,
                False,
                slide_kp,
                slide_kd,
                slide_fmax,
                {"action": 0},
            ),
            joint("hinge", "revolute", 1, 2, [0, 0, 0.05], [0, 1, 0], 0.0, 1.6, True, 1e4, 20.0, 500.0, {"action": 8}),
            joint(
                "dip",
                "revolute",
                2,
                3,
                [0, 0, 0.04],
                [0, 1, 0],
                0.0,
                1.0,
                True,
                1e4,
                20.0,
                500.0,
                {"coupled": 1, "ratio": 0.5},
            ),
        ],
    }


def toy_model(pieces, friction: float = 20.0, engine: _native.Engine | None = None, **kw):
    engine = builtin_engine() if engine is None else engine
    return mjm.build_model(
        toy_hand(),
        engine.task_config(),
        pieces,
        0.05,
        np.eye(3),
        0.02,
        friction,
        combine_friction=engine.combine_friction,
        **kw,
    )


# ------------------------------------------------------------------------------------------------------------
# Pure pieces
# ------------------------------------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    hx=st.floats(0.1, 1.0),
    hy=st.floats(0.1, 1.0),
    hz=st.floats(0.1, 1.0),
    scale=st.floats(0.03, 0.2),
    mass=st.floats(0.01, 0.3),
)
def test_box_mass_properties_match_the_closed_form(hx, hy, hz, scale, mass):
    density = 1000.0
    m, com, inertia = mjm.object_mass_properties(
        [box_points(hx, hy, hz)], scale, density, mass, keep_density_inertia=True
    )
    a, b, c = 2 * hx * scale, 2 * hy * scale, 2 * hz * scale
    m1000 = density * a * b * c
    expected = m1000 / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    assert m == mass
    np.testing.assert_allclose(com, 0.0, atol=1e-12)
    np.testing.assert_allclose(inertia, expected, rtol=1e-9, atol=1e-15)
    _, _, scaled = mjm.object_mass_properties(
        [box_points(hx, hy, hz)], scale, density, mass, keep_density_inertia=False
    )
    np.testing.assert_allclose(scaled, expected * mass / m1000, rtol=1e-9, atol=1e-18)


def test_two_half_boxes_combine_like_the_whole_box():
    left = box_points(0.25, 0.5, 0.5) + [-0.25, 0, 0]
    right = box_points(0.25, 0.5, 0.5) + [0.25, 0, 0]
    whole = mjm.object_mass_properties([box_points(0.5, 0.5, 0.5)], 0.1, 1000.0, 0.02, True)
    halves = mjm.object_mass_properties([left, right], 0.1, 1000.0, 0.02, True)
    np.testing.assert_allclose(halves[1], whole[1], atol=1e-12)
    np.testing.assert_allclose(halves[2], whole[2], rtol=1e-9, atol=1e-15)
    # an off-centre cube: the com is its centre
    _, com, _ = mjm.object_mass_properties([cube(0.1, (0.3, -0.2, 0.1))], 2.0, 1000.0, 0.02, False)
    np.testing.assert_allclose(com, [0.6, -0.4, 0.2], atol=1e-12)


def test_task_params_read_the_engines_config_and_refuse_anything_else():
    config = builtin_engine().task_config()
    p = mjm.TaskParams.from_config(config)
    assert p.physics_dt == config["timing"]["physics_dt"] and p.warmup_steps == config["timing"]["warmup_steps"]
    assert p.table_size == tuple(config["scene"]["table_size"]) and p.table_top == config["scene"]["table_size"][2]
    assert p.touch_distance == config["criteria"]["touch_distance"]
    with pytest.raises(TypeError, match=r"engine\.task_config\(\)"):
        mjm.TaskParams.from_config(json.dumps(config))  # type: ignore[arg-type]
    with pytest.raises(
        KeyError, match=r"no 'quirks\.friction_first_piece_only' \(expected the dict of engine\.task_config"
    ):
        mjm.TaskParams.from_config({k: v for k, v in config.items() if k != "quirks"})


def test_hand_description_errors_name_the_field():
    hand = toy_hand()
    del hand["joints"][1]["stiffness"]
    with pytest.raises(KeyError, match=r"hand_desc\.joints\[1\]: missing field 'stiffness'"):
        mjm.HandSpec.parse(hand)
    hand = toy_hand()
    del hand["joints"][1]["limited"]
    with pytest.raises(KeyError, match=r"hand_desc\.joints\[1\]: missing field 'limited'"):
        mjm.HandSpec.parse(hand)
    hand = toy_hand()
    hand["joints"][2]["command"] = {"coupled": 2, "ratio": 1.0}
    with pytest.raises(ValueError, match="coupled to a joint that is itself coupled"):
        mjm.HandSpec.parse(hand)
    hand = toy_hand()
    hand["joints"][0]["axis"] = [0, 0, 0]
    with pytest.raises(ValueError, match=r"hand_desc\.joints\[0\]\.axis: zero vector"):
        mjm.HandSpec.parse(hand)
    hand = toy_hand()
    hand["links"][1]["colliders"][0]["type"] = "cone"
    engine = builtin_engine()
    with pytest.raises(ValueError, match=r"hand_desc\.links\[1\]\.colliders\[0\]\.type"):
        mjm.build_model(
            hand,
            engine.task_config(),
            [cube(0.5)],
            0.05,
            np.eye(3),
            0.02,
            20.0,
            combine_friction=engine.combine_friction,
        )


def test_the_toy_joints_are_limited_as_described():
    m = toy_model([cube(0.5)])
    limited = {j["name"]: j["limited"] for j in toy_hand()["joints"]}
    for name, lim in limited.items():
        jid = m.joint(f"hand/{name}").id
        assert bool(m.jnt_limited[jid]) == lim, name
    np.testing.assert_array_equal(m.jnt_range[m.joint("hand/hinge").id], [0.0, 1.6])


# ------------------------------------------------------------------------------------------------------------
# The MuJoCo side on the toy hand: drive law, effort limit, link damping, contact filtering
# ------------------------------------------------------------------------------------------------------------


def toy_scene(friction: float = 20.0, noslip_iterations: int = mjm.NOSLIP_ITERATIONS, **hand_kw) -> mje.MujocoScene:
    hand = toy_hand(**hand_kw)
    engine = builtin_engine()
    model = mjm.build_model(
        hand,
        engine.task_config(),
        [cube(0.5)],
        0.05,
        np.eye(3),
        0.02,
        friction,
        combine_friction=engine.combine_friction,
        noslip_iterations=noslip_iterations,
    )
    return mje.MujocoScene(model, engine, hand, engine.task_config())


def builtin_scene(engine: _native.Engine | None = None, **kw) -> mje.MujocoScene:
    """The built-in hand with a 5 cm, 20 g cube object: the scene ``run_episode`` can run (the engine's hand)."""
    engine = builtin_engine() if engine is None else engine
    model = mjm.build_model(
        engine.describe_hand(),
        engine.task_config(),
        [cube(0.5)],
        0.05,
        np.eye(3),
        0.02,
        20.0,
        combine_friction=engine.combine_friction,
        **kw,
    )
    return mje.MujocoScene(model, engine)


def away_command() -> np.ndarray:
    """The built-in hand's command 0.5 m along +x of the object, fingers open."""
    cmd = np.zeros(_native.NUM_COMMANDS)
    cmd[0] = 0.5
    return cmd


def test_pd_drive_settles_on_target_and_effort_limit_caps_the_force():
    scene = toy_scene(slide_kp=4e4, slide_kd=80.0, slide_fmax=50.0)
    targets = np.zeros(3)
    scene.reset(targets)
    far = np.array([0.2, 0.5, 0.25])
    # Saturated: a 0.2 m error at kp = 4e4 asks for 8 kN; the drive gives at most 50 N, so the 25 g chain
    # (slide carries a, b, c) accelerates at about F / m (minus damping) in the first MuJoCo step.
    scene.physics_step(far)
    force = scene.data.actuator_force[0]
    assert abs(force) <= 50.0 + 1e-6
    for _ in range(240):
        assert scene.physics_step(far) == ""
    np.testing.assert_allclose(scene.joint_pos(), far, atol=1e-4)


def test_link_damping_becomes_joint_damping_on_the_slide():
    scene = toy_scene()
    scene.reset(np.zeros(3))
    slide_dof = scene.dadr[0]
    moving_mass = 0.01 + 0.005 + 0.005
    # exact for a prismatic joint: c_lin × the mass it carries
    assert scene.model.dof_damping[slide_dof] == pytest.approx(50.0 * moving_mass, rel=1e-9)


def test_hand_touches_only_the_object():
    scene = toy_scene()
    m = scene.model
    table = m.geom("table").id
    hand_geom = scene.hand_geoms[0]
    obj_geom = scene.object_geoms[0]

    def collide(a, b):
        return bool((m.geom_contype[a] & m.geom_conaffinity[b]) or (m.geom_contype[b] & m.geom_conaffinity[a]))

    assert collide(hand_geom, obj_geom)
    assert collide(obj_geom, table)
    assert not collide(hand_geom, table)
    assert not collide(hand_geom, hand_geom)


def test_friction_on_the_first_piece_only_quirk_and_explicit_pairs():
    pieces = [cube(0.25, (-0.25, 0, 0)), cube(0.25, (0.25, 0, 0))]
    quirk = {"quirks": {"friction_first_piece_only": True}}
    m = toy_model(pieces, engine=builtin_engine(json.dumps(quirk)))
    assert m.geom_friction[m.geom("object/0").id][0] == 20.0
    assert m.geom_friction[m.geom("object/1").id][0] == 1.0  # other_pieces_friction
    assert m.npair == 0  # "max": MuJoCo's own combination
    average = builtin_engine(json.dumps(dict(quirk, contact={"friction_combine": "average"})))
    m = toy_model(pieces, engine=average)
    table = m.geom("table").id
    piece0 = m.geom("object/0").id
    pairs = {frozenset((int(a), int(b))): float(f[0]) for a, b, f in zip(m.pair_geom1, m.pair_geom2, m.pair_friction)}
    assert pairs[frozenset((piece0, table))] == pytest.approx(10.5)  # (20 + 1) / 2, as rapier's Average
    assert pairs[frozenset((piece0, table))] == average.combine_friction(20.0, 1.0)
    assert m.geom_contype[piece0] == 0 and m.geom_conaffinity[piece0] == 0  # pairs only


def test_a_mujoco_blow_up_is_a_failed_diverged_episode():
    import mujoco

    # Explicit Euler cannot hold the finger drives at 1/720 s once the effort limit no longer bounds their force
    # (kp = 1e4 N·m/rad on about 1e-3 kg·m² of armature: h·ω ≈ 4.4): MuJoCo's bad-qacc auto-reset fires (or the state turns
    # non-finite), and the episode must end as diverged and failed, not carry on from the reset state.
    scene = builtin_scene(builtin_engine(json.dumps({"quirks": {"drive_effort_limits": False}})))
    scene.model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    away = away_command()
    plan = np.tile(away, (5, 1))
    plan[:, 8] = 1.5
    res = mje.run_episode(scene, away, plan, spawn_min_z=-0.025, rotation=np.eye(3))
    assert res["status"] == 1
    assert "mjWARN_BAD" in res["status_reason"] or "non-finite" in res["status_reason"]
    assert not res["success"] and not res["held"]
    assert res["steps"] < builtin_engine().episode_steps(len(plan))


def test_object_dropped_on_the_table_settles_at_table_top_minus_min_z():
    scene = builtin_scene()
    pieces_min_z = -0.5 * 0.05
    away = away_command()  # the hand waits 0.5 m from the object
    res = mje.run_episode(scene, away, np.tile(away, (2, 1)), spawn_min_z=pieces_min_z, rotation=np.eye(3))
    assert res["status"] == 0, res["status_reason"]
    assert res["settled_pos"][2] == pytest.approx(0.6 - pieces_min_z, abs=2e-4)
    assert res["steps"] == 2 + 120 + 2 * 6 == builtin_engine().episode_steps(2)
    assert not res["success"] and res["success_step"] == -1


def test_run_episode_needs_the_scene_of_the_engines_hand():
    with pytest.raises(ValueError, match="the engine's joint targets are for 17 joints, the scene's hand has 3"):
        mje.run_episode(
            toy_scene(), away_command(), np.tile(away_command(), (2, 1)), spawn_min_z=-0.025, rotation=np.eye(3)
        )


def _pushed_box_slide(scene: mje.MujocoScene, press: float, push: float) -> float:
    """How far the toy scene's 5 cm, 20 g box, settled on the table, slides sideways between 0.5 s and 1 s of
    being pressed down with ``press`` N and pushed with ``push`` N (m); the hand waits 0.5 m away."""
    away = np.zeros(3)
    away[0] = 0.5
    scene.reset(away)
    scene.place_object(np.array([0.0, 0.0, 0.6 + 0.025]), np.array([1.0, 0.0, 0.0, 0.0]))
    for _ in range(60):
        assert scene.physics_step(away) == ""
    scene.data.xfrc_applied[scene.obj_body, :3] = [push, 0.0, -press]
    for _ in range(60):
        scene.physics_step(away)
    x0 = scene.object_pose()[0]
    for _ in range(60):
        assert scene.physics_step(away) == ""
    return float(scene.object_pose()[0] - x0)


def test_noslip_friction_sticks_where_mujocos_soft_friction_creeps():
    # Why the cross-check runs MuJoCo's noslip pass (module docstring): pressed with 200 N and pushed with
    # 100 N, half its friction limit (μ = max(1, 1)), the box must stay put, as in rapier
    # (engine_contact.rs, friction_sticks_inside_its_cone). MuJoCo's soft friction rows let it creep.
    assert mjm.NOSLIP_ITERATIONS > 0
    soft = _pushed_box_slide(toy_scene(friction=1.0, noslip_iterations=0), 200.0, 100.0)
    hard = _pushed_box_slide(toy_scene(friction=1.0), 200.0, 100.0)
    assert soft > 2e-3, f"soft friction crept only {soft * 1e3:.3f} mm in 0.5 s"
    assert abs(hard) < 1e-5, f"with noslip the box still slid {hard * 1e3:.4f} mm in 0.5 s"
    assert abs(_pushed_box_slide(toy_scene(friction=1.0, noslip_iterations=30), 200.0, 100.0)) < 1e-5
    # the other remedy, stiffer friction rows (impratio 10), only slows the creep, by about its factor
    stiff = toy_scene(friction=1.0, noslip_iterations=0)
    stiff.model.opt.impratio = 10.0
    assert 0.05 * soft < _pushed_box_slide(stiff, 200.0, 100.0) < 0.2 * soft
    # beyond the limit (1.5x) it slides in both
    assert _pushed_box_slide(toy_scene(friction=1.0), 200.0, 330.0) > 0.05


def test_the_scene_steps_its_models_own_time_step():
    scene = toy_scene()
    assert scene.substeps == mjm.MJ_SUBSTEPS
    scene.reset(np.zeros(3))
    scene.model.opt.timestep /= 2  # a finer MuJoCo step: twice the steps per physics step
    assert scene.substeps == 2 * mjm.MJ_SUBSTEPS
    assert scene.physics_step(np.zeros(3)) == "" and scene.mj_steps == 2 * mjm.MJ_SUBSTEPS
    scene.model.opt.timestep *= 1.7  # 1/1440 s × 1.7: 7.06 steps per physics step
    with pytest.raises(ValueError, match="does not divide"):
        scene.physics_step(np.zeros(3))


def test_noslip_iterations_reach_the_model_and_are_checked():
    assert toy_scene().model.opt.noslip_iterations == mjm.NOSLIP_ITERATIONS
    assert toy_scene(noslip_iterations=0).model.opt.noslip_iterations == 0
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="noslip_iterations"):
            toy_scene(noslip_iterations=bad)


# ------------------------------------------------------------------------------------------------------------
# The MuJoCo scene of the real hand against the rapier engine (needs the built extension and the data folder)
# ------------------------------------------------------------------------------------------------------------

BOTTLE = "core-bottle-cf7a79435eb5b1bdb0be98650cd7fb6f"
BOWL = "core-bowl-a73d531b90965199e5f6d587dbc348b5"


@pytest.fixture(scope="module")
def graspm3_root():
    """The GraspM3 sample's folder; skipped without the reference data (failed under DEXWARP_REQUIRE_DATA=1)."""
    return need_data("graspm3", "the GraspM3 sample")


@pytest.fixture(scope="module")
def scenario(graspm3_root):
    # GraspM3 replays of two objects, 4 episodes
    return xc.make_scenario(object_names=[BOTTLE, BOWL], max_episodes=4)


def _far_reset(episode) -> np.ndarray:
    # the episode's reset command moved 0.4 m to +y: the hand cannot touch the object
    cmd = episode.reset_command.copy()
    cmd[1] += 0.4
    return cmd


def test_replays_name_their_trajectory(scenario):
    # 4 episodes over 2 objects: trajectory 0 of each, then trajectory 1 of each
    got = [(scenario.objects.names[e.object_index], e.traj_index) for e in scenario.episodes]
    assert got == [(BOTTLE, 0), (BOWL, 0), (BOTTLE, 1), (BOWL, 1)]
    for e, (name, k) in zip(scenario.episodes, got):
        traj = graspm3.load_trajectories(paths.graspm3_dir() / "trajectories" / f"{name}.npy").canonicalised(
            rewrap=False
        )  # physical
        np.testing.assert_array_equal(e.plan, traj.grasp_seqs[k][1:])
        assert e.scale == float(traj.obj_scale[k])


def test_mujoco_wrist_tracks_its_targets_in_free_space(scenario):
    e = scenario.episodes[0]
    reset = _far_reset(e)
    # 10 cm along x and 5 cm up in 20 control steps, a 0.3 rad yaw, then 10 steps holding the last frame
    plan = np.repeat(reset[None], 30, axis=0)
    ramp = np.minimum(np.arange(1, 31) / 20.0, 1.0)
    plan[:, 0] += 0.10 * ramp
    plan[:, 2] += 0.05 * ramp
    plan[:, 5] += 0.3 * ramp
    scene = scenario.mujoco_scene(e)
    res = mje.run_episode(scene, reset, plan, spawn_min_z=-0.05, rotation=e.rotation, record=True)
    assert res["status"] == 0 and not res["warnings"], res
    assert np.all(res["trace_contact"] == 0)  # the hand never touches the object: no force, no penetration
    palm = res["trace_palm_pose"][1:, :3]
    commanded = plan[:, :3] + np.asarray(scenario.hand_desc["wrist_offset"])
    err = np.linalg.norm(palm - commanded, axis=1)
    assert err.max() < 0.003, err  # moving at up to 0.1 m/s: PD lag of a few tenths of a mm
    assert err[-1] < 1e-4, err[-1]  # at rest: on target
    # the same plan in the rapier engine: the two palms follow the same path
    ep = mje.Episode("free", e.object_index, e.scale, e.rotation, reset, plan, e.mass, e.friction)
    rapier = scenario.engine.rollout(scenario.batch([ep]), record=np.array([True]))
    diff = np.linalg.norm(rapier["trace_palm_pose"][0][:, :3] - res["trace_palm_pose"][:, :3], axis=1)
    assert diff.max() < 0.003, diff


def test_mujoco_contact_trace_reads_the_hand_object_contacts(scenario):
    e = scenario.episodes[1]  # the bowl, trajectory 0: the fingers close on it by plan frame 31
    scene = scenario.mujoco_scene(e)
    min_z = float(graspm3.spawn_min_z(scenario.objects.surface_points[e.object_index], e.rotation, e.scale))
    res = mje.run_episode(scene, e.reset_command, e.plan[:31], spawn_min_z=min_z, rotation=e.rotation, record=True)
    force, depth = res["trace_contact"][-1]
    assert (force, depth) == scene.hand_object_contact()
    # penetration: the deepest signed distance over every (hand geom, object geom) pair, queried directly
    m, d = scene.model, scene.data
    deepest = max(
        -scene.mujoco.mj_geomDistance(m, d, gh, go, 0.01, None) for gh in scene.hand_geoms for go in scene.object_geoms
    )
    assert depth > 1e-3 and depth == pytest.approx(deepest, abs=1e-6)
    # force: positive, and at most the sum of the normal forces of the hand-object contacts (triangle inequality;
    # with elliptic cones a contact's first constraint row is its normal force)
    rows = [
        int(d.contact.efc_address[c])
        for c in range(d.ncon)
        if {scene.geom_is_hand[d.contact.geom1[c]], scene.geom_is_hand[d.contact.geom2[c]]} == {True, False}
        and (scene.geom_is_object[d.contact.geom1[c]] or scene.geom_is_object[d.contact.geom2[c]])
    ]
    assert 1.0 < force <= sum(d.efc_force[r] for r in rows) + 1e-9
    assert res["trace_contact"][0].tolist() == [0.0, 0.0]  # after the warm-up the hand is still away


def test_mujoco_collides_with_the_engines_object_hulls(scenario):
    import mujoco

    budget = scenario.task_config["object"]["hull_budget"]
    for i, oid in enumerate(scenario.engine_ids):
        hulls = scenario.engine.object_hulls(oid)
        assert len(scenario.objects.pieces[i]) == len(hulls)
        for piece, hull in zip(scenario.objects.pieces[i], hulls):
            np.testing.assert_array_equal(piece, hull)
            assert len(hull) <= budget
    e = scenario.episodes[0]
    model = scenario.mujoco_scene(e).model
    for k, hull in enumerate(scenario.objects.pieces[e.object_index]):
        m = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MESH, f"object/{k}")
        # MuJoCo keeps the given hull whole: no vertex dropped by maxhullvert, none inside its own hull
        assert model.mesh_vertnum[m] == len(hull)
        graph_vertnum = model.mesh_graph[model.mesh_graphadr[m]]
        assert graph_vertnum == len(hull)


def test_object_dropped_on_the_table_settles_at_the_rapier_height(scenario):
    episodes = [
        mje.Episode(e.label, e.object_index, e.scale, e.rotation, _far_reset(e), e.plan[:1], e.mass, e.friction)
        for e in scenario.episodes
    ]
    rapier = scenario.engine.rollout(scenario.batch(episodes))
    for i, e in enumerate(episodes):
        res = scenario.run_mujoco(e)
        assert res["status"] == 0, res["status_reason"]
        dz = abs(res["settled_pos"][2] - rapier["settled_pos"][i][2])
        assert dz < 0.002, (e.label, dz)
        # and at the challenge's settle height, table top − min_z (task-spec §2), within 1 mm
        expect = 0.6 - graspm3.spawn_min_z(scenario.objects.surface_points[e.object_index], e.rotation, e.scale)
        assert abs(res["settled_pos"][2] - expect) < 0.001 or np.hypot(*res["settled_pos"][:2]) > 0.005, e.label


def test_compare_counts_agreement_and_position_differences():
    labels = ["a", "b", "c"]
    rapier = {
        "success": np.array([True, False, True]),
        "held": np.array([True, False, False]),
        "status": np.array([0, 0, 1], dtype=np.uint8),
        "status_reason": ["", "", "diverged"],
        "final_obj_pos": np.array([[0, 0, 0.9], [0, 0, 0.65], [5, 5, 5]]),
        "settled_pos": np.array([[0, 0, 0.65], [0, 0, 0.65], [0, 0, 0.65]]),
        "final_lift": np.array([0.25, 0.0, 0.0]),
        "success_step": np.array([50, -1, 40]),
    }

    def mj(success, held, final, status=0):
        return {
            "success": success,
            "held": held,
            "final_obj_pos": np.array(final),
            "status": status,
            "settled_pos": np.array([0, 0, 0.651]),
            "final_lift": 0.0,
            "success_step": -1,
            "status_reason": "",
            "warnings": {},
        }

    report = xc.compare(
        labels, rapier, [mj(True, True, [0, 0.003, 0.9]), mj(True, False, [0, 0, 0.65]), mj(False, False, [0, 0, 0.6])]
    )
    # "c" diverged in rapier, so it counts as failed there whatever its flags say: a agrees, b does not, c does
    assert report["success_agreement"] == pytest.approx(2 / 3)
    assert report["held_agreement"] == pytest.approx(1.0)
    assert report["success_only_mujoco"] == 1 and report["success_only_rapier"] == 0
    assert report["diverged"] == {"rapier": 1, "mujoco": 0}
    # position statistics over the episodes that ran in both: 3 mm and 0 mm
    assert report["final_pos_diff_m"]["max"] == pytest.approx(0.003)
    assert report["final_pos_diff_m"]["median"] == pytest.approx(0.0015)
    assert report["per_episode"][2]["final_pos_diff"] is None
    assert "success agreement: 66.7%" in xc.format_report(report)


def test_agreement_split_counts_each_group():
    rec = lambda r, m: {"rapier": {"success": r}, "mujoco": {"success": m}}  # noqa: E731
    report = {"per_episode": [rec(True, True), rec(True, False), rec(False, False), rec(False, True), rec(True, True)]}
    split = xc.agreement_split(report, [True, True, False, False, False])
    assert split["flagged"] == {"episodes": 2, "success_agreement": 0.5}
    assert split["others"]["episodes"] == 3 and split["others"]["success_agreement"] == pytest.approx(2 / 3)
    assert np.isnan(xc.agreement_split(report, [False] * 5)["flagged"]["success_agreement"])
    with pytest.raises(ValueError, match="flags"):
        xc.agreement_split(report, [True])


def test_has_euler_jump_sees_a_rewrapped_angle():
    plan = np.zeros((5, 12))
    plan[:, 5] = [3.0, 3.1, -3.1, -3.0, -2.9]  # yaw re-wrapped across ±π: a 6.2 rad step between frames 1 and 2
    e = mje.Episode("x", 0, 0.1, np.eye(3), np.zeros(12), plan, 0.02, 20.0)
    assert xc.has_euler_jump(e)
    smooth = plan.copy()
    smooth[:, 5] = [3.0, 3.1, 3.18, 3.28, 3.38]  # the same rotation, unwrapped
    assert not xc.has_euler_jump(mje.Episode("x", 0, 0.1, np.eye(3), np.zeros(12), smooth, 0.02, 20.0))


def test_stacked_trace_pads_a_diverged_episode_with_nan():
    full = {"trace_contact": [np.array([1.0, 0.1])] * 4}
    short = {"trace_contact": [np.array([2.0, 0.2])] * 2}  # diverged after 2 rows
    empty = {"trace_contact": []}  # diverged during the warm-up
    out = xc.stacked_trace([full, short, empty], "trace_contact", 3, 2)
    assert out.shape == (3, 3, 2)
    np.testing.assert_array_equal(out[0], [[1.0, 0.1]] * 3)  # longer than asked: cut
    np.testing.assert_array_equal(out[1, :2], [[2.0, 0.2]] * 2)
    assert np.isnan(out[1, 2]).all() and np.isnan(out[2]).all()


def test_crosscheck_command_on_a_few_episodes(graspm3_root, tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser()
    xc.register(parser.add_subparsers())
    out = tmp_path / "report.json"
    args = parser.parse_args(
        ["crosscheck", "--objects", BOTTLE, "--max-episodes", "3", "--json", str(out), "--no-progress"]
    )
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "success agreement:" in printed and "final object position difference" in printed
    assert "while lifting" in printed and f"MuJoCo noslip iterations: {mjm.NOSLIP_ITERATIONS}" in printed
    report = json.loads(out.read_text())
    assert report["mujoco_noslip_iterations"] == mjm.NOSLIP_ITERATIONS
    assert sum(g["episodes"] for g in report["euler_jump_split"].values()) == 3
    assert report["episodes"] == 3 and len(report["per_episode"]) == 3
    for engine in ("rapier", "mujoco"):
        hold = report["while_lifting"][engine]
        assert set(hold) == {"finger_gap_rad", "hold_force_N", "hold_depth_m"}
        # NaN when that engine lifted none of the three
        assert all(np.isnan(v) or v >= 0 for k, v in hold.items() if k != "finger_gap_rad"), hold
    assert 0.0 <= report["success_agreement"] <= 1.0
    assert report["diverged"]["mujoco"] == 0
    for ep in report["per_episode"]:
        assert ep["episode"].startswith(BOTTLE + "#")
        assert ep["mujoco"]["warnings"] == {}
        # every episode starts from the same settled object in both engines
        assert ep["settled_dz"] is not None and ep["settled_dz"] < 0.002


def test_mujoco_cache_returns_what_a_fresh_run_gives_and_keys_on_what_mujoco_reads(scenario, tmp_path):
    cache = MujocoCache(tmp_path / "mj")
    episode = scenario.episodes[0]
    key = cache.key(scenario, episode, record=True)
    assert cache.get(key) is None and cache.misses == 1
    fresh = scenario.run_mujoco(episode, record=True)
    cache.put(key, fresh)
    back = cache.get(key)
    assert cache.hits == 1 and set(back) == set(fresh)
    for name, value in fresh.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(back[name], value, err_msg=name)
        else:
            assert back[name] == value and type(back[name]) is type(value), name
    # rapier-only settings leave the key alone; what MuJoCo reads changes it
    rapier_only = xc.make_scenario(
        object_names=[BOTTLE, BOWL],
        max_episodes=1,
        config={"contact": {"natural_frequency": 60.0}, "solver": {"pgs_iterations": 8}},
    )
    assert cache.key(rapier_only, rapier_only.episodes[0], record=True) == key
    assert cache.key(scenario, episode, record=False) != key
    assert cache.key(scenario, scenario.episodes[2], record=True) != key  # the bottle's next trajectory
    for config in (
        {"object": {"default_friction": 5.0}},
        {"timing": {"warmup_steps": 60}},
        {"hand_model": {"finger_drive": {"armature": 0.002}}},
    ):
        other = xc.make_scenario(object_names=[BOTTLE, BOWL], max_episodes=1, config=config)
        assert cache.key(other, other.episodes[0], record=True) != key, config
    softer = xc.make_scenario(object_names=[BOTTLE, BOWL], max_episodes=1, noslip_iterations=0)
    assert cache.key(softer, softer.episodes[0], record=True) != key


def test_an_unreadable_mujoco_cache_entry_is_run_again(scenario, tmp_path):
    cache = MujocoCache(tmp_path / "mj")
    key = cache.key(scenario, scenario.episodes[0], record=True)
    cache.path(key).write_bytes(b"not an npz")
    with pytest.warns(UserWarning, match=key):
        assert cache.get(key) is None
    (tmp_path / "file").write_text("")
    with pytest.raises(NotADirectoryError, match="file"):
        MujocoCache(tmp_path / "file")


def test_crosscheck_command_reuses_its_mujoco_cache(graspm3_root, tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser()
    xc.register(parser.add_subparsers())
    reports = []
    for run, config in enumerate(("{}", '{"solver": {"pgs_iterations": 16}}', "{}")):
        out = tmp_path / f"report{run}.json"
        args = parser.parse_args(
            [
                "crosscheck",
                "--objects",
                BOTTLE,
                "--max-episodes",
                "2",
                "--json",
                str(out),
                "--no-progress",
                "--config",
                config,
                "--mujoco-cache",
                str(tmp_path / "mj"),
            ]
        )
        assert args.func(args) == 0
        reports.append(json.loads(out.read_text()))
    assert "MuJoCo cache" in capsys.readouterr().out
    assert [r["mujoco_cache"]["run"] for r in reports] == [2, 0, 0]
    assert [r["mujoco_cache"]["reused"] for r in reports] == [0, 2, 2]
    first, _, again = (dict(r, mujoco_cache=None) for r in reports)
    assert again == first  # a reused MuJoCo run reports exactly what the fresh one did
    assert [e["mujoco"] for e in reports[1]["per_episode"]] == [e["mujoco"] for e in first["per_episode"]]


def test_engine_variant_simulates_what_the_scenarios_engine_does(scenario):
    same, ids = scenario.engine_variant({})
    assert same.task_config() == scenario.task_config
    ours = scenario.engine.rollout(scenario.batch())
    theirs = same.rollout(xc.episode_batch(scenario.episodes, ids))
    for key in ("success", "final_obj_pos", "settled_pos", "steps"):
        np.testing.assert_array_equal(theirs[key], ours[key], err_msg=key)
    other, _ = scenario.engine_variant({"solver": {"pgs_iterations": 48}})
    cfg = other.task_config()
    assert cfg["solver"]["pgs_iterations"] == 48
    assert dict(cfg, solver=None) == dict(scenario.task_config, solver=None)  # the profile and the rest kept
    assert cfg["solver"]["substeps"] == scenario.task_config["solver"]["substeps"]


@pytest.mark.parametrize(
    "gap, touching", [(0.001, True), (0.0019, True), (0.0021, False), (0.005, False), (0.5, False)]
)
def test_touching_means_within_the_touch_distance(gap, touching):
    # The toy hand's 2 cm box beside the 5 cm cube resting on the table, ``gap`` apart along x (touch_distance
    # 2 mm): no contact, so only the distance query decides.
    scene = toy_scene()
    scene.reset(np.array([0.01 + 0.025 + gap, 0.0, 0.0]))
    scene.place_object(np.array([0.0, 0.0, 0.6 + 0.025]), np.array([1.0, 0.0, 0.0, 0.0]))
    assert scene.params.touch_distance == 0.002
    assert len(scene._hand_object_contacts()) == 0
    assert scene.touching_hand() is touching
