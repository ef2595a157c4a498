"""The estimator package's pieces on their own: landmark slots and re-hosting, the
keyframe test, the IMU intervals, and the per-frame diagnostics of a run."""

import numpy as np
import pytest

from jaxvio import imu, sim
from jaxvio.lie import pose, so3
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig
from jaxvio.vio.estimator.imu_intervals import ImuIntervals
from jaxvio.vio.estimator.keyframes import MIN_COMMON, is_keyframe
from jaxvio.vio.estimator.landmarks import Landmarks
from jaxvio.vio.estimator.solve import sqrt_information  # (the compiled whitening the estimator uses)

CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)  # tests/test_window.py's capacity


def test_new_tracks_take_the_first_free_slot_and_are_ignored_when_none_is_left():
    lms = Landmarks.empty(3, 4)
    lms.add(0, [7, 9], np.array([[0.1, 0.2], [0.3, 0.4]]))
    lms.add(1, [9, 4, 5], np.array([[0.31, 0.41], [0.5, 0.6], [0.7, 0.8]]))  # 5: no slot left
    assert lms.slot_of == {7: 0, 9: 1, 4: 2}
    np.testing.assert_array_equal(lms.track, [7, 9, 4])
    np.testing.assert_array_equal(lms.host, [0, 0, 1])
    np.testing.assert_array_equal(lms.seen, [[1, 0, 0, 0], [1, 1, 0, 0], [0, 1, 0, 0]])
    np.testing.assert_array_equal(lms.uv[1, 1], [0.31, 0.41])
    assert not lms.active.any()
    lms.free(0)
    lms.add(2, [5], np.array([[0.9, 0.9]]))  # the freed slot is reused, hosted in the new frame
    assert lms.slot_of == {9: 1, 4: 2, 5: 0} and lms.host[0] == 2 and lms.seen[0].tolist() == [0, 0, 1, 0]


def _camera(rng):
    q = so3.exp(rng.normal(scale=0.3, size=3))
    return np.concatenate([rng.normal(size=3), np.asarray(q)])


def test_rehost_transfers_the_depth_of_the_same_world_point():
    """Oracle: the world point from host 0's ray and depth, expressed in the new host
    camera with jaxvio.lie.pose (inverse, transform), not the rotation-matrix code under test."""
    rng = np.random.default_rng(0)
    T = [_camera(rng) for _ in range(3)]  # T_wc of frame slots 0..2
    cams = (np.stack([np.asarray(so3.to_matrix(t[3:])) for t in T]), np.stack([t[:3] for t in T]))
    lms = Landmarks.empty(4, 3)
    uv = rng.uniform(-0.3, 0.3, size=(4, 2))
    lms.add(0, np.arange(4), uv)
    lms.active[:] = True
    lms.inv_depth[:] = [0.2, 0.5, 1.0, 1e-4]  # the last ends far beyond max_depth
    new = np.array([1, 2, 1, 2])
    lms.rehost(np.arange(4), 0, new, cams, CFG)
    for s in range(3):
        X_w = pose.act(T[0], np.append(uv[s], 1.0) / [0.2, 0.5, 1.0][s])
        X_c = np.asarray(pose.act(pose.inverse(T[new[s]]), X_w))
        np.testing.assert_allclose(lms.inv_depth[s], 1.0 / X_c[2], rtol=1e-12)
    np.testing.assert_array_equal(lms.host[:3], new[:3])
    assert lms.track[3] == -1 and 3 not in lms.slot_of  # freed: its transferred depth is implausible


def test_keyframe_test_is_the_mean_parallax_of_the_common_landmarks():
    M, p = 30, 0.02
    lms = Landmarks.empty(M, 3)
    uv = np.random.default_rng(1).uniform(-0.5, 0.5, size=(M, 2))
    step = np.tile([[0.6 * p, 0.8 * p]], (M, 1))  # |step| = p for every landmark
    lms.add(0, np.arange(M), uv)
    lms.add(1, np.arange(M), uv + 0.99 * step)
    assert not is_keyframe(lms, 0, 1, p)
    lms.uv[:, 1] = uv + 1.01 * step
    assert is_keyframe(lms, 0, 1, p)
    lms.uv[:, 1] = uv  # no motion at all, but too few common landmarks: a keyframe
    lms.seen[MIN_COMMON - 1:, 1] = False
    assert is_keyframe(lms, 0, 1, p)
    lms.seen[MIN_COMMON - 1, 1] = True
    assert not is_keyframe(lms, 0, 1, p)
    assert is_keyframe(lms, 0, 1, None)


def _rows_match_the_list(chain):
    """The stacked rows hold each interval's preintegration and the whitening of its
    covariance (the placeholder and the identity where none)."""
    pre, L, _ = chain.stacked(len(chain.pres) + 1)
    for k, p in enumerate(chain.pres):
        ref, ref_L = (chain.placeholder, np.eye(15)) if p is None else (p, np.asarray(sqrt_information(p.covariance)))
        np.testing.assert_array_equal(pre.covariance[k], ref.covariance)
        np.testing.assert_array_equal(pre.alpha[k], ref.alpha)
        np.testing.assert_array_equal(L[k], ref_L)


def test_imu_intervals_join_slide_and_stack():
    seq = sim.simulate(duration=0.3, n_random_landmarks=5, seed=0)
    t = seq.t_cam[:4]
    chain = ImuIntervals.empty(4, seq.imu_noise_model())
    sb = np.array([seq.speed_bias(j) for j in range(4)])
    for k in range(3):
        chain.integrate(k, seq.imu_segment(t[k], t[k + 1]), sb[k])
    pre, L, mask = chain.stacked(4)
    assert mask.tolist() == [True, True, True] and L.shape == (3, 15, 15)
    _rows_match_the_list(chain)
    np.testing.assert_allclose(pre.dt, np.diff(t), rtol=1e-12)
    # joining intervals 1 and 2 equals preintegrating their samples in one go, the shared one once
    (t1, a1, g1), (t2, a2, g2) = chain.segments[1], chain.segments[2]
    assert t1[-1] == t2[0]
    whole = imu.preintegrate(np.r_[t1, t2[1:]], np.r_[a1, a2[1:]], np.r_[g1, g2[1:]], sb[1, 3:6], sb[1, 6:9],
                             seq.imu_noise_model())
    chain.join(2, sb[1], keep=True)
    for name in ("alpha", "beta", "q", "dt", "jacobian"):
        np.testing.assert_allclose(getattr(chain.pres[1], name), np.asarray(getattr(whole, name)), rtol=1e-12,
                                   atol=1e-15, err_msg=name)
    np.testing.assert_allclose(chain.pres[1].covariance, np.asarray(whole.covariance), rtol=1e-10, atol=1e-18)
    assert chain.pres[2] is None and chain.stacked(3)[2].tolist() == [True, True, False]
    _rows_match_the_list(chain)
    chain.slide()
    assert chain.pres[0] is not None and chain.pres[1] is None and chain.pres[2] is None
    _rows_match_the_list(chain)
    chain.integrate(1, seq.imu_segment(t[3], seq.t_cam[4]), sb[3])
    _rows_match_the_list(chain)
    chain.join(1, sb[0], keep=True)  # intervals 0 and 1 join into 0
    _rows_match_the_list(chain)
    chain.join(1, sb[0], keep=False)  # interval 0 left without a factor
    assert chain.pres[0] is None and chain.segments[0] is None
    chain.slide()
    assert len(chain.pres) == 3 and chain.stacked(3)[2].tolist() == [False, False, False]
    _rows_match_the_list(chain)


@pytest.fixture(scope="module")
def run():
    seq = sim.simulate(duration=1.5, n_random_landmarks=20, seed=3)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity)
    est.initialize(seq.t_cam[0], seq.body_poses[0], seq.speed_bias(0))
    for j in range(1, seq.n_frames):
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
    return seq, est


def test_per_frame_diagnostics_say_what_each_frame_did(run):
    seq, est = run
    d, rows = est.diagnostics, est.diagnostics.per_frame()
    n = seq.n_frames - 1
    assert all(v.shape == (n,) for v in rows.values())
    kf = rows["keyframe"]
    assert np.all(kf[: CFG.frames - 2] == -1) and np.all(kf[CFG.frames - 2:] >= 0)  # full from the 7th frame on
    assert np.sum(kf == 1) == len(est.final) and np.sum(kf == 0) == d.dropped > 0
    assert np.array_equal(rows["status"], d.status) and np.array_equal(rows["iterations"], d.iterations)
    np.testing.assert_array_equal(rows["cost"], [c for _, c in d.costs])
    assert rows["active_landmarks"][-1] == est.landmarks.active.sum() and rows["active_landmarks"].max() > 0
    x, data = est.last_slide_input  # a slide takes the full window
    assert data.frame_mask.all() and x.poses.shape == (CFG.frames, 7)


def test_more_tracks_than_slots_first_come_first_served():
    """The drop policy for more tracks than ``max_landmarks``: ids take the free slots in the
    order a frame lists them; the rest are ignored (no observation stored) until slots free
    up, and an ignored id seen later starts its track then.  The estimator stays finite."""
    seq = sim.simulate(duration=0.8, seed=0)  # ~300 landmarks, most of them seen in every frame
    cfg = CFG  # (the capacity of the other estimator tests: compiled once)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, cfg, gravity=seq.gravity)
    est.initialize(seq.t_cam[0], seq.body_poses[0], seq.speed_bias(0))
    ids, _ = seq.frame(1)
    assert ids.size > 2 * cfg.max_landmarks
    est.add_frame(seq.t_cam[1], seq.imu_segment(seq.t_cam[0], seq.t_cam[1]), *seq.frame(1))
    lms = est.landmarks
    assert sorted(lms.slot_of) == sorted(ids[: cfg.max_landmarks].tolist())
    assert lms.seen[:, 1].sum() == cfg.max_landmarks
    admitted = set(lms.slot_of)
    for j in range(2, seq.n_frames):
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
        live = lms.track[lms.live]
        assert live.size <= cfg.max_landmarks and set(live.tolist()) == set(lms.slot_of)
        admitted |= set(lms.slot_of)
    assert len(admitted) > cfg.max_landmarks  # freed slots took ids that had been ignored
    assert est.solve_summary()["failed"] == 0 and np.all(np.isfinite(est.poses))
    err = np.linalg.norm(est.online[-1].pose[:3] - seq.body_poses[seq.n_frames - 1, :3])
    assert err < 0.2, err
