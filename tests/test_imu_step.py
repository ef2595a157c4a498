"""The midpoint step (seed eq. 34) and its F, G (seed eqs. 44-47); the noise model."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvio  # noqa: F401  (enables x64)
from jaxvio import imu
from jaxvio.lie import so3


def _random_case(seed):
    rng = np.random.default_rng(seed)
    x = imu.DeltaState(
        jnp.asarray(rng.normal(size=3)),
        so3.exp(jnp.asarray(rng.normal(size=3))),
        jnp.asarray(rng.normal(size=3)),
        jnp.asarray(0.1 * rng.normal(size=3)),
        jnp.asarray(0.01 * rng.normal(size=3)),
    )
    acc0 = jnp.asarray([0.0, 0.0, 9.81] + rng.normal(size=3))
    acc1 = acc0 + 0.3 * jnp.asarray(rng.normal(size=3))
    gyr0 = jnp.asarray(rng.normal(size=3))
    gyr1 = gyr0 + 0.3 * jnp.asarray(rng.normal(size=3))
    return x, acc0, gyr0, acc1, gyr1


def _autodiff_FG(x, acc0, gyr0, acc1, gyr1, dt):
    """jax.jacfwd of the exact step w.r.t. the error state and the 18 noises."""
    nxt, _, _ = imu.midpoint_step(x, acc0, gyr0, acc1, gyr1, dt, jacobian=None)

    def err(d, n):
        y, _, _ = imu.midpoint_step(imu.state_plus(x, d), acc0, gyr0, acc1, gyr1, dt, noise=n, jacobian=None)
        return imu.state_minus(y, nxt)

    return jax.jacfwd(err, argnums=(0, 1))(jnp.zeros(15), jnp.zeros(18))


_autodiff_FG_jit = jax.jit(_autodiff_FG)
_step_jit = jax.jit(imu.midpoint_step, static_argnames=("jacobian",))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dt", [0.005, 0.05])
def test_exact_F_G_equal_jacfwd(seed, dt):
    case = _random_case(seed)
    Fr, Gr = _autodiff_FG_jit(*case, dt)
    _, F, G = _step_jit(*case, dt, jacobian="exact")
    assert np.max(np.abs(F - Fr)) < 1e-9
    assert np.max(np.abs(G - Gr)) < 1e-9


@pytest.mark.parametrize("seed", [0, 3])
def test_first_order_F_G_error_shrinks_like_dt_squared(seed):
    """Seed blocks (I − [ω]×δt, J_r ≈ I) differ from the true derivative by O(δt²)."""
    case = _random_case(seed)
    errs = []
    for dt in [0.02, 0.01, 0.005, 0.0025]:
        Fr, Gr = _autodiff_FG_jit(*case, dt)
        _, F, G = _step_jit(*case, dt, jacobian="first_order")
        errs.append(max(np.max(np.abs(F - Fr)), np.max(np.abs(G - Gr))))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    # measured: 4.000 (seed 0), every halving
    assert np.all((ratios > 3.5) & (ratios < 4.5)), ratios
    assert errs[-1] < 1e-4


def test_first_order_layout_is_the_seed_layout():
    """Non-zero 3×3 blocks exactly where seed eqs. 45-46 have them."""
    case = _random_case(4)
    _, F, G = imu.midpoint_step(*case, 0.01, jacobian="first_order")
    f_nonzero = {"11", "12", "13", "14", "15", "22", "25", "32", "33", "34", "35", "44", "55"}
    g_nonzero = {"11", "12", "13", "14", "22", "24", "31", "32", "33", "34", "45", "56"}
    for i in range(5):
        for j in range(5):
            blk = np.asarray(F[3 * i : 3 * i + 3, 3 * j : 3 * j + 3])
            assert (np.abs(blk).max() > 0) == (f"{i + 1}{j + 1}" in f_nonzero), (i, j)
        for j in range(6):
            blk = np.asarray(G[3 * i : 3 * i + 3, 3 * j : 3 * j + 3])
            assert (np.abs(blk).max() > 0) == (f"{i + 1}{j + 1}" in g_nonzero), (i, j)
    dt = 0.01
    np.testing.assert_allclose(F[0:3, 6:9], np.eye(3) * dt)
    np.testing.assert_allclose(F[3:6, 12:15], -np.eye(3) * dt)
    np.testing.assert_allclose(G[3:6, 3:6], 0.5 * np.eye(3) * dt)
    np.testing.assert_allclose(G[3:6, 9:12], 0.5 * np.eye(3) * dt)
    np.testing.assert_allclose(G[9:12, 12:15], np.eye(3) * dt)
    np.testing.assert_allclose(G[12:15, 15:18], np.eye(3) * dt)


def test_step_rotation_is_exact_exp_and_unit():
    x, acc0, gyr0, acc1, gyr1 = _random_case(5)
    dt = 0.3  # a large step: the seed's [1, ½ω δt] would be visibly off
    nxt, _, _ = imu.midpoint_step(x, acc0, gyr0, acc1, gyr1, dt)
    w = 0.5 * (gyr0 + gyr1) - x.b_g
    np.testing.assert_allclose(nxt.q, so3.mul(x.q, so3.exp(w * dt)), atol=1e-15)
    assert abs(float(jnp.linalg.norm(nxt.q)) - 1.0) < 1e-15
    np.testing.assert_allclose(nxt.b_a, x.b_a)
    np.testing.assert_allclose(nxt.b_g, x.b_g)


def test_step_rejects_unknown_jacobian():
    with pytest.raises(ValueError, match="jacobian"):
        imu.midpoint_step(*_random_case(0), 0.01, jacobian="fancy")


def test_noise_discretisation_formulas():
    dt = 0.005
    n = imu.ImuNoise(2e-3, 1.7e-4, 3e-3, 2e-5)
    Q = np.asarray(n.covariance(dt))
    expect = np.repeat(np.array([2e-3, 1.7e-4, 2e-3, 1.7e-4, 3e-3, 2e-5]) ** 2 / dt, 3)
    np.testing.assert_allclose(Q, np.diag(expect), rtol=1e-14)
    v = imu.ImuNoise.vins(0.08, 0.004, 4e-5, 2e-6)
    assert v.mode == "vins"
    expect = np.repeat(np.array([0.08, 0.004, 0.08, 0.004, 4e-5, 2e-6]) ** 2, 3)
    np.testing.assert_allclose(np.asarray(v.covariance(dt)), np.diag(expect), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(v.covariance(0.1)), np.diag(expect), rtol=1e-14)  # no dt scaling


def test_noise_is_a_pytree_with_static_mode():
    n = imu.ImuNoise.vins(0.1, 0.01, 0.001, 0.0001)
    leaves, treedef = jax.tree_util.tree_flatten(n)
    assert len(leaves) == 4
    m = jax.tree_util.tree_unflatten(treedef, [2.0 * x for x in leaves])
    assert m.mode == "vins" and m.acc_noise_density == pytest.approx(0.2)
    out = jax.jit(lambda z: z.covariance(0.01))(n)
    assert out.shape == (18, 18)
