"""What the benchmarks share: wall-time medians, the machine's load, XLA's FLOP count,
the CPU's name, and the import of an optional peer package."""

from __future__ import annotations

import importlib
import os
import pathlib
import platform
import time
from typing import NamedTuple

import jax
import numpy as np

from .options import CHI2_HELP, chi2_threshold

#: a 1-min load average below this counts as an idle machine (2 cores)
IDLE_LOAD = 0.3

#: how to install every peer at once
BENCH_EXTRA = 'pip install "jaxvio[bench]"'


def timed(f, repeats, warm=True, block=True):
    """Median wall time [s] of ``f()`` over ``repeats`` calls, after one untimed call if
    ``warm``; with ``block`` each call waits for JAX's result (``jax.block_until_ready``)."""
    if warm:
        out = f()
        if block:
            jax.block_until_ready(out)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = f()
        if block:
            jax.block_until_ready(out)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


class LoadAverage(NamedTuple):
    """The 1, 5 and 15-minute load averages, the number of CPUs, and ``idle``: whether the
    1-minute average is below the threshold it was read with."""

    one: float
    five: float
    fifteen: float
    cpus: int
    idle: bool

    def short(self, unit="CPUs") -> str:
        """``"0.12 (idle, 2 CPUs)"``."""
        return f"{self.one:.2f} ({'idle' if self.idle else 'NOT idle'}, {self.cpus} {unit})"


def load_average(idle_below=IDLE_LOAD) -> LoadAverage:
    """The machine's load now (``os.getloadavg``); idle when the 1-min average < ``idle_below``."""
    one, five, fifteen = os.getloadavg()
    return LoadAverage(one, five, fifteen, os.cpu_count() or 1, one < idle_below)


def xla_flops(jitted, *args):
    """XLA's FLOP estimate of ``jitted(*args)`` from the compiled program's cost analysis
    (NaN if the backend gives none)."""
    ca = jitted.lower(*args).compile().cost_analysis()
    if isinstance(ca, (list, tuple)):
        ca = ca[0] if ca else {}
    return float((ca or {}).get("flops", np.nan))


def cpu_name() -> str:
    """The CPU's model name (as lscpu prints it), or the architecture."""
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def import_peer(package: str, what: str, module: str | None = None):
    """The optional peer ``package`` imported (or its ``module``, e.g. ``scipy.optimize``), or
    ``None`` after printing one line that says ``what`` is skipped, which package is missing
    and how to install it."""
    try:
        return importlib.import_module(module or package)
    except ImportError as e:
        print(f"({what} skipped: cannot import {package} ({e}); install it with `pip install {package}` "
              f"or `{BENCH_EXTRA}`)", flush=True)
        return None


def gtsam_peer(what: str):
    """:mod:`jaxvio.bench.gtsam_peer` (the GTSAM side of the benchmarks), or ``None`` when
    GTSAM is not installed (see :func:`import_peer`)."""
    if import_peer("gtsam", what) is None:
        return None
    from . import gtsam_peer as gp

    return gp


def add_estimator_options(ap) -> None:
    """The estimator choices the accuracy and consistency benchmarks share: ``--fej``
    (first-estimate Jacobians, ``WindowConfig.fej``), ``--handoff``
    (``WindowConfig.landmark_handoff``) and ``--chi2`` (``WindowConfig.outlier_chi2``)."""
    from ..vio.estimator import WindowConfig

    ap.add_argument("--chi2", type=chi2_threshold, default=WindowConfig().outlier_chi2, help=CHI2_HELP)
    ap.add_argument("--fej", action="store_true", help="first-estimate Jacobians (default: re-linearize at the estimate)")
    ap.add_argument("--handoff", choices=("rehost", "restart"), default="rehost",
                    help="MARGIN_OLD's landmarks: re-hosted as VINS-Mono (default) or restarted (each observation "
                         "used once)")


def estimator_options(args) -> dict:
    """``WindowConfig`` keywords from :func:`add_estimator_options`' arguments."""
    return dict(fej=args.fej, landmark_handoff=args.handoff, outlier_chi2=args.chi2)
