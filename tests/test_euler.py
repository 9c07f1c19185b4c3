"""Euler kernels of ``dexwarp_rs`` against scipy's intrinsic 'XYZ' convention (R = Rx(a)·Ry(b)·Rz(c))."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

import dexwarp_rs as dw

ANGLE = st.floats(-10.0, 10.0, allow_nan=False)
TRIPLES = arrays(np.float64, (3,), elements=ANGLE)
BATCHES = arrays(np.float64, st.tuples(st.integers(1, 20), st.just(3)), elements=ANGLE)


def wrap(x):
    """x reduced modulo 2π into [−π, π)."""
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def scipy_euler(m):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns at gimbal lock
        return Rotation.from_matrix(m).as_euler("XYZ")


@settings(max_examples=300, deadline=None)
@given(BATCHES)
def test_matrix_matches_scipy(angles):
    got = dw.euler_xyz_to_matrix(angles)
    assert got.shape == (len(angles), 3, 3) and got.dtype == np.float64
    np.testing.assert_allclose(got, Rotation.from_euler("XYZ", angles).as_matrix(), rtol=0, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(BATCHES)
def test_angles_match_scipy_away_from_gimbal_lock(angles):
    m = Rotation.from_euler("XYZ", angles).as_matrix()
    got = dw.matrix_to_euler_xyz(m)
    want = scipy_euler(m)
    # scipy's range: roll and yaw in [−π, π] (ours excludes −π), pitch in [−π/2, π/2].
    assert np.all(got[:, [0, 2]] > -np.pi) and np.all(got[:, [0, 2]] <= np.pi)
    assert np.all(np.abs(got[:, 1]) <= np.pi / 2)
    regular = np.abs(np.cos(want[:, 1])) > 1e-3
    np.testing.assert_allclose(wrap(got - want)[regular], 0.0, atol=1e-12)
    # Everywhere (incl. near the lock): the triple reproduces the matrix.
    np.testing.assert_allclose(Rotation.from_euler("XYZ", got).as_matrix(), m, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-10, 10),
    st.floats(-10, 10),
    st.sampled_from([1.0, -1.0]),
    st.floats(-16, -2),
)
def test_near_gimbal_lock_reproduces_the_matrix(a, c, sign, log_eps):
    b = sign * (np.pi / 2 - 10.0**log_eps)
    m = Rotation.from_euler("XYZ", [a, b, c]).as_matrix()
    got = dw.matrix_to_euler_xyz(m)
    tol = 1e-12 if 10.0**log_eps > 2e-7 else 4e-7  # inside scipy's 1e-7 lock threshold the split is approximate
    np.testing.assert_allclose(Rotation.from_euler("XYZ", got).as_matrix(), m, atol=tol)


@pytest.mark.parametrize("b", [np.pi / 2, -np.pi / 2])
def test_gimbal_lock_convention_is_scipys(b):
    m = Rotation.from_euler("XYZ", [0.3, b, 0.5]).as_matrix()
    got = dw.matrix_to_euler_xyz(m)
    want = scipy_euler(m)
    assert got[2] == 0.0 and want[2] == 0.0
    np.testing.assert_allclose(wrap(got - want), 0.0, atol=1e-12)


def test_pi_is_returned_as_plus_pi():
    got = dw.matrix_to_euler_xyz(Rotation.from_euler("XYZ", [-np.pi, 0.1, 0.2]).as_matrix())
    assert got[0] == pytest.approx(np.pi, abs=1e-12)


def test_extrinsic_convention_would_differ():
    """Guards against a silent switch to Isaac's extrinsic helper (R = Rz·Ry·Rx)."""
    e = np.array([0.3, -0.7, 1.9])
    extrinsic = Rotation.from_euler("xyz", e).as_matrix()
    assert np.abs(dw.euler_xyz_to_matrix(e) - extrinsic).max() > 0.1


def brute_force_nearest(angles, previous):
    """Independent: every triple of the same rotation with shifts k ∈ {k₀−1, k₀, k₀+1}, both families."""
    a, b, c = angles
    best, best_d = None, np.inf
    for fam in ([a, b, c], [a + np.pi, np.pi - b, c + np.pi]):
        fam = np.array(fam)
        k0 = np.round((previous - fam) / (2 * np.pi))
        for dk in itertools.product((-1, 0, 1), repeat=3):
            cand = fam + 2 * np.pi * (k0 + np.array(dk))
            d = np.linalg.norm(cand - previous)
            if d < best_d - 1e-12:
                best, best_d = cand, d
    return best, best_d


@settings(max_examples=300, deadline=None)
@given(TRIPLES, TRIPLES)
def test_nearest_triple_is_the_brute_force_minimum(angles, previous):
    got = dw.nearest_euler_xyz(angles, previous)
    np.testing.assert_allclose(
        Rotation.from_euler("XYZ", got).as_matrix(), Rotation.from_euler("XYZ", angles).as_matrix(), atol=1e-12
    )
    if abs(np.cos(angles[1])) > 1e-6:
        _, best_d = brute_force_nearest(angles, previous)
        assert np.linalg.norm(got - previous) == pytest.approx(best_d, abs=1e-9)


def test_nearest_batch_and_gimbal_split():
    prev = np.array([[1.0, 1.5, -0.5], [0.0, 0.0, 0.0]])
    ang = np.array([[0.7, np.pi / 2, 0.0], [0.1 + 2 * np.pi, -0.2, 0.3 - 4 * np.pi]])
    got = dw.nearest_euler_xyz(ang, prev)
    assert got.shape == (2, 3)
    # At the lock only roll + yaw is fixed; the split nearest (1.0, −0.5) moves both equally.
    assert got[0, 0] + got[0, 2] == pytest.approx(0.7, abs=1e-12)
    assert got[0, 0] - 1.0 == pytest.approx(got[0, 2] + 0.5, abs=1e-12)
    np.testing.assert_allclose(got[1], [0.1, -0.2, 0.3], atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(BATCHES)
def test_quaternions_match_scipy_xyzw(angles):
    q = dw.euler_xyz_to_quat(angles)
    assert q.shape == (len(angles), 4) and np.all(q[:, 3] >= 0)
    want = Rotation.from_euler("XYZ", angles).as_quat()  # xyzw
    sign = np.sign(np.sum(q * want, axis=1, keepdims=True))
    np.testing.assert_allclose(q, sign * want, atol=1e-12)
    back = dw.quat_to_euler_xyz(want)
    np.testing.assert_allclose(
        Rotation.from_euler("XYZ", back).as_matrix(), Rotation.from_euler("XYZ", angles).as_matrix(), atol=1e-12
    )


@pytest.mark.parametrize("shape", [(3,), (0, 3), (2, 5, 3)])
def test_batch_shapes(shape):
    angles = np.random.default_rng(0).uniform(-3, 3, shape)
    m = dw.euler_xyz_to_matrix(angles)
    assert m.shape == shape[:-1] + (3, 3)
    e = dw.matrix_to_euler_xyz(m)
    assert e.shape == shape
    assert dw.euler_xyz_to_quat(angles).shape == shape[:-1] + (4,)
    assert dw.quat_to_euler_xyz(dw.euler_xyz_to_quat(angles)).shape == shape
    assert dw.nearest_euler_xyz(angles, angles).shape == shape
    if angles.size:
        np.testing.assert_allclose(dw.euler_xyz_to_matrix(e), m, atol=1e-12)


def test_float32_and_lists_are_accepted():
    a32 = np.array([[0.1, 0.2, 0.3]], dtype=np.float32)
    m = dw.euler_xyz_to_matrix(a32)
    assert m.dtype == np.float64
    np.testing.assert_allclose(m, Rotation.from_euler("XYZ", a32.astype(np.float64)).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(dw.euler_xyz_to_matrix([0.1, 0.2, 0.3]), m[0], atol=0)
    # A non-contiguous view is read in logical order.
    wide = np.random.default_rng(1).uniform(-3, 3, (4, 6))
    np.testing.assert_array_equal(dw.euler_xyz_to_matrix(wide[:, ::2]), dw.euler_xyz_to_matrix(wide[:, ::2].copy()))
    # float32 rotation matrices (orthonormal to ~1e-7) pass the rotation check.
    assert dw.matrix_to_euler_xyz(m.astype(np.float32)).shape == (1, 3)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: dw.euler_xyz_to_matrix(np.zeros((4, 2))), r"^angles: expected shape \(\.\.\., 3\), got \(4, 2\)"),
        (lambda: dw.euler_xyz_to_matrix(np.float64(1.0)), r"^angles: expected shape"),
        (lambda: dw.euler_xyz_to_matrix([0.0, np.nan, 0.0]), r"^angles: element \(1,\) is NaN"),
        (lambda: dw.matrix_to_euler_xyz(np.zeros((3, 4))), r"^R: expected shape \(\.\.\., 3, 3\)"),
        (lambda: dw.matrix_to_euler_xyz(2 * np.eye(3)), r"^R: matrix \(\): not a rotation matrix"),
        (lambda: dw.matrix_to_euler_xyz(np.stack([np.eye(3), np.diag([1, 1, -1.0])])), r"^R: matrix \(1,\)"),
        (lambda: dw.matrix_to_euler_xyz(np.full((3, 3), np.inf)), r"^R: element \(0, 0\) is inf"),
        (lambda: dw.quat_to_euler_xyz(np.zeros(4)), r"^quat: quaternion \(\): .*zero norm"),
        (lambda: dw.quat_to_euler_xyz(np.zeros(3)), r"^quat: expected shape \(\.\.\., 4\)"),
        (lambda: dw.nearest_euler_xyz(np.zeros((2, 3)), np.zeros(3)), r"^previous: shape \(3,\) differs"),
    ],
)
def test_errors_name_the_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()
