"""The sliding-window problem of seed eq. 19: prior + IMU + visual factors.

Variables (fixed capacity, masks for empty slots, so a moving window never
recompiles)::

    frames     x_k = [p, q, v, b_a, b_g]       k = 0 … F−1    (F = N + 1 slots)
    landmarks  λ_m (inverse depth in host)     m = 0 … M−1

Tangent layout: ``[δx_0 … δx_{F−1}, δλ_0 … δλ_{M−1}]`` with the 15-dim frame
tangent ``δx_k = [δp, δθ, δv, δb_a, δb_g]`` (``p + δp``, ``q ⊗ Exp(δθ)``, additive
rest), so the frame part is ``15F`` long.

Factor groups, each evaluated with one ``vmap``:

* **IMU** (slot ``k`` → ``k+1``, ``F−1`` of them): :func:`jaxvio.imu.residual`,
  whitened by the square-root information of the preintegrated covariance, plain L2.
* **visual** (landmark ``m`` seen in frame ``j`` ≠ its host, ``M·F`` slots):
  :func:`jaxvio.vision.residual`, whitened by ``sqrt_info`` (VINS-Mono: 460/1.5),
  robust kernel, first-order or with the Triggs correction (:func:`jaxvio.robust.weigh`).
* **prior** (marginalization): a linear factor ``r = r₀ + J₀ (x ⊟ x_lin)`` over the
  frame tangents.

Each group supplies its residual and its Jacobian (analytic, or ``jax.jacfwd`` of the
residual, chosen with ``WindowProblem.jacobians``); assembly sums
``J̃ᵀJ̃`` and ``−Jᵀρ'f`` into ``H_pp`` (frames, dense ``15F×15F``), ``H_pl`` (frames ×
landmarks) and the diagonal ``H_ll``.  :class:`SchurSystem` solves the damped normal
equations by eliminating the landmarks (1×1 blocks), a dense Cholesky of the reduced
``15F×15F`` system, and back-substitution.  The LM loop is
:func:`jaxvio.solver.lm.solve`, the same as for every other problem.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from . import imu as _imu
from . import pose as _pose
from . import robust as _robust
from . import so3
from . import vision as _vision

FRAME_DIM = 15


# ----------------------------------------------------------------------------- pytrees


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WindowState:
    """Estimated variables: ``poses (F, 7)``, ``speed_bias (F, 9)``, ``inv_depth (M,)``."""

    poses: jnp.ndarray
    speed_bias: jnp.ndarray
    inv_depth: jnp.ndarray


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Prior:
    """Linear prior ``r = r₀ + J₀ (x ⊟ x_lin)`` over the frame tangents.

    ``J`` is ``(15F, 15F)`` (rows beyond the prior's rank are zero), ``r`` ``(15F,)``;
    ``poses_lin``, ``speed_bias_lin`` the linearization point.
    """

    J: jnp.ndarray
    r: jnp.ndarray
    poses_lin: jnp.ndarray
    speed_bias_lin: jnp.ndarray


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WindowData:
    """Measurements and masks of one window (fixed shapes)."""

    frame_mask: jnp.ndarray  # (F,) bool
    imu_pre: object  # Preintegrated stacked over F−1 segments (slot k → k+1)
    imu_sqrt_info: jnp.ndarray  # (F−1, 15, 15)
    imu_mask: jnp.ndarray  # (F−1,) bool
    host: jnp.ndarray  # (M,) int32 host slot of each landmark
    uv_host: jnp.ndarray  # (M, 2) normalized coordinates in the host
    lm_mask: jnp.ndarray  # (M,) bool
    obs_uv: jnp.ndarray  # (M, F, 2) normalized coordinates in frame j
    obs_mask: jnp.ndarray  # (M, F) bool (host entries ignored)
    T_bc: jnp.ndarray  # (7,)
    gravity: jnp.ndarray  # (3,)
    vis_sqrt_info: jnp.ndarray  # scalar
    prior: Prior
    # J₀ᵀJ₀ of the prior, loop-invariant: filled once per solve by :func:`with_prior_gram`
    # (leave None; then every linearization forms it)
    prior_gram: jnp.ndarray | None = None


def with_prior_gram(data: WindowData) -> WindowData:
    """``data`` with ``prior_gram = J₀ᵀJ₀`` (an ``n³`` product that does not change during a
    solve; the solve calls this once, before its loop, instead of once per linearization)."""
    return dataclasses.replace(data, prior_gram=data.prior.J.T @ data.prior.J)


def check_window(x: WindowState, data: WindowData) -> None:
    """Validate a window at the Python boundary; raises ``ValueError`` saying what to fix.

    Checks the shapes against the capacity ``F, M``; finiteness of the state, of the
    observations that are used and of the IMU whitening; unit quaternions; host slots
    in ``[0, F)`` and on live frames; observations only of live frames (an observation
    in an empty slot has no pose to be compared with); positive inverse depths for the
    active landmarks (a point at or behind its host camera cannot be parametrized).
    A window without visual factors is valid (IMU and prior only).

    Also: JAX's 64-bit mode must be on, every floating array float64 (the solve runs
    in the dtype it is given, so float32 is refused rather than silently used), the
    masks boolean and ``host`` integer; ``T_bc`` a pose with a unit quaternion,
    ``gravity`` finite, ``vis_sqrt_info`` a finite positive scalar, the prior's
    linearization point finite with unit quaternions on live frames.
    """
    from . import validate as _validate

    _validate.require_x64("solve_window")
    p = data.prior
    floats = {"poses": x.poses, "speed_bias": x.speed_bias, "inv_depth": x.inv_depth, "obs_uv": data.obs_uv,
              "uv_host": data.uv_host, "imu_sqrt_info": data.imu_sqrt_info, "T_bc": data.T_bc,
              "gravity": data.gravity, "vis_sqrt_info": data.vis_sqrt_info, "prior.J": p.J, "prior.r": p.r,
              "prior.poses_lin": p.poses_lin, "prior.speed_bias_lin": p.speed_bias_lin}
    floats.update({f"imu_pre leaf {i}": a for i, a in enumerate(jax.tree_util.tree_leaves(data.imu_pre))
                   if np.asarray(a).dtype.kind in "fc"})
    for name, a in floats.items():
        dt = np.asarray(a).dtype
        if dt != np.float64:
            raise ValueError(f"window: {name} has dtype {dt}; the window solve runs in float64, so build the window "
                             "from float64 arrays (np.asarray(a, np.float64))")
    for name, a in (("frame_mask", data.frame_mask), ("lm_mask", data.lm_mask), ("obs_mask", data.obs_mask),
                    ("imu_mask", data.imu_mask), ("host", data.host)):
        kinds = "iu" if name == "host" else "b"
        if np.asarray(a).dtype.kind not in kinds:
            raise ValueError(f"window: {name} must be {'an integer' if name == 'host' else 'a boolean'} array, "
                             f"got dtype {np.asarray(a).dtype}")
    poses, sb, lam = (np.asarray(a) for a in (x.poses, x.speed_bias, x.inv_depth))
    F, M = poses.shape[0], lam.shape[0]
    fm, lm = np.asarray(data.frame_mask, bool), np.asarray(data.lm_mask, bool)
    obs, uv = np.asarray(data.obs_mask, bool), np.asarray(data.obs_uv)
    host = np.asarray(data.host)
    want = {"poses": (poses.shape, (F, 7)), "speed_bias": (sb.shape, (F, 9)), "frame_mask": (fm.shape, (F,)),
            "lm_mask": (lm.shape, (M,)), "host": (host.shape, (M,)), "obs_mask": (obs.shape, (M, F)),
            "obs_uv": (uv.shape, (M, F, 2)), "uv_host": (np.shape(data.uv_host), (M, 2)),
            "imu_mask": (np.shape(data.imu_mask), (F - 1,)), "imu_sqrt_info": (np.shape(data.imu_sqrt_info), (F - 1, 15, 15)),
            "prior.J": (np.shape(p.J), (FRAME_DIM * F, FRAME_DIM * F)),
            "prior.r": (np.shape(p.r), (FRAME_DIM * F,)), "prior.poses_lin": (np.shape(p.poses_lin), (F, 7)),
            "prior.speed_bias_lin": (np.shape(p.speed_bias_lin), (F, 9)),
            "T_bc": (np.shape(data.T_bc), (7,)), "gravity": (np.shape(data.gravity), (3,)),
            "vis_sqrt_info": (np.shape(data.vis_sqrt_info), ())}
    for name, (got, exp) in want.items():
        if tuple(got) != exp:
            raise ValueError(f"window: {name} has shape {tuple(got)}, expected {exp} for {F} frame and {M} landmark slots")
    T_bc, vis = np.asarray(data.T_bc), float(data.vis_sqrt_info)
    if not (np.all(np.isfinite(T_bc)) and abs(np.linalg.norm(T_bc[3:]) - 1.0) <= 1e-6):
        raise ValueError(f"window: T_bc must be a finite pose [p, q] with a unit quaternion, got {T_bc}")
    if not np.all(np.isfinite(np.asarray(data.gravity))):
        raise ValueError(f"window: gravity must be finite, got {np.asarray(data.gravity)}")
    if not (np.isfinite(vis) and vis > 0):
        raise ValueError(f"window: vis_sqrt_info must be a finite number > 0, got {vis}")
    live = fm.copy()
    lin_p, lin_sb = np.asarray(p.poses_lin)[live], np.asarray(p.speed_bias_lin)[live]
    if not (np.all(np.isfinite(lin_p)) and np.all(np.isfinite(lin_sb))
            and np.all(np.abs(np.linalg.norm(lin_p[:, 3:], axis=1) - 1.0) <= 1e-6)):
        raise ValueError("window: the prior's linearization point (prior.poses_lin, prior.speed_bias_lin) must be "
                         "finite with unit quaternions on live frames")
    if not np.all(np.isfinite(poses[live])) or not np.all(np.isfinite(sb[live])):
        raise ValueError("window: the state of a live frame is not finite")
    qn = np.linalg.norm(poses[live, 3:], axis=1)
    if np.any(np.abs(qn - 1.0) > 1e-6):
        raise ValueError(f"window: pose quaternions must have unit norm (got norms {qn[np.abs(qn - 1) > 1e-6][:3]}); "
                         "normalize them")
    if np.any((host < 0) | (host >= F)):
        raise ValueError(f"window: host slots must lie in [0, {F}), got {host[(host < 0) | (host >= F)][:5]}")
    bad_host = lm & ~fm[np.clip(host, 0, F - 1)]
    if bad_host.any():
        raise ValueError(f"window: landmarks {np.flatnonzero(bad_host)[:5]} are hosted in empty frame slots")
    used = obs & lm[:, None]
    unknown = used & ~fm[None, :]
    if unknown.any():
        m, j = np.argwhere(unknown)[0]
        raise ValueError(f"window: landmark {m} is observed in frame slot {j}, which holds no frame "
                         f"({int(unknown.sum())} such observations); clear obs_mask there")
    if not np.all(np.isfinite(uv[used])) or not np.all(np.isfinite(np.asarray(data.uv_host)[lm])):
        raise ValueError("window: observations (obs_uv / uv_host) of active landmarks must be finite")
    bad_lam = lm & ~(np.isfinite(lam) & (lam > 0))
    if bad_lam.any():
        raise ValueError(f"window: active landmarks need a finite, positive inverse depth; slots "
                         f"{np.flatnonzero(bad_lam)[:5]} have {lam[bad_lam][:5]}")
    if not np.all(np.isfinite(np.asarray(data.imu_sqrt_info)[np.asarray(data.imu_mask, bool)])):
        raise ValueError("window: IMU square-root information is not finite (degenerate preintegration covariance?)")
    if not (np.all(np.isfinite(np.asarray(data.prior.J))) and np.all(np.isfinite(np.asarray(data.prior.r)))):
        raise ValueError("window: the prior (J0, r0) is not finite")


# ----------------------------------------------------------------------------- manifold


def frame_plus(pose, sb, d):
    """``x_k ⊞ δx_k`` for one frame."""
    return _pose.plus(pose, d[:6]), sb + d[6:]


def frame_minus(pose, sb, pose0, sb0):
    """``x ⊟ x₀`` (15,) so that ``x₀ ⊞ (x ⊟ x₀) = x``."""
    return jnp.concatenate([pose[:3] - pose0[:3], so3.minus(pose[3:], pose0[3:]), sb - sb0])


# ----------------------------------------------------------------------------- Schur system


# The Schur system now lives in jaxvio.solver.schur (it serves the window's 1x1
# inverse-depth blocks and bundle adjustment's 3x3 point blocks); re-exported here.
from .solver.schur import LeadingRowsCross, SchurSystem  # noqa: E402,F401


# ----------------------------------------------------------------------------- the problem


@dataclasses.dataclass(frozen=True)
class WindowProblem:
    """Static description of the window problem (hashable: it keys the jit cache).

    ``jacobians``: ``"analytic"`` (hand-derived, default) or ``"autodiff"``
    (``jax.jacfwd`` of each factor's residual through its retraction).
    ``robust_mode``: ``"first_order"`` (``W = ρ'I``, default) or ``"triggs"``
    (:func:`jaxvio.robust.weigh`).  Cauchy has ``ρ'' < 0`` everywhere; Ceres then
    weights first-order too (its ``Corrector`` drops the second-order term when
    ``ρ'' ≤ 0``).  The clipped Triggs model is flat along ``f`` wherever
    ``ρ' + 2ρ''s < 0`` (about half of the visual residuals of a window here), so
    near-Gauss-Newton steps from a warm start (small ``τ``) are rejected.
    """

    kernel: object = _robust.Cauchy(1.0)
    robust_mode: str = _robust.FIRST_ORDER
    jacobians: str = "analytic"

    # ---- manifold ----------------------------------------------------------------
    def retract(self, x: WindowState, dx):
        F = x.poses.shape[0]
        dfr = dx[: FRAME_DIM * F].reshape(F, FRAME_DIM)
        poses, sbs = jax.vmap(frame_plus)(x.poses, x.speed_bias, dfr)
        return WindowState(poses, sbs, x.inv_depth + dx[FRAME_DIM * F :])

    @staticmethod
    def norm(x: WindowState):
        return jnp.sqrt(jnp.sum(x.poses**2) + jnp.sum(x.speed_bias**2) + jnp.sum(x.inv_depth**2))

    # ---- factor residuals (whitened) ------------------------------------------------
    @staticmethod
    def imu_residuals(x: WindowState, data: WindowData):
        """``(F−1, 15)`` whitened IMU residuals (masked ones zero)."""

        def one(pi, sbi, pj, sbj, pre, L):
            return L @ _imu.residual(pi, sbi, pj, sbj, pre, data.gravity)

        r = jax.vmap(one)(x.poses[:-1], x.speed_bias[:-1], x.poses[1:], x.speed_bias[1:], data.imu_pre,
                          data.imu_sqrt_info)
        return jnp.where(data.imu_mask[:, None], r, 0.0)

    @staticmethod
    def _visual_inputs(x: WindowState, data: WindowData):
        M, F = data.obs_mask.shape
        host = jnp.repeat(data.host, F)
        target = jnp.tile(jnp.arange(F), M)
        lm = jnp.repeat(jnp.arange(M), F)
        active = (
            data.obs_mask.reshape(-1) & data.lm_mask[lm] & (target != host) & data.frame_mask[target]
            & data.frame_mask[host]
        )
        return host, target, lm, active

    def visual_residuals(self, x: WindowState, data: WindowData):
        """``(M·F, 2)`` whitened reprojection residuals and their active flags."""
        host, target, lm, active = self._visual_inputs(x, data)
        uv_j = data.obs_uv.reshape(-1, 2)

        def one(h, t, m, uvj):
            return _vision.residual_and_valid(x.poses[h], x.poses[t], data.T_bc, x.inv_depth[m], data.uv_host[m], uvj)

        r, valid = jax.vmap(one)(host, target, lm, uv_j)
        active = active & valid
        return jnp.where(active[:, None], data.vis_sqrt_info * r, 0.0), active

    @staticmethod
    def prior_residual(x: WindowState, data: WindowData):
        p = data.prior
        d = jax.vmap(frame_minus)(x.poses, x.speed_bias, p.poses_lin, p.speed_bias_lin).reshape(-1)
        return p.r + p.J @ d

    # ---- cost -------------------------------------------------------------------------
    def cost_terms(self, x: WindowState, data: WindowData):
        """``(prior, imu, visual)`` parts of ``F(x) = ½ Σ ρ(s)``."""
        r_imu = self.imu_residuals(x, data)
        r_vis, active = self.visual_residuals(x, data)
        rho = jax.vmap(lambda f: self.kernel(jnp.dot(f, f))[0])(r_vis)
        r_p = self.prior_residual(x, data)
        return 0.5 * jnp.dot(r_p, r_p), 0.5 * jnp.sum(r_imu**2), 0.5 * jnp.sum(jnp.where(active, rho, 0.0))

    def cost(self, x: WindowState, data: WindowData):
        a, b, c = self.cost_terms(x, data)
        return a + b + c

    # ---- Jacobians --------------------------------------------------------------------
    def _imu_jacobians(self, x, data):
        """Whitened ``(F−1, 15, 30)`` Jacobians w.r.t. ``[δx_k, δx_{k+1}]``."""

        def analytic(pi, sbi, pj, sbj, pre):
            Ji, Jsi, Jj, Jsj = _imu.jacobians(pi, sbi, pj, sbj, pre, data.gravity)
            return jnp.concatenate([Ji, Jsi, Jj, Jsj], axis=1)

        def autodiff(pi, sbi, pj, sbj, pre):
            def r(d):
                a, sa = frame_plus(pi, sbi, d[:15])
                b, sb_ = frame_plus(pj, sbj, d[15:])
                return _imu.residual(a, sa, b, sb_, pre, data.gravity)

            return jax.jacfwd(r)(jnp.zeros(30))

        f = analytic if self.jacobians == "analytic" else autodiff
        J = jax.vmap(f)(x.poses[:-1], x.speed_bias[:-1], x.poses[1:], x.speed_bias[1:], data.imu_pre)
        J = jnp.einsum("kij,kjn->kin", data.imu_sqrt_info, J)
        return jnp.where(data.imu_mask[:, None, None], J, 0.0)

    def _visual_jacobians(self, x, data, host, target, lm):
        """Whitened ``(M·F, 2, 13)`` Jacobians w.r.t. ``[δpose_host, δpose_target, δλ]``."""
        uv_j = data.obs_uv.reshape(-1, 2)

        def analytic(h, t, m, uvj):
            Ji, Jj, _, Jl = _vision.jacobians(x.poses[h], x.poses[t], data.T_bc, x.inv_depth[m], data.uv_host[m], uvj)
            return jnp.concatenate([Ji, Jj, Jl], axis=1)

        def autodiff(h, t, m, uvj):
            def r(d):
                return _vision.residual(_pose.plus(x.poses[h], d[:6]), _pose.plus(x.poses[t], d[6:12]), data.T_bc,
                                        x.inv_depth[m] + d[12], data.uv_host[m], uvj)

            return jax.jacfwd(r)(jnp.zeros(13))

        f = analytic if self.jacobians == "analytic" else autodiff
        return data.vis_sqrt_info * jax.vmap(f)(host, target, lm, uv_j)

    @staticmethod
    def prior_tangent_blocks(x: WindowState, data: WindowData):
        """``(F, 15, 15)`` diagonal blocks of ``D = ∂(x ⊞ δ ⊟ x_lin)/∂δ`` at ``δ = 0``.

        Per frame ``D_k = blockdiag(I₃, J_r⁻¹(φ_k), I₉)`` with ``φ_k = Log(q_lin,k* ⊗ q_k)``:
        ``Log(Exp(φ) Exp(δθ)) ≈ φ + J_r⁻¹(φ) δθ``; position, velocity and biases are additive.
        """
        phi = jax.vmap(so3.minus)(x.poses[:, 3:], data.prior.poses_lin[:, 3:])
        F = x.poses.shape[0]
        return jnp.tile(jnp.eye(FRAME_DIM), (F, 1, 1)).at[:, 3:6, 3:6].set(jax.vmap(so3.right_jacobian_inv)(phi))

    def prior_jacobian(self, x: WindowState, data: WindowData):
        """``(15F, 15F)`` Jacobian of the prior residual w.r.t. the frame tangents: ``J₀ D``
        (:meth:`prior_tangent_blocks`), frame by frame; checked against ``jax.jacfwd`` in the tests."""
        F = x.poses.shape[0]
        J0 = data.prior.J.reshape(-1, F, FRAME_DIM)
        D = self.prior_tangent_blocks(x, data)
        return jnp.einsum("rfi,fij->rfj", J0, D).reshape(J0.shape[0], F * FRAME_DIM)

    # ---- assembly -----------------------------------------------------------------------
    def linearize(self, x: WindowState, data: WindowData):
        """``(SchurSystem, cost)`` at ``x``: every factor's residual and Jacobian, then :meth:`assemble`."""
        host, target, lm, _ = self._visual_inputs(x, data)
        r_vis, active = self.visual_residuals(x, data)
        return self.assemble(
            x, data, self.imu_residuals(x, data), self._imu_jacobians(x, data), r_vis, active,
            self._visual_jacobians(x, data, host, target, lm), self.prior_residual(x, data),
            self.prior_jacobian(x, data))

    def assemble(self, x, data, r_imu, J_imu, r_vis, active, J_vis, r_pr, J_pr):
        """Sum whitened residuals and Jacobians into the block normal equations
        ``H = Σ J̃ᵀJ̃``, ``b = −Σ Jᵀρ'f`` (seed eq. 19), block by block."""
        F, M = x.poses.shape[0], x.inv_depth.shape[0]
        n_p = FRAME_DIM * F
        H_pp = jnp.zeros((n_p, n_p))
        h_ll = jnp.zeros(M)
        b_p = jnp.zeros(n_p)
        b_l = jnp.zeros(M)

        # IMU: slots k, k+1 occupy the contiguous indices 15k … 15k+29
        idx = FRAME_DIM * jnp.arange(F - 1)[:, None] + jnp.arange(2 * FRAME_DIM)[None, :]
        H_pp = H_pp.at[idx[:, :, None], idx[:, None, :]].add(jnp.einsum("kri,krj->kij", J_imu, J_imu))
        b_p = b_p.at[idx].add(-jnp.einsum("kri,kr->ki", J_imu, r_imu))

        # visual: robust-weighted.  Factor slot (m, t) is landmark m seen in frame t
        # (``_visual_inputs``), so the target-frame sums are plain reductions over m and
        # only the host needs a one-hot map E[m, h] = [host_m = h]: no scatter-adds.
        J_vis = jnp.where(active[:, None, None], J_vis, 0.0)
        rho, Jt, rf = jax.vmap(lambda f, J: _robust.weigh(self.kernel, f, J, self.robust_mode))(r_vis, J_vis)
        E = jax.nn.one_hot(data.host, F, dtype=Jt.dtype)  # (M, F)
        Jt = Jt.reshape(M, F, 2, 13)
        Jh, Jg, Jl = Jt[..., :6], Jt[..., 6:12], Jt[..., 12]  # host pose, target pose, λ
        J0 = J_vis.reshape(M, F, 2, 13)
        rf = rf.reshape(M, F, 2)
        # H_pp pose blocks (a, b) of frames, 6×6 each: host-host, target-target, host-target
        diag = jnp.einsum("mh,mij->hij", E, jnp.einsum("mtri,mtrj->mij", Jh, Jh)) + jnp.einsum("mtri,mtrj->tij", Jg, Jg)
        Hvv = jnp.einsum("ab,aij->aibj", jnp.eye(F, dtype=Jt.dtype), diag)
        Hht = jnp.einsum("mh,mtij->hitj", E, jnp.einsum("mtri,mtrj->mtij", Jh, Jg))
        Hvv = Hvv + Hht + jnp.transpose(Hht, (2, 3, 0, 1))
        H_pp = H_pp.reshape(F, FRAME_DIM, F, FRAME_DIM).at[:, :6, :, :6].add(Hvv).reshape(n_p, n_p)
        # H_pl: frame rows × landmark columns, through the host and through each target
        Hpl = (jnp.einsum("mh,mi->him", E, jnp.einsum("mtri,mtr->mi", Jh, Jl))
               + jnp.einsum("mtri,mtr->tim", Jg, Jl))
        H_pl = LeadingRowsCross(Hpl)  # (F, 6, M): velocity and bias rows are zero
        h_ll = jnp.einsum("mtr,mtr->m", Jl, Jl)
        bv = -(jnp.einsum("mh,mi->hi", E, jnp.einsum("mtri,mtr->mi", J0[..., :6], rf))
               + jnp.einsum("mtri,mtr->ti", J0[..., 6:12], rf))
        b_p = b_p.reshape(F, FRAME_DIM).at[:, :6].add(bv).reshape(n_p)
        b_l = -jnp.einsum("mtr,mtr->m", J0[..., 12], rf)

        # prior: J_pr = J₀ D (prior_jacobian), so J_prᵀJ_pr = Dᵀ (J₀ᵀJ₀) D with D block-diagonal
        if data.prior_gram is None:
            H_pp = H_pp + J_pr.T @ J_pr
        else:
            D = self.prior_tangent_blocks(x, data)
            G = data.prior_gram.reshape(F, FRAME_DIM, F, FRAME_DIM)
            H_pp = H_pp + jnp.einsum("aki,akbl,blj->aibj", D, G, D).reshape(n_p, n_p)
        b_p = b_p - J_pr.T @ r_pr

        # empty frame slots and landmarks without measurements: identity, zero gradient
        empty_frame = jnp.repeat(~data.frame_mask, FRAME_DIM)
        H_pp = H_pp + jnp.diag(jnp.where(empty_frame, 1.0, 0.0))
        h_ll = jnp.where(h_ll > 0, h_ll, 1.0)
        cost = 0.5 * (jnp.dot(r_pr, r_pr) + jnp.sum(r_imu**2) + jnp.sum(jnp.where(active, rho, 0.0)))
        return SchurSystem(H_pp, H_pl, h_ll, jnp.concatenate([b_p, b_l])), cost
