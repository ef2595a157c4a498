"""Benchmark: one sliding-window solve (11 keyframes, ~140 landmarks, ~1300 visual factors).

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 python scripts/bench_window.py \\
        [--iterations 10] [--repeats 20] [--gtsam-repeats 7] [--no-gtsam] [--no-breakdown] [--peak-n 2000]

Builds a real window by running the estimator over the standard simulated sequence
until the window has slid a few times (``build_window``; the window is the one that
entered the last solve, with its IMU-predicted newest frame and the marginalization
prior), then prints four Markdown tables:

1. **jaxvio timings**: compile time of ``solve_window`` (once per capacity), the median
   of ``--repeats`` warm solves (``--iterations`` LM iterations, all tolerances 0 so
   exactly that many), per iteration; one linearization, one damped solve (Schur
   complement on the inverse depths + dense Cholesky of the 165x165 reduced system +
   back-substitution), the marginalization of the oldest frame.
2. **Where the time goes in one LM iteration**: separately jitted pieces, each the
   median of ``--repeats`` runs (``block_until_ready``): residuals (IMU, visual,
   prior), Jacobians (IMU and visual, analytic, vmapped; the prior's ``J₀·D``),
   assembly (robust weighting and block sums into H_pp / H_pl / h_ll / b:
   ``WindowProblem.assemble``, the second half of ``linearize``, fed with precomputed
   residuals and Jacobians), Schur reduction (``system.reduced(D)``), Cholesky of S, back-substitution,
   the trial cost ``F(x ⊞ δ)``.  An LM iteration is one damped solve + one trial cost,
   plus a re-linearization when the step is accepted, so the linearization rows are
   weighted by ``(1 + accepted steps) / iterations`` (the solve linearizes once before
   its loop).  "rest" = measured iteration time − sum of the rows (loop and cond
   overhead, LM bookkeeping, the fusion XLA does across pieces that are timed apart;
   it can be negative).  Each row also gets its XLA FLOP count.
3. **FLOPs**: XLA's ``cost_analysis()['flops']`` of one linearization, one damped solve
   and one trial cost, the GFLOP/s they achieve, against a rough machine peak measured
   with a ``--peak-n`` square float64 matmul in XLA (``2 n³`` flops).
4. **GTSAM peer** (``scripts/gtsam_window.py``, pip ``gtsam``): the same window as a
   GTSAM factor graph (Pose3 + velocity + ConstantBias per keyframe, a Point3 per
   landmark, CombinedImuFactor from the same raw IMU samples and noise densities,
   GenericProjectionFactorCal3_S2 on the normalized plane with Cauchy(1), sigma
   1.5/460, body_P_sensor = T_bc), LevenbergMarquardtOptimizer with 10 iterations,
   default tolerances and all tolerances 0.  Two variants: gauge priors on the first
   frame (not the information of jaxvio's marginalization prior) and jaxvio's dense
   marginalization prior as one LinearContainerFactor.  Graph build and ``optimize()``
   timed apart (median of ``--gtsam-repeats``); initial and final errors; ratios
   GTSAM / jaxvio per solve and per iteration.  The costs are not claimed equal (3-D
   points instead of inverse depths, host observations as factors, GTSAM's own
   preintegration and retractions, LM variants differ); the variables, factor types and
   iteration counts are the same, which is what the timing compares.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import numpy as np

import jax.numpy as jnp
from jax.scipy.linalg import cho_solve

import jaxvio  # noqa: F401
from jaxvio import sim
from jaxvio.problem import FRAME_DIM, with_prior_gram
from jaxvio.window import (SlidingWindowEstimator, WindowConfig, _solve_window, marginalize_oldest, solve_window,
                           window_tolerances)


sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # scripts/gtsam_window.py


class _Recording(SlidingWindowEstimator):
    """Keeps the (state, data) that entered the latest window solve."""

    def _solve(self):
        self.last_input = (self.state(), self.window_data())
        # raw IMU samples of each slot pair as they entered the solve (the slide after the
        # last solve shifts or joins ``self.segments``)
        self.last_segments = list(self.segments)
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


def timed(f, repeats, warm=True):
    """Median wall time of ``f()`` over ``repeats`` calls (after one warm-up call if ``warm``)."""
    if warm:
        jax.block_until_ready(f())
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def xla_flops(jitted, *args):
    """XLA's flop estimate of ``jitted(*args)`` (NaN if the backend gives none)."""
    ca = jitted.lower(*args).compile().cost_analysis()
    if isinstance(ca, (list, tuple)):
        ca = ca[0] if ca else {}
    return float((ca or {}).get("flops", np.nan))


# ----------------------------------------------------------------------------- pieces of one iteration


def iteration_pieces(prob, x, d):
    """Separately jitted pieces of one LM iteration and their inputs: ``{name: (jitted, args)}``."""

    def residuals(x, d):
        return prob.imu_residuals(x, d), prob.visual_residuals(x, d), prob.prior_residual(x, d)

    def jac_imu(x, d):
        return prob._imu_jacobians(x, d)

    def jac_vis(x, d):
        host, target, lm, _ = prob._visual_inputs(x, d)
        return prob._visual_jacobians(x, d, host, target, lm)

    def reduce(s, D):
        return s.reduced(D)

    def back_substitute(s, L, rhs, cinv):
        dp = cho_solve((L, True), rhs)
        return jnp.concatenate([dp, cinv * (s.b[s.n_p:] - s._rmatvec_pl(dp))])

    def trial_cost(x, d, dx):
        return prob.cost(prob.retract(x, dx), d)

    j = {k: jax.jit(f) for k, f in dict(residuals=residuals, jac_imu=jac_imu, jac_vis=jac_vis,
                                       jac_prior=prob.prior_jacobian, assemble=prob.assemble, reduce=reduce,
                                       chol=jnp.linalg.cholesky,
                                       back=back_substitute, trial=trial_cost).items()}
    (r_imu, (r_vis, active), r_pr) = j["residuals"](x, d)
    asm_args = (x, d, r_imu, j["jac_imu"](x, d), r_vis, active, j["jac_vis"](x, d), r_pr, j["jac_prior"](x, d))
    sys_, _ = j["assemble"](*asm_args)
    D = 1e-4 * sys_.diag()
    S, rhs, cinv = j["reduce"](sys_, D)
    L = j["chol"](S)
    dx = j["back"](sys_, L, rhs, cinv)
    return dict(
        residuals=(j["residuals"], (x, d)), jac_imu=(j["jac_imu"], (x, d)), jac_vis=(j["jac_vis"], (x, d)),
        jac_prior=(j["jac_prior"], (x, d)), assemble=(j["assemble"], asm_args), reduce=(j["reduce"], (sys_, D)),
        chol=(j["chol"], (S,)), back=(j["back"], (sys_, L, rhs, cinv)), trial=(j["trial"], (x, d, dx)),
    )


PIECE_LABELS = dict(
    residuals="residuals (IMU + visual + prior)", jac_imu="Jacobians, IMU (analytic, vmapped, whitened)",
    jac_vis="Jacobians, visual (analytic, vmapped)", jac_prior="Jacobian, prior (J₀·D, D block-diagonal)",
    assemble="assembly (robust weights, block sums into H_pp / H_pl / h_ll / b, prior Dᵀ(J₀ᵀJ₀)D)",
    reduce="Schur reduction `system.reduced(D)`", chol="Cholesky of S (165x165)",
    back="back-substitution (cho_solve + landmarks)", trial="trial cost F(x ⊞ δ) (retract + residuals)")
LIN_PIECES = ("residuals", "jac_imu", "jac_vis", "jac_prior", "assemble")


def breakdown_table(prob, x, d, t_iter, lin_per_iter, repeats):
    pieces = iteration_pieces(prob, x, d)
    rows, total, total_flops = [], 0.0, 0.0
    for name, (f, args) in pieces.items():
        t = timed(lambda f=f, args=args: f(*args), repeats)
        fl = xla_flops(f, *args)
        w = lin_per_iter if name in LIN_PIECES else 1.0
        rows.append((PIECE_LABELS[name], w, t, fl))
        total += w * t
        total_flops += w * fl
    print(f"\n### Where the time goes in one LM iteration ({1e3 * t_iter:.2f} ms measured = solve time / iterations)\n")
    print("| piece | × per iteration | ms each | ms per iteration | % of iteration | MFLOP each | GFLOP/s |")
    print("|---|---|---|---|---|---|---|")
    for label, w, t, fl in rows:
        print(f"| {label} | {w:.2f} | {1e3 * t:.3f} | {1e3 * w * t:.3f} | {100 * w * t / t_iter:.1f} % | "
              f"{fl / 1e6:.2f} | {fl / t / 1e9:.2f} |")
    print(f"| sum of the pieces | | | {1e3 * total:.3f} | {100 * total / t_iter:.1f} % | | |")
    print(f"| rest (iteration − sum) | | | {1e3 * (t_iter - total):.3f} | {100 * (t_iter - total) / t_iter:.1f} % "
          f"| | |")
    n = FRAME_DIM * x.poses.shape[0]
    print(f"\nMFLOP: XLA's cost analysis of each jitted piece; it may not count LAPACK custom calls in full "
          f"(a {n}x{n} Cholesky is n³/3 = {n**3 / 3e6:.2f} MFLOP).  Pieces timed apart lose the fusion XLA does "
          "inside the whole solve, so the sum can exceed the iteration.")


def flops_table(prob, x, d, t_lin, t_lsolve, peak_n, repeats):
    lin = jax.jit(prob.linearize)
    sys_, _ = lin(x, d)
    D = 1e-4 * sys_.diag()
    solve = jax.jit(lambda s, D: s.solve(D))
    dx, _ = solve(sys_, D)
    trial = jax.jit(lambda x, d, dx: prob.cost(prob.retract(x, dx), d))
    t_trial = timed(lambda: trial(x, d, dx), repeats)
    f_lin, f_solve, f_trial = xla_flops(lin, x, d), xla_flops(solve, sys_, D), xla_flops(trial, x, d, dx)
    a = jnp.asarray(np.random.default_rng(0).standard_normal((peak_n, peak_n)))
    mm = jax.jit(jnp.matmul)
    t_mm = timed(lambda: mm(a, a), 3)
    peak = 2.0 * peak_n**3 / t_mm
    print("\n### FLOPs of one iteration (XLA cost analysis)\n")
    print("| what | MFLOP | time | GFLOP/s | % of matmul peak |")
    print("|---|---|---|---|---|")
    for label, fl, t in (("one linearization", f_lin, t_lin), ("one damped solve", f_solve, t_lsolve),
                         ("one trial cost", f_trial, t_trial),
                         ("iteration (solve + trial cost + linearization)", f_lin + f_solve + f_trial,
                          t_lin + t_lsolve + t_trial)):
        print(f"| {label} | {fl / 1e6:.2f} | {1e3 * t:.3f} ms | {fl / t / 1e9:.2f} | {100 * fl / t / peak:.2f} % |")
    print(f"| peak: {peak_n}x{peak_n} @ {peak_n}x{peak_n} float64 matmul (XLA, 2n³) | {2 * peak_n**3 / 1e6:.0f} | "
          f"{1e3 * t_mm:.1f} ms | {peak / 1e9:.2f} | 100 % |")


# ----------------------------------------------------------------------------- GTSAM peer


def gtsam_table(est, jax_result, t_solve, iterations, repeats):
    try:
        import gtsam  # noqa: F401
    except ImportError:
        print("\n(GTSAM peer skipped: `import gtsam` failed; pip install gtsam)")
        return
    import gtsam_window as gw

    (x, d), prob = est.last_input, est.problem
    _, act = prob.visual_residuals(x, d)
    active = np.asarray(act).reshape(est.M, est.F)
    n_vis = int(active.sum())
    jax_it = int(jax_result.iterations)
    print("\n### GTSAM peer on the same window (LevenbergMarquardtOptimizer, CombinedImuFactor, "
          "GenericProjectionFactorCal3_S2 + Cauchy(1))\n")
    print(f"jaxvio: {jax_it} iterations ({int(jax_result.accepted_steps)} accepted), cost "
          f"{float(jax_result.initial_cost):.2f} → {float(jax_result.cost):.2f}, "
          f"{1e3 * t_solve:.2f} ms per solve, {1e3 * t_solve / jax_it:.3f} ms per iteration\n")
    print("| GTSAM variant | factors (IMU / projection / prior) | build | optimize() | iterations | per iteration "
          "| error initial → final | GTSAM/jaxvio per solve | per iteration |")
    print("|---|---|---|---|---|---|---|---|---|")
    for prior in ("gauge", "dense"):
        tb = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            graph, values, c = gw.build_graph(x, d, active, est.last_segments, est.noise, prior=prior)
            tb.append(time.perf_counter() - t0)
        e0 = graph.error(values)
        for zero in (False, True):
            params = gw.lm_params(iterations, zero_tolerances=zero)
            ts = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                _, it, e1 = gw.optimize(graph, values, params)
                ts.append(time.perf_counter() - t0)
            t = float(np.median(ts))
            name = (f"{'gauge priors on frame 0' if prior == 'gauge' else 'dense marginalization prior'}, "
                    f"{'default tolerances' if not zero else 'tolerances 0'}")
            print(f"| {name} | {c['imu']} / {c['projection']} / {c['prior']} | {1e3 * np.median(tb):.1f} ms | "
                  f"{1e3 * t:.1f} ms | {it} | {1e3 * t / max(it, 1):.2f} ms | {e0:.2f} → {e1:.2f} | "
                  f"{t / t_solve:.2f} | {(t / max(it, 1)) / (t_solve / jax_it):.2f} |")
    print(f"\nGTSAM graph: {c['frames']} Pose3 + {c['frames']} Vector3 + {c['frames']} ConstantBias, "
          f"{c['landmarks']} Point3 (world, from the host ray and inverse depth); projection factors = the {n_vis} "
          f"jaxvio visual factors + {c['projection'] - n_vis} host observations (a 3-D point needs its host ray as a "
          "measurement; jaxvio builds it into the inverse-depth parametrization); Cal3_S2 f = 1, principal point 0 "
          "(normalized plane), sigma 1.5/460.  GTSAM's 'iterations' are outer LM iterations (a rejected lambda trial "
          "inside one is another linear solve without re-linearization).")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=10, help="LM iterations per solve (jaxvio and GTSAM)")
    ap.add_argument("--repeats", type=int, default=20, help="timed runs per jaxvio measurement (median)")
    ap.add_argument("--gtsam-repeats", type=int, default=7, help="timed GTSAM builds / optimize() runs (median)")
    ap.add_argument("--no-gtsam", action="store_true", help="skip the GTSAM peer")
    ap.add_argument("--no-breakdown", action="store_true", help="skip the per-piece and FLOP tables")
    ap.add_argument("--peak-n", type=int, default=2000, help="size of the matmul that measures the peak")
    a = ap.parse_args()
    est, _ = build_window()
    (x, d), prob = est.last_input, est.problem
    d = with_prior_gram(d)  # J₀ᵀJ₀ formed once, as the solve does before its loop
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
    result = solve_window(prob, x, d, max_iterations=a.iterations, tol=tol)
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
    if not a.no_breakdown:
        it = int(result.iterations)
        lin_per_iter = (1 + int(result.accepted_steps)) / max(it, 1)
        breakdown_table(prob, x, d, t_solve / max(it, 1), lin_per_iter, a.repeats)
        flops_table(prob, x, d, t_lin, t_lsolve, a.peak_n, a.repeats)
    if not a.no_gtsam:
        gtsam_table(est, result, t_solve, a.iterations, a.gtsam_repeats)


if __name__ == "__main__":
    main()
