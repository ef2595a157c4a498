"""Benchmark: one sliding-window solve (11 keyframes, ~150 landmarks, ~1000+ visual factors).

    python scripts/bench_window.py [--iterations 10] [--repeats 20]

Builds a real window by running the estimator over the first second of the
standard simulated sequence, then times ``solve_window`` (10 LM iterations, Schur
complement on the inverse depths) on it: compile time apart, then the median of
``--repeats`` warm solves.  Also the time of one linearization and one damped
solve.  Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import jaxvio  # noqa: F401
from jaxvio import sim
from jaxvio.window import (SlidingWindowEstimator, WindowConfig, _solve_window, marginalize_oldest, solve_window,
                           window_tolerances)


class _Recording(SlidingWindowEstimator):
    """Keeps the (state, data) that entered the latest window solve."""

    def _solve(self):
        self.last_input = (self.state(), self.window_data())
        super()._solve()


def build_window(n_random=114, seed=0):
    """A full window (11 keyframes) as it enters its solve: the IMU-predicted newest frame,
    the prior from the earlier marginalizations."""
    seq = sim.simulate(duration=2.0, n_random_landmarks=n_random, seed=seed)
    cfg = WindowConfig(max_landmarks=160)
    est = _Recording(seq.imu_noise_model(), seq.T_bc, cfg, gravity=seq.gravity)
    est.initialize(seq.t_cam[0], np.asarray(seq.body_poses)[0], seq.speed_bias(0))
    for j in range(1, len(seq.t_cam)):
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
        if est.n_dropped + len(est.final) >= 5 and est.n == est.F - 1:
            break  # the window has slid a few times; the last solve saw a full window
    return est, seq


def timed(f, repeats):
    jax.block_until_ready(f())
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=20)
    a = ap.parse_args()
    est, _ = build_window()
    (x, d), prob = est.last_input, est.problem
    n_frames = int(np.asarray(d.frame_mask).sum())
    _, act = prob.visual_residuals(x, d)
    n_vis = int(np.asarray(act).sum())
    n_lm = int(np.asarray(d.lm_mask).sum())
    tol = window_tolerances(0.0, 0.0, 0.0)  # exactly --iterations iterations

    # compile time: a fresh compilation of the jitted solve (the estimator compiled its own already)
    jax.clear_caches()
    t0 = time.perf_counter()
    _solve_window.lower(prob, x, d, a.iterations, tol).compile()
    t_compile = time.perf_counter() - t0
    t_solve = timed(lambda: solve_window(prob, x, d, max_iterations=a.iterations, tol=tol), a.repeats)
    lin = jax.jit(prob.linearize)
    t_lin = timed(lambda: lin(x, d), a.repeats)
    sys_, _ = lin(x, d)
    solve = jax.jit(lambda s, D: s.solve(D))
    D = 1e-4 * np.asarray(sys_.diag())
    t_lsolve = timed(lambda: solve(sys_, D), a.repeats)
    t_marg = timed(lambda: marginalize_oldest(prob, x, d), a.repeats)
    print(f"window: {n_frames} keyframes (capacity {est.F}), {n_lm} landmarks (capacity {est.M}), "
          f"{n_vis} visual factors, {n_frames - 1} IMU factors; reduced system {15 * est.F}x{15 * est.F}\n")
    print("| what | time |")
    print("|---|---|")
    print(f"| compile solve_window (once per capacity) | {t_compile:.2f} s |")
    print(f"| window solve, {a.iterations} LM iterations | {1e3 * t_solve:.1f} ms |")
    print(f"| per iteration | {1e3 * t_solve / a.iterations:.2f} ms |")
    print(f"| one linearization (residuals, Jacobians, assembly) | {1e3 * t_lin:.2f} ms |")
    print(f"| one damped solve (Schur + Cholesky + back-substitution) | {1e3 * t_lsolve:.2f} ms |")
    print(f"| marginalization of the oldest frame | {1e3 * t_marg:.2f} ms |")
    print(f"\nFor scale: VINS-Mono reports 50 ms per window optimization (Ceres, 8 dogleg iterations, i7-4790); "
          f"device: {jax.devices()[0].device_kind}")


if __name__ == "__main__":
    main()
