"""Benchmark jaxvio's least-squares solvers on the 27 NIST StRD problems.

For every problem and both NIST starting points, runs

* ``jaxvio.solver.least_squares(method="lm")`` with each damping strategy
  (nielsen, marquardt, gavin1, gavin2, gavin3), the step solved by QR (default),
  and nielsen once more with Cholesky of the normal equations,
* ``method="dogleg"`` and ``method="gn"`` (Gauss-Newton with line search),
* MINPACK's LM (``scipy.optimize.least_squares(method="lm")``) with the exact
  JAX Jacobian, and with forward differences (scipy's ``jac="2-point"``),

all with tight tolerances (they stop at rounding level), and then both sides
as a user calls them, at their default settings: ``least_squares(f, b0, jac=...)``
and ``scipy.optimize.least_squares(f, b0, jac=..., method="lm")``.  The exact
``jax.jacfwd`` Jacobian is passed wherever a Jacobian is passed.  Prints Markdown
tables: the LRE (correct significant digits of the worst parameter,
``jaxvio.datasets.nist.lre``) of every run beside the problem's float64 noise
floor (``jaxvio.datasets.nist.noise_floor_lre``), the iteration / linear-solve
counts, and per column the number of runs with LRE >= 6 and the compile and run
times.  ``scripts/nist_portability.py`` (in a source checkout) repeats the tight
LM runs under other instruction sets.  Without scipy the MINPACK columns are left out
(a line says so).  The runs are :mod:`jaxvio.bench.nist_solvers`.

Timing: each solver is called twice from start 1; the first call includes
tracing and XLA compilation (of the jitted solver loop, or of the residual and
Jacobian for MINPACK), the second does not.  "compile" is the difference
first - second, summed over problems; "run" is the sum of the second start-1
call and the start-2 call.  Problems that share a model form and data shape
(Gauss1-3, Lanczos1-3) reuse one compiled program, so their compile time is ~0.

Usage::

    jaxvio bench nist                       # print the tables
    jaxvio bench nist --markdown-out docs/nist_benchmark.md
    jaxvio bench nist --problems Misra1a,BoxBOD --columns nielsen,minpack
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import pathlib
import platform
import sys
import time

import jax
import numpy as np

import jaxvio
from jaxvio.datasets import nist

from .common import cpu_name, import_peer
from .nist_solvers import (COLUMNS, DEFAULT_COLUMNS, MINPACK_KINDS, MINPACK_OPTIONS, PASS_DIGITS, SOLVER_OPTIONS,
                           Run, benchmark, floor1)


def _fmt_lre(r: Run) -> str:
    if r.error:
        return "error"
    s = f"{floor1(r.lre):.1f}"
    return s if r.lre >= PASS_DIGITS else f"**{s}**"


def _version(package: str) -> str:
    """The installed version of ``package`` (from its metadata: nothing is imported)."""
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def markdown(names, columns, results, options) -> str:
    """The Markdown report of :func:`jaxvio.bench.nist_solvers.benchmark`'s ``results``."""
    heads = [COLUMNS[c][0] for c in columns]
    out = []
    out.append("# NIST StRD nonlinear regression: jaxvio solvers vs MINPACK\n")
    out.append(
        f"LRE = correct significant digits of the worst parameter against NIST's certified "
        f"values (clipped to [0, {nist.LRE_MAX_DIGITS:g}]; NIST prints 11 digits), rounded "
        f"down to one decimal. "
        f"**Bold**: LRE < {PASS_DIGITS:g}. Exact `jax.jacfwd` Jacobian for every jaxvio "
        f"column and for \"MINPACK (exact J)\"; \"MINPACK (2-point FD)\" gives MINPACK forward "
        f"differences (scipy's `jac='2-point'`).\n"
    )
    minpack_args = ", ".join(f"{k}={v!r}" for k, v in MINPACK_OPTIONS.items())
    out.append(
        f"Tight settings. jaxvio options (all problems, all methods): `{options}`, tau = strategy default. "
        f"MINPACK: `scipy.optimize.least_squares(method='lm', {minpack_args})`.\n"
    )
    out.append(
        "Default settings. \"jaxvio defaults\": `least_squares(f, b0, args=(x, y), jac=jac)`; "
        "\"MINPACK defaults\": `scipy.optimize.least_squares(f, b0, jac=jac, method='lm')` "
        "(ftol = xtol = gtol = 1e-8, max_nfev = 100·n, x_scale='jac').\n"
    )
    flags = ", ".join(f"{k}={os.environ[k]}" for k in ("XLA_FLAGS", "OPENBLAS_CORETYPE") if os.environ.get(k))
    out.append(
        f"Environment: Python {platform.python_version()}, jax {jax.__version__} "
        f"({jax.default_backend()}), scipy {_version('scipy')}, numpy {np.__version__}, "
        f"jaxvio {jaxvio.__version__}, {platform.machine()} ({cpu_name()}){', ' + flags if flags else ''}.\n"
    )
    out.append(
        "Past the noise floor (column \"floor\", `nist.noise_floor_lre`: the digits float64 "
        "cost comparisons can resolve) the last digits are rounding noise: they move by up to "
        "~4 digits between CPUs (`scripts/nist_portability.py`), so compare columns by their "
        "pass counts, not digit by digit.\n"
    )

    # defaults against defaults
    dcols = [c for c in DEFAULT_COLUMNS if c in columns]
    if dcols:
        out.append("## Defaults against defaults\n")
        out.append("| | " + " | ".join(COLUMNS[c][0] for c in dcols) + " |")
        out.append("|---|" + "---:|" * len(dcols))
        for label, fn in (
            (f"runs with LRE >= {PASS_DIGITS:g} (of {2 * len(names)})",
             lambda c: str(sum((not r.error) and r.lre >= PASS_DIGITS for n in names for r in results[n, c].runs))),
            ("median LRE", lambda c: f"{np.nanmedian([r.lre for n in names for r in results[n, c].runs]):.1f}"),
            ("iterations (MINPACK: residual evals), total",
             lambda c: str(sum(max(r.iterations, 0) for n in names for r in results[n, c].runs))),
        ):
            out.append(f"| {label} | " + " | ".join(fn(c) for c in dcols) + " |")
        out.append("")

    # summary
    out.append("## Summary\n")
    out.append("| | " + " | ".join(heads) + " |")
    out.append("|---|" + "---:|" * len(columns))
    n_runs = 2 * len(names)

    def row(label, fn):
        out.append(f"| {label} | " + " | ".join(fn(c) for c in columns) + " |")

    def runs_of(c):
        return [r for n in names for r in results[n, c].runs]

    row(f"runs with LRE >= {PASS_DIGITS:g} (of {n_runs})",
        lambda c: str(sum((not r.error) and r.lre >= PASS_DIGITS for r in runs_of(c))))
    row("median LRE", lambda c: f"{np.nanmedian([r.lre for r in runs_of(c)]):.1f}")
    row("iterations (MINPACK: residual evals), total",
        lambda c: str(sum(max(r.iterations, 0) for r in runs_of(c))))
    row("linear solves (MINPACK: Jacobian evals), total",
        lambda c: "-" if all(r.linear_solves < 0 for r in runs_of(c))
        else str(sum(max(r.linear_solves, 0) for r in runs_of(c))))
    row("compile time, total [s]",
        lambda c: f"{np.nansum([results[n, c].compile_s for n in names]):.1f}")
    row("run time, total [ms]",
        lambda c: f"{1e3 * np.nansum([r.seconds for r in runs_of(c)]):.0f}")
    out.append("")
    out.append(
        "Compile time = first call minus second call from start 1, summed over problems; "
        "run time = second start-1 call plus the start-2 call, summed.\n"
    )

    # LRE table
    out.append("## LRE per run\n")
    out.append("| problem | difficulty | start | floor | " + " | ".join(heads) + " |")
    out.append("|---|---|---:|---:|" + "---:|" * len(columns))
    for n in names:
        p = nist.load(n)
        floor = f"{nist.noise_floor_lre(n):.1f}"
        for s in (0, 1):
            cells = [_fmt_lre(results[n, c].runs[s]) for c in columns]
            out.append(f"| {n} | {p.difficulty} | {s + 1} | {floor} | " + " | ".join(cells) + " |")
    out.append("")

    # iterations table
    out.append("## Iterations / linear solves per run\n")
    out.append(
        "jaxvio: `iterations/linear solves`; MINPACK: `residual evaluations/Jacobian "
        "evaluations` (with finite differences the residual evaluations include those made "
        "for the difference quotients).\n"
    )
    out.append("| problem | start | " + " | ".join(heads) + " |")
    out.append("|---|---:|" + "---:|" * len(columns))
    for n in names:
        for s in (0, 1):
            cells = []
            for c in columns:
                r = results[n, c].runs[s]
                ls = "-" if r.linear_solves < 0 else str(r.linear_solves)
                cells.append("error" if r.error else f"{r.iterations}/{ls}")
            out.append(f"| {n} | {s + 1} | " + " | ".join(cells) + " |")
    out.append("")

    # failures and errors
    bad = [
        (n, s + 1, c, results[n, c].runs[s])
        for n in names
        for c in columns
        for s in (0, 1)
        if results[n, c].runs[s].error or results[n, c].runs[s].lre < PASS_DIGITS
    ]
    if bad:
        out.append(f"## Runs below LRE {PASS_DIGITS:g}\n")
        out.append("| problem | start | column | LRE | stop reason |")
        out.append("|---|---:|---|---:|---|")
        for n, s, c, r in bad:
            reason = r.error or r.status
            out.append(f"| {n} | {s} | {COLUMNS[c][0]} | {floor1(r.lre):.1f} | {reason} |")
        out.append("")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench nist", description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", help="comma-separated subset of problem names (default: all 27)")
    ap.add_argument("--columns", default=",".join(COLUMNS),
                    help=f"comma-separated subset of {','.join(COLUMNS)} (default: all)")
    ap.add_argument("--markdown-out", metavar="PATH", help="also write the Markdown tables to PATH")
    ap.add_argument("--max-iterations", type=int, default=SOLVER_OPTIONS["max_iterations"])
    ap.add_argument("--quiet", action="store_true", help="no per-problem progress on stderr")
    a = ap.parse_args(argv)

    names = [nist.load(n).name for n in a.problems.split(",")] if a.problems else list(nist.names())
    columns = [c.strip() for c in a.columns.split(",") if c.strip()]
    for c in columns:
        if c not in COLUMNS:
            ap.error(f"unknown column {c!r}; choose from {', '.join(COLUMNS)}")
    if any(COLUMNS[c][1] in MINPACK_KINDS for c in columns) and \
            import_peer("scipy", "MINPACK columns", module="scipy.optimize") is None:
        columns = [c for c in columns if COLUMNS[c][1] not in MINPACK_KINDS]
        if not columns:
            ap.error("every column asked for is MINPACK's, and scipy is not installed")
    options = dict(SOLVER_OPTIONS, max_iterations=a.max_iterations)

    log = open("/dev/null", "w") if a.quiet else sys.stderr
    t0 = time.perf_counter()
    results = benchmark(names, columns, options, log=log)
    text = markdown(names, columns, results, options)
    text += f"\nTotal benchmark wall time: {time.perf_counter() - t0:.0f} s.\n"
    print(text)
    if a.markdown_out:
        pathlib.Path(a.markdown_out).write_text(text)


if __name__ == "__main__":
    main()
