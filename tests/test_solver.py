import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import least_squares as scipy_ls
from scipy.spatial.transform import Rotation

from jaxvio.lie import so3
from jaxvio.lie.manifold import SO3
from jaxvio.solver import STRATEGIES, Status, least_squares

TIGHT = dict(gtol=1e-12, xtol=1e-12, ftol=1e-15, max_iterations=500)


def exp_curve(p, x, y):
    return jnp.exp(p[0] * x**2 + p[1] * x + p[2]) - y


@pytest.fixture(scope="module")
def curve_data():
    rng = np.random.default_rng(0)
    x = np.arange(100) / 100.0
    y = np.exp(x**2 + 2 * x + 1) + rng.normal(size=100)
    return x, y


@pytest.fixture(scope="module")
def scipy_curve(curve_data):
    x, y = curve_data
    return scipy_ls(lambda p: np.exp(p[0] * x**2 + p[1] * x + p[2]) - y, np.zeros(3), method="lm",
                    xtol=1e-15, ftol=1e-15, gtol=1e-15).x


@pytest.mark.parametrize("strategy", sorted(STRATEGIES))
def test_lm_strategies_match_minpack(strategy, curve_data, scipy_curve):
    res = least_squares(exp_curve, np.zeros(3), args=curve_data, strategy=strategy, **TIGHT)
    assert Status(int(res.status)).converged, res.message
    np.testing.assert_allclose(np.asarray(res.x), scipy_curve, rtol=1e-6)


@pytest.mark.parametrize("method", ["dogleg", "gauss_newton", "newton"])
def test_other_methods_match_minpack(method, curve_data, scipy_curve):
    res = least_squares(exp_curve, np.zeros(3), args=curve_data, method=method, **TIGHT)
    assert Status(int(res.status)).converged, res.message
    np.testing.assert_allclose(np.asarray(res.x), scipy_curve, rtol=1e-6)


def test_steepest_descent_decreases_monotonically(curve_data):
    res = least_squares(exp_curve, np.zeros(3), args=curve_data, method="sd", max_iterations=300)
    c = res.trace.trimmed()["cost"]
    assert np.all(np.diff(c) <= 1e-12) and c[-1] < 0.01 * float(res.initial_cost)


def test_trace_contents(curve_data):
    res = least_squares(exp_curve, np.zeros(3), args=curve_data, max_iterations=50)
    t = res.trace.trimmed()
    k = int(res.iterations)
    assert len(t["cost"]) == k and res.trace.cost.shape == (50,)
    assert t["linear_solves"][-1] == int(res.linear_solves) == k  # one solve per LM iteration
    assert np.all(t["mu"] > 0)
    acc = t["accepted"]
    assert acc.sum() == int(res.accepted_steps)
    assert np.all(t["rho"][acc] > 0) and np.all(~(t["rho"][~acc] > 0))
    # costs never increase: rejected steps keep the old point
    assert np.all(np.diff(np.concatenate([[float(res.initial_cost)], t["cost"]])) <= 0)


def test_gauss_newton_solves_linear_problem_in_one_step(rng):
    A = rng.normal(size=(30, 4))
    y = rng.normal(size=30)
    res = least_squares(lambda p, A, y: A @ p - y, np.zeros(4), args=(A, y), method="gn")
    np.testing.assert_allclose(np.asarray(res.x), np.linalg.lstsq(A, y, rcond=None)[0], rtol=1e-10)
    assert int(res.accepted_steps) == 1


def test_analytic_jacobian_path(curve_data, scipy_curve):
    def jac(p, x, y):
        e = jnp.exp(p[0] * x**2 + p[1] * x + p[2])
        return jnp.stack([e * x**2, e * x, e], axis=1)

    res = least_squares(exp_curve, np.zeros(3), args=curve_data, jac=jac, **TIGHT)
    np.testing.assert_allclose(np.asarray(res.x), scipy_curve, rtol=1e-6)


def test_rosenbrock_all_methods():
    rosen = lambda p: jnp.array([10.0 * (p[1] - p[0] ** 2), 1.0 - p[0]])  # noqa: E731
    for method in ["lm", "dogleg", "gauss_newton", "newton"]:
        res = least_squares(rosen, np.array([-1.2, 1.0]), method=method, **TIGHT)
        np.testing.assert_allclose(np.asarray(res.x), [1.0, 1.0], atol=1e-8, err_msg=method)


def test_manifold_wahba(rng):
    # Rotation from vector pairs, solved on SO(3) with the right perturbation.
    R_true = Rotation.from_rotvec([0.4, -1.1, 0.7])
    a = rng.normal(size=(20, 3))
    b = R_true.apply(a) + 1e-3 * rng.normal(size=(20, 3))
    res = least_squares(lambda q, a, b: jax.vmap(so3.rotate, (None, 0))(q, a) - b, np.array([1.0, 0, 0, 0]),
                        args=(a, b), manifolds=SO3, **TIGHT)
    assert abs(np.linalg.norm(res.x) - 1) < 1e-14
    R_ref, _ = Rotation.align_vectors(b, a)
    np.testing.assert_allclose(so3.to_matrix(res.x), R_ref.as_matrix(), atol=1e-9)


def test_compiles_once_for_new_data():
    traces = []

    def resid(p, x, y):
        traces.append(1)  # runs only while tracing
        return jnp.exp(p[0] * x**2 + p[1] * x + p[2]) - y

    rng = np.random.default_rng(1)
    x = np.arange(100) / 100.0
    for seed in range(3):
        y = np.exp(x**2 + 2 * x + 1) + rng.normal(size=100)
        least_squares(resid, np.zeros(3), args=(x, y), gtol=1e-8 * (seed + 1))
        if seed == 0:
            n_first = len(traces)
    assert len(traces) == n_first


# ---------------------------------------------------------------- bad input


def test_nonfinite_start_raises():
    with pytest.raises(ValueError, match="not finite at x0"):
        least_squares(lambda p: jnp.log(p), np.array([-1.0, 1.0]))
    with pytest.raises(ValueError, match="x0 contains non-finite"):
        least_squares(lambda p: p, np.array([np.nan, 1.0]))


def test_nonfinite_trial_step_is_rejected():
    # sqrt is NaN for p < 0; the undamped first step from p = 1 lands at p < 0.
    f = lambda p: jnp.array([jnp.sqrt(p[0]) - 0.2, 3.0 * (p[0] + 0.5)])  # noqa: E731
    res = least_squares(f, np.array([1.0]), tau=1e-12, max_iterations=100)
    t = res.trace.trimmed()
    assert not t["accepted"][0] and np.isneginf(t["rho"][0])  # the NaN trial was rejected
    assert np.isfinite(float(res.cost)) and float(res.x[0]) > 0
    assert Status(int(res.status)).converged


def test_wrong_shapes_name_the_argument():
    f = lambda p: p - 1.0  # noqa: E731
    with pytest.raises(ValueError, match="sqrt_info"):
        least_squares(f, np.zeros(3), sqrt_info=np.eye(2))
    with pytest.raises(ValueError, match="jac returned shape"):
        least_squares(f, np.zeros(3), jac=lambda p: jnp.eye(2))
    with pytest.raises(ValueError, match="manifold"):
        least_squares(f, np.zeros(3), manifolds=SO3)
    with pytest.raises(ValueError, match="x0 must hold real numbers"):  # float32 is widened: test_precision.py
        least_squares(f, np.zeros(3, dtype=np.complex128))
    with pytest.raises(ValueError, match="method"):
        least_squares(f, np.zeros(3), method="bfgs")
    with pytest.raises(ValueError, match="strategy"):
        least_squares(f, np.zeros(3), strategy="fast")
    with pytest.raises(ValueError, match="residual_fn must return"):
        least_squares(lambda p: jnp.zeros((2, 2, 2)), np.zeros(3))


def test_input_not_mutated(curve_data):
    x0 = np.zeros(3)
    x, y = curve_data
    y_copy = y.copy()
    least_squares(exp_curve, x0, args=(x, y))
    assert np.all(x0 == 0) and np.all(y == y_copy)


def test_max_iterations_status(curve_data):
    res = least_squares(exp_curve, np.zeros(3), args=curve_data, max_iterations=3)
    assert int(res.status) == Status.MAX_ITERATIONS and int(res.iterations) == 3


# ----------------------------------------------------------------------------------
# damping updates, against the formulas they implement (seed eqs. 12-13, Gavin §4.1.1)
# ----------------------------------------------------------------------------------


def test_nielsen_update_rule():
    """Accepted: μ·max(1/3, 1 − (2ρ − 1)³), ν = 2.  Rejected: μ·ν, ν·2 (so 2, 4, 8, ...)."""
    s = STRATEGIES["nielsen"]
    mu, nu = 1.0, 2.0
    for k in range(4):  # four rejections in a row: μ grows by 2, 4, 8, 16
        mu_next, nu_next = (float(v) for v in s.update(mu, nu, -1.0, False))
        assert (mu_next, nu_next) == (mu * nu, 2.0 * nu), k
        mu, nu = mu_next, nu_next
    assert (mu, nu) == (2.0 * 4 * 8 * 16, 32.0)
    for rho in (0.0, 0.25, 0.5, 0.9, 1.0, 1.7):
        mu_acc, nu_acc = (float(v) for v in s.update(3.0, 8.0, rho, True))
        assert mu_acc == pytest.approx(3.0 * max(1 / 3, 1 - (2 * rho - 1) ** 3), rel=1e-15) and nu_acc == 2.0


def test_marquardt_and_gavin_update_rules():
    m = STRATEGIES["marquardt"]
    assert [float(m.update(6.0, 2.0, r, r > 0)[0]) for r in (0.1, 0.5, 0.8)] == [12.0, 6.0, 2.0]
    g1 = STRATEGIES["gavin1"]
    assert float(g1.update(9.0, 2.0, 0.5, True)[0]) == 1.0 and float(g1.update(1.0, 2.0, 0.0, False)[0]) == 11.0
    assert float(g1.update(1e-7, 2.0, 0.5, True)[0]) == 1e-7 and float(g1.update(1e7, 2.0, 0.0, False)[0]) == 1e7
    g2 = STRATEGIES["gavin2"]
    assert float(g2.update(3.0, 2.0, 0.5, True, alpha=0.5)[0]) == 2.0
    assert float(g2.update(3.0, 2.0, 0.0, False, alpha=0.5, dcost=4.0)[0]) == 11.0  # λ + |ΔF|/α
    assert float(g2.update(3.0, 2.0, 0.0, False, alpha=0.5, dcost=1e-14)[0]) == 6.0  # at least 2λ


# ----------------------------------------------------------------------------------
# the dense linear solve: QR of [J; √D] (default) and Cholesky of JᵀJ + D
# ----------------------------------------------------------------------------------


def test_qr_system_solves_the_damped_normal_equations(rng):
    from jaxvio.solver.linear import DenseSystem, QRSystem

    for m, n in ((30, 5), (3, 5)):  # tall, and fewer residuals than unknowns (padded)
        J = rng.normal(size=(m, n))
        f = rng.normal(size=m)
        d = rng.uniform(0.1, 2.0, size=n)
        qr = QRSystem.from_jacobian(jnp.asarray(J), jnp.asarray(f))
        ch = DenseSystem(jnp.asarray(J.T @ J), jnp.asarray(-J.T @ f))
        np.testing.assert_allclose(qr.diag(), np.sum(J * J, axis=0), rtol=1e-13)
        np.testing.assert_allclose(qr.b, -J.T @ f, rtol=1e-13)
        np.testing.assert_allclose(qr.matvec(jnp.asarray(d)), J.T @ (J @ d), rtol=1e-12)
        expected = np.linalg.solve(J.T @ J + np.diag(d), -J.T @ f)
        for system in (qr, ch):
            dx, ok = system.solve(jnp.asarray(d))
            assert bool(ok)
            np.testing.assert_allclose(dx, expected, rtol=1e-11, atol=1e-13)


def test_qr_system_singular_without_damping_is_retried_with_jitter():
    from jaxvio.solver.linear import QRSystem

    J = jnp.asarray([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])  # rank 1
    dx, ok = QRSystem.from_jacobian(J, jnp.asarray([1.0, 2.0, 3.0])).solve(jnp.zeros(2))
    assert bool(ok) and np.all(np.isfinite(dx))
    np.testing.assert_allclose(J @ dx, [-1.0, -2.0, -3.0], rtol=1e-6)  # still fits the data


def test_qr_keeps_digits_that_the_normal_equations_lose():
    """A linear least-squares fit with cond(J) = 3.6e6: one Gauss-Newton step solves it.

    By QR the step's error is ~u·cond(J) (10 digits left); through JᵀJ (cond 1.3e13)
    it is ~u·cond(J)² (about 4).  Exact data, so the solution is the true coefficients.
    """
    from jaxvio.datasets.nist import lre

    x = np.linspace(0.0, 1.0, 50)
    c_true = np.arange(1, 11) / 10.0
    y = np.vander(x, 10, increasing=True) @ c_true

    def poly(c, x, y):
        return jnp.polyval(c[::-1], x) - y

    res = least_squares(poly, np.zeros(10), args=(x, y), method="gn", max_iterations=1)
    assert lre(np.asarray(res.x), c_true) >= 9.0, lre(np.asarray(res.x), c_true)


def test_linear_solver_choice_and_validation(curve_data):
    from jaxvio.solver import robust
    from jaxvio.solver.problem import make_problem

    x0 = np.zeros(3)
    assert make_problem(exp_curve, x0).linear_solver == "qr"
    assert make_problem(exp_curve, x0, kernel="cauchy").linear_solver == "cholesky"  # Triggs: no √-form
    assert make_problem(exp_curve, x0, kernel="cauchy", robust_mode="first_order").linear_solver == "qr"
    with pytest.raises(ValueError, match="robust_mode='first_order'"):
        make_problem(exp_curve, x0, kernel="cauchy", linear_solver="qr")
    with pytest.raises(ValueError, match="linear_solver must be one of"):
        least_squares(exp_curve, x0, args=curve_data, linear_solver="lu")
    # both solvers reach the same robust (first-order) minimum.  Each stops where float64
    # cost comparisons stop resolving it, ~2e-8 relative apart on some CPUs (XLA limited
    # to SSE4.2); the robust minimum is 4e-2 away from the plain least-squares one.
    kw = dict(args=curve_data, loss=robust.Cauchy(1.0), robust_mode="first_order", **TIGHT)
    a = least_squares(exp_curve, x0, linear_solver="qr", **kw)
    b = least_squares(exp_curve, x0, linear_solver="cholesky", **kw)
    plain = least_squares(exp_curve, x0, args=curve_data, **TIGHT)
    assert a.converged and b.converged
    np.testing.assert_allclose(a.x, b.x, rtol=1e-6)
    assert np.max(np.abs(np.asarray(a.x) - np.asarray(plain.x))) > 1e-3


def test_default_iteration_budget_is_minpacks(curve_data):
    from jaxvio.solver.api import default_max_iterations

    assert default_max_iterations(3) == 400 and default_max_iterations(10**6) == 10_000
    res = least_squares(exp_curve, np.zeros(3), args=curve_data)
    assert res.trace.cost.shape == (400,) and res.converged
    with pytest.raises(ValueError, match="max_iterations"):
        least_squares(exp_curve, np.zeros(3), args=curve_data, max_iterations=0)
