"""Homework 1 of the lecture: curve fitting with every solver and damping strategy.

(a) ``μ`` against iteration for LM on ``y = exp(a x² + b x + c)``;
(b) the quadratic model ``y = a x² + b x + c`` — why ``N = 100`` points on ``[0, 1)``
    with ``σ = 1`` noise pins the parameters down badly, and ``N = 1000`` better;
(c) all damping strategies side by side (iterations, linear solves, final cost),
    each estimate compared with MINPACK (``scipy.optimize.least_squares(method="lm")``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..factors import curve
from ..solver import least_squares

TOL = dict(gtol=1e-12, xtol=1e-12, ftol=1e-15, max_iterations=500)
VARIANTS = [("lm", s) for s in ("nielsen", "marquardt", "gavin1", "gavin2", "gavin3")] + [
    ("dogleg", None), ("gauss_newton", None), ("newton", None)]


def minpack(x, y, model="exp", x0=np.zeros(3)):
    """MINPACK's LM through scipy, with the exact Jacobian; ``None`` if scipy is missing."""
    try:
        from scipy.optimize import least_squares as scipy_ls
    except ImportError:
        return None
    res_fn = curve.exp_residual if model == "exp" else curve.poly_residual
    jac_fn = curve.exp_jacobian if model == "exp" else curve.poly_jacobian
    r = scipy_ls(lambda p: np.asarray(res_fn(p, x, y)), x0, jac=lambda p: np.asarray(jac_fn(p, x, y)),
                 method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return r.x


def compare_strategies(x, y, model="exp", x0=np.zeros(3)):
    """One row per method/strategy: estimate, iterations, linear solves, cost, time."""
    res_fn = curve.exp_residual if model == "exp" else curve.poly_residual
    jac_fn = curve.exp_jacobian if model == "exp" else curve.poly_jacobian
    ref = minpack(x, y, model, x0)
    rows = []
    for method, strategy in VARIANTS:
        kw = dict(method=method, strategy=strategy or "nielsen", jac=jac_fn, args=(x, y), **TOL)
        t0 = time.perf_counter()
        r = least_squares(res_fn, x0, **kw)
        r.cost.block_until_ready()
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        r = least_squares(res_fn, x0, **kw)
        r.cost.block_until_ready()
        t_run = time.perf_counter() - t0
        est = np.asarray(r.x)
        rows.append(dict(
            name=method if strategy is None else f"lm/{strategy}", x=est, iterations=int(r.iterations),
            accepted=int(r.accepted_steps), linear_solves=int(r.linear_solves), cost=float(r.cost),
            message=r.message, trace=r.trace.trimmed(), compile_s=t_first - t_run, run_s=t_run,
            rel_vs_minpack=None if ref is None else float(np.max(np.abs(est - ref) / np.abs(ref))),
        ))
    return rows, ref


def conditioning(n: int, sigma: float = 1.0):
    """``cond(JᵀJ)`` and the parameter standard deviations ``σ·sqrt(diag (JᵀJ)⁻¹)`` of
    the quadratic model on ``x_i = i/n`` (independent of the parameters: it is linear)."""
    x = np.arange(n) / n
    J = np.stack([x**2, x, np.ones_like(x)], axis=1)
    H = J.T @ J
    return float(np.linalg.cond(H)), sigma * np.sqrt(np.diag(np.linalg.inv(H)))


def table(rows) -> str:
    lines = ["| method | a | b | c | iterations | accepted | linear solves | final cost | max rel. diff vs MINPACK |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rel = "n/a" if r["rel_vs_minpack"] is None else f"{r['rel_vs_minpack']:.1e}"
        lines.append(f"| {r['name']} | {r['x'][0]:.6f} | {r['x'][1]:.6f} | {r['x'][2]:.6f} | {r['iterations']} | "
                     f"{r['accepted']} | {r['linear_solves']} | {r['cost']:.6f} | {rel} |")
    return "\n".join(lines)


def run(out_dir="jaxvio_out", *, seed: int = 0, echo=print) -> dict:
    """The whole homework; prints the tables and writes the μ plot into ``out_dir``."""
    from ..evaluation import plotting

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    echo("== Homework 1(a,c): y = exp(a x^2 + b x + c), N = 100, truth (1, 2, 1), start (0, 0, 0)")
    x, y = curve.make_data(100, model="exp", seed=seed)
    rows, ref = compare_strategies(x, y, "exp")
    echo(table(rows))
    if ref is not None:
        echo(f"MINPACK (scipy lm, exact Jacobian): a={ref[0]:.6f} b={ref[1]:.6f} c={ref[2]:.6f}")
    lm = rows[0]
    echo(f"lm/nielsen: {lm['message']}; compile {lm['compile_s']:.2f} s, run {1e3 * lm['run_s']:.2f} ms per solve")
    series = {r["name"]: (np.arange(1, len(r["trace"]["mu"]) + 1), r["trace"]["mu"]) for r in rows
              if r["name"].startswith("lm/")}
    plot = plotting.line_plot(out / "mu_vs_iteration.png", series, title="LM damping factor per iteration",
                              xlabel="iteration", ylabel="mu (lambda for gavin1)", logy=True)
    np.savetxt(out / "mu_vs_iteration_nielsen.csv", np.column_stack([np.arange(1, len(lm["trace"]["mu"]) + 1),
                                                                     lm["trace"]["mu"]]),
               delimiter=",", header="iteration,mu", comments="")
    echo(f"mu plot written to {plot}")

    echo("\n== Homework 1(b): y = a x^2 + b x + c (noise sigma = 1)")
    poly = {}
    for n in (100, 1000):
        xp, yp = curve.make_data(n, model="poly", seed=seed)
        r = least_squares(curve.poly_residual, np.zeros(3), args=(xp, yp), jac=curve.poly_jacobian, **TOL)
        cond, sd = conditioning(n)
        poly[n] = dict(x=np.asarray(r.x), cond=cond, sd=sd, iterations=int(r.iterations))
        echo(f"N = {n:4d}: a={r.x[0]:.4f} b={r.x[1]:.4f} c={r.x[2]:.4f}   cond(J^T J) = {cond:.3g}   "
             f"std. dev. of (a, b, c) = ({sd[0]:.3f}, {sd[1]:.3f}, {sd[2]:.3f})")
    echo("On [0, 1) the columns x^2, x and 1 of J are nearly collinear (cond(J^T J) ~ 5e2 whatever N), so the "
         "noise sigma = 1 along the weakest eigenvector of J^T J is barely averaged out: a and b come out with "
         "standard deviations above 1 at N = 100. J^T J grows like N, so N = 1000 shrinks them by sqrt(10).")
    return dict(rows=rows, minpack=ref, plot=str(plot), poly=poly)
