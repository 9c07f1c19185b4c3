"""``dexwarp render``: one episode of the rapier engine as an animated GIF, so a user can see what happened.

The episode is simulated by the rapier engine with its trace recorded (``engine.rollout(batch,
record=...)``: palm pose, object pose and the 17 joint positions after every control step). The trace is
then drawn by one of two backends:

* ``mujoco``: the scene's MuJoCo model (``mjmodel.build_mjcf``, generated from the engine's own hand
  description) is used purely as a viewer: each frame sets the hand joints and the object pose from the
  trace, runs forward kinematics and renders offscreen. Needs an OpenGL platform for MuJoCo (``MUJOCO_GL``
  = ``egl`` or ``osmesa``). Probing and drawing both run in a subprocess with ``MUJOCO_GL`` set: MuJoCo
  fixes its platform when it is first imported (so a process that already imported it cannot switch), and a
  failed GL context can take the process down.
* ``matplotlib``: the palm path and the object trajectory in 3-D plus the object height over time, growing
  frame by frame. Always available; chosen automatically when no GL platform works.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .crosscheck import Scenario, make_scenario
from .mjmodel import HandSpec, build_mjcf

GL_PLATFORMS = ("egl", "osmesa")  # MuJoCo's headless platforms, in order of preference
GL_PROBE_TIMEOUT_S = 60.0
DEFAULT_SIZE = (640, 360)  # GIF frame width, height in pixels
DEFAULT_FPS = 20.0  # one frame per control step plays in real time (20 Hz policy, task-spec §1)
# Free camera for the MuJoCo backend: looks at the space above the table centre where grasps happen.
CAMERA_LOOKAT = (0.0, 0.0, 0.7)
CAMERA_DISTANCE = 0.6
CAMERA_AZIMUTH = 135.0  # degrees
CAMERA_ELEVATION = -20.0  # degrees

_PROBE_SCRIPT = """
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom type="sphere" size="0.1"/></worldbody></mujoco>')
r = mujoco.Renderer(m, 16, 16)
d = mujoco.MjData(m)
r.update_scene(d)
assert r.render().shape == (16, 16, 3)
"""


def gl_platform_works(platform: str) -> bool:
    """Whether MuJoCo can render offscreen with ``MUJOCO_GL=platform`` (probed in a subprocess)."""
    env = dict(os.environ, MUJOCO_GL=platform)
    if platform == "osmesa":
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE_SCRIPT], env=env, capture_output=True,
                              timeout=GL_PROBE_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


def choose_backend(requested: str = "auto", platforms: Sequence[str] | None = None) -> tuple[str, str | None]:
    """(backend, GL platform): ``requested`` is "auto", "mujoco" or "matplotlib".

    "auto" takes the first working platform of ``platforms`` (``$MUJOCO_GL`` alone when it is set, else
    ``GL_PLATFORMS``) and falls back to matplotlib when none works; "mujoco" raises when none works."""
    if requested not in ("auto", "mujoco", "matplotlib"):
        raise ValueError(f"backend: expected 'auto', 'mujoco' or 'matplotlib', got {requested!r}")
    if requested == "matplotlib":
        return "matplotlib", None
    if platforms is None:
        platforms = (os.environ["MUJOCO_GL"],) if os.environ.get("MUJOCO_GL") else GL_PLATFORMS
    for platform in platforms:
        if gl_platform_works(platform):
            return "mujoco", platform
    if requested == "mujoco":
        raise RuntimeError(f"backend 'mujoco': no OpenGL platform works for MuJoCo (tried MUJOCO_GL = "
                           f"{', '.join(platforms)}); use --backend matplotlib")
    return "matplotlib", None


def _check_trace(trace: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        palm = np.asarray(trace["trace_palm_pose"], dtype=float)
        obj = np.asarray(trace["trace_obj_pose"], dtype=float)
        joints = np.asarray(trace["trace_joint_pos"], dtype=float)
    except KeyError as exc:
        raise KeyError(f"trace: missing {exc.args[0]!r} (record the episode with engine.rollout(..., record=...))") from None
    if palm.ndim != 2 or palm.shape[1] != 7 or len(palm) == 0:
        raise ValueError(f"trace_palm_pose: expected shape (S >= 1, 7), got {palm.shape}")
    if obj.shape != palm.shape:
        raise ValueError(f"trace_obj_pose: expected shape {palm.shape}, got {obj.shape}")
    if joints.ndim != 2 or joints.shape[0] != len(palm):
        raise ValueError(f"trace_joint_pos: expected shape ({len(palm)}, J), got {joints.shape}")
    return palm, obj, joints


def _save_gif(frames: list[np.ndarray], out: Path, fps: float) -> None:
    from PIL import Image

    if not frames:
        raise ValueError("no frames to write")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    out.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(out, save_all=True, append_images=images[1:], duration=max(1, int(round(1000.0 / fps))),
                   loop=0, optimize=False)


def _draw_mujoco_in_subprocess(xml: str, hand_desc: dict[str, Any], trace: dict[str, Any], out: Path,
                               platform: str, size: tuple[int, int], fps: float) -> int:
    """Runs ``render_mujoco`` in a child process with ``MUJOCO_GL=platform``; returns the frame count."""
    import json
    import tempfile

    from PIL import Image

    with tempfile.TemporaryDirectory(prefix="dexwarp-render-") as tmp:
        folder = Path(tmp)
        (folder / "scene.xml").write_text(xml)
        (folder / "hand.json").write_text(json.dumps(hand_desc))
        np.savez(folder / "trace.npz", **{k: np.asarray(v) for k, v in trace.items()})
        env = dict(os.environ, MUJOCO_GL=platform)
        if platform == "osmesa":
            env.setdefault("PYOPENGL_PLATFORM", "osmesa")
        package_parent = str(Path(__file__).resolve().parents[2])  # the folder holding dexwarp_rs
        env["PYTHONPATH"] = os.pathsep.join([package_parent] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        cmd = [sys.executable, "-m", "dexwarp_rs.fidelity.render", str(folder), str(Path(out).resolve()), str(size[0]),
               str(size[1]), repr(float(fps))]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"MuJoCo rendering (MUJOCO_GL={platform}) failed:\n{proc.stderr[-2000:]}")
    return int(Image.open(out).n_frames)


def _draw_main(argv: Sequence[str]) -> int:
    """Child-process entry of ``_draw_mujoco_in_subprocess``: FOLDER OUT WIDTH HEIGHT FPS."""
    import json

    import mujoco

    folder, out, width, height, fps = argv
    model = mujoco.MjModel.from_xml_path(str(Path(folder) / "scene.xml"))
    hand_desc = json.loads((Path(folder) / "hand.json").read_text())
    with np.load(Path(folder) / "trace.npz") as z:
        trace = {k: z[k] for k in z.files}
    render_mujoco(trace, model, hand_desc, Path(out), size=(int(width), int(height)), fps=float(fps))
    return 0


def render_mujoco(trace: dict[str, Any], model, hand_desc: dict[str, Any], out: Path, *,
                  size: tuple[int, int] = DEFAULT_SIZE, fps: float = DEFAULT_FPS) -> int:
    """Draws a recorded trace with MuJoCo's offscreen renderer; returns the number of frames written.

    ``model`` is the episode's scene (``mjmodel.build_model``); this process's MuJoCo must have been
    imported with a working ``MUJOCO_GL`` (``render_episode`` runs it in a child process that has one)."""
    import mujoco

    palm, obj, joints = _check_trace(trace)
    spec = HandSpec.parse(hand_desc)
    if joints.shape[1] != len(spec.joints):
        raise ValueError(f"trace_joint_pos: {joints.shape[1]} joints, the hand has {len(spec.joints)}")
    width, height = size
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    data = mujoco.MjData(model)
    qadr = [model.jnt_qposadr[model.joint(f"hand/{j.name}").id] for j in spec.joints]
    obj_adr = model.jnt_qposadr[model.joint("object").id]
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = CAMERA_LOOKAT
    camera.distance = CAMERA_DISTANCE
    camera.azimuth = CAMERA_AZIMUTH
    camera.elevation = CAMERA_ELEVATION
    frames = []
    with mujoco.Renderer(model, height, width) as renderer:
        for t in range(len(palm)):
            data.qpos[qadr] = joints[t]
            x, y, z, qx, qy, qz, qw = obj[t]
            data.qpos[obj_adr:obj_adr + 7] = [x, y, z, qw, qx, qy, qz]
            mujoco.mj_kinematics(model, data)
            renderer.update_scene(data, camera)
            frames.append(renderer.render().copy())
    _save_gif(frames, out, fps)
    return len(frames)


def render_matplotlib(trace: dict[str, Any], out: Path, *, title: str = "", settled_z: float | None = None,
                      goal: Sequence[float] | None = None, size: tuple[int, int] = DEFAULT_SIZE,
                      fps: float = DEFAULT_FPS) -> int:
    """Draws a recorded trace as a growing 3-D plot of the palm path and the object trajectory plus the
    object height over time; returns the number of frames written. Needs no OpenGL."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    palm, obj, _ = _check_trace(trace)
    steps = np.arange(len(palm))
    dpi = 80
    fig = plt.figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.14, top=0.9, wspace=0.25)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    axz = fig.add_subplot(1, 2, 2)
    both = np.concatenate([palm[:, :3], obj[:, :3]])
    lo, hi = both.min(axis=0), both.max(axis=0)
    half = max(float((hi - lo).max()) / 2, 0.05)
    mid = (lo + hi) / 2
    z_lo = min(obj[:, 2].min(), palm[:, 2].min()) - 0.02
    z_hi = max(obj[:, 2].max(), palm[:, 2].max(), goal[2] if goal is not None else -np.inf) + 0.02
    frames = []
    for t in range(len(palm)):
        ax3.cla()
        axz.cla()
        ax3.plot(*palm[: t + 1, :3].T, color="tab:blue", label="palm")
        ax3.plot(*obj[: t + 1, :3].T, color="tab:orange", label="object")
        ax3.scatter(*palm[t, :3], color="tab:blue", s=20)
        ax3.scatter(*obj[t, :3], color="tab:orange", s=20)
        if goal is not None:
            ax3.scatter(*goal, color="tab:green", marker="*", s=60, label="goal")
        ax3.set_xlim(mid[0] - half, mid[0] + half)
        ax3.set_ylim(mid[1] - half, mid[1] + half)
        ax3.set_zlim(mid[2] - half, mid[2] + half)
        ax3.set_xlabel("x [m]")
        ax3.set_ylabel("y [m]")
        ax3.set_zlabel("z [m]")
        ax3.legend(loc="upper left", fontsize=7)
        axz.plot(steps[: t + 1], obj[: t + 1, 2], color="tab:orange", label="object z")
        axz.plot(steps[: t + 1], palm[: t + 1, 2], color="tab:blue", label="palm z")
        if settled_z is not None:
            axz.axhline(settled_z, color="grey", lw=0.8, ls=":", label="settled")
        if goal is not None:
            axz.axhline(goal[2], color="tab:green", lw=0.8, ls="--", label="goal z")
        axz.set_xlim(0, max(len(palm) - 1, 1))
        axz.set_ylim(z_lo, z_hi)
        axz.set_xlabel("control step")
        axz.set_ylabel("z [m]")
        axz.legend(loc="upper left", fontsize=7)
        fig.suptitle(f"{title}  step {t}/{len(palm) - 1}" if title else f"step {t}/{len(palm) - 1}", fontsize=9)
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    _save_gif(frames, out, fps)
    return len(frames)


def render_episode(scenario: Scenario, episode_index: int, out: Path, *, backend: str = "auto",
                   size: tuple[int, int] = DEFAULT_SIZE, fps: float = DEFAULT_FPS) -> dict[str, Any]:
    """Simulates one episode of a ``crosscheck.Scenario`` in the rapier engine with its trace recorded and
    draws it; returns the engine's result for the episode plus ``backend`` and ``frames``."""
    if not 0 <= episode_index < len(scenario.episodes):
        raise ValueError(f"episode: expected 0..{len(scenario.episodes) - 1}, got {episode_index}")
    chosen, platform = choose_backend(backend)
    episode = scenario.episodes[episode_index]
    result = scenario.engine.rollout(scenario.batch([episode]), record=np.array([True]))
    trace = {k: result[k][0] for k in ("trace_palm_pose", "trace_obj_pose", "trace_joint_pos")}
    row = {k: (v[0] if isinstance(v, (np.ndarray, list)) and len(v) == 1 else v) for k, v in result.items()
           if not k.startswith("trace_")}
    if chosen == "mujoco":
        xml = build_mjcf(scenario.hand_desc, scenario.task_config,
                                    scenario.objects.pieces[episode.object_index], episode.scale, episode.rotation,
                                    episode.mass, episode.friction)
        frames = _draw_mujoco_in_subprocess(xml, scenario.hand_desc, trace, out, platform, size, fps)
    else:
        goal = scenario.task_config["criteria"]["goal"]
        outcome = f"success={bool(row['success'])} held={bool(row['held'])}"
        frames = render_matplotlib(trace, out, title=f"{episode.label}: {outcome}",
                                   settled_z=float(row["settled_pos"][2]), goal=goal, size=size, fps=fps)
    row.update(backend=chosen, gl_platform=platform, frames=frames, episode=episode.label)
    return row


def register(subparsers: argparse._SubParsersAction) -> None:
    """Adds ``dexwarp render``."""
    p = subparsers.add_parser(
        "render", help="draw one episode of the rapier engine as an animated GIF",
        description="Simulates one episode (a GraspM3 replay, or a built-in shape with a scripted grasp) in "
                    "the rapier engine with its trace recorded and writes an animated GIF: MuJoCo's "
                    "offscreen renderer when an OpenGL platform works (MUJOCO_GL=egl or osmesa), else a "
                    "matplotlib plot of the palm path and the object trajectory.")
    p.add_argument("--hand", help="hand URDF (default: the official URDF from the data folder, else the built-in hand)")
    p.add_argument("--meshdata", help="GraspM3-layout meshdata folder (with --trajectories)")
    p.add_argument("--trajectories", help="GraspM3 trajectories folder (with --meshdata)")
    p.add_argument("--object", help="object name (default: the first object)")
    p.add_argument("--episode", type=int, default=0, help="trajectory / episode index of that object (default 0)")
    p.add_argument("--profile", choices=("physical", "challenge"), default="physical", help="physics profile")
    p.add_argument("--mass", type=float, help="object mass in kg (default: the config's)")
    p.add_argument("--friction", type=float, help="object friction (default: the config's)")
    p.add_argument("--backend", choices=("auto", "mujoco", "matplotlib"), default="auto",
                   help="drawing backend (default: MuJoCo when OpenGL works, else matplotlib)")
    p.add_argument("--size", default=f"{DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}", help="frame size WxH in pixels")
    p.add_argument("--fps", type=float, default=DEFAULT_FPS, help="GIF frame rate (default: 20, real time)")
    p.add_argument("--out", required=True, help="output GIF path")
    p.set_defaults(func=main)


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--size: expected WxH, e.g. 480x360, got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise SystemExit(f"--size: each side must be in 16..4096 pixels, got {text!r}")
    return w, h


def main(args: argparse.Namespace) -> int:
    size = _parse_size(args.size)
    if not (math.isfinite(args.fps) and args.fps > 0):
        raise SystemExit(f"--fps: expected a positive number, got {args.fps}")
    if args.episode < 0:
        raise SystemExit(f"--episode: expected >= 0, got {args.episode}")
    try:
        scenario = make_scenario(hand=args.hand, meshdata=args.meshdata, trajectories=args.trajectories,
                                 object_names=[args.object] if args.object else None,
                                 max_episodes=args.episode + 1, profile=args.profile, mass=args.mass,
                                 friction=args.friction, first_object_only=True)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        raise SystemExit(f"dexwarp render: {exc}") from exc
    index = args.episode
    if index >= len(scenario.episodes):
        raise SystemExit(f"--episode: {scenario.objects.names[0]} has only {len(scenario.episodes)} episodes")
    row = render_episode(scenario, index, Path(args.out), backend=args.backend, size=size, fps=args.fps)
    print(f"{row['episode']}: success={bool(row['success'])} held={bool(row['held'])} "
          f"final lift {float(row['final_lift']):.3f} m; {row['frames']} frames drawn with {row['backend']}"
          + (f" (MUJOCO_GL={row['gl_platform']})" if row["gl_platform"] else "") + f" → {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(_draw_main(sys.argv[1:]))
