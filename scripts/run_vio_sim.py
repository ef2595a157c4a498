"""Accuracy of the sliding-window VIO over several noise seeds of the standard sequence.

    python scripts/run_vio_sim.py [--seeds 0 1 2 3 4] [--duration 20] [--iterations 10]

``jaxvio demo`` runs seed 0; this script runs the same pipeline
(``jaxvio.demo.run_simulated`` with the default ``WindowConfig``) for each seed and
prints one Markdown row per seed: ATE RMSE after 4-DoF and SE(3) alignment, RPE over
1 s, IMU-only dead reckoning, the ratio, and the median window-solve time.  The
estimate is the online one (each frame right after the solve that first included
it), initialized from the first ground-truth state.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see notebooks/04: BLAS threads fight XLA's on small CPUs

import numpy as np  # noqa: E402

import jaxvio  # noqa: E402,F401
from jaxvio import demo  # noqa: E402
from jaxvio.estimator import WindowConfig  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--iterations", type=int, default=WindowConfig().max_iterations)
    a = ap.parse_args()
    cfg = WindowConfig(max_iterations=a.iterations)
    print(f"standard sequence, {a.duration:g} s, default noise; window {cfg.window_size} + 1, "
          f"{cfg.max_iterations} LM iterations\n")
    print("| seed | ATE 4-DoF [m] | ATE SE(3) [m] | RPE 1 s [m] | dead reckoning ATE 4-DoF [m] | ratio | "
          "solve median [ms] | wall [s] |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    ates = []
    for seed in a.seeds:
        t0 = time.perf_counter()
        r = demo.run_simulated(duration=a.duration, seed=seed, config=cfg)
        est = r["estimator"]
        ate = r["ate_4dof"].rmse
        ates.append(ate)
        print(f"| {seed} | {ate:.4f} | {r['ate_se3'].rmse:.4f} | {r['rpe'].trans.rmse:.4f} | "
              f"{r['dr_ate_4dof'].rmse:.2f} | {r['dr_ate_4dof'].rmse / ate:.0f}x | "
              f"{1e3 * np.median(est.diagnostics.solve_times[est.F:]):.1f} | {time.perf_counter() - t0:.0f} |", flush=True)
    if len(ates) > 1:
        print(f"\nATE 4-DoF over {len(ates)} seeds: mean {np.mean(ates):.4f} m, min {np.min(ates):.4f}, "
              f"max {np.max(ates):.4f}")


if __name__ == "__main__":
    main()
