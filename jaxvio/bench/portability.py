"""How much of a NIST LRE survives a change of CPU: the tight LM runs under several instruction sets.

XLA compiles for the CPU it finds; ``XLA_FLAGS=--xla_cpu_max_isa=...`` makes it
generate code for an older instruction set instead (no FMA, narrower vectors, another
vectorized ``exp``), and ``OPENBLAS_CORETYPE`` picks other LAPACK kernels for the
QR / Cholesky that jaxlib calls.  That is how another user's machine rounds.  For
each setting this benchmark runs, in a fresh process, jaxvio's LM (nielsen, tight
tolerances as in ``tests/test_nist.py``) from both NIST starts with the step solved
by QR and by Cholesky, and prints per run the noise floor
(``jaxvio.datasets.nist.noise_floor_lre``), the lowest and highest LRE seen, and the
lowest LRE's margin above the floor.

    jaxvio bench portability                    # native, AVX, SSE4_2
    jaxvio bench portability --isas native,AVX

(``python scripts/nist_portability.py`` is the same entry point.)
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import time

import jax
import numpy as np

from ..datasets import nist
from .common import cpu_name

#: the folder that holds this jaxvio package: the child processes import the same one
ROOT = pathlib.Path(__file__).resolve().parents[2]
# instruction set -> OpenBLAS core type of that generation (None: leave as found)
SETTINGS = {"native": None, "AVX": "Sandybridge", "SSE4_2": "Prescott"}
SOLVERS = ("qr", "cholesky")

CHILD = r"""
import json, sys
import numpy as np
import jaxvio
from jaxvio.datasets import nist
from jaxvio.solver import least_squares
TIGHT = dict(max_iterations=10000, gtol=0.0, xtol=1e-15, ftol=1e-15)
out = {}
for solver in sys.argv[1].split(","):
    for name in nist.names():
        p = nist.load(name)
        f, jac, args = nist.residual_with_args(p)
        for start, b0 in ((1, p.start1), (2, p.start2)):
            r = least_squares(f, np.array(b0), args=args, jac=jac, method="lm", strategy="nielsen",
                              linear_solver=solver, **TIGHT)
            out[f"{solver}|{name}|{start}"] = nist.lre(np.asarray(r.x), p.certified)
print(json.dumps(out))
"""


def run_setting(isa: str) -> dict:
    env = dict(os.environ)
    if isa != "native":
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + f" --xla_cpu_max_isa={isa}").strip()
        env["OPENBLAS_CORETYPE"] = SETTINGS[isa]
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", CHILD, ",".join(SOLVERS)], env=env, capture_output=True, text=True,
                       check=False)
    if r.returncode != 0:
        raise SystemExit(f"setting {isa}: child failed\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(prog="jaxvio bench portability", description=__doc__.split("\n\n")[0])
    ap.add_argument("--isas", default=",".join(SETTINGS), help=f"comma-separated subset of {','.join(SETTINGS)}")
    a = ap.parse_args(argv)
    isas = [s.strip() for s in a.isas.split(",") if s.strip()]
    for s in isas:
        if s not in SETTINGS:
            ap.error(f"unknown setting {s!r}; choose from {', '.join(SETTINGS)}")

    t0 = time.perf_counter()
    results = {}
    for isa in isas:
        print(f"  running {isa} ...", file=sys.stderr, flush=True)
        results[isa] = run_setting(isa)
    configs = [(isa, solver) for isa in isas for solver in SOLVERS]
    cpu = cpu_name()
    print(f"# NIST LRE across instruction sets ({', '.join(isas)}) x linear solvers ({', '.join(SOLVERS)})\n")
    print(f"`jaxvio bench portability`: jaxvio's LM (nielsen, tight tolerances) from both NIST starts, "
          f"XLA limited with `--xla_cpu_max_isa` and OpenBLAS with `OPENBLAS_CORETYPE` "
          f"({', '.join(f'{k}: {v}' for k, v in SETTINGS.items() if v)}). Machine: {cpu} ({platform.machine()}), "
          f"jax {jax.__version__}, numpy {np.__version__}. \"floor\": `nist.noise_floor_lre`.\n")
    print("| problem | start | floor | " + " | ".join(f"{i} {s}" for i, s in configs) + " | min | max | min − floor |")
    print("|---|---:|---:|" + "---:|" * (len(configs) + 3))
    margins, spreads, passes = [], [], {c: 0 for c in configs}
    for name in nist.names():
        floor = nist.noise_floor_lre(name)
        for start in (1, 2):
            vals = [results[i][f"{s}|{name}|{start}"] for i, s in configs]
            for c, v in zip(configs, vals):
                passes[c] += v >= 6.0
            lo, hi = min(vals), max(vals)
            margins.append(lo - floor)
            spreads.append(hi - lo)
            print(f"| {name} | {start} | {floor:.2f} | " + " | ".join(f"{v:.2f}" for v in vals)
                  + f" | {lo:.2f} | {hi:.2f} | {lo - floor:+.2f} |")
    print()
    print("runs with LRE >= 6 (of 54): " + ", ".join(f"{i} {s}: {passes[i, s]}" for i, s in configs))
    print(f"spread (max − min) per run: median {sorted(spreads)[len(spreads) // 2]:.2f}, largest {max(spreads):.2f}")
    print(f"lowest LRE above the noise floor: smallest margin {min(margins):+.2f}, median "
          f"{sorted(margins)[len(margins) // 2]:+.2f}")
    print(f"\nwall time {time.perf_counter() - t0:.0f} s")

