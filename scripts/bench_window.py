"""Benchmark: one sliding-window solve (11 keyframes, ~140 landmarks, ~1300 visual factors).

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 python scripts/bench_window.py \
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
   prior), Jacobians (IMU and visual, analytic, vmapped; the prior's ``jacfwd``),
   assembly (robust weighting and scatter-add into H_pp / H_pl / h_ll / b; a copy of
   the scatter code of ``WindowProblem.linearize``, fed with precomputed residuals and
   Jacobians), Schur reduction (``system.reduced(D)``), Cholesky of S, back-substitution,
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


