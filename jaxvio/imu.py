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
:func:`preintegrate` checks its inputs (when they are concrete, i.e. outside ``jit``)
and raises ``ValueError`` naming the argument: shapes, fewer than two samples,
non-real dtypes, non-finite values, non-increasing or duplicate timestamps.  Real
inputs of any precision are widened to float64 (float32 data give the result of
their float64 copy exactly); with JAX's 64-bit mode off it raises ``RuntimeError``
(:func:`jaxvio.validate.require_x64`).  Intervals longer than
``max_gap`` are reported (:class:`ImuGapWarning` or ``ValueError``, ``on_gap=``).  Inputs
are never modified.  Timestamps are seconds; subtract a reference time from large
absolute stamps first (a float64 at 1.4e9 s resolves only ~2e-7 s).
"""

from __future__ import annotations

import dataclasses
import warnings
from functools import partial
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import so3
from . import validate as _validate

# The IMU factor lives in jaxvio/factors/imu.py; re-exported here.
from .factors.imu import G_W, jacobians, residual, sqrt_information, whitened_jacobians, whitened_residual  # noqa: F401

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

    def sample_variances(self, period) -> Array:
        """Variances ``[n_a (3), n_g (3)]`` of one sample taken with ``period`` (..., 6)."""
        period = jnp.asarray(period, dtype=jnp.float64)[..., None]
        sa, sg = self._arr("acc_noise_density"), self._arr("gyro_noise_density")
        base = jnp.concatenate([jnp.full(3, sa * sa), jnp.full(3, sg * sg)])
        if self.mode == "vins":
            return jnp.broadcast_to(base, period.shape[:-1] + (6,))
        return base / period

    def bias_variances(self, dt) -> Array:
        """Variances ``[n_ba (3), n_bg (3)]`` of the bias-driving noise for a step ``dt``."""
        dt = jnp.asarray(dt, dtype=jnp.float64)[..., None]
        wa, wg = self._arr("acc_random_walk"), self._arr("gyro_random_walk")
        base = jnp.concatenate([jnp.full(3, wa * wa), jnp.full(3, wg * wg)])
        if self.mode == "vins":
            return jnp.broadcast_to(base, dt.shape[:-1] + (6,))
        return base / dt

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
    return DeltaState(x.alpha + d[0:3], so3.plus(x.q, d[3:6]), x.beta + d[6:9], x.b_a + d[9:12], x.b_g + d[12:15])


def state_minus(x1: DeltaState, x0: DeltaState) -> Array:
    """``x1 ⊟ x0`` (15,) so that ``x0 ⊞ (x1 ⊟ x0) = x1``."""
    return jnp.concatenate(
        [x1.alpha - x0.alpha, so3.minus(x1.q, x0.q), x1.beta - x0.beta, x1.b_a - x0.b_a, x1.b_g - x0.b_g]
    )


def _step_state(x: DeltaState, acc0, gyr0, acc1, gyr1, dt, n=None):
    """Seed eq. 34 with exact ``Exp``; ``n`` is the optional 18-vector of noises."""
    if n is not None:
        acc0, gyr0 = acc0 + n[0:3], gyr0 + n[3:6]
        acc1, gyr1 = acc1 + n[6:9], gyr1 + n[9:12]
    w = 0.5 * (gyr0 + gyr1) - x.b_g
    q1 = so3.normalize(so3.mul(x.q, so3.exp(w * dt)))
    a0h, a1h = acc0 - x.b_a, acc1 - x.b_a
    a = 0.5 * (so3.rotate(x.q, a0h) + so3.rotate(q1, a1h))
    nxt = DeltaState(
        x.alpha + x.beta * dt + 0.5 * a * dt * dt,
        q1,
        x.beta + a * dt,
        x.b_a if n is None else x.b_a + n[12:15] * dt,
        x.b_g if n is None else x.b_g + n[15:18] * dt,
    )
    return nxt, (w, a0h, a1h)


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
    """Result of :func:`preintegrate` (a pytree).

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

    # Jacobian blocks of seed eq. 77
    @property
    def J_alpha_ba(self):
        return self.jacobian[..., 0:3, 9:12]

    @property
    def J_alpha_bg(self):
        return self.jacobian[..., 0:3, 12:15]

    @property
    def J_q_bg(self):
        return self.jacobian[..., 3:6, 12:15]

    @property
    def J_beta_ba(self):
        return self.jacobian[..., 6:9, 9:12]

    @property
    def J_beta_bg(self):
        return self.jacobian[..., 6:9, 12:15]


_PROPAGATIONS = ("correlated", "independent")


def _sample_periods(dts, sample_period):
    if sample_period is not None:
        return jnp.full(dts.shape[0] + 1, float(sample_period))
    left = jnp.concatenate([dts[:1], dts])
    right = jnp.concatenate([dts, dts[-1:]])
    return 0.5 * (left + right)


def _bucket(n: int) -> int:
    """Padded sample count: the next power of two, at least 16 (few compilations)."""
    return max(16, 1 << (int(n) - 1).bit_length())


def _pad_samples(t, acc, gyr):
    """Pad a segment to :func:`_bucket` samples.  The padding continues the time grid
    with the last interval and repeats the last sample; its steps are masked out in
    :func:`_preintegrate_core`, so the result equals the unpadded one exactly."""
    n = t.shape[0]
    extra = _bucket(n) - n
    if extra == 0:
        return t, acc, gyr
    step = t[-1] - t[-2]
    t = jnp.concatenate([t, t[-1] + step * jnp.arange(1, extra + 1, dtype=t.dtype)])
    acc = jnp.concatenate([acc, jnp.repeat(acc[-1:], extra, axis=0)])
    gyr = jnp.concatenate([gyr, jnp.repeat(gyr[-1:], extra, axis=0)])
    return t, acc, gyr


@partial(jax.jit, static_argnames=("method", "propagation", "sample_period"))
def _preintegrate_core(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period, n_steps):
    """Midpoint preintegration over the first ``n_steps`` intervals of the (padded) samples."""
    jac_fn = _JACOBIANS[method]
    dts = t[1:] - t[:-1]
    valid = jnp.arange(dts.shape[0]) < n_steps
    var_s = noise.sample_variances(_sample_periods(dts, sample_period))  # (K+1, 6)
    var_b = noise.bias_variances(dts)  # (K, 6)
    x0 = DeltaState.start(b_a, b_g)
    J0 = jnp.eye(15)
    if propagation == "correlated":
        S0 = jnp.zeros((21, 21)).at[15:, 15:].set(jnp.diag(var_s[0]))
    else:
        S0 = jnp.zeros((15, 15))

    def body(carry, xs):
        x, J, S = carry
        ok, dt, a0, w0, a1, w1, vs0, vs1, vb = xs
        nxt, (w, a0h, a1h) = _step_state(x, a0, w0, a1, w1, dt)
        F, G = jac_fn(x.q, nxt.q, w, a0h, a1h, dt)
        if propagation == "correlated":
            A = jnp.zeros((21, 21)).at[:15, :15].set(F).at[:15, 15:].set(G[:, 0:6])
            B = (
                jnp.zeros((21, 12))
                .at[:15, 0:6]
                .set(G[:, 6:12])
                .at[:15, 6:12]
                .set(G[:, 12:18])
                .at[15:, 0:6]
                .set(jnp.eye(6))
            )
            qd = jnp.concatenate([vs1, vb])
        else:
            A, B = F, G
            qd = jnp.concatenate([vs0, vs1, vb])
        S = A @ S @ A.T + (B * qd) @ B.T
        new = (nxt, F @ carry[1], S)
        return jax.tree_util.tree_map(lambda u, v: jnp.where(ok, u, v), new, carry), None

    xs = (valid, dts, acc[:-1], gyr[:-1], acc[1:], gyr[1:], var_s[:-1], var_s[1:], var_b)
    (x, J, S), _ = lax.scan(body, (x0, J0, S0), xs)
    P = S[:15, :15]
    P = 0.5 * (P + P.T)
    return x, J, P, t[n_steps] - t[0], jnp.max(jnp.where(valid, dts, 0.0))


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
    return (
        jnp.asarray(t, dtype=jnp.float64),
        jnp.asarray(acc, dtype=jnp.float64),
        jnp.asarray(gyr, dtype=jnp.float64),
    )


def _validate_bias(name, b):
    if jnp.shape(b) != (3,):
        raise ValueError(f"{name} must have shape (3,), got {jnp.shape(b)}")
    bc = _concrete(b)
    if bc is not None and bc.dtype.kind not in "fiu":
        raise ValueError(f"{name} must hold real numbers (float64 preferred), got dtype {bc.dtype}")
    if bc is not None and not np.isfinite(bc).all():
        raise ValueError(f"{name} must be finite, got {bc}")
    return jnp.asarray(b, dtype=jnp.float64)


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
    t, acc, gyr = _validate_samples(t, acc, gyr)
    b_a = _validate_bias("b_a", b_a)
    b_g = _validate_bias("b_g", b_g)
    _check_gaps(t, max_gap, on_gap)
    return _build(t, acc, gyr, b_a, b_g, noise, jacobian, propagation, sample_period, keep_samples)


def _build(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period, keep_samples):
    tp, ap, gp = _pad_samples(t, acc, gyr)
    x, J, P, dt, gap = _preintegrate_core(tp, ap, gp, b_a, b_g, noise, method, propagation, sample_period,
                                          jnp.int32(t.shape[0] - 1))
    return Preintegrated(
        alpha=x.alpha,
        beta=x.beta,
        q=x.q,
        dt=dt,
        jacobian=J,
        covariance=P,
        b_a=b_a,
        b_g=b_g,
        count=jnp.asarray(t.shape[0]),
        max_gap=gap,
        noise=noise,
        samples=ImuSamples(t, acc, gyr) if keep_samples else None,
        method=method,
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


def predict(pose_i, sb_i, pre: Preintegrated, gravity=G_W):
    """State at ``j`` from state ``i`` and the (bias-corrected) deltas (seed eq. 32).

    Returns ``(pose_j (7,), sb_j (9,))``; the biases are carried over.
    """
    p_i, q_i = pose_i[:3], pose_i[3:7]
    v_i, ba, bg = sb_i[:3], sb_i[3:6], sb_i[6:9]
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
    "integrate",
    "correct",
    "repropagate",
    "update_bias",
    "predict",
    "residual",
    "jacobians",
    "sqrt_information",
    "whitened_residual",
    "whitened_jacobians",
    "MONTE_CARLO_NOTE",
]
