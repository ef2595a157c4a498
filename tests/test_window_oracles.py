"""Oracles for the window's normal equations and for its marginalization prior that share
none of the window's own code.

Everything the oracles need is written here, from the public per-factor residuals
(:func:`jaxvio.factors.imu.residual`, :func:`jaxvio.factors.vision.residual`, the prior's
``r₀ + J₀ (x ⊟ x_lin)`` with ``⊟`` from ``so3.log``), the retraction of the conventions
(:func:`jaxvio.lie.pose.plus`: ``p + δp``, ``q ⊗ Exp(δθ)``, additive speed-bias and inverse
depth), the kernel's ``ρ`` alone (its ``ρ'`` and ``ρ''`` taken here with ``jax.grad``),
``jax.jacfwd`` / ``jax.grad`` and numpy.  Which factors enter is read from the window's
raw fields (masks, host and frame slots), never from the window's groups, masks or
``linearize``.

Conventions (docs/DESIGN.md, jaxvio.solver.robust, jaxvio.vio.problem): the tangent is
``[δx_0 … δx_{F−1}, δλ_0 … δλ_{M−1}]`` with ``δx_k = [δp, δθ, δv, δb_a, δb_g]``; the cost
``F = ½ Σ ρ(‖f‖²)`` over whitened blocks ``f`` (IMU and prior plain least squares); the
normal equations ``H δ = b`` with ``b = −∇F``; a prior stores ``J₀ᵀJ₀ = H*`` and
``J₀ᵀr₀ = −b*``.

1. A window built from ground truth with outliers: its dense normal equations with Cauchy
   weights, first order and Triggs, against ``jax.grad`` of the robust cost and ``JᵀWJ``; one
   Triggs solve, converged by the independent gradient.
2. An estimator run that has slid both ways: its next MARGIN_OLD and MARGIN_SECOND_NEW priors
   against Schur complements formed here; the prior Jacobian's ``J_r⁻¹`` blocks away from the
   linearization point; what becomes of the landmarks the oldest frame hosted.

The estimator's capacity is tests/test_window.py's, and the window of part 1 has it too, so
the compiled programs (and the session's XLA cache) are shared.
"""

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvio.lie import pose, so3
from jaxvio.solver import robust
from jaxvio import sim
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig, solve_window, window_tolerances
from jaxvio.factors import imu, vision
from jaxvio.vio.problem import WindowProblem, WindowState, with_prior_gram
from jaxvio.solver import Status
from jaxvio.factors.state_layout import FRAME_DIM
from jaxvio.vio.window_builder import window_from_sequence

KERNEL = robust.Cauchy(1.0)
# the capacity of tests/test_window.py: its compiled solve and marginalization come from
# the session's XLA cache when both files run
CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8, fej=True)  # the FEJ path; test_window.py has both


@pytest.fixture(scope="module")
def seq():
    return sim.simulate(duration=1.2, n_random_landmarks=20, seed=3)


# ----------------------------------------------------------------------------- the oracle


def retract(x, d):
    """``x ⊞ d`` for the tangent ``d`` of every frame and inverse depth: ``(poses, sbs, λ)``."""
    F = x.poses.shape[0]
    dfr = d[: FRAME_DIM * F].reshape(F, FRAME_DIM)
    poses = jax.vmap(lambda p, e: pose.plus(p, e[:6]))(jnp.asarray(x.poses), dfr)
    return poses, jnp.asarray(x.speed_bias) + dfr[:, 6:], jnp.asarray(x.inv_depth) + d[FRAME_DIM * F:]


def prior_residual(prior, poses, sbs):
    """``r₀ + J₀ (x ⊟ x_lin)`` with ``x ⊟ x_lin = [p − p_lin, Log(q_lin* ⊗ q), sb − sb_lin]`` per frame."""
    lin = jnp.asarray(prior.poses_lin)
    dth = jax.vmap(lambda q, q0: so3.log(so3.mul(so3.conj(q0), q)))(poses[:, 3:], lin[:, 3:])
    d = jnp.concatenate([poses[:, :3] - lin[:, :3], dth, sbs - jnp.asarray(prior.speed_bias_lin)], axis=1)
    return jnp.asarray(prior.r) + jnp.asarray(prior.J) @ d.reshape(-1)


def imu_factors(data):
    """IMU factors ``k → k+1`` that are set and join two live frames."""
    fm, mask = np.asarray(data.frame_mask), np.asarray(data.imu_mask)
    k = np.arange(mask.size)
    return np.flatnonzero(mask & fm[k] & fm[k + 1])


def visual_entries(data, hosted_in=None):
    """Observation entries that are set, of an active landmark, in a live frame other than
    its (live) host; with ``hosted_in``, only those of landmarks hosted in that slot."""
    lm, t = np.asarray(data.obs_landmark), np.asarray(data.obs_frame)
    h, fm = np.asarray(data.host)[lm], np.asarray(data.frame_mask)
    use = np.asarray(data.obs_mask) & np.asarray(data.lm_mask)[lm] & (t != h) & fm[t] & fm[h]
    if hosted_in is not None:
        use &= h == hosted_in
    return np.flatnonzero(use)


class Selection:
    """The factors an oracle sums: IMU factors ``ks`` and visual entries ``es``, with the index
    arrays the compiled oracle takes, padded to a fixed length (every IMU factor slot, the ``K``
    observation entries; padding repeats the first entry and gets weight 0), so that windows of
    one capacity share one program."""

    def __init__(self, data, ks, es):
        self.ks, self.es = np.asarray(ks, int), np.asarray(es, int)
        K = np.shape(data.obs_mask)[0]
        e = np.concatenate([self.es, np.full(K - self.es.size, self.es[0])])
        lm = np.asarray(data.obs_landmark)[e]
        self.index = tuple(jnp.asarray(a) for a in (e, lm, np.asarray(data.host)[lm], np.asarray(data.obs_frame)[e]))
        w_i = np.zeros(np.shape(data.imu_mask)[0])
        w_i[self.ks] = 1.0
        self.weights = (jnp.asarray(w_i), jnp.asarray(np.arange(K) < self.es.size, np.float64))


def whitened_blocks(x, data, index, d):
    """``(prior r (15F,), IMU f (F−1, 15), visual f (K, 2))`` at ``x ⊞ d``: every IMU factor
    slot ``k → k+1`` and the visual entries of ``index`` (:class:`Selection`)."""
    poses, sbs, lam = retract(x, d)
    r_p = prior_residual(data.prior, poses, sbs)
    r_i = jax.vmap(imu.residual, in_axes=(0, 0, 0, 0, 0, None))(poses[:-1], sbs[:-1], poses[1:], sbs[1:],
                                                                data.imu_pre, jnp.asarray(data.gravity))
    f_imu = jnp.einsum("kij,kj->ki", jnp.asarray(data.imu_sqrt_info), r_i)
    es, lm, h, t = index
    r_v = jax.vmap(vision.residual, in_axes=(0, 0, None, 0, 0, 0))(
        poses[h], poses[t], jnp.asarray(data.T_bc), lam[lm], jnp.asarray(data.uv_host)[lm], jnp.asarray(data.obs_uv)[es])
    return r_p, f_imu, jnp.asarray(data.vis_sqrt_info) * r_v


def _zero_step(x):
    return jnp.zeros(FRAME_DIM * x.poses.shape[0] + x.inv_depth.shape[0])


@jax.jit
def _linearized_blocks(x, data, index):
    fn = lambda d: whitened_blocks(x, data, index, d)  # noqa: E731
    return fn(_zero_step(x)), jax.jacfwd(fn)(_zero_step(x))


def linearized_blocks(x, data, sel):
    """``((r_p, f_imu, f_vis), (J_p, J_imu, J_vis))``: the blocks of :func:`whitened_blocks` of the
    factors in ``sel`` and their ``jax.jacfwd`` w.r.t. the tangent (numpy)."""
    (f_p, f_i, f_v), (J_p, J_i, J_v) = jax.tree_util.tree_map(np.asarray, _linearized_blocks(x, data, sel.index))
    n = sel.es.size
    return (f_p, f_i[sel.ks], f_v[:n]), (J_p, J_i[sel.ks], J_v[:n])


@jax.jit
def linearized_prior(x, prior):
    """``r₀ + J₀ (x ⊟ x_lin)`` at ``x`` and its ``jax.jacfwd`` w.r.t. the frame tangents."""
    fn = lambda d: prior_residual(prior, *retract(x, d)[:2])  # noqa: E731
    F = x.poses.shape[0]
    return fn(_zero_step(x)), jax.jacfwd(fn)(_zero_step(x))[:, : FRAME_DIM * F]


def robust_cost(x, data, index, weights, kernel, d):
    """``F(x ⊞ d) = ½‖r_p‖² + ½ Σ ‖f_imu‖² + ½ Σ ρ(‖f_vis‖²)`` over the factors of a
    :class:`Selection`."""
    r_p, f_i, f_v = whitened_blocks(x, data, index, d)
    w_i, w_v = weights
    return 0.5 * (r_p @ r_p + jnp.sum(w_i * jnp.sum(f_i**2, axis=1))
                  + jnp.sum(w_v * kernel(jnp.sum(f_v**2, axis=1))[0]))


@jax.jit
def _cost_and_gradient(x, data, index, weights, kernel):
    return jax.value_and_grad(lambda d: robust_cost(x, data, index, weights, kernel, d))(_zero_step(x))


def cost_and_gradient(x, data, sel, kernel):
    """The robust cost of the factors in ``sel`` at ``x`` and its ``jax.grad`` w.r.t. the tangent."""
    c, g = _cost_and_gradient(x, data, sel.index, sel.weights, kernel)
    return float(c), np.asarray(g)


def kernel_derivatives(kernel, s):
    """``(ρ, ρ', ρ'')`` at ``s`` from the kernel's ``ρ`` alone (jax.grad, not its own derivatives)."""
    rho = lambda u: kernel(u)[0]  # noqa: E731
    s = jnp.asarray(s)
    return (np.asarray(jax.vmap(rho)(s)), np.asarray(jax.vmap(jax.grad(rho))(s)),
            np.asarray(jax.vmap(jax.grad(jax.grad(rho)))(s)))


def visual_weights(kernel, mode, f):
    """``W`` of each visual block, re-derived from ρ', ρ'' (jaxvio/solver/robust.py's model):
    first order ``ρ' I``; Triggs ``ρ' (I − f̂f̂ᵀ) + max(ρ' + 2ρ''s, 0) f̂f̂ᵀ``."""
    f = np.asarray(f)
    s = np.sum(f * f, axis=1)
    _, d1, d2 = kernel_derivatives(kernel, s)
    eye = np.eye(f.shape[1])[None]
    if mode == robust.FIRST_ORDER:
        return d1[:, None, None] * eye
    fh = f / np.sqrt(s)[:, None]
    P = fh[:, :, None] * fh[:, None, :]
    return d1[:, None, None] * (eye - P) + np.maximum(d1 + 2.0 * d2 * s, 0.0)[:, None, None] * P


def first_estimates(x, prior):
    """The point of first-estimate Jacobians, as defined: ``x`` with each frame the prior
    holds (``prior.in_prior``) at the prior's linearization point."""
    hold = np.asarray(prior.in_prior)[:, None]
    return WindowState(np.where(hold, np.asarray(prior.poses_lin), np.asarray(x.poses)),
                       np.where(hold, np.asarray(prior.speed_bias_lin), np.asarray(x.speed_bias)), np.asarray(x.inv_depth))


def oracle_normal_equations(x, data, sel, kernel, mode, x_jac=None):
    """``(H, b, ‖f̃‖)``: ``H = Σ JᵀWJ`` from ``jax.jacfwd`` of the whitened blocks (``W = I`` for
    the prior and IMU), ``b = −Σ Jᵀ ρ' f`` over the prior and the factors in ``sel``; ``‖f̃‖²``
    = ``Σ ‖f‖² + Σ ρ' s`` (the first-order weighted residuals).  With ``x_jac`` the Jacobians
    are taken there (first-estimate Jacobians), the residuals and weights at ``x``."""
    (f_p, f_i, f_v), (J_p, J_i, J_v) = linearized_blocks(x, data, sel)
    if x_jac is not None:
        _, (J_p, J_i, J_v) = linearized_blocks(x_jac, data, sel)
    W = visual_weights(kernel, mode, f_v)
    s = np.sum(f_v**2, axis=1)
    _, d1, _ = kernel_derivatives(kernel, s)
    H = J_p.T @ J_p + np.einsum("kri,krj->ij", J_i, J_i) + np.einsum("kri,krs,ksj->ij", J_v, W, J_v)
    b = -(J_p.T @ f_p + np.einsum("kri,kr->i", J_i, f_i) + np.einsum("kri,kr->i", J_v, d1[:, None] * f_v))
    return H, b, np.sqrt(np.sum(f_p**2) + np.sum(f_i**2) + np.sum(d1 * s))


# ----------------------------------------------------------------------------- the window's own


@partial(jax.jit, static_argnames=("problem",))
def window_system(problem, x, data):
    """The package's normal equations at ``x``: ``(dense H, b, H_pp, cost)`` of ``problem.linearize``."""
    sys_, cost = problem.linearize(x, data)
    return sys_.dense(), sys_.b, sys_.H_pp, cost


EPS = np.finfo(np.float64).eps


def assert_gram_close(H, H_ref, rtol, what, A_diag=None, floor=0.0):
    """``|H − H_ref|_ij ≤ rtol·√(H_ref,ii H_ref,jj) [+ 64ε·√(A_ii A_jj) + floor·max|H_ref|]``:
    relative to the result's own diagonal (a Gram matrix has ``|H_ij| ≤ √(H_ii H_jj)``).  For a
    prior, the rounding floors of the terms ``A`` it was formed from (a Schur complement cancels
    them: an IMU bias block of 3e11 leaves entries of ~200, known to ~1e-4 at best) and of the
    eigendecomposition behind its square-root form (``floor``: entries without information
    come back at ~1e-16 of the largest)."""
    d = np.sqrt(np.diag(H_ref))
    tol = rtol * np.outer(d, d) + floor * np.abs(H_ref).max()
    if A_diag is not None:
        tol = tol + 64 * EPS * np.sqrt(np.outer(A_diag, A_diag))
    err = np.abs(H - H_ref) - tol
    i, j = np.unravel_index(np.argmax(err), err.shape)
    assert err[i, j] <= 0, (what, (i, j), H[i, j], H_ref[i, j], tol[i, j])


def assert_gradient_close(b, b_ref, H_diag, f_norm, rtol, what, A_diag=None, floor=0.0):
    """``|b − b_ref|_i ≤ rtol·√H_ii·‖f‖ [+ 64ε·√A_ii·‖f‖ + floor·max|b_ref|]``
    (``|b_i| ≤ √H_ii ‖f‖`` for ``b = −Jᵀf``; the floors as in :func:`assert_gram_close`: from a prior's square-root
    form an entry without information comes back at ~6e-14 of the largest)."""
    tol = rtol * np.sqrt(H_diag) * f_norm + floor * np.abs(b_ref).max()
    if A_diag is not None:
        tol = tol + 64 * EPS * np.sqrt(A_diag) * f_norm
    err = np.abs(b - b_ref) - tol
    i = int(np.argmax(err))
    assert err[i] <= 0, (what, i, b[i], b_ref[i], tol[i])


# ----------------------------------------------------------------------------- 1. robust assembly


@pytest.fixture(scope="module")
def robust_window(seq):
    """Seven keyframes 0.1 s apart (window_from_sequence at the estimator's capacity, gauge
    prior, ``prior_gram`` set as the solve has it), positions off by ~1 cm, and six observations
    moved 6-10 px further along their residuals: outliers far out on Cauchy's tail.  Built from
    ground truth, so no solver code shapes it."""
    x, d = window_from_sequence(seq, list(range(0, 19, 3)), position_sigma=0.01, seed=4, prior="gauge",
                                capacity=(CFG.frames, CFG.max_landmarks, CFG.observations))
    es = visual_entries(d)
    rng = np.random.default_rng(7)
    bad = rng.choice(es, 6, replace=False)
    # vis_sqrt_info strongly typed, as the estimator passes it: one compiled program serves both
    d = with_prior_gram(dataclasses.replace(d, vis_sqrt_info=np.float64(d.vis_sqrt_info)))
    sel = Selection(d, imu_factors(d), es)
    f = linearized_blocks(x, d, sel)[0][2][np.searchsorted(es, bad)]
    push = -(rng.uniform(6.0, 10.0, 6) / 460.0 / np.linalg.norm(f, axis=1))[:, None] * f  # along the residual
    d = dataclasses.replace(d, obs_uv=np.asarray(d.obs_uv).copy())
    d.obs_uv[bad] += push
    return x, d, sel, bad


def _live(data, es):
    """Coordinates that hold a variable: every live frame's, and the inverse depths of landmarks
    with at least one used observation."""
    M = np.shape(data.lm_mask)[0]
    lm_used = np.zeros(M, bool)
    lm_used[np.asarray(data.obs_landmark)[es]] = True
    return np.concatenate([np.repeat(np.asarray(data.frame_mask), FRAME_DIM), lm_used])


@pytest.mark.parametrize("mode", [robust.FIRST_ORDER, robust.TRIGGS])
def test_robust_window_normal_equations_equal_autodiff_of_the_cost(robust_window, mode):
    """The window's dense normal equations (``SchurSystem.dense()``, ``.b``) with Cauchy weights,
    first order and Triggs, at a state with outliers.  Oracles: ``b = −jax.grad`` of the robust
    cost written here; ``H = JᵀWJ`` with ``J`` from ``jax.jacfwd`` of the whitened blocks and the
    visual ``W`` re-derived from ``ρ'``, ``ρ''`` (jax.grad of the kernel's ``ρ``).  Entries are
    compared to 1e-9 of ``√(H_ii H_jj)``, the gradient to 1e-9 of ``√H_ii·‖f̃‖``; coordinates
    without a variable (free landmark slots) must hold an identity block and a zero gradient."""
    x, d, sel, bad = robust_window
    es = sel.es
    f_v = linearized_blocks(x, d, sel)[0][2]
    s = np.sum(f_v**2, axis=1)
    # the kernel is far from quadratic: outliers at s > 10 (ρ' < 0.1), and both Triggs regimes
    # (ρ' + 2ρ''s > 0 below s = 1, clipped above) well populated
    assert s[np.isin(es, bad)].min() > 10 and np.sum(s < 0.5) > 20 and np.sum(s > 2.0) > 20, s
    H_ref, b_ref, f_norm = oracle_normal_equations(x, d, sel, KERNEL, mode)
    cost, g = cost_and_gradient(x, d, sel, KERNEL)
    g = -g
    live = _live(d, es)
    H, b, _, c = (np.asarray(a) for a in window_system(WindowProblem(kernel=KERNEL, robust_mode=mode), x, d))
    np.testing.assert_allclose(float(c), cost, rtol=1e-12)
    # the oracle's two gradients agree (jax.grad of F and −Σ Jᵀρ'f)
    H_fo = H_ref if mode == robust.FIRST_ORDER else oracle_normal_equations(x, d, sel, KERNEL, robust.FIRST_ORDER)[0]
    dg = np.diag(H_fo)[live]
    assert_gradient_close(b_ref[live], g[live], dg, f_norm, 1e-11, "oracle b vs jax.grad")
    assert_gram_close(H[np.ix_(live, live)], H_ref[np.ix_(live, live)], 1e-9, "H")
    assert_gradient_close(b[live], g[live], dg, f_norm, 1e-9, "b")
    # coordinates without a variable: identity block, zero gradient, no coupling
    dead = ~live
    np.testing.assert_array_equal(H[np.ix_(dead, dead)], np.eye(dead.sum()))
    assert np.all(H[np.ix_(dead, live)] == 0) and np.all(b[dead] == 0)


def test_triggs_window_solve_converges(robust_window):
    """One window solve with ``robust_mode="triggs"`` (the estimator never runs it), from the
    outlier window with every inverse depth off by ~5 % and every frame but the first moved by
    ~1 cm: it converges, and the gradient of the robust cost written here (jax.grad) at its
    result is small next to the gradient at the start."""
    x, d, sel, _ = robust_window
    live = _live(d, sel.es)
    rng = np.random.default_rng(11)
    poses = np.array(x.poses, copy=True)
    poses[1:, :3] += 0.01 * rng.normal(size=(poses.shape[0] - 1, 3))
    lam = np.asarray(x.inv_depth) * (1 + 0.05 * rng.normal(size=x.inv_depth.shape))
    x0 = WindowState(poses, np.asarray(x.speed_bias), lam)
    res = solve_window(WindowProblem(kernel=KERNEL, robust_mode=robust.TRIGGS), x0, d, max_iterations=100,
                       tol=window_tolerances(0.0, 1e-12, 1e-12))
    (c0, g0), (c1, g1) = (cost_and_gradient(x_, d, sel, KERNEL) for x_ in (x0, res.x))
    g0, g1 = np.abs(g0[live]).max(), np.abs(g1[live]).max()
    assert Status(int(res.status)).name.startswith("CONVERGED"), Status(int(res.status)).name
    np.testing.assert_allclose(c1, float(res.cost), rtol=1e-12)
    assert c1 < 0.1 * c0, (c0, c1)
    assert g1 <= 1e-6 * g0, (g1, g0)


# ----------------------------------------------------------------------------- 2. marginalization


def _copy_prior(p):
    return jax.tree_util.tree_map(lambda a: np.array(a, copy=True), p)


@pytest.fixture(scope="module")
def slid(seq):
    """An estimator run on the simulated sequence until, after at least one slide of each kind
    (MARGIN_OLD "M", MARGIN_SECOND_NEW "D") and one that re-hosted landmarks, the next slide of
    each kind has happened ("D": one whose prior holds information on the dropped frame).  For
    each: the ``(x, data)`` it marginalized (``est.last_slide_input``), the prior it produced
    (``est.prior`` right after), and for "M" the slots it re-hosted and the window after."""
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity, keep_inputs=True)
    gt = np.asarray(seq.body_poses)
    est.initialize(seq.t_cam[0], gt[0], seq.speed_bias(0))
    F, m = est.F, FRAME_DIM
    out, rehosted_once = {}, False
    for j in range(1, len(seq.t_cam)):
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
        kind, before = est.diagnostics.slides[-1], est.diagnostics.slides[:-1]
        if not kind:
            continue
        x, d = est.last_slide_input
        rehosted = np.zeros(0, int)
        if kind == "M":  # active slots hosted in slot 0 that still hold their track after the slide
            rehosted = np.flatnonzero(np.asarray(d.lm_mask) & (np.asarray(d.host) == 0) & (est.landmarks.track >= 0))
        ready = "M" in before and "D" in before and rehosted_once and kind not in out
        if ready and kind == "D":
            ready = np.abs(np.asarray(d.prior.J)[:, m * (F - 2): m * (F - 1)]).max() > 0
        if ready:
            out[kind] = dict(x=x, data=d, prior=_copy_prior(est.prior), rehosted=rehosted,
                             after=est.window_data(), host_after=est.landmarks.host.copy())
        rehosted_once |= rehosted.size > 0
        if len(out) == 2:
            break
    assert set(out) == {"M", "D"}, est.diagnostics.slides
    return out


def _schur(H, b, marg, keep, rcond=None):
    """``H_kk − H_km H_mm⁻¹ H_mk`` and ``b_k − H_km H_mm⁻¹ b_m`` (numpy solve, or pinv with ``rcond``)."""
    Hmm, Hmk, bm = H[np.ix_(marg, marg)], H[np.ix_(marg, keep)], b[marg]
    if rcond is None:
        X = np.linalg.solve(Hmm, np.column_stack([Hmk, bm]))
    else:
        X = np.linalg.pinv(Hmm, rcond=rcond, hermitian=True) @ np.column_stack([Hmk, bm])
    return H[np.ix_(keep, keep)] - Hmk.T @ X[:, :-1], b[keep] - Hmk.T @ X[:, -1]


def _moved_down(a, keep_frames):
    a = np.asarray(a)
    return np.concatenate([a[keep_frames], a[-1:]])


def assert_prior_is(prior, H_ref, b_ref, A_diag, f_norm, x, keep_frames, rtol, x_lin, held):
    """The stored prior has ``J₀ᵀJ₀ = H_ref`` and, evaluated at the kept frames of ``x`` moved
    down to slots ``0 … F−2``, the gradient ``−J₀ᵀr(x) = b_ref`` (:func:`assert_gram_close`,
    ``A_diag`` the kept coordinates' diagonal before elimination), no information on the freed
    last slot, is linearized at the kept frames of ``x_lin``, and holds (``in_prior``) the
    frames it has information on and those of ``held`` (the old prior's, moved down)."""
    J0 = np.asarray(prior.J)
    F = np.shape(x.poses)[0]
    n = FRAME_DIM * (F - 1)
    r = np.asarray(prior_residual(prior, jnp.asarray(_moved_down(x.poses, keep_frames)),
                                  jnp.asarray(_moved_down(x.speed_bias, keep_frames))))
    assert_gram_close((J0.T @ J0)[:n, :n], H_ref, rtol, "J0ᵀJ0", A_diag, 1e-12)
    assert_gradient_close(-(J0.T @ r)[:n], b_ref, np.diag(H_ref), f_norm, rtol, "-J0ᵀr", A_diag, 1e-12)
    assert np.all(J0[:, n:] == 0)
    np.testing.assert_array_equal(np.asarray(prior.poses_lin)[: F - 1], np.asarray(x_lin.poses)[keep_frames])
    np.testing.assert_array_equal(np.asarray(prior.speed_bias_lin)[: F - 1], np.asarray(x_lin.speed_bias)[keep_frames])
    informed = np.abs(J0).reshape(-1, F, FRAME_DIM).max(axis=(0, 2)) > 0
    np.testing.assert_array_equal(np.asarray(prior.in_prior), informed | _moved_down(held, keep_frames) & (np.arange(F) < F - 1))


def test_margin_old_prior_equals_an_independent_schur_complement(slid):
    """MARGIN_OLD after the window has slid both ways and re-hosted landmarks: the prior the
    estimator stores equals the Schur complement, computed here, of the terms it marginalizes:
    the old prior, the IMU factor 0 → 1 and the visual factors of every landmark hosted in slot
    0 (robust-weighted first order, as the window weights them: ``J̃ = √ρ' J``, ``f̃ = √ρ' f``).
    Oracle: ``jax.jacfwd`` of the residuals written here, ``H = J̃ᵀJ̃``, ``b = −J̃ᵀf̃``, slot 0 and
    those inverse depths eliminated together with ``numpy.linalg.solve``; compared to ~1e-6 of
    each entry's scale."""
    c = slid["M"]
    x, d = c["x"], c["data"]
    F, m = np.shape(d.frame_mask)[0], FRAME_DIM
    assert CFG.kernel == KERNEL and CFG.robust_mode == robust.FIRST_ORDER
    assert np.all(np.asarray(d.frame_mask)) and 0 in imu_factors(d)
    es = visual_entries(d, hosted_in=0)
    lms = np.unique(np.asarray(d.obs_landmark)[es])
    assert lms.size >= 5, lms
    # nothing else touches frame 0 (no landmark hosted elsewhere is seen there)
    others = visual_entries(d)
    assert not np.any(np.asarray(d.obs_frame)[np.setdiff1d(others, es)] == 0)
    # (d with prior_gram, which the oracle ignores: the program of the robust window's oracle)
    # first-estimate Jacobians (CFG.fej): every Jacobian at the old prior's point, residuals at x
    assert CFG.fej and np.asarray(d.prior.in_prior)[0]
    x_jac = first_estimates(x, d.prior)
    H, b, f_norm = oracle_normal_equations(x, with_prior_gram(d), Selection(d, [0], es), KERNEL, robust.FIRST_ORDER,
                                           x_jac)
    marg = np.concatenate([np.arange(m), m * F + lms])
    keep = np.arange(m, m * F)
    Hs, bs = _schur(H, b, marg, keep)
    assert_prior_is(c["prior"], Hs, bs, np.diag(H)[keep], f_norm, x, np.arange(1, F), 1e-6, x_jac, d.prior.in_prior)
    assert np.abs(np.asarray(d.prior.J)[:, :m]).max() > 0  # and the old prior did hold frame 0


def test_margin_second_new_prior_equals_an_independent_schur_complement(slid):
    """MARGIN_SECOND_NEW after the window has slid both ways, with a prior that holds
    information on frame F−2: the stored prior equals the prior's own information with frame
    F−2 eliminated.  Oracle: ``jax.jacfwd`` of ``r₀ + J₀ (x ⊟ x_lin)`` written here (the state
    is off the old linearization point: it was solved since), ``H = JᵀJ``, ``b = −Jᵀr``, numpy's
    pinv of the frame's block, the newest frame moved down into slot F−2."""
    c = slid["D"]
    x, d = c["x"], c["data"]
    F, m = np.shape(d.frame_mask)[0], FRAME_DIM
    # first-estimate Jacobians (CFG.fej): the prior stays at its own point, where it is r₀ + J₀ δ
    assert CFG.fej
    x_jac = first_estimates(x, d.prior)
    r, J = (np.asarray(a) for a in linearized_prior(x_jac, d.prior))
    assert np.abs(J[:, m * (F - 2): m * (F - 1)]).max() > 0
    keep = np.r_[0: m * (F - 2), m * (F - 1): m * F]
    H = J.T @ J
    Hs, bs = _schur(H, -J.T @ r, np.arange(m * (F - 2), m * (F - 1)), keep, rcond=1e-12)
    assert_prior_is(c["prior"], Hs, bs, np.diag(H)[keep], np.linalg.norm(r), x_jac, np.r_[0: F - 2, F - 1], 1e-6,
                    x_jac, d.prior.in_prior)


def test_prior_jacobian_rotation_blocks_away_from_the_linearization_point(slid):
    """The prior's analytic Jacobian ``J₀ D`` (``D`` with ``J_r⁻¹`` on the rotation blocks) and the
    normal equations the window builds from it, at a state whose rotations are 0.1 rad off the
    prior's linearization point.  Oracle: ``jax.jacfwd`` of ``r₀ + J₀ (x ⊟ x_lin)`` written here
    through ``q ⊗ Exp(δθ)``; ``H = JᵀJ``, ``b = −Jᵀr`` for a window with no other factor."""
    c = slid["M"]
    x, d = c["x"], c["data"]
    F, M, m = np.shape(d.frame_mask)[0], np.shape(d.lm_mask)[0], FRAME_DIM
    rng = np.random.default_rng(3)
    step = np.zeros(m * F + M)
    axes = rng.normal(size=(F, 3))
    for k in range(F):
        step[m * k + 3: m * k + 6] = 0.1 * axes[k] / np.linalg.norm(axes[k])
        step[m * k: m * k + 3] = 0.01 * rng.normal(size=3)
    xr = WindowState(*retract(x, jnp.asarray(step)))
    r, J_ad = (np.asarray(a) for a in linearized_prior(xr, d.prior))
    prob = WindowProblem()
    J = np.asarray(prob.prior_jacobian(xr, d))
    scale = np.abs(J_ad).max()
    assert np.abs(J_ad - np.asarray(d.prior.J)).max() > 1e-2 * scale  # J_r⁻¹ at 0.1 rad is far from I
    np.testing.assert_allclose(J, J_ad, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(np.asarray(prob.prior_residual(xr, d)), r, rtol=0, atol=1e-10 * np.abs(r).max())
    # the window's normal equations with no other factor, as the solve forms them (J₀ᵀJ₀ once,
    # then Dᵀ(J₀ᵀJ₀)D per linearization)
    only = with_prior_gram(dataclasses.replace(d, imu_mask=np.zeros_like(d.imu_mask),
                                               obs_mask=np.zeros_like(d.obs_mask)))
    H_ref = J_ad.T @ J_ad
    _, b, H_pp, cost = (np.asarray(a) for a in window_system(prob, xr, only))
    np.testing.assert_allclose(float(cost), 0.5 * r @ r, rtol=1e-12)
    assert_gram_close(H_pp, H_ref, 1e-9, "prior H", floor=1e-15)  # frames without prior information: ~0
    assert_gradient_close(b[: m * F], -J_ad.T @ r, np.diag(H_ref), np.linalg.norm(r), 1e-9, "prior b", floor=1e-15)


def test_re_hosted_landmarks_are_marginalized_and_then_used_again(slid):
    """What MARGIN_OLD does with the landmarks of the frame it removes (marginalize_oldest's
    docstring, VINS-Mono): every active landmark hosted in slot 0 goes into the prior with all
    its observations; those still seen later are re-hosted in the first later frame that sees
    them, and their later observations enter the next window again (the same measurements count
    twice: inside the prior and as factors).  Checked on the captured slide from the raw fields."""
    c = slid["M"]
    d, after, re = c["data"], c["after"], c["rehosted"]
    es = visual_entries(d, hosted_in=0)
    lm, fr = np.asarray(d.obs_landmark)[es], np.asarray(d.obs_frame)[es]
    assert re.size > 0 and np.all(np.isin(re, lm))  # they were marginalized, with all their observations
    for s in re:  # the new host: the first later frame that saw it, moved down one slot
        assert c["host_after"][s] == fr[lm == s].min() - 1, (s, fr[lm == s], c["host_after"][s])
    used = visual_entries(after)
    reused = used[np.isin(np.asarray(after.obs_landmark)[used], re)]
    assert reused.size > 0
    print(f"\nMARGIN_OLD: {np.unique(lm).size} landmarks hosted in slot 0 marginalized with {es.size} observations; "
          f"{re.size} re-hosted; {reused.size} of their observations are factors of the next window again")
