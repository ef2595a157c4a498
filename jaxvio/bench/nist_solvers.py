"""The runs of ``jaxvio bench nist``: jaxvio's solvers and MINPACK (scipy, imported only
when a MINPACK column runs) on one NIST StRD problem from both starts, and the options
they share.  The tables are :mod:`jaxvio.bench.nist`."""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import jax
import numpy as np

from jaxvio.datasets import nist
from jaxvio.solver import least_squares

PASS_DIGITS = 6.0

# Options given to jaxvio's solver, the same for every problem and method.  The
# tolerances are as tight as MINPACK's below: the runs stop when the step or the
# relative decrease reaches rounding level (or no step decreases the cost any more),
# so the LRE measures where the method ends up, not where a loose tolerance cut it
# off.  1000 iterations leaves room for the slow starts (MGH09, MGH10, Bennett5
# start 1 need several hundred).  tau is each strategy's default.
SOLVER_OPTIONS = dict(max_iterations=10000, gtol=0.0, xtol=1e-15, ftol=1e-15)

# MINPACK: the same tolerances; max_nfev well above what any run needs (Bennett5
# start 1 takes ~800 evaluations); x_scale="jac" is MINPACK's own column scaling
# (diag from the Jacobian's column norms, scipy's default for "lm" since 1.16 — set
# explicitly so older scipy behaves the same).
MINPACK_OPTIONS = dict(xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=20000, x_scale="jac")

# column key -> (header, kind, keyword arguments); kinds ending in "_defaults" get
# none of the options above: the solver as a user calls it.
COLUMNS = {
    "nielsen": ("LM nielsen", "jaxvio", dict(method="lm", strategy="nielsen")),
    "nielsen_chol": ("LM nielsen, Cholesky", "jaxvio", dict(method="lm", strategy="nielsen", linear_solver="cholesky")),
    "marquardt": ("LM marquardt", "jaxvio", dict(method="lm", strategy="marquardt")),
    "gavin1": ("LM gavin1", "jaxvio", dict(method="lm", strategy="gavin1")),
    "gavin2": ("LM gavin2", "jaxvio", dict(method="lm", strategy="gavin2")),
    "gavin3": ("LM gavin3", "jaxvio", dict(method="lm", strategy="gavin3")),
    "dogleg": ("dogleg", "jaxvio", dict(method="dogleg")),
    "gn": ("Gauss-Newton", "jaxvio", dict(method="gn")),
    "minpack": ("MINPACK (exact J)", "minpack", dict(jac=True)),
    "minpack_fd": ("MINPACK (2-point FD)", "minpack", dict(jac=False)),
    "defaults": ("jaxvio defaults", "jaxvio_defaults", {}),
    "minpack_defaults": ("MINPACK defaults", "minpack_defaults", dict(jac=True)),
}
DEFAULT_COLUMNS = ("defaults", "minpack_defaults")

#: the column kinds that run MINPACK (need scipy)
MINPACK_KINDS = ("minpack", "minpack_defaults")


def floor1(v: float) -> float:
    """Round down to one decimal (so a run shown as 6.0 really has LRE >= 6)."""
    return math.floor(v * 10.0) / 10.0 if math.isfinite(v) else v


@dataclasses.dataclass
class Run:
    """One solve from one start: its LRE, counts, stop reason and wall time (or its error)."""

    lre: float = math.nan
    iterations: int = -1  # jaxvio: iterations; MINPACK: residual evaluations (nfev)
    linear_solves: int = -1  # jaxvio: linear solves; MINPACK: Jacobian evaluations (njev)
    status: str = ""
    seconds: float = math.nan  # wall time of this call (no compilation)
    error: str = ""


@dataclasses.dataclass
class Cell:
    """One solver on one problem: the runs from starts 1 and 2, and the compile time."""

    runs: tuple  # (start 1, start 2)
    compile_s: float = math.nan


def _block(tree):
    return jax.tree_util.tree_map(lambda a: a.block_until_ready() if hasattr(a, "block_until_ready") else a, tree)


def run_jaxvio(problem, kwargs, options) -> Cell:
    """jaxvio's ``least_squares`` with ``kwargs`` and ``options`` from both NIST starts: the
    start-1 call twice (the first compiles), then start 2."""
    f, jac, args = nist.residual_with_args(problem)

    def call(b0):
        t = time.perf_counter()
        res = _block(least_squares(f, np.array(b0), args=args, jac=jac, **kwargs, **options))
        return res, time.perf_counter() - t

    def summarize(res, seconds):
        x = np.asarray(res.x)
        return Run(
            lre=nist.lre(x, problem.certified),
            iterations=int(res.iterations),
            linear_solves=int(res.linear_solves),
            status=res.message,
            seconds=seconds,
        )

    runs = []
    try:
        _, first = call(problem.start1)
        res1, second = call(problem.start1)
        runs.append(summarize(res1, second))
    except Exception as e:  # noqa: BLE001 - report, keep benchmarking
        runs.append(Run(error=f"{type(e).__name__}: {e}"))
        first = second = math.nan
    try:
        res2, t2 = call(problem.start2)
        runs.append(summarize(res2, t2))
    except Exception as e:  # noqa: BLE001
        runs.append(Run(error=f"{type(e).__name__}: {e}"))
    return Cell(tuple(runs), compile_s=first - second)


def run_minpack(problem, use_jac: bool, options) -> Cell:
    """MINPACK's LM (``scipy.optimize.least_squares(method="lm")``) with the exact Jacobian
    (``use_jac``) or scipy's forward differences, from both starts as :func:`run_jaxvio`."""
    import scipy.optimize

    f, jac, args = nist.residual_with_args(problem)
    f_jit, jac_jit = jax.jit(f), jax.jit(jac)

    # Count the calls ourselves: scipy's nfev leaves out the evaluations made for
    # finite differences.
    calls = {"f": 0, "J": 0}

    def fun(b):
        calls["f"] += 1
        return np.asarray(f_jit(b, *args))

    def jacobian(b):
        calls["J"] += 1
        return np.asarray(jac_jit(b, *args))

    def call(b0):
        calls.update(f=0, J=0)
        t = time.perf_counter()
        r = scipy.optimize.least_squares(
            fun, np.array(b0), jac=jacobian if use_jac else "2-point", method="lm", **options
        )
        seconds = time.perf_counter() - t
        r.counted = dict(calls)
        return r, seconds

    def summarize(r, seconds):
        return Run(
            lre=nist.lre(r.x, problem.certified),
            iterations=r.counted["f"],
            linear_solves=r.counted["J"] if use_jac else -1,  # -1: no Jacobian evaluations
            status=f"{r.status}: {r.message}",
            seconds=seconds,
        )

    # The first call compiles the residual (and Jacobian); clear nothing between calls.
    _, first = call(problem.start1)
    r1, second = call(problem.start1)
    r2, t2 = call(problem.start2)
    return Cell((summarize(r1, second), summarize(r2, t2)), compile_s=first - second)


def benchmark(names, columns, options, *, log=sys.stderr):
    """``{(problem, column): Cell}`` of every problem in ``names`` and column in ``columns``
    (keys of :data:`COLUMNS`), with a progress line per cell on ``log``."""
    results = {}  # (name, col) -> Cell
    for name in names:
        p = nist.load(name)
        for col in columns:
            _, kind, kw = COLUMNS[col]
            if kind == "jaxvio":
                cell = run_jaxvio(p, kw, options)
            elif kind == "jaxvio_defaults":
                cell = run_jaxvio(p, kw, {})
            elif kind == "minpack":
                cell = run_minpack(p, kw["jac"], MINPACK_OPTIONS)
            else:
                cell = run_minpack(p, kw["jac"], {})
            results[name, col] = cell
            lres = " ".join(f"{floor1(r.lre):5.1f}" if not r.error else "  err" for r in cell.runs)
            print(f"  {name:9s} {col:11s} LRE {lres}  compile {cell.compile_s:6.2f}s", file=log, flush=True)
    return results
