"""Block-structured propagation against the dense F Σ Fᵀ + G Q Gᵀ; preintegrate_batch."""

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxvio  # noqa: F401  (enables x64)
from jaxvio import imu

NOISES = {
    "continuous": imu.ImuNoise(2e-2, 2e-3, 3e-2, 2e-3),  # EuRoC ×10: bias blocks well above round-off
    "vins": imu.ImuNoise.vins(0.08, 0.004, 4e-3, 2e-4),
}
_step = jax.jit(imu.midpoint_step, static_argnames=("jacobian",))


def _segment(seed, n=25):
    """Non-uniform sampling, one step with ω ≈ 0 (small-angle branches), one fast turn."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(0.004 + 0.003 * rng.random(n - 1))])
    acc = np.array([0.0, 0.0, 9.81]) + rng.normal(size=(n, 3))
    gyr = rng.normal(size=(n, 3))
    gyr[3:5] = 0.0
    gyr[7] = [6.0, -4.0, 5.0]
    b_a, b_g = 0.1 * rng.normal(size=3), 0.01 * rng.normal(size=3)
    gyr[3:5] += b_g  # exactly zero rotation rate in step 3
    return t, acc, gyr, b_a, b_g


def _dense_reference(t, acc, gyr, b_a, b_g, noise, jacobian, propagation, sample_period):
    """The documented propagation written out densely (module docstring of jaxvio.imu):
    F (15×15), G (15×18) of midpoint_step, i.e. of _jacobians_exact / _jacobians_first_order;
    ``Σ ← A Σ Aᵀ + B Q Bᵀ`` on the 21-dim state (correlated) or ``P ← F P Fᵀ + G Q Gᵀ``."""
    dts = np.diff(t)
    K = len(dts)
    if sample_period is None:
        per = 0.5 * (np.concatenate([dts[:1], dts]) + np.concatenate([dts, dts[-1:]]))
    else:
        per = np.full(K + 1, sample_period)
    vs = np.asarray(noise.sample_variances(per))
    vb = np.asarray(noise.bias_variances(dts))
    x = imu.DeltaState.start(b_a, b_g)
    J = np.eye(15)
    S = np.zeros((21, 21))
    S[15:, 15:] = np.diag(vs[0])
    P = np.zeros((15, 15))
    for k in range(K):
        x, F, G = _step(x, acc[k], gyr[k], acc[k + 1], gyr[k + 1], dts[k], jacobian=jacobian)
        F, G = np.asarray(F), np.asarray(G)
        J = F @ J
        if propagation == "correlated":
            A = np.zeros((21, 21))
            A[:15, :15], A[:15, 15:] = F, G[:, 0:6]
            B = np.zeros((21, 12))
            B[:15, :6], B[:15, 6:], B[15:, :6] = G[:, 6:12], G[:, 12:18], np.eye(6)
            S = A @ S @ A.T + (B * np.concatenate([vs[k + 1], vb[k]])) @ B.T
        else:
            P = F @ P @ F.T + (G * np.concatenate([vs[k], vs[k + 1], vb[k]])) @ G.T
    if propagation == "correlated":
        P = S[:15, :15]
    return x, J, 0.5 * (P + P.T)


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _cov_rel(P, R):
    """max |P − R|ᵢⱼ / √(Rᵢᵢ Rⱼⱼ): every entry, the small bias cross terms included."""
    d = np.sqrt(np.diag(R))
    return float(np.max(np.abs(np.asarray(P) - R) / np.outer(d, d)))


@pytest.mark.parametrize("mode", ["continuous", "vins"])
@pytest.mark.parametrize("propagation", ["correlated", "independent"])
@pytest.mark.parametrize("jacobian", ["exact", "first_order"])
def test_block_propagation_equals_dense_reference(jacobian, propagation, mode):
    noise = NOISES[mode]
    for seed, sample_period in ((0, None), (1, 0.005)):
        t, acc, gyr, b_a, b_g = _segment(seed)
        pre = imu.preintegrate(t, acc, gyr, b_a, b_g, noise, jacobian=jacobian, propagation=propagation,
                               sample_period=sample_period)
        x, J, P = _dense_reference(t, acc, gyr, b_a, b_g, noise, jacobian, propagation, sample_period)
        for got, want in ((pre.alpha, x.alpha), (pre.beta, x.beta), (pre.q, x.q)):
            assert _rel(got, want) < 1e-14
        assert _rel(pre.jacobian, J) < 1e-12  # measured ≤ 7e-15
        assert _rel(pre.covariance, P) < 1e-12  # measured ≤ 2e-15
        assert _cov_rel(pre.covariance, P) < 1e-12  # measured ≤ 9e-15
        # exact zeros of the block structure
        np.testing.assert_array_equal(np.asarray(pre.covariance)[3:6, 9:12], 0.0)
        np.testing.assert_array_equal(np.asarray(pre.covariance)[9:12, 12:15], 0.0)


def _batch_data(seed, S=5, n=23):
    rng = np.random.default_rng(seed)
    t = np.cumsum(0.004 + 0.003 * rng.random((S, n)), axis=1)
    t -= t[:, :1]
    t += 100.0 * np.arange(S)[:, None]  # different absolute times per segment
    acc = np.array([0.0, 0.0, 9.81]) + rng.normal(size=(S, n, 3))
    gyr = rng.normal(size=(S, n, 3))
    b_a, b_g = 0.1 * rng.normal(size=(S, 3)), 0.01 * rng.normal(size=(S, 3))
    return t, acc, gyr, b_a, b_g


_FIELDS = ("alpha", "beta", "q", "dt", "jacobian", "covariance", "b_a", "b_g", "count", "max_gap")


@pytest.mark.parametrize("jacobian, propagation", [("exact", "correlated"), ("first_order", "independent")])
def test_batch_equals_preintegrate_per_segment(jacobian, propagation):
    t, acc, gyr, b_a, b_g = _batch_data(2)
    S, n = t.shape
    counts = np.array([23, 2, 3, 16, 17])  # ragged, including the two-sample minimum and pad buckets
    noise = NOISES["continuous"]
    for cnt in (None, counts):
        batch = imu.preintegrate_batch(t, acc, gyr, b_a, b_g, noise, counts=cnt, jacobian=jacobian,
                                       propagation=propagation)
        assert batch.covariance.shape == (S, 15, 15) and batch.alpha.shape == (S, 3)
        for s in range(S):
            c = n if cnt is None else cnt[s]
            one = imu.preintegrate(t[s, :c], acc[s, :c], gyr[s, :c], b_a[s], b_g[s], noise, jacobian=jacobian,
                                   propagation=propagation)
            for f in _FIELDS:
                got, want = np.asarray(getattr(batch, f))[s], np.asarray(getattr(one, f))
                assert np.max(np.abs(got - want)) <= 1e-12 * max(np.max(np.abs(want)), 1e-300), (f, s)
            seg = jax.tree_util.tree_map(lambda v: v[s], batch)  # one segment back as a Preintegrated
            assert seg.noise.acc_noise_density == pytest.approx(noise.acc_noise_density)
            np.testing.assert_allclose(imu.correct(seg, b_a[s] + 0.01, b_g[s])[0],
                                       imu.correct(one, b_a[s] + 0.01, b_g[s])[0], rtol=1e-12, atol=1e-15)


def test_batch_shared_bias_vins_default_and_samples():
    t, acc, gyr, _, _ = _batch_data(3, S=3, n=12)
    noise = NOISES["vins"]
    batch = imu.preintegrate_batch(t, acc, gyr, np.zeros(3), np.zeros(3), noise, keep_samples=True,
                                   sample_period=0.005)
    assert batch.propagation == "independent" and batch.sample_period == 0.005
    np.testing.assert_array_equal(batch.b_a, np.zeros((3, 3)))
    seg = jax.tree_util.tree_map(lambda v: v[1], batch)
    np.testing.assert_array_equal(seg.samples.t, t[1])
    again = imu.repropagate(seg, np.full(3, 0.05), np.zeros(3))  # works on an extracted segment
    direct = imu.preintegrate(t[1], acc[1], gyr[1], np.full(3, 0.05), np.zeros(3), noise, sample_period=0.005)
    np.testing.assert_allclose(again.covariance, direct.covariance, rtol=1e-12, atol=1e-18)
    assert np.all(np.isfinite(np.asarray(batch.covariance)))


def test_batch_compiles_once_per_shape():
    t, acc, gyr, b_a, b_g = _batch_data(4, S=4, n=9)
    noise = NOISES["continuous"]
    imu.preintegrate_batch(t, acc, gyr, b_a, b_g, noise)
    size = imu.compilation_counts()["preintegrate_batch"]
    for seed in (5, 6):
        imu.preintegrate_batch(*_batch_data(seed, S=4, n=9), noise)
    imu.preintegrate_batch(t, acc, gyr, b_a, b_g, imu.ImuNoise(1e-3, 1e-4, 1e-3, 1e-5))  # other noise values
    assert imu.compilation_counts()["preintegrate_batch"] == size
    imu.preintegrate_batch(t[:, :8], acc[:, :8], gyr[:, :8], b_a, b_g, noise)  # another shape
    assert imu.compilation_counts()["preintegrate_batch"] == size + 1


def test_batch_ignores_samples_past_counts():
    t, acc, gyr, b_a, b_g = _batch_data(7, S=2, n=10)
    counts = np.array([10, 6])
    ref = imu.preintegrate_batch(t, acc, gyr, b_a, b_g, NOISES["continuous"], counts=counts)
    t2, acc2, gyr2 = t.copy(), acc.copy(), gyr.copy()
    t2[1, 6:], acc2[1, 6:], gyr2[1, 7:] = np.nan, np.inf, -1e300  # garbage after the end
    got = imu.preintegrate_batch(t2, acc2, gyr2, b_a, b_g, NOISES["continuous"], counts=counts)
    for f in _FIELDS:
        np.testing.assert_array_equal(getattr(got, f), getattr(ref, f))


def test_batch_gap_check_per_segment():
    t, acc, gyr, b_a, b_g = _batch_data(8, S=3, n=10)
    t[2, 5:] += 0.5  # one long interval in segment 2
    with pytest.warns(imu.ImuGapWarning, match=r"segment is 2 .*t\[2, 4\]"):
        imu.preintegrate_batch(t, acc, gyr, b_a, b_g, NOISES["continuous"])
    with pytest.raises(ValueError, match="max_gap"):
        imu.preintegrate_batch(t, acc, gyr, b_a, b_g, NOISES["continuous"], on_gap="raise")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        imu.preintegrate_batch(t, acc, gyr, b_a, b_g, NOISES["continuous"], max_gap=math.inf)


def _bad(**kw):
    t, acc, gyr, b_a, b_g = _batch_data(9, S=3, n=6)
    args = dict(t=t, acc=acc, gyr=gyr, b_a=b_a, b_g=b_g)
    opts = {k: kw.pop(k) for k in list(kw) if k not in args}
    for k, v in kw.items():
        args[k] = v(args[k]) if callable(v) else v
    return lambda: imu.preintegrate_batch(args["t"], args["acc"], args["gyr"], args["b_a"], args["b_g"],
                                          NOISES["continuous"], **opts)


def _set(index, value):
    def f(a):
        a = np.array(a, dtype=float)
        a[index] = value
        return a
    return f


@pytest.mark.parametrize(
    "case, words",
    [
        (dict(t=lambda t: t[0]), r"^t must have shape \(S, n\)"),
        (dict(t=lambda t: t[:, :1], acc=lambda a: a[:, :1], gyr=lambda g: g[:, :1]), r"^t: at least two"),
        (dict(acc=lambda a: a[:, :, :2]), r"^acc must have shape \(S, n, 3\)"),
        (dict(gyr=lambda g: g[:2]), r"^gyr must have shape"),
        (dict(b_a=np.zeros((2, 3))), r"^b_a must have shape \(3,\) or \(S, 3\)"),
        (dict(b_g=_set((1, 2), np.nan)), r"^b_g must be finite.*\(1, 2\)"),
        (dict(t=_set((1, 3), np.nan)), r"^t has non-finite timestamps \(first at t\[1, 3\]\)"),
        (dict(t=_set((2, 4), 0.0)), r"^t must be strictly increasing.*segment 2"),
        (dict(t=lambda t: np.where(np.arange(6) == 3, t[:, 2:3], t)), r"^t must be .*segment 0 has duplicate"),
        (dict(acc=_set((0, 5, 1), np.inf)), r"^acc has non-finite samples \(first at acc\[0, 5\]\)"),
        (dict(gyr=lambda g: g.astype(complex)), r"^gyr must hold real numbers"),
        (dict(counts=np.array([6, 1, 6])), r"^counts must lie in \[2, n = 6\]; counts\[1\] = 1"),
        (dict(counts=np.array([6, 7, 6])), r"^counts must lie in"),
        (dict(counts=np.array([6.0, 5.0, 6.0])), r"^counts must hold integers"),
        (dict(counts=np.array([6, 6])), r"^counts must have shape \(S,\)"),
        (dict(counts=np.array([6, 4, 6]), keep_samples=True), r"^keep_samples=True needs"),
        (dict(jacobian="fancy"), r"^jacobian must be one of"),
        (dict(sample_period=-1.0), r"^sample_period must be"),
    ],
)
def test_batch_rejects_bad_inputs(case, words):
    with pytest.raises(ValueError, match=words):
        _bad(**case)()


def test_batch_rejects_non_noise_and_leaves_inputs_alone():
    t, acc, gyr, b_a, b_g = _batch_data(10, S=2, n=5)
    with pytest.raises(TypeError, match="noise must be an ImuNoise"):
        imu.preintegrate_batch(t, acc, gyr, b_a, b_g, (1e-3, 1e-4, 1e-3, 1e-5))
    copies = [a.copy() for a in (t, acc, gyr, b_a, b_g)]
    imu.preintegrate_batch(t, acc, gyr, b_a, b_g, NOISES["continuous"], counts=np.array([5, 3]))
    for a, c in zip((t, acc, gyr, b_a, b_g), copies):
        np.testing.assert_array_equal(a, c)


def test_batch_float32_inputs_widened_exactly():
    t, acc, gyr, b_a, b_g = _batch_data(11, S=2, n=7)
    t32, acc32, gyr32 = (x.astype(np.float32) for x in (t - t[:, :1], acc, gyr))
    a = imu.preintegrate_batch(t32, acc32, gyr32, b_a, b_g, NOISES["continuous"])
    b = imu.preintegrate_batch(*(x.astype(np.float64) for x in (t32, acc32, gyr32)), b_a, b_g, NOISES["continuous"])
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert a.covariance.dtype == jnp.float64


def test_batch_in_chunks_and_under_jit(monkeypatch):
    """Segments split over several chunks (the last one filled up), and the whole call under jit."""
    t, acc, gyr, b_a, b_g = _batch_data(12, S=7, n=11)
    counts = np.array([11, 4, 11, 2, 9, 11, 6])
    noise = NOISES["continuous"]
    whole = imu.preintegrate_batch(t, acc, gyr, b_a, b_g, noise, counts=counts)
    monkeypatch.setattr(imu.batch, "SEGMENT_CHUNK", 3)  # chunks of 3, 3 and 1 (+2 repeated) segments
    chunked = imu.preintegrate_batch(t, acc, gyr, b_a, b_g, noise, counts=counts)
    jitted = jax.jit(lambda *a: imu.preintegrate_batch(*a, noise, counts=jnp.asarray(counts)))(t, acc, gyr, b_a, b_g)
    for f in _FIELDS:
        want = np.asarray(getattr(whole, f))
        for got in (chunked, jitted):
            np.testing.assert_allclose(getattr(got, f), want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))
    assert chunked.covariance.shape == (7, 15, 15)
