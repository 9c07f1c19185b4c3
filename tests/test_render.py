"""``dexwarp render``: backend choice and the no-GL fallback (matplotlib), on a trace the rapier engine
recorded; the MuJoCo backend where an OpenGL platform works."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from PIL import Image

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
    trace = {"trace_palm_pose": np.zeros((3, 7)), "trace_obj_pose": np.zeros((3, 7)), "trace_joint_pos": np.zeros((3, 17))}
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
    render.register(parser.add_subparsers())
    out = tmp_path / "cmd.gif"
    args = parser.parse_args(["render", "--object", BOTTLE, "--out", str(out), "--size", "200x120"])
    assert args.func(args) == 0
    assert "drawn with matplotlib" in capsys.readouterr().out
    assert _frames(out)[0].shape == (120, 200, 3)
    with pytest.raises(SystemExit, match="--size"):
        render._parse_size("big")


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
