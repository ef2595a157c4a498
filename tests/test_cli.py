import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "jaxvio", *args], capture_output=True, text=True, cwd=cwd or ROOT,
                          timeout=600)


def test_help_lists_commands():
    r = run_cli("--help")
    assert r.returncode == 0
    for cmd in ("demo", "fit", "check", "bench"):
        assert cmd in r.stdout


def test_no_command_prints_help_and_fails():
    r = run_cli()
    assert r.returncode == 2 and "usage" in r.stdout


def test_unknown_command_fails():
    r = run_cli("frobnicate")
    assert r.returncode != 0 and "invalid choice" in r.stderr


@pytest.mark.slow
def test_demo_prints_estimates_table_and_plot_path(tmp_path):
    r = run_cli("demo", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "| lm/nielsen |" in r.stdout and "| lm/gavin2 |" in r.stdout and "| dogleg |" in r.stdout
    assert "mu plot written to" in r.stdout
    plot = r.stdout.split("mu plot written to ")[1].split()[0]
    assert Path(plot).exists() and Path(plot).stat().st_size > 1000
    mu = np.loadtxt(tmp_path / "out" / "mu_vs_iteration_nielsen.csv", delimiter=",", skiprows=1)
    assert mu.shape[1] == 2 and np.all(mu[:, 1] > 0)


def test_check_passes():
    r = run_cli("check")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "all Jacobians agree" in r.stdout
