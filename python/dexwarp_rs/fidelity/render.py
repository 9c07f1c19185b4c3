"""Drawing recorded episodes of the rapier engine as an animated GIF (``dexwarp render``, whose command is
``dexwarp_rs.render_cmd``), so a user can see what happened.

The episodes are given (a ``crosscheck.Scenario``'s, ``render_episode``; or any engine batch, ``draw_rollout``)
and simulated by the rapier engine with their traces recorded (``engine.rollout(batch, record=...)``: palm pose,
object pose and the 17 joint positions after every control step). Several episodes are drawn side by side,
one labelled panel each (``draw_panels``: e.g. a trained policy's episode beside the no-warp replay). A trace
is drawn by one of two backends:

* ``mujoco``: the scene's MuJoCo model (``mjmodel.build_model``, generated from the engine's own hand
  description) is used purely as a viewer: each frame sets the hand joints and the object pose from the
  trace, runs forward kinematics and renders offscreen. The camera follows the hand and the object
  (``camera_track``): it looks at the middle of what it frames and backs off just enough that every hand and
  object geom stays in the picture, both smoothed over ``CAMERA_WINDOW`` frames, so a lifted object does not
  leave the frame. Needs an OpenGL platform for MuJoCo (``MUJOCO_GL`` = ``egl`` or ``osmesa``). Probing and
  drawing both run in a subprocess with ``MUJOCO_GL`` set: MuJoCo fixes its platform when it is first imported
  (so a process that already imported it cannot switch), and a failed GL context can take the process down.
  The model travels to it compiled (``mj_saveModel``).
* ``matplotlib``: the palm path and the object trajectory in 3-D plus the object height over time, growing
  frame by frame. Always available; chosen automatically when no GL platform works.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import _native
from .crosscheck import Scenario
from .mjmodel import HandSpec, build_model

GL_PLATFORMS = ("egl", "osmesa")  # MuJoCo's headless platforms, in order of preference
GL_PROBE_TIMEOUT_S = 60.0
DEFAULT_SIZE = (640, 360)  # GIF frame width, height in pixels
DEFAULT_FPS = 20.0  # one frame per control step plays in real time (20 Hz policy, task-spec §1)
# Free camera of the MuJoCo backend (``camera_track``): a fixed direction, the look-at point and the distance
# following the hand and the object.
CAMERA_AZIMUTH = 135.0  # degrees
CAMERA_ELEVATION = -20.0  # degrees
CAMERA_MARGIN = 0.1  # the outer 10 % of each half-image is left free around what is framed
CAMERA_WINDOW = 10  # frames (0.5 s at 20 Hz): look-at averaged over ±this, distance covers the max over ±this
CAMERA_MIN_DISTANCE = 0.35  # m: never closer (a hand alone fills the frame at about 0.35 m)
# MuJoCo's near clipping plane is vis.map.znear × stat.extent, and the scene's extent reaches the object's parking
# place 50 m away (mjmodel.PARK_POS): 0.5 m, which would clip the hand. The viewer sets it to this, in metres.
CAMERA_NEAR = 0.01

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
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE_SCRIPT], env=env, capture_output=True, timeout=GL_PROBE_TIMEOUT_S
        )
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
        raise RuntimeError(
            f"backend 'mujoco': no OpenGL platform works for MuJoCo (tried MUJOCO_GL = "
            f"{', '.join(platforms)}); use --backend matplotlib"
        )
    return "matplotlib", None


def _check_trace(trace: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        palm = np.asarray(trace["trace_palm_pose"], dtype=float)
        obj = np.asarray(trace["trace_obj_pose"], dtype=float)
        joints = np.asarray(trace["trace_joint_pos"], dtype=float)
    except KeyError as exc:
        raise KeyError(
            f"trace: missing {exc.args[0]!r} (record the episode with engine.rollout(..., record=...))"
        ) from None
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
    images[0].save(
        out, save_all=True, append_images=images[1:], duration=max(1, int(round(1000.0 / fps))), loop=0, optimize=False
    )


def _draw_mujoco_in_subprocess(
    panels: Sequence[Panel], hand_desc: dict[str, Any], out: Path, platform: str, size: tuple[int, int], fps: float
) -> int:
    """Runs ``mujoco_frames`` for every panel in a child process with ``MUJOCO_GL=platform`` and writes the
    panels side by side to ``out``; returns the frame count."""
    import json
    import tempfile

    import mujoco
    from PIL import Image

    with tempfile.TemporaryDirectory(prefix="dexwarp-render-") as tmp:
        folder = Path(tmp)
        for k, panel in enumerate(panels):
            if panel.model is None:
                raise ValueError(f"panel {k} ({panel.label!r}): the MuJoCo backend needs its scene (scene_model)")
            mujoco.mj_saveModel(panel.model, str(folder / f"scene{k}.mjb"), None)
            arrays: dict[str, Any] = {key: np.asarray(v) for key, v in panel.trace.items()}
            np.savez(folder / f"trace{k}.npz", **arrays)
        (folder / "hand.json").write_text(json.dumps(hand_desc))
        (folder / "labels.json").write_text(json.dumps([p.label for p in panels]))
        env = dict(os.environ, MUJOCO_GL=platform)
        if platform == "osmesa":
            env.setdefault("PYOPENGL_PLATFORM", "osmesa")
        package_parent = str(Path(__file__).resolve().parents[2])  # the folder holding dexwarp_rs
        env["PYTHONPATH"] = os.pathsep.join(
            [package_parent] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        )
        cmd = [
            sys.executable,
            "-m",
            "dexwarp_rs.fidelity.render",
            str(folder),
            str(Path(out).resolve()),
            str(size[0]),
            str(size[1]),
            repr(float(fps)),
        ]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"MuJoCo rendering (MUJOCO_GL={platform}) failed:\n{proc.stderr[-2000:]}")
    return int(getattr(Image.open(out), "n_frames", 1))


def _draw_main(argv: Sequence[str]) -> int:
    """Child-process entry of ``_draw_mujoco_in_subprocess``: FOLDER OUT WIDTH HEIGHT FPS."""
    import json

    import mujoco

    folder_text, out, width, height, fps = argv
    folder = Path(folder_text)
    size = (int(width), int(height))
    hand_desc = json.loads((folder / "hand.json").read_text())
    labels = json.loads((folder / "labels.json").read_text())
    panels = []
    for k, label in enumerate(labels):
        model = mujoco.MjModel.from_binary_path(str(folder / f"scene{k}.mjb"))
        with np.load(folder / f"trace{k}.npz") as z:
            trace = {key: z[key] for key in z.files}
        frames = mujoco_frames(trace, model, hand_desc, size)
        panels.append([label_frame(f, label) for f in frames] if label else frames)
    _save_gif(side_by_side(panels), Path(out), float(fps))
    return 0


def label_frame(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` (H, W, 3) with ``text`` written on a white strip along its top edge (PIL's default font, about
    1/22 of the height where this Pillow can scale it)."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    draw = ImageDraw.Draw(image)
    font: Any
    try:
        font = ImageFont.load_default(size=max(10, image.height // 22))
    except (TypeError, ImportError, OSError):  # Pillow < 10.1 or without FreeType: the fixed bitmap font
        font = ImageFont.load_default()
    bottom = draw.textbbox((4, 2), text, font=font)[3]
    draw.rectangle((0, 0, image.width, bottom + 2), fill=(255, 255, 255))
    draw.text((4, 2), text, fill=(0, 0, 0), font=font)
    return np.asarray(image)


def side_by_side(panels: Sequence[Sequence[np.ndarray]]) -> list[np.ndarray]:
    """The frames of several panels (each a list of (H, W_k, 3) frames, one height) joined left to right, as
    many frames as the longest panel has; a shorter panel holds its last frame."""
    if not panels or any(len(frames) == 0 for frames in panels):
        raise ValueError("side_by_side: every panel needs at least one frame")
    heights = {np.asarray(frames[0]).shape[0] for frames in panels}
    if len(heights) != 1:
        raise ValueError(f"side_by_side: the panels' frames differ in height ({sorted(heights)})")
    count = max(len(frames) for frames in panels)
    return [np.concatenate([frames[min(t, len(frames) - 1)] for frames in panels], axis=1) for t in range(count)]


def camera_basis(azimuth: float = CAMERA_AZIMUTH, elevation: float = CAMERA_ELEVATION) -> np.ndarray:
    """Rows forward, right, up of MuJoCo's free camera at ``azimuth`` / ``elevation`` (degrees), as
    ``mjv_updateCamera`` sets them: forward = (cos e cos a, cos e sin a, sin e), up ⟂ forward in its vertical
    plane."""
    a, e = math.radians(azimuth), math.radians(elevation)
    forward = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    up = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
    return np.stack([forward, np.cross(forward, up), up])


def _window(values: np.ndarray, w: int, reduce) -> np.ndarray:
    """``reduce`` over rows t−w..t+w of ``values`` (S, ...) for every t, the window cut at both ends."""
    return np.stack([reduce(values[max(0, t - w) : t + w + 1], axis=0) for t in range(len(values))])


def track_camera(
    centres: np.ndarray,
    radii: np.ndarray,
    *,
    aspect: float,
    fovy: float,
    azimuth: float = CAMERA_AZIMUTH,
    elevation: float = CAMERA_ELEVATION,
    margin: float = CAMERA_MARGIN,
    window: int = CAMERA_WINDOW,
    min_distance: float = CAMERA_MIN_DISTANCE,
) -> tuple[np.ndarray, np.ndarray]:
    """(look-at points (S, 3), distances (S,)) of a free camera that keeps spheres in view in every frame.

    ``centres`` (S, K, 3) and ``radii`` (K,) are the spheres to frame in each of S frames, ``aspect`` the
    image width over its height and ``fovy`` MuJoCo's vertical field of view in degrees. The look-at point is
    the middle of the spheres' bounding box, averaged over ±``window`` frames; the distance is then, per frame,
    the least at which every sphere lies inside the image less ``margin`` (a sphere of radius ρ at depth z and
    lateral offset x fits when (|x| + ρ) ≤ tan(half-angle) (z − ρ)), and is smoothed as the ±``window`` average
    of its ±``window`` maximum: never below any frame's own need, so nothing leaves the picture."""
    centres = np.asarray(centres, dtype=float)
    radii = np.asarray(radii, dtype=float)
    if centres.ndim != 3 or centres.shape[2] != 3 or centres.shape[1] == 0 or radii.shape != centres.shape[1:2]:
        raise ValueError(f"track_camera: expected centres (S, K, 3) and radii (K,), got {centres.shape}, {radii.shape}")
    forward, right, up = camera_basis(azimuth, elevation)
    lo = (centres - radii[None, :, None]).min(axis=1)
    hi = (centres + radii[None, :, None]).max(axis=1)
    lookat = _window((lo + hi) / 2, window, np.mean)
    half_y = (1.0 - margin) * math.tan(math.radians(fovy) / 2)
    half_x = half_y * aspect
    rel = centres - lookat[:, None, :]
    depth_offset = rel @ forward  # depth = distance + this
    need = (
        np.maximum((np.abs(rel @ right) + radii) / half_x, (np.abs(rel @ up) + radii) / half_y) + radii - depth_offset
    )
    per_frame = np.maximum(need.max(axis=1), min_distance)
    distance = _window(_window(per_frame, window, np.max), window, np.mean)
    return lookat, distance


def framed_geoms(model, hand_desc: dict[str, Any]) -> np.ndarray:
    """The geoms the camera keeps in view: the moving hand's (the links under the palm) and the object's."""
    spec = HandSpec.parse(hand_desc)
    palm = model.body(f"hand/{spec.palm_link['name']}").id
    obj = model.body("object").id

    def under(body: int, root: int) -> bool:
        while body > 0:
            if body == root:
                return True
            body = int(model.body_parentid[body])
        return False

    return np.array(
        [g for g in range(model.ngeom) if under(int(model.geom_bodyid[g]), palm) or int(model.geom_bodyid[g]) == obj],
        dtype=int,
    )


def _pose_frame(model, data, qadr: Sequence[int], obj_adr: int, joints: np.ndarray, obj: np.ndarray) -> None:
    """The trace's frame in ``data``: hand joints, object pose (xyzw → MuJoCo's wxyz), forward kinematics."""
    import mujoco

    data.qpos[list(qadr)] = joints
    x, y, z, qx, qy, qz, qw = obj
    data.qpos[obj_adr : obj_adr + 7] = [x, y, z, qw, qx, qy, qz]
    mujoco.mj_kinematics(model, data)


def camera_track(
    trace: dict[str, Any], model, hand_desc: dict[str, Any], size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """``track_camera`` for a recorded trace in ``model`` (the episode's scene), drawn at ``size`` (w, h):
    the look-at points and distances that keep every hand and object geom (``framed_geoms``, bounding
    spheres ``geom_rbound``) in view in every frame. Needs no OpenGL."""
    import mujoco

    palm, obj, joints = _check_trace(trace)
    spec = HandSpec.parse(hand_desc)
    if joints.shape[1] != len(spec.joints):
        raise ValueError(f"trace_joint_pos: {joints.shape[1]} joints, the hand has {len(spec.joints)}")
    data = mujoco.MjData(model)
    qadr = [int(model.jnt_qposadr[model.joint(f"hand/{j.name}").id]) for j in spec.joints]
    obj_adr = int(model.jnt_qposadr[model.joint("object").id])
    geoms = framed_geoms(model, hand_desc)
    centres = np.empty((len(palm), len(geoms), 3))
    for t in range(len(palm)):
        _pose_frame(model, data, qadr, obj_adr, joints[t], obj[t])
        centres[t] = data.geom_xpos[geoms]
    return track_camera(centres, model.geom_rbound[geoms], aspect=size[0] / size[1], fovy=float(model.vis.global_.fovy))


def mujoco_frames(trace: dict[str, Any], model, hand_desc: dict[str, Any], size: tuple[int, int]) -> list[np.ndarray]:
    """The frames (H, W, 3) of a recorded trace drawn with MuJoCo's offscreen renderer, the camera following
    the hand and the object (``camera_track``).

    ``model`` is the episode's scene (``mjmodel.build_model``, ``scene_model``); this process's MuJoCo must
    have been imported with a working ``MUJOCO_GL`` (``draw_panels`` runs it in a child process that has one)."""
    import mujoco

    palm, obj, joints = _check_trace(trace)
    lookat, distance = camera_track(trace, model, hand_desc, size)
    spec = HandSpec.parse(hand_desc)
    width, height = size
    viewer_settings(model, size)
    data = mujoco.MjData(model)
    qadr = [int(model.jnt_qposadr[model.joint(f"hand/{j.name}").id]) for j in spec.joints]
    obj_adr = int(model.jnt_qposadr[model.joint("object").id])
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.azimuth = CAMERA_AZIMUTH
    camera.elevation = CAMERA_ELEVATION
    frames = []
    with mujoco.Renderer(model, height, width) as renderer:
        for t in range(len(palm)):
            _pose_frame(model, data, qadr, obj_adr, joints[t], obj[t])
            camera.lookat[:] = lookat[t]
            camera.distance = float(distance[t])
            renderer.update_scene(data, camera)
            frames.append(renderer.render().copy())
    return frames


def render_mujoco(
    trace: dict[str, Any],
    model,
    hand_desc: dict[str, Any],
    out: Path,
    *,
    size: tuple[int, int] = DEFAULT_SIZE,
    fps: float = DEFAULT_FPS,
) -> int:
    """``mujoco_frames`` of a recorded trace written as a GIF; returns the number of frames written."""
    frames = mujoco_frames(trace, model, hand_desc, size)
    _save_gif(frames, out, fps)
    return len(frames)


def matplotlib_frames(
    trace: dict[str, Any],
    *,
    title: str = "",
    settled_z: float | None = None,
    goal: Sequence[float] | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
) -> list[np.ndarray]:
    """The frames (H, W, 3) of a recorded trace as a growing 3-D plot of the palm path and the object
    trajectory plus the object height over time, ``title`` above it. Needs no OpenGL."""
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
    canvas: Any = fig.canvas  # Agg's, which has buffer_rgba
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
        canvas.draw()
        frames.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    return frames


def render_matplotlib(
    trace: dict[str, Any],
    out: Path,
    *,
    title: str = "",
    settled_z: float | None = None,
    goal: Sequence[float] | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    fps: float = DEFAULT_FPS,
) -> int:
    """``matplotlib_frames`` of a recorded trace written as a GIF; returns the number of frames written."""
    frames = matplotlib_frames(trace, title=title, settled_z=settled_z, goal=goal, size=size)
    _save_gif(frames, out, fps)
    return len(frames)


def episode_model(scenario: Scenario, episode_index: int):
    """The MuJoCo model of a scenario's episode, as the cross-check builds it, set up as the viewer's scene
    (``viewer_settings``)."""
    episode = scenario.episodes[episode_index]
    model = build_model(
        scenario.hand_desc,
        scenario.task_config,
        scenario.objects.pieces[episode.object_index],
        episode.scale,
        episode.rotation,
        episode.mass,
        episode.friction,
        combine_friction=scenario.engine.combine_friction,
    )
    viewer_settings(model)
    return model


def scene_model(engine: _native.Engine, batch: dict[str, np.ndarray], k: int):
    """The MuJoCo model of episode ``k`` of an engine batch (docs/architecture.md) as the engine simulates it
    (its hand description, task config and the object's hulls, ``engine.object_hulls``), set up as the
    viewer's scene (``viewer_settings``)."""
    model = build_model(
        engine.describe_hand(),
        engine.task_config(),
        engine.object_hulls(int(batch["object_id"][k])),
        float(batch["scale"][k]),
        np.asarray(batch["rotation"][k], dtype=float),
        float(batch["mass"][k]),
        float(batch["friction"][k]),
        combine_friction=engine.combine_friction,
    )
    viewer_settings(model)
    return model


def viewer_settings(model, size: tuple[int, int] = DEFAULT_SIZE) -> None:
    """Makes ``model`` fit to be drawn at ``size`` (w, h): the offscreen buffer at least that large, the near
    clipping plane at ``CAMERA_NEAR`` metres (``camera_track`` frames closer than MuJoCo's default)."""
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, size[0])
    model.vis.global_.offheight = max(model.vis.global_.offheight, size[1])
    model.vis.map.znear = CAMERA_NEAR / model.stat.extent


@dataclass
class Panel:
    """One recorded episode to draw: its trace (``trace_palm_pose``, ``trace_obj_pose``, ``trace_joint_pos``),
    its label (the plot's title, or written above the MuJoCo picture; "" = none), the object's settled height
    (a reference line of the plot) and, for the MuJoCo backend, its scene (``scene_model``)."""

    trace: dict[str, np.ndarray]
    label: str = ""
    settled_z: float | None = None
    model: Any = None


def draw_panels(
    panels: Sequence[Panel],
    out: Path,
    *,
    backend: str,
    platform: str | None = None,
    hand_desc: dict[str, Any] | None = None,
    goal: Sequence[float] | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    fps: float = DEFAULT_FPS,
) -> int:
    """Draws recorded episodes side by side, each ``size`` (w, h), into one GIF at ``out``; returns the frame
    count (the longest trace's). ``backend`` is a chosen one (``choose_backend``): "mujoco" (with its GL
    ``platform``, every panel's ``model`` and ``hand_desc``) or "matplotlib" (``goal``: the task's goal point)."""
    if not panels:
        raise ValueError("draw_panels: no panels")
    if backend == "mujoco":
        if platform is None or hand_desc is None:
            raise ValueError("draw_panels: the MuJoCo backend needs a GL platform and the hand description")
        return _draw_mujoco_in_subprocess(panels, hand_desc, out, platform, size, fps)
    if backend != "matplotlib":
        raise ValueError(f"backend: expected 'mujoco' or 'matplotlib', got {backend!r}")
    frames = side_by_side(
        [matplotlib_frames(p.trace, title=p.label, settled_z=p.settled_z, goal=goal, size=size) for p in panels]
    )
    _save_gif(frames, out, fps)
    return len(frames)


def episode_rows(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Each episode's entries of an ``engine.rollout`` result (its ``trace_*`` left out)."""
    n = len(result["success"])
    return [{k: v[i] for k, v in result.items() if not k.startswith("trace_")} for i in range(n)]


def recorded_traces(result: dict[str, Any]) -> dict[int, dict[str, np.ndarray]]:
    """Episode index → its trace, of an ``engine.rollout(..., record=...)`` result, cut after its last finite
    row: the rows of one call run to the longest plan, and a shorter episode's rows past its end are NaN, as
    are a diverged episode's after the divergence (its panel then holds its last finite frame)."""
    if "trace_index" not in result:
        raise KeyError("result: no 'trace_index' (record the episodes with engine.rollout(..., record=...))")
    keys = ("trace_palm_pose", "trace_obj_pose", "trace_joint_pos")
    out = {}
    for r, i in enumerate(result["trace_index"]):
        trace = {k: np.asarray(result[k][r], dtype=float) for k in keys}
        finite = np.flatnonzero(np.all([np.isfinite(v).all(axis=1) for v in trace.values()], axis=0))
        if len(finite) == 0:
            raise ValueError(f"episode {int(i)}: no finite trace row (it diverged before its first control step)")
        out[int(i)] = {k: v[: finite[-1] + 1] for k, v in trace.items()}
    return out


def outcome_text(row: dict[str, Any]) -> str:
    """ "success=… held=…" of an episode row (``episode_rows``), "diverged" for a diverged one."""
    if int(row.get("status", 0)) != 0:
        return f"diverged ({row.get('status_reason') or 'status ' + str(int(row['status']))})"
    return f"success={bool(row['success'])} held={bool(row['held'])}"


def drawn_with(drawn: dict[str, Any], out: str | os.PathLike[str]) -> str:
    """ "N frames drawn with BACKEND (MUJOCO_GL=…) → OUT" of a ``draw_rollout`` / ``render_episode`` result."""
    gl = f" (MUJOCO_GL={drawn['gl_platform']})" if drawn["gl_platform"] else ""
    return f"{drawn['frames']} frames drawn with {drawn['backend']}{gl} → {out}"


def draw_rollout(
    engine: _native.Engine,
    batch: dict[str, np.ndarray],
    result: dict[str, Any],
    out: Path,
    *,
    labels: Sequence[str],
    backend: str,
    platform: str | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    fps: float = DEFAULT_FPS,
) -> dict[str, Any]:
    """Draws the recorded episodes of one ``engine.rollout(batch, record=...)`` side by side (episode k
    labelled ``labels[k]`` and its outcome, ``outcome_text``) with a chosen ``backend`` (``choose_backend``);
    returns {"backend", "gl_platform", "frames", "episodes": the episodes' rows (``episode_rows``)}."""
    rows = episode_rows(result)
    if len(labels) != len(rows):
        raise ValueError(f"labels: {len(labels)} for {len(rows)} episodes")
    traces = recorded_traces(result)
    missing = [k for k in range(len(rows)) if k not in traces]
    if missing:
        raise ValueError(f"result: episodes {missing} were not recorded")
    panels = [
        Panel(
            traces[k],
            f"{label}: {outcome_text(row)}",
            float(row["settled_pos"][2]),
            scene_model(engine, batch, k) if backend == "mujoco" else None,
        )
        for k, (label, row) in enumerate(zip(labels, rows))
    ]
    frames = draw_panels(
        panels,
        out,
        backend=backend,
        platform=platform,
        hand_desc=engine.describe_hand() if backend == "mujoco" else None,
        goal=engine.task_config()["criteria"]["goal"],
        size=size,
        fps=fps,
    )
    return {"backend": backend, "gl_platform": platform, "frames": frames, "episodes": rows}


def render_episode(
    scenario: Scenario,
    episode_index: int,
    out: Path,
    *,
    backend: str = "auto",
    size: tuple[int, int] = DEFAULT_SIZE,
    fps: float = DEFAULT_FPS,
) -> dict[str, Any]:
    """Simulates one episode of a ``crosscheck.Scenario`` in the rapier engine with its trace recorded and
    draws it; returns the engine's result for the episode plus ``backend``, ``gl_platform``, ``frames`` and
    ``episode`` (its label)."""
    if not 0 <= episode_index < len(scenario.episodes):
        raise ValueError(f"episode: expected 0..{len(scenario.episodes) - 1}, got {episode_index}")
    chosen, platform = choose_backend(backend)
    episode = scenario.episodes[episode_index]
    batch = scenario.batch([episode])
    result = scenario.engine.rollout(batch, record=np.array([True]))
    drawn = draw_rollout(
        scenario.engine,
        batch,
        result,
        out,
        labels=[episode.label],
        backend=chosen,
        platform=platform,
        size=size,
        fps=fps,
    )
    row = dict(drawn["episodes"][0])
    row.update(backend=chosen, gl_platform=platform, frames=drawn["frames"], episode=episode.label)
    return row


if __name__ == "__main__":
    sys.exit(_draw_main(sys.argv[1:]))
