"""Semi-real VIO on EuRoC: real IMU + ground truth, synthetic features (``jaxvio.runs.semireal``).

    jaxvio bench euroc [--data DIR] [--only V1_02_segment V1_01_easy] [--from-motion] [--tum]
                       [--static] [--seed 0] [--iterations 10] [--ftol 1e-4]

(``python scripts/run_euroc.py`` is the same entry point.)

Runs :func:`jaxvio.runs.semireal.run_sequence` (default ``WindowConfig``, IMU noise of the
shipped ``imu0_sensor.yaml``, 20 Hz frames on the ground-truth times, features
synthesized from the ground-truth camera poses: 1 px, up to 150 tracks, mean track 20
frames) on the full 40 s ``V1_02_segment`` and the whole ``V1_01_easy`` stream of the
project's shared data (``shared/data/euroc``, not in a fresh clone: ``--data``, the
environment variable ``JAXVIO_SHARED_DATA``, or ``shared/data`` beside or inside the
working directory or the checkout), and prints a
Markdown table: ATE RMSE after 4-DoF and SE(3) alignment, RPE over 1 s, IMU-only dead
reckoning from the same ground-truth state, the median window-solve time.

``--from-motion`` adds runs that start at the first frame with ground-truth speed
> 0.1 m/s (both sequences begin with ~4 s standing still, where the estimator has no
parallax and is IMU-only); ``--tum`` adds ``V1_01_easy`` with ASL's original 200 Hz
pose-only ground truth (``groundtruth_tum.txt``: velocity by finite differences, zero
initial biases) instead of RPNG's recomputed 20 Hz full state.  ``--static`` adds, for
every run from the first frame, the same run started without ground truth
(``init="static"``: the first frame's state from a second of IMU at rest).

Then, per ground truth, the checks of where IMU and ground truth disagree: gaps in the
ground-truth stamps, the gravity vector measured while standing still
(``R_wb (ã − b_a)`` averaged), the time offset between gyroscope and ground-truth
rotation (the shift that best matches the gyro to finite differences of the
ground-truth quaternions), and the biases the estimator finds against the ground
truth's.  Takes several minutes (V1_01_easy has 2895 frames).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import jax
import numpy as np

from ..datasets import sequence
from ..lie import so3
from ..lie.interpolation import interpolate_poses, interpolate_rows
from ..runs import semireal, semireal_features
from ..vio.estimator import WindowConfig

#: the source checkout this package sits in (when it does)
ROOT = Path(__file__).resolve().parents[2]
_log = jax.jit(so3.log)
_relative = jax.jit(lambda a, b: so3.mul(so3.conj(a), b))  # q_a* ⊗ q_b per row
_rotate = jax.jit(so3.rotate)


def default_data() -> Path:
    candidates = (os.environ.get("JAXVIO_SHARED_DATA"), Path.cwd().parent / "shared" / "data",
                  Path.cwd() / "shared" / "data", ROOT.parent / "shared" / "data", ROOT / "shared" / "data")
    for c in candidates:
        if c and (Path(c) / "euroc").is_dir():
            return Path(c) / "euroc"
    return ROOT.parent / "shared" / "data" / "euroc"


# ----------------------------------------------------------------------------- checks


def gravity_at_rest(seq, t_max: float = 3.0, speed: float = 0.02) -> dict:
    """``g`` measured by the accelerometer while the ground truth stands still:
    mean of ``R_wb (ã − b_a)`` over the IMU samples of the rest period."""
    gt = seq.groundtruth
    v = gt.v if gt.v is not None else np.gradient(gt.p, gt.t, axis=0)
    still = (gt.t < gt.t[0] + t_max) & (np.linalg.norm(v, axis=1) < speed)
    if still.sum() < 5:
        return {"n": int(still.sum())}
    lo, hi = gt.t[still][0], gt.t[still][-1]
    sel = (seq.imu.t >= lo) & (seq.imu.t <= hi)
    t = seq.imu.t[sel]
    q = interpolate_poses(gt.t, gt.poses, t)[:, 3:]
    ba = interpolate_rows(gt.t, gt.bias_acc, t) if gt.bias_acc is not None else np.zeros((t.size, 3))
    g = np.asarray(_rotate(q, seq.imu.acc[sel] - ba)).mean(axis=0)
    return {"n": int(t.size), "span": (float(lo), float(hi)), "g": g, "norm": float(np.linalg.norm(g)),
            "horizontal": float(np.linalg.norm(g[:2])),
            "tilt_deg": float(np.degrees(np.arctan2(np.linalg.norm(g[:2]), g[2])))}


def gyro_time_offset(seq, max_offset: float = 0.03, step: float = 2.5e-4) -> dict:
    """Shift ``δ`` [s] (IMU time = ground-truth time + δ) that best matches the mean gyro
    rate over each ground-truth interval to ``Log(q_k* q_{k+1}) / Δt`` (rotation rate of
    the ground truth, body frame), gyro bias from the ground truth (for a pose-only
    ground truth, the constant bias that fits best at each shift)."""
    gt, imu = seq.groundtruth, seq.imu
    q = gt.q / np.linalg.norm(gt.q, axis=1, keepdims=True)
    dt = np.diff(gt.t)
    w_gt = np.asarray(_log(_relative(q[:-1], q[1:]))) / dt[:, None]
    fit_bias = gt.bias_gyro is None  # pose-only ground truth: fit a constant gyro bias at each shift
    bg = np.zeros((dt.size, 3)) if fit_bias else 0.5 * (gt.bias_gyro[:-1] + gt.bias_gyro[1:])
    # cumulative integral of the gyro (trapezoid), for interval means at any shift
    C = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (imu.gyro[1:] + imu.gyro[:-1]) * np.diff(imu.t)[:, None], 0)])
    offsets = np.arange(-max_offset, max_offset + step / 2, step)
    ok = (gt.t[:-1] - max_offset > imu.t[0]) & (gt.t[1:] + max_offset < imu.t[-1])
    rms = []
    for d in offsets:
        mean_rate = (interpolate_rows(imu.t, C, gt.t[1:][ok] + d) - interpolate_rows(imu.t, C, gt.t[:-1][ok] + d)) / dt[ok, None]
        e = mean_rate - bg[ok] - w_gt[ok]
        if fit_bias:
            e = e - e.mean(axis=0)
        rms.append(np.sqrt(np.mean(np.sum(e**2, axis=1))))
    rms = np.array(rms)
    k = int(np.argmin(rms))
    return {"offset_ms": float(1e3 * offsets[k]), "rms_at_best": float(rms[k]),
            "rms_at_zero": float(rms[np.argmin(np.abs(offsets))])}


# ----------------------------------------------------------------------------- runs


def runs(data: Path, only, from_motion: bool, tum: bool, static: bool = False):
    out = []
    for name in only:
        gts = [None] + (["groundtruth_tum.txt"] if tum and name == "V1_01_easy" else [])
        for gt in gts:
            starts = [0.0] + (["motion"] if from_motion else [])
            for start in starts:
                out.append((name, gt, start, "groundtruth"))
                if static and start == 0.0:
                    out.append((name, gt, start, "static"))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench euroc", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=default_data())
    ap.add_argument("--only", nargs="+", default=["V1_02_segment", "V1_01_easy"])
    ap.add_argument("--from-motion", action="store_true")
    ap.add_argument("--tum", action="store_true")
    ap.add_argument("--static", action="store_true", help="also start each first-frame run from the IMU at rest")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=WindowConfig().max_iterations)
    ap.add_argument("--ftol", type=float, default=WindowConfig().ftol,
                    help="relative decrease that ends a window solve (WindowConfig.ftol)")
    a = ap.parse_args(argv)
    if not a.data.is_dir():
        raise SystemExit(f"EuRoC data not found at {a.data} (set --data or JAXVIO_SHARED_DATA)")
    cfg = WindowConfig(max_iterations=a.iterations, ftol=a.ftol)
    fd = semireal_features.FEATURE_DEFAULTS
    print(f"semi-real VIO: real EuRoC IMU, synthetic features (seed {a.seed}, {fd['pixel_noise_px']:g} px, "
          f"<= {fd['max_features']} tracks, mean track {fd['mean_track_length']:g} frames); "
          f"window {cfg.window_size} + 1, "
          f"at most {cfg.max_iterations} LM iterations (ftol {cfg.ftol:g}); IMU noise of imu0_sensor.yaml\n", flush=True)
    header = ("| sequence | ground truth | start | init | frames | span [s] | ATE 4-DoF [m] | ATE SE(3) [m] | "
              "RPE 1 s trans. [m] | RPE 1 s rot. [deg] | dead reckoning ATE 4-DoF [m] | ratio | solve median [ms] | "
              "wall [s] |")
    rows, results = [], []
    for name, gt_file, start, init in runs(a.data, a.only, a.from_motion, a.tum, a.static):
        seq = sequence.load_sequence(a.data / name, groundtruth=gt_file)
        t0 = time.perf_counter()
        r = semireal.run_sequence(seq, config=cfg, seed=a.seed, start=start, init=init)
        est = r["estimator"]
        st = np.asarray(est.diagnostics.solve_times[est.F:])
        where = start if isinstance(start, str) else f"{r['seq'].t_cam[0]:.2f} s"
        row = (f"| {name} | {Path(seq.groundtruth.path).name} | {where} | {init} | "
               f"{len(r['frames'])} | {r['span']:.1f} | {r['ate_4dof'].rmse:.4f} | {r['ate_se3'].rmse:.4f} | "
               f"{r['rpe'].trans.rmse:.4f} | {r['rpe'].rot.rmse:.3f} | {r['dr_ate_4dof'].rmse:.2f} | "
               f"{r['dr_ate_4dof'].rmse / r['ate_4dof'].rmse:.0f}x | {1e3 * np.median(st):.1f} | "
               f"{time.perf_counter() - t0:.0f} |")
        if not rows:
            print(header)
            print("|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        rows.append(row)
        results.append((name, seq, r))
        print(row, flush=True)

    print("\n## Where the IMU and the ground truth disagree\n")
    seen = set()
    for name, seq, r in results:
        b = r["bias"]
        print(f"### {name}, ground truth {Path(seq.groundtruth.path).name}, start {r['frame_info']['start']}")
        fi = r["frame_info"]
        print(f"* ground truth {fi['gt_rate_hz']:.1f} Hz; gaps > {1e3 * fi['max_gt_gap']:.0f} ms: {fi['n_gt_gaps']}; "
              f"frames dropped in gaps: {fi['in_gt_gaps']}, outside the IMU / ground-truth spans: {fi['outside']}")
        print(f"* initialization: {r['initialization']}")
        print(f"* biases at the last frame, estimate vs ground truth ({b['source']}): "
              f"b_a {np.round(b['acc_est_final'], 4).tolist()} vs {np.round(b['acc_gt_final'], 4).tolist()} m/s^2, "
              f"b_g {np.round(b['gyro_est_final'], 5).tolist()} vs {np.round(b['gyro_gt_final'], 5).tolist()} rad/s; "
              f"RMS difference over the second half: b_a {b['acc_rmse_second_half']:.4f} m/s^2, "
              f"b_g {b['gyro_rmse_second_half']:.5f} rad/s")
        key = seq.groundtruth.path
        if key in seen:
            print()
            continue
        seen.add(key)
        g = gravity_at_rest(seq)
        if "g" in g:
            print(f"* gravity at rest ({g['span'][0]:.2f}-{g['span'][1]:.2f} s, {g['n']} IMU samples, ground-truth "
                  f"orientation and b_a): |g| = {g['norm']:.4f} m/s^2 (jaxvio uses 9.81), horizontal residual "
                  f"{g['horizontal']:.4f} m/s^2 = {g['tilt_deg']:.3f} deg of tilt")
        o = gyro_time_offset(seq)
        print(f"* gyro vs ground-truth rotation rate: best time offset {o['offset_ms']:+.2f} ms (RMS "
              f"{o['rms_at_best']:.4f} rad/s there, {o['rms_at_zero']:.4f} rad/s at 0)\n")

