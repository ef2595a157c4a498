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
def test_demo_runs_vio_and_reports_accuracy_timing_and_plot(tmp_path):
    r = run_cli("demo", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "frame 600/600" in out  # progress, the whole 20 s sequence
    rows = {line.split("|")[1].strip(): [float(v) for v in line.split("|")[2:-1]]
            for line in out.splitlines() if line.startswith("| jaxvio VIO") or line.startswith("| IMU dead")}
    vio, dr = rows["jaxvio VIO"], rows["IMU dead reckoning"]
    assert vio[1] <= 0.05, out  # ATE RMSE, 4-DoF alignment (measured 0.029 m)
    assert dr[1] >= 10 * vio[1]
    assert "window solve after compilation: median" in out and "compile time: window solve" in out
    plot = out.split("plot written to ")[1].split()[0]
    assert Path(plot).exists() and Path(plot).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_demo_on_a_short_sequence_reports_rpe_over_half_of_it(tmp_path):
    r = run_cli("demo", "--duration", "0.3", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "RPE 0.15 s trans." in r.stdout and "| jaxvio VIO |" in r.stdout
    assert "nan" not in r.stdout


def test_demo_rejects_bad_duration():
    r = run_cli("demo", "--duration", "-1")
    assert r.returncode == 2 and "--duration must be positive" in r.stderr


def test_fit_writes_the_homework_outputs(tmp_path):
    r = run_cli("fit", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "| lm/nielsen |" in r.stdout and "| lm/gavin2 |" in r.stdout and "| dogleg |" in r.stdout
    mu = np.loadtxt(tmp_path / "out" / "mu_vs_iteration_nielsen.csv", delimiter=",", skiprows=1)
    assert mu.shape[1] == 2 and np.all(mu[:, 1] > 0)


def test_check_passes():
    r = run_cli("check")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "all Jacobians agree" in r.stdout
