"""Marginal covariance of one frame of a solved window.

At the solution ``x*`` the window's Gauss-Newton information is ``H = Jᵀ W J`` over the
frame tangents and the inverse depths (prior, IMU and visual factors; the robust
weights ``W = ρ'`` of the visual residuals as the solve uses them; seed eq. 9's
``JᵀΣ⁻¹J``).  The landmarks are eliminated by the Schur complement, which is exactly
marginalizing them out of the Gaussian ``N(x*, H⁻¹)``:

    S = H_pp − H_pl H_ll⁻¹ H_lp,        Σ_frames = S⁻¹,

and frame ``k``'s marginal covariance is the ``15 × 15`` diagonal block of ``S⁻¹`` in the
tangent ``[δp, δθ, δv, δb_a, δb_g]`` of :func:`jaxvio.vio.problem.frame_plus` (position
additive, rotation on the right: ``q = q* ⊗ Exp(δθ)``).  Only that block is formed: ``S X = E_k``
with ``E_k`` the 15 columns of the identity that pick frame ``k``.

The gauge (x, y, z, yaw) is held by the window's prior, the first frame's stiff prior
carried through every marginalization; without it ``S`` would be singular.  With
first-estimate Jacobians (``WindowConfig(fej=True)``) ``H`` is the solve's own
information at its Jacobian point, which adds nothing along those directions beyond that
prior; re-linearized at the estimate (the default) it gains spurious information on yaw
(``tests/test_fej.py``).  The NEES study (``jaxvio bench nees``) measures how honest this
covariance is.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from ..factors.state_layout import FRAME_DIM
from ..solver.linear import cholesky_solve
from .problem import WindowData, WindowProblem, WindowState


def frame_covariance(problem: WindowProblem, x: WindowState, data: WindowData, frame):
    """``(Σ_k (15, 15), ok)``: the marginal covariance of window slot ``frame`` (an integer,
    traced or not) at ``x`` (module docstring).  ``ok`` is false when the reduced
    information is not positive definite (an empty slot asked for, a gauge left free), and
    then ``Σ_k`` is NaN.  The Cholesky is the solver's
    (:func:`jaxvio.solver.linear.cholesky_solve`), which retries once with
    ``1e-10 · max|diag S|`` on the diagonal: an information singular only to that level
    gives a finite, very large ``Σ_k``."""
    system, _ = problem.linearize(x, data)
    return covariance_from_system(system, frame, data.frame_mask)


def covariance_from_system(system, frame, frame_mask):
    """:func:`frame_covariance` from the window's linearization ``system`` (a
    :class:`jaxvio.solver.schur.SchurSystem`; the solve keeps its last one in
    ``Result.system``), for slot ``frame`` of the frames live in ``frame_mask``."""
    S, _, _ = system.reduced(jnp.zeros(system.b.shape[0]))
    n = S.shape[0]
    start = FRAME_DIM * jnp.asarray(frame)
    E = jnp.zeros((n, FRAME_DIM), S.dtype).at[start + jnp.arange(FRAME_DIM), jnp.arange(FRAME_DIM)].set(1.0)
    X, ok = cholesky_solve(S, E)
    block = jax.lax.dynamic_slice(X, (start, jnp.zeros_like(start)), (FRAME_DIM, FRAME_DIM))
    block = 0.5 * (block + block.T)
    ok = ok & frame_mask[frame] & jnp.all(jnp.diag(block) > 0)
    return jnp.where(ok, block, jnp.nan), ok


frame_covariance_jit = partial(jax.jit, static_argnames=("problem",))(frame_covariance)
covariance_from_system_jit = jax.jit(covariance_from_system)
