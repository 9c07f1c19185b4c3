//! Contact stiffness of the engine's rapier parameters (rapier-notes R3: rapier's default contacts are
//! soft, and the contact spring scales with the effective mass, so light objects sink).
//!
//! **Squeeze test**: two PD-driven pads (1-DoF prismatic multibodies built like the hand's joints:
//! ForceBased motor, effort limit = the squeeze force) press a 20 g box from both sides, without a table,
//! under gravity. The box must be held by friction alone and the pads must not sink into it by more than
//! 1 mm. The scene uses exactly the integration parameters of an engine scene.
//!
//! Rapier's contact spring and push-back capacity scale with the pair's effective mass, so the pads are
//! built as the hand's fingers are simulated: a 5 g link (a bare O6 finger link) plus its drive's armature,
//! reflected to the fingertip (armature / lever², [`FINGER_LEVER`]). With the engine's finger armature
//! (0.001 kg·m², `task::FINGER_ARMATURE`, both profiles) that passes the 1 mm bar; Isaac's bare links
//! (armature 0) would not, and [`bare_finger_links_sink_deeper`] records how far they sink. 1 kg pads
//! (near-kinematic) bound the box side alone.

mod engine_common;

use rapier3d::prelude::*;

use warp_core::friction::HandObjectFriction;
use warp_core::scene::SceneTemplate;
use warp_core::task::TaskConfig;

/// Half extent of the cubic box, m (a small GraspM3-sized object).
const BOX_HALF: f32 = 0.02;
const BOX_MASS: f32 = 0.02;
/// Pad mass, kg: heavy enough to be effectively kinematic against the 20 g box.
const PAD_MASS: f32 = 1.0;
/// A bare O6 finger link (o6-hand.md: 1.4–12 g).
const LIGHT_PAD_MASS: f32 = 0.005;
/// Distance from a finger's MCP joint to its tip, m (o6-hand.md: proximal 3.7 cm + distal ≈ 3.3 cm): the
/// longest lever, i.e. the lightest reflected armature a fingertip contact sees.
const FINGER_LEVER: f64 = 0.07;

/// The linear armature of a pad that stands for a finger driven with `config`'s finger drive, kg.
fn finger_pad_armature(config: &TaskConfig) -> f32 {
    (config.hand_model.finger_drive.armature / (FINGER_LEVER * FINGER_LEVER)) as f32
}
const PAD_HALF: [f32; 3] = [0.005, 0.015, 0.015];

struct Squeeze {
    /// Deepest pad penetration over the last half of the run, m (positive = inside the box).
    penetration: f64,
    /// How far the box slid down over the last half of the run, m (the first half includes the initial
    /// drop before friction engages).
    slip: f64,
    /// Distance of the box from its start at the end, m.
    moved: f64,
}

fn squeeze(template: &SceneTemplate, force: f32, pad_mass: f32, pad_armature: f32, seconds: f32) -> Squeeze {
    squeeze_with(template, force, pad_mass, pad_armature, seconds, None)
}

/// One step of `w`, through the friction hook when given (as `Scene::step` does).
fn step_world(w: &mut PhysicsWorld, hook: Option<&HandObjectFriction>) {
    match hook {
        Some(h) => {
            h.begin_step();
            w.step_with_events(h, &());
        }
        None => w.step(),
    }
}

/// [`squeeze`] with the friction-anchor hook of `warp_core::anchors` on the box's contacts when given.
fn squeeze_with(
    template: &SceneTemplate,
    force: f32,
    pad_mass: f32,
    pad_armature: f32,
    seconds: f32,
    anchors: Option<&HandObjectFriction>,
) -> Squeeze {
    let params = *template.integration_parameters();
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, 0.0, -9.81);
    w.integration_parameters = params;
    let rule = CoefficientCombineRule::Max;
    let (bx, _) = w.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.0, 0.0, 1.0))
            .can_sleep(false),
        ColliderBuilder::cuboid(BOX_HALF, BOX_HALF, BOX_HALF)
            .mass(BOX_MASS)
            .friction(20.0)
            .friction_combine_rule(rule)
            .active_hooks(if anchors.is_some() {
                ActiveHooks::MODIFY_SOLVER_CONTACTS
            } else {
                ActiveHooks::empty()
            }),
    );
    let mut pads = Vec::new();
    for side in [-1.0f32, 1.0] {
        // The pad starts touching the box face; its motor pulls it towards the box centre (far inside the
        // box), saturating at `force`: a constant squeeze of `force` newtons per side.
        let start = side * (BOX_HALF + PAD_HALF[0]);
        let root = w.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(start, 0.0, 1.0)));
        let (pad, pad_collider) = w.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(start, 0.0, 1.0))
                .gravity_scale(0.0)
                .can_sleep(false),
            ColliderBuilder::cuboid(PAD_HALF[0], PAD_HALF[1], PAD_HALF[2])
                .mass(pad_mass)
                .friction(1.0)
                .friction_combine_rule(rule),
        );
        let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
            .motor_model(JointAxis::LinX, MotorModel::ForceBased)
            .set_motor(JointAxis::LinX, -side * 0.05, 0.0, 1.0e4, 20.0)
            .motor_max_force(JointAxis::LinX, force)
            .build();
        let link = w.multibody_joints.insert(root, pad, joint, true).unwrap();
        let (mb, id) = w.multibody_joints.get_mut(link).unwrap();
        let dof = mb.link(id).unwrap().assembly_id(); // not 0: the fixed root may keep 6 locked DoFs
        mb.armature_mut()[dof] = pad_armature;
        pads.push(pad_collider);
    }
    let steps = (seconds / params.dt).round() as usize;
    let mut penetration: f64 = 0.0;
    let mut z_half = f64::NAN;
    for i in 0..steps {
        step_world(&mut w, anchors);
        if i + 1 == steps / 2 {
            z_half = w.bodies[bx].translation().z as f64;
        }
        if i >= steps / 2 {
            // Depth along the squeeze axis: how far each pad's inner face is inside the box face (the box
            // barely rotates; this also counts a pad that went clean through).
            let bx_x = w.bodies[bx].translation().x as f64;
            for &p in &pads {
                let px = w.colliders[p].translation().x as f64;
                let depth = (BOX_HALF + PAD_HALF[0]) as f64 - (px - bx_x).abs();
                penetration = penetration.max(depth);
            }
        }
    }
    let t = w.bodies[bx].translation();
    let moved = ((t.x as f64).powi(2) + (t.y as f64).powi(2) + (t.z as f64 - 1.0).powi(2)).sqrt();
    Squeeze {
        penetration,
        slip: z_half - t.z as f64,
        moved,
    }
}

#[test]
fn squeezed_20g_box_is_held_and_finger_pads_sink_at_most_1mm() {
    // 5 g finger pads with the engine's finger armature (both profiles), and 1 kg pads.
    let e = engine_common::engine("{}");
    let armature = finger_pad_armature(e.config());
    assert!(armature > 0.0, "the engine's fingers carry armature");
    for force in [2.0, 10.0] {
        for (what, mass, arm) in [("finger pads", LIGHT_PAD_MASS, armature), ("1 kg pads", PAD_MASS, 0.0)] {
            let s = squeeze(e.template(), force, mass, arm, 1.0);
            println!(
                "squeeze {force:>4} N, {what}: penetration {:.4} mm, box slip over 0.5 s {:.4} mm",
                s.penetration * 1e3,
                s.slip * 1e3
            );
            assert!(
                s.penetration <= 1e-3,
                "{force} N squeeze, {what}: pads sink {:.3} mm into the box (limit 1 mm)",
                s.penetration * 1e3
            );
            assert!(
                s.slip.abs() < 1e-4,
                "{force} N squeeze, {what}: the box slid {:.3} mm in 0.5 s (friction 20 must hold 0.2 N)",
                s.slip * 1e3
            );
        }
    }
}

#[test]
fn challenge_holds_a_saturated_finger_at_the_surface() {
    // `challenge`'s surface contacts (task::SURFACE_CONTACT_FREQUENCY, SURFACE_FINGER_EFFORT): finger pads
    // pressing with the tip force of a saturated finger (effort / lever) stay at the box's surface and
    // friction holds the box; the same squeeze against the 120 Hz contacts of `physical` sinks several
    // times deeper (docs/fidelity.md: ≈ 1 cm in GraspM3 replays with the 500 N·m effort).
    let challenge = engine_common::engine(r#"{"profile": "challenge"}"#);
    let force = (challenge.config().hand_model.finger_drive.max_force / FINGER_LEVER) as f32;
    let soft = engine_common::engine(
        r#"{"profile": "challenge", "contact": {"natural_frequency": 120, "static_natural_frequency": 120}}"#,
    );
    let arm = finger_pad_armature(challenge.config());
    let [surface, sunk] = [&challenge, &soft].map(|e| squeeze(e.template(), force, LIGHT_PAD_MASS, arm, 1.0));
    println!(
        "saturated pads at {force:.0} N: {:.3} mm deep at 600 Hz (box slip {:.4} mm), {:.3} mm at 120 Hz",
        surface.penetration * 1e3,
        surface.slip * 1e3,
        sunk.penetration * 1e3
    );
    assert!(surface.penetration < 1e-3, "{:.3} mm deep", surface.penetration * 1e3);
    assert!(surface.slip.abs() < 1e-4, "the box slid {:.3} mm", surface.slip * 1e3);
    assert!(
        sunk.penetration > 3.0 * surface.penetration,
        "{:.3} mm at 120 Hz",
        sunk.penetration * 1e3
    );
}

/// The largest steady normal force one soft contact can push back with: rapier solves a penetrating
/// contact for the push-out velocity b ≤ `max_corrective_velocity` softened by its CFM coefficient c, so at
/// rest the impulse per substep h is λ = m_eff·b / c, i.e. F_max = m_eff · v_max / (c · h).
fn contact_force_capacity(template: &SceneTemplate, m_eff: f32) -> f32 {
    let p = template.integration_parameters();
    let h = p.dt / p.num_solver_iterations as f32;
    m_eff * p.max_corrective_velocity() / (p.contact_softness.cfm_coeff(h) * h)
}

#[test]
fn squeezes_beyond_the_contact_force_capacity_push_through() {
    let e = engine_common::engine("{}");
    let m_eff = 1.0 / (1.0 / BOX_MASS + 1.0 / PAD_MASS);
    let cap = contact_force_capacity(e.template(), m_eff);
    println!("contact force capacity for the 20 g box and 1 kg pads: {cap:.1} N");
    // Below the capacity the contact is a spring: its penetration grows in proportion to the force
    // (measured against the 10 N squeeze) and the box stays put.
    let reference = squeeze(e.template(), 10.0, PAD_MASS, 0.0, 1.0);
    let below = squeeze(e.template(), 0.5 * cap, PAD_MASS, 0.0, 1.0);
    let spring = reference.penetration * 0.5 * f64::from(cap) / 10.0;
    assert!(
        below.penetration < 1.3 * spring && below.slip.abs() < 1e-4,
        "{:.2} mm at half the capacity, {:.2} mm expected from the 10 N squeeze",
        below.penetration * 1e3,
        spring * 1e3
    );
    // At twice the capacity the contact cannot push back: the pads sink far past the 1 mm mark or the box
    // is squeezed out of the grip.
    let above = squeeze(e.template(), 2.0 * cap, PAD_MASS, 0.0, 1.0);
    println!(
        "at {:.1} N: penetration {:.2} mm; at {:.1} N: penetration {:.2} mm, box moved {:.3} m",
        0.5 * cap,
        below.penetration * 1e3,
        2.0 * cap,
        above.penetration * 1e3,
        above.moved
    );
    assert!(
        above.penetration > 5e-3 || above.moved > 0.01,
        "{:.2} mm / {:.3} m at twice the capacity",
        above.penetration * 1e3,
        above.moved
    );
}

#[test]
fn the_contact_config_reaches_rapiers_integration_parameters() {
    let d = engine_common::engine("{}");
    let p = d.template().integration_parameters();
    assert!(p.friction_in_bias_pass && p.friction_model == FrictionModel::Simplified);
    assert_eq!(p.normalized_max_corrective_velocity, 1.0);
    let e = engine_common::engine(
        r#"{"contact": {"friction_model": "coulomb", "friction_in_bias_pass": false, "max_corrective_velocity": 0.3}}"#,
    );
    let p = e.template().integration_parameters();
    assert!(!p.friction_in_bias_pass && p.friction_model == FrictionModel::Coulomb);
    assert_eq!(p.normalized_max_corrective_velocity, 0.3);
    let err = TaskConfig::from_json(r#"{"contact": {"friction_model": "anisotropic"}}"#)
        .unwrap_err()
        .to_string();
    assert!(err.contains("friction_model") || err.contains("anisotropic"), "{err}");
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
    let s_soft = squeeze(soft.template(), 10.0, PAD_MASS, 0.0, 1.0);
    let s_ours = squeeze(ours.template(), 10.0, PAD_MASS, 0.0, 1.0);
    println!(
        "10 N: rapier defaults {:.3} mm, ours {:.3} mm",
        s_soft.penetration * 1e3,
        s_ours.penetration * 1e3
    );
    assert!(s_soft.penetration > 2.0 * s_ours.penetration);
}

#[test]
fn bare_finger_links_sink_deeper() {
    // Isaac's armature 0: the pads are bare 5 g links, the contact pair is ~5× lighter than with 1 kg pads,
    // and rapier's mass-scaled contact is softer and weaker. Recorded, and bounded so a regression shows.
    let e = engine_common::engine(r#"{"profile": "challenge", "hand_model": {"finger_drive": {"armature": 0.0}}}"#);
    assert_eq!(finger_pad_armature(e.config()), 0.0);
    let heavy = squeeze(e.template(), 10.0, PAD_MASS, 0.0, 1.0);
    let bare = squeeze(e.template(), 10.0, LIGHT_PAD_MASS, 0.0, 1.0);
    let engine = engine_common::engine(r#"{"profile": "challenge"}"#);
    let armed = squeeze(
        engine.template(),
        10.0,
        LIGHT_PAD_MASS,
        finger_pad_armature(engine.config()),
        1.0,
    );
    println!(
        "10 N: 1 kg pads {:.3} mm, bare 5 g pads {:.3} mm, 5 g pads with the engine's finger armature {:.3} mm",
        heavy.penetration * 1e3,
        bare.penetration * 1e3,
        armed.penetration * 1e3
    );
    assert!(bare.penetration > heavy.penetration && bare.penetration > armed.penetration);
    assert!(
        bare.penetration < 2e-2,
        "5 g pads sink {:.2} mm",
        bare.penetration * 1e3
    );
}

/// How far a 20 g box resting on a fixed table (friction 1, rule Max) slides while pressed down with `press`
/// newtons and pushed sideways with `push` newtons, m: over the second of two `half`-second spans (the
/// first holds the elastic onset); the forces start once the box has settled.
fn pushed_box_slide(template: &SceneTemplate, press: f32, push: f32, half: f32) -> f64 {
    let params = *template.integration_parameters();
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, 0.0, -9.81);
    w.integration_parameters = params;
    let rule = CoefficientCombineRule::Max;
    w.insert(
        RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.1)),
        ColliderBuilder::cuboid(0.5, 0.5, 0.1)
            .friction(1.0)
            .friction_combine_rule(rule),
    );
    let (bx, _) = w.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.0, 0.0, BOX_HALF))
            .can_sleep(false),
        ColliderBuilder::cuboid(BOX_HALF, BOX_HALF, BOX_HALF)
            .mass(BOX_MASS)
            .friction(1.0)
            .friction_combine_rule(rule),
    );
    let settle = (0.5 / params.dt).round() as usize;
    for _ in 0..settle {
        w.step();
    }
    w.bodies[bx].add_force(Vector::new(push, 0.0, -press), true);
    let span = (half / params.dt).round() as usize;
    for _ in 0..span {
        w.step();
    }
    let x0 = w.bodies[bx].translation().x as f64;
    for _ in 0..span {
        w.step();
    }
    w.bodies[bx].translation().x as f64 - x0
}

#[test]
fn friction_sticks_inside_its_cone() {
    // The MuJoCo cross-check turns on MuJoCo's noslip pass because MuJoCo's soft friction creeps inside the
    // cone (test_crosscheck.py); rapier's Coulomb rows must not: pushed at half its friction limit
    // (μ = 1, 1 N against 2 N + its weight), the box stays put; at 1.5× the limit it slides away.
    let e = engine_common::engine("{}");
    let stuck = pushed_box_slide(e.template(), 2.0, 1.0, 0.25);
    let slides = pushed_box_slide(e.template(), 2.0, 3.3, 0.25);
    println!(
        "pushed at half the friction limit: {:.5} mm in 0.25 s; at 1.5x: {:.1} mm",
        stuck * 1e3,
        slides * 1e3
    );
    assert!(
        stuck.abs() < 1e-5,
        "the box crept {:.4} mm in 0.25 s inside the friction cone",
        stuck * 1e3
    );
    // 1.1 N net on 20 g: 55 m/s², about 1 m/s after the first 0.25 s
    assert!(
        slides > 0.1,
        "the box moved only {:.3} mm beyond the friction limit",
        slides * 1e3
    );
}

/// A world with gravity and `params`: a 50 kg plate floating without gravity (so that a body on it makes a
/// dynamic–dynamic pair, like a hand–object contact) and a 20 g body of `shape` (friction 1) resting on it,
/// its rotations locked if asked, its contacts through the friction hook if `hooked`. Returns (world,
/// plate, body).
fn on_floating_plate(
    params: IntegrationParameters,
    shape: ColliderBuilder,
    lock_rotations: bool,
    hooked: bool,
) -> (PhysicsWorld, RigidBodyHandle, RigidBodyHandle) {
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, 0.0, -9.81);
    w.integration_parameters = params;
    let hooks = if hooked {
        ActiveHooks::MODIFY_SOLVER_CONTACTS
    } else {
        ActiveHooks::empty()
    };
    let (plate, _) = w.insert(
        RigidBodyBuilder::dynamic().gravity_scale(0.0).can_sleep(false),
        ColliderBuilder::cuboid(0.1, 0.1, 0.01).mass(50.0).friction(1.0),
    );
    let mut body = RigidBodyBuilder::dynamic()
        .translation(Vector::new(0.0, 0.0, 0.01 + BOX_HALF))
        .can_sleep(false);
    if lock_rotations {
        body = body.lock_rotations();
    }
    let (bx, _) = w.insert(body, shape.mass(BOX_MASS).friction(1.0).active_hooks(hooks));
    (w, plate, bx)
}

/// A 20 g box resting on a heavy dynamic plate (gravity on the box only; the plate floats, so the pair is
/// dynamic–dynamic like a hand–object contact) is displaced 1 mm sideways relative to the plate after its
/// contacts formed. Returns the box's sideways offset from its resting place after `steps` more steps,
/// and the hook's (kept, renewed) counts of the last step.
fn drift_after_nudge(anchors: Option<&HandObjectFriction>, steps: usize) -> (f64, Option<(usize, usize)>) {
    let e = engine_common::engine("{}");
    let box_shape = ColliderBuilder::cuboid(BOX_HALF, BOX_HALF, BOX_HALF);
    let (mut w, _, bx) = on_floating_plate(
        *e.template().integration_parameters(),
        box_shape,
        false,
        anchors.is_some(),
    );
    let step = |w: &mut PhysicsWorld| step_world(w, anchors);
    for _ in 0..60 {
        step(&mut w);
    }
    let rest = w.bodies[bx].translation().y as f64;
    let mut t = w.bodies[bx].translation();
    t.y += 1e-3;
    w.bodies[bx].set_translation(t, true);
    for _ in 0..steps {
        step(&mut w);
    }
    (
        (w.bodies[bx].translation().y as f64) - rest,
        anchors.map(HandObjectFriction::last_step_counts),
    )
}

#[test]
fn friction_anchors_pull_a_sticking_contact_back_to_its_material_points() {
    // Without anchors rapier's friction keeps the box where it was put (its points are refreshed every step).
    let e = engine_common::engine("{}");
    let (plain, _) = drift_after_nudge(None, 30);
    assert!(
        (plain - 1e-3).abs() < 1e-4,
        "no anchors: {plain:.5} m from rest (1 mm nudge kept)"
    );
    // With anchors the friction rows pull the stored material points together: the nudge is undone.
    let h = HandObjectFriction::anchors(0.025, 0.99, e.config().timing.physics_dt);
    let (anchored, counts) = drift_after_nudge(Some(&h), 30);
    println!("1 mm nudge: {plain:.5} m without anchors, {anchored:.5} m with; hook counts {counts:?}");
    assert!(
        anchored.abs() < 2e-4,
        "anchors: {anchored:.5} m from rest after the 1 mm nudge"
    );
    let (kept, renewed) = counts.unwrap();
    assert!(
        kept >= 4 && renewed == 0,
        "a resting box keeps its 4 anchors ({kept} kept, {renewed} renewed)"
    );
    // A nudge beyond the break distance re-anchors: the box stays where it was put.
    let far = HandObjectFriction::anchors(5e-4, 0.99, e.config().timing.physics_dt);
    let (broken, _) = drift_after_nudge(Some(&far), 30);
    assert!(
        (broken - 1e-3).abs() < 1e-4,
        "break distance 0.5 mm: {broken:.5} m from rest"
    );
}

#[test]
fn friction_creep_slides_a_loaded_contact_at_r_times_its_friction_force() {
    // A 20 g ball (one contact point) on the floating plate, pushed sideways by 0.1 N (half its Coulomb
    // limit at μ = 1): rapier's friction holds it still; with creep R its contact slides along the push at
    // R × 0.1 N. (Its rotations are locked so that it slides instead of rolling.)
    let e = engine_common::engine("{}");
    let dt = e.config().timing.physics_dt;
    let run = |hook: Option<&HandObjectFriction>| -> f64 {
        let mut params = *e.template().integration_parameters();
        // Per-point friction impulses, as the hand's multibody contacts have (rapier's simplified model
        // solves rigid–rigid friction per manifold and reports no per-point impulse).
        params.friction_model = FrictionModel::Coulomb;
        let (mut w, plate, bx) = on_floating_plate(params, ColliderBuilder::ball(BOX_HALF), true, hook.is_some());
        // The push also drifts and turns the floating plate: the slide is measured in its frame.
        let rel = |w: &PhysicsWorld| {
            let p = w.bodies[plate].position();
            (p.inverse() * w.bodies[bx].translation()).y as f64
        };
        let step = |w: &mut PhysicsWorld| step_world(w, hook);
        for _ in 0..60 {
            step(&mut w);
        }
        w.bodies[bx].add_force(Vector::new(0.0, 0.1, 0.0), true);
        for _ in 0..30 {
            step(&mut w);
        }
        let y0 = rel(&w);
        for _ in 0..120 {
            step(&mut w);
        }
        (rel(&w) - y0) / (120.0 * dt)
    };
    // Rapier's friction and the persistent anchors hold the box; creep R slides it at R × force.
    let plain = run(None);
    let anchored = run(Some(&HandObjectFriction::anchors(0.025, 0.99, dt)));
    let r = 0.05;
    let creep = run(Some(&HandObjectFriction::creep(r, dt)));
    println!(
        "under 0.1 N: rapier {plain:.2e} m/s, anchors {anchored:.2e} m/s, creep R = {r}: {creep:.4} m/s (R × F = {:.4})",
        r * 0.1
    );
    assert!(plain.abs() < 0.05 * r * 0.1, "rapier's friction alone: {plain:.2e} m/s");
    assert!(anchored.abs() < 0.05 * r * 0.1, "anchors: {anchored:.2e} m/s");
    assert!(
        (creep - r * 0.1).abs() < 0.3 * r * 0.1,
        "creep speed {creep:.4} m/s, expected ≈ {:.4} along the push",
        r * 0.1
    );
}
