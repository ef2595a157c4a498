import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import least_squares as scipy_ls
from scipy.spatial.transform import Rotation

from jaxvio import so3
from jaxvio.manifold import SO3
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
