"""Variable kinds: how each variable is perturbed in its tangent space.

A :class:`Manifold` is a (static) pair of a retraction ``x ⊞ δ`` and the tangent
dimension.  jaxvio's solver, its Jacobian checks and its factors all use these, so
that every Jacobian is taken with respect to the same perturbation.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax.numpy as jnp

from . import pose as _pose
from . import so3 as _so3


@dataclasses.dataclass(frozen=True)
class Manifold:
    """``retract(x, δ)`` with ``δ`` of shape ``(dim,)``; ``name`` for messages."""

    name: str
    dim: int | None  # None: same as the flattened size of x (Euclidean)
    retract: Callable
    ambient: int | None = None  # expected size of x, if fixed

    def tangent_dim(self, x) -> int:
        return int(jnp.size(x)) if self.dim is None else self.dim


def _euclid_retract(x, d):
    return x + jnp.reshape(d, jnp.shape(x))


EUCLIDEAN = Manifold("euclidean", None, _euclid_retract)
SO3 = Manifold("so3 [w,x,y,z], q ⊗ Exp(δθ)", 3, _so3.plus, 4)
POSE = Manifold("pose [p, q], [p + δp, q ⊗ Exp(δθ)]", 6, _pose.plus, 7)
