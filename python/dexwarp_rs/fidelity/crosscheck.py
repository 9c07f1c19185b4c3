"""The same scene in MuJoCo: an independent second opinion on the rapier engine, and ``dexwarp crosscheck``.

The MuJoCo model is generated here, in Python, from exactly what the rapier engine simulates: the hand
comes from ``engine.describe_hand()`` (links, colliders, masses, joints, drives as simulated, see
docs/architecture.md), the object from the same convex pieces and surface samples the engine registered,
and every task constant from the engine's task configuration (``dexwarp_rs.default_task_config()`` plus
the same overrides). Nothing about the hand or the task is restated here, so a difference between the two
engines is a difference of physics, not of inputs.

Modelling choices, each with its reason (see ../shared/docs/fidelity-notes.md for what an independent
MuJoCo port of the challenge task needed to be stable):

* Integrator ``discrete`` at ``physics_dt / MJ_SUBSTEPS`` = 1/720 s. The finger drives (kp = 1e4 N·m/rad
  on links of about 1e-7..1e-6 kg·m²) are far beyond what an explicit treatment of kp survives at any
  affordable step; ``discrete`` solves contacts, damping and actuator stiffness together in the metric
  M + hD + h²K, so the PD drives are implicit like PhysX's and rapier's. 1/720 s = 6 MuJoCo steps per
  1/120 s physics step is the step the reference port found stable and converged.
* PD drives are MuJoCo ``general`` actuators with the engine's gains (gain kp, bias −kp·q − kd·q̇; the
  ``discrete`` integrator differentiates both). The effort limit is applied by **scaling kp and kd of a
  drive for one MuJoCo step** so that |kp·(q* − q) − kd·q̇| at the current state equals the limit:
  MuJoCo's own ``forcerange`` clamp leaves the implicit derivative at full gain and blew up in the
  reference port, while the scaled gains keep the implicit update consistent with the clamped force.
  This costs a few vectorised numpy operations per MuJoCo step (counted in the benchmark).
* Coupled joints (the distal joints) get their own actuator whose target is ratio × the driving joint's
  target, exactly as the challenge's PD targets (no equality constraint: the couplings are not rigid in
  Isaac either).
* Targets follow the task's rules (task-spec §4, scene.rs): wrist offset added to x, y, z, coupled =
  ratio × driver, virtual targets clamped to ±``hand.wrist_target_limit``, finger targets to their
  limits. Limits are enforced as the engine does: finger joints always, the virtual revolute joints only
  under the ``wrist_angle_limits`` quirk, the virtual prismatic joints never. Limits use the contact
  solref/solimp below (PhysX limits are hard).
* Massless links get ``MIN_LINK_MASS`` / ``MIN_LINK_INERTIA``: MuJoCo rejects massless moving bodies.
  The engine already gives the URDF's massless links 1 g (hand.rs), so this floor only guards other
  descriptions; 5 g on a 0.114 kg hand, driven by 4e4 N/m, is invisible in tracking.
* Hand gravity off: ``gravcomp = 1`` on every hand body (Isaac ``disable_gravity``; the object keeps it).
* Link damping (Isaac ``linear_damping`` 50 and ``angular_damping`` 1 per link) becomes **joint damping**,
  as in the rapier engine (scene.rs): the diagonal of the joint-space damping matrix
  Σ_links Jᵀ·diag(c_lin·m·I₃, c_ang·I)·J, computed from MuJoCo's own Jacobians at the reset pose of each
  episode. Exact for the slide joints (c_lin × the mass they carry, 5.7 N·s/m against kd = 80); for the
  hinges it is configuration dependent but < 0.1 % of the drive damping. Joint damping is integrated
  implicitly, where per-body forces would need an explicit per-step loop.
* Armature: the description's per-joint armature, unchanged (rapier-notes R8: the same in both engines).
* Colliders: hull points → one mesh asset per hull (MuJoCo collides with the convex hull of a mesh's
  vertices). The hand's hulls arrive already simplified by the engine, so ``maxhullvert`` stays unlimited
  and the hull is the engine's; boxes, capsules (along z in both engines) and spheres map to MuJoCo
  primitives. Object pieces arrive as simulated: ``make_scenario`` passes the engine's own hulls
  (``engine.object_hulls``, each CoACD piece hulled and simplified to ``object.hull_budget`` vertices at
  registration), so both engines collide with the same polytopes and sum the same mass properties.
  ``maxhullvert`` = that budget only bounds MuJoCo's hull of raw pieces a caller passes directly.
* Contact filtering by contype/conaffinity bits: the hand touches the object only (no hand–table, no
  hand–hand, task-spec §3.1); the object touches the hand, the table and the ground.
* Friction: MuJoCo combines two geoms' friction by the maximum, rapier with the configured combine rule.
  For "max" the object pieces carry the friction directly; for any other rule every (piece, other geom)
  pair becomes an explicit ``<pair>`` with the engine's combined friction, so the coefficients match pair
  by pair. The friction goes on every piece, or on piece 0 only with the others at
  ``object.other_pieces_friction`` (quirk ``friction_first_piece_only``, task-spec §5.2).
* Contacts: elliptic cones (rapier's friction cone is isotropic), ``condim`` 3, solref time constant
  ``CONTACT_TIMECONST`` (2 ms, critically damped) and impedance ``CONTACT_IMPEDANCE`` (0.99): stiff
  enough that a squeezed 20 g object sinks < 0.1 mm, soft enough to be stable at 1/720 s. MuJoCo's
  ``refsafe`` floors the time constant at 2 steps (2.8 ms at 1/720 s); it is left on, for stability.
  No contact margin (MuJoCo 4 holds bodies apart at the margin even with an equal ``gap``): the held
  rule's "touching the hand" (within the task's ``touch_distance``) is measured with ``mj_geomDistance``.
* Friction that sticks: ``noslip_iterations`` = ``NOSLIP_ITERATIONS`` (10). MuJoCo's friction rows are
  soft constraints like its normal rows, so a contact well inside its friction cone still slides at a speed
  proportional to the tangential force ("creep", at the default ``impratio`` = 1): a 20 g box pressed on the
  table with 200 N and pushed sideways with 100 N, half its friction limit, creeps at about 1 cm/s (5.2 mm
  in half a second; tested). rapier's Coulomb rows stick there (engine_contact.rs), as rigid friction in
  PhysX is meant to. Under the replays' kilonewton finger squeeze the creep slides grasped objects out of
  the fingers, which then reach their targets, where Isaac's stay ≈0.11 rad short. MuJoCo's noslip
  post-pass re-solves the friction rows without their softness: the box then moves 0.00002 mm (30 sweeps:
  the same), whereas ``impratio`` = 10 only divides the creep by ten (both tested). The cost: MuJoCo runs
  ≈1.2–1.5× slower ("Speed" in the README), and its outcomes move away from Isaac's labels while they move
  towards the rapier engine's (README, "Against MuJoCo"; ``--noslip-iterations 0`` gives MuJoCo's soft
  friction).
* Table: a fixed box (task-spec §12.1: a 600 kg free box is practically the same), friction from the
  task config; ground plane at z = 0.
* Object: a free body in the normalised mesh frame (its origin is the challenge's "root"), pieces scaled
  by ``scale``, rotation ``rotation``; mass properties summed over the piece hulls at ``object.density``,
  then the mass set to ``mass`` and the inertia either kept (quirk ``keep_density_inertia``, task-spec
  §5.2) or scaled with the mass, as the engine does (scene.rs).

The episode protocol (``run_episode``) is the engine's (docs/architecture.md, task-spec §6, §12): hand set
to the reset targets with zero velocity, ``steps_before_object`` physics steps with the object parked far
away, the object placed at (0, 0, table_top − min_z + spawn_clearance), ``warmup_steps`` physics steps
holding the reset targets, then each plan frame as the target of ``steps_per_control`` physics steps, the
success latch updated after each (and once at control step 0). MuJoCo's warning counters are read after every physics step: an
auto-reset (bad qacc/qpos/qvel) or a non-finite state ends the episode as diverged (status 1), which
counts as a failed episode.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np

# --- MuJoCo-side settings (not task constants: what MuJoCo needs to simulate the same task) -----------
MJ_SUBSTEPS = 6  # MuJoCo steps per physics step: 1/720 s (fidelity-notes.md, "Stability")
CONTACT_TIMECONST = 0.002  # s, contact solref time constant (fidelity-notes.md)
CONTACT_DAMPRATIO = 1.0  # critically damped contacts
CONTACT_IMPEDANCE = 0.99  # solimp d0 = dwidth (fidelity-notes.md)
CONTACT_IMP_WIDTH = 0.001  # m, solimp transition width (MuJoCo default)
NOSLIP_ITERATIONS = 10  # MuJoCo noslip sweeps per step: friction that sticks inside its cone (module docstring)
MIN_LINK_MASS = 1e-3  # kg, floor for massless moving links (task-spec §3.2: MuJoCo rejects massless bodies)
MIN_LINK_INERTIA = 1e-6  # kg·m², floor for the principal inertia of such links
PARK_POS = (50.0, 0.0, 1.0)  # m, where the object waits during the reset sync steps: far from the hand
NUM_WRIST_COMMANDS = 6  # x, y, z, roll, pitch, yaw lead the 12-D command (docs/architecture.md)

# contype / conaffinity bits: a pair collides when (contype_a & conaffinity_b) | (contype_b & conaffinity_a).
_BIT_OBJECT = 1
_BIT_HAND = 2
_HAND_BITS = (_BIT_HAND, 0)  # the hand touches nothing but the object (task-spec §3.1)
_OBJECT_BITS = (_BIT_OBJECT, _BIT_OBJECT | _BIT_HAND)
_STATIC_BITS = (0, _BIT_OBJECT)  # table and ground: only the object

FRICTION_COMBINE_RULES = ("average", "min", "multiply", "max", "geometric_mean")  # rapier's, task.rs

_WARNINGS_FATAL = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL")
_WARNINGS_REPORTED = _WARNINGS_FATAL + ("mjWARN_CONTACTFULL", "mjWARN_CNSTRFULL", "mjWARN_INERTIA")


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - mujoco is a declared dependency
        raise ImportError("the MuJoCo cross-check needs the 'mujoco' package (pip install mujoco)") from exc
    return mujoco


# --------------------------------------------------------------------------------------------------------
# Task parameters: read from the engine's task configuration, never restated
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TaskParams:
    """The task constants the MuJoCo scene and protocol need, read from the engine's task configuration
    (the nested dict of ``dexwarp_rs.default_task_config()`` with overrides; sections as in
    crates/warp-core/src/task.rs)."""

    physics_dt: float
    steps_per_control: int
    steps_before_object: int
    warmup_steps: int
    gravity: float  # magnitude along −z
    table_size: tuple[float, float, float]  # the table stands on the ground, centred at (0, 0, z/2)
    table_friction: float
    ground_friction: float
    hand_friction: float
    other_pieces_friction: float
    object_density: float
    spawn_clearance: float
    object_hull_budget: int
    wrist_target_limit: float
    friction_combine: str
    friction_first_piece_only: bool
    keep_density_inertia: bool
    drive_effort_limits: bool
    wrist_angle_limits: bool
    goal: tuple[float, float, float]
    goal_radius: float
    goal_height_rule: bool
    in_box_half_xy: float
    in_box_z_max: float
    held_min_lift: float
    touch_distance: float

    @property
    def table_top(self) -> float:
        return self.table_size[2]

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> "TaskParams":
        if not isinstance(config, dict):
            raise TypeError(f"task_config: expected a dict, got {type(config).__name__}")
        t, s, o, c, h, k, q = (_ConfigReader(config, sec) for sec in
                               ("timing", "scene", "object", "criteria", "hand", "contact", "quirks"))
        return cls(
            physics_dt=t.positive("physics_dt"),
            steps_per_control=t.count("steps_per_control", minimum=1),
            steps_before_object=t.count("steps_before_object"),
            warmup_steps=t.count("warmup_steps"),
            gravity=s.number("gravity"),
            table_size=s.vec3("table_size"),
            table_friction=s.non_negative("table_friction"),
            ground_friction=s.non_negative("ground_friction"),
            hand_friction=h.non_negative("friction"),
            other_pieces_friction=o.non_negative("other_pieces_friction"),
            object_density=o.positive("density"),
            spawn_clearance=o.number("spawn_clearance"),
            object_hull_budget=o.count("hull_budget", minimum=4),
            wrist_target_limit=h.positive("wrist_target_limit"),
            friction_combine=k.choice("friction_combine", FRICTION_COMBINE_RULES),
            friction_first_piece_only=q.boolean("friction_first_piece_only"),
            keep_density_inertia=q.boolean("keep_density_inertia"),
            drive_effort_limits=q.boolean("drive_effort_limits"),
            wrist_angle_limits=q.boolean("wrist_angle_limits"),
            goal=c.vec3("goal"),
            goal_radius=c.positive("goal_radius"),
            goal_height_rule=c.boolean("goal_height_rule"),
            in_box_half_xy=c.positive("in_box_half_xy"),
            in_box_z_max=c.number("in_box_z_max"),
            held_min_lift=c.number("held_min_lift"),
            touch_distance=c.non_negative("touch_distance"),
        )


class _ConfigReader:
    """Typed access to one section of the task config; errors name ``task_config.<section>.<field>``."""

    def __init__(self, config: dict[str, Any], section: str):
        if section not in config or not isinstance(config[section], dict):
            raise KeyError(f"task_config: missing section '{section}' (expected the dict of default_task_config())")
        self.section = config[section]
        self.where = f"task_config.{section}"

    def raw(self, key: str) -> Any:
        if key not in self.section:
            raise KeyError(f"{self.where}: missing field '{key}'")
        return self.section[key]

    def number(self, key: str) -> float:
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{self.where}.{key}: expected a finite number, got {v!r}")
        return float(v)

    def non_negative(self, key: str) -> float:
        v = self.number(key)
        if v < 0:
            raise ValueError(f"{self.where}.{key}: expected >= 0, got {v!r}")
        return v

    def positive(self, key: str) -> float:
        v = self.number(key)
        if v <= 0:
            raise ValueError(f"{self.where}.{key}: expected > 0, got {v!r}")
        return v

    def count(self, key: str, minimum: int = 0) -> int:
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            raise ValueError(f"{self.where}.{key}: expected an integer >= {minimum}, got {v!r}")
        return v

    def boolean(self, key: str) -> bool:
        v = self.raw(key)
        if not isinstance(v, bool):
            raise ValueError(f"{self.where}.{key}: expected true/false, got {v!r}")
        return v

    def vec3(self, key: str) -> tuple[float, float, float]:
        v = np.asarray(self.raw(key), dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"{self.where}.{key}: expected 3 finite numbers, got {self.raw(key)!r}")
        return (float(v[0]), float(v[1]), float(v[2]))

    def choice(self, key: str, options: Sequence[str]) -> str:
        v = self.raw(key)
        if not isinstance(v, str) or v.lower() not in options:
            raise ValueError(f"{self.where}.{key}: expected one of {list(options)}, got {v!r}")
        return v.lower()


def combine_friction(rule: str, a: float, b: float) -> float:
    """Combined friction of two colliders under a rapier combine rule."""
    if rule == "geometric_mean":
        return math.sqrt(a * b)
    if rule == "average":
        return 0.5 * (a + b)
    if rule == "max":
        return max(a, b)
    if rule == "min":
        return min(a, b)
    if rule == "multiply":
        return a * b
    raise ValueError(f"friction_combine: unknown rule {rule!r}")


# --------------------------------------------------------------------------------------------------------
# Hand description validation
# --------------------------------------------------------------------------------------------------------


def _finite(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values")
    return arr


def _quat_wxyz(name: str, xyzw: Any) -> np.ndarray:
    q = _finite(name, xyzw, (4,))
    n = np.linalg.norm(q)
    if not 0.5 < n < 1.5:
        raise ValueError(f"{name}: not a unit quaternion (norm {n:.3g})")
    q = q / n
    return np.array([q[3], q[0], q[1], q[2]])


def _check_noslip_iterations(value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"noslip_iterations: expected an integer >= 0, got {value!r}")


def _fmt(values: Any) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(values))


@dataclass(frozen=True)
class HandJoint:
    name: str
    kind: str  # "prismatic" | "revolute"
    parent: int
    child: int
    pos: np.ndarray
    quat_wxyz: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    stiffness: float
    damping: float
    max_force: float
    armature: float
    action: int | None  # command index driving this joint, or None when coupled
    coupled_to: int | None  # index of the driving joint
    ratio: float


@dataclass(frozen=True)
class HandSpec:
    """A validated ``describe_hand()`` dict."""

    source: str
    root_pos: np.ndarray
    wrist_offset: np.ndarray
    link_linear_damping: float
    link_angular_damping: float
    links: list[dict[str, Any]]
    joints: list[HandJoint]

    @property
    def palm_link(self) -> dict[str, Any]:
        """The hand base link: the child of the joint driven by the last wrist command (the yaw, 5)."""
        wrist = [j for j in self.joints if self.is_wrist(j)]
        if not wrist:
            raise ValueError("hand_desc: no joint is driven by a wrist command (0..5)")
        return self.links[max(wrist, key=lambda j: j.action).child]

    @property
    def command_offset(self) -> np.ndarray:
        """Added to the wrist commands 0..2 to get the virtual joint targets (the +0.0025 m in z)."""
        return self.wrist_offset - self.root_pos

    @classmethod
    def parse(cls, desc: dict[str, Any]) -> "HandSpec":
        if not isinstance(desc, dict):
            raise TypeError(f"hand_desc: expected the dict of engine.describe_hand(), got {type(desc).__name__}")
        for key in ("links", "joints", "root_pos", "wrist_offset", "link_linear_damping", "link_angular_damping"):
            if key not in desc:
                raise KeyError(f"hand_desc: missing field '{key}'")
        links = list(desc["links"])
        if not links:
            raise ValueError("hand_desc.links: empty")
        for i, link in enumerate(links):
            where = f"hand_desc.links[{i}]"
            for key in ("name", "mass", "com", "inertia", "colliders"):
                if key not in link:
                    raise KeyError(f"{where}: missing field '{key}'")
            if not (float(link["mass"]) >= 0 and math.isfinite(float(link["mass"]))):
                raise ValueError(f"{where}.mass: expected a finite mass >= 0, got {link['mass']!r}")
            _finite(f"{where}.com", link["com"], (3,))
            _finite(f"{where}.inertia", link["inertia"], (3, 3))
        joints = []
        for i, j in enumerate(desc["joints"]):
            where = f"hand_desc.joints[{i}]"
            for key in ("name", "kind", "parent", "child", "pos", "quat_xyzw", "axis", "lower", "upper",
                        "stiffness", "damping", "max_force", "armature", "command"):
                if key not in j:
                    raise KeyError(f"{where}: missing field '{key}'")
            if j["kind"] not in ("prismatic", "revolute"):
                raise ValueError(f"{where}.kind: expected 'prismatic' or 'revolute', got {j['kind']!r}")
            parent, child = int(j["parent"]), int(j["child"])
            if not (0 <= parent < len(links) and 0 < child < len(links) and parent < child):
                raise ValueError(f"{where}: parent {parent} / child {child} are not links in tree order")
            axis = _finite(f"{where}.axis", j["axis"], (3,))
            if np.linalg.norm(axis) < 1e-9:
                raise ValueError(f"{where}.axis: zero vector")
            cmd = j["command"]
            if "action" in cmd:
                action, coupled, ratio = int(cmd["action"]), None, 1.0
                if not 0 <= action < 12:
                    raise ValueError(f"{where}.command.action: {action} is not a 12-D command index")
            elif "coupled" in cmd:
                action, coupled, ratio = None, int(cmd["coupled"]), float(cmd["ratio"])
                if not 0 <= coupled < len(desc["joints"]):
                    raise ValueError(f"{where}.command.coupled: {coupled} is not a joint index")
            else:
                raise ValueError(f"{where}.command: expected {{'action': i}} or {{'coupled': j, 'ratio': r}}, got {cmd!r}")
            lower, upper = float(j["lower"]), float(j["upper"])
            if not lower <= upper:
                raise ValueError(f"{where}: lower {lower} > upper {upper}")
            for key in ("stiffness", "damping", "max_force", "armature"):
                v = float(j[key])
                if not (v >= 0 and math.isfinite(v)):
                    raise ValueError(f"{where}.{key}: expected a finite value >= 0, got {j[key]!r}")
            joints.append(HandJoint(
                name=str(j["name"]), kind=j["kind"], parent=parent, child=child,
                pos=_finite(f"{where}.pos", j["pos"], (3,)), quat_wxyz=_quat_wxyz(f"{where}.quat_xyzw", j["quat_xyzw"]),
                axis=axis / np.linalg.norm(axis), lower=lower, upper=upper,
                stiffness=float(j["stiffness"]), damping=float(j["damping"]), max_force=float(j["max_force"]),
                armature=float(j["armature"]), action=action, coupled_to=coupled, ratio=ratio))
        children = [j.child for j in joints]
        if sorted(children) != list(range(1, len(links))):
            raise ValueError("hand_desc: every link but link 0 must be the child of exactly one joint")
        for j in joints:
            if j.coupled_to is not None and joints[j.coupled_to].action is None:
                raise ValueError(f"hand_desc: joint {j.name!r} is coupled to a joint that is itself coupled")
        return cls(
            source=str(desc.get("source", "")),
            root_pos=_finite("hand_desc.root_pos", desc["root_pos"], (3,)),
            wrist_offset=_finite("hand_desc.wrist_offset", desc["wrist_offset"], (3,)),
            link_linear_damping=float(desc["link_linear_damping"]),
            link_angular_damping=float(desc["link_angular_damping"]),
            links=links, joints=joints)

    def is_wrist(self, j: HandJoint) -> bool:
        """A virtual wrist joint: driven by one of the 6 wrist commands."""
        return j.action is not None and j.action < NUM_WRIST_COMMANDS

    def limited(self, j: HandJoint, params: "TaskParams") -> bool:
        """Whether the engine enforces this joint's range (scene.rs): the finger joints always; the virtual
        revolute joints only under the ``wrist_angle_limits`` quirk; the virtual prismatic joints never
        (their ±5 m lies far outside the 1 m table)."""
        if self.is_wrist(j):
            return j.kind == "revolute" and params.wrist_angle_limits
        return True

    def targets(self, commands: np.ndarray, params: "TaskParams") -> np.ndarray:
        """12-D commands (..., 12) → joint targets (..., J) by the task's rules (task-spec §4): the wrist
        offset added to x, y, z, coupled = ratio × driver, virtual targets clamped to ±wrist_target_limit
        and finger targets to their limits."""
        c = np.asarray(commands, dtype=float)
        out = np.empty(c.shape[:-1] + (len(self.joints),))
        offset = np.zeros(12)
        offset[0:3] = self.command_offset
        for i, j in enumerate(self.joints):
            if j.action is not None:
                out[..., i] = c[..., j.action] + offset[j.action]
        for i, j in enumerate(self.joints):
            if j.coupled_to is not None:
                out[..., i] = j.ratio * out[..., j.coupled_to]
        lim = params.wrist_target_limit
        lo = np.array([-lim if self.is_wrist(j) else j.lower for j in self.joints])
        hi = np.array([lim if self.is_wrist(j) else j.upper for j in self.joints])
        return np.clip(out, lo, hi)


# --------------------------------------------------------------------------------------------------------
# Object mass properties and spawn height
# --------------------------------------------------------------------------------------------------------


def _hull_mass_properties(points: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume, centroid and inertia about the centroid (unit density) of the convex hull of ``points``."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    centre = points[hull.vertices].mean(axis=0)
    vol = 0.0
    first = np.zeros(3)
    second = np.zeros((3, 3))  # ∫ x xᵀ dV about `centre`
    canon = np.array([[2, 1, 1], [1, 2, 1], [1, 1, 2]]) / 120.0  # ∫ over a unit tetra of the coordinate products
    for simplex in hull.simplices:
        a, b, c = points[simplex] - centre
        d = np.dot(a, np.cross(b, c))  # 6 × signed volume of tetra (centre, a, b, c)
        # Orientation does not matter: take |d| and keep the tetra consistent by construction (convex hull
        # around an interior point, so every face tetra is positive when oriented outward).
        d = abs(d)
        vol += d / 6.0
        first += d / 24.0 * (a + b + c)
        e = np.stack([a, b, c])  # rows are vertices
        second += d * (e.T @ canon @ e)
    com_local = first / vol
    cov = second - vol * np.outer(com_local, com_local)  # about the centroid
    inertia = np.trace(cov) * np.eye(3) - cov
    return vol, centre + com_local, inertia


def object_mass_properties(pieces: Sequence[np.ndarray], scale: float, density: float,
                           mass: float, keep_density_inertia: bool) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, com, inertia about the com) of a compound of convex pieces, in the object frame.

    The compound's mass properties are the sum of the pieces' at ``density`` (as PhysX and rapier sum
    compound shapes); the mass is then set to ``mass``, and the inertia either kept at the density value
    (the challenge's quirk, task-spec §5.2) or scaled by the same factor (a uniform body of that mass).
    """
    vols, coms, inertias = [], [], []
    for k, piece in enumerate(pieces):
        p = np.asarray(piece, dtype=float) * scale
        if p.ndim != 2 or p.shape[1] != 3 or len(p) < 4:
            raise ValueError(f"object_pieces[{k}]: expected (V >= 4, 3) points, got shape {p.shape}")
        v, c, i = _hull_mass_properties(p)
        vols.append(v)
        coms.append(c)
        inertias.append(i)
    vols_a = np.array(vols)
    total_vol = vols_a.sum()
    com = (vols_a[:, None] * np.array(coms)).sum(axis=0) / total_vol
    inertia = np.zeros((3, 3))
    for v, c, i in zip(vols, coms, inertias):
        r = c - com
        inertia += i + v * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    inertia *= density  # at the density
    if not keep_density_inertia:
        inertia *= mass / (density * total_vol)
    return mass, com, inertia


def _rotation_wxyz(rotation: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    rot = _finite("rotation", rotation, (3, 3))
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-5) or np.linalg.det(rot) < 0:
        raise ValueError("rotation: not a proper rotation matrix")
    q = Rotation.from_matrix(rot).as_quat()
    return np.array([q[3], q[0], q[1], q[2]])


# --------------------------------------------------------------------------------------------------------
# MJCF generation
# --------------------------------------------------------------------------------------------------------


def _geom_xml(name: str, collider: dict[str, Any], where: str, assets: list[str], attrs: str) -> str:
    pos = _finite(f"{where}.pos", collider.get("pos", [0, 0, 0]), (3,))
    quat = _quat_wxyz(f"{where}.quat_xyzw", collider.get("quat_xyzw", [0, 0, 0, 1]))
    kind = collider.get("type")
    frame = f'pos="{_fmt(pos)}" quat="{_fmt(quat)}"'
    if kind == "hull":
        pts = np.asarray(collider.get("points"), dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4 or not np.all(np.isfinite(pts)):
            raise ValueError(f"{where}.points: expected (V >= 4, 3) finite points, got shape {pts.shape}")
        assets.append(f'<mesh name="{name}" vertex="{_fmt(pts)}" inertia="shell"/>')
        return f'<geom name="{name}" type="mesh" mesh="{name}" {frame} {attrs}/>'
    if kind == "box":
        he = _finite(f"{where}.half_extents", collider.get("half_extents"), (3,))
        return f'<geom name="{name}" type="box" size="{_fmt(he)}" {frame} {attrs}/>'
    if kind == "capsule":
        r, hh = float(collider["radius"]), float(collider["half_height"])
        return f'<geom name="{name}" type="capsule" size="{_fmt(r)} {_fmt(hh)}" {frame} {attrs}/>'
    if kind == "sphere":
        return f'<geom name="{name}" type="sphere" size="{_fmt(float(collider["radius"]))}" {frame} {attrs}/>'
    raise ValueError(f"{where}.type: expected hull/box/capsule/sphere, got {kind!r}")


def build_mjcf(hand_desc: dict[str, Any], task_config: dict[str, Any], object_pieces: Sequence[np.ndarray],
               scale: float, rotation: np.ndarray, mass: float, friction: float, *,
               friction_first_piece_only: bool | None = None, keep_density_inertia: bool | None = None,
               noslip_iterations: int = NOSLIP_ITERATIONS) -> str:
    """The MJCF text of one episode's scene. See the module docstring for every modelling choice;
    ``noslip_iterations`` 0 is MuJoCo's soft (creeping) friction."""
    spec = HandSpec.parse(hand_desc)
    tp = TaskParams.from_config(task_config)
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale: expected a finite number > 0, got {scale!r}")
    if not (math.isfinite(mass) and mass > 0):
        raise ValueError(f"mass: expected a finite number > 0, got {mass!r}")
    if not (math.isfinite(friction) and friction >= 0):
        raise ValueError(f"friction: expected a finite number >= 0, got {friction!r}")
    if len(object_pieces) == 0:
        raise ValueError("object_pieces: empty (an object needs at least one convex piece)")
    _check_noslip_iterations(noslip_iterations)
    first_only = tp.friction_first_piece_only if friction_first_piece_only is None else friction_first_piece_only
    keep_inertia = tp.keep_density_inertia if keep_density_inertia is None else keep_density_inertia
    quat_obj = _rotation_wxyz(rotation)

    h = tp.physics_dt / MJ_SUBSTEPS
    # Mesh assets use inertia="shell": their inertia only places the mesh frame (every body carries an
    # explicit <inertial>), and the shell rule never rejects a thin hull as MuJoCo's volume rule can.
    solref = f"{_fmt(CONTACT_TIMECONST)} {_fmt(CONTACT_DAMPRATIO)}"
    solimp = f"{_fmt(CONTACT_IMPEDANCE)} {_fmt(CONTACT_IMPEDANCE)} {_fmt(CONTACT_IMP_WIDTH)}"
    assets: list[str] = []
    use_pairs = tp.friction_combine != "max"

    # hand bodies
    children: dict[int, list[int]] = {}
    joint_of_child = {}
    for k, j in enumerate(spec.joints):
        children.setdefault(j.parent, []).append(j.child)
        joint_of_child[j.child] = k
    hand_geoms: list[str] = []

    def hand_attrs() -> str:
        return (f'contype="{_HAND_BITS[0]}" conaffinity="{_HAND_BITS[1]}" '
                f'friction="{_fmt(tp.hand_friction)} 0.005 0.0001" rgba="0.75 0.75 0.8 1"')

    def body_xml(link_idx: int, depth: int) -> str:
        link = spec.links[link_idx]
        ind = "  " * depth
        lines = []
        name = f"hand/{link['name']}"
        if link_idx == 0:
            lines.append(f'{ind}<body name="{name}" pos="{_fmt(spec.root_pos)}" gravcomp="1">')
        else:
            j = spec.joints[joint_of_child[link_idx]]
            lines.append(f'{ind}<body name="{name}" pos="{_fmt(j.pos)}" quat="{_fmt(j.quat_wxyz)}" gravcomp="1">')
            rng = (f'limited="true" range="{_fmt(j.lower)} {_fmt(j.upper)}"' if spec.limited(j, tp)
                   else 'limited="false"')
            jtype = "slide" if j.kind == "prismatic" else "hinge"
            lines.append(f'{ind}  <joint name="hand/{j.name}" type="{jtype}" axis="{_fmt(j.axis)}" {rng} '
                         f'armature="{_fmt(j.armature)}"/>')
            m = float(link["mass"])
            inertia = np.asarray(link["inertia"], dtype=float)
            if m < MIN_LINK_MASS:
                m = MIN_LINK_MASS
                inertia = inertia + np.diag(np.maximum(MIN_LINK_INERTIA - np.diag(inertia), 0.0))
            full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
            lines.append(f'{ind}  <inertial pos="{_fmt(link["com"])}" mass="{_fmt(m)}" fullinertia="{_fmt(full)}"/>')
        for c_idx, collider in enumerate(link["colliders"]):
            gname = f"hand/{link['name']}/{c_idx}"
            hand_geoms.append(gname)
            lines.append(ind + "  " + _geom_xml(gname, collider, f"hand_desc.links[{link_idx}].colliders[{c_idx}]",
                                                 assets, hand_attrs()))
        for child in children.get(link_idx, []):
            lines.append(body_xml(child, depth + 1))
        lines.append(f"{ind}</body>")
        return "\n".join(lines)

    hand_xml = body_xml(0, 2)

    # object
    mass_, com, inertia = object_mass_properties(object_pieces, scale, tp.object_density, mass, keep_inertia)
    full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    obj_lines = [f'    <body name="object" pos="{_fmt(PARK_POS)}" quat="{_fmt(quat_obj)}">',
                 '      <freejoint name="object"/>',
                 f'      <inertial pos="{_fmt(com)}" mass="{_fmt(mass_)}" fullinertia="{_fmt(full)}"/>']
    # with explicit pairs the object geoms take part in those pairs only
    obj_bits = (0, 0) if use_pairs else _OBJECT_BITS
    piece_friction = []
    for k, piece in enumerate(object_pieces):
        mu = friction if (k == 0 or not first_only) else tp.other_pieces_friction
        piece_friction.append(mu)
        pts = np.asarray(piece, dtype=float) * scale
        assets.append(f'<mesh name="object/{k}" vertex="{_fmt(pts)}" inertia="shell" '
                      f'maxhullvert="{tp.object_hull_budget}"/>')
        obj_lines.append(
            f'      <geom name="object/{k}" type="mesh" mesh="object/{k}" contype="{obj_bits[0]}" '
            f'conaffinity="{obj_bits[1]}" friction="{_fmt(mu)} 0.005 0.0001" rgba="0.95 0.55 0.2 1"/>')
    obj_lines.append("    </body>")

    table_half = np.asarray(tp.table_size) / 2
    table_center = np.array([0.0, 0.0, table_half[2]])
    static_attrs = f'contype="{_STATIC_BITS[0]}" conaffinity="{_STATIC_BITS[1]}"'
    statics = [
        f'    <geom name="ground" type="plane" size="0 0 1" {static_attrs} friction="{_fmt(tp.ground_friction)} 0.005 0.0001" rgba="0.35 0.4 0.45 1"/>',
        f'    <geom name="table" type="box" pos="{_fmt(table_center)}" size="{_fmt(table_half)}" '
        f'{static_attrs} friction="{_fmt(tp.table_friction)} 0.005 0.0001" rgba="0.55 0.45 0.35 1"/>',
    ]

    pairs: list[str] = []
    if use_pairs:
        # Explicit pairs carry the engine's combined friction, pair by pair.
        others = [(g, tp.hand_friction) for g in hand_geoms] + [("table", tp.table_friction),
                                                                 ("ground", tp.ground_friction)]
        for k, mu in enumerate(piece_friction):
            for g, mu_other in others:
                mu_c = combine_friction(tp.friction_combine, mu, mu_other)
                pairs.append(f'    <pair geom1="object/{k}" geom2="{g}" condim="3" '
                             f'friction="{_fmt(mu_c)} {_fmt(mu_c)} 0.005 0.0001 0.0001" solref="{solref}" '
                             f'solimp="{solimp}"/>')

    actuators = []
    for j in spec.joints:
        actuators.append(
            f'    <general name="hand/{j.name}" joint="hand/{j.name}" gaintype="fixed" biastype="affine" '
            f'gainprm="{_fmt(j.stiffness)}" biasprm="0 {_fmt(-j.stiffness)} {_fmt(-j.damping)}" ctrllimited="false"/>')

    gx, gy, gz = 0.0, 0.0, -tp.gravity
    contact_section = "  <contact>\n" + "\n".join(pairs) + "\n  </contact>\n" if pairs else ""
    xml = f"""<mujoco model="dexwarp-crosscheck">
  <compiler angle="radian" autolimits="false"/>
  <option timestep="{_fmt(h)}" integrator="discrete" cone="elliptic" noslip_iterations="{noslip_iterations}" gravity="{_fmt(gx)} {_fmt(gy)} {_fmt(gz)}"/>
  <size memory="64M"/>
  <visual><headlight ambient="0.45 0.45 0.45" diffuse="0.6 0.6 0.6"/></visual>
  <default>
    <geom condim="3" solref="{solref}" solimp="{solimp}"/>
    <joint solreflimit="{solref}" solimplimit="{solimp}"/>
  </default>
  <asset>
    {chr(10).join('    ' + a for a in assets).lstrip()}
  </asset>
  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1" directional="true"/>
{chr(10).join(statics)}
{hand_xml}
{chr(10).join(obj_lines)}
  </worldbody>
{contact_section}  <actuator>
{chr(10).join(actuators)}
  </actuator>
</mujoco>
"""
    return xml


def build_model(hand_desc: dict[str, Any], task_config: dict[str, Any], object_pieces: Sequence[np.ndarray],
                scale: float, rotation: np.ndarray, mass: float, friction: float, *,
                friction_first_piece_only: bool | None = None, keep_density_inertia: bool | None = None,
                noslip_iterations: int = NOSLIP_ITERATIONS):
    """The MuJoCo model of one episode's scene, generated from the rapier engine's own description.

    ``hand_desc`` is ``engine.describe_hand()``; ``task_config`` the engine's task configuration (the
    defaults of ``dexwarp_rs.default_task_config()`` with the same overrides, so the profile's quirks come
    with it); ``object_pieces`` the object's convex pieces in the normalised mesh frame (as registered with
    the engine), ``scale``/``rotation``/``mass``/``friction`` the episode's. ``friction_first_piece_only`` and
    ``keep_density_inertia`` override the config's quirks; ``noslip_iterations`` as ``build_mjcf``.
    """
    mujoco = _mujoco()
    xml = build_mjcf(hand_desc, task_config, object_pieces, scale, rotation, mass, friction,
                     friction_first_piece_only=friction_first_piece_only, keep_density_inertia=keep_density_inertia,
                     noslip_iterations=noslip_iterations)
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise ValueError(f"MuJoCo rejected the generated scene: {exc}") from exc


# --------------------------------------------------------------------------------------------------------
# The episode protocol in MuJoCo
# --------------------------------------------------------------------------------------------------------


class MujocoScene:
    """A built MuJoCo scene with the index maps the protocol needs (hand joints, drives, object)."""

    def __init__(self, model, hand_desc: dict[str, Any], task_config: dict[str, Any]):
        mujoco = _mujoco()
        self.mujoco = mujoco
        self.model = model
        self.data = mujoco.MjData(model)
        self.spec = HandSpec.parse(hand_desc)
        self.params = TaskParams.from_config(task_config)
        m = model
        self.qadr = np.array([m.jnt_qposadr[m.joint(f"hand/{j.name}").id] for j in self.spec.joints])
        self.dadr = np.array([m.jnt_dofadr[m.joint(f"hand/{j.name}").id] for j in self.spec.joints])
        self.kp = np.array([j.stiffness for j in self.spec.joints])
        self.kd = np.array([j.damping for j in self.spec.joints])
        self.max_force = np.array([j.max_force for j in self.spec.joints])
        obj_joint = m.joint("object")
        self.obj_qadr = int(m.jnt_qposadr[obj_joint.id])
        self.obj_dadr = int(m.jnt_dofadr[obj_joint.id])
        self.obj_body = int(m.body("object").id)
        self.palm_body = int(m.body(f"hand/{self.spec.palm_link['name']}").id)
        root = m.body(f"hand/{self.spec.links[0]['name']}").id
        self.hand_bodies = [b for b in range(m.nbody) if self._is_under(b, root) and b != root]
        hand_set = set(self.hand_bodies) | {root}
        self.geom_is_hand = np.array([m.geom_bodyid[g] in hand_set for g in range(m.ngeom)])
        self.geom_is_object = np.asarray(m.geom_bodyid == self.obj_body)
        self.hand_geoms = [int(g) for g in np.flatnonzero(self.geom_is_hand)]
        self.object_geoms = [int(g) for g in np.flatnonzero(self.geom_is_object)]
        # actuator parameter views, written once per MuJoCo step by the effort clamp
        self._gain = m.actuator_gainprm[:, 0]
        self._bias_p = m.actuator_biasprm[:, 1]
        self._bias_d = m.actuator_biasprm[:, 2]
        self._warn_ids = {name: int(getattr(mujoco.mjtWarning, name)) for name in _WARNINGS_REPORTED}
        self.mj_steps = 0

    def _is_under(self, body: int, root: int) -> bool:
        m = self.model
        while body != 0:
            if body == root:
                return True
            body = int(m.body_parentid[body])
        return False

    # ---- state access -------------------------------------------------------------------------------
    def palm_pose(self) -> np.ndarray:
        """Hand base link pose (x, y, z, qx, qy, qz, qw)."""
        d = self.data
        q = d.xquat[self.palm_body]
        return np.concatenate([d.xpos[self.palm_body], [q[1], q[2], q[3], q[0]]])

    def object_pose(self) -> np.ndarray:
        q = self.data.qpos[self.obj_qadr:self.obj_qadr + 7]
        return np.array([q[0], q[1], q[2], q[4], q[5], q[6], q[3]])

    def joint_pos(self) -> np.ndarray:
        return self.data.qpos[self.qadr].copy()

    def _hand_object_contacts(self) -> np.ndarray:
        """Indices (into ``data.contact``) of the current contacts between a hand geom and an object geom."""
        geom = self.data.contact.geom[: self.data.ncon]
        a, b = geom[:, 0], geom[:, 1]
        hit = (self.geom_is_hand[a] & self.geom_is_object[b]) | (self.geom_is_hand[b] & self.geom_is_object[a])
        return np.flatnonzero(hit)

    def touching_hand(self) -> bool:
        """Whether a hand collider is within the task's ``touch_distance`` of the object."""
        d = self.data
        if len(self._hand_object_contacts()):
            return True
        reach = self.params.touch_distance
        fromto = np.zeros(6)
        for g_hand in self.hand_geoms:
            for g_obj in self.object_geoms:
                if self.mujoco.mj_geomDistance(self.model, d, g_hand, g_obj, reach, fromto) <= reach:
                    return True
        return False

    def hand_object_contact(self) -> tuple[float, float]:
        """Hand–object contact now: (total normal force in N, deepest penetration in m ≥ 0), as the engine's
        ``trace_contact`` (scene.rs ``hand_object_contact``): per (hand geom, object geom) pair the magnitude
        of the summed normal forces, summed over the pairs; contacts MuJoCo keeps inside the margin count
        with penetration 0."""
        m, d = self.model, self.data
        per_pair: dict[tuple[int, int], np.ndarray] = {}
        depth = 0.0
        f6 = np.zeros(6)
        for c in self._hand_object_contacts().tolist():
            con = d.contact[c]
            g1, g2 = int(con.geom1), int(con.geom2)
            depth = max(depth, -float(con.dist))
            self.mujoco.mj_contactForce(m, d, c, f6)
            normal = f6[0] * np.asarray(con.frame[:3])  # contact frame row 0 is the normal
            key = (min(g1, g2), max(g1, g2))
            per_pair[key] = per_pair.get(key, 0.0) + normal
        return float(sum(np.linalg.norm(v) for v in per_pair.values())), depth

    def warnings(self) -> dict[str, int]:
        return {name: int(self.data.warning[i].number) for name, i in self._warn_ids.items()
                if self.data.warning[i].number}

    # ---- stepping -----------------------------------------------------------------------------------
    def reset(self, joint_targets: np.ndarray) -> None:
        """Hand joints at ``joint_targets`` with zero velocity, object parked, all warnings cleared, and the
        link damping projected on the joint space at this configuration."""
        mujoco = self.mujoco
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._gain[:] = self.kp
        self._bias_p[:] = -self.kp
        self._bias_d[:] = -self.kd
        d.qpos[self.qadr] = joint_targets
        d.ctrl[:] = joint_targets
        mujoco.mj_forward(m, d)
        m.dof_damping[self.dadr] = self._link_damping_diagonal()[self.dadr]
        self.mj_steps = 0

    def _link_damping_diagonal(self) -> np.ndarray:
        """diag Σ_links Jᵀ diag(c_lin·m·I₃, c_ang·I) J at the current configuration (module docstring), as
        the engine computes it at the reset pose (scene.rs)."""
        mujoco = self.mujoco
        m, d = self.model, self.data
        c_lin, c_ang = self.spec.link_linear_damping, self.spec.link_angular_damping
        jacp = np.zeros((3, m.nv))
        jacr = np.zeros((3, m.nv))
        diag = np.zeros(m.nv)
        for b in self.hand_bodies:
            mujoco.mj_jacBodyCom(m, d, jacp, jacr, b)
            rot = d.ximat[b].reshape(3, 3)
            inertia_w = rot @ np.diag(m.body_inertia[b]) @ rot.T
            diag += c_lin * m.body_mass[b] * np.sum(jacp * jacp, axis=0)
            diag += c_ang * np.einsum("in,ij,jn->n", jacr, inertia_w, jacr)
        return diag

    def place_object(self, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
        d = self.data
        d.qpos[self.obj_qadr:self.obj_qadr + 3] = pos
        d.qpos[self.obj_qadr + 3:self.obj_qadr + 7] = quat_wxyz
        d.qvel[self.obj_dadr:self.obj_dadr + 6] = 0.0
        self.mujoco.mj_forward(self.model, self.data)

    @property
    def substeps(self) -> int:
        """MuJoCo steps per physics step: the task's ``physics_dt`` over the model's own time step
        (``MJ_SUBSTEPS`` as built; a caller may refine ``model.opt.timestep`` to a divisor of it)."""
        ratio = self.params.physics_dt / float(self.model.opt.timestep)
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-6 * n:
            raise ValueError(f"model.opt.timestep {self.model.opt.timestep!r} does not divide the physics step "
                             f"{self.params.physics_dt!r}")
        return n

    def physics_step(self, targets: np.ndarray) -> str:
        """One physics step (``substeps`` MuJoCo steps) towards ``targets``; returns "" or why it diverged."""
        mujoco = self.mujoco
        m, d = self.model, self.data
        d.ctrl[:] = targets
        kp, kd, fmax = self.kp, self.kd, self.max_force
        clamp = self.params.drive_effort_limits
        substeps = self.substeps
        for _ in range(substeps):
            if clamp:
                # Effort limit: scale each drive's gains so its force at the current state is at most fmax.
                tau = kp * (targets - d.qpos[self.qadr]) - kd * d.qvel[self.dadr]
                s = np.minimum(1.0, fmax / np.maximum(np.abs(tau), 1e-300))
                self._gain[:] = kp * s
                self._bias_p[:] = -kp * s
                self._bias_d[:] = -kd * s
            mujoco.mj_step(m, d)
        self.mj_steps += substeps
        for name in _WARNINGS_FATAL:
            if d.warning[self._warn_ids[name]].number:
                return f"MuJoCo warning {name} (auto-reset) at step {self.mj_steps}"
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return f"non-finite state at MuJoCo step {self.mj_steps}"
        return ""


def _success_update(p: TaskParams, flag: bool, pos: np.ndarray) -> bool:
    """The challenge's latched success flag (task-spec §8): set near the goal or above it, cleared outside the box."""
    goal = np.asarray(p.goal)
    if np.linalg.norm(goal - pos) <= p.goal_radius or (p.goal_height_rule and pos[2] >= goal[2]):
        flag = True
    in_box = abs(pos[0]) <= p.in_box_half_xy and abs(pos[1]) <= p.in_box_half_xy and pos[2] < p.in_box_z_max
    return flag and in_box


def run_episode(scene: MujocoScene, reset_command: np.ndarray, plan: np.ndarray, *, spawn_min_z: float,
                rotation: np.ndarray, record: bool = False) -> dict[str, Any]:
    """One episode of the engine's protocol in MuJoCo; returns the rapier engine's result fields (one row).

    ``plan`` is (L, 12): each row is the absolute command of one control step. ``spawn_min_z`` is the lowest
    z of the rotated, scaled surface samples (``data.spawn_min_z``), ``rotation`` the object rotation.
    """
    p = scene.params
    reset_command = _finite("reset_command", reset_command, (12,))
    plan = np.asarray(plan, dtype=float)
    if plan.ndim != 2 or plan.shape[1] != 12:
        raise ValueError(f"plan: expected shape (L, 12), got {plan.shape}")
    if not np.all(np.isfinite(plan)):
        raise ValueError("plan: contains non-finite values")
    if not math.isfinite(spawn_min_z):
        raise ValueError(f"spawn_min_z: expected a finite number, got {spawn_min_z!r}")
    quat = _rotation_wxyz(rotation)
    spec = scene.spec
    reset_targets = spec.targets(reset_command, p)
    plan_targets = spec.targets(plan, p)

    trace: dict[str, list[np.ndarray]] = {"trace_palm_pose": [], "trace_obj_pose": [], "trace_joint_pos": [],
                                          "trace_contact": []}
    out: dict[str, Any] = {"success": False, "held": False, "success_step": -1, "max_lift": 0.0,
                           "final_lift": math.nan, "settled_pos": np.full(3, np.nan),
                           "palm_pose0": np.full(7, np.nan), "obj_pose0": np.full(7, np.nan),
                           "steps": 0, "status": 0, "status_reason": ""}

    def advance(targets: np.ndarray, n: int) -> bool:
        for _ in range(n):
            out["steps"] += 1
            reason = scene.physics_step(targets)
            if reason:
                # a diverged episode is a failed episode: the auto-reset state means nothing
                out.update(status=1, status_reason=reason, success=False, held=False)
                return False
        return True

    def snapshot() -> None:
        if record:
            trace["trace_palm_pose"].append(scene.palm_pose())
            trace["trace_obj_pose"].append(scene.object_pose())
            trace["trace_joint_pos"].append(scene.joint_pos())
            trace["trace_contact"].append(np.array(scene.hand_object_contact()))

    scene.reset(reset_targets)
    ok = advance(reset_targets, p.steps_before_object)
    if ok:
        spawn = np.array([0.0, 0.0, p.table_top - spawn_min_z + p.spawn_clearance])
        scene.place_object(spawn, quat)
        ok = advance(reset_targets, p.warmup_steps)
    if ok:
        settled = scene.object_pose()[:3].copy()
        out.update(settled_pos=settled, palm_pose0=scene.palm_pose(), obj_pose0=scene.object_pose())
        snapshot()
        flag = _success_update(p, False, settled)  # control step 0, as the engine (rollout.rs)
        out["success_step"] = 0 if flag else -1
        for t, targets in enumerate(plan_targets, start=1):
            if not advance(targets, p.steps_per_control):
                break
            pos = scene.object_pose()[:3]
            flag = _success_update(p, flag, pos)
            if flag and out["success_step"] < 0:
                out["success_step"] = t
            out["max_lift"] = max(out["max_lift"], float(pos[2] - settled[2]))
            snapshot()
        else:
            final_lift = float(scene.object_pose()[2] - settled[2])
            out.update(success=bool(flag), final_lift=final_lift,
                       held=bool(final_lift >= p.held_min_lift and scene.touching_hand()))
    final = scene.object_pose()
    out.update(final_obj_pos=final[:3].copy(), final_obj_quat=final[3:].copy(), mj_steps=scene.mj_steps,
               warnings=scene.warnings())
    if record:
        out.update({k: np.array(v) for k, v in trace.items()})
    return out


# --------------------------------------------------------------------------------------------------------
# Both engines on the same episodes
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Episode:
    """One episode as both engines run it: an object of the set, its scale / rotation / mass / friction, the
    reset command and the plan (L, 12). ``traj_index``: the trajectory's index in its GraspM3 file (the key of
    Isaac's labels), None for episodes not replayed from one."""

    label: str
    object_index: int
    scale: float
    rotation: np.ndarray
    reset_command: np.ndarray
    plan: np.ndarray
    mass: float
    friction: float
    traj_index: int | None = None


def graspm3_replays(trajectories_dir, object_names: Sequence[str], max_episodes: int, *, mass: float,
                    friction: float, rewrap: bool) -> list[Episode]:
    """The challenge's demo-filter replays (task-spec §7.3): canonicalised trajectories (Euler angles re-wrapped
    as the challenge does when ``rewrap``, else kept continuous), frame 0 as the reset command and frames
    1..69 as the plan; up to ``max_episodes`` in total, spread over the objects (trajectory 0 of every object
    first, then trajectory 1, ...). ``object_index`` of an episode is its object's position in
    ``object_names``."""
    from pathlib import Path

    from . import data

    per_object = [data.load_trajectories(Path(trajectories_dir) / f"{name}.npy").canonicalised(rewrap=rewrap)
                  for name in object_names]
    episodes: list[Episode] = []
    depth = 0
    while len(episodes) < max_episodes and any(depth < len(t) for t in per_object):
        for k, (name, traj) in enumerate(zip(object_names, per_object)):
            if depth < len(traj) and len(episodes) < max_episodes:
                seq = traj.grasp_seqs[depth]
                episodes.append(Episode(f"{name}#{depth}", k, float(traj.obj_scale[depth]),
                                        traj.obj_rotmat[depth].copy(), seq[0].copy(), seq[1:].copy(), mass, friction,
                                        traj_index=depth))
        depth += 1
    return episodes


def builtin_episodes(objects, max_episodes: int, *, mass: float, friction: float) -> list[Episode]:
    """Episodes on the built-in shapes (no GraspM3 data needed): each object's shipped reset poses, scales and
    rotations (``shapes``) with the first scripted side-grasp candidate (``scripted``) as the plan (frames
    1..69); spread over the objects like ``graspm3_replays``."""
    from . import scripted, shapes

    per_object = [shapes.load_builtin_episodes(name) for name in objects.names]
    params = scripted.DEFAULT_GRID[0]
    episodes: list[Episode] = []
    depth = 0
    while len(episodes) < max_episodes and any(depth < len(e) for e in per_object):
        for k, (name, eps) in enumerate(zip(objects.names, per_object)):
            if depth < len(eps) and len(episodes) < max_episodes:
                seq = scripted.candidate(eps.reset_command[depth], objects.surface_points[k],
                                         float(eps.obj_scale[depth]), eps.obj_rotmat[depth], params)
                episodes.append(Episode(f"{name}#{depth}", k, float(eps.obj_scale[depth]),
                                        eps.obj_rotmat[depth].copy(), seq[0].copy(), seq[1:].copy(), mass, friction))
        depth += 1
    return episodes


@dataclass
class Scenario:
    """The same episodes for both engines: the rapier engine with its objects registered, its hand description
    and effective task config, the object set as the engine simulates it (``simulated_objects``) and the
    episodes."""

    engine: Any
    hand_label: str
    hand_desc: dict[str, Any]
    task_config: dict[str, Any]
    objects: Any
    engine_ids: list[int]
    episodes: list[Episode]
    source: str
    noslip_iterations: int = NOSLIP_ITERATIONS  # the MuJoCo side's friction (module docstring)
    hand_path: Any = None  # the hand given to make_scenario (None: paths.resolve_hand's default)
    registered_objects: Any = None  # the object set as registered with the engine (raw pieces, before simplifying)

    def batch(self, episodes: Sequence[Episode] | None = None) -> dict[str, np.ndarray]:
        return episode_batch(self.episodes if episodes is None else episodes, self.engine_ids)

    def engine_variant(self, overrides: dict[str, Any]) -> tuple[Any, list[int]]:
        """A rapier engine of the same hand and objects with ``overrides`` merged over the scenario's task
        config, and the objects' ids in it: with ``{}`` it simulates exactly what ``engine`` does. (Registering
        ``objects``, the simplified hulls, instead would re-simplify them and change some outcomes.)"""
        from . import engine as engine_mod

        engine, _ = engine_mod.make_engine(self.hand_path, _merged(self.task_config, overrides))
        return engine, self.registered_objects.register(engine)

    def mujoco_scene(self, episode: Episode, noslip_iterations: int | None = None) -> MujocoScene:
        """``episode``'s MuJoCo scene (``mujoco_scene``), with the scenario's noslip sweeps unless given."""
        noslip = self.noslip_iterations if noslip_iterations is None else noslip_iterations
        return mujoco_scene(self.hand_desc, self.task_config, self.objects, episode, noslip_iterations=noslip)

    def run_mujoco(self, episode: Episode, record: bool = False) -> dict[str, Any]:
        """``episode`` in the scenario's MuJoCo model: ``run_episode``'s result dict."""
        return run_scene(self.mujoco_scene(episode), self.objects, episode, record)


def make_scenario(*, hand=None, meshdata=None, trajectories=None, object_names: Sequence[str] | None = None,
                  max_episodes: int = 8, profile: str = "physical", config: dict[str, Any] | None = None,
                  mass: float | None = None, friction: float | None = None,
                  first_object_only: bool = False, noslip_iterations: int = NOSLIP_ITERATIONS) -> Scenario:
    """Builds the engine and the episodes. GraspM3 replays when ``trajectories`` and ``meshdata`` are given
    (or found in the data folder, ``paths.graspm3_dir()``), else the built-in shapes with scripted plans.
    ``object_names`` picks objects (default: every object with both files; all built-in shapes);
    ``first_object_only`` keeps the first of them; ``noslip_iterations`` is the MuJoCo side's (0: MuJoCo's
    soft friction)."""
    from pathlib import Path

    from . import data, objects, paths
    from . import engine as engine_mod

    if max_episodes < 1:
        raise ValueError(f"max_episodes: expected >= 1, got {max_episodes}")
    _check_noslip_iterations(noslip_iterations)
    if (trajectories is None) != (meshdata is None):
        raise ValueError("--trajectories and --meshdata go together (give both or neither)")
    if trajectories is None:
        root = paths.graspm3_dir()
        if root is not None and (root / "trajectories").is_dir() and (root / "meshdata").is_dir():
            trajectories, meshdata = root / "trajectories", root / "meshdata"
    overrides = dict(config or {})
    overrides["profile"] = profile
    engine, hand_label = engine_mod.make_engine(hand, overrides)
    task_config = engine.task_config()
    mass = float(task_config["object"]["default_mass"] if mass is None else mass)
    friction = float(task_config["object"]["default_friction"] if friction is None else friction)
    if trajectories is not None:
        names = list(object_names) if object_names else [
            n for n in data.list_objects(trajectories) if (Path(meshdata) / n / "coacd").is_dir()]
        if not names:
            raise FileNotFoundError(f"{trajectories}: no object has both a trajectory file and meshdata in {meshdata}")
        names = names[:1] if first_object_only else names
        objs = objects.from_graspm3(meshdata, names)
        episodes = graspm3_replays(trajectories, names, max_episodes, mass=mass, friction=friction,
                                   rewrap=profile == "challenge")
        source = f"GraspM3 replays ({trajectories})"
    else:
        objs = objects.builtin(list(object_names) if object_names else None)
        objs = objs.subset(objs.names[:1]) if first_object_only else objs
        episodes = builtin_episodes(objs, max_episodes, mass=mass, friction=friction)
        source = f"built-in shapes with scripted grasps ({objs.source})"
    used = sorted({e.object_index for e in episodes})
    objs = objs.subset([objs.names[i] for i in used])
    remap = {old: new for new, old in enumerate(used)}
    episodes = [replace(e, object_index=remap[e.object_index]) for e in episodes]
    ids = objs.register(engine)
    return Scenario(engine, hand_label, engine.describe_hand(), task_config, simulated_objects(engine, objs, ids),
                    ids, episodes, source, noslip_iterations, hand, objs)


def _merged(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``overrides`` applied section by section (nested dicts merge, other values replace)."""
    out = dict(base)
    for key, value in overrides.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def simulated_objects(engine, objs, ids: Sequence[int]):
    """``objs`` (an ``objects.ObjectSet`` registered with ``engine`` under ``ids``) with each object's pieces
    replaced by the hulls the engine simulates (``engine.object_hulls``: simplified to ``object.hull_budget``),
    so MuJoCo collides with the same geometry and sums the same mass properties."""
    from . import objects

    hulls = tuple(tuple(engine.object_hulls(i)) for i in ids)
    return objects.ObjectSet(objs.names, hulls, objs.surface_points, objs.source, objs.file_scale)


def episode_batch(episodes: Sequence[Episode], engine_ids: Sequence[int]) -> dict[str, np.ndarray]:
    """The rapier engine's batch dict (docs/architecture.md) for ``episodes``; plans padded with their last
    frame."""
    n = len(episodes)
    length = max(len(e.plan) for e in episodes)
    plans = np.empty((n, length, 12))
    for i, e in enumerate(episodes):
        plans[i, : len(e.plan)] = e.plan
        plans[i, len(e.plan):] = e.plan[-1]
    return {
        "object_id": np.array([engine_ids[e.object_index] for e in episodes], dtype=np.int64),
        "scale": np.array([e.scale for e in episodes]),
        "rotation": np.stack([e.rotation for e in episodes]),
        "reset_command": np.stack([e.reset_command for e in episodes]),
        "plans": plans,
        "lengths": np.array([len(e.plan) for e in episodes], dtype=np.int64),
        "mass": np.array([e.mass for e in episodes]),
        "friction": np.array([e.friction for e in episodes]),
    }


def mujoco_scene(hand_desc: dict[str, Any], task_config: dict[str, Any], objects, episode: Episode, *,
                 noslip_iterations: int = NOSLIP_ITERATIONS) -> MujocoScene:
    """The episode's MuJoCo scene (``objects`` is the ``objects.ObjectSet`` registered with the engine)."""
    model = build_model(hand_desc, task_config, objects.pieces[episode.object_index], episode.scale,
                        episode.rotation, episode.mass, episode.friction, noslip_iterations=noslip_iterations)
    return MujocoScene(model, hand_desc, task_config)


def run_scene(scene: MujocoScene, objects, episode: Episode, record: bool = False) -> dict[str, Any]:
    """``episode`` in its built MuJoCo ``scene`` (``mujoco_scene``, possibly adjusted by the caller)."""
    from . import data

    min_z = data.spawn_min_z(objects.surface_points[episode.object_index], episode.rotation, episode.scale)
    return run_episode(scene, episode.reset_command, episode.plan, spawn_min_z=float(min_z),
                       rotation=episode.rotation, record=record)


def _quantiles(x: np.ndarray) -> dict[str, float]:
    if len(x) == 0:
        return {"median": math.nan, "p90": math.nan, "max": math.nan}
    return {"median": float(np.median(x)), "p90": float(np.quantile(x, 0.9)), "max": float(np.max(x))}


def compare(labels: Sequence[str], rapier: dict[str, Any], mujoco: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-episode agreement of the two engines and the distribution of their differences.

    Episodes that diverged in either engine count as failed there (success = held = False) and are left
    out of the position statistics."""
    n = len(labels)
    r_ok = np.asarray(rapier["status"]) == 0
    m_ok = np.array([m["status"] == 0 for m in mujoco], dtype=bool)
    r_success = np.asarray(rapier["success"], dtype=bool) & r_ok
    r_held = np.asarray(rapier["held"], dtype=bool) & r_ok
    m_success = np.array([bool(m["success"]) for m in mujoco], dtype=bool) & m_ok
    m_held = np.array([bool(m["held"]) for m in mujoco], dtype=bool) & m_ok
    both = r_ok & m_ok
    final_r = np.asarray(rapier["final_obj_pos"], dtype=float)
    final_m = np.array([m["final_obj_pos"] for m in mujoco])
    settled_r = np.asarray(rapier["settled_pos"], dtype=float)
    settled_m = np.array([m["settled_pos"] for m in mujoco])
    final_diff = np.linalg.norm(final_r - final_m, axis=1)
    settle_dz = np.abs(settled_r[:, 2] - settled_m[:, 2])
    episodes = []
    for i in range(n):
        episodes.append({
            "episode": labels[i],
            "rapier": {"success": bool(r_success[i]), "held": bool(r_held[i]), "final_lift": float(rapier["final_lift"][i]),
                       "success_step": int(rapier["success_step"][i]), "status_reason": rapier["status_reason"][i]},
            "mujoco": {"success": bool(m_success[i]), "held": bool(m_held[i]), "final_lift": float(mujoco[i]["final_lift"]),
                       "success_step": int(mujoco[i]["success_step"]), "status_reason": mujoco[i]["status_reason"],
                       "warnings": mujoco[i]["warnings"]},
            "final_pos_diff": float(final_diff[i]) if both[i] else None,
            "settled_dz": float(settle_dz[i]) if both[i] else None,
        })
    return {
        "episodes": n,
        "success_agreement": float(np.mean(r_success == m_success)) if n else math.nan,
        "held_agreement": float(np.mean(r_held == m_held)) if n else math.nan,
        "success_rate": {"rapier": float(np.mean(r_success)) if n else math.nan,
                         "mujoco": float(np.mean(m_success)) if n else math.nan},
        "held_rate": {"rapier": float(np.mean(r_held)) if n else math.nan,
                      "mujoco": float(np.mean(m_held)) if n else math.nan},
        "success_only_rapier": int(np.sum(r_success & ~m_success)),
        "success_only_mujoco": int(np.sum(m_success & ~r_success)),
        "diverged": {"rapier": int(np.sum(~r_ok)), "mujoco": int(np.sum(~m_ok))},
        "final_pos_diff_m": _quantiles(final_diff[both]),
        "settled_dz_m": _quantiles(settle_dz[both]),
        "per_episode": episodes,
    }


def agreement_split(report: dict[str, Any], flags: Sequence[bool]) -> dict[str, dict[str, float]]:
    """Success agreement of ``compare``'s per-episode records on the episodes where ``flags`` is true and on
    the others (NaN for an empty group)."""
    flags = np.asarray(flags, dtype=bool)
    if flags.shape != (len(report["per_episode"]),):
        raise ValueError(f"flags: expected {len(report['per_episode'])} episode flags, got shape {flags.shape}")
    agree = np.array([e["rapier"]["success"] == e["mujoco"]["success"] for e in report["per_episode"]], dtype=bool)
    return {name: {"episodes": int(m.sum()), "success_agreement": float(agree[m].mean()) if m.any() else math.nan}
            for name, m in (("flagged", flags), ("others", ~flags))}


def has_euler_jump(episode: Episode) -> bool:
    """Whether the episode's commands (reset frame, then the plan) change a wrist Euler angle by more than π
    between two frames: the challenge's re-wrapped replays (task-spec §11.7), where the wrist spins a full turn
    through the grasp and the outcome hangs on details no two engines share."""
    from . import data

    return bool(data.euler_jumps(np.vstack([episode.reset_command[None], episode.plan])[None]).any())


def stacked_trace(mujoco: Sequence[dict[str, Any]], key: str, rows: int, cols: int) -> np.ndarray:
    """The MuJoCo episodes' recorded ``key`` traces as one (E, rows, cols) array like the engine's, NaN after
    the row where an episode stopped (it diverged)."""
    out = np.full((len(mujoco), rows, cols), np.nan)
    for k, m in enumerate(mujoco):
        trace = np.asarray(m[key], dtype=float).reshape(-1, cols)[:rows]
        out[k, : len(trace)] = trace
    return out


def lifting_summary(joints: list[dict[str, Any]], batch: dict[str, np.ndarray], rapier: dict[str, Any],
                    mujoco: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """How each engine holds what it lifts (``replay.hold_metrics``: finger gap, hand–object normal force and
    deepest penetration over the hold frames), medians over that engine's successes; both runs recorded."""
    from . import replay

    plans, lengths = batch["plans"], batch["lengths"]
    rows = plans.shape[1] + 1
    traces = {
        "rapier": (np.asarray(rapier["success"], dtype=bool) & (np.asarray(rapier["status"]) == 0),
                   rapier["trace_joint_pos"], rapier["trace_contact"]),
        "mujoco": (np.array([bool(m["success"]) and m["status"] == 0 for m in mujoco], dtype=bool),
                   stacked_trace(mujoco, "trace_joint_pos", rows, len(joints)),
                   stacked_trace(mujoco, "trace_contact", rows, 2)),
    }
    return {engine: replay.hold_medians(replay.hold_metrics(joints, plans, lengths, joint_trace, contact_trace), ok)
            for engine, (ok, joint_trace, contact_trace) in traces.items()}


def format_report(report: dict[str, Any]) -> str:
    fp, sz = report["final_pos_diff_m"], report["settled_dz_m"]
    lines = [
        f"episodes: {report['episodes']}",
        f"success agreement: {report['success_agreement']:.1%}  (rapier {report['success_rate']['rapier']:.1%}, "
        f"MuJoCo {report['success_rate']['mujoco']:.1%}; only rapier {report['success_only_rapier']}, "
        f"only MuJoCo {report['success_only_mujoco']})",
        f"held agreement:    {report['held_agreement']:.1%}  (rapier {report['held_rate']['rapier']:.1%}, "
        f"MuJoCo {report['held_rate']['mujoco']:.1%})",
        f"diverged: rapier {report['diverged']['rapier']}, MuJoCo {report['diverged']['mujoco']}",
        f"final object position difference [mm]: median {1e3 * fp['median']:.1f}, p90 {1e3 * fp['p90']:.1f}, "
        f"max {1e3 * fp['max']:.1f}",
        f"settled height difference [mm]: median {1e3 * sz['median']:.2f}, p90 {1e3 * sz['p90']:.2f}, "
        f"max {1e3 * sz['max']:.2f}",
    ]
    split = report.get("euler_jump_split")
    if split and split["flagged"]["episodes"]:
        j, o = split["flagged"], split["others"]
        lines.append(f"plans with a 2π Euler jump (re-wrapped replays): {j['episodes']} episodes, success agreement "
                     f"{j['success_agreement']:.1%}; the other {o['episodes']}: {o['success_agreement']:.1%}")
    lift = report.get("while_lifting")
    if lift:
        r, m = lift["rapier"], lift["mujoco"]
        lines.append(f"while lifting (medians over each engine's successes): hand-object force rapier "
                     f"{r['hold_force_N']:.0f} N / MuJoCo {m['hold_force_N']:.0f} N, penetration "
                     f"{1e3 * r['hold_depth_m']:.1f} / {1e3 * m['hold_depth_m']:.1f} mm, finger gap "
                     f"{r['finger_gap_rad']:.4f} / {m['finger_gap_rad']:.4f} rad")
    return "\n".join(lines)


def run_crosscheck(scenario: Scenario, *, progress: bool = True, cache=None) -> dict[str, Any]:
    """Runs every episode of ``scenario`` in both engines and compares them (``compare``), adding how each
    engine holds what it lifts (``lifting_summary``) and the agreement on plans with and without a 2π Euler
    jump (``has_euler_jump``). ``cache`` (a ``mujoco_cache.MujocoCache``) reuses MuJoCo episodes already run
    with the same inputs and stores the others."""
    from tqdm import tqdm

    batch = scenario.batch()
    rapier = scenario.engine.rollout(batch, record=np.ones(len(scenario.episodes), dtype=bool))
    mujoco = []
    for episode in tqdm(scenario.episodes, desc="MuJoCo", unit="episode", disable=not progress, file=sys.stderr):
        mujoco.append(scenario.run_mujoco(episode, record=True) if cache is None else cache.run(scenario, episode, True))
    report = compare([e.label for e in scenario.episodes], rapier, mujoco)
    report["while_lifting"] = lifting_summary(scenario.hand_desc["joints"], batch, rapier, mujoco)
    report["euler_jump_split"] = agreement_split(report, [has_euler_jump(e) for e in scenario.episodes])
    report.update(source=scenario.source, hand=scenario.hand_label, profile=scenario.task_config.get("profile"),
                  mujoco_step=scenario.task_config["timing"]["physics_dt"] / MJ_SUBSTEPS,
                  mujoco_noslip_iterations=scenario.noslip_iterations)
    if cache is not None:
        report["mujoco_cache"] = {"folder": str(cache.folder), "reused": cache.hits, "run": cache.misses}
    return report


def register(subparsers) -> None:
    """Adds ``dexwarp crosscheck``."""
    p = subparsers.add_parser(
        "crosscheck", help="run the same episodes in the rapier engine and in MuJoCo and compare the outcomes",
        description="Builds every episode's scene in both engines from the engine's own hand description, "
                    "object pieces and task config, runs the same plans (GraspM3 replays: frames 1..69 after "
                    "the reset frame 0; without data, the built-in shapes with scripted grasps), and reports "
                    "per-episode success / held agreement and the distribution of final object-position "
                    "differences.")
    p.add_argument("--hand", help="hand URDF (default: the official URDF from the data folder, else the built-in hand)")
    p.add_argument("--meshdata", help="GraspM3-layout meshdata folder (with --trajectories)")
    p.add_argument("--trajectories", help="GraspM3 trajectories folder (with --meshdata)")
    p.add_argument("--objects", help="comma-separated object names (default: all)")
    p.add_argument("--max-episodes", type=int, default=8, help="episodes in total (default: 8)")
    p.add_argument("--profile", choices=("physical", "challenge"), default="physical", help="physics profile")
    p.add_argument("--config", help="JSON overrides of the task config, e.g. '{\"contact\": {\"natural_frequency\": 300}}'")
    p.add_argument("--mass", type=float, help="object mass in kg (default: the config's)")
    p.add_argument("--friction", type=float, help="object friction (default: the config's)")
    p.add_argument("--noslip-iterations", type=int, default=NOSLIP_ITERATIONS, metavar="N",
                   help=f"MuJoCo noslip sweeps per step (default {NOSLIP_ITERATIONS}: friction that sticks inside its "
                        "cone, as PhysX's and rapier's; 0: MuJoCo's soft friction, which creeps)")
    p.add_argument("--mujoco-cache", metavar="DIR",
                   help="reuse MuJoCo episodes run before with exactly the same model, plan and task parameters "
                        "(and store new ones): a sweep of rapier-only settings (contact, solver) runs MuJoCo once")
    p.add_argument("--json", metavar="PATH", help="also write the full report (with every episode) as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    config = json.loads(args.config) if args.config else None
    if config is not None and not isinstance(config, dict):
        raise SystemExit("--config: expected a JSON object of overrides")
    names = [n.strip() for n in args.objects.split(",") if n.strip()] if args.objects else None
    try:
        scenario = make_scenario(hand=args.hand, meshdata=args.meshdata, trajectories=args.trajectories,
                                 object_names=names, max_episodes=args.max_episodes, profile=args.profile,
                                 config=config, mass=args.mass, friction=args.friction,
                                 noslip_iterations=args.noslip_iterations)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        raise SystemExit(f"dexwarp crosscheck: {exc}") from exc
    cache = None
    if args.mujoco_cache:
        from .mujoco_cache import MujocoCache

        try:
            cache = MujocoCache(args.mujoco_cache)
        except OSError as exc:
            raise SystemExit(f"dexwarp crosscheck: {exc}") from exc
    report = run_crosscheck(scenario, progress=not args.no_progress, cache=cache)
    print(f"{report['source']}; hand: {report['hand']}; profile: {report['profile']}; MuJoCo noslip iterations: "
          f"{report['mujoco_noslip_iterations']}")
    if cache is not None:
        c = report["mujoco_cache"]
        print(f"MuJoCo cache {c['folder']}: {c['reused']} episodes reused, {c['run']} run")
    print(format_report(report))
    if args.json:
        from pathlib import Path

        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=2, default=float) + "\n")
        print(f"report written to {out}")
    return 0
