"""The ``jaxvio`` command line.  ``jaxvio --help`` lists the commands."""

from __future__ import annotations

import argparse
import sys
import time

from .bench.options import CHI2_HELP, chi2_threshold

_DEFAULT = object()  # an option left at WindowConfig's default


def _progress(every_s: float = 5.0, file=None):
    """The ``progress(n_done, n_total, estimator)`` callback of ``runs.run_frames`` and
    ``semireal.run_sequence``.

    On a terminal, a tqdm bar on stderr (``file``): frames done / total, the rate,
    the time left, the sequence time, the keyframes in the window and the active
    landmarks.  Where stderr is not a terminal (a log), the same as a line every
    ``every_s`` seconds.  The clock starts at the first call (after the first frame,
    which may compile).  At the end, one line ``frame n/n ...`` on stdout.
    """
    from tqdm import tqdm

    file = sys.stderr if file is None else file
    state = {"bar": None, "start": None, "line": None}

    def show(i, n, est):
        info = f"t = {est.online[-1].t:5.2f} s  keyframes in window {est.n}  landmarks {est.diagnostics.active_landmarks[-1]}"
        now = time.perf_counter()
        if state["start"] is None:
            state["start"] = state["line"] = now
            if getattr(file, "isatty", lambda: False)():
                state["bar"] = tqdm(total=n, unit="frame", file=file, dynamic_ncols=True, leave=False)
        bar = state["bar"]
        if bar is not None:
            bar.set_postfix_str(info, refresh=False)
            bar.update(i - bar.n)
        elif i < n and now - state["line"] >= every_s:
            state["line"] = now
            meter = tqdm.format_meter(i, n, now - state["start"], unit=" frames",
                                      bar_format="  frame {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}]")
            print(f"{meter}  {info}", file=file, flush=True)
        if i == n:
            if bar is not None:
                bar.close()
            print(f"  frame {i}/{n}  {info}", flush=True)

    return show


def health_lines(health: dict, hint: str = "") -> list[str]:
    """What ``jaxvio run`` and ``jaxvio demo`` print about the estimator's health monitor
    (:func:`jaxvio.vio.estimator.health.summarize`): one line when no check fired, else a
    warning naming what fired first and when, the checks, and ``hint``."""
    if health["ok"]:
        return ["health: no check fired (IMU chi-square, biases, cost jumps, still image vs turning estimate)"]
    lines = [f"WARNING: the estimate is diverging or inconsistent: {health['message']}; checks that fired: "
             f"{', '.join(health['checks'])} in {health['flagged_solves']} solves. Do not trust the trajectory from "
             f"t = {health['first_flagged_t']:.2f} s on."]
    return lines + ([hint] if hint else [])


def _config(args):
    """The ``WindowConfig`` of ``jaxvio demo`` / ``jaxvio run``: the defaults, with
    ``--iterations`` and ``--chi2``."""
    from .vio.estimator import WindowConfig

    its = {} if args.iterations is None else {"max_iterations": args.iterations}
    gate = {} if args.chi2 is _DEFAULT else {"outlier_chi2": args.chi2}
    return WindowConfig(**its, **gate)


def _gate(cfg) -> str:
    if cfg.outlier_chi2 is None:
        return "VINS-Mono's outlier gate (whole landmarks)"
    return f"per-observation chi-square outlier gate {cfg.outlier_chi2:g}"


def _demo(args) -> int:
    from pathlib import Path

    from .runs import vio_run as runs

    if not args.duration > 0:
        raise ValueError(f"--duration must be positive, got {args.duration}")
    t0 = time.perf_counter()
    cfg = _config(args)
    print(f"jaxvio demo: sliding-window VIO on the standard simulated sequence ({args.duration:g} s, "
          f"seed {args.seed}, default noise: 1 px, course IMU densities), window {cfg.window_size} + 1 keyframes, "
          f"{_gate(cfg)}")
    r = runs.run_simulated(duration=args.duration, seed=args.seed, config=cfg, progress=_progress())
    print()
    runs.report(r)
    print("\n".join(health_lines(r["estimator"].diagnostics.health_summary())))
    out = Path(args.out)
    path = runs.plot(r, out / "trajectory.png")
    print(f"plot written to {path} (blue: ground truth, red: jaxvio VIO, green: IMU dead reckoning)")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def _simulate(args) -> int:
    from pathlib import Path

    from . import sim
    from .datasets import sequence

    if not args.duration > 0:
        raise ValueError(f"--duration must be positive, got {args.duration}")
    seq = sim.simulate(args.scenario, duration=args.duration, seed=args.seed)
    mav0 = sequence.write_sequence(Path(args.out), seq)
    print(f"jaxvio simulate: {args.scenario} scenario, {args.duration:g} s, seed {args.seed}: {len(seq.t_imu)} IMU "
          f"samples at {seq.imu_rate:g} Hz, {seq.n_frames} frames at {seq.camera_rate:g} Hz, "
          f"{len(seq.obs_frame)} feature observations of {seq.landmarks.shape[0]} landmarks")
    print(f"written in the EuRoC ASL layout to {mav0} (imu0, state_groundtruth_estimate0, cam0, features, jaxvio.yaml)")
    print(f"run the VIO on it with: jaxvio run {args.out}")
    return 0


def _start(text: str):
    """``--start``: seconds, or ``motion``."""
    if text == "motion":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds or 'motion', got {text!r}") from None
    return value


def _run(args) -> int:
    import json
    from pathlib import Path

    from .runs import vio_run as runs, semireal
    from .datasets import euroc, sequence

    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be positive, got {args.duration}")
    if args.iterations is not None and args.iterations < 1:
        raise ValueError(f"--iterations must be at least 1, got {args.iterations}")
    if isinstance(args.start, float) and not args.start >= 0:
        raise ValueError(f"--start must be >= 0 seconds or 'motion', got {args.start}")
    if not 0.0 <= args.outliers <= 1.0:
        raise ValueError(f"--outliers must be a fraction in [0, 1], got {args.outliers}")
    t0 = time.perf_counter()
    seq = sequence.load_sequence(args.path, sensors=args.sensors, groundtruth=args.groundtruth)
    cfg = _config(args)
    feats = "features from features/data.csv" if seq.features is not None else \
        f"synthetic features (seed {args.seed}, 1 px noise, outlier fraction {args.outliers:g})"
    print(f"jaxvio run: {seq.path} ({seq.layout} layout, ground truth {Path(seq.groundtruth.path).name}), real IMU + "
          f"{feats}; window {cfg.window_size} + 1 keyframes, {_gate(cfg)}")
    options = {} if seq.features is not None or args.outliers == 0 else {"outlier_fraction": args.outliers}
    r = semireal.run_sequence(seq, config=cfg, seed=args.seed, duration=args.duration, progress=_progress(),
                              start=args.start, init=args.init, **options)
    print()
    runs.report(r)
    b = r["bias"]
    print(f"biases at the last frame (estimate vs ground truth, {b['source']}): "
          f"b_a {_vec(b['acc_est_final'])} vs {_vec(b['acc_gt_final'])} m/s^2, "
          f"b_g {_vec(b['gyro_est_final'])} vs {_vec(b['gyro_gt_final'])} rad/s")
    print("\n".join(health_lines(r["health"], _hint(r["initialization"], args))))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sr = r["seq"]
    stamps = sr.cam_timestamps_ns[r["frames"]]
    euroc.write_tum(out / "trajectory_tum.txt", stamps, r["estimate"][:, :3], r["estimate"][:, 3:])
    euroc.write_tum(out / "groundtruth_tum.txt", stamps, r["reference"][:, :3], r["reference"][:, 3:])
    wall = time.perf_counter() - t0
    m = semireal.metrics(r, seed=args.seed, duration=args.duration, start=args.start, init=args.init,
                         outliers=args.outliers, sensors=args.sensors, command="jaxvio run", wall_s=wall)
    with open(out / "metrics.json", "w", encoding="utf-8") as f:
        json.dump(m, f, indent=1)
    runs.write_frames(r, out / "frames.csv")
    plot = runs.plot(r, out / "trajectory.png")
    print(f"written: {out / 'trajectory_tum.txt'} (TUM, evo-compatible; ground truth at the same stamps in "
          f"{out / 'groundtruth_tum.txt'}), {out / 'metrics.json'}, {out / 'frames.csv'} (per frame), {plot}")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def _hint(initialization: str, args) -> str:
    """What to try when the health monitor fired (:func:`health_lines`)."""
    if initialization.startswith("ground-truth"):
        return ("  try: --init static (the first state from the IMU at rest, not from the ground truth's, whose "
                "orientation or zero biases may disagree with the IMU), or --start motion")
    return "  try: --start motion, another --groundtruth, or --sensors with the IMU's own noise densities"


def _vec(v) -> str:
    return "[" + ", ".join(f"{x:+.4f}" for x in v) + "]"


def _fit(args) -> int:
    from .runs import curve_fit

    curve_fit.run(args.out, seed=args.seed)
    return 0


def _check(args) -> int:
    from .evaluation import jacobian_suite

    ok = jacobian_suite.run(echo=print, seed=args.seed)
    return 0 if ok else 1


def _bench(args) -> int:
    """``jaxvio bench NAME [options]``: ``jaxvio.bench.NAME.main(options)``."""
    import importlib

    module = importlib.import_module(f"{__package__}.bench.{args.which}")
    return int(module.main(args.options) or 0)


def _scenarios():
    from .sim import SCENARIOS

    return SCENARIOS


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxvio", description="jaxvio: a JAX back end for visual-inertial odometry")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    d = sub.add_parser("demo", help="sliding-window VIO on the built-in simulated sequence (no arguments needed)")
    d.add_argument("--out", default="jaxvio_out", help="output folder for the plot (default: jaxvio_out)")
    d.add_argument("--seed", type=int, default=0, help="noise and landmark seed of the sequence (default 0)")
    d.add_argument("--duration", type=float, default=20.0, help="sequence length [s] (default 20)")
    d.add_argument("--iterations", type=int, default=None,
                   help="LM iterations per window solve (default: WindowConfig's, 10)")
    d.add_argument("--chi2", type=chi2_threshold, default=_DEFAULT, help=CHI2_HELP)
    d.set_defaults(func=_demo)
    s = sub.add_parser("simulate", help="write a simulated sequence in the EuRoC ASL layout (+ jaxvio's features)")
    s.add_argument("--out", required=True, help="output folder (gets mav0/...)")
    s.add_argument("--duration", type=float, default=20.0, help="sequence length [s] (default 20)")
    s.add_argument("--seed", type=int, default=0, help="noise and landmark seed (default 0)")
    s.add_argument("--scenario", default="standard", choices=list(_scenarios()),
                   help="trajectory (default: standard, the course's ellipse)")
    s.set_defaults(func=_simulate)
    r = sub.add_parser("run", help="sliding-window VIO on a sequence folder (simulated, or EuRoC: real IMU + "
                                   "synthetic features)")
    r.add_argument("path", help="sequence folder: EuRoC ASL layout (mav0/...) or flat (imu0.csv + ground truth)")
    r.add_argument("--out", default="jaxvio_out", help="output folder (default: jaxvio_out)")
    r.add_argument("--duration", type=float, default=None,
                   help="seconds to run from the start frame (default: to the end)")
    r.add_argument("--start", type=_start, default=0.0,
                   help="seconds after the first frame to start at, or 'motion' (first frame with ground-truth "
                        "speed > 0.1 m/s); default 0")
    r.add_argument("--init", choices=("auto", "static", "groundtruth"), default="auto",
                   help="first state: 'static' from the IMU at rest next to the first frame, no ground truth (tilt, "
                        "gyro bias; p = v = 0, yaw 0), 'groundtruth' the ground truth's at the first frame, or "
                        "'auto' (default): static where the body rests there, else the ground truth's")
    r.add_argument("--seed", type=int, default=0, help="seed of the synthetic landmarks and tracks (default 0)")
    r.add_argument("--sensors", default=None,
                   help="folder with imu0_sensor.yaml and cam0_sensor.yaml (default: the sequence's own, or the "
                        "shipped EuRoC calibration for a flat folder)")
    r.add_argument("--groundtruth", default=None, help="ground-truth file to use instead of the default one")
    r.add_argument("--outliers", type=float, default=0.0,
                   help="fraction of synthetic observations replaced by random pixels (default 0)")
    r.add_argument("--iterations", type=int, default=None,
                   help="LM iterations per window solve (default: WindowConfig's, 10)")
    r.add_argument("--chi2", type=chi2_threshold, default=_DEFAULT, help=CHI2_HELP)
    r.set_defaults(func=_run)
    f = sub.add_parser("fit", help="the curve-fitting homework: every solver and damping strategy")
    f.add_argument("--out", default="jaxvio_out")
    f.add_argument("--seed", type=int, default=0)
    f.set_defaults(func=_fit)
    c = sub.add_parser("check", help="check every built-in analytic Jacobian against jax.jacfwd")
    c.add_argument("--seed", type=int, default=0)
    c.set_defaults(func=_check)
    from .bench import BENCHMARKS

    b = sub.add_parser("bench", help="run a benchmark (jaxvio bench NAME [its options]; NAME --help for them)",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Run the benchmark NAME (the module jaxvio.bench.NAME) with its own options;\n"
                                   "jaxvio bench NAME --help lists them. The peers (GTSAM, scipy's MINPACK) run\n"
                                   'when installed: pip install "jaxvio[bench]".',
                       epilog="benchmarks:\n" + "\n".join(f"  {n:12s}{d}" for n, d in BENCHMARKS.items()))
    b.add_argument("which", metavar="NAME", choices=list(BENCHMARKS), help=f"one of {', '.join(BENCHMARKS)}")
    b.add_argument("options", nargs=argparse.REMAINDER, help="the benchmark's own options")
    b.set_defaults(func=_bench)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from .solver.xla_options import single_threaded_blas

    single_threaded_blas()  # XLA's LAPACK calls (eigh, svd …): OpenBLAS's own threads only fight XLA's
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError, FileNotFoundError) as e:
        print(f"jaxvio {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
