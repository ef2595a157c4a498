"""Runs of the estimator over a sequence, and what they report.

:func:`run_frames` drives :class:`jaxvio.vio.estimator.SlidingWindowEstimator` over the
frames of any sequence with ground truth (simulated, semi-real, EuRoC), with IMU-only
dead reckoning from the same start (:func:`dead_reckoning`), ATE / RPE against ground
truth (:func:`trajectory_metrics`), timings after compilation (:func:`timings`), a
table (:func:`report`), a plot (:func:`plot`) and a per-frame CSV (:func:`write_frames`).
:func:`run_simulated` is ``jaxvio demo``: the course's standard sequence
(``jaxvio.sim.simulate``, 20 s, default noise).  :func:`scan_inputs` and
:func:`scan_batch_inputs` pose the same runs for the compiled step
(:mod:`jaxvio.vio.estimator.scan`), :func:`online_estimate` reads its outputs back.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..evaluation import consistency as _consistency
from ..evaluation import trajectory as _eval
from ..factors.state_layout import DX_POSE, FRAME_DIM
from .. import imu as _imu
from .. import sim as _sim
from ..vio.estimator import SlidingWindowEstimator, WindowConfig, compilation_counts
from ..vio.estimator import scan as _scan


def dead_reckoning(seq, frames, pose0, sb0):
    """IMU-only propagation through the camera frames ``frames`` from ``(pose0, sb0)``."""
    noise = seq.imu_noise_model()
    poses = [np.asarray(pose0)]
    p, sb = np.asarray(pose0), np.asarray(sb0)
    for a, b in zip(frames[:-1], frames[1:]):
        t, acc, gyr = seq.imu_segment(seq.t_cam[a], seq.t_cam[b])
        pre = _imu.preintegrate(t, acc, gyr, sb[3:6], sb[6:9], noise, keep_samples=False)
        p, sb = (np.asarray(v) for v in _imu.predict(p, sb, pre, seq.gravity))
        poses.append(p)
    return np.array(poses)


def run_frames(seq, frames, config: WindowConfig = WindowConfig(), progress=None, initial=None,
               keep_inputs=False) -> dict:
    """Run the estimator over the camera frames ``frames`` (indices) of ``seq``.

    ``seq`` is a :class:`jaxvio.sim.SimSequence` or anything with the same interface:
    ``t_cam``, ``body_poses`` (ground truth ``T_wb`` per frame), ``speed_bias(j)``,
    ``frame(j)``, ``imu_segment(t0, t1)``, ``imu_noise_model()``, ``T_bc``, ``gravity``
    (e.g. :class:`jaxvio.runs.semireal.SemiRealSequence`).  The estimator starts from the
    ground-truth state of ``frames[0]``, or from ``initial = (pose, speed_bias)`` (e.g. a
    :func:`jaxvio.vio.initialization.static_initialize` state; the metrics align the estimate
    to the ground truth, so its frame may differ by a translation and a yaw); ``keep_inputs``
    as :class:`~jaxvio.vio.estimator.SlidingWindowEstimator`'s.

    The estimate evaluated is the *online* one: each frame's state right after the
    window solve that first included it (what a real-time system outputs).  Returns a
    dict of metrics (``jaxvio.evaluation.trajectory`` results), trajectories and timings.
    """
    gt = np.asarray(seq.body_poses)
    f0 = frames[0]
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, config, gravity=seq.gravity, keep_inputs=keep_inputs)
    pose0, sb0 = (gt[f0], seq.speed_bias(f0)) if initial is None else initial
    est.initialize(seq.t_cam[f0], pose0, sb0)
    times, compiled, counts = [], [], compilation_counts()
    for n, (a, b) in enumerate(zip(frames[:-1], frames[1:])):
        t0 = time.perf_counter()
        est.add_frame(seq.t_cam[b], seq.imu_segment(seq.t_cam[a], seq.t_cam[b]), *seq.frame(b))
        times.append(time.perf_counter() - t0)
        before, counts = counts, compilation_counts()
        compiled.append(counts != before)  # this frame compiled a kernel
        if progress is not None:
            progress(n + 1, len(frames) - 1, est)
    return dict(trajectory_metrics(seq, frames, np.array([f.pose for f in est.online])), estimator=est,
                frame_times=np.array(times), frame_compiled=np.array(compiled, bool))


def trajectory_metrics(seq, frames, P) -> dict:
    """ATE and RPE of the online estimate ``P`` (one pose per frame of ``frames``) against
    the ground truth of ``seq``, and the same for IMU dead reckoning from the first frame."""
    gt = np.asarray(seq.body_poses)
    f0, ref = frames[0], gt[frames]
    dr = dead_reckoning(seq, frames, gt[f0], seq.speed_bias(f0))
    span = float(seq.t_cam[frames[-1]] - seq.t_cam[f0])
    delta = 1.0 if span >= 2.0 else round(span / 2.0, 3)  # RPE over 1 s; half the run when it is short
    t = seq.t_cam[frames]
    return dict(
        seq=seq, frames=frames, estimate=P, reference=ref, dead_reckoning=dr, span=span,
        ate_se3=_eval.ate(P, ref, align="se3"), ate_4dof=_eval.ate(P, ref, align="4dof"),
        rpe_delta=delta,
        rpe=_eval.rpe(P, ref, delta=delta, unit="seconds", t=t),
        dr_ate_se3=_eval.ate(dr, ref, align="se3"), dr_ate_4dof=_eval.ate(dr, ref, align="4dof"),
        dr_rpe=_eval.rpe(dr, ref, delta=delta, unit="seconds", t=t),
    )


def scan_inputs(seq, frames, spec, observations: int | None = None, imu_samples: int | None = None):
    """``(params, state, stacked frames)`` of a compiled-step run (:mod:`jaxvio.vio.estimator.scan`)
    over the camera frames ``frames`` of ``seq``, from the ground-truth state of the first
    (``observations``, ``imu_samples``: the capacity per frame, see
    :func:`jaxvio.vio.estimator.scan.stack_frames`)."""
    gt, f0 = np.asarray(seq.body_poses), frames[0]
    params, state = _scan.start(spec, seq.imu_noise_model(), seq.T_bc, seq.gravity, seq.t_cam[f0], gt[f0],
                                seq.speed_bias(f0))
    stacked = _scan.stack_frames(seq.t_cam[f0], [(seq.t_cam[b], seq.imu_segment(seq.t_cam[a], seq.t_cam[b]),
                                                  *seq.frame(b)) for a, b in zip(frames[:-1], frames[1:])],
                                 observations=observations, imu_samples=imu_samples)
    return params, state, stacked


def scan_batch_inputs(seqs, frames, spec):
    """:func:`scan_inputs` of several sequences of the same shape (e.g. noise seeds),
    stacked along a leading batch axis for :func:`jaxvio.vio.estimator.scan.run_batch`, with
    one observation capacity for all."""
    P = _scan.round_capacity(max(len(q.frame(j)[0]) for q in seqs for j in frames[1:]))
    runs = [scan_inputs(q, frames, spec, observations=P) for q in seqs]
    return tuple(_scan.stack_runs([r[i] for r in runs]) for i in range(3))


def online_estimate(seq, frames, outputs) -> np.ndarray:
    """The online trajectory of a compiled-step run: the first frame's ground truth, then
    each frame's pose after its solve (``outputs["pose"]``)."""
    return np.concatenate([np.asarray(seq.body_poses)[frames[0]][None], np.asarray(outputs["pose"])])


def run_simulated(*, duration: float = 20.0, keyframe_every: int = 1, config: WindowConfig = WindowConfig(),
                  seed: int = 0, progress=None, **sim_kw) -> dict:
    """Run the estimator on a simulated sequence (``jaxvio.sim.simulate`` with its defaults
    unless ``sim_kw`` says otherwise); feeds every ``keyframe_every``-th camera frame
    (:func:`run_frames`).
    """
    seq = _sim.simulate(duration=duration, seed=seed, **sim_kw)
    frames = list(range(0, len(seq.t_cam), keyframe_every))
    out = run_frames(seq, frames, config, progress)
    out["description"] = f"{out['span']:.0f} s simulated"
    return out


def online_covariances(est) -> np.ndarray:
    """``(N, 15, 15)``: the marginal covariance of each online estimate after the first
    (``FrameEstimate.covariance``; NaN where there is none)."""
    none = np.full((FRAME_DIM, FRAME_DIM), np.nan)
    return np.array([none if f.covariance is None else f.covariance for f in est.online[1:]])


def write_frames(result, path) -> None:
    """One CSV row per processed frame (every frame after the first): its time ``t`` [s],
    the wall time of its ``add_frame`` call ``frame_time`` [s], the estimator's
    per-frame diagnostics (:meth:`jaxvio.vio.estimator.Diagnostics.per_frame`: status,
    iterations, initial and final cost, solve time, active landmarks, keyframe decision),
    ``compiled``, 1 where the frame compiled a kernel, and the online estimate's standard
    deviations from its marginal covariance: ``sigma_px … sigma_pz`` [m] (world frame) and
    ``sigma_thx … sigma_thz`` [rad] (body frame, right perturbation); NaN without one."""
    seq, frames = result["seq"], result["frames"]
    sigma = np.sqrt(np.diagonal(online_covariances(result["estimator"]), axis1=1, axis2=2)[:, DX_POSE])
    names = [f"sigma_{q}{a}" for q in ("p", "th") for a in "xyz"]
    cols = dict(t=np.asarray(seq.t_cam)[frames[1:]], frame_time=result["frame_times"],
                **result["estimator"].diagnostics.per_frame(), compiled=result["frame_compiled"],
                **dict(zip(names, sigma.T)))
    np.savetxt(path, np.column_stack([np.asarray(v, np.float64) for v in cols.values()]), delimiter=",",
               header=",".join(cols), comments="", fmt="%.12g")


def timings(result) -> dict:
    """Step and frame times [s] of a run (``solve_*``: the compiled estimator step,
    ``Diagnostics.solve_times``; ``frame_*``: the whole ``add_frame`` call): medians and
    90th percentiles after the first full window (short runs: after the first frame), the
    compile time (first step minus a warm one) and the slowest later frame.  Real time: the frames during which no kernel compiled
    (``frame_compiled``, from :func:`jaxvio.vio.estimator.compilation_counts`) took
    ``after_compilation`` seconds for ``after_compilation_data`` seconds of data; their
    ratio is ``realtime_factor`` (> 1: faster than real time); ``frame_median_quiet`` and
    ``frame_p99`` are their median and 99th percentile."""
    est, seq, frames = result["estimator"], result["seq"], result["frames"]
    ft = result["frame_times"]
    st = np.array(est.diagnostics.solve_times)
    warm = st[est.F:] if st.size > est.F else (st[1:] if st.size > 1 else st)
    ft_warm = ft[est.F:] if ft.size > est.F else ft
    quiet = ~result["frame_compiled"]
    dt = np.diff(np.asarray(seq.t_cam)[frames])
    busy, data = float(ft[quiet].sum()), float(dt[quiet].sum())
    return dict(
        solve_median=float(np.median(warm)), solve_p90=float(np.percentile(warm, 90)),
        frame_median=float(np.median(ft_warm)), compile=float(st[0] - np.median(warm)),
        slowest_later_frame=float(ft[1:].max(initial=0.0)),
        lm_iterations_median=float(np.median(est.diagnostics.iterations)),
        total=float(ft.sum()),
        frames_compiling=int((~quiet).sum()), compiling=float(ft[~quiet].sum()),
        frame_median_quiet=float(np.median(ft[quiet])) if quiet.any() else float("nan"),
        frame_p99=float(np.percentile(ft[quiet], 99)) if quiet.any() else float("nan"),
        after_compilation=busy, after_compilation_data=data,
        realtime_factor=data / busy if busy > 0 else float("nan"),
    )


def plot(result, path) -> Path:
    from ..evaluation import plotting

    P, R, D = result["estimate"], result["reference"], result["dead_reckoning"]
    series = {"ground truth": (R[:, 0], R[:, 1]), "jaxvio VIO": (P[:, 0], P[:, 1])}
    # dead reckoning leaves the picture within seconds; show its first few seconds only
    lim = 3.0 * (np.ptp(R[:, :2]) + 1.0)
    keep = np.all(np.abs(D[:, :2] - R[:, :2].mean(0)) < lim, axis=1)
    n = int(np.argmin(keep)) if not keep.all() else len(keep)
    series["IMU dead reckoning"] = (D[:n, 0], D[:n, 1])
    return plotting.line_plot(path, series, title="Estimated vs true trajectory (top view)", xlabel="x [m]",
                              ylabel="y [m]", equal=True)


def report(result, echo=print) -> None:
    est = result["estimator"]
    ft = result["frame_times"]
    desc = result.get("description") or f"{result['span']:.0f} s simulated"
    echo(f"sequence: {desc}, {len(ft)} frames after the first; "
         f"window: {est.F} keyframes, up to {est.M} landmarks; non-keyframes dropped: {est.diagnostics.dropped}; "
         f"landmarks removed by the reprojection gate: {est.diagnostics.landmarks_removed}")
    init = result.get("initialization", "first ground-truth state (pose, velocity, biases)")
    echo(f"initialization: {init}; alignment for ATE: 4-DoF "
         "(translation + yaw, the unobservable directions of VIO) and SE(3)")
    d = f"{result['rpe_delta']:g} s"
    echo(f"| trajectory | ATE RMSE SE(3) [m] | ATE RMSE 4-DoF [m] | ATE max 4-DoF [m] | RPE {d} trans. RMSE [m] | "
         f"RPE {d} rot. RMSE [deg] |")
    echo("|---|---|---|---|---|---|")
    for name, a, a4, r in (("jaxvio VIO", result["ate_se3"], result["ate_4dof"], result["rpe"]),
                           ("IMU dead reckoning", result["dr_ate_se3"], result["dr_ate_4dof"], result["dr_rpe"])):
        echo(f"| {name} | {a.rmse:.4f} | {a4.rmse:.4f} | {a4.max:.4f} | {r.trans.rmse:.4f} | {r.rot.rmse:.4f} |")
    ratio = result["dr_ate_4dof"].rmse / max(result["ate_4dof"].rmse, 1e-300)
    echo(f"VIO is {ratio:.0f}x better than dead reckoning (ATE RMSE, 4-DoF alignment: translation + yaw).")
    if "initialization" not in result and est.cfg.covariance:  # started at the truth: one world frame
        e = _consistency.nees(result["estimate"][1:], result["reference"][1:], online_covariances(est))
        echo(f"covariance: mean NEES of this run, position {np.nanmean(e['position']):.2f}, orientation "
             f"{np.nanmean(e['orientation']):.2f} (3 each if consistent; `jaxvio bench nees` averages 20 runs)")
    tm = timings(result)
    echo(f"estimator step after compilation (one compiled call per frame: window solve, gates, marginalization, "
         f"bookkeeping): median {1e3 * tm['solve_median']:.1f} ms, 90th percentile {1e3 * tm['solve_p90']:.1f} ms "
         f"({tm['lm_iterations_median']:.0f} LM iterations, Schur complement on the inverse depths); whole frame "
         f"incl. the input checks: median {1e3 * tm['frame_median']:.1f} ms")
    echo(f"compile time: estimator step {tm['compile']:.1f} s (first step minus a warm one); slowest later frame "
         f"{tm['slowest_later_frame']:.1f} s; {tm['frames_compiling']} frame(s) compiled a kernel, "
         f"{tm['compiling']:.1f} s in all")
    if tm["frames_compiling"] == len(ft):
        echo("after compilation: every frame compiled a kernel (too short a run to time without)")
        return
    echo(f"after compilation: the other {len(ft) - tm['frames_compiling']} frames took {tm['after_compilation']:.1f} s "
         f"for {tm['after_compilation_data']:.1f} s of data, {tm['realtime_factor']:.2f}x real time; frame median "
         f"{1e3 * tm['frame_median_quiet']:.1f} ms, 99th percentile {1e3 * tm['frame_p99']:.1f} ms")
