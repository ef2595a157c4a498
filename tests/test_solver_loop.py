"""The solver loop is one loop with a descent plugged in: a damping strategy of a user's
own is data (a :class:`~jaxvio.solver.damping.Strategy` with an update rule), and the
loop's state is typed."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jaxvio.datasets import nist
from jaxvio.solver import least_squares
from jaxvio.solver.damping import STRATEGIES, Strategy


def _halve_or_quadruple(mu, nu, rho, accepted, alpha, dcost):
    return jnp.where(accepted, 0.5 * mu, 4.0 * mu), nu


@pytest.fixture(scope="module")
def misra1a():
    p = nist.load("Misra1a")
    return p, nist.residual(p)


def test_a_users_strategy_drives_the_damping(misra1a):
    p, f = misra1a
    mine = Strategy("halve_or_quadruple", scaled=False, threshold=0.0, default_tau=1e-3, rule=_halve_or_quadruple)
    r = least_squares(f, p.start1, strategy=mine, xtol=1e-15, ftol=1e-15, max_iterations=2000)
    t = r.trace.trimmed()
    assert r.converged
    # μ of iteration k+1 is the rule applied to iteration k (rejected steps at least double μ anyway)
    np.testing.assert_array_equal(t["mu"][1:], np.where(t["accepted"][:-1], 0.5 * t["mu"][:-1], 4.0 * t["mu"][:-1]))
    assert (~t["accepted"]).any() and t["accepted"].any()
    # NIST's certified values, to 6 significant digits
    lre = -np.log10(np.abs(np.asarray(r.x) - p.certified) / np.abs(p.certified))
    assert lre.min() >= 6.0, lre


def test_a_strategy_is_its_rule_not_its_name(misra1a):
    """The same rule under another name gives the same iterates: nothing dispatches on the name."""
    p, f = misra1a
    renamed = dataclasses.replace(STRATEGIES["marquardt"], name="renamed")
    a = least_squares(f, p.start2, strategy="marquardt")
    b = least_squares(f, p.start2, strategy=renamed)
    assert int(a.iterations) == int(b.iterations)
    np.testing.assert_array_equal(np.asarray(a.x), np.asarray(b.x))
    np.testing.assert_array_equal(np.asarray(a.trace.mu), np.asarray(b.trace.mu))


def _exp_curve_problem():
    rng = np.random.default_rng(0)
    x = np.arange(100) / 100.0
    y = np.exp(x**2 + 2 * x + 1) + rng.normal(size=100)
    return (lambda p, x, y: jnp.exp(p[0] * x**2 + p[1] * x + p[2]) - y), np.zeros(3), (x, y)


def _nist_problem(name):
    p = nist.load(name)
    return nist.residual(p), p.start1, ()


@pytest.mark.parametrize("method, problem", [("lm", "exp curve"), ("dogleg", "exp curve"), ("lm", "Roszman1"),
                                             ("gauss_newton", "DanWood"), ("newton", "Chwirut2")])
def test_the_cost_falls_at_every_accepted_step_to_the_last_bit(method, problem):
    """An accepted point keeps the cost its trial was judged by.  Its linearization's cost
    can differ in the last bits (another order of summation); kept instead, it rose by
    2.8e-14 at LM's last accepted step on the exp curve (x86_64, jaxlib 0.10.2)."""
    f, x0, args = _exp_curve_problem() if problem == "exp curve" else _nist_problem(problem)
    r = least_squares(f, x0, args=args, method=method, xtol=1e-15, ftol=1e-15, max_iterations=500)
    t = r.trace.trimmed()
    costs = np.concatenate([[float(r.initial_cost)], t["cost"]])
    steps = np.diff(costs)
    assert t["accepted"].sum() > 3 and np.all(steps[~t["accepted"]] == 0)
    if method in ("lm", "dogleg"):  # accepted on ρ > 0: a strict decrease
        assert np.all(steps[t["accepted"]] < 0), steps[t["accepted"]]
    else:  # Armijo's test accepts an equal cost where c₁ α gᵀd is below the cost's last bit
        assert np.all(steps[t["accepted"]] <= 0), steps[t["accepted"]]
    assert float(r.cost) == costs[-1]
