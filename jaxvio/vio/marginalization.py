"""Marginalization of one window frame into the prior term ``‖r_p − J_p 𝒳‖²`` of seed eq. 19.

The lecture uses the prior but does not derive how it is formed; this follows VINS-Mono.
One compiled implementation serves both of its cases:

* **MARGIN_OLD** (``factors=True``, frame 0): the frame, its IMU factor and the visual
  factors of the landmarks it hosts, with the old prior, are linearized at the current
  estimate; the landmarks are eliminated first (Schur complement on their 1×1 blocks),
  then the frame.
* **MARGIN_SECOND_NEW** (``factors=False``, frame F−2): only the prior's information on
  the frame is marginalized; its observations are discarded and its two IMU segments
  joined by the caller (the estimator), as VINS-Mono does.

With ``S, g`` the normal equations of those terms over the frame tangents (frame ``c``
the marginalized block ``m``, every other live frame in ``k``)::

    H* = S_kk − S_km S_mm⁺ S_mk,    b* = g_k − S_km S_mm⁺ g_m          (Schur complement)

and the new prior is stored in square-root form ``J₀ᵀJ₀ = H*``, ``J₀ᵀr₀ = −b*``, over the
kept frames shifted down one slot (the last slot empty), linearized at the current
estimate.  MARGIN_OLD forms ``H*`` and factors it (:func:`sqrt_form`, eigendecomposition,
as VINS-Mono); MARGIN_SECOND_NEW has the prior's square root already and projects it
(``J_k − U Uᵀ J_k`` with ``U`` spanning the range of ``J_c``: the same ``H*``, no
eigendecomposition of the 150×150 block).

With first-estimate Jacobians (``problem.fej``) the terms are linearized at
``problem.jacobian_point``: the frames the old prior held stay at its linearization point,
and the new prior keeps that point for them (the others enter at the current estimate).
MARGIN_OLD's ``r₀`` is moved there, ``r₀ − J₀ (x ⊟ x_lin)``, so that the prior still
evaluates to the marginalized model's residual at ``x``; MARGIN_SECOND_NEW projects the
prior at its own point, ``(J₀, r₀)``.  ``Prior.in_prior`` marks the frames the new prior
holds: those the old one held and those the marginalized terms reach.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax.numpy as jnp
import numpy as np

from ..lie import pose as _pose
from .prior import Prior
from .problem import WindowData, WindowProblem, WindowState, frame_minus
from ..solver import xla_options as _xla_options
from ..factors.state_layout import FRAME_DIM, SPEED_BIAS_DIM

__all__ = ["marginalize_frame", "marginalize_oldest", "pinv_psd", "sqrt_form"]


def sqrt_form(H, b, eps):
    """``(J₀, r₀)`` with ``J₀ᵀJ₀ = H`` and ``J₀ᵀr₀ = −b`` from ``H = V diag(e) Vᵀ``:
    ``J₀ = diag(√e) Vᵀ``, ``r₀ = −diag(1/√e) Vᵀ b``; eigenvalues at or below
    ``eps · max(1, max e)`` are dropped (rows of zeros)."""
    H = 0.5 * (H + H.T)
    e, V = jnp.linalg.eigh(H)
    keep = e > eps * jnp.maximum(1.0, jnp.max(e))
    s = jnp.where(keep, jnp.sqrt(jnp.where(keep, e, 1.0)), 0.0)
    s_inv = jnp.where(keep, 1.0 / jnp.where(keep, s, 1.0), 0.0)
    return s[:, None] * V.T, -s_inv * (V.T @ b)


def pinv_psd(A, eps):
    """Pseudo-inverse of a symmetric positive semi-definite ``A`` (eigenvalues at or below
    ``eps · max(1, max e)`` count as zero)."""
    A = 0.5 * (A + A.T)
    e, V = jnp.linalg.eigh(A)
    keep = e > eps * jnp.maximum(1.0, jnp.max(e))
    return (V * jnp.where(keep, 1.0 / jnp.where(keep, e, 1.0), 0.0)) @ V.T


def _terms(data: WindowData, frame: int) -> WindowData:
    """``data`` reduced to the factors marginalized with ``frame``: its IMU factors and the
    visual factors of the landmarks it hosts (the prior stays)."""
    F = data.frame_mask.shape[0]
    k = jnp.arange(F - 1)
    hosted = data.host == frame
    return dataclasses.replace(data, imu_mask=data.imu_mask & ((k == frame) | (k == frame - 1)),
                               obs_mask=data.obs_mask & hosted[data.obs_landmark], lm_mask=data.lm_mask & hosted)


@partial(_xla_options.fast_compile_jit, static_argnames=("problem", "frame", "factors"))  # the window kernels' compiler options
def marginalize_frame(problem: WindowProblem, x: WindowState, data: WindowData, frame: int, eps: float = 1e-8,
                      factors: bool = True) -> Prior:
    """The prior after marginalizing window slot ``frame`` (see the module docstring).

    ``factors=True``: the frame's IMU factors and the visual factors of the landmarks it
    hosts go into the prior with it (MARGIN_OLD; for ``frame = 0`` these are all the
    factors that touch it).  ``factors=False``: only the prior's own information on it
    (MARGIN_SECOND_NEW).  Empty slots carry an identity block in ``linearize`` (to keep
    the solve regular); it is no information and is masked out first.  Returns the
    :class:`~jaxvio.vio.prior.Prior` over the other frames, moved down one slot in order,
    linearized at ``x`` (with ``problem.fej`` at ``problem.jacobian_point``); its last slot
    is empty.
    """
    F, m = x.poses.shape[0], FRAME_DIM
    if not 0 <= frame < F:
        raise ValueError(f"marginalize_frame: frame must be a slot in [0, {F}), got {frame}")
    n = m * F
    live = jnp.repeat(data.frame_mask, m)
    others = np.array([j for j in range(F) if j != frame])
    mi = np.arange(m * frame, m * (frame + 1))
    ki = (m * others[:, None] + np.arange(m)).reshape(-1)
    # the new prior's linearization point: the estimate, or with first-estimate Jacobians the
    # old prior's point for the frames it held (problem.linearize evaluates there too)
    x_lin = problem.jacobian_point(x, data)
    poses_lin = jnp.concatenate([x_lin.poses[others], _pose.identity()[None]], axis=0)
    sb_lin = jnp.concatenate([x_lin.speed_bias[others], jnp.zeros((1, SPEED_BIAS_DIM))], axis=0)
    held = data.prior.in_prior[others]

    if factors:
        sys, _ = problem.linearize(x, _terms(data, frame))
        S, g, _ = sys.reduced(jnp.zeros(sys.b.shape[0]))  # landmarks eliminated
        S = jnp.where(live[:, None] & live[None, :], S, 0.0)
        g = jnp.where(live, g, 0.0)
        S_mm_inv = pinv_psd(S[np.ix_(mi, mi)], eps)
        S_km = S[np.ix_(ki, mi)]
        H = S[np.ix_(ki, ki)] - S_km @ S_mm_inv @ S_km.T
        b = g[ki] - S_km @ (S_mm_inv @ g[mi])
        J0k, r0k = sqrt_form(H, b, eps)  # r0k: the residual at x; the freed last slot gets zero columns
        if problem.fej:  # r₀ + J₀ (x ⊟ x_lin) is r0k at x
            r0k = r0k - J0k @ _minus(x, x_lin, others)
        touched = jnp.any(S[ki].reshape(F - 1, m, n) != 0, axis=(1, 2))  # the frames the terms reach
        return Prior(jnp.zeros((n, n)).at[: n - m, : n - m].set(J0k), jnp.zeros(n).at[: n - m].set(r0k),
                     poses_lin, sb_lin, jnp.append(held | touched, False))
    # The prior alone, ½‖r + J δ‖² with J = [J_k  J_c] re-linearized at x (J₀ D, r₀ + J₀(x ⊟ x_lin)),
    # or with first-estimate Jacobians kept at x_lin (J₀, r₀).
    # Minimized over δ_c it is ½‖P (r + J_k δ_k)‖², P = I − U Uᵀ the projection off the range
    # of J_c (U: its left singular vectors, singular values s with s² > eps·max(1, s_max²), as
    # pinv_psd keeps them): the Schur complement J_kᵀ P J_k in square-root form, with no
    # eigendecomposition.  P r lies in the range of P J_k, so ½‖P r‖² is the least constant,
    # as in sqrt_form.  A prior without information on the frame (J_c = 0: the frame came
    # after the last marginalization) is only re-linearized and its columns moved.
    J = jnp.where(live[None, :], problem.prior_jacobian(x, data), 0.0)
    r = data.prior.r if problem.fej else problem.prior_residual(x, data)
    U, sv, _ = jnp.linalg.svd(J[:, mi], full_matrices=False)
    U = U * (sv**2 > eps * jnp.maximum(1.0, jnp.max(sv) ** 2))[None, :]
    J_k = J[:, ki]
    return Prior(jnp.zeros((n, n)).at[:, : n - m].set(J_k - U @ (U.T @ J_k)), r - U @ (U.T @ r), poses_lin, sb_lin,
                 jnp.append(held, False))


def _minus(x: WindowState, x_lin: WindowState, slots):
    """``x ⊟ x_lin`` over the frame ``slots``, stacked ``(15·len(slots),)``."""
    return frame_minus(x.poses[slots], x.speed_bias[slots], x_lin.poses[slots], x_lin.speed_bias[slots]).reshape(-1)


def marginalize_oldest(problem: WindowProblem, x: WindowState, data: WindowData, eps: float = 1e-8) -> Prior:
    """MARGIN_OLD: :func:`marginalize_frame` of slot 0 with its factors.

    As in VINS-Mono, a landmark hosted in frame 0 that later frames still see is
    marginalized too (all its factors) and then re-hosted with a fresh inverse depth,
    so its later observations enter the prior again at the next slide.  That counts
    visual information more than once, but it is what carries the map from window to
    window: leaving the still-tracked landmarks out of the prior (only IMU in it) gave
    an ATE of 5.5 m instead of 0.03-0.06 m on the standard sequence.  The estimator's
    ``WindowConfig(landmark_handoff="restart")`` frees them instead (each observation used
    once), at 2.3× the ATE (README).
    """
    return marginalize_frame(problem, x, data, 0, eps, factors=True)
