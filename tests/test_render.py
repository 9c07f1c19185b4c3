"""``dexwarp render``: backend choice and the no-GL fallback (matplotlib), on a trace the rapier engine
recorded; the MuJoCo backend where an OpenGL platform works; a trained policy beside the no-warp replay
(``--checkpoint``) and any mesh file (``--mesh``)."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from dexwarp_rs import cli, render_cmd
from dexwarp_rs.core import paths
from dexwarp_rs.fidelity import crosscheck as xc
from dexwarp_rs.fidelity import render

BOTTLE = "bottle"  # a built-in object: rendering needs no reference data


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    # The built-in hand and objects whether or not the reference data is there (an empty data folder hides it).
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEXWARP_DATA", str(tmp_path_factory.mktemp("no_data")))
        return xc.make_scenario(hand=str(paths.builtin_hand_urdf()), object_names=[BOTTLE], max_episodes=1)


def _frames(path) -> list[np.ndarray]:
    im = Image.open(path)
    out = []
    for k in range(im.n_frames):
        im.seek(k)
        out.append(np.asarray(im.convert("RGB")))
    return out


def test_auto_backend_falls_back_to_matplotlib_without_gl():
    assert render.choose_backend("auto", platforms=("no-such-gl",)) == ("matplotlib", None)
    assert render.choose_backend("matplotlib") == ("matplotlib", None)
    with pytest.raises(RuntimeError, match="no OpenGL platform works"):
        render.choose_backend("mujoco", platforms=("no-such-gl",))
    with pytest.raises(ValueError, match="backend"):
        render.choose_backend("vulkan")
    assert not render.gl_platform_works("no-such-gl")


def test_fallback_draws_every_control_step_of_the_recorded_trace(scenario, tmp_path, monkeypatch):
    # No usable GL platform: MUJOCO_GL names one that does not exist, so "auto" must fall back.
    monkeypatch.setenv("MUJOCO_GL", "no-such-gl")
    out = tmp_path / "episode.gif"
    row = render.render_episode(scenario, 0, out, backend="auto", size=(320, 200), fps=10.0)
    assert row["backend"] == "matplotlib" and row["gl_platform"] is None
    plan_len = len(scenario.episodes[0].plan)
    frames = _frames(out)
    assert row["frames"] == plan_len + 1 == len(frames)  # control step 0 (after the warm-up) + every frame
    assert frames[0].shape == (200, 320, 3)
    # the plot grows: the last frame differs from the first
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).sum() > 0
    assert Image.open(out).info["duration"] == 100


def test_trace_errors_name_the_missing_or_misshapen_field(tmp_path):
    trace = {
        "trace_palm_pose": np.zeros((3, 7)),
        "trace_obj_pose": np.zeros((3, 7)),
        "trace_joint_pos": np.zeros((3, 17)),
    }
    bad = dict(trace)
    del bad["trace_obj_pose"]
    with pytest.raises(KeyError, match="trace_obj_pose"):
        render.render_matplotlib(bad, tmp_path / "x.gif")
    bad = dict(trace, trace_obj_pose=np.zeros((2, 7)))
    with pytest.raises(ValueError, match="trace_obj_pose: expected shape"):
        render.render_matplotlib(bad, tmp_path / "x.gif")


def test_render_command_writes_a_gif(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MUJOCO_GL", "no-such-gl")
    (tmp_path / "no_data").mkdir()
    monkeypatch.setenv("DEXWARP_DATA", str(tmp_path / "no_data"))  # the built-in hand and objects
    parser = argparse.ArgumentParser()
    render_cmd.register(parser.add_subparsers())
    out = tmp_path / "cmd.gif"
    args = parser.parse_args(["render", "--object", BOTTLE, "--out", str(out), "--size", "200x120"])
    assert args.func(args) == 0
    assert "drawn with matplotlib" in capsys.readouterr().out
    assert _frames(out)[0].shape == (120, 200, 3)
    with pytest.raises(SystemExit, match="--size"):
        render_cmd.parse_size("big")


def test_render_help_does_not_load_torch():
    """`dexwarp render --help` builds the render parser only: the --checkpoint half (torch) loads when it runs."""
    code = "import sys, dexwarp_rs.cli as c; c.build_parser('render'); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "False"


def test_side_by_side_joins_panels_and_holds_the_shorter_ones_last_frame():
    a = [np.full((4, 3, 3), k, np.uint8) for k in range(3)]
    b = [np.full((4, 5, 3), 10 + k, np.uint8) for k in range(2)]
    frames = render.side_by_side([a, b])
    assert len(frames) == 3 and frames[0].shape == (4, 8, 3)
    assert (frames[2][:, :3] == 2).all() and (frames[2][:, 3:] == 11).all()
    with pytest.raises(ValueError, match="height"):
        render.side_by_side([a, [np.zeros((5, 3, 3), np.uint8)]])
    labelled = render.label_frame(np.zeros((40, 120, 3), np.uint8), "policy: success=True")
    assert labelled.shape == (40, 120, 3) and labelled[:4].max() == 255 and labelled[-4:].max() == 0


@pytest.fixture(scope="module")
def policy_model(tmp_path_factory):
    """A 1-iteration run of the real trainer (tiny networks) on the built-in bottle, exported as a model folder."""
    import torch

    from _support import write_test_demo
    from dexwarp_rs.core.config import EncoderConfig, PolicyConfig, PretrainConfig, RunConfig
    from dexwarp_rs.data import objects
    from dexwarp_rs.learn.checkpoint import CHECKPOINT_FILE, export_model
    from dexwarp_rs.learn.encoder import pretrain, save_encoder
    from dexwarp_rs.learn.train import Trainer

    torch.set_num_threads(1)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEXWARP_DATA", str(tmp_path_factory.mktemp("no_data")))  # the built-in hand
        enc_cfg = EncoderConfig(num_points=64, point_mlp=(16, 32), decoder_hidden=(32,))
        model, _ = pretrain(
            list(objects.builtin([BOTTLE]).surface_points),
            enc_cfg,
            PretrainConfig(epochs=1, batch_size=1),
            progress=False,
        )
        cfg = RunConfig()
        cfg.encoder = enc_cfg
        cfg.policy = PolicyConfig(hidden_sizes=(16,), projection_dim=4)
        cfg.ppo.epochs, cfg.ppo.minibatches = 1, 1
        cfg.train.objects = (BOTTLE,)
        cfg.train.envs_per_object, cfg.train.iterations = 2, 1
        cfg.train.encoder = str(save_encoder(tmp_path_factory.mktemp("enc"), model, {}))
        cfg.train.demo = str(write_test_demo(tmp_path_factory.mktemp("demo") / "demo.json"))
        cfg.train.out_dir = str(tmp_path_factory.mktemp("run"))
        Trainer(cfg, progress=False).run()
    folder = tmp_path_factory.mktemp("model")
    export_model(f"{cfg.train.out_dir}/{CHECKPOINT_FILE}", folder)
    return folder


def test_render_checkpoint_draws_the_policy_beside_the_no_warp_replay(policy_model, tmp_path, monkeypatch, capsys):
    from dexwarp_rs.data.episodes import load_training_data, observe, replay
    from dexwarp_rs.learn.evaluate import load_policy

    monkeypatch.setenv("MUJOCO_GL", "no-such-gl")
    (tmp_path / "no_data").mkdir()
    monkeypatch.setenv("DEXWARP_DATA", str(tmp_path / "no_data"))  # the built-in objects
    out, report = tmp_path / "policy.gif", tmp_path / "policy.json"
    argv = ["render", "--checkpoint", str(policy_model), "--object", BOTTLE, "--episode", "1"]
    argv += ["--backend", "matplotlib", "--size", "160x100", "--out", str(out), "--json", str(report)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert f"{BOTTLE}#1: policy: success=" in printed and "; no warp: success=" in printed
    frames = _frames(out)
    assert frames[0].shape == (100, 2 * 160, 3)  # two panels of --size side by side
    row = json.loads(report.read_text())
    assert row["episode"] == f"{BOTTLE}#1" and row["backend"] == "matplotlib" and row["frames"] == len(frames)
    assert set(row["episodes"]) == {"policy", "no_warp"}
    for key in ("policy", "no_warp"):
        assert isinstance(row["episodes"][key]["success"], bool) and isinstance(row["episodes"][key]["held"], bool)
    assert len(row["action"]) == 12 and max(abs(a) for a in row["action"]) <= 1.0
    # the no-warp panel is the episode pipeline's zero-action replay of the demo on that episode
    trained = load_policy(policy_model)
    engine, _ = trained.make_engine()
    data = load_training_data("", "", (BOTTLE,))
    ids = dict(zip(data.objects.names, data.objects.register(engine)))
    result = replay(engine, trained.demo, observe(engine, data, ids, [(BOTTLE, 1)], None, None), np.zeros((1, 12)))
    assert row["episodes"]["no_warp"]["final_lift"] == pytest.approx(float(result["final_lift"][0]), abs=1e-9)
    assert row["episodes"]["no_warp"]["success"] == bool(result["success"][0])
    with pytest.raises(SystemExit, match="--profile"):
        cli.main(argv[:-2] + ["--profile", "challenge" if trained.profile == "physical" else "physical"])


def test_render_mesh_file(tmp_path, monkeypatch, capsys):
    import trimesh

    monkeypatch.setenv("MUJOCO_GL", "no-such-gl")
    (tmp_path / "no_data").mkdir()
    monkeypatch.setenv("DEXWARP_DATA", str(tmp_path / "no_data"))
    monkeypatch.setenv("DEXWARP_CACHE", str(tmp_path / "cache"))
    mesh = tmp_path / "my_box.obj"
    trimesh.creation.box(extents=(0.05, 0.05, 0.12)).export(mesh)
    out = tmp_path / "mesh.gif"
    argv = ["render", "--mesh", str(mesh), "--backend", "matplotlib", "--size", "120x80", "--out", str(out)]
    assert cli.main(argv) == 0
    assert capsys.readouterr().out.startswith("my_box#0: ")
    assert _frames(out)[0].shape == (80, 120, 3)
    # millimetres read as metres: the error names the file and the option that fixes it
    with pytest.raises(SystemExit, match=r"my_box\.obj.*--mesh-scale"):
        cli.main(argv[:-2] + ["--mesh-scale", "1000", "--out", str(tmp_path / "big.gif")])
    with pytest.raises(SystemExit, match="--mesh"):
        cli.main(argv + ["--object", BOTTLE])


def test_render_bad_mesh_path_names_the_file(tmp_path):
    missing = tmp_path / "no_such_mesh.stl"
    with pytest.raises(SystemExit, match="no_such_mesh.stl: mesh file does not exist"):
        cli.main(["render", "--mesh", str(missing), "--out", str(tmp_path / "x.gif")])


def test_mujoco_backend_renders_the_scene_where_gl_works(scenario, tmp_path):
    platform = next((p for p in render.GL_PLATFORMS if render.gl_platform_works(p)), None)
    if platform is None:
        pytest.skip("no OpenGL platform for MuJoCo on this machine (the fallback is tested above)")
    out = tmp_path / "mj.gif"
    row = render.render_episode(scenario, 0, out, backend="mujoco", size=(160, 120))
    assert row["backend"] == "mujoco"
    frames = _frames(out)
    assert len(frames) == len(scenario.episodes[0].plan) + 1
    assert frames[0].std() > 1.0  # a scene, not a blank image


def _lifted_trace(scenario, lift: float = 0.3) -> dict:
    """The rapier engine's recorded trace of the bottle episode, with the hand and the object raised by up to
    ``lift`` over its second half (the virtual z joint and the object's z: the viewer poses the hand from the
    joints), as a successful lift to the goal 0.3 m above the table looks."""
    e = scenario.episodes[0]
    result = scenario.engine.rollout(scenario.batch([e]), record=np.array([True]))
    trace = {k: np.array(result[k][0]) for k in ("trace_palm_pose", "trace_obj_pose", "trace_joint_pos")}
    n = len(trace["trace_palm_pose"])
    ramp = lift * np.clip((np.arange(n) - n / 2) / (n / 4), 0.0, 1.0)
    z_joint = next(i for i, j in enumerate(scenario.hand_desc["joints"]) if j["command"] == {"action": 2})
    trace["trace_joint_pos"][:, z_joint] += ramp
    trace["trace_palm_pose"][:, 2] += ramp
    trace["trace_obj_pose"][:, 2] += ramp
    return trace


def _pixels(model, data, camera, points: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Where ``points`` (K, 3) land in a ``size`` (w, h) image of ``camera``, by MuJoCo's own camera: the
    mono camera ``mjv_updateScene`` sets up (the average of its two eyes) and its frustum."""
    import mujoco

    width, height = size
    scn = mujoco.MjvScene(model, 2000)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, camera, mujoco.mjtCatBit.mjCAT_ALL, scn)
    cam = mujoco.mjv_averageCamera(scn.camera[0], scn.camera[1])
    forward, up = np.asarray(cam.forward), np.asarray(cam.up)
    right = np.cross(forward, up)
    rel = points - np.asarray(cam.pos)
    depth = rel @ forward
    assert np.all(depth > cam.frustum_near)
    half_h = (cam.frustum_top - cam.frustum_bottom) / 2
    half_w = cam.frustum_width / 2 if cam.frustum_width else half_h * width / height
    x = (rel @ right) / depth * cam.frustum_near - cam.frustum_center
    y = (rel @ up) / depth * cam.frustum_near - (cam.frustum_top + cam.frustum_bottom) / 2
    return np.stack([width / 2 * (1 + x / half_w), height / 2 * (1 - y / half_h)], axis=1)


def test_the_camera_keeps_the_hand_and_the_object_in_view_through_the_lift(scenario):
    import mujoco

    size = (320, 200)
    trace = _lifted_trace(scenario)
    model = render.episode_model(scenario, 0)
    lookat, distance = render.camera_track(trace, model, scenario.hand_desc, size)
    assert lookat.shape == (len(trace["trace_palm_pose"]), 3) and distance.shape == (len(lookat),)
    spec_joints = [model.jnt_qposadr[model.joint(f"hand/{j['name']}").id] for j in scenario.hand_desc["joints"]]
    obj_adr = model.jnt_qposadr[model.joint("object").id]
    data = mujoco.MjData(model)
    geoms = render.framed_geoms(model, scenario.hand_desc)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.azimuth, camera.elevation = render.CAMERA_AZIMUTH, render.CAMERA_ELEVATION
    old = mujoco.MjvCamera()  # the fixed camera render drew with before it tracked
    old.type = mujoco.mjtCamera.mjCAMERA_FREE
    old.lookat[:], old.distance, old.azimuth, old.elevation = (0.0, 0.0, 0.7), 0.6, 135.0, -20.0
    lost_by_the_fixed_camera = 0
    for t in range(len(lookat)):
        data.qpos[spec_joints] = trace["trace_joint_pos"][t]
        x, y, z, qx, qy, qz, qw = trace["trace_obj_pose"][t]
        data.qpos[obj_adr : obj_adr + 7] = [x, y, z, qw, qx, qy, qz]
        mujoco.mj_kinematics(model, data)
        # the palm and the object (their recorded positions) and every hand and object geom's centre
        points = np.vstack([trace["trace_palm_pose"][t, :3], trace["trace_obj_pose"][t, :3], data.geom_xpos[geoms]])
        camera.lookat[:], camera.distance = lookat[t], distance[t]
        px = _pixels(model, data, camera, points, size)
        assert np.all((px >= 0) & (px <= size)), (t, px)
        px_old = _pixels(model, data, old, points[:2], size)
        lost_by_the_fixed_camera += not np.all((px_old >= 0) & (px_old <= size))
    assert lost_by_the_fixed_camera > 0  # the lift leaves the old fixed frame: the case this camera is for
    # the framing is smooth: the look-at point moves at most a few cm between frames
    assert np.abs(np.diff(lookat, axis=0)).max() < 0.05
