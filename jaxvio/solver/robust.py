"""Robust kernels, the Triggs correction, and the MAD scale estimate.

The robust cost of one residual block ``f`` (already whitened, ``f = L r`` with
``LᵀL = Σ⁻¹``) is ``½ ρ(s)`` with ``s = ‖f‖²`` (seed eq. 18).  Every kernel here is
a callable ``kernel(s) -> (ρ(s), ρ'(s), ρ''(s))`` normalized so that ``ρ(s) ≈ s`` for
small ``s`` (``ρ(0) = 0``, ``ρ'(0) = 1``), the Ceres / g2o convention.  The tuning
constant ``c`` is in units of the (whitened) residual: a residual of norm ``c`` is
where the kernel starts to down-weight.

Triggs correction (seed eqs. 14-17).  Expanding ``½ρ(‖f + JΔx‖²)`` to second order
gives the normal equations ``Σ Jᵀ W J Δx = −Σ ρ' Jᵀ f`` with

    W = ρ' I + 2 ρ'' f fᵀ.

``W`` has eigenvalue ``ρ'`` on the directions orthogonal to ``f`` and
``ρ' + 2 ρ'' s`` along ``f``.  For every down-weighting kernel ``ρ'' < 0``, so in
the outlier region ``ρ' + 2ρ'' s`` turns negative and ``W`` indefinite.  Safeguard
used here ("triggs" mode): the eigenvalue along ``f`` is clipped at zero,

    W = ρ' (I − f̂ f̂ᵀ) + max(ρ' + 2 ρ'' s, 0) f̂ f̂ᵀ,      f̂ = f / ‖f‖,

which is continuous in ``s`` and positive semi-definite.  (The VINS-Course edge
drops the rank-one term whenever ``ρ' + 2ρ''s ≤ 0``, which is discontinuous; Ceres'
``Corrector`` applies the rank-one term only when ``ρ'' > 0``, i.e. never for these
kernels.)  The "first_order" mode uses ``W = ρ' I``, as g2o does.

The assembled system never forms ``W``: a block's Jacobian is replaced by
``J̃ = A J`` with ``A = √ρ' I + (√λ_f − √ρ') f̂ f̂ᵀ``, ``AᵀA = W``, so the usual
``Σ J̃ᵀ J̃`` is the corrected Hessian.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

Array = jnp.ndarray

TRIGGS = "triggs"
FIRST_ORDER = "first_order"
MODES = (TRIGGS, FIRST_ORDER)


def _kernel(cls):
    """Register a kernel dataclass as a pytree with ``c`` as its only leaf."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    return jax.tree_util.register_dataclass(cls, data_fields=["c"], meta_fields=[])


def _safe_sqrt(s: Array) -> tuple[Array, Array]:
    """``(√s, s > 0)`` with a gradient-safe square root at ``s = 0``."""
    pos = s > 0
    return jnp.sqrt(jnp.where(pos, s, 1.0)), pos


@_kernel
class L2:
    """Plain least squares: ``ρ(s) = s``.  ``c`` is unused."""

    c: float = 1.0

    def __call__(self, s):
        return s, jnp.ones_like(s), jnp.zeros_like(s)


@_kernel
class Huber:
    """``ρ = s`` for ``s ≤ c²``, else ``2c√s − c²``; ``ρ' = min(1, c/√s)``,
    ``ρ'' = −c / (2 s^{3/2})`` outside.  95% efficiency: ``c = 1.345``."""

    c: float = 1.345

    def __call__(self, s):
        c2 = self.c * self.c
        r, _ = _safe_sqrt(s)
        inlier = s <= c2
        rho = jnp.where(inlier, s, 2.0 * self.c * r - c2)
        d1 = jnp.where(inlier, 1.0, self.c / r)
        d2 = jnp.where(inlier, 0.0, -0.5 * self.c / (r * r * r))
        return rho, d1, d2


@_kernel
class Cauchy:
    """``ρ = c² log(1 + s/c²)``, ``ρ' = 1/(1 + s/c²)``, ``ρ'' = −ρ'²/c²``
    (the seed's Cauchy with ``s`` the squared norm).  95% efficiency: ``c = 2.3849``."""

    c: float = 2.3849

    def __call__(self, s):
        c2 = self.c * self.c
        d1 = 1.0 / (1.0 + s / c2)
        return c2 * jnp.log1p(s / c2), d1, -d1 * d1 / c2


@_kernel
class Tukey:
    """Tukey's biweight: ``ρ = c²/3 (1 − (1 − s/c²)³)`` for ``s ≤ c²``, else ``c²/3``;
    ``ρ' = (1 − s/c²)²``, ``ρ'' = −2(1 − s/c²)/c²`` inside, 0 outside.
    95% efficiency: ``c = 4.6851``."""

    c: float = 4.6851

    def __call__(self, s):
        c2 = self.c * self.c
        inlier = s <= c2
        t = jnp.where(inlier, 1.0 - s / c2, 0.0)
        return c2 / 3.0 * (1.0 - t**3), t * t, -2.0 * t / c2


@_kernel
class GemanMcClure:
    """``ρ = c² s / (c² + s)``, ``ρ' = c⁴/(c² + s)²``, ``ρ'' = −2c⁴/(c² + s)³``."""

    c: float = 1.0

    def __call__(self, s):
        c2 = self.c * self.c
        den = c2 + s
        return c2 * s / den, c2 * c2 / den**2, -2.0 * c2 * c2 / den**3


@_kernel
class Welsch:
    """Welsch / Leclerc: ``ρ = c² (1 − exp(−s/c²))``, ``ρ' = exp(−s/c²)``,
    ``ρ'' = −exp(−s/c²)/c²``.  95% efficiency: ``c = 2.9846``."""

    c: float = 2.9846

    def __call__(self, s):
        c2 = self.c * self.c
        e = jnp.exp(-s / c2)
        return c2 * (1.0 - e), e, -e / c2


@_kernel
class DCS:
    """Dynamic covariance scaling (Agarwal et al. 2013) with ``Φ = c²``:
    ``ρ = s`` for ``s ≤ Φ``, else ``Φ (3s − Φ) / (Φ + s)``; then
    ``ρ' = 4Φ²/(Φ + s)²``, ``ρ'' = −8Φ²/(Φ + s)³``.  Its weight equals the squared
    DCS scale ``min(1, 2Φ/(Φ + s))²``."""

    c: float = 1.0

    def __call__(self, s):
        phi = self.c * self.c
        inlier = s <= phi
        den = phi + s
        rho = jnp.where(inlier, s, phi * (3.0 * s - phi) / den)
        d1 = jnp.where(inlier, 1.0, 4.0 * phi * phi / den**2)
        d2 = jnp.where(inlier, 0.0, -8.0 * phi * phi / den**3)
        return rho, d1, d2


@_kernel
class SoftL1:
    """Smooth L1 (pseudo-Huber): ``ρ = 2c² (√(1 + s/c²) − 1)``,
    ``ρ' = (1 + s/c²)^{−1/2}``, ``ρ'' = −(1 + s/c²)^{−3/2} / (2c²)``."""

    c: float = 1.0

    def __call__(self, s):
        c2 = self.c * self.c
        t = 1.0 + s / c2
        rt = jnp.sqrt(t)
        return 2.0 * c2 * (rt - 1.0), 1.0 / rt, -0.5 / (c2 * t * rt)


KERNELS = {
    "l2": L2,
    "huber": Huber,
    "cauchy": Cauchy,
    "tukey": Tukey,
    "geman_mcclure": GemanMcClure,
    "welsch": Welsch,
    "dcs": DCS,
    "soft_l1": SoftL1,
}


def get(kernel) -> object:
    """A kernel from an instance, ``None`` (→ :class:`L2`) or a name in :data:`KERNELS`."""
    if kernel is None:
        return L2()
    if isinstance(kernel, str):
        try:
            return KERNELS[kernel.lower()]()
        except KeyError:
            raise ValueError(f"unknown robust kernel {kernel!r}; choose one of {sorted(KERNELS)}") from None
    if not callable(kernel):
        raise TypeError(f"robust kernel must be callable on s = |r|^2, got {type(kernel).__name__}")
    return kernel


def weigh(kernel, f: Array, J: Array, mode: str = TRIGGS) -> tuple[Array, Array, Array]:
    """Robustify one residual block (seed eqs. 14-17).

    Args:
      kernel: callable ``s -> (ρ, ρ', ρ'')``.
      f: whitened residual ``(d,)``.
      J: its Jacobian ``(d, n)``.
      mode: ``"triggs"`` (second-order, clipped to stay PSD) or ``"first_order"``.

    Returns:
      ``(ρ(s), J̃, ρ' f)`` with ``J̃ᵀ J̃ = Jᵀ W J``; the gradient of ``½ρ`` is
      ``Jᵀ (ρ' f)``, so ``b = −Jᵀ(ρ' f)``.
    """
    s = jnp.dot(f, f)
    rho, d1, d2 = kernel(s)
    d1 = jnp.maximum(d1, 0.0)
    if mode == TRIGGS:
        lam_f = jnp.maximum(d1 + 2.0 * d2 * s, 0.0)
    elif mode == FIRST_ORDER:
        lam_f = d1
    else:
        raise ValueError(f"unknown robust mode {mode!r}; choose one of {MODES}")
    norm, pos = _safe_sqrt(s)
    fhat = jnp.where(pos, f / norm, 0.0)
    sq1 = jnp.sqrt(d1)
    Jt = sq1 * J + (jnp.sqrt(lam_f) - sq1) * jnp.outer(fhat, fhat @ J)
    return rho, Jt, d1 * f


def weigh_first_order(kernel, f: Array, J: Array) -> tuple[Array, Array, Array]:
    """First-order robust weighting in square-root form: ``(ρ(s), √ρ' J, √ρ' f)``.

    With ``W = ρ' I`` the weighted block is again a least-squares block:
    ``J̃ᵀJ̃ = ρ' JᵀJ`` and ``J̃ᵀf̃ = Jᵀ(ρ' f)``, so ``min ‖J̃ δ + f̃‖`` has the normal
    equations of :func:`weigh` in ``"first_order"`` mode (and in either mode for
    :class:`L2`, whose ``ρ'' = 0``).  QR-based solvers need this form; the clipped
    Triggs weight has none where ``ρ' + 2ρ''s ≤ 0`` (a gradient with no curvature).
    """
    rho, d1, _ = kernel(jnp.dot(f, f))
    sq1 = jnp.sqrt(jnp.maximum(d1, 0.0))
    return rho, sq1 * J, sq1 * f


def weight_matrix(kernel, f: Array, mode: str = TRIGGS) -> Array:
    """The (safeguarded) ``W`` of :func:`weigh` as an explicit ``d×d`` matrix."""
    d = f.shape[0]
    _, Jt, _ = weigh(kernel, f, jnp.eye(d, dtype=f.dtype), mode)
    return Jt.T @ Jt


def mad_scale(r: Array) -> Array:
    """Robust scale ``σ = 1.4826 · median|r − median(r)|`` (consistent for Gaussians)."""
    r = jnp.ravel(r)
    return 1.4826 * jnp.median(jnp.abs(r - jnp.median(r)))
