"""Static initialization: a run's first state from the IMU alone, while the body is at rest.

The IMU measurement model of the lecture (seed eqs. 25-26, with this package's
``g_w = (0, 0, 9.81)``: ``a_w = R_wb (ã − b_a − n_a) − g_w``) at rest, ``a_w = 0`` and
``ω = 0``, says what the samples hold::

    ã_k = R_wbᵀ g_w + b_a + n_a,k        ω̃_k = b_g + n_g,k

Over ``N`` samples of a rest window the means ``ā``, ``ω̄`` therefore give

* the **gyro bias** ``b_g = ω̄`` (to ``σ_g,d / √N``, the per-sample noise ``σ_g,d``);
* the **gravity direction** in the body, ``ā / |ā|``, hence roll and pitch:
  ``R_wb = R_z(ψ) R_y(θ) R_x(φ)`` with ``R_wb ā ∥ g_w`` and the given heading ``ψ`` (yaw is
  unobservable from gravity; it is undefined when the body's x axis is vertical);
* the accelerometer bias **along gravity**, ``b_a = (|ā| − |g_w|) ā / |ā|``.  Its
  horizontal part cannot be told from a tilt at rest (both rotate ``ā`` the same way): a
  horizontal bias ``b_h`` tilts the estimate by ``|b_h| / |g_w|`` (0.07 m/s², a typical
  MEMS bias, is 0.4°), which the first motion makes observable.

Position and velocity are zero (the frame's origin is where the body rests).  Whether
the body rests is tested from the IMU over blocks of ``block`` seconds: a body at rest,
even one that vibrates (EuRoC's MAV with its rotors running, ~1 m/s² and ~0.05 rad/s
of sample spread), has block means that stay put, while moving shifts them.  The spread
(largest minus smallest, per axis) of the block means must stay within ``max_acc_spread``
and ``max_gyro_spread``: by default :data:`ACC_SPREAD` and :data:`GYRO_SPREAD`, or six
times the block mean's noise under the IMU model when that is larger.  On EuRoC
V1_01_easy, 1 s windows of the first 5 s (at rest) spread by ≤ 0.13 m/s² and
≤ 0.012 rad/s, every window after take-off by ≥ 0.16 m/s² and ≥ 0.098 rad/s.  A window
that moves is refused with the statistic that failed, so that the caller can wait for
rest or initialize otherwise.  The IMU cannot tell rest from a turn at a *constant*
rate (it reads as a gyro bias) or from a constant velocity; zero parallax in the images
can.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ...lie import so3
from ...imu import G_W, ImuNoise

__all__ = ["StaticInit", "rest_statistics", "static_initialize"]

#: Default rest thresholds: the spread of 0.2 s block means per axis [m/s², rad/s].
ACC_SPREAD = 0.25
GYRO_SPREAD = 0.03


@dataclasses.dataclass(frozen=True)
class StaticInit:
    """The state of a body at rest, from :func:`static_initialize`.

    ``t`` the time of the window's last sample, ``pose`` ``[p, q_wb]`` (7,) with ``p = 0``,
    ``speed_bias`` ``[v, b_a, b_g]`` (9,) with ``v = 0``; ``samples`` used; the window's
    means ``acc_mean``, ``gyro_mean`` (3,) and the spreads of its block means per axis,
    ``acc_spread``, ``gyro_spread`` (3,) (the rest test);
    ``tilt_sigma`` [rad] and ``gyro_bias_sigma`` [rad/s] the standard errors of the means
    (the samples' own spread over ``√N``; the horizontal accelerometer bias adds
    ``|b_h| / |g|`` to the tilt's error)."""

    t: float
    pose: np.ndarray
    speed_bias: np.ndarray
    samples: int
    acc_mean: np.ndarray
    gyro_mean: np.ndarray
    acc_spread: np.ndarray
    gyro_spread: np.ndarray
    tilt_sigma: float
    gyro_bias_sigma: float

    @property
    def acc_norm(self) -> float:
        """``|ā|`` [m/s²]: gravity plus the accelerometer bias along it."""
        return float(np.linalg.norm(self.acc_mean))


def _samples(t, acc, gyr):
    t = np.asarray(t, np.float64)
    acc, gyr = np.asarray(acc, np.float64), np.asarray(gyr, np.float64)
    if t.ndim != 1 or acc.shape != (t.size, 3) or gyr.shape != (t.size, 3):
        raise ValueError(f"static initialization: expected t (N,), acc (N, 3), gyr (N, 3), got {t.shape}, "
                         f"{acc.shape}, {gyr.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(acc)) and np.all(np.isfinite(gyr))):
        raise ValueError("static initialization: the IMU samples must be finite")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("static initialization: the IMU timestamps must increase strictly")
    return t, acc, gyr


def rest_statistics(t, acc, gyr, block: float = 0.2) -> dict:
    """Statistics of the rest test of IMU samples ``t (N,)``, ``acc``, ``gyr (N, 3)``: the
    means, the per-axis standard deviations, the spread (max − min per axis) of the means
    over consecutive blocks of ``block`` seconds (``acc_spread``, ``gyro_spread``), the
    samples per block and the median sample period."""
    t, acc, gyr = _samples(t, acc, gyr)
    period = float(np.median(np.diff(t)))
    B = max(int(round(block / period)), 1)
    n = (t.size // B) * B
    if n < 2 * B:
        raise ValueError(f"static initialization: {t.size} samples make fewer than two blocks of {block:g} s")
    a, g = (x[:n].reshape(-1, B, 3).mean(axis=1) for x in (acc, gyr))
    return dict(acc_mean=acc.mean(axis=0), gyro_mean=gyr.mean(axis=0), acc_std=acc.std(axis=0, ddof=1),
                gyro_std=gyr.std(axis=0, ddof=1), acc_spread=np.ptp(a, axis=0), gyro_spread=np.ptp(g, axis=0),
                block_samples=B, period=period)


def _thresholds(noise: ImuNoise | None, period: float, B: int, max_acc_spread, max_gyro_spread):
    """The bounds of the block means' spread: the given ones, else the defaults or six times
    a block mean's noise under the IMU model (``σ_d / √B`` per axis), the larger."""
    if noise is None:
        sa = sg = 0.0
    elif noise.mode == "vins":  # VINS-Mono's values are per-sample standard deviations
        sa, sg = float(noise.acc_noise_density), float(noise.gyro_noise_density)
    else:
        sa, sg = float(noise.acc_noise_density) / np.sqrt(period), float(noise.gyro_noise_density) / np.sqrt(period)
    acc = max(ACC_SPREAD, 6.0 * sa / np.sqrt(B)) if max_acc_spread is None else float(max_acc_spread)
    gyr = max(GYRO_SPREAD, 6.0 * sg / np.sqrt(B)) if max_gyro_spread is None else float(max_gyro_spread)
    return acc, gyr


def _attitude(up_b, yaw):
    """``q_wb`` with the world's up axis at ``up_b`` (unit, body frame) and the ZYX heading
    ``yaw``: ``R_wb = R_z(ψ) R_y(θ) R_x(φ)``, whose ``R_wbᵀ e_z = (−sin θ, sin φ cos θ,
    cos φ cos θ)`` gives pitch ``θ`` and roll ``φ``."""
    pitch = np.arctan2(-up_b[0], np.hypot(up_b[1], up_b[2]))
    roll = np.arctan2(up_b[1], up_b[2])
    q = so3.mul(so3.exp(np.array([0.0, 0.0, yaw])), so3.mul(so3.exp(np.array([0.0, pitch, 0.0])),
                                                             so3.exp(np.array([roll, 0.0, 0.0]))))
    return np.asarray(so3.normalize(q))


def static_initialize(t, acc, gyr, *, noise: ImuNoise | None = None, gravity=G_W, duration: float = 1.0,
                      yaw: float = 0.0, block: float = 0.2, max_acc_spread: float | None = None,
                      max_gyro_spread: float | None = None) -> StaticInit:
    """The state at rest from the IMU samples of the first ``duration`` seconds of
    ``t (N,)``, ``acc``, ``gyr (N, 3)`` (module docstring: ``b_g = ω̄``, ``R_wb`` from
    ``ā ∥ g_w`` and the ZYX heading ``yaw`` [rad], ``b_a = (|ā| − |g|) ā/|ā|``,
    ``p = v = 0``); ``gravity`` is ``(0, 0, g)``, the world's z axis up.

    The rest test (module docstring): the block means over ``block`` seconds may spread
    by ``max_acc_spread`` [m/s²] and ``max_gyro_spread`` [rad/s] per axis (defaults
    :data:`ACC_SPREAD`, :data:`GYRO_SPREAD`, or six times the block mean's noise under
    ``noise``, a :class:`jaxvio.imu.ImuNoise`, if larger).  Raises ``ValueError`` saying
    what failed: too few samples, or a window that moves."""
    t, acc, gyr = _samples(t, acc, gyr)
    gravity = np.asarray(gravity, np.float64)
    if gravity.shape != (3,) or not (np.all(np.isfinite(gravity)) and gravity[2] > 0 and gravity[0] == gravity[1] == 0):
        raise ValueError(f"static initialization: gravity must be (0, 0, g) with g > 0 (a world frame with z up), "
                         f"got {gravity}")
    if not (np.isfinite(duration) and duration > 0) or not np.isfinite(yaw):
        raise ValueError(f"static initialization: duration must be > 0 and yaw finite, got {duration}, {yaw}")
    if noise is not None and not isinstance(noise, ImuNoise):
        raise ValueError(f"static initialization: noise must be a jaxvio.imu.ImuNoise, got {type(noise).__name__}")
    keep = t <= t[0] + duration
    n = int(keep.sum())
    if n < 10:
        raise ValueError(f"static initialization: {n} IMU samples in the first {duration:g} s; at least 10 are "
                         "needed (a longer duration, or more samples)")
    if not (np.isfinite(block) and 0 < block <= duration / 2):
        raise ValueError(f"static initialization: block must be in (0, duration / 2], got {block}")
    st = rest_statistics(t[keep], acc[keep], gyr[keep], block)
    acc_max, gyro_max = _thresholds(noise, st["period"], st["block_samples"], max_acc_spread, max_gyro_spread)
    if st["acc_spread"].max() > acc_max or st["gyro_spread"].max() > gyro_max:
        raise ValueError(
            f"static initialization: the IMU is not at rest over [{t[0]:.3f}, {t[0] + duration:.3f}] s: its "
            f"{block:g} s means spread by {st['acc_spread'].max():.3g} m/s² (at rest at most {acc_max:.3g}) and "
            f"{st['gyro_spread'].max():.3g} rad/s (at most {gyro_max:.3g}); start where the body rests, or "
            "initialize from a known state")
    a = st["acc_mean"]
    a_norm, g_norm = np.linalg.norm(a), np.linalg.norm(gravity)
    q_wb = _attitude(a / a_norm, yaw)  # R_wb ā ∥ g_w
    b_a = (a_norm - g_norm) * a / a_norm
    pose = np.concatenate([np.zeros(3), q_wb])
    speed_bias = np.concatenate([np.zeros(3), b_a, st["gyro_mean"]])
    return StaticInit(t=float(t[keep][-1]), pose=pose, speed_bias=speed_bias, samples=n, acc_mean=a,
                      gyro_mean=st["gyro_mean"], acc_spread=st["acc_spread"],
                      gyro_spread=st["gyro_spread"],
                      tilt_sigma=float(st["acc_std"].max() / (g_norm * np.sqrt(n))),
                      gyro_bias_sigma=float(st["gyro_std"].max() / np.sqrt(n)))
