"""The simulated sequence: the :class:`SimSequence` container and :func:`simulate`
(the model is described in the package docstring, :mod:`jaxvio.sim`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import numpy as np

from ..lie import pose
from ..lie.interpolation import interpolate_rows
from .landmarks import house_landmarks, random_cloud
from .sensors import T_BC, imu_measurements, observe
from .trajectory import SCENARIOS, Trajectory, trajectory

__all__ = ["SimSequence", "simulate"]


# ---------------------------------------------------------------------------
# The sequence
# ---------------------------------------------------------------------------


def _static(**kw):
    return field(metadata=dict(static=True), **kw)


@dataclass(frozen=True)
class SimSequence:
    """A simulated sequence (a JAX pytree: arrays are leaves, settings are static).

    IMU rate (K samples): ``t_imu`` (K,); ``gyro_true``, ``acc_true`` (K, 3)
    noise- and bias-free; ``gyro``, ``acc`` (K, 3) as measured; ``bias_gyro``,
    ``bias_acc`` (K, 3) true biases; ground truth ``p`` (K, 3), ``q`` (K, 4)
    ``[w, x, y, z]`` = ``q_wb``, ``v`` (K, 3) world velocity, ``a`` (K, 3) world
    acceleration.

    Camera rate (F frames): ``t_cam`` (F,); ``body_poses`` (F, 7) ``T_wb``;
    ``camera_poses`` (F, 7) ``T_wc = T_wb · T_bc``; ``cam_velocity`` (F, 3);
    ``cam_bias_gyro``, ``cam_bias_acc`` (F, 3) (biases linearly interpolated);
    ``cam_imu_index`` (F,) the last IMU sample at or before each frame.

    Landmarks ``landmarks`` (M, 3), the first ``n_house`` being the house.
    Observations (N of them, sorted by frame, then landmark): ``obs_frame`` (N,),
    ``obs_landmark`` (N,), ``obs_uv`` (N, 2) with pixel noise (and outliers), ``obs_uv_true``
    (N, 2) noise-free, all on the normalized image plane; ``obs_outlier`` (N,) bool,
    the observations replaced by outliers (``outlier_fraction``); ``n_visible`` (F,).

    Also ``T_bc`` (7,), ``gravity`` (3,) ``g_w``, and the settings: noise densities
    (continuous-time), ``imu_noise``, ``pixel_noise_px``, ``sigma_uv`` (=
    ``pixel_noise_px / focal``), camera intrinsics, ``min_depth``, ``seed``.
    """

    t_imu: np.ndarray
    gyro_true: np.ndarray
    acc_true: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    bias_gyro: np.ndarray
    bias_acc: np.ndarray
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    t_cam: np.ndarray
    body_poses: np.ndarray
    camera_poses: np.ndarray
    cam_velocity: np.ndarray
    cam_bias_gyro: np.ndarray
    cam_bias_acc: np.ndarray
    cam_imu_index: np.ndarray
    landmarks: np.ndarray
    obs_frame: np.ndarray
    obs_landmark: np.ndarray
    obs_uv: np.ndarray
    obs_uv_true: np.ndarray
    obs_outlier: np.ndarray
    n_visible: np.ndarray
    T_bc: np.ndarray
    gravity: np.ndarray
    scenario: str = _static()
    duration: float = _static()
    imu_rate: float = _static()
    camera_rate: float = _static()
    imu_noise: bool = _static()
    gyro_noise_density: float = _static()
    acc_noise_density: float = _static()
    gyro_random_walk: float = _static()
    acc_random_walk: float = _static()
    pixel_noise_px: float = _static()
    sigma_uv: float = _static()
    focal: float = _static()
    cx: float = _static()
    cy: float = _static()
    width: int = _static()
    height: int = _static()
    min_depth: float = _static()
    n_house: int = _static()
    seed: int | None = _static()

    # -- convenience -------------------------------------------------------

    @property
    def imu_dt(self) -> float:
        return 1.0 / self.imu_rate

    @property
    def n_frames(self) -> int:
        return int(self.t_cam.shape[0])

    @property
    def poses(self) -> np.ndarray:
        """Ground-truth ``T_wb`` at IMU rate (K, 7)."""
        return np.concatenate([self.p, self.q], axis=1)

    @property
    def observations(self) -> np.ndarray:
        """(N, 4) float array ``[frame, landmark, u, v]`` (noisy ``u, v``)."""
        return np.column_stack([self.obs_frame, self.obs_landmark, self.obs_uv])

    def frame(self, j: int, noisy: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``(landmark_ids, uv)`` observed in frame ``j``."""
        lo, hi = np.searchsorted(self.obs_frame, [j, j + 1])
        uv = self.obs_uv if noisy else self.obs_uv_true
        return self.obs_landmark[lo:hi], uv[lo:hi]

    def speed_bias(self, j: int) -> np.ndarray:
        """Ground-truth speed-bias (9,) ``[v_w, b_a, b_g]`` at frame ``j``."""
        return np.concatenate([self.cam_velocity[j], self.cam_bias_acc[j], self.cam_bias_gyro[j]])

    def imu_segment(self, t0: float, t1: float, noisy: bool = True):
        """IMU samples covering ``[t0, t1]``: ``(t, acc, gyro)`` with ``t[0] = t0``, ``t[-1] = t1``.

        Interior samples are the recorded ones strictly between ``t0`` and ``t1``; the
        end samples are linearly interpolated (or taken as they are where a time
        falls on a sample, within 1e-9 s).  The result is the ``(K+1,)`` input
        that preintegration between two camera frames needs.
        """
        t = self.t_imu
        if not (t[0] - 1e-9 <= t0 < t1 <= t[-1] + 1e-9):
            raise ValueError(f"imu_segment needs t_imu[0] = {t[0]} <= t0 < t1 <= t_imu[-1] = {t[-1]}, got t0={t0}, t1={t1}")
        acc = self.acc if noisy else self.acc_true
        gyr = self.gyro if noisy else self.gyro_true
        # the samples strictly inside, and the two that bracket the span: the search is by
        # bisection (t_imu is increasing), so a frame's segment costs nothing in the sequence's length
        inner = slice(np.searchsorted(t, t0 + 1e-9, side="right"), np.searchsorted(t, t1 - 1e-9, side="left"))
        a = min(max(np.searchsorted(t, t0, side="right") - 1, 0), t.size - 2)
        near = slice(a, max(np.searchsorted(t, t1, side="left"), a + 1) + 1)
        ts = np.concatenate([[t0], t[inner], [t1]])
        return ts, interpolate_rows(t[near], acc[near], ts), interpolate_rows(t[near], gyr[near], ts)

    def imu_noise_model(self):
        """The noise densities as a ``jaxvio.imu.ImuNoise`` (imported on demand)."""
        from .. import imu

        return imu.ImuNoise(
            acc_noise_density=self.acc_noise_density,
            gyro_noise_density=self.gyro_noise_density,
            acc_random_walk=self.acc_random_walk,
            gyro_random_walk=self.gyro_random_walk,
        )


jax.tree_util.register_dataclass(SimSequence)


# ---------------------------------------------------------------------------
# simulate
# ---------------------------------------------------------------------------


def _check_positive(name, value, allow_zero=False):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
    return x


def _n_samples(duration, rate):
    # floor(duration * rate) + 1 samples, robust to 20 * 30 = 599.9999... rounding
    return int(math.floor(duration * rate + 1e-9)) + 1


def simulate(
    scenario: str | Trajectory = "standard",
    *,
    duration: float = 20.0,
    imu_rate: float = 200.0,
    camera_rate: float = 30.0,
    imu_noise: bool = True,
    gyro_noise_density: float = 0.015,
    acc_noise_density: float = 0.019,
    gyro_random_walk: float = 1e-5,
    acc_random_walk: float = 1e-4,
    initial_gyro_bias=(0.0, 0.0, 0.0),
    initial_acc_bias=(0.0, 0.0, 0.0),
    pixel_noise_px: float = 1.0,
    n_random_landmarks: int = 300,
    seed: int | None = 0,
    focal: float = 460.0,
    width: int = 752,
    height: int = 480,
    min_depth: float = 0.1,
    T_bc=None,
    gravity: float = 9.81,
    snap_camera_to_imu: bool = False,
    outlier_fraction: float = 0.0,
) -> SimSequence:
    """Simulate a visual-inertial sequence; see the package docstring for the model.

    ``scenario`` is one of :data:`SCENARIOS` or a :class:`Trajectory`.  Noise
    densities are continuous-time: gyro [rad/s/√Hz], accelerometer [m/s²/√Hz],
    gyro bias random walk [rad/s²/√Hz], accelerometer bias random walk
    [m/s³/√Hz].  ``gravity`` is the magnitude of ``g_w = [0, 0, gravity]``.
    ``T_bc`` defaults to :data:`T_BC`.  The same ``seed`` gives the same sequence.
    ``outlier_fraction`` in ``[0, 1]``: the share of observations replaced by uniform
    random image points (package docstring, *Outliers*).

    Raises ``ValueError`` for a non-positive or non-finite duration or rate, fewer
    than one IMU interval, an unknown scenario, or other invalid settings.
    """
    duration = _check_positive("duration", duration)
    imu_rate = _check_positive("imu_rate", imu_rate)
    camera_rate = _check_positive("camera_rate", camera_rate)
    if duration * imu_rate < 1.0 - 1e-9:
        raise ValueError(f"duration {duration} s holds no IMU interval at {imu_rate} Hz")
    if snap_camera_to_imu and camera_rate > imu_rate:
        raise ValueError("snap_camera_to_imu needs camera_rate <= imu_rate")
    sg = _check_positive("gyro_noise_density", gyro_noise_density, allow_zero=True)
    sa = _check_positive("acc_noise_density", acc_noise_density, allow_zero=True)
    sbg = _check_positive("gyro_random_walk", gyro_random_walk, allow_zero=True)
    sba = _check_positive("acc_random_walk", acc_random_walk, allow_zero=True)
    pixel_noise_px = _check_positive("pixel_noise_px", pixel_noise_px, allow_zero=True)
    focal = _check_positive("focal", focal)
    min_depth = _check_positive("min_depth", min_depth)
    outlier_fraction = _check_positive("outlier_fraction", outlier_fraction, allow_zero=True)
    if outlier_fraction > 1.0:
        raise ValueError(f"outlier_fraction must lie in [0, 1], got {outlier_fraction!r}")
    gravity = _check_positive("gravity", gravity, allow_zero=True)
    if int(width) != width or int(height) != height or width <= 0 or height <= 0:
        raise ValueError(f"width and height must be positive integers, got {width}x{height}")
    width, height = int(width), int(height)
    if isinstance(n_random_landmarks, bool) or int(n_random_landmarks) != n_random_landmarks or n_random_landmarks < 0:
        raise ValueError(f"n_random_landmarks must be an integer >= 0, got {n_random_landmarks!r}")
    n_random_landmarks = int(n_random_landmarks)
    bg0 = np.asarray(initial_gyro_bias, dtype=np.float64).reshape(3)
    ba0 = np.asarray(initial_acc_bias, dtype=np.float64).reshape(3)

    if isinstance(scenario, Trajectory):
        traj = scenario
    elif isinstance(scenario, str):
        traj = trajectory(scenario)
    else:
        raise ValueError(f"scenario must be a name in {SCENARIOS} or a Trajectory, got {scenario!r}")

    T_bc = T_BC.copy() if T_bc is None else np.asarray(T_bc, dtype=np.float64).reshape(-1)
    if T_bc.shape != (7,) or abs(np.linalg.norm(T_bc[3:]) - 1.0) > 1e-6:
        raise ValueError("T_bc must be a pose (7,) [p, q] with a unit quaternion")
    g_w = np.array([0.0, 0.0, gravity])

    # Independent streams for landmarks, IMU noise, pixel noise and outliers.  The fourth is
    # the child that a spawn(1) after spawn(3) gives (same spawn key): outliers leave the rest unchanged.
    rng_lm, rng_imu, rng_px, rng_out = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4))

    # ---- IMU ----------------------------------------------------------------
    n_imu = _n_samples(duration, imu_rate)
    t_imu = np.arange(n_imu, dtype=np.float64) / imu_rate
    st = traj.evaluate(t_imu, g_w)
    meas = imu_measurements(st["angular_velocity"], st["specific_force"], 1.0 / imu_rate, rng_imu,
                            imu_noise=imu_noise, sg=sg, sa=sa, sbg=sbg, sba=sba, bg0=bg0, ba0=ba0)

    # ---- camera poses ---------------------------------------------------------
    t_cam = np.arange(_n_samples(duration, camera_rate), dtype=np.float64) / camera_rate
    if snap_camera_to_imu:
        t_cam = t_imu[np.clip(np.round(t_cam * imu_rate).astype(np.int64), 0, n_imu - 1)]
    t_cam = t_cam[t_cam <= t_imu[-1] + 1e-12]
    sc = traj.evaluate(t_cam)
    body = pose.make(sc["position"], sc["quaternion"])
    cams = pose.camera_from_body(body, T_bc)  # T_wc = T_wb · T_bc

    # ---- landmarks and observations ----------------------------------------
    house = house_landmarks()
    landmarks = np.concatenate([house, random_cloud(rng_lm, n_random_landmarks)], axis=0)
    obs = observe(cams, landmarks, rng_px, rng_out, focal=focal, width=width, height=height,
                  min_depth=min_depth, pixel_noise_px=pixel_noise_px, outlier_fraction=outlier_fraction)

    return SimSequence(
        t_imu=t_imu,
        gyro_true=st["angular_velocity"],
        acc_true=st["specific_force"],
        **meas,
        p=st["position"],
        q=st["quaternion"],
        v=st["velocity"],
        a=st["acceleration"],
        t_cam=t_cam,
        body_poses=body,
        camera_poses=cams,
        cam_velocity=sc["velocity"],
        cam_bias_gyro=interpolate_rows(t_imu, meas["bias_gyro"], t_cam),
        cam_bias_acc=interpolate_rows(t_imu, meas["bias_acc"], t_cam),
        cam_imu_index=(np.searchsorted(t_imu, t_cam + 1e-12, side="right") - 1).astype(np.int64),
        landmarks=landmarks,
        **obs,
        T_bc=T_bc,
        gravity=g_w,
        scenario=traj.name,
        duration=duration,
        imu_rate=imu_rate,
        camera_rate=camera_rate,
        imu_noise=bool(imu_noise),
        gyro_noise_density=sg,
        acc_noise_density=sa,
        gyro_random_walk=sbg,
        acc_random_walk=sba,
        pixel_noise_px=pixel_noise_px,
        focal=focal,
        width=width,
        height=height,
        min_depth=min_depth,
        n_house=int(house.shape[0]),
        seed=seed,
    )
