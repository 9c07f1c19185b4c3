//! The open-loop plan of one action (`method.md` §3): reach ‖ track ‖ settle, each frame an absolute 12-D
//! PD target for one control step. Single plans and a padded rayon batch that equals N single calls bit
//! for bit.
//!
//! - Reach: n = max(⌈‖x′₁ − x₀‖ / 0.01⌉, ⌈∠(R₀, R′₁) / 0.1⌉) frames from the reset command (x₀, R₀) to the
//!   first warped frame. Reach frame k (k = 1..n) is at fraction k/n: LERP on position, SLERP on
//!   orientation, fingers held at q′₁. Frame n is the first warped frame itself (so every step from the
//!   reset pose, which the hand holds after warm-up, is ≤ 1 cm and ≤ 0.1 rad, and the track then starts
//!   where the reach ended). n = 0 when the reset already equals the first frame.
//! - Track: the T warped frames ([`crate::warp`]).
//! - Settle: the last frame repeated [`SETTLE_FRAMES`] times.
//!
//! Euler triples form one chain through reach and track: each frame's triple is the one nearest the
//! previous frame's, starting from the reset command's own angles.

use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::demo::{COMMAND_DIM, Command, Demo};
use crate::error::{Error, Result};
use crate::euler::euler_xyz_to_matrix;
use crate::parallel;
use crate::warp::{TrackFrame, Warp, check_action, check_finite_command};

/// Largest wrist translation per reach step, m (`method.md` §3).
pub const REACH_STEP_M: f64 = 0.01;
/// Largest wrist rotation per reach step, rad (`method.md` §3).
pub const REACH_STEP_RAD: f64 = 0.1;
/// Frames repeating the last target after the track (`method.md` §3).
pub const SETTLE_FRAMES: usize = 10;

/// Slack, in steps, when counting reach steps: a distance that is a whole number of steps up to rounding
/// (in particular 0, when the reset equals the first frame up to rounding) is not rounded up to one more
/// step. The bound is then exceeded by at most 1e-9 of a step (1e-11 m, 1e-10 rad).
const STEP_COUNT_SLACK: f64 = 1e-9;

/// The geodesic angle ∠(R₀, R₁) ∈ [0, π] and, when it is not zero, the unit axis (in R₀'s frame) with
/// R₁ = R₀·Rot(axis, angle).
pub fn relative_rotation(r0: &Matrix3<f64>, r1: &Matrix3<f64>) -> (f64, Option<Unit<Vector3<f64>>>) {
    let rel = Rotation3::from_matrix_unchecked(r0.transpose() * r1);
    let q = UnitQuaternion::from_rotation_matrix(&rel);
    let v = q.imag();
    let sin_half = v.norm();
    // atan2 of the half-angle's sine and |cosine| is accurate near 0 and π, unlike acos((tr − 1) / 2).
    let angle = 2.0 * sin_half.atan2(q.w.abs());
    let axis = (sin_half > 0.0).then(|| Unit::new_unchecked(v * (q.w.signum() / sin_half)));
    (angle, axis)
}

/// n, the number of reach frames from (x0, r0) to (x1, r1).
pub fn reach_steps(x0: &Vector3<f64>, r0: &Matrix3<f64>, x1: &Vector3<f64>, r1: &Matrix3<f64>) -> usize {
    let steps = |ratio: f64| (ratio - STEP_COUNT_SLACK).ceil().max(0.0) as usize;
    let (angle, _) = relative_rotation(r0, r1);
    steps((x1 - x0).norm() / REACH_STEP_M).max(steps(angle / REACH_STEP_RAD))
}

/// `f`'s command with the Euler triple nearest `previous`, which then becomes this frame's triple.
fn emit(f: &TrackFrame, previous: &mut [f64; 3]) -> Command {
    let c = f.command(*previous);
    *previous = [c[3], c[4], c[5]];
    c
}

/// One action's plan, ready to write: the warp, the reset command and n.
struct PlanSpec<'d> {
    warp: Warp<'d>,
    reset: Command,
    reach: usize,
}

impl<'d> PlanSpec<'d> {
    fn new(demo: &'d Demo, action: &Command, object_pos: Vector3<f64>, reset_command: &Command) -> Result<Self> {
        check_finite_command("reset_command", reset_command)?;
        let warp = Warp::new(demo, action, object_pos)?;
        let first = warp.frame(1);
        let x0 = Vector3::new(reset_command[0], reset_command[1], reset_command[2]);
        let r0 = euler_xyz_to_matrix([reset_command[3], reset_command[4], reset_command[5]]);
        let reach = reach_steps(&x0, &r0, &first.position, &first.rotation);
        Ok(PlanSpec {
            warp,
            reset: *reset_command,
            reach,
        })
    }

    /// L = n + T + settle.
    fn len(&self) -> usize {
        self.reach + self.warp.len() + SETTLE_FRAMES
    }

    /// Writes the plan into `out` (row-major frames of 12) and repeats its last frame over the rest of
    /// `out`, which must hold at least `len()` frames.
    fn write(&self, out: &mut [f64]) {
        let first = self.warp.frame(1);
        let reset = &self.reset;
        let x0 = Vector3::new(reset[0], reset[1], reset[2]);
        let r0 = euler_xyz_to_matrix([reset[3], reset[4], reset[5]]);
        let (angle, axis) = relative_rotation(&r0, &first.rotation);
        let n = self.reach;

        let mut frames = out.chunks_exact_mut(COMMAND_DIM);
        let mut previous = [reset[3], reset[4], reset[5]];
        let mut last = [0.0; COMMAND_DIM];
        let mut push = |c: Command, last: &mut Command| {
            frames.next().expect("output holds the whole plan").copy_from_slice(&c);
            *last = c;
        };
        for k in 1..n {
            let s = k as f64 / n as f64;
            let rotation = match axis {
                Some(axis) => r0 * Rotation3::from_axis_angle(&axis, s * angle).matrix(),
                None => r0,
            };
            let f = TrackFrame {
                position: x0 + (first.position - x0) * s,
                rotation,
                fingers: first.fingers,
            };
            push(emit(&f, &mut previous), &mut last);
        }
        // Reach frame n is the first warped frame itself, exactly; the track then repeats it.
        if n > 0 {
            push(emit(&first, &mut previous), &mut last);
        }
        for f in self.warp.frames() {
            push(emit(&f, &mut previous), &mut last);
        }
        for rest in frames {
            rest.copy_from_slice(&last);
        }
    }
}

/// The plan of one action: `reach ‖ track ‖ settle`, L = n + T + 10 commands.
///
/// Errors (naming the argument): `action` non-finite or outside [−1, 1]; `object_pos` or
/// `reset_command` non-finite.
pub fn plan(demo: &Demo, action: &Command, object_pos: Vector3<f64>, reset_command: &Command) -> Result<Vec<Command>> {
    let spec = PlanSpec::new(demo, action, object_pos, reset_command)?;
    let mut flat = vec![0.0; spec.len() * COMMAND_DIM];
    spec.write(&mut flat);
    Ok(flat
        .chunks_exact(COMMAND_DIM)
        .map(|c| c.try_into().expect("chunks of 12"))
        .collect())
}

/// N plans padded to a common length.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanBatch {
    /// Row-major (N, max_len, 12); rows past a plan's length repeat its last frame.
    pub plans: Vec<f64>,
    /// The length of each plan, (N,).
    pub lengths: Vec<usize>,
    /// L_max (0 when N = 0).
    pub max_len: usize,
}

/// The plans of N actions for N episodes (`actions[i]`, `object_pos[i]`, `reset_commands[i]`), on
/// `num_threads` threads (`None` = all cores). Equal, bit for bit, to N calls of [`plan`] for any thread
/// count.
///
/// Errors: the slices differ in length (naming `object_pos` / `reset_command`); an invalid element, named
/// with its index (`actions[i]`, `object_pos[i]`, `reset_command[i]`; the lowest failing index is reported);
/// `num_threads` = 0.
pub fn plans(
    demo: &Demo,
    actions: &[Command],
    object_pos: &[[f64; 3]],
    reset_commands: &[Command],
    num_threads: Option<usize>,
) -> Result<PlanBatch> {
    let n = actions.len();
    if object_pos.len() != n {
        return Err(Error::arg(
            "object_pos",
            format!("has {} rows but actions has {n}", object_pos.len()),
        ));
    }
    if reset_commands.len() != n {
        return Err(Error::arg(
            "reset_command",
            format!("has {} rows but actions has {n}", reset_commands.len()),
        ));
    }
    // Validate in order first, so the reported error does not depend on thread scheduling.
    // (Names are formatted only on failure: this loop runs over every row.)
    for i in 0..n {
        check_action("", &actions[i]).map_err(|e| renamed(e, format!("actions[{i}]")))?;
        if !object_pos[i].iter().all(|v| v.is_finite()) {
            return Err(Error::arg(
                format!("object_pos[{i}]"),
                format!("{:?} contains a non-finite value", object_pos[i]),
            ));
        }
        check_finite_command("", &reset_commands[i]).map_err(|e| renamed(e, format!("reset_command[{i}]")))?;
    }
    parallel::install(num_threads, || {
        let specs = (0..n)
            .into_par_iter()
            .map(|i| PlanSpec::new(demo, &actions[i], Vector3::from(object_pos[i]), &reset_commands[i]))
            .collect::<Result<Vec<_>>>()?;
        let lengths: Vec<usize> = specs.iter().map(PlanSpec::len).collect();
        let max_len = lengths.iter().copied().max().unwrap_or(0);
        let mut flat = vec![0.0; n * max_len * COMMAND_DIM];
        if max_len > 0 {
            flat.par_chunks_exact_mut(max_len * COMMAND_DIM)
                .zip(specs.par_iter())
                .for_each(|(out, spec)| spec.write(out));
        }
        Ok(PlanBatch {
            plans: flat,
            lengths,
            max_len,
        })
    })?
}

/// `e` with its argument name replaced by `name`.
fn renamed(e: Error, name: String) -> Error {
    match e {
        Error::InvalidArgument { msg, .. } => Error::InvalidArgument { name, msg },
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::warp::tests::synthetic_demo;
    use crate::warp::warp_track;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    fn action_strategy() -> impl Strategy<Value = Command> {
        prop::array::uniform12(-1.0f64..=1.0)
    }

    /// A reset pose 15–30 cm from the first frame with an arbitrary orientation, like GraspM3's frame 0.
    fn reset_strategy() -> impl Strategy<Value = Command> {
        (
            prop::array::uniform3(-0.2f64..0.2),
            prop::array::uniform3(-PI..PI),
            prop::array::uniform6(0.0f64..0.5),
        )
            .prop_map(|(x, r, q)| {
                [
                    x[0],
                    x[1],
                    x[2] + 0.2,
                    r[0],
                    r[1],
                    r[2],
                    q[0],
                    q[1],
                    q[2],
                    q[3],
                    q[4],
                    q[5],
                ]
            })
    }

    fn wrist(c: &Command) -> (Vector3<f64>, Matrix3<f64>) {
        (Vector3::new(c[0], c[1], c[2]), euler_xyz_to_matrix([c[3], c[4], c[5]]))
    }

    #[test]
    fn reset_equal_to_first_frame_needs_no_reach() {
        let demo = synthetic_demo();
        let reset = demo.actions()[0];
        let p = plan(&demo, &[0.0; 12], demo.object_pos(), &reset).unwrap();
        assert_eq!(p.len(), demo.len() + SETTLE_FRAMES);
        let track = warp_track(&demo, &[0.0; 12], demo.object_pos(), &reset).unwrap();
        assert_eq!(&p[..demo.len()], &track[..]);
        for c in &p[demo.len()..] {
            assert_eq!(c, track.last().unwrap());
        }
    }

    #[test]
    fn reach_step_count_examples() {
        let r = Matrix3::identity();
        let x = Vector3::zeros();
        assert_eq!(reach_steps(&x, &r, &x, &r), 0);
        assert_eq!(
            reach_steps(&x, &r, &Vector3::new(0.1, 0.0, 0.0), &r),
            10,
            "exact multiple is not rounded up"
        );
        assert_eq!(reach_steps(&x, &r, &Vector3::new(0.1001, 0.0, 0.0), &r), 11);
        let turned = euler_xyz_to_matrix([0.0, 0.0, 0.75]);
        assert_eq!(reach_steps(&x, &r, &Vector3::new(0.02, 0.0, 0.0), &turned), 8);
        // Half a turn: 32 steps of ≤ 0.1 rad; the axis is still well defined.
        let flipped = euler_xyz_to_matrix([PI, 0.0, 0.0]);
        assert_eq!(reach_steps(&x, &r, &x, &flipped), 32);
        let (angle, axis) = relative_rotation(&r, &flipped);
        assert!((angle - PI).abs() < 1e-12 && axis.is_some());
    }

    #[test]
    fn batch_errors_name_argument_and_index() {
        let demo = synthetic_demo();
        let reset = demo.actions()[0];
        let o = [0.0, 0.0, 0.65];
        let mut actions = vec![[0.0; 12]; 4];
        actions[2][3] = -1.5;
        actions[3][0] = 2.0;
        let err = |r: Result<PlanBatch>| r.unwrap_err().to_string();
        assert!(err(plans(&demo, &actions, &[o; 4], &[reset; 4], None)).starts_with("actions[2]: element 3 is -1.5"));
        assert!(err(plans(&demo, &actions, &[o; 3], &[reset; 4], None)).starts_with("object_pos: has 3 rows"));
        assert!(err(plans(&demo, &actions[..1], &[o], &[reset; 2], None)).starts_with("reset_command: has 2 rows"));
        let mut bad_o = [o; 2];
        bad_o[1][2] = f64::NAN;
        assert!(err(plans(&demo, &actions[..2], &bad_o, &[reset; 2], None)).starts_with("object_pos[1]: "));
        let mut bad_r = [reset; 2];
        bad_r[0][11] = f64::NEG_INFINITY;
        assert!(err(plans(&demo, &actions[..2], &[o; 2], &bad_r, None)).starts_with("reset_command[0]: element 11"));
        assert!(err(plans(&demo, &actions[..2], &[o; 2], &[reset; 2], Some(0))).starts_with("num_threads: "));
        let mut bad = [0.0; 12];
        bad[6] = f64::NAN;
        assert!(
            plan(&demo, &bad, Vector3::from(o), &reset)
                .unwrap_err()
                .to_string()
                .starts_with("action: element 6")
        );
        let empty = plans(&demo, &[], &[], &[], Some(1)).unwrap();
        assert_eq!((empty.plans.len(), empty.lengths.len(), empty.max_len), (0, 0, 0));
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

        #[test]
        fn reach_respects_step_bounds_and_endpoints(a in action_strategy(), reset in reset_strategy()) {
            let demo = synthetic_demo();
            let o = demo.object_pos();
            let p = plan(&demo, &a, o, &reset).unwrap();
            let track = warp_track(&demo, &a, o, &reset).unwrap();
            let warp = Warp::new(&demo, &a, o).unwrap();
            let first = warp.frame(1);
            let (x0, r0) = wrist(&reset);
            let n = reach_steps(&x0, &r0, &first.position, &first.rotation);
            prop_assert_eq!(p.len(), n + demo.len() + SETTLE_FRAMES);
            let (angle, _) = relative_rotation(&r0, &first.rotation);
            prop_assert!(n as f64 >= (first.position - x0).norm() / REACH_STEP_M - 1e-6);
            prop_assert!(n as f64 >= angle / REACH_STEP_RAD - 1e-6);
            prop_assert!(n < ((first.position - x0).norm() / REACH_STEP_M).max(angle / REACH_STEP_RAD) as usize + 2);
            // Every step from the reset pose through the reach: ≤ 1 cm, ≤ 0.1 rad; fingers held at q′₁.
            let (mut xp, mut rp) = (x0, r0);
            for c in &p[..n] {
                let (x, r) = wrist(c);
                prop_assert!((x - xp).norm() <= REACH_STEP_M * (1.0 + 1e-8));
                prop_assert!(relative_rotation(&rp, &r).0 <= REACH_STEP_RAD * (1.0 + 1e-8));
                prop_assert_eq!(&c[6..], &first.fingers[..]);
                xp = x;
                rp = r;
            }
            // The reach ends on the first warped frame; the track follows with the same pose.
            if n > 0 {
                let (x, r) = wrist(&p[n - 1]);
                prop_assert!((x - first.position).norm() < 1e-12);
                prop_assert!((r - first.rotation).abs().max() < 1e-12);
                prop_assert_eq!(p[n - 1], p[n]);
            }
            // Track frames: the warped track (same rotation, wrist position, fingers), Euler chain continuous.
            for (t, c) in p[n..n + demo.len()].iter().enumerate() {
                let f = warp.frame(t + 1);
                let (x, r) = wrist(c);
                prop_assert_eq!(x, f.position);
                prop_assert!((r - f.rotation).abs().max() < 1e-9);
                prop_assert_eq!(&c[6..], &f.fingers[..]);
                prop_assert_eq!(&c[..3], &track[t][..3]);
            }
            let mut prev = [reset[3], reset[4], reset[5]];
            for c in &p {
                for k in 0..3 { prop_assert!((c[3 + k] - prev[k]).abs() <= PI + 1e-9); }
                prev = [c[3], c[4], c[5]];
            }
            // Settle repeats the last track frame.
            let last = p[n + demo.len() - 1];
            for c in &p[n + demo.len()..] { prop_assert_eq!(*c, last); }
        }

        #[test]
        fn batch_equals_single_calls_bit_for_bit(
            items in prop::collection::vec((action_strategy(), reset_strategy(), prop::array::uniform3(-0.1f64..0.1)), 1..12),
            threads in prop::option::of(1usize..4),
        ) {
            let demo = synthetic_demo();
            let actions: Vec<Command> = items.iter().map(|i| i.0).collect();
            let resets: Vec<Command> = items.iter().map(|i| i.1).collect();
            let objects: Vec<[f64; 3]> = items.iter().map(|i| [i.2[0], i.2[1], 0.6 + 0.05 + i.2[2].abs()]).collect();
            let batch = plans(&demo, &actions, &objects, &resets, threads).unwrap();
            prop_assert_eq!(batch.max_len, *batch.lengths.iter().max().unwrap());
            for i in 0..items.len() {
                let single = plan(&demo, &actions[i], Vector3::from(objects[i]), &resets[i]).unwrap();
                prop_assert_eq!(batch.lengths[i], single.len());
                let rows = &batch.plans[i * batch.max_len * 12..(i + 1) * batch.max_len * 12];
                for (l, row) in rows.chunks_exact(12).enumerate() {
                    let want = single[l.min(single.len() - 1)];
                    // Bit for bit, including the padding that repeats the last frame.
                    prop_assert!(row.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()), "plan {} row {}", i, l);
                }
            }
        }
    }
}
