"""Benchmark: bundle adjustment of real BAL problems, jaxvio against GTSAM.

    jaxvio bench bal [--problems problem-16-22106-pre.txt.bz2,...]
                     [--max-iterations 50] [--repeats 3] [--gtsam-params ceres] [--no-gtsam]

Same problem, same start, same iteration cap, same stopping tolerance for both:

* jaxvio: :func:`jaxvio.vio.bal.solve_bal` — LM (:data:`jaxvio.vio.bal.CERES_LM`: ``D = μ diag(JᵀJ)``,
  ``μ₀ = 1e-4``, Nielsen's update, function tolerance 1e-6), Schur complement on the 3×3
  point blocks, dense Cholesky of the camera system; jitted, compiled once (``compile``
  column), then the median of ``--repeats`` runs.
* GTSAM: ``gtsam.SfmData.FromBalFile`` (which converts BAL's cameras, looking down −z, to
  GTSAM's ``PinholeCamera<Cal3Bundler>`` and negates the measured ``y``), one
  ``GeneralSFMFactorCal3Bundler`` per observation with a unit isotropic noise model, no
  priors, and ``LevenbergMarquardtOptimizer`` with ``LevenbergMarquardtParams.CeresDefaults()``
  (λ₀ = 1e-4, diagonal damping, factor 2, relative tolerance 1e-6; ``--gtsam-params default``
  for GTSAM's own defaults) and ``setMaxIterations`` = the same cap; median of
  ``--repeats`` runs of ``optimize()`` (graph building not timed), in
  :func:`jaxvio.bench.gtsam_peer.bal_run`.  Without GTSAM installed the GTSAM columns
  are ``-`` and a line says so.

Both costs are ``½ Σ ‖r‖²`` in pixels²: GTSAM's ``graph.error`` with unit noise is the
Ceres cost.  The script checks that GTSAM's initial error equals jaxvio's (rel 1e-6)
before comparing, and says so in the table.  It does not on problem-49-7776: there 31
observations have the point behind the camera, which BAL's model still projects but
GTSAM's ``GeneralSFMFactor`` gives a zero error (it catches the cheirality exception);
a note then says by how much.  The "final cost GTSAM" column is therefore GTSAM's
solution converted back to BAL cameras (:func:`jaxvio.bench.gtsam_peer.to_bal`) and
evaluated with the BAL model over *all* observations, like jaxvio's; it equals ``graph.error`` when no point is behind
a camera.  Iterations: jaxvio counts every LM trial
(accepted ones in brackets); GTSAM's ``iterations()`` counts outer iterations, each of
which may try several λ.  ``ratio`` = GTSAM run time / jaxvio run time (> 1: jaxvio
faster).  Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..vio.bal import solve_bal
from jaxvio.datasets import bal as bal_data

from .common import gtsam_peer

DEFAULT_PROBLEMS = ("problem-16-22106-pre.txt.bz2", "problem-21-11315-pre.txt.bz2", "problem-49-7776-pre.txt.bz2")


def bal_cost(data, cameras, points):
    """``½ Σ ‖r‖²`` of the BAL model over all observations, and how many points lie
    behind their camera (``P_z ≥ 0``: GTSAM's factor returns a zero error for them)."""
    import jax

    from jaxvio.factors import bal as factor

    c, p = cameras[data.camera_index], points[data.point_index]
    r = np.asarray(jax.vmap(factor.residual)(c, p, data.observations))
    z = np.asarray(jax.vmap(factor.point_in_camera)(c, p))[:, 2]
    return 0.5 * float(np.sum(r * r)), int(np.sum(z >= 0)), 0.5 * float(np.sum(r[z >= 0] ** 2))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench bal", description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", default=",".join(DEFAULT_PROBLEMS),
                    help="comma-separated shipped file names or paths (default: the three problem-* files)")
    ap.add_argument("--max-iterations", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--gtsam-params", choices=("ceres", "default"), default="ceres")
    ap.add_argument("--no-gtsam", action="store_true", help="jaxvio only")
    args = ap.parse_args(argv)
    gp = None if args.no_gtsam else gtsam_peer("GTSAM columns")

    rows, notes = [], []
    with tempfile.TemporaryDirectory() as tmpdir:
        for name in args.problems.split(","):
            path = Path(name) if os.path.sep in name else bal_data.shipped(name)
            data = bal_data.load(path)
            print(f"{data.name}: jaxvio ...", file=sys.stderr, flush=True)
            sol = solve_bal(data, max_iterations=args.max_iterations, repeats=args.repeats)
            g = None
            if gp is not None:
                print(f"{data.name}: GTSAM ...", file=sys.stderr, flush=True)
                g = gp.bal_run(path, args.max_iterations, args.repeats, args.gtsam_params, tmpdir)
                rel = abs(g["initial"] - sol.initial_cost) / sol.initial_cost
                g["final_bal"], behind_end, _ = bal_cost(data, g["cameras"], g["points"])
                if rel > 1e-6:
                    _, n0, c0 = bal_cost(data, data.cameras, data.points)
                    notes.append(
                        f"{data.name}: GTSAM's initial error {g['initial']:.6e} differs from jaxvio's "
                        f"{sol.initial_cost:.6e} (rel {rel:.1e}): {n0} observation(s) have the point behind the "
                        f"camera (P_z >= 0); BAL's model (and Ceres, jaxvio) still projects them, carrying "
                        f"{c0:.6e} of the cost, while GTSAM's GeneralSFMFactor catches the CheiralityException and "
                        f"returns a zero error and Jacobian. jaxvio's initial cost minus those terms is "
                        f"{sol.initial_cost - c0:.6e}. So GTSAM minimizes a slightly different cost; its final "
                        f"graph.error is {g['final']:.6e}, and its solution evaluated with the BAL model over all "
                        f"observations costs {g['final_bal']:.6e} ({behind_end} point(s) behind at the end)")
                elif behind_end == 0 and abs(g["final_bal"] - g["final"]) > 1e-6 * max(g["final"], 1e-300):
                    notes.append(f"{data.name}: GTSAM's final graph.error {g['final']:.6e} and the BAL-model cost "
                                 f"of its converted solution {g['final_bal']:.6e} disagree: check "
                                 f"gtsam_peer.to_bal")
            rows.append((data, sol, g))

    print(f"BAL bundle adjustment, iteration cap {args.max_iterations}, median of {args.repeats} runs; "
          f"GTSAM LM params: {args.gtsam_params}; {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPU(s)\n")
    print("| problem | cameras | points | observations | initial cost | final cost jaxvio | final cost GTSAM "
          "| iterations jaxvio (accepted) | iterations GTSAM | compile jaxvio [s] | run jaxvio [s] | run GTSAM [s] "
          "| ratio GTSAM/jaxvio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for data, sol, g in rows:
        gt = ("-", "-", "-", "-") if g is None else (
            f"{g['final_bal']:.6e}", str(g["iterations"]), f"{g['run_s']:.2f}", f"{g['run_s'] / sol.run_s:.2f}")
        init = f"{sol.initial_cost:.6e}"
        if g is not None and abs(g["initial"] - sol.initial_cost) <= 1e-6 * sol.initial_cost:
            init += " (both)"
        elif g is not None:
            init += f" / {g['initial']:.6e}"
        print(f"| {data.name.split('.')[0]} | {data.n_cameras} | {data.n_points} | {data.n_observations} | {init} "
              f"| {sol.final_cost:.6e} | {gt[0]} | {sol.iterations} ({sol.accepted_steps}) | {gt[1]} "
              f"| {sol.compile_s:.2f} | {sol.run_s:.2f} | {gt[2]} | {gt[3]} |")
    for data, sol, g in rows:
        print(f"\n{data.name}: jaxvio {sol.message}; run times {', '.join(f'{t:.2f}' for t in sol.run_times_s)} s"
              + ("" if g is None else f"; GTSAM run times {', '.join(f'{t:.2f}' for t in g['run_times'])} s"))
    for n in notes:
        print(f"\nNOTE: {n}")


if __name__ == "__main__":
    main()
