"""What a sliding window could not observe: eigen-analysis of its Hessian after a solve.

The information the window's measurements carry about its variables is the
Gauss-Newton Hessian ``H = Σ J̃ᵀ J̃`` of its factors (IMU and visual, robust weights
as in the solve) at the current estimate, over the live tangent coordinates
``[δp, δθ, δv, δb_a, δb_g]`` of each frame and ``δλ`` of each landmark with
measurements.  The prior (marginalization, and the first frame's gauge prior) is
left out by default: it is information from the past, and with it nothing is ever
undetermined (``include_prior=True`` analyses prior + window).

Units differ by orders of magnitude, so the analysis runs in *typical magnitudes*:
``Ĥ = T H T`` with ``T = diag(t)``, ``t`` from :data:`TYPICAL` (0.1 m, 0.01 rad,
0.1 m/s, 0.1 m/s², 0.01 rad/s; inverse depth relative, ``0.5 λ``).  Then

1. the 4 *gauge* directions — a global translation ``δp_k = e`` and a rotation about
   gravity (yaw; see below with ``e = z``) — are expected to be null: their largest
   curvature relative to ``λ_max(Ĥ)`` is reported (``gauge_curvature``, ~1e-12 or
   less);
2. the gauge is fixed by working in the orthogonal complement ``C`` of those
   directions; eigenvalues of ``CᵀĤC`` at or below ``null_tol · λ_max`` are further
   null directions (``n_null``), e.g. a window with IMU factors only cannot fix its
   first state;
3. the gauge-fixed covariance ``Σ = C (CᵀĤC)⁺ Cᵀ`` gives each coordinate's marginal
   standard deviation, in typical magnitudes (``∞`` where a null direction touches
   it); ``sigma[block]`` is the largest over the block's coordinates, in physical units
   (inverse depth: the median over landmarks of ``σ(λ)/λ``);
4. two named degeneracies of visual-inertial odometry (Kottas et al. 2012; Wu &
   Roumeliotis 2016) get the marginal standard deviation of their parameter ``ε``
   (the component of the state along the direction):

   * ``tilt`` [rad]: a global rotation ``ε e`` about a horizontal axis ``e``, with the
     accelerometer bias absorbing the change of gravity in the body frame,
     ``δθ_k = R_kᵀ e``, ``δp_k = e × (p_k − p_0)``, ``δv_k = e × v_k``,
     ``δb_a,k = R_kᵀ (e × g)``; null when the orientation does not change (standing
     still, constant velocity): roll/pitch and the accelerometer bias cannot be told
     apart (the larger of the two axes is reported);
   * ``scale`` [relative]: ``δp_k = p_k − p_0``, ``δv_k = v_k``, ``δλ_m = −λ_m`` (the
     scene grows by ``1 + ε``); null without acceleration (constant velocity: the
     accelerometer then measures gravity only).

``unobservable`` lists every block and named degeneracy whose ``sigma`` exceeds its
typical magnitude (:data:`TYPICAL`, ``tilt`` 0.01 rad, ``scale`` 0.1), plus
``inverse_depth`` when landmarks are tracked but none could be triangulated (too
little parallax: standing still, pure rotation, points far away) — vision then
constrains nothing.  Frames that no visual factor touches (a frame without
observations) are listed in ``frames_without_vision``: only the IMU links them.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..lie import so3
from .problem import WindowData, WindowProblem, WindowState
from ..factors.state_layout import DX_BA, DX_P, DX_THETA, DX_V, FRAME_DIM, POSE_P, POSE_Q, SB_V

BLOCKS = ("position", "rotation", "velocity", "acc_bias", "gyro_bias")
#: typical magnitudes: a marginal standard deviation above these counts as undetermined
#: (units m, rad, m/s, m/s², rad/s; inverse_depth and scale relative, tilt rad)
TYPICAL = dict(position=0.1, rotation=0.01, velocity=0.1, acc_bias=0.1, gyro_bias=0.01, inverse_depth=0.5,
               tilt=0.01, scale=0.1)
NULL_TOL = 5e-15
SHARE = 0.1  # a block carrying this share of the unexplained null directions is named
NAMED = ("tilt", "scale")


@dataclasses.dataclass(frozen=True)
class ObservabilityReport:
    """Result of :func:`window_observability` (see the module docstring).

    * ``unobservable``: what the window's measurements cannot determine at all (null
      directions beyond the gauge): ``tilt``, ``scale``, block names of other null
      directions, ``inverse_depth`` when no tracked landmark has a depth;
    * ``undetermined``: names whose marginal standard deviation *with the prior*
      exceeds the typical magnitude (what the estimator does not know now);
    * ``sigma`` (with the prior), ``sigma_window`` (window data alone, gauge fixed):
      marginal standard deviations per name, physical units, ``inf`` where null;
    * ``gauge_curvature``: the 4 gauge directions' largest curvature / ``λ_max``
      (window data alone; ~1e-12 or less: null, as it must be); ``n_null``: null
      directions beyond them; ``weakest``: the 3 smallest eigenvalues beyond them,
      relative to ``λ_max`` (null: at most ``null_tol``);
    * ``n_frames``; ``n_landmarks`` (with measurements); ``n_landmarks_without_depth``
      (tracked, never triangulated); ``n_depth_undetermined`` (``σ(λ)/λ`` above typical);
    * ``frames_without_vision``: live slots no visual factor touches (IMU only);
    * ``typical``; ``messages``: one line per finding (``str(report)``).
    """

    unobservable: tuple
    undetermined: tuple
    sigma: dict
    sigma_window: dict
    gauge_curvature: float
    n_null: int
    weakest: tuple
    n_frames: int
    n_landmarks: int
    n_landmarks_without_depth: int
    n_depth_undetermined: int
    frames_without_vision: tuple
    typical: dict
    messages: tuple

    @property
    def gauge_null(self) -> bool:
        """The gauge directions are null in the window's data (as they must be)."""
        return bool(self.gauge_curvature <= 1e-9)

    def __str__(self) -> str:
        return "\n".join(self.messages)


@partial(jax.jit, static_argnames=("problem",))
def _hessian(problem: WindowProblem, x: WindowState, data: WindowData):
    """Dense ``H`` of the window (its assembled Schur system) and the active visual flags ``(M, F)``."""
    sys_, _ = problem.linearize(x, data)
    _, act = problem.visual_residuals(x, data)
    F, M, _ = data.capacity
    grid = jnp.zeros((M, F), bool).at[data.obs_landmark, data.obs_frame].max(act)
    return sys_.dense(), grid


def _rotation_direction(e, poses, sbs, gravity):
    """Frame tangents ``(n, 15)`` of a global rotation ``ε e`` of the world about the
    first frame, gravity held fixed (the accelerometer bias absorbs its change)."""
    out = np.zeros((poses.shape[0], FRAME_DIM))
    Rs = np.asarray(so3.to_matrix(jnp.asarray(poses[:, POSE_Q])))
    for k, (pose, sb, R) in enumerate(zip(poses, sbs, Rs)):
        out[k, DX_P] = np.cross(e, pose[POSE_P] - poses[0, POSE_P])
        out[k, DX_THETA] = R.T @ e
        out[k, DX_V] = np.cross(e, sb[SB_V])
        out[k, DX_BA] = R.T @ np.cross(e, gravity)
    return out


def named_directions(poses, sbs, inv_depth, n, lm_live, gravity) -> dict:
    """``{name: (dim, k)}`` directions over the full tangent ``[δx_0 … δx_{F−1}, δλ_0 … δλ_{M−1}]``:
    ``gauge`` (x, y, z, yaw), ``tilt`` (about world x, y), ``scale``; only the first
    ``n`` frames and the landmarks ``lm_live`` are non-zero (module docstring)."""
    F, M = poses.shape[0], inv_depth.shape[0]

    def full(frames, lam=None):
        v = np.zeros(FRAME_DIM * F + M)
        v[: FRAME_DIM * n] = frames.reshape(-1)
        if lam is not None:
            v[FRAME_DIM * F:] = np.where(lm_live, lam, 0.0)
        return v

    p, sb = poses[:n], sbs[:n]
    gauge = []
    for axis in np.eye(3):
        t = np.zeros((n, FRAME_DIM))
        t[:, DX_P] = axis
        gauge.append(full(t))
    gauge.append(full(_rotation_direction(np.array([0.0, 0.0, 1.0]), p, sb, gravity)))
    tilt = [full(_rotation_direction(e, p, sb, gravity)) for e in np.eye(3)[:2]]
    s = np.zeros((n, FRAME_DIM))
    s[:, DX_P] = p[:, POSE_P] - p[0, POSE_P]
    s[:, DX_V] = sb[:, SB_V]
    return dict(gauge=np.array(gauge).T, tilt=np.array(tilt).T, scale=full(s, -inv_depth)[:, None])


def _orthonormal(U, rtol=1e-10):
    """Orthonormal basis of the span of the columns of ``U``."""
    if U.shape[1] == 0:
        return U
    u, sv, _ = np.linalg.svd(U, full_matrices=False)
    return u[:, sv > rtol * max(sv.max(initial=0.0), 1e-300)]


def analyse(H, t, gauge, named, block, *, null_tol=NULL_TOL):
    """The eigen-analysis on arrays (host side, numpy), over the coordinates given.

    ``H (d, d)`` Hessian, ``t (d,)`` typical magnitudes, ``gauge (d, 4)`` and ``named``
    ``{name: (d, k)}`` directions in tangent units, ``block (d,)`` block names.  Returns
    a dict: ``gauge_curvature``; ``n_null`` (null directions beyond the gauge);
    ``weakest`` (the 3 smallest eigenvalues beyond the gauge, relative to ``λ_max``);
    ``null_named`` (named sets lying mostly, > 50 %, in the null space); ``null_blocks``
    (blocks carrying ≥ 10 % of the null directions the null named sets do not span);
    ``sigma`` ``(d,)`` marginal standard deviations in typical magnitudes (``inf``: a
    null direction touches the coordinate); ``sigma_named`` per name the largest over
    its directions of the marginal standard deviation of ``ε`` (``inf``: null).
    """
    Hs = t[:, None] * (0.5 * (H + H.T)) * t[None, :]
    lam_max = max(float(np.linalg.eigvalsh(Hs)[-1]), 1e-300)
    d = Hs.shape[0]
    G = _orthonormal(gauge / t[:, None])
    gauge_curv = float(np.linalg.eigvalsh(G.T @ Hs @ G)[-1] / lam_max) if G.shape[1] else 0.0
    C = np.linalg.svd(G, full_matrices=True)[0][:, G.shape[1]:] if G.shape[1] else np.eye(d)
    w, V = np.linalg.eigh(C.T @ Hs @ C)
    null = w <= null_tol * lam_max
    CV = C @ V
    N = CV[:, null]  # null directions beyond the gauge (orthonormal, scaled coordinates)
    inv = np.where(null, 0.0, 1.0 / np.where(null, 1.0, w))
    Sigma = (CV * inv) @ CV.T
    sigma = np.where(np.sum(N**2, axis=1) > 1e-6, np.inf, np.sqrt(np.maximum(np.diag(Sigma), 0.0)))
    sigma_named, null_named, spans = {}, [], []
    for name, D in named.items():
        U = D / t[:, None]
        worst, in_null = 0.0, 0.0
        for u in U.T:
            a = C @ (C.T @ (u / max(np.dot(u, u), 1e-300)))  # the component along u; the gauge carries none
            if not np.any(a):
                worst = np.nan  # the direction does not exist here (e.g. scale with one frame)
                break
            in_null = max(in_null, float(np.sum((N.T @ a) ** 2) / np.dot(a, a)))
            worst = np.inf if in_null > 1e-6 else max(worst, float(np.sqrt(max(a @ Sigma @ a, 0.0))))
        sigma_named[name] = worst
        if in_null > 0.5:
            null_named.append(name)
            spans.append(C @ (C.T @ U))
    rest = N
    if spans and N.shape[1]:
        Q = _orthonormal(np.concatenate(spans, axis=1))
        u, sv, _ = np.linalg.svd(N - Q @ (Q.T @ N), full_matrices=False)
        rest = u[:, sv > 0.5]  # null directions well outside the named span
    null_blocks = []
    if rest.shape[1]:
        energy = np.sum(rest**2, axis=1)
        for b in dict.fromkeys(block):
            if energy[block == b].sum() >= SHARE * energy.sum():
                null_blocks.append(str(b))
    return dict(gauge_curvature=gauge_curv, n_null=int(null.sum()), null_named=null_named, null_blocks=null_blocks,
                n_unexplained=int(rest.shape[1]), sigma=sigma, sigma_named=sigma_named,
                weakest=tuple(float(v) for v in w[:3] / lam_max))


def _sigmas(res, block, mags):
    """Per-name standard deviations in physical units from an :func:`analyse` result."""
    out = {}
    for b in BLOCKS:
        out[b] = float(res["sigma"][block == b].max() * mags[b])
    depth = res["sigma"][block == "inverse_depth"]
    out["inverse_depth"] = float(np.median(depth) * mags["inverse_depth"]) if depth.size else np.nan
    out.update({k: v * mags[k] for k, v in res["sigma_named"].items()})
    return out


def window_observability(est, *, typical: dict | None = None, null_tol: float = NULL_TOL) -> ObservabilityReport:
    """Analyse the current window of a :class:`jaxvio.vio.estimator.SlidingWindowEstimator`.

    ``typical`` overrides entries of :data:`TYPICAL`; ``null_tol`` is the eigenvalue
    threshold (relative to ``λ_max`` of ``Ĥ``) of a null direction: observed round-off
    is ≤ 2e-16, the weakest physical direction of the standard sequence's windows
    (tilt against accelerometer bias, ~1 s) 3e-13.
    """
    mags = dict(TYPICAL)
    for k, v in (typical or {}).items():
        if k not in TYPICAL:
            raise ValueError(f"typical: unknown name {k!r}; choose from {sorted(TYPICAL)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v) and v > 0):
            raise ValueError(f"typical[{k!r}] must be a finite number > 0, got {v!r}")
        mags[k] = float(v)
    if isinstance(null_tol, bool) or not isinstance(null_tol, (int, float)) or not 0 < null_tol < 1:
        raise ValueError(f"null_tol must be a number in (0, 1), got {null_tol!r}")
    if est.n < 2:
        raise ValueError("observability: the window holds a single frame; add a frame first")
    F, M, n = est.F, est.M, est.n
    x, data = est.state(), est.window_data()
    p = data.prior
    zero = dataclasses.replace(p, J=jnp.zeros_like(p.J), r=jnp.zeros_like(p.r))
    cached = {"prior_gram": None} if hasattr(data, "prior_gram") else {}  # J₀ᵀJ₀ cached for the solve
    H_win, act = (np.asarray(a) for a in _hessian(est.problem, x, dataclasses.replace(data, prior=zero, **cached)))
    H_all = np.asarray(_hessian(est.problem, x, data)[0])
    lms = est.landmarks
    lam = np.asarray(lms.inv_depth)
    has_info = act.any(axis=1)  # landmarks with at least one active visual factor
    idx = np.flatnonzero(np.concatenate([np.repeat(np.arange(F) < n, FRAME_DIM), has_info]))
    block = np.array([b for b in BLOCKS for _ in range(3)] * F + ["inverse_depth"] * M)[idx]
    t = np.concatenate([np.tile(np.repeat([mags[b] for b in BLOCKS], 3), F),
                        mags["inverse_depth"] * np.maximum(np.abs(lam), 1e-12)])[idx]
    # the directions at the point the window is linearized at (first estimates where FEJ holds them)
    at = est.problem.jacobian_point(x, data)
    dirs = named_directions(np.asarray(at.poses), np.asarray(at.speed_bias), lam, n, has_info, np.asarray(est.gravity))
    named = {k: dirs[k][idx] for k in NAMED}
    win = analyse(H_win[np.ix_(idx, idx)], t, dirs["gauge"][idx], named, block, null_tol=null_tol)
    # with the prior the gauge is fixed by it: no direction is projected out
    full = analyse(H_all[np.ix_(idx, idx)], t, np.zeros((idx.size, 0)), named, block, null_tol=null_tol)
    sigma_win, sigma = _sigmas(win, block, mags), _sigmas(full, block, mags)

    pending = int(np.sum(lms.live & ~lms.active))
    no_depth = bool(pending and not has_info.any())
    unobs = list(win["null_named"]) + [b for b in win["null_blocks"] if b not in win["null_named"]]
    if no_depth:
        unobs.append("inverse_depth")
    undetermined = [k for k, v in sigma.items() if not np.isnan(v) and v > mags[k]]
    if no_depth:
        undetermined.append("inverse_depth")
    n_depth_bad = int(np.sum(full["sigma"][block == "inverse_depth"] > 1.0))
    touched = act.any(axis=0)
    touched[np.unique(np.asarray(lms.host)[has_info])] = True
    no_vision = tuple(int(k) for k in range(n) if not touched[k])

    units = dict(position="m", rotation="rad", velocity="m/s", acc_bias="m/s^2", gyro_bias="rad/s",
                 inverse_depth="sigma/lambda, median", tilt="rad", scale="relative")
    g = win["gauge_curvature"]
    msgs = [f"window: {n} frames, {int(has_info.sum())} landmarks with measurements, {pending} tracked without a "
            "depth (too little parallax)",
            f"window data alone: gauge (x, y, z, yaw) {'null, as expected' if g <= 1e-9 else 'NOT null'} "
            f"(relative curvature {g:.0e}); {win['n_null']} further null direction(s) (weakest relative "
            f"eigenvalues {', '.join(f'{v:.0e}' for v in win['weakest'])}; null <= {null_tol:.0e})"
            + (f": {', '.join(unobs)}" if unobs else "")]
    msgs.append("marginal standard deviations: window data alone (gauge fixed) | with the prior")
    for k in sigma:
        if np.isnan(sigma[k]):
            continue
        flag = "UNDETERMINED" if k in undetermined else "ok"
        msgs.append(f"  {k:14s} {sigma_win[k]:10.3g} | {sigma[k]:10.3g}  [{units[k]}] (typical {mags[k]:g}) {flag}")
    if n_depth_bad:
        msgs.append(f"inverse depth: {n_depth_bad} landmark(s) with sigma(lambda)/lambda > {mags['inverse_depth']:g}")
    if no_depth:
        msgs.append("inverse depth: no tracked landmark could be triangulated; vision constrains nothing")
    if no_vision:
        msgs.append(f"frames without visual factors (IMU only): slots {list(no_vision)}")
    return ObservabilityReport(
        unobservable=tuple(sorted(dict.fromkeys(unobs))), undetermined=tuple(sorted(dict.fromkeys(undetermined))),
        sigma=sigma, sigma_window=sigma_win, gauge_curvature=g, n_null=win["n_null"], weakest=win["weakest"],
        n_frames=n,
        n_landmarks=int(has_info.sum()), n_landmarks_without_depth=pending, n_depth_undetermined=n_depth_bad,
        frames_without_vision=no_vision, typical=mags, messages=tuple(msgs))
