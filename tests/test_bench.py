"""``jaxvio bench``: the benchmarks are modules of the installed package (``jaxvio.bench``).

They must run outside a source checkout (no ``scripts/`` on the path) and without the
optional peers: a fresh interpreter in a temporary folder imports them with GTSAM and
scipy made unimportable (``sys.modules[name] = None``), and a benchmark whose peer is
missing prints one line naming the package and how to install it, then runs without it.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from jaxvio import cli
from jaxvio.bench import BENCHMARKS

# every module of jaxvio.bench but gtsam_peer, which is the GTSAM side itself
MODULES = [*BENCHMARKS, "common", "imu_throughput", "nist_solvers"]


def _python(code: str, cwd, block=()):
    """Run ``code`` in a fresh interpreter in ``cwd``, the packages ``block`` unimportable."""
    pre = "import sys\n" + "".join(f"sys.modules[{m!r}] = None\n" for m in block)
    return subprocess.run([sys.executable, "-c", pre + code], capture_output=True, text=True, cwd=cwd, timeout=300)


def _peer_lines(out: str, package: str) -> list[str]:
    return [line for line in out.splitlines() if f"pip install {package}" in line]


def test_bench_help_lists_every_benchmark(tmp_path):
    r = subprocess.run([sys.executable, "-m", "jaxvio", "bench", "--help"], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    listed = r.stdout.split("benchmarks:", 1)[1].split()
    for name in BENCHMARKS:
        assert name in listed, name


def test_bench_passes_the_rest_of_the_command_line_to_the_benchmark(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["bench", "window", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: jaxvio bench window") and "--gtsam-repeats" in out


def test_every_bench_module_imports_without_scripts_and_without_peers(tmp_path):
    code = (f"import importlib\nfor m in {MODULES!r}:\n    importlib.import_module('jaxvio.bench.' + m)\n"
            "print([p for p in sys.path if p.rstrip('/').endswith('scripts')],\n"
            "      sorted(m for m in sys.modules if m.startswith(('bench_', 'gtsam_window', 'tests'))))\n")
    r = _python(code, tmp_path, block=("gtsam", "scipy"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[] []"


def test_window_peer_missing_prints_one_line_and_returns(tmp_path):
    code = ("from jaxvio.bench import window\nfrom jaxvio.vio.problem import WindowProblem\n"
            "x, d, seq = window.bench_window()\n"
            "window.gtsam_rows(x, d, seq, WindowProblem(), None, 1, 1)\nprint('returned')\n")
    r = _python(code, tmp_path, block=("gtsam",))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    lines = _peer_lines(r.stdout, "gtsam")
    assert len(lines) == 1, r.stdout
    assert "GTSAM peer skipped" in lines[0] and 'pip install "jaxvio[bench]"' in lines[0]
    assert r.stdout.rstrip().endswith("returned")


def test_nist_without_scipy_runs_jaxvio_alone(tmp_path):
    code = ("from jaxvio.cli import main\n"
            "sys.exit(main(['bench', 'nist', '--problems', 'Misra1a', '--columns', 'nielsen,minpack', '--quiet']))\n")
    r = _python(code, tmp_path, block=("scipy",))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    lines = _peer_lines(r.stdout, "scipy")
    assert len(lines) == 1 and "MINPACK columns skipped" in lines[0], r.stdout
    header = next(line for line in r.stdout.splitlines() if line.startswith("| problem | difficulty"))
    assert "LM nielsen" in header and "MINPACK" not in header
    assert "| Misra1a | Lower | 1 |" in r.stdout


def test_estimator_options_give_the_chi2_gate_by_default_and_off_on_request():
    import argparse

    from jaxvio.bench import common
    from jaxvio.vio.estimator import WindowConfig

    ap = argparse.ArgumentParser()
    common.add_estimator_options(ap)
    assert common.estimator_options(ap.parse_args([]))["outlier_chi2"] == WindowConfig().outlier_chi2 == 5.99
    assert common.estimator_options(ap.parse_args(["--chi2", "off"]))["outlier_chi2"] is None
    assert common.estimator_options(ap.parse_args(["--chi2", "9.21"]))["outlier_chi2"] == 9.21
    WindowConfig(**common.estimator_options(ap.parse_args(["--chi2", "off", "--fej"])))  # valid keywords
    for bad in ("-1", "0", "nan", "none"):
        with pytest.raises(SystemExit):
            ap.parse_args(["--chi2", bad])
