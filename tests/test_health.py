"""The estimator's health monitor (jaxvio.vio.estimator.health): it flags the V1_01 start
from ASL's ground-truth poses with zero biases (which runs silently to kilometres) within
1 s of data, in the class path, the compiled step, ``jaxvio run``'s output and
metrics.json; it stays quiet on healthy runs (simulated, the shipped V1_02 segment, the
V1_01 static start); each check fires on its own synthetic case; and its pure functions
agree with numpy / scipy re-derivations."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from jaxvio import cli
from jaxvio.runs import vio_run as runs, semireal
from jaxvio.datasets import euroc
from jaxvio.datasets import sequence as S
from jaxvio.vio.estimator import HealthConfig, SlidingWindowEstimator, StepSpec, WindowConfig
from jaxvio.vio.estimator import health as H
from jaxvio.vio.estimator import scan
from jaxvio.vio.estimator.solve import visual_errors

REST = euroc.shipped("V1_01_rest")
ASL = euroc.shipped("V1_01_asl", "groundtruth_tum.txt")
SEGMENT = euroc.shipped("V1_02_segment")
HC = HealthConfig()


def _cli_run(out, init):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["run", str(REST), "--groundtruth", str(ASL), "--duration", "1", "--init", init,
                       "--out", str(out)])
    assert rc == 0, buf.getvalue()
    with open(out / "metrics.json", encoding="utf-8") as f:
        metrics = json.load(f)
    with open(out / "frames.csv") as f:
        header = f.readline().strip().split(",")
    frames = dict(zip(header, np.loadtxt(out / "frames.csv", delimiter=",", skiprows=1, ndmin=2).T))
    est, gt = (np.loadtxt(out / name) for name in ("trajectory_tum.txt", "groundtruth_tum.txt"))
    return dict(stdout=buf.getvalue(), metrics=metrics, frames=frames, est=est, gt=gt)


@pytest.fixture(scope="module")
def asl_zero_bias(tmp_path_factory):
    """``jaxvio run`` on 1 s of V1_01 from ASL's ground-truth pose, zero biases."""
    return _cli_run(tmp_path_factory.mktemp("asl"), "groundtruth")


@pytest.fixture(scope="module")
def asl_static(tmp_path_factory):
    """The same 1 s started from the IMU at rest (init static)."""
    return _cli_run(tmp_path_factory.mktemp("static"), "static")


def _turn(tum, i):
    """Angle [rad] of the rotation from row 0 to row ``i`` of a TUM trajectory (scipy)."""
    R = Rotation.from_quat(tum[:, 4:8])  # TUM: qx qy qz qw, scipy's order
    return float((R[0].inv() * R[i]).magnitude())


def test_the_v1_01_zero_bias_start_is_flagged_within_one_second(asl_zero_bias):
    """Oracle: the written trajectories (read with numpy, rotations by scipy): the
    estimate has turned by more than ``still_rotation`` at the first flagged frame while
    the ground truth rests (< 0.3°).  The flag: ``still_turn`` in metrics.json, fired no
    later than 1 s after the start; the per-frame health column of frames.csv first set at
    that frame; a warning line in the output naming what and suggesting ``--init static``."""
    r = asl_zero_bias
    h = r["metrics"]["estimator"]["health"]
    assert h["ok"] is False and "still_turn" in h["checks"]
    assert 0.0 < h["first_flagged_after_s"] <= 1.0  # measured: 0.30 s
    col = r["frames"]["health"].astype(int)
    first = int(np.flatnonzero(col)[0])
    assert first == h["first_flagged_frame"] and r["frames"]["t"][first] == pytest.approx(h["first_flagged_t"])
    assert col[first] & H.STILL_TURN
    i = first + 1  # trajectory rows include the first frame
    assert _turn(r["est"], i) > HC.still_rotation and _turn(r["gt"], i) < 5e-3
    out = r["stdout"]
    assert "WARNING: the estimate is diverging" in out and "still image" in out and "--init static" in out
    assert r["metrics"]["settings"]["window"]["health"]["still_rotation"] == HC.still_rotation


def test_the_v1_01_static_start_is_not_flagged(asl_static):
    """Oracle: the estimate's turn over the run (scipy, from the written trajectory)
    stays below a third of ``still_rotation``, as the resting ground truth's; the monitor
    stays quiet and says so."""
    r = asl_static
    h = r["metrics"]["estimator"]["health"]
    assert h["ok"] is True and h["flagged_solves"] == 0 and h["first_flagged_t"] is None
    assert not r["frames"]["health"].any()
    assert _turn(r["est"], len(r["est"]) - 1) < HC.still_rotation / 3
    assert "health: no check fired" in r["stdout"] and "WARNING" not in r["stdout"]


@pytest.mark.slow  # compiles the whole step for these frames (~1 min on a shared core)
def test_the_compiled_step_flags_the_same_frames(asl_zero_bias):
    """Oracle: the Python estimator's per-frame health column (frames.csv of the CLI run,
    same seed and frames): the scan's ``health`` output equals it frame for frame, and
    :func:`jaxvio.vio.estimator.scan.health_summary` gives the same first flag."""
    sr = semireal.prepare(S.load_sequence(REST, groundtruth=ASL), duration=1.0)
    spec = StepSpec.create(WindowConfig(), sr.imu_noise_model())
    params, state, frames = runs.scan_inputs(sr, list(range(sr.n_frames)), spec)
    state, out = scan.run(spec, params, state, frames)
    np.testing.assert_array_equal(out["health"], asl_zero_bias["frames"]["health"].astype(int))
    h, ref = scan.health_summary(state, out), asl_zero_bias["metrics"]["estimator"]["health"]
    assert h["first_flagged_frame"] == ref["first_flagged_frame"] and h["checks"] == ref["checks"]
    assert int(state.health.flags) == h["flags"]
    assert float(state.health.first_t) == pytest.approx(ref["first_flagged_t"])


@pytest.fixture(scope="module")
def simulated():
    """1 s of the demo's standard simulated sequence (healthy; the window slides after 0.5 s)."""
    return runs.run_simulated(duration=1.0, seed=0)


def test_no_flag_on_a_healthy_simulated_run(simulated):
    """A simulated run (its own noise model, ground-truth start) raises no flag; its ATE
    (against the simulator's ground truth) is centimetres, so it is healthy."""
    est = simulated["estimator"]
    assert simulated["ate_4dof"].rmse < 0.1
    assert est.health == 0 and est.solve_summary()["health"]["ok"] and not est.diagnostics.per_frame()["health"].any()


def test_no_flag_on_the_shipped_v1_02_segment():
    """2 s of the shipped V1_02 segment from its ground-truth state (the MAV nearly at
    rest: the still-image check has evidence there): no flag (ATE against the ground truth
    below 0.2 m: a healthy run)."""
    r = semireal.run_sequence(S.load_sequence(SEGMENT), duration=2.0)
    assert r["ate_4dof"].rmse < 0.2
    assert r["health"]["ok"] and r["estimator"].health == 0


# ----------------------------------------------------------------------------- synthetic windows


@pytest.fixture(scope="module")
def window(simulated):
    """The last window of the simulated run and the monitor's inputs for it."""
    est = simulated["estimator"]
    x, data = est.state(), est.window_data()
    _, active = visual_errors(est.problem, x, data)
    cost = float(jax.jit(est.problem.cost)(x, data))
    hs = H.start(HC, est.online[0].t, est.online[0].speed_bias)
    return est, x, data, cost, np.asarray(active), hs


def _assess(window, h=HC, hs=None, data=None, cost=None, uv=None, x=None):
    est, x0, data0, cost0, active, hs0 = window
    lms = est.landmarks
    return H.window_assess_jit(est.problem, h, hs0 if hs is None else hs, float(est.times[est.n - 1]),
                               x0 if x is None else x, data0 if data is None else data,
                               cost0 if cost is None else cost, active, lms.uv if uv is None else uv, lms.seen,
                               lms.live, est.n, *H.bias_noise(est.cfg, est.noise))


def test_the_healthy_window_raises_nothing(window):
    _, rep = _assess(window)
    assert int(rep["flags"]) == 0


def test_a_bad_imu_factor_raises_imu_chi2_only(window):
    """One IMU factor's preintegrated position moved by 0.2 m: its χ² is far in the tail
    of χ²(15) (scipy) and only IMU_CHI2 fires."""
    data = window[2]
    alpha = np.array(data.imu_pre.alpha)
    alpha[2] += 0.2
    bad = dataclasses.replace(data, imu_pre=dataclasses.replace(data.imu_pre, alpha=alpha))
    _, rep = _assess(window, data=bad)
    assert chi2.sf(float(rep["imu_chi2_max"]), 15) < 1e-6
    assert int(rep["flags"]) == H.IMU_CHI2


def test_an_absurd_bias_raises_bias_only(window):
    """A run that started 1 m/s² away from the accelerometer bias the window holds: 10 σ
    of the 0.1 m/s² prior, and only BIAS fires."""
    hs = window[5]
    moved = dataclasses.replace(hs, bias0=hs.bias0.at[0].add(1.0))
    _, rep = _assess(window, hs=moved)
    assert float(rep["bias_acc_d2"]) > HC.bias_chi2
    assert int(rep["flags"]) == H.BIAS


def test_a_cost_jump_raises_cost_jump_only(window):
    """After 20 solves at this window's cost per degree of freedom, one at 50 times it
    fires COST_JUMP alone; twice it does not."""
    _, base = _assess(window)
    hs = dataclasses.replace(window[5], history=jnp.full(HC.cost_history, float(base["cost_per_dof"])))
    _, rep = _assess(window, hs=hs, cost=50 * window[3])
    assert int(rep["flags"]) == H.COST_JUMP
    _, rep = _assess(window, hs=hs, cost=2 * window[3])
    assert int(rep["flags"]) == 0


def test_a_still_image_under_a_turning_estimate_raises_still_turn_only(window):
    """Every track's observations replaced by the newest frame's (the image stands still)
    while the simulated window turns: STILL_TURN alone."""
    est = window[0]
    uv = np.repeat(est.landmarks.uv[:, est.n - 1: est.n], est.F, axis=1)
    _, rep = _assess(window, uv=uv)
    assert float(rep["still_flow"]) == 0.0 and float(rep["still_rotation"]) > HC.still_rotation
    assert int(rep["flags"]) == H.STILL_TURN


def test_disabled_monitor_raises_nothing(window):
    hs = window[5]
    moved = dataclasses.replace(hs, bias0=hs.bias0.at[0].add(1.0))
    _, rep = _assess(window, h=HealthConfig(enabled=False), hs=moved)
    assert int(rep["flags"]) == 0


# ----------------------------------------------------------------------------- pure functions


def test_imu_chi2_and_bias_distance_against_numpy():
    rng = np.random.default_rng(0)
    r, mask = rng.normal(size=(5, 15)), np.array([1, 1, 0, 1, 0], bool)
    np.testing.assert_allclose(H.imu_chi2(r, mask), np.where(mask, (r**2).sum(1), 0.0), rtol=1e-12)
    sb, fm, b0 = rng.normal(size=(6, 9)), np.array([1, 1, 1, 1, 0, 0], bool), rng.normal(size=6)
    d2a, d2g = H.bias_distance2(sb, fm, b0, 4.0, (0.1, 0.01), (3e-3, 2e-5))
    for d2, i, sp, sw in ((d2a, 0, 0.1, 3e-3), (d2g, 1, 0.01, 2e-5)):
        e = sb[:4, 3 + 3 * i: 6 + 3 * i] - b0[3 * i: 3 * i + 3]
        assert float(d2) == pytest.approx(np.max((e**2).sum(1)) / (sp**2 + sw**2 * 4.0), rel=1e-12)


def test_still_turn_against_a_numpy_rederivation():
    """Oracle: an explicit loop for the first slot with enough common tracks, np.median,
    and scipy's rotation magnitude."""
    rng = np.random.default_rng(1)
    M, F, n = 40, 6, 5
    seen = rng.random((M, F)) < 0.6
    live = rng.random(M) < 0.9
    uv = rng.normal(scale=0.01, size=(M, F, 2))
    q = Rotation.random(F, random_state=2).as_quat()  # x y z w
    poses = np.concatenate([rng.normal(size=(F, 3)), q[:, [3, 0, 1, 2]]], axis=1)
    for min_tracks in (3, 8, 30):
        med, count, rot = H.still_turn(poses, uv, seen, live, n, min_tracks)
        last = n - 1
        j = next((j for j in range(last) if (live & seen[:, j] & seen[:, last]).sum() >= min_tracks), None)
        R = Rotation.from_quat(q)
        if j is None:
            assert int(count) == 0 and np.isnan(float(med))
            continue
        c = live & seen[:, j] & seen[:, last]
        assert int(count) == c.sum()
        assert float(med) == pytest.approx(np.median(np.linalg.norm(uv[c, last] - uv[c, j], axis=1)), rel=1e-12)
        assert float(rot) == pytest.approx((R[j].inv() * R[last]).magnitude(), rel=1e-9)


def _inputs(F=4, M=12, K=6):
    """A tiny consistent window for :func:`health.assess`: everything zero and still."""
    poses = np.tile([0, 0, 0, 1.0, 0, 0, 0], (F, 1))
    seen = np.zeros((M, F), bool)
    seen[:, 1:] = True
    return dict(imu_residuals=np.zeros((F - 1, 15)), imu_mask=np.ones(F - 1, bool), speed_bias=np.zeros((F, 9)),
                frame_mask=np.ones(F, bool), cost=0.0, visual_active=np.ones(K, bool), poses=poses,
                uv=np.zeros((M, F, 2)), seen=seen, live=np.ones(M, bool), n=F, prior_sigma=(0.1, 0.01),
                walk_density=(3e-3, 2e-5))


def test_assess_thresholds_and_state():
    """Each check at its threshold (just below: quiet; just above: the bit), the cost
    history as a ring, the run's flags and first flagged time carried."""
    h = HealthConfig(cost_history=3)
    hs = H.start(h, 10.0, np.zeros(9))
    dof = 15 * 3 + 2 * 6
    for per_dof in (0.5, 0.5, 0.5, 0.5):  # four solves into a ring of three
        hs, rep = H.assess(h, hs, 10.1, **{**_inputs(), "cost": per_dof * dof / 2})
        assert int(rep["flags"]) == 0
    assert int(hs.slot) == 1 and np.allclose(hs.history, 0.5) and np.isnan(float(hs.first_t))
    low = dataclasses.replace(hs, history=jnp.full(3, 0.1))  # 10 x median = 1 < floor: the floor decides
    for past, bound in ((hs, h.cost_ratio * 0.5), (low, h.cost_floor)):
        for f, bit in ((0.99, 0), (1.01, H.COST_JUMP)):
            assert int(H.assess(h, past, 10.2, **{**_inputs(), "cost": f * bound * dof / 2})[1]["flags"]) == bit
    r = np.zeros((3, 15))
    for v, bit in ((h.imu_chi2 * 0.99, 0), (h.imu_chi2 * 1.01, H.IMU_CHI2)):
        r[1, 0] = np.sqrt(v)
        assert int(H.assess(h, hs, 10.2, **{**_inputs(), "imu_residuals": r})[1]["flags"]) == bit
    sb = np.zeros((4, 9))
    var = 0.01**2 + (2e-5) ** 2 * 0.2
    for v, bit in ((h.bias_chi2 * 0.99, 0), (h.bias_chi2 * 1.01, H.BIAS)):
        sb[3, 8] = np.sqrt(v * var)
        assert int(H.assess(h, hs, 10.2, **{**_inputs(), "speed_bias": sb})[1]["flags"]) == bit
    poses = _inputs()["poses"]
    for angle, bit in ((h.still_rotation * 0.99, 0), (h.still_rotation * 1.01, H.STILL_TURN)):
        poses[3, 3:] = [np.cos(angle / 2), 0, 0, np.sin(angle / 2)]
        assert int(H.assess(h, hs, 10.2, **{**_inputs(), "poses": poses})[1]["flags"]) == bit
    uv = np.zeros((12, 4, 2))
    uv[:, 3, 0] = h.still_flow * 1.01  # the image moved: no evidence of a still camera
    assert int(H.assess(h, hs, 10.2, **{**_inputs(), "poses": poses, "uv": uv})[1]["flags"]) == 0
    hs2, rep = H.assess(h, hs, 10.25, **{**_inputs(), "poses": poses})
    hs3, _ = H.assess(h, hs2, 10.3, **_inputs())
    assert int(hs3.flags) == H.STILL_TURN and float(hs3.first_t) == 10.25


def test_summarize_and_describe():
    """Hand-computed: the first flag, the OR, the counts."""
    f = [0, 0, H.STILL_TURN, 0, H.STILL_TURN | H.IMU_CHI2]
    s = H.summarize(f, 1.0 + 0.05 * np.arange(1, 6), 1.0)
    assert s["ok"] is False and s["flags"] == 9 and s["checks"] == ["imu_chi2", "still_turn"]
    assert s["flagged_solves"] == 2 and s["counts"] == dict(imu_chi2=1, bias=0, cost_jump=0, still_turn=2)
    assert s["first_flagged_frame"] == 2 and s["first_flagged_after_s"] == pytest.approx(0.15)
    assert "still image" in s["message"] and "0.15 s after the start" in s["message"]
    assert H.summarize([], [], 0.0)["ok"] is True and H.describe(0) == ""
    assert cli.health_lines(s, "hint")[-1] == "hint" and "WARNING" in cli.health_lines(s)[0]


@pytest.mark.parametrize("field, value", [("imu_chi2", 0.0), ("bias_chi2", float("nan")), ("cost_ratio", -1.0),
                                          ("still_flow", True), ("cost_history", 0), ("still_min_tracks", 2.5),
                                          ("enabled", 1)])
def test_bad_health_settings_are_refused(field, value):
    noise = euroc.read_sensor_yaml(euroc.shipped("sensors", "imu0_sensor.yaml")).imu_noise()
    with pytest.raises(ValueError, match=f"HealthConfig.{field}"):
        SlidingWindowEstimator(noise, np.array([0, 0, 0, 1.0, 0, 0, 0]),
                               WindowConfig(health=HealthConfig(**{field: value})))
