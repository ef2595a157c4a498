"""The sliding-window problem: assembly, Schur solve, gauge, marginalization, compile count."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvio.solver import robust
from jaxvio import sim
from jaxvio.vio.problem import WindowProblem, with_prior_gram
from jaxvio.factors.state_layout import FRAME_DIM
from jaxvio.solver import Status
from jaxvio.vio.marginalization import marginalize_frame, marginalize_oldest
from jaxvio.vio.estimator import (SlidingWindowEstimator, WindowConfig, compilation_counts, solve_window,
    window_tolerances)

CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)


@pytest.fixture(scope="module")
def seq():
    return sim.simulate(duration=1.2, n_random_landmarks=20, seed=3)


def run(seq, n_frames, cfg=CFG, start=0):
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, cfg, gravity=seq.gravity)
    gt = np.asarray(seq.body_poses)
    est.initialize(seq.t_cam[start], gt[start], seq.speed_bias(start))
    for j in range(start + 1, start + n_frames):
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
    return est


@pytest.fixture(scope="module")
def full_window(seq):
    """A window that has slid a few times (prior from marginalization present)."""
    return run(seq, CFG.frames + 3)


def frames_moved(est, x, scale, seed):
    """``x`` with every frame moved by a random tangent step of ``scale`` (landmarks kept)."""
    dx = np.zeros(FRAME_DIM * est.F + est.M)
    dx[: FRAME_DIM * est.F] = scale * np.random.default_rng(seed).normal(size=FRAME_DIM * est.F)
    return WindowProblem().retract(x, jnp.asarray(dx))


def stacked_residual(prob, x, d):
    def f(dx):
        xx = prob.retract(x, dx)
        rv, _ = prob.visual_residuals(xx, d)
        return jnp.concatenate([prob.prior_residual(xx, d), prob.imu_residuals(xx, d).ravel(), rv.ravel()])

    return f


@pytest.mark.parametrize("offset", [0.0, 0.05], ids=["at_estimate", "frames_moved"])
def test_assembly_equals_autodiff_normal_equations(full_window, offset):
    """H and b of the assembly against jax.jacfwd of the stacked residuals, at the estimate
    and with every frame moved (rotations ~0.05 rad off the prior's linearization point,
    so its J_r⁻¹ blocks are far from identity)."""
    est = full_window
    x, d = est.state(), est.window_data()
    prob = WindowProblem(kernel=robust.L2())
    if offset:
        x = frames_moved(est, x, offset, seed=1)
    n = FRAME_DIM * est.F + est.M
    f = stacked_residual(prob, x, d)
    J = jax.jacfwd(f)(jnp.zeros(n))
    H_ad, b_ad = np.asarray(J.T @ J), -np.asarray(J.T @ f(jnp.zeros(n)))
    sys_, cost = prob.linearize(x, d)
    H, b = np.asarray(sys_.dense()), np.asarray(sys_.b)
    live = np.abs(np.diag(H_ad)) > 0
    assert live.sum() > 100
    scale = np.abs(H_ad).max()
    np.testing.assert_allclose(H[np.ix_(live, live)], H_ad[np.ix_(live, live)], atol=1e-12 * scale)
    np.testing.assert_allclose(b[live], b_ad[live], atol=1e-12 * np.abs(b_ad).max())
    np.testing.assert_allclose(float(cost), 0.5 * float(jnp.sum(f(jnp.zeros(n)) ** 2)), rtol=1e-12)


def test_prior_jacobian_equals_jacfwd_away_from_linearization_point(full_window):
    """J₀·blockdiag(I, J_r⁻¹(φ_k), I) against jax.jacfwd, with rotations 0.3 rad off x_lin."""
    est = full_window
    x, d = est.state(), est.window_data()
    x = frames_moved(est, x, 0.3, seed=0)
    prob = WindowProblem()
    n_p = FRAME_DIM * est.F
    J_ad = jax.jacfwd(lambda e: prob.prior_residual(prob.retract(x, jnp.concatenate([e, jnp.zeros(est.M)])), d))(
        jnp.zeros(n_p))
    J = prob.prior_jacobian(x, d)
    assert np.abs(np.asarray(J) - np.asarray(d.prior.J)).max() > 1e-3 * np.abs(np.asarray(d.prior.J)).max()
    np.testing.assert_allclose(np.asarray(J), np.asarray(J_ad), atol=1e-12 * np.abs(np.asarray(J_ad)).max())
    # the solve's path: J₀ᵀJ₀ formed once (with_prior_gram), then Dᵀ(J₀ᵀJ₀)D per linearization
    s1, c1 = prob.linearize(x, d)
    s2, c2 = prob.linearize(x, with_prior_gram(d))
    np.testing.assert_allclose(np.asarray(s2.H_pp), np.asarray(s1.H_pp), atol=1e-12 * np.abs(np.asarray(s1.H_pp)).max())
    np.testing.assert_allclose(np.asarray(s2.b), np.asarray(s1.b), rtol=0, atol=0)
    assert float(c1) == float(c2)


def test_schur_solve_equals_dense_solve(full_window):
    est = full_window
    sys_, _ = est.problem.linearize(est.state(), est.window_data())
    D = 1e-3 * np.asarray(sys_.diag()) + 1e-6
    dx, ok = sys_.solve(jnp.asarray(D))
    H = np.asarray(sys_.dense())
    ref = np.linalg.solve(H + np.diag(D), np.asarray(sys_.b))
    assert bool(ok)
    np.testing.assert_allclose(np.asarray(dx), ref, rtol=1e-7, atol=1e-10 * np.abs(ref).max())


def _gauge_directions(est):
    """The four directions a VIO window cannot observe, built analytically:
    a global translation (x, y, z) and a rotation about gravity (yaw)."""
    from jaxvio.lie import so3

    n, F = est.n, est.F
    dims = FRAME_DIM * F + est.M
    out = []
    for axis in np.eye(3):
        v = np.zeros(dims)
        for k in range(n):
            v[FRAME_DIM * k: FRAME_DIM * k + 3] = axis
        out.append(v)
    ez = np.array([0.0, 0.0, 1.0])
    v = np.zeros(dims)
    for k in range(n):
        R = np.asarray(so3.to_matrix(est.poses[k, 3:]))
        b = FRAME_DIM * k
        v[b: b + 3] = np.cross(ez, est.poses[k, :3])
        v[b + 3: b + 6] = R.T @ ez
        v[b + 6: b + 9] = np.cross(ez, est.sbs[k, :3])
    out.append(v)  # inverse depths are relative to their host: unchanged
    return np.array(out).T


def test_gauge_null_space_is_four_dimensional(seq):
    # a window of keyframes 0.1 s apart (every third camera frame), slid a few times
    cfg = CFG
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, cfg, gravity=seq.gravity)
    gt = np.asarray(seq.body_poses)
    est.initialize(seq.t_cam[0], gt[0], seq.speed_bias(0))
    fr = list(range(0, 31, 3))
    for a, b in zip(fr[:-1], fr[1:]):
        est.add_frame(seq.t_cam[b], seq.imu_segment(seq.t_cam[a], seq.t_cam[b]), *seq.frame(b))
    d = est.window_data()
    F = est.F
    zero_prior = dataclasses.replace(d.prior, J=jnp.zeros_like(d.prior.J), r=jnp.zeros_like(d.prior.r))
    d = dataclasses.replace(d, prior=zero_prior)
    sys_, _ = WindowProblem(kernel=robust.L2()).linearize(est.state(), d)
    H = np.asarray(sys_.dense())
    live = np.concatenate([np.repeat(np.arange(F) < est.n, FRAME_DIM), np.asarray(d.lm_mask)])
    # (1) the four analytic gauge directions are null directions of H
    N = _gauge_directions(est)
    HN = H @ N
    for i in range(4):
        ratio = np.linalg.norm(HN[:, i]) / (np.linalg.norm(H, 2) * np.linalg.norm(N[:, i]))
        assert ratio < 1e-9, (i, ratio)
    # (2) and there are no others.  In a basis scaled to unit diagonal exactly four
    # eigenvalues are at round-off (measured |ev| <= 4e-16 relative, on AVX2 / FMA and with
    # XLA limited to SSE4.2 and OpenBLAS to its Prescott kernels: the round-off differs
    # per CPU, the threshold is 12x above it); the next two (2.1e-13, 2.6e-13, the same on
    # both) are the weakly observable tilt / accelerometer-bias pair of a 1 s window with
    # little roll and pitch excitation — small, but 40x above the threshold.
    Hl = H[np.ix_(live, live)]
    s = 1.0 / np.sqrt(np.diag(Hl))
    ev = np.linalg.eigvalsh(s[:, None] * Hl * s[None, :])
    assert np.sum(ev < 5e-15 * ev.max()) == 4, ev[:8]
    # with the analytic null space projected out, nothing else is (numerically) null:
    # the smallest remaining eigenvalue is the physical tilt / b_a pair, far above round-off
    Q = np.linalg.qr(N[live] / s[:, None])[0]
    P = np.eye(Q.shape[0]) - Q @ Q.T
    rest = np.linalg.eigvalsh(P @ (s[:, None] * Hl * s[None, :]) @ P)[4:]
    assert rest.min() > 5e-15 * ev.max(), rest[:4]


def test_solution_is_stationary_point_of_plain_cost(full_window):
    """Without first-estimate Jacobians the solve's fixed point is a stationary point of the
    cost: ``jax.grad`` of ``F`` vanishes there."""
    est = full_window
    d = est.window_data()
    x0 = est.state()
    prob = dataclasses.replace(est.problem, fej=False)
    res = solve_window(prob, x0, d, max_iterations=200, tol=window_tolerances(0.0, 1e-15, 1e-15))
    n = FRAME_DIM * est.F + est.M

    def cost_of(dx, x):
        return prob.cost(prob.retract(x, dx), d)

    g0 = jax.grad(cost_of)(jnp.zeros(n), x0)
    g1 = jax.grad(cost_of)(jnp.zeros(n), res.x)
    assert np.all(np.isfinite(np.asarray(g1)))
    assert np.max(np.abs(g1)) <= 1e-6 * np.max(np.abs(g0)), (np.max(np.abs(g1)), np.max(np.abs(g0)))


def test_fej_normal_equations_equal_autodiff_at_the_first_estimates(full_window):
    """With first-estimate Jacobians ``H = J(x_jac)ᵀJ(x_jac)`` and ``b = −J(x_jac)ᵀ f(x)``:
    the Jacobians of every factor at the point where the frames the prior holds sit at its
    linearization point, the residuals at the estimate.  Oracle: ``jax.jacfwd`` of the plain
    stacked residuals at ``x_jac`` (built here from ``Prior.in_prior``), with every frame moved
    ~0.05 rad off it first, so that the two points differ."""
    est = full_window
    d = est.window_data()
    x = frames_moved(est, est.state(), 0.05, seed=4)
    hold = np.asarray(d.prior.in_prior)
    assert hold.sum() > 0
    x_jac = dataclasses.replace(x, poses=jnp.where(hold[:, None], d.prior.poses_lin, x.poses),
                                speed_bias=jnp.where(hold[:, None], d.prior.speed_bias_lin, x.speed_bias))
    fej = WindowProblem(kernel=robust.L2(), fej=True)
    plain = dataclasses.replace(fej, fej=False)
    n = FRAME_DIM * est.F + est.M
    J = jax.jacfwd(stacked_residual(plain, x_jac, d))(jnp.zeros(n))
    f = stacked_residual(plain, x, d)(jnp.zeros(n))
    H_ad, b_ad = np.asarray(J.T @ J), -np.asarray(J.T @ f)
    sys_, cost = fej.linearize(x, d)
    H, b = np.asarray(sys_.dense()), np.asarray(sys_.b)
    live = np.abs(np.diag(H_ad)) > 0
    scale = np.abs(H_ad).max()
    np.testing.assert_allclose(H[np.ix_(live, live)], H_ad[np.ix_(live, live)], atol=1e-12 * scale)
    np.testing.assert_allclose(b[live], b_ad[live], atol=1e-12 * np.abs(b_ad).max())
    np.testing.assert_allclose(float(cost), 0.5 * float(jnp.sum(f**2)), rtol=1e-12)
    # and it is not the plain linearization at x (which differs 10⁷ times the tolerance above;
    # the scale is the stiff gauge prior's)
    H_x = np.asarray(plain.linearize(x, d)[0].dense())
    assert np.abs(H_x - H)[np.ix_(live, live)].max() > 1e-5 * scale


def test_fej_solution_is_stationary_for_its_first_estimate_jacobians(full_window):
    """With first-estimate Jacobians the solve minimizes with a gradient ``J(x_jac)ᵀ ρ' f(x)``
    (the ``b`` checked against autodiff above) that is not the cost's, so it does not end at
    the cost's stationary point.  Near the optimum an FEJ step, which aims at the point where
    that gradient vanishes, raises the cost; LM rejects it and stops (here with the FEJ
    gradient down ~9000×, from 1382 to 0.16).  The cost there is above the
    plain solve's optimum by ~1e-6 of the decrease (1.9e-5 of 29.2): FEJ gives up that much
    of the fit for a linearization with the right null space."""
    est = full_window
    d = est.window_data()
    x0 = est.state()
    fej, plain = dataclasses.replace(est.problem, fej=True), dataclasses.replace(est.problem, fej=False)
    assert np.asarray(d.prior.in_prior).any()
    tol = window_tolerances(0.0, 1e-15, 1e-15)
    res, opt = (solve_window(p, x0, d, max_iterations=200, tol=tol) for p in (fej, plain))
    g0 = np.asarray(fej.linearize(x0, d)[0].b)
    g1 = np.asarray(fej.linearize(res.x, d)[0].b)
    assert np.all(np.isfinite(g1))
    assert np.max(np.abs(g1)) <= 1e-3 * np.max(np.abs(g0)), (np.max(np.abs(g1)), np.max(np.abs(g0)))
    c0, c_fej, c_opt = float(plain.cost(x0, d)), float(res.cost), float(opt.cost)
    print(f"\ncost: start {c0:.6f}, FEJ solve {c_fej:.8f}, optimum {c_opt:.8f}; FEJ gradient "
          f"{np.max(np.abs(g0)):.4g} -> {np.max(np.abs(g1)):.4g}")
    assert c_opt <= c_fej <= c_opt + 1e-5 * (c0 - c_opt), (c0, c_fej, c_opt)


def test_the_estimator_stops_its_solves_at_ftol_and_leaves_little_of_the_decrease(full_window):
    """``WindowConfig.ftol`` ends a window solve when an iteration lowers the cost by less
    than ``ftol·F``.  The estimator's solves stop that way, before ``max_iterations``; and
    from a perturbed start, what such a solve leaves of the decrease to the tight optimum is
    below ``ftol·F`` (LM converges linearly here, each iteration taking most of the rest)."""
    est = full_window
    st, summary = np.asarray(est.diagnostics.status), est.solve_summary()
    # (the first solves, of one or two frames, end on the step test)
    assert summary["converged"] >= 0.8 * st.size and np.mean(st == Status.CONVERGED_RELATIVE_DECREASE) >= 0.5, summary
    assert np.mean(est.diagnostics.iterations) < CFG.max_iterations - 1, est.diagnostics.iterations
    x0, d = est.state(), est.window_data()
    noise = np.random.default_rng(0).normal(size=x0.inv_depth.shape)
    x1 = dataclasses.replace(x0, inv_depth=x0.inv_depth * (1.0 + 0.05 * noise))  # depths off by 5 %
    loose = solve_window(est.problem, x1, d, max_iterations=50, tol=window_tolerances(ftol=CFG.ftol))
    tight = solve_window(est.problem, x1, d, max_iterations=200, tol=window_tolerances(0.0, 1e-15, 1e-15))
    assert int(loose.status) == Status.CONVERGED_RELATIVE_DECREASE and int(loose.iterations) < int(tight.iterations)
    F, F_opt = float(loose.cost), float(tight.cost)
    assert 0.0 <= F - F_opt <= CFG.ftol * F, (F, F_opt, float(loose.initial_cost))


def test_analytic_and_autodiff_modes_reach_same_solution(full_window):
    est = full_window
    d, x0 = est.window_data(), est.state()
    run_ = lambda mode, it, tol: solve_window(WindowProblem(jacobians=mode), x0, d, max_iterations=it, tol=tol)  # noqa: E731
    # the same iterates, step for step (no stopping test can fire: tolerances 0)
    zero = window_tolerances(0.0, 0.0, 0.0)
    a, b = run_("analytic", 12, zero), run_("autodiff", 12, zero)
    for u, v in zip(jax.tree_util.tree_leaves(a.x), jax.tree_util.tree_leaves(b.x)):
        np.testing.assert_allclose(np.asarray(u), np.asarray(v), rtol=1e-8, atol=1e-8)
    # and the same converged solution (measured: agree to 1e-15)
    tol = window_tolerances(0.0, 1e-15, 1e-15)
    a, b = run_("analytic", 200, tol), run_("autodiff", 200, tol)
    assert Status(int(a.status)).name.startswith("CONVERGED") and int(a.status) == int(b.status)
    np.testing.assert_allclose(float(a.cost), float(b.cost), rtol=1e-12)
    for u, v in zip(jax.tree_util.tree_leaves(a.x), jax.tree_util.tree_leaves(b.x)):
        np.testing.assert_allclose(np.asarray(u), np.asarray(v), rtol=0, atol=1e-8)


def _kept(x, c):
    """``x`` without frame slot ``c``, the others moved down (the last slot: identity)."""
    keep = np.arange(x.poses.shape[0]) != c
    return dataclasses.replace(x, poses=jnp.concatenate([x.poses[keep], jnp.asarray([[0.0] * 3 + [1.0] + [0.0] * 3])]),
                               speed_bias=jnp.concatenate([x.speed_bias[keep], jnp.zeros((1, 9))]))


@pytest.mark.parametrize("fej", [False, True], ids=["relinearized", "fej"])
def test_marginalization_prior_is_the_schur_complement(seq, fej):
    """MARGIN_OLD: ``J₀ᵀJ₀`` is the Schur complement of the terms touching frame 0 (as the
    window linearizes them: with ``fej`` at the first estimates), and the new prior at the
    kept frames of ``x`` has the gradient of that complement (with ``fej`` it is stored at
    the first estimates, its ``r₀`` moved there)."""
    est = run(seq, CFG.frames - 1)
    cfg = est.cfg
    prob = dataclasses.replace(est.problem, fej=fej)
    x, d = est.state(), est.window_data()
    prior = marginalize_oldest(prob, x, d, cfg.marginalization_eps)
    # reference: dense H of the factors touching frame 0 (IMU 0, landmarks hosted at 0, old prior)
    involved = np.asarray(d.host) == 0
    sub = dataclasses.replace(d, imu_mask=d.imu_mask & (jnp.arange(est.F - 1) == 0),
                              obs_mask=d.obs_mask & involved[np.asarray(d.obs_landmark)], lm_mask=d.lm_mask & involved)
    sys_, _ = prob.linearize(x, sub)
    H, b = np.array(sys_.dense()), np.array(sys_.b)
    # the window is one frame short of full: its empty slot carries no information
    empty = np.concatenate([np.repeat(np.arange(est.F) >= est.n, FRAME_DIM), np.zeros(est.M, bool)])
    H[empty, :], H[:, empty], b[empty] = 0.0, 0.0, 0.0
    keep = np.concatenate([np.zeros(FRAME_DIM, bool), np.ones(FRAME_DIM * (est.F - 1), bool), np.zeros(est.M, bool)])
    marg = ~keep
    Hm = H[np.ix_(keep, keep)] - H[np.ix_(keep, marg)] @ np.linalg.pinv(H[np.ix_(marg, marg)], rcond=1e-12) @ H[np.ix_(marg, keep)]
    bm = b[keep] - H[np.ix_(keep, marg)] @ np.linalg.pinv(H[np.ix_(marg, marg)], rcond=1e-12) @ b[marg]
    J0 = np.asarray(prior.J)
    r0 = np.asarray(prob.prior_residual(_kept(x, 0), dataclasses.replace(d, prior=prior)))
    n = FRAME_DIM * (est.F - 1)
    np.testing.assert_allclose((J0.T @ J0)[:n, :n], Hm, atol=1e-6 * np.abs(Hm).max())
    np.testing.assert_allclose(-(J0.T @ r0)[:n], bm, atol=1e-6 * np.abs(bm).max() + 1e-9)
    # linearized at the estimate: this window never slid, so no kept frame had a first estimate yet
    assert not np.asarray(d.prior.in_prior)[1:].any()
    np.testing.assert_array_equal(np.asarray(prior.poses_lin), np.asarray(_kept(x, 0).poses))
    informed = np.abs(J0).reshape(-1, est.F, FRAME_DIM).max(axis=(0, 2)) > 0
    np.testing.assert_array_equal(np.asarray(prior.in_prior), informed)
    # the new slot, and the slot that was empty, carry no prior information
    assert np.all(J0[:, n:] == 0)
    empty_after = slice(FRAME_DIM * (est.n - 1), n)
    assert np.abs(J0[:, empty_after]).max() < 1e-9 * np.abs(J0).max()


@pytest.fixture(scope="module")
def dropping_window(seq):
    """A window whose every full state dropped its second-newest frame: the newest live
    frame came after the last marginalization, so the prior holds nothing on it."""
    return run(seq, CFG.frames + 2, dataclasses.replace(CFG, keyframe_parallax=1.0))


@pytest.mark.parametrize("fej", [False, True], ids=["relinearized", "fej"])
@pytest.mark.parametrize("which", ["full_window", "dropping_window"])
def test_margin_second_new_prior_is_the_schur_complement_of_the_prior(which, fej, request):
    """MARGIN_SECOND_NEW folds only the prior's information on frame F−2 into the new
    prior.  Oracle: jax.jacfwd of the prior residual (not the analytic prior Jacobian) at the
    estimate, or with ``fej`` at the prior's own point, H = JᵀJ, b = −Jᵀr, frame F−2
    eliminated with numpy's pinv, the other frames moved down one slot.  In
    ``dropping_window`` the prior has no information on that frame (the projection then
    only moves its columns).  The frames are moved off the prior's linearization point
    first (~0.05 rad), so that re-linearizing the prior matters."""
    est = request.getfixturevalue(which)
    x, d = est.state(), est.window_data()
    prob, F, m = dataclasses.replace(est.problem, fej=fej), est.F, FRAME_DIM
    x = frames_moved(est, x, 0.05, seed=2)
    x_at = prob.jacobian_point(x, d)  # where the stored prior is linearized
    c = F - 2
    assert est.n == F - 1 and np.abs(np.asarray(d.prior.J)).max() > 0  # slot c is the newest live frame
    on_c = np.abs(np.asarray(d.prior.J)[:, m * c: m * (c + 1)]).max()
    assert (on_c == 0.0) == (which == "dropping_window"), on_c
    n_p = m * F
    J = np.asarray(jax.jacfwd(lambda e: prob.prior_residual(prob.retract(x_at, jnp.concatenate([e, jnp.zeros(est.M)])),
                                                            d))(jnp.zeros(n_p)))
    r = np.asarray(prob.prior_residual(x_at, d))
    live = np.repeat(np.arange(F) < est.n, m)
    H, b = J.T @ J, -J.T @ r
    H[~live], H[:, ~live], b[~live] = 0.0, 0.0, 0.0
    marg = np.zeros(n_p, bool)
    marg[m * c: m * (c + 1)] = True
    Hi = np.linalg.pinv(H[np.ix_(marg, marg)], rcond=1e-12)
    Hk = H[np.ix_(~marg, ~marg)] - H[np.ix_(~marg, marg)] @ Hi @ H[np.ix_(marg, ~marg)]
    bk = b[~marg] - H[np.ix_(~marg, marg)] @ Hi @ b[marg]
    prior = marginalize_frame(prob, x, d, c, est.cfg.marginalization_eps, factors=False)
    J0, r0 = np.asarray(prior.J), np.asarray(prior.r)
    k = n_p - m
    np.testing.assert_allclose((J0.T @ J0)[:k, :k], Hk, atol=1e-7 * np.abs(Hk).max())
    np.testing.assert_allclose(-(J0.T @ r0)[:k], bk, atol=1e-7 * np.abs(bk).max() + 1e-9)
    # the prior's constant ½‖r₀‖² is the least it can be, ½ bᵀH⁺b: r₀ in the range of J₀
    c_min = 0.5 * bk @ np.linalg.lstsq(Hk, bk, rcond=1e-12)[0]
    np.testing.assert_allclose(0.5 * r0 @ r0, c_min, rtol=1e-6, atol=1e-9)
    assert np.all(J0[:, k:] == 0)
    keep = [j for j in range(F) if j != c]
    np.testing.assert_array_equal(np.asarray(prior.poses_lin)[: F - 1], np.asarray(x_at.poses)[keep])
    np.testing.assert_array_equal(np.asarray(prior.speed_bias_lin)[: F - 1], np.asarray(x_at.speed_bias)[keep])
    np.testing.assert_array_equal(np.asarray(prior.in_prior), np.append(np.asarray(d.prior.in_prior)[keep], False))


def test_one_compilation_over_a_moving_window(seq):
    before = compilation_counts()["step"]
    run(seq, CFG.frames + 6)
    mid = compilation_counts()["step"]
    run(seq, CFG.frames + 10, start=2)
    assert compilation_counts()["step"] == mid and mid - before <= 1


def test_settings_that_differ_in_numbers_only_share_one_compiled_step(seq):
    """WindowConfig's thresholds are traced values of the compiled step (StepSpec equality
    ignores them): a parallax threshold every frame passes and one none passes run on the
    program CFG compiled, and each takes effect: every full window marginalizes its oldest
    frame with the first, drops its second-newest with the second."""
    last = CFG.frames + 4
    run(seq, CFG.frames)
    before = compilation_counts()["step"]
    every = run(seq, last, dataclasses.replace(CFG, keyframe_parallax=1e-9, max_reprojection=0.01))
    none = run(seq, last, dataclasses.replace(CFG, keyframe_parallax=1.0, prior_position_sigma=0.01))
    assert compilation_counts()["step"] == before
    assert every.diagnostics.dropped == 0 and len(every.final) == last - CFG.frames + 1
    assert none.diagnostics.dropped == last - CFG.frames + 1 and not none.final


def test_window_without_visual_factors_stays_finite(seq):
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity)
    gt = np.asarray(seq.body_poses)
    est.initialize(seq.t_cam[0], gt[0], seq.speed_bias(0))
    for j in range(1, CFG.frames + 3):  # no observations at all: IMU only
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), np.zeros(0, int), np.zeros((0, 2)))
    assert np.all(np.isfinite(est.poses)) and np.all(np.isfinite(est.sbs))
    err = np.linalg.norm(est.online[-1].pose[:3] - gt[CFG.frames + 2, :3])
    assert err < 0.5  # IMU-only over ~0.3 s with the course's noise


def test_bad_frame_input_is_rejected(seq):
    est = run(seq, 3)
    t_last = seq.t_cam[2]
    seg = seq.imu_segment(seq.t_cam[2], seq.t_cam[3])
    ids, uv = seq.frame(3)
    bad = uv.copy()
    bad[0, 0] = np.nan
    before = (est.poses.copy(), est.sbs.copy(), est.times.copy(), est.n, len(est.online))
    with pytest.raises(ValueError, match="non-finite"):
        est.add_frame(seq.t_cam[3], seg, ids, bad)
    with pytest.raises(ValueError, match="uv must be"):
        est.add_frame(seq.t_cam[3], seg, ids, uv[:-1])
    with pytest.raises(ValueError, match="not after"):
        est.add_frame(t_last, seg, ids, uv)
    # rejected frames leave the window untouched ...
    after = (est.poses, est.sbs, est.times, est.n, len(est.online))
    for a, b in zip(before, after):
        np.testing.assert_array_equal(a, b)
    # ... and leave no trace: the next good frame gives what a run that never saw them gives
    est.add_frame(seq.t_cam[3], seg, ids, uv)
    clean = run(seq, 4)
    np.testing.assert_array_equal(est.poses, clean.poses)
    np.testing.assert_array_equal(est.sbs, clean.sbs)


def test_margin_second_new_drops_non_keyframes(seq):
    # a parallax threshold no 30 Hz frame reaches: every full window drops its second-newest frame
    last = CFG.frames + 4
    est = run(seq, last, dataclasses.replace(CFG, keyframe_parallax=1.0))
    gt = np.asarray(seq.body_poses)
    assert est.diagnostics.dropped == last - CFG.frames + 1  # frames 6 … last−1 each filled the window
    assert est.n == CFG.frames - 1
    # the oldest frames stay, the joined IMU segment spans the dropped frames
    np.testing.assert_allclose(est.times[: CFG.frames - 3], seq.t_cam[: CFG.frames - 3])
    c = est.n - 2
    np.testing.assert_allclose(float(est.imu.rows.dt[c]), est.times[c + 1] - est.times[c], rtol=1e-12)
    assert np.all(np.isfinite(est.poses)) and np.all(np.isfinite(est.prior.J))
    err = np.linalg.norm(est.online[-1].pose[:3] - gt[last - 1, :3])
    assert err < 0.1, err


def test_an_imu_factor_longer_than_max_imu_span_is_left_out(seq):
    # every full window drops its second-newest frame; at 30 Hz the joined interval from
    # the third-newest frame passes 0.1 s at the third drop: from then on that IMU factor
    # is left out (VINS-Mono's rule for long factors) instead of growing
    last = CFG.frames + 8
    est = run(seq, last, dataclasses.replace(CFG, keyframe_parallax=1.0, max_imu_span=0.1))
    gt = np.asarray(seq.body_poses)
    F, n = est.F, est.n
    assert est.diagnostics.dropped == last - CFG.frames + 1 and n == F - 1
    gap = n - 2  # the link from the oldest kept frames to the newest
    assert not est.imu.has[gap] and est.imu.count[gap] == 0
    mask = np.asarray(est.window_data().imu_mask)
    np.testing.assert_array_equal(mask, np.arange(F - 1) < gap)
    # the factors before the gap are the original 1/30 s intervals
    for k in range(gap):
        np.testing.assert_allclose(float(est.imu.rows.dt[k]), est.times[k + 1] - est.times[k], rtol=1e-12)
    assert est.last_status is not None and not Status(int(est.last_status)).name.startswith("NON_FINITE")
    err = np.linalg.norm(est.online[-1].pose[:3] - gt[last - 1, :3])
    assert err < 0.1, err


def test_check_window_names_what_is_wrong(full_window):
    est = full_window
    x, d = est.state(), est.window_data()
    assert est.n < est.F  # the window has slid: its last slot is empty
    m = int(np.flatnonzero(np.asarray(d.lm_mask))[0])
    empty = est.F - 1

    def bad(msg, **kw):
        data = dataclasses.replace(d, **{k: v for k, v in kw.items() if k != "x"})
        with pytest.raises(ValueError, match=msg):
            solve_window(est.problem, kw.get("x", x), data)

    k = int(np.flatnonzero(np.asarray(d.obs_mask) & (np.asarray(d.obs_landmark) == m))[-1])  # an entry of m
    bad("holds no frame", obs_frame=jnp.asarray(d.obs_frame).at[k].set(empty))
    bad("hosted in empty frame slots", host=jnp.asarray(d.host).at[m].set(empty))
    bad(r"host slots must lie in", host=jnp.asarray(d.host).at[m].set(est.F + 3))
    bad(r"obs_frame\[\d+\] = 14 is not a frame slot", obs_frame=jnp.asarray(d.obs_frame).at[k].set(est.F + 7))
    bad(r"obs_landmark\[\d+\] = -1 is not a landmark slot", obs_landmark=jnp.asarray(d.obs_landmark).at[k].set(-1))
    bad("must be finite", obs_uv=jnp.asarray(d.obs_uv).at[k, 0].set(np.nan))
    bad("positive inverse depth", x=dataclasses.replace(x, inv_depth=x.inv_depth.at[m].set(-0.2)))
    bad("unit norm", x=dataclasses.replace(x, poses=x.poses.at[0, 3].mul(1.1)))
    bad("expected", obs_mask=jnp.asarray(d.obs_mask)[:-1])
    bad("must be an integer", obs_landmark=jnp.asarray(d.obs_landmark, jnp.float64))
    # nothing was mutated, and the valid window still solves to finite states
    res = solve_window(est.problem, x, d)
    assert all(np.all(np.isfinite(np.asarray(a))) for a in jax.tree_util.tree_leaves(res.x))


def test_landmark_ids_are_validated_and_new_ids_start_tracks(seq):
    est = run(seq, 4)
    seg = seq.imu_segment(seq.t_cam[3], seq.t_cam[4])
    ids, uv = seq.frame(4)
    with pytest.raises(ValueError, match=">= 0"):
        est.add_frame(seq.t_cam[4], seg, np.r_[ids[:-1], -1], uv)
    with pytest.raises(ValueError, match="twice"):
        est.add_frame(seq.t_cam[4], seg, np.r_[ids[:-1], ids[0]], uv)
    with pytest.raises(ValueError, match="integer"):
        est.add_frame(seq.t_cam[4], seg, ids.astype(float), uv)
    n_tracks = int((est.landmarks.track >= 0).sum())
    new = ids.max() + 1000  # an id never seen: a new, not yet triangulated track
    est.add_frame(seq.t_cam[4], seg, np.r_[ids, new], np.vstack([uv, [0.01, 0.02]]))
    s = int(np.flatnonzero(est.landmarks.track == new)[0])
    assert est.landmarks.track[s] == new and not est.landmarks.active[s] and (est.landmarks.track >= 0).sum() == n_tracks + 1
    assert np.all(np.isfinite(est.poses)) and np.all(np.isfinite(est.landmarks.inv_depth))


@pytest.mark.parametrize("kwargs, match", [
    (dict(config=WindowConfig(window_size=1)), "window_size"),
    (dict(config=WindowConfig(max_iterations=0)), "max_iterations"),
    (dict(config=WindowConfig(max_landmarks=2.5)), "max_landmarks"),
    (dict(config=WindowConfig(tau=-1.0)), "tau"),
    (dict(config=WindowConfig(min_depth=5.0, max_depth=1.0)), "max_depth"),
    (dict(config=WindowConfig(prior_tilt_sigma=float("nan"))), "prior_tilt_sigma"),
    (dict(config=WindowConfig(ftol=-1e-4)), "WindowConfig.ftol"),
    (dict(config=WindowConfig(ftol=float("nan"))), "WindowConfig.ftol"),
    (dict(config=WindowConfig(ftol=1.0)), "WindowConfig.ftol"),
    (dict(config=WindowConfig(ftol=True)), "WindowConfig.ftol"),
    (dict(config=WindowConfig(robust_mode="second")), "robust_mode"),
    (dict(config=WindowConfig(jacobians="numeric")), "jacobians"),
    (dict(config="fast"), "WindowConfig"),
    (dict(noise=(0.1, 0.01, 1e-3, 1e-4)), "ImuNoise"),
    (dict(T_bc=np.zeros(7)), "T_bc quaternion"),
    (dict(T_bc=np.zeros(6)), "T_bc"),
    (dict(gravity=[0.0, 9.81]), "gravity"),
    (dict(gravity=[0.0, 0.0, np.inf]), "gravity"),
])
def test_estimator_constructor_validates_its_arguments(seq, kwargs, match):
    args = dict(noise=seq.imu_noise_model(), T_bc=seq.T_bc, config=CFG, gravity=seq.gravity)
    args.update(kwargs)
    T_bc_before = np.array(args["T_bc"], copy=True) if np.ndim(args["T_bc"]) else None
    with pytest.raises(ValueError, match=match):
        SlidingWindowEstimator(args["noise"], args["T_bc"], args["config"], gravity=args["gravity"])
    if T_bc_before is not None:
        np.testing.assert_array_equal(args["T_bc"], T_bc_before)  # not mutated


def test_estimator_normalizes_a_nearly_unit_extrinsic_quaternion(seq):
    T = np.array(seq.T_bc, dtype=np.float64)
    T[3:] *= 1.0 + 1e-4
    with pytest.warns(UserWarning, match="T_bc quaternion"):
        est = SlidingWindowEstimator(seq.imu_noise_model(), T, CFG, gravity=seq.gravity)
    assert abs(np.linalg.norm(est.T_bc[3:]) - 1.0) < 1e-15


def test_frame_minus_over_a_batch_of_frames_equals_it_frame_by_frame_and_inverts_the_retraction(rng):
    from conftest import random_quat
    from jaxvio.lie import pose as _pose
    from jaxvio.vio.problem import frame_minus

    n = 6
    poses0 = np.concatenate([rng.normal(size=(n, 3)), random_quat(rng, n)], axis=1)
    sb0 = rng.normal(size=(n, 9))
    dx = 0.3 * rng.normal(size=(n, 15))
    poses = np.asarray(_pose.plus(poses0, dx[:, :6]))
    sb = sb0 + dx[:, 6:]
    batched = np.asarray(frame_minus(poses, sb, poses0, sb0))
    one_by_one = np.stack([np.asarray(frame_minus(*a)) for a in zip(poses, sb, poses0, sb0)])
    assert batched.shape == (n, 15)
    np.testing.assert_array_equal(batched, one_by_one)
    np.testing.assert_allclose(batched, dx, atol=1e-12)  # x0 ⊞ (x ⊟ x0) = x, and back
