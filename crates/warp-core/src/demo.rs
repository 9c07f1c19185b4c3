//! One grasp-and-lift demonstration (`method.md` §1): its commanded 12-D actions u₁..u_T, the object
//! position o₀ it was recorded with, its lift onset t_ℓ and the wrist offset c, plus the palm poses the
//! warp reads (world and object-centric).
//!
//! Frame numbering follows the method: frames are 1-based, t = 1..T. Slices returned here are 0-based, so
//! index `t − 1` holds frame t.

use nalgebra::{Matrix3, Vector3};

use crate::error::{Error, Result};
use crate::euler::euler_xyz_to_matrix;

/// Length of a command: `[x, y, z, roll, pitch, yaw, thumb_cmc_yaw, thumb_cmc_pitch, index_mcp,
/// middle_mcp, ring_mcp, pinky_mcp]` (`task-spec.md` §4). Wrist values are virtual-joint targets, angles
/// intrinsic XYZ, fingers in radians.
pub const COMMAND_DIM: usize = 12;

/// One absolute 12-D command (layout: [`COMMAND_DIM`]).
pub type Command = [f64; COMMAND_DIM];

/// Wrist offset c: the hand base origin is (x, y, z) + c. Root height 0.6 (table top) plus Isaac's
/// `o6_wrist_z_offset` 0.0025 added to z every step (`task-spec.md` §4, `architecture.md`).
pub const O6_WRIST_OFFSET: [f64; 3] = [0.0, 0.0, 0.6025];

/// Lift onset of GraspM3 demos and the paper's bottle demo: t_ℓ = 34, i.e. the lift's first step is from
/// frame 34 to 35 (`task-spec.md` §7.2: z[35] − z[34] = 8.4 mm in every trajectory; `method.md` §1).
pub const GRASPM3_LIFT_ONSET: usize = 34;

/// A palm (hand base) pose: position p and rotation R (world, or object-centric).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PalmPose {
    pub position: Vector3<f64>,
    pub rotation: Matrix3<f64>,
}

/// A validated demonstration. Immutable: the object-centric palm track is computed once here because
/// every warped action reads it.
#[derive(Clone, Debug)]
pub struct Demo {
    actions: Vec<Command>,
    object_pos: Vector3<f64>,
    lift_onset: usize,
    wrist_offset: Vector3<f64>,
    /// p̃_t = x_t + c − o₀ and R̃_t = R_t, index t − 1.
    object_centric: Vec<PalmPose>,
}

impl Demo {
    /// A demo from its commanded actions u₁..u_T (`actions[t − 1]` = u_t), the object position o₀, the
    /// 1-based lift onset t_ℓ and the wrist offset c.
    ///
    /// Errors (naming the argument as the Python API does): fewer than 2 frames or a non-finite value in
    /// `demo_actions`; non-finite `demo_object_pos` / `wrist_offset`; `lift_onset` outside 2..=T (t_ℓ = 1
    /// would leave no closed-grasp frame t_g = t_ℓ − 1).
    pub fn new(
        actions: Vec<Command>,
        object_pos: Vector3<f64>,
        lift_onset: usize,
        wrist_offset: Vector3<f64>,
    ) -> Result<Demo> {
        let t = actions.len();
        if t < 2 {
            return Err(Error::arg("demo_actions", format!("needs at least 2 frames, got {t}")));
        }
        for (i, u) in actions.iter().enumerate() {
            if let Some(j) = u.iter().position(|v| !v.is_finite()) {
                return Err(Error::arg(
                    "demo_actions",
                    format!("frame {} element {j} is {} (must be finite)", i + 1, u[j]),
                ));
            }
        }
        check_finite("demo_object_pos", &object_pos)?;
        check_finite("wrist_offset", &wrist_offset)?;
        if !(2..=t).contains(&lift_onset) {
            return Err(Error::arg(
                "lift_onset",
                format!("must be in 2..={t} (1-based frame of the demo's {t} actions), got {lift_onset}"),
            ));
        }
        let object_centric = actions
            .iter()
            .map(|u| PalmPose {
                position: Vector3::new(u[0], u[1], u[2]) + wrist_offset - object_pos,
                rotation: euler_xyz_to_matrix([u[3], u[4], u[5]]),
            })
            .collect();
        Ok(Demo {
            actions,
            object_pos,
            lift_onset,
            wrist_offset,
            object_centric,
        })
    }

    /// A demo from a whole recorded trajectory: `frames[0]` is its reset pose (the caller's reset command)
    /// and `frames[1..]` are the replayed actions u₁..u_T (GraspM3: 70 frames, T = 69).
    pub fn from_trajectory(
        frames: &[Command],
        object_pos: Vector3<f64>,
        lift_onset: usize,
        wrist_offset: Vector3<f64>,
    ) -> Result<Demo> {
        if frames.len() < 3 {
            return Err(Error::arg(
                "trajectory",
                format!(
                    "needs a reset frame and at least 2 action frames, got {} frames",
                    frames.len()
                ),
            ));
        }
        Demo::new(frames[1..].to_vec(), object_pos, lift_onset, wrist_offset)
    }

    /// T, the number of action frames.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Always false: a demo has at least 2 frames.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// u₁..u_T (index t − 1).
    pub fn actions(&self) -> &[Command] {
        &self.actions
    }

    /// o₀, the object position the demo was recorded with (world, after settling).
    pub fn object_pos(&self) -> Vector3<f64> {
        self.object_pos
    }

    /// t_ℓ (1-based): the first frame whose wrist displacement is copied verbatim as lift.
    pub fn lift_onset(&self) -> usize {
        self.lift_onset
    }

    /// t_g = t_ℓ − 1 (1-based): the closed grasp.
    pub fn grasp_frame(&self) -> usize {
        self.lift_onset - 1
    }

    /// c: the hand base origin is (x, y, z) + c.
    pub fn wrist_offset(&self) -> Vector3<f64> {
        self.wrist_offset
    }

    /// The 6 finger targets q_t of frame t (1-based).
    pub fn fingers(&self, t: usize) -> [f64; 6] {
        let u = &self.actions[t - 1];
        [u[6], u[7], u[8], u[9], u[10], u[11]]
    }

    /// World palm poses p_t = x_t + c, R_t = Rx·Ry·Rz(r_t) (index t − 1).
    pub fn palm_poses(&self) -> Vec<PalmPose> {
        self.object_centric
            .iter()
            .map(|p| PalmPose {
                position: p.position + self.object_pos,
                rotation: p.rotation,
            })
            .collect()
    }

    /// Object-centric palm poses, position only: p̃_t = p_t − o₀, R̃_t = R_t (index t − 1). The object's
    /// rotation is deliberately not removed (`method.md` §1: GraspM3 object rotations carry no approach
    /// information, and aligning them drops no-warp replay success from 23.8% to 4.8%).
    pub fn object_centric(&self) -> &[PalmPose] {
        &self.object_centric
    }
}

fn check_finite(name: &str, v: &Vector3<f64>) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::arg(
            name,
            format!("[{}, {}, {}] contains a non-finite value", v.x, v.y, v.z),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::euler::matrix_to_euler_xyz;
    use proptest::prelude::*;

    fn offset() -> Vector3<f64> {
        Vector3::from(O6_WRIST_OFFSET)
    }

    fn frames(t: usize) -> Vec<Command> {
        (0..t)
            .map(|i| {
                let s = i as f64;
                [
                    0.01 * s,
                    0.1,
                    0.2 + 0.002 * s,
                    0.3,
                    -0.2,
                    0.1 * s,
                    0.0,
                    0.3,
                    0.05,
                    0.05,
                    0.0,
                    0.0,
                ]
            })
            .collect()
    }

    #[test]
    fn validation_names_the_argument() {
        let o = Vector3::new(0.0, 0.0, 0.65);
        let err = |r: Result<Demo>| r.unwrap_err().to_string();
        assert!(err(Demo::new(frames(1), o, 2, offset())).starts_with("demo_actions: needs at least 2"));
        let mut bad = frames(5);
        bad[2][4] = f64::NAN;
        assert!(err(Demo::new(bad, o, 2, offset())).starts_with("demo_actions: frame 3 element 4"));
        assert!(
            err(Demo::new(frames(5), Vector3::new(0.0, f64::INFINITY, 0.0), 2, offset()))
                .starts_with("demo_object_pos: ")
        );
        assert!(err(Demo::new(frames(5), o, 2, Vector3::new(f64::NAN, 0.0, 0.0))).starts_with("wrist_offset: "));
        assert!(err(Demo::new(frames(5), o, 1, offset())).starts_with("lift_onset: must be in 2..=5"));
        assert!(err(Demo::new(frames(5), o, 6, offset())).starts_with("lift_onset: "));
        assert!(Demo::new(frames(5), o, 5, offset()).is_ok());
        assert!(Demo::new(frames(2), o, 2, offset()).is_ok());
        assert!(err(Demo::from_trajectory(&frames(2), o, 2, offset())).starts_with("trajectory: "));
    }

    #[test]
    fn from_trajectory_drops_the_reset_frame() {
        let f = frames(70);
        let d = Demo::from_trajectory(&f, Vector3::zeros(), GRASPM3_LIFT_ONSET, offset()).unwrap();
        assert_eq!(d.len(), 69);
        assert_eq!(d.actions()[0], f[1]);
        assert_eq!(d.actions()[68], f[69]);
        assert_eq!(d.grasp_frame(), 33);
        assert_eq!(d.fingers(1), [f[1][6], f[1][7], f[1][8], f[1][9], f[1][10], f[1][11]]);
    }

    proptest! {
        #[test]
        fn palm_poses_are_base_origin_and_intrinsic_rotation(
            x in -0.3f64..0.3, y in -0.3f64..0.3, z in 0.0f64..0.4,
            r in -3.0f64..3.0, p in -1.5f64..1.5, w in -3.0f64..3.0,
            ox in -0.1f64..0.1, oy in -0.1f64..0.1, oz in 0.6f64..0.7,
        ) {
            let mut f = frames(4);
            f[1][..6].copy_from_slice(&[x, y, z, r, p, w]);
            let o = Vector3::new(ox, oy, oz);
            let d = Demo::new(f, o, 2, offset()).unwrap();
            let world = d.palm_poses()[1];
            let rel = d.object_centric()[1];
            prop_assert!((world.position - Vector3::new(x, y, z + 0.6025)).norm() < 1e-12);
            prop_assert!((rel.position - (world.position - o)).norm() < 1e-12);
            prop_assert_eq!(rel.rotation, world.rotation);
            let e = matrix_to_euler_xyz(&world.rotation);
            prop_assert!((e[0] - r).abs() < 1e-9 && (e[1] - p).abs() < 1e-9 && (e[2] - w).abs() < 1e-9);
        }
    }
}
