"""The easy track's and training's mass and friction have one source, the engine's TaskConfig
(`object.default_mass` / `default_friction`): a task config override moves what `dexwarp train`, `dexwarp eval`
and the Gymnasium task simulate, and `train.mass` / `evaluate.easy_mass` (set) still override it.
`train.dynamics` ("hard", "mix") draws training episodes' physics from the hard track's ranges instead, from
(seed, iteration, rank) alone, so that a resumed run draws what the uninterrupted one would have."""

import copy
import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from _support import write_test_demo
from dexwarp_rs import cli
from dexwarp_rs.core import engine as engine_mod
from dexwarp_rs.core.config import ConfigError, EncoderConfig, PolicyConfig, PretrainConfig, RunConfig
from dexwarp_rs.data import episodes, objects
from dexwarp_rs.learn import evaluate as evaluate_mod
from dexwarp_rs.learn import train
from dexwarp_rs.learn.checkpoint import CHECKPOINT_FILE, load_checkpoint

torch.set_num_threads(1)

OVERRIDE = {"object": {"default_mass": 0.05, "default_friction": 7.0}}


def _spy(monkeypatch, module) -> list[tuple[np.ndarray, np.ndarray]]:
    """Record the (mass, friction) arrays of every batch `module` observes."""
    seen = []

    def observe(engine, data, ids, eps, mass, friction, **kwargs):
        out = episodes.observe(engine, data, ids, eps, mass, friction, **kwargs)
        seen.append((out.batch["mass"].copy(), out.batch["friction"].copy()))
        return out

    monkeypatch.setattr(module, "observe", observe)
    return seen


@pytest.fixture(scope="module")
def base_config(tmp_path_factory):
    root = tmp_path_factory.mktemp("physics")
    from dexwarp_rs.learn.encoder import pretrain, save_encoder

    enc_cfg = EncoderConfig(num_points=64, point_mlp=(16, 32), decoder_hidden=(32,))
    clouds = list(objects.builtin(["ball_8"]).surface_points)
    model, _ = pretrain(clouds, enc_cfg, PretrainConfig(epochs=1, batch_size=1), progress=False)
    cfg = RunConfig()
    cfg.encoder = enc_cfg
    cfg.policy = PolicyConfig(hidden_sizes=(16,), projection_dim=4)
    cfg.ppo.epochs, cfg.ppo.minibatches = 1, 1
    cfg.train.objects = ("ball_8",)
    cfg.train.envs_per_object, cfg.train.iterations = 2, 1
    cfg.train.encoder = str(save_encoder(root / "encoder", model, {}))
    cfg.train.demo = str(write_test_demo(root / "demo.json"))
    (root / "task.json").write_text(json.dumps(OVERRIDE))
    return root, cfg


@pytest.fixture
def config(base_config):
    root, cfg = base_config
    return root, copy.deepcopy(cfg)  # each test changes its own


def test_the_engines_defaults_are_the_easy_track():
    engine, _ = engine_mod.make_engine()
    assert engine_mod.easy_physics(engine) == (0.02, 20.0)
    assert engine_mod.easy_physics(engine, 0.1, None) == (0.1, 20.0)
    moved, _ = engine_mod.make_engine(None, OVERRIDE)
    assert engine_mod.easy_physics(moved) == (0.05, 7.0)


def test_a_task_config_override_moves_train_and_eval(config, tmp_path, monkeypatch):
    root, cfg = config
    cfg.train.task_config = str(root / "task.json")
    cfg.train.out_dir = str(tmp_path / "run")
    trained = _spy(monkeypatch, train)
    trainer = train.Trainer(cfg, progress=False)
    trainer.run()
    assert (trainer.mass, trainer.friction) == (0.05, 7.0) and trained
    for mass, friction in trained:
        assert np.all(mass == 0.05) and np.all(friction == 7.0)
    ckpt_path = tmp_path / "run" / CHECKPOINT_FILE
    ckpt = load_checkpoint(ckpt_path)
    assert ckpt["task_config"] == OVERRIDE

    # eval: the physics the checkpoint was trained with, unless --task-config says otherwise
    evaluated = _spy(monkeypatch, evaluate_mod)
    args = [
        "eval",
        "--checkpoint",
        str(ckpt_path),
        "--track",
        "easy",
        "--max-trajectories",
        "1",
        "--no-baseline",
        "--quiet",
    ]
    assert cli.main([*args, "--out", str(tmp_path / "e1")]) == 0
    report = json.loads((tmp_path / "e1" / "eval.json").read_text())
    assert report["easy_physics"] == {"mass": 0.05, "friction": 7.0} and report["task_config"] == OVERRIDE
    assert evaluated and all(np.all(m == 0.05) and np.all(f == 7.0) for m, f in evaluated)
    (tmp_path / "heavier.json").write_text(json.dumps({"object": {"default_mass": 0.08}}))
    evaluated.clear()
    assert cli.main([*args, "--out", str(tmp_path / "e2"), "--task-config", str(tmp_path / "heavier.json")]) == 0
    assert all(np.all(m == 0.08) and np.all(f == 20.0) for m, f in evaluated)

    # the run config's numbers, when set, win over the engine's
    cfg.train.mass = 0.03
    trained.clear()
    cfg.train.out_dir = str(tmp_path / "run2")
    train.Trainer(cfg, progress=False).run()
    assert trained and all(np.all(m == 0.03) and np.all(f == 7.0) for m, f in trained)


def test_the_gym_task_trains_on_the_engines_physics(config):
    pytest.importorskip("gymnasium")
    from dexwarp_rs.learn.gym_env import WarpTask

    root, cfg = config
    cfg.train.task_config = str(root / "task.json")
    task = WarpTask(cfg)
    mass, friction = task.physics_of([np.random.default_rng(0)] * 3)
    assert np.all(mass == 0.05) and np.all(friction == 7.0)


def test_a_task_config_may_not_set_the_profile(config, tmp_path):
    root, cfg = config
    (tmp_path / "p.json").write_text(json.dumps({"profile": "challenge"}))
    cfg.train.task_config = str(tmp_path / "p.json")
    with pytest.raises(ValueError, match="train.profile"):
        train.setup_run(cfg)
    (tmp_path / "bad.json").write_text("[1, 2]")
    cfg.train.task_config = str(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="bad.json.*JSON object"):
        train.setup_run(cfg)


# --- dynamics randomisation (train.dynamics) -----------------------------------------------------------------
HARD_M, HARD_F = (0.02, 0.2), (1.0, 20.0)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 300),
    share=st.floats(0.0, 1.0),
    easy=st.tuples(st.floats(0.001, 1.0), st.floats(0.1, 50.0)),
)
def test_training_physics_draws_each_episode_from_its_track(seed, n, share, easy):
    def draw(dynamics):
        return episodes.training_physics(np.random.default_rng(seed), n, dynamics, share, easy, HARD_M, HARD_F)

    mass, friction = draw("easy")
    assert np.all(mass == easy[0]) and np.all(friction == easy[1])
    # "hard": exactly the hard track's sampling (mass first, then friction) of an independent generator
    mass, friction = draw("hard")
    ref = np.random.default_rng(seed)
    assert np.array_equal(mass, ref.uniform(*HARD_M, size=n)) and np.array_equal(friction, ref.uniform(*HARD_F, size=n))
    # "mix": each episode is either all easy or a hard draw, the mask from the generator's first n uniforms
    mass, friction = draw("mix")
    ref = np.random.default_rng(seed)
    hard = ref.random(n) < share
    m, f = ref.uniform(*HARD_M, size=n), ref.uniform(*HARD_F, size=n)
    assert np.array_equal(mass, np.where(hard, m, easy[0])) and np.array_equal(friction, np.where(hard, f, easy[1]))
    assert mass.shape == friction.shape == (n,)


def test_mix_draws_about_its_share_and_the_extremes_are_the_pure_tracks():
    def draw(share, n=4000):
        return episodes.training_physics(np.random.default_rng(1), n, "mix", share, (0.5, 50.0), HARD_M, HARD_F)

    mass, _ = draw(0.3)
    assert abs(np.mean(mass != 0.5) - 0.3) < 0.03  # binomial sd 0.007
    assert np.all(draw(0.0)[0] == 0.5)
    assert np.all((draw(1.0)[0] >= HARD_M[0]) & (draw(1.0)[0] < HARD_M[1]))
    with pytest.raises(ValueError, match="dynamics: 'medium'"):
        episodes.training_physics(np.random.default_rng(0), 3, "medium", 0.5, (0.02, 20.0), HARD_M, HARD_F)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("dynamics", "medium", r"train.dynamics: 'medium' is not one of \['easy', 'hard', 'mix'\]"),
        ("hard_share", 1.5, r"train.hard_share: expected a number in \[0, 1\], got 1.5"),
        ("hard_share", float("nan"), r"train.hard_share: expected a number in \[0, 1\], got nan"),
        ("hard_share", True, r"train.hard_share: expected a number in \[0, 1\], got True"),
    ],
)
def test_bad_dynamics_settings_name_the_field(field, value, match):
    cfg = RunConfig()
    setattr(cfg.train, field, value)
    with pytest.raises(ConfigError, match=match):
        cfg.validate()


def test_dynamics_round_trip_through_the_toml_config(tmp_path):
    from dexwarp_rs.core.config import load_config

    cfg = RunConfig()
    cfg.train.dynamics, cfg.train.hard_share = "mix", 0.25
    (tmp_path / "run.toml").write_text(cfg.to_toml())
    back = load_config(tmp_path / "run.toml")
    assert (back.train.dynamics, back.train.hard_share) == ("mix", 0.25)
    (tmp_path / "bad.toml").write_text('[train]\ndynamics = "harder"\n')
    with pytest.raises(ConfigError, match=r"bad.toml.*train.dynamics: 'harder'"):
        load_config(tmp_path / "bad.toml")


def test_hard_training_draws_per_episode_and_a_resumed_run_draws_the_same(config, tmp_path, monkeypatch):
    root, cfg = config
    cfg.train.dynamics, cfg.train.iterations, cfg.train.checkpoint_every = "hard", 2, 1
    cfg.train.out_dir = str(tmp_path / "run")
    trained = _spy(monkeypatch, train)
    train.Trainer(cfg, progress=False).run()
    assert len(trained) == 2
    (m0, f0), (m1, f1) = trained
    for m, f in trained:
        assert np.all((m >= HARD_M[0]) & (m < HARD_M[1])) and np.all((f >= HARD_F[0]) & (f < HARD_F[1]))
        assert len(set(m)) == len(m)  # a draw per episode
    assert not np.array_equal(m0, m1)  # and per iteration

    # Resume from the checkpoint of iteration 1: iteration 2's draws are the uninterrupted run's.
    trained.clear()
    cfg1 = copy.deepcopy(cfg)
    cfg1.train.iterations, cfg1.train.out_dir = 1, str(tmp_path / "first")
    train.Trainer(cfg1, progress=False).run()
    ckpt = load_checkpoint(tmp_path / "first" / CHECKPOINT_FILE)
    resumed_cfg = RunConfig.from_dict(ckpt["config"])
    resumed_cfg.train.iterations = 2
    train.Trainer(resumed_cfg, resume=ckpt, progress=False).run()
    assert len(trained) == 2
    assert np.array_equal(trained[0][0], m0) and np.array_equal(trained[1][0], m1)
    assert np.array_equal(trained[1][1], f1)


def test_the_gym_task_draws_its_training_physics_under_dynamics(config):
    pytest.importorskip("gymnasium")
    from dexwarp_rs.learn.gym_env import WarpTask

    root, cfg = config
    cfg.train.dynamics = "hard"
    task = WarpTask(cfg)
    rngs = [np.random.default_rng(s) for s in (3, 4)]
    mass, friction = task.physics_of(rngs)
    for i, s in enumerate((3, 4)):
        ref = np.random.default_rng(s)
        assert mass[i] == ref.uniform(*HARD_M) and friction[i] == ref.uniform(*HARD_F)
