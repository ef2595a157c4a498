"""The sensors: IMU measurements (white noise, bias random walk) and camera
observations (pinhole projection, field of view, pixel noise, outliers).

Each function returns a dict of :class:`~jaxvio.sim.SimSequence` fields; the model is
described in the package docstring (*Noise*, *Camera*, *Outliers*).
"""

from __future__ import annotations

import math

import numpy as np

from ..lie import pose, so3

#: Rotation camera -> body of the course's extrinsic: optical axis = −x_body.
R_BC = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: ``T_bc`` (camera in body) as a pose (7,).
T_BC = pose.make(np.array([0.05, 0.04, 0.03]), so3.from_matrix(R_BC))


def _random_walk(rng: np.random.Generator, n: int, b0: np.ndarray, sigma_step: float) -> np.ndarray:
    """``b_0 = b0``, ``b_{k+1} = b_k + sigma_step · N(0, I)``: (n, 3)."""
    steps = rng.standard_normal((n - 1, 3)) * sigma_step
    return b0 + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def imu_measurements(gyro_true, acc_true, dt, rng, *, imu_noise, sg, sa, sbg, sba, bg0, ba0) -> dict:
    """Measured ``gyro``, ``acc`` and the true biases ``bias_gyro``, ``bias_acc`` (K, 3).

    ``sg``, ``sa`` are the white-noise densities and ``sbg``, ``sba`` the bias random
    walks (continuous time), ``bg0``, ``ba0`` the initial biases.  Without
    ``imu_noise`` the biases stay at their initial values and nothing is drawn.
    """
    n = gyro_true.shape[0]
    if imu_noise:
        bias_g = _random_walk(rng, n, bg0, sbg * math.sqrt(dt))
        bias_a = _random_walk(rng, n, ba0, sba * math.sqrt(dt))
        n_g = rng.standard_normal((n, 3)) * (sg / math.sqrt(dt))
        n_a = rng.standard_normal((n, 3)) * (sa / math.sqrt(dt))
    else:
        bias_g = np.broadcast_to(bg0, (n, 3)).copy()
        bias_a = np.broadcast_to(ba0, (n, 3)).copy()
        n_g = n_a = np.zeros((n, 3))
    return dict(gyro=gyro_true + bias_g + n_g, acc=acc_true + bias_a + n_a, bias_gyro=bias_g, bias_acc=bias_a)


def observe(cams, landmarks, rng_px, rng_out, *, focal, width, height, min_depth, pixel_noise_px,
            outlier_fraction) -> dict:
    """Observations of ``landmarks`` (M, 3) from the camera poses ``cams`` (F, 7) ``T_wc``.

    Returns ``obs_frame``, ``obs_landmark``, ``obs_uv``, ``obs_uv_true``, ``obs_outlier``,
    ``n_visible`` and the derived settings ``sigma_uv``, ``cx``, ``cy``.
    """
    # (u, v) = (x/z, y/z) of [x, y, z] = R_wcᵀ (P_m − p_wc), for every frame f and landmark m
    uv_all, z = pose.project(cams[:, None, :], landmarks[None, :, :])
    in_front = z > min_depth
    u, v = uv_all[..., 0], uv_all[..., 1]
    cx, cy = width / 2.0, height / 2.0
    px, py = focal * u + cx, focal * v + cy
    visible = in_front & (px >= 0) & (px < width) & (py >= 0) & (py < height)
    obs_frame, obs_landmark = np.nonzero(visible)  # row-major: by frame, then landmark
    uv_true = np.stack([u[visible], v[visible]], axis=1)
    sigma_uv = pixel_noise_px / focal
    uv = uv_true + (rng_px.standard_normal(uv_true.shape) * sigma_uv if pixel_noise_px > 0 else 0.0)
    outlier = np.zeros(uv.shape[0], bool)
    n_out = int(round(outlier_fraction * uv.shape[0]))
    if n_out:
        pick = rng_out.choice(uv.shape[0], size=n_out, replace=False)
        px_out = rng_out.uniform([0.0, 0.0], [width, height], size=(n_out, 2))
        uv = np.array(uv, dtype=np.float64)
        uv[pick] = (px_out - [cx, cy]) / focal
        outlier[pick] = True
    return dict(
        obs_frame=obs_frame.astype(np.int64),
        obs_landmark=obs_landmark.astype(np.int64),
        obs_uv=uv,
        obs_uv_true=uv_true,
        obs_outlier=outlier,
        n_visible=visible.sum(axis=1).astype(np.int64),
        sigma_uv=sigma_uv,
        cx=cx,
        cy=cy,
    )
