import jax
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxvio.lie import pose, so3
from jaxvio.factors import vision
from jaxvio.evaluation.jacobians import check_jacobian
from jaxvio.lie.manifold import EUCLIDEAN, POSE
from conftest import random_quat

MANIFOLDS = (POSE, POSE, POSE, EUCLIDEAN, EUCLIDEAN, EUCLIDEAN)
NAMES = ["pose_i", "pose_j", "T_bc", "inv_depth"]


def random_case(rng):
    """Two body poses a few metres apart and a landmark in front of both cameras."""
    T_bc = pose.make(rng.normal(scale=0.05, size=3), so3.exp(rng.normal(scale=1.0, size=3)))
    pose_i = pose.make(rng.normal(size=3), random_quat(rng))
    # target: small relative motion so that the point stays in front
    pose_j = pose.compose(pose_i, pose.make(rng.normal(scale=0.3, size=3), so3.exp(rng.normal(scale=0.1, size=3))))
    uv_i = rng.uniform(-0.4, 0.4, size=2)
    inv_depth = np.array([rng.uniform(0.1, 0.5)])
    uv_j = rng.uniform(-0.4, 0.4, size=2)
    return [np.asarray(pose_i), np.asarray(pose_j), np.asarray(T_bc), inv_depth, uv_i, uv_j]


def res(pi, pj, tbc, lam, uvi, uvj):
    return vision.residual(pi, pj, tbc, lam[0], uvi, uvj)


def jac(pi, pj, tbc, lam, uvi, uvj):
    return vision.jacobians(pi, pj, tbc, lam[0], uvi, uvj)


def test_jacobians_match_autodiff(rng):
    for _ in range(20):
        args = random_case(rng)
        assert vision.residual_and_valid(*args[:3], args[3][0], *args[4:])[1]
        rep = check_jacobian(res, jac, args, manifolds=MANIFOLDS, wrt=[0, 1, 2, 3], names=NAMES)
        rep.assert_ok(rtol=1e-8)


def test_zero_residual_at_truth(rng):
    args = random_case(rng)
    pi, pj, tbc, lam, uvi, _ = args
    f_cj = np.asarray(vision.point_in_target(pi, pj, tbc, lam[0], uvi))
    uv_j = f_cj[:2] / f_cj[2]
    np.testing.assert_allclose(vision.residual(pi, pj, tbc, lam[0], uvi, uv_j), 0.0, atol=1e-14)
    # and by the direct chain T_cj^-1 T_ci: landmark in world through both cameras
    T_wci, T_wcj = pose.compose(pi, tbc), pose.compose(pj, tbc)
    X_w = pose.act(T_wci, np.array([uvi[0], uvi[1], 1.0]) / lam[0])
    X_cj = pose.act(pose.inverse(T_wcj), X_w)
    np.testing.assert_allclose(f_cj, X_cj, atol=1e-12)


def test_point_behind_camera_is_flagged_not_nan(rng):
    pi = pose.identity()
    tbc = pose.identity()
    # target camera turned around: the point is behind it
    pj = pose.make(np.zeros(3), so3.exp(np.array([0.0, np.pi, 0.0])))
    for lam in (0.5, 0.0, -0.3):
        r, valid = vision.residual_and_valid(pi, pj, tbc, lam, np.array([0.1, 0.2]), np.array([0.0, 0.0]))
        assert not bool(valid)
        assert np.all(np.asarray(r) == 0.0)
        J = vision.jacobians(pi, pj, tbc, lam, np.array([0.1, 0.2]), np.array([0.0, 0.0]))
        assert all(np.all(np.isfinite(np.asarray(b))) and np.all(np.asarray(b) == 0) for b in J)
    # even gradients through the invalid branch are finite
    g = jax.grad(lambda l: vision.residual(pi, pj, tbc, l, np.array([0.1, 0.2]), np.zeros(2)).sum())(0.0)
    assert np.isfinite(g)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_property_jacobians_at_random_states(seed):
    args = random_case(np.random.default_rng(seed))
    check_jacobian(res, jac, args, manifolds=MANIFOLDS, wrt=[0, 1, 2, 3], names=NAMES).assert_ok(rtol=1e-7)


def test_against_simulator_observations():
    from jaxvio import sim

    seq = sim.simulate(duration=1.0, imu_noise=False, pixel_noise_px=0.0, n_random_landmarks=50, seed=1)
    f0, f1 = 0, 10
    obs = seq.observations if hasattr(seq, "observations") else None
    frames, lms, uvs = np.asarray(seq.obs_frame), np.asarray(seq.obs_landmark), np.asarray(seq.obs_uv)
    T0, T1 = np.asarray(seq.body_poses[f0]), np.asarray(seq.body_poses[f1])
    T_bc = np.asarray(seq.T_bc)
    in0 = {l: uv for f, l, uv in zip(frames, lms, uvs) if f == f0}
    in1 = {l: uv for f, l, uv in zip(frames, lms, uvs) if f == f1}
    common = sorted(set(in0) & set(in1))
    assert len(common) > 20 and obs is not None
    T_wc0 = pose.compose(T0, T_bc)
    for l in common:
        X_c0 = pose.act(pose.inverse(T_wc0), np.asarray(seq.landmarks[l]))
        r = vision.residual(T0, T1, T_bc, 1.0 / X_c0[2], in0[l], in1[l])
        assert np.max(np.abs(np.asarray(r))) < 1e-9


def test_camera_from_body_batched_equals_the_pose_composition():
    """``triangulation.camera_from_body`` (numpy, one pass over a batch of poses) against
    ``pose.compose`` and ``pose.to_matrix`` (jnp), pose by pose."""
    from jaxvio.vio.triangulation import camera_from_body

    rng = np.random.default_rng(4)
    T_wb = np.stack([np.asarray(pose.make(rng.normal(size=3), random_quat(rng))) for _ in range(6)])
    T_bc = np.asarray(pose.make(rng.normal(scale=0.1, size=3), random_quat(rng)))
    R, p = camera_from_body(T_wb, T_bc)
    assert R.shape == (6, 3, 3) and p.shape == (6, 3)
    for j in range(6):
        M = np.asarray(pose.to_matrix(pose.compose(T_wb[j], T_bc)))
        np.testing.assert_allclose(R[j], M[:3, :3], atol=1e-14)
        np.testing.assert_allclose(p[j], M[:3, 3], atol=1e-14)
        R1, p1 = camera_from_body(T_wb[j], T_bc)  # one pose: the same numbers (to rounding)
        np.testing.assert_allclose(R1, R[j], rtol=0, atol=1e-15)
        np.testing.assert_allclose(p1, p[j], rtol=0, atol=1e-15)


def test_linear_triangulation_recovers_a_point_from_exact_views():
    from jaxvio.vio.triangulation import camera_from_body, triangulate

    rng = np.random.default_rng(5)
    X = np.array([1.0, -0.5, 6.0])
    T_bc = np.asarray(pose.identity())
    cams = [camera_from_body(np.asarray(pose.make(np.array([0.3 * k, 0.1 * k, 0.0]),
                                                  so3.exp(rng.normal(scale=0.05, size=3)))), T_bc) for k in range(4)]
    uvs = []
    for R, p in cams:
        Xc = R.T @ (X - p)
        uvs.append(Xc[:2] / Xc[2])
    np.testing.assert_allclose(triangulate(cams, np.array(uvs)), X, rtol=0, atol=1e-9)
