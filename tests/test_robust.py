import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import least_squares as scipy_ls

from jaxvio.solver import robust
from jaxvio.solver import least_squares

KERNELS = [robust.L2(), robust.Huber(), robust.Cauchy(), robust.Tukey(), robust.GemanMcClure(1.5),
           robust.Welsch(), robust.DCS(1.2), robust.SoftL1(0.8)]
S_VALUES = [0.0, 1e-6, 0.3, 1.0, 1.7, 4.0, 20.0, 400.0]


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: type(k).__name__)
def test_derivatives_match_autodiff(kernel):
    rho = lambda s: kernel(s)[0]  # noqa: E731
    for s in S_VALUES:
        s = jnp.asarray(s)
        _, d1, d2 = kernel(s)
        g = jax.grad(rho)(s)
        h = jax.grad(jax.grad(rho))(s)
        assert np.isfinite(d1) and np.isfinite(d2)
        np.testing.assert_allclose(d1, g, rtol=1e-8, atol=1e-14)
        np.testing.assert_allclose(d2, h, rtol=1e-8, atol=1e-14)
    # normalization: rho(0) = 0, rho'(0) = 1
    r0, d10, _ = kernel(jnp.asarray(0.0))
    assert r0 == 0 and abs(d10 - 1) < 1e-12


def test_default_constants_95_percent_efficiency():
    assert robust.Huber().c == 1.345
    assert robust.Cauchy().c == 2.3849
    assert robust.Tukey().c == 4.6851


@pytest.mark.parametrize("kernel", [robust.Huber(1.0), robust.Cauchy(1.0), robust.SoftL1(1.0)], ids=str)
def test_triggs_weight_is_exact_hessian_for_linear_residual(kernel, rng):
    # For f(Δ) = f0 + JΔ, the Hessian of ½ρ(‖f‖²) at Δ = 0 is exactly Jᵀ W J with
    # W = ρ'I + 2ρ''ffᵀ (seed eq. 16), wherever W is not clipped.
    d, n = 3, 4
    J = rng.normal(size=(d, n))
    for scale in (0.3, 0.8):
        f0 = scale * rng.normal(size=d)
        s = f0 @ f0
        _, d1, d2 = kernel(jnp.asarray(s))
        if d1 + 2 * d2 * s <= 0:
            continue
        F = lambda D: 0.5 * kernel(jnp.sum((f0 + J @ D) ** 2))[0]  # noqa: E731
        H_exact = jax.hessian(F)(jnp.zeros(n))
        _, Jt, rf = robust.weigh(kernel, jnp.asarray(f0), jnp.asarray(J))
        np.testing.assert_allclose(Jt.T @ Jt, H_exact, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(J.T @ rf, jax.grad(F)(jnp.zeros(n)), rtol=1e-10, atol=1e-13)
        W = robust.weight_matrix(kernel, jnp.asarray(f0))
        np.testing.assert_allclose(W, d1 * np.eye(d) + 2 * d2 * np.outer(f0, f0), rtol=1e-10, atol=1e-13)


def test_triggs_safeguard_keeps_W_psd():
    k = robust.Cauchy(1.0)
    f = jnp.array([3.0, -2.0, 1.0])  # far in the outlier region: ρ' + 2ρ''s < 0
    s = f @ f
    _, d1, d2 = k(s)
    assert d1 + 2 * d2 * s < 0
    W = robust.weight_matrix(k, f)
    eig = np.linalg.eigvalsh(np.asarray(W))
    assert eig.min() >= -1e-14
    # orthogonal to f, the weight is ρ'
    u = np.array([2.0, 3.0, 0.0])
    np.testing.assert_allclose(u @ W @ u / (u @ u), d1, rtol=1e-12)
    W1 = robust.weight_matrix(k, f, mode=robust.FIRST_ORDER)
    np.testing.assert_allclose(W1, d1 * np.eye(3), atol=1e-15)


def test_mad_scale():
    r = np.array([1.0, 2.0, 3.0, 4.0, 100.0])
    # median 3, |r - 3| = 2,1,0,1,97 -> median 1
    assert abs(float(robust.mad_scale(r)) - 1.4826) < 1e-12
    rng = np.random.default_rng(0)
    assert abs(float(robust.mad_scale(rng.normal(scale=2.0, size=200000))) - 2.0) < 0.02


def _line_data(frac_outliers=0.3, n=200, seed=3):
    rng = np.random.default_rng(seed)
    x = np.linspace(0, 10, n)
    y = 2.0 * x - 1.0 + 0.1 * rng.normal(size=n)
    idx = rng.choice(n, int(frac_outliers * n), replace=False)
    y[idx] += rng.uniform(20, 60, size=idx.size) * rng.choice([-1, 1], size=idx.size) + 30  # biased gross outliers
    return x, y


def line_residual(p, x, y):
    return p[0] * x + p[1] - y


@pytest.mark.parametrize("loss", ["huber", "cauchy", "tukey", "geman_mcclure", "welsch"])
def test_robust_line_fit_with_30_percent_outliers(loss):
    x, y = _line_data()
    plain = least_squares(line_residual, np.zeros(2), args=(x, y))
    assert np.max(np.abs(np.asarray(plain.x) - [2.0, -1.0])) > 0.5  # L2 is pulled off
    # start from the L2 fit; scale the residual by its MAD so the 95%-efficiency constants apply
    sigma = float(robust.mad_scale(line_residual(plain.x, x, y)))
    kernel = {"huber": robust.Huber(), "cauchy": robust.Cauchy(), "tukey": robust.Tukey(),
              "geman_mcclure": robust.GemanMcClure(2.0), "welsch": robust.Welsch()}[loss]
    x0 = np.asarray(plain.x)
    for _ in range(3):  # re-estimate the scale (iteratively reweighted, as in practice)
        res = least_squares(line_residual, x0, args=(x, y), loss=kernel, sqrt_info=np.eye(1) / sigma,
                            max_iterations=200)
        x0 = np.asarray(res.x)
        r = line_residual(res.x, x, y)
        sigma = float(robust.mad_scale(r))
    if loss == "huber":
        # convex: biased by the one-sided outliers but far better than L2
        assert np.max(np.abs(x0 - [2.0, -1.0])) < 0.5 * np.max(np.abs(np.asarray(plain.x) - [2.0, -1.0]))
    else:
        np.testing.assert_allclose(x0, [2.0, -1.0], atol=0.05)


@pytest.mark.parametrize("loss,kernel", [("cauchy", robust.Cauchy(0.7)), ("huber", robust.Huber(0.7)),
                                         ("soft_l1", robust.SoftL1(0.7))])
def test_robust_fit_matches_scipy(loss, kernel):
    x, y = _line_data(0.1, n=60, seed=1)
    x0 = np.array([1.0, 0.0])
    ours = least_squares(line_residual, x0, args=(x, y), loss=kernel, gtol=1e-14, xtol=1e-14, ftol=1e-15,
                         max_iterations=500)
    ref = scipy_ls(lambda p: line_residual(p, x, y), x0, loss=loss, f_scale=0.7, xtol=1e-15, ftol=1e-15,
                   gtol=1e-15, method="trf")
    np.testing.assert_allclose(np.asarray(ours.x), ref.x, rtol=1e-6)
    np.testing.assert_allclose(float(ours.cost), ref.cost, rtol=1e-9)


def test_unknown_kernel_name():
    with pytest.raises(ValueError, match="unknown robust kernel"):
        robust.get("hubber")
