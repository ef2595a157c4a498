"""Property-based tests (hypothesis): SO(3) identities at random and edge-case angles, and
every analytic factor Jacobian of :mod:`jaxvio.evaluation.jacobian_suite` at hypothesis-drawn seeds.

Angles are drawn from four regimes: exactly 0, tiny (1e-12 … 1e-7, the Taylor branches),
ordinary (1e-7 … 3) and near π (π − 1e-3 … π − 1e-12).  The SO(3) functions are jitted
once per property (fixed shapes), so each example costs microseconds.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxvio  # noqa: F401  (x64)
from jaxvio.evaluation import jacobian_suite
from jaxvio.lie import so3
from jaxvio.evaluation.jacobians import check_jacobian

PI = float(np.pi)
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

angles = st.one_of(
    st.just(0.0),
    st.floats(1e-12, 1e-7),
    st.floats(1e-7, 3.0),
    st.floats(PI - 1e-3, PI - 1e-12),
)
directions = st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 3).filter(lambda v: np.linalg.norm(v) > 1e-3)


@st.composite
def rotation_vectors(draw, angle=angles):
    d = np.asarray(draw(directions), dtype=np.float64)
    return draw(angle) * d / np.linalg.norm(d)


@st.composite
def unit_quaternions(draw):
    """Random unit quaternions, with the identity, −identity and w = 0 (π turns) mixed in."""
    kind = draw(st.sampled_from(["random", "identity", "minus_identity", "half_turn"]))
    if kind == "identity":
        return np.array([1.0, 0.0, 0.0, 0.0])
    if kind == "minus_identity":
        return np.array([-1.0, 0.0, 0.0, 0.0])
    v = np.asarray(draw(st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 4)), dtype=np.float64)
    if kind == "half_turn":
        v[0] = 0.0
    n = np.linalg.norm(v)
    if n < 1e-3:
        return np.array([0.0, 1.0, 0.0, 0.0])
    return v / n


def same_rotation(q1, q2, tol):
    q1, q2 = np.asarray(q1), np.asarray(q2)
    return min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max()) <= tol


# ----------------------------------------------------------------------------- jitted SO(3) maps

exp_log = jax.jit(lambda phi: so3.log(so3.exp(phi)))
log_exp = jax.jit(lambda q: so3.exp(so3.log(q)))
matrix_roundtrip = jax.jit(lambda q: so3.from_matrix(so3.to_matrix(q)))
to_matrix = jax.jit(so3.to_matrix)
jr_product = jax.jit(lambda phi: so3.right_jacobian(phi) @ so3.right_jacobian_inv(phi))
exp_jacobian = jax.jit(jax.jacfwd(so3.exp))
# d/dδ Log(Exp(φ)* Exp(φ + δ)) at δ = 0 equals J_r(φ) (seed eqs. 57-58)
exp_rel_jacobian = jax.jit(lambda phi: jax.jacfwd(
    lambda d: so3.log(so3.mul(so3.conj(so3.exp(phi)), so3.exp(phi + d))))(jnp.zeros(3)))
right_jacobian = jax.jit(so3.right_jacobian)
# d/dδ Log(Exp(φ) Exp(δ)) at δ = 0 equals J_r⁻¹(φ)
log_rel_jacobian = jax.jit(lambda phi: jax.jacfwd(lambda d: so3.log(so3.plus(so3.exp(phi), d)))(jnp.zeros(3)))
right_jacobian_inv = jax.jit(so3.right_jacobian_inv)
rotate = jax.jit(so3.rotate)


@SETTINGS
@given(rotation_vectors())
def test_log_inverts_exp(phi):
    q = np.asarray(so3.exp(jnp.asarray(phi)))
    assert abs(np.linalg.norm(q) - 1.0) <= 1e-15
    np.testing.assert_allclose(exp_log(phi), phi, rtol=1e-12, atol=1e-15)


@SETTINGS
@given(unit_quaternions())
def test_exp_inverts_log(q):
    phi = np.asarray(so3.log(jnp.asarray(q)))
    assert np.linalg.norm(phi) <= PI + 1e-12  # the principal angle
    assert same_rotation(log_exp(q), q, 1e-14)


@SETTINGS
@given(unit_quaternions(), st.tuples(*[st.floats(-10.0, 10.0, allow_nan=False)] * 3))
def test_matrix_round_trip_and_rotation(q, v):
    R = np.asarray(to_matrix(q))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert abs(np.linalg.det(R) - 1.0) <= 1e-14
    assert same_rotation(matrix_roundtrip(q), q, 1e-14)
    np.testing.assert_allclose(rotate(q, np.asarray(v)), R @ np.asarray(v), atol=1e-13)


@SETTINGS
@given(rotation_vectors())
def test_right_jacobian_times_its_inverse_is_identity(phi):
    np.testing.assert_allclose(jr_product(phi), np.eye(3), atol=1e-11)


@SETTINGS
@given(rotation_vectors())
def test_exp_jacobian_matches_jacfwd(phi):
    J = np.asarray(exp_jacobian(phi))
    assert np.all(np.isfinite(J))
    if np.linalg.norm(phi) == 0.0:  # dExp/dφ at 0 is [0; ½I]
        np.testing.assert_allclose(J, np.vstack([np.zeros((1, 3)), 0.5 * np.eye(3)]), atol=1e-15)
    np.testing.assert_allclose(exp_rel_jacobian(phi), right_jacobian(phi), rtol=1e-9, atol=1e-12)


@SETTINGS
@given(rotation_vectors(st.one_of(st.just(0.0), st.floats(1e-12, 1e-7), st.floats(1e-7, 3.0))))
def test_log_jacobian_matches_jacfwd(phi):
    # J_r⁻¹ grows like 1/(π − θ) towards π, so near-π angles are left to the J_r·J_r⁻¹ property
    np.testing.assert_allclose(log_rel_jacobian(phi), right_jacobian_inv(phi), rtol=1e-9, atol=1e-12)


# ----------------------------------------------------------------------------- factors


@pytest.mark.parametrize("factor", sorted(jacobian_suite.CASES))
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_factor_jacobians_match_jacfwd_at_random_states(factor, seed):
    res, jac, args, manifolds, wrt, names = jacobian_suite.CASES[factor](np.random.default_rng(seed))
    report = check_jacobian(res, jac, args, manifolds=manifolds, wrt=wrt, names=names)
    report.assert_ok(rtol=jacobian_suite.RTOL)
