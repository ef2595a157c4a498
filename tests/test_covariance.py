"""The marginal covariance of a window's frame (jaxvio.vio.covariance) against an oracle
that shares none of its assembly: ``jax.jacfwd`` of the stacked whitened residuals
(prior, IMU, visual) through the retraction, the dense ``JᵀWJ`` over every variable,
landmarks included, inverted whole (no Schur complement), its frame block read off."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvio import sim
from jaxvio.factors.state_layout import FRAME_DIM
from jaxvio.runs import vio_run as runs
from jaxvio.solver import robust
from jaxvio.vio.covariance import frame_covariance_jit
from jaxvio.vio.estimator import WindowConfig
from jaxvio.vio.problem import WindowProblem

CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8, fej=True)  # its online covariance: the FEJ oracle


@pytest.fixture(scope="module")
def window():
    """A solved window after 1.2 s of the standard sequence (its prior from marginalizations)."""
    seq = sim.simulate(duration=1.2, seed=3)
    est = runs.run_frames(seq, list(range(len(seq.t_cam))), CFG, keep_inputs=True)["estimator"]
    return est.state(), est.window_data(), est.n, est


def _oracle(problem, x, data, frame, x_jac=None):
    """The frame block of the inverse of the whole information; with ``x_jac`` the Jacobians
    are taken there (first-estimate Jacobians), the robust weights at ``x``."""
    F, M = x.poses.shape[0], x.inv_depth.shape[0]
    r0, act0 = problem.visual_residuals(x, data)
    s0 = jnp.sum(r0**2, axis=1)
    kernel = problem.kernel
    w = jnp.ones_like(s0) if isinstance(kernel, robust.L2) else kernel(s0)[1]  # ρ'(s), held at x (first order)
    at = x if x_jac is None else x_jac

    def residuals(d):
        y = problem.retract(at, d)
        rv, _ = problem.visual_residuals(y, data)
        rv = rv * (act0 * jnp.sqrt(w))[:, None]
        return jnp.concatenate([problem.prior_residual(y, data), problem.imu_residuals(y, data).ravel(), rv.ravel()])

    J = jax.jit(jax.jacfwd(residuals))(jnp.zeros(FRAME_DIM * F + M))
    H = np.asarray(J.T @ J)
    used = np.flatnonzero(np.diag(H) > 0)
    cov = np.linalg.inv(H[np.ix_(used, used)])
    rows = np.searchsorted(used, FRAME_DIM * frame + np.arange(FRAME_DIM))
    return cov[np.ix_(rows, rows)]


def test_frame_covariance_is_the_block_of_the_inverse_of_the_whole_information(window):
    """The window's own problem: Cauchy(1) visual factors, first-order weights."""
    x, data, n, _ = window
    problem = WindowProblem(kernel=CFG.kernel, robust_mode=CFG.robust_mode)
    for frame in (0, n // 2, n - 1):
        cov, ok = frame_covariance_jit(problem, x, data, frame)
        assert bool(ok)
        expected = _oracle(problem, x, data, frame)
        np.testing.assert_allclose(np.asarray(cov), expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
        assert np.all(np.linalg.eigvalsh(np.asarray(cov)) > 0)


def test_the_estimators_online_covariance_is_that_of_its_last_solve(window):
    """``FrameEstimate.covariance`` comes from the solver's last linearization
    (``Result.system``): the oracle's at the solved state with the solve's window data, its
    Jacobians at the first estimates of the frames the prior holds (``CFG.fej``)."""
    est = window[3]
    assert est.last_slide_input is not None  # the last frame slid the full window: its solved state is kept there
    x, F = est.last_slide_input[0], CFG.frames
    data = est.last_solve_input[1]
    problem = WindowProblem(kernel=CFG.kernel, robust_mode=CFG.robust_mode)
    assert CFG.fej
    hold, p = np.asarray(data.prior.in_prior)[:, None], data.prior
    x_jac = dataclasses.replace(x, poses=np.where(hold, p.poses_lin, x.poses),
                                speed_bias=np.where(hold, p.speed_bias_lin, x.speed_bias))
    expected = _oracle(problem, x, data, F - 1, x_jac)
    np.testing.assert_allclose(est.online[-1].covariance, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())


def test_frame_covariance_of_an_empty_slot_is_nan_and_flagged(window):
    x, data, n, _ = window
    data = dataclasses.replace(data, frame_mask=np.arange(x.poses.shape[0]) < n - 1)  # slot n - 1 emptied
    cov, ok = frame_covariance_jit(WindowProblem(), x, data, n - 1)
    assert not bool(ok) and np.all(np.isnan(np.asarray(cov)))


def test_a_failed_solve_gives_a_nan_covariance(monkeypatch):
    """After a failed solve the estimator keeps its previous state, and the frame's
    covariance is NaN (15 × 15), not that of a state it did not keep."""
    from jaxvio.vio.estimator import SlidingWindowEstimator
    from jaxvio.vio.estimator import step as _step

    # at trace time; its own interval buffer size gives the estimator a program of its own
    monkeypatch.setattr(_step, "solve_failed", lambda res: jnp.asarray(True))
    seq = sim.simulate(duration=0.2, seed=3)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, CFG, gravity=seq.gravity, interval_samples=2046)
    est.initialize(seq.t_cam[0], np.asarray(seq.body_poses)[0], seq.speed_bias(0))
    for j in (1, 2):
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
    assert est.diagnostics.failed == 2
    for f in est.online[1:]:
        assert f.covariance.shape == (FRAME_DIM, FRAME_DIM) and np.all(np.isnan(f.covariance))
