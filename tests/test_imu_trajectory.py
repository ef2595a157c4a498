"""Preintegration on a trajectory with analytic derivatives: closed form, Monte Carlo
consistency of the covariance, and the IMU factor at the true states.

The trajectory is the course's: ``p(t) = (15 cos Kt + 5, 20 sin Kt + 5, sin 10Kt + 5)``,
``K = π/10``, roll/pitch/yaw ``= (0.1 cos t, 0.2 sin t, Kt)``, ``R_wb = Rz Ry Rx``.  Body
rate and specific force come from exact derivatives (``jax.jacfwd`` of the closed
forms): ``[ω]× = R_wbᵀ Ṙ_wb``, ``f = R_wbᵀ (p̈ + g_w)``.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvio  # noqa: F401
from jaxvio import imu
from jaxvio.lie import so3
from jaxvio.factors import imu as imu_factor

K = np.pi / 10
G = jnp.asarray(imu.G_W)


def position(t):
    return jnp.array([15 * jnp.cos(K * t) + 5, 20 * jnp.sin(K * t) + 5, jnp.sin(10 * K * t) + 5])


def rotation(t):
    r, p, y = 0.1 * jnp.cos(t), 0.2 * jnp.sin(t), K * t
    cr, sr, cp, sp, cy, sy = jnp.cos(r), jnp.sin(r), jnp.cos(p), jnp.sin(p), jnp.cos(y), jnp.sin(y)
    Rz = jnp.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = jnp.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = jnp.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return Rz @ Ry @ Rx


velocity = jax.jacfwd(position)
accel = jax.jacfwd(velocity)
jerk = jax.jacfwd(accel)


@jax.jit
@jax.vmap
def truth(t):
    """(p, v, q_wb, ω_b, f_b) at time t."""
    R = rotation(t)
    w = so3.vee(R.T @ jax.jacfwd(rotation)(t))
    return position(t), velocity(t), so3.from_matrix(R), w, R.T @ (accel(t) + G)


def segment(t0, hz, T=1.0):
    t = t0 + np.arange(int(round(hz * T)) + 1) / hz
    return (t,) + tuple(np.asarray(x) for x in truth(jnp.asarray(t)))


def true_deltas(p, v, q, T):
    Ri_t = so3.to_matrix(q[0]).T
    alpha = Ri_t @ (p[-1] - p[0] - v[0] * T + 0.5 * G * T * T)
    beta = Ri_t @ (v[-1] - v[0] + G * T)
    return alpha, beta, so3.mul(so3.conj(q[0]), q[-1])


# ------------------------------------------------------------------------------------
# closed form


@pytest.mark.parametrize("t0", [0.0, 3.3])
def test_closed_form_deltas(t0):
    errs = {}
    for hz in (200, 400, 1000):
        t, p, v, q, w, f = segment(t0, hz)
        alpha, beta, dq = imu.integrate(t, f, w, np.zeros(3), np.zeros(3))
        a_t, b_t, q_t = true_deltas(p, v, q, t[-1] - t[0])
        errs[hz] = (alpha - a_t, beta - b_t, so3.minus(dq, q_t))
        if hz == 200:
            # leading (trapezoid-rule) error of the midpoint scheme, f(t) = R_iᵀ p̈(t):
            #   β: δt²/12 (f'(T) − f'(0)),   α: δt²/12 (2(f(T) − f(0)) − f'(0) T)
            Ri_t = so3.to_matrix(q[0]).T
            dt, T = 1.0 / hz, t[-1] - t[0]
            fi, fj = Ri_t @ accel(t[0]), Ri_t @ accel(t[-1])
            fpi, fpj = Ri_t @ jerk(t[0]), Ri_t @ jerk(t[-1])
            lead_b = dt**2 / 12 * (fpj - fpi)
            lead_a = dt**2 / 12 * (2 * (fj - fi) - fpi * T)
            # measured after removing the leading term: ≤ 1.7e-6 (α 1.3e-7 / 8.0e-7)
            assert np.max(np.abs(alpha - a_t - lead_a)) < 1e-5
            assert np.max(np.abs(beta - b_t - lead_b)) < 1e-5
    # rotation within 1e-5 rad already at 200 Hz (measured 3.2e-7 / 3.0e-7)
    assert np.max(np.abs(errs[200][2])) < 1e-6
    # at 200 Hz α, β are off by the O(δt²) trapezoid error, measured
    # (t0=0) α 6.4e-5, β 1.3e-4;  (t0=3.3) α 1.0e-4, β 7.5e-5 — the jerk of z is π³
    for k in (0, 1):
        assert np.max(np.abs(errs[200][k])) < 2e-4
        ratio = np.max(np.abs(errs[200][k])) / np.max(np.abs(errs[400][k]))
        assert 3.9 < ratio < 4.1, ratio
        # at 1 kHz within 1e-5 (measured ≤ 5.2e-6)
        assert np.max(np.abs(errs[1000][k])) < 1e-5


# ------------------------------------------------------------------------------------
# Monte Carlo

SCALE = 10.0  # EuRoC densities × 10
DENS = np.array([2.0e-3, 1.6968e-4, 3.0e-3, 1.9393e-5]) * SCALE
N_MC = 4000
BA0 = np.array([0.1, -0.05, 0.2])
BG0 = np.array([0.01, -0.02, 0.005])


def _kl_stat(P, S):
    """tr(P⁻¹S) − d + ln(det P / det S): 0 iff S = P."""
    d = P.shape[0]
    return float(np.trace(np.linalg.solve(P, S)) - d + np.linalg.slogdet(P)[1] - np.linalg.slogdet(S)[1])


def run_monte_carlo(seed=0):
    """Errors [δα, δθ, δβ] of N_MC noisy realisations of one segment (1 s, 200 Hz)."""
    hz = 200
    dt = 1.0 / hz
    t, p, v, q, w, f = segment(0.0, hz)
    n = t.shape[0]
    acc_c, gyr_c = f + BA0, w + BG0
    a_c, b_c, q_c = imu.integrate(t, acc_c, gyr_c, BA0, BG0)
    sa, sg, sba, sbg = DENS
    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    na = jax.random.normal(k[0], (N_MC, n, 3)) * (sa / np.sqrt(dt))  # white, σ/√δt per sample
    ng = jax.random.normal(k[1], (N_MC, n, 3)) * (sg / np.sqrt(dt))
    z = jnp.zeros((N_MC, 1, 3))  # bias random walk starting at BA0, BG0
    wa = jnp.concatenate([z, jnp.cumsum(jax.random.normal(k[2], (N_MC, n - 1, 3)) * sba * np.sqrt(dt), 1)], 1)
    wg = jnp.concatenate([z, jnp.cumsum(jax.random.normal(k[3], (N_MC, n - 1, 3)) * sbg * np.sqrt(dt), 1)], 1)
    tj = jnp.asarray(t)

    @jax.jit
    @jax.vmap
    def errors(na, ng, wa, wg):
        alpha, beta, dq = imu.integrate(tj, acc_c + wa + na, gyr_c + wg + ng, BA0, BG0)
        return jnp.concatenate([alpha - a_c, so3.minus(dq, q_c), beta - b_c])

    E = np.asarray(errors(na, ng, wa, wg))
    return t, acc_c, gyr_c, E.T @ E / N_MC, E


@pytest.fixture(scope="module")
def monte_carlo():
    return run_monte_carlo()


def _predicted(mc, noise, **kw):
    t, acc_c, gyr_c, _, _ = mc
    return np.asarray(imu.preintegrate(t, acc_c, gyr_c, BA0, BG0, noise, **kw).covariance[:9, :9])


def test_monte_carlo_default_mode_is_consistent(monte_carlo):
    S, E = monte_carlo[3], monte_carlo[4]
    stat = _kl_stat(_predicted(monte_carlo, imu.ImuNoise(*DENS)), S)
    # measured 0.0093; sampling floor ≈ 45 / N_MC = 0.011
    assert stat <= 0.1, stat
    # the first-order (seed) blocks give the same covariance to this precision
    stat_fo = _kl_stat(_predicted(monte_carlo, imu.ImuNoise(*DENS), jacobian="first_order"), S)
    assert stat_fo <= 0.1, stat_fo
    # errors are zero-mean (nonlinear bias negligible): |mean| < 4 standard errors
    assert np.all(np.abs(E.mean(0)) < 4 * E.std(0) / np.sqrt(N_MC))


def test_monte_carlo_vins_mode_underestimates_white_noise(monte_carlo):
    """VINS-Mono's independent per-step noise counts each sample's noise as two
    independent half-weight noises; the white-noise covariance comes out ~½."""
    S = monte_carlo[3]
    dt = 0.005
    sa, sg, sba, sbg = DENS
    as_is = imu.ImuNoise.vins(sa / np.sqrt(dt), sg / np.sqrt(dt), sba / np.sqrt(dt), sbg / np.sqrt(dt))
    stat_vins = _kl_stat(_predicted(monte_carlo, as_is), S)
    stat_ind = _kl_stat(_predicted(monte_carlo, imu.ImuNoise(*DENS), propagation="independent"), S)
    inflated = imu.ImuNoise.vins(sa * np.sqrt(2 / dt), sg * np.sqrt(2 / dt), sba / np.sqrt(dt), sbg / np.sqrt(dt))
    stat_infl = _kl_stat(_predicted(monte_carlo, inflated), S)
    # measured: 1.830 (VINS as is), 1.830 (densities, independent), 0.0093 (VINS, √2 σ)
    assert stat_vins > 1.0, stat_vins
    assert abs(stat_ind - stat_vins) < 1e-6
    assert stat_infl <= 0.1, stat_infl


# ------------------------------------------------------------------------------------
# the factor at the true states


def _states(t, p, v, q, k, ba, bg):
    pose = jnp.concatenate([jnp.asarray(p[k]), jnp.asarray(q[k])])
    sb = jnp.concatenate([jnp.asarray(v[k]), jnp.asarray(ba), jnp.asarray(bg)])
    return pose, sb


def test_factor_residual_zero_at_truth():
    ba, bg = np.array([0.05, -0.1, 0.08]), np.array([0.004, 0.01, -0.006])
    for hz, tol_pv in ((200, 2e-4), (1000, 1e-5)):
        t, p, v, q, w, f = segment(0.7, hz)
        acc, gyr = f + ba, w + bg  # measurements with a true constant bias
        for lin_ba, lin_bg in ((ba, bg), (ba + 0.01, bg - 5e-4)):  # at / off the true bias
            pre = imu.preintegrate(t, acc, gyr, lin_ba, lin_bg, imu.ImuNoise.euroc())
            pose_i, sb_i = _states(t, p, v, q, 0, ba, bg)
            pose_j, sb_j = _states(t, p, v, q, -1, ba, bg)
            r = np.asarray(imu_factor.residual(pose_i, sb_i, pose_j, sb_j, pre))
            # measured |r_p|, |r_q|, |r_v|: 200 Hz 2.9e-5, 1.5e-7, 7.5e-5 (discretisation);
            # 1 kHz 1.7e-6, 2.0e-8, 3.0e-6.  Off the bias the correction adds O(δb²):
            # ~2.5e-5 in r_v for δb_g = 2e-3 rad/s, so δb_g = 5e-4 here.
            assert np.max(np.abs(r[0:3])) < tol_pv and np.max(np.abs(r[6:9])) < tol_pv, r
            assert np.max(np.abs(r[3:6])) < 2e-6, r
            np.testing.assert_array_equal(r[9:], 0.0)
            # predict() is the exact inverse of the residual
            pj, sbj = imu.predict(pose_i, sb_i, pre)
            np.testing.assert_allclose(imu_factor.residual(pose_i, sb_i, pj, sbj, pre), 0.0, atol=1e-12)
