"""Ten minutes of simulated flight through the estimator: no recompilation, no growth.

The standard sequence (30 laps of the 20 s ellipse) with the camera at 5 Hz instead of
30 Hz and the small window of tests/test_window.py (7 frames, 60 landmarks, 8 LM
iterations), so that 3000 frames fit the CI budget.  After a warm-up (the first
minute: every jitted kernel compiled, the window full, the landmark slots in use)
the test checks, to the end:

* nothing compiles again: the estimator's compiled step (solve, gates, both
  marginalizations and the preintegration in one program) and its helpers;
* internal buffers keep their size: per-slot arrays, IMU buffers, the landmark map
  (at most ``max_landmarks`` live slots), the prior; JAX holds no more live arrays;
* memory: Python allocations (``tracemalloc``) grow by less than 2 kB per frame plus
  the online estimate's covariance (1.8 kB) — what the per-frame *outputs* take
  (``online`` and ``final`` estimates, one status, iteration count, time and cost pair
  per solve), which are the estimator's result and are meant to grow; the resident set
  size grows by less than 64 MB;
* the state stays finite and the online estimate on track;
* the same run through the compiled step (``jaxvio.vio.estimator.scan``, 100 frames per
  chunk): one program, the resident set and JAX's live arrays flat after the warm-up,
  the loop's keyframe decisions on ≥ 99 % of the frames and its ATE within 5 % (also for
  the 3 minutes at rest below).  Since the class runs the same step, one frame per call,
  this holds the two drivers (frame by frame, ``lax.scan`` in chunks) to the same run.

Measured (2-core CPU): 64 ms per frame after warm-up, 3.7 min in all; ATE 4-DoF RMSE
0.39 m over the 10 minutes (bound 1 m); Python heap +1.1 kB per frame (the outputs);
RSS +15 MB; one compiled program per kernel (three preintegration buckets).  Through
the scan (2026-12-21): the same keyframe decision on 3000 of 3000 frames, poses within
3.4e-5 m, the same ATE, RSS +1.5 MB and no new live arrays; 960 of 960 at rest.
"""

import gc
import os
import time
import tracemalloc

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvio.runs import vio_run as runs
from jaxvio.evaluation import trajectory as _eval
from jaxvio import imu as _imu
from jaxvio import sim
from jaxvio.vio.estimator import SlidingWindowEstimator, StepSpec, WindowConfig, compilation_counts
from jaxvio.vio.estimator import scan as _scan

CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)
DURATION = 600.0
CAMERA_RATE = 5.0
WARMUP = 300  # frames (one minute)


def _rss_bytes():
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return None


def _buffers(est):
    lms = est.landmarks
    return dict(poses=est.poses.shape, sbs=est.sbs.shape, inv_depth=lms.inv_depth.shape, obs_uv=lms.uv.shape,
                obs_mask=lms.seen.shape, imu_samples=est.imu.t.shape, imu_rows=est.imu.rows.alpha.shape,
                sqrt_infos=est.imu.L.shape, prior_J=np.shape(est.prior.J), lm_id=lms.track.shape)


def _the_same_run_through_the_scan(seq, est, warmup, label):
    """The run of ``est`` (every frame of ``seq`` through ``add_frame``) again through the
    compiled step, 100 frames per ``scan.run`` chunk: one program for the whole run, the
    resident set and JAX's live arrays flat from the end of ``warmup`` frames on, and the
    Python estimator's keyframe decisions on ≥ 99 % of the frames with its ATE within 5 %
    (issue 14's "same estimator"; the two differ by rounding, ~1e-9 on 20 s, which can
    grow over minutes)."""
    gt, t = np.asarray(seq.body_poses), seq.t_cam
    spec = StepSpec.create(CFG, seq.imu_noise_model())
    params, state, frames = runs.scan_inputs(seq, list(range(len(t))), spec, observations=352,
                                             imu_samples=48)  # one shape (program) for both long runs
    marks, programs = [], []

    def progress(done, total):
        programs.append(_scan.run_chunk._cache_size())
        if done >= warmup:
            gc.collect()
            marks.append((done, _rss_bytes(), len(jax.live_arrays())))

    before = _scan.run_chunk._cache_size()
    state, out = _scan.run(spec, params, state, frames, chunk=100, progress=progress)
    # one program for the whole run: compiled for the first chunk (or already, by the other long run,
    # which has the same shapes), never again
    assert programs[-1] <= before + 1 and len(set(programs)) == 1, (before, programs)
    (_, rss0, live0), (_, rss1, live1) = marks[0], marks[-1]
    assert live1 <= live0 + 5, (live0, live1)
    if rss0 is not None and rss1 is not None:
        assert rss1 - rss0 < 64 * 2**20, ((rss1 - rss0) / 2**20, "MB")
    same = np.mean(out["keyframe"] == est.diagnostics.per_frame()["keyframe"])
    P_loop = np.array([f.pose for f in est.online])
    P_scan = np.concatenate([gt[:1], out["pose"]])
    assert np.all(np.isfinite(P_scan)) and int(state.counters["failed"]) == 0
    ate_loop, ate_scan = (_eval.ate(P, gt, align="4dof").rmse for P in (P_loop, P_scan))
    print(f"\n{label} through the scan: the same keyframe decision on {100 * same:.2f} % of {len(t) - 1} frames, "
          f"poses within {np.max(np.abs(P_scan - P_loop)):.1e}, ATE 4-DoF {ate_scan:.4f} m (loop {ate_loop:.4f}), "
          f"RSS +{((rss1 or 0) - (rss0 or 0)) / 2**20:.1f} MB, live arrays {live0} -> {live1}")
    assert same >= 0.99, same
    assert abs(ate_scan - ate_loop) <= 0.05 * ate_loop, (ate_scan, ate_loop)
    return out


@pytest.mark.slow
def test_ten_minutes_without_recompilation_or_memory_growth():
    seq = sim.simulate(duration=DURATION, camera_rate=CAMERA_RATE, seed=0)
    n = len(seq.t_cam)
    assert n == int(DURATION * CAMERA_RATE) + 1
    gt = np.asarray(seq.body_poses)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity)
    est.initialize(seq.t_cam[0], gt[0], seq.speed_bias(0))
    tracemalloc.start()
    try:
        for j in range(1, n):
            est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
            if j == WARMUP:
                gc.collect()
                compiled, buffers = compilation_counts(), _buffers(est)
                py_mem, rss = tracemalloc.get_traced_memory()[0], _rss_bytes()
                live = len(jax.live_arrays())
                t_warm = time.perf_counter()
            if j > WARMUP and j % 500 == 0:
                assert compilation_counts() == compiled, (j, compilation_counts(), compiled)
                assert np.all(np.isfinite(est.poses)) and np.all(np.isfinite(est.sbs)), j
        gc.collect()
        py_growth = tracemalloc.get_traced_memory()[0] - py_mem
    finally:
        tracemalloc.stop()
    frames = n - 1 - WARMUP
    per_frame_ms = 1e3 * (time.perf_counter() - t_warm) / frames
    assert compilation_counts() == compiled
    assert _buffers(est) == buffers and est.landmarks.live.sum() <= CFG.max_landmarks
    assert len(jax.live_arrays()) <= live + 5, (len(jax.live_arrays()), live)
    # the outputs' bytes: 2 kB for the estimate and the records, plus the estimate's 15 x 15 covariance
    output_bytes = 2048 + est.online[-1].covariance.nbytes
    assert py_growth < output_bytes * frames, (py_growth / frames, "bytes per frame")
    rss_end = _rss_bytes()
    if rss is not None and rss_end is not None:
        assert rss_end - rss < 64 * 2**20, ((rss_end - rss) / 2**20, "MB")
    # outputs grow by one entry per frame, as they should
    assert len(est.online) == n and len(est.diagnostics.status) == n - 1
    assert est.solve_summary()["failed"] == 0
    P = np.array([f.pose for f in est.online])
    assert np.all(np.isfinite(P))
    ate = _eval.ate(P, gt, align="4dof").rmse
    print(f"\n10 min at {CAMERA_RATE:g} Hz: {per_frame_ms:.1f} ms/frame after warm-up, ATE 4-DoF {ate:.3f} m, "
          f"Python heap +{py_growth / frames:.0f} B/frame, RSS +{((rss_end or 0) - (rss or 0)) / 2**20:.1f} MB, "
          f"compiled {compiled}, summary {est.solve_summary()}")
    assert ate < 1.0, ate
    _the_same_run_through_the_scan(seq, est, WARMUP, "10 min")


def _standard_then_still(t_stop, t_still):
    """The standard trajectory until ``t_stop``, slowed down smoothly (time warp
    ``τ(t)``, ``τ'`` from 1 to 0 by a half cosine) until ``t_still``, then at rest."""
    std, T1, T2 = sim.standard_trajectory(), t_stop, t_still

    def u(t):
        return jnp.clip((t - T1) / (T2 - T1), 0.0, 1.0)

    def tau(t):
        return jnp.where(t < T1, t, T1 + (T2 - T1) * (u(t) / 2 + jnp.sin(jnp.pi * u(t)) / (2 * jnp.pi)))

    def tau_d(t):
        return jnp.where(t < T1, 1.0, (1 + jnp.cos(jnp.pi * u(t))) / 2)

    def tau_dd(t):
        return jnp.where((t > T1) & (t < T2), -jnp.pi / (2 * (T2 - T1)) * jnp.sin(jnp.pi * u(t)), 0.0)

    return sim.Trajectory(
        name="standard_then_still", position=lambda t: std.position(tau(t)),
        velocity=lambda t: std.velocity(tau(t)) * tau_d(t),
        acceleration=lambda t: std.acceleration(tau(t)) * tau_d(t) ** 2 + std.velocity(tau(t)) * tau_dd(t),
        quaternion=lambda t: std.quaternion(tau(t)),
        angular_velocity=lambda t: std.angular_velocity(tau(t)) * tau_d(t))


@pytest.mark.slow
def test_three_minutes_standing_still_without_recompilation():
    """10 s of the standard motion, 2 s of slowing down, then 3 minutes at rest (5 Hz
    camera).  At rest no frame has parallax, so every new frame is dropped
    (MARGIN_SECOND_NEW) and the IMU interval from the last keyframe would grow without
    end; beyond ``max_imu_span`` (10 s) that IMU factor is left out instead.  After a
    warm-up of 40 s (the bound reached at ~22 s) nothing compiles again, the stored IMU
    segments stay within the bound, the landmarks keep their depths and the estimate
    stays within 0.5 m."""
    seq = sim.simulate(_standard_then_still(10.0, 12.0), duration=192.0, camera_rate=CAMERA_RATE, seed=0)
    gt = np.asarray(seq.body_poses)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity)
    est.initialize(seq.t_cam[0], gt[0], seq.speed_bias(0))
    n, warmup = len(seq.t_cam), int(40 * CAMERA_RATE)
    longest = int(CFG.max_imu_span * 200.0) + 2  # samples of a 10 s interval at 200 Hz
    for j in range(1, n):
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
        if j == warmup:
            compiled = compilation_counts()
        if j > warmup:
            assert est.imu.count.max() <= longest, j
            if j % 100 == 0:
                assert compilation_counts() == compiled, (j, compilation_counts(), compiled)
    assert compilation_counts() == compiled
    assert est.diagnostics.dropped > 0.9 * (n - warmup)  # at rest: (nearly) every frame dropped
    assert est.landmarks.active.sum() >= 0.8 * CFG.max_landmarks  # depths kept by the frames with parallax
    P = np.array([f.pose for f in est.online])
    err = np.linalg.norm(P[warmup:, :3] - gt[warmup:, :3], axis=1)
    print(f"\n3 min at rest: position error max {err.max():.3f} m, final {err[-1]:.3f} m, compiled {compiled}, "
          f"active landmarks {int(est.landmarks.active.sum())}, summary {est.solve_summary()}")
    assert err.max() < 0.5, err.max()
    out = _the_same_run_through_the_scan(seq, est, warmup, "3 min at rest")
    assert np.mean(out["keyframe"][warmup:] == 0) > 0.9  # at rest the scan drops (nearly) every frame too


@pytest.mark.slow
def test_camera_gaps_beyond_one_imu_piece_compile_nothing_new():
    """At rest, the camera drops out for 11 s and later for 21 s: each gap's IMU interval
    (2 200 and 4 200 samples) is longer than ``imu.MAX_PIECE`` and is integrated in pieces,
    and longer than the estimator's interval buffer (2048 samples), which doubles to
    hold it: one compilation of the step per doubling (4096, then 8192), none after the
    second gap, and the state stays finite.

    The estimate does not survive the gaps (nothing in jaxvio detects the failure and
    re-initializes yet): at rest the newest frames' velocity drifts (~0.3 m/s at 24 s in
    a longer run), so an 11 s prediction lands tens of metres off, too far for the Cauchy-weighted visual
    factors to pull back.  Before the first gap the error is within 0.5 m."""
    seq = sim.simulate(_standard_then_still(10.0, 12.0), duration=60.0, camera_rate=CAMERA_RATE, seed=0)
    t_cam, gt = seq.t_cam, np.asarray(seq.body_poses)
    gap = ((t_cam > 22.0) & (t_cam < 33.0)) | ((t_cam > 36.0) & (t_cam < 57.0))
    frames = np.flatnonzero(~gap)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity)
    est.initialize(t_cam[0], gt[0], seq.speed_bias(0))
    longest, compiled = 0, None
    for a, b in zip(frames[:-1], frames[1:]):
        seg = seq.imu_segment(t_cam[a], t_cam[b])
        longest = max(longest, seg[0].size)
        est.add_frame(t_cam[b], seg, *seq.frame(b))
        if t_cam[b] < 22.0:
            before = compilation_counts()["step"]
        if compiled is None and t_cam[b] > 58.0:  # after the second gap
            compiled = compilation_counts()
    assert longest > 2 * _imu.MAX_PIECE  # the second gap took 3 pieces
    assert compilation_counts() == compiled, (compilation_counts(), compiled)
    assert est.spec.interval_samples == 8192 and compiled["step"] == before + 2  # one per doubling
    assert est.solve_summary()["failed"] == 0
    assert all(np.all(np.isfinite(a)) for a in (est.poses, est.sbs, est.landmarks.inv_depth, est.prior.J))
    P = np.array([f.pose for f in est.online])
    err = np.linalg.norm(P[:, :3] - gt[frames, :3], axis=1)
    assert np.all(np.isfinite(err)) and err[t_cam[frames] < 22.0].max() < 0.5
