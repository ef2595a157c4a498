"""Accuracy of the sliding-window VIO over several noise seeds of the standard sequence.

    jaxvio bench seeds [--seeds 0 1 2 3 4] [--duration 20] [--iterations 10] [--batch]
                       [--outliers 0.3] [--chi2 Q | --chi2 off]

(``python scripts/run_vio_sim.py`` is the same entry point.)  
``jaxvio demo`` runs seed 0; this benchmark runs the same pipeline
(``jaxvio.runs.vio_run.run_simulated`` with the default ``WindowConfig``) for each seed and
prints one Markdown row per seed: ATE RMSE after 4-DoF and SE(3) alignment, RPE over
1 s, IMU-only dead reckoning, the ratio, and the median window-solve time.  The
estimate is the online one (each frame right after the solve that first included
it), initialized from the first ground-truth state.

``--batch`` runs all seeds in one compiled call instead: the estimator as one step
function, ``lax.scan`` over the frames and ``lax.map`` over the seeds
(``jaxvio.vio.estimator.scan.run_batch``); it makes the same decisions as the frame-by-frame
estimator.  ``--outliers F`` replaces a fraction ``F`` of the observations by gross
outliers (``sim.simulate(outlier_fraction=F)``); ``--chi2 Q`` sets the
per-observation chi-square gate's threshold (``WindowConfig(outlier_chi2=Q)``; the default
5.99 is chi²(2)'s 95 % quantile) and ``--chi2 off`` leaves only VINS-Mono's whole-landmark
gate.  Its solve times are not measured one by one; the wall column is the batch's
time divided by the number of seeds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from .. import sim
from . import common
from ..runs import vio_run as runs
from ..vio.estimator import StepSpec, WindowConfig, scan


def _batched(seeds, duration, cfg, outliers):
    """One ``run_batch`` over the seeds: ``[(metrics, wall per seed)]``."""
    t0 = time.perf_counter()
    seqs = [sim.simulate(duration=duration, seed=s, outlier_fraction=outliers) for s in seeds]
    frames = list(range(len(seqs[0].t_cam)))
    spec = StepSpec.create(cfg, seqs[0].imu_noise_model())
    _, outs = scan.run_batch(spec, *runs.scan_batch_inputs(seqs, frames, spec))
    wall = (time.perf_counter() - t0) / len(seeds)
    return [(runs.trajectory_metrics(q, frames, runs.online_estimate(q, frames, {"pose": outs["pose"][b]})), wall)
            for b, q in enumerate(seqs)]


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench seeds", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--iterations", type=int, default=WindowConfig().max_iterations)
    ap.add_argument("--batch", action="store_true", help="all seeds in one compiled call (lax.scan + lax.map)")
    ap.add_argument("--outliers", type=float, default=0.0, help="fraction of observations replaced by outliers")
    common.add_estimator_options(ap)
    a = ap.parse_args(argv)
    cfg = WindowConfig(max_iterations=a.iterations, **common.estimator_options(a))
    print(f"standard sequence, {a.duration:g} s, default noise, outlier fraction {a.outliers:g}; window "
          f"{cfg.window_size} + 1, {cfg.max_iterations} LM iterations, chi-square gate {cfg.outlier_chi2}, "
          f"FEJ {cfg.fej}, landmark handoff {cfg.landmark_handoff}\n")
    print("| seed | ATE 4-DoF [m] | ATE SE(3) [m] | RPE 1 s [m] | dead reckoning ATE 4-DoF [m] | ratio | "
          "solve median [ms] | wall [s] |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    ates = []
    batched = iter(_batched(a.seeds, a.duration, cfg, a.outliers)) if a.batch else None
    for seed in a.seeds:
        t0 = time.perf_counter()
        if batched is None:
            r = runs.run_simulated(duration=a.duration, seed=seed, config=cfg, outlier_fraction=a.outliers)
            est = r["estimator"]
            solve, wall = f"{1e3 * np.median(est.diagnostics.solve_times[est.F:]):.1f}", time.perf_counter() - t0
        else:
            (r, wall), solve = next(batched), "-"
        ate = r["ate_4dof"].rmse
        ates.append(ate)
        print(f"| {seed} | {ate:.4f} | {r['ate_se3'].rmse:.4f} | {r['rpe'].trans.rmse:.4f} | "
              f"{r['dr_ate_4dof'].rmse:.2f} | {r['dr_ate_4dof'].rmse / ate:.0f}x | {solve} | {wall:.0f} |", flush=True)
    if len(ates) > 1:
        print(f"\nATE 4-DoF over {len(ates)} seeds: mean {np.mean(ates):.4f} m, min {np.min(ates):.4f}, "
              f"max {np.max(ates):.4f}")

