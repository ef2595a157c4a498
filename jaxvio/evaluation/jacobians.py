"""Analytic Jacobians against ``jax.jacfwd``, in the tangent space.

Every hand-derived Jacobian in jaxvio is checked with :func:`check_jacobian`, and a
user can point it at their own factor::

    report = check_jacobian(my_residual, my_jacobians, (pose_i, pose_j, lam),
                            manifolds=(POSE, POSE, EUCLIDEAN))
    report.assert_ok(rtol=1e-8)

For argument ``k`` with retraction ``⊞`` the reference is
``∂ r(…, x_k ⊞ δ, …) / ∂δ`` at ``δ = 0``, computed with forward-mode autodiff.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .. import validate as _validate
from ..lie.manifold import EUCLIDEAN, POSE, SO3, Manifold
from ..factors.state_layout import POSE_Q


@dataclasses.dataclass(frozen=True)
class BlockError:
    name: str
    shape: tuple
    max_abs: float  # max |J_analytic − J_autodiff|
    max_rel: float  # max_abs / max(max |J_autodiff|, floor)
    scale: float  # max |J_autodiff|


@dataclasses.dataclass(frozen=True)
class JacobianReport:
    blocks: tuple[BlockError, ...]

    @property
    def max_rel(self) -> float:
        return max(b.max_rel for b in self.blocks)

    @property
    def max_abs(self) -> float:
        return max(b.max_abs for b in self.blocks)

    def ok(self, rtol: float = 1e-8, atol: float = 0.0) -> bool:
        return all(b.max_abs <= atol + rtol * max(b.scale, 1e-300) for b in self.blocks)

    def table(self) -> str:
        rows = [f"{'block':<24} {'shape':<10} {'max |J|':>11} {'max abs err':>12} {'max rel err':>12}"]
        for b in self.blocks:
            rows.append(
                f"{b.name:<24} {str(b.shape):<10} {b.scale:11.3e} {b.max_abs:12.3e} {b.max_rel:12.3e}"
            )
        return "\n".join(rows)

    def assert_ok(self, rtol: float = 1e-8, atol: float = 0.0) -> "JacobianReport":
        if not self.ok(rtol, atol):
            raise AssertionError(
                f"analytic Jacobian disagrees with jax.jacfwd (rtol={rtol}, atol={atol}):\n{self.table()}"
            )
        return self

    def __str__(self) -> str:
        return self.table()


def autodiff_jacobians(
    residual_fn: Callable, args: Sequence, manifolds: Sequence[Manifold], wrt: Sequence[int]
) -> list[jnp.ndarray]:
    """``jax.jacfwd`` of ``residual_fn`` through each argument's retraction at ``δ = 0``."""
    out = []
    for k in wrt:
        m = manifolds[k]
        x = jnp.asarray(args[k])
        d0 = jnp.zeros(m.tangent_dim(x), dtype=x.dtype)

        def r_of_delta(d, k=k, m=m, x=x):
            a = list(args)
            a[k] = m.retract(x, d)
            return jnp.ravel(residual_fn(*a))

        out.append(jax.jacfwd(r_of_delta)(d0))
    return out


def _linearization_point(x, m: Manifold, name: str) -> np.ndarray:
    """A float64 copy of one differentiated argument; its quaternion normalized (``SO3`` / ``POSE``)."""
    a = _validate.as_float64_array(x, name)
    if m.ambient is not None and a.size != m.ambient:
        raise ValueError(f"{name} has {a.size} entries but manifold {m.name!r} expects {m.ambient}")
    if m == SO3:
        a = _validate.unit_quaternions(a, name, stacklevel=4)
    elif m == POSE:
        a[POSE_Q] = _validate.unit_quaternions(a[POSE_Q], f"{name} quaternion", stacklevel=4)
    return a


def check_jacobian(
    residual_fn: Callable,
    jacobian_fn: Callable,
    args: Sequence,
    *,
    manifolds: Sequence[Manifold] | None = None,
    wrt: Sequence[int] | None = None,
    names: Sequence[str] | None = None,
) -> JacobianReport:
    """Compare ``jacobian_fn(*args)`` with autodiff Jacobians in the tangent space.

    Args:
      residual_fn: ``r = residual_fn(*args)``, any shape (it is flattened).
      jacobian_fn: returns one Jacobian per entry of ``wrt`` (a tuple, or a single
        array when ``wrt`` has one entry), each of shape ``(r.size, tangent_dim)``.
      args: the point of linearization.
      manifolds: one :class:`~jaxvio.lie.manifold.Manifold` per argument (default:
        all Euclidean).
      wrt: indices of the arguments differentiated (default: all).
      names: labels for the report.

    Every differentiated argument is checked (``ValueError`` naming it): real and
    finite, of the manifold's size, and a unit quaternion for ``SO3`` (and the
    ``q`` part of a ``POSE``), normalized like :func:`jaxvio.validate.unit_quaternions`;
    ``wrt`` must index distinct arguments and ``names`` label each of them.
    """
    _validate.require_x64("check_jacobian")
    args = list(args)
    if manifolds is None:
        manifolds = [EUCLIDEAN] * len(args)
    if len(manifolds) != len(args):
        raise ValueError(f"manifolds has {len(manifolds)} entries for {len(args)} arguments")
    for i, m in enumerate(manifolds):
        if not isinstance(m, Manifold):
            raise ValueError(f"manifolds[{i}] must be a jaxvio.lie.manifold.Manifold, got {type(m).__name__}")
    wrt = list(range(len(args))) if wrt is None else [int(k) for k in _validate.indices(wrt, "wrt", len(args))]
    if len(set(wrt)) != len(wrt):
        raise ValueError(f"wrt lists an argument twice: {wrt}")
    names = [f"arg{k}" for k in wrt] if names is None else list(names)
    if len(names) != len(wrt):
        raise ValueError(f"names has {len(names)} labels for {len(wrt)} differentiated arguments (wrt)")
    for k in wrt:
        # a JAX array: the analytic Jacobian then runs the JAX program that autodiff differentiates
        # (the geometry layer would compute NumPy inputs with NumPy, rounding differently)
        args[k] = jnp.asarray(_linearization_point(args[k], manifolds[k], names[wrt.index(k)]))
    analytic = jacobian_fn(*args)
    if not isinstance(analytic, (tuple, list)):
        analytic = (analytic,)
    if len(analytic) != len(wrt):
        raise ValueError(f"jacobian_fn returned {len(analytic)} blocks, expected {len(wrt)} (one per wrt)")
    reference = autodiff_jacobians(residual_fn, args, manifolds, wrt)
    blocks = []
    for name, Ja, Jr in zip(names, analytic, reference):
        Ja, Jr = np.asarray(Ja, dtype=np.float64), np.asarray(Jr)
        if Ja.shape != Jr.shape:
            raise ValueError(f"block {name}: analytic Jacobian has shape {Ja.shape}, expected {Jr.shape}")
        err = float(np.max(np.abs(Ja - Jr))) if Jr.size else 0.0
        scale = float(np.max(np.abs(Jr))) if Jr.size else 0.0
        blocks.append(BlockError(name, tuple(Jr.shape), err, err / max(scale, 1e-300), scale))
    return JacobianReport(tuple(blocks))
