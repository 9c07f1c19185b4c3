"""The MuJoCo side of the cross-check runs the task by the rapier engine's own rules: joint targets, spawn
position, success latch and held rule come from ``_native.Engine``, and the protocol loop that ``run_episode``
restates (reset → steps_before_object → place → warm-up → steps_per_control per frame, latch after each) is
checked against the engine and the rapier rollout on random plans. And the MuJoCo model (built with
``mujoco.MjSpec``) carries the engine's description: masses, inertias, enforced joint ranges, drive gains,
frictions combined by ``engine.combine_friction``, the time step.

Runs on the built-in hand and objects: no reference data needed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dexwarp_rs import _native
from dexwarp_rs.core import paths
from dexwarp_rs.data import graspm3
from dexwarp_rs.fidelity import crosscheck as xc
from dexwarp_rs.fidelity import mjepisode as mje
from dexwarp_rs.fidelity import mjmodel as mjm

BOTTLE = "bottle"
FREE_SPACE_Y = 0.4  # m the reset command is moved along +y: the hand cannot reach the object
SLOW = settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def builtin_scenario(profile: str = "physical", config: dict | None = None) -> xc.Scenario:
    return xc.make_scenario(
        hand=str(paths.builtin_hand_urdf()), object_names=[BOTTLE], max_episodes=1, profile=profile, config=config
    )


@pytest.fixture(scope="module")
def scenario(no_data) -> xc.Scenario:
    return builtin_scenario()


@pytest.fixture(scope="module")
def scene_model(scenario):
    return scenario.mujoco_scene(scenario.episodes[0]).model


def free_space_episode(scenario: xc.Scenario, plan_rows: np.ndarray, label: str = "free") -> mje.Episode:
    """Episode 0 of ``scenario`` with its reset moved out of reach and ``plan_rows`` (L, 12) as offsets added to
    that reset command: the hand moves in free space, the object rests on the table."""
    e = scenario.episodes[0]
    reset = e.reset_command.copy()
    reset[1] += FREE_SPACE_Y
    return mje.Episode(label, e.object_index, e.scale, e.rotation, reset, reset + plan_rows, e.mass, e.friction)


def free_space_offsets(rng: np.random.Generator, length: int) -> np.ndarray:
    """(L, 12) random command offsets that keep the hand out of reach of the object: a few cm and tenths of a
    radian on the wrist, anything on the fingers (the engine clamps them to their limits)."""
    off = np.zeros((length, _native.NUM_COMMANDS))
    w = _native.NUM_WRIST_COMMANDS
    off[:, :3] = rng.uniform(-0.03, 0.03, (length, 3))
    off[:, 3:w] = rng.uniform(-0.2, 0.2, (length, w - 3))
    off[:, w:] = rng.uniform(-0.5, 2.0, (length, _native.NUM_COMMANDS - w))
    return off


# ------------------------------------------------------------------------------------------------------------
# The protocol loop against the engine and the rapier rollout
# ------------------------------------------------------------------------------------------------------------


@SLOW
@given(seed=st.integers(0, 2**32 - 1), length=st.integers(1, 6))
def test_free_space_episodes_take_the_engines_steps_and_score_as_rapier(scenario, seed, length):
    episode = free_space_episode(scenario, free_space_offsets(np.random.default_rng(seed), length))
    rapier = scenario.engine.rollout(scenario.batch([episode]))
    mujoco = scenario.run_mujoco(episode)
    assert rapier["status"][0] == 0 and mujoco["status"] == 0, mujoco["status_reason"]
    assert mujoco["steps"] == scenario.engine.episode_steps(length) == rapier["steps"][0]
    # the object rests in both: no success, not held, no lift beyond the settling wobble
    assert mujoco["success"] == bool(rapier["success"][0]) is False
    assert mujoco["success_step"] == rapier["success_step"][0] == -1
    assert mujoco["held"] == bool(rapier["held"][0]) is False
    assert abs(mujoco["max_lift"] - rapier["max_lift"][0]) < 1e-3


def test_finger_joint_friction_holds_the_fingers_in_both_engines(no_data):
    """Dry joint friction (Drive.friction) is the same bound in both engines: 0.3 N·m of it keeps the fingers of
    a 0.05 N·m drive where the reset put them, in rapier and in MuJoCo, while without it both close them."""
    w = _native.NUM_WRIST_COMMANDS
    off = np.zeros((8, _native.NUM_COMMANDS))
    off[:, w:] = 1.2  # close every finger
    moved = {}
    for friction in (0.0, 0.3):
        sc = builtin_scenario(config={"hand_model": {"finger_drive": {"max_force": 0.05, "friction": friction}}})
        episode = free_space_episode(sc, off)
        rapier = sc.engine.rollout(sc.batch([episode]), record=np.ones(1, dtype=bool))
        mujoco = sc.run_mujoco(episode, record=True)
        q_r = np.asarray(rapier["trace_joint_pos"][0])[:, 6:]
        q_m = np.asarray(mujoco["trace_joint_pos"])[:, 6:]
        moved[friction] = (np.abs(q_r - q_r[0]).max(), np.abs(q_m - q_m[0]).max())
    assert min(moved[0.0]) > 0.3, moved
    assert max(moved[0.3]) < 0.01, moved


# Criteria against the resting bottle (settled at z ≈ 0.632 in both engines), each decided far from its
# threshold: (overrides of `criteria`, whether the resting object counts as a success from control step 0).
CRITERIA = [
    ({}, False),  # the challenge's goal 0.27 m above: no
    ({"goal": [0.0, 0.0, 0.3]}, True),  # goal below, the height rule: yes
    ({"goal": [0.0, 0.0, 0.3], "goal_height_rule": False}, False),  # 0.33 m from the goal, radius 0.12: no
    ({"goal": [0.0, 0.0, 0.7], "goal_radius": 0.2, "goal_height_rule": False}, True),  # within the radius: yes
    ({"goal": [0.0, 0.0, 0.3], "in_box_z_max": 0.5}, False),  # reached, but outside the box: cleared
]


@pytest.mark.parametrize("criteria, expected", CRITERIA)
def test_the_success_latch_agrees_with_rapier_on_a_resting_object(no_data, criteria, expected):
    scenario = builtin_scenario(config={"criteria": criteria})
    episode = free_space_episode(scenario, free_space_offsets(np.random.default_rng(1), 3))
    rapier = scenario.engine.rollout(scenario.batch([episode]))
    mujoco = scenario.run_mujoco(episode)
    assert bool(rapier["success"][0]) == mujoco["success"] == expected
    assert rapier["success_step"][0] == mujoco["success_step"] == (0 if expected else -1)
    # the hand is out of reach in both: not held
    assert bool(rapier["held"][0]) == mujoco["held"] is False


class ScriptedScene(mje.MujocoScene):
    """A scene whose physics is scripted: it records what ``run_episode`` asks of it (reset targets, placement,
    the targets of every physics step) and, after the warm-up, puts the object at ``path[t]`` during plan frame
    t + 1; ``touching`` is what ``touching_hand`` says."""

    def __init__(self, model, engine, path: np.ndarray | None = None, touching: bool = False):
        super().__init__(model, engine)
        self.path, self.touching = path, touching
        self.reset_targets: np.ndarray | None = None
        self.placed: np.ndarray | None = None
        self.step_targets: list[np.ndarray] = []

    def reset(self, joint_targets):
        self.reset_targets = np.array(joint_targets)
        super().reset(joint_targets)

    def place_object(self, pos, quat_wxyz):
        self.placed = np.array(pos)
        super().place_object(pos, quat_wxyz)

    def physics_step(self, targets):
        self.step_targets.append(np.array(targets))
        p = self.params
        k = len(self.step_targets) - p.steps_before_object - p.warmup_steps  # physics steps into the plan
        if self.path is not None and k > 0:
            self.data.qpos[self.obj_qadr : self.obj_qadr + 3] = self.path[(k - 1) // p.steps_per_control]
        return ""

    def touching_hand(self):
        return self.touching


@SLOW
@given(seed=st.integers(0, 2**32 - 1), length=st.integers(1, 5))
def test_the_scene_is_driven_by_the_engines_targets_in_the_protocols_order(scenario, scene_model, seed, length):
    rng = np.random.default_rng(seed)
    reset = rng.uniform(-12.0, 12.0, _native.NUM_COMMANDS)  # beyond every clamp, both ways
    plan = rng.uniform(-12.0, 12.0, (length, _native.NUM_COMMANDS))
    engine, p = scenario.engine, mjm.TaskParams.from_config(scenario.task_config)
    scene = ScriptedScene(scene_model, engine)
    min_z = float(rng.uniform(-0.1, 0.0))
    res = mje.run_episode(scene, reset, plan, spawn_min_z=min_z, rotation=np.eye(3))
    assert res["status"] == 0 and res["steps"] == engine.episode_steps(length)
    np.testing.assert_array_equal(scene.reset_targets, engine.joint_targets(reset))
    np.testing.assert_array_equal(scene.placed, engine.spawn_position(min_z))
    expected = [engine.joint_targets(reset)] * (p.steps_before_object + p.warmup_steps) + [
        t for t in engine.joint_targets(plan) for _ in range(p.steps_per_control)
    ]
    assert len(scene.step_targets) == len(expected)
    np.testing.assert_array_equal(np.array(scene.step_targets), np.array(expected))


def positions(draw_count: int):
    """Object positions where the latch does something: near the goal, above it, on the table, out of the box."""
    near = st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(0.7, 1.1))
    anywhere = st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(0.5, 2.5))
    return st.lists(st.one_of(near, anywhere), min_size=draw_count, max_size=draw_count)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), length=st.integers(1, 8), touching=st.booleans())
def test_run_episode_latches_and_scores_as_the_engine(scenario, scene_model, data, length, touching):
    path = np.array(data.draw(positions(length)), dtype=float)
    engine = scenario.engine
    scene = ScriptedScene(scene_model, engine, path=path, touching=touching)
    min_z = -0.05
    res = mje.run_episode(
        scene,
        np.zeros(_native.NUM_COMMANDS),
        np.zeros((length, _native.NUM_COMMANDS)),
        spawn_min_z=min_z,
        rotation=np.eye(3),
    )
    # the engine's rules, called directly on the same positions
    settled = engine.spawn_position(min_z)
    np.testing.assert_array_equal(res["settled_pos"], settled)
    flags = [bool(engine.update_success(np.array([False]), settled[None])[0])]
    for pos in path:
        flags.append(bool(engine.update_success(np.array([flags[-1]]), pos[None])[0]))
    final_lift = float(path[-1, 2] - settled[2])
    assert res["success"] == flags[-1]
    assert res["success_step"] == (flags.index(True) if any(flags) else -1)
    assert res["max_lift"] == max(0.0, float((path[:, 2] - settled[2]).max()))
    assert res["final_lift"] == final_lift
    assert res["held"] == bool(engine.held(np.array([final_lift]), np.array([touching]))[0])


@settings(max_examples=40, deadline=None)
@given(cmd=st.lists(st.floats(-12.0, 12.0), min_size=12, max_size=12))
def test_engine_targets_follow_the_hands_couplings_and_limits(scenario, cmd):
    # What the scene is driven with, read against the description it is built from: couplings as described,
    # every target inside the range the engine enforces or its wrist target limit.
    desc = scenario.hand_desc
    t = scenario.engine.joint_targets(np.array(cmd))
    assert t.shape == (_native.NUM_JOINTS,) == (len(desc["joints"]),)
    lim = scenario.task_config["hand"]["wrist_target_limit"]
    for i, j in enumerate(desc["joints"]):
        wrist = "action" in j["command"] and j["command"]["action"] < _native.NUM_WRIST_COMMANDS
        lo, hi = (-lim, lim) if wrist else (j["lower"], j["upper"])
        assert lo <= t[i] <= hi, j["name"]
        if "coupled" in j["command"]:
            driver = desc["joints"][j["command"]["coupled"]]
            raw = j["command"]["ratio"] * cmd[driver["command"]["action"]]
            assert t[i] == pytest.approx(np.clip(raw, lo, hi)), j["name"]
    batch = scenario.engine.joint_targets(np.stack([cmd, cmd]))
    np.testing.assert_array_equal(batch, np.stack([t, t]))


# ------------------------------------------------------------------------------------------------------------
# The MuJoCo model carries the engine's description and task config
# ------------------------------------------------------------------------------------------------------------


def _check_model_against_the_engine(scenario: xc.Scenario, noslip: int = mjm.NOSLIP_ITERATIONS) -> None:
    import mujoco

    e = scenario.episodes[0]
    m = scenario.mujoco_scene(e, noslip_iterations=noslip).model
    desc, cfg, engine = scenario.hand_desc, scenario.task_config, scenario.engine
    p = mjm.TaskParams.from_config(cfg)
    assert m.opt.timestep == cfg["timing"]["physics_dt"] / mjm.MJ_SUBSTEPS
    assert m.opt.noslip_iterations == noslip
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -cfg["scene"]["gravity"]])
    # links: masses (the MuJoCo floor only below 1 g), principal inertias, gravity compensated
    for link in desc["links"][1:]:
        b = m.body(f"hand/{link['name']}").id
        assert m.body_mass[b] == max(link["mass"], mjm.MIN_LINK_MASS), link["name"]
        np.testing.assert_allclose(
            np.sort(m.body_inertia[b]),
            np.sort(np.linalg.eigvalsh(link["inertia"])),
            rtol=1e-9,
            atol=1e-15,
            err_msg=link["name"],
        )
        assert m.body_gravcomp[b] == 1.0
    # joints: the ranges the engine enforces, armature, friction, and PD drives with the engine's gains
    for j in desc["joints"]:
        jid = m.joint(f"hand/{j['name']}").id
        assert bool(m.jnt_limited[jid]) == j["limited"], j["name"]
        if j["limited"]:
            np.testing.assert_array_equal(m.jnt_range[jid], [j["lower"], j["upper"]])
        assert m.dof_armature[m.jnt_dofadr[jid]] == j["armature"]
        assert m.dof_frictionloss[m.jnt_dofadr[jid]] == j["friction"]
        a = m.actuator(f"hand/{j['name']}").id
        assert m.actuator_trnid[a, 0] == jid
        assert (m.actuator_gainprm[a, 0], m.actuator_biasprm[a, 1], m.actuator_biasprm[a, 2]) == (
            j["stiffness"],
            -j["stiffness"],
            -j["damping"],
        )
    assert m.nu == len(desc["joints"]) == _native.NUM_JOINTS
    # the object: the episode's mass; frictions as the engine combines them, pair by pair
    assert m.body_mass[m.body("object").id] == pytest.approx(e.mass, rel=1e-12)
    hand_geoms = [g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name.startswith("hand/")]
    pieces = [m.geom(f"object/{k}").id for k in range(len(scenario.objects.pieces[e.object_index]))]
    others = hand_geoms + [m.geom("table").id, m.geom("ground").id]
    assert m.geom_friction[m.geom("table").id, 0] == cfg["scene"]["table_friction"]
    assert m.geom_friction[m.geom("ground").id, 0] == cfg["scene"]["ground_friction"]
    assert all(m.geom_friction[g, 0] == cfg["hand"]["friction"] for g in hand_geoms)
    piece_mu = [
        e.friction if (k == 0 or not p.friction_first_piece_only) else p.other_pieces_friction
        for k in range(len(pieces))
    ]
    expected = {
        frozenset((g1, g2)): engine.combine_friction(mu, m.geom_friction[g2, 0])
        for g1, mu in zip(pieces, piece_mu)
        for g2 in others
    }
    if m.npair:
        got = {
            frozenset((int(a), int(b))): (float(f[0]), float(f[1]))
            for a, b, f in zip(m.pair_geom1, m.pair_geom2, m.pair_friction)
        }
        assert m.npair == len(expected) and got == {k: (v, v) for k, v in expected.items()}
        assert all(m.geom_contype[g] == m.geom_conaffinity[g] == 0 for g in pieces)
    else:  # MuJoCo's own combination, the maximum, is the engine's for every pair
        assert all(max(m.geom_friction[list(k), 0]) == v for k, v in expected.items())
    assert [m.geom_friction[g, 0] for g in pieces] == piece_mu


@pytest.mark.parametrize(
    "profile, config",
    [
        ("physical", None),
        ("challenge", None),
        ("physical", {"contact": {"friction_combine": "average"}}),
        ("challenge", {"contact": {"friction_combine": "min"}}),
        ("challenge", {"hand_model": {"finger_drive": {"friction": 2.0}}}),
    ],
)
def test_the_model_carries_the_engines_description_and_rules(no_data, profile, config):
    _check_model_against_the_engine(builtin_scenario(profile, config))


def test_the_model_takes_the_noslip_sweeps(scenario):
    _check_model_against_the_engine(scenario, noslip=0)


def test_the_spawn_height_rests_the_lowest_surface_point_on_the_table(scenario):
    # The engine's spawn position, with the object's own lowest point: what run_scene places.
    e = scenario.episodes[0]
    min_z = float(graspm3.spawn_min_z(scenario.objects.surface_points[e.object_index], e.rotation, e.scale))
    spawn = scenario.engine.spawn_position(min_z)
    cfg = scenario.task_config
    assert spawn[:2].tolist() == [0.0, 0.0]
    assert spawn[2] + min_z == pytest.approx(cfg["scene"]["table_size"][2] + cfg["object"]["spawn_clearance"])


def test_the_mujoco_cache_keys_on_what_the_engines_rules_read(scenario, tmp_path):
    from dexwarp_rs.fidelity.mujoco_cache import MujocoCache

    cache = MujocoCache(tmp_path / "mj")
    key = cache.key(scenario, scenario.episodes[0], record=False)
    # rapier-only settings: the same MuJoCo episode
    same = builtin_scenario(config={"contact": {"natural_frequency": 60.0}, "solver": {"pgs_iterations": 8}})
    assert cache.key(same, same.episodes[0], record=False) == key
    # what reaches MuJoCo through the engine's rules: the latch and held criteria, the friction rule, the
    # target clamps, the spawn clearance
    for config in (
        {"criteria": {"goal_radius": 0.05}},
        {"criteria": {"held_min_lift": 0.1}},
        {"contact": {"friction_combine": "average"}},
        {"hand": {"wrist_target_limit": 0.1}},
        {"object": {"spawn_clearance": 0.01}},
    ):
        other = builtin_scenario(config=config)
        assert cache.key(other, other.episodes[0], record=False) != key, config
