"""Any mesh file as a training and evaluation object: `shapes.mesh_objects` (normalised, CoACD pieces cached by
content, episodes from the built-in shapes' generator), `dexwarp train --mesh` / `dexwarp eval --mesh` and the
run config's `meshes`, and clear errors naming a bad file."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from _support import write_test_demo
from dexwarp_rs import cli
from dexwarp_rs.core import paths
from dexwarp_rs.core.config import EncoderConfig, PolicyConfig, PretrainConfig, RunConfig
from dexwarp_rs.data import episodes, objects, shapes
from dexwarp_rs.learn.checkpoint import CHECKPOINT_FILE, load_checkpoint
from dexwarp_rs.learn.encoder import pretrain, save_encoder
from dexwarp_rs.learn.train import Trainer

torch.set_num_threads(1)

BOX = (0.05, 0.07, 0.12)  # m: rests on its 7 × 12 cm face, 2.5 cm high


def _box(path: Path, unit: float = 1.0) -> Path:
    trimesh.creation.box(extents=np.array(BOX) / unit).export(path)
    return path


def _cylinder(path: Path) -> Path:
    trimesh.creation.cylinder(radius=0.03, height=0.10, sections=24).export(path)
    return path


# --- the objects and their episodes -------------------------------------------------------------------------
def test_a_mesh_gets_the_builtin_shapes_treatment(tmp_path):
    path = _box(tmp_path / "box_a.obj")
    made = shapes.mesh_objects([path], cache_dir=tmp_path / "cache")
    objs, eps = made.objects, made.episodes["box_a"]
    assert objs.names == ("box_a",) and made.files == (path,)
    assert objs.file_scale[0] == pytest.approx(np.linalg.norm(BOX) / 2)  # normalised: diagonal 2
    assert objs.surface_points[0].shape == (objects.DEFAULT_SAMPLES, 3)
    assert len(eps) == shapes.EPISODES_PER_OBJECT and np.all(eps.obj_scale == objs.file_scale[0])
    # resting on its most stable face: the largest one, so the centre sits half the smallest extent up
    np.testing.assert_allclose(-eps.min_z, BOX[0] / 2, atol=2e-3)
    # the built-in rule: wrist at x = 0 on the +y side, 15–20 cm from the surface, fingers open
    assert np.all(eps.reset_command[:, 0] == 0.0) and np.all(eps.reset_command[:, 1] > 0)
    lo, hi = shapes.WRIST_SURFACE_DISTANCE
    assert np.all((eps.surface_distance > lo - 0.005) & (eps.surface_distance < hi + 0.005))
    np.testing.assert_array_equal(eps.reset_command[:, 6:], np.tile(shapes.OPEN_FINGERS, (len(eps), 1)))
    for r in eps.obj_rotmat:
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    # deterministic, and the same as the generator gives for those samples
    again = shapes.mesh_objects([path], cache_dir=tmp_path / "cache").episodes["box_a"]
    np.testing.assert_array_equal(again.reset_command, eps.reset_command)
    base = shapes.stable_rotation(objs.pieces[0])
    direct = shapes.object_episodes("box_a", objs.surface_points[0], objs.file_scale[0], ("+z",), base_rotation=base)
    np.testing.assert_array_equal(direct.obj_rotmat, eps.obj_rotmat)
    # "+z": as modelled (standing on its 5 × 7 cm end)
    upright = shapes.mesh_objects([path], up="+z", cache_dir=tmp_path / "cache").episodes["box_a"]
    np.testing.assert_allclose(-upright.min_z, BOX[2] / 2, atol=2e-3)
    np.testing.assert_allclose(upright.obj_rotmat[:, 2], np.tile([0.0, 0.0, 1.0], (len(eps), 1)), atol=1e-12)


def test_mesh_units_are_checked_and_scaled(tmp_path):
    mm = _box(tmp_path / "box_mm.stl", unit=1e-3)
    with pytest.raises(ValueError, match=re.escape(str(mm)) + r".*largest extent is 120 m.*mesh_scale"):
        shapes.mesh_objects([mm], cache_dir=tmp_path / "cache")
    eps = shapes.mesh_objects([mm], mesh_scale=1e-3, cache_dir=tmp_path / "cache").episodes["box_mm"]
    assert eps.obj_scale[0] == pytest.approx(np.linalg.norm(BOX) / 2)


def test_training_data_takes_meshes_alone_or_with_named_objects(tmp_path, monkeypatch):
    monkeypatch.setenv("DEXWARP_CACHE", str(tmp_path / "cache"))
    box, cyl = _box(tmp_path / "box_a.obj"), _cylinder(tmp_path / "cyl_b.stl")
    only = episodes.load_training_data("", "", meshes=[box, cyl])
    assert only.objects.names == ("box_a", "cyl_b") and only.train == ("box_a", "cyl_b") and only.held_out == ()
    assert only.meshes == (str(box.resolve()), str(cyl.resolve()))
    assert only.reset_command["cyl_b"].shape == (shapes.EPISODES_PER_OBJECT, 12)
    mixed = episodes.load_training_data("", "", ("ball_8",), held_out=("cyl_b",), meshes=[box, cyl])
    assert mixed.objects.names == ("ball_8", "box_a", "cyl_b")
    assert mixed.train == ("ball_8", "box_a") and mixed.held_out == ("cyl_b",)
    with pytest.raises(ValueError, match=r"ball_8\.obj.*named like the objects \['ball_8'\]"):
        episodes.load_training_data("", "", ("ball_8",), meshes=[_box(tmp_path / "ball_8.obj")])


@pytest.mark.parametrize(
    "name, content, needle",
    [
        ("garbage.obj", "this is not a mesh\n", "no triangles"),
        ("empty.stl", "", "no triangles"),
        ("flat.obj", "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0.1 0.1 0\nf 1 2 3\nf 2 4 3\n", "encloses no volume"),
        ("absent.ply", None, "does not exist"),
    ],
)
def test_a_bad_mesh_file_is_a_clear_error_naming_it(tmp_path, name, content, needle):
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    with pytest.raises((ValueError, FileNotFoundError), match=re.escape(str(path)) + ".*" + needle):
        shapes.mesh_objects([path], cache_dir=tmp_path / "cache")


# --- dexwarp train / eval --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mesh_run(tmp_path_factory):
    """`dexwarp train --config` of a run config whose [train] and [evaluate] tables list meshes: one iteration on
    a box mesh (tiny networks), its own cache folder."""
    root = tmp_path_factory.mktemp("mesh_run")
    box, cyl = _box(root / "box_a.obj"), _cylinder(root / "cyl_b.stl")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEXWARP_CACHE", str(root / "cache"))
        enc_cfg = EncoderConfig(num_points=64, point_mlp=(16, 32), decoder_hidden=(32,))
        clouds = list(objects.builtin(["ball_8", "box_cube_6"]).surface_points)
        model, _ = pretrain(clouds, enc_cfg, PretrainConfig(epochs=1, batch_size=2), progress=False)
        cfg = RunConfig()
        cfg.encoder = enc_cfg
        cfg.policy = PolicyConfig(hidden_sizes=(16,), projection_dim=4)
        cfg.ppo.epochs, cfg.ppo.minibatches = 1, 1
        cfg.train.meshes = (str(box),)
        cfg.train.envs_per_object, cfg.train.iterations = 2, 1
        cfg.train.encoder = str(save_encoder(root / "encoder", model, {}))
        cfg.train.demo = str(write_test_demo(root / "demo.json"))
        cfg.train.out_dir = str(root / "run")
        cfg.evaluate.meshes = (str(cyl),)
        (root / "run.toml").write_text(cfg.to_toml())
        assert cli.main(["train", "--config", str(root / "run.toml"), "--quiet"]) == 0
        yield root, root / "run" / CHECKPOINT_FILE, box, cyl


def _eval(ckpt: Path, out: Path, *extra: str) -> dict:
    args = [
        "eval",
        "--checkpoint",
        str(ckpt),
        "--max-trajectories",
        "2",
        "--track",
        "easy",
        "--out",
        str(out),
        "--quiet",
        *extra,
    ]
    assert cli.main(args) == 0
    return json.loads((out / "eval.json").read_text())


def test_train_on_a_mesh_records_it(mesh_run):
    root, ckpt_path, box, _ = mesh_run
    ckpt = load_checkpoint(ckpt_path)
    assert ckpt["split"] == {"train": ["box_a"], "held_out": []}
    (record,) = ckpt["data"]["meshes"]
    assert record["path"] == paths.portable(box)
    assert re.fullmatch(r"[0-9a-f]{64}", record["sha256"])
    assert len(list((root / "cache" / "objects").glob("*.npz"))) == 1  # the decomposition, cached
    # a resumed run refuses a mesh file that changed since
    changed = dict(ckpt, data=dict(ckpt["data"], meshes=[dict(record, sha256="0" * 64)]))
    cfg = RunConfig.from_dict(ckpt["config"])
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEXWARP_CACHE", str(root / "cache"))
        with pytest.raises(ValueError, match="box_a.obj.*changed since the checkpoint"):
            Trainer(cfg, resume=changed, progress=False)


def test_eval_of_meshes_decomposes_once_then_hits_the_cache(mesh_run, tmp_path, monkeypatch):
    import coacd

    _, ckpt, box, cyl = mesh_run
    cache = tmp_path / "cache"
    monkeypatch.setenv("DEXWARP_CACHE", str(cache))
    first = _eval(ckpt, tmp_path / "first", "--mesh", str(cyl), "--mesh", str(box))
    assert list(first["per_object"]) == ["cyl_b", "box_a"]  # the meshes only, in the order given
    assert first["per_object"]["box_a"]["split"] == "train" and first["per_object"]["cyl_b"]["split"] == "unseen"
    assert first["easy"]["episodes"] == 4 and first["no_warp_baseline"]["easy"]["episodes"] == 4
    assert first["data"]["meshes"] == [str(cyl.resolve()), str(box.resolve())]
    entries = sorted((cache / "objects").glob("*.npz"))
    assert len(entries) == 2 and all(re.fullmatch(r"[0-9a-f]{64}\.npz", e.name) for e in entries)

    def no_coacd(*args, **kwargs):
        raise AssertionError("CoACD ran although the decompositions are cached")

    monkeypatch.setattr(coacd, "run_coacd", no_coacd)
    second = _eval(ckpt, tmp_path / "second", "--mesh", str(cyl), "--mesh", str(box))
    assert sorted((cache / "objects").glob("*.npz")) == entries
    for key in ("easy", "no_warp_baseline", "per_object"):
        assert second[key] == first[key]


def test_eval_takes_the_meshes_of_the_run_config(mesh_run, tmp_path):
    root, ckpt, box, cyl = mesh_run
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEXWARP_CACHE", str(root / "cache"))
        report = _eval(ckpt, tmp_path / "default")  # the checkpoint's [evaluate] meshes
        assert list(report["per_object"]) == ["cyl_b"] and report["evaluate"]["meshes"] == [str(cyl)]
        other = tmp_path / "other.toml"
        other.write_text(f"[evaluate]\nmeshes = [{json.dumps(str(box))}]\nmax_trajectories = 1\n")
        report = _eval(ckpt, tmp_path / "config", "--config", str(other), "--objects", "ball_8")
        assert list(report["per_object"]) == ["ball_8", "box_a"]  # --objects adds objects to the meshes
        assert report["per_object"]["box_a"]["trajectories"] == 2  # the command line's option beats the file's
        assert report["evaluate"]["meshes"] == [str(box)]


def test_eval_names_a_bad_mesh_file(mesh_run, tmp_path):
    _, ckpt, _, _ = mesh_run
    bad = tmp_path / "broken.obj"
    bad.write_text("v 0 0 0\n")
    with pytest.raises(ValueError, match=re.escape(str(bad))):
        _eval(ckpt, tmp_path / "out", "--mesh", str(bad))


def test_eval_without_objects_takes_the_meshes_the_checkpoint_trained_on(mesh_run, tmp_path):
    """No --mesh, --meshdata or [evaluate] meshes: the run's own mesh files, from the checkpoint's records."""
    root, ckpt, _, _ = mesh_run
    plain = tmp_path / "plain.toml"
    plain.write_text("[evaluate]\nmax_trajectories = 2\n")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEXWARP_CACHE", str(root / "cache"))
        report = _eval(ckpt, tmp_path / "own", "--config", str(plain))
    assert list(report["per_object"]) == ["box_a"] and report["per_object"]["box_a"]["split"] == "train"
    assert report["evaluate"]["meshes"] == []  # the meshes are the report's `data`, not its [evaluate] table
