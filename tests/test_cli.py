import json
import re
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxvio import cli
from jaxvio.datasets import euroc

ROOT = Path(__file__).resolve().parent.parent
SEGMENT = euroc.DATA_DIR / "V1_02_segment"
COMMANDS = ("demo", "simulate", "run", "fit", "check", "bench")


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "jaxvio", *args], capture_output=True, text=True, cwd=cwd or ROOT,
                          timeout=600)


def test_help_lists_commands():
    r = run_cli("--help")
    assert r.returncode == 0
    for cmd in COMMANDS:
        assert cmd in r.stdout


@pytest.mark.parametrize("cmd", COMMANDS)
def test_every_command_has_help(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([cmd, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: jaxvio {cmd}") and "options:" in out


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
    assert "estimator step after compilation (one compiled call per frame" in out and "compile time: estimator step" in out
    # real time over the frames that compiled nothing (a fresh process: the first frame compiles the solve)
    m = re.search(r"after compilation: the other (\d+) frames took ([\d.]+) s for ([\d.]+) s of data, ([\d.]+)x real "
                  r"time; frame median ([\d.]+) ms, 99th percentile ([\d.]+) ms", out)
    assert m, out
    n, busy, data, factor, med, p99 = int(m[1]), *(float(v) for v in m.groups()[1:])
    assert 550 <= n < 600 and abs(data - n / 30.0) < 0.051 and abs(factor - data / busy) < 0.01 + 0.02 * factor
    assert 0 < med <= p99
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


def test_bench_rejects_an_unknown_benchmark():
    r = run_cli("bench", "nosuchbench")
    assert r.returncode == 2 and "invalid choice: 'nosuchbench'" in r.stderr


def _table(out):
    """The ATE/RPE rows of runs.report (printed by `jaxvio demo`): name -> [ATE SE(3), ATE 4-DoF, ATE max, RPE trans, RPE rot]."""
    return {line.split("|")[1].strip(): [float(v) for v in line.split("|")[2:-1]]
            for line in out.splitlines() if line.startswith("| jaxvio VIO") or line.startswith("| IMU dead")}


def _check_run_outputs(out_dir, n_frames):
    tum = euroc.read_tum(out_dir / "trajectory_tum.txt")
    gt = euroc.read_tum(out_dir / "groundtruth_tum.txt")
    assert len(tum) == n_frames and np.array_equal(tum.timestamps_ns, gt.timestamps_ns)
    m = json.loads((out_dir / "metrics.json").read_text())
    for key in ("sequence", "initialization", "vio", "dead_reckoning", "bias", "timings_s", "settings"):
        assert key in m, key
    assert m["sequence"]["frames"] == n_frames
    assert (out_dir / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(out_dir / "frames.csv") as f:
        header = f.readline().strip().split(",")
    rows = np.loadtxt(out_dir / "frames.csv", delimiter=",", skiprows=1, ndmin=2)
    assert header[:3] == ["t", "frame_time", "status"] and "keyframe" in header and "active_landmarks" in header
    assert rows.shape == (n_frames - 1, len(header))
    col = dict(zip(header, rows.T))
    assert np.all(np.diff(col["t"]) > 0) and np.all(col["frame_time"] >= col["solve_time"])
    assert np.all(col["cost"] <= col["initial_cost"]) and set(np.unique(col["keyframe"])) <= {-1, 0, 1}
    assert col["compiled"][0] == 1 and set(np.unique(col["compiled"])) <= {0, 1}  # a fresh process
    sigma = np.stack([col[f"sigma_{q}{a}"] for q in ("p", "th") for a in "xyz"])  # the online covariance's
    assert np.all(np.isfinite(sigma) & (sigma > 0)) and np.all(sigma[:3] < 1.0) and np.all(sigma[3:] < 0.5)
    return tum, m


@pytest.mark.slow
def test_simulate_then_run_on_the_folder(tmp_path):
    r = run_cli("simulate", "--out", str(tmp_path / "sim"), "--duration", "0.5", "--seed", "2")
    assert r.returncode == 0, r.stderr
    assert "16 frames at 30 Hz" in r.stdout
    mav0 = tmp_path / "sim" / "mav0"
    for f in ("imu0/data.csv", "imu0/sensor.yaml", "state_groundtruth_estimate0/data.csv", "cam0/sensor.yaml",
              "cam0/data.csv", "features/data.csv", "jaxvio.yaml"):
        assert (mav0 / f).is_file(), f
    r = run_cli("run", str(tmp_path / "sim"), "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "features from" in r.stdout and "frame 15/15" in r.stdout
    rows = _table(r.stdout)
    assert rows["jaxvio VIO"][1] < 0.05, r.stdout  # ATE 4-DoF [m]
    tum, m = _check_run_outputs(tmp_path / "out", 16)
    assert tum.timestamps_ns[0] == 0 and tum.timestamps_ns[-1] == 500_000_000
    assert m["sequence"]["synthetic_features"] is False and m["settings"]["seed"] == 0


@pytest.mark.slow
def test_run_on_the_shipped_euroc_segment(tmp_path):
    r = run_cli("run", str(SEGMENT), "--out", str(tmp_path / "out"), "--start", "motion", "--duration", "1")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "flat layout, ground truth gt0.csv" in out and "synthetic features (seed 0" in out
    assert "RPE 0.5 s trans." in out and "biases at the last frame" in out
    # --init auto (the default): from take-off the first frame does not rest, so the ground truth's state
    assert "initialization: ground-truth state of the first frame (init='auto': not at rest there" in out
    rows = _table(out)
    assert set(rows) == {"jaxvio VIO", "IMU dead reckoning"} and all(np.isfinite(v).all() for v in rows.values())
    assert rows["jaxvio VIO"][1] < 0.05, out
    tum, m = _check_run_outputs(tmp_path / "out", 21)
    # stamps are EuRoC's own nanoseconds: the frames sit on ground-truth rows
    gt = euroc.read_groundtruth(SEGMENT / "gt0.csv")
    assert np.isin(tum.timestamps_ns, gt.timestamps_ns).all()
    assert m["vio"]["ate_4dof"]["trans_m"]["rmse"] == pytest.approx(rows["jaxvio VIO"][1], abs=1e-4)
    assert m["bias"]["source"] == "ground truth" and m["sequence"]["frame_selection"]["start"] == "motion"


def test_run_on_a_missing_folder_fails_clearly(tmp_path):
    r = run_cli("run", str(tmp_path / "nowhere"))
    assert r.returncode == 2
    assert r.stderr.startswith("jaxvio run: error: ") and "nowhere: not found; expected a sequence folder" in r.stderr


def test_run_on_a_malformed_csv_names_file_and_line(tmp_path):
    seq = tmp_path / "V1_02"
    shutil.copytree(SEGMENT, seq)
    os.chmod(seq / "imu0.csv", 0o644)
    lines = (seq / "imu0.csv").read_text().splitlines()
    fields = lines[5].split(",")
    fields[2] = "0.01x"  # line 6, column 3 (w_RS_S_y)
    lines[5] = ",".join(fields)
    (seq / "imu0.csv").write_text("\n".join(lines) + "\n")
    r = run_cli("run", str(seq), "--out", str(tmp_path / "out"))
    assert r.returncode == 2
    assert r.stderr.startswith("jaxvio run: error: ") and "imu0.csv:6: column 3: cannot parse '0.01x'" in r.stderr
    assert not (tmp_path / "out").exists()


def test_run_and_simulate_reject_bad_options(tmp_path):
    r = run_cli("run", str(SEGMENT), "--duration", "-2")
    assert r.returncode == 2 and "jaxvio run: error: --duration must be positive" in r.stderr
    r = run_cli("run", str(SEGMENT), "--start", "soon")
    assert r.returncode == 2 and "expected a number of seconds or 'motion'" in r.stderr
    r = run_cli("run", str(SEGMENT), "--init", "imu")
    assert r.returncode == 2 and "invalid choice: 'imu'" in r.stderr
    # --init static reaches the run: from take-off the first frame is not at rest (refused before any solve)
    r = run_cli("run", str(SEGMENT), "--init", "static", "--start", "motion", "--out", str(tmp_path / "o"))
    assert r.returncode != 0 and "init='static' at the first frame" in r.stderr and "not at rest" in r.stderr, r.stderr
    r = run_cli("simulate", "--out", str(tmp_path / "s"), "--scenario", "spiral")
    assert r.returncode == 2 and "invalid choice: 'spiral'" in r.stderr
    r = run_cli("simulate", "--duration", "1")
    assert r.returncode == 2 and "--out" in r.stderr


def test_chi2_option_sets_the_outlier_gate_and_rejects_bad_values(tmp_path):
    from jaxvio.bench.options import CHI2_HELP
    from jaxvio.vio.estimator import WindowConfig

    assert f"default {WindowConfig().outlier_chi2:g}" in CHI2_HELP  # the help states the config's default
    r = run_cli("demo", "--duration", "0.3", "--chi2", "off", "--out", str(tmp_path / "a"))
    assert r.returncode == 0, r.stderr
    assert "VINS-Mono's outlier gate" in r.stdout.splitlines()[0]
    r = run_cli("demo", "--duration", "0.3", "--out", str(tmp_path / "b"))
    assert r.returncode == 0 and f"chi-square outlier gate {WindowConfig().outlier_chi2:g}" in r.stdout.splitlines()[0]
    for bad in ("-1", "nan", "none"):
        r = run_cli("run", str(SEGMENT), "--chi2", bad)
        assert r.returncode == 2 and "--chi2" in r.stderr and "positive number or 'off'" in r.stderr, r.stderr
