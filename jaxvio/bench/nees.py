"""Consistency of the VIO's covariance: NEES over Monte Carlo runs of the standard sequence.

    jaxvio bench nees [--runs 20] [--duration 20] [--batch] [--plot nees.png] [--chi2 Q | off] [--fej]

Each run is one noise seed (0, 1, …) of the standard simulated sequence, through the
compiled estimator step (``jaxvio.vio.estimator.scan``, the same estimator as ``jaxvio
demo``), started from the first ground-truth state.  Every frame's online estimate comes
with its marginal covariance (``WindowConfig.covariance``, :mod:`jaxvio.vio.covariance`).
The error against ground truth is taken in the estimator's own world frame (no
alignment: the gauge prior holds the first frame at the truth), and its NEES
(:mod:`jaxvio.evaluation.consistency`) is averaged over the runs at each frame.  A
consistent estimator keeps that average inside the χ²(runs · dof) / runs band at 95 %;
above it, the covariance is too small for the errors it has (over-confident).

Printed: one row per run (mean NEES of position, orientation, pose; ATE 4-DoF), then the
average NEES's mean and median over the frames and the fraction of frames inside the
band.  ``--plot`` draws the averaged NEES against time with the band.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from .. import sim
from . import common
from ..evaluation import consistency
from ..runs import vio_run as runs
from ..vio.estimator import StepSpec, WindowConfig, scan

_DOF = {"position": 3, "orientation": 3, "pose": 6}


def _runs(n_runs, duration, cfg, batch):
    """``[(seq, frames, outputs)]`` of the runs (seeds ``0 … n_runs − 1``)."""
    seqs = [sim.simulate(duration=duration, seed=s) for s in range(n_runs)]
    frames = list(range(len(seqs[0].t_cam)))
    spec = StepSpec.create(cfg, seqs[0].imu_noise_model())
    if batch:
        _, outs = scan.run_batch(spec, *runs.scan_batch_inputs(seqs, frames, spec))
        return [(q, frames, {k: v[b] for k, v in outs.items() if k in ("pose", "covariance")})
                for b, q in enumerate(seqs)]
    done = []
    for q in seqs:
        _, out = scan.run(spec, *runs.scan_inputs(q, frames, spec))
        done.append((q, frames, out))
    return done


def _plot(path, t, averages, n_runs):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(averages), 1, figsize=(8, 2.4 * len(averages)), sharex=True)
    for ax, (key, avg) in zip(axes, averages.items()):
        lo, hi = consistency.average_nees_interval(_DOF[key], n_runs)
        ax.semilogy(t, avg, lw=1, label=f"average NEES over {n_runs} runs")
        ax.axhline(_DOF[key], color="k", lw=0.8, label=f"dof = {_DOF[key]}")
        ax.axhspan(lo, hi, color="g", alpha=0.2, label="95 % band")
        ax.set_ylabel(key)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"\nplot: {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench nees", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=20, help="Monte Carlo runs (noise seeds 0 … runs − 1)")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--batch", action="store_true", help="all runs in one compiled call (lax.map over the runs)")
    ap.add_argument("--plot", default=None, help="save the averaged NEES against time to this image")
    common.add_estimator_options(ap)
    a = ap.parse_args(argv)
    if a.runs < 10:
        raise SystemExit("--runs must be at least 10 (the band of the average NEES needs runs · 3 >= 30)")
    cfg = WindowConfig(**common.estimator_options(a))
    print(f"standard sequence, {a.duration:g} s, default noise, WindowConfig with FEJ {cfg.fej}, landmark handoff "
          f"{cfg.landmark_handoff} and chi-square gate {cfg.outlier_chi2}; {a.runs} runs (seeds 0-{a.runs - 1})"
          f"{', batched' if a.batch else ''}\n")
    t0 = time.perf_counter()
    done = _runs(a.runs, a.duration, cfg, a.batch)
    wall = time.perf_counter() - t0
    print("| seed | NEES position | NEES orientation | NEES pose | ATE 4-DoF [m] |")
    print("|---:|---:|---:|---:|---:|")
    per_run = {k: [] for k in _DOF}
    for seed, (q, frames, out) in enumerate(done):
        truth = np.asarray(q.body_poses)[frames[1:]]
        e = consistency.nees(np.asarray(out["pose"]), truth, np.asarray(out["covariance"]))
        for k in _DOF:
            per_run[k].append(e[k])
        ate = runs.trajectory_metrics(q, frames, runs.online_estimate(q, frames, out))["ate_4dof"].rmse
        print(f"| {seed} | {np.nanmean(e['position']):.2f} | {np.nanmean(e['orientation']):.2f} | "
              f"{np.nanmean(e['pose']):.2f} | {ate:.4f} |")
    t = np.asarray(done[0][0].t_cam)[done[0][1][1:]]
    averages = {k: np.mean(np.stack(v), axis=0) for k, v in per_run.items()}
    print(f"\naverage NEES over the {a.runs} runs, frame by frame ({len(t)} frames; wall {wall:.0f} s with compile):\n")
    print("| quantity | dof | mean over frames | median | frames inside the 95 % band | band | above it |")
    print("|---|---:|---:|---:|---:|---|---:|")
    for k, avg in averages.items():
        lo, hi = consistency.average_nees_interval(_DOF[k], a.runs)
        finite = np.isfinite(avg)
        inside = np.mean((avg[finite] >= lo) & (avg[finite] <= hi))
        above = np.mean(avg[finite] > hi)
        print(f"| {k} | {_DOF[k]} | {np.mean(avg[finite]):.2f} | {np.median(avg[finite]):.2f} | {100 * inside:.0f} % | "
              f"[{lo:.2f}, {hi:.2f}] | {100 * above:.0f} % |")
    if not np.all(np.isfinite(np.stack(per_run["pose"]))):
        print(f"\n{int(np.sum(~np.isfinite(np.stack(per_run['pose']))))} frame estimates had no covariance (NaN)")
    if a.plot:
        _plot(a.plot, t, averages, a.runs)
