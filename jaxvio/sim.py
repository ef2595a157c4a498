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
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .lie import pose, so3

__all__ = [
    "K_STANDARD",
    "SCENARIOS",
    "R_BC",
    "T_BC",
    "Trajectory",
    "SimSequence",
    "simulate",
    "trajectory",
    "standard_trajectory",
    "static_trajectory",
    "constant_twist_trajectory",
    "pure_rotation_trajectory",
    "euler_zyx_to_quat",
    "euler_rates_to_body_rates",
    "house_landmarks",
]

K_STANDARD = math.pi / 10.0
SCENARIOS = ("standard", "static", "constant_twist", "pure_rotation")

#: Rotation camera -> body of the course's extrinsic: optical axis = −x_body.
R_BC = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: ``T_bc`` (camera in body) as a pose (7,).
T_BC = pose.make(np.array([0.05, 0.04, 0.03]), so3.from_matrix(R_BC))


# ---------------------------------------------------------------------------
# Rotation helpers (jnp, differentiable; scalar inputs)
# ---------------------------------------------------------------------------


def euler_zyx_to_quat(rpy) -> jnp.ndarray:
    """Quaternion of ``R = Rz(yaw) Ry(pitch) Rx(roll)``, i.e. ``qz ⊗ qy ⊗ qx``.

    ``rpy = (roll, pitch, yaw)``.  Smooth in the angles (no sign normalization).
    """
    r, p, y = rpy[0], rpy[1], rpy[2]
    z0 = jnp.zeros_like(r)
    qx = jnp.stack([jnp.cos(r / 2), jnp.sin(r / 2), z0, z0])
    qy = jnp.stack([jnp.cos(p / 2), z0, jnp.sin(p / 2), z0])
    qz = jnp.stack([jnp.cos(y / 2), z0, z0, jnp.sin(y / 2)])
    return so3.mul(qz, so3.mul(qy, qx))


def euler_rates_to_body_rates(rpy, rpy_dot) -> jnp.ndarray:
    """Body angular velocity ``ω_b = E(roll, pitch) · rpy_dot`` for the ZYX convention.

    From ``R_wbᵀ Ṙ_wb = [ω_b]×`` with ``R = Rz Ry Rx``:
    ``ω_b = ṙ e_x + ṗ Rxᵀ e_y + ẏ Rxᵀ Ryᵀ e_z``.
    """
    r, p = rpy[0], rpy[1]
    cr, sr, cp, sp = jnp.cos(r), jnp.sin(r), jnp.cos(p), jnp.sin(p)
    zero, one = jnp.zeros_like(r), jnp.ones_like(r)
    E = jnp.array([[one, zero, -sp], [zero, cr, sr * cp], [zero, -sr, cr * cp]])
    return E @ jnp.asarray(rpy_dot)


# ---------------------------------------------------------------------------
# Trajectories
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Trajectory:
    """An analytic body trajectory; every callable takes a scalar time ``t`` [s].

    ``position`` ``p_wb(t)`` (3,), ``velocity`` ``v_w(t)`` (3,), ``acceleration``
    ``a_w(t)`` (3,), ``quaternion`` ``q_wb(t)`` (4,) and ``angular_velocity``
    ``ω_b(t)`` (3,, body frame).  They are written with ``jax.numpy`` so that
    ``jax.jacfwd`` can check the closed-form derivatives against the position and
    rotation functions.
    """

    name: str
    position: Callable
    velocity: Callable
    acceleration: Callable
    quaternion: Callable
    angular_velocity: Callable

    @functools.cached_property
    def _evaluator(self):
        # One compiled program per trajectory (fixed chunk size) instead of
        # one eager dispatch -- and one compilation -- per operation and shape.
        def ev(t, g):
            out = {k: jax.vmap(getattr(self, k))(t) for k in _KEYS}
            out["specific_force"] = jax.vmap(lambda q, a: so3.rotate(so3.conj(q), a + g))(
                out["quaternion"], out["acceleration"]
            )
            return out

        return jax.jit(ev)

    def evaluate(self, t, gravity=(0.0, 0.0, 9.81)) -> dict:
        """Every quantity at the times ``t`` (N,), as float64 numpy arrays.

        Keys: ``position``, ``velocity``, ``acceleration``, ``quaternion``,
        ``angular_velocity`` and ``specific_force`` ``R_wbᵀ (a_w + g_w)``.
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        n = t.shape[0]
        # Fixed-size chunks: a single compilation per trajectory, whatever N is.
        n_pad = max(_CHUNK, -(-n // _CHUNK) * _CHUNK)
        tp = np.concatenate([t, np.full(n_pad - n, t[-1] if n else 0.0)])
        g = jnp.asarray(np.asarray(gravity, dtype=np.float64).reshape(3))
        parts = [self._evaluator(jnp.asarray(tp[i : i + _CHUNK]), g) for i in range(0, n_pad, _CHUNK)]
        return {
            k: np.concatenate([np.asarray(p[k], dtype=np.float64) for p in parts])[:n] for k in parts[0]
        }

    def imu(self, t, gravity=(0.0, 0.0, 9.81)) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free, bias-free ``(gyro, acc)`` at times ``t``: ``ω_b`` and ``R_wbᵀ(a_w + g_w)``."""
        s = self.evaluate(t, gravity)
        return s["angular_velocity"], s["specific_force"]


_KEYS = ("position", "velocity", "acceleration", "quaternion", "angular_velocity")
_CHUNK = 1024


def _euler_trajectory(name, pos, vel, acc, rpy, rpy_dot) -> Trajectory:
    return Trajectory(
        name=name,
        position=pos,
        velocity=vel,
        acceleration=acc,
        quaternion=lambda t: euler_zyx_to_quat(rpy(t)),
        angular_velocity=lambda t: euler_rates_to_body_rates(rpy(t), rpy_dot(t)),
    )


def _standard_rpy(t):
    return jnp.stack([0.1 * jnp.cos(t), 0.2 * jnp.sin(t), K_STANDARD * t])


def _standard_rpy_dot(t):
    return jnp.stack([-0.1 * jnp.sin(t), 0.2 * jnp.cos(t), K_STANDARD * jnp.ones_like(t)])


def standard_trajectory() -> Trajectory:
    """The course's ellipse: ``p = (15 cos Kt + 5, 20 sin Kt + 5, sin 10Kt + 5)``."""
    K = K_STANDARD

    def pos(t):
        return jnp.stack([15 * jnp.cos(K * t) + 5, 20 * jnp.sin(K * t) + 5, jnp.sin(10 * K * t) + 5])

    def vel(t):
        return jnp.stack([-15 * K * jnp.sin(K * t), 20 * K * jnp.cos(K * t), 10 * K * jnp.cos(10 * K * t)])

    def acc(t):
        return jnp.stack(
            [-15 * K**2 * jnp.cos(K * t), -20 * K**2 * jnp.sin(K * t), -100 * K**2 * jnp.sin(10 * K * t)]
        )

    return _euler_trajectory("standard", pos, vel, acc, _standard_rpy, _standard_rpy_dot)


def static_trajectory(p0=(20.0, 5.0, 5.0), rpy=(0.1, 0.0, 0.0)) -> Trajectory:
    """Standing still; by default at the standard sequence's start pose."""
    p0 = jnp.asarray(p0, dtype=jnp.float64)
    rpy = jnp.asarray(rpy, dtype=jnp.float64)
    zeros = lambda t: jnp.zeros(3) * t  # noqa: E731  (keeps t in the graph)
    return _euler_trajectory("static", lambda t: p0 + 0.0 * t, zeros, zeros, lambda t: rpy + 0.0 * t, zeros)


def pure_rotation_trajectory(p0=(5.0, 5.0, 5.0)) -> Trajectory:
    """The standard attitude (roll, pitch, yaw) = (0.1 cos t, 0.2 sin t, Kt) at a fixed point."""
    p0 = jnp.asarray(p0, dtype=jnp.float64)
    zeros = lambda t: jnp.zeros(3) * t  # noqa: E731
    return _euler_trajectory(
        "pure_rotation", lambda t: p0 + 0.0 * t, zeros, zeros, _standard_rpy, _standard_rpy_dot
    )


def constant_twist_trajectory(
    omega_b=(0.0, 0.0, K_STANDARD),
    v_b=(0.0, 15.0 * K_STANDARD, 0.0),
    p0=(20.0, 5.0, 5.0),
    q0=(1.0, 0.0, 0.0, 0.0),
) -> Trajectory:
    """Constant body angular velocity ``ω_b`` and constant body-frame velocity ``v_b``.

    ``R(t) = R0 Exp(ω t)``, ``p(t) = p0 + R0 J_l(ω t) v_b t`` (since
    ``∫₀ᵗ Exp(ω s) ds = J_l(ω t) t``), ``v_w = R(t) v_b``, ``a_w = R(t) (ω × v_b)``.
    The defaults give a level circle of radius 15 m about (5, 5, 5), the camera
    looking at its centre.
    """
    w = jnp.asarray(omega_b, dtype=jnp.float64)
    vb = jnp.asarray(v_b, dtype=jnp.float64)
    p0 = jnp.asarray(p0, dtype=jnp.float64)
    q0 = jnp.asarray(q0, dtype=jnp.float64)
    q0 = so3.normalize(q0)
    wxv = jnp.cross(w, vb)

    def quat(t):
        return so3.mul(q0, so3.exp(w * t))

    return Trajectory(
        name="constant_twist",
        position=lambda t: p0 + so3.rotate(q0, so3.left_jacobian(w * t) @ vb * t),
        velocity=lambda t: so3.rotate(quat(t), vb),
        acceleration=lambda t: so3.rotate(quat(t), wxv),
        quaternion=quat,
        angular_velocity=lambda t: w + 0.0 * t,
    )


def trajectory(name: str = "standard", **kwargs) -> Trajectory:
    """The named scenario's trajectory (``kwargs`` go to its factory)."""
    factories = _FACTORIES
    if name not in factories:
        raise ValueError(f"unknown scenario {name!r}; choose one of {SCENARIOS}")
    if not kwargs:
        return _default_trajectory(name)
    return factories[name](**kwargs)


@functools.lru_cache(maxsize=None)
def _default_trajectory(name: str) -> Trajectory:
    # Shared instances, so their compiled evaluators are reused across calls.
    return _FACTORIES[name]()


_FACTORIES = {
    "standard": standard_trajectory,
    "static": static_trajectory,
    "constant_twist": constant_twist_trajectory,
    "pure_rotation": pure_rotation_trajectory,
}


# ---------------------------------------------------------------------------
# Landmarks
# ---------------------------------------------------------------------------


def house_landmarks() -> np.ndarray:
    """36 points of a gabled house on the footprint ``[0, 10]²`` (M, 3).

    Corners and edge midpoints of the walls (z = 0, 3.25, 6.5), the two gable
    apexes and the ridge midpoint (z = 10), points halfway up the gables, the four
    corners of a 2 m × 3 m door in the y = 0 wall and the corners and centre of a
    4 m × 2 m window in the x = 10 wall.
    """
    pts = []
    corners = [(0, 0), (10, 0), (10, 10), (0, 10)]
    mids = [(5, 0), (10, 5), (5, 10), (0, 5)]
    pts += [(x, y, 0.0) for x, y in corners]  # ground corners
    pts += [(x, y, 6.5) for x, y in corners]  # eave corners
    pts += [(x, y, 3.25) for x, y in corners]  # vertical edge midpoints
    pts += [(x, y, 0.0) for x, y in mids]  # ground edge midpoints
    pts += [(x, y, 6.5) for x, y in mids]  # eave edge midpoints
    pts += [(0, 5, 10.0), (10, 5, 10.0), (5, 5, 10.0)]  # ridge ends and middle
    pts += [(0, 2.5, 8.25), (0, 7.5, 8.25), (10, 2.5, 8.25), (10, 7.5, 8.25)]  # gable edges
    pts += [(4, 0, 0.0), (6, 0, 0.0), (6, 0, 3.0), (4, 0, 3.0)]  # door
    pts += [(10, 3, 3.5), (10, 7, 3.5), (10, 7, 5.5), (10, 3, 5.5), (10, 5, 4.5)]  # window
    out = np.asarray(pts, dtype=np.float64)
    assert out.shape == (36, 3)
    return out


def _random_cloud(rng: np.random.Generator, n: int, centre=(5.0, 5.0), radius=10.0, z_range=(0.0, 10.0)):
    r = radius * np.sqrt(rng.uniform(size=n))
    phi = rng.uniform(0.0, 2.0 * np.pi, size=n)
    z = rng.uniform(z_range[0], z_range[1], size=n)
    return np.stack([centre[0] + r * np.cos(phi), centre[1] + r * np.sin(phi), z], axis=1)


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
        inner = np.nonzero((t > t0 + 1e-9) & (t < t1 - 1e-9))[0]
        ts = np.concatenate([[t0], t[inner], [t1]])
        interp = lambda x: np.stack([np.interp(ts, t, x[:, i]) for i in range(3)], axis=1)  # noqa: E731
        return ts, interp(acc), interp(gyr)

    def imu_noise_model(self):
        """The noise densities as a ``jaxvio.imu.ImuNoise`` (imported on demand)."""
        from .imu import ImuNoise

        return ImuNoise(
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
    """Simulate a visual-inertial sequence; see the module docstring for the model.

    ``scenario`` is one of :data:`SCENARIOS` or a :class:`Trajectory`.  Noise
    densities are continuous-time: gyro [rad/s/√Hz], accelerometer [m/s²/√Hz],
    gyro bias random walk [rad/s²/√Hz], accelerometer bias random walk
    [m/s³/√Hz].  ``gravity`` is the magnitude of ``g_w = [0, 0, gravity]``.
    ``T_bc`` defaults to :data:`T_BC`.  The same ``seed`` gives the same sequence.
    ``outlier_fraction`` in ``[0, 1]``: the share of observations replaced by uniform
    random image points (module docstring, *Outliers*).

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

    seq = np.random.SeedSequence(seed)
    rng_lm, rng_imu, rng_px = (np.random.default_rng(s) for s in seq.spawn(3))

    # ---- IMU ----------------------------------------------------------------
    n_imu = _n_samples(duration, imu_rate)
    t_imu = np.arange(n_imu, dtype=np.float64) / imu_rate
    dt = 1.0 / imu_rate
    st = traj.evaluate(t_imu, g_w)
    gyro_true, acc_true = st["angular_velocity"], st["specific_force"]
    if imu_noise:
        steps_g = rng_imu.standard_normal((n_imu - 1, 3)) * (sbg * math.sqrt(dt))
        steps_a = rng_imu.standard_normal((n_imu - 1, 3)) * (sba * math.sqrt(dt))
        bias_g = bg0 + np.concatenate([np.zeros((1, 3)), np.cumsum(steps_g, axis=0)])
        bias_a = ba0 + np.concatenate([np.zeros((1, 3)), np.cumsum(steps_a, axis=0)])
        n_g = rng_imu.standard_normal((n_imu, 3)) * (sg / math.sqrt(dt))
        n_a = rng_imu.standard_normal((n_imu, 3)) * (sa / math.sqrt(dt))
    else:
        bias_g = np.broadcast_to(bg0, (n_imu, 3)).copy()
        bias_a = np.broadcast_to(ba0, (n_imu, 3)).copy()
        n_g = n_a = np.zeros((n_imu, 3))
    gyro = gyro_true + bias_g + n_g
    acc = acc_true + bias_a + n_a

    # ---- camera poses ---------------------------------------------------------
    n_cam = _n_samples(duration, camera_rate)
    t_cam = np.arange(n_cam, dtype=np.float64) / camera_rate
    if snap_camera_to_imu:
        idx = np.clip(np.round(t_cam * imu_rate).astype(np.int64), 0, n_imu - 1)
        t_cam = t_imu[idx]
    t_cam = t_cam[t_cam <= t_imu[-1] + 1e-12]
    n_cam = t_cam.shape[0]
    sc = traj.evaluate(t_cam)
    body = pose.make(sc["position"], sc["quaternion"])
    cams = pose.camera_from_body(body, T_bc)  # T_wc = T_wb · T_bc
    cam_imu_index = np.searchsorted(t_imu, t_cam + 1e-12, side="right") - 1
    interp = lambda x: np.stack([np.interp(t_cam, t_imu, x[:, i]) for i in range(3)], axis=1)  # noqa: E731

    # ---- landmarks and observations ----------------------------------------
    house = house_landmarks()
    landmarks = np.concatenate([house, _random_cloud(rng_lm, n_random_landmarks)], axis=0)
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
        rng_out = np.random.default_rng(seq.spawn(1)[0])  # a fourth stream: the others are unchanged
        pick = rng_out.choice(uv.shape[0], size=n_out, replace=False)
        px_out = rng_out.uniform([0.0, 0.0], [width, height], size=(n_out, 2))
        uv = np.array(uv, dtype=np.float64)
        uv[pick] = (px_out - [cx, cy]) / focal
        outlier[pick] = True

    return SimSequence(
        t_imu=t_imu,
        gyro_true=gyro_true,
        acc_true=acc_true,
        gyro=gyro,
        acc=acc,
        bias_gyro=bias_g,
        bias_acc=bias_a,
        p=st["position"],
        q=st["quaternion"],
        v=st["velocity"],
        a=st["acceleration"],
        t_cam=t_cam,
        body_poses=body,
        camera_poses=cams,
        cam_velocity=sc["velocity"],
        cam_bias_gyro=interp(bias_g),
        cam_bias_acc=interp(bias_a),
        cam_imu_index=cam_imu_index.astype(np.int64),
        landmarks=landmarks,
        obs_frame=obs_frame.astype(np.int64),
        obs_landmark=obs_landmark.astype(np.int64),
        obs_uv=uv,
        obs_uv_true=uv_true,
        obs_outlier=outlier,
        n_visible=visible.sum(axis=1).astype(np.int64),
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
        sigma_uv=sigma_uv,
        focal=focal,
        cx=cx,
        cy=cy,
        width=width,
        height=height,
        min_depth=min_depth,
        n_house=int(house.shape[0]),
        seed=seed,
    )
