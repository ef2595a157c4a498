"""The ``jaxvio`` command line.  ``jaxvio --help`` lists the commands."""

from __future__ import annotations

import argparse
import sys
import time


def _demo(args) -> int:
    from . import curve_fit

    t0 = time.perf_counter()
    print("jaxvio demo: the least-squares core on the lecture's curve-fitting homework")
    curve_fit.run(args.out, seed=args.seed)
    print(f"\ndone in {time.perf_counter() - t0:.1f} s; outputs in {args.out}/")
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
    runpy.run_path(str(script), run_name="__main__")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxvio", description="jaxvio: a JAX back end for visual-inertial odometry")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    d = sub.add_parser("demo", help="run the built-in demo (no arguments needed)")
    d.add_argument("--out", default="jaxvio_out", help="output folder for plots (default: jaxvio_out)")
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=_demo)
    f = sub.add_parser("fit", help="the curve-fitting homework: every solver and damping strategy")
    f.add_argument("--out", default="jaxvio_out")
    f.add_argument("--seed", type=int, default=0)
    f.set_defaults(func=_fit)
    c = sub.add_parser("check", help="check every built-in analytic Jacobian against jax.jacfwd")
    c.add_argument("--seed", type=int, default=0)
    c.set_defaults(func=_check)
    b = sub.add_parser("bench", help="run a benchmark script from scripts/ (source checkout)")
    b.add_argument("which", choices=["nist"], help="which benchmark")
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
