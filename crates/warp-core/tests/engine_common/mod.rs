//! Shared helpers of the `engine_*` integration tests: the hand, simple objects, episodes.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Point3};
use warp_core::rollout::{Engine, Episode};
use warp_core::task::TaskConfig;

/// The reference data folder (`DEXWARP_DATA`, default `<repo>/../shared/data`).
pub fn data_dir() -> PathBuf {
    std::env::var_os("DEXWARP_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"))
}

/// The hand the engine tests simulate: the project's built-in URDF when present, else the official one
/// from the reference data. Panics (fails the test loudly) when neither exists.
pub fn hand_urdf() -> PathBuf {
    let builtin = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/hand/o6_builtin.urdf");
    if builtin.exists() {
        return builtin;
    }
    let official = data_dir().join("linkerhand_o6/right/linkerhand_o6_right6d.urdf");
    assert!(
        official.exists(),
        "no hand URDF: neither {} nor {} exists",
        builtin.display(),
        official.display()
    );
    official
}

pub fn engine(config_json: &str) -> Engine {
    Engine::from_urdf(hand_urdf(), TaskConfig::from_json(config_json).unwrap()).unwrap()
}

/// The 8 corners of an axis-aligned box of half extents `h` centred at `c`.
pub fn box_corners(c: [f64; 3], h: [f64; 3]) -> Vec<Point3<f64>> {
    let mut v = Vec::new();
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                v.push(Point3::new(c[0] + sx * h[0], c[1] + sy * h[1], c[2] + sz * h[2]));
            }
        }
    }
    v
}

/// Registers a box of half extents `h` (one piece; corners as surface samples). Returns its id.
pub fn register_box(engine: &mut Engine, name: &str, h: [f64; 3]) -> usize {
    let corners = box_corners([0.0; 3], h);
    engine
        .register_object(name, std::slice::from_ref(&corners), &corners)
        .unwrap()
}

/// A reset command with the open hand well away from an object at the table centre: 25 cm to the +y
/// side, 15 cm up, palm (+x) turned towards −y (yaw −90°), fingers at their frame-0 GraspM3 values.
pub fn parked_command() -> [f64; 12] {
    [
        0.0,
        0.25,
        0.15,
        0.0,
        0.0,
        -std::f64::consts::FRAC_PI_2,
        0.0,
        0.29,
        0.08,
        0.05,
        0.0,
        0.0,
    ]
}

pub fn episode(object_id: usize, reset: [f64; 12], plan: Vec<[f64; 12]>) -> Episode {
    Episode {
        object_id,
        scale: 1.0,
        rotation: Matrix3::identity(),
        reset_command: reset,
        plan,
        mass: 0.02,
        friction: 20.0,
    }
}

/// Every field of a result, trace included, as bits (NaN included): equality is bitwise.
pub fn bits(r: &warp_core::rollout::EpisodeResult) -> Vec<u64> {
    let mut v: Vec<u64> = vec![
        r.success as u64,
        r.held as u64,
        r.success_step as u64,
        r.steps,
        r.status as u64,
    ];
    let floats = [r.max_lift, r.final_lift]
        .into_iter()
        .chain(r.settled_pos)
        .chain(r.final_obj_pos)
        .chain(r.final_obj_quat)
        .chain(r.palm_pose0)
        .chain(r.obj_pose0);
    v.extend(floats.map(f64::to_bits));
    v.extend(r.status_reason.bytes().map(u64::from));
    v.push(r.trace.is_some() as u64);
    if let Some(t) = &r.trace {
        v.push(t.palm_pose.len() as u64);
        for row in t.palm_pose.iter().chain(&t.obj_pose) {
            v.extend(row.iter().map(|x| x.to_bits()));
        }
        for row in &t.joint_pos {
            v.extend(row.iter().map(|x| x.to_bits()));
        }
        for row in &t.contact {
            v.extend(row.iter().map(|x| x.to_bits()));
        }
    }
    v
}
