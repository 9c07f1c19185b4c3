//! The static scene and the hand in free space: settling on the table, spawn height, hand–table
//! filtering, joint tracking, coupled joints, joint friction, and agreement of the simulated multibody with the hand
//! model's own forward kinematics.

mod engine_common;

use engine_common::*;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use warp_core::hand::{JointCommand, NUM_JOINTS};
use warp_core::rollout::{RolloutOptions, Status};
use warp_core::scene::{ObjectParams, Scene};

fn record_one(e: &warp_core::rollout::Engine, ep: warp_core::rollout::Episode) -> warp_core::rollout::EpisodeResult {
    let mut r = e
        .rollout(
            &[ep],
            &RolloutOptions {
                record: vec![true],
                num_threads: Some(1),
                ..Default::default()
            },
        )
        .unwrap();
    let r = r.pop().unwrap();
    assert_eq!(r.status, Status::Ok, "{}", r.status_reason);
    r
}

#[test]
fn a_box_settles_on_the_table_top() {
    let mut e = engine("{}");
    let h = [0.03, 0.02, 0.015];
    let id = register_box(&mut e, "box", h);
    // Upright, and turned so its y half extent is vertical (rotation about x by 90°).
    let turned = *Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2).matrix();
    for (rotation, half_height) in [(Matrix3::identity(), h[2]), (turned, h[1])] {
        let mut ep = episode(id, parked_command(), vec![]);
        ep.rotation = rotation;
        let r = e.observe(&[ep], Some(1)).unwrap().pop().unwrap();
        assert_eq!(r.status, Status::Ok, "{}", r.status_reason);
        let top = e.config().scene.table_top();
        // It spawned 5 mm up (task-spec §5.3) and fell: it rests on the top within 0.5 mm, centred, level.
        assert!(
            (r.settled_pos[2] - (top + half_height)).abs() < 5e-4,
            "settled at {:?}",
            r.settled_pos
        );
        assert!(
            r.settled_pos[0].abs() < 1e-3 && r.settled_pos[1].abs() < 1e-3,
            "{:?}",
            r.settled_pos
        );
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            r.obj_pose0[6],
            r.obj_pose0[3],
            r.obj_pose0[4],
            r.obj_pose0[5],
        ));
        let expect = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rotation));
        assert!(q.angle_to(&expect) < 1e-3, "tilted by {} rad", q.angle_to(&expect));
    }
}

#[test]
fn the_object_spawns_clearance_above_the_table() {
    let mut e = engine("{}");
    let id = register_box(&mut e, "box", [0.03, 0.03, 0.02]);
    let shape = e.objects().get(id, "object_id").unwrap().clone();
    let tpl = e.template();
    let mut s = Scene::new(tpl, &tpl.joint_targets(&parked_command()));
    let r = *Rotation3::from_euler_angles(0.3, 0.2, 0.1).matrix();
    let pose = s.place_object(
        &shape,
        &r,
        &ObjectParams {
            scale: 1.5,
            mass: 0.02,
            friction: 20.0,
        },
    );
    // Independent min z: the lowest rotated, scaled corner.
    let min_z = box_corners([0.0; 3], [0.03, 0.03, 0.02])
        .iter()
        .map(|p| (r * p.coords).z * 1.5)
        .fold(f64::INFINITY, f64::min);
    let expect = 0.6 - min_z + 0.005;
    assert!((pose.translation.z - expect).abs() < 1e-12);
    assert!((s.object_pose().translation.z - expect).abs() < 1e-6);
    assert_eq!((pose.translation.x, pose.translation.y), (0.0, 0.0));
}

/// A free-space plan in the GraspM3 style: the wrist approaches at 6 mm and 0.02 rad per control step
/// (task-spec §7.2: 6.3 mm/frame), the fingers close by up to 0.04 rad per step, far from the object.
fn free_space_plan() -> ([f64; 12], Vec<[f64; 12]>) {
    let start = parked_command();
    let mut plan = Vec::new();
    for k in 1..=40 {
        let mut c = start;
        let t = k as f64;
        c[0] += 0.004 * t;
        c[1] += 0.002 * t;
        c[2] += 0.004 * t;
        c[3] += 0.01 * t;
        c[4] -= 0.015 * t;
        c[5] += 0.02 * t;
        c[6] = (0.03 * t).min(1.2);
        c[7] = 0.29 + (0.005 * t).min(0.2);
        for finger in &mut c[8..12] {
            *finger = (0.04 * t).min(1.4);
        }
        plan.push(c);
    }
    (start, plan)
}

#[test]
fn the_hand_tracks_wrist_and_finger_targets_in_free_space() {
    let mut e = engine("{}");
    let id = register_box(&mut e, "box", [0.02, 0.02, 0.02]);
    let (reset, plan) = free_space_plan();
    let r = record_one(&e, episode(id, reset, plan.clone()));
    let t = r.trace.unwrap();
    assert_eq!(t.joint_pos.len(), plan.len() + 1);
    // the plan stays clear of the object: the contact trace reads exactly zero
    assert_eq!(t.contact.len(), plan.len() + 1);
    assert!(t.contact.iter().all(|c| *c == [0.0, 0.0]), "{:?}", t.contact);
    let hand = e.hand();
    let (mut lin, mut ang, mut finger, mut n) = (0.0, 0.0, 0.0, 0.0);
    for (k, q) in t.joint_pos.iter().enumerate() {
        let target = e.template().joint_targets(if k == 0 { &reset } else { &plan[k - 1] });
        for j in 0..NUM_JOINTS {
            let err = (q[j] - target[j]).abs();
            match j {
                0..=2 => lin += err,
                3..=5 => ang += err,
                _ => finger += err,
            }
        }
        n += 1.0;
    }
    let (lin, ang, finger) = (lin / (3.0 * n), ang / (3.0 * n), finger / (11.0 * n));
    println!(
        "mean |q − q*| at control steps: wrist {:.2e} m, {:.2e} rad; fingers {:.2e} rad",
        lin, ang, finger
    );
    // Isaac achieved 0.1 mm / 0.002 rad on the wrist and 0.002–0.007 rad on free fingers (task-spec §3.3).
    assert!(lin < 1e-4, "wrist position error {lin:.2e} m");
    assert!(ang < 2e-3, "wrist angle error {ang:.2e} rad");
    assert!(finger < 2e-3, "finger error {finger:.2e} rad");
    // Coupled joints follow ratio × their driver's target (task-spec §3.3), independently driven.
    let last = t.joint_pos.last().unwrap();
    let cmd = plan.last().unwrap();
    for (j, joint) in hand.joints.iter().enumerate() {
        if let JointCommand::Coupled { joint: driver, ratio } = joint.command {
            let JointCommand::Action(slot) = hand.joints[driver].command else {
                unreachable!()
            };
            let expect = (ratio * cmd[slot]).clamp(joint.lower, joint.upper);
            assert!(
                (last[j] - expect).abs() < 2e-3,
                "{}: {} vs {ratio} × {} = {expect}",
                joint.name,
                last[j],
                cmd[slot]
            );
        }
    }
}

/// Mean excursion of the finger joints (6..) from their reset positions over a free-space replay's control steps.
fn finger_excursion(config: &str) -> f64 {
    let mut e = engine(config);
    let id = register_box(&mut e, "box", [0.02, 0.02, 0.02]);
    let (reset, plan) = free_space_plan();
    let t = record_one(&e, episode(id, reset, plan)).trace.unwrap();
    let q0 = t.joint_pos[0];
    let sum: f64 = t
        .joint_pos
        .iter()
        .flat_map(|q| (6..NUM_JOINTS).map(move |j| (q[j] - q0[j]).abs()))
        .sum();
    sum / (t.joint_pos.len() * (NUM_JOINTS - 6)) as f64
}

#[test]
fn finger_joint_friction_holds_a_drive_weaker_than_itself() {
    // A 0.05 N·m drive closes the free fingers; dry joint friction well above it (which must also take the
    // wrist's inertial loads: 0.1 N·m does not) holds them where they are, and 0.04 N·m only slows them.
    let free = finger_excursion(r#"{"hand_model": {"finger_drive": {"max_force": 0.05}}}"#);
    let held = finger_excursion(r#"{"hand_model": {"finger_drive": {"max_force": 0.05, "friction": 0.3}}}"#);
    let slowed = finger_excursion(r#"{"hand_model": {"finger_drive": {"max_force": 0.05, "friction": 0.04}}}"#);
    println!("finger excursion: free {free:.4}, friction 0.04 {slowed:.4}, friction 0.3 {held:.4} rad");
    assert!(free > 0.3, "free fingers moved {free} rad");
    assert!(held < 0.01, "fingers under friction moved {held} rad");
    assert!(slowed > held && slowed < free, "{slowed} not between {held} and {free}");
}

#[test]
fn simulated_link_poses_match_the_hand_models_kinematics() {
    let mut e = engine("{}");
    let id = register_box(&mut e, "box", [0.02, 0.02, 0.02]);
    let shape = e.objects().get(id, "object_id").unwrap().clone();
    let (reset, plan) = free_space_plan();
    let tpl = e.template();
    let mut s = Scene::new(tpl, &tpl.joint_targets(&reset));
    s.place_object(
        &shape,
        &Matrix3::identity(),
        &ObjectParams {
            scale: 1.0,
            mass: 0.02,
            friction: 20.0,
        },
    );
    for c in &plan[..20] {
        s.set_targets(&tpl.joint_targets(c));
        for _ in 0..6 {
            s.step().unwrap();
        }
    }
    let q = s.joint_positions();
    let root = Isometry3::from_parts(
        Translation3::from(Vector3::from(e.config().scene.hand_root)),
        UnitQuaternion::identity(),
    );
    let fk = e.hand().link_poses(&q, root);
    for (l, pose) in fk.iter().enumerate() {
        let sim = s.link_pose(l);
        let dp = (sim.translation.vector - pose.translation.vector).norm();
        let da = sim.rotation.angle_to(&pose.rotation);
        assert!(
            dp < 2e-5 && da < 1e-4,
            "link {} ({}): {dp:.2e} m, {da:.2e} rad",
            l,
            e.hand().links[l].name
        );
    }
    // The palm pose reported to the policy is the base link's (hand base origin = command + (0, 0, 0.6025)).
    let palm = s.palm_pose();
    let expect = Vector3::new(q[0], q[1], q[2]) + Vector3::new(0.0, 0.0, 0.6);
    assert!((palm.translation.vector - expect).norm() < 2e-5);
}

#[test]
fn the_hand_passes_through_the_table() {
    // The challenge filters hand–table contacts (task-spec §3.1): a wrist driven 10 cm into the table,
    // away from the object, tracks exactly as in free space, and rapier reports no hand–table contact.
    let mut e = engine("{}");
    let id = register_box(&mut e, "box", [0.02, 0.02, 0.02]);
    let shape = e.objects().get(id, "object_id").unwrap().clone();
    let tpl = e.template();
    let mut start = parked_command();
    start[0] = 0.3;
    start[2] = 0.05;
    let mut s = Scene::new(tpl, &tpl.joint_targets(&start));
    s.place_object(
        &shape,
        &Matrix3::identity(),
        &ObjectParams {
            scale: 1.0,
            mass: 0.02,
            friction: 20.0,
        },
    );
    let mut worst: f64 = 0.0;
    for k in 1..=30 {
        let mut c = start;
        c[2] = 0.05 - 0.005 * k as f64; // down to −0.10: the whole hand is inside the table
        let target = tpl.joint_targets(&c);
        s.set_targets(&target);
        for _ in 0..6 {
            s.step().unwrap();
        }
        worst = worst.max((s.joint_positions()[2] - target[2]).abs());
        let w = s.world();
        for &h in s.hand_colliders() {
            for pair in w.narrow_phase.contact_pairs_with(h) {
                let other = if pair.collider1 == h {
                    pair.collider2
                } else {
                    pair.collider1
                };
                assert!(!s.hand_colliders().contains(&other), "hand–hand contact pair");
                let (_, obj) = s.object_handles().unwrap();
                assert!(obj.contains(&other), "hand collider paired with a non-object collider");
            }
        }
    }
    assert!(s.palm_pose().translation.z < 0.6, "the palm went below the table top");
    assert!(worst < 1e-4, "wrist z error {worst:.2e} m while inside the table");
}

#[test]
fn object_hulls_are_the_simulated_pieces_within_the_budget() {
    use nalgebra::Point3;
    use warp_core::mesh::ConvexHull;

    let mut e = engine(r#"{"object": {"hull_budget": 16}}"#);
    let corners = box_corners([0.0; 3], [0.03, 0.02, 0.01]);
    // 300 points on the unit sphere (Fibonacci lattice): far more than the budget
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let sphere: Vec<Point3<f64>> = (0..300)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / 300.0;
            let r = (1.0 - z * z).sqrt();
            Point3::new(r * (golden * i as f64).cos(), r * (golden * i as f64).sin(), z)
        })
        .collect();
    let id = e
        .register_object("box+ball", &[corners.clone(), sphere.clone()], &corners)
        .unwrap();
    let hulls = e.object_hulls(id).unwrap();
    assert_eq!(hulls.len(), 2);
    // a piece within the budget comes back as its own hull: the box's 8 corners
    assert_eq!(hulls[0].len(), 8);
    assert!(hulls[0].iter().all(|p| corners.contains(p)), "{:?}", hulls[0]);
    // a larger one is cut to the budget, from its own points, and still fills most of the ball
    assert!(hulls[1].len() <= 16 && hulls[1].len() >= 4, "{}", hulls[1].len());
    assert!(hulls[1].iter().all(|p| sphere.contains(p)));
    let (volume, _, _) = ConvexHull::new(&hulls[1]).unwrap().mass_properties(1.0).unwrap();
    let ball = 4.0 / 3.0 * std::f64::consts::PI;
    assert!(volume > 0.5 * ball && volume < ball, "{volume}");
    let err = e.object_hulls(id + 1).unwrap_err().to_string();
    assert!(err.contains("object_id"), "{err}");
}

/// The object body of a fresh scene (parked hand) after `spin` is given to it and one physics step.
fn spin_after_one_step(config: &str, spin: f32) -> (f32, f32) {
    let mut e = engine(config);
    let id = register_box(&mut e, "box", [0.03, 0.03, 0.02]);
    let shape = e.objects().get(id, "object_id").unwrap().clone();
    let tpl = e.template();
    let mut s = Scene::new(tpl, &tpl.joint_targets(&parked_command()));
    s.place_object(
        &shape,
        &Matrix3::identity(),
        &ObjectParams {
            scale: 1.0,
            mass: 0.02,
            friction: 20.0,
        },
    );
    let (body, _) = s.object_handles().unwrap();
    let rb = &mut s.world_mut().bodies[body];
    let damping = rb.angular_damping();
    rb.set_angvel(rapier3d::math::Vector::new(0.0, 0.0, spin), true);
    s.step().unwrap();
    (damping, s.world().bodies[body].angvel().length())
}

#[test]
fn the_challenge_object_has_isaacs_asset_damping_and_spin_cap() {
    // Isaac's AssetOptions defaults (isaac-physx.md §1): angular damping 0.5 1/s, angular speed ≤ 64 rad/s.
    // (Spins stay below 90 rad/s: rapier itself limits a body's rotation to π/4 per 1/120 s step, 94 rad/s.)
    let (damping, w) = spin_after_one_step(r#"{"profile": "challenge"}"#, 85.0);
    assert_eq!(damping, 0.5);
    assert!(
        (w - 64.0).abs() < 1e-3,
        "challenge: {w} rad/s after an 85 rad/s spin (cap 64)"
    );
    // Below the cap one step decays the spin by the damping, 1/(1 + c·dt) (rapier's implicit damping).
    let (_, w) = spin_after_one_step(r#"{"profile": "challenge"}"#, 10.0);
    let expect = 10.0 / (1.0 + 0.5 / 120.0);
    assert!((w - expect).abs() < 2e-3, "challenge: {w} rad/s, expected {expect}");
    // The physical profile has neither; the quirk turns both off in challenge, the fields set the values.
    let (damping, w) = spin_after_one_step("{}", 85.0);
    assert_eq!(damping, 0.0);
    assert!((w - 85.0).abs() < 0.1, "physical: {w} rad/s");
    let (_, w) = spin_after_one_step(
        r#"{"profile": "challenge", "quirks": {"object_asset_damping": false}}"#,
        85.0,
    );
    assert!((w - 85.0).abs() < 0.1, "quirk off: {w} rad/s");
    let (_, w) = spin_after_one_step(
        r#"{"profile": "challenge", "object": {"max_angular_velocity": 70}}"#,
        85.0,
    );
    assert!((w - 70.0).abs() < 1e-3, "cap 70: {w} rad/s");
}

#[test]
fn the_challenge_makes_contacts_within_both_shapes_offsets() {
    // PhysX: contacts form within the sum of the two shapes' contact_offset (2 × 2 mm, isaac-physx.md §1).
    let physical = engine("{}");
    let challenge = engine(r#"{"profile": "challenge"}"#);
    let d = |e: &warp_core::rollout::Engine| e.template().integration_parameters().normalized_prediction_distance;
    assert_eq!(d(&physical), 0.002);
    assert_eq!(d(&challenge), 0.004);
    assert_eq!(
        d(&engine(
            r#"{"profile": "challenge", "quirks": {"contact_offset_per_shape": false}}"#
        )),
        0.002
    );
}
