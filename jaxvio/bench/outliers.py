"""Gross visual outliers: what the robust kernels and the reprojection gate each do.

    jaxvio bench outliers [--duration 20] [--fractions 0 0.1 0.2 0.3] [--seed 0]
                          [--kernels cauchy huber l2] [--gates chi2 on off]

(``python scripts/outlier_study.py`` is the same entry point.)

The standard simulated sequence (``jaxvio.sim.simulate``, default noise) with a
fraction of its visual observations replaced by points drawn uniformly over the
image (``outlier_fraction``; the same seed, so the clean observations and the IMU are
identical across fractions).  The estimator (``jaxvio.runs.vio_run.run_frames``, default
``WindowConfig`` otherwise) runs with each kernel on the visual factors — Cauchy
(c = 1, the default), Huber (c = 1), plain L2; c in whitened units, 1 = 1.5 px — and
one of three gates: ``chi2``, the default (``outlier_chi2 = 5.99``, the 95 % quantile of
chi²(2): after each solve single observations above it leave their track, a landmark
whose median reprojection error exceeds ``max_reprojection`` = 3 px is dropped, and
triangulation drops its worst view while one fails the 3 px gate); ``on``, VINS-Mono's
whole-landmark gate (``outlier_chi2 = None``: the 3 px gate screens triangulation and
drops landmarks whose *mean* error exceeds it); ``off`` (``max_reprojection = inf``, no
chi-square test: the kernel alone).  Each run prints one
Markdown row as it finishes; at the end a table of the online ATE RMSE (4-DoF
alignment) per kernel and gate, with the ratio to that configuration's clean run.
Each run takes ~1 minute (2-core CPU); the full grid (3 kernels × 3 gates × 4 fractions) is 36 runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from .. import sim
from ..runs import vio_run as runs
from ..solver import robust
from ..vio.estimator import WindowConfig

KERNELS = {"cauchy": robust.Cauchy(1.0), "huber": robust.Huber(1.0), "l2": robust.L2()}
CHI2 = WindowConfig().outlier_chi2  # the default gate's threshold (5.99, chi²(2)'s 95 % quantile)
GATES = {"chi2": dict(outlier_chi2=CHI2), "on": dict(outlier_chi2=None),
         "off": dict(max_reprojection=np.inf, outlier_chi2=None)}


def run_one(seq, kernel: str, gate: str, base: WindowConfig = WindowConfig(), gates=GATES) -> dict:
    """One estimator run over every camera frame of ``seq``; returns the row's numbers."""
    cfg = dataclasses.replace(base, kernel=KERNELS[kernel], **gates[gate])
    t0 = time.perf_counter()
    r = runs.run_frames(seq, list(range(len(seq.t_cam))), cfg)
    est = r["estimator"]
    summary = est.solve_summary()
    return dict(ate=r["ate_4dof"].rmse, ate_max=r["ate_4dof"].max, removed=est.diagnostics.landmarks_removed,
                rejected=est.diagnostics.observations_rejected,
                failed=summary["failed"], finite=bool(np.all(np.isfinite(r["estimate"]))),
                wall=time.perf_counter() - t0)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench outliers", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--fractions", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chi2", type=float, default=CHI2, help=f"threshold of the chi2 gate (default {CHI2:g}, WindowConfig's)")
    ap.add_argument("--kernels", nargs="+", default=list(KERNELS), choices=list(KERNELS))
    ap.add_argument("--gates", nargs="+", default=["chi2", "on", "off"], choices=list(GATES))
    a = ap.parse_args(argv)
    gates = {**GATES, "chi2": dict(outlier_chi2=a.chi2)}
    print(f"standard sequence, {a.duration:g} s, seed {a.seed}; outliers uniform over the image\n")
    print("| outliers | kernel | gate | ATE 4-DoF RMSE [m] | ATE max [m] | landmarks removed | observations "
          "rejected | failed solves | wall [s] |")
    print("|---:|---|---|---:|---:|---:|---:|---:|---:|")
    res = {}
    for f in a.fractions:
        seq = sim.simulate(duration=a.duration, seed=a.seed, outlier_fraction=f)
        for k in a.kernels:
            for g in a.gates:
                r = run_one(seq, k, g, gates=gates)
                res[(f, k, g)] = r
                ate = f"{r['ate']:.4f}" if r["finite"] else "non-finite"
                print(f"| {100 * f:.0f} % | {k} | {g} | {ate} | {r['ate_max']:.4f} | {r['removed']} | "
                      f"{r['rejected']} | {r['failed']} | {r['wall']:.0f} |", flush=True)
    print("\nATE 4-DoF RMSE [m] (ratio to the same configuration without outliers)\n")
    print("| kernel | gate | " + " | ".join(f"{100 * f:.0f} %" for f in a.fractions) + " |")
    print("|---|---|" + "---:|" * len(a.fractions))
    for k in a.kernels:
        for g in a.gates:
            clean = res.get((0.0, k, g), {}).get("ate")
            cells = []
            for f in a.fractions:
                ate = res[(f, k, g)]["ate"]
                cells.append(f"{ate:.3f}" + (f" ({ate / clean:.1f}x)" if clean and f > 0 else ""))
            print(f"| {k} | {g} | " + " | ".join(cells) + " |")

