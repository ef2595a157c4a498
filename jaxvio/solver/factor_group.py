"""Factor groups: many factors of one type, declared as data.

A least-squares problem here is a list of *groups*.  A group holds ``K`` factors of
one type: the same residual function, evaluated with one ``vmap`` over the factors::

    f_k = L_k r(v_k1, …, v_kn; z_k, c)        (whitened residual, seed eq. 19)
    F   = ½ Σ_k mask_k ρ(‖f_k‖²)              (robust kernel ρ, seed eqs. 14-17)

* :class:`Var` — one argument of the residual: which leaf of the state it reads
  (``"poses"``), on which side of the Schur complement its block sits (``"p"``: the
  dense part, e.g. window frames or BAL cameras; ``"l"``: landmarks), where its tangent
  starts inside the block (a frame's 15-dim tangent holds the pose at 0 and the
  speed-bias at 6), its retraction ``v ⊞ δ`` and, optionally, a ``prepare`` function
  whose result (e.g. a rotation matrix) is computed once per variable and gathered per
  factor, instead of once per factor.
* :class:`Factor` — the static declaration: the residual, the analytic Jacobian (or
  ``None``: ``jax.jacfwd`` through the retractions), an optional validity test (a point
  behind the camera), the variables, which index array each variable uses, the robust
  kernel and its mode.
* :class:`FactorGroup` — a pytree: the factor type (static) and the data of its ``K``
  factors (index arrays, measurements, square-root information, mask) plus constants
  shared by all of them (e.g. ``T_bc``, gravity).

:mod:`jaxvio.solver.assembly` turns any list of groups into normal equations.  Adding
a factor type to a problem is declaring one :class:`Factor` and building one
:class:`FactorGroup`; see ``docs/factor_groups.md`` for a position factor in 25 lines.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import robust as _robust

__all__ = ["Var", "Factor", "FactorGroup", "additive", "evaluate", "residuals"]


def additive(v, d):
    """``v + δ`` (Euclidean retraction)."""
    return v + d.reshape(jnp.shape(v))


@dataclasses.dataclass(frozen=True)
class Var:
    """One variable argument of a factor (static, hashable).

    ``leaf``: the state's attribute holding the values, indexed along axis 0;
    ``side``: ``"p"`` (dense block) or ``"l"`` (landmark block, eliminated by Schur);
    ``offset``, ``dim``: the tangent coordinates it occupies inside its block;
    ``retract(v, δ)``: ``v ⊞ δ`` for one value; ``prepare(v, *constants)``: derived
    quantities of one value (computed once per variable, gathered per factor; the
    factor receives ``prepare(v)`` instead of ``v``).
    """

    leaf: str
    side: str
    offset: int
    dim: int
    retract: Callable = additive
    prepare: Callable | None = None

    def __post_init__(self):
        if self.side not in ("p", "l"):
            raise ValueError(f"Var.side must be 'p' or 'l', got {self.side!r}")


@dataclasses.dataclass(frozen=True)
class Factor:
    """A factor type (static, hashable: it is part of the compiled program).

    ``residual(values, measurement, constants) -> r (d,)`` for one factor, where
    ``values`` is a tuple with one (prepared) value per variable, ``measurement`` a tuple
    of this factor's measurement arrays, ``constants`` the group's shared arrays.
    ``jacobian(values, measurement, constants)``: a tuple with one ``(d, dim_i)``
    Jacobian per variable w.r.t. its tangent, or ``None`` for ``jax.jacfwd``.
    ``valid(values, measurement, constants) -> bool``: factors that cannot be evaluated
    (zero residual, zero Jacobian, not counted), or ``None``.
    ``variables``: the :class:`Var` of each argument; ``index_of``: for each variable,
    the position of its index array in ``FactorGroup.index`` (variables that share a
    position, such as a frame's pose and speed-bias, are one block argument).
    """

    name: str
    residual: Callable
    variables: tuple
    index_of: tuple
    jacobian: Callable | None = None
    valid: Callable | None = None
    kernel: object = _robust.L2()
    robust_mode: str = _robust.FIRST_ORDER

    def __post_init__(self):
        if len(self.index_of) != len(self.variables):
            raise ValueError(f"factor {self.name}: index_of needs one entry per variable")
        if self.robust_mode not in _robust.MODES:
            raise ValueError(f"factor {self.name}: unknown robust mode {self.robust_mode!r}")

    @property
    def n_index(self) -> int:
        return max(self.index_of) + 1

    def arguments(self):
        """Per index position ``a``: ``(side, offset, width, [(variable i, column in span)])``,
        the contiguous tangent span its variables occupy in the block."""
        out = []
        for a in range(self.n_index):
            vs = [i for i, p in enumerate(self.index_of) if p == a]
            sides = {self.variables[i].side for i in vs}
            if len(sides) != 1:
                raise ValueError(f"factor {self.name}: index position {a} mixes p- and l-side variables")
            lo = min(self.variables[i].offset for i in vs)
            hi = max(self.variables[i].offset + self.variables[i].dim for i in vs)
            out.append((sides.pop(), lo, hi - lo, [(i, self.variables[i].offset - lo) for i in vs]))
        return tuple(out)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FactorGroup:
    """``K`` factors of one :class:`Factor` type (a pytree; the type is static).

    ``index``: one ``(K,)`` integer array per index position of the factor;
    ``measurement``: a tuple of ``(K, …)`` arrays; ``sqrt_info``: ``L`` as a scalar,
    ``(d, d)`` (shared) or ``(K, d, d)``; ``mask``: ``(K,)`` bool, false for empty
    capacity; ``constants``: a tuple of arrays shared by every factor.
    """

    index: tuple
    measurement: tuple
    sqrt_info: jnp.ndarray
    mask: jnp.ndarray
    constants: tuple = ()
    factor: Factor = dataclasses.field(default=None, metadata=dict(static=True))

    @property
    def size(self) -> int:
        return int(self.mask.shape[0])


# ----------------------------------------------------------------------------- evaluation
#
# Internally the factors of a group are laid out structure-of-arrays, the factor axis
# last: residuals (d, K), Jacobians (d, dim, K).  Elementwise work over K then
# vectorizes on the CPU (the factor axis is the contiguous one), which the small
# per-factor dimensions (2, 6) do not.


def _values(group: FactorGroup, x):
    """Per variable: the gathered (prepared) values ``(K, …)``."""
    out = []
    for v, p in zip(group.factor.variables, group.factor.index_of):
        leaf = getattr(x, v.leaf)
        if v.prepare is not None:
            leaf = jax.vmap(lambda u, v=v: v.prepare(u, *group.constants))(leaf)
        out.append(jax.tree_util.tree_map(lambda a, i=group.index[p]: a[i], leaf))
    return tuple(out)


def _whiten(L, a):
    """``L a`` per factor for ``a (d, …, K)``; ``L`` scalar, ``(d, d)`` or ``(K, d, d)``."""
    L = jnp.asarray(L)
    if L.ndim == 0:
        return L * a
    if L.ndim == 2:
        return jnp.einsum("ij,j...->i...", L, a)
    return jnp.einsum("kij,j...k->i...k", L, a)


def _raw(group: FactorGroup, x):
    fac = group.factor
    vals = _values(group, x)
    r = jax.vmap(lambda v, z: fac.residual(v, z, group.constants), out_axes=-1)(vals, group.measurement)
    active = group.mask
    if fac.valid is not None:
        active = active & jax.vmap(lambda v, z: fac.valid(v, z, group.constants))(vals, group.measurement)
    return vals, r, active


def residuals_soa(group: FactorGroup, x):
    """``(f (d, K), active (K,))``: whitened residuals, zero where inactive."""
    _, r, active = _raw(group, x)
    return jnp.where(active, _whiten(group.sqrt_info, r), 0.0), active


def residuals(group: FactorGroup, x):
    """``(f (K, d), active (K,))``: whitened residuals, zero where inactive."""
    f, active = residuals_soa(group, x)
    return f.T, active


def _autodiff_jacobians(group: FactorGroup, x):
    """``jax.jacfwd`` of the residual through each variable's retraction, ``(d, dim, K)`` each."""
    fac = group.factor
    raw = tuple(getattr(x, v.leaf)[group.index[p]] for v, p in zip(fac.variables, fac.index_of))

    def one(vals, z):
        def r(*deltas):
            vs = []
            for v, u, d in zip(fac.variables, vals, deltas):
                u = v.retract(u, d)
                vs.append(u if v.prepare is None else v.prepare(u, *group.constants))
            return fac.residual(tuple(vs), z, group.constants)

        zeros = [jnp.zeros(v.dim, jnp.result_type(float)) for v in fac.variables]
        return jax.jacfwd(r, argnums=tuple(range(len(zeros))))(*zeros)

    return jax.vmap(one, out_axes=-1)(raw, group.measurement)


def evaluate(group: FactorGroup, x, autodiff: bool = False, x_jac=None):
    """``(f, Js, active)`` in the factor-last layout: whitened residuals ``(d, K)``,
    whitened Jacobians (one ``(d, dim_i, K)`` per variable), active flags ``(K,)``;
    everything zero where inactive.

    ``x_jac``: the state at which the Jacobians are evaluated, when not ``x`` (first-estimate
    Jacobians: the residuals at the estimate, their Jacobians at a fixed linearization point)."""
    fac = group.factor
    vals, r, active = _raw(group, x)
    at = x if x_jac is None else x_jac
    if fac.jacobian is None or autodiff:
        Js = _autodiff_jacobians(group, at)
    else:
        vals_j = vals if x_jac is None else _values(group, x_jac)
        Js = jax.vmap(lambda v, z: fac.jacobian(v, z, group.constants), out_axes=-1)(vals_j, group.measurement)
    L = jnp.asarray(group.sqrt_info)
    if L.ndim == 0:
        f = _whiten(L, r)
        Js = tuple(_whiten(L, J) for J in Js)
    else:  # one product L [r | J_1 … J_n] per factor, not one per block
        widths = [J.shape[1] for J in Js]
        W = _whiten(L, jnp.concatenate([r[:, None, :]] + list(Js), axis=1))
        f, Js = W[:, 0, :], tuple(jnp.split(W[:, 1:, :], np.cumsum(widths)[:-1], axis=1))
    f = jnp.where(active, f, 0.0)
    Js = tuple(jnp.where(active, J, 0.0) for J in Js)
    return f, Js, active


def weigh(kernel, mode: str, f, Js):
    """Robust weights of ``K`` blocks at once (seed eqs. 14-17, :func:`jaxvio.solver.robust.weigh`),
    factor axis last: ``f (d, K)``, ``Js`` each ``(d, n, K)``.

    Returns ``(ρ (K,), J̃s, ρ'f)`` with ``J̃ᵀJ̃ = Jᵀ W J`` block by block: first order
    ``J̃ = √ρ' J``; Triggs ``J̃ = √ρ' J + (√λ − √ρ') f̂ (f̂ᵀ J)``, ``λ = max(ρ' + 2ρ''s, 0)``.
    """
    s = jnp.sum(f * f, axis=0)
    if isinstance(kernel, _robust.L2):
        return s, Js, f
    rho, d1, d2 = kernel(s)
    d1 = jnp.maximum(d1, 0.0)
    sq1 = jnp.sqrt(d1)
    if mode == _robust.FIRST_ORDER:
        return rho, tuple(sq1 * J for J in Js), d1 * f
    lam = jnp.maximum(d1 + 2.0 * d2 * s, 0.0)
    norm = jnp.sqrt(jnp.where(s > 0, s, 1.0))
    fhat = jnp.where(s > 0, f / norm, 0.0)
    c = jnp.sqrt(lam) - sq1
    Jt = tuple(sq1 * J + c * fhat[:, None, :] * jnp.sum(fhat[:, None, :] * J, axis=0)[None] for J in Js)
    return rho, Jt, d1 * f


def cost(group: FactorGroup, x):
    """``½ Σ ρ(‖f_k‖²)`` over the active factors."""
    f, active = residuals_soa(group, x)
    s = jnp.sum(f * f, axis=0)
    rho = s if isinstance(group.factor.kernel, _robust.L2) else group.factor.kernel(s)[0]
    return 0.5 * jnp.sum(jnp.where(active, rho, 0.0))
