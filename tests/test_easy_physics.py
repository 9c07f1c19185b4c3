"""The easy track's and training's mass and friction have one source, the engine's TaskConfig
(`object.default_mass` / `default_friction`): a task config override moves what `dexwarp train`, `dexwarp eval`
and the Gymnasium task simulate, and `train.mass` / `evaluate.easy_mass` (set) still override it."""

import copy
import json

import numpy as np
import pytest
import torch

from _support import write_test_demo
from dexwarp_rs import cli
from dexwarp_rs.core import engine as engine_mod
from dexwarp_rs.core.config import EncoderConfig, PolicyConfig, PretrainConfig, RunConfig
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
