"""Simulated visual-inertial sequences with exact ground truth.

The standard sequence follows the simulator of the VINS course (HeYijia's
``vio_data_simulation``): a body flying a tilted ellipse around a house, an IMU at
200 Hz and a camera at 30 Hz for 20 s.  Everything is in the jaxvio conventions of
``DESIGN.md``: quaternions ``[w, x, y, z]`` (Hamilton, ``q_wb`` rotates body to
world), poses ``[p, q]`` = ``T_wb``, world z up, ``g_w = [0, 0, 9.81]`` and the IMU
model

* gyroscope      ``ω̃ = ω_b + b_g + n_g``,
* accelerometer  ``ã = R_wbᵀ (a_w + g_w) + b_a + n_a``.

The trajectory is analytic.  Velocity, acceleration and body angular rate are closed
forms (never finite differences), so the noise-free IMU is the exact derivative of
the ground truth.

Standard trajectory (``K = π/10``, one lap in 20 s)::

    p(t)              = (15 cos Kt + 5, 20 sin Kt + 5, sin 10Kt + 5)
    roll, pitch, yaw  = (0.1 cos t, 0.2 sin t, K t)
    R_wb              = Rz(yaw) · Ry(pitch) · Rx(roll)          (ZYX)
    ω_b               = E(roll, pitch) · [roll', pitch', yaw']ᵀ
    E                 = [[1, 0, −sin θ], [0, cos φ, sin φ cos θ], [0, −sin φ, cos φ cos θ]]

The quaternions are continuous in time (``q`` is *not* flipped to ``w ≥ 0``), so the
standard lap ends near ``−[1, 0, 0, 0]``.

Noise.  The densities are continuous-time (Kalibr / EuRoC ``sensor.yaml`` units).
A measurement at rate ``1/dt`` gets white noise of standard deviation
``σ_c / √dt``; the biases follow a random walk with steps of standard deviation
``σ_w · √dt`` (``b_{k+1} = b_k + σ_w √dt · N(0, I)``; sample ``k`` uses ``b_k``).
With ``imu_noise=False`` there is neither white noise nor random walk: the biases
stay at their initial values (zero by default) and the measured signals equal the
true ones plus those constant biases.

Camera.  The extrinsic of the course, ``T_bc`` with
``R_bc = [[0, 0, −1], [−1, 0, 0], [0, 1, 0]]`` and ``t_bc = (0.05, 0.04, 0.03)``
(camera in body), puts the optical axis along ``−x_body``.  With ``yaw = Kt`` the
body x axis points (nearly) radially outward from the ellipse centre, so the camera
looks *inward*, at the house.  (The line of sight passes within 2.5 m of the centre
(5, 5): its distance to the centre is ``|5 cos Kt sin Kt|``.)  The camera's y axis is
body z (up), so images are "upside down" relative to the usual y-down convention;
that has no effect on anything here.

Pinhole model: ``f = 460`` px, ``752 × 480`` image, principal point at the image
centre ``(c_x, c_y) = (376, 240)``.  Observations are on the normalized image plane,
``(u, v) = (x/z, y/z)`` in the camera frame.  A landmark is observed when its depth
is ``z > min_depth`` (0.1 m) and its noise-free pixel ``(f u + c_x, f v + c_y)`` lies
in ``[0, width) × [0, height)``.  Pixel noise ``σ_px`` (default 1 px) becomes
``σ_px / f`` on the normalized plane; it is added after the field-of-view test, so the
set of observations does not depend on the noise.  No occlusion is modelled.

Landmarks.  36 points of a house (10 m × 10 m footprint ``[0, 10]²``, walls up to
z = 6.5 m, a gabled roof with its ridge at z = 10 m along x, a door in the y = 0 wall
and a window in the x = 10 wall), followed by ``n_random_landmarks`` points drawn
uniformly in the vertical cylinder of radius 10 m about ``(5, 5)``, ``0 ≤ z ≤ 10``.
The camera stays 15 m or more from the cylinder axis, so every point is at least
about 5 m away and in front of it when in view.

Times.  IMU samples at ``t_k = k / imu_rate``, ``k = 0 … ⌊duration·imu_rate⌋``;
camera frames at ``t_j = j / camera_rate``.  Both include ``t = 0`` and (when the
duration is a multiple of the period) ``t = duration``.  30 Hz frames do not fall on
the 200 Hz IMU grid: camera poses are evaluated exactly at the frame times, and
:meth:`SimSequence.imu_segment` returns the IMU samples between two times with
interpolated end samples.  ``snap_camera_to_imu=True`` moves each frame to the
nearest IMU sample time instead.

Randomness.  A ``numpy.random.Generator`` per purpose, spawned from
``numpy.random.SeedSequence(seed)``: landmarks, IMU noise and pixel noise are drawn
from independent streams, so switching IMU noise off leaves landmarks and pixel noise
unchanged.

Outliers.  ``outlier_fraction = f`` replaces ``round(f·N)`` of the ``N`` observations,
chosen uniformly without replacement, by points drawn uniformly over the image
(``[0, width) × [0, height)`` px, then normalized): gross mismatches, as a bad feature
track gives.  They come from a fourth independent stream, so everything else is
unchanged, and ``f = 0`` (the default) gives exactly the sequence without outliers.
``obs_outlier`` (N,) marks them; ``obs_uv_true`` keeps the true projections.

Other scenarios (``scenario=``): ``"static"`` (standing still at the standard start
pose), ``"constant_twist"`` (constant body angular and linear velocity: by default a
level circle of radius 15 m about (5, 5, 5), camera looking at the centre),
``"pure_rotation"`` (the standard attitude, position fixed at (5, 5, 5)).  Any
:class:`Trajectory` can be passed as well.

Modules: :mod:`~jaxvio.sim.trajectory` (the analytic trajectories and scenarios),
:mod:`~jaxvio.sim.landmarks` (the house and the random cloud),
:mod:`~jaxvio.sim.sensors` (IMU noise and bias random walk; the camera extrinsic,
projection, field of view, pixel noise and outliers) and
:mod:`~jaxvio.sim.sequence` (:class:`SimSequence` and :func:`simulate`).
"""

from .landmarks import house_landmarks
from .sensors import R_BC, T_BC
from .sequence import SimSequence, simulate
from .trajectory import (K_STANDARD, SCENARIOS, Trajectory, constant_twist_trajectory, euler_rates_to_body_rates,
                         euler_zyx_to_quat, pure_rotation_trajectory, standard_trajectory, static_trajectory,
                         trajectory)

__all__ = [
    "K_STANDARD", "SCENARIOS", "R_BC", "T_BC", "Trajectory", "SimSequence", "simulate", "trajectory",
    "standard_trajectory", "static_trajectory", "constant_twist_trajectory", "pure_rotation_trajectory",
    "euler_zyx_to_quat", "euler_rates_to_body_rates", "house_landmarks",
]
