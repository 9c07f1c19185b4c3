"""Scripted grasp-and-lift candidates for objects that have no recorded trajectories (the built-in shapes).

A candidate is a 70-frame command sequence with GraspM3's timing (task-spec §7.2): frame 0 is the episode's
reset pose, frames 1..24 approach a stand-off pose, 24..27 move in to the grasp pose, 26..31 close the fingers,
31..34 hold, 35..69 lift the wrist 8.4 mm per frame (0.294 m). The grasp pose is a side power grasp: the palm
(+x of the hand base link) faces the object's vertical axis, the fingers (+z of the base link) run horizontally
so that they curl around the object, and the thumb–pinky axis (y) is vertical. A small grid of stand-off gaps,
grasp heights along the fingers and thumb-up / thumb-down variants gives candidates; `dexwarp pick-demo`
replays them all and keeps one that the engine verifies (method.md §1: the demo must lift its own object).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .. import _native
from ..core import engine as engine_mod
from . import shapes

# Frames of GraspM3's phase structure (task-spec §7.2 "Phase structure").
FRAMES = 70
APPROACH_END = 24  # stand-off pose reached (GraspM3: half-speed approach until ≈ 25)
CONTACT_FRAME = 27  # grasp pose reached, fingers start closing (GraspM3: closure starts ≈ 26–27)
CLOSED_FRAME = 31  # fingers closed (GraspM3: 90% of closure at ≈ 31)
LIFT_START = 35  # first lifted frame (GraspM3: z[35] − z[34] = 8.4 mm in every trajectory)
LIFT_PER_FRAME = 0.0084  # m per frame (task-spec §7.2: 8.24–8.89 mm, total 0.294 m over 35 frames)
STANDOFF = 0.05  # m: approach pause this far back from the grasp pose along the palm normal

# Hand facts (o6-hand.md; fidelity-notes.md palm box 1.87 × 6.09 × 7.47 cm at the base COM x = −0.0016).
PALM_FRONT_X = -0.0016 + 0.0187 / 2  # m: the palm face, in base-link x
FINGER_ROOT_Z = 0.098  # m: MCP joints at z ≈ 0.093–0.103 in the base link
# Closed finger targets (rad): GraspM3 frame-69 means are thumb_yaw 1.26, thumb_pitch 0.38, fingers 0.42–0.70;
# a power grasp closes the four fingers further, to a fraction of their upper joint limits (the hand's own,
# engine_mod.finger_limits: 1.36, 0.58 and 1.60 rad for the O6, o6-hand.md).
OPEN_FINGERS = np.array(shapes.OPEN_FINGERS)  # GraspM3 frame-0 means (task-spec §7.2)
TABLE_TOP_Z = 0.6  # task-spec §2
WRIST_OFFSET = np.array([0.0, 0.0, TABLE_TOP_Z + shapes.WRIST_Z_OFFSET])  # c = (0, 0, 0.6025), task-spec §2


@dataclass(frozen=True)
class GraspParams:
    """One grid point: palm-to-surface gap (m), object axis position along the fingers (fraction of the finger
    root height), thumb up (+1) or down (−1), and finger closure (fraction of the joint limits)."""

    gap: float
    along: float
    thumb: int
    closure: float


DEFAULT_GRID = tuple(
    GraspParams(g, a, t, c) for g, a, t, c in itertools.product((0.0, 0.01), (0.6, 0.9, 1.15), (1, -1), (0.7, 1.0))
)


def is_upright(rotation: np.ndarray) -> bool:
    """The side grasp needs the object's mesh z axis vertical (upright or upside down, task-spec §5.3)."""
    return bool(abs(np.asarray(rotation)[2, 2]) > 0.99)


def grasp_rotation(approach_xy: np.ndarray, thumb: int) -> np.ndarray:
    """Base-link rotation of a side grasp: +x (palm normal) along −approach (towards the object), y vertical
    (±1 = thumb up/down), z = x × y horizontal (fingers)."""
    u = np.array([approach_xy[0], approach_xy[1], 0.0])
    u /= np.linalg.norm(u)
    x = -u
    y = np.array([0.0, 0.0, float(thumb)])
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=1)


def candidate(
    reset_command: np.ndarray,
    surface_points: np.ndarray,
    scale: float,
    rotation: np.ndarray,
    params: GraspParams,
    finger_upper: np.ndarray | None = None,
) -> np.ndarray:
    """One 70-frame candidate (FRAMES, 12) in the trajectory frame (origin on the table top below the object).
    ``finger_upper`` (6,): the upper limits of the finger commands (``engine_mod.finger_limits`` of the hand
    the candidate is for; None = of the default hand)."""
    upper = engine_mod.finger_limits()[1] if finger_upper is None else np.asarray(finger_upper, dtype=np.float64)
    if upper.shape != (engine_mod.COMMAND_DIM - engine_mod.WRIST_COMMANDS,):
        raise ValueError(f"finger_upper: expected shape (6,), got {upper.shape}")
    reset = np.asarray(reset_command, dtype=np.float64)
    pts = (np.asarray(surface_points, dtype=np.float64) @ np.asarray(rotation, dtype=np.float64).T) * scale
    min_z = pts[:, 2].min()
    top = pts[:, 2].max() - min_z
    palm0 = reset[:3] + WRIST_OFFSET - np.array([0.0, 0.0, TABLE_TOP_Z])  # base origin, trajectory frame
    approach = palm0[:2] if np.linalg.norm(palm0[:2]) > 1e-6 else np.array([0.0, 1.0])
    rot = grasp_rotation(approach, params.thumb)
    u = np.array([*approach / np.linalg.norm(approach), 0.0])
    # Object radius seen from the approach direction: the farthest surface point along u.
    radius = float(np.max(pts[:, :2] @ u[:2]))
    # Grasp height: the middle of the object, but keep the palm's lower edge above the table.
    grasp_z = float(np.clip(0.5 * top, 0.035, max(0.035, top - 0.01)))
    axis_point = np.array([0.0, 0.0, grasp_z])
    # The object axis sits `along` × finger-root height in front of the palm face, `gap` beyond its surface.
    in_hand = np.array([PALM_FRONT_X + params.gap + radius, 0.0, params.along * FINGER_ROOT_Z])
    grasp_pos = axis_point - rot @ in_hand
    standoff_pos = grasp_pos + STANDOFF * u

    reset_angles = reset[3:6]
    grasp_angles = _native.nearest_euler_xyz(_native.matrix_to_euler_xyz(rot), reset_angles)
    closed = np.minimum(OPEN_FINGERS + params.closure * upper, upper)

    seq = np.empty((FRAMES, engine_mod.COMMAND_DIM))
    seq[0] = reset
    open_fingers = reset[6:12]
    for t in range(1, FRAMES):
        if t <= APPROACH_END:
            s = t / APPROACH_END
            pos = (1 - s) * palm0 + s * standoff_pos
            ang = (1 - s) * reset_angles + s * grasp_angles
            fingers = open_fingers
        elif t <= CONTACT_FRAME:
            s = (t - APPROACH_END) / (CONTACT_FRAME - APPROACH_END)
            pos = (1 - s) * standoff_pos + s * grasp_pos
            ang = grasp_angles
            fingers = open_fingers
        else:
            pos = grasp_pos.copy()
            ang = grasp_angles
            s = min(1.0, (t - CONTACT_FRAME) / (CLOSED_FRAME - CONTACT_FRAME))
            fingers = (1 - s) * open_fingers + s * closed
            if t >= LIFT_START:
                pos[2] += LIFT_PER_FRAME * (t - LIFT_START + 1)
        seq[t, :3] = pos - WRIST_OFFSET + np.array([0.0, 0.0, TABLE_TOP_Z])
        seq[t, 3:6] = ang
        seq[t, 6:12] = fingers
    # Slerp-free angle interpolation above is only safe when reset and grasp angles are close; re-derive each
    # approach frame's triple as the nearest to its predecessor so the targets stay continuous.
    for t in range(1, FRAMES):
        seq[t, 3:6] = _native.nearest_euler_xyz(seq[t, 3:6], seq[t - 1, 3:6])
    return seq


def candidates(
    reset_command: np.ndarray,
    surface_points: np.ndarray,
    scale: float,
    rotation: np.ndarray,
    grid: tuple[GraspParams, ...] = DEFAULT_GRID,
    finger_upper: np.ndarray | None = None,
) -> tuple[np.ndarray, tuple[GraspParams, ...]]:
    """All grid candidates, stacked (len(grid), FRAMES, 12), and their parameters (``finger_upper``: as
    ``candidate``)."""
    return np.stack([candidate(reset_command, surface_points, scale, rotation, p, finger_upper) for p in grid]), grid
