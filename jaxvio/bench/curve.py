"""Benchmark: the curve-fitting homework, jaxvio vs MINPACK (scipy), compile time apart.

    jaxvio bench curve [--repeats 20] [--n 100]

For every method/strategy: compile time (first call minus a warm call), median
run time per solve over ``--repeats`` warm calls with new data each time (same
shapes: no recompilation), and MINPACK's median time on the same data (``-`` with a
note when scipy is not installed).  Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from ..runs.curve_fit import TOL, VARIANTS
from jaxvio.factors import curve
from jaxvio.solver import Tolerances, least_squares, run
from jaxvio.solver.problem import make_problem

from .common import import_peer

# the solver core compiled as a user would, without least_squares' Python-side validation
run_jit = jax.jit(run, static_argnames=("problem", "method", "strategy", "max_iterations"))


def minpack_time(optimize, datasets):
    """Median wall time [s] of MINPACK's LM (``optimize.least_squares(method="lm")``, the
    analytic Jacobian, tolerances 1e-15) over ``datasets``."""
    def mp(x, y):
        return optimize.least_squares(lambda p: np.exp(p[0] * x**2 + p[1] * x + p[2]) - y, np.zeros(3),
                                      jac=lambda p: np.asarray(curve.exp_jacobian(p, x, y)), method="lm",
                                      xtol=1e-15, ftol=1e-15, gtol=1e-15)

    t_mp = []
    for x, y in datasets:
        t0 = time.perf_counter()
        mp(x, y)
        t_mp.append(time.perf_counter() - t0)
    return float(np.median(t_mp))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench curve", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--n", type=int, default=100)
    a = ap.parse_args(argv)
    datasets = [curve.make_data(a.n, model="exp", seed=s) for s in range(a.repeats + 1)]
    optimize = import_peer("scipy", "MINPACK (scipy) column", module="scipy.optimize")
    t_mp = None if optimize is None else minpack_time(optimize, datasets[1:])
    mp_note = "" if t_mp is None else f"; MINPACK median {1e3 * t_mp:.2f} ms"
    print(f"curve fit y = exp(a x^2 + b x + c), N = {a.n}, {a.repeats} data sets{mp_note}\n")
    print("| method | compile [s] | least_squares per solve [ms] | jitted core per solve [ms] | "
          "MINPACK / least_squares time | iterations (median) |")
    print("|---|---|---|---|---|---|")
    for method, strategy in VARIANTS:
        kw = dict(method=method, strategy=strategy or "nielsen", jac=curve.exp_jacobian, **TOL)
        x, y = datasets[0]
        t0 = time.perf_counter()
        least_squares(curve.exp_residual, np.zeros(3), args=(x, y), **kw).cost.block_until_ready()
        t_first = time.perf_counter() - t0
        times, its = [], []
        for x, y in datasets[1:]:
            t0 = time.perf_counter()
            r = least_squares(curve.exp_residual, np.zeros(3), args=(x, y), **kw)
            r.cost.block_until_ready()
            times.append(time.perf_counter() - t0)
            its.append(int(r.iterations))
        t = float(np.median(times))
        # the jitted core alone, without the Python-side validation of least_squares
        prob = make_problem(curve.exp_residual, np.zeros(3), jac=curve.exp_jacobian)
        tol = Tolerances(*(np.float64(v) for v in (TOL["gtol"], TOL["xtol"], TOL["ftol"], 0.0,
                                                   1e-3 if strategy in (None, "nielsen", "marquardt") else 1e-2,
                                                   1.0, 1e32)))
        core = []
        for x, y in datasets[1:]:
            t0 = time.perf_counter()
            run_jit(prob, np.zeros(3), ((x, y), None), tol, method=method, strategy=strategy or "nielsen",
                     max_iterations=TOL["max_iterations"]).cost.block_until_ready()
            core.append(time.perf_counter() - t0)
        name = method if strategy is None else f"lm/{strategy}"
        ratio = "-" if t_mp is None else f"{t_mp / t:.2f}"
        print(f"| {name} | {t_first - t:.2f} | {1e3 * t:.2f} | {1e3 * np.median(core[1:]):.3f} | {ratio} | "
              f"{int(np.median(its))} |")
    print("\nleast_squares time includes its Python-side input validation; the core column is the jitted loop alone.")


if __name__ == "__main__":
    main()
