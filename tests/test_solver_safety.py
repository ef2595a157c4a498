"""Safety of the solver loops inside ``jit``: NaN/Inf trials, failed Cholesky, bounded damping.

Each test builds a problem whose failure is known in advance (a residual that is NaN
in a region, a Jacobian that is infinite at the start, a Hessian that is indefinite)
and checks that the loop rejects what it must, raises the damping, stops with the
status that says why, and never puts a NaN into ``x``.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvio.solver import STRATEGIES, Status, least_squares
from jaxvio.solver import lm as _lm
from jaxvio.solver import loop
from jaxvio.solver.dogleg import Dogleg
from jaxvio.solver.common import Tolerances
from jaxvio.solver.damping import get as strategy
from jaxvio.solver.linear import DenseSystem, cholesky_solve

ALL_METHODS = ["lm", "dogleg", "gauss_newton", "newton", "steepest_descent"]


def tolerances(**kw):
    v = dict(gtol=1e-10, xtol=1e-10, ftol=1e-10, cost_tol=0.0, tau=1e-3, radius0=1.0, mu_max=1e32) | kw
    return Tolerances(*(jnp.asarray(v[f.name], jnp.float64) for f in dataclasses.fields(Tolerances)))


# ---------------------------------------------------------------- the linear solve


def test_cholesky_solve_returns_zero_and_flag_instead_of_nan():
    b = np.array([1.0, 2.0])
    # indefinite: both attempts (plain, jittered) fail
    x, ok = cholesky_solve(jnp.array([[1.0, 0.0], [0.0, -5.0]]), jnp.asarray(b))
    assert not bool(ok) and np.all(np.asarray(x) == 0.0)
    # NaN in the matrix
    x, ok = cholesky_solve(jnp.array([[np.nan, 0.0], [0.0, 1.0]]), jnp.asarray(b))
    assert not bool(ok) and np.all(np.asarray(x) == 0.0)
    # a solution that overflows: 1e300 / 1e-300
    x, ok = cholesky_solve(jnp.array([[1e-300]]), jnp.array([1e300]))
    assert not bool(ok) and np.all(np.asarray(x) == 0.0)
    # singular but consistent (PSD, rank 1): the jittered retry solves it
    A = np.array([[1.0, 1.0], [1.0, 1.0]])
    x, ok = cholesky_solve(jnp.asarray(A), jnp.array([2.0, 2.0]))
    assert bool(ok) and np.all(np.isfinite(np.asarray(x)))
    np.testing.assert_allclose(A @ np.asarray(x), [2.0, 2.0], rtol=1e-6)


# ---------------------------------------------------------------- NaN trial points


def sqrt_residual(p):
    # sqrt is NaN for p < 0; the minimum (p ~ 4e-4) is close to that edge, and the
    # undamped first step from p = 1 lands at p < 0
    return jnp.array([jnp.sqrt(p[0]) - 0.2, 3.0 * (p[0] + 0.5)])


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_nan_trials_are_rejected_and_raise_damping(name):
    res = least_squares(sqrt_residual, np.array([1.0]), strategy=name, tau=1e-12, max_iterations=200)
    t = res.trace.trimmed()
    bad = np.isneginf(t["rho"])
    assert bad[0] and not t["accepted"][0]  # the first trial (p < 0, NaN cost) was rejected
    assert np.all(~t["accepted"][bad])
    # after every rejected NaN trial mu at least doubled (gavin2 used to turn mu into NaN here)
    k = np.flatnonzero(bad[:-1])
    assert np.all(t["mu"][k + 1] >= 2.0 * t["mu"][k]), name
    assert np.all(np.isfinite(t["mu"])) and np.all(np.isfinite(t["cost"]))
    assert Status(int(res.status)).converged, res.message
    assert 0.0 < float(res.x[0]) < 1e-3


def nan_off_start(p):
    """Finite only at the start point p = 1: every trial step is NaN."""
    r = jnp.array([p[0] - 3.0, 2.0 * p[0]])
    return jnp.where(p[0] == 1.0, r, jnp.nan)


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_all_trials_nan_ends_at_damping_limit_with_x_unchanged(name):
    # Before mu reaches 1e12 the step |b|/mu ~ 2/mu falls below xtol (1e-10) and the model
    # decrease ~ |b|^2/mu below ftol F: without the safeguards those NaN trials reported a
    # *converged* solve; gavin1's capped lambda cycled to max_iterations, gavin2's became NaN.
    # (Far beyond 1e12 the step drops below one ulp of x, x + dx == x is a finite trial and
    # the step test converges legitimately.)
    res = least_squares(nan_off_start, np.array([1.0]), strategy=name, max_iterations=500, mu_max=1e12)
    assert int(res.status) == Status.DAMPING_LIMIT, res.message
    assert float(res.x[0]) == 1.0 and float(res.cost) == float(res.initial_cost)
    t = res.trace.trimmed()
    assert not t["accepted"].any() and np.all(np.isneginf(t["rho"]))
    assert np.all(np.diff(t["mu"]) > 0) and np.all(np.isfinite(t["mu"]))
    assert int(res.iterations) < 500


def test_all_trials_nan_other_methods():
    res = least_squares(nan_off_start, np.array([1.0]), method="dogleg", max_iterations=500, xtol=1e-8)
    assert int(res.status) == Status.DAMPING_LIMIT, res.message  # the radius collapsed on NaN trials
    assert float(res.x[0]) == 1.0
    assert np.all(np.diff(res.trace.trimmed()["mu"]) < 0)  # radius halved every time
    for m in ["gauss_newton", "newton", "steepest_descent"]:
        res = least_squares(nan_off_start, np.array([1.0]), method=m, max_iterations=50)
        assert int(res.status) == Status.LINE_SEARCH_FAILED, (m, res.message)
        assert float(res.x[0]) == 1.0


def test_mu_max_bounds_the_damping():
    res = least_squares(nan_off_start, np.array([1.0]), mu_max=1e6, max_iterations=500)
    assert int(res.status) == Status.DAMPING_LIMIT
    mu = res.trace.trimmed()["mu"]  # mu before each iteration; the last update crossed mu_max
    assert np.all(mu[:-1] <= 1e6) and mu[-1] <= 1e6


# ---------------------------------------------------------------- non-finite start


def sqrt_abs(p):
    # finite at p0 = (0, 1), but d sqrt|p| / dp is infinite there
    return jnp.array([jnp.sqrt(jnp.abs(p[0])) + p[1] - 1.0, p[1] - 2.0])


@pytest.mark.parametrize("method", ALL_METHODS)
def test_nonfinite_linearization_at_start_is_non_finite(method):
    x0 = np.array([0.0, 1.0])
    res = least_squares(sqrt_abs, x0, method=method)
    assert int(res.status) == Status.NON_FINITE, res.message
    assert "non-finite" in res.message
    assert int(res.iterations) == 0 and not res.converged
    np.testing.assert_array_equal(np.asarray(res.x), x0)
    assert np.all(x0 == [0.0, 1.0])  # the caller's array is untouched


# ---------------------------------------------------------------- failed Cholesky inside the loop


@dataclasses.dataclass(frozen=True)
class IndefiniteProblem:
    """``F(x) = ½‖x − c‖²`` but a linear system with the indefinite ``H = diag(1, −5)``:
    the Cholesky of ``H + μI`` fails until ``μ > 5``.  (The solver protocol of
    :mod:`jaxvio.solver.problem`; ``c`` is passed as data.)"""

    H_diag: tuple = (1.0, -5.0)

    def cost(self, x, c):
        return 0.5 * jnp.sum((x - c) ** 2)

    def linearize(self, x, c):
        return DenseSystem(jnp.diag(jnp.asarray(self.H_diag)), -(x - c)), self.cost(x, c)

    def retract(self, x, dx):
        return x + dx

    @staticmethod
    def norm(x):
        return jnp.linalg.norm(x)


def test_failed_cholesky_is_a_rejected_step_and_damping_grows_until_it_succeeds():
    c = jnp.array([1.0, 2.0])
    res = jax.jit(lambda x0, c: _lm.solve(IndefiniteProblem(), x0, c, tolerances(), strategy=strategy("nielsen"),
                                          max_iterations=300))(jnp.zeros(2), c)
    t = res.trace.trimmed()
    failed = t["mu"] < 5.0 - 1e-6  # H + mu I indefinite: the solve must fail
    assert failed[0] and failed.sum() >= 3
    assert np.all(np.isneginf(t["rho"][failed])) and not t["accepted"][failed].any()
    assert t["accepted"].any() and np.all(t["mu"][t["accepted"]] > 5.0)
    assert np.all(np.isfinite(np.asarray(res.x)))
    # every accepted step is a descent step of the true cost, which ends near its minimum
    assert np.all(np.diff(np.concatenate([[float(res.initial_cost)], t["cost"]])) <= 0)
    assert float(res.cost) < 1e-6 * float(res.initial_cost), (float(res.cost), res.message)


def test_dogleg_with_indefinite_hessian_steps_to_the_trust_radius():
    # the Gauss-Newton solve fails (H indefinite) and gᵀHg < 0 at x0: the step must be the
    # steepest-descent leg clipped to the radius, not a zero step reported as converged
    c = jnp.array([0.1, 1.0])  # g = (−0.1, −1): gᵀHg = 0.01 − 5 < 0
    res = jax.jit(lambda x0, c: loop.solve(IndefiniteProblem(), x0, c, tolerances(), descent=Dogleg(),
                                         max_iterations=200))(
        jnp.zeros(2), c)
    t = res.trace.trimmed()
    assert t["accepted"][0] and t["step_norm"][0] == pytest.approx(1.0)  # radius0 = 1
    assert np.all(np.isfinite(np.asarray(res.x)))
    assert float(res.cost) < 1e-8 * float(res.initial_cost), res.message


def test_nonfinite_start_with_a_pytree_state_returns_x0():
    # a Result that says NON_FINITE has x = x0 exactly, for a pytree state too
    x0 = {"a": np.array([0.0, 1.0]), "b": np.array([2.0])}
    f = lambda x: jnp.array([jnp.sqrt(jnp.abs(x["a"][0])) + x["b"][0], x["a"][1] - 1.0])  # noqa: E731
    res = least_squares(f, x0)
    assert int(res.status) == Status.NON_FINITE
    for k in x0:
        np.testing.assert_array_equal(np.asarray(res.x[k]), x0[k])
