"""Run the sliding-window VIO on the standard simulated sequence and print ATE/RPE.

    python scripts/run_vio_sim.py [--duration 20] [--iterations 20] [--seed 0]
                                  [--keyframe-parallax-px 10] [--plot out.png]

Work in progress (issue 4): initialized from the first ground-truth state, with a
prior on its position, yaw, tilt and velocity.  Prints the same table as the
estimator's report (jaxvio.demo.report), with IMU-only dead reckoning beside it.
"""

from __future__ import annotations

import argparse
import time

import jaxvio  # noqa: F401
from jaxvio import demo
from jaxvio.window import WindowConfig


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keyframe-parallax-px", type=float, default=None,
                    help="drop the second-newest frame below this parallax (MARGIN_SECOND_NEW); default: keep all")
    ap.add_argument("--plot", default=None, help="write a top-view plot here")
    a = ap.parse_args()
    cfg = WindowConfig(prior_tilt_sigma=1e-3, prior_velocity_sigma=1e-2, max_iterations=a.iterations,
                       keyframe_parallax=None if a.keyframe_parallax_px is None else a.keyframe_parallax_px / 460.0)

    def progress(i, n, est):
        if i % 50 == 0 or i == n:
            print(f"  frame {i}/{n}", flush=True)

    t0 = time.perf_counter()
    r = demo.run_simulated(duration=a.duration, config=cfg, seed=a.seed, progress=progress)
    demo.report(r)
    print(f"total {time.perf_counter() - t0:.1f} s")
    if a.plot:
        print("plot:", demo.plot(r, a.plot))


if __name__ == "__main__":
    main()
