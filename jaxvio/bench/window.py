"""Benchmark: one sliding-window solve, jaxvio against GTSAM in the same run.

    OPENBLAS_NUM_THREADS=1 jaxvio bench window [--iterations 10] [--repeats 20]
        [--gtsam-repeats 11] [--no-gtsam] [--peak-n 2000]

Two windows are posed from raw measurements of the simulator with the public
constructor (:func:`jaxvio.vio.window_builder.window_from_sequence`: ground-truth start with
2 cm position noise on every frame but the first, the IMU samples between the frames,
the pixel tracks, depths triangulated from the perturbed poses, a first-frame prior):

* **bench**: 11 keyframes 0.1 s apart, ~140 landmarks, ~1300 visual factors
  (``simulate(duration=2, n_random_landmarks=114)``), capacity exactly that;
* **demo capacity**: the same keyframes with ~300 landmarks and ~2700 visual factors in a
  window of the demo's capacity (300 landmark slots, 3000 observation slots).

Tables (Markdown):

1. per window: compile time of the solve (first call minus a warm call, after
   ``jax.clear_caches()``), the median of ``--repeats`` warm solves of exactly
   ``--iterations`` LM iterations (tolerances 0), per iteration, one linearization, one
   damped Schur solve;
2. per window: HLO instructions of the compiled solve (every computation, fusion bodies
   included, and the top-level ops of the loop body), XLA's FLOP count of one iteration
   (one damped solve + one linearization of the trial point: the window's LM linearizes
   every trial), its GFLOP/s, against a ``--peak-n`` float64 matmul in XLA;
3. the GTSAM peer (:mod:`jaxvio.bench.gtsam_peer`; skipped with a note when GTSAM is not
   installed) on the bench window, built from the same raw IMU samples and tracks: Pose3 +
   velocity + ConstantBias per keyframe, a Point3 per landmark, CombinedImuFactor,
   GenericProjectionFactorCal3_S2 + Cauchy(1) on the normalized plane, gauge priors on the
   first frame (the same sigmas), or jaxvio's prior as one dense factor;
   LevenbergMarquardtOptimizer with the same iteration count.
   ``optimize()`` is timed apart from the graph build; each GTSAM run is paired with
   5 jaxvio solves timed just before it (their median), and the ratio GTSAM / jaxvio
   is the median over ``--gtsam-repeats`` such rounds (with its range), so a drift of
   the shared machine's speed between rounds cancels.

The load average before the run says whether the machine was idle (2 cores: below ~0.3).
"""

from __future__ import annotations

import argparse
import os
import re
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxvio import sim
from ..vio.problem import WindowProblem, with_prior_gram
from ..vio.estimator import solve_window, window_tolerances
from ..vio.window_builder import window_from_sequence

from .common import gtsam_peer, load_average, timed, xla_flops

KEYFRAMES = list(range(0, 33, 3))  # 11 frames 0.1 s apart (30 Hz camera)


def bench_window(n_random=114, capacity=None, seed=0):
    """``(x, data, seq)``: the bench window (or, with ``capacity``, a padded one)."""
    seq = sim.simulate(duration=2.0, n_random_landmarks=n_random, seed=seed)
    x, d = window_from_sequence(seq, KEYFRAMES, position_sigma=0.02, seed=seed, capacity=capacity)
    return x, d, seq


def hlo_counts(x, d, prob, iterations, tol):
    """``(all instructions, top-level ops of the while body)`` of the compiled solve."""
    f = jax.jit(lambda x, d: solve_window(prob, x, d, max_iterations=iterations, tol=tol, check=False))
    txt = f.lower(x, d).compile().as_text()
    total = sum(1 for line in txt.splitlines() if re.match(r"\s+(ROOT )?\S+ = ", line))
    comps, name, lines = {}, None, []
    for line in txt.splitlines():
        m = re.match(r"^(?:ENTRY )?(%?[\w.\-]+) .*\{$", line)
        if m:
            name, lines = m.group(1).lstrip("%"), []
        elif line.startswith("}") and name:
            comps[name] = lines
            name = None
        elif name:
            lines.append(line)
    bodies = [b.lstrip("%") for b in re.findall(r"body=(%?[\w.\-]+)", txt)]
    body = max((sum(1 for ln in comps.get(b, []) if " = " in ln) for b in bodies), default=0)
    return total, body


def measure(name, x, d, prob, a, tol):
    """Tables 1 and 2 of one window: compile and solve times, one linearization, one damped
    Schur solve, XLA's FLOP count of an iteration, HLO instruction counts."""
    jax.clear_caches()
    t0 = time.perf_counter()
    jax.block_until_ready(solve_window(prob, x, d, max_iterations=a.iterations, tol=tol))
    t_first = time.perf_counter() - t0
    t_solve = timed(lambda: solve_window(prob, x, d, max_iterations=a.iterations, tol=tol), a.repeats)
    res = solve_window(prob, x, d, max_iterations=a.iterations, tol=tol)
    dg = with_prior_gram(d)
    lin = jax.jit(prob.linearize)
    t_lin = timed(lambda: lin(x, dg), a.repeats)
    sys_, _ = lin(x, dg)
    D = 1e-4 * sys_.diag()
    lsolve = jax.jit(lambda s, D: s.solve(D))
    t_ls = timed(lambda: lsolve(sys_, D), a.repeats)
    flops = xla_flops(lin, x, dg) + xla_flops(lsolve, sys_, D)
    n_all, n_body = hlo_counts(x, d, prob, a.iterations, tol)
    _, act = prob.visual_residuals(x, d)
    F, M, K = d.capacity
    return dict(name=name, capacity=f"{F} / {M} / {K}", frames=int(np.asarray(d.frame_mask).sum()),
                landmarks=int(np.asarray(d.lm_mask).sum()), visual=int(np.asarray(act).sum()),
                compile=t_first - t_solve, solve=t_solve, per_it=t_solve / a.iterations, lin=t_lin, lsolve=t_ls,
                flops=flops, hlo=n_all, body=n_body, result=res)


def gtsam_rows(x, d, seq, prob, jaxvio_solve, iterations, repeats):
    """Table 3: GTSAM's LM on the bench window ``(x, d)`` of ``seq``, in rounds paired with
    ``jaxvio_solve``; one line instead when GTSAM is not installed."""
    print()
    gw = gtsam_peer("GTSAM peer")
    if gw is None:
        return

    _, act = prob.visual_residuals(x, d)
    t = np.asarray(seq.t_cam)
    segments = [seq.imu_segment(t[a], t[b]) for a, b in zip(KEYFRAMES[:-1], KEYFRAMES[1:])]
    print("### GTSAM peer on the bench window (LevenbergMarquardtOptimizer, CombinedImuFactor, "
          "GenericProjectionFactorCal3_S2 + Cauchy(1))\n")
    print("| GTSAM variant | factors (IMU / projection / prior) | build | optimize() | jaxvio solve, same rounds | "
          "iterations | error initial → final | GTSAM / jaxvio per solve: median of rounds (range) |")
    print("|---|---|---|---|---|---|---|---|")
    for prior in ("gauge", "dense"):
        tb = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            graph, values, c = gw.build_graph(x, d, act, segments, seq.imu_noise_model(), prior=prior)
            tb.append(time.perf_counter() - t0)
        e0 = graph.error(values)
        params = gw.lm_params(iterations, zero_tolerances=True)
        ts, tj = [], []
        for _ in range(repeats):  # paired rounds: the machine's speed drifts between them
            tj.append(timed(jaxvio_solve, 5, warm=False))
            t0 = time.perf_counter()
            _, it, e1 = gw.optimize(graph, values, params)
            ts.append(time.perf_counter() - t0)
        tg, tjm = float(np.median(ts)), float(np.median(tj))
        ratio = float(np.median(np.array(ts) / np.array(tj)))
        label = "gauge priors on frame 0" if prior == "gauge" else "jaxvio's first-frame prior as one dense factor"
        print(f"| {label} | {c['imu']} / {c['projection']} / {c['prior']} | {1e3 * np.median(tb):.1f} ms | "
              f"{1e3 * tg:.1f} ms | {1e3 * tjm:.2f} ms | {it} | {e0:.1f} → {e1:.1f} | **{ratio:.2f}** "
              f"({np.min(np.array(ts) / np.array(tj)):.2f}–{np.max(np.array(ts) / np.array(tj)):.2f}) |")
    print(f"\nGTSAM has a 3-D point per landmark, so each landmark also gets its host observation as a projection "
          f"factor ({c['projection'] - int(np.asarray(act).sum())} of them); tolerances 0, {iterations} iterations.")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench window", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=10, help="LM iterations per solve (jaxvio and GTSAM)")
    ap.add_argument("--repeats", type=int, default=20, help="timed runs per jaxvio measurement (median)")
    ap.add_argument("--gtsam-repeats", type=int, default=11, help="paired rounds: one GTSAM optimize(), five jaxvio solves")
    ap.add_argument("--no-gtsam", action="store_true", help="skip the GTSAM peer")
    ap.add_argument("--peak-n", type=int, default=2000, help="size of the matmul that measures the peak")
    a = ap.parse_args(argv)
    load = load_average()
    print(f"load average before the run: {load.one:.2f} / {load.five:.2f} / {load.fifteen:.2f} "
          f"({load.cpus} CPUs; {'idle' if load.idle else 'NOT idle'}); device: {jax.devices()[0].device_kind}; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}\n")
    prob = WindowProblem()
    tol = window_tolerances(0.0, 0.0, 0.0)  # exactly --iterations iterations
    xb, db, seq = bench_window()
    xd, dd, _ = bench_window(n_random=274, capacity=(11, 300, 3000))
    rows = [measure("bench", xb, db, prob, a, tol), measure("demo capacity", xd, dd, prob, a, tol)]
    print("| window | capacity F / M / K | keyframes / landmarks / visual factors | compile | solve "
          f"({a.iterations} it.) | per iteration | one linearization | one damped solve |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['name']} | {r['capacity']} | {r['frames']} / {r['landmarks']} / {r['visual']} | {r['compile']:.2f} s "
              f"| **{1e3 * r['solve']:.2f} ms** | {1e3 * r['per_it']:.3f} ms | {1e3 * r['lin']:.3f} ms | "
              f"{1e3 * r['lsolve']:.3f} ms |")
    peak_a = jnp.asarray(np.random.default_rng(0).standard_normal((a.peak_n, a.peak_n)))
    mm = jax.jit(jnp.matmul)
    t_mm = timed(lambda: mm(peak_a, peak_a), 3)
    peak = 2.0 * a.peak_n**3 / t_mm
    print("\n| window | HLO instructions (all / loop body top level) | MFLOP per iteration (XLA) | GFLOP/s | "
          "% of matmul peak |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        t_it = r["lin"] + r["lsolve"]
        print(f"| {r['name']} | {r['hlo']} / {r['body']} | {r['flops'] / 1e6:.2f} | {r['flops'] / t_it / 1e9:.2f} | "
              f"{100 * r['flops'] / t_it / peak:.1f} % |")
    print(f"\npeak: {a.peak_n}² float64 matmul in XLA, {peak / 1e9:.1f} GFLOP/s.  An iteration = one damped solve + "
          "one linearization (timed apart above); XLA's count may not include LAPACK custom calls "
          "(the 165×165 Cholesky is 1.5 MFLOP).")
    res = rows[0]["result"]
    print(f"\njaxvio bench window: cost {float(res.initial_cost):.1f} → {float(res.cost):.1f} in "
          f"{int(res.iterations)} iterations ({int(res.accepted_steps)} accepted)")
    if not a.no_gtsam:
        gtsam_rows(xb, db, seq, prob, lambda: solve_window(prob, xb, db, max_iterations=a.iterations, tol=tol),
                   a.iterations, a.gtsam_repeats)


if __name__ == "__main__":
    main()
