"""The marginalization prior of the window (seed eq. 19's ``‖r_p − J_p 𝒳‖²``) and its starting forms.

:class:`Prior` is the linear factor ``r = r₀ + J₀ (x ⊟ x_lin)`` over the frame tangents
that marginalization (:mod:`jaxvio.vio.marginalization`) produces and the window solve
adds as a dense term (:class:`jaxvio.vio.problem.WindowProblem`).  A window starts with
:func:`first_frame_prior` (the gauge and a known first state) or :func:`empty_prior`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..lie import so3
from ..factors.state_layout import DX_BA, DX_BG, DX_P, DX_THETA, DX_V, FRAME_DIM, POSE_Q

__all__ = ["Prior", "first_frame_prior", "empty_prior"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Prior:
    """Linear prior ``r = r₀ + J₀ (x ⊟ x_lin)`` over the frame tangents.

    ``J`` is ``(15F, 15F)`` (rows beyond the prior's rank are zero), ``r`` ``(15F,)``;
    ``poses_lin``, ``speed_bias_lin`` the linearization point; ``in_prior (F,)`` the frames
    the prior holds information on (the others have zero columns in ``J``).  With
    first-estimate Jacobians (``WindowProblem(fej=True)``) ``x_lin`` of those frames is
    their first estimate, and every factor is linearized there.
    """

    J: jnp.ndarray
    r: jnp.ndarray
    poses_lin: jnp.ndarray
    speed_bias_lin: jnp.ndarray
    in_prior: jnp.ndarray


def first_frame_prior(F: int, poses, speed_biases, *, position: float, yaw: float, tilt: float | None,
                      velocity: float | None, acc_bias: float, gyro_bias: float) -> Prior:
    """The prior on a window's first frame (slot 0): ``r₀ = 0``, ``J₀`` rows of ``1/σ``.

    Position (3 rows, σ ``position`` [m]) and yaw (``e_zᵀ R δθ``, σ ``yaw`` [rad]) fix the
    gauge, the four directions a visual-inertial window cannot observe; the biases get a
    weak prior (σ ``acc_bias`` [m/s²], ``gyro_bias`` [rad/s]); ``tilt`` (the horizontal
    axes of ``R δθ``) and ``velocity`` [m/s] hold a known first state, or ``None``.
    Linearized at ``(poses, speed_biases)`` (``(F, 7)``, ``(F, 9)``).
    """
    poses, speed_biases = np.asarray(poses, np.float64), np.asarray(speed_biases, np.float64)
    n = FRAME_DIM * F
    J = np.zeros((n, n))
    # rows: position 0-2, yaw 3, b_a 4-6, b_g 7-9, tilt 10-11, velocity 12-14 (the prior's own order)
    J[0:3, DX_P] = np.eye(3) / position
    R0 = np.asarray(so3.to_matrix(poses[0, POSE_Q]))
    J[3, DX_THETA] = R0[2] / yaw  # δyaw ≈ e_zᵀ R δθ
    J[4:7, DX_BA] = np.eye(3) / acc_bias
    J[7:10, DX_BG] = np.eye(3) / gyro_bias
    if tilt is not None:
        J[10:12, DX_THETA] = R0[:2] / tilt
    if velocity is not None:
        J[12:15, DX_V] = np.eye(3) / velocity
    return Prior(J, np.zeros(n), poses.copy(), speed_biases.copy(), np.arange(F) == 0)


def empty_prior(poses, speed_biases) -> Prior:
    """A prior without information (``J₀ = 0``, ``r₀ = 0``) over ``F`` frame slots, linearized
    at ``(poses (F, 7), speed_biases (F, 9))``."""
    poses, speed_biases = np.asarray(poses, np.float64), np.asarray(speed_biases, np.float64)
    n = FRAME_DIM * poses.shape[0]
    return Prior(np.zeros((n, n)), np.zeros(n), poses.copy(), speed_biases.copy(), np.zeros(poses.shape[0], bool))
