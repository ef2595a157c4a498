"""IMU preintegration: midpoint steps, their Jacobians, covariance and bias correction.

Conventions (``docs/DESIGN.md``, seed lecture eqs. 25-47 and 77-78):

* measurements ``ω̃ = ω_b + b_g + n_g`` and ``ã = q_bw (a_w + g_w) + b_a + n_a`` with
  ``g_w = [0, 0, 9.81]`` (world z up), so an IMU at rest reads ``ã ≈ +9.81 ẑ_b``;
* the delta state is ``(α, q, β, b_a, b_g)``: position-like, rotation ``q_{b_i b_k}``
  (Hamilton ``[w, x, y, z]``), velocity-like, and the biases used to integrate;
* its 15-dim error state is ``[δα, δθ, δβ, δb_a, δb_g]`` with the rotation perturbed on
  the right, ``q ⊞ δθ = q ⊗ Exp(δθ)`` (see :func:`state_plus` / :func:`state_minus`);
* the 18-dim step noise is ``[n_a,k, n_g,k, n_a,k+1, n_g,k+1, n_ba, n_bg]`` (seed eq. 44).

One midpoint step (seed eq. 34), with ``â_k = ã_k − b_a``::

    ω      = ½(ω̃_k + ω̃_{k+1}) − b_g
    q_{k+1} = normalize(q_k ⊗ Exp(ω δt))
    a      = ½(R_k â_k + R_{k+1} â_{k+1})
    α_{k+1} = α_k + β_k δt + ½ a δt²,   β_{k+1} = β_k + a δt,   biases unchanged.

The seed writes the rotation update as ``q_k ⊗ [1, ½ω δt]``, which is first order and
not unit; here the exact ``Exp(ω δt)`` is used and the product re-normalised (the
difference per step is ``O(|ω δt|²)`` in the quaternion norm).  ``δt`` here is the
sample interval ``t_{k+1} − t_k``.

Two sets of step Jacobians ``F = ∂δx_{k+1}/∂δx_k`` (15×15), ``G = ∂δx_{k+1}/∂n``
(15×18) are provided, selected with ``jacobian=``:

* ``"first_order"``: the blocks of seed eqs. 45-47 exactly as printed, which replace
  ``exp(−[ω δt]×)`` by ``I − [ω]× δt`` and the right Jacobian ``J_r(ω δt)`` by ``I``.
  They differ from the true derivative of the step by ``O(δt²)`` per block.
* ``"exact"`` (default): the same block layout with ``exp(−[ω δt]×)`` and ``J_r(ω δt)``
  kept, which equal ``jax.jacfwd`` of the step (in the error-state coordinates above)
  to round-off.  The cost is the same; with it the bias Jacobians of
  :func:`preintegrate` are the exact derivatives of the integrated deltas.

Noise model and the double use of samples
-----------------------------------------
Midpoint integration uses every interior sample in two consecutive steps (as the
``k+1`` sample of one step and the ``k`` sample of the next).  VINS-Mono propagates
``Σ ← F Σ Fᵀ + G Q Gᵀ`` with a fresh, independent ``[n_k, n_{k+1}]`` in every step,
i.e. it treats the two uses of a sample as independent noises.  Each use enters with
weight ½, so the white-noise part of the covariance comes out about *half* of what
the per-sample noise actually produces (``2·(½)² = ½`` instead of ``1²``).

:class:`ImuNoise` therefore has two modes, and :func:`preintegrate` two propagations:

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

``propagation`` in :func:`preintegrate` overrides the mode's choice
(``"correlated"`` / ``"independent"``) for experiments.

Not modelled: the sample at a keyframe time belongs to two consecutive segments, so
neighbouring IMU factors are slightly correlated through it; each factor's own
covariance is right, their cross-covariance (one sample, weight ½δt) is ignored, as
everywhere else.

Propagation in 3×3 blocks, and many segments at once
---------------------------------------------------
:func:`preintegrate` and :func:`preintegrate_batch` share one implementation
(``_propagate``): the deltas, ``J`` and ``Σ`` are propagated as 3×3 blocks, without
forming F (15×15), G (15×18) or the 21-dim state in the scan.  Most blocks of F and G
are I or 0 (rows/columns ``[α, θ, β, b_a, b_g]``): with them, and with ``P_{θ b_a} = 0``,
``P_{b_a b_g} = 0``, ``P_{bb}`` diagonal, ``J_{θ b_a} = 0``, a step needs about 30 3×3
products instead of the dense ``A Σ Aᵀ`` (2·21³ multiply-adds).  The θ error is
carried in frame i (``δθ̃ = R_k δθ``), where f22 becomes I for ``jacobian="exact"``;
the accelerometer columns of G are rotations times scalars, so with the isotropic
sample noise of :class:`ImuNoise` they add multiples of I.  The correlated noise is
carried as the pending gyro columns of the last step instead of the 21-dim state.
Derivations: the comment block above ``_left_blocks``; the result equals the dense
``F Σ Fᵀ + G Q Gᵀ`` with F, G of :func:`midpoint_step` to round-off (measured ≤ 1e-14
relative, ``tests/test_imu_batch.py``).  The dense builders ``_jacobians_exact`` /
``_jacobians_first_order`` stay as the reference and for :func:`midpoint_step`.

All arrays in ``_propagate`` put the segment axis last (structure of arrays), so every
operation is a loop over contiguous segments.  :func:`preintegrate_batch` integrates S
segments of n samples (optionally ragged, ``counts=``) in chunks of 128 segments, one
``lax.scan`` over the samples per chunk, and gives per segment the result of
:func:`preintegrate` (to 1e-12, measured ~1e-18).  On XLA:CPU three implementation choices
mattered (measured): no ``jnp.stack``/transposes inside the loop (products as sums of
broadcast products), values used by several products stored once (``mat``: a division by
a runtime 1.0), the scan carry packed into a few arrays; the chunk size keeps a chunk's
working set in the L2 cache.  Throughput against GTSAM: ``scripts/bench_imu.py``.

Bias correction and re-propagation
----------------------------------
:func:`correct` applies seed eq. 77 with ``J`` from eq. 78 (``J ← F J``)::

    α(b) ≈ α + J^α_ba δb_a + J^α_bg δb_g,   β(b) ≈ β + J^β_ba δb_a + J^β_bg δb_g,
    q(b) ≈ q ⊗ Exp(J^q_bg δb_g)

(the seed's ``[1, ½ J δb_g]`` is replaced by the exact ``Exp``).  Its error is
``O(|δb|²)``.  :func:`repropagate` integrates the raw samples again at a new
linearisation bias; the samples are stored in the result by default
(``keep_samples=True``) or passed in.  :func:`update_bias` re-propagates only when the
bias moved beyond thresholds (``lax.cond``, usable under ``jit``).

Validation
----------
:func:`preintegrate` (and :func:`preintegrate_batch`, per segment) checks its inputs (when
they are concrete, i.e. outside ``jit``) and raises ``ValueError`` naming the argument: shapes, fewer than two samples,
non-real dtypes, non-finite values, non-increasing or duplicate timestamps.  Real
inputs of any precision are widened to float64 (float32 data give the result of
their float64 copy exactly); with JAX's 64-bit mode off it raises ``RuntimeError``
(:func:`jaxvio.validate.require_x64`).  Intervals longer than
``max_gap`` are reported (:class:`ImuGapWarning` or ``ValueError``, ``on_gap=``).  Inputs
are never modified.  Timestamps are seconds; subtract a reference time from large
absolute stamps first (a float64 at 1.4e9 s resolves only ~2e-7 s).

The IMU factor built on these deltas (its residual, analytic Jacobians and whitening)
is :mod:`jaxvio.factors.imu`, one layer up: it imports this module, never the reverse.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from functools import partial
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .lie import so3
from . import validate as _validate
from .factors.state_layout import POSE_P, POSE_Q, R_BA, R_BG, R_P, R_Q, R_V, SB_BA, SB_BG, SB_V

Array = jnp.ndarray

#: Gravity in the world frame, z up (DESIGN.md): ``g_w`` of the measurement model above.
G_W = np.array([0.0, 0.0, 9.81])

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


class ImuGapWarning(UserWarning):
    """An interval between IMU samples is longer than ``max_gap``."""


# --------------------------------------------------------------------------------------
# helpers


def _concrete(x):
    """``np.asarray(x)`` if ``x`` has a concrete value, else ``None`` (a tracer)."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x)
    except Exception:  # pragma: no cover - other abstract values
        return None


def _pytree_dataclass(data_fields, meta_fields):
    """Register a frozen dataclass as a pytree; unflattening bypasses ``__init__``."""

    def wrap(cls):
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


# --------------------------------------------------------------------------------------
# noise


_NOISE_FIELDS = ("acc_noise_density", "gyro_noise_density", "acc_random_walk", "gyro_random_walk")
_NOISE_MODES = ("continuous", "vins")


@_pytree_dataclass(_NOISE_FIELDS, ("mode",))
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

    def _sample_scalars(self, period):
        """Per-axis variances ``(n_a, n_g)`` of one sample taken with ``period`` (each of
        ``period``'s shape; the three axes are equal)."""
        sa, sg = self._arr("acc_noise_density"), self._arr("gyro_noise_density")
        if self.mode == "vins":
            one = jnp.ones_like(jnp.asarray(period, dtype=jnp.float64))
            return sa * sa * one, sg * sg * one
        return sa * sa / period, sg * sg / period

    def _bias_scalars(self, dt):
        """Per-axis variances ``(n_ba, n_bg)`` of the bias-driving noise for a step ``dt``."""
        wa, wg = self._arr("acc_random_walk"), self._arr("gyro_random_walk")
        if self.mode == "vins":
            one = jnp.ones_like(jnp.asarray(dt, dtype=jnp.float64))
            return wa * wa * one, wg * wg * one
        return wa * wa / dt, wg * wg / dt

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


# --------------------------------------------------------------------------------------
# the midpoint step


class DeltaState(NamedTuple):
    """Preintegrated delta state ``(α, q, β, b_a, b_g)`` (a pytree)."""

    alpha: Array
    q: Array
    beta: Array
    b_a: Array
    b_g: Array

    @classmethod
    def start(cls, b_a, b_g) -> "DeltaState":
        """The state at the start of a segment: zero deltas, identity rotation."""
        b_a = jnp.asarray(b_a, dtype=jnp.float64)
        b_g = jnp.asarray(b_g, dtype=jnp.float64)
        z = jnp.zeros(3)
        return cls(z, so3.identity(), z, b_a, b_g)


def state_plus(x: DeltaState, d: Array) -> DeltaState:
    """``x ⊞ [δα, δθ, δβ, δb_a, δb_g]`` with ``q ⊗ Exp(δθ)``."""
    return DeltaState(x.alpha + d[R_P], so3.plus(x.q, d[R_Q]), x.beta + d[R_V], x.b_a + d[R_BA], x.b_g + d[R_BG])


def state_minus(x1: DeltaState, x0: DeltaState) -> Array:
    """``x1 ⊟ x0`` (15,) so that ``x0 ⊞ (x1 ⊟ x0) = x1``."""
    return jnp.concatenate(
        [x1.alpha - x0.alpha, so3.minus(x1.q, x0.q), x1.beta - x0.beta, x1.b_a - x0.b_a, x1.b_g - x0.b_g]
    )


# Structure-of-arrays helpers.  A 3-vector is an array (3, *B), a 3×3 matrix (3, 3, *B)
# and a scalar (*B): the batch axes B trail, so every operation below is elementwise over
# contiguous lanes (with B = () they are the plain single-element operations).  Products
# are written as sums of broadcast products, without jnp.stack / transposes: on XLA:CPU
# a concatenate or transpose inside a fused loop made that loop several times slower
# (measured with jax.profiler on the batched propagation).

_SKEW = np.array(
    [[[0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0, 0, 1], [0, 0, 0], [-1, 0, 0]], [[0, -1, 0], [1, 0, 0], [0, 0, 0]]],
    dtype=np.float64,
)


def _eye3(ref):
    """I₃ shaped (3, 3, 1, ...) to broadcast against scalars shaped like ``ref``."""
    return jnp.asarray(np.eye(3).reshape((3, 3) + (1,) * jnp.ndim(ref)))


def _hat(v):
    """[v]× = Σᵢ vᵢ Eᵢ with the constant generators Eᵢ (no concatenation)."""
    e = jnp.asarray(_SKEW.reshape((3, 3, 3) + (1,) * (jnp.ndim(v) - 1)))
    return v[0] * e[0] + v[1] * e[1] + v[2] * e[2]


def _mm(a, b):
    """a b."""
    return a[:, 0, None] * b[None, 0] + a[:, 1, None] * b[None, 1] + a[:, 2, None] * b[None, 2]


def _mmT(a, b):
    """a bᵀ."""
    return a[:, 0, None] * b[None, :, 0] + a[:, 1, None] * b[None, :, 1] + a[:, 2, None] * b[None, :, 2]


def _mTm(a, b):
    """aᵀ b."""
    return a[0, :, None] * b[None, 0] + a[1, :, None] * b[None, 1] + a[2, :, None] * b[None, 2]


def _mv(a, v):
    """a v."""
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _outer(u, v):
    return u[:, None] * v[None, :]


def _rot(w, v):
    """R of the unit quaternion ``(w, v)``: ``(w² − v·v) I + 2 v vᵀ + 2 w [v]×`` (= so3.to_matrix)."""
    return (w * w - _dot(v, v)) * _eye3(w) + 2.0 * _outer(v, v) + 2.0 * w * _hat(v)


def _qmul(w1, v1, w2, v2):
    """Hamilton product, ``w = w1 w2 − v1·v2``, ``v = w1 v2 + w2 v1 + v1 × v2`` (= so3.mul)."""
    return w1 * w2 - _dot(v1, v2), w1 * v2 + w2 * v1 + _mv(_hat(v1), v2)


def _angle(phi):
    """``(θ², small, θ, sin θ/2, cos θ/2)`` of a rotation vector, each evaluated once.

    ``small`` and the Taylor branches below are those of :mod:`jaxvio.lie.so3`."""
    theta_sq = _dot(phi, phi)
    small = theta_sq < so3._SMALL
    theta = jnp.sqrt(jnp.where(small, 1.0, theta_sq))
    return theta_sq, small, theta, jnp.sin(0.5 * theta), jnp.cos(0.5 * theta)


def _exp_q(phi, ang):
    """``Exp(φ) = (cos θ/2, sin(θ/2)/θ · φ)`` (= so3.exp)."""
    theta_sq, small, theta, s, c = ang
    w = jnp.where(small, 1.0 - theta_sq / 8.0 + theta_sq**2 / 384.0, c)
    k = jnp.where(small, 0.5 - theta_sq / 48.0 + theta_sq**2 / 3840.0, s / theta)
    return w, k * phi


def _right_jacobian(phi, ang):
    """``J_r(φ) = I − (1 − cos θ)/θ² [φ]× + (θ − sin θ)/θ³ [φ]×²`` (= so3.right_jacobian), with
    ``1 − cos θ = 2 sin²(θ/2)``, ``sin θ = 2 sin(θ/2) cos(θ/2)`` and ``[φ]×² = φφᵀ − θ² I``."""
    theta_sq, small, theta, s, c = ang
    a = jnp.where(small, 0.5 - theta_sq / 24.0 + theta_sq**2 / 720.0, 2.0 * s * s / (theta * theta))
    b = jnp.where(
        small, 1.0 / 6.0 - theta_sq / 120.0 + theta_sq**2 / 5040.0, (theta - 2.0 * s * c) / (theta * theta * theta)
    )
    return (1.0 - b * theta_sq) * _eye3(theta_sq) - a * _hat(phi) + b * _outer(phi, phi)


def _no_mat(x):
    return x


def _midpoint(qw, qv, alpha, beta, b_a, b_g, acc0, gyr0, acc1, gyr1, dt, R0=None, at0=None, mat=_no_mat):
    """Seed eq. 34 on structure-of-arrays operands (``q = (qw, qv)``).

    ``R0 = R(q_k)`` and ``at0 = R_k â_k`` may be passed in (they are the previous step's
    ``R1``, ``at1``).  ``mat`` marks the values to be stored (see :func:`_propagate`).
    Returns ``(qw1, qv1, alpha1, beta1)`` and the step's intermediate values.
    """
    w = 0.5 * (gyr0 + gyr1) - b_g
    phi = mat(w * dt)
    theta_sq, small, theta, sh, ch = _angle(phi)
    ang = (theta_sq, small, mat(theta), mat(sh), mat(ch))
    ew, ev = _exp_q(phi, ang)
    ew, ev = mat(ew), mat(ev)
    nw, nv = _qmul(qw, qv, ew, ev)
    n = mat(jnp.sqrt(nw * nw + _dot(nv, nv)))
    qw1, qv1 = mat(nw / n), mat(nv / n)
    a0h, a1h = mat(acc0 - b_a), mat(acc1 - b_a)
    if R0 is None:
        R0 = mat(_rot(qw, qv))
    if at0 is None:
        at0 = mat(_mv(R0, a0h))
    R1 = mat(_rot(qw1, qv1))
    at1 = mat(_mv(R1, a1h))
    a = 0.5 * (at0 + at1)
    alpha1 = alpha + beta * dt + 0.5 * a * dt * dt
    beta1 = beta + a * dt
    aux = dict(w=w, phi=phi, ang=ang, a0h=a0h, a1h=a1h, R0=R0, R1=R1, at0=at0, at1=at1, a=a)
    return (qw1, qv1, alpha1, beta1), aux


def _step_state(x: DeltaState, acc0, gyr0, acc1, gyr1, dt, n=None):
    """Seed eq. 34 with exact ``Exp``; ``n`` is the optional 18-vector of noises."""
    if n is not None:
        acc0, gyr0 = acc0 + n[0:3], gyr0 + n[3:6]
        acc1, gyr1 = acc1 + n[6:9], gyr1 + n[9:12]
    (qw1, qv1, alpha1, beta1), aux = _midpoint(x.q[0], x.q[1:], x.alpha, x.beta, x.b_a, x.b_g, acc0, gyr0, acc1,
                                               gyr1, dt)
    nxt = DeltaState(
        alpha1,
        jnp.concatenate([qw1[None], qv1]),
        beta1,
        x.b_a if n is None else x.b_a + n[12:15] * dt,
        x.b_g if n is None else x.b_g + n[15:18] * dt,
    )
    return nxt, (aux["w"], aux["a0h"], aux["a1h"])


def _assemble(f, g):
    """Build F (15×15) and G (15×18) from dicts of 3×3 blocks keyed 'ij' (1-based)."""
    Z = jnp.zeros((3, 3))
    F = jnp.block([[f.get(f"{i}{j}", Z) for j in range(1, 6)] for i in range(1, 6)])
    G = jnp.block([[g.get(f"{i}{j}", Z) for j in range(1, 7)] for i in range(1, 6)])
    return F, G


def _jacobians_first_order(q0, q1, w, a0h, a1h, dt):
    """Seed eqs. 45-47, block by block, as printed (first order in ``δt``)."""
    I = jnp.eye(3)
    R0, R1 = so3.to_matrix(q0), so3.to_matrix(q1)
    A0, A1 = so3.hat(a0h), so3.hat(a1h)
    Wx = I - so3.hat(w) * dt  # I − [ω]× δt  ≈ exp(−[ω δt]×)
    dt2 = dt * dt
    f = {
        "11": I,
        "12": -0.25 * (R0 @ A0 * dt2 + R1 @ A1 @ Wx * dt2),
        "13": I * dt,
        "14": -0.25 * (R0 + R1) * dt2,
        "15": -0.25 * (R1 @ A1 * dt2) * (-dt),
        "22": Wx,
        "25": -I * dt,
        "32": -0.5 * (R0 @ A0 * dt + R1 @ A1 @ Wx * dt),
        "33": I,
        "34": -0.5 * (R0 + R1) * dt,
        "35": -0.5 * (R1 @ A1 * dt) * (-dt),
        "44": I,
        "55": I,
    }
    g12 = -0.25 * (R1 @ A1 * dt2) * (0.5 * dt)
    g32 = -0.5 * (R1 @ A1 * dt) * (0.5 * dt)
    g = {
        "11": 0.25 * R0 * dt2,
        "12": g12,
        "13": 0.25 * R1 * dt2,
        "14": g12,  # g14 = g12
        "22": 0.5 * I * dt,
        "24": 0.5 * I * dt,
        "31": 0.5 * R0 * dt,
        "32": g32,
        "33": 0.5 * R1 * dt,
        "34": g32,  # g34 = g32
        "45": I * dt,
        "56": I * dt,
    }
    return _assemble(f, g)


def _jacobians_exact(q0, q1, w, a0h, a1h, dt):
    """The blocks of eqs. 45-47 without the small-angle approximations.

    With ``φ = ω δt``, ``ΔRᵀ = exp(−[φ]×)`` and ``J_r = J_r(φ)``::

        f22 = ΔRᵀ,  f25 = −J_r δt,  g22 = g24 = ½ J_r δt
        f32 = −½(R_k[â_k]× + R_{k+1}[â_{k+1}]× ΔRᵀ) δt,   f12 = ½ δt f32
        f34 = −½(R_k + R_{k+1}) δt,                       f14 = ½ δt f34
        f35 = ½ R_{k+1}[â_{k+1}]× J_r δt²,                f15 = ½ δt f35
        g31 = ½ R_k δt, g33 = ½ R_{k+1} δt, g32 = g34 = −¼ R_{k+1}[â_{k+1}]× J_r δt²
        g11 = ¼ R_k δt², g13 = ¼ R_{k+1} δt², g12 = g14 = ½ δt g32
        f11 = f33 = f44 = f55 = I,  f13 = I δt,  g45 = g56 = I δt
    """
    I = jnp.eye(3)
    R0, R1 = so3.to_matrix(q0), so3.to_matrix(q1)
    A0, A1 = so3.hat(a0h), so3.hat(a1h)
    phi = w * dt
    dRt = so3.to_matrix(so3.exp(phi)).T
    Jr = so3.right_jacobian(phi)
    half = 0.5 * dt
    f32 = -0.5 * (R0 @ A0 + R1 @ A1 @ dRt) * dt
    f34 = -0.5 * (R0 + R1) * dt
    f35 = 0.5 * R1 @ A1 @ Jr * dt * dt
    g32 = -0.25 * R1 @ A1 @ Jr * dt * dt
    f = {
        "11": I,
        "12": half * f32,
        "13": I * dt,
        "14": half * f34,
        "15": half * f35,
        "22": dRt,
        "25": -Jr * dt,
        "32": f32,
        "33": I,
        "34": f34,
        "35": f35,
        "44": I,
        "55": I,
    }
    g31, g33 = 0.5 * R0 * dt, 0.5 * R1 * dt
    g = {
        "11": half * g31,
        "12": half * g32,
        "13": half * g33,
        "14": half * g32,
        "22": 0.5 * Jr * dt,
        "24": 0.5 * Jr * dt,
        "31": g31,
        "32": g32,
        "33": g33,
        "34": g32,
        "45": I * dt,
        "56": I * dt,
    }
    return _assemble(f, g)


_JACOBIANS = {"exact": _jacobians_exact, "first_order": _jacobians_first_order}


def midpoint_step(state: DeltaState, acc0, gyr0, acc1, gyr1, dt, *, noise=None, jacobian: Optional[str] = "exact"):
    """One midpoint step ``k → k+1`` (seed eq. 34) and its error-state Jacobians.

    Args:
      state: :class:`DeltaState` at sample ``k``.
      acc0, gyr0, acc1, gyr1: raw samples ``k`` and ``k+1`` (3,).
      dt: ``t_{k+1} − t_k``.
      noise: optional 18-vector ``[n_a,k, n_g,k, n_a,k+1, n_g,k+1, n_ba, n_bg]`` added
        to the samples and (times ``dt``) to the biases; default none.
      jacobian: ``"exact"`` (default), ``"first_order"`` (seed eqs. 45-47 as printed)
        or ``None`` (skip).

    Returns:
      ``(next_state, F, G)`` with ``F`` (15×15), ``G`` (15×18) in the error state
      ``[δα, δθ, δβ, δb_a, δb_g]`` (``None`` when ``jacobian`` is ``None``).
    """
    if jacobian is not None and jacobian not in _JACOBIANS:
        raise ValueError(f"jacobian must be one of {tuple(_JACOBIANS)} or None, got {jacobian!r}")
    nxt, (w, a0h, a1h) = _step_state(state, acc0, gyr0, acc1, gyr1, dt, noise)
    if jacobian is None:
        return nxt, None, None
    F, G = _JACOBIANS[jacobian](state.q, nxt.q, w, a0h, a1h, dt)
    return nxt, F, G


# --------------------------------------------------------------------------------------
# preintegration


class ImuSamples(NamedTuple):
    """Raw samples of a segment: ``t`` (K+1,), ``acc``, ``gyr`` (K+1, 3)."""

    t: Array
    acc: Array
    gyr: Array


_PRE_DATA = (
    "alpha",
    "beta",
    "q",
    "dt",
    "jacobian",
    "covariance",
    "b_a",
    "b_g",
    "count",
    "max_gap",
    "noise",
    "samples",
)
_PRE_META = ("method", "propagation", "sample_period")


@_pytree_dataclass(_PRE_DATA, _PRE_META)
@dataclasses.dataclass(frozen=True)
class Preintegrated:
    """Result of :func:`preintegrate` (a pytree); of :func:`preintegrate_batch` with a
    leading segment axis on every leaf.

    Static (not leaves): ``method`` (the ``jacobian=`` option used, ``"exact"`` or
    ``"first_order"``), ``propagation`` (``"correlated"`` / ``"independent"``),
    ``sample_period``; :func:`repropagate` reuses them.

    Fields: ``alpha``, ``beta`` (3,), ``q`` (4,) = ``q_{b_i b_j}``; ``dt`` = ``t_K − t_0``;
    ``jacobian`` (15×15) ``∂δx_K/∂δx_0`` (its bias columns are ``J`` of seed eq. 77);
    ``covariance`` (15×15) of ``[δα, δθ, δβ, δb_a, δb_g]``; ``b_a``, ``b_g`` the
    linearisation biases; ``count`` the number of samples; ``max_gap`` the longest
    sample interval; ``noise`` the :class:`ImuNoise`; ``samples`` the raw
    :class:`ImuSamples` (or ``None`` with ``keep_samples=False``).

    Segments of different lengths stack (for ``vmap``) only without samples.
    """

    alpha: Array
    beta: Array
    q: Array
    dt: Array
    jacobian: Array
    covariance: Array
    b_a: Array
    b_g: Array
    count: Array
    max_gap: Array
    noise: ImuNoise
    samples: Optional[ImuSamples]
    method: str = "exact"
    propagation: str = "correlated"
    sample_period: Optional[float] = None

    # Jacobian blocks of seed eq. 77 (the error state is ordered as the IMU residual: jaxvio.factors.state_layout)
    @property
    def J_alpha_ba(self):
        return self.jacobian[..., R_P, R_BA]

    @property
    def J_alpha_bg(self):
        return self.jacobian[..., R_P, R_BG]

    @property
    def J_q_bg(self):
        return self.jacobian[..., R_Q, R_BG]

    @property
    def J_beta_ba(self):
        return self.jacobian[..., R_V, R_BA]

    @property
    def J_beta_bg(self):
        return self.jacobian[..., R_V, R_BG]


_PROPAGATIONS = ("correlated", "independent")


def _sample_periods(dts, sample_period, xp=jnp):
    """Period ``Δt_k`` of each sample (K+1, *B): the mean of its adjacent intervals
    (``xp``: the array module, ``jnp`` or numpy)."""
    if sample_period is not None:
        return xp.full((dts.shape[0] + 1,) + dts.shape[1:], float(sample_period))
    left = xp.concatenate([dts[:1], dts])
    right = xp.concatenate([dts, dts[-1:]])
    return 0.5 * (left + right)


def _bucket(n: int) -> int:
    """Padded sample count: the next power of two, at least 16 (few compilations)."""
    return max(16, 1 << (int(n) - 1).bit_length())


def _pad_samples(t, acc, gyr):
    """Pad a segment to :func:`_bucket` samples.  The padding continues the time grid
    with the last interval and repeats the last sample; its steps are masked out in
    :func:`_preintegrate_core`, so the result equals the unpadded one exactly."""
    extra = _bucket(t.shape[0]) - t.shape[0]
    if extra == 0:
        return t, acc, gyr
    if all(isinstance(a, np.ndarray) for a in (t, acc, gyr)):
        return _pad(np, t, acc, gyr, extra)  # numpy input: no dispatch
    return _padded(t, acc, gyr, extra)


def _pad(xp, t, acc, gyr, extra):
    """:func:`_pad_samples`' padding with the array module ``xp`` (numpy or ``jnp``)."""
    step = t[-1] - t[-2]
    t = xp.concatenate([t, t[-1] + step * xp.arange(1, extra + 1, dtype=t.dtype)])
    acc = xp.concatenate([acc, xp.repeat(acc[-1:], extra, axis=0)])
    gyr = xp.concatenate([gyr, xp.repeat(gyr[-1:], extra, axis=0)])
    return t, acc, gyr


#: :func:`_pad` of JAX arrays as one compiled call (a few small ops).
_padded = jax.jit(partial(_pad, jnp), static_argnums=3)


# --------------------------------------------------------------------------------------
# block-structured propagation (the path preintegrate and preintegrate_batch use)
#
# The error state is propagated with the θ error expressed in frame i,
# δθ̃ = R_k δθ (T_k = diag(I, R_k, I, I, I)), so that the step matrices are
# F̃ = T_{k+1} F T_kᵀ and G̃ = T_{k+1} G; at the end P = T_K⁻¹ P̃ T_K⁻ᵀ and
# J = T_K⁻¹ J̃ (T_0 = I).  With R_{k+1} = R_k exp([φ]×), φ = ω δt, the blocks of seed
# eqs. 45-47 (as in :func:`_jacobians_exact` / :func:`_jacobians_first_order`) become,
# with ã_k = R_k â_k, ã_{k+1} = R_{k+1} â_{k+1}:
#
#     f̃22 = R_{k+1} f22 R_kᵀ          = I   ("exact"),  R_{k+1}(I − [ω]×δt)R_kᵀ ("first_order")
#     f̃25 = R_{k+1} f25               = −Ĵ,   Ĵ = R_{k+1} J_r δt  (J_r = I for "first_order")
#     f̃32 = f32 R_kᵀ                 = −½([ã_k]× + [ã_{k+1}]× f̃22) δt   (= −[a]× δt when f̃22 = I)
#     f̃34 = f34 = −½(R_k + R_{k+1}) δt,   f̃35 = f35 = ½ [ã_{k+1}]× Ĵ δt,   f̃1j = ½δt f̃3j
#     g̃22 = g̃24 = R_{k+1} g22 = ½ Ĵ,   g̃32 = g̃34 = g32 = −½ f̃35,   g̃12 = ½δt g̃32
#
# and the accelerometer columns g11, g13, g31, g33 are R_k or R_{k+1} times a scalar.
# Since the sample noise is isotropic (σ² I per axis, :class:`ImuNoise`) and R Rᵀ = I,
# those columns add scalar multiples of I to P.  The non-zero 3×3 blocks of P (bias
# rows: P_{θ b_a} = 0, P_{b_a b_g} = 0, P_{bb} = σ_b² t I) and of J (J_{θ b_a} = 0, bias
# rows = I, J_{αβ} = (t − t_0) I) are propagated as 3×3 products; nothing 15×15 is formed
# inside the scan.  The correlated propagation (module docstring) keeps, instead of the
# 21-dim state, the "pending" gyro columns E = G_{k+1}[:, n_g] of the last step: the noise
# of sample k enters P once, with the gain U_k = F̃_k E_{k−1} + G̃_k[:, n_g,k] (and
# U_k = R_k·scalars for its accelerometer part), which is F Σ Fᵀ + G Q Gᵀ on the 21-dim
# state with the rows and columns of m_k eliminated.  The result equals the dense
# propagation to round-off (tests/test_imu_batch.py compares with F, G of
# :func:`midpoint_step`).
#
# Materialisation.  XLA:CPU fuses a cheap elementwise producer into every consumer, and
# here most values feed several 3×3 products, which then recompute them (measured 2×
# slower in total).  ``mat`` divides by a runtime 1.0 (exact), which XLA treats as an
# expensive operation and therefore computes once and stores.


def _lm(Phi, X):
    """f̃22 X (``Phi is None`` means f̃22 = I)."""
    return X if Phi is None else _mm(Phi, X)


def _rmT(X, Phi):
    """X f̃22ᵀ."""
    return X if Phi is None else _mmT(X, Phi)


def _left_blocks(method, dt, aux, mat):
    """The blocks of F̃, G̃ listed above, for one step."""
    R0, R1, at0, at1 = aux["R0"], aux["R1"], aux["at0"], aux["at1"]
    A1 = mat(_hat(at1))
    if method == "exact":
        Jh = mat(_mm(R1, mat(_right_jacobian(aux["phi"], aux["ang"]))) * dt)
        Phi = None
        M = mat(-_hat(aux["a"]) * dt)
    else:
        Jh = mat(R1 * dt)
        Phi = mat(_mmT(_mm(R1, _eye3(dt) - _hat(aux["w"]) * dt), R0))
        M = mat(-0.5 * (_hat(at0) + _mm(A1, Phi)) * dt)
    L = mat(0.5 * dt * _mm(A1, Jh))
    return dict(Phi=Phi, Psi=mat(-Jh), M=M, N=mat(-0.5 * (R0 + R1) * dt), L=L, H=mat(0.5 * Jh), K=mat(-0.5 * L))


def _jac_step(J, b, h, dt, mat):
    """``J̃ ← F̃ J̃`` (seed eq. 78) on the non-trivial blocks ``tt tg vt va vg pt pv pa pg``
    (``pv`` is the scalar of J_{αβ} = (t − t_0) I; ``tt`` is None while it is I)."""
    Phi, M = b["Phi"], b["M"]
    tt = None if Phi is None else mat(_mm(Phi, J["tt"]))
    tg = mat(_lm(Phi, J["tg"]) + b["Psi"])
    vt = J["vt"] + (M if Phi is None else _mm(M, J["tt"]))
    va = J["va"] + b["N"]
    vg = J["vg"] + _mm(M, J["tg"]) + b["L"]
    return dict(tt=tt, tg=tg, vt=vt, va=va, vg=vg, pt=J["pt"] + h * (J["vt"] + vt), pv=J["pv"] + dt,
                pa=J["pa"] + h * (J["va"] + va), pg=J["pg"] + h * (J["vg"] + vg))


def _fpf(P, b, h, mat):
    """``F̃ P̃ F̃ᵀ`` (the covariance of seed eq. 44 without its noise) on the blocks of P̃.

    Blocks (row, column) ∈ p = α, t = θ, v = β, a = b_a, g = b_g, stored as pp pt vp pa pg
    tt vt tg vv va vg and the per-axis bias variances a, g; with T = F̃ P̃ and rows
    θ: f̃22, f̃25;  β: I, f̃32, f̃34, f̃35;  α: α + ½δt(β + β')."""
    Phi, Psi, M, N, L = b["Phi"], b["Psi"], b["M"], b["N"], b["L"]
    Ptt, Pvt, Ptg, Pvv, Pva, Pvg = P["tt"], P["vt"], P["tg"], P["vv"], P["va"], P["vg"]
    Ppp, Ppt, Pvp, Ppa, Ppg = P["pp"], P["pt"], P["vp"], P["pa"], P["pg"]
    da, dg = P["a"], P["g"]
    T = {}
    T["tt"] = mat(_lm(Phi, Ptt) + _mmT(Psi, Ptg))
    T["tg"] = mat(_lm(Phi, Ptg) + Psi * dg)
    T["vt"] = mat(Pvt + _mm(M, Ptt) + _mmT(L, Ptg))
    T["vv"] = mat(Pvv + _mmT(M, Pvt) + _mmT(N, Pva) + _mmT(L, Pvg))
    T["vp"] = mat(Pvp + _mmT(M, Ppt) + _mmT(N, Ppa) + _mmT(L, Ppg))
    T["va"] = mat(Pva + N * da)
    T["vg"] = mat(Pvg + _mm(M, Ptg) + L * dg)
    T["pt"] = mat(Ppt + h * (Pvt + T["vt"]))
    T["pp"] = mat(Ppp + h * (Pvp + T["vp"]))
    T["pa"] = mat(Ppa + h * (Pva + T["va"]))
    T["pg"] = mat(Ppg + h * (Pvg + T["vg"]))
    # P_pv = P_vpᵀ, as a product with I (a transpose inside the fused loop is slow)
    T["pv"] = mat(_mTm(Pvp, jnp.broadcast_to(_eye3(h), Pvp.shape)) + h * (Pvv + T["vv"]))
    out = dict(tg=T["tg"], va=T["va"], vg=T["vg"], pa=T["pa"], pg=T["pg"], a=da, g=dg)
    out["tt"] = _rmT(T["tt"], Phi) + _mmT(T["tg"], Psi)
    out["vt"] = _rmT(T["vt"], Phi) + _mmT(T["vg"], Psi)
    out["vv"] = mat(T["vv"] + _mmT(T["vt"], M) + _mmT(T["va"], N) + _mmT(T["vg"], L))
    out["pt"] = _rmT(T["pt"], Phi) + _mmT(T["pg"], Psi)
    out["vp"] = T["vp"] + h * (T["vv"] + out["vv"])
    pv = T["pv"] + _mmT(T["pt"], M) + _mmT(T["pa"], N) + _mmT(T["pg"], L)
    out["pp"] = T["pp"] + h * (T["pv"] + pv)
    return out


def _add_noise(P, W, u, va, vg):
    """``P̃ + W diag(va I₃, vg I₃) Wᵀ`` for one sample's noise (the ``G Q Gᵀ`` of seed eq. 44).

    Its accelerometer gain is ``R·(u_α, u_β)`` (no θ part), its gyro gain has the
    blocks ``W = {pg, tg, vg}``; ``va``, ``vg`` are the per-axis variances."""
    I = _eye3(va)
    out = dict(P)
    out["pp"] = P["pp"] + (va * u[0] * u[0]) * I + vg * _mmT(W["pg"], W["pg"])
    out["pt"] = P["pt"] + vg * _mmT(W["pg"], W["tg"])
    out["vp"] = P["vp"] + (va * u[1] * u[0]) * I + vg * _mmT(W["vg"], W["pg"])
    out["tt"] = P["tt"] + vg * _mmT(W["tg"], W["tg"])
    out["vt"] = P["vt"] + vg * _mmT(W["vg"], W["tg"])
    out["vv"] = P["vv"] + (va * u[1] * u[1]) * I + vg * _mmT(W["vg"], W["vg"])
    return out


def _gyro_columns(b, h):
    """g̃·2 = g̃·4 (the two samples' gyro columns of G̃): blocks pg, tg, vg."""
    return dict(pg=h * b["K"], tg=b["H"], vg=b["K"])


def _take(a, k):
    return lax.dynamic_index_in_dim(a, k, 0, keepdims=False)


def _at(a, idx):
    """``a[idx]`` along axis 0, per lane (``idx`` has the batch shape)."""
    return jnp.take_along_axis(a, jnp.asarray(idx)[None], axis=0)[0]


def _pack(tree):
    """Stack the leaves of a flat dict by shape, so that the scan carries a few arrays (each
    carried array costs a copy kernel per step on XLA:CPU).  Returns ``(arrays, spec)``."""
    groups, spec = {}, []
    for name in sorted(tree):
        v = tree[name]
        if v is None:
            spec.append((name, None, None))
            continue
        g = groups.setdefault(v.shape, [])
        spec.append((name, v.shape, len(g)))
        g.append(v)
    shapes = sorted(groups)
    return tuple(jnp.stack(groups[sh]) for sh in shapes), (tuple(shapes), tuple(spec))


def _unpack(arrays, spec):
    shapes, entries = spec
    by_shape = dict(zip(shapes, arrays))
    return {name: None if sh is None else by_shape[sh][i] for name, sh, i in entries}


def _flat(st, J, P, E):
    """The recursion's state as one flat dict of arrays (a pytree, ``None`` for an absent block)."""
    d = {"s_" + k: v for k, v in zip(_STATE_NAMES, st)}
    for pre, tree in (("J_", J), ("P_", P), ("E_", E)):
        d.update({pre + k: v for k, v in tree.items()})
    return d


def _unflat(d):
    st = tuple(d["s_" + k] for k in _STATE_NAMES)
    J, P, E = ({k[2:]: v for k, v in d.items() if k.startswith(pre)} for pre in ("J_", "P_", "E_"))
    return st, J, P, E


_STATE_NAMES = ("qw", "qv", "alpha", "beta", "R", "at")


def _start(acc0, b_a, method):
    """The recursion's state before the first step: identity deltas, ``J`` of the identity,
    ``P = 0``, no pending sample noise.  ``acc0`` (3, *B) the first accelerometer sample."""
    batch = b_a.shape[1:]
    z3 = jnp.zeros((3, 3) + batch)
    zs = jnp.zeros(batch)
    zv = jnp.zeros((3,) + batch)
    I3 = jnp.broadcast_to(_eye3(zs), (3, 3) + batch)
    state0 = (jnp.ones(batch), zv, zv, zv, I3, acc0 - b_a)  # qw, qv, α, β, R_k, R_k â_k
    J0 = dict(tt=None if method == "exact" else I3, tg=z3, vt=z3, va=z3, vg=z3, pt=z3, pv=zs, pa=z3, pg=z3)
    P0 = dict(pp=z3, pt=z3, vp=z3, pa=z3, pg=z3, tt=z3, vt=z3, tg=z3, vv=z3, va=z3, vg=z3, a=zs, g=zs)
    E0 = dict(pg=z3, tg=z3, vg=z3, dt=zs)
    return _flat(state0, J0, P0, E0)


def _steps(carry, t, acc, gyr, per, b_a, b_g, noise, method, propagation, n_steps, dynamic=False):
    """Run the recursion from ``carry`` over the K intervals of ``t`` (K+1, *B) (the first
    ``n_steps`` (*B) of them, or all with ``None``): one ``lax.scan``.  ``per`` (K+1, *B)
    the sample periods.  ``dynamic`` (one segment, ``n_steps`` a scalar): a loop of
    ``n_steps`` iterations instead, so the cost is that of the samples, not of the
    capacity.  Returns the state after the last step."""
    K = t.shape[0] - 1
    dts = t[1:] - t[:-1]
    d0 = dts.reshape(-1)[0]
    one = d0 / d0  # exactly 1, but not a constant for XLA

    def mat(x):
        return x / one

    correlated = propagation == "correlated"
    packed0, spec = _pack(carry)

    def body(packed, k):
        st, J, P, E = _unflat(_unpack(packed, spec))
        qw, qv, alpha, beta, R0, at0 = st
        dt = _take(dts, k)
        h = 0.5 * dt
        (qw1, qv1, alpha1, beta1), aux = _midpoint(qw, qv, alpha, beta, b_a, b_g, _take(acc, k), _take(gyr, k),
                                                   _take(acc, k + 1), _take(gyr, k + 1), dt, R0, at0, mat)
        b = _left_blocks(method, dt, aux, mat)
        Jn = _jac_step(J, b, h, dt, mat)
        Pn = _fpf(P, b, h, mat)
        wa, wg = noise._bias_scalars(dt)
        Pn["a"] = P["a"] + wa * dt * dt  # G_b Q_b G_bᵀ, G_b = I δt
        Pn["g"] = P["g"] + wg * dt * dt
        va, vg = noise._sample_scalars(_take(per, k))
        if correlated:
            # sample k: acc gain R_k (u_α, u_β), gyro gain U = F̃ E + g̃·2
            hp = 0.5 * E["dt"]
            u_v = hp + h
            u_p = hp * hp + h * (hp + u_v)
            U = dict(tg=mat(_lm(b["Phi"], E["tg"]) + b["H"]), vg=mat(E["vg"] + _mm(b["M"], E["tg"]) + b["K"]))
            U["pg"] = mat(E["pg"] + h * (E["vg"] + U["vg"]))
            Pn = _add_noise(Pn, U, (u_p, u_v), va, vg)
            En = dict(_gyro_columns(b, h), dt=dt)
        else:
            G = _gyro_columns(b, h)
            va1, vg1 = noise._sample_scalars(_take(per, k + 1))
            Pn = _add_noise(Pn, G, (h * h, h), va, vg)
            Pn = _add_noise(Pn, G, (h * h, h), va1, vg1)
            En = E
        new = ((qw1, qv1, alpha1, beta1, aux["R1"], aux["at1"]), Jn, Pn, En)
        new_packed, _ = _pack(_flat(*new))
        if n_steps is not None and not dynamic:
            ok = k < n_steps
            new_packed = tuple(jnp.where(ok, u_, v_) for u_, v_ in zip(new_packed, packed))
        return new_packed, None

    if dynamic:
        packed = lax.fori_loop(0, n_steps, lambda k, p: body(p, k)[0], packed0)
    else:
        packed, _ = lax.scan(body, packed0, jnp.arange(K))
    return _unpack(packed, spec)


def _finish(carry, per_last, noise, method, propagation):
    """The deltas, ``J`` (15×15) and ``P`` (15×15) from the recursion's final state;
    ``per_last`` (*B) the period of the segment's last sample (whose noise is still
    pending in the correlated model)."""
    (qw, qv, alpha, beta, RK, _), J, P, E = _unflat(carry)
    batch = qw.shape
    one = per_last / per_last  # exactly 1, but not a constant for XLA

    def mat(x):
        return x / one

    if propagation == "correlated":  # the last sample's noise, still pending
        hp = 0.5 * E["dt"]
        P = _add_noise(P, E, (hp * hp, hp), *noise._sample_scalars(per_last))
    # back to the right-perturbed θ (module docstring): θ rows and columns times R_Kᵀ
    T = lambda a: jnp.swapaxes(a, 0, 1)  # noqa: E731  (outside the loop)
    Jtt = T(RK) if J["tt"] is None else mat(_mTm(RK, J["tt"]))
    Jtg = mat(_mTm(RK, J["tg"]))
    Ptt = mat(_mm(mat(_mTm(RK, P["tt"])), RK))
    Ptt, Pvv, Ppp = (mat(0.5 * (x + T(x))) for x in (Ptt, P["vv"], P["pp"]))
    Pvt, Ppt, Ptg = mat(_mm(P["vt"], RK)), mat(_mm(P["pt"], RK)), mat(_mTm(RK, P["tg"]))
    Pvp, Ppa, Ppg, Pva, Pvg = P["vp"], P["pa"], P["pg"], P["va"], P["vg"]
    zero = jnp.zeros((3, 3) + batch)
    eye = jnp.broadcast_to(_eye3(jnp.zeros(batch)), (3, 3) + batch)

    def blocks(rows):
        return jnp.concatenate([jnp.concatenate(r, axis=1) for r in rows], axis=0)

    jac = blocks([
        [eye, J["pt"], eye * J["pv"], J["pa"], J["pg"]],
        [zero, Jtt, zero, zero, Jtg],
        [zero, J["vt"], eye, J["va"], J["vg"]],
        [zero, zero, zero, eye, zero],
        [zero, zero, zero, zero, eye],
    ])
    cov = blocks([
        [Ppp, Ppt, T(Pvp), Ppa, Ppg],
        [T(Ppt), Ptt, T(Pvt), zero, Ptg],
        [Pvp, Pvt, Pvv, Pva, Pvg],
        [T(Ppa), zero, T(Pva), eye * P["a"], zero],
        [T(Ppg), T(Ptg), T(Pvg), zero, eye * P["g"]],
    ])
    return dict(alpha=alpha, q=jnp.concatenate([qw[None], qv]), beta=beta, jacobian=jac, covariance=cov)


def _propagate(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period, n_steps, dynamic=False):
    """Midpoint preintegration with block-structured J and P, on structure-of-arrays data.

    ``t`` (K+1, *B), ``acc``, ``gyr`` (K+1, 3, *B), ``b_a``, ``b_g`` (3, *B); ``n_steps``
    (*B) integers or ``None`` (all K intervals); ``dynamic``: see :func:`_steps`.  Returns
    a dict of ``alpha``, ``q``, ``beta`` (·, *B), ``jacobian``, ``covariance``
    (15, 15, *B), ``dt``, ``max_gap`` (*B).
    """
    batch = t.shape[1:]
    K = t.shape[0] - 1
    dts = t[1:] - t[:-1]
    per = _sample_periods(dts, sample_period)
    carry = _steps(_start(acc[0], b_a, method), t, acc, gyr, per, b_a, b_g, noise, method, propagation, n_steps,
                   dynamic)
    last = jnp.full(batch, K) if n_steps is None else n_steps
    out = _finish(carry, _at(per, last), noise, method, propagation)
    valid = jnp.arange(K).reshape((K,) + (1,) * len(batch)) < last
    out.update(dt=_at(t, last) - t[0], max_gap=jnp.max(jnp.where(valid, dts, 0.0), axis=0))
    return out


@partial(jax.jit, static_argnames=("method", "propagation", "sample_period"))
def _preintegrate_core(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period, n_steps):
    """One (padded) segment: midpoint preintegration over its first ``n_steps`` intervals."""
    r = _propagate(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period, n_steps)
    x = DeltaState(r["alpha"], r["q"], r["beta"], b_a, b_g)
    return x, r["jacobian"], r["covariance"], r["dt"], r["max_gap"]


@partial(jax.jit, static_argnames=("method",))
def _piece_start(acc0, b_a, method):
    return _start(acc0, b_a, method)


@partial(jax.jit, static_argnames=("method", "propagation"))
def _piece_steps(carry, t, acc, gyr, per, b_a, b_g, noise, method, propagation, n_steps):
    return _steps(carry, t, acc, gyr, per, b_a, b_g, noise, method, propagation, n_steps)


@partial(jax.jit, static_argnames=("method", "propagation"))
def _piece_finish(carry, per_last, b_a, b_g, noise, method, propagation):
    r = _finish(carry, per_last, noise, method, propagation)
    return DeltaState(r["alpha"], r["q"], r["beta"], b_a, b_g), r["jacobian"], r["covariance"]


def _preintegrate_pieces(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period):
    """A segment of more than :data:`MAX_PIECE` samples, in pieces of that many (the last
    padded as :func:`_pad_samples` pads, its extra steps masked out); consecutive pieces
    share their boundary sample.  The sample periods are those of the whole segment, so
    the result is the one-piece recursion's, step for step."""
    xp = np if all(isinstance(a, np.ndarray) for a in (t, acc, gyr)) else jnp
    n, K = MAX_PIECE, t.shape[0] - 1
    dts = t[1:] - t[:-1]
    per = _sample_periods(dts, sample_period, xp)
    carry = _piece_start(acc[0], b_a, method=method)
    for s in range(0, K, n - 1):
        e = min(s + n - 1, K)  # the piece's last sample
        tc, ac, gc, pc = t[s: e + 1], acc[s: e + 1], gyr[s: e + 1], per[s: e + 1]
        if e - s + 1 < n:
            tc, ac, gc = _pad(xp, tc, ac, gc, n - (e - s + 1))
            pc = xp.concatenate([pc, xp.repeat(pc[-1:], n - pc.shape[0])])
        carry = _piece_steps(carry, tc, ac, gc, pc, b_a, b_g, noise, method=method, propagation=propagation,
                             n_steps=np.int32(e - s))
    x, J, P = _piece_finish(carry, per[-1], b_a, b_g, noise, method=method, propagation=propagation)
    return x, J, P, t[-1] - t[0], xp.max(dts)


def compilation_counts() -> dict[str, int]:
    """Programs compiled so far by :func:`preintegrate`: one per padded length (a power of
    two, 16 to :data:`MAX_PIECE`) and option set (``preintegrate``), and those of the piece
    kernel for longer segments (``preintegrate_piece``); and by :func:`preintegrate_batch`,
    one per padded batch shape and option set (``preintegrate_batch``): new data of a
    shape already seen, or other noise values, reuse a program."""
    return dict(preintegrate=_preintegrate_core._cache_size(), preintegrate_piece=_piece_steps._cache_size(),
                preintegrate_batch=_preintegrate_batch_core._cache_size())


@jax.jit
def _integrate_core(t, acc, gyr, b_a, b_g):
    dts = t[1:] - t[:-1]

    def body(x, xs):
        dt, a0, w0, a1, w1 = xs
        return _step_state(x, a0, w0, a1, w1, dt)[0], None

    x, _ = lax.scan(body, DeltaState.start(b_a, b_g), (dts, acc[:-1], gyr[:-1], acc[1:], gyr[1:]))
    return x


def _validate_samples(t, acc, gyr):
    """Shape and value checks; returns float64 jnp copies."""
    t_shape, a_shape, g_shape = jnp.shape(t), jnp.shape(acc), jnp.shape(gyr)
    if len(t_shape) != 1:
        raise ValueError(f"t must be a 1-D array of timestamps, got shape {t_shape}")
    n = t_shape[0]
    if n < 2:
        raise ValueError(f"t: at least two IMU samples are needed for a segment, got {n}")
    for name, shape in (("acc", a_shape), ("gyr", g_shape)):
        if shape != (n, 3):
            raise ValueError(f"{name} must have shape (len(t), 3) = ({n}, 3), got {shape}")
    tc = _concrete(t)
    if tc is not None:
        _validate.monotonic(tc, "t")  # finite, strictly increasing (names the first bad pair)
    for name, x in (("acc", acc), ("gyr", gyr)):
        xc = _concrete(x)
        if xc is not None:
            if xc.dtype.kind not in "fiu":
                raise ValueError(f"{name} must hold real numbers (float64 preferred), got dtype {xc.dtype}")
            bad = ~np.isfinite(xc).all(axis=1)
            if bad.any():
                raise ValueError(f"{name} has non-finite samples (first at row {int(np.argmax(bad))})")
    return tuple(_as_float64(a) for a in (t, acc, gyr))


def _as_float64(a):
    """A float64 copy: numpy for a concrete value (no device round trip per call; jit takes
    numpy arrays), ``jnp`` for a tracer."""
    return jnp.asarray(a, dtype=jnp.float64) if isinstance(a, jax.core.Tracer) else np.array(a, dtype=np.float64)


def _validate_bias(name, b):
    if jnp.shape(b) != (3,):
        raise ValueError(f"{name} must have shape (3,), got {jnp.shape(b)}")
    bc = _concrete(b)
    if bc is not None and bc.dtype.kind not in "fiu":
        raise ValueError(f"{name} must hold real numbers (float64 preferred), got dtype {bc.dtype}")
    if bc is not None and not np.isfinite(bc).all():
        raise ValueError(f"{name} must be finite, got {bc}")
    return _as_float64(b)


def _check_gaps(t, max_gap, on_gap):
    tc = _concrete(t)
    if tc is None:
        return
    d = np.diff(tc)
    limit = 5.0 * float(np.median(d)) if max_gap is None else float(max_gap)
    big = np.nonzero(d > limit)[0]
    if big.size == 0:
        return
    k = int(big[np.argmax(d[big])])
    msg = (
        f"t: {big.size} IMU interval(s) longer than max_gap = {limit:.6g} s; the longest is "
        f"{d[k]:.6g} s between t[{k}] = {tc[k]!r} and t[{k + 1}] = {tc[k + 1]!r}"
    )
    if on_gap == "raise":
        raise ValueError(msg)
    warnings.warn(msg + " (integrated across with one midpoint step)", ImuGapWarning, stacklevel=3)


def _check_options(noise, jacobian, propagation, sample_period, max_gap, on_gap):
    """The keyword options shared by :func:`preintegrate` and :func:`preintegrate_batch`;
    returns ``(propagation, sample_period)`` resolved."""
    if not isinstance(noise, ImuNoise):
        raise TypeError(f"noise must be an ImuNoise, got {type(noise).__name__}")
    if jacobian not in _JACOBIANS:
        raise ValueError(f"jacobian must be one of {tuple(_JACOBIANS)}, got {jacobian!r}")
    if propagation is None:
        propagation = "independent" if noise.mode == "vins" else "correlated"
    if propagation not in _PROPAGATIONS:
        raise ValueError(f"propagation must be one of {_PROPAGATIONS} or None, got {propagation!r}")
    if on_gap not in ("warn", "raise"):
        raise ValueError(f"on_gap must be 'warn' or 'raise', got {on_gap!r}")
    if max_gap is not None and not (float(max_gap) > 0):  # math.inf disables the gap check
        raise ValueError(f"max_gap must be positive, got {max_gap!r}")
    if sample_period is not None:
        try:
            sample_period = _validate.positive(sample_period, "sample_period")
        except ValueError:
            raise ValueError(f"sample_period must be a positive finite number, got {sample_period!r}") from None
    return propagation, sample_period


def preintegrate(
    t,
    acc,
    gyr,
    b_a,
    b_g,
    noise: ImuNoise,
    *,
    jacobian: str = "exact",
    propagation: Optional[str] = None,
    sample_period: Optional[float] = None,
    max_gap: Optional[float] = None,
    on_gap: str = "warn",
    keep_samples: bool = True,
) -> Preintegrated:
    """Preintegrate the samples of one segment ``[t_0, t_K]`` with ``lax.scan``.

    Args:
      t: (K+1,) strictly increasing timestamps [s].
      acc, gyr: (K+1, 3) raw accelerometer [m/s²] and gyroscope [rad/s] samples.
      b_a, b_g: (3,) linearisation biases.
      noise: :class:`ImuNoise`.
      jacobian: ``"exact"`` (default) or ``"first_order"`` step Jacobians
        (:func:`midpoint_step`); used for ``J ← F J`` and the covariance.
      propagation: ``"correlated"`` (per-sample noise, default for continuous
        densities) or ``"independent"`` (per-step noise, VINS-Mono; default for
        ``ImuNoise.vins``).  See the module docstring.
      sample_period: the IMU's sample period for the per-sample variance ``σ²/Δt``;
        default the mean of each sample's adjacent intervals.
      max_gap: longest allowed sample interval [s]; default 5 × the median interval;
        ``math.inf`` disables the check.
      on_gap: ``"warn"`` (:class:`ImuGapWarning`, then integrate) or ``"raise"``.
      keep_samples: store the samples in the result for :func:`repropagate`.

    Returns:
      :class:`Preintegrated`; ``J`` starts from ``I`` and ``Σ`` from ``0``.
    """
    _validate.require_x64("preintegrate")
    propagation, sample_period = _check_options(noise, jacobian, propagation, sample_period, max_gap, on_gap)
    t, acc, gyr = _validate_samples(t, acc, gyr)
    b_a = _validate_bias("b_a", b_a)
    b_g = _validate_bias("b_g", b_g)
    _check_gaps(t, max_gap, on_gap)
    return _build(t, acc, gyr, b_a, b_g, noise, jacobian, propagation, sample_period, keep_samples)


#: Samples per compiled piece of one segment.  A longer segment (a camera gap, or minutes
#: at rest) is integrated piece by piece, the recursion's state carried from one to the
#: next (:func:`_preintegrate_pieces`), so no length compiles more than the buckets up to
#: this one and one piece kernel.  10 s at 200 Hz is one piece.
MAX_PIECE = 2048


def _build(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period, keep_samples):
    if t.shape[0] > MAX_PIECE:
        x, J, P, dt, gap = _preintegrate_pieces(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period)
    else:
        tp, ap, gp = _pad_samples(t, acc, gyr)
        # (numpy scalars: a jnp scalar made here would cost an eager dispatch per call)
        x, J, P, dt, gap = _preintegrate_core(tp, ap, gp, b_a, b_g, noise, method, propagation, sample_period,
                                              np.int32(t.shape[0] - 1))
    return Preintegrated(
        alpha=x.alpha,
        beta=x.beta,
        q=x.q,
        dt=dt,
        jacobian=J,
        covariance=P,
        b_a=b_a,
        b_g=b_g,
        count=np.asarray(t.shape[0]),
        max_gap=gap,
        noise=noise,
        samples=ImuSamples(t, acc, gyr) if keep_samples else None,
        method=method,
        propagation=propagation,
        sample_period=sample_period,
    )


def preintegrate_masked(t, acc, gyr, count, b_a, b_g, noise: ImuNoise, *, jacobian: str = "exact",
                        propagation: Optional[str] = None, sample_period: Optional[float] = None) -> Preintegrated:
    """:func:`preintegrate` of the first ``count`` samples of fixed-capacity buffers
    ``t`` (S,), ``acc``, ``gyr`` (S, 3), for use inside ``jit`` (the estimator's compiled
    step, :mod:`jaxvio.vio.estimator.step`).  ``count`` (2 ≤ count ≤ S) may be traced: the
    recursion is a loop of ``count − 1`` steps, so a short segment in a long buffer costs
    its own steps only.  Values are not checked (the caller validates at its boundary).
    The result equals :func:`preintegrate` of ``t[:count]`` (without samples; ``count`` and
    ``max_gap`` as arrays)."""
    propagation, sample_period = _check_options(noise, jacobian, propagation, sample_period, None, "warn")
    t, acc, gyr = (jnp.asarray(a, jnp.float64) for a in (t, acc, gyr))
    i = jnp.arange(t.shape[0])
    last = jnp.asarray(count, jnp.int32) - 1
    inside = i <= last
    # the samples beyond count continue the time grid with the last interval and repeat the
    # last reading, as _pad does, so that the last sample's period is the unpadded one
    step = t[last] - t[last - 1]
    tp = jnp.where(inside, t, t[last] + step * (i - last))
    ap, gp = (jnp.where(inside[:, None], a, a[last]) for a in (acc, gyr))
    r = _propagate(tp, ap, gp, b_a, b_g, noise, jacobian, propagation, sample_period, last, dynamic=True)
    return Preintegrated(alpha=r["alpha"], beta=r["beta"], q=r["q"], dt=r["dt"], jacobian=r["jacobian"],
                         covariance=r["covariance"], b_a=jnp.asarray(b_a), b_g=jnp.asarray(b_g),
                         count=jnp.asarray(count), max_gap=r["max_gap"], noise=noise, samples=None, method=jacobian,
                         propagation=propagation, sample_period=sample_period)


#: Segments per chunk in :func:`preintegrate_batch`: a chunk's working set (some hundred
#: 3×3 blocks of 8·128 bytes) stays in the CPU's L2 cache.  1024 segments in one piece
#: were 1.7× slower, 32-64 per chunk lose to the per-kernel overhead (measured).
_CHUNK = 128


@partial(jax.jit, static_argnames=("S", "method", "propagation", "sample_period", "ragged"))
def _preintegrate_batch_core(t, acc, gyr, b_a, b_g, noise, counts, S, method, propagation, sample_period, ragged):
    """Chunks of C segments, structure of arrays: ``t`` (nc, n, C), ``acc``, ``gyr``
    (nc, n, 3, C), ``b_a``, ``b_g`` (nc, 3, C), ``counts`` (nc, C) (used only if ``ragged``);
    the chunks are integrated one after the other (``lax.map``).  Returns the fields of
    the :class:`Preintegrated` for the first S segments, segments first."""
    n = t.shape[1]

    def lanes_first(x):  # (..., C) → (C, ...), per chunk (a 2-D transpose)
        return jnp.swapaxes(x.reshape(-1, x.shape[-1]), 0, 1).reshape((x.shape[-1],) + x.shape[:-1])

    def chunk(args):
        t, acc, gyr, b_a, b_g, counts = args
        n_steps = None
        if ragged:
            # continue each segment past its last sample as _pad_samples does (grid with the
            # last interval, last sample repeated); those steps are masked out
            last = counts - 1
            k = jnp.arange(n)[:, None]
            t_last, t_prev = _at(t, last), _at(t, last - 1)
            t = jnp.where(k > last, t_last + (t_last - t_prev) * (k - last).astype(t.dtype), t)
            pad = (k > last)[:, None, :]
            acc = jnp.where(pad, jnp.take_along_axis(acc, last[None, None, :], axis=0), acc)
            gyr = jnp.where(pad, jnp.take_along_axis(gyr, last[None, None, :], axis=0), gyr)
            n_steps = last
        r = _propagate(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period, n_steps)
        names = ("alpha", "beta", "q", "jacobian", "covariance")
        return {k: lanes_first(r[k]) if k in names else r[k] for k in names + ("dt", "max_gap")}

    out = lax.map(chunk, (t, acc, gyr, b_a, b_g, counts))
    out = {k: v.reshape((-1,) + v.shape[2:])[:S] for k, v in out.items()}
    for name, b in (("b_a", b_a), ("b_g", b_g)):
        out[name] = jnp.moveaxis(b, -1, 1).reshape(-1, 3)[:S]
    out["count"] = counts.reshape(-1)[:S] if ragged else jnp.full(S, n)
    out["noise"] = jax.tree_util.tree_map(lambda v: jnp.broadcast_to(jnp.asarray(v, dtype=jnp.float64), (S,)), noise)
    return out


def _chunked(x, C):
    """(S, ...) → (nc, ..., C): segments last, in chunks of C, the last chunk filled up by
    repeating the last segment (in NumPy when ``x`` is concrete: faster than XLA here)."""
    c = _concrete(x)
    xp = jnp if c is None else np
    x = x if c is None else c
    S = x.shape[0]
    nc = -(-S // C)
    if nc * C != S:
        x = xp.pad(x, [(0, nc * C - S)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    x = xp.moveaxis(x.reshape((nc, C) + x.shape[1:]), 1, -1)
    return np.ascontiguousarray(x) if xp is np else x


def _validate_batch(t, acc, gyr, b_a, b_g, counts):
    """Shapes, dtypes and values of :func:`preintegrate_batch`'s arrays (values only where
    concrete).  Returns float64 arrays (NumPy where concrete), the biases as (S, 3) and
    ``counts`` as (S,) int64 or None."""
    t_shape = jnp.shape(t)
    if len(t_shape) != 2:
        raise ValueError(f"t must have shape (S, n): S segments of n timestamps, got shape {t_shape}")
    S, n = t_shape
    if S < 1:
        raise ValueError("t: at least one segment is needed, got S = 0")
    if n < 2:
        raise ValueError(f"t: at least two IMU samples per segment are needed, got n = {n}")
    for name, x in (("acc", acc), ("gyr", gyr)):
        if jnp.shape(x) != (S, n, 3):
            raise ValueError(f"{name} must have shape (S, n, 3) = ({S}, {n}, 3) like t, got {jnp.shape(x)}")
    for name, b in (("b_a", b_a), ("b_g", b_g)):
        if jnp.shape(b) not in ((3,), (S, 3)):
            raise ValueError(f"{name} must have shape (3,) or (S, 3) = ({S}, 3), got {jnp.shape(b)}")
    if counts is not None and jnp.shape(counts) != (S,):
        raise ValueError(f"counts must have shape (S,) = ({S},), got {jnp.shape(counts)}")

    def real(name, x, what="real numbers (float64 preferred)"):
        c = _concrete(x)
        if c is None:
            return jnp.asarray(x, dtype=jnp.float64), None
        if c.dtype.kind not in "fiu":
            raise ValueError(f"{name} must hold {what}, got dtype {c.dtype}")
        c = np.asarray(c, dtype=np.float64)
        return c, c

    out, conc = {}, {}
    for name, x in (("t", t), ("acc", acc), ("gyr", gyr), ("b_a", b_a), ("b_g", b_g)):
        out[name], conc[name] = real(name, x, "real timestamps" if name == "t" else "real numbers (float64 preferred)")
    for name in ("b_a", "b_g"):
        c = conc[name]
        if c is not None:
            if not np.isfinite(c).all():
                where = tuple(int(i) for i in np.argwhere(~np.isfinite(c))[0])
                raise ValueError(f"{name} must be finite, got a non-finite value at index {where}")
            out[name] = np.broadcast_to(c, (S, 3))
        else:
            out[name] = jnp.broadcast_to(out[name], (S, 3))
    cc = None
    if counts is not None:
        cc = _concrete(counts)
        if cc is not None:
            if cc.dtype.kind not in "iu":
                raise ValueError(f"counts must hold integers (samples per segment), got dtype {cc.dtype}")
            bad = (cc < 2) | (cc > n)
            if bad.any():
                s = int(np.argmax(bad))
                raise ValueError(f"counts must lie in [2, n = {n}]; counts[{s}] = {int(cc[s])}")
        counts = jnp.asarray(counts, dtype=jnp.int64)
    valid = None if cc is None else np.arange(n)[None, :] < np.asarray(cc)[:, None]
    tc = conc["t"]
    if tc is not None:
        fin = np.isfinite(tc)
        bad = ~fin if valid is None else valid & ~fin
        if bad.any():
            s, k = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"t has non-finite timestamps (first at t[{s}, {k}])")
        d = np.diff(tc, axis=1)
        bad = d <= 0 if valid is None else valid[:, 1:] & ~(d > 0)
        if bad.any():
            s, k = (int(i) for i in np.argwhere(bad)[0])
            what = "duplicate timestamps" if d[s, k] == 0 else "timestamps that are not increasing"
            raise ValueError(f"t must be strictly increasing within each segment; segment {s} has {what}: "
                             f"t[{s}, {k + 1}] = {float(tc[s, k + 1])!r}, t[{s}, {k}] = {float(tc[s, k])!r}")
    for name in ("acc", "gyr"):
        xc = conc[name]
        if xc is not None and not np.isfinite(xc).all():
            bad = ~np.isfinite(xc).all(axis=2)
            if valid is not None:
                bad &= valid
            if bad.any():
                s, k = (int(i) for i in np.argwhere(bad)[0])
                raise ValueError(f"{name} has non-finite samples (first at {name}[{s}, {k}])")
    return out["t"], out["acc"], out["gyr"], out["b_a"], out["b_g"], counts


def _check_gaps_batch(t, counts, max_gap, on_gap):
    tc = _concrete(t)
    if tc is None or (max_gap is not None and math.isinf(float(max_gap))):
        return
    if counts is not None and _concrete(counts) is None:
        return
    S, n = tc.shape
    d = np.diff(tc, axis=1)
    valid = None if counts is None else np.arange(n - 1)[None, :] < np.asarray(counts)[:, None] - 1
    if max_gap is not None:
        limit = np.full(S, float(max_gap))
    elif valid is None:
        limit = 5.0 * np.median(d, axis=1)
    else:
        limit = 5.0 * np.nanmedian(np.where(valid, d, np.nan), axis=1)
    big = d > limit[:, None]
    if valid is not None:
        big &= valid
    if not big.any():
        return
    s = int(np.argmax(big.any(axis=1)))
    k = int(np.argmax(np.where(big[s], d[s], -np.inf)))
    msg = (f"t: {int(big.sum())} IMU interval(s) in {int(big.any(axis=1).sum())} segment(s) longer than max_gap; "
           f"the first such segment is {s} (limit {limit[s]:.6g} s), its longest interval {d[s, k]:.6g} s between "
           f"t[{s}, {k}] = {float(tc[s, k])!r} and t[{s}, {k + 1}] = {float(tc[s, k + 1])!r}")
    if on_gap == "raise":
        raise ValueError(msg)
    warnings.warn(msg + " (integrated across with one midpoint step)", ImuGapWarning, stacklevel=3)


def preintegrate_batch(
    t,
    acc,
    gyr,
    b_a,
    b_g,
    noise: ImuNoise,
    *,
    counts=None,
    jacobian: str = "exact",
    propagation: Optional[str] = None,
    sample_period: Optional[float] = None,
    max_gap: Optional[float] = None,
    on_gap: str = "warn",
    keep_samples: bool = False,
) -> Preintegrated:
    """Preintegrate ``S`` segments at once; the same result as :func:`preintegrate` per segment.

    The segments are integrated side by side, in chunks of 128: one ``lax.scan`` over the
    sample index per chunk, the chunk's segments as the innermost, vectorised axis, with
    the block-structured propagation of :func:`preintegrate` (module docstring).  Jitted:
    one compilation per ``(S, n)`` and options; the noise values are traced, not static.

    Args:
      t: (S, n) timestamps [s], strictly increasing within each segment.
      acc, gyr: (S, n, 3) raw accelerometer [m/s²] and gyroscope [rad/s] samples.
      b_a, b_g: (3,) or (S, 3) linearisation biases.
      noise: :class:`ImuNoise` (shared by all segments).
      counts: optional (S,) integers in ``[2, n]``: segment ``s`` is its first
        ``counts[s]`` samples, the rest of its row is ignored (not checked; any values).
        Default: every segment has all ``n`` samples.
      jacobian, propagation, sample_period, max_gap, on_gap: as in :func:`preintegrate`
        (``max_gap=None``: 5 × each segment's median interval).
      keep_samples: store the (S, n) samples in the result; only without ``counts``.

    Returns:
      A :class:`Preintegrated` whose leaves have the leading axis S (``alpha`` (S, 3),
      ``jacobian`` and ``covariance`` (S, 15, 15), ``count`` (S,), the noise fields
      (S,)); ``jax.tree_util.tree_map(lambda x: x[s], result)`` is segment ``s``.

    Raises:
      ValueError naming the argument (wrong shapes, non-real dtypes, non-finite values or
      non-increasing timestamps within a segment's first ``counts[s]`` samples, counts out
      of range, a gap with ``on_gap="raise"``); TypeError for a noise that is not an
      :class:`ImuNoise`.
    """
    _validate.require_x64("preintegrate_batch")
    propagation, sample_period = _check_options(noise, jacobian, propagation, sample_period, max_gap, on_gap)
    t, acc, gyr, b_a, b_g, counts = _validate_batch(t, acc, gyr, b_a, b_g, counts)
    if keep_samples and counts is not None:
        raise ValueError("keep_samples=True needs segments of equal length (counts=None): the stored (S, n) samples "
                         "of shorter segments would include their unused tail")
    _check_gaps_batch(t, counts, max_gap, on_gap)
    S, n = t.shape
    ragged = counts is not None
    C = min(S, _CHUNK)
    chunks = [_chunked(x, C) for x in (t, acc, gyr, b_a, b_g, counts if ragged else np.zeros(S, np.int64))]
    out = _preintegrate_batch_core(*chunks[:5], noise, chunks[5], S=S, method=jacobian, propagation=propagation,
                                   sample_period=sample_period, ragged=ragged)
    return Preintegrated(
        **out,
        samples=ImuSamples(*(jnp.asarray(x) for x in (t, acc, gyr))) if keep_samples else None,
        method=jacobian,
        propagation=propagation,
        sample_period=sample_period,
    )


def integrate(t, acc, gyr, b_a, b_g):
    """Only the deltas ``(α, β, q)`` of the midpoint scheme (no Jacobian, no covariance)."""
    _validate.require_x64("integrate")
    t, acc, gyr = _validate_samples(t, acc, gyr)
    x = _integrate_core(t, acc, gyr, _validate_bias("b_a", b_a), _validate_bias("b_g", b_g))
    return x.alpha, x.beta, x.q


def correct(pre: Preintegrated, b_a, b_g):
    """First-order bias correction (seed eq. 77) to new biases ``b_a``, ``b_g``.

    Returns ``(alpha, beta, q)``; exact at ``pre.b_a, pre.b_g``, error ``O(|δb|²)``.
    """
    dba = jnp.asarray(b_a) - pre.b_a
    dbg = jnp.asarray(b_g) - pre.b_g
    alpha = pre.alpha + pre.J_alpha_ba @ dba + pre.J_alpha_bg @ dbg
    beta = pre.beta + pre.J_beta_ba @ dba + pre.J_beta_bg @ dbg
    q = so3.mul(pre.q, so3.exp(pre.J_q_bg @ dbg))
    return alpha, beta, q


def repropagate(pre: Preintegrated, b_a, b_g, *, samples: Optional[ImuSamples] = None, t=None, acc=None, gyr=None):
    """Integrate the segment again at new linearisation biases.

    The raw samples come from ``samples`` / ``(t, acc, gyr)`` if given, else from
    ``pre.samples`` (``ValueError`` if neither).  Noise, Jacobian method and
    propagation are those of ``pre``.  Works under ``jit``.
    """
    if samples is None and t is not None:
        samples = ImuSamples(t, acc, gyr)
    if samples is None:
        samples = pre.samples
    if samples is None:
        raise ValueError(
            "repropagate needs the raw samples: pass samples=/t=, acc=, gyr= or preintegrate with keep_samples=True"
        )
    t, acc, gyr = _validate_samples(*samples)
    b_a = _validate_bias("b_a", b_a)
    b_g = _validate_bias("b_g", b_g)
    return _build(
        t, acc, gyr, b_a, b_g, pre.noise, pre.method, pre.propagation, pre.sample_period, pre.samples is not None
    )


def update_bias(pre: Preintegrated, b_a, b_g, *, acc_threshold: float = 0.1, gyro_threshold: float = 0.01):
    """Re-propagate at ``(b_a, b_g)`` if ``‖b_a − pre.b_a‖ > acc_threshold`` [m/s²] or
    ``‖b_g − pre.b_g‖ > gyro_threshold`` [rad/s]; else return ``pre`` (bias
    correction by :func:`correct` stays accurate).  Needs stored samples; uses
    ``lax.cond`` so it also works under ``jit`` (both branches are then traced).
    """
    if pre.samples is None:
        raise ValueError("update_bias needs a Preintegrated with samples (keep_samples=True)")
    for name, v in (("acc_threshold", acc_threshold), ("gyro_threshold", gyro_threshold)):
        if _concrete(v) is not None:
            _validate.positive(v, name, allow_zero=True)
    b_a = jnp.asarray(b_a, dtype=jnp.float64)
    b_g = jnp.asarray(b_g, dtype=jnp.float64)
    moved = (jnp.linalg.norm(b_a - pre.b_a) > acc_threshold) | (jnp.linalg.norm(b_g - pre.b_g) > gyro_threshold)
    return lax.cond(moved, lambda p: repropagate(p, b_a, b_g), lambda p: p, pre)


@jax.jit
def predict(pose_i, sb_i, pre: Preintegrated, gravity=G_W):
    """State at ``j`` from state ``i`` and the (bias-corrected) deltas (seed eq. 32).

    Returns ``(pose_j (7,), sb_j (9,))``; the biases are carried over.  Compiled (the
    estimator and dead reckoning call it once per frame).
    """
    p_i, q_i = pose_i[POSE_P], pose_i[POSE_Q]
    v_i, ba, bg = sb_i[SB_V], sb_i[SB_BA], sb_i[SB_BG]
    alpha, beta, dq = correct(pre, ba, bg)
    g = jnp.asarray(gravity)
    dt = pre.dt
    p_j = p_i + v_i * dt - 0.5 * g * dt * dt + so3.rotate(q_i, alpha)
    v_j = v_i - g * dt + so3.rotate(q_i, beta)
    q_j = so3.normalize(so3.mul(q_i, dq))
    return jnp.concatenate([p_j, q_j]), jnp.concatenate([v_j, ba, bg])

__all__ = [
    "G_W",
    "ImuNoise",
    "ImuGapWarning",
    "DeltaState",
    "ImuSamples",
    "Preintegrated",
    "state_plus",
    "state_minus",
    "midpoint_step",
    "preintegrate",
    "preintegrate_batch",
    "preintegrate_masked",
    "integrate",
    "correct",
    "repropagate",
    "update_bias",
    "predict",
    "compilation_counts",
    "MONTE_CARLO_NOTE",
]
