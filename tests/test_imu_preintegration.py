"""preintegrate: bias Jacobians, bias correction, re-propagation, covariance."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvio  # noqa: F401
from jaxvio import imu
from jaxvio.lie import so3
from jaxvio.factors import imu as imu_factor

T = np.linspace(0.0, 1.0, 201)  # 200 Hz, 1 s
BA = np.array([0.08, -0.05, 0.12])
BG = np.array([0.01, -0.02, 0.015])
NOISE = imu.ImuNoise.euroc()


def _samples(t=T):
    acc = np.stack([0.5 * np.sin(3 * t), 0.3 * np.cos(2 * t), 9.81 + 0.2 * np.sin(5 * t)], axis=1) + BA
    gyr = np.stack([0.5 * np.sin(2 * t), -0.3 * np.cos(t), 0.8 + 0.4 * t], axis=1) + BG
    return acc, gyr


ACC, GYR = _samples()


def _deltas(b, method="exact"):
    """[α, Log(q(b̄)* ⊗ q(b)), β] as a function of b = [b_a, b_g]."""
    pre0 = imu.preintegrate(T, ACC, GYR, BA, BG, NOISE, jacobian=method)
    pre = imu.preintegrate(T, ACC, GYR, b[:3], b[3:], NOISE, jacobian=method)
    return jnp.concatenate([pre.alpha, so3.minus(pre.q, pre0.q), pre.beta])


@pytest.mark.parametrize("method", ["exact", "first_order"])
def test_bias_jacobian_blocks_match_jacfwd(method):
    pre = imu.preintegrate(T, ACC, GYR, BA, BG, NOISE, jacobian=method)
    ref = np.asarray(jax.jacfwd(lambda b: _deltas(b, method))(jnp.concatenate([jnp.asarray(BA), jnp.asarray(BG)])))
    J = np.asarray(pre.jacobian)
    ana = np.concatenate([J[0:3, 9:15], J[3:6, 9:15], J[6:9, 9:15]])
    rel = np.max(np.abs(ana - ref)) / np.max(np.abs(ref))
    if method == "exact":
        assert rel < 1e-9, rel  # measured ~1e-15
    else:
        assert rel < 5e-3, rel  # O(δt) model error of the seed blocks, measured ~1e-3
    # structure: J_q_ba = 0, bias rows stay identity
    np.testing.assert_allclose(J[3:6, 9:12], 0.0, atol=1e-15)
    np.testing.assert_allclose(J[9:15, 9:15], np.eye(6), atol=1e-15)
    np.testing.assert_allclose(J[9:15, 0:9], 0.0, atol=1e-15)


def test_bias_correction_error_is_second_order():
    """correct() vs re-integration at the new bias: halving δb divides the error by ~4."""
    pre = imu.preintegrate(T, ACC, GYR, BA, BG, NOISE)
    direction = np.array([0.3, -0.2, 0.25, 0.02, 0.03, -0.025])
    errs = []
    for s in [1.0, 0.5, 0.25]:
        ba, bg = BA + s * direction[:3], BG + s * direction[3:]
        a_c, b_c, q_c = imu.correct(pre, ba, bg)
        a_t, b_t, q_t = imu.integrate(T, ACC, GYR, ba, bg)
        errs.append(
            max(
                np.max(np.abs(a_c - a_t)),
                np.max(np.abs(b_c - b_t)),
                np.max(np.abs(so3.minus(q_c, q_t))),
            )
        )
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 3.5) & (ratios < 4.5)), (errs, ratios)  # measured ≈ 3.9, 4.0
    # and zero correction at the linearisation point
    a_c, b_c, q_c = imu.correct(pre, BA, BG)
    np.testing.assert_array_equal(a_c, pre.alpha)
    np.testing.assert_array_equal(b_c, pre.beta)


def test_repropagate_and_update_bias():
    pre = imu.preintegrate(T, ACC, GYR, BA, BG, NOISE)
    ba, bg = BA + 0.2, BG - 0.03
    new = imu.repropagate(pre, ba, bg)
    direct = imu.preintegrate(T, ACC, GYR, ba, bg, NOISE)
    for f in ("alpha", "beta", "q", "jacobian", "covariance", "b_a", "b_g"):
        np.testing.assert_allclose(getattr(new, f), getattr(direct, f), rtol=0, atol=1e-15)
    # samples passed explicitly, result without samples
    lean = imu.preintegrate(T, ACC, GYR, BA, BG, NOISE, keep_samples=False)
    assert lean.samples is None
    with pytest.raises(ValueError, match="raw samples"):
        imu.repropagate(lean, ba, bg)
    new2 = imu.repropagate(lean, ba, bg, t=T, acc=ACC, gyr=GYR)
    np.testing.assert_allclose(new2.alpha, direct.alpha, atol=1e-15)
    # thresholds, also under jit
    upd = jax.jit(imu.update_bias)
    small = upd(pre, BA + 0.01, BG + 0.001)
    np.testing.assert_array_equal(small.b_a, pre.b_a)
    big = upd(pre, ba, bg)
    # jit(update_bias) compiles the re-propagation into another XLA program (inside a
    # lax.cond) than the eager preintegrate: fusion and FMA contraction may differ there,
    # so agreement is to the round-off of 200 integration steps (|alpha| ~ 5, eps·200·|alpha|
    # ~ 2e-13), not bit for bit.  Not re-propagating is off by 0.15 here, the first-order
    # bias correction instead of re-propagation by 1.1e-3.
    np.testing.assert_allclose(big.alpha, direct.alpha, rtol=0, atol=1e-12 * np.abs(direct.alpha).max())
    np.testing.assert_allclose(big.b_g, bg)


def test_covariance_symmetric_psd_and_modes():
    pre = imu.preintegrate(T, ACC, GYR, BA, BG, NOISE)
    P = np.asarray(pre.covariance)
    np.testing.assert_array_equal(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0
    assert pre.count == 201 and pre.dt == pytest.approx(1.0)
    assert pre.max_gap == pytest.approx(0.005)
    assert pre.propagation == "correlated"
    # bias block is the pure random walk σ_b² Δt
    np.testing.assert_allclose(np.diag(P)[9:12], NOISE.acc_random_walk**2 * 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.diag(P)[12:15], NOISE.gyro_random_walk**2 * 1.0, rtol=1e-12)
    # independent per-step propagation halves the white-noise rotation variance
    ind = imu.preintegrate(T, ACC, GYR, BA, BG, NOISE, propagation="independent")
    ratio = np.diag(ind.covariance)[3:6] / np.diag(P)[3:6]
    assert np.all((ratio > 0.45) & (ratio < 0.55)), ratio
    # VINS mode defaults to independent propagation with constant Q
    v = imu.preintegrate(T, ACC, GYR, BA, BG, imu.ImuNoise.vins(0.08, 0.004, 4e-5, 2e-6))
    assert v.propagation == "independent"


def test_inputs_not_mutated():
    t, acc, gyr, ba, bg = T.copy(), ACC.copy(), GYR.copy(), BA.copy(), BG.copy()
    pre = imu.preintegrate(t, acc, gyr, ba, bg, NOISE)
    imu.repropagate(pre, ba + 1.0, bg + 0.1)
    for a, b in ((t, T), (acc, ACC), (gyr, GYR), (ba, BA), (bg, BG)):
        np.testing.assert_array_equal(a, b)


def test_segments_stack_for_vmap():
    """Equal-length segments without samples stack into one pytree and vmap."""
    pres = [imu.preintegrate(T + k, ACC, GYR, BA, BG, NOISE, keep_samples=False) for k in range(3)]
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *pres)
    pose = jnp.concatenate([jnp.zeros(3), so3.identity()])
    sb = jnp.concatenate([jnp.zeros(3), jnp.asarray(BA), jnp.asarray(BG)])
    r = jax.vmap(lambda p: imu_factor.residual(pose, sb, pose, sb, p))(stacked)
    assert r.shape == (3, 15)
    np.testing.assert_allclose(r[1], imu_factor.residual(pose, sb, pose, sb, pres[1]), atol=1e-15)


FIELDS = ("alpha", "beta", "q", "dt", "jacobian", "covariance", "max_gap")


@pytest.mark.parametrize("method, propagation, period", [("exact", "correlated", None),
                                                         ("first_order", "independent", None),
                                                         ("exact", "correlated", 0.005)])
def test_a_segment_longer_than_a_piece_equals_the_one_piece_recursion(monkeypatch, method, propagation, period):
    """Beyond ``MAX_PIECE`` samples a segment is integrated piece by piece; the pieces
    carry the recursion's state (the correlated model's pending sample noise included)
    and use the whole segment's sample periods, so they give the one-piece result.
    Jittered sample times make every sample period differ."""
    t = T + np.r_[0.0, np.random.default_rng(0).uniform(-1e-4, 1e-4, T.size - 2), 0.0]
    kw = dict(jacobian=method, propagation=propagation, sample_period=period)
    one = imu.preintegrate(t, ACC, GYR, BA, BG, NOISE, **kw)  # 201 samples: one piece
    monkeypatch.setattr(imu.preintegration, "MAX_PIECE", 64)  # pieces of 64 samples: 3 full, the last padded
    pieces = imu.preintegrate(t, ACC, GYR, BA, BG, NOISE, **kw)
    for f in FIELDS:
        np.testing.assert_allclose(np.asarray(getattr(pieces, f)), np.asarray(getattr(one, f)), rtol=1e-12,
                                   atol=1e-18, err_msg=f)
    # also under jit (repropagate traces the same path), from JAX arrays
    again = jax.jit(lambda b_a: imu.repropagate(pieces, b_a, BG).covariance)(jnp.asarray(BA))
    np.testing.assert_allclose(np.asarray(again), np.asarray(one.covariance), rtol=1e-12, atol=1e-18)


def test_longer_segments_compile_nothing_new(monkeypatch):
    monkeypatch.setattr(imu.preintegration, "MAX_PIECE", 64)
    t = np.linspace(0.0, 3.0, 601)
    acc, gyr = _samples(t)
    imu.preintegrate(t[:150], acc[:150], gyr[:150], BA, BG, NOISE)
    before = imu.compilation_counts()
    for n in (100, 333, 601):  # 2, 6 and 10 pieces
        imu.preintegrate(t[:n], acc[:n], gyr[:n], BA, BG, NOISE)
    assert imu.compilation_counts() == before
