"""Powell's dogleg trust-region method (Madsen, Nielsen & Tingleff, Algorithm 3.21).

With ``g = −b`` the gradient, the steepest-descent step is ``h_sd = α b`` with
``α = ‖g‖² / (gᵀ H g)`` (the minimizer of the model along ``−g``) and the
Gauss-Newton step solves ``H h_gn = b``.  Inside the trust radius ``Δ``:

* ``‖h_gn‖ ≤ Δ``:      ``h = h_gn``
* ``‖α g‖ ≥ Δ``:       ``h = (Δ/‖g‖) b``  (also when ``gᵀHg ≤ 0``: no curvature along ``−g``)
* otherwise:          ``h = h_sd + β (h_gn − h_sd)`` with ``‖h‖ = Δ``
  (``h = h_sd`` when the Gauss-Newton solve failed: ``H`` not positive definite).

Gain ratio with the model decrease ``L(0) − L(h) = bᵀh − ½ hᵀ H h``; radius update
``ρ > ¾ → Δ = max(Δ, 3‖h‖)``, ``ρ < ¼ → Δ = Δ/2``.  ``h_gn`` and ``h_sd`` depend only
on the linearization, so a rejected step costs no new solve.

Safety: a non-finite linearization at ``x0`` stops at once (``NON_FINITE``); a NaN/Inf
trial is rejected (``ρ = −∞``, ``Δ`` halves); when ``Δ`` (or ``‖h‖``) has shrunk below
``ε₂(‖x‖ + ε₂)`` on a *non-finite* trial, the loop stops with ``DAMPING_LIMIT`` (``1/Δ``
ran away) rather than reporting a converged step, and the predicted-decrease test
ignores non-finite trials likewise.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .common import Tolerances, after_step_status, all_finite, initial_status, system_finite, to_result, tree_select
from .result import Result, Status, Trace


def _steps(sys):
    """The two legs at a linearization: ``(h_sd, h_gn, curved, gn_ok)``.

    ``curved``: ``gᵀHg > 0``; without positive curvature along ``−g`` the model falls
    without bound there, so the Cauchy step is the whole trust radius.  ``gn_ok``: the
    Gauss-Newton solve succeeded (``H`` numerically positive definite); if not, the
    steepest-descent leg is used alone.
    """
    b = sys.b
    gHg = jnp.dot(b, sys.matvec(b))
    curved = gHg > 0
    alpha = jnp.where(curved, jnp.dot(b, b) / jnp.where(curved, gHg, 1.0), 0.0)
    h_gn, ok = sys.solve(jnp.zeros_like(b))
    return alpha * b, h_gn, curved, ok


def _dogleg(legs, b, radius):
    h_sd, h_gn, curved, gn_ok = legs
    n_gn, n_sd, n_b = jnp.linalg.norm(h_gn), jnp.linalg.norm(h_sd), jnp.linalg.norm(b)
    sd_clip = radius / jnp.maximum(n_b, 1e-300) * b
    d = h_gn - h_sd
    dd, ad = jnp.dot(d, d), jnp.dot(h_sd, d)
    c = jnp.dot(h_sd, h_sd) - radius**2
    beta = (-ad + jnp.sqrt(jnp.maximum(ad * ad - dd * c, 0.0))) / jnp.maximum(dd, 1e-300)
    blend = h_sd + beta * d
    to_edge = ~curved | (n_sd >= radius)
    return jnp.where(gn_ok & (n_gn <= radius), h_gn, jnp.where(to_edge, sd_clip, jnp.where(gn_ok, blend, h_sd)))


def solve(problem, x0, data, tol: Tolerances, *, max_iterations: int) -> Result:
    system, cost = problem.linearize(x0, data)
    legs = _steps(system)
    g_inf = jnp.max(jnp.abs(system.b))
    state = dict(x=x0, cost=cost, system=system, legs=legs, radius=jnp.asarray(tol.radius0, jnp.float64),
                 k=jnp.int32(0), status=initial_status(g_inf, cost, tol, system_finite(system)), solves=jnp.int32(1),
                 accepted=jnp.int32(0), g_inf=g_inf, trace=Trace.empty(max_iterations))

    def body(s):
        x, F, sys, radius = s["x"], s["cost"], s["system"], s["radius"]
        h = _dogleg(s["legs"], sys.b, radius)
        step = jnp.linalg.norm(h)
        small = step <= tol.xtol * (problem.norm(x) + tol.xtol)
        x_new = problem.retract(x, h)
        F_new = problem.cost(x_new, data)
        pred = jnp.dot(sys.b, h) - 0.5 * jnp.dot(h, sys.matvec(h))
        rho = jnp.where(jnp.isfinite(F_new) & (pred > 0), (F - F_new) / pred, -jnp.inf)
        want = (rho > 0) & ~small

        def relin():
            ns, Fl = problem.linearize(x_new, data)
            return ns, Fl, _steps(ns)

        new_sys, F_lin, new_legs = jax.lax.cond(want, relin, lambda: (sys, F, s["legs"]))
        accept = want & system_finite(new_sys) & all_finite(new_legs) & jnp.isfinite(F_lin)
        rho = jnp.where(want & ~accept, -jnp.inf, rho)
        radius = jnp.where(rho > 0.75, jnp.maximum(radius, 3.0 * step), jnp.where(rho < 0.25, 0.5 * radius, radius))
        x = tree_select(accept, x_new, x)
        sys = tree_select(accept, new_sys, sys)
        F_next = jnp.where(accept, F_lin, F)
        g_inf = jnp.max(jnp.abs(sys.b))
        tiny_radius = radius <= tol.xtol * (problem.norm(x) + tol.xtol)
        finite = jnp.isfinite(F_new)
        stuck = small | tiny_radius
        status = after_step_status(k=s["k"], max_iterations=max_iterations, accepted=accept,
                                   small_step=stuck & finite, grad_inf=g_inf, cost=F_next, old_cost=F, tol=tol,
                                   diverged=stuck & ~finite, predicted=jnp.where(finite, pred, -1.0))
        solves = s["solves"] + accept.astype(jnp.int32)
        trace = s["trace"].record(s["k"], cost=F_next, mu=s["radius"], rho=rho, accepted=accept, grad_inf=g_inf,
                                  step_norm=step, linear_solves=solves)
        return dict(x=x, cost=F_next, system=sys, legs=tree_select(accept, new_legs, s["legs"]), radius=radius,
                    k=s["k"] + 1, status=status, solves=solves, accepted=s["accepted"] + accept.astype(jnp.int32),
                    g_inf=g_inf, trace=trace)

    s = jax.lax.while_loop(lambda s: s["status"] == Status.RUNNING, body, state)
    return to_result(s, cost)
