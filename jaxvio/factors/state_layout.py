"""Where each quantity sits in a frame's state vectors, its tangent and the IMU residual.

A keyframe's state is two vectors: the pose ``[p, q]`` (7,) with the position ``p`` and
the unit quaternion ``q = (w, x, y, z)`` of ``T_wb``, and the speed-bias ``[v, b_a, b_g]``
(9,) with the world velocity and the accelerometer and gyro biases.

Its tangent (the step of a solve, one 15-column block per frame of a window) is::

    δx = [δp, δθ, δv, δb_a, δb_g]        p + δp,  q ⊗ Exp(δθ),  the rest additive

whose leading :data:`POSE_DIM` coordinates ``[δp, δθ]`` are the pose's tangent (the part
a landmark's reprojection touches) and whose trailing :data:`SPEED_BIAS_DIM` ones are the
speed-bias's (additive, so the speed-bias tangent is laid out as the vector itself: the
``SB_*`` slices index both).

The IMU residual between two frames is ``[r_p, r_q, r_v, r_ba, r_bg]`` (15,).  The
preintegrated delta's error state ``[δα, δθ, δβ, δb_a, δb_g]`` (the rows and columns of its
Jacobian and covariance) has the same order, since ``r_p``, ``r_q``, ``r_v`` are the
errors of ``α``, ``q``, ``β``: the ``R_*`` slices index it too.

Only constants here (ints and ``slice`` objects), no imports: every layer may use them.
Indexing with a ``slice`` object is the same operation as with the literal ``a:b``.
"""

# ----------------------------------------------------------------------------- the pose [p, q]

#: Length of the pose vector ``[p, q]``.
POSE_SIZE = 7
POSE_P = slice(0, 3)  #: position ``p`` in the pose vector
POSE_Q = slice(3, 7)  #: quaternion ``q = (w, x, y, z)`` in the pose vector

# ----------------------------------------------------------------------------- the speed-bias [v, b_a, b_g]

#: Length of the speed-bias vector ``[v, b_a, b_g]`` and of its tangent.
SPEED_BIAS_DIM = 9
SB_V = slice(0, 3)  #: velocity ``v``
SB_BA = slice(3, 6)  #: accelerometer bias ``b_a``
SB_BG = slice(6, 9)  #: gyro bias ``b_g``
SB_BIASES = slice(3, 9)  #: both biases ``[b_a, b_g]``

# ----------------------------------------------------------------------------- the frame tangent δx

#: Dimension of a frame's tangent ``[δp, δθ, δv, δb_a, δb_g]``.
FRAME_DIM = 15
#: Dimension of the pose tangent ``[δp, δθ]``, the leading coordinates of a frame tangent.
POSE_DIM = 6
DX_P = slice(0, 3)  #: ``δp`` (also in the 6-dim pose tangent)
DX_THETA = slice(3, 6)  #: ``δθ`` (also in the 6-dim pose tangent)
DX_V = slice(6, 9)  #: ``δv``
DX_BA = slice(9, 12)  #: ``δb_a``
DX_BG = slice(12, 15)  #: ``δb_g``
DX_POSE = slice(0, POSE_DIM)  #: the pose tangent ``[δp, δθ]``
DX_SPEED_BIAS = slice(POSE_DIM, FRAME_DIM)  #: the speed-bias tangent ``[δv, δb_a, δb_g]``

# ----------------------------------------------------------------------------- the IMU residual r

#: Dimension of the IMU residual ``[r_p, r_q, r_v, r_ba, r_bg]`` (and of the preintegrated
#: delta's error state ``[δα, δθ, δβ, δb_a, δb_g]``).
IMU_RESIDUAL_DIM = 15
R_P = slice(0, 3)  #: ``r_p`` (``δα``)
R_Q = slice(3, 6)  #: ``r_q`` (``δθ``)
R_V = slice(6, 9)  #: ``r_v`` (``δβ``)
R_BA = slice(9, 12)  #: ``r_ba`` (``δb_a``)
R_BG = slice(12, 15)  #: ``r_bg`` (``δb_g``)
R_MOTION = slice(0, 9)  #: ``[r_p, r_q, r_v]``, the motion part (without the bias random walk)

__all__ = [
    "POSE_SIZE", "POSE_P", "POSE_Q",
    "SPEED_BIAS_DIM", "SB_V", "SB_BA", "SB_BG", "SB_BIASES",
    "FRAME_DIM", "POSE_DIM", "DX_P", "DX_THETA", "DX_V", "DX_BA", "DX_BG", "DX_POSE", "DX_SPEED_BIAS",
    "IMU_RESIDUAL_DIM", "R_P", "R_Q", "R_V", "R_BA", "R_BG", "R_MOTION",
]
