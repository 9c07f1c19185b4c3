//! One rapier world per episode (task-spec §12.1–3): gravity −z, the ground, the table, the hand as **one
//! multibody** and the object as a body of convex pieces.
//!
//! What a [`SceneTemplate`] fixes once per engine (shared by every episode): the hand's collider shapes,
//! joint descriptions, link mass properties and all solver parameters. A [`Scene`] is one world built from
//! it; it is dropped at the end of its episode.
//!
//! Modelling decisions (each traced to rapier-notes "R n" or task-spec "§n"):
//! - **Hand = one reduced-coordinate multibody**: a fixed root at `scene.hand_root`, six 1-DoF virtual
//!   wrist joints (prismatic x, y, z, revolute x, y, z: one multi-DoF joint hits `todo!()` or mis-integrates,
//!   R7), then the finger joints. Each joint's frames put the joint axis on rapier's local X, so
//!   `body_to_parent = origin · R(axis, q)` exactly as in the URDF.
//! - **Drives**: ForceBased PD motors (absolute gains, MuJoCo/PhysX semantics; rapier's default
//!   AccelerationBased scales them by the effective mass), `max_force` = the effort limit (§3.3).
//!   Coupled joints are independent motors whose target is ratio × the driver's target (§3.3), not
//!   `add_dof_coupling`.
//! - **Link damping** (§3.1: every link's velocity decays by 1/(1 + c·dt)): rapier ignores body damping on
//!   multibody links, so the link damping is projected on the joint space, D = Σ_links Jᵀ diag(c_lin·m,
//!   c_ang·I) J, and its **diagonal** becomes the multibody's per-DoF (implicit) damping, evaluated once at
//!   the reset pose. Exact for the prismatic wrist DoFs (c_lin × hand mass ≈ 5.7 N·s/m, 7 % of the wrist
//!   drive's 80); the off-diagonal terms and the configuration dependence are dropped (for the rotary
//!   DoFs the whole term is < 0.1 % of their drive damping). Rapier's default 0.1 damping on angular DoFs
//!   is replaced by it.
//! - **Gravity off on the hand** (`disable_gravity`, §3.1), **nothing sleeps** (editing motor targets does
//!   not wake an island, R5).
//! - **Collision groups**: the hand collides with the object only (never the table, never itself, §3.1);
//!   the object collides with the hand, the table and the ground.
//! - **Table fixed** (`scene.table_size` docs): contacts against it use rapier's static contact softness.
//! - **Object**: one collider per convex piece (so pieces can carry different frictions, the challenge
//!   quirk), colliders massless and the body's mass properties set explicitly (profile quirk: density-1000
//!   inertia kept, or scaled to the mass). The body frame is the mesh frame: its position is the object
//!   "root" the success test reads (§8).
//! - CCD is off (grasps are slow), and contact recycling follows `contact.recycling` (R6).

use std::sync::Arc;

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::parry::bounding_volume::BoundingVolume;
use rapier3d::parry::query;
use rapier3d::parry::shape::SharedShape;
use rapier3d::prelude::*;

use crate::error::{Error, Result};
use crate::friction::HandObjectFriction;
use crate::hand::{self, ColliderShape, HandModel, JointKind, NUM_COMMANDS, NUM_JOINTS};
use crate::object::ObjectShape;
use crate::projection::{self, SurfaceProjection, collider_pose};
use crate::task::{FrictionCombine, FrictionModelChoice, TaskConfig};

// ------------------------------------------------------------------------------------------------
// nalgebra f64 ↔ rapier (glam f32) at the boundary (rapier-notes §1)
// ------------------------------------------------------------------------------------------------

pub(crate) fn to_vec(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

pub(crate) fn to_rot(q: &UnitQuaternion<f64>) -> Rotation {
    Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize()
}

pub(crate) fn to_pose(iso: &Isometry3<f64>) -> Pose {
    Pose::from_parts(to_vec(&iso.translation.vector), to_rot(&iso.rotation))
}

pub(crate) fn from_vec(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

pub(crate) fn from_pose(p: &Pose) -> Isometry3<f64> {
    let r = p.rotation;
    let q = nalgebra::Quaternion::new(r.w as f64, r.x as f64, r.y as f64, r.z as f64);
    Isometry3::from_parts(
        Translation3::from(from_vec(p.translation)),
        UnitQuaternion::from_quaternion(q),
    )
}

fn to_mat3(m: &Matrix3<f64>) -> rapier3d::math::Matrix {
    // glam is column-major.
    rapier3d::math::Matrix::from_cols_array(&[
        m[(0, 0)] as f32,
        m[(1, 0)] as f32,
        m[(2, 0)] as f32,
        m[(0, 1)] as f32,
        m[(1, 1)] as f32,
        m[(2, 1)] as f32,
        m[(0, 2)] as f32,
        m[(1, 2)] as f32,
        m[(2, 2)] as f32,
    ])
}

fn combine_rule(rule: FrictionCombine) -> CoefficientCombineRule {
    match rule {
        FrictionCombine::Average => CoefficientCombineRule::Average,
        FrictionCombine::Min => CoefficientCombineRule::Min,
        FrictionCombine::Multiply => CoefficientCombineRule::Multiply,
        FrictionCombine::Max => CoefficientCombineRule::Max,
        FrictionCombine::GeometricMean => CoefficientCombineRule::GeometricMean,
    }
}

// Collision groups (module docs).
const HAND: Group = Group::GROUP_1;
const OBJECT: Group = Group::GROUP_2;
const TABLE: Group = Group::GROUP_3;
const GROUND: Group = Group::GROUP_4;

fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

// ------------------------------------------------------------------------------------------------
// Template
// ------------------------------------------------------------------------------------------------

struct LinkTemplate {
    mass: MassProperties,
    /// Inertia about the COM in link axes (f64, for the damping projection).
    inertia: Matrix3<f64>,
    mass_kg: f64,
    colliders: Vec<(Pose, SharedShape)>,
    /// Radius of a sphere about the link frame's origin that holds every collider of the link, m (0: none).
    radius: f64,
}

struct JointTemplate {
    parent: usize,
    child: usize,
    axis: JointAxis,
    /// Index of the joint's coordinate in rapier's 6-vector of joint coordinates.
    coord: usize,
    joint: GenericJoint,
    armature: f64,
    friction: f64,
}

/// Everything about a scene that does not change between episodes (module docs).
pub struct SceneTemplate {
    config: TaskConfig,
    hand: Arc<HandModel>,
    links: Vec<LinkTemplate>,
    joints: Vec<JointTemplate>,
    palm_link: usize,
    params: IntegrationParameters,
}

impl SceneTemplate {
    /// Builds the template. `hand` is simulated exactly as given (its drives included), except that
    /// `config.quirks.drive_effort_limits = false` lifts every effort limit.
    pub fn new(hand: Arc<HandModel>, config: &TaskConfig) -> Result<SceneTemplate> {
        config.validate()?;
        if hand.joints.len() != NUM_JOINTS {
            return Err(Error::arg(
                "hand",
                format!("expected {NUM_JOINTS} joints, got {}", hand.joints.len()),
            ));
        }
        let palm_link = hand
            .link_index(hand::PALM_LINK)
            .ok_or_else(|| Error::arg("hand", format!("no link named '{}'", hand::PALM_LINK)))?;
        let mut links = Vec::with_capacity(hand.links.len());
        for (li, link) in hand.links.iter().enumerate() {
            let mut colliders = Vec::new();
            let mut radius: f64 = 0.0;
            for (ci, c) in link.colliders.iter().enumerate() {
                let t = c.pose.translation.vector.norm();
                radius = radius.max(match &c.shape {
                    ColliderShape::ConvexHull { points } => {
                        points.iter().map(|p| (c.pose * p).coords.norm()).fold(0.0, f64::max)
                    }
                    ColliderShape::Cuboid { half_extents: h } => t + h.norm(),
                    ColliderShape::Capsule { half_height, radius } => t + half_height + radius,
                    ColliderShape::Sphere { radius } => t + radius,
                });
                let shape = match &c.shape {
                    ColliderShape::ConvexHull { points } => {
                        let pts: Vec<Vector> = points.iter().map(|p| to_vec(&p.coords)).collect();
                        SharedShape::convex_hull(&pts).ok_or_else(|| {
                            Error::arg(
                                "hand",
                                format!(
                                    "link '{}' collider {ci}: rapier cannot build its convex hull",
                                    link.name
                                ),
                            )
                        })?
                    }
                    ColliderShape::Cuboid { half_extents: h } => {
                        SharedShape::cuboid(h.x as f32, h.y as f32, h.z as f32)
                    }
                    ColliderShape::Capsule { half_height, radius } => {
                        SharedShape::capsule_z(*half_height as f32, *radius as f32)
                    }
                    ColliderShape::Sphere { radius } => SharedShape::ball(*radius as f32),
                };
                colliders.push((to_pose(&c.pose), shape));
            }
            if li > 0 && (link.mass.is_nan() || link.mass <= 0.0) {
                return Err(Error::arg(
                    "hand",
                    format!(
                        "link '{}' has mass {}: a moving multibody link needs mass",
                        link.name, link.mass
                    ),
                ));
            }
            links.push(LinkTemplate {
                mass: MassProperties::with_inertia_matrix(to_vec(&link.com), link.mass as f32, to_mat3(&link.inertia)),
                inertia: link.inertia,
                mass_kg: link.mass,
                colliders,
                radius,
            });
        }
        let mut joints = Vec::with_capacity(NUM_JOINTS);
        for j in &hand.joints {
            let (locked, axis, coord) = match j.kind {
                JointKind::Prismatic => (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX, 0),
                JointKind::Revolute => (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX, 3),
            };
            // Joint frames with the joint axis on local X: F1 = origin·A, F2 = A with A·X = axis, so
            // F1·motion_X(q)·F2⁻¹ = origin·A·motion_X(q)·A⁻¹ = origin·motion_axis(q).
            let a = Rotation::from_rotation_arc(Vector::X, to_vec(&j.axis.into_inner()).normalize());
            let frame1 = to_pose(&j.origin) * Pose::from_rotation(a);
            let frame2 = Pose::from_rotation(a);
            let max_force = if config.quirks.drive_effort_limits {
                j.drive.max_force as f32
            } else {
                f32::MAX
            };
            let mut builder = GenericJointBuilder::new(locked)
                .local_frame1(frame1)
                .local_frame2(frame2)
                .contacts_enabled(false)
                .motor_model(axis, MotorModel::ForceBased)
                .set_motor(axis, 0.0, 0.0, j.drive.stiffness as f32, j.drive.damping as f32)
                .motor_max_force(axis, max_force);
            if j.limit_enforced(config.quirks.wrist_angle_limits) {
                builder = builder.limits(axis, [j.lower as f32, j.upper as f32]);
            }
            joints.push(JointTemplate {
                parent: j.parent,
                child: j.child,
                axis,
                coord,
                joint: builder.build(),
                armature: j.drive.armature,
                friction: j.drive.friction,
            });
        }

        let mut params = IntegrationParameters {
            dt: config.timing.physics_dt as f32,
            num_solver_iterations: config.solver.substeps,
            num_internal_pgs_iterations: config.solver.pgs_iterations,
            num_internal_stabilization_iterations: config.solver.stabilization_iterations,
            ..Default::default()
        };
        let c = &config.contact;
        params.contact_softness = SpringCoefficients::new(c.natural_frequency as f32, c.damping_ratio as f32);
        params.static_contact_softness =
            SpringCoefficients::new(c.static_natural_frequency as f32, c.static_damping_ratio as f32);
        params.contact_recycling = c.recycling;
        params.length_unit = 1.0;
        let offset_shapes = if config.quirks.contact_offset_per_shape {
            2.0
        } else {
            1.0
        };
        params.normalized_prediction_distance = (offset_shapes * c.prediction_distance) as f32;
        params.normalized_max_corrective_velocity = c.max_corrective_velocity as f32;
        params.max_ccd_substeps = 0;
        params.friction_in_bias_pass = c.friction_in_bias_pass;
        params.friction_model = match c.friction_model {
            FrictionModelChoice::Simplified => FrictionModel::Simplified,
            FrictionModelChoice::Coulomb => FrictionModel::Coulomb,
        };

        Ok(SceneTemplate {
            config: config.clone(),
            hand,
            links,
            joints,
            palm_link,
            params,
        })
    }

    pub fn config(&self) -> &TaskConfig {
        &self.config
    }

    /// World positions of every link frame's origin with the joints at `command`'s targets (forward
    /// kinematics from the hand root; what the hand reaches once it tracks them).
    pub fn link_origins(&self, command: &[f64; NUM_COMMANDS]) -> Vec<Point3<f64>> {
        let root = Isometry3::from_parts(
            Translation3::from(Vector3::from(self.config.scene.hand_root)),
            UnitQuaternion::identity(),
        );
        self.hand
            .link_poses(&self.joint_targets(command), root)
            .iter()
            .map(|p| Point3::from(p.translation.vector))
            .collect()
    }

    /// The rapier integration parameters every scene uses (from `config.timing`, `.solver`, `.contact`).
    pub fn integration_parameters(&self) -> &IntegrationParameters {
        &self.params
    }

    pub fn hand(&self) -> &HandModel {
        &self.hand
    }

    /// The 17 PD targets (Isaac order) for a 12-D command: the wrist z offset added (§4), coupled joints at
    /// ratio × their driver's target, then clamped: virtual joints to ±`hand.wrist_target_limit`, fingers
    /// to their URDF limits (§4).
    pub fn joint_targets(&self, command: &[f64; NUM_COMMANDS]) -> [f64; NUM_JOINTS] {
        let mut cmd = *command;
        cmd[2] += self.config.scene.wrist_z_offset;
        let mut q = self.hand.joint_targets(&cmd);
        let lim = self.config.hand.wrist_target_limit;
        for (qj, j) in q.iter_mut().zip(&self.hand.joints) {
            *qj = if j.is_wrist() {
                qj.clamp(-lim, lim)
            } else {
                qj.clamp(j.lower, j.upper)
            };
        }
        q
    }
}

// ------------------------------------------------------------------------------------------------
// Scene
// ------------------------------------------------------------------------------------------------

/// Why a world stopped being trustworthy (module `rollout` reports it as status `diverged`).
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence(pub String);

/// The object's per-episode physical parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectParams {
    pub scale: f64,
    pub mass: f64,
    pub friction: f64,
}

/// One episode's world.
pub struct Scene<'t> {
    template: &'t SceneTemplate,
    world: PhysicsWorld,
    /// Rigid body of each hand link (index = `HandModel::links` index).
    links: Vec<RigidBodyHandle>,
    hand_colliders: Vec<ColliderHandle>,
    /// The ground's and the table's colliders.
    fixed_colliders: Vec<ColliderHandle>,
    multibody: MultibodyIndex,
    /// Multibody link id of each hand link (index = `HandModel::links` index).
    mb_links: Vec<usize>,
    /// Generalized-coordinate index of each joint (Isaac order).
    dofs: [usize; NUM_JOINTS],
    object: Option<(RigidBodyHandle, Vec<ColliderHandle>)>,
    /// The hand–object friction hook ([`crate::friction`]), when `contact.friction_anchors`, `friction_creep` or
    /// `patch_contacts` is on.
    friction: Option<HandObjectFriction>,
    /// The hard-contact pass ([`crate::projection`]), when `contact.surface_projection` is on.
    projection: Option<SurfaceProjection>,
}

impl<'t> Scene<'t> {
    /// A world with the ground, the table and the hand at joint positions `q` (zero velocity), PD targets
    /// `q`. No object yet ([`Self::place_object`]).
    pub fn new(template: &'t SceneTemplate, q: &[f64; NUM_JOINTS]) -> Scene<'t> {
        let cfg = &template.config;
        let rule = combine_rule(cfg.contact.friction_combine);
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -cfg.scene.gravity as f32);
        world.integration_parameters = template.params;

        // Ground: the plane z = 0 (§2).
        let ground = world.insert_body(RigidBodyBuilder::fixed());
        let ground_collider = world.insert_collider(
            ColliderBuilder::new(SharedShape::halfspace(Vector::Z))
                .friction(cfg.scene.ground_friction as f32)
                .friction_combine_rule(rule)
                .collision_groups(groups(GROUND, OBJECT)),
            Some(ground),
        );
        // Table: a fixed box standing on the ground, top at z = table_size.z (§2).
        let [tx, ty, tz] = cfg.scene.table_size;
        let table = world.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, (tz / 2.0) as f32)));
        let table_collider = world.insert_collider(
            ColliderBuilder::cuboid((tx / 2.0) as f32, (ty / 2.0) as f32, (tz / 2.0) as f32)
                .friction(cfg.scene.table_friction as f32)
                .friction_combine_rule(rule)
                .collision_groups(groups(TABLE, OBJECT)),
            Some(table),
        );

        // Hand links: the root fixed, every other link dynamic with the URDF inertial (colliders massless).
        let root = Vector3::from(cfg.scene.hand_root);
        let poses = template.hand.link_poses(
            q,
            Isometry3::from_parts(Translation3::from(root), UnitQuaternion::identity()),
        );
        let mut links = Vec::with_capacity(template.links.len());
        let mut hand_colliders = Vec::new();
        for (li, (lt, pose)) in template.links.iter().zip(&poses).enumerate() {
            let builder = if li == 0 {
                RigidBodyBuilder::fixed()
            } else {
                RigidBodyBuilder::dynamic()
            };
            let body = world.insert_body(
                builder
                    .pose(to_pose(pose))
                    .additional_mass_properties(lt.mass)
                    .gravity_scale(0.0)
                    .can_sleep(false),
            );
            for (cpose, shape) in &lt.colliders {
                let h = world.insert_collider(
                    ColliderBuilder::new(shape.clone())
                        .position(*cpose)
                        .density(0.0)
                        .friction(cfg.hand.friction as f32)
                        .friction_combine_rule(rule)
                        .collision_groups(groups(HAND, OBJECT)),
                    Some(body),
                );
                hand_colliders.push(h);
            }
            links.push(body);
        }
        for jt in &template.joints {
            world
                .multibody_joints
                .insert(links[jt.parent], links[jt.child], jt.joint, true)
                .expect("the hand is a tree rooted at link 0 (HandModel invariant)");
        }
        let ids: Vec<MultibodyLinkId> = links
            .iter()
            .map(|b| {
                *world
                    .multibody_joints
                    .rigid_body_link(*b)
                    .expect("hand link is in the multibody")
            })
            .collect();
        let multibody = ids[0].multibody;
        debug_assert!(
            ids.iter().all(|id| id.multibody == multibody),
            "the hand is one multibody"
        );
        let mb_links: Vec<usize> = ids.iter().map(|id| id.id).collect();
        // A new multibody's root starts as a free (6-DoF) joint; forward kinematics sees the fixed root body
        // and drops those DoFs, which shifts every assembly id: read the ids only after it.
        let mb = world.multibody_joints.get_multibody_mut(multibody).unwrap();
        mb.forward_kinematics(&world.bodies, true);
        let dofs = std::array::from_fn(|j| mb.link(mb_links[template.joints[j].child]).unwrap().assembly_id());

        let c = &cfg.contact;
        let dt = cfg.timing.physics_dt;
        let friction = if c.friction_anchors {
            Some(HandObjectFriction::anchors(
                c.anchor_break_distance,
                c.anchor_slip_ratio,
                dt,
            ))
        } else if c.friction_creep > 0.0 {
            Some(HandObjectFriction::creep(c.friction_creep, dt))
        } else if c.patch_contacts > 0 {
            Some(HandObjectFriction::plain(dt))
        } else {
            None
        }
        .map(|h| h.with_patches(c.patch_contacts, c.patch_merge_distance));
        let mut scene = Scene {
            template,
            world,
            links,
            hand_colliders,
            fixed_colliders: vec![ground_collider, table_collider],
            multibody,
            mb_links,
            dofs,
            object: None,
            friction,
            projection: SurfaceProjection::of(cfg),
        };
        scene.set_joint_positions(q);
        scene.set_targets(q);
        scene
    }

    fn mb(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get_multibody(self.multibody)
            .expect("hand multibody")
    }

    /// Teleports the hand joints to `q` (from the zero velocity state of a fresh world), updates the link
    /// poses, and (re)computes the per-DoF damping, armature and dry friction at this configuration (module docs).
    fn set_joint_positions(&mut self, q: &[f64; NUM_JOINTS]) {
        let tpl = self.template;
        let world = &mut self.world;
        let mb = world
            .multibody_joints
            .get_multibody_mut(self.multibody)
            .expect("hand multibody");
        let mut disp = vec![0.0f32; mb.ndofs()];
        for (j, jt) in tpl.joints.iter().enumerate() {
            let current = mb.link(self.mb_links[jt.child]).unwrap().joint().coords()[jt.coord];
            disp[self.dofs[j]] = q[j] as f32 - current;
        }
        mb.apply_displacements(&disp);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(&world.bodies, false);
        mb.update_rigid_bodies(&mut world.bodies, true);

        // Link damping projected on the joint-space diagonal (module docs), then armature and friction.
        let hc = &tpl.config.hand;
        let mut damping = vec![0.0f64; mb.ndofs()];
        for (lt, &id) in tpl.links.iter().zip(&self.mb_links).skip(1) {
            let jac = mb.body_jacobian(id);
            let rot = from_pose(mb.link(id).unwrap().local_to_world())
                .rotation
                .to_rotation_matrix()
                .into_inner();
            let inertia_world = rot * lt.inertia * rot.transpose();
            for (d, slot) in damping.iter_mut().enumerate() {
                let v = Vector3::new(jac[(0, d)] as f64, jac[(1, d)] as f64, jac[(2, d)] as f64);
                let w = Vector3::new(jac[(3, d)] as f64, jac[(4, d)] as f64, jac[(5, d)] as f64);
                *slot += hc.link_linear_damping * lt.mass_kg * v.norm_squared()
                    + hc.link_angular_damping * w.dot(&(inertia_world * w));
            }
        }
        for (d, v) in damping.iter().enumerate() {
            mb.damping_mut()[d] = *v as f32;
        }
        for (j, jt) in tpl.joints.iter().enumerate() {
            mb.armature_mut()[self.dofs[j]] = jt.armature as f32;
            mb.frictions_mut()[self.dofs[j]] = jt.friction as f32;
        }
    }

    /// Sets the 17 PD targets (Isaac order).
    pub fn set_targets(&mut self, q: &[f64; NUM_JOINTS]) {
        let mb = self
            .world
            .multibody_joints
            .get_multibody_mut(self.multibody)
            .expect("hand multibody");
        for (j, jt) in self.template.joints.iter().enumerate() {
            mb.link_mut(self.mb_links[jt.child])
                .expect("hand link")
                .joint
                .data
                .motors[jt.axis as usize]
                .target_pos = q[j] as f32;
        }
    }

    /// Adds the object with rotation `rotation` (mesh frame → world), its lowest surface sample
    /// `spawn_clearance` above the table top, at x = y = 0 (§5.3). Returns its initial pose.
    pub fn place_object(&mut self, shape: &ObjectShape, rotation: &Matrix3<f64>, p: &ObjectParams) -> Isometry3<f64> {
        let cfg = &self.template.config;
        let rule = combine_rule(cfg.contact.friction_combine);
        let z = cfg.spawn_position(shape.min_z(p.scale, rotation)).z;
        let rot = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(*rotation));
        let pose = Isometry3::from_parts(Translation3::new(0.0, 0.0, z), rot);
        // Mass properties: density-1000 geometry, mass set to `p.mass`; inertia scaled with it (physical)
        // or kept (the challenge quirk, §5.2).
        let (mass1000, com, inertia1000) = shape.mass.scaled(p.scale, cfg.object.density);
        let inertia = if cfg.quirks.keep_density_inertia {
            inertia1000
        } else {
            inertia1000 * (p.mass / mass1000)
        };
        let mprops = MassProperties::with_inertia_matrix(to_vec(&com.coords), p.mass as f32, to_mat3(&inertia));
        let angular_damping = if cfg.quirks.object_asset_damping {
            cfg.object.angular_damping
        } else {
            0.0
        };
        let body = self.world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(to_pose(&pose))
                .angular_damping(angular_damping as f32)
                .additional_mass_properties(mprops)
                .additional_solver_iterations(cfg.solver.object_additional_iterations)
                .can_sleep(false),
        );
        let s = p.scale as f32;
        let mut colliders = Vec::with_capacity(shape.pieces.len());
        for (i, piece) in shape.pieces.iter().enumerate() {
            let friction = if cfg.quirks.friction_first_piece_only && i > 0 {
                cfg.object.other_pieces_friction
            } else {
                p.friction
            };
            let scaled = piece
                .shape
                .clone()
                .scaled(Vector::splat(s))
                .expect("uniform positive scaling of a convex polyhedron");
            let hooks = if self.friction.is_some() {
                ActiveHooks::MODIFY_SOLVER_CONTACTS
            } else {
                ActiveHooks::empty()
            };
            colliders.push(
                self.world.insert_collider(
                    ColliderBuilder::new(SharedShape::new(scaled))
                        .active_hooks(hooks)
                        .density(0.0)
                        .friction(friction as f32)
                        .friction_combine_rule(rule)
                        .collision_groups(groups(OBJECT, HAND | TABLE | GROUND)),
                    Some(body),
                ),
            );
        }
        self.object = Some((body, colliders));
        pose
    }

    /// One physics step, then the divergence checks (non-finite state, rapier's quarantine, speeds above
    /// `config.divergence`).
    pub fn step(&mut self) -> std::result::Result<(), Divergence> {
        match &self.friction {
            Some(hooks) => {
                hooks.begin_step();
                self.world.step_with_events(hooks, &());
            }
            None => self.world.step(),
        }
        if let (Some(pass), Some((body, pieces))) = (&self.projection, &self.object) {
            let bodies = projection::Bodies {
                multibody: self.multibody,
                hand: &self.hand_colliders,
                object: *body,
                object_pieces: pieces,
                fixed: &self.fixed_colliders,
            };
            pass.apply(&mut self.world, &bodies);
        }
        self.cap_object_spin();
        let q = self.world.quarantine();
        if !q.is_empty() {
            return Err(Divergence(format!(
                "non-finite state: rapier quarantined {} bodies and {} colliders",
                q.bodies().len(),
                q.colliders().len()
            )));
        }
        let d = &self.template.config.divergence;
        let v = self.mb().generalized_velocity();
        for (j, &dof) in self.dofs.iter().enumerate() {
            let s = v[dof].abs() as f64;
            let joint = &self.template.hand.joints[j];
            let (limit, field, unit) = match joint.kind {
                JointKind::Prismatic => (d.max_prismatic_speed, "max_prismatic_speed", "m/s"),
                JointKind::Revolute => (d.max_revolute_speed, "max_revolute_speed", "rad/s"),
            };
            if exceeds(s, limit) {
                return Err(Divergence(format!(
                    "hand joint '{}' speed {s:.3e} {unit} exceeds divergence.{field} {limit}",
                    joint.name
                )));
            }
        }
        if let Some((body, _)) = &self.object {
            let rb = &self.world.bodies[*body];
            let (lin, ang) = (rb.linvel().length() as f64, rb.angvel().length() as f64);
            if !rb.translation().is_finite()
                || exceeds(lin, d.max_object_speed)
                || exceeds(ang, d.max_object_angular_speed)
            {
                return Err(Divergence(format!(
                    "object speed {lin:.3e} m/s / {ang:.3e} rad/s exceeds divergence.max_object_speed {} / max_object_angular_speed {}",
                    d.max_object_speed, d.max_object_angular_speed
                )));
            }
        }
        Ok(())
    }

    /// PhysX's per-body angular speed clamp under [`crate::task::Quirks::object_asset_damping`] (rapier has
    /// none): a faster spin is scaled down to `object.max_angular_velocity`, keeping its axis. A non-finite
    /// spin is left for the divergence check.
    fn cap_object_spin(&mut self) {
        let cfg = &self.template.config;
        let Some((body, _)) = &self.object else { return };
        if !cfg.quirks.object_asset_damping {
            return;
        }
        let rb = &mut self.world.bodies[*body];
        let w = rb.angvel();
        let (speed, cap) = (w.length(), cfg.object.max_angular_velocity as f32);
        if speed.is_finite() && speed > cap {
            rb.set_angvel(w * (cap / speed), true);
        }
    }

    /// The 17 joint positions (Isaac order).
    pub fn joint_positions(&self) -> [f64; NUM_JOINTS] {
        let mb = self.mb();
        std::array::from_fn(|j| {
            let jt = &self.template.joints[j];
            mb.link(self.mb_links[jt.child]).unwrap().joint().coords()[jt.coord] as f64
        })
    }

    /// The 17 joint velocities (Isaac order).
    pub fn joint_velocities(&self) -> [f64; NUM_JOINTS] {
        let v = self.mb().generalized_velocity();
        self.dofs.map(|d| v[d] as f64)
    }

    /// World pose of hand link `link` (a `HandModel::links` index).
    pub fn link_pose(&self, link: usize) -> Isometry3<f64> {
        from_pose(self.world.bodies[self.links[link]].position())
    }

    /// World pose of the hand base link (`rh_hand_base_link`, the "palm" pose of the observation).
    pub fn palm_pose(&self) -> Isometry3<f64> {
        self.link_pose(self.template.palm_link)
    }

    /// World pose of the object's mesh frame (its "root", §8). Panics without an object.
    pub fn object_pose(&self) -> Isometry3<f64> {
        from_pose(self.world.bodies[self.object_body()].position())
    }

    /// Object linear speed (m/s).
    pub fn object_speed(&self) -> f64 {
        self.world.bodies[self.object_body()].linvel().length() as f64
    }

    /// Object angular speed (rad/s).
    pub fn object_angular_speed(&self) -> f64 {
        self.world.bodies[self.object_body()].angvel().length() as f64
    }

    /// A sphere (centre, radius, m) holding the object: about the centre of its pieces' world bounding box.
    /// Panics without an object.
    pub fn object_bounding_sphere(&self) -> (Point3<f64>, f64) {
        let (_, pieces) = self.object.as_ref().expect("the object is placed");
        let mut aabb: Option<rapier3d::parry::bounding_volume::Aabb> = None;
        for &h in pieces {
            let c = &self.world.colliders[h];
            let a = c.shape().compute_aabb(&collider_pose(&self.world, c));
            aabb = Some(aabb.map_or(a, |b| b.merged(&a)));
        }
        let a = aabb.expect("an object has at least one piece");
        let (centre, half) = (a.center(), a.half_extents());
        (
            Point3::new(centre.x as f64, centre.y as f64, centre.z as f64),
            half.length() as f64,
        )
    }

    /// Whether no hand link comes within `margin` of the object along `path`: each link's bounding sphere
    /// moves on straight segments from its present position through its position in every entry of `path`
    /// (link-frame origins per link, [`SceneTemplate::link_origins`]). Without an object: true.
    pub fn out_of_reach(&self, path: &[Vec<Point3<f64>>], margin: f64) -> bool {
        if self.object.is_none() {
            return true;
        }
        let (centre, r_obj) = self.object_bounding_sphere();
        for (l, lt) in self.template.links.iter().enumerate() {
            if lt.colliders.is_empty() {
                continue;
            }
            let clearance = lt.radius + r_obj + margin;
            let mut a = Point3::from(self.link_pose(l).translation.vector);
            if (a - centre).norm() <= clearance {
                return false;
            }
            for origins in path {
                let b = origins[l];
                if segment_distance(&centre, &a, &b) <= clearance {
                    return false;
                }
                a = b;
            }
        }
        true
    }

    fn object_body(&self) -> RigidBodyHandle {
        self.object.as_ref().expect("the object is placed").0
    }

    /// Hand–object contact load after the last physics step: (total normal force in N = the solver's normal
    /// impulses over the step divided by `dt`, deepest penetration in m ≥ 0). (0, 0) before the object
    /// is placed or without contact. Read from rapier's solver manifolds (the clusters when clustering
    /// applied), i.e. what the solver actually applied.
    pub fn hand_object_contact(&self) -> (f64, f64) {
        let Some((_, obj_colliders)) = &self.object else {
            return (0.0, 0.0);
        };
        let dt = self.template.params.dt as f64;
        let (mut impulse, mut depth) = (0.0f64, 0.0f64);
        for &oc in obj_colliders {
            for pair in self.world.contact_pairs_with(oc) {
                let other = if pair.collider1 == oc {
                    pair.collider2
                } else {
                    pair.collider1
                };
                if !self.hand_colliders.contains(&other) {
                    continue;
                }
                impulse += pair.total_impulse_magnitude() as f64;
                for m in pair.manifolds() {
                    for p in &m.points {
                        depth = depth.max(-p.dist as f64);
                    }
                }
            }
        }
        (impulse / dt, depth)
    }

    /// Smallest distance between the object and any hand collider, up to `max` (returns `max` when all
    /// are farther). Exact parry queries on the current poses, independent of rapier's contact cache.
    pub fn object_hand_distance(&self, max: f64) -> f64 {
        let Some((_, obj_colliders)) = &self.object else {
            return max;
        };
        let mut best = max as f32;
        for &oc in obj_colliders {
            let o = &self.world.colliders[oc];
            let op = collider_pose(&self.world, o);
            let oa = o.shape().compute_aabb(&op).loosened(best);
            for &hc in &self.hand_colliders {
                let h = &self.world.colliders[hc];
                let hp = collider_pose(&self.world, h);
                if !h.shape().compute_aabb(&hp).intersects(&oa) {
                    continue;
                }
                if let Ok(d) = query::distance(&op, o.shape(), &hp, h.shape()) {
                    best = best.min(d.distance);
                }
            }
        }
        best as f64
    }

    /// Whether the object is within `criteria.touch_distance` of a hand collider.
    pub fn object_touches_hand(&self) -> bool {
        let tol = self.template.config.criteria.touch_distance;
        self.object_hand_distance(tol + 1e-3) <= tol
    }

    /// The rapier world (for tests and diagnostics).
    pub fn world(&self) -> &PhysicsWorld {
        &self.world
    }

    /// Mutable access to the rapier world (tests).
    pub fn world_mut(&mut self) -> &mut PhysicsWorld {
        &mut self.world
    }

    /// Hand collider handles.
    pub fn hand_colliders(&self) -> &[ColliderHandle] {
        &self.hand_colliders
    }

    /// The object's body and collider handles, once placed.
    pub fn object_handles(&self) -> Option<(RigidBodyHandle, &[ColliderHandle])> {
        self.object.as_ref().map(|(b, c)| (*b, c.as_slice()))
    }
}

// ------------------------------------------------------------------------------------------------
// Snapshots (the rollout's warm-up reuse)
// ------------------------------------------------------------------------------------------------

/// A scene's whole state without its template: [`Scene::snapshot`] takes it, [`Scene::restore`] resumes
/// from it. Stepping a restored scene is bitwise identical to stepping the original
/// (`tests/engine_snapshot.rs`).
///
/// Rapier's `PhysicsWorld` is not `Clone`, but every part holding simulation state is (bodies,
/// colliders, joints, islands, broad and narrow phase with their contact manifolds and warm-start
/// impulses, CCD); its two pipelines hold only per-step workspace (rapier: "contains only workspace data")
/// and are made afresh. Collider shapes are `Arc`s, shared with the original, not copied.
pub struct SceneSnapshot {
    world: PhysicsWorld,
    links: Vec<RigidBodyHandle>,
    hand_colliders: Vec<ColliderHandle>,
    fixed_colliders: Vec<ColliderHandle>,
    multibody: MultibodyIndex,
    mb_links: Vec<usize>,
    dofs: [usize; NUM_JOINTS],
    object: Option<(RigidBodyHandle, Vec<ColliderHandle>)>,
    friction: Option<HandObjectFriction>,
}

/// A copy of `w` (see [`SceneSnapshot`]).
fn clone_world(w: &PhysicsWorld) -> PhysicsWorld {
    PhysicsWorld {
        gravity: w.gravity,
        integration_parameters: w.integration_parameters,
        physics_pipeline: PhysicsPipeline::new(),
        collision_pipeline: CollisionPipeline::new(),
        islands: w.islands.clone(),
        broad_phase: w.broad_phase.clone(),
        narrow_phase: w.narrow_phase.clone(),
        bodies: w.bodies.clone(),
        colliders: w.colliders.clone(),
        impulse_joints: w.impulse_joints.clone(),
        multibody_joints: w.multibody_joints.clone(),
        soft_bodies: w.soft_bodies.clone(),
        ccd_solver: w.ccd_solver.clone(),
    }
}

impl<'t> Scene<'t> {
    /// The scene's state now (between steps).
    pub fn snapshot(&self) -> SceneSnapshot {
        SceneSnapshot {
            world: clone_world(&self.world),
            links: self.links.clone(),
            hand_colliders: self.hand_colliders.clone(),
            fixed_colliders: self.fixed_colliders.clone(),
            multibody: self.multibody,
            mb_links: self.mb_links.clone(),
            dofs: self.dofs,
            object: self.object.clone(),
            friction: self.friction.clone(),
        }
    }

    /// A scene in the state of `snapshot`, which must come from a scene of `template`.
    pub fn restore(template: &'t SceneTemplate, snapshot: &SceneSnapshot) -> Scene<'t> {
        let s = snapshot;
        Scene {
            template,
            world: clone_world(&s.world),
            links: s.links.clone(),
            hand_colliders: s.hand_colliders.clone(),
            fixed_colliders: s.fixed_colliders.clone(),
            multibody: s.multibody,
            mb_links: s.mb_links.clone(),
            dofs: s.dofs,
            object: s.object.clone(),
            friction: s.friction.clone(),
            projection: SurfaceProjection::of(&template.config),
        }
    }
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// A speed over its divergence limit; NaN counts as over (a non-finite state has diverged).
fn exceeds(speed: f64, limit: f64) -> bool {
    speed.is_nan() || speed > limit
}
