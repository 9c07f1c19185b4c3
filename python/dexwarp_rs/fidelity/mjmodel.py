"""The MuJoCo model of one episode's scene, generated from what the rapier engine simulates.

The model is generated here, in Python, from exactly what the rapier engine simulates: the hand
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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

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


def import_mujoco():
    """The ``mujoco`` module, imported on first use (``import dexwarp_rs.fidelity.mjmodel`` does not import it)."""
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


def finite_array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values")
    return arr


def _quat_wxyz(name: str, xyzw: Any) -> np.ndarray:
    q = finite_array(name, xyzw, (4,))
    n = np.linalg.norm(q)
    if not 0.5 < n < 1.5:
        raise ValueError(f"{name}: not a unit quaternion (norm {n:.3g})")
    q = q / n
    return np.array([q[3], q[0], q[1], q[2]])


def check_noslip_iterations(value: Any) -> None:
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
            finite_array(f"{where}.com", link["com"], (3,))
            finite_array(f"{where}.inertia", link["inertia"], (3, 3))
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
            axis = finite_array(f"{where}.axis", j["axis"], (3,))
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
                pos=finite_array(f"{where}.pos", j["pos"], (3,)), quat_wxyz=_quat_wxyz(f"{where}.quat_xyzw", j["quat_xyzw"]),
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
            root_pos=finite_array("hand_desc.root_pos", desc["root_pos"], (3,)),
            wrist_offset=finite_array("hand_desc.wrist_offset", desc["wrist_offset"], (3,)),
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


def rotation_wxyz(rotation: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    rot = finite_array("rotation", rotation, (3, 3))
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-5) or np.linalg.det(rot) < 0:
        raise ValueError("rotation: not a proper rotation matrix")
    q = Rotation.from_matrix(rot).as_quat()
    return np.array([q[3], q[0], q[1], q[2]])


# --------------------------------------------------------------------------------------------------------
# MJCF generation
# --------------------------------------------------------------------------------------------------------


def _geom_xml(name: str, collider: dict[str, Any], where: str, assets: list[str], attrs: str) -> str:
    pos = finite_array(f"{where}.pos", collider.get("pos", [0, 0, 0]), (3,))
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
        he = finite_array(f"{where}.half_extents", collider.get("half_extents"), (3,))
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
    check_noslip_iterations(noslip_iterations)
    first_only = tp.friction_first_piece_only if friction_first_piece_only is None else friction_first_piece_only
    keep_inertia = tp.keep_density_inertia if keep_density_inertia is None else keep_density_inertia
    quat_obj = rotation_wxyz(rotation)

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
    mujoco = import_mujoco()
    xml = build_mjcf(hand_desc, task_config, object_pieces, scale, rotation, mass, friction,
                     friction_first_piece_only=friction_first_piece_only, keep_density_inertia=keep_density_inertia,
                     noslip_iterations=noslip_iterations)
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise ValueError(f"MuJoCo rejected the generated scene: {exc}") from exc
