"""IMU noise levels (:class:`ImuNoise`), its two modes and the step covariance of seed eq. 44.

The 18-dim step noise is ``[n_a,k, n_g,k, n_a,k+1, n_g,k+1, n_ba, n_bg]`` (seed eq. 44);
its propagation is :mod:`jaxvio.imu.propagation`.

Midpoint integration uses every interior sample in two consecutive steps (as the
``k+1`` sample of one step and the ``k`` sample of the next).  VINS-Mono propagates
``Σ ← F Σ Fᵀ + G Q Gᵀ`` with a fresh, independent ``[n_k, n_{k+1}]`` in every step,
i.e. it treats the two uses of a sample as independent noises.  Each use enters with
weight ½, so the white-noise part of the covariance comes out about *half* of what
the per-sample noise actually produces (``2·(½)² = ½`` instead of ``1²``).

:class:`ImuNoise` therefore has two modes, and :func:`~jaxvio.imu.preintegrate` two propagations:

* ``ImuNoise(σ_a, σ_g, σ_ba, σ_bg)`` (``mode="continuous"``, the default) takes
  continuous-time densities (Kalibr / EuRoC ``sensor.yaml`` units) and uses a
  per-sample noise model whose correlation across steps is carried exactly: the
  propagated state is augmented with the current sample's noise ``m_k = [n_a,k, n_g,k]``
  (21 dims) and::

      [δx_{k+1}]   [F  G_k ] [δx_k]   [G_{k+1}  G_b] [m_{k+1}]
      [m_{k+1} ] = [0   0  ] [m_k ] + [  I       0 ] [n_b    ]

  where ``G_k = G[:, 0:6]``, ``G_{k+1} = G[:, 6:12]``, ``G_b = G[:, 12:18]``.  Sample
  ``k`` has variance ``σ²/Δt_k`` (``Δt_k`` the sample period: the mean of its two
  adjacent intervals, or ``sample_period`` if given) and the bias-driving noise has
  variance ``σ_b²/δt`` so that ``G_b``'s ``I δt`` gives a random-walk increment of
  variance ``σ_b² δt``.  The per-step 18×18 matrix of :meth:`ImuNoise.covariance` is::

      Q(δt) = diag(σ_a²/δt I₃, σ_g²/δt I₃, σ_a²/δt I₃, σ_g²/δt I₃, σ_ba²/δt I₃, σ_bg²/δt I₃)

* ``ImuNoise.vins(acc_n, gyr_n, acc_w, gyr_w)`` (``mode="vins"``) takes VINS-Mono's
  configuration values as they are and reproduces its propagation: independent noise
  per step with the constant::

      Q = diag(acc_n² I₃, gyr_n² I₃, acc_n² I₃, gyr_n² I₃, acc_w² I₃, gyr_w² I₃)

  (no ``δt`` scaling; all ``δt`` factors are in ``G``, so the bias increment per step has
  variance ``acc_w² δt²``).  To describe densities ``σ`` sampled at period ``Δt`` in
  this mode, ``acc_n = σ_a/√Δt``, ``acc_w = σ_ba/√Δt``; because of the double use
  above, a consistent white-noise level needs ``acc_n = σ_a √(2/Δt)`` instead.

Measured on the Monte-Carlo test (``tests/test_imu_trajectory.py``: 1 s at 200 Hz on the
course trajectory, EuRoC densities ×10, 4000 noisy realisations, statistic
``tr(P⁻¹S) − 9 + ln(det P / det S)`` over ``[δα, δθ, δβ]``, 0 for a perfect match,
sampling floor ≈ 0.011): default (correlated) 0.0090; VINS-Mono propagation with
``acc_n = σ_a/√Δt`` etc. 1.83 — its rotation variance is exactly half the empirical
one; VINS propagation with ``acc_n = σ_a √(2/Δt)`` 0.0090.  Details in
:data:`MONTE_CARLO_NOTE`.

``propagation`` in :func:`~jaxvio.imu.preintegrate` overrides the mode's choice
(``"correlated"`` / ``"independent"``) for experiments.

Not modelled: the sample at a keyframe time belongs to two consecutive segments, so
neighbouring IMU factors are slightly correlated through it; each factor's own
covariance is right, their cross-covariance (one sample, weight ½δt) is ignored, as
everywhere else.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .validation import _concrete

Array = jnp.ndarray

MONTE_CARLO_NOTE = """\
Monte Carlo consistency, tests/test_imu_trajectory.py: one 1 s segment at 200 Hz of
the course trajectory, EuRoC densities x10, true bias random walk, 4000 realisations;
statistic tr(P^-1 S) - 9 + ln(det P / det S) over [dalpha, dtheta, dbeta]
(0 for S = P; sampling floor about 45/4000 = 0.011):

  ImuNoise(densities), correlated per-sample propagation (default)   0.0090
    same with jacobian="first_order" (seed blocks)                   0.0090
  ImuNoise(densities), propagation="independent"                     1.830
  ImuNoise.vins(acc_n=sigma_a/sqrt(dt), gyr_n=sigma_g/sqrt(dt),
                acc_w=sigma_ba/sqrt(dt), gyr_w=sigma_bg/sqrt(dt))    1.830
  ImuNoise.vins(acc_n=sigma_a*sqrt(2/dt), gyr_n=sigma_g*sqrt(2/dt),
                same acc_w, gyr_w)                                   0.0090

(other seeds: default 0.013 / 0.011, VINS 1.79 / 1.73).  Empirical / predicted
variances in VINS mode: dtheta 2.00, dalpha 1.6, dbeta 1.4 (their bias-walk part
is modelled correctly); in the default mode all within 1 +- 0.03."""


def _pytree_dataclass(*meta_fields):
    """Register a frozen dataclass as a pytree whose leaves are its fields other than the
    static ``meta_fields``; unflattening bypasses ``__init__``."""

    def wrap(cls):
        data_fields = tuple(f.name for f in dataclasses.fields(cls) if f.name not in meta_fields)

        def flatten(obj):
            return tuple(getattr(obj, f) for f in data_fields), tuple(getattr(obj, f) for f in meta_fields)

        def unflatten(meta, children):
            obj = object.__new__(cls)
            for f, v in zip(data_fields, children):
                object.__setattr__(obj, f, v)
            for f, v in zip(meta_fields, meta):
                object.__setattr__(obj, f, v)
            return obj

        jax.tree_util.register_pytree_node(cls, flatten, unflatten)
        return cls

    return wrap


_NOISE_FIELDS = ("acc_noise_density", "gyro_noise_density", "acc_random_walk", "gyro_random_walk")
_NOISE_MODES = ("continuous", "vins")


@_pytree_dataclass("mode")
@dataclasses.dataclass(frozen=True)
class ImuNoise:
    """IMU noise levels; a pytree whose ``mode`` is static.

    ``mode="continuous"`` (constructor): continuous-time densities as in Kalibr /
    EuRoC ``sensor.yaml`` — ``acc_noise_density`` σ_a [m/s²/√Hz],
    ``gyro_noise_density`` σ_g [rad/s/√Hz], ``acc_random_walk`` σ_ba [m/s³/√Hz],
    ``gyro_random_walk`` σ_bg [rad/s²/√Hz].  A sample taken with period ``Δt`` has
    white noise of variance ``σ²/Δt``; over a step ``δt`` a bias moves by a random
    increment of variance ``σ_b² δt``.  Discrete 18×18 step covariance
    (:meth:`covariance`)::

        Q(δt) = diag(σ_a²/δt, σ_g²/δt, σ_a²/δt, σ_g²/δt, σ_ba²/δt, σ_bg²/δt) ⊗ I₃

    :func:`preintegrate` uses it per *sample* and carries the correlation between
    the two steps that share a sample (module docstring).

    ``mode="vins"`` (:meth:`vins`): VINS-Mono's ``acc_n, gyr_n, acc_w, gyr_w`` stored
    in the same four fields, used as they are::

        Q = diag(acc_n², gyr_n², acc_n², gyr_n², acc_w², gyr_w²) ⊗ I₃   (no δt)

    with independent noise per step, exactly as VINS-Mono's ``integration_base.h``.

    Values must be finite and non-negative (``ValueError`` naming the field).
    """

    acc_noise_density: float
    gyro_noise_density: float
    acc_random_walk: float
    gyro_random_walk: float
    mode: str = "continuous"

    def __post_init__(self):
        if self.mode not in _NOISE_MODES:
            raise ValueError(f"ImuNoise.mode must be one of {_NOISE_MODES}, got {self.mode!r}")
        for name in _NOISE_FIELDS:
            value = getattr(self, name)
            c = _concrete(value)
            if c is None:
                continue
            if c.shape != ():
                raise ValueError(f"ImuNoise.{name} must be a scalar, got shape {c.shape}")
            if not np.isfinite(c):
                raise ValueError(f"ImuNoise.{name} must be finite, got {float(c)!r}")
            if c < 0:
                raise ValueError(f"ImuNoise.{name} must be non-negative, got {float(c)!r}")

    @classmethod
    def vins(cls, acc_n, gyr_n, acc_w, gyr_w) -> "ImuNoise":
        """VINS-Mono's ``acc_n, gyr_n, acc_w, gyr_w`` config values, used as they are."""
        return cls(acc_n, gyr_n, acc_w, gyr_w, mode="vins")

    @classmethod
    def euroc(cls) -> "ImuNoise":
        """The ADIS16448 densities of the EuRoC ``sensor.yaml``."""
        return cls(2.0e-3, 1.6968e-4, 3.0e-3, 1.9393e-5)

    def _arr(self, name):
        return jnp.asarray(getattr(self, name), dtype=jnp.float64)

    def _variances(self, acc_name, gyro_name, x):
        """Per-axis variances of the named accelerometer and gyro levels for a sample period
        or a step ``x``: ``σ²/x`` (``"continuous"``) or ``σ²`` (``"vins"``), each of ``x``'s shape."""
        a, g = self._arr(acc_name), self._arr(gyro_name)
        if self.mode == "vins":
            one = jnp.ones_like(jnp.asarray(x, dtype=jnp.float64))
            return a * a * one, g * g * one
        return a * a / x, g * g / x

    def _sample_scalars(self, period):
        """Per-axis variances ``(n_a, n_g)`` of one sample taken with ``period`` (each of
        ``period``'s shape; the three axes are equal)."""
        return self._variances("acc_noise_density", "gyro_noise_density", period)

    def _bias_scalars(self, dt):
        """Per-axis variances ``(n_ba, n_bg)`` of the bias-driving noise for a step ``dt``."""
        return self._variances("acc_random_walk", "gyro_random_walk", dt)

    @staticmethod
    def _by_axis(pair):
        a, g = (x[..., None] for x in pair)
        shape = a.shape[:-1] + (3,)
        return jnp.concatenate([jnp.broadcast_to(a, shape), jnp.broadcast_to(g, shape)], axis=-1)

    def sample_variances(self, period) -> Array:
        """Variances ``[n_a (3), n_g (3)]`` of one sample taken with ``period`` (..., 6)."""
        return self._by_axis(self._sample_scalars(jnp.asarray(period, dtype=jnp.float64)))

    def bias_variances(self, dt) -> Array:
        """Variances ``[n_ba (3), n_bg (3)]`` of the bias-driving noise for a step ``dt``."""
        return self._by_axis(self._bias_scalars(jnp.asarray(dt, dtype=jnp.float64)))

    def covariance(self, dt) -> Array:
        """The 18×18 discrete step covariance ``Q`` (formulas in the class docstring)."""
        s = self.sample_variances(dt)
        return jnp.diag(jnp.concatenate([s, s, self.bias_variances(dt)]))
