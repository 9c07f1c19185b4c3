//! The 12-D action a ∈ [−1, 1]¹² → the warped track of one demo in a new episode (`method.md` §2).
//!
//! Wrist: the approach (frames t < t_ℓ) is rigidly rotated by R_Δ about the object and shifted by Δp; the
//! lift (t ≥ t_ℓ) copies the demo's world-frame displacement verbatim; every orientation is R̂_t = R_Δ·R̃_t.
//! Fingers: each joint's closure is rescaled so the grasp ends at q* = clip(q_g + Δq) with the demo's
//! timing. Euler triples are chosen continuously (nearest the previous frame's), starting from the reset
//! command's angles, so the unlimited virtual rotary joints never swing the long way round.

use nalgebra::{Matrix3, Vector3};

use crate::demo::{Command, Demo};
use crate::error::{Error, Result};
use crate::euler::{euler_xyz_to_matrix, nearest_euler_xyz};

/// Δp = 0.05·a[0:3] m (`method.md` §2, from the paper).
pub const POSITION_SCALE: f64 = 0.05;
/// Δθ = 1.57·a[3:6] rad (`method.md` §2, from the paper).
pub const ROTATION_SCALE: f64 = 1.57;
/// Δq = 1.0·a[6:12] rad (`method.md` §2, from the paper).
pub const FINGER_SCALE: f64 = 1.0;

/// Lower limits of the 6 driven finger joints (thumb_cmc_yaw, thumb_cmc_pitch, index/middle/ring/pinky
/// mcp), rad (`o6-hand.md` joint table; also the challenge's action clamp, `task-spec.md` §4).
pub const FINGER_LOWER: [f64; 6] = [0.0; 6];
/// Upper limits of the 6 driven finger joints, rad (`o6-hand.md`: thumb_cmc_yaw 1.36, thumb_cmc_pitch 0.58,
/// each mcp 1.60).
pub const FINGER_UPPER: [f64; 6] = [1.36, 0.58, 1.60, 1.60, 1.60, 1.60];

/// A finger joint with |q_g − q₁| below this does not move in the demo (`method.md` §2).
pub const STILL_JOINT_TOL: f64 = 1e-6;

/// One warped frame before Euler angles are chosen: wrist command position x′ (the virtual joints'
/// target, i.e. base origin − c), palm rotation R̂, and the 6 finger targets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackFrame {
    pub position: Vector3<f64>,
    pub rotation: Matrix3<f64>,
    pub fingers: [f64; 6],
}

impl TrackFrame {
    /// The 12-D command of this frame, its Euler triple the one nearest `previous_angles`.
    pub fn command(&self, previous_angles: [f64; 3]) -> Command {
        let e = nearest_euler_xyz(&self.rotation, previous_angles);
        let p = self.position;
        let q = self.fingers;
        [p.x, p.y, p.z, e[0], e[1], e[2], q[0], q[1], q[2], q[3], q[4], q[5]]
    }
}

/// Ok when every element of `action` is finite and in [−1, 1]; otherwise an error naming `name`.
pub fn check_action(name: &str, action: &Command) -> Result<()> {
    for (i, &v) in action.iter().enumerate() {
        if !v.is_finite() {
            return Err(Error::arg(name, format!("element {i} is {v} (must be finite)")));
        }
        if !(-1.0..=1.0).contains(&v) {
            return Err(Error::arg(
                name,
                format!("element {i} is {v}, outside [-1, 1] (actions are not clipped)"),
            ));
        }
    }
    Ok(())
}

/// The warp of one demo by one action for an episode whose object sits at `o`. Every frame is a pure
/// function of t ([`Warp::frame`]), so a plan can read the first frame before the rest.
#[derive(Clone, Debug)]
pub struct Warp<'d> {
    demo: &'d Demo,
    /// R_Δ = Rx(Δθ₁)·Ry(Δθ₂)·Rz(Δθ₃).
    rotation: Matrix3<f64>,
    /// Δp.
    translation: Vector3<f64>,
    /// o − c: maps object-centric base positions to wrist commands.
    to_command: Vector3<f64>,
    /// p̂_{t_ℓ−1} − p̃_{t_ℓ−1}: added to p̃_t for lift frames, so p̂_t = p̂_{t_ℓ−1} + (p̃_t − p̃_{t_ℓ−1}).
    lift_shift: Vector3<f64>,
    /// q₁, the open pre-grasp.
    open: [f64; 6],
    /// q_g − q₁ per joint (the demo's closure).
    closure: [f64; 6],
    /// q* = clip(q_g + Δq, limits).
    closed: [f64; 6],
    /// Per joint: `Some(λ)` for a joint that moves in the demo, `None` for a still one.
    scale: [Option<f64>; 6],
}

impl<'d> Warp<'d> {
    /// Errors: `action` non-finite or outside [−1, 1] (never clipped silently), `object_pos` non-finite.
    pub fn new(demo: &'d Demo, action: &Command, object_pos: Vector3<f64>) -> Result<Warp<'d>> {
        check_action("action", action)?;
        if !object_pos.iter().all(|v| v.is_finite()) {
            return Err(Error::arg(
                "object_pos",
                format!("{:?} contains a non-finite value", object_pos.as_slice()),
            ));
        }
        let translation = POSITION_SCALE * Vector3::new(action[0], action[1], action[2]);
        let rotation = euler_xyz_to_matrix([
            ROTATION_SCALE * action[3],
            ROTATION_SCALE * action[4],
            ROTATION_SCALE * action[5],
        ]);
        let before_lift = demo.object_centric()[demo.lift_onset() - 2].position;
        let lift_shift = rotation * before_lift + translation - before_lift;

        let open = demo.fingers(1);
        let grasp = demo.fingers(demo.grasp_frame());
        let mut closure = [0.0; 6];
        let mut closed = [0.0; 6];
        let mut scale = [None; 6];
        for j in 0..6 {
            closure[j] = grasp[j] - open[j];
            closed[j] = (grasp[j] + FINGER_SCALE * action[6 + j]).clamp(FINGER_LOWER[j], FINGER_UPPER[j]);
            if closure[j].abs() >= STILL_JOINT_TOL {
                scale[j] = Some((closed[j] - open[j]) / closure[j]);
            }
        }
        Ok(Warp {
            demo,
            rotation,
            translation,
            to_command: object_pos - demo.wrist_offset(),
            lift_shift,
            open,
            closure,
            closed,
            scale,
        })
    }

    /// R_Δ.
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rotation
    }

    /// Δp.
    pub fn translation(&self) -> Vector3<f64> {
        self.translation
    }

    /// q* = clip(q_g + Δq, [`FINGER_LOWER`], [`FINGER_UPPER`]): the fingers' grasp target.
    pub fn closed_fingers(&self) -> [f64; 6] {
        self.closed
    }

    /// T, the number of track frames.
    pub fn len(&self) -> usize {
        self.demo.len()
    }

    /// Always false (a demo has at least 2 frames).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Warped frame t (1-based, 1..=T).
    pub fn frame(&self, t: usize) -> TrackFrame {
        let demo = self.demo;
        let rel = &demo.object_centric()[t - 1];
        let hat = if t < demo.lift_onset() {
            self.rotation * rel.position + self.translation
        } else {
            rel.position + self.lift_shift
        };
        TrackFrame {
            position: hat + self.to_command,
            rotation: self.rotation * rel.rotation,
            fingers: self.fingers(t),
        }
    }

    /// All T warped frames in order.
    pub fn frames(&self) -> impl Iterator<Item = TrackFrame> + '_ {
        (1..=self.len()).map(|t| self.frame(t))
    }

    /// Finger targets of frame t: q′_t = q₁ + λ·(q_t − q₁) before t_g, q* from t_g on.
    ///
    /// A still joint (|q_g − q₁| < [`STILL_JOINT_TOL`]) follows q₁ + s_t·(q* − q₁), where s_t is the mean
    /// normalised closure (q_t − q₁)/(q_g − q₁) of the joints that do move, clamped to [0, 1] so the still
    /// joint stays between its open value and q* even where the demo overshoots. s_{t_g} = 1, so it reaches q*
    /// with the demo's timing and without a jump. If no joint moves, the demo has no closure timing and s_t
    /// ramps linearly, (t − 1)/(t_g − 1), from the first frame to t_g.
    fn fingers(&self, t: usize) -> [f64; 6] {
        let t_g = self.demo.grasp_frame();
        if t >= t_g {
            return self.closed;
        }
        let q = self.demo.fingers(t);
        let mut out = [0.0; 6];
        let mut profile = None;
        for j in 0..6 {
            out[j] = match self.scale[j] {
                Some(lambda) => self.open[j] + lambda * (q[j] - self.open[j]),
                None => {
                    let s = *profile.get_or_insert_with(|| self.closure_profile(&q, t, t_g));
                    self.open[j] + s * (self.closed[j] - self.open[j])
                }
            };
        }
        out
    }

    /// s_t for the still joints (see [`Warp::fingers`]); t < t_g.
    fn closure_profile(&self, q: &[f64; 6], t: usize, t_g: usize) -> f64 {
        let (sum, count) = (0..6)
            .filter(|&j| self.scale[j].is_some())
            .fold((0.0, 0usize), |(s, n), j| {
                (s + (q[j] - self.open[j]) / self.closure[j], n + 1)
            });
        if count == 0 {
            (t - 1) as f64 / (t_g - 1) as f64
        } else {
            (sum / count as f64).clamp(0.0, 1.0)
        }
    }
}

/// The warped track of `demo` by `action` for an object at `object_pos`: T commands, Euler triples chained
/// from the reset command's angles (each frame's triple nearest the previous frame's).
///
/// This is the track on its own; [`crate::plan`] prepends the reach (whose triples continue the same chain)
/// and appends the settle frames. Errors: as [`Warp::new`], plus a non-finite `reset_command`.
pub fn warp_track(
    demo: &Demo,
    action: &Command,
    object_pos: Vector3<f64>,
    reset_command: &Command,
) -> Result<Vec<Command>> {
    check_finite_command("reset_command", reset_command)?;
    let warp = Warp::new(demo, action, object_pos)?;
    let mut previous = [reset_command[3], reset_command[4], reset_command[5]];
    Ok(warp
        .frames()
        .map(|f| {
            let c = f.command(previous);
            previous = [c[3], c[4], c[5]];
            c
        })
        .collect())
}

/// Ok when every element of `command` is finite; otherwise an error naming `name`.
pub fn check_finite_command(name: &str, command: &Command) -> Result<()> {
    match command.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(Error::arg(
            name,
            format!("element {i} is {} (must be finite)", command[i]),
        )),
        None => Ok(()),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::demo::O6_WRIST_OFFSET;
    use crate::euler::euler_xyz_to_matrix;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    /// A GraspM3-like synthetic demo (T = 69, t_ℓ = 34): approach towards the object while rotating, fingers
    /// close monotonically over frames 25..31 (smoothstep), ring finger still, then a 35-frame lift of 8.4 mm
    /// per frame. Roll starts near π so wrapping matters.
    pub(crate) fn synthetic_demo() -> Demo {
        let o = Vector3::new(0.01, -0.02, 0.66);
        let open = [0.0, 0.29, 0.08, 0.05, 0.2, 0.0];
        let grasp = [1.3, 0.45, 0.9, 1.0, 0.2, 1.1];
        let actions = (1..=69usize)
            .map(|t| {
                let approach = ((t.min(33) as f64) - 1.0) / 32.0;
                let lift = t.saturating_sub(34) as f64 * 0.0084;
                let s = smoothstep((t as f64 - 25.0) / 6.0);
                let mut u = [0.0; 12];
                u[0] = 0.15 * (1.0 - approach) + o.x;
                u[1] = 0.12 * (1.0 - approach) + o.y - 0.05;
                u[2] = 0.08 * (1.0 - approach) + o.z - 0.6025 + 0.02 + lift;
                u[3] = 3.0 + 0.2 * approach;
                u[4] = -0.4 + 0.3 * approach;
                u[5] = 0.8 - 0.5 * approach;
                for j in 0..6 {
                    u[6 + j] = open[j] + s * (grasp[j] - open[j]);
                }
                u
            })
            .collect();
        Demo::new(actions, o, 34, Vector3::from(O6_WRIST_OFFSET)).unwrap()
    }

    fn smoothstep(x: f64) -> f64 {
        let x = x.clamp(0.0, 1.0);
        x * x * (3.0 - 2.0 * x)
    }

    fn zero() -> Command {
        [0.0; 12]
    }

    fn action_strategy() -> impl Strategy<Value = Command> {
        prop::array::uniform12(-1.0f64..=1.0)
    }

    #[test]
    fn zero_action_reproduces_the_demo() {
        let demo = synthetic_demo();
        let reset = demo.actions()[0];
        let track = warp_track(&demo, &zero(), demo.object_pos(), &reset).unwrap();
        let t_g = demo.grasp_frame();
        for (i, (w, u)) in track.iter().zip(demo.actions()).enumerate() {
            let t = i + 1;
            for k in 0..6 {
                assert!((w[k] - u[k]).abs() < 1e-12, "frame {t} wrist {k}: {} vs {}", w[k], u[k]);
            }
            let q_star = demo.fingers(t_g);
            for j in 0..6 {
                let want = if t < t_g { u[6 + j] } else { q_star[j] };
                assert!((w[6 + j] - want).abs() < 1e-12, "frame {t} finger {j}");
            }
        }
    }

    #[test]
    fn translation_only_shifts_the_approach() {
        let demo = synthetic_demo();
        let mut a = zero();
        a[0] = 1.0;
        a[2] = -0.5;
        let o = demo.object_pos() + Vector3::new(0.1, 0.2, 0.0);
        let warp = Warp::new(&demo, &a, o).unwrap();
        for t in 1..=demo.len() {
            let u = demo.actions()[t - 1];
            let want = Vector3::new(u[0], u[1], u[2]) + Vector3::new(0.1 + 0.05, 0.2, -0.025);
            assert!((warp.frame(t).position - want).norm() < 1e-12, "frame {t}");
        }
    }

    #[test]
    fn action_errors_name_the_argument() {
        let demo = synthetic_demo();
        let mut a = zero();
        a[7] = 1.0 + 1e-12;
        let msg = Warp::new(&demo, &a, demo.object_pos()).unwrap_err().to_string();
        assert!(
            msg.starts_with("action: element 7 is 1.000000000001, outside [-1, 1]"),
            "{msg}"
        );
        a[7] = f64::NAN;
        assert!(
            Warp::new(&demo, &a, demo.object_pos())
                .unwrap_err()
                .to_string()
                .starts_with("action: element 7 is NaN")
        );
        a[7] = -1.0;
        assert!(Warp::new(&demo, &a, demo.object_pos()).is_ok(), "bounds are inclusive");
        let msg = Warp::new(&demo, &zero(), Vector3::new(0.0, f64::NAN, 0.0))
            .unwrap_err()
            .to_string();
        assert!(msg.starts_with("object_pos: "), "{msg}");
        let mut reset = demo.actions()[0];
        reset[4] = f64::INFINITY;
        let msg = warp_track(&demo, &zero(), demo.object_pos(), &reset)
            .unwrap_err()
            .to_string();
        assert!(msg.starts_with("reset_command: element 4"), "{msg}");
    }

    #[test]
    fn still_joint_with_no_moving_joints_ramps_linearly() {
        let base = synthetic_demo();
        let frozen: Vec<Command> = base
            .actions()
            .iter()
            .map(|u| {
                let mut v = *u;
                v[6..].copy_from_slice(&[0.1; 6]);
                v
            })
            .collect();
        let demo = Demo::new(frozen, base.object_pos(), 34, base.wrist_offset()).unwrap();
        let mut a = zero();
        a[6..].copy_from_slice(&[0.5; 6]);
        let warp = Warp::new(&demo, &a, demo.object_pos()).unwrap();
        for t in 1..=demo.len() {
            let s = ((t.min(33) - 1) as f64) / 32.0;
            for j in 0..6 {
                let want = 0.1 + s * (warp.closed_fingers()[j] - 0.1);
                assert!((warp.frame(t).fingers[j] - want).abs() < 1e-12);
            }
        }
        // Thumb pitch q* is clipped at its 0.58 limit.
        assert_eq!(warp.closed_fingers()[1], 0.58);
    }

    proptest! {
        #[test]
        fn lift_copies_the_demo_displacement(a in action_strategy(), ox in -0.1f64..0.1, oy in -0.1f64..0.1) {
            let demo = synthetic_demo();
            let warp = Warp::new(&demo, &a, Vector3::new(ox, oy, 0.65)).unwrap();
            let t_l = demo.lift_onset();
            let base = warp.frame(t_l - 1).position;
            let demo_base = demo.actions()[t_l - 2];
            for t in t_l..=demo.len() {
                let u = demo.actions()[t - 1];
                let want = Vector3::new(u[0] - demo_base[0], u[1] - demo_base[1], u[2] - demo_base[2]);
                prop_assert!((warp.frame(t).position - base - want).norm() < 1e-12, "frame {}", t);
            }
        }

        #[test]
        fn rotation_warp_turns_the_approach_about_the_object(a in action_strategy(), ox in -0.1f64..0.1, oy in -0.1f64..0.1) {
            let demo = synthetic_demo();
            let mut a = a;
            a[0] = 0.0; a[1] = 0.0; a[2] = 0.0;
            let o = Vector3::new(ox, oy, 0.65);
            let warp = Warp::new(&demo, &a, o).unwrap();
            let r_delta = euler_xyz_to_matrix([1.57 * a[3], 1.57 * a[4], 1.57 * a[5]]);
            let c = demo.wrist_offset();
            for t in 1..demo.lift_onset() {
                let f = warp.frame(t);
                let rel_new = f.position + c - o;
                let rel_demo = demo.object_centric()[t - 1];
                // Palm-to-object distance preserved, and the offset is the demo's rotated by R_Δ.
                prop_assert!((rel_new.norm() - rel_demo.position.norm()).abs() < 1e-12);
                prop_assert!((rel_new - r_delta * rel_demo.position).norm() < 1e-12);
                prop_assert!((f.rotation - r_delta * rel_demo.rotation).abs().max() < 1e-12);
            }
            // Orientation is R_Δ·R̃_t for lift frames too.
            let last = demo.len();
            prop_assert!((warp.frame(last).rotation - r_delta * demo.object_centric()[last - 1].rotation).abs().max() < 1e-12);
        }

        #[test]
        fn fingers_close_monotonically_with_demo_timing(a in action_strategy()) {
            let demo = synthetic_demo();
            let warp = Warp::new(&demo, &a, demo.object_pos()).unwrap();
            let q1 = demo.fingers(1);
            let q_star = warp.closed_fingers();
            let t_g = demo.grasp_frame();
            for j in 0..6 {
                prop_assert!((FINGER_LOWER[j]..=FINGER_UPPER[j]).contains(&q_star[j]));
                let want = (demo.fingers(t_g)[j] + a[6 + j]).clamp(FINGER_LOWER[j], FINGER_UPPER[j]);
                prop_assert_eq!(q_star[j], want);
                let dir = (q_star[j] - q1[j]).signum();
                let mut prev = warp.frame(1).fingers[j];
                prop_assert!((prev - q1[j]).abs() < 1e-12, "starts open");
                for t in 2..=demo.len() {
                    let q = warp.frame(t).fingers[j];
                    prop_assert!(dir * (q - prev) >= -1e-12, "joint {} frame {}", j, t);
                    // Timing: nothing moves before the demo starts closing (frame 25), all done by t_g.
                    if t <= 25 { prop_assert!((q - q1[j]).abs() < 1e-12); }
                    if t >= t_g { prop_assert_eq!(q, q_star[j]); }
                    prev = q;
                }
            }
        }

        /// The ring finger does not move in the synthetic demo; warped, it closes along the other joints'
        /// mean profile: no frame-to-frame step larger than the profile's own largest step.
        #[test]
        fn still_joint_closes_continuously(delta in -1.0f64..=1.0) {
            let demo = synthetic_demo();
            let mut a = zero();
            a[10] = delta;
            let warp = Warp::new(&demo, &a, demo.object_pos()).unwrap();
            let q_star = warp.closed_fingers()[4];
            let total = q_star - 0.2;
            // smoothstep over 6 frames: the largest per-frame step of the profile is < 0.28.
            let mut prev = warp.frame(1).fingers[4];
            for t in 2..=demo.len() {
                let q = warp.frame(t).fingers[4];
                prop_assert!((q - prev).abs() <= 0.28 * total.abs() + 1e-12, "frame {}: {} → {}", t, prev, q);
                prev = q;
            }
            prop_assert!((warp.frame(25).fingers[4] - 0.2).abs() < 1e-12);
            prop_assert_eq!(warp.frame(demo.grasp_frame()).fingers[4], q_star);
        }

        #[test]
        fn euler_track_is_continuous_and_correct(a in action_strategy()) {
            let demo = synthetic_demo();
            let reset = demo.actions()[0];
            let track = warp_track(&demo, &a, demo.object_pos(), &reset).unwrap();
            let warp = Warp::new(&demo, &a, demo.object_pos()).unwrap();
            let mut prev = [reset[3], reset[4], reset[5]];
            for (i, c) in track.iter().enumerate() {
                let e = [c[3], c[4], c[5]];
                prop_assert!((euler_xyz_to_matrix(e) - warp.frame(i + 1).rotation).abs().max() < 1e-9);
                for k in 0..3 { prop_assert!((e[k] - prev[k]).abs() <= PI + 1e-9); }
                prev = e;
            }
        }
    }
}
