"""The MuJoCo model of one episode's scene, generated from what the rapier engine simulates.

The model is built here, in Python, with ``mujoco.MjSpec`` from exactly what the rapier engine simulates:
the hand comes from ``engine.describe_hand()`` (links, colliders, masses, joints, drives and which joint
ranges are enforced, as simulated, see docs/architecture.md), the object from the same convex pieces and
surface samples the engine registered, and the physical constants from the engine's effective, validated
task configuration (``engine.task_config()``). The task's rules are not restated here either: the combined
friction of a pair comes from ``engine.combine_friction``, and the joint targets, the success latch, the held
rule and the spawn position that ``mjepisode`` applies come from the engine too. So a difference between the
two engines is a difference of physics, not of inputs.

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
* Targets are the engine's (``engine.joint_targets``: wrist offset, couplings, clamps, task-spec §4), and
  so are the enforced ranges (``describe_hand()["joints"][i]["limited"]``: finger joints always, the virtual
  revolute joints only under the ``wrist_angle_limits`` quirk, the virtual prismatic joints never). Limits
  use the contact solref/solimp below (PhysX limits are hard).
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
* Joint friction: the description's dry friction per joint as MuJoCo's ``frictionloss`` (rapier's
  ``Multibody::frictions`` is modelled on it: the same bound in both engines).
* Colliders: hull points → one mesh asset per hull (MuJoCo collides with the convex hull of a mesh's
  vertices). The hand's hulls arrive already simplified by the engine, so ``maxhullvert`` stays unlimited
  and the hull is the engine's; boxes, capsules (along z in both engines) and spheres map to MuJoCo
  primitives. Object pieces arrive as simulated: ``make_scenario`` passes the engine's own hulls
  (``engine.object_hulls``, each CoACD piece hulled and simplified to ``object.hull_budget`` vertices at
  registration), so both engines collide with the same polytopes and sum the same mass properties.
  ``maxhullvert`` = that budget only bounds MuJoCo's hull of raw pieces a caller passes directly.
* Contact filtering by contype/conaffinity bits: the hand touches the object only (no hand–table, no
  hand–hand, task-spec §3.1); the object touches the hand, the table and the ground.
* Friction: MuJoCo combines two geoms' friction by the maximum, rapier with the configured combine rule
  (``engine.combine_friction``). Where the engine's combined friction equals MuJoCo's maximum for every
  (piece, other geom) pair (the rule "max"), the object pieces carry the friction directly; otherwise every
  such pair becomes an explicit contact pair with the engine's combined friction, so the coefficients match
  pair by pair. The friction goes on every piece, or on piece 0 only with the others at
  ``object.other_pieces_friction`` (quirk ``friction_first_piece_only``, task-spec §5.2).
* Contacts: elliptic cones (rapier's friction cone is isotropic), ``condim`` 3, solref time constant
  ``CONTACT_TIMECONST`` (2 ms, critically damped) and impedance ``CONTACT_IMPEDANCE`` (0.99): stiff
  enough that a squeezed 20 g object sinks < 0.1 mm, soft enough to be stable at 1/720 s. MuJoCo's
  ``refsafe`` floors the time constant at 2 steps (2.8 ms at 1/720 s); it is left on, for stability.
  No contact margin (since MuJoCo 3.9 ``margin`` inflates the geoms: bodies rest apart at it, whatever the
  ``gap``): the held rule's "touching the hand" (within the task's ``touch_distance``) is measured with
  ``mj_geomDistance``.
* Contact detection distance (quirk ``contact_offset_per_shape``): PhysX makes contacts within the sum of the
  two shapes' ``contact_offset`` (``contact.prediction_distance`` each, 2 × 2 mm), and so does the rapier engine
  (twice its per-pair prediction distance). Here every geom the object meets (its pieces, the hand's colliders,
  the table, the ground) gets ``gap`` = ``prediction_distance`` and ``margin`` 0, and an explicit pair the sum:
  MuJoCo sums a pair's geom values (since 3.5), detects contacts within margin + gap and makes force only
  below margin, so contacts form within 4 mm but nothing pushes before the geoms touch
  (``detection_margin_gap`` gives older MuJoCo's equivalent). For MuJoCo this is detection only: a contact in
  the gap is inactive (``efc_address`` −1) and exerts nothing (rapier's prediction distance instead makes
  speculative contacts that act). It is not bitwise neutral: MuJoCo's multi-contact picks a face contact's
  points among those within the detection distance, so where more points penetrate than it keeps it may
  keep others, as deep; marginal grasps then go either way, as under any small perturbation. The held
  rule's touching test and ``hand_object_contact`` count such contacts by their distance, not their presence.
* Object asset damping (quirk ``object_asset_damping``: angular damping ``object.angular_damping`` and the spin
  cap ``object.max_angular_velocity``) is not in the model: ``mjepisode``'s physics step applies it to the
  object's velocity after each physics step, as the rapier scene does (its docstring says why).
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
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _native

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
ARENA_BYTES = 64 * 1024 * 1024  # MuJoCo's arena (contacts, constraints): the former <size memory="64M"/>
TORSION_FRICTION, ROLLING_FRICTION = 0.005, 0.0001  # MuJoCo's defaults (condim 3 uses neither)

# contype / conaffinity bits: a pair collides when (contype_a & conaffinity_b) | (contype_b & conaffinity_a).
_BIT_OBJECT = 1
_BIT_HAND = 2
_HAND_BITS = (_BIT_HAND, 0)  # the hand touches nothing but the object (task-spec §3.1)
_OBJECT_BITS = (_BIT_OBJECT, _BIT_OBJECT | _BIT_HAND)
_STATIC_BITS = (0, _BIT_OBJECT)  # table and ground: only the object
_RGBA_HAND = (0.75, 0.75, 0.8, 1.0)
_RGBA_OBJECT = (0.95, 0.55, 0.2, 1.0)
_RGBA_GROUND = (0.35, 0.4, 0.45, 1.0)
_RGBA_TABLE = (0.55, 0.45, 0.35, 1.0)

# The friction combine rule of a pair of colliders: ``engine.combine_friction`` (contact.friction_combine).
FrictionCombine = Callable[[float, float], float]


def import_mujoco():
    """The ``mujoco`` module, imported on first use (``import dexwarp_rs.fidelity.mjmodel`` does not import it)."""
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - mujoco is a declared dependency
        raise ImportError("the MuJoCo cross-check needs the 'mujoco' package (pip install mujoco)") from exc
    return mujoco


# --------------------------------------------------------------------------------------------------------
# Physical constants: read from the engine's effective task configuration, never restated
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TaskParams:
    """The physical constants the MuJoCo scene and the protocol loop need, read from the engine's effective
    task configuration (``engine.task_config()``, already validated by the engine; sections as in
    crates/warp-core/src/task.rs). The task's rules (targets, success, held, spawn, friction combine) are
    not here: ``mjepisode`` asks the engine."""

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
    object_hull_budget: int
    friction_first_piece_only: bool
    keep_density_inertia: bool
    drive_effort_limits: bool
    touch_distance: float  # how close a hand collider counts as touching (measured in MuJoCo for ``held``)
    # Isaac Gym's object asset damping (quirk ``object_asset_damping``), applied by ``mjepisode``; without the
    # quirk no damping (0) and no cap (inf)
    object_angular_damping: float  # 1/s, ``object.angular_damping``
    object_max_angular_velocity: float  # rad/s, ``object.max_angular_velocity``
    # each shape's contact detection distance (quirk ``contact_offset_per_shape``: ``contact.prediction_distance``,
    # a pair's is twice it); without the quirk 0 (no margin or gap in the model)
    contact_offset: float

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> TaskParams:
        """Reads ``config``, the dict of ``engine.task_config()``. Its values are the engine's, validated when
        the engine was made, so they are read as they are; a dict that is not such a config raises."""
        if not isinstance(config, Mapping):
            raise TypeError(f"task_config: expected the dict of engine.task_config(), got {type(config).__name__}")

        def get(section: str, key: str) -> Any:
            sec = config.get(section)
            if not isinstance(sec, Mapping) or key not in sec:
                raise KeyError(f"task_config: no '{section}.{key}' (expected the dict of engine.task_config())")
            return sec[key]

        return cls(
            physics_dt=float(get("timing", "physics_dt")),
            steps_per_control=int(get("timing", "steps_per_control")),
            steps_before_object=int(get("timing", "steps_before_object")),
            warmup_steps=int(get("timing", "warmup_steps")),
            gravity=float(get("scene", "gravity")),
            table_size=_vec3(get("scene", "table_size")),
            table_friction=float(get("scene", "table_friction")),
            ground_friction=float(get("scene", "ground_friction")),
            hand_friction=float(get("hand", "friction")),
            other_pieces_friction=float(get("object", "other_pieces_friction")),
            object_density=float(get("object", "density")),
            object_hull_budget=int(get("object", "hull_budget")),
            friction_first_piece_only=bool(get("quirks", "friction_first_piece_only")),
            keep_density_inertia=bool(get("quirks", "keep_density_inertia")),
            drive_effort_limits=bool(get("quirks", "drive_effort_limits")),
            touch_distance=float(get("criteria", "touch_distance")),
            object_angular_damping=(
                float(get("object", "angular_damping")) if get("quirks", "object_asset_damping") else 0.0
            ),
            object_max_angular_velocity=(
                float(get("object", "max_angular_velocity")) if get("quirks", "object_asset_damping") else math.inf
            ),
            contact_offset=(
                float(get("contact", "prediction_distance")) if get("quirks", "contact_offset_per_shape") else 0.0
            ),
        )

    @property
    def table_top(self) -> float:
        return self.table_size[2]


def _vec3(value: Any) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in value)
    return (x, y, z)


def detection_margin_gap(contact_offset: float, version: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """((margin, gap) of a geom, (margin, gap) of an explicit pair) that make MuJoCo ``version`` detect contacts
    within 2 × ``contact_offset`` per pair and push only once the geoms touch (module docstring). The semantics
    changed twice (MuJoCo changelog): since 3.9 ``margin`` inflates the geom and ``gap`` only extends detection
    beyond it, before ``margin`` was the detection distance and force began below ``margin − gap``; since 3.5 a
    pair sums its geoms' values, before it took the larger."""
    major_minor = tuple(int(v) for v in re.findall(r"\d+", version)[:2])
    pair = 2.0 * contact_offset
    if major_minor >= (3, 9):
        return (0.0, contact_offset), (0.0, pair)
    geom = contact_offset if major_minor >= (3, 5) else pair
    return (geom, geom), (pair, pair)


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
    limited: bool  # whether the engine enforces [lower, upper] (describe_hand's "limited")
    stiffness: float
    damping: float
    max_force: float
    armature: float
    friction: float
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
        wrist = [j for j in self.joints if j.action is not None and j.action < _native.NUM_WRIST_COMMANDS]
        if not wrist:
            raise ValueError(f"hand_desc: no joint is driven by a wrist command (0..{_native.NUM_WRIST_COMMANDS - 1})")
        return self.links[max(wrist, key=lambda j: j.action or 0).child]

    @classmethod
    def parse(cls, desc: dict[str, Any]) -> HandSpec:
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
            for key in (
                "name",
                "kind",
                "parent",
                "child",
                "pos",
                "quat_xyzw",
                "axis",
                "lower",
                "upper",
                "limited",
                "stiffness",
                "damping",
                "max_force",
                "armature",
                "friction",
                "command",
            ):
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
            action: int | None
            coupled: int | None
            if "action" in cmd:
                action, coupled, ratio = int(cmd["action"]), None, 1.0
                if not 0 <= action < _native.NUM_COMMANDS:
                    raise ValueError(
                        f"{where}.command.action: {action} is not a {_native.NUM_COMMANDS}-D command index"
                    )
            elif "coupled" in cmd:
                action, coupled, ratio = None, int(cmd["coupled"]), float(cmd["ratio"])
                if not 0 <= coupled < len(desc["joints"]):
                    raise ValueError(f"{where}.command.coupled: {coupled} is not a joint index")
            else:
                raise ValueError(
                    f"{where}.command: expected {{'action': i}} or {{'coupled': j, 'ratio': r}}, got {cmd!r}"
                )
            lower, upper = float(j["lower"]), float(j["upper"])
            if not lower <= upper:
                raise ValueError(f"{where}: lower {lower} > upper {upper}")
            if not isinstance(j["limited"], bool):
                raise ValueError(f"{where}.limited: expected true/false, got {j['limited']!r}")
            for key in ("stiffness", "damping", "max_force", "armature", "friction"):
                v = float(j[key])
                if not (v >= 0 and math.isfinite(v)):
                    raise ValueError(f"{where}.{key}: expected a finite value >= 0, got {j[key]!r}")
            joints.append(
                HandJoint(
                    name=str(j["name"]),
                    kind=j["kind"],
                    parent=parent,
                    child=child,
                    pos=finite_array(f"{where}.pos", j["pos"], (3,)),
                    quat_wxyz=_quat_wxyz(f"{where}.quat_xyzw", j["quat_xyzw"]),
                    axis=axis / np.linalg.norm(axis),
                    lower=lower,
                    upper=upper,
                    limited=j["limited"],
                    stiffness=float(j["stiffness"]),
                    damping=float(j["damping"]),
                    max_force=float(j["max_force"]),
                    armature=float(j["armature"]),
                    friction=float(j["friction"]),
                    action=action,
                    coupled_to=coupled,
                    ratio=ratio,
                )
            )
        children = [j.child for j in joints]
        if sorted(children) != list(range(1, len(links))):
            raise ValueError("hand_desc: every link but link 0 must be the child of exactly one joint")
        for jt in joints:
            if jt.coupled_to is not None and joints[jt.coupled_to].action is None:
                raise ValueError(f"hand_desc: joint {jt.name!r} is coupled to a joint that is itself coupled")
        return cls(
            source=str(desc.get("source", "")),
            root_pos=finite_array("hand_desc.root_pos", desc["root_pos"], (3,)),
            wrist_offset=finite_array("hand_desc.wrist_offset", desc["wrist_offset"], (3,)),
            link_linear_damping=float(desc["link_linear_damping"]),
            link_angular_damping=float(desc["link_angular_damping"]),
            links=links,
            joints=joints,
        )


# --------------------------------------------------------------------------------------------------------
# Object mass properties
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


def object_mass_properties(
    pieces: Sequence[np.ndarray], scale: float, density: float, mass: float, keep_density_inertia: bool
) -> tuple[float, np.ndarray, np.ndarray]:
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
# The model, built with mujoco.MjSpec
# --------------------------------------------------------------------------------------------------------


def _add_collider(spec, body, name: str, collider: dict[str, Any], where: str, **attrs: Any):
    """One collider of the description as a geom of ``body`` (a hull becomes a mesh asset of its own)."""
    mujoco = import_mujoco()
    pos = finite_array(f"{where}.pos", collider.get("pos", [0, 0, 0]), (3,))
    quat = _quat_wxyz(f"{where}.quat_xyzw", collider.get("quat_xyzw", [0, 0, 0, 1]))
    kind = collider.get("type")
    size = np.zeros(3)
    if kind == "hull":
        pts = np.asarray(collider.get("points"), dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4 or not np.all(np.isfinite(pts)):
            raise ValueError(f"{where}.points: expected (V >= 4, 3) finite points, got shape {pts.shape}")
        _add_mesh(spec, name, pts)
        gtype = mujoco.mjtGeom.mjGEOM_MESH
    elif kind == "box":
        size = finite_array(f"{where}.half_extents", collider.get("half_extents"), (3,))
        gtype = mujoco.mjtGeom.mjGEOM_BOX
    elif kind == "capsule":
        size[:2] = float(collider["radius"]), float(collider["half_height"])
        gtype = mujoco.mjtGeom.mjGEOM_CAPSULE
    elif kind == "sphere":
        size[0] = float(collider["radius"])
        gtype = mujoco.mjtGeom.mjGEOM_SPHERE
    else:
        raise ValueError(f"{where}.type: expected hull/box/capsule/sphere, got {kind!r}")
    geom = body.add_geom(name=name, type=gtype, pos=pos, quat=quat, size=size, **attrs)
    if kind == "hull":
        geom.meshname = name
    return geom


def _add_mesh(spec, name: str, points: np.ndarray, maxhullvert: int = -1) -> None:
    """A mesh asset whose convex hull MuJoCo collides with. Its inertia only places the mesh frame (every
    moving body carries explicit inertials), and the shell rule never rejects a thin hull as the volume rule can."""
    mujoco = import_mujoco()
    mesh = spec.add_mesh(name=name, inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL, maxhullvert=maxhullvert)
    mesh.uservert = np.ascontiguousarray(points, dtype=float).ravel()


def _friction3(mu: float) -> list[float]:
    return [mu, TORSION_FRICTION, ROLLING_FRICTION]


def _full_inertia(inertia: np.ndarray) -> list[float]:
    return [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]


def build_spec(
    hand_desc: dict[str, Any],
    task_config: Mapping[str, Any],
    object_pieces: Sequence[np.ndarray],
    scale: float,
    rotation: np.ndarray,
    mass: float,
    friction: float,
    *,
    combine_friction: FrictionCombine,
    friction_first_piece_only: bool | None = None,
    keep_density_inertia: bool | None = None,
    noslip_iterations: int = NOSLIP_ITERATIONS,
):
    """The ``mujoco.MjSpec`` of one episode's scene (``build_model`` compiles it). See the module docstring
    for every modelling choice; the arguments are ``build_model``'s."""
    mujoco = import_mujoco()
    hand = HandSpec.parse(hand_desc)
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

    spec = mujoco.MjSpec()
    spec.modelname = "dexwarp-crosscheck"
    spec.compiler.degree = False
    spec.compiler.autolimits = False
    spec.memory = ARENA_BYTES
    opt = spec.option
    opt.timestep = tp.physics_dt / MJ_SUBSTEPS
    opt.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.noslip_iterations = noslip_iterations
    opt.gravity = [0.0, 0.0, -tp.gravity]
    spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    solref = [CONTACT_TIMECONST, CONTACT_DAMPRATIO]
    solimp = [CONTACT_IMPEDANCE, CONTACT_IMPEDANCE, CONTACT_IMP_WIDTH]
    default = spec.default
    default.geom.condim = 3
    default.geom.solref = solref
    default.geom.solimp = np.r_[solimp, default.geom.solimp[3:]]
    default.joint.solref_limit = solref
    default.joint.solimp_limit = np.r_[solimp, default.joint.solimp_limit[3:]]
    # contact detection distance (quirk contact_offset_per_shape): on every geom the object meets and on pairs
    detect: dict[str, float] = {}
    pair_detect: dict[str, float] = {}
    if tp.contact_offset > 0:
        (g_margin, g_gap), (p_margin, p_gap) = detection_margin_gap(tp.contact_offset, mujoco.__version__)
        detect, pair_detect = dict(margin=g_margin, gap=g_gap), dict(margin=p_margin, gap=p_gap)

    world = spec.worldbody
    world.add_light(pos=[0.0, -1.0, 2.0], dir=[0.0, 0.5, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    world.add_geom(
        name="ground",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 1.0],
        contype=_STATIC_BITS[0],
        conaffinity=_STATIC_BITS[1],
        friction=_friction3(tp.ground_friction),
        rgba=_RGBA_GROUND,
        **detect,
    )
    table_half = np.asarray(tp.table_size) / 2
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0.0, 0.0, table_half[2]],
        size=table_half,
        contype=_STATIC_BITS[0],
        conaffinity=_STATIC_BITS[1],
        friction=_friction3(tp.table_friction),
        rgba=_RGBA_TABLE,
        **detect,
    )

    # hand bodies, depth first in the description's joint order
    children: dict[int, list[int]] = {}
    joint_of_child = {}
    for k, j in enumerate(hand.joints):
        children.setdefault(j.parent, []).append(j.child)
        joint_of_child[j.child] = k
    hand_geoms: list[str] = []
    hand_attrs = dict(
        contype=_HAND_BITS[0],
        conaffinity=_HAND_BITS[1],
        friction=_friction3(tp.hand_friction),
        rgba=_RGBA_HAND,
        **detect,
    )

    def add_link(parent_body, link_idx: int) -> None:
        link = hand.links[link_idx]
        name = f"hand/{link['name']}"
        if link_idx == 0:
            body = parent_body.add_body(name=name, pos=hand.root_pos, gravcomp=1.0)
        else:
            j = hand.joints[joint_of_child[link_idx]]
            body = parent_body.add_body(name=name, pos=j.pos, quat=j.quat_wxyz, gravcomp=1.0)
            body.add_joint(
                name=f"hand/{j.name}",
                type=mujoco.mjtJoint.mjJNT_SLIDE if j.kind == "prismatic" else mujoco.mjtJoint.mjJNT_HINGE,
                axis=j.axis,
                armature=j.armature,
                frictionloss=j.friction,
                limited=mujoco.mjtLimited.mjLIMITED_TRUE if j.limited else mujoco.mjtLimited.mjLIMITED_FALSE,
                range=[j.lower, j.upper] if j.limited else [0.0, 0.0],
            )
            m = float(link["mass"])
            inertia = np.asarray(link["inertia"], dtype=float)
            if m < MIN_LINK_MASS:
                m = MIN_LINK_MASS
                inertia = inertia + np.diag(np.maximum(MIN_LINK_INERTIA - np.diag(inertia), 0.0))
            body.explicitinertial = True
            body.mass = m
            body.ipos = np.asarray(link["com"], dtype=float)
            body.fullinertia = _full_inertia(inertia)
        for c_idx, collider in enumerate(link["colliders"]):
            gname = f"hand/{link['name']}/{c_idx}"
            hand_geoms.append(gname)
            _add_collider(spec, body, gname, collider, f"hand_desc.links[{link_idx}].colliders[{c_idx}]", **hand_attrs)
        for child in children.get(link_idx, []):
            add_link(body, child)

    add_link(world, 0)

    # the object: pieces at the episode's friction, pairs where the engine's rule is not MuJoCo's maximum
    piece_friction = [
        friction if (k == 0 or not first_only) else tp.other_pieces_friction for k in range(len(object_pieces))
    ]
    others = [(g, tp.hand_friction) for g in hand_geoms] + [
        ("table", tp.table_friction),
        ("ground", tp.ground_friction),
    ]
    combined = [[float(combine_friction(mu, mu_other)) for _, mu_other in others] for mu in piece_friction]
    use_pairs = any(
        c != max(mu, mu_other) for mu, row in zip(piece_friction, combined) for c, (_, mu_other) in zip(row, others)
    )
    obj_mass, com, inertia = object_mass_properties(object_pieces, scale, tp.object_density, mass, keep_inertia)
    obj = world.add_body(name="object", pos=list(PARK_POS), quat=quat_obj)
    obj.add_freejoint(name="object")
    obj.explicitinertial = True
    obj.mass = obj_mass
    obj.ipos = com
    obj.fullinertia = _full_inertia(inertia)
    obj_bits = (0, 0) if use_pairs else _OBJECT_BITS  # with explicit pairs the pieces take part in those only
    for k, piece in enumerate(object_pieces):
        _add_mesh(spec, f"object/{k}", np.asarray(piece, dtype=float) * scale, maxhullvert=tp.object_hull_budget)
        obj.add_geom(
            name=f"object/{k}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=f"object/{k}",
            contype=obj_bits[0],
            conaffinity=obj_bits[1],
            friction=_friction3(piece_friction[k]),
            rgba=_RGBA_OBJECT,
            **detect,
        )
    if use_pairs:
        for k, row in enumerate(combined):
            for (g, _), mu_c in zip(others, row):
                pair = spec.add_pair(
                    geomname1=f"object/{k}",
                    geomname2=g,
                    condim=3,
                    friction=[mu_c, mu_c, TORSION_FRICTION, ROLLING_FRICTION, ROLLING_FRICTION],
                    solref=solref,
                    **pair_detect,
                )
                pair.solimp = np.r_[solimp, pair.solimp[3:]]

    for j in hand.joints:
        act = spec.add_actuator(
            name=f"hand/{j.name}",
            target=f"hand/{j.name}",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )
        act.gainprm = np.r_[j.stiffness, np.zeros(len(act.gainprm) - 1)]
        act.biasprm = np.r_[0.0, -j.stiffness, -j.damping, np.zeros(len(act.biasprm) - 3)]
    return spec


def build_model(
    hand_desc: dict[str, Any],
    task_config: Mapping[str, Any],
    object_pieces: Sequence[np.ndarray],
    scale: float,
    rotation: np.ndarray,
    mass: float,
    friction: float,
    *,
    combine_friction: FrictionCombine,
    friction_first_piece_only: bool | None = None,
    keep_density_inertia: bool | None = None,
    noslip_iterations: int = NOSLIP_ITERATIONS,
):
    """The MuJoCo model (``mujoco.MjModel``) of one episode's scene, generated from the rapier engine's own
    description.

    ``hand_desc`` is ``engine.describe_hand()``; ``task_config`` the engine's effective task configuration
    (``engine.task_config()``, so the profile's quirks come with it); ``combine_friction`` the engine's
    friction rule (``engine.combine_friction``); ``object_pieces`` the object's convex pieces in the
    normalised mesh frame (as the engine simulates them, ``engine.object_hulls``),
    ``scale``/``rotation``/``mass``/``friction`` the episode's. ``friction_first_piece_only`` and
    ``keep_density_inertia`` override the config's quirks; ``noslip_iterations`` 0 is MuJoCo's soft
    (creeping) friction.
    """
    spec = build_spec(
        hand_desc,
        task_config,
        object_pieces,
        scale,
        rotation,
        mass,
        friction,
        combine_friction=combine_friction,
        friction_first_piece_only=friction_first_piece_only,
        keep_density_inertia=keep_density_inertia,
        noslip_iterations=noslip_iterations,
    )
    try:
        return spec.compile()
    except ValueError as exc:
        raise ValueError(f"MuJoCo rejected the generated scene: {exc}") from exc
