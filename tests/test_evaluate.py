"""`dexwarp eval`: track physics, summaries, chunking invariance, the no-warp baseline and the report files."""

import argparse
import copy
import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from _support import absolute_paths, write_test_demo
from dexwarp_rs.core import paths
from dexwarp_rs.core.config import EncoderConfig, EvalConfig, PolicyConfig, PretrainConfig, RunConfig, load_config
from dexwarp_rs.data.episodes import load_training_data
from dexwarp_rs.learn.checkpoint import CHECKPOINT_FILE, demo_from_record, load_checkpoint, recorded_file
from dexwarp_rs.learn.encoder import EmbeddingCache, load_encoder, pretrain, save_encoder
from dexwarp_rs.learn.evaluate import evaluate, success_chart, summarise, track_physics
from dexwarp_rs.learn.policy import WarpPolicy
from dexwarp_rs.learn.train import Trainer

torch.set_num_threads(1)

OBJECTS = ("ball_8", "box_cube_6")
HELD_OUT = ("cyl_can_12",)


def test_track_physics():
    cfg = EvalConfig()
    m, f = track_physics("easy", 5, cfg, easy=(0.02, 20.0))  # the engine's defaults, unless the config sets them
    assert np.all(m == 0.02) and np.all(f == 20.0)
    m, f = track_physics("easy", 2, EvalConfig(easy_mass=0.1), easy=(0.02, 20.0))
    assert np.all(m == 0.1) and np.all(f == 20.0)
    with pytest.raises(ValueError, match="easy_mass"):
        track_physics("easy", 2, cfg)
    m, f = track_physics("hard", 4000, cfg)
    assert 0.02 <= m.min() and m.max() <= 0.2 and 1.0 <= f.min() and f.max() <= 20.0
    assert abs(m.mean() - 0.11) < 0.005 and abs(f.mean() - 10.5) < 0.5  # uniform: the midpoints
    m2, f2 = track_physics("hard", 4000, cfg)
    np.testing.assert_array_equal(m, m2)  # seeded
    m3, _ = track_physics("hard", 4000, EvalConfig(seed=1))
    assert not np.array_equal(m, m3)
    with pytest.raises(ValueError, match="track"):
        track_physics("medium", 3, cfg)


def test_summarise_counts_by_object_and_split():
    episodes = [("a", 0), ("a", 1), ("b", 0), ("c", 0)]
    out = {
        "success": np.array([1, 0, 1, 1], bool),
        "held": np.array([1, 1, 0, 1], bool),
        "diverged": np.array([0, 0, 0, 1], bool),
    }
    overall, per = summarise(episodes, out, {"a": "train", "b": "held_out"})
    assert overall["episodes"] == 4 and overall["success_rate"] == 0.75 and overall["held_rate"] == 0.75
    assert overall["diverged"] == 1
    assert per["a"] == {"episodes": 2, "success_rate": 0.5, "held_rate": 1.0, "diverged": 0}
    assert overall["object_mean_success_rate"] == pytest.approx((0.5 + 1 + 1) / 3)
    assert overall["by_split"]["train"]["episodes"] == 2
    assert overall["by_split"]["held_out"]["success_rate"] == 1.0
    assert overall["by_split"]["unseen"]["episodes"] == 1


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A 1-iteration run of the real trainer (tiny networks) to evaluate."""
    from dexwarp_rs.data import objects

    enc_cfg = EncoderConfig(num_points=64, point_mlp=(16, 32), decoder_hidden=(32,))
    model, _ = pretrain(
        list(objects.builtin(list(OBJECTS)).surface_points),
        enc_cfg,
        PretrainConfig(epochs=1, batch_size=2),
        progress=False,
    )
    enc_path = save_encoder(tmp_path_factory.mktemp("enc"), model, {})
    cfg = RunConfig()
    cfg.encoder = enc_cfg
    cfg.policy = PolicyConfig(hidden_sizes=(16,), projection_dim=4)
    cfg.ppo.epochs, cfg.ppo.minibatches = 1, 1
    cfg.train.objects, cfg.train.held_out = OBJECTS, HELD_OUT
    cfg.train.envs_per_object, cfg.train.iterations = 1, 1
    cfg.train.encoder = str(enc_path)
    cfg.train.demo = str(write_test_demo(tmp_path_factory.mktemp("demo") / "demo.json"))
    cfg.train.out_dir = str(tmp_path_factory.mktemp("run"))
    Trainer(cfg, progress=False).run()
    return load_checkpoint(f"{cfg.train.out_dir}/{CHECKPOINT_FILE}"), f"{cfg.train.out_dir}/{CHECKPOINT_FILE}"


def _setup(ckpt, zero_actor=False):
    from dexwarp_rs.core import engine as engine_mod

    cfg = RunConfig.from_dict(ckpt["config"])
    encoder = load_encoder(paths.locate_encoder(ckpt["encoder"]["path"]))
    data = load_training_data("", "", OBJECTS + HELD_OUT)
    policy = WarpPolicy(cfg.policy, encoder.latent_dim)
    policy.load_state_dict(ckpt["policy"])
    if zero_actor:  # μ ≡ 0: the mean action is exactly the zero action
        head = [m for m in policy.actor if isinstance(m, torch.nn.Linear)][-1]
        with torch.no_grad():
            head.weight.zero_()
            head.bias.zero_()
    engine, _ = engine_mod.make_engine(str(recorded_file(ckpt["hand_path"])), {"profile": ckpt["profile"]})
    ids = dict(zip(data.objects.names, data.objects.register(engine)))
    split = {n: "train" for n in ckpt["split"]["train"]} | {n: "held_out" for n in ckpt["split"]["held_out"]}
    return policy, EmbeddingCache(encoder, data), demo_from_record(ckpt["demo"]), data, engine, ids, split


def test_chunking_does_not_change_the_report(checkpoint):
    ckpt, _ = checkpoint
    policy, embed, demo, data, engine, ids, split = _setup(ckpt)
    big = evaluate(
        policy,
        embed,
        demo,
        data,
        engine,
        ids,
        EvalConfig(max_trajectories=2, chunk=64),
        ("easy", "hard"),
        split,
        progress=False,
    )
    small = evaluate(
        policy,
        embed,
        demo,
        data,
        engine,
        ids,
        EvalConfig(max_trajectories=2, chunk=4),
        ("easy", "hard"),
        split,
        progress=False,
    )
    assert big == small
    assert big["easy"]["episodes"] == big["hard"]["episodes"] == 3 * 2
    assert set(big["easy"]["by_split"]) == {"train", "held_out"}
    assert big["easy"]["by_split"]["held_out"]["episodes"] == 2
    assert set(big["no_warp_baseline"]) == {"easy", "hard"}
    for name in OBJECTS + HELD_OUT:
        obj = big["per_object"][name]
        assert obj["trajectories"] == 2 and set(obj) >= {"split", "easy", "hard", "no_warp_baseline"}


def test_zero_policy_equals_the_no_warp_baseline(checkpoint):
    ckpt, _ = checkpoint
    policy, embed, demo, data, engine, ids, split = _setup(ckpt, zero_actor=True)
    r = evaluate(
        policy, embed, demo, data, engine, ids, EvalConfig(max_trajectories=2), ("easy",), split, progress=False
    )
    for key in ("success_rate", "held_rate", "episodes"):
        assert r["easy"][key] == r["no_warp_baseline"]["easy"][key]


def test_cli_writes_json_and_csv(checkpoint, tmp_path):
    from dexwarp_rs.learn import evaluate as evaluate_mod

    _, path = checkpoint
    parser = argparse.ArgumentParser()
    evaluate_mod.register(parser.add_subparsers())
    out_json = tmp_path / "report.json"
    args = parser.parse_args(
        [
            "eval",
            "--checkpoint",
            path,
            "--objects",
            *OBJECTS,
            *HELD_OUT,
            "--max-trajectories",
            "1",
            "--json",
            str(out_json),
            "--out",
            str(tmp_path / "eval"),
            "--quiet",
        ]
    )
    assert args.func(args) == 0
    report = json.loads(out_json.read_text())
    assert set(report) >= {"easy", "hard", "no_warp_baseline", "per_object"}
    for track in ("easy", "hard"):
        assert set(report[track]) >= {"episodes", "success_rate", "held_rate"} and report[track]["episodes"] == 3
        assert set(report["no_warp_baseline"][track]) >= {"episodes", "success_rate", "held_rate"}
    assert json.loads((tmp_path / "eval" / "eval.json").read_text()) == report
    rows = list(csv.DictReader((tmp_path / "eval" / "per_object.csv").open()))
    assert len(rows) == 3 * 2 * 2  # objects × tracks × (warp, no_warp)
    assert {r["split"] for r in rows} == {"train", "held_out"}
    _check_chart(tmp_path / "eval" / "per_object.png", report)


def _check_chart(png: Path, report: dict) -> None:
    """per_object.png is a valid PNG of `success_chart(report)`: one group of bars per object, one bar per
    (track, policy) of the report, each as long as that object's success rate."""
    from PIL import Image

    with Image.open(png) as im:
        assert im.format == "PNG"
        im.verify()  # a truncated or corrupt file raises here
    with Image.open(png) as im:
        size = im.size
    fig = success_chart(report)
    assert size == tuple(round(v) for v in fig.get_size_inches() * fig.dpi)  # written from this report's chart
    ax = fig.axes[0]
    names = list(report["per_object"])
    assert [t.get_text() for t in ax.get_yticklabels()] == names
    groups = ax.containers  # one BarContainer per (track, policy) series, one bar per object in each
    series = [(f"{t}: policy", (t,)) for t in ("easy", "hard") if t in report]
    series += [
        (f"{t}: no-warp baseline", ("no_warp_baseline", t)) for t in ("easy", "hard") if t in report["no_warp_baseline"]
    ]
    assert sorted(g.get_label() for g in groups) == sorted(label for label, _ in series)
    assert all(len(g) == len(names) for g in groups)
    for i in range(len(names)):  # object i's bars sit together around y = i, apart from the other groups
        centres = [g[i].get_y() + g[i].get_height() / 2 for g in groups]
        assert max(abs(c - i) for c in centres) < 0.5
    labels = [g.get_label() for g in groups]
    for label, keys in series:
        bars = groups[labels.index(label)]
        for i, name in enumerate(names):
            rates = report["per_object"][name]
            for k in keys:
                rates = rates[k]
            assert bars[i].get_width() == pytest.approx(rates["success_rate"])


def test_success_chart_rejects_a_report_without_objects():
    with pytest.raises(ValueError, match="per_object"):
        success_chart({"easy": {}, "per_object": {}})
    with pytest.raises(ValueError, match="no per-object rates"):
        success_chart({"per_object": {"a": {"split": "train", "no_warp_baseline": {}}}})


def _eval(path, out: Path, *extra: str) -> dict:
    from dexwarp_rs.learn import evaluate as evaluate_mod

    parser = argparse.ArgumentParser()
    evaluate_mod.register(parser.add_subparsers())
    args = parser.parse_args(
        [
            "eval",
            "--checkpoint",
            str(path),
            "--objects",
            *OBJECTS,
            *HELD_OUT,
            "--max-trajectories",
            "1",
            "--track",
            "easy",
            "--out",
            str(out),
            "--quiet",
            *extra,
        ]
    )
    assert args.func(args) == 0
    return json.loads((out / "eval.json").read_text())


def test_baseline_only_is_the_full_reports_baseline_in_any_profile(checkpoint, tmp_path):
    """--baseline-only rolls out the no-warp replay alone: the same rates as the full report's baseline, no
    policy track; --profile moves it to another physics, exactly as the library's evaluate(None, ...) there."""
    from dexwarp_rs.core import engine as engine_mod

    ckpt, path = checkpoint
    full = _eval(path, tmp_path / "full")
    base = _eval(path, tmp_path / "base", "--baseline-only")
    assert base["no_warp_baseline"] == full["no_warp_baseline"] and "easy" not in base
    assert base["baseline_only"] is True and full["baseline_only"] is False
    assert base["profile"] == full["profile"] == ckpt["profile"]
    assert all("easy" not in obj for obj in base["per_object"].values())
    rows = list(csv.DictReader((tmp_path / "base" / "per_object.csv").open()))
    assert len(rows) == 3 and {r["policy"] for r in rows} == {"no_warp"}
    _check_chart(tmp_path / "base" / "per_object.png", base)

    other = next(p for p in engine_mod.PROFILES if p != ckpt["profile"])
    moved = _eval(path, tmp_path / "moved", "--baseline-only", "--profile", other)
    assert moved["profile"] == other
    _, embed, demo, data, _, _, split = _setup(ckpt)
    engine, _ = engine_mod.make_engine(str(recorded_file(ckpt["hand_path"])), {"profile": other})
    ids = dict(zip(data.objects.names, data.objects.register(engine)))
    direct = evaluate(
        None, embed, demo, data, engine, ids, EvalConfig(max_trajectories=1), ("easy",), split, progress=False
    )
    assert moved["no_warp_baseline"] == direct["no_warp_baseline"]
    with pytest.raises(ValueError, match="nothing to roll out"):
        evaluate(None, embed, demo, data, engine, ids, EvalConfig(max_trajectories=1), baseline=False, progress=False)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (("--profile", "challenge"), "only with --baseline-only"),
        (("--baseline-only", "--no-baseline", "--out", "x"), "exclude each other"),
        (("--baseline-only",), "needs --out"),
    ],
)
def test_cli_rejects_contradictory_baseline_options(checkpoint, extra, message):
    from dexwarp_rs.learn import evaluate as evaluate_mod

    _, path = checkpoint
    parser = argparse.ArgumentParser()
    evaluate_mod.register(parser.add_subparsers())
    args = parser.parse_args(["eval", "--checkpoint", path, "--quiet", *extra])
    with pytest.raises(ValueError, match=message):
        args.func(args)


def test_report_is_portable(checkpoint, tmp_path, monkeypatch):
    """A checkpoint inside the data folder: the report names it, the objects and the hand by references."""
    _, path = checkpoint
    data = tmp_path / "data"
    (data / "run").mkdir(parents=True)
    shutil.copy(path, data / "run" / CHECKPOINT_FILE)
    monkeypatch.setenv("DEXWARP_DATA", str(data))
    monkeypatch.chdir(tmp_path)
    # --hand: the checkpoint's own hand may be the official one, which this data folder lacks
    report = _eval(
        Path("data") / "run" / CHECKPOINT_FILE, data / "run" / "eval", "--hand", str(paths.builtin_hand_urdf())
    )
    assert absolute_paths(report, (str(tmp_path), str(paths.repo_root()), str(Path.home()))) == []
    assert report["checkpoint"] == f"$DEXWARP_DATA/run/{CHECKPOINT_FILE}"
    assert report["data"] == {"meshdata": "assets/objects/meshdata", "trajectories": "assets/objects/episodes"}
    assert report["hand"] == "built-in hand (assets/hand/o6_builtin.urdf)"


def test_checkpoint_with_absolute_paths_still_evaluates(checkpoint, tmp_path):
    """Checkpoints written before references hold absolute paths (and labels with them): they evaluate as
    the same checkpoint with references does."""
    ckpt, path = checkpoint
    old = dict(ckpt)
    old["encoder"] = dict(ckpt["encoder"], path=str(paths.locate_encoder(ckpt["encoder"]["path"]).resolve()))
    old["demo"] = dict(ckpt["demo"], path=str(recorded_file(ckpt["demo"]["path"]).resolve()))
    old["hand_path"] = str(recorded_file(ckpt["hand_path"]).resolve())
    old["hand"] = ckpt["hand"][: ckpt["hand"].rindex("(")] + f"({old['hand_path']})"
    old["data"] = {k: str(recorded_file(v).resolve()) for k, v in ckpt["data"].items()}
    torch.save(old, tmp_path / "old.pt")
    now = _eval(path, tmp_path / "now")
    before = _eval(tmp_path / "old.pt", tmp_path / "before")
    assert before["per_object"] == now["per_object"] and before["easy"] == now["easy"]
    assert before["hand"] == now["hand"]  # the absolute label is written portable again
    # without a usable label the recorded hand_path is the hand
    torch.save(dict(old, hand="user URDF (/gone/hand.urdf)"), tmp_path / "unlabelled.pt")
    assert _eval(tmp_path / "unlabelled.pt", tmp_path / "unlabelled")["per_object"] == now["per_object"]


def test_cli_rejects_a_foreign_encoder(checkpoint, tmp_path):
    from dexwarp_rs.learn import evaluate as evaluate_mod
    from dexwarp_rs.learn.encoder import PointNetAutoEncoder

    _, path = checkpoint
    ckpt = load_checkpoint(path)
    other = save_encoder(tmp_path, PointNetAutoEncoder(RunConfig.from_dict(ckpt["config"]).encoder), {})
    parser = argparse.ArgumentParser()
    evaluate_mod.register(parser.add_subparsers())
    args = parser.parse_args(["eval", "--checkpoint", path, "--encoder", str(other), "--quiet"])
    with pytest.raises(ValueError, match="is not the one"):
        args.func(args)


def test_exported_model_evaluates_like_its_checkpoint_and_cannot_be_resumed(checkpoint, tmp_path):
    from dexwarp_rs.learn import evaluate as evaluate_mod
    from dexwarp_rs.learn.checkpoint import MODEL_FORMAT, export_model

    _, path = checkpoint
    model = export_model(path, tmp_path / "model")
    assert model.stat().st_size < Path(path).stat().st_size  # no optimiser state
    assert (tmp_path / "model" / "config.toml").is_file() and (tmp_path / "model" / "metrics.csv").is_file()
    shipped = load_checkpoint(model, allow_model=True)
    assert shipped["format"] == MODEL_FORMAT and "ppo" not in shipped and "rng" not in shipped
    # everything else evaluation reads travels with the model (the run's task-config overrides included)
    assert set(load_checkpoint(path)) - set(shipped) == {"ppo", "rng"}
    with pytest.raises(ValueError, match="cannot be resumed"):
        load_checkpoint(model)
    assert (tmp_path / "model" / "config.toml").read_text() == RunConfig.from_dict(
        shipped["config"]
    ).recorded().to_toml()
    parser = argparse.ArgumentParser()
    evaluate_mod.register(parser.add_subparsers())
    reports = []
    for ck, name in ((path, "ckpt"), (str(model), "model")):
        out = tmp_path / f"{name}.json"
        args = parser.parse_args(
            [
                "eval",
                "--checkpoint",
                ck,
                "--objects",
                *OBJECTS,
                *HELD_OUT,
                "--max-trajectories",
                "1",
                "--track",
                "easy",
                "--json",
                str(out),
                "--out",
                str(tmp_path / f"eval_{name}"),
                "--quiet",
            ]
        )
        assert args.func(args) == 0
        reports.append(json.loads(out.read_text()))
    for key in ("easy", "no_warp_baseline", "per_object"):
        assert reports[0][key] == reports[1][key]


def test_export_records_data_paths_by_reference(checkpoint, tmp_path, monkeypatch):
    """A checkpoint whose config holds the data folder's absolute path (as written before references) exports
    a model and config.toml that name it `$DEXWARP_DATA/...`, and the model loads it back on this machine."""
    from dexwarp_rs.learn.checkpoint import export_model

    ckpt, _ = checkpoint
    data = tmp_path / "data"
    (data / "graspm3").mkdir(parents=True)
    monkeypatch.setenv("DEXWARP_DATA", str(data))
    old = copy.deepcopy(ckpt)
    old["config"]["train"]["meshdata"] = str(data / "graspm3" / "meshdata")
    old["config"]["train"]["trajectories"] = str(data / "graspm3" / "trajectories")
    (tmp_path / "run").mkdir()
    torch.save(old, tmp_path / "run" / CHECKPOINT_FILE)
    model = export_model(tmp_path / "run" / CHECKPOINT_FILE, tmp_path / "model")
    shipped = load_checkpoint(model, allow_model=True)
    assert shipped["config"]["train"]["meshdata"] == "$DEXWARP_DATA/graspm3/meshdata"
    text = (tmp_path / "model" / "config.toml").read_text()
    assert 'trajectories = "$DEXWARP_DATA/graspm3/trajectories"' in text and str(tmp_path) not in text
    assert str(data) not in str(shipped["config"])
    back = load_config(tmp_path / "model" / "config.toml")
    assert back.train.meshdata == str(data.resolve() / "graspm3" / "meshdata")
    assert RunConfig.from_dict(shipped["config"]) == back


def test_shipped_graspm3_model_is_complete():
    from dexwarp_rs.learn.checkpoint import MODEL_FORMAT

    folder = Path(__file__).resolve().parents[1] / "models" / "graspm3-sample"
    model = folder / "model.pt"
    assert model.stat().st_size <= 25e6  # the limit
    shipped = load_checkpoint(model, allow_model=True)
    assert shipped["format"] == MODEL_FORMAT and "ppo" not in shipped
    split = shipped["split"]
    assert len(split["held_out"]) >= 10 and not set(split["held_out"]) & set(split["train"])
    cfg = RunConfig.from_dict(shipped["config"])
    policy = WarpPolicy(cfg.policy, shipped["encoder"]["latent_dim"])
    policy.load_state_dict(shipped["policy"])  # the weights match the recorded architecture
    for name in ("config.toml", "metrics.csv", "success.png", "train.log", "demo.json"):
        assert (folder / name).is_file(), name
    report = json.loads((folder / "eval" / "eval.json").read_text())
    assert report["iteration"] == shipped["iteration"]
    for track in ("easy", "hard"):
        assert set(report[track]["by_split"]) == {"train", "held_out"}
        assert set(report["no_warp_baseline"][track]) >= {"episodes", "success_rate", "held_rate"}


def test_eval_defaults_to_the_checkpoints_objects(checkpoint, tmp_path):
    """Without --meshdata/--trajectories/--mesh/--objects, eval rolls out the split the checkpoint trained on
    and held out, from the folders it recorded, not every built-in object."""
    from dexwarp_rs.learn import evaluate as evaluate_mod

    _, path = checkpoint
    parser = argparse.ArgumentParser()
    evaluate_mod.register(parser.add_subparsers())
    out = tmp_path / "eval"
    args = parser.parse_args(
        ["eval", "--checkpoint", path, "--max-trajectories", "1", "--track", "easy", "--no-baseline"]
        + ["--out", str(out), "--quiet"]
    )
    assert args.func(args) == 0
    report = json.loads((out / "eval.json").read_text())
    assert set(report["per_object"]) == set(OBJECTS + HELD_OUT)
    assert {report["per_object"][n]["split"] for n in OBJECTS} == {"train"}
    assert report["per_object"][HELD_OUT[0]]["split"] == "held_out"


def test_checkpoint_sources_resolve_the_recorded_folders(checkpoint, tmp_path, monkeypatch):
    from dexwarp_rs.learn.evaluate import checkpoint_objects, checkpoint_sources

    ckpt, path = checkpoint
    assert checkpoint_sources(ckpt, path) == ("", "", ())  # the built-in folders, as load_training_data takes them
    assert checkpoint_objects(ckpt, ()) == OBJECTS + HELD_OUT
    assert checkpoint_objects(ckpt, (f"/somewhere/{OBJECTS[0]}.obj",)) == OBJECTS[1:] + HELD_OUT
    (tmp_path / "graspm3" / "meshdata").mkdir(parents=True)
    (tmp_path / "graspm3" / "trajectories").mkdir()
    monkeypatch.setenv("DEXWARP_DATA", str(tmp_path))
    record = {"meshdata": "$DEXWARP_DATA/graspm3/meshdata", "trajectories": "$DEXWARP_DATA/graspm3/trajectories"}
    got = checkpoint_sources(dict(ckpt, data=record), path)
    assert got == (str(tmp_path / "graspm3" / "meshdata"), str(tmp_path / "graspm3" / "trajectories"), ())
    gone = dict(ckpt, data=dict(record, trajectories="$DEXWARP_DATA/elsewhere"))
    with pytest.raises(FileNotFoundError, match=r"trajectories \$DEXWARP_DATA/elsewhere.*pass --trajectories"):
        checkpoint_sources(gone, path)
    lost_mesh = dict(ckpt, data=dict(record, meshes=[{"path": str(tmp_path / "gone.obj"), "sha256": "0"}]))
    with pytest.raises(FileNotFoundError, match="gone.obj.*pass --mesh"):
        checkpoint_sources(lost_mesh, path)
    assert checkpoint_sources({k: v for k, v in ckpt.items() if k != "data"}, path) == ("", "", ())
