"""Benchmark: many windows in one vmapped, jitted call (``jaxvio.vio.batch.solve_windows``).

    OPENBLAS_NUM_THREADS=1 jaxvio bench batch [--batches 1 4 16 64 256 1024] [--iterations 10]
        [--repeats 3] [--plot docs/batch_throughput.png]

The window is the bench window of ``jaxvio bench window`` (11 keyframes, ~140
landmarks, ~1300 visual factors, posed with :func:`jaxvio.vio.window_builder.window_from_sequence`), copied B times with fresh pixel noise and perturbed start
positions (:func:`jaxvio.vio.batch.perturbed_copies`).  For each B: the compile time (once
per B), the median wall time of a batched solve (exactly ``--iterations`` LM
iterations: tolerances 0), windows per second, and the speed-up over solving the same B
windows one by one with ``solve_window``: each batched solve is paired with 5 lone
solves timed just before it (B × their median over the batched time; median and range
over the ``--repeats`` rounds), since the shared machine's speed drifts.
Prints a Markdown table; ``--plot`` writes windows/s against B.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from ..vio import batch
from ..evaluation import plotting
from ..vio.problem import WindowProblem
from ..vio.estimator import solve_window, window_tolerances

from .common import load_average, timed
from .window import bench_window


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench batch", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16, 64, 256, 1024])
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--plot", default=None)
    a = ap.parse_args(argv)
    x, d, _ = bench_window()
    prob = WindowProblem()
    print(f"load average before the run: {load_average().short()}")
    tol = window_tolerances(0.0, 0.0, 0.0)
    one = lambda: solve_window(prob, x, d, max_iterations=a.iterations, tol=tol, check=False)  # noqa: E731
    t_one = timed(one, max(a.repeats, 5))
    print(f"device: {jax.devices()[0].device_kind} x {jax.device_count()}; {a.iterations} LM iterations per window; "
          f"one window alone: {1e3 * t_one:.1f} ms\n")
    print("| B | compile [s] | batched solve [ms] | per window [ms] | windows/s | speed-up vs one by one, paired (range) |")
    print("|---:|---:|---:|---:|---:|---:|")
    rows = []
    for B in a.batches:
        xs, ds = batch.perturbed_copies(x, d, B, seed=B)
        xs, ds = jax.device_put((xs, ds))
        t0 = time.perf_counter()
        jax.block_until_ready(batch.solve_windows(prob, xs, ds, a.iterations, tol, check=False))
        t_first = time.perf_counter() - t0
        # each batched solve is paired with 5 lone solves timed just before it, so that a
        # drift of the shared machine's speed cancels in the ratio
        ts, ratios = [], []
        for _ in range(a.repeats):
            lone = timed(one, 5)  # after one untimed call (the first after a batched solve is slower)
            t_b = timed(lambda: batch.solve_windows(prob, xs, ds, a.iterations, tol, check=False), 1, warm=False)
            ts.append(t_b)
            ratios.append(B * lone / t_b)
        t = float(np.median(ts))
        rows.append((B, B / t))
        print(f"| {B} | {max(t_first - t, 0.0):.1f} | {1e3 * t:.1f} | {1e3 * t / B:.2f} | {B / t:.0f} | "
              f"{np.median(ratios):.2f}x ({min(ratios):.2f}-{max(ratios):.2f}) |", flush=True)
    if a.plot:
        Bs, wps = np.array(rows).T
        path = plotting.line_plot(a.plot, {"jaxvio.vio.batch.solve_windows": (np.log2(Bs), wps),
                                           "one by one (solve_window loop)": (np.log2(Bs), np.full_like(wps, 1 / t_one))},
                                  title="Window solves per second vs batch size", xlabel="log2 B",
                                  ylabel="windows / s")
        print(f"\nplot: {path}")


if __name__ == "__main__":
    main()
