//! The hard-contact pass of `contact.surface_projection` ([`warp_core::projection`]) and the patch reduction
//! of `contact.patch_contacts` ([`warp_core::friction`]), on small rigs built like the hand's joints (one
//! multibody of PD-driven prismatic pads, ForceBased motors, the engine's integration parameters).

mod engine_common;

use rapier3d::parry::query;
use rapier3d::prelude::*;

use warp_core::friction::HandObjectFriction;
use warp_core::projection::{Bodies, SurfaceProjection, collider_pose};
use warp_core::task::TaskConfig;

const BOX_HALF: f32 = 0.02;
const BOX_MASS: f32 = 0.02;
const PAD_HALF: [f32; 3] = [0.005, 0.015, 0.015];

fn config(json: &str) -> TaskConfig {
    TaskConfig::from_json(json).unwrap()
}

/// A world with the engine's integration parameters for `json` (the challenge profile).
fn world(json: &str, gravity: f32) -> (PhysicsWorld, TaskConfig) {
    let e = engine_common::engine(json);
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, 0.0, -gravity);
    w.integration_parameters = *e.template().integration_parameters();
    (w, e.config().clone())
}

/// Penetration depth of two colliders (0 when apart), from an exact parry query on their bodies' poses.
fn depth(w: &PhysicsWorld, a: ColliderHandle, b: ColliderHandle) -> f32 {
    let (ca, cb) = (&w.colliders[a], &w.colliders[b]);
    query::contact(
        &collider_pose(w, ca),
        ca.shape(),
        &collider_pose(w, cb),
        cb.shape(),
        0.0,
    )
    .unwrap()
    .map_or(0.0, |c| (-c.dist).max(0.0))
}

/// A prismatic pad along `axis` on the fixed `root` of multibody `parent` (one multibody for all pads),
/// its motor pulling towards `target` with at most `force` N (none when `force` is 0).
#[allow(clippy::too_many_arguments)]
fn pad(
    w: &mut PhysicsWorld,
    root: RigidBodyHandle,
    at: Vector,
    axis: JointAxis,
    shape: SharedShape,
    mass: f32,
    target: f32,
    force: f32,
) -> (RigidBodyHandle, ColliderHandle) {
    let (body, collider) = w.insert(
        RigidBodyBuilder::dynamic()
            .translation(at)
            .gravity_scale(0.0)
            .can_sleep(false),
        ColliderBuilder::new(shape)
            .mass(mass)
            .friction(1.0)
            .friction_combine_rule(CoefficientCombineRule::Max),
    );
    let root_at = w.bodies[root].translation();
    let mut b = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
        .local_frame1(Pose::from_parts(at - root_at, joint_rotation(axis)))
        .local_frame2(Pose::from_rotation(joint_rotation(axis)));
    if force > 0.0 {
        b = b
            .motor_model(JointAxis::LinX, MotorModel::ForceBased)
            .set_motor(JointAxis::LinX, target, 0.0, 1.0e4, 20.0)
            .motor_max_force(JointAxis::LinX, force);
    }
    w.multibody_joints.insert(root, body, b.build(), true).unwrap();
    (body, collider)
}

/// The frame rotation that puts the joint's local X on `axis` (world X or Z).
fn joint_rotation(axis: JointAxis) -> Rotation {
    match axis {
        JointAxis::LinX => Rotation::IDENTITY,
        _ => Rotation::from_rotation_arc(Vector::X, Vector::Z),
    }
}

fn multibody_of(w: &PhysicsWorld, body: RigidBodyHandle) -> MultibodyIndex {
    w.multibody_joints.rigid_body_link(body).unwrap().multibody
}

#[test]
fn a_penetration_is_split_by_inverse_mass() {
    // A ball pad (no motor, no damping) overlapping a free ball by 3 mm along x, no gravity: one row whose
    // normal runs through both centres, so neither turns. The pass must leave exactly the slop, and move the
    // two by their shares of the inverse mass: pad 1/(m + armature), object 1/m_o.
    let (mut w, cfg) = world(r#"{"profile": "challenge"}"#, 0.0);
    let root = w.insert_body(RigidBodyBuilder::fixed());
    let (r_pad, r_obj, overlap) = (0.01f32, 0.02f32, 0.003f32);
    let (m_pad, armature) = (0.05f32, 0.01f32);
    let (pb, pc) = pad(
        &mut w,
        root,
        Vector::ZERO,
        JointAxis::LinX,
        SharedShape::ball(r_pad),
        m_pad,
        0.0,
        0.0,
    );
    let x_obj = r_pad + r_obj - overlap;
    let (ob, oc) = w.insert(
        RigidBodyBuilder::dynamic().translation(Vector::new(x_obj, 0.0, 0.0)),
        ColliderBuilder::ball(r_obj).mass(BOX_MASS),
    );
    let mbi = multibody_of(&w, pb);
    {
        let link = *w.multibody_joints.rigid_body_link(pb).unwrap();
        let mb = w.multibody_joints.get_multibody_mut(link.multibody).unwrap();
        let dof = mb.link(link.id).unwrap().assembly_id();
        mb.armature_mut()[dof] = armature;
        mb.damping_mut().fill(0.0);
    }
    // One step of 10⁻⁷ s builds the contact manifold and factorises M + armature (dt·damping ≈ 0) while
    // moving nothing measurably.
    w.integration_parameters.dt = 1e-7;
    w.step();
    let pass = SurfaceProjection::of(&config(
        r#"{"profile": "challenge", "contact": {"surface_projection": true}}"#,
    ))
    .unwrap();
    assert!(cfg.contact.projection_slop > 0.0);
    let out = pass.apply(
        &mut w,
        &Bodies {
            multibody: mbi,
            hand: &[pc],
            object: ob,
            object_pieces: &[oc],
            fixed: &[],
        },
    );
    assert_eq!((out.hand_rows, out.fixed_rows), (1, 0));
    assert!((out.deepest_hand - overlap).abs() < 2e-6, "{}", out.deepest_hand);
    let excess = overlap - pass.slop;
    let (w_pad, w_obj) = (1.0 / (m_pad + armature), 1.0 / BOX_MASS);
    let obj_moved = w.bodies[ob].translation().x - x_obj;
    let pad_moved = w.bodies[pb].translation().x;
    assert!(
        (obj_moved - excess * w_obj / (w_pad + w_obj)).abs() < 2e-6,
        "object moved {obj_moved}"
    );
    assert!(
        (pad_moved + excess * w_pad / (w_pad + w_obj)).abs() < 2e-6,
        "pad moved {pad_moved}"
    );
    assert!((depth(&w, pc, oc) - pass.slop).abs() < 2e-6);
    assert!(w.bodies[ob].rotation().angle_between(Rotation::IDENTITY) < 1e-6);
}

/// A 20 g box on a fixed table, pressed down by a pad whose drive saturates at `force`; the pass (with its
/// velocity stage) after every step when `projection`. Returns (deepest pad–box, deepest box–table
/// penetration) over the last half second, and how far the pad's face ends above the box's top.
fn press(json: &str, force: f32, projection: bool) -> (f32, f32, f32) {
    let (mut w, _) = world(json, 9.81);
    let top = 0.6f32;
    let table = w.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, top - 0.05)));
    let tc = w.insert_collider(ColliderBuilder::cuboid(0.5, 0.5, 0.05), Some(table));
    let (ob, oc) = w.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.0, 0.0, top + BOX_HALF))
            .can_sleep(false),
        ColliderBuilder::cuboid(BOX_HALF, BOX_HALF, BOX_HALF)
            .mass(BOX_MASS)
            .friction(20.0),
    );
    let pad_z = top + 2.0 * BOX_HALF + PAD_HALF[2];
    let root = w.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, pad_z)));
    let shape = SharedShape::cuboid(PAD_HALF[0], PAD_HALF[1], PAD_HALF[2]);
    // The motor pulls the pad 5 cm down, far inside the box: a constant push of `force`.
    let (pb, pc) = pad(
        &mut w,
        root,
        Vector::new(0.0, 0.0, pad_z),
        JointAxis::LinZ,
        shape,
        0.2,
        -0.05,
        force,
    );
    let mbi = multibody_of(&w, pb);
    let pass = SurfaceProjection::of(&config(&format!(
        r#"{{"profile": "challenge", "contact": {{"surface_projection": {projection}, "projection_velocity": true}}}}"#
    )));
    let steps = 120;
    let (mut hand, mut table_depth) = (0.0f32, 0.0f32);
    for i in 0..steps {
        w.step();
        if let Some(p) = &pass {
            p.apply(
                &mut w,
                &Bodies {
                    multibody: mbi,
                    hand: &[pc],
                    object: ob,
                    object_pieces: &[oc],
                    fixed: &[tc],
                },
            );
        }
        if i >= steps / 2 {
            hand = hand.max(depth(&w, pc, oc));
            table_depth = table_depth.max(depth(&w, oc, tc));
        }
    }
    let gap = (w.bodies[pb].translation().z - PAD_HALF[2]) - (w.bodies[ob].translation().z + BOX_HALF);
    (hand, table_depth, gap)
}

#[test]
fn hard_contacts_stop_a_500_newton_push_at_the_surface() {
    // Rapier's soft contacts (120 Hz, `physical`'s) let a 500 N push sink the pad into the box and the box
    // into the table by centimetres; with the pass both stay within the issue's 2 mm, and the pad still rests
    // on the box (the position stage alone lets the sustained push drive the pad through the box: the
    // velocity stage is what stops it).
    let json = r#"{"profile": "challenge", "contact": {"natural_frequency": 120, "static_natural_frequency": 120}}"#;
    let (soft_hand, soft_table, _) = press(json, 500.0, false);
    let (hard_hand, hard_table, gap) = press(json, 500.0, true);
    println!(
        "500 N push: soft {:.2} / {:.2} mm, projected {:.2} / {:.2} mm (pad–box / box–table), pad {:.2} mm above",
        soft_hand * 1e3,
        soft_table * 1e3,
        hard_hand * 1e3,
        hard_table * 1e3,
        gap * 1e3
    );
    assert!(
        soft_hand + soft_table > 1e-2,
        "rapier alone: {soft_hand} + {soft_table} m"
    );
    assert!(hard_hand <= 2e-3 && hard_table <= 2e-3, "{hard_hand} / {hard_table} m");
    assert!(
        (-2e-3..=1e-3).contains(&gap),
        "the pad's face ends {gap} m above the box top"
    );
}

/// Two boxes' faces pressed together (both dynamic, as hand link and object are) under `hook`; how many
/// solver contacts the manifold keeps.
fn solver_contacts_kept(hook: &HandObjectFriction) -> usize {
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::ZERO;
    let (_, a) = w.insert(
        RigidBodyBuilder::dynamic().can_sleep(false),
        ColliderBuilder::cuboid(0.02, 0.02, 0.02).active_hooks(ActiveHooks::MODIFY_SOLVER_CONTACTS),
    );
    let (_, b) = w.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.0, 0.0, 0.0395))
            .can_sleep(false),
        ColliderBuilder::cuboid(0.015, 0.015, 0.02),
    );
    hook.begin_step();
    w.step_with_events(hook, &());
    let pair = w.narrow_phase.contact_pair(a, b).expect("the boxes touch");
    pair.manifolds().iter().map(|m| m.data.solver_contacts.len()).sum()
}

#[test]
fn patches_keep_at_most_the_configured_contacts() {
    let dt = 1.0 / 120.0;
    let all = solver_contacts_kept(&HandObjectFriction::plain(dt));
    assert!(all >= 4, "a face-face manifold has {all} solver contacts");
    assert_eq!(
        solver_contacts_kept(&HandObjectFriction::plain(dt).with_patches(2, 0.0)),
        2
    );
    assert_eq!(
        solver_contacts_kept(&HandObjectFriction::plain(dt).with_patches(3, 0.0)),
        3
    );
    // The 3 cm face's contacts lie within 5 cm of each other: one anchor, as a PhysX patch within its
    // correlation distance.
    assert_eq!(
        solver_contacts_kept(&HandObjectFriction::plain(dt).with_patches(2, 0.05)),
        1
    );
    assert_eq!(
        solver_contacts_kept(&HandObjectFriction::plain(dt).with_patches(0, 0.05)),
        all
    );
}

#[test]
fn the_options_are_validated_and_default_off() {
    let c = config(r#"{"profile": "challenge"}"#);
    assert!(!c.contact.surface_projection && c.contact.patch_contacts == 0);
    assert!(SurfaceProjection::of(&c).is_none());
    let err = TaskConfig::from_json(r#"{"contact": {"projection_slop": -1}}"#).unwrap_err();
    assert!(err.to_string().contains("config.contact.projection_slop"), "{err}");
    let err = TaskConfig::from_json(r#"{"contact": {"projection_iterations": 0}}"#).unwrap_err();
    assert!(
        err.to_string().contains("config.contact.projection_iterations"),
        "{err}"
    );
}
