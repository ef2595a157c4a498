"""The IMU factor: analytic Jacobians vs jax.jacfwd, whitening, quaternion sign."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvio  # noqa: F401
from jaxvio import imu
from jaxvio.lie import pose, so3
from jaxvio.factors import imu as imu_factor
from jaxvio.evaluation.jacobians import check_jacobian
from jaxvio.lie.manifold import EUCLIDEAN, POSE

T = np.linspace(0.0, 0.8, 161)
BA = np.array([0.08, -0.05, 0.12])
BG = np.array([0.01, -0.02, 0.015])
ACC = np.stack([0.5 * np.sin(3 * T), 0.3 * np.cos(2 * T), 9.81 + 0.2 * np.sin(5 * T)], axis=1) + BA
GYR = np.stack([0.5 * np.sin(2 * T), -0.3 * np.cos(T), 0.8 + 0.4 * T], axis=1) + BG
PRE = imu.preintegrate(T, ACC, GYR, BA, BG, imu.ImuNoise.euroc())
MANIFOLDS = (POSE, EUCLIDEAN, POSE, EUCLIDEAN, EUCLIDEAN)
NAMES = ("pose_i", "sb_i", "pose_j", "sb_j")


def _random_states(seed, near=False):
    rng = np.random.default_rng(seed)
    pose_i = jnp.concatenate([jnp.asarray(rng.normal(size=3)), so3.exp(jnp.asarray(rng.normal(size=3)))])
    # bias of i moved away from the linearisation point
    sb_i = jnp.concatenate(
        [jnp.asarray(rng.normal(size=3)), jnp.asarray(BA + 0.05 * rng.normal(size=3)), jnp.asarray(BG + 0.02 * rng.normal(size=3))]
    )
    if near:  # j predicted from i, then perturbed a little: small residual
        pose_j, sb_j = imu.predict(pose_i, sb_i, PRE)
        pose_j = pose.plus(pose_j, 0.01 * jnp.asarray(rng.normal(size=6)))
        sb_j = sb_j + 0.01 * jnp.asarray(rng.normal(size=9))
    else:
        pose_j = jnp.concatenate([jnp.asarray(rng.normal(size=3)), so3.exp(jnp.asarray(rng.normal(size=3)))])
        sb_j = jnp.asarray(rng.normal(size=9))
    return pose_i, sb_i, pose_j, sb_j


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("near", [False, True])
def test_jacobians_match_jacfwd(seed, near):
    args = _random_states(seed, near) + (PRE,)
    report = check_jacobian(imu_factor.residual, imu_factor.jacobians, args, manifolds=MANIFOLDS, wrt=(0, 1, 2, 3),
                            names=NAMES)
    report.assert_ok(rtol=1e-6)
    assert report.max_rel < 1e-12, report.table()  # measured ≤ 4e-16


def test_jacobians_with_first_order_preintegration_and_other_gravity():
    pre = imu.preintegrate(T, ACC, GYR, BA, BG, imu.ImuNoise.vins(0.08, 0.004, 4e-5, 2e-6), jacobian="first_order")
    g = jnp.array([0.1, -0.2, 9.79])
    args = _random_states(7) + (pre, g)
    report = check_jacobian(
        imu_factor.residual, imu_factor.jacobians, args, manifolds=MANIFOLDS + (EUCLIDEAN,), wrt=(0, 1, 2, 3),
        names=NAMES,
    )
    report.assert_ok(rtol=1e-6)


def test_residual_rq_invariant_to_quaternion_sign():
    pose_i, sb_i, pose_j, sb_j = _random_states(3, near=True)
    flipped = pose_j.at[3:].multiply(-1.0)
    np.testing.assert_allclose(
        imu_factor.residual(pose_i, sb_i, pose_j, sb_j, PRE), imu_factor.residual(pose_i, sb_i, flipped, sb_j, PRE),
        atol=1e-14,
    )
    J1 = imu_factor.jacobians(pose_i, sb_i, pose_j, sb_j, PRE)
    J2 = imu_factor.jacobians(pose_i, sb_i, flipped, sb_j, PRE)
    for a, b in zip(J1, J2):
        np.testing.assert_allclose(a, b, atol=1e-14)


def test_sqrt_information_whitens():
    L = np.asarray(imu_factor.sqrt_information(PRE))
    P = np.asarray(PRE.covariance)
    np.testing.assert_allclose(L.T @ L @ P, np.eye(15), atol=1e-9)
    np.testing.assert_allclose(L, np.tril(L))  # lower triangular
    args = _random_states(1)
    r = imu_factor.residual(*args, PRE)
    f = imu_factor.whitened_residual(*args, PRE)
    np.testing.assert_allclose(f @ f, r @ np.linalg.solve(P, r), rtol=1e-9)
    Jw = imu_factor.whitened_jacobians(*args, PRE)
    for Jwk, Jk in zip(Jw, imu_factor.jacobians(*args, PRE)):
        np.testing.assert_allclose(Jwk, L @ Jk, rtol=1e-12, atol=1e-12)


def test_sqrt_information_is_finite_for_singular_covariance():
    # one step: δα = ½δt δβ exactly; zero bias noise: singular bias block
    pre = imu.preintegrate(T[:2], ACC[:2], GYR[:2], BA, BG, imu.ImuNoise(2e-3, 2e-4, 0.0, 0.0))
    assert np.linalg.matrix_rank(np.asarray(pre.covariance)) < 15
    L = np.asarray(imu_factor.sqrt_information(pre))
    assert np.all(np.isfinite(L))
    # still whitens the non-degenerate directions: a residual in the range of Σ
    P = np.asarray(pre.covariance)
    lam, V = np.linalg.eigh(P)
    v = V[:, -1]
    assert np.linalg.norm(L @ v) ** 2 == pytest.approx(1.0 / lam[-1], rel=1e-6)


def test_factor_under_jit_and_vmap():
    states = [_random_states(s) for s in range(3)]
    stacked = [jnp.stack(x) for x in zip(*states)]
    r = jax.jit(jax.vmap(imu_factor.residual, in_axes=(0, 0, 0, 0, None)))(*stacked, PRE)
    Js = jax.jit(jax.vmap(imu_factor.jacobians, in_axes=(0, 0, 0, 0, None)))(*stacked, PRE)
    np.testing.assert_allclose(r[2], imu_factor.residual(*states[2], PRE), atol=1e-13)
    assert [J.shape for J in Js] == [(3, 15, 6), (3, 15, 9), (3, 15, 6), (3, 15, 9)]
