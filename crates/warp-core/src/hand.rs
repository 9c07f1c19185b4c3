//! The LinkerHand O6 as the engine simulates it: links (inertials, collision shapes), joints in Isaac Gym
//! DOF order with their PD drives and command mapping, read from a URDF (the official
//! `linkerhand_o6_right6d.urdf` or the project's built-in `assets/hand/o6_builtin.urdf`).
//!
//! We parse the URDF ourselves (roxmltree) rather than through `rapier3d-urdf`, because that loader ignores
//! `<mimic>` and effort limits and reorders nothing (rapier-notes.md §4); here every number that reaches
//! the simulator is explicit.
//!
//! Conventions:
//! - URDF `rpy` is extrinsic fixed-axis roll-pitch-yaw: R = Rz(yaw)·Ry(pitch)·Rx(roll) ([`rpy_to_rotation`]).
//! - Links are in tree order: link 0 is the fixed root `right_hand_base`, and joint `i` has child link `i + 1`.
//! - Joints are in Isaac DOF order (task-spec §3.2): the 6 virtual wrist joints, then the finger branches
//!   depth first, branches visited in alphabetical order of their joint names (index, middle, pinky, ring,
//!   thumb).
//! - Mesh colliders become convex hulls simplified to `HandOptions::hull_budget` vertices, expressed in the
//!   link frame (the `<collision><origin>` is baked into the points, and the collider pose is the identity).
//! - URDF `<cylinder>` becomes a convex hull: a prism of [`CYLINDER_SIDES`] sides whose vertices lie on the
//!   cylinder (it is inscribed, so it is at most r·(1 − cos(π/16)) ≈ 1.9 % of r thinner). A capsule would
//!   add two hemispherical caps beyond the cylinder's ends, i.e. change the length.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::mesh::{self, ConvexHull};

/// Joints of the hand: 6 virtual wrist joints + 6 driven finger joints + 5 coupled finger joints.
pub const NUM_JOINTS: usize = 17;
/// Width of the command vector (docs/architecture.md: `[x, y, z, roll, pitch, yaw, thumb_cmc_yaw,
/// thumb_cmc_pitch, index_mcp, middle_mcp, ring_mcp, pinky_mcp]`).
pub const NUM_COMMANDS: usize = 12;
/// The first six command slots drive the virtual wrist joints.
pub const NUM_WRIST_COMMANDS: usize = 6;
/// Number of `<mimic>` joints (the four dips and the thumb ip).
pub const NUM_COUPLED: usize = 5;

/// The joint each command slot drives (task-spec §4).
pub const COMMAND_JOINTS: [&str; NUM_COMMANDS] = [
    "virtual_joint_x",
    "virtual_joint_y",
    "virtual_joint_z",
    "virtual_joint_roll",
    "virtual_joint_pitch",
    "virtual_joint_yaw",
    "rh_thumb_cmc_yaw",
    "rh_thumb_cmc_pitch",
    "rh_index_mcp_pitch",
    "rh_middle_mcp_pitch",
    "rh_ring_mcp_pitch",
    "rh_pinky_mcp_pitch",
];

/// Isaac Gym's DOF order for the O6 (task-spec §3.2, decoded from the recorded observations).
pub const ISAAC_DOF_ORDER: [&str; NUM_JOINTS] = [
    "virtual_joint_x",
    "virtual_joint_y",
    "virtual_joint_z",
    "virtual_joint_roll",
    "virtual_joint_pitch",
    "virtual_joint_yaw",
    "rh_index_mcp_pitch",
    "rh_index_dip",
    "rh_middle_mcp_pitch",
    "rh_middle_dip",
    "rh_pinky_mcp_pitch",
    "rh_pinky_dip",
    "rh_ring_mcp_pitch",
    "rh_ring_dip",
    "rh_thumb_cmc_yaw",
    "rh_thumb_cmc_pitch",
    "rh_thumb_ip",
];

/// The fixed root link of the URDF (the actor root, placed at the task's hand root position).
pub const ROOT_LINK: &str = "right_hand_base";
/// The hand base link (palm); its mesh `hand_base_link.STL` is not public (o6-hand.md).
pub const PALM_LINK: &str = "rh_hand_base_link";

/// Sides of the prism that stands in for a URDF `<cylinder>` (fewer if the hull budget is smaller).
pub const CYLINDER_SIDES: usize = 16;

// Drive gains of the challenge task (task-spec §3.3, `_load_o6_hand_asset`).
/// `wrist_stiffness` (N/m, N·m/rad) of the 6 virtual joints.
const WRIST_STIFFNESS: f64 = 40_000.0;
/// `wrist_damping` (N·s/m, N·m·s/rad).
const WRIST_DAMPING: f64 = 80.0;
/// `wrist_effort` (N, N·m).
const WRIST_MAX_FORCE: f64 = 1_000.0;
/// `finger_stiffness` (N·m/rad) of all 11 finger joints, driven and coupled.
const FINGER_STIFFNESS: f64 = 10_000.0;
/// `finger_damping` (N·m·s/rad).
const FINGER_DAMPING: f64 = 20.0;
/// `finger_effort` (N·m).
const FINGER_MAX_FORCE: f64 = 500.0;

/// Mass given to the URDF's massless links (the fixed root and the 5 virtual wrist links). MuJoCo rejects
/// massless moving bodies (task-spec §3.2 suggests 1e−3 kg); the 5 moving ones add 5 g to a 114 g hand,
/// driven by 4e4 N/m wrist drives.
const MASSLESS_LINK_MASS: f64 = 1e-3;

// The official base-link inertial (linkerhand_o6_right6d.urdf, link rh_hand_base_link), the only data the
// palm approximation is built from.
/// Base-link mass (kg).
const PALM_MASS: f64 = 0.06740077960995;
/// Base-link centre of mass (m, link frame).
const PALM_COM: [f64; 3] = [-0.00160320773490556, 0.000358462699237561, 0.0538002704027215];
/// Diagonal of the base-link inertia about its COM (kg·m²); the products (≤ 8e−7) are ignored.
const PALM_INERTIA_DIAG: [f64; 3] = [5.22359941041901e-05, 3.33473043513648e-05, 2.28342677422006e-05];

// ------------------------------------------------------------------------------------------------
// The model
// ------------------------------------------------------------------------------------------------

/// Joint type. Only the two the O6 uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Translation along `axis` by q metres.
    Prismatic,
    /// Rotation about `axis` by q radians.
    Revolute,
}

/// PD position drive of one joint: τ = stiffness·(q* − q) − damping·q̇, clipped to ±max_force
/// (task-spec §3.3), plus the joint's armature (rotor inertia added to the DOF) and dry joint friction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Drive {
    /// N/m (prismatic) or N·m/rad (revolute).
    pub stiffness: f64,
    /// N·s/m or N·m·s/rad.
    pub damping: f64,
    /// Effort limit, N or N·m.
    pub max_force: f64,
    /// Armature, kg (prismatic) or kg·m² (revolute). Isaac uses 0; MuJoCo needs some for stiff drives on
    /// light links (rapier-notes R8).
    pub armature: f64,
    /// Dry joint friction, N or N·m: the largest force friction exerts against the joint's motion (MuJoCo's
    /// `frictionloss`, rapier's `Multibody::frictions`). The challenge's asset sets none; PhysX gives each
    /// articulation joint a friction ∝ the force it transmits unless Isaac resets it (isaac-physx.md §3, H6),
    /// which a constant bound approximates.
    #[serde(default)]
    pub friction: f64,
}

impl Drive {
    /// The challenge's wrist drive (task-spec §3.3), no armature.
    pub const CHALLENGE_WRIST: Drive = Drive {
        stiffness: WRIST_STIFFNESS,
        damping: WRIST_DAMPING,
        max_force: WRIST_MAX_FORCE,
        armature: 0.0,
        friction: 0.0,
    };
    /// The challenge's finger drive (task-spec §3.3), no armature.
    pub const CHALLENGE_FINGER: Drive = Drive {
        stiffness: FINGER_STIFFNESS,
        damping: FINGER_DAMPING,
        max_force: FINGER_MAX_FORCE,
        armature: 0.0,
        friction: 0.0,
    };

    fn validate(&self, name: &str) -> Result<()> {
        for (field, v) in [
            ("stiffness", self.stiffness),
            ("damping", self.damping),
            ("max_force", self.max_force),
            ("armature", self.armature),
            ("friction", self.friction),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::arg(
                    format!("{name}.{field}"),
                    format!("must be finite and >= 0, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// What sets a joint's PD target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointCommand {
    /// Driven by `command[i]` of the 12-D command.
    Action(usize),
    /// Target = `ratio` × the target of joint `joint` (an index into `HandModel::joints`, always an
    /// `Action` joint). From the URDF `<mimic>`; enforced only through targets, as in the challenge
    /// (task-spec §3.3).
    Coupled { joint: usize, ratio: f64 },
}

/// One joint between two links.
#[derive(Clone, Debug)]
pub struct Joint {
    /// URDF joint name.
    pub name: String,
    /// Prismatic or revolute.
    pub kind: JointKind,
    /// Index of the parent link in `HandModel::links`.
    pub parent: usize,
    /// Index of the child link in `HandModel::links`.
    pub child: usize,
    /// The joint frame in the parent link frame (URDF `<origin>`); at q = 0 it is the child link frame.
    pub origin: Isometry3<f64>,
    /// Motion axis in the joint frame (unit).
    pub axis: Unit<Vector3<f64>>,
    /// Lower position limit (URDF `<limit lower>`), m or rad.
    pub lower: f64,
    /// Upper position limit (URDF `<limit upper>`), m or rad.
    pub upper: f64,
    /// PD drive (task-spec §3.3).
    pub drive: Drive,
    /// Which command sets the target.
    pub command: JointCommand,
}

/// A collision shape attached to a link.
#[derive(Clone, Debug)]
pub struct Collider {
    /// Shape pose in the link frame.
    pub pose: Isometry3<f64>,
    /// The shape, in the collider frame.
    pub shape: ColliderShape,
}

/// Collision shape primitives.
#[derive(Clone, Debug, PartialEq)]
pub enum ColliderShape {
    /// Convex hull of these points (already simplified to the vertex budget).
    ConvexHull { points: Vec<Point3<f64>> },
    /// Box with these half extents.
    Cuboid { half_extents: Vector3<f64> },
    /// Capsule along z: segment of half length `half_height` swept by a sphere of `radius`.
    Capsule { half_height: f64, radius: f64 },
    /// Sphere.
    Sphere { radius: f64 },
}

/// One rigid link.
#[derive(Clone, Debug)]
pub struct Link {
    /// URDF link name.
    pub name: String,
    /// kg (massless URDF links get `HandOptions::massless_link_mass`).
    pub mass: f64,
    /// Centre of mass in the link frame.
    pub com: Vector3<f64>,
    /// Inertia about the COM, in link-frame axes (the URDF `<inertial><origin rpy>` rotation applied).
    pub inertia: Matrix3<f64>,
    /// Collision shapes.
    pub colliders: Vec<Collider>,
}

/// The hand: links in tree order, joints in Isaac DOF order.
#[derive(Clone, Debug)]
pub struct HandModel {
    /// Link 0 is the fixed root; joint `i` has child link `i + 1`.
    pub links: Vec<Link>,
    /// 17 joints in Isaac DOF order.
    pub joints: Vec<Joint>,
    /// The URDF path it was read from.
    pub source: String,
    /// True when the palm mesh was missing and [`palm_approximation`] stands in for it.
    pub palm_approximated: bool,
}

/// Options for building a [`HandModel`]. Defaults are the challenge's (task-spec §3.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HandOptions {
    /// Drive of the 6 virtual wrist joints.
    pub wrist_drive: Drive,
    /// Drive of the 11 finger joints (driven and coupled alike).
    pub finger_drive: Drive,
    /// Vertex budget of each mesh collider's simplified hull (≥ 4; 255 = PhysX's cap).
    pub hull_budget: usize,
    /// Mass (kg) given to links whose URDF mass is 0 (the root and the virtual wrist links).
    pub massless_link_mass: f64,
}

impl Default for HandOptions {
    fn default() -> Self {
        HandOptions {
            wrist_drive: Drive::CHALLENGE_WRIST,
            finger_drive: Drive::CHALLENGE_FINGER,
            hull_budget: mesh::DEFAULT_HULL_BUDGET,
            massless_link_mass: MASSLESS_LINK_MASS,
        }
    }
}

impl HandOptions {
    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        self.wrist_drive.validate("wrist_drive")?;
        self.finger_drive.validate("finger_drive")?;
        if self.hull_budget < mesh::MIN_HULL_BUDGET {
            return Err(Error::arg(
                "hull_budget",
                format!("must be at least {}, got {}", mesh::MIN_HULL_BUDGET, self.hull_budget),
            ));
        }
        if !(self.massless_link_mass.is_finite() && self.massless_link_mass > 0.0) {
            return Err(Error::arg(
                "massless_link_mass",
                format!("must be finite and > 0, got {}", self.massless_link_mass),
            ));
        }
        Ok(())
    }
}

/// URDF `rpy` (extrinsic fixed-axis roll about x, then pitch about y, then yaw about z):
/// R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn rpy_to_rotation(rpy: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rpy.z)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), rpy.y)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rpy.x)
}

/// Half extents of the uniform box with this mass and these principal moments:
/// I_x = m(b² + c²)/12 etc., so a² = 6(I_y + I_z − I_x)/m.
pub fn inertia_equivalent_box(mass: f64, principal_inertia: &Vector3<f64>) -> Result<Vector3<f64>> {
    if !(mass.is_finite() && mass > 0.0) {
        return Err(Error::arg("mass", format!("must be finite and > 0, got {mass}")));
    }
    let i = principal_inertia;
    let squares = Vector3::new(i.y + i.z - i.x, i.z + i.x - i.y, i.x + i.y - i.z) * (6.0 / mass);
    if !squares.iter().all(|s| s.is_finite() && *s > 0.0) {
        return Err(Error::arg(
            "principal_inertia",
            format!(
                "{:?} violates the triangle inequality: no box has these moments",
                i.as_slice()
            ),
        ));
    }
    Ok(squares.map(f64::sqrt) / 2.0)
}

/// **An approximation** of the missing palm collider (`hand_base_link.STL` is not public): the box with
/// the official base link's mass and inertia diagonal, centred at its COM, axis-aligned in the link frame:
/// 1.87 × 6.09 × 7.47 cm (o6-hand.md, fidelity-notes.md: it fits the finger roots to a few mm). The
/// built-in URDF carries the same box, so every engine compared uses this palm.
pub fn palm_approximation() -> Collider {
    let half_extents = inertia_equivalent_box(PALM_MASS, &Vector3::from(PALM_INERTIA_DIAG))
        .expect("the official palm inertial is a valid box inertia");
    Collider {
        pose: Isometry3::from_parts(Translation3::from(Vector3::from(PALM_COM)), UnitQuaternion::identity()),
        shape: ColliderShape::Cuboid { half_extents },
    }
}

impl Joint {
    /// A virtual wrist joint: driven by one of the 6 wrist commands.
    pub fn is_wrist(&self) -> bool {
        matches!(self.command, JointCommand::Action(i) if i < NUM_WRIST_COMMANDS)
    }

    /// Whether the simulation enforces this joint's range. Finger joints keep their URDF limits (PhysX
    /// enforces them, task-spec §3.2); the virtual prismatic limits (±5 m) lie far outside the 1 m table and
    /// would cost a constraint row each, so they are skipped; the virtual revolute limits (±π) only under the
    /// `wrist_angle_limits` quirk.
    pub fn limit_enforced(&self, wrist_angle_limits: bool) -> bool {
        !self.is_wrist() || (self.kind == JointKind::Revolute && wrist_angle_limits)
    }
}

impl HandModel {
    /// Reads a hand URDF (see the module docs for what is checked and how meshes are turned into hulls).
    /// Errors name the file and the element (link / joint and attribute) at fault.
    pub fn from_urdf(path: impl AsRef<Path>, options: &HandOptions) -> Result<HandModel> {
        let path = path.as_ref();
        options.validate()?;
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, format!("cannot read URDF: {e}")))?;
        let doc = roxmltree::Document::parse(&text).map_err(|e| Error::parse(path, format!("malformed XML: {e}")))?;
        Builder { path, options }.build(&doc)
    }

    /// Checks the invariants the rest of the engine relies on (from_urdf establishes them; this guards
    /// models edited by hand): 17 joints, joint `i` has child link `i + 1` and a parent before it, command
    /// slots are in range and used once, couplings name an `Action` joint, finite limits with lower ≤ upper.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: String, msg: String| Err(Error::arg(field, msg));
        if self.joints.len() != NUM_JOINTS || self.links.len() != NUM_JOINTS + 1 {
            return bad(
                "joints".into(),
                format!(
                    "expected {NUM_JOINTS} joints and {} links, got {} and {}",
                    NUM_JOINTS + 1,
                    self.joints.len(),
                    self.links.len()
                ),
            );
        }
        let mut slots = [false; NUM_COMMANDS];
        for (j, joint) in self.joints.iter().enumerate() {
            let field = format!("joints[{j}] ({})", joint.name);
            if joint.child != j + 1 || joint.parent >= joint.child {
                return bad(
                    field,
                    format!(
                        "parent {} / child {}: joint i must have child link i + 1 and an earlier parent",
                        joint.parent, joint.child
                    ),
                );
            }
            if !(joint.lower.is_finite() && joint.upper.is_finite() && joint.lower <= joint.upper) {
                return bad(
                    field,
                    format!("limits [{}, {}] are not finite and ordered", joint.lower, joint.upper),
                );
            }
            match joint.command {
                JointCommand::Action(i) if i < NUM_COMMANDS && !slots[i] => slots[i] = true,
                JointCommand::Action(i) => {
                    return bad(field, format!("command slot {i} is out of range or used twice"));
                }
                JointCommand::Coupled { joint: d, ratio } => {
                    if !matches!(self.joints.get(d).map(|x| x.command), Some(JointCommand::Action(_)))
                        || !ratio.is_finite()
                    {
                        return bad(
                            field,
                            format!("coupling to joint {d} with ratio {ratio}: the driver must be an Action joint"),
                        );
                    }
                }
            }
        }
        if let Some(slot) = slots.iter().position(|used| !used) {
            return bad("joints".into(), format!("no joint is driven by command slot {slot}"));
        }
        Ok(())
    }

    /// Index of the link called `name`.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// Index of the joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The 17 PD targets (Isaac order) for a 12-D command: `Action(i)` joints take `command[i]`, coupled
    /// joints `ratio` × their driver's target (task-spec §4). No clamping and no wrist z offset: those are
    /// task rules.
    pub fn joint_targets(&self, command: &[f64; NUM_COMMANDS]) -> [f64; NUM_JOINTS] {
        let mut targets = [0.0; NUM_JOINTS];
        for (j, joint) in self.joints.iter().enumerate() {
            if let JointCommand::Action(i) = joint.command {
                targets[j] = command[i];
            }
        }
        // Drivers are Action joints (checked by `validate`), so their targets are final here.
        for (j, joint) in self.joints.iter().enumerate() {
            if let JointCommand::Coupled { joint: driver, ratio } = joint.command {
                targets[j] = ratio * targets[driver];
            }
        }
        targets
    }

    /// Forward kinematics: the world pose of every link (in `links` order) for joint positions `q`
    /// (Isaac order) with the root link at `root`.
    pub fn link_poses(&self, q: &[f64; NUM_JOINTS], root: Isometry3<f64>) -> Vec<Isometry3<f64>> {
        let mut poses = vec![root; self.links.len()];
        for (joint, &qj) in self.joints.iter().zip(q) {
            let motion = match joint.kind {
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(joint.axis.into_inner() * qj),
                    UnitQuaternion::identity(),
                ),
                JointKind::Revolute => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&joint.axis, qj),
                ),
            };
            poses[joint.child] = poses[joint.parent] * joint.origin * motion;
        }
        poses
    }

    /// The serialisable description of the hand exactly as simulated (`engine.describe_hand()` in
    /// docs/architecture.md), with the task-level facts of `context`.
    pub fn describe(&self, context: &HandContext) -> HandDescription {
        let pose = |p: &Isometry3<f64>| {
            let q = p.rotation.coords; // nalgebra stores (i, j, k, w) = xyzw
            (
                [p.translation.x, p.translation.y, p.translation.z],
                [q.x, q.y, q.z, q.w],
            )
        };
        let links = self
            .links
            .iter()
            .map(|l| LinkDescription {
                name: l.name.clone(),
                mass: l.mass,
                com: l.com.into(),
                inertia: [0, 1, 2].map(|r| [0, 1, 2].map(|c| l.inertia[(r, c)])),
                colliders: l
                    .colliders
                    .iter()
                    .map(|c| {
                        let (pos, quat_xyzw) = pose(&c.pose);
                        let shape = match &c.shape {
                            ColliderShape::ConvexHull { points } => ShapeDescription::Hull {
                                points: points.iter().map(|p| [p.x, p.y, p.z]).collect(),
                            },
                            ColliderShape::Cuboid { half_extents } => ShapeDescription::Box {
                                half_extents: (*half_extents).into(),
                            },
                            ColliderShape::Capsule { half_height, radius } => ShapeDescription::Capsule {
                                half_height: *half_height,
                                radius: *radius,
                            },
                            ColliderShape::Sphere { radius } => ShapeDescription::Sphere { radius: *radius },
                        };
                        ColliderDescription { pos, quat_xyzw, shape }
                    })
                    .collect(),
            })
            .collect();
        let joints = self
            .joints
            .iter()
            .map(|j| {
                let (pos, quat_xyzw) = pose(&j.origin);
                JointDescription {
                    name: j.name.clone(),
                    kind: match j.kind {
                        JointKind::Prismatic => "prismatic",
                        JointKind::Revolute => "revolute",
                    }
                    .to_string(),
                    parent: j.parent,
                    child: j.child,
                    pos,
                    quat_xyzw,
                    axis: j.axis.into_inner().into(),
                    lower: j.lower,
                    upper: j.upper,
                    stiffness: j.drive.stiffness,
                    damping: j.drive.damping,
                    max_force: j.drive.max_force,
                    armature: j.drive.armature,
                    friction: j.drive.friction,
                    limited: j.limit_enforced(context.wrist_angle_limits),
                    command: match j.command {
                        JointCommand::Action(action) => CommandDescription::Action { action },
                        JointCommand::Coupled { joint, ratio } => CommandDescription::Coupled { coupled: joint, ratio },
                    },
                }
            })
            .collect();
        HandDescription {
            source: self.source.clone(),
            root_pos: context.root_pos.into(),
            wrist_offset: context.wrist_offset.into(),
            link_linear_damping: context.link_linear_damping,
            link_angular_damping: context.link_angular_damping,
            links,
            joints,
        }
    }
}

// ------------------------------------------------------------------------------------------------
// The description (`engine.describe_hand()`)
// ------------------------------------------------------------------------------------------------

/// Task-level facts that `describe_hand()` reports next to the hand; they belong to `TaskConfig`, which
/// passes them in.
#[derive(Clone, Debug, PartialEq)]
pub struct HandContext {
    /// World position of the fixed root link (the challenge: (0, 0, 0.6)).
    pub root_pos: Vector3<f64>,
    /// Hand base origin = wrist command (x, y, z) + this (the challenge: (0, 0, 0.6025)).
    pub wrist_offset: Vector3<f64>,
    /// Linear velocity damping of every hand link (1/s; the challenge: 50).
    pub link_linear_damping: f64,
    /// Angular velocity damping of every hand link (1/s; the challenge: 1).
    pub link_angular_damping: f64,
    /// The `wrist_angle_limits` quirk: whether the virtual revolute joints' ranges are enforced.
    pub wrist_angle_limits: bool,
}

/// `engine.describe_hand()`: the hand exactly as simulated (docs/architecture.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandDescription {
    /// URDF path.
    pub source: String,
    /// World position of the root link.
    pub root_pos: [f64; 3],
    /// Base origin = wrist command xyz + this.
    pub wrist_offset: [f64; 3],
    /// Link linear damping (1/s).
    pub link_linear_damping: f64,
    /// Link angular damping (1/s).
    pub link_angular_damping: f64,
    /// Links in tree order.
    pub links: Vec<LinkDescription>,
    /// Joints in Isaac DOF order.
    pub joints: Vec<JointDescription>,
}

/// One link of a [`HandDescription`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkDescription {
    /// Link name.
    pub name: String,
    /// kg.
    pub mass: f64,
    /// COM in the link frame.
    pub com: [f64; 3],
    /// Inertia about the COM, link-frame axes (rows).
    pub inertia: [[f64; 3]; 3],
    /// Collision shapes.
    pub colliders: Vec<ColliderDescription>,
}

/// One collider of a [`LinkDescription`]: pose in the link frame plus the shape (`"type"` tagged).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ColliderDescription {
    /// Position in the link frame.
    pub pos: [f64; 3],
    /// Orientation in the link frame, xyzw.
    pub quat_xyzw: [f64; 4],
    /// Shape parameters, flattened next to the pose with a `"type"` key.
    #[serde(flatten)]
    pub shape: ShapeDescription,
}

/// Shape of a [`ColliderDescription`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type")]
pub enum ShapeDescription {
    /// Convex hull of `points` (collider frame).
    #[serde(rename = "hull")]
    Hull { points: Vec<[f64; 3]> },
    /// Box.
    #[serde(rename = "box")]
    Box { half_extents: [f64; 3] },
    /// Capsule along z.
    #[serde(rename = "capsule")]
    Capsule { half_height: f64, radius: f64 },
    /// Sphere.
    #[serde(rename = "sphere")]
    Sphere { radius: f64 },
}

/// One joint of a [`HandDescription`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointDescription {
    /// Joint name.
    pub name: String,
    /// `"prismatic"` or `"revolute"`.
    pub kind: String,
    /// Parent link index.
    pub parent: usize,
    /// Child link index.
    pub child: usize,
    /// Joint frame position in the parent link frame.
    pub pos: [f64; 3],
    /// Joint frame orientation in the parent link frame, xyzw.
    pub quat_xyzw: [f64; 4],
    /// Unit axis in the joint frame.
    pub axis: [f64; 3],
    /// Lower limit.
    pub lower: f64,
    /// Upper limit.
    pub upper: f64,
    /// Drive stiffness.
    pub stiffness: f64,
    /// Drive damping.
    pub damping: f64,
    /// Drive effort limit.
    pub max_force: f64,
    /// Armature.
    pub armature: f64,
    /// Dry joint friction ([`Drive::friction`]).
    pub friction: f64,
    /// Whether the simulation enforces `lower` / `upper` ([`Joint::limit_enforced`]).
    pub limited: bool,
    /// `{"action": i}` or `{"coupled": joint index, "ratio": r}`.
    pub command: CommandDescription,
}

/// Command of a [`JointDescription`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum CommandDescription {
    /// Driven by command slot `action`.
    Action { action: usize },
    /// Target = `ratio` × target of joint `coupled`.
    Coupled { coupled: usize, ratio: f64 },
}

// ------------------------------------------------------------------------------------------------
// URDF reading
// ------------------------------------------------------------------------------------------------

type Node<'a> = roxmltree::Node<'a, 'a>;

/// A parsed `<joint>` before ordering.
struct RawJoint {
    name: String,
    kind: JointKind,
    parent: String,
    child: String,
    origin: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
    lower: f64,
    upper: f64,
    mimic: Option<(String, f64)>,
}

struct Builder<'p> {
    path: &'p Path,
    options: &'p HandOptions,
}

impl Builder<'_> {
    fn err(&self, msg: impl std::fmt::Display) -> Error {
        Error::parse(self.path, msg)
    }

    fn build(&self, doc: &roxmltree::Document) -> Result<HandModel> {
        let robot = doc.root_element();
        if robot.tag_name().name() != "robot" {
            return Err(self.err(format!(
                "the root element is <{}>, expected <robot>",
                robot.tag_name().name()
            )));
        }
        // Links by name, in file order.
        let mut link_nodes: Vec<(String, Node)> = Vec::new();
        for node in robot.children().filter(|n| n.has_tag_name("link")) {
            let name = self.attr(node, "name", "<link>")?.to_string();
            if link_nodes.iter().any(|(n, _)| *n == name) {
                return Err(self.err(format!("duplicate <link name=\"{name}\">")));
            }
            link_nodes.push((name, node));
        }
        let mut raw_joints = Vec::new();
        for node in robot.children().filter(|n| n.has_tag_name("joint")) {
            raw_joints.push(self.joint(node, &link_nodes)?);
        }

        // Tree: every link has at most one parent joint and there is exactly one root.
        let mut parent_joint: HashMap<&str, usize> = HashMap::new();
        for (j, rj) in raw_joints.iter().enumerate() {
            if let Some(&other) = parent_joint.get(rj.child.as_str()) {
                return Err(self.err(format!(
                    "link '{}' is the child of two joints ('{}' and '{}'): not a tree",
                    rj.child, raw_joints[other].name, rj.name
                )));
            }
            parent_joint.insert(&rj.child, j);
        }
        let roots: Vec<&str> = link_nodes
            .iter()
            .map(|(n, _)| n.as_str())
            .filter(|n| !parent_joint.contains_key(n))
            .collect();
        if roots.len() != 1 {
            return Err(self.err(format!(
                "expected exactly one root link (a link that is no joint's child), found {roots:?}"
            )));
        }
        let root = roots[0];
        if root != ROOT_LINK {
            return Err(self.err(format!(
                "the root link is '{root}', expected '{ROOT_LINK}' (the hand with its 6 virtual wrist joints)"
            )));
        }

        // Depth-first order from the root, branches in alphabetical order of joint names (Isaac DOF order).
        let mut order: Vec<usize> = Vec::new(); // raw joint indices
        let mut stack: Vec<usize> = children_sorted(&raw_joints, root).into_iter().rev().collect();
        while let Some(j) = stack.pop() {
            order.push(j);
            stack.extend(children_sorted(&raw_joints, &raw_joints[j].child).into_iter().rev());
        }
        if order.len() + 1 != link_nodes.len() {
            let reached: Vec<&str> = std::iter::once(root)
                .chain(order.iter().map(|&j| raw_joints[j].child.as_str()))
                .collect();
            let unreached: Vec<&str> = link_nodes
                .iter()
                .map(|(n, _)| n.as_str())
                .filter(|n| !reached.contains(n))
                .collect();
            return Err(self.err(format!("links not connected to the root '{root}': {unreached:?}")));
        }

        // Links in tree order: the root, then each joint's child.
        let link_order: Vec<&str> = std::iter::once(root)
            .chain(order.iter().map(|&j| raw_joints[j].child.as_str()))
            .collect();
        let link_index: HashMap<&str, usize> = link_order.iter().enumerate().map(|(i, n)| (*n, i)).collect();
        let mut palm_approximated = false;
        let mut links = Vec::with_capacity(link_order.len());
        for name in &link_order {
            let node = link_nodes.iter().find(|(n, _)| n == name).unwrap().1;
            let (link, approximated) = self.link(name, node)?;
            palm_approximated |= approximated;
            links.push(link);
        }

        let joints = self.joints(&raw_joints, &order, &link_index)?;
        let hand = HandModel {
            links,
            joints,
            source: self.path.display().to_string(),
            palm_approximated,
        };
        hand.validate().map_err(|e| self.err(e))?;
        Ok(hand)
    }

    /// Orders, maps to commands and validates the joints.
    fn joints(&self, raw: &[RawJoint], order: &[usize], link_index: &HashMap<&str, usize>) -> Result<Vec<Joint>> {
        let names: Vec<&str> = order.iter().map(|&j| raw[j].name.as_str()).collect();
        let index_of = |name: &str| names.iter().position(|n| *n == name);
        let count_error = || {
            self.err(format!(
                "expected {NUM_JOINTS} joints ({NUM_WRIST_COMMANDS} virtual wrist + {} driven + {NUM_COUPLED} coupled <mimic> finger joints), found {}: {names:?}",
                NUM_COMMANDS - NUM_WRIST_COMMANDS,
                names.len()
            ))
        };
        for (slot, name) in COMMAND_JOINTS.iter().enumerate() {
            let Some(j) = index_of(name) else {
                return Err(self.err(format!("missing <joint name=\"{name}\"> (command slot {slot})")));
            };
            if raw[order[j]].mimic.is_some() {
                return Err(self.err(format!("joint '{name}' (command slot {slot}) must not have a <mimic>")));
            }
        }
        if names.len() != NUM_JOINTS {
            return Err(count_error());
        }
        // The wrist chain: root → x → y → z → roll → pitch → yaw → palm, as the Euler convention needs.
        for (k, name) in COMMAND_JOINTS[..NUM_WRIST_COMMANDS].iter().enumerate() {
            let rj = &raw[order[k]];
            let expected_kind = if k < 3 {
                JointKind::Prismatic
            } else {
                JointKind::Revolute
            };
            if rj.name != *name || rj.kind != expected_kind {
                return Err(self.err(format!(
                    "the virtual wrist chain must be {:?} (prismatic x, y, z, revolute roll, pitch, yaw) from '{ROOT_LINK}'; DOF {k} is '{}' ({:?})",
                    &COMMAND_JOINTS[..NUM_WRIST_COMMANDS],
                    rj.name,
                    rj.kind
                )));
            }
        }
        if raw[order[NUM_WRIST_COMMANDS - 1]].child != PALM_LINK {
            return Err(self.err(format!(
                "joint '{}' must carry the palm '{PALM_LINK}', not '{}'",
                COMMAND_JOINTS[NUM_WRIST_COMMANDS - 1],
                raw[order[NUM_WRIST_COMMANDS - 1]].child
            )));
        }

        let mut joints = Vec::with_capacity(order.len());
        let mut coupled = 0;
        for &j in order {
            let rj = &raw[j];
            let slot = COMMAND_JOINTS.iter().position(|n| *n == rj.name);
            let command = match (&rj.mimic, slot) {
                (None, Some(slot)) => JointCommand::Action(slot),
                (Some((driver, ratio)), _) => {
                    let Some(d) = index_of(driver) else {
                        return Err(self.err(format!(
                            "joint '{}': <mimic joint=\"{driver}\"> names no joint",
                            rj.name
                        )));
                    };
                    if raw[order[d]].mimic.is_some() {
                        return Err(self.err(format!(
                            "joint '{}': <mimic joint=\"{driver}\"> names a joint that is itself coupled (chains are not supported)",
                            rj.name
                        )));
                    }
                    coupled += 1;
                    JointCommand::Coupled {
                        joint: d,
                        ratio: *ratio,
                    }
                }
                (None, None) => {
                    return Err(self.err(format!(
                        "joint '{}' is neither one of the command joints {COMMAND_JOINTS:?} nor a <mimic> joint",
                        rj.name
                    )));
                }
            };
            let drive = match command {
                JointCommand::Action(slot) if slot < NUM_WRIST_COMMANDS => self.options.wrist_drive,
                _ => self.options.finger_drive,
            };
            joints.push(Joint {
                name: rj.name.clone(),
                kind: rj.kind,
                parent: link_index[rj.parent.as_str()],
                child: link_index[rj.child.as_str()],
                origin: rj.origin,
                axis: rj.axis,
                lower: rj.lower,
                upper: rj.upper,
                drive,
                command,
            });
        }
        if coupled != NUM_COUPLED {
            return Err(count_error());
        }
        Ok(joints)
    }

    fn joint(&self, node: Node, links: &[(String, Node)]) -> Result<RawJoint> {
        let name = self.attr(node, "name", "<joint>")?.to_string();
        let ctx = format!("joint '{name}'");
        let kind = match self.attr(node, "type", &ctx)? {
            "prismatic" => JointKind::Prismatic,
            "revolute" => JointKind::Revolute,
            other => {
                return Err(self.err(format!(
                    "{ctx}: type=\"{other}\" is not supported (only revolute and prismatic)"
                )));
            }
        };
        let link_ref = |tag: &str| -> Result<String> {
            let el = self.child(node, tag, &ctx)?;
            let link = self.attr(el, "link", &format!("{ctx} <{tag}>"))?;
            if !links.iter().any(|(n, _)| n == link) {
                return Err(self.err(format!("{ctx}: <{tag} link=\"{link}\"> names no <link>")));
            }
            Ok(link.to_string())
        };
        let parent = link_ref("parent")?;
        let child = link_ref("child")?;
        let origin = self.origin(node, &ctx)?;
        let axis = match node.children().find(|n| n.has_tag_name("axis")) {
            Some(el) => self
                .vec3(el, "xyz", &format!("{ctx} <axis>"))?
                .unwrap_or_else(Vector3::x),
            None => Vector3::x(), // URDF default
        };
        let axis =
            Unit::try_new(axis, 1e-12).ok_or_else(|| self.err(format!("{ctx}: <axis xyz> is the zero vector")))?;
        let limit = self.child(node, "limit", &ctx)?;
        let limit_ctx = format!("{ctx} <limit>");
        let lower = self.number(limit, "lower", &limit_ctx)?.unwrap_or(0.0);
        let upper = self.number(limit, "upper", &limit_ctx)?.unwrap_or(0.0);
        if lower > upper {
            return Err(self.err(format!("{limit_ctx}: lower {lower} > upper {upper}")));
        }
        let mimic = match node.children().find(|n| n.has_tag_name("mimic")) {
            None => None,
            Some(el) => {
                let mctx = format!("{ctx} <mimic>");
                let driver = self.attr(el, "joint", &mctx)?.to_string();
                let multiplier = self.number(el, "multiplier", &mctx)?.unwrap_or(1.0);
                let offset = self.number(el, "offset", &mctx)?.unwrap_or(0.0);
                if offset != 0.0 {
                    return Err(self.err(format!(
                        "{mctx}: offset=\"{offset}\" is not supported (the challenge couples targets as ratio × driver target)"
                    )));
                }
                Some((driver, multiplier))
            }
        };
        Ok(RawJoint {
            name,
            kind,
            parent,
            child,
            origin,
            axis,
            lower,
            upper,
            mimic,
        })
    }

    /// Builds one link; the flag says whether the palm approximation replaced a missing mesh.
    fn link(&self, name: &str, node: Node) -> Result<(Link, bool)> {
        let ctx = format!("link '{name}'");
        let inertial = self.child(node, "inertial", &ctx)?;
        let ictx = format!("{ctx} <inertial>");
        let frame = self.origin(inertial, &ictx)?;
        let mass_el = self.child(inertial, "mass", &ictx)?;
        let mass = self
            .number(mass_el, "value", &format!("{ictx} <mass>"))?
            .ok_or_else(|| self.err(format!("{ictx} <mass>: missing attribute 'value'")))?;
        if mass < 0.0 {
            return Err(self.err(format!("{ictx} <mass value=\"{mass}\">: negative mass")));
        }
        let inertia_el = self.child(inertial, "inertia", &ictx)?;
        let ectx = format!("{ictx} <inertia>");
        let mut m = [0.0; 6];
        for (k, key) in ["ixx", "ixy", "ixz", "iyy", "iyz", "izz"].iter().enumerate() {
            m[k] = self.number(inertia_el, key, &ectx)?.unwrap_or(0.0);
        }
        let local = Matrix3::new(m[0], m[1], m[2], m[1], m[3], m[4], m[2], m[4], m[5]);
        // A physical inertia has positive principal moments obeying the triangle inequality (MuJoCo
        // rejects the model otherwise).
        let moments = local.symmetric_eigenvalues();
        let (lo, hi, sum) = (moments.min(), moments.max(), moments.sum());
        if !(lo > 0.0 && hi <= (sum - hi) * (1.0 + 1e-9)) {
            return Err(self.err(format!(
                "{ectx}: principal moments {:?} are not a physical inertia (positive, each ≤ the sum of the other two)",
                moments.as_slice()
            )));
        }
        let r = frame.rotation.to_rotation_matrix();
        let inertia = r.matrix() * local * r.matrix().transpose();

        let mut colliders = Vec::new();
        let mut approximated = false;
        for (k, col) in node.children().filter(|n| n.has_tag_name("collision")).enumerate() {
            let cctx = format!("{ctx} <collision>[{k}]");
            let pose = self.origin(col, &cctx)?;
            let geometry = self.child(col, "geometry", &cctx)?;
            let shape_el = geometry
                .children()
                .find(|n| n.is_element())
                .ok_or_else(|| self.err(format!("{cctx} <geometry> is empty")))?;
            let gctx = format!("{cctx} <{}>", shape_el.tag_name().name());
            let positive = |key: &str| -> Result<f64> {
                let v = self
                    .number(shape_el, key, &gctx)?
                    .ok_or_else(|| self.err(format!("{gctx}: missing attribute '{key}'")))?;
                if v > 0.0 {
                    Ok(v)
                } else {
                    Err(self.err(format!("{gctx}: {key}=\"{v}\" must be > 0")))
                }
            };
            let collider = match shape_el.tag_name().name() {
                "box" => {
                    let size = self
                        .vec3(shape_el, "size", &gctx)?
                        .ok_or_else(|| self.err(format!("{gctx}: missing attribute 'size'")))?;
                    if !size.iter().all(|s| *s > 0.0) {
                        return Err(self.err(format!("{gctx}: size must be > 0, got {:?}", size.as_slice())));
                    }
                    Collider {
                        pose,
                        shape: ColliderShape::Cuboid {
                            half_extents: size / 2.0,
                        },
                    }
                }
                "sphere" => Collider {
                    pose,
                    shape: ColliderShape::Sphere {
                        radius: positive("radius")?,
                    },
                },
                "cylinder" => {
                    let (radius, length) = (positive("radius")?, positive("length")?);
                    let hull = self.hull(
                        &cylinder_points(radius, length, self.options.hull_budget),
                        &gctx,
                        self.path,
                    )?;
                    Collider {
                        pose,
                        shape: ColliderShape::ConvexHull { points: hull },
                    }
                }
                "mesh" => {
                    let filename = self.attr(shape_el, "filename", &gctx)?;
                    let scale = self
                        .vec3(shape_el, "scale", &gctx)?
                        .unwrap_or_else(|| Vector3::repeat(1.0));
                    let mesh_path = resolve_mesh_path(self.path, filename);
                    if !mesh_path.exists() {
                        if name == PALM_LINK {
                            approximated = true;
                            colliders.push(palm_approximation());
                            continue;
                        }
                        return Err(Error::io(
                            &mesh_path,
                            format!(
                                "collision mesh not found ({gctx} filename=\"{filename}\" in {})",
                                self.path.display()
                            ),
                        ));
                    }
                    let points = mesh::scale_points(&mesh::read_points(&mesh_path)?, &scale);
                    // Bake the collision origin into the points: hull points are in the link frame.
                    let points: Vec<Point3<f64>> = points.iter().map(|p| pose * p).collect();
                    let hull = self.hull(&points, &format!("{ctx} <collision>[{k}]"), &mesh_path)?;
                    Collider {
                        pose: Isometry3::identity(),
                        shape: ColliderShape::ConvexHull { points: hull },
                    }
                }
                other => return Err(self.err(format!("{cctx}: unsupported geometry <{other}>"))),
            };
            colliders.push(collider);
        }
        let mass = if mass == 0.0 {
            self.options.massless_link_mass
        } else {
            mass
        };
        Ok((
            Link {
                name: name.to_string(),
                mass,
                com: frame.translation.vector,
                inertia,
                colliders,
            },
            approximated,
        ))
    }

    /// Convex hull of `points`, simplified to the budget; errors name `file` and `ctx`.
    fn hull(&self, points: &[Point3<f64>], ctx: &str, file: &Path) -> Result<Vec<Point3<f64>>> {
        let simplified = ConvexHull::new(points)
            .and_then(|h| h.simplified(self.options.hull_budget))
            .map_err(|e| Error::parse(file, format!("{ctx}: {e}")))?;
        Ok(simplified.points().to_vec())
    }

    // -- XML helpers: every error names the file and the element ---------------------------------------

    fn attr<'a>(&self, node: Node<'a>, key: &str, ctx: &str) -> Result<&'a str> {
        node.attribute(key)
            .ok_or_else(|| self.err(format!("{ctx}: missing attribute '{key}'")))
    }

    fn child<'a>(&self, node: Node<'a>, tag: &str, ctx: &str) -> Result<Node<'a>> {
        node.children()
            .find(|n| n.has_tag_name(tag))
            .ok_or_else(|| self.err(format!("{ctx}: missing <{tag}>")))
    }

    fn number(&self, node: Node, key: &str, ctx: &str) -> Result<Option<f64>> {
        let Some(text) = node.attribute(key) else {
            return Ok(None);
        };
        match text.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => Err(self.err(format!("{ctx}: {key}=\"{text}\" is not a finite number"))),
        }
    }

    fn vec3(&self, node: Node, key: &str, ctx: &str) -> Result<Option<Vector3<f64>>> {
        let Some(text) = node.attribute(key) else {
            return Ok(None);
        };
        let values: Vec<f64> = text
            .split_whitespace()
            .filter_map(|t| t.parse::<f64>().ok())
            .filter(|v| v.is_finite())
            .collect();
        if values.len() != 3 || text.split_whitespace().count() != 3 {
            return Err(self.err(format!("{ctx}: {key}=\"{text}\" must be 3 finite numbers")));
        }
        Ok(Some(Vector3::new(values[0], values[1], values[2])))
    }

    /// `<origin xyz rpy>` of `node` (identity when absent).
    fn origin(&self, node: Node, ctx: &str) -> Result<Isometry3<f64>> {
        let Some(el) = node.children().find(|n| n.has_tag_name("origin")) else {
            return Ok(Isometry3::identity());
        };
        let octx = format!("{ctx} <origin>");
        let xyz = self.vec3(el, "xyz", &octx)?.unwrap_or_else(Vector3::zeros);
        let rpy = self.vec3(el, "rpy", &octx)?.unwrap_or_else(Vector3::zeros);
        Ok(Isometry3::from_parts(Translation3::from(xyz), rpy_to_rotation(&rpy)))
    }
}

/// Joints whose parent is `link`, sorted by joint name.
fn children_sorted(raw: &[RawJoint], link: &str) -> Vec<usize> {
    let mut children: Vec<usize> = (0..raw.len()).filter(|&j| raw[j].parent == link).collect();
    children.sort_by(|&a, &b| raw[a].name.cmp(&raw[b].name));
    children
}

/// Resolves a `<mesh filename>`: relative paths against the URDF's folder; `package://PKG/REST` as
/// `<urdf folder>/REST`; `file://` and absolute paths as they are.
fn resolve_mesh_path(urdf: &Path, filename: &str) -> PathBuf {
    let folder = urdf.parent().unwrap_or(Path::new("."));
    if let Some(rest) = filename.strip_prefix("package://") {
        let rest = rest.split_once('/').map_or(rest, |(_, r)| r);
        return folder.join(rest);
    }
    let filename = filename.strip_prefix("file://").unwrap_or(filename);
    let p = Path::new(filename);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        folder.join(p)
    }
}

/// Vertices of the prism inscribed in a z-axis cylinder: two regular polygons of
/// min([`CYLINDER_SIDES`], budget/2) (at least 3) sides at z = ±length/2.
fn cylinder_points(radius: f64, length: f64, budget: usize) -> Vec<Point3<f64>> {
    let sides = (budget / 2).clamp(3, CYLINDER_SIDES);
    let mut points = Vec::with_capacity(2 * sides);
    for z in [-length / 2.0, length / 2.0] {
        for k in 0..sides {
            let a = 2.0 * std::f64::consts::PI * k as f64 / sides as f64;
            points.push(Point3::new(radius * a.cos(), radius * a.sin(), z));
        }
    }
    points
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::tests::{reference_data, scratch_dir};
    use nalgebra::{Quaternion, Rotation3};

    const OFFICIAL: &str = "linkerhand_o6/right/linkerhand_o6_right6d.urdf";
    /// The virtual revolute limit as the URDF writes it (±3.14159, not π).
    #[allow(clippy::approx_constant)]
    const URDF_ANGLE_LIMIT: f64 = 3.14159;
    /// (link, [(DOF, q)], expected position, expected quaternion xyzw).
    type FkCase = (&'static str, [(usize, f64); 3], [f64; 3], [f64; 4]);
    /// (tag, URDF edit, substrings the error must contain).
    type BadUrdf = (&'static str, Box<dyn Fn(&str) -> String>, &'static [&'static str]);

    fn builtin_urdf() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/hand/o6_builtin.urdf")
    }

    fn builtin() -> HandModel {
        HandModel::from_urdf(builtin_urdf(), &HandOptions::default()).unwrap()
    }

    /// The built-in URDF with `edit` applied, written to a scratch folder (with the meshes when asked).
    fn variant(tag: &str, with_meshes: bool, edit: impl Fn(&str) -> String) -> PathBuf {
        let dir = scratch_dir(tag);
        let text = std::fs::read_to_string(builtin_urdf()).unwrap();
        let edited = edit(&text);
        assert_ne!(edited, text, "the edit for '{tag}' changed nothing");
        let path = dir.join("hand.urdf");
        std::fs::write(&path, edited).unwrap();
        if with_meshes {
            let meshes = builtin_urdf().parent().unwrap().join("meshes");
            std::fs::create_dir_all(dir.join("meshes")).unwrap();
            for entry in std::fs::read_dir(meshes).unwrap() {
                let entry = entry.unwrap().path();
                std::fs::copy(&entry, dir.join("meshes").join(entry.file_name().unwrap())).unwrap();
            }
        }
        path
    }

    fn load_err(path: &Path) -> String {
        HandModel::from_urdf(path, &HandOptions::default())
            .unwrap_err()
            .to_string()
    }

    /// The checks every O6 model (built-in or official) must pass.
    fn assert_o6_structure(hand: &HandModel) {
        let names: Vec<&str> = hand.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ISAAC_DOF_ORDER);
        assert_eq!(hand.links.len(), NUM_JOINTS + 1);
        assert_eq!(hand.links[0].name, ROOT_LINK);
        assert_eq!(hand.links[6].name, PALM_LINK);
        for (i, j) in hand.joints.iter().enumerate() {
            assert_eq!(j.child, i + 1, "{}", j.name);
            assert!(j.parent < j.child, "{}", j.name);
        }
        let parent_name = |j: &str| &hand.links[hand.joints[hand.joint_index(j).unwrap()].parent].name;
        assert_eq!(parent_name("rh_index_dip"), "rh_index_proximal");
        assert_eq!(parent_name("rh_thumb_ip"), "rh_thumb_metacarpals");
        assert_eq!(parent_name("rh_ring_mcp_pitch"), PALM_LINK);
        // Command slots and couplings.
        for (slot, name) in COMMAND_JOINTS.iter().enumerate() {
            assert_eq!(
                hand.joints[hand.joint_index(name).unwrap()].command,
                JointCommand::Action(slot),
                "{name}"
            );
        }
        for (coupled, driver, ratio) in [
            ("rh_index_dip", "rh_index_mcp_pitch", 0.89),
            ("rh_middle_dip", "rh_middle_mcp_pitch", 0.89),
            ("rh_ring_dip", "rh_ring_mcp_pitch", 0.89),
            ("rh_pinky_dip", "rh_pinky_mcp_pitch", 0.89),
            ("rh_thumb_ip", "rh_thumb_cmc_pitch", 1.86),
        ] {
            let j = &hand.joints[hand.joint_index(coupled).unwrap()];
            assert_eq!(
                j.command,
                JointCommand::Coupled {
                    joint: hand.joint_index(driver).unwrap(),
                    ratio
                },
                "{coupled}"
            );
        }
        // Kinds, axes, limits (task-spec §3.2).
        for (k, j) in hand.joints.iter().enumerate() {
            let expected_kind = if k < 3 {
                JointKind::Prismatic
            } else {
                JointKind::Revolute
            };
            assert_eq!(j.kind, expected_kind, "{}", j.name);
            let (lower, upper, axis) = match j.name.as_str() {
                "virtual_joint_x" => (-5.0, 5.0, Vector3::x()),
                "virtual_joint_y" => (-5.0, 5.0, Vector3::y()),
                "virtual_joint_z" => (-5.0, 5.0, Vector3::z()),
                "virtual_joint_roll" => (-URDF_ANGLE_LIMIT, URDF_ANGLE_LIMIT, Vector3::x()),
                "virtual_joint_pitch" => (-URDF_ANGLE_LIMIT, URDF_ANGLE_LIMIT, Vector3::y()),
                "virtual_joint_yaw" => (-URDF_ANGLE_LIMIT, URDF_ANGLE_LIMIT, Vector3::z()),
                "rh_thumb_cmc_yaw" => (0.0, 1.36, -Vector3::z()),
                "rh_thumb_cmc_pitch" => (0.0, 0.58, Vector3::y()),
                "rh_thumb_ip" => (0.0, 1.08, Vector3::y()),
                n if n.ends_with("_mcp_pitch") => (0.0, 1.60, Vector3::y()),
                n if n.ends_with("_dip") => (0.0, 1.43, Vector3::y()),
                n => panic!("unexpected joint {n}"),
            };
            assert_eq!((j.lower, j.upper), (lower, upper), "{}", j.name);
            assert_eq!(j.axis.into_inner(), axis, "{}", j.name);
            let drive = if k < NUM_WRIST_COMMANDS {
                Drive::CHALLENGE_WRIST
            } else {
                Drive::CHALLENGE_FINGER
            };
            assert_eq!(j.drive, drive, "{}", j.name);
        }
        assert_eq!(
            Drive::CHALLENGE_WRIST,
            Drive {
                stiffness: 40000.0,
                damping: 80.0,
                max_force: 1000.0,
                armature: 0.0,
                friction: 0.0
            }
        );
        assert_eq!(
            Drive::CHALLENGE_FINGER,
            Drive {
                stiffness: 10000.0,
                damping: 20.0,
                max_force: 500.0,
                armature: 0.0,
                friction: 0.0
            }
        );
        // Masses: the hand proper weighs 0.114 kg (task-spec §3.2); massless links got the configured mass.
        let hand_mass: f64 = hand.links[6..].iter().map(|l| l.mass).sum();
        assert!((hand_mass - 0.114).abs() < 5e-4, "{hand_mass}");
        assert!((hand.links[6].mass - 0.0674).abs() < 1e-4);
        for l in &hand.links[..6] {
            assert_eq!(l.mass, MASSLESS_LINK_MASS, "{}", l.name);
            assert!(l.colliders.is_empty());
        }
        // Every finger link has one hull collider in the link frame; the palm is the approximation box.
        for l in &hand.links[7..] {
            assert_eq!(l.colliders.len(), 1, "{}", l.name);
            assert_eq!(l.colliders[0].pose, Isometry3::identity());
            assert!(
                matches!(&l.colliders[0].shape, ColliderShape::ConvexHull { points } if points.len() <= mesh::DEFAULT_HULL_BUDGET)
            );
        }
        let palm = &hand.links[6].colliders;
        assert_eq!(palm.len(), 1);
        let expected = palm_approximation();
        assert!((palm[0].pose.translation.vector - expected.pose.translation.vector).norm() < 1e-15);
        assert!(palm[0].pose.rotation.angle() < 1e-15);
        let (ColliderShape::Cuboid { half_extents: got }, ColliderShape::Cuboid { half_extents: want }) =
            (&palm[0].shape, &expected.shape)
        else {
            panic!("palm collider is not a box: {:?}", palm[0].shape)
        };
        assert!((got - want).norm() < 1e-15, "{got} vs {want}");
    }

    #[test]
    fn hand_builtin_is_the_o6_in_isaac_order() {
        let hand = builtin();
        assert_o6_structure(&hand);
        assert!(!hand.palm_approximated, "the built-in carries its palm box explicitly");
        for l in &hand.links[7..] {
            let ColliderShape::ConvexHull { points } = &l.colliders[0].shape else {
                unreachable!()
            };
            assert!(points.len() <= 32, "{}: {}", l.name, points.len());
        }
        assert!(hand.source.ends_with("o6_builtin.urdf"));
    }

    #[test]
    fn hand_official_urdf_parses_with_the_palm_approximation() {
        let Some(urdf) = reference_data(OFFICIAL) else { return };
        let hand = HandModel::from_urdf(&urdf, &HandOptions::default()).unwrap();
        assert_o6_structure(&hand);
        assert!(hand.palm_approximated);
        // PhysX's budget is respected too.
        let full = HandModel::from_urdf(
            &urdf,
            &HandOptions {
                hull_budget: mesh::PHYSX_MAX_HULL_VERTICES,
                ..Default::default()
            },
        )
        .unwrap();
        for l in &full.links[7..] {
            let ColliderShape::ConvexHull { points } = &l.colliders[0].shape else {
                unreachable!()
            };
            assert!(
                points.len() <= 255 && points.len() > 200,
                "{}: {}",
                l.name,
                points.len()
            );
        }
    }

    /// The built-in URDF copies the official kinematics, limits, couplings and inertials exactly, and its
    /// colliders fit the official link meshes' hulls (the report's fit table).
    #[test]
    fn hand_builtin_matches_the_official_hand() {
        let Some(urdf) = reference_data(OFFICIAL) else { return };
        let official = HandModel::from_urdf(&urdf, &HandOptions::default()).unwrap();
        let ours = builtin();
        for (a, b) in official.joints.iter().zip(&ours.joints) {
            assert_eq!(a.name, b.name);
            assert!(
                (a.origin.translation.vector - b.origin.translation.vector).norm() < 1e-15,
                "{}",
                a.name
            );
            assert!(a.origin.rotation.angle_to(&b.origin.rotation) < 1e-12, "{}", a.name);
            assert_eq!(
                (a.axis, a.lower, a.upper, a.command, a.kind, a.parent),
                (b.axis, b.lower, b.upper, b.command, b.kind, b.parent)
            );
        }
        eprintln!(
            "{:<28} {:>5} {:>5} {:>12} {:>9}",
            "link", "full", "ours", "Hausdorff mm", "vol ratio"
        );
        for (a, b) in official.links.iter().zip(&ours.links) {
            assert_eq!(a.name, b.name);
            assert_eq!(a.mass, b.mass, "{}", a.name);
            assert_eq!(a.com, b.com, "{}", a.name);
            assert!((a.inertia - b.inertia).norm() < 1e-20, "{}", a.name);
            let Some(mesh_name) = a.name.strip_prefix("rh_").filter(|_| a.name != PALM_LINK) else {
                continue;
            };
            let stl = urdf.parent().unwrap().join(format!("meshes/{mesh_name}.STL"));
            let full = ConvexHull::new(&mesh::read_points(&stl).unwrap()).unwrap();
            let ColliderShape::ConvexHull { points } = &b.colliders[0].shape else {
                unreachable!()
            };
            let fit = ConvexHull::new(points).unwrap();
            let h = mesh::hausdorff_distance(&full, &fit);
            // Measured by make_builtin.py: 0.42–1.09 mm, volume IoU 0.943–0.961.
            eprintln!(
                "{:<28} {:>5} {:>5} {:>12.3} {:>9.3}",
                a.name,
                full.points().len(),
                fit.points().len(),
                h * 1e3,
                fit.volume() / full.volume()
            );
            assert!(h < 1.15e-3, "{}: Hausdorff {h}", a.name);
            assert!((fit.volume() / full.volume() - 1.0).abs() < 0.1, "{}", a.name);
        }
    }

    #[test]
    fn hand_rpy_is_extrinsic_fixed_axis() {
        let rx = |a: f64| {
            Rotation3::from_matrix_unchecked(Matrix3::new(1., 0., 0., 0., a.cos(), -a.sin(), 0., a.sin(), a.cos()))
        };
        let ry = |a: f64| {
            Rotation3::from_matrix_unchecked(Matrix3::new(a.cos(), 0., a.sin(), 0., 1., 0., -a.sin(), 0., a.cos()))
        };
        let rz = |a: f64| {
            Rotation3::from_matrix_unchecked(Matrix3::new(a.cos(), -a.sin(), 0., a.sin(), a.cos(), 0., 0., 0., 1.))
        };
        for (r, p, y) in [
            (0.3, -1.1529, -2.0944),
            (1.0, 0.5, -0.25),
            (-0.05236, 0.0, 0.0),
            (2.5, -1.4, 3.0),
        ] {
            let q = rpy_to_rotation(&Vector3::new(r, p, y));
            let expected = rz(y) * ry(p) * rx(r);
            assert!(
                (q.to_rotation_matrix().matrix() - expected.matrix()).norm() < 1e-14,
                "rpy ({r}, {p}, {y})"
            );
        }
        // Roll about x first, then yaw about the *fixed* z: z ↦ −y ↦ x. (Intrinsic x-then-z would give −y.)
        let q = rpy_to_rotation(&Vector3::new(
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
        ));
        assert!((q * Vector3::z() - Vector3::x()).norm() < 1e-15);
    }

    #[test]
    fn hand_fk_base_pose_is_wrist_position_plus_root_and_intrinsic_xyz() {
        let hand = builtin();
        let root = Isometry3::translation(0.0, 0.0, 0.6);
        for wrist in [
            [0.1, -0.2, 0.3, 0.4, -0.5, 0.6],
            [-0.03, 0.0, 0.25, -2.9, 1.3, 3.1],
            [0.0; 6],
        ] {
            let mut q = [0.0; NUM_JOINTS];
            q[..6].copy_from_slice(&wrist);
            q[6..].iter_mut().enumerate().for_each(|(k, v)| *v = 0.05 * k as f64); // fingers don't move the base
            let base = hand.link_poses(&q, root)[hand.link_index(PALM_LINK).unwrap()];
            let [x, y, z, roll, pitch, yaw] = wrist;
            assert!((base.translation.vector - Vector3::new(x, y, z + 0.6)).norm() < 1e-15);
            let r = Rotation3::from_axis_angle(&Vector3::x_axis(), roll)
                * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch)
                * Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
            assert!(
                (base.rotation.to_rotation_matrix().matrix() - r.matrix()).norm() < 1e-14,
                "{wrist:?}"
            );
        }
    }

    #[test]
    fn hand_fk_distal_links_match_hand_composed_urdf_origins() {
        let hand = builtin();
        // Expected poses composed independently (numpy + scipy `from_euler('xyz')`, i.e. extrinsic rpy) from
        // the URDF origins, with the base link at the identity; quaternions are xyzw.
        let cases: [FkCase; 4] = [
            (
                "rh_index_distal",
                [(6, 0.0), (7, 0.0), (0, 0.0)],
                [-0.0027758, 0.026106808876, 0.135353806476],
                [-0.026177009507, 0.0, 0.0, 0.999657323373],
            ),
            (
                "rh_thumb_distal",
                [(14, 0.0), (15, 0.0), (16, 0.0)],
                [0.037638443098, 0.068233943917, 0.049767608214],
                [0.472028720759, 0.27252436779, 0.726079201948, -0.419199652001],
            ),
            (
                "rh_index_distal",
                [(6, 0.5), (7, 0.445), (0, 0.0)],
                [0.015426047769, 0.026003927266, 0.13339071302],
                [-0.023308880633, 0.454957831651, -0.011913517969, 0.890128156836],
            ),
            (
                "rh_thumb_distal",
                [(14, 0.7), (15, 0.3), (16, 0.558)],
                [0.052897355019, 0.037951858508, 0.060591400791],
                [0.144708125434, 0.02537622258, 0.97428198169, -0.17085147326],
            ),
        ];
        for (link, dofs, pos, quat) in cases {
            let mut q = [0.0; NUM_JOINTS];
            for (i, v) in dofs {
                q[i] = v;
            }
            let pose = hand.link_poses(&q, Isometry3::identity())[hand.link_index(link).unwrap()];
            assert!(
                (pose.translation.vector - Vector3::from(pos)).norm() < 1e-11,
                "{link} {dofs:?}: {}",
                pose.translation.vector
            );
            let expected = UnitQuaternion::from_quaternion(Quaternion::new(quat[3], quat[0], quat[1], quat[2]));
            assert!(pose.rotation.angle_to(&expected) < 1e-10, "{link} {dofs:?}");
        }
    }

    #[test]
    fn hand_joint_targets_apply_couplings() {
        let hand = builtin();
        let command = [0.01, -0.02, 0.3, 0.4, -0.5, 0.6, 1.2, 0.5, 1.1, 1.2, 1.3, 1.4];
        let t = hand.joint_targets(&command);
        let at = |name: &str| t[hand.joint_index(name).unwrap()];
        assert_eq!(t[..6], command[..6]);
        assert_eq!(at("rh_thumb_cmc_yaw"), 1.2);
        assert_eq!(at("rh_thumb_cmc_pitch"), 0.5);
        assert!((at("rh_thumb_ip") - 1.86 * 0.5).abs() < 1e-15);
        for (finger, v) in [("index", 1.1), ("middle", 1.2), ("ring", 1.3), ("pinky", 1.4)] {
            assert_eq!(at(&format!("rh_{finger}_mcp_pitch")), v);
            assert!((at(&format!("rh_{finger}_dip")) - 0.89 * v).abs() < 1e-15, "{finger}");
        }
    }

    #[test]
    fn hand_describe_has_the_architecture_format() {
        let hand = builtin();
        let context = HandContext {
            root_pos: Vector3::new(0.0, 0.0, 0.6),
            wrist_offset: Vector3::new(0.0, 0.0, 0.6025),
            link_linear_damping: 50.0,
            link_angular_damping: 1.0,
            wrist_angle_limits: false,
        };
        let description = hand.describe(&context);
        let v = serde_json::to_value(&description).unwrap();
        let keys = |v: &serde_json::Value| {
            let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            k.sort();
            k
        };
        assert_eq!(
            keys(&v),
            [
                "joints",
                "link_angular_damping",
                "link_linear_damping",
                "links",
                "root_pos",
                "source",
                "wrist_offset"
            ]
        );
        assert_eq!(v["root_pos"], serde_json::json!([0.0, 0.0, 0.6]));
        assert_eq!(v["wrist_offset"], serde_json::json!([0.0, 0.0, 0.6025]));
        assert_eq!(v["links"].as_array().unwrap().len(), 18);
        let palm = &v["links"][6];
        assert_eq!(keys(palm), ["colliders", "com", "inertia", "mass", "name"]);
        assert_eq!(palm["name"], PALM_LINK);
        assert_eq!(palm["inertia"].as_array().unwrap().len(), 3);
        assert_eq!(palm["inertia"][0][1], palm["inertia"][1][0]);
        let boxc = &palm["colliders"][0];
        assert_eq!(keys(boxc), ["half_extents", "pos", "quat_xyzw", "type"]);
        assert_eq!(boxc["type"], "box");
        assert_eq!(boxc["quat_xyzw"], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
        let hull = &v["links"][7]["colliders"][0];
        assert_eq!(keys(hull), ["points", "pos", "quat_xyzw", "type"]);
        assert_eq!(hull["type"], "hull");
        assert!(hull["points"].as_array().unwrap().len() <= 32);
        let joints = v["joints"].as_array().unwrap();
        assert_eq!(joints.len(), 17);
        assert_eq!(
            keys(&joints[0]),
            [
                "armature",
                "axis",
                "child",
                "command",
                "damping",
                "friction",
                "kind",
                "limited",
                "lower",
                "max_force",
                "name",
                "parent",
                "pos",
                "quat_xyzw",
                "stiffness",
                "upper"
            ]
        );
        assert_eq!(joints[0]["kind"], "prismatic");
        assert_eq!(joints[3]["kind"], "revolute");
        // Wrist limits are not enforced without the quirk; finger limits always are.
        assert!((0..6).all(|i| joints[i]["limited"] == false) && (6..17).all(|i| joints[i]["limited"] == true));
        let quirk = hand.describe(&HandContext {
            wrist_angle_limits: true,
            ..context.clone()
        });
        let limited: Vec<bool> = quirk.joints.iter().map(|j| j.limited).collect();
        assert_eq!(&limited[..6], [false, false, false, true, true, true]);
        assert_eq!(joints[6]["name"], "rh_index_mcp_pitch");
        assert_eq!(joints[6]["command"], serde_json::json!({"action": 8}));
        assert_eq!(joints[7]["command"], serde_json::json!({"coupled": 6, "ratio": 0.89}));
        assert_eq!(joints[16]["command"], serde_json::json!({"coupled": 15, "ratio": 1.86}));
        assert_eq!(joints[0]["stiffness"], 40000.0);
        assert_eq!(joints[16]["max_force"], 500.0);
        // The index mcp origin rotation is rpy (−0.05236, 0, 0): a rotation about x, xyzw with w last.
        let q = joints[6]["quat_xyzw"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect::<Vec<_>>();
        assert!(
            (q[0] + (0.05236f64 / 2.0).sin()).abs() < 1e-15
                && q[1] == 0.0
                && q[2] == 0.0
                && (q[3] - (0.05236f64 / 2.0).cos()).abs() < 1e-15
        );
        // Round trip through JSON (serde_json's default float parsing may differ in the last bit).
        let back: HandDescription = serde_json::from_str(&serde_json::to_string(&description).unwrap()).unwrap();
        fn close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
            use serde_json::Value::*;
            match (a, b) {
                (Number(x), Number(y)) => {
                    (x.as_f64().unwrap() - y.as_f64().unwrap()).abs() <= 1e-15 * x.as_f64().unwrap().abs().max(1.0)
                }
                (Array(x), Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| close(p, q)),
                (Object(x), Object(y)) => {
                    x.len() == y.len() && x.iter().all(|(k, p)| y.get(k).is_some_and(|q| close(p, q)))
                }
                _ => a == b,
            }
        }
        assert!(close(&serde_json::to_value(&back).unwrap(), &v));
    }

    #[test]
    fn hand_missing_palm_mesh_falls_back_to_the_approximation() {
        let urdf = variant("palm", true, |t| {
            t.replacen(
                r#"<geometry><box size="#,
                r#"<geometry><mesh filename="meshes/hand_base_link.STL"/></geometry><!-- <box size="#,
                1,
            )
            .replacen("/></geometry>\n    </collision>", "/> -->\n    </collision>", 1)
        });
        let hand = HandModel::from_urdf(&urdf, &HandOptions::default()).unwrap();
        assert!(hand.palm_approximated);
        assert_o6_structure(&hand);
    }

    #[test]
    fn hand_missing_finger_mesh_is_an_error_naming_file_and_link() {
        let urdf = variant("nomesh", false, |t| {
            t.replace("<robot name", "<!-- meshes not copied -->\n<robot name")
        });
        let err = HandModel::from_urdf(&urdf, &HandOptions::default()).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::Io { .. }), "{msg}");
        assert!(
            msg.contains("meshes/index_proximal.obj")
                && msg.contains("link 'rh_index_proximal'")
                && msg.contains("not found"),
            "{msg}"
        );
        assert!(msg.contains(&urdf.display().to_string()), "{msg}");
    }

    #[test]
    fn hand_malformed_urdfs_are_errors_naming_file_and_element() {
        let cases: Vec<BadUrdf> = vec![
            (
                "xml",
                Box::new(|t| t.replacen("</robot>", "</robo>", 1)),
                &["malformed XML"],
            ),
            (
                "missing-joint",
                Box::new(|t| {
                    t.replacen(
                        r#"<joint name="rh_thumb_cmc_pitch""#,
                        r#"<joint name="rh_thumb_cmc_pitch2""#,
                        1,
                    )
                }),
                &["missing <joint name=\"rh_thumb_cmc_pitch\">", "command slot 7"],
            ),
            (
                "no-mimic",
                Box::new(|t| {
                    t.replacen(
                        r#"<mimic joint="rh_index_mcp_pitch" multiplier="0.89" offset="0.0"/>"#,
                        "",
                        1,
                    )
                }),
                &["joint 'rh_index_dip'", "nor a <mimic> joint"],
            ),
            (
                "extra-joint",
                Box::new(|t| {
                    t.replacen("</robot>", concat!(
                r#"<link name="extra"><inertial><mass value="0.001"/><inertia ixx="1e-9" iyy="1e-9" izz="1e-9"/></inertial></link>"#,
                r#"<joint name="extra_joint" type="revolute"><parent link="rh_index_distal"/><child link="extra"/><limit lower="0" upper="1"/>"#,
                r#"<mimic joint="rh_index_mcp_pitch" multiplier="0.5"/></joint></robot>"#), 1)
                }),
                &["expected 17 joints", "found 18"],
            ),
            (
                "origin",
                Box::new(|t| {
                    t.replacen(
                        r#"<origin xyz="0.0024758 0.02419 0.098779""#,
                        r#"<origin xyz="0.0024758 0.02419""#,
                        1,
                    )
                }),
                &[
                    "joint 'rh_index_mcp_pitch' <origin>",
                    "xyz=\"0.0024758 0.02419\"",
                    "3 finite numbers",
                ],
            ),
            (
                "mass",
                Box::new(|t| t.replacen(r#"<mass value="0.06740077960995"/>"#, r#"<mass value="heavy"/>"#, 1)),
                &["link 'rh_hand_base_link' <inertial> <mass>", "value=\"heavy\""],
            ),
            (
                "offset",
                Box::new(|t| {
                    t.replacen(
                        r#"multiplier="1.86" offset="0.0""#,
                        r#"multiplier="1.86" offset="0.1""#,
                        1,
                    )
                }),
                &["joint 'rh_thumb_ip' <mimic>", "offset"],
            ),
            (
                "type",
                Box::new(|t| {
                    t.replacen(
                        r#"<joint name="rh_index_dip" type="revolute""#,
                        r#"<joint name="rh_index_dip" type="continuous""#,
                        1,
                    )
                }),
                &["joint 'rh_index_dip'", "type=\"continuous\""],
            ),
            (
                "limit",
                Box::new(|t| {
                    t.replacen(
                        r#"<limit lower="0.0" upper="1.43""#,
                        r#"<limit lower="2.0" upper="1.43""#,
                        1,
                    )
                }),
                &["<limit>", "lower 2 > upper 1.43"],
            ),
            (
                "parent",
                Box::new(|t| {
                    t.replacen(
                        r#"<parent link="rh_ring_proximal"/>"#,
                        r#"<parent link="rh_ring_proximall"/>"#,
                        1,
                    )
                }),
                &[
                    "joint 'rh_ring_dip'",
                    "<parent link=\"rh_ring_proximall\"> names no <link>",
                ],
            ),
            (
                "wrist-kind",
                Box::new(|t| {
                    t.replacen(
                        r#"<joint name="virtual_joint_y" type="prismatic""#,
                        r#"<joint name="virtual_joint_y" type="revolute""#,
                        1,
                    )
                }),
                &["virtual wrist chain", "'virtual_joint_y'"],
            ),
            (
                "inertial",
                Box::new(|t| {
                    t.replacen("<inertial>", "<inertia_missing>", 1)
                        .replacen("</inertial>", "</inertia_missing>", 1)
                }),
                &["link 'right_hand_base'", "missing <inertial>"],
            ),
            (
                "inertia",
                Box::new(|t| {
                    t.replacen(
                        r#"ixx="0.0001" ixy="0.0" ixz="0.0" iyy="0.0001""#,
                        r#"ixx="0.0003" ixy="0.0" ixz="0.0" iyy="0.0001""#,
                        1,
                    )
                }),
                &["link 'right_hand_base' <inertial> <inertia>", "not a physical inertia"],
            ),
        ];
        for (tag, edit, needles) in cases {
            let urdf = variant(tag, true, |t| edit(t));
            let msg = load_err(&urdf);
            assert!(msg.starts_with(&urdf.display().to_string()), "{tag}: {msg}");
            for needle in needles {
                assert!(msg.contains(needle), "{tag}: '{needle}' not in: {msg}");
            }
        }
        let msg = load_err(Path::new("/nonexistent/hand.urdf"));
        assert!(
            msg.contains("/nonexistent/hand.urdf") && msg.contains("cannot read"),
            "{msg}"
        );
    }

    #[test]
    fn hand_validate_catches_hand_edited_models() {
        let hand = builtin();
        assert!(hand.validate().is_ok());
        let mut chained = hand.clone();
        chained.joints[7].command = JointCommand::Coupled { joint: 9, ratio: 0.5 }; // 9 = rh_middle_dip, itself coupled
        let msg = chained.validate().unwrap_err().to_string();
        assert!(
            msg.starts_with("joints[7] (rh_index_dip)") && msg.contains("Action"),
            "{msg}"
        );
        let mut twice = hand.clone();
        twice.joints[8].command = JointCommand::Action(8);
        let msg = twice.validate().unwrap_err().to_string();
        assert!(
            msg.starts_with("joints[8] (rh_middle_mcp_pitch)") && msg.contains("slot 8"),
            "{msg}"
        );
        let mut reordered = hand.clone();
        reordered.joints.swap(7, 8);
        assert!(
            reordered
                .validate()
                .unwrap_err()
                .to_string()
                .contains("child link i + 1")
        );
        let mut short = hand;
        short.joints.pop();
        assert!(short.validate().unwrap_err().to_string().starts_with("joints:"));
    }

    #[test]
    fn hand_options_are_validated() {
        let bad = [
            (
                HandOptions {
                    hull_budget: 3,
                    ..Default::default()
                },
                "hull_budget",
            ),
            (
                HandOptions {
                    wrist_drive: Drive {
                        stiffness: -1.0,
                        ..Drive::CHALLENGE_WRIST
                    },
                    ..Default::default()
                },
                "wrist_drive.stiffness",
            ),
            (
                HandOptions {
                    finger_drive: Drive {
                        armature: f64::NAN,
                        ..Drive::CHALLENGE_FINGER
                    },
                    ..Default::default()
                },
                "finger_drive.armature",
            ),
            (
                HandOptions {
                    massless_link_mass: 0.0,
                    ..Default::default()
                },
                "massless_link_mass",
            ),
        ];
        for (options, field) in bad {
            let msg = HandModel::from_urdf(builtin_urdf(), &options).unwrap_err().to_string();
            assert!(msg.starts_with(&format!("{field}:")), "{msg}");
        }
        let json: HandOptions = serde_json::from_str(
            r#"{"hull_budget": 16, "finger_drive": {"stiffness": 1, "damping": 2, "max_force": 3, "armature": 0.001}}"#,
        )
        .unwrap();
        assert_eq!(
            (json.hull_budget, json.finger_drive.armature, json.wrist_drive),
            (16, 0.001, Drive::CHALLENGE_WRIST)
        );
        assert!(serde_json::from_str::<HandOptions>(r#"{"hull_budjet": 16}"#).is_err());
    }

    #[test]
    fn hand_options_set_budget_drives_armature_and_virtual_mass() {
        let options = HandOptions {
            hull_budget: 8,
            wrist_drive: Drive {
                armature: 0.01,
                ..Drive::CHALLENGE_WRIST
            },
            finger_drive: Drive {
                armature: 0.001,
                ..Drive::CHALLENGE_FINGER
            },
            massless_link_mass: 2e-3,
        };
        let hand = HandModel::from_urdf(builtin_urdf(), &options).unwrap();
        let default = builtin();
        for (l, d) in hand.links.iter().zip(&default.links).skip(7) {
            let (ColliderShape::ConvexHull { points }, ColliderShape::ConvexHull { points: all }) =
                (&l.colliders[0].shape, &d.colliders[0].shape)
            else {
                unreachable!()
            };
            assert!(
                points.len() <= 8 && points.iter().all(|p| all.contains(p)),
                "{}",
                l.name
            );
        }
        assert!(hand.joints[..6].iter().all(|j| j.drive.armature == 0.01));
        assert!(hand.joints[6..].iter().all(|j| j.drive.armature == 0.001));
        assert!(hand.links[..6].iter().all(|l| l.mass == 2e-3));
    }

    #[test]
    fn hand_primitive_geometry_and_inertial_frames() {
        // Palm: a z-cylinder instead of the box, plus a sphere; the inertial rotated by yaw 90°.
        let urdf = variant("prims", true, |t| {
            t.replacen(
                r#"<geometry><box size="0.01874124686308887 0.060943965284348145 0.07473889559103973"/></geometry>"#,
                r#"<geometry><cylinder radius="0.01" length="0.04"/></geometry></collision><collision><origin xyz="0 0 0.1"/><geometry><sphere radius="0.005"/></geometry>"#,
                1,
            )
            .replacen(
                r#"<origin xyz="-0.00160320773490556 0.000358462699237561 0.0538002704027215" rpy="0.0 0.0 0.0"/>"#,
                r#"<origin xyz="-0.00160320773490556 0.000358462699237561 0.0538002704027215" rpy="0 0 1.5707963267948966"/>"#,
                1,
            )
        });
        let hand = HandModel::from_urdf(&urdf, &HandOptions::default()).unwrap();
        let palm = &hand.links[6];
        assert_eq!(palm.colliders.len(), 2);
        let ColliderShape::ConvexHull { points } = &palm.colliders[0].shape else {
            panic!("{:?}", palm.colliders[0].shape)
        };
        assert_eq!(points.len(), 2 * CYLINDER_SIDES);
        for p in points {
            assert!(((p.x * p.x + p.y * p.y).sqrt() - 0.01).abs() < 1e-15 && (p.z.abs() - 0.02).abs() < 1e-15);
        }
        assert_eq!(palm.colliders[1].shape, ColliderShape::Sphere { radius: 0.005 });
        assert_eq!(palm.colliders[1].pose.translation.vector, Vector3::new(0.0, 0.0, 0.1));
        // Inertia rotated by Rz(90°): I_xx and I_yy swap, I_xy flips sign.
        let base = &builtin().links[6].inertia;
        assert!(
            (palm.inertia[(0, 0)] - base[(1, 1)]).abs() < 1e-18 && (palm.inertia[(1, 1)] - base[(0, 0)]).abs() < 1e-18
        );
        assert!(
            (palm.inertia[(0, 1)] + base[(0, 1)]).abs() < 1e-18 && (palm.inertia[(2, 2)] - base[(2, 2)]).abs() < 1e-18
        );
    }

    #[test]
    fn hand_palm_box_is_inertia_equivalent() {
        let Collider {
            pose,
            shape: ColliderShape::Cuboid { half_extents },
        } = palm_approximation()
        else {
            unreachable!()
        };
        let size = half_extents * 2.0;
        // 1.87 × 6.09 × 7.47 cm (fidelity-notes.md).
        assert!(
            (size - Vector3::new(0.0187, 0.0609, 0.0747)).abs().max() < 5e-5,
            "{size}"
        );
        assert_eq!(pose.translation.vector, Vector3::from(PALM_COM));
        // The box's own inertia reproduces the base link's inertia diagonal.
        let (a, b, c) = (size.x, size.y, size.z);
        let inertia = Vector3::new(b * b + c * c, a * a + c * c, a * a + b * b) * (PALM_MASS / 12.0);
        assert!((inertia - Vector3::from(PALM_INERTIA_DIAG)).norm() < 1e-15);
        assert!(
            inertia_equivalent_box(1.0, &Vector3::new(1.0, 0.1, 0.1))
                .unwrap_err()
                .to_string()
                .starts_with("principal_inertia:")
        );
        assert!(
            inertia_equivalent_box(0.0, &Vector3::new(1.0, 1.0, 1.0))
                .unwrap_err()
                .to_string()
                .starts_with("mass:")
        );
    }

    #[test]
    fn hand_mesh_paths_resolve_like_ros() {
        let urdf = Path::new("/data/o6/right/hand.urdf");
        assert_eq!(
            resolve_mesh_path(urdf, "meshes/a.STL"),
            Path::new("/data/o6/right/meshes/a.STL")
        );
        assert_eq!(
            resolve_mesh_path(urdf, "package://linkerhand/meshes/a.STL"),
            Path::new("/data/o6/right/meshes/a.STL")
        );
        assert_eq!(resolve_mesh_path(urdf, "file:///abs/a.obj"), Path::new("/abs/a.obj"));
        assert_eq!(resolve_mesh_path(urdf, "/abs/a.obj"), Path::new("/abs/a.obj"));
    }
}
