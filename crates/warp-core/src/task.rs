//! The challenge task as data: [`TaskConfig`] holds every physics and task constant, each named once with
//! its source, the two physics profiles and their quirks, and the success / held criteria.
//!
//! Sources: `task-spec.md` (the Isaac Gym task, "§n" below), `method.md` (the project's outcomes),
//! `rapier-notes.md` (rapier traps, "R n"). Constants that are ours (contact tuning, divergence
//! thresholds) say so and say why.
//!
//! **Profiles.** One engine, two readings of the challenge:
//! - `physical` (default): friction on every object piece, inertia consistent with the mass, no wrist
//!   angle limits (the warp keeps Euler continuity, `method.md` §2, so plans may leave ±π).
//! - `challenge`: Isaac Gym's quirks, each a named bool in [`Quirks`] (friction on the first convex piece
//!   only, the density-1000 inertia kept when the mass is set, the virtual revolute joints limited to ±π).
//!
//! A profile chooses the defaults of [`Quirks`]; every one can still be overridden by name. `challenge`
//! also holds its grasps at the surface ([`SURFACE_CONTACT_FREQUENCY`], [`SURFACE_FINGER_EFFORT`]): the
//! setting, chosen on half A of the labelled replays, under which rapier predicts Isaac's failures as well
//! as its successes. Both profiles share the rest, including what rapier needs that Isaac does not (finger
//! armature [`FINGER_ARMATURE`], the other [`ContactConfig`] fields, [`SolverConfig`]).
//!
//! **Overrides** ([`TaskConfig::from_json`]): a JSON object such as
//! `{"profile": "challenge", "contact": {"natural_frequency": 300}}` is merged over the profile's
//! defaults. Unknown sections or fields are errors naming them (`#[serde(deny_unknown_fields)]`).

use nalgebra::{Point3, Vector3};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::error::{Error, Result};
use crate::hand::{Drive, HandOptions};

/// Armature (kg, kg·m²) of the 6 virtual wrist joints (ours; Isaac uses 0): without it a finger that wedges
/// the object against the table can throw the light wrist chain (docs/fidelity.md, "Where the engine's
/// defaults come from"). rapier-notes R8 recommends the same 0.01 on the wrist hinges of the MuJoCo
/// cross-check.
pub const WRIST_ARMATURE: f64 = 0.01;

/// Armature (kg·m²) of the finger joints, both profiles (ours; Isaac's fingers have none). A geared finger
/// servo reflects rotor inertia × ratio² onto its joint, of this order (inference; the O6's motor data are
/// not public), and rapier-notes R8 puts the same 0.001 on the MuJoCo fingers. Rapier needs it where PhysX
/// does not: its contact spring and push-back capacity scale with the effective mass, so a bare 1.4–12 g
/// finger link sinks deeper into the object (`tests/engine_contact.rs`), and with friction in the push-out
/// pass ([`ContactConfig::friction_in_bias_pass`]) bare links chatter until they diverge.
pub const FINGER_ARMATURE: f64 = 0.001;

/// Natural frequency (Hz) of every contact in `challenge`, hand–object and object–table (ours; `physical`
/// keeps [`ContactConfig::default`]'s 120 Hz). Isaac's contacts are rigid (isaac-physx.md §2); rapier's are
/// springs whose stiffness scales with the effective mass. At 120 Hz the saturated fingers wedge the object
/// ≈ 1 cm deep and hold whatever the friction; at 2000 Hz rapier's sweeps no longer converge on a squeezed
/// 20 g body and throw it. 600 Hz with [`SURFACE_FINGER_EFFORT`] holds the fingers at the surface (0.1 mm
/// deep) and best predicts Isaac's labels on half A (docs/fidelity.md, "Surface contacts at a 20 N·m
/// effort").
pub const SURFACE_CONTACT_FREQUENCY: f64 = 600.0;

/// Finger effort limit (N·m) in `challenge` (ours; Isaac's is 500 N·m, [`Drive::CHALLENGE_FINGER`], kept in
/// `physical`). Rapier's contacts cannot resist a 500 N·m finger at the surface (4.6 mm deep at 600 Hz, 1.7 mm
/// at 50 N·m). From 1 to 20 N·m the effort leaves the prediction of Isaac's labels where it is; at 1 N·m (a
/// ≈ 14 N fingertip force) the closing fingers are stopped by the object as Isaac's are instead of pushing it
/// ahead of them, stay at its surface, and the object's mass and friction decide whether the grasp holds
/// (docs/fidelity.md, "A 1 N·m grip").
pub const SURFACE_FINGER_EFFORT: f64 = 1.0;

/// The two readings of the challenge's physics (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    #[default]
    Physical,
    Challenge,
}

impl Profile {
    /// Every profile, in the order the tools list them.
    pub const ALL: [Profile; 2] = [Profile::Physical, Profile::Challenge];

    /// The name a config's `"profile"` gives it.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Physical => "physical",
            Profile::Challenge => "challenge",
        }
    }
}

/// Time stepping and the reset protocol (§1, §6, §12.4–5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// One physics step: Isaac's dt 1/60 with 2 substeps (§1).
    pub physics_dt: f64,
    /// Physics steps per control step: `controlFrequencyInv` 3 × 2 substeps (§1, §12.4).
    pub steps_per_control: usize,
    /// Physics steps between setting the hand to its reset pose and placing the object: one
    /// `gym.simulate` (`sync_hand_before_object_reset`, §6 step 3).
    pub steps_before_object: usize,
    /// Warm-up physics steps holding the reset targets: 60 `gym.simulate` calls, 1 s (§6 step 6).
    pub warmup_steps: usize,
}

impl Default for Timing {
    fn default() -> Self {
        Timing {
            physics_dt: 1.0 / 120.0,
            steps_per_control: 6,
            steps_before_object: 2,
            warmup_steps: 120,
        }
    }
}

/// The static scene (§2, §5.4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Gravity magnitude along −z (§1).
    pub gravity: f64,
    /// The hand's fixed root `right_hand_base` (§2 `hand_root_pos`).
    pub hand_root: [f64; 3],
    /// Added to the wrist z target every step (`o6_wrist_z_offset`, §4).
    pub wrist_z_offset: f64,
    /// Table box size (x, y, z); it stands on the ground centred at (0, 0, z/2), so its top is at z (§2).
    /// The challenge's table is a free 600 kg box; ours is fixed, which §12.1 calls practically the same
    /// (the object cannot move a 600 kg box) and which saves a body and its ground contact.
    pub table_size: [f64; 3],
    /// Table friction, set on its one shape (§5.4).
    pub table_friction: f64,
    /// Ground plane friction: Isaac's default `PlaneParams` (§2).
    pub ground_friction: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            gravity: 9.81,
            hand_root: [0.0, 0.0, 0.6],
            wrist_z_offset: 0.0025,
            table_size: [1.0, 1.0, 0.6],
            table_friction: 1.0,
            ground_friction: 1.0,
        }
    }
}

impl SceneConfig {
    /// z of the table top.
    pub fn table_top(&self) -> f64 {
        self.table_size[2]
    }
    /// The hand base origin for the wrist command (x, y, z): (x, y, z) + root + (0, 0, wrist_z_offset)
    /// (§2: c = (0, 0, 0.6025)).
    pub fn wrist_offset(&self) -> Vector3<f64> {
        Vector3::new(
            self.hand_root[0],
            self.hand_root[1],
            self.hand_root[2] + self.wrist_z_offset,
        )
    }
}

/// Object defaults and placement (§5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObjectConfig {
    /// Easy-track mass, kg (`obj_mass`, §5.2).
    pub default_mass: f64,
    /// Easy-track friction (`obj_friction`, §5.2).
    pub default_friction: f64,
    /// Friction of the pieces after the first when [`Quirks::friction_first_piece_only`] is on: Isaac's
    /// default shape friction (§5.2, believed 1.0).
    pub other_pieces_friction: f64,
    /// Density the challenge's inertia comes from, kg/m³ (Isaac's default, §5.1).
    pub density: f64,
    /// Spawn gap between the object's lowest surface sample and the table top (§5.3).
    pub spawn_clearance: f64,
    /// Largest vertex count of an object piece's collision hull; larger CoACD pieces (up to ~1150
    /// vertices) are simplified at registration (`mesh::ConvexHull::simplified`, shrink only). Ours:
    /// rapier's support maps scan every vertex (rapier-notes §6, "keep hulls at 32–64 vertices").
    pub hull_budget: usize,
    /// Angular damping of the object body, 1/s, under [`Quirks::object_asset_damping`]: Isaac Gym's
    /// `AssetOptions.angular_damping` default, kept by the task (isaac-physx.md §1 "Assets").
    pub angular_damping: f64,
    /// Largest object angular speed, rad/s, under [`Quirks::object_asset_damping`]: Isaac Gym's
    /// `AssetOptions.max_angular_velocity` default (isaac-physx.md §1). PhysX clamps the body's angular
    /// velocity to it every step; rapier has no such clamp, so the scene applies it after each step.
    pub max_angular_velocity: f64,
}

impl Default for ObjectConfig {
    fn default() -> Self {
        ObjectConfig {
            default_mass: 0.02,
            default_friction: 20.0,
            other_pieces_friction: 1.0,
            density: 1000.0,
            spawn_clearance: 0.005,
            hull_budget: 64,
            angular_damping: 0.5,
            max_angular_velocity: 64.0,
        }
    }
}

/// Success (§8) and held (`method.md` §3) criteria.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Criteria {
    /// The goal point: 0.30 m above the table-top centre (§8).
    pub goal: [f64; 3],
    /// The latch sets when the object origin is within this distance of the goal (§8) ...
    pub goal_radius: f64,
    /// ... or when its z reaches the goal's z (§8).
    pub goal_height_rule: bool,
    /// The latch is cleared while the object is outside |x| ≤ this, |y| ≤ this (§8) ...
    pub in_box_half_xy: f64,
    /// ... or z ≥ this (§8).
    pub in_box_z_max: f64,
    /// Held: at plan end the object origin is at least this far above its settled height (`method.md` §3) ...
    pub held_min_lift: f64,
    /// ... and within this distance of a hand collider. Isaac's contact offset (§1), the distance at
    /// which PhysX makes contacts.
    pub touch_distance: f64,
}

impl Default for Criteria {
    fn default() -> Self {
        Criteria {
            goal: [0.0, 0.0, 0.9],
            goal_radius: 0.12,
            goal_height_rule: true,
            in_box_half_xy: 1.5,
            in_box_z_max: 2.0,
            held_min_lift: 0.20,
            touch_distance: 0.002,
        }
    }
}

impl Criteria {
    /// One update of the challenge's success flag (§8): set when near the goal (or above it), then
    /// multiplied by `in_box`, every control step.
    pub fn update_latch(&self, latched: bool, pos: &Point3<f64>) -> bool {
        let goal = Point3::from(self.goal);
        let reached = (pos - goal).norm() <= self.goal_radius || (self.goal_height_rule && pos.z >= goal.z);
        let in_box =
            pos.x.abs() <= self.in_box_half_xy && pos.y.abs() <= self.in_box_half_xy && pos.z < self.in_box_z_max;
        (latched || reached) && in_box
    }

    /// Held at plan end (`method.md` §3).
    pub fn held(&self, lift: f64, touching_hand: bool) -> bool {
        lift >= self.held_min_lift && touching_hand
    }
}

/// The hand's task-level settings (§3, §4). Gains and limits come from the hand model (its URDF).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HandConfig {
    /// Link linear damping, 1/s (AssetOptions `linear_damping`, §3.1).
    pub link_linear_damping: f64,
    /// Link angular damping, 1/s (AssetOptions `angular_damping`, §3.1).
    pub link_angular_damping: f64,
    /// Friction of every hand collider: never set by the task, Isaac's default (§3.1, believed 1.0).
    pub friction: f64,
    /// Virtual-joint targets are clamped to ±this (`o6_hand_dof_lower/upper_limits`, §3.2, §4); finger
    /// targets are clamped to their URDF limits.
    pub wrist_target_limit: f64,
}

impl Default for HandConfig {
    fn default() -> Self {
        HandConfig {
            link_linear_damping: 50.0,
            link_angular_damping: 1.0,
            friction: 1.0,
            wrist_target_limit: 10.0,
        }
    }
}

/// How two friction coefficients combine (rapier `CoefficientCombineRule`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrictionCombine {
    Average,
    Min,
    Multiply,
    Max,
    GeometricMean,
}

impl FrictionCombine {
    /// The pair's coefficient under this rule: what rapier computes for two colliders, and what the MuJoCo
    /// cross-check puts on an explicit contact pair.
    pub fn combine(self, a: f64, b: f64) -> f64 {
        match self {
            FrictionCombine::Average => 0.5 * (a + b),
            FrictionCombine::Min => a.min(b),
            FrictionCombine::Multiply => a * b,
            FrictionCombine::Max => a.max(b),
            FrictionCombine::GeometricMean => (a * b).sqrt(),
        }
    }
}

/// Contact model (ours: rapier's contacts are soft, R3). Measured by `tests/engine_contact.rs` and by
/// open-loop GraspM3 replays of trajectories Isaac Gym lifted (the numbers in the fields' docs).
///
/// Rapier's contact is a spring whose stiffness scales with the pair's effective mass, and a penetrating
/// contact pushes back at most at `max_corrective_velocity`. At rest that caps one contact's normal force
/// at F_max = m_eff · v_max / (c · h) (c: the softness' CFM coefficient, h: the substep): ≈ 76 N for the
/// 20 g box against heavy pads at 120 Hz, a few N against a bare finger link. Under `physical`'s 500 N·m
/// finger drives the fingers therefore sink ~1 cm into the object (as in MuJoCo, fidelity-notes.md), held
/// there by friction in the push-out pass ([`ContactConfig::friction_in_bias_pass`]); stiffer or
/// faster-correcting contacts instead let the kN-scale squeeze squirt the 20 g object out of the hand, which
/// is why `challenge` stiffens the contacts only together with a lower effort ([`SURFACE_FINGER_EFFORT`]).
/// Where each default comes from, with its measurements: docs/fidelity.md, "Where the engine's defaults
/// come from".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactConfig {
    /// Natural frequency (Hz) of dynamic–dynamic contacts (hand–object). Rapier's default 30 Hz lets a
    /// 10 N squeeze sink the 20 g box centimetres deep; 120 Hz keeps it under 1 mm (`tests/engine_contact.rs`)
    /// and, with 500 N·m fingers, reproduced Isaac's replay successes best.
    pub natural_frequency: f64,
    /// Damping ratio of dynamic–dynamic contacts.
    pub damping_ratio: f64,
    /// Natural frequency (Hz) of contacts with fixed bodies (object–table, object–ground).
    pub static_natural_frequency: f64,
    /// Damping ratio of contacts with fixed bodies.
    pub static_damping_ratio: f64,
    /// Friction combine rule. `max` matches MuJoCo (element-wise max, the cross-check engine); PhysX,
    /// i.e. Isaac, averages (§3.1, believed), which would turn 20 and 1 into 10.5.
    pub friction_combine: FrictionCombine,
    /// Rapier's contact recycling (reuses contact points while bodies barely move). Off: stale points
    /// under-report penetration (R6).
    pub recycling: bool,
    /// Speculative contact distance, m: Isaac's `contact_offset` (§1). Rapier's default 2 cm makes many
    /// needless pairs around a 5 cm object, and replayed Isaac's successes worse.
    pub prediction_distance: f64,
    /// Cap on the penetration push-out velocity, m/s (rapier's default 3; Isaac's
    /// `max_depenetration_velocity` is 1000, §1). Faster push-outs shoot squeezed objects out of the hand,
    /// slower ones let the fingers sink; it also sets F_max (struct docs).
    pub max_corrective_velocity: f64,
    /// Rapier's friction model. `simplified` (rapier's default) solves one friction constraint per group
    /// of 4 manifold points plus a twist constraint; `coulomb` one per point, which replayed the labelled
    /// trajectories no differently in more time.
    pub friction_model: FrictionModelChoice,
    /// Solve friction in the biased (penetration push-out) pass of each substep too (rapier's
    /// `friction_in_bias_pass`; rapier's default is off, for tall stacks). Off, the push-out of the fingers
    /// that close inside the object (the demos close them ≈1.2 cm inside) slides the object through the
    /// grasp without friction.
    pub friction_in_bias_pass: bool,
    /// Persistent friction anchors on hand–object contacts ([`crate::anchors`]): a sticking contact keeps
    /// its two material points and its friction rows pull them back together, as PhysX's friction patches
    /// do (isaac-physx.md §2 "Persistence"); rapier's own anchors are refreshed every step.
    pub friction_anchors: bool,
    /// Tangential drift, m, beyond which an anchored contact re-anchors: PhysX's `correlation_distance`
    /// default kept by Isaac (isaac-physx.md §1).
    pub anchor_break_distance: f64,
    /// A contact whose last friction impulse reached this fraction of its Coulomb limit (μ × its normal
    /// impulse) is slipping and re-anchors, as a PhysX patch breaks when its friction saturates
    /// (isaac-physx.md §2 "Limit"). Ours: just below 1, so rounding of a saturated impulse still counts.
    pub anchor_slip_ratio: f64,
    /// Regularised friction on hand–object contacts ([`crate::friction`]), m/s of slip per N of friction
    /// force; 0 = off. MuJoCo's soft friction behaves so (isaac-physx.md §5 (b), lead H1). Exclusive with
    /// [`Self::friction_anchors`] (an anchor would pull the creep back).
    pub friction_creep: f64,
    /// Patch reduction on hand–object manifolds ([`crate::friction`]): at most this many solver contacts
    /// each, the farthest apart (0: rapier's, up to 4 per manifold). PhysX's friction patch has ≤ 2 anchors
    /// (isaac-physx.md §2, lead H4); a contact removed here carries neither friction nor normal force.
    pub patch_contacts: usize,
    /// Below this spread, m, a reduced manifold keeps one contact (PhysX: one anchor within its 2.5 cm
    /// `correlation_distance`, §1), which resists no twist about the normal.
    pub patch_merge_distance: f64,
    /// Hard object contacts ([`crate::projection`]): after each step the hand (on its joint coordinates)
    /// and the object are projected out of each other, and the object out of the table and the ground, to
    /// `projection_slop`, weighted by their inverse masses, so driven fingers stall at the surface as
    /// PhysX's hard contacts make them (isaac-physx.md §3, §5 (c)) instead of sinking into rapier's soft,
    /// mass-scaled contacts.
    pub surface_projection: bool,
    /// Penetration the projection leaves, m (keeps rapier's contact, and its friction, alive).
    pub projection_slop: f64,
    /// Gauss–Seidel sweeps of the projection.
    pub projection_iterations: usize,
    /// The projection also changes the velocities by its displacement over the step (position-based
    /// dynamics' velocity update): the approach that made the penetration is removed with it.
    pub projection_velocity: bool,
}

/// Rapier's friction model (`FrictionModel`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrictionModelChoice {
    Simplified,
    Coulomb,
}

impl Default for ContactConfig {
    fn default() -> Self {
        ContactConfig {
            natural_frequency: 120.0,
            damping_ratio: 1.0,
            static_natural_frequency: 120.0,
            static_damping_ratio: 1.0,
            friction_combine: FrictionCombine::Max,
            recycling: false,
            prediction_distance: 0.002,
            max_corrective_velocity: 1.0,
            friction_model: FrictionModelChoice::Simplified,
            friction_in_bias_pass: true,
            friction_anchors: false,
            anchor_break_distance: 0.025,
            anchor_slip_ratio: 0.99,
            friction_creep: 0.0,
            patch_contacts: 0,
            patch_merge_distance: 0.0,
            surface_projection: false,
            projection_slop: 0.0005,
            projection_iterations: 64,
            projection_velocity: false,
        }
    }
}

/// Rapier's solver (ours). Isaac's TGS runs 8 position / 0 velocity iterations (§1); rapier's TGS-soft
/// equivalent is its substep count, each substep running `pgs_iterations` Gauss–Seidel sweeps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverConfig {
    /// Rapier `num_solver_iterations`: solver substeps per physics step. The multibody's mass matrix is
    /// rebuilt every substep, so few substeps with many sweeps each are cheaper than the reverse; 2 × 32
    /// replayed Isaac's labels best of those tried, and 1 substep diverges more often.
    pub substeps: usize,
    /// Rapier `num_internal_pgs_iterations` per substep (rapier's default 1). The stiff drives, the light
    /// fingers and the contacts form a system one sweep does not converge: with 1 no Isaac-lifted
    /// trajectory was lifted, with 16 (× 4 substeps) most were.
    pub pgs_iterations: usize,
    /// Rapier `num_internal_stabilization_iterations` per substep.
    pub stabilization_iterations: usize,
    /// Extra substeps for the object's island (rapier `additional_solver_iterations`).
    pub object_additional_iterations: usize,
}

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig {
            substeps: 2,
            pgs_iterations: 32,
            stabilization_iterations: 1,
            object_additional_iterations: 0,
        }
    }
}

/// When an episode counts as diverged (ours). Far above anything a grasp does: Isaac's fingers peak at
/// 10–29 rad/s (§3.3) and the wrist lifts at 0.17 m/s (§7.2). Rapier caps body speeds at 400 m/s
/// (`normalized_max_linear_velocity`), so linear thresholds must stay below that to ever fire; fingers
/// chattering against an object under the 500 N·m drives briefly reach ~300 rad/s without anything
/// going wrong, so the revolute threshold sits well above that.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DivergenceConfig {
    /// Largest object linear speed, m/s.
    pub max_object_speed: f64,
    /// Largest object angular speed, rad/s.
    pub max_object_angular_speed: f64,
    /// Largest speed of a prismatic (wrist) joint, m/s.
    pub max_prismatic_speed: f64,
    /// Largest speed of a revolute joint, rad/s.
    pub max_revolute_speed: f64,
}

impl Default for DivergenceConfig {
    fn default() -> Self {
        DivergenceConfig {
            max_object_speed: 50.0,
            max_object_angular_speed: 2000.0,
            max_prismatic_speed: 50.0,
            max_revolute_speed: 2000.0,
        }
    }
}

/// Isaac Gym's behaviours that a physical engine would not have, each a switch. The profile sets their
/// defaults (all on for `challenge`, as listed per field for `physical`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quirks {
    /// Friction only on the first convex piece, the others keep [`ObjectConfig::other_pieces_friction`]
    /// (`object_shape_props[0]`, §5.2). Physical: off.
    pub friction_first_piece_only: bool,
    /// Keep the density-1000 inertia when the mass is set (`recomputeInertia=False`, §5.2); the inertia is
    /// then 5–50× that of a uniform 20 g body. Physical: off (inertia scaled to the mass).
    pub keep_density_inertia: bool,
    /// Clip every drive at its effort limit (`wrist_effort` 1000, `finger_effort` 500, §3.3). On in both
    /// profiles: without it the drives are unbounded, which is less physical, not more.
    pub drive_effort_limits: bool,
    /// Limit the virtual revolute joints to their URDF ±π (the PhysX DOF limits, §3.2). Physical: off
    /// (`method.md` §2: the engine's virtual rotary joints are unlimited; plans keep Euler continuity).
    pub wrist_angle_limits: bool,
    /// Isaac Gym's default object asset damping: angular damping [`ObjectConfig::angular_damping`] and the
    /// spin cap [`ObjectConfig::max_angular_velocity`] (isaac-physx.md §1, kept by the task). Physical: off
    /// (a grasped object in air has neither).
    pub object_asset_damping: bool,
    /// PhysX makes contacts within the **sum** of both shapes' `contact_offset` (isaac-physx.md §1: 2 × 2 mm
    /// per pair); rapier's prediction distance is per pair, so this doubles
    /// [`ContactConfig::prediction_distance`]. Physical: off.
    pub contact_offset_per_shape: bool,
}

impl Quirks {
    /// The quirk defaults of a profile.
    pub fn of(profile: Profile) -> Quirks {
        let isaac = profile == Profile::Challenge;
        Quirks {
            friction_first_piece_only: isaac,
            keep_density_inertia: isaac,
            drive_effort_limits: true,
            wrist_angle_limits: isaac,
            object_asset_damping: isaac,
            contact_offset_per_shape: isaac,
        }
    }
}

impl Default for Quirks {
    fn default() -> Self {
        Quirks::of(Profile::default())
    }
}

/// The early termination of an episode once its outcome is decided (ours; `rollout(..., early_stop=True)`).
///
/// Rule: stop after the control step at which the object lies **at rest out of the hand's reach for the
/// rest of the plan**: its speed is below `rest_speed` and its angular speed below `rest_angular_speed`,
/// and along the rest of the plan (the links' present positions, then their positions under every
/// remaining frame's targets, joined by straight segments) no hand link's bounding sphere comes within
/// `reach_margin` of the object's bounding sphere; this has held for `quiet_steps` consecutive control
/// steps. Nothing else moves in the scene, so the object stays where it lies: the success latch keeps its
/// value (it could only change by the object moving), and `held` is false (the object does not touch the
/// hand). `reach_margin` covers how far the links may stray from their targets' positions (tracking lag
/// and the path between two frames); `tests/engine_batch.rs` compares the rule with full-length episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EarlyStop {
    /// Speed below which the object is at rest, m/s.
    pub rest_speed: f64,
    /// Angular speed below which the object is at rest, rad/s.
    pub rest_angular_speed: f64,
    /// Clearance kept between the object's and every link's bounding sphere along the rest of the plan, m.
    pub reach_margin: f64,
    /// Consecutive control steps the rule must hold.
    pub quiet_steps: usize,
}

impl Default for EarlyStop {
    fn default() -> Self {
        EarlyStop {
            rest_speed: 0.01,
            rest_angular_speed: 0.1,
            reach_margin: 0.03,
            quiet_steps: 3,
        }
    }
}

/// Every constant of the simulated task (module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    pub profile: Profile,
    pub timing: Timing,
    pub scene: SceneConfig,
    pub object: ObjectConfig,
    pub criteria: Criteria,
    pub hand: HandConfig,
    /// How the hand model is built from its URDF: drives (task-spec §3.3), hull budget, massless links.
    pub hand_model: HandOptions,
    pub contact: ContactConfig,
    pub solver: SolverConfig,
    pub divergence: DivergenceConfig,
    pub quirks: Quirks,
    pub early_stop: EarlyStop,
}

impl Default for TaskConfig {
    fn default() -> Self {
        TaskConfig::for_profile(Profile::default())
    }
}

/// Merges `over` into `base`: objects key by key (recursively), anything else replaces.
fn merge(base: &mut Value, over: Value) {
    match (base, over) {
        (Value::Object(b), Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

fn section<T: DeserializeOwned>(map: &mut Map<String, Value>, key: &str) -> Result<T> {
    let v = map
        .remove(key)
        .expect("every section is present in the merged defaults");
    serde_json::from_value(v).map_err(|e| Error::arg(format!("config.{key}"), e.to_string()))
}

impl TaskConfig {
    /// The defaults of `profile`.
    pub fn for_profile(profile: Profile) -> TaskConfig {
        let surface = profile == Profile::Challenge;
        let finger_drive = HandOptions::default().finger_drive;
        let contact = ContactConfig::default();
        TaskConfig {
            profile,
            timing: Timing::default(),
            scene: SceneConfig::default(),
            object: ObjectConfig::default(),
            criteria: Criteria::default(),
            hand: HandConfig::default(),
            hand_model: HandOptions {
                wrist_drive: Drive {
                    armature: WRIST_ARMATURE,
                    ..HandOptions::default().wrist_drive
                },
                finger_drive: Drive {
                    armature: FINGER_ARMATURE,
                    max_force: if surface {
                        SURFACE_FINGER_EFFORT
                    } else {
                        finger_drive.max_force
                    },
                    ..finger_drive
                },
                ..HandOptions::default()
            },
            contact: if surface {
                ContactConfig {
                    natural_frequency: SURFACE_CONTACT_FREQUENCY,
                    static_natural_frequency: SURFACE_CONTACT_FREQUENCY,
                    ..contact
                }
            } else {
                contact
            },
            solver: SolverConfig::default(),
            divergence: DivergenceConfig::default(),
            quirks: Quirks::of(profile),
            early_stop: EarlyStop::default(),
        }
    }

    /// The configuration from JSON overrides (module docs): `"profile"` picks the defaults, every other key
    /// overrides a section's fields. Errors name the section and field (`config.contact: unknown field ...`).
    pub fn from_json(json: &str) -> Result<TaskConfig> {
        let over: Value = serde_json::from_str(if json.trim().is_empty() { "{}" } else { json })
            .map_err(|e| Error::arg("config", format!("not valid JSON: {e}")))?;
        let Value::Object(mut over) = over else {
            return Err(Error::arg(
                "config",
                "must be a JSON object of overrides, e.g. {\"profile\": \"challenge\"}",
            ));
        };
        let profile: Profile = match over.remove("profile") {
            None => Profile::default(),
            Some(p) => serde_json::from_value(p).map_err(|e| Error::arg("config.profile", e.to_string()))?,
        };
        let mut merged = serde_json::to_value(TaskConfig::for_profile(profile)).expect("TaskConfig serialises");
        let Value::Object(defaults) = &merged else {
            unreachable!("TaskConfig serialises to an object")
        };
        if let Some(unknown) = over.keys().find(|k| !defaults.contains_key(*k)) {
            let known: Vec<&str> = defaults.keys().map(String::as_str).collect();
            return Err(Error::arg(
                "config",
                format!("unknown section `{unknown}`, expected one of {}", known.join(", ")),
            ));
        }
        if let Some((k, _)) = over.iter().find(|(_, v)| !v.is_object()) {
            return Err(Error::arg(
                format!("config.{k}"),
                "must be a JSON object of field overrides",
            ));
        }
        merge(&mut merged, Value::Object(over));
        let Value::Object(mut m) = merged else { unreachable!() };
        let config = TaskConfig {
            profile,
            timing: section(&mut m, "timing")?,
            scene: section(&mut m, "scene")?,
            object: section(&mut m, "object")?,
            criteria: section(&mut m, "criteria")?,
            hand: section(&mut m, "hand")?,
            hand_model: section(&mut m, "hand_model")?,
            contact: section(&mut m, "contact")?,
            solver: section(&mut m, "solver")?,
            divergence: section(&mut m, "divergence")?,
            quirks: section(&mut m, "quirks")?,
            early_stop: section(&mut m, "early_stop")?,
        };
        config.validate()?;
        Ok(config)
    }

    /// The configuration as JSON (every field; what `default_task_config()` shows).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("TaskConfig serialises")
    }

    /// Range checks, each error naming the field.
    pub fn validate(&self) -> Result<()> {
        fn positive(name: &str, v: f64) -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::arg(name, format!("must be finite and > 0, got {v}")))
            }
        }
        fn non_negative(name: &str, v: f64) -> Result<()> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::arg(name, format!("must be finite and ≥ 0, got {v}")))
            }
        }
        fn finite(name: &str, v: &[f64]) -> Result<()> {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(Error::arg(name, format!("must be finite, got {v:?}")))
            }
        }
        fn at_least_one(name: &str, v: usize) -> Result<()> {
            if v >= 1 {
                Ok(())
            } else {
                Err(Error::arg(name, "must be at least 1"))
            }
        }
        let t = &self.timing;
        positive("config.timing.physics_dt", t.physics_dt)?;
        at_least_one("config.timing.steps_per_control", t.steps_per_control)?;
        let s = &self.scene;
        non_negative("config.scene.gravity", s.gravity)?;
        finite("config.scene.hand_root", &s.hand_root)?;
        finite("config.scene.wrist_z_offset", &[s.wrist_z_offset])?;
        for (i, v) in s.table_size.iter().enumerate() {
            positive(&format!("config.scene.table_size[{i}]"), *v)?;
        }
        non_negative("config.scene.table_friction", s.table_friction)?;
        non_negative("config.scene.ground_friction", s.ground_friction)?;
        let o = &self.object;
        positive("config.object.default_mass", o.default_mass)?;
        non_negative("config.object.default_friction", o.default_friction)?;
        non_negative("config.object.other_pieces_friction", o.other_pieces_friction)?;
        positive("config.object.density", o.density)?;
        non_negative("config.object.spawn_clearance", o.spawn_clearance)?;
        non_negative("config.object.angular_damping", o.angular_damping)?;
        positive("config.object.max_angular_velocity", o.max_angular_velocity)?;
        if o.hull_budget < crate::mesh::MIN_HULL_BUDGET {
            return Err(Error::arg(
                "config.object.hull_budget",
                format!(
                    "must be at least {}, got {}",
                    crate::mesh::MIN_HULL_BUDGET,
                    o.hull_budget
                ),
            ));
        }
        let c = &self.criteria;
        finite("config.criteria.goal", &c.goal)?;
        positive("config.criteria.goal_radius", c.goal_radius)?;
        positive("config.criteria.in_box_half_xy", c.in_box_half_xy)?;
        finite("config.criteria.in_box_z_max", &[c.in_box_z_max])?;
        non_negative("config.criteria.held_min_lift", c.held_min_lift)?;
        non_negative("config.criteria.touch_distance", c.touch_distance)?;
        let h = &self.hand;
        non_negative("config.hand.link_linear_damping", h.link_linear_damping)?;
        non_negative("config.hand.link_angular_damping", h.link_angular_damping)?;
        non_negative("config.hand.friction", h.friction)?;
        positive("config.hand.wrist_target_limit", h.wrist_target_limit)?;
        self.hand_model.validate().map_err(|e| match e {
            Error::InvalidArgument { name, msg } => Error::arg(format!("config.hand_model.{name}"), msg),
            other => other,
        })?;
        let k = &self.contact;
        positive("config.contact.natural_frequency", k.natural_frequency)?;
        non_negative("config.contact.damping_ratio", k.damping_ratio)?;
        positive("config.contact.static_natural_frequency", k.static_natural_frequency)?;
        non_negative("config.contact.static_damping_ratio", k.static_damping_ratio)?;
        non_negative("config.contact.prediction_distance", k.prediction_distance)?;
        positive("config.contact.max_corrective_velocity", k.max_corrective_velocity)?;
        positive("config.contact.anchor_break_distance", k.anchor_break_distance)?;
        positive("config.contact.anchor_slip_ratio", k.anchor_slip_ratio)?;
        non_negative("config.contact.friction_creep", k.friction_creep)?;
        if k.friction_anchors && k.friction_creep > 0.0 {
            return Err(Error::arg(
                "config.contact.friction_creep",
                "cannot be combined with contact.friction_anchors (an anchor pulls the creep back)",
            ));
        }
        non_negative("config.contact.projection_slop", k.projection_slop)?;
        non_negative("config.contact.patch_merge_distance", k.patch_merge_distance)?;
        at_least_one("config.contact.projection_iterations", k.projection_iterations)?;
        at_least_one("config.solver.substeps", self.solver.substeps)?;
        at_least_one("config.solver.pgs_iterations", self.solver.pgs_iterations)?;
        let d = &self.divergence;
        positive("config.divergence.max_object_speed", d.max_object_speed)?;
        positive("config.divergence.max_object_angular_speed", d.max_object_angular_speed)?;
        positive("config.divergence.max_prismatic_speed", d.max_prismatic_speed)?;
        positive("config.divergence.max_revolute_speed", d.max_revolute_speed)?;
        let e = &self.early_stop;
        non_negative("config.early_stop.rest_speed", e.rest_speed)?;
        non_negative("config.early_stop.rest_angular_speed", e.rest_angular_speed)?;
        non_negative("config.early_stop.reach_margin", e.reach_margin)?;
        at_least_one("config.early_stop.quiet_steps", e.quiet_steps)?;
        Ok(())
    }

    /// Where the object is placed after the reset steps (§5.3): x = y = 0, its lowest point (`min_z`, the
    /// lowest z of its rotated, scaled surface samples) `object.spawn_clearance` above the table top.
    pub fn spawn_position(&self, min_z: f64) -> Point3<f64> {
        Point3::new(0.0, 0.0, self.scene.table_top() - min_z + self.object.spawn_clearance)
    }

    /// Physics steps of an episode with a plan of `plan_len` frames (no early stop).
    pub fn episode_steps(&self, plan_len: usize) -> usize {
        let t = &self.timing;
        t.steps_before_object + t.warmup_steps + plan_len * t.steps_per_control
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_names_round_trip_through_the_config() {
        for p in Profile::ALL {
            let c = TaskConfig::from_json(&format!(r#"{{"profile": "{}"}}"#, p.name())).unwrap();
            assert_eq!(c.profile, p);
            assert_eq!(
                serde_json::to_value(p).unwrap(),
                serde_json::Value::String(p.name().into())
            );
        }
    }

    #[test]
    fn friction_combine_rules_match_their_definitions() {
        let (a, b) = (20.0, 0.5);
        assert_eq!(FrictionCombine::Average.combine(a, b), 10.25);
        assert_eq!(FrictionCombine::Min.combine(a, b), 0.5);
        assert_eq!(FrictionCombine::Multiply.combine(a, b), 10.0);
        assert_eq!(FrictionCombine::Max.combine(a, b), 20.0);
        assert!((FrictionCombine::GeometricMean.combine(a, b) - 10f64.sqrt()).abs() < 1e-15);
        for rule in [
            FrictionCombine::Average,
            FrictionCombine::Min,
            FrictionCombine::Multiply,
            FrictionCombine::Max,
            FrictionCombine::GeometricMean,
        ] {
            assert_eq!(rule.combine(a, b), rule.combine(b, a), "{rule:?} is symmetric");
        }
    }

    #[test]
    fn spawn_position_puts_the_lowest_point_at_the_clearance() {
        let c = TaskConfig::for_profile(Profile::Challenge);
        let p = c.spawn_position(-0.031);
        assert_eq!((p.x, p.y), (0.0, 0.0));
        assert!((p.z - 0.031 - c.scene.table_top() - c.object.spawn_clearance).abs() < 1e-15);
    }

    #[test]
    fn defaults_round_trip_through_json() {
        for p in [Profile::Physical, Profile::Challenge] {
            let c = TaskConfig::for_profile(p);
            let back = TaskConfig::from_json(&c.to_json()).unwrap();
            assert_eq!(back, c);
        }
    }

    #[test]
    fn profile_sets_quirk_defaults_and_fields_override_them() {
        let c = TaskConfig::from_json(r#"{"profile": "challenge"}"#).unwrap();
        assert!(c.quirks.friction_first_piece_only && c.quirks.keep_density_inertia && c.quirks.wrist_angle_limits);
        let c =
            TaskConfig::from_json(r#"{"profile": "challenge", "quirks": {"keep_density_inertia": false}}"#).unwrap();
        assert!(c.quirks.friction_first_piece_only && !c.quirks.keep_density_inertia);
        let c = TaskConfig::from_json("{}").unwrap();
        assert_eq!(c, TaskConfig::default());
        assert!(!c.quirks.friction_first_piece_only && !c.quirks.keep_density_inertia);
    }

    #[test]
    fn both_profiles_arm_the_fingers_and_a_field_overrides_it() {
        let physical = TaskConfig::from_json("{}").unwrap();
        assert_eq!(physical.hand_model.finger_drive.armature, FINGER_ARMATURE);
        let challenge = TaskConfig::from_json(r#"{"profile": "challenge"}"#).unwrap();
        // challenge differs in its quirks, its contact stiffness and its finger effort only
        assert_eq!(challenge.hand_model.finger_drive.armature, FINGER_ARMATURE);
        assert_eq!(challenge.hand_model.finger_drive.max_force, SURFACE_FINGER_EFFORT);
        assert_eq!(
            physical.hand_model.finger_drive.max_force,
            Drive::CHALLENGE_FINGER.max_force
        );
        let surface = HandOptions {
            finger_drive: Drive {
                max_force: physical.hand_model.finger_drive.max_force,
                ..challenge.hand_model.finger_drive
            },
            ..challenge.hand_model.clone()
        };
        assert_eq!(surface, physical.hand_model);
        let stiff = ContactConfig {
            natural_frequency: SURFACE_CONTACT_FREQUENCY,
            static_natural_frequency: SURFACE_CONTACT_FREQUENCY,
            ..physical.contact.clone()
        };
        assert_eq!((&challenge.contact, &challenge.solver), (&stiff, &physical.solver));
        assert_ne!(challenge.quirks, physical.quirks);
        let c = TaskConfig::from_json(r#"{"hand_model": {"finger_drive": {"armature": 0.0}}}"#).unwrap();
        assert_eq!(c.hand_model.finger_drive.armature, 0.0);
        assert_eq!(
            c.hand_model.finger_drive.max_force,
            physical.hand_model.finger_drive.max_force
        );
    }

    #[test]
    fn partial_section_overrides_keep_the_other_fields() {
        let c = TaskConfig::from_json(r#"{"contact": {"natural_frequency": 500}}"#).unwrap();
        assert_eq!(c.contact.natural_frequency, 500.0);
        assert_eq!(c.contact.damping_ratio, ContactConfig::default().damping_ratio);
        assert_eq!(c.timing, Timing::default());
    }

    #[test]
    fn typos_are_errors_naming_the_field_or_section() {
        let e = TaskConfig::from_json(r#"{"contact": {"natural_frequncy": 500}}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("config.contact") && e.contains("natural_frequncy"), "{e}");
        let e = TaskConfig::from_json(r#"{"contakt": {}}"#).unwrap_err().to_string();
        assert!(e.contains("contakt"), "{e}");
        let e = TaskConfig::from_json(r#"{"profile": "isaac"}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("config.profile") && e.contains("isaac"), "{e}");
        let e = TaskConfig::from_json(r#"{"timing": 3}"#).unwrap_err().to_string();
        assert!(e.contains("config.timing"), "{e}");
        let e = TaskConfig::from_json("[1]").unwrap_err().to_string();
        assert!(e.starts_with("config:"), "{e}");
    }

    #[test]
    fn out_of_range_values_are_errors_naming_the_field() {
        let e = TaskConfig::from_json(r#"{"timing": {"physics_dt": -1}}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("config.timing.physics_dt"), "{e}");
        let e = TaskConfig::from_json(r#"{"object": {"hull_budget": 3}}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("config.object.hull_budget"), "{e}");
        let e = TaskConfig::from_json(r#"{"solver": {"substeps": 0}}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("config.solver.substeps"), "{e}");
    }

    #[test]
    fn wrist_offset_is_the_challenge_constant() {
        let c = TaskConfig::default();
        assert!((c.scene.wrist_offset() - Vector3::new(0.0, 0.0, 0.6025)).norm() < 1e-15);
        assert_eq!(c.scene.table_top(), 0.6);
        // 2 + 120 + 69·6 physics steps for a GraspM3 replay (§7.3).
        assert_eq!(c.episode_steps(69), 536);
    }

    #[test]
    fn success_latch_follows_the_challenge_rule() {
        let c = Criteria::default();
        let p = |x, y, z| Point3::new(x, y, z);
        // Inside the 12 cm ball.
        assert!(c.update_latch(false, &p(0.0, 0.0, 0.79)));
        assert!(!c.update_latch(false, &p(0.0, 0.0, 0.77)));
        // Above the goal height, far off-centre.
        assert!(c.update_latch(false, &p(1.0, 0.0, 0.9)));
        // Latched stays latched when the object drops back ...
        assert!(c.update_latch(true, &p(0.0, 0.0, 0.62)));
        // ... and clears outside the box.
        assert!(!c.update_latch(true, &p(1.6, 0.0, 0.62)));
        assert!(!c.update_latch(true, &p(0.0, 0.0, 2.0)));
        let no_height = Criteria {
            goal_height_rule: false,
            ..Criteria::default()
        };
        assert!(!no_height.update_latch(false, &p(1.0, 0.0, 0.95)));
    }
}
