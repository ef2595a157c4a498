"""Degenerate motion and data, and the estimator's handling of failed solves.

Each scenario runs the estimator for about a second and checks that its state stays
finite and close to the truth, and that :meth:`SlidingWindowEstimator.observability`
names what the window cannot determine (the standard sequence is the control: there
it names nothing but the gauge).  Numbers quoted are from the runs of this file.
"""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jaxvio import sim
from jaxvio.lie import so3
from jaxvio.vio.estimator import step as _step
from jaxvio.solver import Status
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig

CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)  # as tests/test_window.py: one compilation
N_FRAMES = 36  # 1.2 s at 30 Hz


def run(seq, n_frames=N_FRAMES, frame=None, skip=()):
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity)
    gt = np.asarray(seq.body_poses)
    est.initialize(seq.t_cam[0], gt[0], seq.speed_bias(0))
    for j in range(1, n_frames):
        ids, uv = (frame or seq.frame)(j)
        if j in skip:
            ids, uv = ids[:0], uv[:0]
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), ids, uv)
    return est


def check_finite_and_close(est, seq, n_frames=N_FRAMES, tol=0.3):
    assert all(np.all(np.isfinite(a)) for a in (est.poses, est.sbs, est.landmarks.inv_depth, est.prior.J))
    assert est.solve_summary()["failed"] == 0
    err = np.linalg.norm(est.online[-1].pose[:3] - seq.body_poses[n_frames - 1, :3])
    assert err < tol, err


@pytest.fixture(scope="module")
def standard():
    return sim.simulate(duration=1.3, n_random_landmarks=40, seed=3)


@pytest.mark.slow  # compiles the window solve and the analysis (~25 s)
def test_standard_motion_is_the_control(standard):
    est = run(standard)
    check_finite_and_close(est, standard)
    rep = est.observability()
    assert rep.gauge_null and rep.n_null == 0
    assert min(rep.weakest) > 10 * 5e-15, str(rep)  # ten times the null threshold
    assert rep.unobservable == () and rep.undetermined == (), str(rep)
    assert all(np.isfinite(v) for v in rep.sigma.values()), str(rep)


@pytest.mark.slow  # a growing joined IMU segment: one preintegration compile per length bucket
def test_standing_still():
    seq = sim.simulate("static", duration=1.3, n_random_landmarks=40, seed=3)
    est = run(seq)
    check_finite_and_close(est, seq)
    rep = est.observability()
    # no rotation: roll/pitch and the accelerometer bias cannot be told apart (2 null directions);
    # no translation: no depth, no scale
    assert rep.gauge_null and "tilt" in rep.unobservable, str(rep)
    assert rep.n_landmarks_without_depth > rep.n_landmarks, str(rep)
    assert {"inverse_depth", "scale"} <= set(rep.undetermined), str(rep)


def test_constant_velocity():
    # straight line at 2 m/s, constant orientation: the accelerometer sees gravity only
    traj = sim.constant_twist_trajectory(omega_b=(0.0, 0.0, 0.0), v_b=(0.0, 2.0, 0.0))
    seq = sim.simulate(traj, duration=1.3, n_random_landmarks=40, seed=3)
    est = run(seq)
    check_finite_and_close(est, seq)
    rep = est.observability()
    assert rep.gauge_null and rep.unobservable == ("tilt",), str(rep)  # accelerometer bias vs roll/pitch
    assert rep.n_null == 2
    assert np.isinf(rep.sigma_window["acc_bias"])  # the window's data alone cannot fix b_a at all
    assert rep.undetermined == (), str(rep)  # the prior still does


def test_pure_rotation():
    seq = sim.simulate("pure_rotation", duration=1.3, n_random_landmarks=40, seed=3)
    est = run(seq)
    check_finite_and_close(est, seq)
    rep = est.observability()
    # no parallax: (almost) nothing is triangulated; no translation: no scale
    assert rep.n_landmarks_without_depth > 3 * rep.n_landmarks, str(rep)
    assert "scale" in rep.unobservable and "inverse_depth" in rep.undetermined, str(rep)
    assert rep.n_null > 2


def far_frames(seq, dist=1000.0, n=60, seed=1):
    """Observations of ``n`` points ``dist`` metres away, in view of frame 0 (1 px noise)."""
    rng = np.random.default_rng(seed)
    c0 = seq.camera_poses[0]
    uv0 = rng.uniform([-0.6, -0.4], [0.6, 0.4], (n, 2))
    rays = np.c_[uv0, np.ones(n)]
    X = c0[:3] + dist * (rays / np.linalg.norm(rays, axis=1)[:, None]) @ np.asarray(so3.to_matrix(c0[3:])).T

    def frame(j):
        c = seq.camera_poses[j]
        pc = (X - c[:3]) @ np.asarray(so3.to_matrix(c[3:]))
        uv = pc[:, :2] / pc[:, 2:3]
        ids = np.flatnonzero((pc[:, 2] > 0) & np.all(np.abs(seq.focal * uv) < [seq.cx, seq.cy], axis=1))
        return ids, uv[ids] + rng.normal(0.0, 1.0 / seq.focal, (ids.size, 2))

    return frame


def test_all_landmarks_far_away(standard):
    est = run(standard, frame=far_frames(standard))
    check_finite_and_close(est, standard)
    rep = est.observability()
    # 1 km away: the parallax over the window (< 1 mrad) is far below min_parallax; nothing
    # is triangulated, vision constrains nothing and the window is IMU-only
    assert rep.n_landmarks == 0 and rep.n_landmarks_without_depth > 20, str(rep)
    assert "inverse_depth" in rep.unobservable, str(rep)
    assert rep.frames_without_vision == tuple(range(est.n))
    assert {"velocity", "gyro_bias"} <= set(rep.unobservable), str(rep)  # the IMU alone cannot fix them
    assert {"rotation", "velocity"} <= set(rep.undetermined), str(rep)  # IMU-only drift since the last vision


def test_frame_without_observations(standard):
    j = N_FRAMES - 3  # still in the window at the end (a frame without tracks counts as a keyframe)
    est = run(standard, skip={j})
    check_finite_and_close(est, standard)
    slot = int(np.flatnonzero(np.isclose(est.times, standard.t_cam[j]))[0])
    rep = est.observability()
    assert rep.frames_without_vision == (slot,), str(rep)
    # the IMU bridges it: with the prior nothing is undetermined.  (The window's data alone
    # puts tilt vs. accelerometer bias at a relative eigenvalue of 1e-15 to 5e-15 here, 1.2 s
    # in: at the null threshold, so not asserted; the control's is far above it.)
    assert rep.undetermined == (), str(rep)


def test_observability_rejects_bad_options(standard):
    est = SlidingWindowEstimator(standard.imu_noise_model(), standard.T_bc, CFG, gravity=standard.gravity)
    est.initialize(standard.t_cam[0], standard.body_poses[0], standard.speed_bias(0))
    with pytest.raises(ValueError, match="single frame"):
        est.observability()
    with pytest.raises(ValueError, match="typical: unknown name 'speed'"):
        est.observability(typical=dict(speed=1.0))
    with pytest.raises(ValueError, match="null_tol"):
        est.observability(null_tol=0.0)


# ---------------------------------------------------------------- failed solves


def test_failed_solve_keeps_the_previous_state(standard, monkeypatch):
    """The step's solve replaced (at trace time) by one whose 4th solve, the first with 5
    frames, blows up, and whose 5th, with 6, runs into the damping limit.  The estimator
    is built with its own interval buffer size, so that it compiles its own step with the
    patched solve (no other test shares that program)."""
    real = _step.compiled_solve

    def failing(problem, x, data, max_iterations, tol):
        res = real(problem, x, data, max_iterations, tol)
        n = data.frame_mask.sum()
        nan_x = dataclasses.replace(res.x, poses=jnp.where(n == 5, jnp.nan, res.x.poses))
        status = jnp.where(n == 5, Status.NON_FINITE, jnp.where(n == 6, Status.DAMPING_LIMIT, res.status))
        return dataclasses.replace(res, x=nan_x, status=status.astype(res.status.dtype))

    monkeypatch.setattr(_step, "compiled_solve", failing)
    est = SlidingWindowEstimator(standard.imu_noise_model(), standard.T_bc, CFG, gravity=standard.gravity,
                                 interval_samples=2047, keep_inputs=True)
    est.initialize(standard.t_cam[0], standard.body_poses[0], standard.speed_bias(0))
    for j in range(1, 15):
        seg = standard.imu_segment(standard.t_cam[j - 1], standard.t_cam[j])
        est.add_frame(standard.t_cam[j], seg, *standard.frame(j))
        x_in = est.last_solve_input[0]
        if j == 4:  # (the window is not yet full: no slide after the solve)
            assert est.last_status == Status.NON_FINITE
            # the state is exactly what went into the failed solve (IMU prediction of the new frame)
            np.testing.assert_array_equal(est.poses, x_in.poses)
            np.testing.assert_array_equal(est.sbs, x_in.speed_bias)
        if j == 5:
            assert est.last_status == Status.DAMPING_LIMIT
            assert not np.array_equal(est.poses, x_in.poses)  # moved: the solver's x was kept
    s = est.solve_summary()
    assert s["solves"] == 14 and s["failed"] == 1 and s["NON_FINITE"] == 1 and s["DAMPING_LIMIT"] == 1
    assert s["converged"] + s.get("MAX_ITERATIONS", 0) == 12
    assert all(np.all(np.isfinite(a)) for a in (est.poses, est.sbs, est.landmarks.inv_depth))
    err = np.linalg.norm(est.online[-1].pose[:3] - standard.body_poses[14, :3])
    assert err < 0.1, err
