//! Intrinsic-XYZ Euler angles ↔ rotation matrix ↔ unit quaternion, and the equivalent triple nearest a
//! previous one (Euler continuity, `method.md` §2).
//!
//! Convention (`task-spec.md` §4, `architecture.md`): a triple `[a, b, c]` = `[roll, pitch, yaw]` means
//! **R = Rx(a)·Ry(b)·Rz(c)**: roll about x, then pitch about the new y, then yaw about the newer z. This is
//! scipy's `Rotation.from_euler('XYZ', ...)` and the order of the hand's virtual rotary joints. The
//! extrinsic variant R = Rz·Ry·Rx (Isaac Gym's `quat_from_euler_xyz`) exists here only as
//! [`extrinsic_xyz_to_matrix`], for tests and comparisons.
//!
//! Quaternions are nalgebra [`UnitQuaternion`]s inside Rust; [`quat_to_xyzw`] / [`quat_from_xyzw`] convert
//! to and from the **xyzw** component order used at the Python API (scipy / Isaac order).

use std::f64::consts::{PI, TAU};

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion};

use crate::error::{Error, Result};

/// `|cos(pitch)|` at or below which a rotation is treated as gimbal-locked: roll and yaw are then coupled
/// (only roll + yaw, or roll − yaw, is defined). 1e-7 is scipy's own threshold (`_compute_euler_from_quat`
/// treats |pitch ∓ π/2| ≤ 1e-7 as locked), so both libraries switch branches at the same rotations.
pub const GIMBAL_LOCK_COS: f64 = 1e-7;

/// Largest element of |RᵀR − I| (and |det R − 1|) accepted by [`check_rotation_matrix`]. Float32 rotation
/// data (GraspM3 is float32) is orthonormal to ~1e-7, so this accepts it and rejects anything that is not
/// a rotation at all.
pub const ROTATION_MATRIX_TOL: f64 = 1e-6;

/// R = Rx(a)·Ry(b)·Rz(c) for the intrinsic-XYZ triple `[a, b, c]` (scipy `from_euler('XYZ')`).
pub fn euler_xyz_to_matrix(angles: [f64; 3]) -> Matrix3<f64> {
    let (sa, ca) = angles[0].sin_cos();
    let (sb, cb) = angles[1].sin_cos();
    let (sc, cc) = angles[2].sin_cos();
    // The product Rx(a)·Ry(b)·Rz(c) written out, so no rounding from three matrix products.
    Matrix3::new(
        cb * cc,
        -cb * sc,
        sb,
        sa * sb * cc + ca * sc,
        ca * cc - sa * sb * sc,
        -sa * cb,
        sa * sc - ca * sb * cc,
        ca * sb * sc + sa * cc,
        ca * cb,
    )
}

/// [`euler_xyz_to_matrix`] as a nalgebra [`Rotation3`].
pub fn euler_xyz_to_rotation(angles: [f64; 3]) -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(euler_xyz_to_matrix(angles))
}

/// R = Rz(c)·Ry(b)·Rx(a): the **extrinsic** reading of `[a, b, c]` (Isaac Gym's `quat_from_euler_xyz`).
///
/// Exists only so tests and diagnostics can show the difference. Never use it to turn a 12-D action into a
/// hand pose: on GraspM3 frames it misplaces the palm point by ≈9 cm (`task-spec.md` §4, `method.md` §1).
pub fn extrinsic_xyz_to_matrix(angles: [f64; 3]) -> Matrix3<f64> {
    let rx = Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), angles[0]);
    let ry = Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), angles[1]);
    let rz = Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), angles[2]);
    (rz * ry * rx).into_inner()
}

/// The intrinsic-XYZ triple of a rotation matrix, in scipy's canonical range: roll and yaw in (−π, π],
/// pitch in [−π/2, π/2]. Agrees with `Rotation.from_matrix(R).as_euler('XYZ')` (up to the sign of ±π).
///
/// Gimbal lock (`|cos pitch| ≤` [`GIMBAL_LOCK_COS`]): only roll ± yaw is defined; like scipy this returns
/// yaw = 0 and puts the whole coupled angle into roll. The triple then reproduces `m` to within
/// `GIMBAL_LOCK_COS` (exactly at pitch = ±π/2).
///
/// `m` must be a rotation matrix (see [`check_rotation_matrix`]); it is not re-orthonormalised.
pub fn matrix_to_euler_xyz(m: &Matrix3<f64>) -> [f64; 3] {
    // |cos b| from the two entries that are small near gimbal lock: far better conditioned than
    // sqrt(1 − m02²) or asin(m02) there.
    let cos_b = m[(0, 0)].hypot(m[(0, 1)]);
    let b = m[(0, 2)].atan2(cos_b);
    let (a, c) = if cos_b > GIMBAL_LOCK_COS {
        let a = (-m[(1, 2)]).atan2(m[(2, 2)]);
        // Yaw from (Rx(a)·Ry(b))ᵀ·m = Rz(c), using a itself: any rounding in a is absorbed into c, so the
        // triple reproduces m to machine precision even close to gimbal lock (where a alone is ill-conditioned).
        let (sa, ca) = a.sin_cos();
        let c = (ca * m[(1, 0)] + sa * m[(2, 0)]).atan2(ca * m[(1, 1)] + sa * m[(2, 1)]);
        (a, c)
    } else {
        // With c = 0, m = Rx(a)·Ry(b) whose middle column is (0, cos a, sin a) for any b.
        (m[(2, 1)].atan2(m[(1, 1)]), 0.0)
    };
    [half_open(a), b, half_open(c)]
}

/// Maps atan2's −π (from a −0.0 numerator) to +π so angles lie in (−π, π].
fn half_open(x: f64) -> f64 {
    if x <= -PI { x + TAU } else { x }
}

/// The 3×3 matrix with these 9 entries in row-major order (NumPy's layout of a `(3, 3)` array).
pub fn matrix_from_rows(rows: [f64; 9]) -> Matrix3<f64> {
    Matrix3::from_row_slice(&rows)
}

/// Ok when `m` is finite, orthonormal and proper to within [`ROTATION_MATRIX_TOL`]; otherwise an error
/// naming `name`.
pub fn check_rotation_matrix(name: &str, m: &Matrix3<f64>) -> Result<()> {
    if !m.iter().all(|v| v.is_finite()) {
        return Err(Error::arg(name, "rotation matrix contains a non-finite value"));
    }
    let ortho = (m.transpose() * m - Matrix3::identity()).abs().max();
    let det = m.determinant();
    if ortho > ROTATION_MATRIX_TOL || (det - 1.0).abs() > ROTATION_MATRIX_TOL {
        return Err(Error::arg(
            name,
            format!(
                "not a rotation matrix (max |RᵀR − I| = {ortho:.3e}, det = {det:.6}; tolerance {ROTATION_MATRIX_TOL:e})"
            ),
        ));
    }
    Ok(())
}

/// The unit quaternion of Rx(a)·Ry(b)·Rz(c), with w ≥ 0 (the same rotation as [`euler_xyz_to_matrix`]).
pub fn euler_xyz_to_quat(angles: [f64; 3]) -> UnitQuaternion<f64> {
    let (sa, ca) = (0.5 * angles[0]).sin_cos();
    let (sb, cb) = (0.5 * angles[1]).sin_cos();
    let (sc, cc) = (0.5 * angles[2]).sin_cos();
    // qx(a)·qy(b)·qz(c) written out.
    let q = Quaternion::new(
        ca * cb * cc - sa * sb * sc,
        sa * cb * cc + ca * sb * sc,
        ca * sb * cc - sa * cb * sc,
        ca * cb * sc + sa * sb * cc,
    );
    let q = if q.w < 0.0 { -q } else { q };
    // The product of unit quaternions is unit up to rounding; renormalise so the invariant holds exactly.
    UnitQuaternion::from_quaternion(q)
}

/// The intrinsic-XYZ triple of a unit quaternion (via its rotation matrix; same range and gimbal-lock
/// rule as [`matrix_to_euler_xyz`]).
pub fn quat_to_euler_xyz(q: &UnitQuaternion<f64>) -> [f64; 3] {
    matrix_to_euler_xyz(q.to_rotation_matrix().matrix())
}

/// `[x, y, z, w]` components (the Python API's order).
pub fn quat_to_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.i, q.j, q.k, q.w]
}

/// A unit quaternion from `[x, y, z, w]` components, normalised (as scipy does). Errors, naming `name`,
/// when a component is non-finite or the norm is zero.
pub fn quat_from_xyzw(name: &str, xyzw: [f64; 4]) -> Result<UnitQuaternion<f64>> {
    if !xyzw.iter().all(|v| v.is_finite()) {
        return Err(Error::arg(
            name,
            format!("quaternion {xyzw:?} contains a non-finite value"),
        ));
    }
    let q = Quaternion::new(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
    if q.norm() < 1e-12 {
        return Err(Error::arg(name, format!("quaternion {xyzw:?} has zero norm")));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// Of all Euler triples of the rotation `m`, the one nearest `previous` (see [`nearest_equivalent_euler_xyz`]).
pub fn nearest_euler_xyz(m: &Matrix3<f64>, previous: [f64; 3]) -> [f64; 3] {
    nearest_equivalent_euler_xyz(matrix_to_euler_xyz(m), previous)
}

/// Of all Euler triples describing the same rotation as `angles`, the one nearest `previous`.
///
/// Distance: the Euclidean norm of the difference of the two triples, i.e. the length of the straight
/// joint-space move of the three (unlimited) virtual rotary joints from `previous`.
///
/// Candidates: `(a + 2πi, b + 2πj, c + 2πk)` and the other family `(a + π + 2πi, π − b + 2πj, c + π + 2πk)`
/// for all integers i, j, k. Each angle is shifted independently to the representative nearest the
/// corresponding angle of `previous`, then the nearer family wins (ties keep the first family).
///
/// At gimbal lock (`|cos b| ≤` [`GIMBAL_LOCK_COS`]) roll and yaw are coupled: the rotation fixes only
/// s = a + c (sin b > 0) or d = a − c (sin b < 0), modulo 2π. Pitch is shifted by 2π to the nearest
/// representative and the coupled angle is split so the (roll, yaw) pair is the point of that line nearest
/// `(previous roll, previous yaw)`. Near but not exactly at the lock the re-split changes the rotation by at
/// most ~`GIMBAL_LOCK_COS` rad (the same approximation scipy makes).
///
/// The result equals `angles` exactly when `angles` is itself the nearest triple.
pub fn nearest_equivalent_euler_xyz(angles: [f64; 3], previous: [f64; 3]) -> [f64; 3] {
    let [a, b, c] = angles;
    let [pa, pb, pc] = previous;
    let (sin_b, cos_b) = b.sin_cos();
    if cos_b.abs() <= GIMBAL_LOCK_COS {
        let b = nearest_shift(b, pb);
        return if sin_b > 0.0 {
            // R depends on a + c only: move (pa, pc) along (1, 1)/√2 onto the line a + c = s (mod 2π).
            let d = wrap_pi(a + c - (pa + pc));
            [pa + 0.5 * d, b, pc + 0.5 * d]
        } else {
            // R depends on a − c only: move along (1, −1)/√2.
            let d = wrap_pi(a - c - (pa - pc));
            [pa + 0.5 * d, b, pc - 0.5 * d]
        };
    }
    let first = [nearest_shift(a, pa), nearest_shift(b, pb), nearest_shift(c, pc)];
    let second = [
        nearest_shift(a + PI, pa),
        nearest_shift(PI - b, pb),
        nearest_shift(c + PI, pc),
    ];
    if squared_distance(second, previous) < squared_distance(first, previous) {
        second
    } else {
        first
    }
}

/// `x + 2πk` for the integer k that brings it nearest `target`; `x` itself when k = 0.
fn nearest_shift(x: f64, target: f64) -> f64 {
    let k = ((target - x) / TAU).round();
    if k == 0.0 { x } else { x + k * TAU }
}

/// `x` reduced modulo 2π into [−π, π].
fn wrap_pi(x: f64) -> f64 {
    x - TAU * (x / TAU).round()
}

fn squared_distance(u: [f64; 3], v: [f64; 3]) -> f64 {
    (0..3).map(|i| (u[i] - v[i]).powi(2)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_2;

    fn max_abs_diff(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        (a - b).abs().max()
    }

    /// Rx·Ry·Rz built from nalgebra's axis-angle rotations: an independent construction of the convention.
    fn reference_matrix(angles: [f64; 3]) -> Matrix3<f64> {
        let rx = Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), angles[0]);
        let ry = Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), angles[1]);
        let rz = Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), angles[2]);
        (rx * ry * rz).into_inner()
    }

    #[test]
    fn matrix_is_intrinsic_xyz() {
        let e = [0.3, -0.7, 1.9];
        assert!(max_abs_diff(&euler_xyz_to_matrix(e), &reference_matrix(e)) < 1e-15);
        // Known value: scipy Rotation.from_euler('XYZ', (0.1, 0.2, 0.3)).as_matrix().
        let m = euler_xyz_to_matrix([0.1, 0.2, 0.3]);
        let scipy = Matrix3::new(
            0.93629336,
            -0.28962948,
            0.19866933,
            0.31299183,
            0.94470249,
            -0.0978434,
            -0.15934508,
            0.153792,
            0.97517033,
        );
        assert!(max_abs_diff(&m, &scipy) < 1e-8);
    }

    #[test]
    fn extrinsic_differs_from_intrinsic() {
        let e = [0.3, -0.7, 1.9];
        let ext = extrinsic_xyz_to_matrix(e);
        // Extrinsic XYZ with angles (a, b, c) is intrinsic ZYX with (c, b, a): check that identity…
        let rz = Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), e[2]);
        let ry = Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), e[1]);
        let rx = Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), e[0]);
        assert!(max_abs_diff(&ext, (rz * ry * rx).matrix()) < 1e-15);
        // …and that it is not the convention we use.
        assert!(max_abs_diff(&ext, &euler_xyz_to_matrix(e)) > 0.1);
    }

    #[test]
    fn canonical_range_and_pi_sign() {
        // atan2(−0.0, −1) = −π must come back as +π.
        let e = matrix_to_euler_xyz(&euler_xyz_to_matrix([PI, 0.2, -PI]));
        assert!(e[0] > 0.0 && e[2] > 0.0, "{e:?}");
        assert!((e[0] - PI).abs() < 1e-12 && (e[2] - PI).abs() < 1e-12);
    }

    #[test]
    fn gimbal_lock_matches_scipy() {
        // scipy: from_euler('XYZ', (0.3, ±π/2, 0.5)).as_euler('XYZ') = (0.8, π/2, 0) / (−0.2, −π/2, 0).
        let up = matrix_to_euler_xyz(&euler_xyz_to_matrix([0.3, FRAC_PI_2, 0.5]));
        assert!(
            (up[0] - 0.8).abs() < 1e-12 && (up[1] - FRAC_PI_2).abs() < 1e-12 && up[2] == 0.0,
            "{up:?}"
        );
        let down = matrix_to_euler_xyz(&euler_xyz_to_matrix([0.3, -FRAC_PI_2, 0.5]));
        assert!((down[0] + 0.2).abs() < 1e-12 && (down[1] + FRAC_PI_2).abs() < 1e-12 && down[2] == 0.0);
        // Just inside the threshold scipy also locks (it returns (0.8, π/2 − 1e-8, 0)).
        let near = matrix_to_euler_xyz(&euler_xyz_to_matrix([0.3, FRAC_PI_2 - 1e-8, 0.5]));
        assert!((near[0] - 0.8).abs() < 1e-7 && near[2] == 0.0, "{near:?}");
        // Just outside it the triple is recovered (scipy returns (0.3, π/2 − 1e-6, 0.5)).
        let out = matrix_to_euler_xyz(&euler_xyz_to_matrix([0.3, FRAC_PI_2 - 1e-6, 0.5]));
        assert!((out[0] - 0.3).abs() < 1e-8 && (out[2] - 0.5).abs() < 1e-8, "{out:?}");
    }

    #[test]
    fn rotation_check_rejects_non_rotations() {
        assert!(check_rotation_matrix("R", &euler_xyz_to_matrix([1.0, 2.0, 3.0])).is_ok());
        let msg = check_rotation_matrix("R", &(2.0 * Matrix3::identity()))
            .unwrap_err()
            .to_string();
        assert!(msg.starts_with("R: not a rotation matrix"), "{msg}");
        let reflection = Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, -1.0));
        assert!(check_rotation_matrix("R", &reflection).is_err());
        let mut nan = Matrix3::identity();
        nan[(1, 2)] = f64::NAN;
        assert!(
            check_rotation_matrix("rot", &nan)
                .unwrap_err()
                .to_string()
                .contains("rot: ")
        );
    }

    #[test]
    fn quaternion_known_value_and_xyzw() {
        // scipy Rotation.from_euler('XYZ', (0.1, 0.2, 0.3)).as_quat() (xyzw).
        let q = quat_to_xyzw(&euler_xyz_to_quat([0.1, 0.2, 0.3]));
        let scipy = [0.06407135, 0.09115755, 0.1534393, 0.98185617];
        for i in 0..4 {
            assert!((q[i] - scipy[i]).abs() < 1e-8, "{q:?}");
        }
        assert!(
            quat_from_xyzw("q", [0.0; 4])
                .unwrap_err()
                .to_string()
                .starts_with("q: ")
        );
        assert!(quat_from_xyzw("q", [f64::NAN, 0.0, 0.0, 1.0]).is_err());
        // Not normalised on input: normalised like scipy.
        let doubled = quat_from_xyzw("q", [0.0, 0.0, 0.0, 2.0]).unwrap();
        assert!((doubled.w - 1.0).abs() < 1e-15);
    }

    #[test]
    fn nearest_picks_the_other_family_and_shifts() {
        // previous sits on the (a+π, π−b, c+π) family, shifted by 2π in roll.
        let e = [0.4, 0.3, -0.2];
        let prev = [0.4 + PI + TAU, PI - 0.3, -0.2 + PI];
        let n = nearest_equivalent_euler_xyz(e, prev);
        for i in 0..3 {
            assert!((n[i] - prev[i]).abs() < 1e-12, "{n:?} vs {prev:?}");
        }
        // Already nearest: returned bit for bit.
        assert_eq!(nearest_equivalent_euler_xyz(e, [0.5, 0.2, -0.1]), e);
    }

    #[test]
    fn nearest_at_gimbal_lock_splits_toward_previous() {
        let prev = [1.0, FRAC_PI_2 - 0.01, -0.5];
        let n = nearest_equivalent_euler_xyz([0.7, FRAC_PI_2, 0.0], prev);
        // a + c fixed at 0.7 (mod 2π); the split nearest (1.0, −0.5) moves both by the same amount.
        assert!((n[0] + n[2] - 0.7).abs() < 1e-12);
        assert!(((n[0] - prev[0]) - (n[2] - prev[2])).abs() < 1e-12);
        assert!(max_abs_diff(&euler_xyz_to_matrix(n), &euler_xyz_to_matrix([0.7, FRAC_PI_2, 0.0])) < 1e-12);
        // Pitch −π/2: a − c fixed.
        let n = nearest_equivalent_euler_xyz([0.7, -FRAC_PI_2, 0.0], prev);
        assert!((n[0] - n[2] - 0.7).abs() < 1e-12 && (n[1] + FRAC_PI_2).abs() < 1e-12);
        assert!(max_abs_diff(&euler_xyz_to_matrix(n), &euler_xyz_to_matrix([0.7, -FRAC_PI_2, 0.0])) < 1e-12);
    }

    fn angle() -> impl Strategy<Value = f64> {
        -10.0f64..10.0
    }

    fn dist(u: [f64; 3], v: [f64; 3]) -> f64 {
        squared_distance(u, v).sqrt()
    }

    proptest! {
        #[test]
        fn round_trip_reproduces_the_matrix(a in angle(), b in angle(), c in angle()) {
            let m = euler_xyz_to_matrix([a, b, c]);
            let e = matrix_to_euler_xyz(&m);
            prop_assert!(e[0] > -PI && e[0] <= PI && e[2] > -PI && e[2] <= PI);
            prop_assert!(e[1].abs() <= FRAC_PI_2);
            prop_assert!(max_abs_diff(&euler_xyz_to_matrix(e), &m) < 1e-12);
        }

        #[test]
        fn round_trip_near_gimbal_lock(a in angle(), c in angle(), sign in prop::bool::ANY, eps_exp in -16.0f64..-2.0) {
            let eps = 10f64.powf(eps_exp);
            let b = if sign { FRAC_PI_2 - eps } else { -FRAC_PI_2 + eps };
            // Passed through a round trip by a generic rotation so every entry carries absolute (not relative)
            // rounding, as in any composed rotation (R_Δ·R̃): this is what makes a naive atan2 for yaw lose
            // accuracy here.
            let q = reference_matrix([0.3, 1.1, -0.7]);
            let m = (euler_xyz_to_matrix([a, b, c]) * q) * q.transpose();
            let e = matrix_to_euler_xyz(&m);
            // Outside the lock threshold the round trip is exact to rounding; inside it, within the threshold.
            let tol = if eps > 2.0 * GIMBAL_LOCK_COS { 1e-12 } else { 4.0 * GIMBAL_LOCK_COS };
            prop_assert!(max_abs_diff(&euler_xyz_to_matrix(e), &m) < tol, "{:?} → {:?}", [a, b, c], e);
        }

        #[test]
        fn canonical_triple_is_recovered_in_range(a in -3.1f64..3.1, b in -1.5f64..1.5, c in -3.1f64..3.1) {
            let e = matrix_to_euler_xyz(&euler_xyz_to_matrix([a, b, c]));
            prop_assert!((e[0] - a).abs() < 1e-12 && (e[1] - b).abs() < 1e-12 && (e[2] - c).abs() < 1e-12);
        }

        #[test]
        fn quaternion_agrees_with_matrix(a in angle(), b in angle(), c in angle()) {
            let q = euler_xyz_to_quat([a, b, c]);
            prop_assert!(q.w >= 0.0);
            prop_assert!(max_abs_diff(q.to_rotation_matrix().matrix(), &euler_xyz_to_matrix([a, b, c])) < 1e-12);
            let e = quat_to_euler_xyz(&q);
            prop_assert!(max_abs_diff(&euler_xyz_to_matrix(e), &euler_xyz_to_matrix([a, b, c])) < 1e-12);
            let back = quat_from_xyzw("q", quat_to_xyzw(&q)).unwrap();
            prop_assert!(back.angle_to(&q) < 1e-12);
        }

        #[test]
        fn nearest_is_the_same_rotation_and_never_farther(
            a in angle(), b in angle(), c in angle(),
            pa in angle(), pb in angle(), pc in angle(),
        ) {
            let m = euler_xyz_to_matrix([a, b, c]);
            let prev = [pa, pb, pc];
            let n = nearest_euler_xyz(&m, prev);
            prop_assert!(max_abs_diff(&euler_xyz_to_matrix(n), &m) < 1e-12);
            let naive = matrix_to_euler_xyz(&m);
            prop_assert!(dist(n, prev) <= dist(naive, prev) + 1e-12);
            // The input triple itself is a candidate, so the result is never farther than it either.
            prop_assert!(dist(n, prev) <= dist([a, b, c], prev) + 1e-9);
            // Each angle is within π of the previous one (no ≈2π slack left).
            for i in 0..3 { prop_assert!((n[i] - prev[i]).abs() <= PI + 1e-9); }
        }

        #[test]
        fn nearest_at_gimbal_lock_is_the_same_rotation(
            a in angle(), c in angle(), up in prop::bool::ANY,
            pa in angle(), pb in angle(), pc in angle(),
        ) {
            let b = if up { FRAC_PI_2 } else { -FRAC_PI_2 };
            let m = euler_xyz_to_matrix([a, b, c]);
            let prev = [pa, pb, pc];
            let n = nearest_euler_xyz(&m, prev);
            prop_assert!(max_abs_diff(&euler_xyz_to_matrix(n), &m) < 1e-12);
            prop_assert!(dist(n, prev) <= dist(matrix_to_euler_xyz(&m), prev) + 1e-12);
            prop_assert!(dist(n, prev) <= dist([a, b, c], prev) + 1e-9);
        }

        /// A smooth rotation path (constant angular velocity, 0.02 rad per frame) chained through
        /// `nearest_euler_xyz` never jumps: away from gimbal lock each angle moves by at most
        /// step / |cos pitch|, far below 2π.
        #[test]
        fn smooth_path_has_no_jumps(
            a in angle(), b in -1.2f64..1.2, c in angle(),
            wx in -1.0f64..1.0, wy in -1.0f64..1.0, wz in -1.0f64..1.0,
        ) {
            let w = nalgebra::Vector3::new(wx, wy, wz);
            prop_assume!(w.norm() > 1e-3);
            let step = Rotation3::from_scaled_axis(w.normalize() * 0.02);
            let mut r = euler_xyz_to_rotation([a, b, c]);
            let mut prev = [a, b, c];
            for _ in 0..400 {
                r *= step;
                let n = nearest_euler_xyz(r.matrix(), prev);
                let cos_b = n[1].cos().abs();
                if cos_b > 0.2 && prev[1].cos().abs() > 0.2 {
                    for i in 0..3 {
                        prop_assert!((n[i] - prev[i]).abs() < 3.0 * 0.02 / 0.2, "{prev:?} → {n:?}");
                    }
                }
                prop_assert!(max_abs_diff(&euler_xyz_to_matrix(n), r.matrix()) < 1e-9);
                prev = n;
            }
        }
    }
}
