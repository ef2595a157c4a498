"""Tests of jaxvio.evaluation.association, .alignment (Umeyama / 4-DoF) and .trajectory (ATE and RPE)."""

import numpy as np
import pytest
from scipy.optimize import minimize, minimize_scalar
from scipy.spatial.transform import Rotation

from jaxvio.evaluation import alignment, association
from jaxvio.evaluation import trajectory as ev
from jaxvio.lie import pose, so3
from conftest import random_quat

DEG = np.pi / 180.0


# ----------------------------------------------------------------------- helpers
# scipy (independent of jaxvio) stores quaternions [x, y, z, w]; jaxvio [w, x, y, z].
def to_scipy(q):
    """scipy Rotation of quaternions ``[w, x, y, z]`` (..., 4)."""
    q = np.asarray(q)
    return Rotation.from_quat(np.concatenate([q[..., 1:], q[..., :1]], axis=-1))


def wxyz(r):
    """Quaternions ``[w, x, y, z]`` of a scipy Rotation."""
    q = r.as_quat()
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def mat_of(q):
    return to_scipy(q).as_matrix()


def rot_z(a):
    return Rotation.from_rotvec([0.0, 0.0, a]).as_matrix()


def random_rotation(rng):
    return mat_of(random_quat(rng))


def random_trajectory(rng, n=60):
    """A smooth, non-degenerate 3-D trajectory with varying orientation."""
    s = np.linspace(0.0, 2.0 * np.pi, n)
    p = np.stack([3.0 * np.cos(s), 2.0 * np.sin(2 * s), 0.7 * np.sin(3 * s) + 0.2 * s], axis=1)
    p += 0.05 * rng.normal(size=p.shape)
    rv = np.cumsum(0.1 * rng.normal(size=(n, 3)), axis=0)
    return np.concatenate([p, wxyz(Rotation.from_rotvec(rv))], axis=1)


def transform_poses(poses, R, t, s=1.0):
    """Reference implementation of x -> s R x + t, R_wb -> R R_wb using scipy."""
    out = poses.copy()
    out[:, :3] = s * poses[:, :3] @ R.T + t
    out[:, 3:] = wxyz(Rotation.from_matrix(R) * to_scipy(poses[:, 3:]))
    return out


def square_path(side=2.0, per_side=10, z=1.0):
    corners = np.array([[0, 0], [side, 0], [side, side], [0, side], [0, 0]], float)
    pts, yaws = [], []
    for k in range(4):
        a, b = corners[k], corners[k + 1]
        for u in np.linspace(0.0, 1.0, per_side, endpoint=False):
            pts.append(a + u * (b - a))
            yaws.append(k * np.pi / 2)
    p = np.column_stack([np.array(pts), np.full(len(pts), z)])
    q = wxyz(Rotation.from_euler("z", np.array(yaws)[:, None]))
    return np.concatenate([p, q], axis=1)


# ------------------------------------------------------------------ association
def test_associate_jittered_different_rates(rng):
    t_ref = np.arange(0.0, 3.0, 0.005) + rng.uniform(-5e-4, 5e-4, 600)  # ~200 Hz
    k = np.arange(1, 58)
    t_est = 0.05 * k + rng.uniform(-2e-3, 2e-3, k.size)  # ~20 Hz, jittered
    t_est = np.concatenate([[-0.5], t_est, [5.0]])  # two stamps with no partner
    i_est, i_ref = association.associate(t_est, t_ref, max_dt=0.01)
    # every in-range estimate is matched, to its nearest reference stamp
    np.testing.assert_array_equal(i_est, np.arange(1, k.size + 1))
    expect = np.array([np.argmin(np.abs(t_ref - t)) for t in t_est[1:-1]])
    np.testing.assert_array_equal(i_ref, expect)
    assert np.all(np.abs(t_est[i_est] - t_ref[i_ref]) <= 0.01)


def test_associate_is_monotone_and_one_to_one(rng):
    # estimate faster than reference: several estimates share a nearest reference
    t_est = np.arange(0.0, 1.0, 0.004) + rng.uniform(-1e-3, 1e-3, 250)
    t_est.sort()
    t_ref = np.arange(0.0, 1.0, 0.02) + 0.003
    i_est, i_ref = association.associate(t_est, t_ref, max_dt=0.01)
    assert len(set(i_est.tolist())) == i_est.size
    assert len(set(i_ref.tolist())) == i_ref.size
    assert np.all(np.diff(i_est) > 0) and np.all(np.diff(i_ref) > 0)
    np.testing.assert_array_equal(i_ref, np.arange(t_ref.size))  # each reference once
    for a, b in zip(i_est, i_ref):  # and with its closest estimate
        assert a == np.argmin(np.abs(t_est - t_ref[b]))


def test_associate_respects_max_dt():
    i_est, i_ref = association.associate([0.0, 1.0, 2.0], [0.02, 1.005, 2.5], max_dt=0.01)
    assert i_est.tolist() == [1] and i_ref.tolist() == [1]
    i_est, i_ref = association.associate([0.0], [1.0])
    assert i_est.size == 0 and i_ref.size == 0


# -------------------------------------------------------------------- alignment
@pytest.mark.parametrize("trial", range(5))
def test_align_se3_recovers_transform(rng, trial):
    X = random_trajectory(rng)[:, :3]
    R, t = random_rotation(rng), rng.normal(size=3) * 5
    Y = X @ R.T + t
    R_h, t_h, s_h = alignment.align_se3(X, Y)
    np.testing.assert_allclose(R_h, R, atol=1e-9)
    np.testing.assert_allclose(t_h, t, atol=1e-9)
    assert s_h == 1.0
    assert np.linalg.det(R_h) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("trial", range(5))
def test_align_sim3_recovers_transform(rng, trial):
    X = random_trajectory(rng)[:, :3]
    R, t, s = random_rotation(rng), rng.normal(size=3) * 5, 1.7
    Y = s * X @ R.T + t
    R_h, t_h, s_h = alignment.align_sim3(X, Y)
    np.testing.assert_allclose(R_h, R, atol=1e-9)
    np.testing.assert_allclose(t_h, t, atol=1e-9)
    assert s_h == pytest.approx(s, abs=1e-9)


@pytest.mark.parametrize("trial", range(5))
def test_align_4dof_recovers_transform(rng, trial):
    X = random_trajectory(rng)[:, :3]
    psi = rng.uniform(-np.pi, np.pi)
    t = rng.normal(size=3) * 5
    Y = X @ rot_z(psi).T + t
    R_h, t_h, s_h = alignment.align_4dof(X, Y)
    np.testing.assert_allclose(R_h, rot_z(psi), atol=1e-9)
    np.testing.assert_allclose(t_h, t, atol=1e-9)
    assert s_h == 1.0


def test_align_sim3_is_optimal_on_noisy_points(rng):
    """Compare the closed form with a generic optimizer over (rotvec, t, log s)."""
    X = random_trajectory(rng, 40)[:, :3]
    R, t, s = random_rotation(rng), rng.normal(size=3), 0.6
    Y = s * X @ R.T + t + 0.05 * rng.normal(size=X.shape)

    def cost(z):
        Rz = Rotation.from_rotvec(z[:3]).as_matrix()
        return np.sum((Y - (np.exp(z[6]) * X @ Rz.T + z[3:6])) ** 2)

    R_h, t_h, s_h = alignment.align_sim3(X, Y)
    z0 = np.concatenate([Rotation.from_matrix(R_h).as_rotvec(), t_h, [np.log(s_h)]])
    c0 = cost(z0)
    res = minimize(cost, z0 + 0.05 * rng.normal(size=7), method="BFGS", options={"gtol": 1e-10})
    assert c0 <= res.fun + 1e-9
    # se3 is optimal with the scale fixed at 1
    R_e, t_e, _ = alignment.align_se3(X, Y)
    ze = np.concatenate([Rotation.from_matrix(R_e).as_rotvec(), t_e, [0.0]])
    for _ in range(20):
        d = np.concatenate([1e-3 * rng.normal(size=6), [0.0]])
        assert cost(ze) <= cost(ze + d) + 1e-12


def test_align_4dof_closed_form_matches_1d_search(rng):
    X = random_trajectory(rng, 40)[:, :3]
    Y = X @ (rot_z(0.8) @ Rotation.from_rotvec([0.05, -0.03, 0]).as_matrix()).T + [1, 2, 3]
    Y += 0.05 * rng.normal(size=Y.shape)

    def cost(psi):
        Z = X @ rot_z(psi).T
        return np.sum((Y - Z - (Y - Z).mean(axis=0)) ** 2)

    R_h, t_h, _ = alignment.align_4dof(X, Y)
    psi_h = np.arctan2(R_h[1, 0], R_h[0, 0])
    best = minimize_scalar(cost, bracket=(psi_h - 0.1, psi_h + 0.1), tol=1e-12)
    assert psi_h == pytest.approx(best.x, abs=1e-6)
    np.testing.assert_allclose(t_h, (Y - X @ R_h.T).mean(axis=0), atol=1e-12)


def test_umeyama_reflection_case_returns_a_rotation(rng):
    X = random_trajectory(rng)[:, :3]
    Y = X * np.array([1.0, 1.0, -1.0])  # mirror image: best orthogonal map is a reflection
    for align in (alignment.align_se3, alignment.align_sim3):
        R, t, s = align(X, Y)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        assert s > 0


def test_planar_points_align(rng):
    """Coplanar points (rank-2 cross-covariance) still determine the rotation."""
    P = square_path()[:, :3]
    R, t = random_rotation(rng), rng.normal(size=3)
    R_h, t_h, _ = alignment.align_se3(P, P @ R.T + t)
    np.testing.assert_allclose(R_h, R, atol=1e-9)
    np.testing.assert_allclose(t_h, t, atol=1e-9)


def test_4dof_does_not_absorb_roll_pitch(rng):
    ref = random_trajectory(rng)
    tilt = Rotation.from_rotvec([2.0 * DEG, 0.0, 0.0]).as_matrix()  # 2° roll error
    A = rot_z(0.6) @ tilt
    est = transform_poses(ref, A, np.array([0.5, -1.0, 0.3]))
    R_h, _, s_h = alignment.align_4dof(est[:, :3], ref[:, :3])
    # a pure rotation about z
    np.testing.assert_allclose(R_h[2], [0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(R_h[:2, 2], [0.0, 0.0], atol=1e-15)
    assert s_h == 1.0
    res = ev.ate(est, ref, align="4dof")
    # R_h R_z(0.6) R_x(2°) has angle ≥ 2° for any yaw: the roll error stays visible
    assert res.rot.min >= 2.0 - 1e-9
    assert res.rmse > 1e-2
    np.testing.assert_allclose(res.R, R_h)
    # a rigid alignment, by contrast, removes it completely
    res_se3 = ev.ate(est, ref, align="se3")
    assert res_se3.rmse < 1e-9 and res_se3.rot_max < 1e-7


def test_alignment_rejects_degenerate_points():
    line = np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="collinear"):
        alignment.align_se3(line, line + 1.0)
    with pytest.raises(ValueError, match="collinear"):
        alignment.align_sim3(np.ones((5, 3)), np.ones((5, 3)))
    vertical = np.outer(np.linspace(0, 1, 10), [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="horizontal"):
        alignment.align_4dof(vertical, vertical)
    # a straight horizontal line is fine for 4-DoF: the yaw is determined
    flat = np.outer(np.linspace(0, 1, 10), [1.0, 0.0, 0.0])
    R, t, _ = alignment.align_4dof(flat, flat @ rot_z(0.3).T)
    np.testing.assert_allclose(R, rot_z(0.3), atol=1e-12)


# ------------------------------------------------------------ transform helpers
def test_apply_transform_matches_pose_compose(rng):
    poses = random_trajectory(rng, 10)
    R, t, s = random_rotation(rng), rng.normal(size=3), 1.3
    out = alignment.apply_transform(poses, R, t, s)
    expect = transform_poses(poses, R, t, s)  # scipy reference; quaternion sign is free
    np.testing.assert_allclose(out[:, :3], expect[:, :3], atol=1e-12)
    sign = np.sign(np.sum(out[:, 3:] * expect[:, 3:], axis=1))[:, None]
    np.testing.assert_allclose(out[:, 3:] * sign, expect[:, 3:], atol=1e-12)
    # orientation: same rotation as jaxvio.lie.pose.compose with T = [t, q(R)] (s = 1)
    T = pose.make(t, so3.from_matrix(R))
    out1 = alignment.apply_transform(poses, R, t)
    for k in range(poses.shape[0]):
        ref = pose.compose(T, poses[k])
        np.testing.assert_allclose(out1[k, :3], ref[:3], atol=1e-12)
        d = min(np.abs(out1[k, 3:] - ref[3:]).max(), np.abs(out1[k, 3:] + ref[3:]).max())
        assert d < 1e-12
    # positions: s R p + t;  points input works too
    np.testing.assert_allclose(out[:, :3], s * poses[:, :3] @ R.T + t, atol=1e-12)
    np.testing.assert_allclose(alignment.apply_transform(poses[:, :3], R, t, s), out[:, :3], atol=1e-12)
    np.testing.assert_allclose(alignment.apply_transform(poses[0], R, t, s), out[0], atol=1e-12)


def test_path_length():
    sq = square_path(side=2.0, per_side=10)
    closed = np.vstack([sq[:, :3], sq[:1, :3]])
    assert ev.path_length(closed) == pytest.approx(8.0, abs=1e-12)
    assert ev.path_length(sq) == pytest.approx(8.0 - 0.2, abs=1e-12)  # poses (N, 7)
    assert ev.path_length(np.zeros((1, 3))) == 0.0


# -------------------------------------------------------------------------- ATE
def test_ate_square_with_constant_offset():
    ref = square_path()
    est = ref.copy()
    est[:, :3] += [0.1, 0.0, 0.0]
    res = ev.ate(est, ref, align="none")
    for v in (res.rmse, res.mean, res.median, res.max, res.trans.min):
        assert v == pytest.approx(0.1, abs=1e-12)
    assert res.rot_max == pytest.approx(0.0, abs=1e-9)
    for align in ("se3", "sim3", "4dof"):
        res = ev.ate(est, ref, align=align)
        assert res.rmse < 1e-12 and res.max < 1e-12, align
        assert res.rot_max < 1e-6, align
        np.testing.assert_allclose(res.t, [-0.1, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(res.R, np.eye(3), atol=1e-12)
        assert res.s == pytest.approx(1.0, abs=1e-12)
    assert isinstance(res, ev.AteResult) and "ATE" in res.summary()


def test_ate_known_rotation_error():
    ref = square_path()
    est = ref.copy()
    est[:, 3:] = wxyz(to_scipy(ref[:, 3:]) * Rotation.from_rotvec([3.0 * DEG, 0.0, 0.0]))  # 3° about body x
    res = ev.ate(est, ref, align="none")
    np.testing.assert_allclose(res.rot_errors, 3.0, atol=1e-9)
    assert res.rot_rmse == pytest.approx(3.0, abs=1e-9)
    assert res.rmse == 0.0


@pytest.mark.parametrize("align,scale", [("se3", 1.0), ("sim3", 1.7), ("4dof", 1.0)])
def test_ate_removes_matching_gauge(rng, align, scale):
    ref = random_trajectory(rng)
    if align == "4dof":
        R = rot_z(-2.0)
    else:
        R = random_rotation(rng)
    t = rng.normal(size=3) * 3
    est = transform_poses(ref, R, t, scale)  # est = gauge(ref)
    res = ev.ate(est, ref, align=align)
    assert res.rmse < 1e-9 and res.rot_max < 1e-6
    # the alignment found is the inverse gauge
    np.testing.assert_allclose(res.R, R.T, atol=1e-9)
    assert res.s == pytest.approx(1.0 / scale, abs=1e-9)
    np.testing.assert_allclose(res.t, -(R.T @ t) / scale, atol=1e-9)
    np.testing.assert_allclose(res.aligned[:, :3], ref[:, :3], atol=1e-9)


def test_ate_n_align_uses_prefix(rng):
    ref = random_trajectory(rng)
    est = ref.copy()
    est[30:, :3] += [0.0, 0.0, 1.0]  # drift after frame 30
    res = ev.ate(est, ref, align="se3", n_align=20)
    np.testing.assert_allclose(res.trans_errors[:30], 0.0, atol=1e-9)
    np.testing.assert_allclose(res.trans_errors[30:], 1.0, atol=1e-9)


# -------------------------------------------------------------------------- RPE
def chain_from_relatives(start, rel):
    out = [start]
    for r in rel:
        out.append(pose.compose(out[-1], r))
    return np.array(out)


def relatives(poses):
    return list(pose.compose(pose.inverse(poses[:-1]), poses[1:]))  # T_k⁻¹ T_k+1, batched


def test_rpe_single_one_degree_step():
    ref = square_path()
    rel = relatives(ref)
    k_bad = 13
    bump = pose.make(np.zeros(3), so3.exp(np.array([0.0, 1.0 * DEG, 0.0])))
    rel_est = list(rel)
    rel_est[k_bad] = pose.compose(rel[k_bad], bump)
    est = chain_from_relatives(ref[0], rel_est)
    res = ev.rpe(est, ref, delta=1)
    assert res.rot_max == pytest.approx(1.0, abs=1e-9)
    assert int(np.argmax(res.rot_errors)) == k_bad
    others = np.delete(res.rot_errors, k_bad)
    assert np.all(others < 1e-6)
    assert res.trans.max < 1e-9  # a pure rotation of the step
    assert res.pairs.shape == (len(ref) - 1, 2)
    # ATE sees the error propagate, RPE does not
    assert ev.ate(est, ref, align="none").max > 0.01


def test_rpe_known_translation_error_and_stats():
    ref = square_path(side=2.0, per_side=10)  # steps of 0.2 m
    rel = relatives(ref)
    rel_est = list(rel)
    for k in (3, 17, 30):
        rel_est[k] = rel[k].copy()
        rel_est[k][:3] += [0.0, 0.0, 0.02]  # 2 cm vertical error, body frame
    est = chain_from_relatives(ref[0], rel_est)
    res = ev.rpe(est, ref, delta=1, unit="frames")
    e = np.zeros(len(rel))
    e[[3, 17, 30]] = 0.02
    np.testing.assert_allclose(res.trans_errors, e, atol=1e-12)
    assert res.trans.max == pytest.approx(0.02)
    assert res.trans.rmse == pytest.approx(np.sqrt(np.mean(e**2)))
    assert res.trans.mean == pytest.approx(np.mean(e))
    assert res.trans.median == pytest.approx(0.0, abs=1e-12)
    assert res.drift is None


def test_rpe_pairs_frames_seconds_meters():
    ref = square_path(side=2.0, per_side=10)  # 40 poses, 0.2 m apart
    n = len(ref)
    res = ev.rpe(ref, ref, delta=5)
    assert res.pairs.tolist() == [[i, i + 5] for i in range(0, n - 5, 5)]
    res = ev.rpe(ref, ref, delta=5, all_pairs=True)
    assert res.pairs.tolist() == [[i, i + 5] for i in range(n - 5)]
    t = 0.1 * np.arange(n)
    res = ev.rpe(ref, ref, delta=0.5, unit="seconds", t=t)
    assert res.pairs.tolist() == [[i, i + 5] for i in range(0, n - 5, 5)]
    res = ev.rpe(ref, ref, delta=1.0, unit="meters")
    assert res.pairs.tolist() == [[i, i + 5] for i in range(0, n - 5, 5)]
    assert res.trans.max < 1e-12 and res.drift.max < 1e-10


def test_rpe_meters_drift_percent():
    ref = square_path(side=2.0, per_side=10)
    est = ref.copy()
    # uniform 1 % scale error in the estimate: every 1 m segment is 1 cm too long
    est[:, :3] = ref[:, :3] * 1.01
    # chained 1 m pairs lie on straight sides: the error is exactly 1 % of the distance
    res = ev.rpe(est, ref, delta=1.0, unit="meters")
    assert res.drift is not None
    np.testing.assert_allclose(res.drift.mean, 1.0, atol=1e-9)
    np.testing.assert_allclose(res.drift.min, 1.0, atol=1e-9)
    # overlapping pairs also cut corners: the error is 1 % of the chord, drift is
    # relative to the path length, so it is 1 % on straight pairs and less elsewhere
    res = ev.rpe(est, ref, delta=1.0, unit="meters", all_pairs=True)
    i, j = res.pairs.T
    chord = np.linalg.norm(ref[j, :3] - ref[i, :3], axis=1)
    np.testing.assert_allclose(res.trans_errors, 0.01 * chord, atol=1e-12)
    assert res.drift.max == pytest.approx(1.0, abs=1e-9) and res.drift.min < 0.8
    # sim3 alignment removes a scale error
    res = ev.rpe(est, ref, delta=1.0, unit="meters", align="sim3")
    assert res.trans.max < 1e-12 and res.s == pytest.approx(1 / 1.01)
    assert "drift" in res.summary()


def test_rpe_invariant_to_rigid_world_transform(rng):
    ref = random_trajectory(rng)
    est = ref.copy()
    est[:, :3] += 0.01 * rng.normal(size=(len(ref), 3))
    a = ev.rpe(est, ref, delta=3)
    b = ev.rpe(transform_poses(est, random_rotation(rng), rng.normal(size=3)), ref, delta=3)
    np.testing.assert_allclose(a.trans_errors, b.trans_errors, atol=1e-12)
    np.testing.assert_allclose(a.rot_errors, b.rot_errors, atol=1e-6)


# --------------------------------------------------------------------- bad input
def test_bad_inputs_raise_value_error_naming_argument():
    """Each bad input raises ValueError for its own reason.

    Every pattern is anchored at the start of the message and holds the argument's name and
    what is wrong with it, so a call that raises because another check fires first (or with
    the other argument's name) fails.
    """
    ref = square_path()
    est = ref.copy()
    with pytest.raises(ValueError, match=r"^ref_poses has 39 rows but est_poses has 40; associate"):
        ev.ate(est, ref[:-1])
    with pytest.raises(ValueError, match=r"^est_poses must have shape \(N, 7\) .*got \(40, 6\)$"):
        ev.ate(est[:, :6], ref)
    with pytest.raises(ValueError, match=r"^ref_poses has 5 rows but est_poses has 40; associate"):
        ev.rpe(est, ref[:5])
    bad = est.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"^est_poses contains non-finite values \(NaN or inf\), the first at index \(3, 1\)$"):
        ev.ate(bad, ref)
    bad = ref.copy()
    bad[2, 4] = np.inf
    with pytest.raises(ValueError, match=r"^ref_poses contains non-finite values \(NaN or inf\), the first at index \(2, 4\)$"):
        ev.rpe(est, bad)
    with pytest.raises(ValueError, match=r"^est_poses: alignment needs at least 3 poses/points, got 2$"):
        ev.ate(est[:2], ref[:2], align="se3")
    ev.ate(est[:2], ref[:2], align="none")  # no alignment: two poses are fine
    with pytest.raises(ValueError, match=r"^X: alignment needs at least 3 poses/points, got 2$"):
        alignment.align_sim3(est[:2, :3], ref[:2, :3])
    with pytest.raises(ValueError, match=r"^X: alignment needs at least 3 poses/points, got 2$"):
        alignment.align_4dof(est[:2, :3], ref[:2, :3])
    with pytest.raises(ValueError, match=r"^Y has 39 rows but X has 40; associate"):
        alignment.align_se3(est[:, :3], ref[:-1, :3])
    with pytest.raises(ValueError, match=r"^X contains non-finite values \(NaN or inf\), the first at index \(0, 0\)$"):
        alignment.align_se3(np.full((5, 3), np.nan), ref[:5, :3])
    with pytest.raises(ValueError, match=r"^align must be one of \('se3', 'sim3', '4dof', 'none'\), got 'procrustes'$"):
        ev.ate(est, ref, align="procrustes")
    with pytest.raises(ValueError, match=r"^n_align must be an integer in \[3, 40\], got 2$"):
        ev.ate(est, ref, n_align=2)
    with pytest.raises(ValueError, match=r"^unit must be one of \('frames', 'seconds', 'meters'\), got 'parsecs'$"):
        ev.rpe(est, ref, unit="parsecs")
    with pytest.raises(ValueError, match=r"^t: timestamps \(N,\) are required for unit='seconds'$"):
        ev.rpe(est, ref, delta=1.0, unit="seconds")
    with pytest.raises(ValueError, match=r"^t has 5 entries, expected 40 \(one per pose\)$"):
        ev.rpe(est, ref, delta=1.0, unit="seconds", t=np.arange(5.0))
    with pytest.raises(ValueError, match=r"^delta must be a positive number, got 0$"):
        ev.rpe(est, ref, delta=0)
    with pytest.raises(ValueError, match=r"^delta must be a positive integer for unit='frames', got 1\.5$"):
        ev.rpe(est, ref, delta=1.5)
    with pytest.raises(ValueError, match=r"^delta: no pose pairs are 1000 frames apart"):
        ev.rpe(est, ref, delta=1000)
    bad = est.copy()
    bad[0, 3:] = 0.0
    with pytest.raises(ValueError, match=r"^est_poses: quaternion at index 0 has norm 0, too far from 1"):
        ev.ate(bad, ref)
    with pytest.raises(ValueError, match=r"^t_est must be strictly increasing: t_est\[2\] = 1\.0 < t_est\[1\] = 2\.0$"):
        association.associate([0.0, 2.0, 1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match=r"^t_ref has non-finite timestamps \(first at index 1\)$"):
        association.associate([0.0, 1.0], [0.0, np.nan])
    with pytest.raises(ValueError, match=r"^max_dt must be a finite non-negative number, got -1\.0$"):
        association.associate([0.0, 1.0], [0.0, 1.0], max_dt=-1.0)
    with pytest.raises(ValueError, match=r"^p must have shape \(N, 3\) or \(N, 7\), got \(4, 2\)$"):
        ev.path_length(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"^R must be a rotation matrix \(orthonormal, det \+1\)"):
        alignment.apply_transform(est, 2 * np.eye(3), np.zeros(3))
