"""The estimator as one compiled step (jaxvio.vio.estimator.step): a run as a lax.scan over
frames makes the same decisions and estimates as an independent numpy implementation of
the estimator's bookkeeping (tests/numpy_estimator.py) and as the class's add_frame loop,
compiles once, refuses bad frames at the boundary, and batches over runs."""

import chex
import jax
import numpy as np
import pytest

import jaxvio  # noqa: F401
from jaxvio import imu, sim
from jaxvio.runs import vio_run as runs
from jaxvio.vio.estimator import StepSpec, WindowConfig
from jaxvio.vio.estimator import scan as _scan
from numpy_estimator import NumpyEstimator


def _frames(seq, frames):
    return [(seq.t_cam[b], seq.imu_segment(seq.t_cam[a], seq.t_cam[b]), *seq.frame(b))
            for a, b in zip(frames[:-1], frames[1:])]


def _oracle(seq, frames, cfg):
    """The numpy estimator over ``frames`` of ``seq``, from the ground truth of the first."""
    est = NumpyEstimator(seq.imu_noise_model(), seq.T_bc, cfg, gravity=seq.gravity)
    est.initialize(seq.t_cam[frames[0]], seq.body_poses[frames[0]], seq.speed_bias(frames[0]))
    for frame in _frames(seq, frames):
        est.add_frame(*frame)
    return est


def _assert_same_run(est, out, counters):
    """The scan's outputs against an estimator's records of the same run."""
    pf = est.diagnostics.per_frame()
    np.testing.assert_array_equal(out["keyframe"], pf["keyframe"])
    np.testing.assert_array_equal(out["status"], pf["status"])
    np.testing.assert_array_equal(out["iterations"], pf["iterations"])
    np.testing.assert_array_equal(out["active_landmarks"], pf["active_landmarks"])
    np.testing.assert_allclose(out["cost"], pf["cost"], rtol=1e-6, atol=1e-12)  # (the first costs are ~1e-21)
    np.testing.assert_allclose(out["pose"], np.array([f.pose for f in est.online[1:]]), atol=1e-6)
    np.testing.assert_allclose(out["speed_bias"], np.array([f.speed_bias for f in est.online[1:]]), atol=1e-5)
    cov = np.array([f.covariance for f in est.online[1:]])
    assert np.all(np.isfinite(cov))
    scale = np.abs(cov).max(axis=(1, 2))
    assert (np.abs(np.asarray(out["covariance"]) - cov).max(axis=(1, 2)) / scale).max() < 1e-4  # relative, per frame
    t_final, pose_final = out["final"][0], out["final"][1]
    left = ~np.isnan(t_final)
    np.testing.assert_allclose(t_final[left], [f.t for f in est.final])
    np.testing.assert_allclose(pose_final[left], np.array([f.pose for f in est.final]), atol=1e-6)
    d = est.diagnostics
    assert {k: int(v) for k, v in counters.items()} == dict(
        failed=d.failed, landmarks_removed=d.landmarks_removed, observations_rejected=d.observations_rejected,
        dropped=d.dropped, observations_truncated=d.observations_truncated)
    assert set(pf["keyframe"]) == {-1, 0, 1}  # both slides happened


@pytest.mark.slow
def test_the_scan_makes_the_numpy_estimators_decisions_and_the_class_the_scans_and_compiles_once():
    """Oracle: the numpy estimator (its own slot table and IMU intervals, one compiled solve
    per frame), default config.  3 s of the standard sequence: 90 frames, in 3 chunks of
    40 (the last padded), one compiled program.  The class, which runs the same step one
    frame at a time, gives the scan's outputs."""
    seq = sim.simulate(duration=3.0, seed=1)
    frames = list(range(len(seq.t_cam)))
    spec = StepSpec.create(WindowConfig(), seq.imu_noise_model())
    params, state, stacked = runs.scan_inputs(seq, frames, spec)
    before = _scan.run_chunk._cache_size()
    state, out = _scan.run(spec, params, state, stacked, chunk=40)
    assert _scan.run_chunk._cache_size() == before + 1
    _assert_same_run(_oracle(seq, frames, WindowConfig()), out, state.counters)
    _assert_same_run(runs.run_frames(seq, frames, WindowConfig())["estimator"], out, state.counters)


def test_preintegrate_masked_equals_preintegrate_and_compiles_once_for_every_count():
    """The masked buffer's result is preintegrate's for the first ``count`` samples, for any
    count, with garbage beyond it; one program serves every count."""
    t = np.linspace(0.0, 0.5, 101)
    acc = np.stack([0.5 * np.sin(3 * t), 0.3 * np.cos(2 * t), 9.81 + 0.2 * np.sin(5 * t)], axis=1)
    gyr = np.stack([0.5 * np.sin(2 * t), -0.3 * np.cos(t), 0.8 + 0.4 * t], axis=1)
    noise, b_a, b_g = imu.ImuNoise.euroc(), np.array([0.08, -0.05, 0.12]), np.array([0.01, -0.02, 0.015])
    S = 128

    def buf(a):
        out = np.full((S,) + a.shape[1:], 1e3)
        out[: a.shape[0]] = a
        return out

    chex.clear_trace_counter()

    @jax.jit
    @chex.assert_max_traces(n=1)  # one trace, so one program, for every count
    def f(c):
        return imu.preintegrate_masked(buf(t), buf(acc), buf(gyr), c, b_a, b_g, noise)

    for count in (2, 9, 101):
        ref = imu.preintegrate(t[:count], acc[:count], gyr[:count], b_a, b_g, noise)
        got = f(np.int32(count))
        for name in ("alpha", "beta", "q", "dt", "jacobian", "covariance", "max_gap"):
            np.testing.assert_allclose(np.asarray(getattr(got, name)), np.asarray(getattr(ref, name)), rtol=1e-13,
                                       atol=1e-18, err_msg=f"{name}, count {count}")


def test_stack_frames_refuses_bad_frames_naming_them():
    seq = sim.simulate(duration=0.5, seed=0)
    good = _frames(seq, list(range(len(seq.t_cam))))
    t, (ti, acc, gyr), ids, uv = good[3]
    bad_acc = acc.copy()
    bad_acc[2, 1] = np.nan
    cases = {
        "not after the previous frame": good[:3] + [(good[1][0],) + good[3][1:]],
        "non-finite": good[:3] + [(t, (ti, bad_acc, gyr), ids, uv)],
        "appears twice": good[:3] + [(t, (ti, acc, gyr), np.r_[ids[:-1], ids[0]], uv)],
        "must be >= 0": good[:3] + [(t, (ti, acc, gyr), np.r_[ids[:-1], -4], uv)],
    }
    for message, frames in cases.items():
        with pytest.raises(ValueError, match=f"frame 3: .*{message}"):
            _scan.stack_frames(seq.t_cam[0], frames)
    with pytest.raises(ValueError, match="frame 0: .* do not fit the capacity imu_samples=4"):
        _scan.stack_frames(seq.t_cam[0], good, imu_samples=4)
    stacked = _scan.stack_frames(seq.t_cam[0], good)  # the good frames pass, unchanged by the checks above
    assert stacked.t.shape == (len(good),) and np.all(stacked.real)
    with pytest.raises(ValueError, match="interval_samples"):
        StepSpec.create(WindowConfig(), seq.imu_noise_model(), interval_samples=1)
    spec = StepSpec.create(WindowConfig(), seq.imu_noise_model(), interval_samples=8)
    params, state, _ = runs.scan_inputs(seq, [0, 1], spec)
    with pytest.raises(ValueError, match="more than one interval's buffer"):  # before anything compiles
        _scan.run(spec, params, state, stacked)
    with pytest.raises(ValueError, match="chunk must be a positive integer"):
        _scan.run(spec, params, state, stacked, chunk=0)
    gt = np.asarray(seq.body_poses)
    with pytest.raises(ValueError, match="noise must be a jaxvio.imu.ImuNoise"):
        _scan.start(spec, (0.1, 0.01, 1e-3, 1e-4), seq.T_bc, seq.gravity, 0.0, gt[0], seq.speed_bias(0))
    with pytest.raises(ValueError, match="T_bc quaternion"):
        _scan.start(spec, seq.imu_noise_model(), np.zeros(7), seq.gravity, 0.0, gt[0], seq.speed_bias(0))


@pytest.mark.slow
def test_a_batch_of_runs_makes_each_runs_decisions_with_gates_truncation_and_short_imu_span():
    """Two seeds in one compiled call per chunk (run_batch), each against its own numpy
    estimator run, with every optional branch on: the chi-square gates (2 % outliers), an
    observation list shorter than the window needs (truncated), a 0.3 s IMU span
    (factors left out at drops), the landmarks of a marginalized frame restarted
    (``landmark_handoff="restart"``) and first-estimate Jacobians.  Small window; the batch compiles once for its chunks."""
    cfg = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8, max_observations=200, outlier_chi2=5.99,
                       max_imu_span=0.3, landmark_handoff="restart", fej=True)
    seqs = [sim.simulate(duration=2.0, seed=s, outlier_fraction=0.02) for s in (0, 1)]
    frames = list(range(len(seqs[0].t_cam)))
    ests = [_oracle(q, frames, cfg) for q in seqs]
    spec = StepSpec.create(cfg, seqs[0].imu_noise_model(), interval_samples=256)
    params, states, stacked = runs.scan_batch_inputs(seqs, frames, spec)
    before = _scan.run_chunk_batch._cache_size()
    states, outs = _scan.run_batch(spec, params, states, stacked, chunk=25)
    assert _scan.run_chunk_batch._cache_size() == before + 1
    for b, est in enumerate(ests):
        _assert_same_run(est, jax.tree_util.tree_map(lambda a: a[b], outs),
                         jax.tree_util.tree_map(lambda a: a[b], states.counters))
        d = est.diagnostics
        assert d.observations_truncated > 0 and d.observations_rejected > 0 and d.landmarks_removed > 0
    assert not np.allclose(outs["pose"][0], outs["pose"][1])  # two different runs
