"""The ``jaxvio`` command line.  ``jaxvio --help`` lists the commands."""

from __future__ import annotations

import argparse
import sys
import time


def _progress(every_s: float = 5.0):
    """A progress line every ``every_s`` seconds of wall time (and at the end)."""
    state = {"t": time.perf_counter()}

    def show(i, n, est):
        now = time.perf_counter()
        if now - state["t"] >= every_s or i == n:
            state["t"] = now
            print(f"  frame {i}/{n}  t = {est.online[-1].t:5.2f} s  keyframes in window {est.n}  "
                  f"landmarks {int(est.lm_active.sum())}", flush=True)

    return show


def _demo(args) -> int:
    from pathlib import Path

    from . import demo
    from .window import WindowConfig

    if not args.duration > 0:
        raise ValueError(f"--duration must be positive, got {args.duration}")
    t0 = time.perf_counter()
    cfg = WindowConfig() if args.iterations is None else WindowConfig(max_iterations=args.iterations)
    print(f"jaxvio demo: sliding-window VIO on the standard simulated sequence ({args.duration:g} s, "
          f"seed {args.seed}, default noise: 1 px, course IMU densities), window {cfg.window_size} + 1 keyframes")
    r = demo.run_simulated(duration=args.duration, seed=args.seed, config=cfg, progress=_progress())
    print()
    demo.report(r)
    out = Path(args.out)
    path = demo.plot(r, out / "trajectory.png")
    print(f"plot written to {path} (blue: ground truth, red: jaxvio VIO, green: IMU dead reckoning)")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def _fit(args) -> int:
    from . import curve_fit

    curve_fit.run(args.out, seed=args.seed)
    return 0


def _check(args) -> int:
    from . import jacobian_suite

    ok = jacobian_suite.run(echo=print, seed=args.seed)
    return 0 if ok else 1


def _bench(args) -> int:
    import runpy
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "scripts" / f"bench_{args.which}.py"
    if not script.exists():
        print(f"error: benchmark script {script} not found (benchmarks run from a source checkout)", file=sys.stderr)
        return 2
    sys.argv = [str(script)]
    sys.path.insert(0, str(script.parent))  # scripts import each other (bench_batch uses bench_window)
    runpy.run_path(str(script), run_name="__main__")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxvio", description="jaxvio: a JAX back end for visual-inertial odometry")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    d = sub.add_parser("demo", help="sliding-window VIO on the built-in simulated sequence (no arguments needed)")
    d.add_argument("--out", default="jaxvio_out", help="output folder for the plot (default: jaxvio_out)")
    d.add_argument("--seed", type=int, default=0, help="noise and landmark seed of the sequence (default 0)")
    d.add_argument("--duration", type=float, default=20.0, help="sequence length [s] (default 20)")
    d.add_argument("--iterations", type=int, default=None,
                   help="LM iterations per window solve (default: WindowConfig's, 10)")
    d.set_defaults(func=_demo)
    f = sub.add_parser("fit", help="the curve-fitting homework: every solver and damping strategy")
    f.add_argument("--out", default="jaxvio_out")
    f.add_argument("--seed", type=int, default=0)
    f.set_defaults(func=_fit)
    c = sub.add_parser("check", help="check every built-in analytic Jacobian against jax.jacfwd")
    c.add_argument("--seed", type=int, default=0)
    c.set_defaults(func=_check)
    b = sub.add_parser("bench", help="run a benchmark script from scripts/ (source checkout)")
    b.add_argument("which", choices=["nist", "curve", "imu", "window", "batch", "bal"],
                   help="which benchmark (scripts/bench_<which>.py; GTSAM / scipy peers need the bench extra)")
    b.set_defaults(func=_bench)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError, FileNotFoundError) as e:
        print(f"jaxvio {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
