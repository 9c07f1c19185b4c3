"""Isaac Gym's object asset facts in the MuJoCo cross-check, read from the engine's task config as the rapier
engine's ``challenge`` profile models them (task.rs ``Quirks``): the object's angular damping and spin cap after
each physics step (``object_asset_damping``), and contacts detected within both shapes' contact offsets that
push only once the geoms touch (``contact_offset_per_shape``). ``physical`` has neither.

Runs on the built-in hand and objects: no reference data needed."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from dexwarp_rs.core import paths
from dexwarp_rs.fidelity import crosscheck as xc
from dexwarp_rs.fidelity import mjepisode as mje
from dexwarp_rs.fidelity import mjmodel as mjm

mujoco = pytest.importorskip("mujoco")

MUG = "mug"  # many pieces: its principal axes are not the body frame's and its com is off the body origin
UNDAMPED = {"quirks": {"object_asset_damping": False}}  # the challenge's model, without the damping


def builtin_scenario(profile: str, config: dict | None = None, obj: str = MUG) -> xc.Scenario:
    return xc.make_scenario(
        hand=str(paths.builtin_hand_urdf()), object_names=[obj], max_episodes=1, profile=profile, config=config
    )


@pytest.fixture(scope="module")
def challenge(no_data) -> xc.Scenario:
    return builtin_scenario("challenge")


@pytest.fixture(scope="module")
def undamped(no_data) -> xc.Scenario:
    return builtin_scenario("challenge", UNDAMPED)


@pytest.fixture(scope="module")
def physical(no_data) -> xc.Scenario:
    return builtin_scenario("physical")


# ------------------------------------------------------------------------------------------------------------
# Angular damping and spin cap
# ------------------------------------------------------------------------------------------------------------


def object_velocity(scene: mje.MujocoScene) -> tuple[np.ndarray, np.ndarray]:
    """(angular velocity, com velocity) of the object in the world frame, by MuJoCo's own kinematics (on a
    copy of the data, so the scene's state is untouched)."""
    m, d = scene.model, copy.copy(scene.data)
    mujoco.mj_forward(m, d)
    v = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, scene.obj_body, v, 0)  # at the com
    return v[:3], v[3:]


def principal_axis(scene: mje.MujocoScene, k: int) -> np.ndarray:
    """The object's k-th principal axis of inertia, in its body frame."""
    axis = np.zeros(3)
    mujoco.mju_rotVecQuat(axis, np.eye(3)[k], scene.model.body_iquat[scene.obj_body])
    return axis


def spinning(scenario: xc.Scenario, omega_body: np.ndarray | None = None, k: int = 0, speed: float = 0.0):
    """The scene of the scenario's episode with the object parked far from the hand, the table and the ground
    (``mjmodel.PARK_POS``), gravity off, spinning at ``omega_body`` (body frame; default ``speed`` about its
    principal axis ``k``) with its com at rest; and the hand's reset targets, to step it with."""
    scene = scenario.mujoco_scene(scenario.episodes[0])
    scene.model.opt.gravity[:] = 0.0  # a free spin: nothing acts on the object
    targets = scenario.engine.joint_targets(scenario.episodes[0].reset_command)
    scene.reset(targets)
    m, d = scene.model, scene.data
    w = speed * principal_axis(scene, k) if omega_body is None else np.asarray(omega_body, dtype=float)
    a = scene.obj_dadr
    rot = d.xmat[scene.obj_body].reshape(3, 3)
    com_offset = d.xipos[scene.obj_body] - d.xpos[scene.obj_body]
    d.qvel[a : a + 3] = -np.cross(rot @ w, com_offset)  # the body origin's velocity with the com at rest
    d.qvel[a + 3 : a + 6] = w
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(object_velocity(scene)[1], 0.0, atol=1e-12)
    assert d.ncon == 0 or not np.any(scene.geom_is_object[d.contact.geom[: d.ncon]])
    return scene, targets


def step(scene: mje.MujocoScene, targets: np.ndarray, n: int = 1) -> None:
    for _ in range(n):
        assert scene.physics_step(targets) == ""


def test_challenge_caps_a_fast_spin_at_the_configured_speed_after_one_step(challenge, undamped, physical):
    cap = challenge.task_config["object"]["max_angular_velocity"]
    assert cap == 64.0 and challenge.task_config["quirks"]["object_asset_damping"]
    # about a principal axis a free spin keeps its speed and axis: capped to exactly the cap in `challenge`
    scene, targets = spinning(challenge, k=2, speed=100.0)
    w0 = object_velocity(scene)[0]
    step(scene, targets)
    w = object_velocity(scene)[0]
    assert np.linalg.norm(w) == pytest.approx(cap, rel=1e-12)
    np.testing.assert_allclose(w / cap, w0 / 100.0, atol=1e-9)
    # and not in `physical`
    scene, targets = spinning(physical, k=2, speed=100.0)
    step(scene, targets)
    assert np.linalg.norm(object_velocity(scene)[0]) == pytest.approx(100.0, rel=1e-9)
    # about any axis: the axis and the com velocity are those of the same step uncapped (the same model)
    omega = np.array([60.0, -70.0, 40.0])
    capped, targets = spinning(challenge, omega)
    free, _ = spinning(undamped, omega)
    step(capped, targets)
    step(free, targets)
    (w, v), (w_free, v_free) = object_velocity(capped), object_velocity(free)
    assert np.linalg.norm(w_free) > 100.0
    assert np.linalg.norm(w) == pytest.approx(cap, rel=1e-12)
    np.testing.assert_allclose(w, w_free * cap / np.linalg.norm(w_free), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v, v_free, atol=1e-12)


def test_challenge_damps_a_free_spin_by_one_over_one_plus_c_dt_per_step(challenge, undamped, physical):
    c = challenge.task_config["object"]["angular_damping"]
    dt = challenge.task_config["timing"]["physics_dt"]
    assert c == 0.5
    n, speed = 6, 10.0  # below the cap
    decay = (1.0 / (1.0 + c * dt)) ** n
    assert speed * (1.0 - decay) > 0.1  # far above the tolerances below
    for k in range(3):
        scene, targets = spinning(challenge, k=k, speed=speed)
        step(scene, targets, n)
        assert np.linalg.norm(object_velocity(scene)[0]) == pytest.approx(speed * decay, rel=1e-9)
        scene, targets = spinning(physical, k=k, speed=speed)
        step(scene, targets, n)
        assert np.linalg.norm(object_velocity(scene)[0]) == pytest.approx(speed, rel=1e-9)
    # about any axis, one step: the undamped step's angular velocity over 1 + c·dt, its com velocity unchanged
    omega = np.array([3.0, -7.0, 4.0])
    damped, targets = spinning(challenge, omega)
    free, _ = spinning(undamped, omega)
    step(damped, targets)
    step(free, targets)
    (w, v), (w_free, v_free) = object_velocity(damped), object_velocity(free)
    np.testing.assert_allclose(w, w_free / (1.0 + c * dt), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(v, v_free, atol=1e-12)


# ------------------------------------------------------------------------------------------------------------
# Contact detection distance
# ------------------------------------------------------------------------------------------------------------


def test_contact_margin_and_gap_are_the_configs_contact_offset_per_shape(challenge, physical):
    offset = challenge.task_config["contact"]["prediction_distance"]
    assert offset == 0.002 and challenge.task_config["quirks"]["contact_offset_per_shape"]
    m = challenge.mujoco_scene(challenge.episodes[0]).model
    (g_margin, g_gap), _ = mjm.detection_margin_gap(offset, mujoco.__version__)
    np.testing.assert_array_equal(m.geom_margin, g_margin)
    np.testing.assert_array_equal(m.geom_gap, g_gap)
    if mjm.detection_margin_gap(1.0, "4.0.1") == mjm.detection_margin_gap(1.0, mujoco.__version__):
        # MuJoCo >= 3.9 sums a pair's geom values: detected within 2 × 2 mm, force below margin 0
        assert np.all(m.geom_margin == 0.0) and np.all(m.geom_gap == offset)
    p = physical.mujoco_scene(physical.episodes[0]).model
    assert np.all(p.geom_margin == 0.0) and np.all(p.geom_gap == 0.0)


def test_explicit_pairs_carry_the_pairs_detection_distance(no_data):
    # a friction rule other than MuJoCo's maximum makes every object pair explicit (mjmodel docstring)
    scenario = builtin_scenario("challenge", {"contact": {"friction_combine": "average"}})
    m = scenario.mujoco_scene(scenario.episodes[0]).model
    assert m.npair > 0
    offset = scenario.task_config["contact"]["prediction_distance"]
    _, (p_margin, p_gap) = mjm.detection_margin_gap(offset, mujoco.__version__)
    np.testing.assert_array_equal(m.pair_margin, p_margin)
    np.testing.assert_array_equal(m.pair_gap, p_gap)


OLD_SEMANTICS = [
    # since 3.9 contacts are detected below margin + gap and push below margin; before, detected below margin
    # and pushed below margin − gap; a pair sums its geoms' values since 3.5 and took the larger before
    ("4.0.1", ((0.0, 0.002), (0.0, 0.004))),
    ("3.9.0", ((0.0, 0.002), (0.0, 0.004))),
    ("3.8.1", ((0.002, 0.002), (0.004, 0.004))),
    ("3.4.0", ((0.004, 0.004), (0.004, 0.004))),
]


@pytest.mark.parametrize("version, expected", OLD_SEMANTICS)
def test_each_mujoco_version_detects_within_4mm_and_pushes_only_once_touching(version, expected):
    np.testing.assert_allclose(np.array(mjm.detection_margin_gap(0.002, version)), np.array(expected), atol=1e-15)


def object_vertices(scene: mje.MujocoScene) -> np.ndarray:
    """The world positions of the object's collision vertices (the points MuJoCo hulls), at the current state."""
    m, d = scene.model, scene.data
    out = []
    for g in scene.object_geoms:
        mesh = m.geom_dataid[g]
        a, n = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
        out.append(m.mesh_vert[a : a + n] @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g])
    return np.vstack(out)


def above_table(scenario: xc.Scenario, clearance: float) -> mje.MujocoScene:
    """The episode's scene with the object's lowest point ``clearance`` above the table top, at rest."""
    scene = scenario.mujoco_scene(scenario.episodes[0])
    e = scenario.episodes[0]
    scene.reset(scenario.engine.joint_targets(e.reset_command))
    quat = mjm.rotation_wxyz(e.rotation)
    pos = np.array([0.0, 0.0, 0.5])
    scene.place_object(pos, quat)
    pos[2] += scene.params.table_top + clearance - object_vertices(scene)[:, 2].min()
    scene.place_object(pos, quat)
    return scene


def object_table_contacts(scene: mje.MujocoScene) -> list:
    table = scene.model.geom("table").id
    d = scene.data
    pairs = [(d.contact[i], d.contact.geom[i]) for i in range(d.ncon)]
    return [c for c, g in pairs if table in g and np.any(scene.geom_is_object[g])]


def test_contacts_form_within_4mm_and_push_only_once_touching(challenge, physical):
    scene = above_table(challenge, 0.003)  # within 2 × 2 mm: contacts, inactive
    contacts = object_table_contacts(scene)
    assert contacts and all(c.efc_address == -1 and 0.0 < c.dist < 0.004 for c in contacts)
    assert not object_table_contacts(above_table(challenge, 0.005))  # beyond: none
    assert not object_table_contacts(above_table(physical, 0.003))  # `physical`: none before touching
    scene = above_table(challenge, -0.0005)  # penetrating: active contacts, as in `physical`
    contacts = object_table_contacts(scene)
    assert contacts and any(c.efc_address >= 0 and c.dist < 0 for c in contacts)


def hand_gap_scene(scenario: xc.Scenario, distance: float) -> mje.MujocoScene:
    """The episode's scene at its reset, with the object translated so that its nearest hand collider is
    ``distance`` away (both convex: moving along their nearest points' segment shortens that distance by the
    step, and no other pair's by more)."""
    scene = scenario.mujoco_scene(scenario.episodes[0])
    e = scenario.episodes[0]
    scene.reset(scenario.engine.joint_targets(e.reset_command))
    quat = mjm.rotation_wxyz(e.rotation)
    pos = scene.palm_pose()[:3] + np.array([0.0, 0.0, -0.15])
    scene.place_object(pos, quat)
    m, d = scene.model, scene.data
    fromto, best = np.zeros(6), (np.inf, np.zeros(6))
    for g_hand in scene.hand_geoms:
        for g_obj in scene.object_geoms:
            dist = mujoco.mj_geomDistance(m, d, g_hand, g_obj, 1.0, fromto)
            if dist < best[0]:
                best = (dist, fromto.copy())
    dist, fromto = best
    assert 0.01 < dist < 1.0
    toward_hand = (fromto[:3] - fromto[3:]) / dist
    scene.place_object(pos + (dist - distance) * toward_hand, quat)
    return scene


def test_a_hand_collider_in_the_detection_gap_does_not_touch_the_object(challenge, physical):
    reach = challenge.task_config["criteria"]["touch_distance"]
    assert reach == 0.002
    scene = hand_gap_scene(challenge, reach + 0.001)
    assert len(scene._hand_object_contacts())  # MuJoCo lists the hand collider 3 mm away ...
    assert not scene.touching_hand()  # ... which is farther than the touch distance
    assert scene.hand_object_contact() == (0.0, 0.0)  # inactive: no force, no penetration
    assert hand_gap_scene(challenge, reach - 0.0005).touching_hand()
    scene = hand_gap_scene(physical, reach + 0.001)
    assert not len(scene._hand_object_contacts()) and not scene.touching_hand()
    assert hand_gap_scene(physical, reach - 0.0005).touching_hand()
