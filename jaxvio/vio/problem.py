"""The sliding-window problem of seed eq. 19: prior + IMU + visual factors, as factor groups.

Variables (fixed capacity, masks for empty slots, so a moving window never
recompiles)::

    frames     x_k = [p, q, v, b_a, b_g]       k = 0 … F−1    (F = N + 1 slots)
    landmarks  λ_m (inverse depth in host)     m = 0 … M−1

Tangent layout: ``[δx_0 … δx_{F−1}, δλ_0 … δλ_{M−1}]`` with the 15-dim frame
tangent ``δx_k = [δp, δθ, δv, δb_a, δb_g]`` (``p + δp``, ``q ⊗ Exp(δθ)``, additive
rest), so the frame part is ``15F`` long.

The factors are :class:`~jaxvio.solver.factor_group.FactorGroup` s, summed by the one
assembly engine (:func:`jaxvio.solver.assembly.schur_system`):

* **IMU** (slot ``k`` → ``k+1``, ``F−1`` of them, :data:`IMU_FACTOR`):
  :func:`jaxvio.factors.imu.residual`, whitened by the square-root information of the
  preintegrated covariance, plain L2.
* **visual** (:meth:`WindowProblem.visual_factor`): a compacted list of ``K``
  observations, entry ``k`` = (landmark slot, target frame slot, normalized ``uv``) with
  a mask; the host slot is the landmark's.  :func:`jaxvio.factors.vision.residual_in_frames`
  from each frame's ``T_wc`` (computed once per frame), whitened by ``vis_sqrt_info``
  (VINS-Mono: 460/1.5), robust kernel, first-order or with the Triggs correction.
* **user groups** (``WindowData.factors``): any further factor groups over the same
  variables (a position or zero-velocity factor: ``docs/factor_groups.md``).
* **prior** (marginalization): a linear factor ``r = r₀ + J₀ (x ⊟ x_lin)`` over the
  frame tangents, a dense term of the assembly.

:class:`~jaxvio.solver.schur.SchurSystem` solves the damped normal equations by
eliminating the landmarks (1×1 blocks), a dense Cholesky of the reduced ``15F×15F``
system, and back-substitution.  The LM loop is :func:`jaxvio.solver.lm.solve`, the same as for
every other problem.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from ..lie import pose as _pose
from ..solver import robust as _robust
from ..lie import so3
from ..factors import imu as _imu_factor
from ..factors import vision as _vision
from ..solver import assembly as _assembly
from ..solver import factor_group as _fg
from ..solver.factor_group import Factor, FactorGroup, Var
from .prior import Prior
from ..factors.state_layout import DX_P, DX_POSE, DX_SPEED_BIAS, DX_THETA, FRAME_DIM, POSE_DIM, POSE_P, POSE_Q, SPEED_BIAS_DIM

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
class WindowData:
    """Measurements and masks of one window (fixed shapes: F frame slots, M landmark
    slots, K observation entries).

    Observations are a compacted list: entry ``k`` is landmark slot ``obs_landmark[k]``
    seen in frame slot ``obs_frame[k]`` at normalized ``obs_uv[k]``; ``obs_mask[k]`` is
    false for unused capacity.  A landmark's host observation is ``uv_host`` in slot
    ``host``; an entry whose frame is the host is ignored.  Build one from raw
    measurements with :func:`jaxvio.vio.window_builder.build_window`.
    """

    frame_mask: jnp.ndarray  # (F,) bool
    imu_pre: object  # Preintegrated stacked over F−1 segments (slot k → k+1)
    imu_sqrt_info: jnp.ndarray  # (F−1, 15, 15)
    imu_mask: jnp.ndarray  # (F−1,) bool
    host: jnp.ndarray  # (M,) int32 host slot of each landmark
    uv_host: jnp.ndarray  # (M, 2) normalized coordinates in the host
    lm_mask: jnp.ndarray  # (M,) bool
    obs_landmark: jnp.ndarray  # (K,) int32 landmark slot of each observation
    obs_frame: jnp.ndarray  # (K,) int32 frame slot (the target) of each observation
    obs_uv: jnp.ndarray  # (K, 2) normalized coordinates in that frame
    obs_mask: jnp.ndarray  # (K,) bool
    T_bc: jnp.ndarray  # (7,)
    gravity: jnp.ndarray  # (3,)
    vis_sqrt_info: jnp.ndarray  # scalar
    prior: Prior
    # J₀ᵀJ₀ of the prior, loop-invariant: filled once per solve by :func:`with_prior_gram`
    # (leave None; then every linearization forms it)
    prior_gram: jnp.ndarray | None = None
    # further factor groups over the window's variables (FactorGroup pytrees)
    factors: tuple = ()

    @property
    def capacity(self) -> tuple[int, int, int]:
        """``(F, M, K)``: frame, landmark and observation slots."""
        return int(self.frame_mask.shape[0]), int(self.lm_mask.shape[0]), int(self.obs_mask.shape[0])


def with_prior_gram(data: WindowData) -> WindowData:
    """``data`` with ``prior_gram = J₀ᵀJ₀`` (an ``n³`` product that does not change during a
    solve; the solve calls this once, before its loop, instead of once per linearization)."""
    return dataclasses.replace(data, prior_gram=data.prior.J.T @ data.prior.J)


# ----------------------------------------------------------------------------- manifold


def frame_plus(pose, sb, d):
    """``x_k ⊞ δx_k`` for one frame."""
    return _pose.plus(pose, d[DX_POSE]), sb + d[DX_SPEED_BIAS]


def frame_minus(pose, sb, pose0, sb0):
    """``x ⊟ x₀`` (..., 15) so that ``x₀ ⊞ (x ⊟ x₀) = x``: ``[p − p₀, Log(q₀* ⊗ q), sb − sb₀]``
    for poses (..., 7) and speed-biases (..., 9) with any batch axes (frames)."""
    return jnp.concatenate([pose[..., POSE_P] - pose0[..., POSE_P], so3.minus(pose[..., POSE_Q], pose0[..., POSE_Q]),
                            sb - sb0], axis=-1)


# ----------------------------------------------------------------------------- the factors

#: Variables of the window: a frame's pose (tangent coordinates 0-5 of its block), its
#: speed-bias (6-14), a landmark's inverse depth.
POSE = Var("poses", "p", DX_POSE.start, POSE_DIM, _pose.plus)
SPEED_BIAS = Var("speed_bias", "p", DX_SPEED_BIAS.start, SPEED_BIAS_DIM)
INV_DEPTH = Var("inv_depth", "l", 0, 1)
#: A pose seen through the camera: the factor receives :func:`jaxvio.factors.vision.camera_frame`
#: (``T_wb`` and ``T_wc = T_wb T_bc``), computed once per frame.
CAMERA_POSE = Var("poses", "p", DX_POSE.start, POSE_DIM, _pose.plus, prepare=_vision.camera_frame)


def _imu_residual(v, z, c):
    return _imu_factor.residual(v[0], v[1], v[2], v[3], z[0], c[0])


def _imu_jacobian(v, z, c):
    return _imu_factor.jacobians(v[0], v[1], v[2], v[3], z[0], c[0])


#: IMU factor between frames k and k+1: :func:`jaxvio.factors.imu.residual` (seed eqs. 33, 77-87).
IMU_FACTOR = Factor("imu", _imu_residual, (POSE, SPEED_BIAS, POSE, SPEED_BIAS), (0, 0, 1, 1), _imu_jacobian)


def _vis_residual(v, z, c):
    return _vision.residual_in_frames(v[0], v[1], v[2], z[0], z[1])


def _vis_jacobian(v, z, c):
    return _vision.jacobians_in_frames(v[0], v[1], v[2], z[0], z[1])


def _vis_valid(v, z, c):
    return _vision.valid_in_frames(v[0], v[1], v[2], z[0])


def visual_factor(kernel=_robust.Cauchy(1.0), robust_mode: str = _robust.FIRST_ORDER) -> Factor:
    """The inverse-depth reprojection factor (host pose, target pose, λ; seed eqs. 21-24, 60-76)."""
    return Factor("visual", _vis_residual, (CAMERA_POSE, CAMERA_POSE, INV_DEPTH), (0, 1, 2), _vis_jacobian,
                  _vis_valid, kernel, robust_mode)


# ----------------------------------------------------------------------------- the problem


@dataclasses.dataclass(frozen=True)
class _PriorTerm:
    """The marginalization prior as a dense term of the assembly."""

    problem: "WindowProblem"
    data: WindowData

    def cost(self, x):
        r = self.problem.prior_residual(x, self.data)
        return 0.5 * jnp.dot(r, r)

    def normal_equations(self, x):
        """``(JᵀJ, −Jᵀr, ½‖r‖²)`` with ``J = J₀ D``.

        ``D = blockdiag(I₃, J_r⁻¹(φ_k), I₉)`` per frame (:meth:`WindowProblem.prior_tangent_blocks`)
        changes only the rotation columns, so ``J₀ D`` rescales those (3 of every 15) and
        ``JᵀJ = Dᵀ(J₀ᵀJ₀)D`` rescales the rotation rows and columns of the gram, when given.
        With first-estimate Jacobians ``J = J₀`` (``D`` at ``x_lin`` is the identity).
        """
        d, prob = self.data, self.problem
        r = prob.prior_residual(x, d)
        if prob.fej:
            H = d.prior.J.T @ d.prior.J if d.prior_gram is None else d.prior_gram
            return H, -(r @ d.prior.J), 0.5 * jnp.dot(r, r)
        Jr_inv = prob.prior_rotation_blocks(x, d)  # (F, 3, 3)
        if d.prior_gram is None:
            J = _scale_rotation_columns(d.prior.J, Jr_inv)
            H = J.T @ J
        else:
            H = _scale_rotation_rows(_scale_rotation_columns(d.prior_gram, Jr_inv), Jr_inv)
        g = _scale_rotation_columns((r @ d.prior.J)[None], Jr_inv)[0]  # (J₀ᵀr)ᵀ D: a vector, not J₀ D
        return H, -g, 0.5 * jnp.dot(r, r)


def _scale_rotation_rows(A, Jr_inv):
    """``Dᵀ A`` for the ``D`` of :func:`_scale_rotation_columns`: rows 3-5 of each frame
    block become ``Jr_inv[k]ᵀ A[3:6]``.  Written elementwise (three products per entry)
    into a new array: one pass, where an ``.at[].set`` on the loop-invariant gram costs
    XLA a copy of it first."""
    F = Jr_inv.shape[0]
    A = A.reshape(F, FRAME_DIM, A.shape[1])
    rot = [sum(Jr_inv[:, j, i, None] * A[:, DX_THETA.start + j] for j in range(3)) for i in range(3)]
    out = jnp.concatenate([A[:, DX_P], jnp.stack(rot, axis=1), A[:, DX_THETA.stop:]], axis=1)
    return out.reshape(F * FRAME_DIM, -1)


def _scale_rotation_columns(A, Jr_inv):
    """``A D`` for ``D = blockdiag(I₃, Jr_inv[k], I₉)`` over the frames: columns 3-5 of each
    15-column frame block right-multiplied by ``Jr_inv[k]`` (elementwise, as above)."""
    F = Jr_inv.shape[0]
    A = A.reshape(A.shape[0], F, FRAME_DIM)
    rot = [sum(A[:, :, DX_THETA.start + j] * Jr_inv[None, :, j, i] for j in range(3)) for i in range(3)]
    out = jnp.concatenate([A[:, :, DX_P], jnp.stack(rot, axis=2), A[:, :, DX_THETA.stop:]], axis=2)
    return out.reshape(A.shape[0], -1)


@dataclasses.dataclass(frozen=True)
class WindowProblem:
    """Static description of the window problem (hashable: it keys the jit cache).

    ``jacobians``: ``"analytic"`` (hand-derived, default) or ``"autodiff"``
    (``jax.jacfwd`` of each factor's residual through its retraction).
    ``robust_mode``: ``"first_order"`` (``W = ρ'I``, default) or ``"triggs"``
    (:func:`jaxvio.solver.robust.weigh`).  Cauchy has ``ρ'' < 0`` everywhere; Ceres then
    weights first-order too (its ``Corrector`` drops the second-order term when
    ``ρ'' ≤ 0``).  The clipped Triggs model is flat along ``f`` wherever
    ``ρ' + 2ρ''s < 0`` (about half of the visual residuals of a window here), so
    near-Gauss-Newton steps from a warm start (small ``τ``) are rejected.

    The LM loop linearizes every trial point (``linearize_trials``): a window's steps
    are nearly always accepted, and the trial's residuals are then the next
    linearization's, computed once.

    ``fej``: first-estimate Jacobians (Huang, Mourikis and Roumeliotis; Dong-Si and
    Mourikis for sliding windows).  Every factor's Jacobian is evaluated at
    :meth:`jacobian_point`, where the frames the prior holds (``Prior.in_prior``) sit at
    the prior's linearization point ``x_lin``, and the prior's Jacobian is ``J₀`` itself;
    residuals and cost stay at ``x``.  The prior was formed at that same point, so every
    term of the window is linearized where the four unobservable directions (x, y, z,
    yaw) are a common null space; re-linearized at the estimate instead, the factors of
    the prior's frames disagree with the prior along yaw and the window gains information
    it does not have (``tests/test_fej.py``).
    """

    kernel: object = _robust.Cauchy(1.0)
    robust_mode: str = _robust.FIRST_ORDER
    jacobians: str = "analytic"
    fej: bool = False

    linearize_trials = True

    # ---- factor groups ----------------------------------------------------------------
    @staticmethod
    def imu_group(data: WindowData) -> FactorGroup:
        F = data.frame_mask.shape[0]
        k = jnp.arange(F - 1, dtype=jnp.int32)
        return FactorGroup((k, k + 1), (data.imu_pre,), data.imu_sqrt_info, data.imu_mask, (data.gravity,), IMU_FACTOR)

    def visual_group(self, data: WindowData) -> FactorGroup:
        lm, t = data.obs_landmark, data.obs_frame
        h = data.host[lm]
        active = (data.obs_mask & data.lm_mask[lm] & (t != h) & data.frame_mask[t] & data.frame_mask[h])
        return FactorGroup((h, t, lm), (data.uv_host[lm], data.obs_uv), data.vis_sqrt_info, active, (data.T_bc,),
                           visual_factor(self.kernel, self.robust_mode))

    def groups(self, data: WindowData) -> tuple:
        """Every factor group of the window: IMU, visual, then ``data.factors``."""
        return (self.imu_group(data), self.visual_group(data)) + tuple(data.factors)

    @staticmethod
    def layout(data: WindowData) -> _assembly.Layout:
        F, M, _ = data.capacity
        return _assembly.Layout(F, FRAME_DIM, M, 1, POSE_DIM)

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
    def imu_residuals(self, x: WindowState, data: WindowData):
        """``(F−1, 15)`` whitened IMU residuals (masked ones zero)."""
        return _fg.residuals(self.imu_group(data), x)[0]

    def visual_residuals(self, x: WindowState, data: WindowData):
        """``(K, 2)`` whitened reprojection residuals (one per observation entry) and their
        active flags (used, and the point projectable)."""
        return _fg.residuals(self.visual_group(data), x)

    @staticmethod
    def prior_residual(x: WindowState, data: WindowData):
        p = data.prior
        d = frame_minus(x.poses, x.speed_bias, p.poses_lin, p.speed_bias_lin).reshape(-1)
        return p.r + p.J @ d

    # ---- cost -------------------------------------------------------------------------
    def cost_terms(self, x: WindowState, data: WindowData):
        """``(prior, imu, visual)`` parts of ``F(x) = ½ Σ ρ(s)`` (user groups not included)."""
        r_p = self.prior_residual(x, data)
        return (0.5 * jnp.dot(r_p, r_p), _fg.cost(self.imu_group(data), x), _fg.cost(self.visual_group(data), x))

    def cost(self, x: WindowState, data: WindowData):
        return _assembly.total_cost(self.groups(data), x, (_PriorTerm(self, data),))

    # ---- prior Jacobian ---------------------------------------------------------------
    @staticmethod
    def prior_tangent_blocks(x: WindowState, data: WindowData):
        """``(F, 15, 15)`` diagonal blocks of ``D = ∂(x ⊞ δ ⊟ x_lin)/∂δ`` at ``δ = 0``.

        Per frame ``D_k = blockdiag(I₃, J_r⁻¹(φ_k), I₉)`` with ``φ_k = Log(q_lin,k* ⊗ q_k)``:
        ``Log(Exp(φ) Exp(δθ)) ≈ φ + J_r⁻¹(φ) δθ``; position, velocity and biases are additive.
        """
        F = x.poses.shape[0]
        Jr_inv = WindowProblem.prior_rotation_blocks(x, data)
        return jnp.tile(jnp.eye(FRAME_DIM), (F, 1, 1)).at[:, DX_THETA, DX_THETA].set(Jr_inv)

    @staticmethod
    def prior_rotation_blocks(x: WindowState, data: WindowData):
        """``(F, 3, 3)``: ``J_r⁻¹(φ_k)``, the rotation blocks of :meth:`prior_tangent_blocks`."""
        return so3.right_jacobian_inv(so3.minus(x.poses[:, POSE_Q], data.prior.poses_lin[:, POSE_Q]))

    def prior_jacobian(self, x: WindowState, data: WindowData):
        """``(15F, 15F)`` Jacobian of the prior residual w.r.t. the frame tangents: ``J₀ D``
        (:meth:`prior_tangent_blocks`), frame by frame; checked against ``jax.jacfwd`` in the tests.
        With first-estimate Jacobians: ``J₀``, its value at ``x_lin``."""
        if self.fej:
            return data.prior.J
        return _scale_rotation_columns(data.prior.J, self.prior_rotation_blocks(x, data))

    def jacobian_point(self, x: WindowState, data: WindowData) -> WindowState:
        """Where the window's Jacobians are taken: ``x``, or with ``fej`` ``x`` with every
        frame the prior holds (``Prior.in_prior``) at the prior's linearization point."""
        if not self.fej:
            return x
        p = data.prior
        hold = p.in_prior[:, None]
        return WindowState(jnp.where(hold, p.poses_lin, x.poses), jnp.where(hold, p.speed_bias_lin, x.speed_bias),
                           x.inv_depth)

    # ---- assembly -----------------------------------------------------------------------
    def linearize(self, x: WindowState, data: WindowData):
        """``(SchurSystem, cost)`` at ``x``: every group through the assembly engine
        (:func:`jaxvio.solver.assembly.schur_system`), the prior as a dense term; with
        ``fej`` the Jacobians at :meth:`jacobian_point`."""
        return _assembly.schur_system(self.groups(data), x, self.layout(data), dense_terms=(_PriorTerm(self, data),),
                                      p_live=data.frame_mask, autodiff=self.jacobians == "autodiff",
                                      x_jac=self.jacobian_point(x, data) if self.fej else None)
