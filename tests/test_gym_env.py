"""The Gymnasium environments: Gymnasium's checker (single env), and for the vector env its spaces, shapes and
dtypes, seeded determinism, same-step autoreset, training's sampling and the training code path (built-in
assets, a few episodes)."""

import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")  # the `gym` extra (in `dev`)

from gymnasium.utils import seeding  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

from dexwarp_rs.core.config import POSE_OBS_DIM, PolicyConfig, RunConfig  # noqa: E402
from dexwarp_rs.data import episodes  # noqa: E402
from dexwarp_rs.learn import gym_env  # noqa: E402
from dexwarp_rs.learn.encoder import EmbeddingCache  # noqa: E402
from dexwarp_rs.learn.policy import WarpPolicy  # noqa: E402

torch.set_num_threads(1)

OBJECTS = ("ball_8", "box_cube_6")
HELD_OUT = ("cyl_can_12",)
N = 3


def small_config() -> RunConfig:
    cfg = RunConfig()  # the built-in hand, demo and encoder
    cfg.train.objects, cfg.train.held_out = OBJECTS, HELD_OUT
    cfg.train.envs_per_object = 1
    cfg.train.rotate_every = 1
    return cfg.validate()


@pytest.fixture(scope="module")
def venv():
    env = gym_env.WarpVectorEnv(N, small_config())
    yield env
    env.close()


@pytest.fixture(scope="module")
def single():
    return gym_env.WarpEnv(small_config())


def test_import_dexwarp_does_not_import_gymnasium():
    code = "import sys, dexwarp_rs, dexwarp_rs.cli; dexwarp_rs.cli.build_parser(); print('gymnasium' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_single_env_passes_gymnasium_checker(single):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(single, skip_render_check=True)  # no render modes
    # the only warnings allowed: the observation's positions and embedding are unbounded (they are)
    unexpected = [
        str(w.message)
        for w in caught
        if "Box observation space" not in str(w.message) or "infinity" not in str(w.message)
    ]
    assert unexpected == []
    obs, info = single.reset(seed=0)
    assert (
        obs.shape == (POSE_OBS_DIM + single.task.setup.encoder.latent_dim,)
        and obs.dtype == np.float64
        and obs in single.observation_space
    )
    assert info["object"] in OBJECTS
    final, reward, terminated, truncated, info = single.step(np.zeros(12))
    np.testing.assert_array_equal(final, obs)  # the episode's one observation
    assert terminated is True and truncated is False
    assert isinstance(info["success"], bool) and isinstance(info["held"], bool)
    assert reward == float(info["success"] and info["held"])  # train.reward = success_and_held
    with pytest.raises(RuntimeError, match="call reset"):
        single.step(np.zeros(12))


def test_single_env_is_a_sub_environment_of_the_vector_env(single, venv):
    """WarpEnv seeded s + i draws and observes what WarpVectorEnv seeded s gives sub-environment i."""
    vobs, vinfo = venv.reset(seed=10)
    for i in range(N):
        obs, info = single.reset(seed=10 + i)
        assert (info["object"], info["trajectory"]) == (vinfo["object"][i], vinfo["trajectory"][i])
        np.testing.assert_array_equal(obs, vobs[i])


def test_vector_spaces_shapes_and_dtypes(venv):
    dim = POSE_OBS_DIM + venv.task.setup.encoder.latent_dim
    assert venv.num_envs == N and venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert venv.single_observation_space.shape == (dim,) and venv.observation_space.shape == (N, dim)
    assert venv.single_action_space.shape == (12,) and venv.action_space.shape == (N, 12)
    assert np.all(venv.single_action_space.low == -1) and np.all(venv.single_action_space.high == 1)
    obs, info = venv.reset(seed=1)
    assert obs.shape == (N, dim) and obs.dtype == np.float64 and obs in venv.observation_space
    assert info["object"].shape == (N,) and set(info["object"]) <= set(OBJECTS) and info["_object"].all()
    # the observation is what the policy takes: pose (14) and embedding (D)
    policy = WarpPolicy(PolicyConfig(hidden_sizes=(16,), projection_dim=4), dim - POSE_OBS_DIM)
    x = torch.as_tensor(obs, dtype=torch.float32)
    actions = policy.mean_action(x[:, :POSE_OBS_DIM], x[:, POSE_OBS_DIM:]).double().numpy()
    obs2, reward, terminated, truncated, info = venv.step(actions)
    assert obs2.shape == (N, dim) and obs2.dtype == np.float64 and obs2 in venv.observation_space
    assert reward.shape == (N,) and reward.dtype == np.float64
    assert terminated.dtype == bool and terminated.all() and truncated.dtype == bool and not truncated.any()
    for key in ("success", "held", "diverged"):
        assert info[key].shape == (N,) and info[key].dtype == bool and info[f"_{key}"].all()


def test_vector_env_is_deterministic_under_a_seed(venv):
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (N, 12))
    runs = []
    for _ in range(2):
        obs, info = venv.reset(seed=5)
        runs.append((obs, info, *venv.step(actions)))
    (o1, i1, n1, r1, _, _, s1), (o2, i2, n2, r2, _, _, s2) = runs
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(n1, n2)
    np.testing.assert_array_equal(r1, r2)
    for key in ("object", "trajectory", "success", "held", "max_lift"):
        np.testing.assert_array_equal(s1[key], s2[key])
    assert list(i1["object"]) == list(i2["object"])
    # other seeds draw other episodes
    drawn = {tuple(zip(info["object"], info["trajectory"])) for info in (venv.reset(seed=s)[1] for s in range(4))}
    assert len(drawn) > 1


def test_same_step_autoreset_and_the_training_code_path(venv):
    obs0, info0 = venv.reset(seed=2)
    episodes0 = list(zip(info0["object"], info0["trajectory"].tolist()))
    # sub-env i draws from its own generator seeded 2 + i: (object, trajectory) uniformly from the split
    rngs = [seeding.np_random(2 + i)[0] for i in range(N)]
    assert episodes0 == [venv.task.sample(rng) for rng in rngs]
    actions = np.full((N, 12), 0.1)
    obs1, reward, terminated, truncated, info = venv.step(actions)
    assert terminated.all() and not truncated.any()
    # the ended episodes: their observation and outcome under final_*; the returned obs are new episodes'
    assert info["_final_obs"].all() and info["_final_info"].all()
    for i in range(N):
        np.testing.assert_array_equal(info["final_obs"][i], obs0[i])
    final = info["final_info"]
    assert list(zip(final["object"], final["trajectory"].tolist())) == episodes0
    episodes1 = list(zip(info["object"], info["trajectory"].tolist()))
    assert episodes1 == [venv.task.sample(rng) for rng in rngs]  # each generator's next draw
    for key in ("success", "held", "diverged"):
        np.testing.assert_array_equal(info[key], final[key])
    np.testing.assert_array_equal(reward, (final["success"] & final["held"]).astype(float))
    # the new observations are those episodes' (the engine is deterministic)
    again, _ = venv.reset(options={"episodes": episodes1})
    np.testing.assert_array_equal(again, obs1)
    # and the environment is the training path: episodes.observe / episodes.replay of the same episodes
    setup = venv.task.setup
    observed = episodes.observe(setup.engine, setup.data, setup.object_ids, episodes0, 0.02, 20.0)
    np.testing.assert_allclose(obs0[:, :POSE_OBS_DIM], observed.pose, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(
        obs0[:, POSE_OBS_DIM:], EmbeddingCache(setup.encoder, setup.data)(episodes0).double().numpy()
    )
    result = episodes.replay(setup.engine, setup.demo, observed, actions)
    np.testing.assert_array_equal(episodes.episode_reward(result, "success_and_held"), reward)
    np.testing.assert_array_equal(np.asarray(result["max_lift"]), final["max_lift"])


def test_schedule_sampling_is_dexwarp_trains_episode_list():
    cfg = small_config()
    env = gym_env.WarpVectorEnv(None, cfg, sampling="schedule")  # None: train's batch, 2 objects × 1 env
    counts = {n: env.task.setup.data.trajectory_count(n) for n in OBJECTS}

    def expected(it):
        return episodes.episode_schedule(OBJECTS, counts, it, 1, cfg.train.rotate_every, cfg.train.trajectory_pool)

    _, info = env.reset(seed=0)
    assert env.num_envs == 2 and list(zip(info["object"], info["trajectory"].tolist())) == expected(0)
    _, _, _, _, info = env.step(np.zeros((2, 12)))
    assert list(zip(info["object"], info["trajectory"].tolist())) == expected(1)  # one iteration per step
    _, info = env.reset(options={"iteration": 7})
    assert list(zip(info["object"], info["trajectory"].tolist())) == expected(7)
    with pytest.raises(ValueError, match="num_envs: sampling='schedule'"):
        gym_env.WarpVectorEnv(5, cfg, sampling="schedule")


def test_hard_physics_draws_per_episode(venv):
    venv.task.physics = "hard"  # the hard evaluation track's ranges, drawn from each sub-env's generator
    try:
        _, info = venv.reset(seed=3)
        _, again = venv.reset(seed=3)
    finally:
        venv.task.physics = "train"
    lo, hi = venv.task.cfg.evaluate.hard_mass_range
    assert np.all((lo <= info["mass"]) & (info["mass"] <= hi)) and len(set(info["mass"])) == N
    np.testing.assert_array_equal(info["mass"], again["mass"])
    np.testing.assert_array_equal(venv.reset(seed=3)[1]["mass"], np.full(N, 0.02))  # training physics


def test_bad_input_names_the_field(venv):
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions: expected shape \(3, 12\)"):
        venv.step(np.zeros((2, 12)))
    with pytest.raises(ValueError, match=r"actions: outside \[-1, 1\] in episodes \[1\]"):
        venv.step(np.array([[0.0] * 12, [0.0] * 11 + [1.5], [0.0] * 12]))
    with pytest.raises(ValueError, match="actions: non-finite"):
        venv.step(np.full((N, 12), np.nan))
    with pytest.raises(ValueError, match="options\\['episodes'\\]: object 'cyl_can_12' is not in the 'train' split"):
        venv.reset(options={"episodes": [("cyl_can_12", 0)] * N})
    with pytest.raises(ValueError, match="options\\['episodes'\\]: trajectory 99999"):
        venv.reset(options={"episodes": [("ball_8", 99999)] * N})
    with pytest.raises(ValueError, match="options: unknown keys \\['bogus'\\]"):
        venv.reset(options={"bogus": 1})
    with pytest.raises(ValueError, match="seed: expected None, an int or 3 ints"):
        venv.reset(seed=[1, 2])
    for kwargs, field in (
        ({"num_envs": 0}, "num_envs"),
        ({"sampling": "random"}, "sampling"),
        ({"split": "test"}, "split"),
        ({"physics": "moon"}, "physics"),
    ):
        with pytest.raises(ValueError, match=field):
            gym_env.WarpVectorEnv(config=small_config(), **{"num_envs": 2, **kwargs})


def test_registered_with_gymnasium():
    env = gym.make_vec(gym_env.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", config=small_config())
    assert isinstance(env.unwrapped, gym_env.WarpVectorEnv) and env.num_envs == 2
    assert gym.spec(gym_env.ENV_ID).entry_point == "dexwarp_rs.learn.gym_env:WarpEnv"
    env.close()
