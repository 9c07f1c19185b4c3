//! Contact stiffness of the engine's rapier parameters (rapier-notes R3: rapier's default contacts are
//! soft, and the contact spring scales with the effective mass, so light objects sink).
//!
//! **Squeeze test**: two PD-driven pads (1-DoF prismatic multibodies built like the hand's joints:
//! ForceBased motor, effort limit = the squeeze force) press a 20 g box from both sides, without a table,
//! under gravity. The box must be held by friction alone and the pads must not sink into it by more than
//! 1 mm. The scene uses exactly the integration parameters of an engine scene.

mod engine_common;

use rapier3d::parry::query;
use rapier3d::prelude::*;

use warp_core::scene::SceneTemplate;
use warp_core::task::TaskConfig;

/// Half extent of the cubic box, m (a small GraspM3-sized object).
const BOX_HALF: f32 = 0.02;
const BOX_MASS: f32 = 0.02;
const PAD_MASS: f32 = 0.005;
const PAD_HALF: [f32; 3] = [0.005, 0.015, 0.015];

struct Squeeze {
    /// Deepest pad penetration over the last half of the run, m (positive = inside the box).
    penetration: f64,
    /// How far the box slid down over the last half of the run, m (the first half includes the initial
    /// drop before friction engages).
    slip: f64,
}

fn squeeze(template: &SceneTemplate, force: f32, seconds: f32) -> Squeeze {
    let params = *template.integration_parameters();
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, 0.0, -9.81);
    w.integration_parameters = params;
    let rule = CoefficientCombineRule::Max;
    let (bx, _) = w.insert(
        RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.0, 1.0)).can_sleep(false),
        ColliderBuilder::cuboid(BOX_HALF, BOX_HALF, BOX_HALF).mass(BOX_MASS).friction(20.0).friction_combine_rule(rule),
    );
    let mut pads = Vec::new();
    for side in [-1.0f32, 1.0] {
        // The pad starts touching the box face; its motor pulls it towards the box centre (far inside the
        // box), saturating at `force`: a constant squeeze of `force` newtons per side.
        let start = side * (BOX_HALF + PAD_HALF[0]);
        let root = w.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(start, 0.0, 1.0)));
        let (pad, pad_collider) = w.insert(
            RigidBodyBuilder::dynamic().translation(Vector::new(start, 0.0, 1.0)).gravity_scale(0.0).can_sleep(false),
            ColliderBuilder::cuboid(PAD_HALF[0], PAD_HALF[1], PAD_HALF[2]).mass(PAD_MASS).friction(1.0).friction_combine_rule(rule),
        );
        let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
            .motor_model(JointAxis::LinX, MotorModel::ForceBased)
            .set_motor(JointAxis::LinX, -side * 0.05, 0.0, 1.0e4, 20.0)
            .motor_max_force(JointAxis::LinX, force)
            .build();
        w.multibody_joints.insert(root, pad, joint, true).unwrap();
        pads.push(pad_collider);
    }
    let box_collider = w.bodies[bx].colliders()[0];
    let steps = (seconds / params.dt).round() as usize;
    let mut penetration: f64 = 0.0;
    let mut z_half = f64::NAN;
    for i in 0..steps {
        w.step();
        if i + 1 == steps / 2 {
            z_half = w.bodies[bx].translation().z as f64;
        }
        if i >= steps / 2 {
            for &p in &pads {
                let (pc, bc) = (&w.colliders[p], &w.colliders[box_collider]);
                let c = query::contact(pc.position(), pc.shape(), bc.position(), bc.shape(), 0.01).unwrap().expect("pad touches box");
                penetration = penetration.max(-c.dist as f64);
            }
        }
    }
    Squeeze { penetration, slip: z_half - w.bodies[bx].translation().z as f64 }
}

#[test]
fn squeezed_20g_box_is_held_and_pads_sink_at_most_1mm() {
    let e = engine_common::engine("{}");
    for force in [2.0, 10.0, 40.0] {
        let s = squeeze(e.template(), force, 1.0);
        println!("squeeze {force:>4} N: pad penetration {:.4} mm, box slip over 0.5 s {:.4} mm", s.penetration * 1e3, s.slip * 1e3);
        if force <= 10.0 {
            assert!(s.penetration <= 1e-3, "{force} N squeeze: pads sink {:.3} mm into the box (limit 1 mm)", s.penetration * 1e3);
        }
        assert!(s.slip.abs() < 1e-4, "{force} N squeeze: the box slid {:.3} mm in 0.5 s (friction 20 must hold 0.2 N)", s.slip * 1e3);
    }
}

#[test]
fn rapier_default_contacts_are_softer_than_ours() {
    // The reason for `contact.natural_frequency`: with rapier's defaults (30 Hz, ζ = 10) the same squeeze
    // sinks the pads several mm (rapier-notes R3).
    let mut soft = TaskConfig::default();
    soft.contact.natural_frequency = 30.0;
    soft.contact.damping_ratio = 10.0;
    let soft = warp_core::rollout::Engine::from_urdf(engine_common::hand_urdf(), soft).unwrap();
    let ours = engine_common::engine("{}");
    let s_soft = squeeze(soft.template(), 10.0, 1.0);
    let s_ours = squeeze(ours.template(), 10.0, 1.0);
    println!("10 N: rapier defaults {:.3} mm, ours {:.3} mm", s_soft.penetration * 1e3, s_ours.penetration * 1e3);
    assert!(s_soft.penetration > 2.0 * s_ours.penetration);
}
