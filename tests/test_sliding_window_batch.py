"""The sliding window with marginalization against one batch least-squares problem.

Oracle (issue 17): a window that marginalizes its oldest frame (MARGIN_OLD) or drops its
second-newest (MARGIN_SECOND_NEW) must carry, in its prior plus its own factors, exactly
the information that one batch problem over every frame and every landmark would hold on
the window's frames.  For a linear-Gaussian problem the Schur complement is exact, so the
two agree to rounding; with the window's nonlinear factors this holds when every factor
is linearized at the same point in both.  Here that point is fixed by making the data
exact: noise-free measurements along a trajectory that is the library's own IMU
prediction from frame to frame (so every IMU residual vanishes there) and pixels
projected from it, so the estimator's solves never leave it, and every prior is formed
there.

The batch problem is assembled here, independently of the window's code: each factor's
Jacobian by ``jax.jacfwd`` of its public residual (:func:`jaxvio.factors.imu.residual`,
:func:`jaxvio.factors.vision.residual`) through the tangent retraction, ``H = Σ JᵀJ`` in numpy,
and every variable outside the final window (older frames, dropped frames, every landmark)
eliminated by a dense solve.  Its factor set is the set of factors that went into the
window's priors or its final solve, read from the inputs the estimator exposes
(``last_slide_input``, ``last_solve_input``): for each MARGIN_OLD, the oldest frame's IMU
factor and the visual factors of the landmarks hosted in it; the dropped frames' own
IMU factors and observations are discarded, as VINS-Mono does.  A landmark re-hosted
after its host was marginalized is, in that set, a second landmark variable (the batch
then counts its shared observations twice, as the window does: that is the VINS-Mono
model, which this test checks for exactness, not for consistency).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvio import imu, sim
from jaxvio.lie import pose
from jaxvio.factors import imu as imu_factor
from jaxvio.factors import vision
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig

FRAME = 15
SLIDES = 50
CFG = WindowConfig(window_size=5, max_landmarks=160, marginalization_eps=1e-14)


def _observe(seq, poses, j):
    """Frame ``j``'s visible landmark ids and their exact normalized coordinates."""
    ids, _ = seq.frame(j, noisy=False)
    T_cw = pose.inverse(pose.compose(poses[j], seq.T_bc))
    X = np.asarray(jax.vmap(pose.act, (None, 0))(T_cw, np.asarray(seq.landmarks)[ids]))
    return ids, X[:, :2] / X[:, 2:], 1.0 / X[:, 2]


def _active_visual(data, host_slot=None):
    """``(landmark slot, host slot, target slot)`` of every observation entry the window
    uses, by :class:`jaxvio.vio.problem.WindowData`'s documented meaning of its masks."""
    lm, tg = data.obs_landmark, data.obs_frame
    h = data.host[lm]
    act = data.obs_mask & data.lm_mask[lm] & (tg != h) & data.frame_mask[tg] & data.frame_mask[h]
    if host_slot is not None:
        act &= h == host_slot
    return np.stack([lm[act], h[act], tg[act], np.nonzero(act)[0]], axis=1)


@pytest.fixture(scope="module")
def run():
    """A 50-slide run of the estimator on exact data, and what it marginalized."""
    seq = sim.simulate(duration=2.5, imu_noise=False, pixel_noise_px=0.0, n_random_landmarks=60, seed=2)
    noise, g, n_frames = seq.imu_noise_model(), np.asarray(seq.gravity), CFG.frames - 1 + SLIDES  # 50 slides
    segments = [seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j], noisy=False) for j in range(1, n_frames)]
    P, SB = [np.asarray(seq.body_poses[0])], [np.asarray(seq.speed_bias(0))]
    for t, a, w in segments:  # the exact trajectory: the library's prediction, frame to frame
        p, s = imu.predict(P[-1], SB[-1], imu.preintegrate(t, a, w, SB[-1][3:6], SB[-1][6:], noise), g)
        P.append(np.asarray(p))
        SB.append(np.asarray(s))
    P, SB = np.array(P), np.array(SB)
    est = SlidingWindowEstimator(noise, seq.T_bc, CFG, gravity=g, keep_inputs=True)
    est.initialize(seq.t_cam[0], P[0], SB[0])
    first_prior = np.asarray(est.prior.J)[:, :FRAME].copy()
    slides, worst = [], 0.0
    for j in range(1, n_frames):
        times = np.append(est.times[: est.n], seq.t_cam[j])  # the window that will be solved
        ids, uv, _ = _observe(seq, P, j)
        est.add_frame(seq.t_cam[j], segments[j - 1], ids, uv)
        x, data = jax.tree_util.tree_map(np.asarray, est.last_solve_input)
        worst = max(worst, np.abs(x.poses[: len(times)] - P[np.searchsorted(seq.t_cam, times)]).max())
        slide = est.diagnostics.slides[-1]
        if slide == "M":  # what went into the prior: the slide's input window
            slides.append((times, jax.tree_util.tree_map(np.asarray, est.last_slide_input[1])))
        elif slide == "D":
            slides.append(None)
    return dict(seq=seq, P=P, SB=SB, est=est, first_prior=first_prior, margins=[s for s in slides if s],
                n_dropped=sum(s is None for s in slides), final=(times, x, data), worst=worst)


def _factor_graph(run):
    """The batch factor set: ``imu {(t_a, t_b): (pre, sqrt_info)}``, ``visual
    {((t_host, uv_host), t_target): (uv_host, uv_target)}``."""
    imu_f, vis_f = {}, {}

    def take(times, data, final):
        for k in range(len(times) - 1) if final else (0,):
            if data.imu_mask[k]:
                imu_f[(times[k], times[k + 1])] = (jax.tree_util.tree_map(lambda a: a[k], data.imu_pre),
                                                   data.imu_sqrt_info[k])
        for lm, h, tg, e in _active_visual(data, None if final else 0):
            vis_f[((times[h], tuple(data.uv_host[lm])), times[tg])] = (data.uv_host[lm], data.obs_uv[e])

    for times, data in run["margins"]:
        take(times, data, False)
    times, _, data = run["final"]
    take(times, data, True)
    return imu_f, vis_f


def _batch_information(run):
    """``H`` of the batch problem at the exact trajectory, reduced to the final window's frames."""
    seq, P, SB = run["seq"], run["P"], run["SB"]
    T_bc, g = np.asarray(seq.T_bc), np.asarray(seq.gravity)
    imu_f, vis_f = _factor_graph(run)
    frames = sorted({t for k in imu_f for t in k} | {k[0][0] for k in vis_f} | {k[1] for k in vis_f} | {seq.t_cam[0]})
    landmarks = sorted({k[0] for k in vis_f})
    col = {t: FRAME * i for i, t in enumerate(frames)}
    lcol = {k: FRAME * len(frames) + i for i, k in enumerate(landmarks)}
    j_of = {t: int(np.searchsorted(seq.t_cam, t)) for t in frames}
    n = FRAME * len(frames) + len(landmarks)
    H = np.zeros((n, n))

    def add(idx, J):  # idx (B, c), J (B, r, c)
        np.add.at(H, (idx[:, :, None], idx[:, None, :]), np.einsum("bri,brj->bij", J, J))

    J0 = run["first_prior"]
    add(np.arange(FRAME)[None], J0[None])  # the gauge prior of the first frame, linear

    def imu_r(d, pi, si, pj, sj, pre, L):
        return L @ imu_factor.residual(pose.plus(pi, d[:6]), si + d[6:15], pose.plus(pj, d[15:21]), sj + d[21:], pre, g)

    pairs = list(imu_f)
    a, b = np.array([j_of[t] for t, _ in pairs]), np.array([j_of[t] for _, t in pairs])
    pre = jax.tree_util.tree_map(lambda *x: np.stack(x), *[imu_f[k][0] for k in pairs])
    L = np.stack([imu_f[k][1] for k in pairs])
    J = jax.jit(jax.vmap(jax.jacfwd(imu_r), (None, 0, 0, 0, 0, 0, 0)))(np.zeros(30), P[a], SB[a], P[b], SB[b], pre, L)
    idx = np.array([np.r_[col[ta]:col[ta] + FRAME, col[tb]:col[tb] + FRAME] for ta, tb in pairs])
    add(idx, np.asarray(J))
    r_imu = jax.vmap(imu_r, (None, 0, 0, 0, 0, 0, 0))(np.zeros(30), P[a], SB[a], P[b], SB[b], pre, L)

    s = float(run["final"][2].vis_sqrt_info)

    def vis_r(d, pi, pj, lam, uvi, uvj):
        return s * vision.residual(pose.plus(pi, d[:6]), pose.plus(pj, d[6:12]), T_bc, lam + d[12], uvi, uvj)

    inv_depth, physical, seen = {}, {}, {}
    for th, uvh in landmarks:  # exact inverse depth of each landmark variable in its host
        if th not in seen:
            seen[th] = _observe(seq, P, j_of[th])
        ids, uv, lam = seen[th]
        (m,) = np.nonzero(np.all(uv == np.array(uvh), axis=1))[0]
        inv_depth[(th, uvh)] = lam[m]
        physical[(th, uvh)] = ids[m]
    keys = list(vis_f)
    h, t = np.array([j_of[k[0][0]] for k in keys]), np.array([j_of[k[1]] for k in keys])
    args = (np.zeros(13), P[h], P[t], np.array([inv_depth[k[0]] for k in keys]), np.array([vis_f[k][0] for k in keys]),
            np.array([vis_f[k][1] for k in keys]))
    J = jax.jit(jax.vmap(jax.jacfwd(vis_r), (None, 0, 0, 0, 0, 0)))(*args)
    r_vis = jax.vmap(vis_r, (None, 0, 0, 0, 0, 0))(*args)
    idx = np.array([np.r_[col[k[0][0]]:col[k[0][0]] + 6, col[k[1]]:col[k[1]] + 6, lcol[k[0]]] for k in keys])
    add(idx, np.asarray(J))

    keep = np.concatenate([np.arange(col[t], col[t] + FRAME) for t in run["final"][0]])
    elim = np.setdiff1d(np.nonzero(np.abs(H).sum(axis=1) > 0)[0], keep)  # variables no factor touches drop out
    Hke = H[np.ix_(keep, elim)]
    Hb = H[np.ix_(keep, keep)] - Hke @ np.linalg.solve(H[np.ix_(elim, elim)], Hke.T)
    rehosted = len(landmarks) - len(set(physical.values()))  # variables of a landmark seen before under another host
    return Hb, dict(frames=len(frames), landmarks=len(landmarks), imu=len(imu_f), visual=len(vis_f), rehosted=rehosted,
                    max_residual=max(np.abs(r_imu).max(), np.abs(r_vis).max()))


def _window_information(run):
    """The window's own ``H`` at its last solve: prior plus factors, landmarks eliminated."""
    times, x, data = run["final"]
    est = run["est"]
    system, _ = jax.jit(est.problem.linearize)(*jax.tree_util.tree_map(jnp.asarray, (x, data)))
    S, _, _ = system.reduced(jnp.zeros(system.b.shape[0]))
    return np.asarray(S)[: FRAME * len(times), : FRAME * len(times)]


@pytest.mark.slow
def test_the_run_slides_both_ways_on_the_exact_trajectory(run):
    """The premise: 50 slides of both kinds, and every solve starts on the exact trajectory."""
    assert len(run["margins"]) + run["n_dropped"] == SLIDES
    assert len(run["margins"]) >= 5 and run["n_dropped"] >= 5
    assert run["worst"] < 1e-9


@pytest.mark.slow
def test_window_equals_the_batch_solution(run):
    """After 50 slides (both kinds, re-hosted landmarks among the variables):

    * the estimate: every whitened batch residual vanishes on the exact trajectory, so it
      is the batch least-squares solution, and the window's estimate of its frames is it
      to 1e-9 (m, quaternion components, m/s);
    * the information: the window's ``H`` on its frames (prior plus its factors, landmarks
      eliminated) is the batch problem's marginal ``H`` on them, every entry within 1e-8
      of ``√(H_ii H_jj)``.  (Measured 1.4e-10.  Inverses are not compared to 1e-8: the
      window's ``H`` has a condition number of ~2.5e10, so rounding alone moves its
      weakest directions by ~1e-7 relative.)
    """
    Hb, counts = _batch_information(run)
    assert counts["rehosted"] > 0 and counts["max_residual"] < 1e-9
    est = run["est"]
    j = np.searchsorted(run["seq"].t_cam, est.times[: est.n])
    np.testing.assert_allclose(est.poses[: est.n], run["P"][j], rtol=0, atol=1e-9)
    np.testing.assert_allclose(est.sbs[: est.n], run["SB"][j], rtol=0, atol=1e-9)
    S = _window_information(run)
    assert S.shape == Hb.shape
    E = np.abs(S - Hb) / np.sqrt(np.outer(np.diag(Hb), np.diag(Hb)))
    assert E.max() <= 1e-8, (E.max(), counts)
