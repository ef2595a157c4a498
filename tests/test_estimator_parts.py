"""The estimator package's pieces on their own: landmark slots and re-hosting, the
keyframe test, the IMU intervals, and the per-frame diagnostics of a run."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvio import imu, sim
from jaxvio.lie import pose, so3
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig
from jaxvio.vio.estimator import imu_buffers as ib
from jaxvio.vio.estimator import slots
from jaxvio.vio.estimator.solve import sqrt_information  # (the compiled whitening the estimator uses)

CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)  # tests/test_window.py's capacity


def _add(t, k, ids, uv):
    ids = np.asarray(ids)
    return slots.add(t, k, jnp.asarray(ids), jnp.asarray(uv, jnp.float64), jnp.ones(ids.size, bool))


def _slot_of(t):
    """``{track id: slot}`` of the live slots."""
    return {int(t.track[s]): int(s) for s in np.flatnonzero(np.asarray(t.live))}


def test_new_tracks_take_the_first_free_slot_and_are_ignored_when_none_is_left():
    t = _add(slots.SlotTable.empty(3, 4), 0, [7, 9], np.array([[0.1, 0.2], [0.3, 0.4]]))
    t = _add(t, 1, [9, 4, 5], np.array([[0.31, 0.41], [0.5, 0.6], [0.7, 0.8]]))  # 5: no slot left
    assert _slot_of(t) == {7: 0, 9: 1, 4: 2}
    np.testing.assert_array_equal(t.track, [7, 9, 4])
    np.testing.assert_array_equal(t.host, [0, 0, 1])
    np.testing.assert_array_equal(t.seen, [[1, 0, 0, 0], [1, 1, 0, 0], [0, 1, 0, 0]])
    np.testing.assert_array_equal(t.uv[1, 1], [0.31, 0.41])
    assert not t.active.any()
    t = slots.free(t, jnp.array([True, False, False]))
    t = _add(t, 2, [5], np.array([[0.9, 0.9]]))  # the freed slot is reused, hosted in the new frame
    assert _slot_of(t) == {9: 1, 4: 2, 5: 0} and t.host[0] == 2 and t.seen[0].tolist() == [0, 0, 1, 0]


def _camera(rng):
    q = so3.exp(rng.normal(scale=0.3, size=3))
    return np.concatenate([rng.normal(size=3), np.asarray(q)])


def test_rehost_transfers_the_depth_of_the_same_world_point():
    """Oracle: the world point from host 0's ray and depth, expressed in the new host
    camera with jaxvio.lie.pose (inverse, transform), not the rotation-matrix code under test."""
    rng = np.random.default_rng(0)
    T = [_camera(rng) for _ in range(3)]  # T_wc of frame slots 0..2
    cams = (jnp.stack([so3.to_matrix(t[3:]) for t in T]), jnp.stack([t[:3] for t in T]))
    uv = rng.uniform(-0.3, 0.3, size=(4, 2))
    t = _add(slots.SlotTable.empty(4, 3), 0, np.arange(4), uv)
    t = dataclasses.replace(t, active=jnp.ones(4, bool), inv_depth=jnp.array([0.2, 0.5, 1.0, 1e-4]))  # the last: far
    new = np.array([1, 2, 1, 2])
    t = slots.rehost(t, jnp.ones(4, bool), 0, jnp.asarray(new), cams, CFG)
    for s in range(3):
        X_w = pose.act(T[0], np.append(uv[s], 1.0) / [0.2, 0.5, 1.0][s])
        X_c = np.asarray(pose.act(pose.inverse(T[new[s]]), X_w))
        np.testing.assert_allclose(t.inv_depth[s], 1.0 / X_c[2], rtol=1e-12)
    np.testing.assert_array_equal(t.host[:3], new[:3])
    assert t.track[3] == -1 and 3 not in _slot_of(t)  # freed: its transferred depth is implausible


def test_keyframe_test_is_the_mean_parallax_of_the_common_landmarks():
    M, p = 30, 0.02
    uv = np.random.default_rng(1).uniform(-0.5, 0.5, size=(M, 2))
    step = np.tile([[0.6 * p, 0.8 * p]], (M, 1))  # |step| = p for every landmark
    t = _add(_add(slots.SlotTable.empty(M, 3), 0, np.arange(M), uv), 1, np.arange(M), uv + 0.99 * step)

    def moved(t, uv1=None, seen1=None):
        uv_ = t.uv if uv1 is None else t.uv.at[:, 1].set(uv1)
        return dataclasses.replace(t, uv=uv_, seen=t.seen if seen1 is None else t.seen.at[:, 1].set(seen1))

    assert not slots.is_keyframe(t, 0, 1, p)
    assert slots.is_keyframe(moved(t, uv + 1.01 * step), 0, 1, p)
    few = np.arange(M) < slots.MIN_COMMON - 1  # no motion at all, but too few common landmarks: a keyframe
    assert slots.is_keyframe(moved(t, uv, few), 0, 1, p)
    assert not slots.is_keyframe(moved(t, uv, np.arange(M) < slots.MIN_COMMON), 0, 1, p)
    assert slots.is_keyframe(t, 0, 1, None)


S_BUF = 64  # samples per interval buffer
_put_jit = jax.jit(lambda b, k, t, acc, gyr, count, sb, noise: ib.integrate(ib.put(b, k, t, acc, gyr, count), k, sb,
                                                                            noise, "correlated")[0])
_join = jax.jit(ib.join, static_argnames=("c", "propagation"))
_slide = jax.jit(ib.slide)


def _put(b, k, segment, sb, noise):
    t, acc, gyr = (np.pad(a, [(0, S_BUF - a.shape[0])] + [(0, 0)] * (a.ndim - 1)) for a in segment)
    return _put_jit(b, k, t, acc, gyr, segment[0].shape[0], sb, noise)


def _rows_match(b, expected, noise):
    """The rows hold each interval's preintegration and the whitening of its covariance
    (the placeholder and the identity where ``expected[k]`` is None)."""
    ph = ib.placeholder(noise)
    for k, ref in enumerate(expected):
        ref = ph if ref is None else ref
        for name in ("alpha", "beta", "q", "dt", "jacobian"):
            np.testing.assert_allclose(getattr(b.rows, name)[k], np.asarray(getattr(ref, name)), rtol=1e-12,
                                       atol=1e-15, err_msg=f"{name}[{k}]")
        np.testing.assert_allclose(b.rows.covariance[k], np.asarray(ref.covariance), rtol=1e-10, atol=1e-18)
        L = np.eye(15) if expected[k] is None else np.asarray(sqrt_information(ref.covariance))
        np.testing.assert_allclose(b.L[k], L, rtol=0, atol=1e-12 * np.abs(L).max())  # (entries span 1e-9 .. 1e4)
    assert b.has.tolist() == [e is not None for e in expected]


def test_imu_intervals_join_slide_and_clear():
    """Oracle: jaxvio.imu.preintegrate of each interval's samples (joined: one array, the
    shared sample once), not the masked buffer code under test."""
    seq = sim.simulate(duration=0.3, n_random_landmarks=5, seed=0)
    noise, t = seq.imu_noise_model(), seq.t_cam[:5]
    sb = np.array([seq.speed_bias(j) for j in range(5)])
    seg = [seq.imu_segment(t[k], t[k + 1]) for k in range(4)]
    pre = lambda s, j: imu.preintegrate(*s, sb[j, 3:6], sb[j, 6:9], noise)  # noqa: E731
    cat = lambda a, b: tuple(np.concatenate([x, y[1:]]) for x, y in zip(a, b))  # noqa: E731
    b = ib.ImuBuffers.empty(4, S_BUF, noise)
    for k in range(3):
        b = _put(b, k, seg[k], sb[k], noise)
    _rows_match(b, [pre(seg[0], 0), pre(seg[1], 1), pre(seg[2], 2)], noise)
    np.testing.assert_allclose(b.rows.dt, np.diff(t[:4]), rtol=1e-12)
    ph = ib.placeholder(noise)
    b = _join(b, 2, jnp.asarray(sb[1]), True, ph, noise, "correlated")  # intervals 1 and 2 become one
    _rows_match(b, [pre(seg[0], 0), pre(cat(seg[1], seg[2]), 1), None], noise)
    b = _slide(b, ph)
    _rows_match(b, [pre(cat(seg[1], seg[2]), 1), None, None], noise)
    b = _put(b, 1, seg[3], sb[3], noise)
    b = _join(b, 1, jnp.asarray(sb[1]), True, ph, noise, "correlated")  # intervals 0 and 1 join into 0
    _rows_match(b, [pre(cat(cat(seg[1], seg[2]), seg[3]), 1), None, None], noise)
    b = _join(b, 1, jnp.asarray(sb[1]), False, ph, noise, "correlated")  # interval 0 left without a factor
    _rows_match(b, [None, None, None], noise)
    assert b.count.tolist() == [0, 0, 0]
    long = ib.ImuBuffers.empty(4, S_BUF, noise)  # a join that does not fit the buffer has no factor
    half = tuple(np.concatenate([a] * 5)[: S_BUF // 2 + 1] for a in seg[0])  # (the values do not matter here)
    half = (np.linspace(t[0], t[1], S_BUF // 2 + 1),) + half[1:]
    long = _put(_put(long, 0, half, sb[0], noise), 1, half, sb[1], noise)
    assert long.has[:2].all() and not _join(long, 1, jnp.asarray(sb[0]), True, ph, noise, "correlated").has[0]
    grown = ib.with_capacity(b, 2 * S_BUF)
    assert grown.t.shape == (3, 2 * S_BUF) and grown.acc.shape == (3, 2 * S_BUF, 3)


@pytest.fixture(scope="module")
def run():
    seq = sim.simulate(duration=1.5, n_random_landmarks=20, seed=3)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity, keep_inputs=True)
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
    assert sorted(_slot_of(lms)) == sorted(ids[: cfg.max_landmarks].tolist())
    assert lms.seen[:, 1].sum() == cfg.max_landmarks
    admitted = set(_slot_of(lms))
    x1 = est.state()  # device arrays, still valid after the next steps (which reuse the state's buffers)
    for j in range(2, seq.n_frames):
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
        live = est.landmarks.track[est.landmarks.live]
        assert live.size <= cfg.max_landmarks and np.unique(live).size == live.size
        admitted |= set(live.tolist())
    assert len(admitted) > cfg.max_landmarks  # freed slots took ids that had been ignored
    assert est.solve_summary()["failed"] == 0 and np.all(np.isfinite(est.poses))
    assert np.all(np.isfinite(np.asarray(x1.poses))) and est.last_solve_input is None  # (keep_inputs off)
    err = np.linalg.norm(est.online[-1].pose[:3] - seq.body_poses[seq.n_frames - 1, :3])
    assert err < 0.2, err


@pytest.mark.parametrize("span, samples", [(10.0, 16384), (1.0, 2048), (None, 2048)])
def test_the_interval_buffer_holds_an_interval_of_max_imu_span_at_the_imus_rate(monkeypatch, span, samples):
    """At 1 kHz a 10 s interval needs 10 001 samples: the buffer (2048) doubles to 16 384 at
    the first frame; 1 s fits as it is; without a bound it stays.  (The step itself is
    replaced by a stub that stops the frame: only the sizing before it runs.)"""
    from jaxvio.vio.estimator import step as _step

    class Stop(Exception):
        pass

    def stop(spec, params, state, frame):
        raise Stop(spec.interval_samples, state.imu.t.shape)

    monkeypatch.setattr(_step, "compiled_step", stop)
    seq = sim.simulate(duration=0.2, imu_rate=1000.0, n_random_landmarks=5, seed=0)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, dataclasses.replace(CFG, max_imu_span=span),
                                 gravity=seq.gravity)
    est.initialize(seq.t_cam[0], seq.body_poses[0], seq.speed_bias(0))
    with pytest.raises(Stop) as e:
        est.add_frame(seq.t_cam[1], seq.imu_segment(seq.t_cam[0], seq.t_cam[1]), *seq.frame(1))
    assert e.value.args == (samples, (CFG.frames - 1, samples)) and est.spec.interval_samples == samples
