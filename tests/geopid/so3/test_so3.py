"""Property tests of the shared SO(3) math, with scipy's Rotation as the oracle.

scipy is a test-only dependency: it stores quaternions as (x, y, z, w) and
``as_euler("ZYX")`` returns (yaw, pitch, roll), so every comparison below
reorders explicitly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from geopid import so3

settings.register_profile("so3", max_examples=150, deadline=None)
settings.load_profile("so3")

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)


@st.composite
def unit_vectors(draw: st.DrawFn) -> np.ndarray:
    v = draw(st.tuples(finite, finite, finite).map(np.array))
    n = float(np.linalg.norm(v))
    assume(n > 1e-3)
    return v / n


@st.composite
def rotvecs(draw: st.DrawFn, lo: float = 0.0, hi: float = math.pi) -> np.ndarray:
    """Rotation vectors with angle in [lo, hi]."""
    return draw(unit_vectors()) * draw(st.floats(lo, hi))


@st.composite
def rotations(draw: st.DrawFn) -> np.ndarray:
    return so3.exp(draw(rotvecs()))


@st.composite
def quaternions(draw: st.DrawFn) -> np.ndarray:
    """Unit quaternions (w, x, y, z), any sign of w."""
    q = np.array(draw(st.tuples(finite, finite, finite, finite)))
    n = float(np.linalg.norm(q))
    assume(n > 1e-3)
    return q / n


def scipy_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(np.r_[q_wxyz[1:], q_wxyz[0]]).as_matrix()


def same_quat_up_to_sign(p: np.ndarray, q: np.ndarray, tol: float) -> bool:
    return min(np.max(np.abs(p - q)), np.max(np.abs(p + q))) < tol


# --------------------------------------------------------------------------
# hat / vee
# --------------------------------------------------------------------------


@given(vec3, vec3)
def test_hat_is_the_cross_product(x: np.ndarray, y: np.ndarray) -> None:
    np.testing.assert_allclose(so3.hat(x) @ y, np.cross(x, y), atol=1e-12)


@given(vec3)
def test_hat_is_skew_and_vee_inverts_it(x: np.ndarray) -> None:
    h = so3.hat(x)
    np.testing.assert_array_equal(h, -h.T)
    np.testing.assert_array_equal(so3.vee(h), x)


# --------------------------------------------------------------------------
# exp / log
# --------------------------------------------------------------------------


@given(rotvecs(0.0, 3.0 * math.pi))
def test_exp_matches_scipy(x: np.ndarray) -> None:
    np.testing.assert_allclose(so3.exp(x), Rotation.from_rotvec(x).as_matrix(), atol=1e-13)


@given(rotvecs(0.0, 3.0 * math.pi))
def test_exp_is_a_rotation(x: np.ndarray) -> None:
    r = so3.exp(x)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-13)
    assert abs(np.linalg.det(r) - 1.0) < 1e-13


@given(rotvecs(0.0, math.pi - 1e-3))
def test_log_inverts_exp_below_pi(x: np.ndarray) -> None:
    # Absolute error of log grows like eps / sin(theta) near pi: 1e-3 gives ~1e-13.
    np.testing.assert_allclose(so3.log(so3.exp(x)), x, atol=1e-11)


@given(rotvecs(0.0, math.pi - 1e-3))
def test_log_matches_scipy(x: np.ndarray) -> None:
    r = so3.exp(x)
    np.testing.assert_allclose(so3.log(r), Rotation.from_matrix(r).as_rotvec(), atol=1e-11)


@given(unit_vectors(), st.floats(1e-9, 1e-3))
def test_exp_log_near_zero_are_accurate(axis: np.ndarray, theta: float) -> None:
    # Taylor branches: relative accuracy must hold for tiny angles, where
    # the closed forms lose digits (1 - cos t cancels).
    x = axis * theta
    r = so3.exp(x)
    np.testing.assert_allclose(r, Rotation.from_rotvec(x).as_matrix(), rtol=0, atol=1e-15)
    # rtol 1e-14: the log's Taylor series must keep its t^4 term (2e-14 at 1e-3).
    assert np.linalg.norm(so3.log(r) - x) <= 1e-14 * theta
    assert so3.angle(r) == pytest.approx(theta, rel=1e-14)


@pytest.mark.parametrize("theta", [0.0, 1e-300, 1e-12, 1e-5, 0.999e-3, 1.001e-3])
def test_exp_log_at_and_around_the_small_angle_switch(theta: float) -> None:
    x = np.array([0.3, -0.4, 0.5]) / math.sqrt(0.5) * theta
    np.testing.assert_allclose(so3.exp(x), Rotation.from_rotvec(x).as_matrix(), atol=1e-16)
    assert np.linalg.norm(so3.log(so3.exp(x)) - x) <= 1e-14 * theta


@given(unit_vectors(), st.floats(1e-12, 1e-3))
def test_near_pi_exp_of_log_recovers_the_rotation(axis: np.ndarray, gap: float) -> None:
    r = so3.exp(axis * (math.pi - gap))
    x = so3.log(r)
    assert np.linalg.norm(x) <= math.pi + 1e-15
    np.testing.assert_allclose(so3.exp(x), r, atol=1e-12)
    # The axis must be the one we rotated about (sign included) while sin(theta)
    # is large enough to tell: here sin(gap) >= 1e-12 >> eps.
    np.testing.assert_allclose(x / np.linalg.norm(x), axis, atol=1e-3)
    assert so3.angle(r) == pytest.approx(math.pi - gap, abs=1e-12)


@given(unit_vectors())
def test_log_at_exactly_pi(axis: np.ndarray) -> None:
    r = 2.0 * np.outer(axis, axis) - np.eye(3)  # rotation by pi about axis
    x = so3.log(r)
    assert np.linalg.norm(x) == pytest.approx(math.pi, abs=1e-12)
    np.testing.assert_allclose(so3.exp(x), r, atol=1e-12)
    # Documented tie-break: the largest component is non-negative.
    assert x[np.argmax(np.abs(x))] >= 0.0


@given(rotations())
def test_angle_matches_scipy_magnitude(r: np.ndarray) -> None:
    assert so3.angle(r) == pytest.approx(Rotation.from_matrix(r).magnitude(), abs=1e-12)


@given(rotations(), rotations())
def test_angle_is_the_distance_between_rotations(r1: np.ndarray, r2: np.ndarray) -> None:
    expected = (Rotation.from_matrix(r1).inv() * Rotation.from_matrix(r2)).magnitude()
    assert so3.angle(r1.T @ r2) == pytest.approx(expected, abs=1e-9)


def test_project_to_so3_returns_the_nearest_rotation() -> None:
    r = so3.exp(np.array([0.4, -1.0, 2.0]))
    noisy = r + 1e-4 * np.arange(9.0).reshape(3, 3)
    p = so3.project_to_so3(noisy)
    np.testing.assert_allclose(p.T @ p, np.eye(3), atol=1e-14)
    assert np.linalg.det(p) == pytest.approx(1.0)
    assert np.linalg.norm(p - r) < 1e-3
    # A reflection is mapped to a proper rotation, not kept.
    assert np.linalg.det(so3.project_to_so3(np.diag([1.0, 1.0, -1.0]))) == pytest.approx(1.0)


# --------------------------------------------------------------------------
# quaternions
# --------------------------------------------------------------------------


@given(quaternions())
def test_matrix_from_quat_matches_scipy(q: np.ndarray) -> None:
    np.testing.assert_allclose(so3.matrix_from_quat(q), scipy_matrix(q), atol=1e-13)


@given(rotations())
def test_matrix_quat_matrix_round_trip(r: np.ndarray) -> None:
    q = so3.quat_from_matrix(r)
    assert q[0] >= 0.0
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(so3.matrix_from_quat(q), r, atol=1e-13)
    sx, sy, sz, sw = Rotation.from_matrix(r).as_quat()
    assert same_quat_up_to_sign(q, np.array([sw, sx, sy, sz]), 1e-12)


@given(quaternions())
def test_quat_matrix_quat_round_trip_up_to_sign(q: np.ndarray) -> None:
    back = so3.quat_from_matrix(so3.matrix_from_quat(q))
    assert same_quat_up_to_sign(back, q, 1e-12)


@pytest.mark.parametrize(
    "axis",
    [
        np.array([1.0, 0.0, 0.0]),
        np.array([0.0, 1.0, 0.0]),
        np.array([0.0, 0.0, 1.0]),
        np.array([1.0, -1.0, 1.0]) / math.sqrt(3.0),
    ],
)
def test_quat_from_matrix_every_shepperd_branch(axis: np.ndarray) -> None:
    # Rotations by pi make x, y or z the largest component (the other branches).
    for theta in (0.0, 0.5, math.pi - 1e-9, math.pi):
        r = so3.exp(axis * theta)
        q = so3.quat_from_matrix(r)
        np.testing.assert_allclose(so3.matrix_from_quat(q), r, atol=1e-12)


@given(quaternions(), quaternions())
def test_quat_multiply_is_matrix_product(p: np.ndarray, q: np.ndarray) -> None:
    pq = so3.quat_multiply(p, q)
    np.testing.assert_allclose(so3.matrix_from_quat(pq), so3.matrix_from_quat(p) @ so3.matrix_from_quat(q), atol=1e-12)
    # And agrees with scipy's composition (p applied after q).
    expected = Rotation.from_quat(np.r_[p[1:], p[0]]) * Rotation.from_quat(np.r_[q[1:], q[0]])
    sx, sy, sz, sw = expected.as_quat()
    assert same_quat_up_to_sign(pq, np.array([sw, sx, sy, sz]), 1e-12)


@given(quaternions())
def test_conjugate_is_the_inverse(q: np.ndarray) -> None:
    np.testing.assert_allclose(so3.quat_multiply(q, so3.quat_conjugate(q)), [1.0, 0.0, 0.0, 0.0], atol=1e-14)


@given(st.tuples(finite, finite, finite, finite).map(np.array))
def test_quat_normalize(q: np.ndarray) -> None:
    assume(np.linalg.norm(q) > 1e-6)
    n = so3.quat_normalize(q)
    assert np.linalg.norm(n) == pytest.approx(1.0)
    assert n[0] >= 0.0
    assert same_quat_up_to_sign(n, q / np.linalg.norm(q), 1e-12)


@pytest.mark.parametrize("bad", [[0.0, 0.0, 0.0, 0.0], [math.nan, 0.0, 0.0, 1.0], [math.inf, 0.0, 0.0, 0.0]])
def test_quat_normalize_rejects_bad_input(bad: list[float]) -> None:
    with pytest.raises(ValueError, match="quaternion"):
        so3.quat_normalize(np.array(bad))


def test_quat_wxyz_to_xyzw() -> None:
    np.testing.assert_array_equal(so3.quat_wxyz_to_xyzw(np.array([1.0, 2.0, 3.0, 4.0])), [2.0, 3.0, 4.0, 1.0])
    batch = np.arange(8.0).reshape(2, 4)
    np.testing.assert_array_equal(so3.quat_wxyz_to_xyzw(batch), [[1, 2, 3, 0], [5, 6, 7, 4]])


# --------------------------------------------------------------------------
# Euler ZYX
# --------------------------------------------------------------------------

angles = st.floats(-math.pi + 1e-6, math.pi)
pitches = st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3)  # away from gimbal lock


@given(angles, pitches, angles)
def test_euler_zyx_matches_scipy(roll: float, pitch: float, yaw: float) -> None:
    r = so3.matrix_from_euler_zyx(roll, pitch, yaw)
    np.testing.assert_allclose(r, Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix(), atol=1e-13)
    got = so3.euler_zyx_from_matrix(r)
    y, p, rr = Rotation.from_matrix(r).as_euler("ZYX")
    # Roll and yaw compare on the circle: at exactly +-pi either sign is right.
    assert abs(so3.wrap_angle(got[0] - rr)) < 1e-9 and abs(so3.wrap_angle(got[2] - y)) < 1e-9
    assert got[1] == pytest.approx(p, abs=1e-9)


@given(angles, pitches, angles)
def test_euler_zyx_round_trip(roll: float, pitch: float, yaw: float) -> None:
    got = so3.euler_zyx_from_matrix(so3.matrix_from_euler_zyx(roll, pitch, yaw))
    # Compare on the circle (pi and -pi are the same roll or yaw).
    for a, b in ((got[0], roll), (got[2], yaw)):
        assert abs(so3.wrap_angle(a - b)) < 1e-9
    assert got[1] == pytest.approx(pitch, abs=1e-9)


def test_euler_at_gimbal_lock_still_gives_the_rotation() -> None:
    # At pitch = pi/2 roll and yaw are not separable, but the matrix must be kept.
    r = so3.matrix_from_euler_zyx(0.3, math.pi / 2, -0.2)
    roll, pitch, yaw = so3.euler_zyx_from_matrix(r)
    assert pitch == pytest.approx(math.pi / 2)
    assert abs(so3.matrix_from_euler_zyx(roll, pitch, yaw) - r).max() < 1e-7


@given(st.floats(-1e6, 1e6))
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    w = so3.wrap_angle(a)
    assert -math.pi < w <= math.pi
    # Same angle: a - w is a multiple of 2 pi (to the rounding of a).
    k = (a - w) / (2.0 * math.pi)
    assert abs(k - round(k)) < 1e-9 * max(1.0, abs(a))


@pytest.mark.parametrize(
    ("a", "expected"),
    [
        (0.0, 0.0),
        (math.pi, math.pi),
        (-math.pi, math.pi),
        (3 * math.pi, math.pi),
        (-3 * math.pi, math.pi),
        (2 * math.pi, 0.0),
        (math.pi + 0.1, -math.pi + 0.1),
        (-math.pi - 0.1, math.pi - 0.1),
    ],
)
def test_wrap_angle_edges(a: float, expected: float) -> None:
    assert so3.wrap_angle(a) == pytest.approx(expected, abs=1e-12)


# --------------------------------------------------------------------------
# batch forms agree with the scalar ones
# --------------------------------------------------------------------------


def _batch_rotvecs(seed: int) -> np.ndarray:
    """(4, 5, 3) rotation vectors covering 0, the small-angle branch, generic and near pi."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(4, 5, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    theta = rng.uniform(0.0, math.pi, size=(4, 5))
    theta[0, :] = [0.0, 1e-9, 1e-4, 0.999e-3, 1.001e-3]
    theta[1, :] = [math.pi, math.pi - 1e-12, math.pi - 1e-6, math.pi - 0.009, math.pi - 0.011]
    return axes * theta[..., None]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batch_forms_agree_with_scalar(seed: int) -> None:
    x = _batch_rotvecs(seed)
    flat = x.reshape(-1, 3)
    np.testing.assert_array_equal(so3.hat_batch(x).reshape(-1, 3, 3), [so3.hat(v) for v in flat])
    r = so3.exp_batch(x)
    assert r.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(r.reshape(-1, 3, 3), [so3.exp(v) for v in flat], atol=1e-15)
    np.testing.assert_allclose(so3.vee_batch(so3.hat_batch(x)), x, atol=0)
    logs = so3.log_batch(r)
    assert logs.shape == (4, 5, 3)
    np.testing.assert_allclose(logs.reshape(-1, 3), [so3.log(m) for m in r.reshape(-1, 3, 3)], atol=1e-15)
    q = so3.quat_from_matrix_batch(r)
    assert q.shape == (4, 5, 4)
    np.testing.assert_allclose(q.reshape(-1, 4), [so3.quat_from_matrix(m) for m in r.reshape(-1, 3, 3)], atol=0)
    back = so3.matrix_from_quat_batch(q)
    np.testing.assert_allclose(back.reshape(-1, 3, 3), [so3.matrix_from_quat(v) for v in q.reshape(-1, 4)], atol=1e-15)
    np.testing.assert_allclose(back, r, atol=1e-12)
    ang = so3.angle_batch(r)
    assert ang.shape == (4, 5)
    scalar = [so3.angle(m) for m in r.reshape(-1, 3, 3)]
    np.testing.assert_allclose(ang.reshape(-1), scalar, rtol=1e-15, atol=1e-300)  # np.arctan2 vs math.atan2: 1 ulp
    np.testing.assert_allclose(ang, np.linalg.norm(x, axis=-1), atol=1e-7)


def test_angle_is_one_formula() -> None:
    """angle, angle_entries and angle_batch: the atan2 form, clipped cosine, on every shape."""
    rng = np.random.default_rng(5)
    rs = [so3.exp(rng.normal(size=3) * s) for s in np.geomspace(1e-9, math.pi, 500)]
    for r in rs:
        assert so3.angle(r) == so3.angle_entries(*r.ravel().tolist())  # bit for bit
    stack = np.stack(rs)
    flat = so3.angle_batch(stack)
    # the leading axes do not change a bit (elementwise, no reductions)
    np.testing.assert_array_equal(so3.angle_batch(stack.reshape(20, 25, 3, 3)).reshape(-1), flat)
    np.testing.assert_array_equal([so3.angle_batch(m) for m in stack], flat)
    assert so3.angle(np.eye(3)) == 0.0 and so3.angle_batch(np.eye(3)) == 0.0
    assert so3.angle(np.eye(3) * (1 + 1e-15)) == 0.0  # rounding past cos = 1 is clipped
    assert so3.angle(np.diag([1.0, -1.0, -1.0])) == pytest.approx(math.pi, abs=1e-15)


def test_batch_forms_accept_empty_and_single() -> None:
    assert so3.log_batch(np.zeros((0, 3, 3))).shape == (0, 3)
    assert so3.quat_from_matrix_batch(np.zeros((0, 3, 3))).shape == (0, 4)
    assert so3.exp_batch(np.zeros(3)).shape == (3, 3)
    np.testing.assert_allclose(so3.log_batch(so3.exp(np.array([0.1, 0.2, 0.3]))), [0.1, 0.2, 0.3], atol=1e-15)
