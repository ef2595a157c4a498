import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from jaxvio.lie import so3
from conftest import random_quat


def to_scipy(q):  # [w,x,y,z] -> scipy [x,y,z,w]
    q = np.asarray(q)
    return Rotation.from_quat(np.concatenate([q[1:], q[:1]]))


def same_rotation(q1, q2, tol=1e-12):
    q1, q2 = np.asarray(q1), np.asarray(q2)
    return min(np.max(np.abs(q1 - q2)), np.max(np.abs(q1 + q2))) < tol


EDGE_PHIS = [
    np.zeros(3),
    np.array([1e-12, 0, 0]),
    np.array([1e-9, -2e-9, 3e-9]),
    np.array([1e-5, 2e-5, -1e-5]),
    np.array([0.0, 0.0, np.pi - 1e-9]),
    np.array([np.pi / np.sqrt(3)] * 3) * (1 - 1e-12),
    np.array([0.3, -1.2, 2.0]),
]


def test_matrix_and_rotate_match_scipy(rng):
    for _ in range(20):
        q = random_quat(rng)
        R = to_scipy(q).as_matrix()
        np.testing.assert_allclose(so3.to_matrix(q), R, atol=1e-14)
        v = rng.normal(size=3)
        np.testing.assert_allclose(so3.rotate(q, v), R @ v, atol=1e-13)
        assert same_rotation(so3.from_matrix(R), q)


def test_exp_log_match_scipy(rng):
    for _ in range(20):
        phi = rng.normal(size=3) * rng.uniform(0.01, 1.0)
        R = Rotation.from_rotvec(phi).as_matrix()
        np.testing.assert_allclose(so3.to_matrix(so3.exp(phi)), R, atol=1e-14)
        np.testing.assert_allclose(so3.log(so3.exp(phi)), phi, atol=1e-13)
        q = random_quat(rng)
        np.testing.assert_allclose(so3.log(q), to_scipy(q).as_rotvec(), atol=1e-12)


def test_mul_matches_matrix_product(rng):
    q1, q2 = random_quat(rng), random_quat(rng)
    np.testing.assert_allclose(so3.to_matrix(so3.mul(q1, q2)), so3.to_matrix(q1) @ so3.to_matrix(q2), atol=1e-14)
    np.testing.assert_allclose(so3.mul(q1, so3.conj(q1)), [1, 0, 0, 0], atol=1e-15)


def test_log_handles_sign_ambiguity(rng):
    q = random_quat(rng)
    np.testing.assert_allclose(so3.log(q), so3.log(-q), atol=1e-14)
    # near pi, w ≈ 0 of either sign: same rotation vector magnitude, angle ≤ π
    for phi in EDGE_PHIS:
        qq = so3.exp(phi)
        assert np.linalg.norm(so3.log(qq)) <= np.pi + 1e-12
        assert same_rotation(so3.exp(so3.log(qq)), qq, 1e-12)
        assert same_rotation(so3.exp(so3.log(-qq)), qq, 1e-12)


@pytest.mark.parametrize("phi", EDGE_PHIS)
def test_exp_log_edge_cases(phi):
    q = so3.exp(phi)
    assert abs(np.linalg.norm(q) - 1) < 1e-15
    np.testing.assert_allclose(so3.to_matrix(q), Rotation.from_rotvec(phi).as_matrix(), atol=1e-13)
    back = so3.log(q)
    assert np.all(np.isfinite(back))
    # Exp(Log q) = ±q
    assert same_rotation(so3.exp(back), q, 1e-13)


@pytest.mark.parametrize("phi", EDGE_PHIS[:4])
def test_derivatives_finite_and_correct_at_small_angles(phi):
    # d Exp(φ)/dφ at 0 is [0; ½I]
    J = jax.jacfwd(so3.exp)(jnp.asarray(phi))
    assert np.all(np.isfinite(J))
    if np.linalg.norm(phi) < 1e-8:
        np.testing.assert_allclose(J, np.vstack([np.zeros((1, 3)), 0.5 * np.eye(3)]), atol=1e-8)
    # d Log(q)/dv at identity is 2I (q = [w, v]; no dependence on w there)
    Jl = jax.jacfwd(so3.log)(so3.exp(phi))
    assert np.all(np.isfinite(Jl))
    if np.linalg.norm(phi) < 1e-8:
        np.testing.assert_allclose(Jl, np.hstack([np.zeros((3, 1)), 2.0 * np.eye(3)]), atol=1e-7)
    for f in (so3.right_jacobian, so3.right_jacobian_inv):
        assert np.all(np.isfinite(jax.jacfwd(f)(jnp.asarray(phi))))
    g = jax.grad(lambda p: jnp.sum(so3.rotate(so3.exp(p), jnp.array([1.0, 2.0, 3.0]))))(jnp.asarray(phi))
    assert np.all(np.isfinite(g))


def test_exp_jacobian_matches_analytic_away_from_zero(rng):
    # d/dδ Log(Exp(φ)* Exp(φ+δ)) at 0 = J_r(φ)
    for _ in range(5):
        phi = rng.normal(size=3)
        f = lambda d: so3.log(so3.mul(so3.conj(so3.exp(phi)), so3.exp(phi + d)))  # noqa: E731
        np.testing.assert_allclose(jax.jacfwd(f)(jnp.zeros(3)), so3.right_jacobian(phi), rtol=1e-9, atol=1e-12)
    # and at exactly zero, through the small-angle branch
    f0 = lambda d: so3.log(so3.exp(d))  # noqa: E731
    np.testing.assert_allclose(jax.jacfwd(f0)(jnp.zeros(3)), np.eye(3), atol=1e-14)


@pytest.mark.parametrize("scale", [0.0, 1e-10, 1e-5, 0.5, 2.0, 3.0])
def test_right_jacobian_identities(rng, scale):
    phi = rng.normal(size=3)
    phi = scale * phi / np.linalg.norm(phi)
    Jr, Jri = so3.right_jacobian(phi), so3.right_jacobian_inv(phi)
    np.testing.assert_allclose(Jr @ Jri, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(so3.left_jacobian(phi), so3.to_matrix(so3.exp(phi)) @ Jr, atol=1e-12)
    # Exp(φ + dφ) ≈ Exp(φ) Exp(J_r(φ) dφ) to second order
    dphi = 1e-6 * rng.normal(size=3)
    lhs = so3.exp(phi + dphi)
    rhs = so3.mul(so3.exp(phi), so3.exp(Jr @ dphi))
    assert same_rotation(lhs, rhs, 1e-11)


def test_quat_left_right(rng):
    q, p = random_quat(rng), random_quat(rng)
    np.testing.assert_allclose(so3.quat_left(q) @ p, so3.mul(q, p), atol=1e-15)
    np.testing.assert_allclose(so3.quat_right(p) @ q, so3.mul(q, p), atol=1e-15)


def test_hat_vee(rng):
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(so3.hat(a) @ b, np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(so3.vee(so3.hat(a)), a)


def test_from_matrix_near_pi():
    for axis in np.eye(3):
        R = Rotation.from_rotvec(np.pi * axis).as_matrix()
        q = so3.from_matrix(R)
        np.testing.assert_allclose(so3.to_matrix(q), R, atol=1e-14)


def test_plus_minus_roundtrip(rng):
    q = random_quat(rng)
    d = 0.3 * rng.normal(size=3)
    np.testing.assert_allclose(so3.minus(so3.plus(q, d), q), d, atol=1e-13)


unit = st.floats(-1.0, 1.0, allow_nan=False)
angle = st.floats(0.0, np.pi - 1e-6, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.tuples(unit, unit, unit), angle)
def test_property_exp_log_roundtrip(axis, theta):
    axis = np.asarray(axis)
    n = np.linalg.norm(axis)
    if n < 1e-3:
        axis, n = np.array([1.0, 0, 0]), 1.0
    phi = theta * axis / n
    np.testing.assert_allclose(so3.log(so3.exp(phi)), phi, atol=1e-9)
    J = jax.jacfwd(so3.exp)(jnp.asarray(phi))
    assert np.all(np.isfinite(J))
