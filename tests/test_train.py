"""`dexwarp train`: episode schedule, rewards, checkpoints, outputs and exact resumption (real engine, tiny run)."""

import copy
import csv
import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from _support import absolute_paths, write_test_demo
from dexwarp_rs.core import paths
from dexwarp_rs.core.config import ConfigError, EncoderConfig, PolicyConfig, PPOConfig, PretrainConfig, RunConfig
from dexwarp_rs.data.episodes import episode_reward, episode_schedule, held_out_split, load_training_data
from dexwarp_rs.learn import train
from dexwarp_rs.learn.checkpoint import CHECKPOINT_FILE, demo_from_record, load_checkpoint, recorded_file
from dexwarp_rs.learn.encoder import pretrain, save_encoder
from dexwarp_rs.learn.policy import WarpPolicy
from dexwarp_rs.learn.train import CSV_FIELDS, Trainer, _cli_config

torch.set_num_threads(1)

TRAIN_OBJECTS = ("ball_8", "box_cube_6")
HELD_OUT = ("cyl_can_12",)
TIMING = {"sim_seconds", "learn_seconds", "episodes_per_second"}


# ------------------------------------------------------------------------------------------------
# Pure pieces
# ------------------------------------------------------------------------------------------------
def test_schedule_rotates_every_k_iterations_and_covers_the_pool():
    counts = {"a": 5, "b": 3}
    first = episode_schedule(("a", "b"), counts, 0, envs_per_object=2, rotate_every=4, pool=0)
    assert first == [("a", 0), ("a", 1), ("b", 0), ("b", 1)]
    # constant inside a rotation window
    for it in range(1, 4):
        assert episode_schedule(("a", "b"), counts, it, 2, 4, 0) == first
    # the next window moves every env on by E indices (mod the object's count)
    assert episode_schedule(("a", "b"), counts, 4, 2, 4, 0) == [("a", 2), ("a", 3), ("b", 2), ("b", 0)]
    seen = {("a", t) for w in range(5) for name, t in episode_schedule(("a",), counts, 4 * w, 2, 4, 0)}
    assert seen == {("a", t) for t in range(5)}
    # a pool restricts the indices used (the paper's stage 1: indices 0–3)
    used = {t for w in range(10) for _, t in episode_schedule(("a",), counts, w, 3, 1, 2)}
    assert used == {0, 1}


def test_held_out_split_is_seeded_by_object():
    names = [f"obj{i:02d}" for i in range(60)]
    assert held_out_split(names, 4, -1) == tuple(names[-4:])  # -1: the last names sorted
    a = held_out_split(names, 12, 0)
    assert len(a) == len(set(a)) == 12 and set(a) <= set(names) and list(a) == sorted(a)
    assert held_out_split(list(reversed(names)), 12, 0) == a  # the order the names come in does not matter
    assert held_out_split(names, 12, 1) != a and held_out_split(names, 12, 0) == a
    assert a != tuple(names[-12:])


def test_demo_hand_is_found_on_another_machine():
    assert (
        Path(paths.locate_hand("built-in hand (/elsewhere/assets/hand/o6_builtin.urdf)")) == paths.builtin_hand_urdf()
    )
    # a file that exists is used as named
    assert Path(paths.locate_hand(f"user URDF ({paths.builtin_hand_urdf()})")) == paths.builtin_hand_urdf()
    assert paths.locate_hand("user URDF (/elsewhere/my_hand.urdf)") is None  # a user's file that is gone: no guess


def test_episode_reward_kinds_and_divergence():
    result = {
        "success": np.array([True, True, False, False, True]),
        "held": np.array([True, False, True, False, True]),
        "status": np.array([0, 0, 0, 0, 1], dtype=np.uint8),
    }
    np.testing.assert_array_equal(episode_reward(result, "success_and_held"), [1, 0, 0, 0, 0])
    np.testing.assert_array_equal(episode_reward(result, "success"), [1, 1, 0, 0, 0])
    np.testing.assert_array_equal(episode_reward(result, "held"), [1, 0, 1, 0, 0])


def test_training_data_split_and_errors():
    d = load_training_data("", "", TRAIN_OBJECTS, HELD_OUT)
    assert d.train == TRAIN_OBJECTS and d.held_out == HELD_OUT
    assert set(d.objects.names) == set(TRAIN_OBJECTS + HELD_OUT)
    for name in d.objects.names:
        b = d.trajectory_count(name)
        assert b >= 1 and d.reset_command[name].shape == (b, 12) and d.rotation[name].shape == (b, 3, 3)
    every = load_training_data("", "", (), held_out_count=4)  # the default split of `dexwarp train`
    names = sorted(every.objects.names)
    assert every.held_out == tuple(names[-4:]) and set(every.train) == set(names[:-4])
    seeded = load_training_data("", "", (), held_out_count=4, split_seed=3)
    assert seeded.held_out == held_out_split(names, 4, 3) and set(seeded.train) == set(names) - set(seeded.held_out)
    assert load_training_data("", "", TRAIN_OBJECTS, held_out_count=4).held_out == ()  # explicit list: as given
    with pytest.raises(ValueError, match=r"objects: no trajectory file .* \['no_such_object'\]"):
        load_training_data("", "", ("no_such_object",))
    with pytest.raises(ValueError, match="held_out_count"):
        load_training_data("", "", (), held_out_count=10**6)
    with pytest.raises(FileNotFoundError, match="trajectories folder does not exist"):
        load_training_data("", "/nonexistent/trajectories")


# ------------------------------------------------------------------------------------------------
# A tiny real run
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def demo_path(tmp_path_factory):
    return write_test_demo(tmp_path_factory.mktemp("demo") / "demo.json")


@pytest.fixture(scope="module")
def encoder_path(tmp_path_factory, demo_path):
    """A small encoder pretrained for a few epochs on two clouds (its quality is irrelevant here)."""
    from dexwarp_rs.data import objects

    cfg = EncoderConfig(num_points=64, point_mlp=(16, 32), decoder_hidden=(32,))
    clouds = list(objects.builtin(list(TRAIN_OBJECTS)).surface_points)
    model, result = pretrain(clouds, cfg, PretrainConfig(epochs=2, batch_size=2), progress=False)
    out = tmp_path_factory.mktemp("encoder")
    return save_encoder(out, model, {"epochs": result["epochs"]}), cfg, demo_path


def tiny_config(out_dir: Path, encoder: tuple[Path, EncoderConfig, Path], iterations: int) -> RunConfig:
    cfg = RunConfig()
    cfg.encoder = encoder[1]
    cfg.policy = PolicyConfig(hidden_sizes=(32, 32), projection_dim=8)
    cfg.ppo = PPOConfig(epochs=2, minibatches=2)
    cfg.train.objects = TRAIN_OBJECTS
    cfg.train.held_out = HELD_OUT
    cfg.train.envs_per_object = 2
    cfg.train.rotate_every = 1
    cfg.train.iterations = iterations
    cfg.train.checkpoint_every = 1
    cfg.train.encoder = str(encoder[0])
    cfg.train.demo = str(encoder[2])
    cfg.train.out_dir = str(out_dir)
    return cfg.validate()


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory, encoder_path):
    out = tmp_path_factory.mktemp("full")
    trainer = Trainer(tiny_config(out, encoder_path, 4), progress=False)
    history = trainer.run()
    return out, trainer, history


def test_run_writes_its_outputs(full_run):
    out, trainer, history = full_run
    assert [int(m["iteration"]) for m in history] == [1, 2, 3, 4]
    for m in history:
        assert m["episodes"] == 4 and 0.0 <= m["success_rate"] <= 1.0 and m["nonfinite_skips"] == 0
        assert 1e-5 <= m["lr"] <= 1e-2
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert list(rows[0]) == list(CSV_FIELDS) and [r["iteration"] for r in rows] == ["1", "2", "3", "4"]
    assert (out / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert any(p.name.startswith("events.out.tfevents") for p in (out / "tb").iterdir())
    assert (out / "config.toml").read_text() == trainer.cfg.recorded().to_toml()
    assert not [p for p in out.iterdir() if ".tmp" in p.name]  # atomic writes leave no temporaries


def test_checkpoint_records_what_the_run_depends_on(full_run, encoder_path):
    out, trainer, _ = full_run
    ckpt = load_checkpoint(out / CHECKPOINT_FILE)
    assert ckpt["iteration"] == 4
    assert ckpt["lr"] == trainer.ppo.lr == ckpt["ppo"]["lr"]
    assert ckpt["encoder"]["identity"] == trainer.encoder.identity
    assert ckpt["demo"]["identity"] == trainer.demo.identity()
    assert ckpt["split"] == {"train": list(TRAIN_OBJECTS), "held_out": list(HELD_OUT)}
    assert RunConfig.from_dict(ckpt["config"]) == trainer.cfg
    assert set(ckpt["rng"][0]) == {"torch", "numpy", "python", "action"}
    # the hand is the one the demo was verified with (the fixture demo records make_engine's label), recorded
    # as a portable reference (the built-in or the official hand: never an absolute path)
    assert Path(paths.locate_hand(trainer.demo.hand)).resolve() == recorded_file(ckpt["hand_path"]).resolve()
    assert ckpt["hand_path"] == paths.portable(trainer.hand_path) and not Path(ckpt["hand_path"]).is_absolute()
    assert ckpt["hand"] == paths.portable_label(trainer.hand_label) and "(/" not in ckpt["hand"]
    assert ckpt["data"] == {"meshdata": "assets/objects/meshdata", "trajectories": "assets/objects/episodes"}
    for k, v in trainer.policy.state_dict().items():
        assert torch.equal(ckpt["policy"][k], v)


def test_resume_continues_exactly(full_run, tmp_path, encoder_path):
    """4 iterations in one go == 2 iterations, a checkpoint, a fresh process state, and 2 more."""
    out_full, trainer_full, history_full = full_run
    first = Trainer(tiny_config(tmp_path, encoder_path, 2), progress=False)
    first.run()
    # scramble every global RNG: the resumed run must restore them, not inherit them
    torch.manual_seed(12345)
    np.random.seed(12345)
    ckpt = load_checkpoint(tmp_path / CHECKPOINT_FILE)
    cfg = RunConfig.from_dict(ckpt["config"])
    cfg.train.iterations = 4
    resumed = Trainer(cfg, resume=ckpt, progress=False)
    assert resumed.iteration == 2 and resumed.ppo.lr == ckpt["lr"]
    history = resumed.run()
    assert [int(m["iteration"]) for m in history] == [3, 4]
    for k, v in trainer_full.policy.state_dict().items():
        assert torch.equal(resumed.policy.state_dict()[k], v), k
    assert resumed.ppo.lr == trainer_full.ppo.lr
    for a, b in zip(history, history_full[2:]):
        assert {k: v for k, v in a.items() if k not in TIMING} == {k: v for k, v in b.items() if k not in TIMING}
    assert _rows(tmp_path / "metrics.csv") == _rows(out_full / "metrics.csv")


def test_falling_sigma_is_scheduled_not_learned(tmp_path, encoder_path):
    cfg = tiny_config(tmp_path, encoder_path, 3)
    cfg.policy = dataclasses.replace(cfg.policy, init_sigma=0.4, sigma_final=0.1, sigma_decay_iterations=2)
    trainer = Trainer(cfg.validate(), progress=False)
    assert not any(p is trainer.policy.log_std for p in trainer.ppo.params)
    history = trainer.run()
    # log σ falls linearly: 0.4, their geometric mean 0.2, then 0.1 from iteration 2 on
    assert [m["sigma_mean"] for m in history] == pytest.approx([0.4, 0.2, 0.1], rel=1e-6)
    assert trainer.policy.scheduled_sigma(50) == pytest.approx(0.1)
    assert WarpPolicy(PolicyConfig(hidden_sizes=(8,), projection_dim=4), 8).scheduled_sigma(3) is None


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"sigma_final": 0.1}, "sigma_decay_iterations >= 1"),
        ({"sigma_final": -0.1, "sigma_decay_iterations": 5}, "policy.sigma_final must be a non-negative finite"),
        ({"sigma_final": float("nan"), "sigma_decay_iterations": 5}, r"policy.sigma_final .* got nan"),
        ({"sigma_final": "0.1", "sigma_decay_iterations": 5}, r"policy.sigma_final .* got '0.1'"),
        ({"sigma_final": True, "sigma_decay_iterations": 5}, r"policy.sigma_final .* got True"),
        ({"sigma_decay_iterations": -1}, "sigma_decay_iterations"),
    ],
)
def test_sigma_schedule_config_errors_name_the_field(fields, message):
    with pytest.raises(ConfigError, match=message):
        PolicyConfig(**fields).validate()


def test_resume_refuses_another_encoder(full_run):
    out, _, _ = full_run
    ckpt = load_checkpoint(out / CHECKPOINT_FILE)
    ckpt["encoder"]["identity"] = "0" * 64  # as if the weights at the recorded path had been replaced
    cfg = RunConfig.from_dict(ckpt["config"])
    with pytest.raises(ValueError, match="not the one the checkpoint was trained with"):
        Trainer(cfg, resume=ckpt, progress=False)


def test_resume_finds_a_moved_encoder(full_run, tmp_path):
    out, _, _ = full_run
    ckpt = load_checkpoint(out / CHECKPOINT_FILE)
    # a file that exists is used as recorded; one that is gone falls back to the built-in encoder
    assert paths.locate_encoder(ckpt["encoder"]["path"]) == paths.resolve_ref(ckpt["encoder"]["path"])
    assert paths.locate_encoder(tmp_path / "gone" / "pointnet_encoder.pt") == paths.builtin_encoder()
    # the run's own (test) encoder is gone, so the fallback is the built-in one: a different identity, refused
    ckpt["encoder"]["path"] = str(tmp_path / "gone.pt")
    cfg = RunConfig.from_dict(ckpt["config"])
    cfg.train.encoder = ""
    with pytest.raises(ValueError, match=f"{paths.builtin_encoder()} is not the one the checkpoint was trained with"):
        Trainer(cfg, resume=ckpt, progress=False)


def test_checkpoint_is_portable_and_resumes_on_another_machine(encoder_path, tmp_path, monkeypatch):
    """A fresh checkpoint holds references, no absolute path; on "another machine" (the data folder copied
    elsewhere, the original gone) they resolve there, and a resumed run records them again. An old
    checkpoint with absolute paths still resumes, and is saved with references."""
    roots = (str(tmp_path), str(paths.repo_root()), str(Path.home()))
    machine_a, machine_b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(encoder_path[0].parent, machine_a / "data" / "encoder")
    shutil.copy(encoder_path[2], machine_a / "data" / "demo.json")
    monkeypatch.setenv("DEXWARP_DATA", str(machine_a / "data"))
    monkeypatch.chdir(machine_a)  # relative config paths inside the data folder: recorded as references
    cfg = tiny_config(
        Path("run"), (Path("data/encoder/pointnet_encoder.pt"), encoder_path[1], Path("data/demo.json")), 1
    )
    trainer = Trainer(cfg, progress=False)
    trainer.run()
    ckpt = load_checkpoint(Path("run") / CHECKPOINT_FILE)
    assert absolute_paths(ckpt, roots) == []
    assert ckpt["encoder"]["path"] == "$DEXWARP_DATA/encoder/pointnet_encoder.pt"
    assert ckpt["demo"]["path"] == "$DEXWARP_DATA/demo.json"
    assert ckpt["data"] == {"meshdata": "assets/objects/meshdata", "trajectories": "assets/objects/episodes"}
    assert recorded_file(ckpt["hand_path"]).resolve() == Path(trainer.hand_path).resolve()
    recorded = ckpt["config"]["train"]
    assert (recorded["encoder"], recorded["demo"]) == (
        "$DEXWARP_DATA/encoder/pointnet_encoder.pt",
        "$DEXWARP_DATA/demo.json",
    )
    assert 'demo = "$DEXWARP_DATA/demo.json"' in (Path("run") / "config.toml").read_text()

    shutil.copytree(machine_a / "data", machine_b / "data")
    shutil.rmtree(machine_a / "data")  # nothing of machine A is left to fall back on
    monkeypatch.setenv("DEXWARP_DATA", str(machine_b / "data"))
    monkeypatch.chdir(machine_b)
    cfg = RunConfig.from_dict(ckpt["config"])
    # the config's own data paths name machine B's files
    assert Path(cfg.train.encoder) == (machine_b / "data" / "encoder" / "pointnet_encoder.pt").resolve()
    cfg.train.encoder = ""  # and without it the checkpoint's record finds the encoder
    cfg.train.iterations = 2
    resumed = Trainer(cfg, resume=ckpt, progress=False)
    assert Path(resumed.demo_path) == machine_b / "data" / "demo.json"
    assert Path(resumed.encoder.source) == machine_b / "data" / "encoder" / "pointnet_encoder.pt"
    resumed.run()
    again = load_checkpoint(Path("run") / CHECKPOINT_FILE)
    assert again["iteration"] == 2 and absolute_paths(again, roots) == []
    refs = lambda c: (c["encoder"]["path"], c["demo"]["path"], c["data"], c["hand_path"], c["hand"])  # noqa: E731
    assert refs(again) == refs(ckpt)  # resolved on machine B, recorded as the same references

    # a checkpoint written before references: absolute paths everywhere
    old = copy.deepcopy(ckpt)
    old["demo"]["path"] = str(machine_b / "data" / "demo.json")
    old["encoder"]["path"] = str(machine_b / "data" / "encoder" / "pointnet_encoder.pt")
    old["hand_path"] = str(recorded_file(ckpt["hand_path"]))
    old["data"] = {k: str(recorded_file(v)) for k, v in ckpt["data"].items()}
    legacy = Trainer(cfg, resume=old, progress=False)
    assert Path(legacy.demo_path) == machine_b / "data" / "demo.json" and legacy.iteration == 1
    resaved = legacy.checkpoint()
    assert resaved["encoder"]["path"] == ckpt["encoder"]["path"] and resaved["demo"]["path"] == ckpt["demo"]["path"]
    assert absolute_paths(resaved, roots) == []


def test_demo_record_falls_back_to_its_copy_and_names_missing_fields(full_run):
    out, trainer, _ = full_run
    record = copy.deepcopy(load_checkpoint(out / CHECKPOINT_FILE)["demo"])
    record["path"] = "assets/demo/no_such_demo.json"  # a reference whose file is not on this machine
    assert demo_from_record(record).identity() == trainer.demo.identity()
    with pytest.raises(ValueError, match=r"demo record lacks field\(s\) \['path', 'content'\]"):
        demo_from_record({"identity": record["identity"]})
    record["content"] = dict(record["content"], object_pos=[p + 0.001 for p in record["content"]["object_pos"]])
    with pytest.raises(ValueError, match="does not match its identity"):
        demo_from_record(record)


def test_lr_override_on_resume(full_run):
    out, _, _ = full_run
    ckpt = load_checkpoint(out / CHECKPOINT_FILE)
    t = Trainer(RunConfig.from_dict(ckpt["config"]), resume=ckpt, progress=False, lr_override=1e-5)
    assert t.ppo.lr == 1e-5 and all(g["lr"] == 1e-5 for g in t.ppo.optimizer.param_groups)


def test_cli_config_rules(full_run):
    import argparse

    parser = argparse.ArgumentParser()
    train.register(parser.add_subparsers())
    out, _, _ = full_run
    ckpt = load_checkpoint(out / CHECKPOINT_FILE)
    args = parser.parse_args(["train", "--resume", str(out / CHECKPOINT_FILE), "--iterations", "9"])
    assert _cli_config(args, ckpt).train.iterations == 9
    args = parser.parse_args(["train", "--resume", str(out / CHECKPOINT_FILE), "--envs-per-object", "3"])
    with pytest.raises(ValueError, match="--envs-per-object cannot change a resumed run"):
        _cli_config(args, ckpt)
    args = parser.parse_args(["train", "--iterations", "0"])
    with pytest.raises(ValueError, match="train.iterations must be a positive integer"):
        _cli_config(args, None)
    # the training physics is the config's unless the command line names it, and a resumed run keeps its own
    assert _cli_config(parser.parse_args(["train"]), None).train.dynamics == "easy"
    cfg = _cli_config(parser.parse_args(["train", "--dynamics", "mix", "--hard-share", "0.25"]), None).train
    assert (cfg.dynamics, cfg.hard_share) == ("mix", 0.25)
    with pytest.raises(ValueError, match=r"train.hard_share: expected a number in \[0, 1\], got 1.5"):
        _cli_config(parser.parse_args(["train", "--dynamics", "mix", "--hard-share", "1.5"]), None)
    with pytest.raises(SystemExit):  # argparse names the choices
        parser.parse_args(["train", "--dynamics", "heavy"])
    args = parser.parse_args(["train", "--resume", str(out / CHECKPOINT_FILE), "--dynamics", "hard"])
    with pytest.raises(ValueError, match="--dynamics cannot change a resumed run"):
        _cli_config(args, ckpt)
    args = parser.parse_args(["train", "--resume", str(out / CHECKPOINT_FILE), "--init-from", str(out)])
    with pytest.raises(ValueError, match="--init-from cannot change a resumed run"):
        _cli_config(args, ckpt)
    assert _cli_config(parser.parse_args(["train", "--init-from", str(out)]), None).train.init_from == str(out)


def test_init_from_starts_a_new_run_from_a_models_weights(full_run, encoder_path, tmp_path, caplog):
    """Fine-tuning: a new run (iteration 0, its own optimiser, lr and σ schedule) whose actor and critic start
    as the source's; a model folder works as a checkpoint does; foreign encoders and networks are refused."""
    from dexwarp_rs.learn.checkpoint import export_model

    out, source, _ = full_run
    model = export_model(out / CHECKPOINT_FILE, tmp_path / "model")
    cfg = tiny_config(tmp_path / "tuned", encoder_path, 2)
    cfg.train.init_from = str(model.parent)  # the folder: its model.pt
    cfg.policy.sigma_final, cfg.policy.sigma_decay_iterations = 0.05, 1
    tuned = Trainer(cfg, progress=False)
    assert tuned.iteration == 0 and tuned.ppo.lr == cfg.ppo.lr_init
    theirs = source.policy.state_dict()
    assert all(torch.equal(v, theirs[k]) for k, v in tuned.policy.state_dict().items())
    fresh = Trainer(tiny_config(tmp_path / "fresh", encoder_path, 1), progress=False)
    assert not all(torch.equal(v, theirs[k]) for k, v in fresh.policy.state_dict().items())
    tuned.run()
    ckpt = load_checkpoint(tmp_path / "tuned" / CHECKPOINT_FILE)
    assert ckpt["iteration"] == 2 and ckpt["config"]["train"]["init_from"] == str(model.parent)
    # the new run's σ schedule, not the source's σ: iteration 1's batch was sampled at sigma_final
    assert math.isclose(float(torch.exp(tuned.policy.log_std).mean()), 0.05, rel_tol=1e-6)
    # a resumed fine-tuning run continues from its own checkpoint, not from the source again
    cfg2 = RunConfig.from_dict(ckpt["config"])
    cfg2.train.iterations = 3
    resumed = Trainer(cfg2, resume=ckpt, progress=False)
    assert all(torch.equal(v, ckpt["policy"][k]) for k, v in resumed.policy.state_dict().items())

    other = tiny_config(tmp_path / "wide", encoder_path, 1)
    other.train.init_from = str(model)
    other.policy = dataclasses.replace(other.policy, hidden_sizes=(16, 16))
    with pytest.raises(
        ValueError, match=r"networks differ from this run's \[policy\] in hidden_sizes \(\(32, 32\) vs \(16, 16\)\)"
    ):
        Trainer(other, progress=False)
    foreign = copy.deepcopy(load_checkpoint(model, allow_model=True))
    foreign["demo"]["identity"] = "another demo"
    torch.save(foreign, tmp_path / "other_demo.pt")
    warned = tiny_config(tmp_path / "warned", encoder_path, 1)
    warned.train.init_from = str(tmp_path / "other_demo.pt")
    with caplog.at_level("WARNING", logger="dexwarp_rs.learn.train"):
        Trainer(warned, progress=False)
    assert "trained on another demo than this run's" in caplog.text
    foreign["encoder"]["identity"] = "0" * 64
    torch.save(foreign, tmp_path / "foreign.pt")
    bad = tiny_config(tmp_path / "bad", encoder_path, 1)
    bad.train.init_from = str(tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="trained with encoder 000000000000, this run uses"):
        Trainer(bad, progress=False)
    bad.train.init_from = str(tmp_path / "missing.pt")
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        Trainer(bad, progress=False)


def test_resumed_metrics_keep_exactly_the_checkpointed_rows(tmp_path):
    """A run killed after writing rows beyond its last checkpoint, or in the middle of a row, resumes with rows
    1..k of its checkpoint k: none lost, none repeated, no fragment."""
    from dexwarp_rs.learn.train import _MetricsLog

    def row(i):
        return ",".join([str(i)] + ["0.5"] * (len(CSV_FIELDS) - 1))

    csv_path = tmp_path / "metrics.csv"
    csv_path.write_text(",".join(CSV_FIELDS) + "\n" + "\n".join(row(i) for i in (1, 2, 3, 4)) + "\n1")  # "1" of row 5
    log = _MetricsLog(tmp_path, 3, enabled=True)
    log.close()
    assert [r["iteration"] for r in csv.DictReader(csv_path.open())] == ["1", "2", "3"]
    assert [r["iteration"] for r in log.rows] == ["1", "2", "3"]
    assert not list(tmp_path.glob(".*.tmp"))


def test_bad_checkpoint_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    torch.save({"format": "other"}, bad)
    with pytest.raises(ValueError, match="not a dexwarp checkpoint"):
        load_checkpoint(bad)


def test_cli_train_then_resume(tmp_path, encoder_path, capsys):
    """`dexwarp train --config` and `dexwarp train --resume` through the command-line entry point."""
    import argparse

    cfg = tiny_config(tmp_path / "run", encoder_path, 1)
    cfg.train.checkpoint_every = 10
    (tmp_path / "run.toml").write_text(cfg.to_toml())
    parser = argparse.ArgumentParser()
    train.register(parser.add_subparsers())
    args = parser.parse_args(["train", "--config", str(tmp_path / "run.toml"), "--quiet"])
    assert args.func(args) == 0
    assert "2 objects × 2 envs = 4 episodes per iteration" in capsys.readouterr().out
    ckpt = tmp_path / "run" / CHECKPOINT_FILE
    assert load_checkpoint(ckpt)["iteration"] == 1
    args = parser.parse_args(["train", "--resume", str(ckpt), "--iterations", "2", "--lr", "2e-5", "--quiet"])
    assert args.func(args) == 0
    resumed = load_checkpoint(ckpt)
    assert resumed["iteration"] == 2
    rows = list(csv.DictReader((tmp_path / "run" / "metrics.csv").open()))
    assert [r["iteration"] for r in rows] == ["1", "2"]
    assert float(rows[1]["lr"]) <= 2e-5 * 1.5**2 + 1e-12  # started from the override, at most 2 controller steps up
