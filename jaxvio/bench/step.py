"""The estimator's compiled step driven frame by frame and as a ``lax.scan``, in one process.

    OPENBLAS_NUM_THREADS=1 jaxvio bench step [--duration 20] [--seeds 16] [--mc-duration 5]

1. The demo's sequence (standard, seed 0) through the class
   (``SlidingWindowEstimator.add_frame`` per frame, one call of the compiled step each,
   ``jaxvio.runs.vio_run.run_frames``) and through the step as a ``lax.scan`` in chunks
   (``jaxvio.vio.estimator.scan.run``):
   compile time, wall time after compilation, the real-time factor (seconds of data per
   second of wall time), the share of frames with the same keyframe decision, and ATE.
2. Monte Carlo: ``--seeds`` noise seeds of a ``--mc-duration`` s sequence in one compiled
   call per chunk (``scan.run_batch``, ``lax.map`` over the runs) against the same
   runs one at a time (``scan.run``, warm), frames per second.

The load average is printed before and after: compare figures only from an idle machine.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from ..runs import vio_run as runs
from .. import sim
from ..vio.estimator import StepSpec, WindowConfig
from ..vio.estimator import scan

from .common import load_average


def _timed(f, *a, **kw):
    """``(f(*a, **kw), its wall time [s])``, waiting for JAX's result."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*a, **kw))
    return out, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench step", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--mc-duration", type=float, default=5.0)
    ap.add_argument("--chunk", type=int, default=50)
    a = ap.parse_args(argv)
    cfg = WindowConfig()
    print(f"load average before: {load_average().short('cores')}")

    seq = sim.simulate(duration=a.duration, seed=0)
    frames = list(range(len(seq.t_cam)))
    ref = runs.run_frames(seq, frames, cfg)
    tm = runs.timings(ref)
    spec = StepSpec.create(cfg, seq.imu_noise_model())
    inputs = runs.scan_inputs(seq, frames, spec)
    (_, out), first = _timed(scan.run, spec, *inputs, chunk=a.chunk)
    (_, out), warm = _timed(scan.run, spec, *inputs, chunk=a.chunk)
    span = float(seq.t_cam[-1] - seq.t_cam[0])
    m = runs.trajectory_metrics(seq, frames, runs.online_estimate(seq, frames, out))
    same = float(np.mean(out["keyframe"] == ref["estimator"].diagnostics.per_frame()["keyframe"]))
    n = len(frames) - 1
    print(f"\n{a.duration:g} s standard sequence, {n} frames; the same {100 * same:.1f} % keyframe decisions\n")
    print("| estimator | compile [s] | after compilation [s] | real-time factor | per frame [ms] | ATE 4-DoF [m] |")
    print("|---|---:|---:|---:|---:|---:|")
    print(f"| add_frame loop | {tm['compiling']:.1f} ({tm['frames_compiling']} frames) | {tm['after_compilation']:.1f} "
          f"| {tm['realtime_factor']:.2f} | {1e3 * tm['frame_median_quiet']:.1f} (median) | "
          f"{ref['ate_4dof'].rmse:.4f} |")
    print(f"| compiled step (scan) | {first - warm:.1f} | {warm:.1f} | {span / warm:.2f} | {1e3 * warm / n:.1f} (mean) "
          f"| {m['ate_4dof'].rmse:.4f} |")

    B = a.seeds
    seqs = [sim.simulate(duration=a.mc_duration, seed=s) for s in range(B)]
    mc_frames = list(range(len(seqs[0].t_cam)))
    batch = runs.scan_batch_inputs(seqs, mc_frames, spec)
    singles_in = [runs.scan_inputs(q, mc_frames, spec, observations=batch[2].ids.shape[-1]) for q in seqs]
    scan.run(spec, *singles_in[0], chunk=a.chunk)  # compile (all runs have the batch's shapes)
    singles, one_by_one = _timed(lambda: [scan.run(spec, *r, chunk=a.chunk)[1] for r in singles_in])
    (_, outs), b_first = _timed(scan.run_batch, spec, *batch, chunk=a.chunk)
    (_, outs), b_warm = _timed(scan.run_batch, spec, *batch, chunk=a.chunk)
    same = sum(np.array_equal(outs["keyframe"][b], o["keyframe"]) and np.allclose(outs["pose"][b], o["pose"], atol=1e-6)
               for b, o in enumerate(singles))
    nf = B * (len(mc_frames) - 1)
    ates = [runs.trajectory_metrics(q, mc_frames, runs.online_estimate(q, mc_frames, jax.tree_util.tree_map(
        lambda x: x[b], outs)))["ate_4dof"].rmse for b, q in enumerate(seqs)]
    print(f"\nMonte Carlo: {B} seeds of {a.mc_duration:g} s ({nf} frames); ATE 4-DoF mean {np.mean(ates):.4f} m, "
          f"max {np.max(ates):.4f} m\n")
    print("| runs | compile [s] | wall [s] | frames/s | speed-up | runs equal to the single ones |")
    print("|---|---:|---:|---:|---:|---:|")
    print(f"| one at a time (scan.run) | - | {one_by_one:.1f} | {nf / one_by_one:.0f} | 1.00 | - |")
    print(f"| batched (scan.run_batch, lax.map) | {b_first - b_warm:.1f} | {b_warm:.1f} | {nf / b_warm:.0f} | "
          f"{one_by_one / b_warm:.2f} | {same}/{B} |")
    print(f"\nload average after: {load_average().short('cores')}")


if __name__ == "__main__":
    main()
