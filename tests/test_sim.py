"""Tests of the simulator ``jaxvio.sim``."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jaxvio  # noqa: F401  (enables x64)
from jaxvio.lie import pose
from jaxvio import sim

TIMES = [0.0, 0.37, 1.9, 7.25, 13.0, 19.99]

GENERAL_TWIST = sim.constant_twist_trajectory(
    omega_b=(0.1, -0.2, 0.3), v_b=(1.0, 0.5, -0.2), p0=(1.0, 2.0, 3.0), q0=(0.9, 0.1, -0.3, 0.2)
)


def all_trajectories():
    return [sim.trajectory(name) for name in sim.SCENARIOS] + [GENERAL_TWIST]


@pytest.fixture(scope="module")
def standard():
    return sim.simulate()


# ---------------------------------------------------------------------------
# quaternion helpers from scipy (independent of jaxvio.lie.so3); scipy stores [x, y, z, w]
# ---------------------------------------------------------------------------


def to_scipy(q):
    """scipy Rotation of a quaternion ``[w, x, y, z]`` (normalized by scipy)."""
    q = np.asarray(q, dtype=np.float64)
    return Rotation.from_quat(np.concatenate([q[..., 1:], q[..., :1]], axis=-1))


def qmul(a, b):
    """Hamilton product ``a ⊗ b`` of any two quaternions ``[w, x, y, z]``.

    scipy composes rotations (unit quaternions) only; the product is bilinear, so
    ``a ⊗ b = ‖a‖ ‖b‖ (â ⊗ b̂)`` with scipy's composition ``â * b̂`` (Hamilton, not
    sign-normalized).
    """
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0.0 or nb == 0.0:
        return np.zeros(4)
    x, y, z, w = (to_scipy(a) * to_scipy(b)).as_quat()
    return na * nb * np.array([w, x, y, z])


def qmat(q):
    """``R(q)`` of the normalized quaternion."""
    return to_scipy(q).as_matrix()


def rot_angle(Ra, Rb):
    """The angle of ``Raᵀ Rb``."""
    return (Rotation.from_matrix(Ra).inv() * Rotation.from_matrix(Rb)).magnitude()


# ---------------------------------------------------------------------------
# analytic derivatives
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("traj", all_trajectories(), ids=lambda tr: tr.name)
def test_velocity_and_acceleration_are_derivatives(traj):
    dp = jax.jit(jax.jacfwd(traj.position))
    dv = jax.jit(jax.jacfwd(traj.velocity))
    for t in TIMES:
        t = jnp.float64(t)
        np.testing.assert_allclose(dp(t), traj.velocity(t), rtol=0, atol=1e-11)
        np.testing.assert_allclose(dv(t), traj.acceleration(t), rtol=0, atol=1e-11)


@pytest.mark.parametrize("traj", all_trajectories(), ids=lambda tr: tr.name)
def test_angular_velocity_from_quaternion_derivative(traj):
    # q̇ = ½ q ⊗ [0, ω]  =>  [0, ω] = 2 q* ⊗ q̇
    dq = jax.jit(jax.jacfwd(traj.quaternion))
    for t in TIMES:
        t = jnp.float64(t)
        q = np.asarray(traj.quaternion(t))
        assert abs(np.linalg.norm(q) - 1.0) < 1e-14
        w = 2.0 * qmul(q * np.array([1, -1, -1, -1]), np.asarray(dq(t)))
        assert abs(w[0]) < 1e-12
        np.testing.assert_allclose(w[1:], traj.angular_velocity(t), rtol=0, atol=1e-11)


def test_standard_derivatives_against_finite_differences():
    tr = sim.standard_trajectory()
    h = 1e-5
    for t in TIMES[1:]:
        p = lambda s: np.asarray(tr.position(jnp.float64(s)))  # noqa: E731
        v = lambda s: np.asarray(tr.velocity(jnp.float64(s)))  # noqa: E731
        np.testing.assert_allclose((p(t + h) - p(t - h)) / (2 * h), v(t), atol=1e-8)
        np.testing.assert_allclose((v(t + h) - v(t - h)) / (2 * h), tr.acceleration(jnp.float64(t)), atol=1e-7)
        # body rate: R(t)ᵀ R(t + h) ≈ exp(h [ω]×), central version
        Rm, Rp = qmat(np.asarray(tr.quaternion(t - h))), qmat(np.asarray(tr.quaternion(t + h)))
        W = (Rm.T @ Rp - Rp.T @ Rm) / (4 * h)  # ≈ [ω]× at t
        w_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(w_fd, tr.angular_velocity(jnp.float64(t)), atol=1e-7)


def test_standard_spec_values():
    tr = sim.standard_trajectory()
    K = math.pi / 10
    for t in TIMES:
        np.testing.assert_allclose(
            tr.position(jnp.float64(t)),
            [15 * math.cos(K * t) + 5, 20 * math.sin(K * t) + 5, math.sin(10 * K * t) + 5],
            atol=1e-13,
        )
        roll, pitch, yaw = 0.1 * math.cos(t), 0.2 * math.sin(t), K * t
        cr, sr, cp, sp, cy, sy = map(float, np.r_[np.cos([roll]), np.sin([roll]), np.cos([pitch]),
                                                  np.sin([pitch]), np.cos([yaw]), np.sin([yaw])])
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        np.testing.assert_allclose(qmat(np.asarray(tr.quaternion(jnp.float64(t)))), Rz @ Ry @ Rx, atol=1e-14)


def test_imu_measurements_are_the_model(standard):
    s = standard
    g = np.array([0, 0, 9.81])
    np.testing.assert_array_equal(s.gravity, g)
    for k in [0, 1234, 4000]:
        R = qmat(s.q[k])
        np.testing.assert_allclose(s.acc_true[k], R.T @ (s.a[k] + g), atol=1e-12)
    # t = 0: a_w = (−15K², 0, 0), R = Rx(0.1)
    K = math.pi / 10
    np.testing.assert_allclose(
        s.acc_true[0], [-15 * K**2, 9.81 * math.sin(0.1), 9.81 * math.cos(0.1)], atol=1e-12
    )
    np.testing.assert_allclose(s.gyro_true[0], [0.0, 0.2 * math.cos(0.1) + K * math.sin(0.1), K * math.cos(0.1) - 0.2 * math.sin(0.1)], atol=1e-12)
    # what the measured gyro adds to this (white noise and the bias random walk): test_gyro_noise_and_bias_follow_the_model


# ---------------------------------------------------------------------------
# integrating the noise-free IMU reproduces the trajectory
# ---------------------------------------------------------------------------


def _rk4_integrate(s, stride):
    """RK4 over steps of ``stride·dt`` using samples k, k+stride/2, k+stride (stride even)."""
    g = s.gravity
    p, v, q = s.p[0].copy(), s.v[0].copy(), s.q[0].copy()
    half = stride // 2

    def f(state, w, a):
        p, v, q = state
        return v, qmat(q) @ a - g, 0.5 * qmul(q, np.r_[0.0, w])

    def add(state, d, h):
        return tuple(x + h * dx for x, dx in zip(state, d))

    H = stride * s.imu_dt
    for k in range(0, len(s.t_imu) - stride, stride):
        w0, a0 = s.gyro[k], s.acc[k]
        wm, am = s.gyro[k + half], s.acc[k + half]
        w1, a1 = s.gyro[k + stride], s.acc[k + stride]
        y = (p, v, q)
        k1 = f(y, w0, a0)
        k2 = f(add(y, k1, H / 2), wm, am)
        k3 = f(add(y, k2, H / 2), wm, am)
        k4 = f(add(y, k3, H), w1, a1)
        p, v, q = (x + H / 6 * (d1 + 2 * d2 + 2 * d3 + d4) for x, d1, d2, d3, d4 in zip(y, k1, k2, k3, k4))
        q = q / np.linalg.norm(q)
    return p, v, q, k + stride


@pytest.mark.parametrize("scenario", ["standard", "constant_twist", GENERAL_TWIST, "pure_rotation"],
                         ids=["standard", "constant_twist", "general_twist", "pure_rotation"])
def test_noise_free_imu_integrates_to_ground_truth(scenario):
    s = sim.simulate(scenario, duration=1.0, imu_rate=1000.0, imu_noise=False, n_random_landmarks=0)
    p, v, q, k = _rk4_integrate(s, stride=2)
    assert k == len(s.t_imu) - 1
    np.testing.assert_allclose(p, s.p[k], atol=1e-9)
    np.testing.assert_allclose(v, s.v[k], atol=1e-9)
    assert rot_angle(qmat(q), qmat(s.q[k])) < 1e-9


def test_noise_free_imu_at_200hz_integrates_closely(standard):
    s = sim.simulate(imu_noise=False, duration=1.0, n_random_landmarks=0)
    p, v, q, k = _rk4_integrate(s, stride=2)  # 10 ms RK4 steps on the 200 Hz samples
    np.testing.assert_allclose(p, s.p[k], atol=1e-6)
    np.testing.assert_allclose(v, s.v[k], atol=1e-6)
    assert rot_angle(qmat(q), qmat(s.q[k])) < 1e-7


def test_constant_biases_without_noise():
    bg, ba = np.array([0.01, -0.02, 0.03]), np.array([0.1, 0.2, -0.3])
    s = sim.simulate(imu_noise=False, duration=1.0, initial_gyro_bias=bg, initial_acc_bias=ba, n_random_landmarks=0)
    np.testing.assert_array_equal(s.bias_gyro, np.broadcast_to(bg, s.bias_gyro.shape))
    np.testing.assert_allclose(s.gyro - s.gyro_true, np.broadcast_to(bg, s.gyro.shape), atol=1e-15)
    np.testing.assert_allclose(s.acc - s.acc_true, np.broadcast_to(ba, s.acc.shape), atol=1e-14)


def test_static_scenario():
    s = sim.simulate("static", duration=2.0, imu_noise=False, n_random_landmarks=0)
    np.testing.assert_allclose(s.gyro_true, 0.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(s.acc_true, axis=1), 9.81, atol=1e-12)
    np.testing.assert_allclose(s.p, np.broadcast_to(s.p[0], s.p.shape), atol=0)


# ---------------------------------------------------------------------------
# noise
# ---------------------------------------------------------------------------


def test_noise_statistics(standard):
    s = standard
    dt = 1.0 / 200.0
    n_g = s.gyro - s.gyro_true - s.bias_gyro
    n_a = s.acc - s.acc_true - s.bias_acc
    # 12003 samples: the relative standard error of a std estimate is ~0.6 %
    assert abs(n_g.std() / (0.015 / math.sqrt(dt)) - 1) < 0.03
    assert abs(n_a.std() / (0.019 / math.sqrt(dt)) - 1) < 0.03
    np.testing.assert_array_equal(s.bias_gyro[0], 0.0)
    assert abs(np.diff(s.bias_gyro, axis=0).std() / (1e-5 * math.sqrt(dt)) - 1) < 0.03
    assert abs(np.diff(s.bias_acc, axis=0).std() / (1e-4 * math.sqrt(dt)) - 1) < 0.03
    r = s.obs_uv - s.obs_uv_true
    assert abs(r.std() / (1.0 / 460.0) - 1) < 0.03
    assert s.sigma_uv == pytest.approx(1.0 / 460.0)


# Two-sided tail probability of each statistical check below: a correct simulator fails one of
# them with probability ~1e-6 per check (and the draws are seeded, so it either always passes or never).
_P_TAIL = 1e-6


def _check_white_gaussian(x, sigma, what):
    """``x`` (N, 3): each column is i.i.d. N(0, sigma²), judged by the sampling distributions.

    Per axis: the mean lies within z·σ/√N (z the normal quantile of ``_P_TAIL``); ``Σx²/σ²``
    lies between the chi-square(N) quantiles (a known-mean variance test); and the lag-1
    autocorrelation ``Σx_k x_{k+1} / Σx_k²`` lies within z/√N, as it does for white noise.
    """
    from scipy import stats

    n = x.shape[0]
    z = stats.norm.isf(_P_TAIL / 2)
    lo, hi = stats.chi2.ppf([_P_TAIL / 2, 1 - _P_TAIL / 2], n)
    for a in range(3):
        c = x[:, a]
        assert abs(c.mean()) < z * sigma / math.sqrt(n), f"{what}[{a}]: mean {c.mean():.3g} is not 0 within {z:.1f} sigma/sqrt(N)"
        q = float(np.sum(c * c) / sigma**2)
        assert lo < q < hi, (f"{what}[{a}]: sum x^2/sigma^2 = {q:.1f} outside the chi2({n}) interval [{lo:.1f}, {hi:.1f}] "
                             f"(std ratio {math.sqrt(q / n):.4f})")
        r1 = float(np.sum(c[:-1] * c[1:]) / np.sum(c * c))
        assert abs(r1) < z / math.sqrt(n), f"{what}[{a}]: lag-1 autocorrelation {r1:.3g}, not white"


@pytest.mark.parametrize("case", ["standard", "500Hz_biased"])
def test_gyro_noise_and_bias_follow_the_model(case, standard):
    """The measured gyro is ``ω_b + b_g + n_g`` with the noise the module docstring promises.

    ``n_g = gyro − gyro_true − bias_gyro`` must be white, zero-mean Gaussian with standard
    deviation ``σ_g / √dt`` on each axis; the bias must start at ``initial_gyro_bias`` (sample k
    uses b_k) and walk with independent steps of standard deviation ``σ_bg √dt``; the steps must be
    uncorrelated with the white noise (separate draws).  Oracle: the sampling distributions of
    these statistics (scipy.stats normal and chi-square quantiles at a tail probability of 1e-6
    per check), not the simulator's code.  The second case changes the rate, both densities and
    the initial bias, so that a hard-coded 200 Hz, a density swapped for another or a bias left
    out of the measurement fails.
    """
    from scipy import stats

    if case == "standard":
        s, b0 = standard, np.zeros(3)
    else:
        b0 = np.array([0.01, -0.02, 0.03])
        s = sim.simulate(duration=10.0, imu_rate=500.0, gyro_noise_density=0.004, gyro_random_walk=2e-4,
                         initial_gyro_bias=b0, n_random_landmarks=0, seed=1)
    dt = 1.0 / s.imu_rate
    assert s.t_imu[1] - s.t_imu[0] == pytest.approx(dt, rel=1e-12)
    n_g = s.gyro - s.gyro_true - s.bias_gyro
    _check_white_gaussian(n_g, s.gyro_noise_density / math.sqrt(dt), "gyro white noise")
    np.testing.assert_array_equal(s.bias_gyro[0], b0)
    steps = np.diff(s.bias_gyro, axis=0)
    _check_white_gaussian(steps, s.gyro_random_walk * math.sqrt(dt), "gyro bias step")
    # the white noise of sample k+1 and the bias step into it come from different draws
    z = stats.norm.isf(_P_TAIL / 2)
    for a in range(3):
        rho = np.corrcoef(n_g[1:, a], steps[:, a])[0, 1]
        assert abs(rho) < z / math.sqrt(len(steps)), f"axis {a}: white noise and bias step correlated ({rho:.3g})"


def test_seed_reproducible():
    """The same seed gives the same sequence, bit for bit, in this process (both runs here).

    Not a claim across machines: the trajectory and measurements go through transcendental
    functions and XLA-compiled code whose last bits may differ on another CPU."""
    a = sim.simulate(seed=7, duration=2.0)
    b = sim.simulate(seed=7, duration=2.0)
    c = sim.simulate(seed=8, duration=2.0)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.landmarks, c.landmarks)
    assert not np.array_equal(a.gyro, c.gyro)
    # independent streams: switching IMU noise off leaves landmarks and pixel noise alone
    d = sim.simulate(seed=7, duration=2.0, imu_noise=False)
    np.testing.assert_array_equal(a.landmarks, d.landmarks)
    np.testing.assert_array_equal(a.obs_uv, d.obs_uv)
    np.testing.assert_array_equal(a.gyro_true, d.gyro)


def test_pixel_noise_off():
    s = sim.simulate(duration=1.0, pixel_noise_px=0.0)
    np.testing.assert_array_equal(s.obs_uv, s.obs_uv_true)


# ---------------------------------------------------------------------------
# camera and observations
# ---------------------------------------------------------------------------


def test_extrinsic_and_optical_axis(standard):
    s = standard
    R_bc = qmat(s.T_bc[3:])
    np.testing.assert_allclose(R_bc, [[0, 0, -1], [-1, 0, 0], [0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(s.T_bc[:3], [0.05, 0.04, 0.03])
    np.testing.assert_allclose(R_bc @ [0, 0, 1], [-1, 0, 0], atol=1e-15)  # optical axis = −x_body
    # the camera looks at the house: its centre is in front of every frame, within ~30°
    for j in range(0, s.n_frames, 20):
        p_wc, R_wc = s.camera_poses[j, :3], qmat(s.camera_poses[j, 3:])
        d = R_wc.T @ (np.array([5.0, 5.0, 5.0]) - p_wc)
        assert d[2] > 0 and np.hypot(d[0], d[1]) / d[2] < math.tan(math.radians(30))


def test_camera_poses_are_body_times_extrinsic(standard):
    s = standard
    assert s.t_cam.shape == (601,) and s.t_imu.shape == (4001,)
    np.testing.assert_allclose(s.t_cam[-1], 20.0)
    np.testing.assert_allclose(s.t_imu[-1], 20.0)
    tr = sim.standard_trajectory()
    for j in [0, 1, 301, 600]:
        t = s.t_cam[j]
        np.testing.assert_allclose(s.body_poses[j, :3], tr.position(jnp.float64(t)), atol=1e-13)
        R_wc = qmat(s.body_poses[j, 3:]) @ qmat(s.T_bc[3:])
        np.testing.assert_allclose(qmat(s.camera_poses[j, 3:]), R_wc, atol=1e-13)
        np.testing.assert_allclose(
            s.camera_poses[j, :3], s.body_poses[j, :3] + qmat(s.body_poses[j, 3:]) @ s.T_bc[:3], atol=1e-13
        )
        k = s.cam_imu_index[j]
        assert s.t_imu[k] <= t + 1e-12 and (k == len(s.t_imu) - 1 or s.t_imu[k + 1] > t)


def test_observations_reproject(standard):
    s = standard
    rng = np.random.default_rng(0)
    idx = rng.choice(len(s.obs_frame), size=2000, replace=False)

    @jax.jit
    @jax.vmap
    def to_camera(T_wb, P_w):
        T_wc = pose.compose(T_wb, jnp.asarray(s.T_bc))
        return pose.act(pose.inverse(T_wc), P_w)

    x = np.asarray(to_camera(jnp.asarray(s.body_poses[s.obs_frame[idx]]), jnp.asarray(s.landmarks[s.obs_landmark[idx]])))
    assert np.all(x[:, 2] > 0.1)
    np.testing.assert_allclose(s.obs_uv_true[idx], x[:, :2] / x[:, 2:], rtol=0, atol=1e-12)
    px = 460.0 * x[:, :2] / x[:, 2:] + [376.0, 240.0]
    assert np.all((px >= 0) & (px < [752, 480]))
    assert np.all(np.abs(s.obs_uv[idx] - s.obs_uv_true[idx]) < 6.0 / 460.0)


def test_unobserved_landmarks_are_outside_the_view(standard):
    s = standard
    for j in [0, 150, 433]:
        ids, uv = s.frame(j, noisy=False)
        assert len(ids) == s.n_visible[j]
        assert np.all(np.diff(ids) > 0)
        T_cw = np.asarray(pose.inverse(jnp.asarray(s.camera_poses[j])))
        xs = s.landmarks @ qmat(T_cw[3:]).T + T_cw[:3]
        hidden = np.setdiff1d(np.arange(len(s.landmarks)), ids)
        for m in hidden:
            x = xs[m]
            inside = x[2] > 0.1 and 0 <= 460 * x[0] / x[2] + 376 < 752 and 0 <= 460 * x[1] / x[2] + 240 < 480
            assert not inside


def test_visible_counts(standard):
    s = standard
    assert s.landmarks.shape == (336, 3) and s.n_house == 36
    counts = np.bincount(s.obs_frame, minlength=s.n_frames)
    np.testing.assert_array_equal(counts, s.n_visible)
    assert s.n_visible.min() >= 30
    assert s.n_visible.mean() >= 200
    house = np.bincount(s.obs_frame[s.obs_landmark < s.n_house], minlength=s.n_frames)
    assert house.min() >= 20  # the house alone is seen well from everywhere
    # house shape: walls up to 6.5, ridge at 10, footprint [0, 10]²
    H = sim.house_landmarks()
    assert H[:, 2].max() == 10.0 and np.all(H[:, :2] >= 0) and np.all(H[:, :2] <= 10)
    assert len(np.unique(H, axis=0)) == 36


@pytest.mark.parametrize("scenario", ["static", "constant_twist", "pure_rotation"])
def test_visible_counts_other_scenarios(scenario):
    s = sim.simulate(scenario, duration=5.0)
    assert s.n_visible.min() >= 30


def test_imu_segment(standard):
    s = standard
    t0, t1 = s.t_cam[3], s.t_cam[4]
    t, acc, gyr = s.imu_segment(t0, t1)
    assert t[0] == t0 and t[-1] == t1 and np.all(np.diff(t) > 0)
    inner = (s.t_imu > t0) & (s.t_imu < t1)
    np.testing.assert_array_equal(t[1:-1], s.t_imu[inner])
    np.testing.assert_array_equal(acc[1:-1], s.acc[inner])
    w = (t0 - s.t_imu[s.cam_imu_index[3]]) / s.imu_dt
    k = s.cam_imu_index[3]
    np.testing.assert_allclose(gyr[0], (1 - w) * s.gyro[k] + w * s.gyro[k + 1], atol=1e-14)
    # on-grid frame times are kept as samples
    t, _, _ = s.imu_segment(s.t_imu[10], s.t_imu[20])
    np.testing.assert_array_equal(t, s.t_imu[10:21])
    with pytest.raises(ValueError, match=r"^imu_segment needs .* <= t0 < t1 <= .*, got t0=1\.0, t1=0\.5$"):
        s.imu_segment(1.0, 0.5)
    with pytest.raises(ValueError, match=r"^imu_segment needs .*got t0=-1\.0, t1=0\.5$"):
        s.imu_segment(-1.0, 0.5)


def test_snap_camera_to_imu():
    s = sim.simulate(duration=2.0, snap_camera_to_imu=True)
    np.testing.assert_array_equal(s.t_cam, s.t_imu[s.cam_imu_index])
    assert np.all(np.abs(s.t_cam - np.arange(61) / 30.0) <= 0.0025 + 1e-12)


def test_pytree(standard):
    leaves = jax.tree.leaves(standard)
    assert all(isinstance(x, np.ndarray) for x in leaves)
    doubled = jax.tree.map(lambda x: x, standard)
    assert doubled.scenario == "standard" and doubled.n_house == 36
    assert standard.speed_bias(0).shape == (9,)
    assert standard.observations.shape == (len(standard.obs_frame), 4)
    assert standard.poses.shape == (4001, 7)


BAD_ARGUMENTS = [
    (dict(duration=0.0), r"^duration must be finite and > 0, got 0\.0$"),
    (dict(duration=-1.0), r"^duration must be finite and > 0, got -1\.0$"),
    (dict(duration=float("nan")), r"^duration must be finite and > 0, got nan$"),
    (dict(duration=float("inf")), r"^duration must be finite and > 0, got inf$"),
    (dict(duration=0.001), r"^duration 0\.001 s holds no IMU interval at 200\.0 Hz$"),  # shorter than one interval
    (dict(imu_rate=0.0), r"^imu_rate must be finite and > 0, got 0\.0$"),
    (dict(imu_rate=-200.0), r"^imu_rate must be finite and > 0, got -200\.0$"),
    (dict(camera_rate=0.0), r"^camera_rate must be finite and > 0, got 0\.0$"),
    (dict(camera_rate=float("nan")), r"^camera_rate must be finite and > 0, got nan$"),
    (dict(duration="20"), r"^duration must be a real number, got '20'$"),
    (dict(pixel_noise_px=-1.0), r"^pixel_noise_px must be finite and >= 0, got -1\.0$"),
    (dict(n_random_landmarks=-1), r"^n_random_landmarks must be an integer >= 0, got -1$"),
    (dict(n_random_landmarks=2.5), r"^n_random_landmarks must be an integer >= 0, got 2\.5$"),
    (dict(gyro_noise_density=-0.1), r"^gyro_noise_density must be finite and >= 0, got -0\.1$"),
    (dict(scenario="nope"), r"^unknown scenario 'nope'; choose one of \('standard', "),
    (dict(camera_rate=400.0, snap_camera_to_imu=True), r"^snap_camera_to_imu needs camera_rate <= imu_rate"),
    (dict(T_bc=np.zeros(7)), r"^T_bc must be a pose \(7,\) \[p, q\] with a unit quaternion$"),
]


@pytest.mark.parametrize(
    "kwargs, message",
    BAD_ARGUMENTS,
    ids=[",".join(f"{k}={'zeros' if isinstance(x, np.ndarray) else repr(x)}" for k, x in kw.items()) for kw, _ in BAD_ARGUMENTS],
)
def test_bad_arguments(kwargs, message):
    """Each bad setting raises ValueError for its own reason: the message names that argument and
    what is wrong with it (the whole message, anchored), so a case that raises because some other
    check fires first fails."""
    with pytest.raises(ValueError, match=message):
        sim.simulate(**kwargs)


def test_noise_model_and_preintegration_agree_with_ground_truth():
    from jaxvio import imu  # the package's own module: a broken import must fail, not skip
    from jaxvio.factors import imu as imu_factor
    s = sim.simulate(duration=2.0, imu_noise=False, n_random_landmarks=0)
    noise = s.imu_noise_model()
    assert noise.gyro_noise_density == 0.015 and noise.acc_noise_density == 0.019
    assert noise.gyro_random_walk == 1e-5 and noise.acc_random_walk == 1e-4
    # the IMU residual between two frames vanishes (up to midpoint integration error)
    i, j = 3, 12
    t, acc, gyr = s.imu_segment(s.t_cam[i], s.t_cam[j])
    pre = imu.preintegrate(t, acc, gyr, s.cam_bias_acc[i], s.cam_bias_gyro[i], noise, sample_period=s.imu_dt)
    r = np.asarray(imu_factor.residual(s.body_poses[i], s.speed_bias(i), s.body_poses[j], s.speed_bias(j), pre, s.gravity))
    assert np.abs(r).max() < 1e-4
