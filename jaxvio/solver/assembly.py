"""One assembly engine: factor groups → normal equations (seed eq. 19).

``H = Σ_k J̃_kᵀ J̃_k`` and ``b = −Σ_k J_kᵀ ρ'_k f_k`` over every factor of every
:class:`~jaxvio.solver.factor_group.FactorGroup`, block by block, with the variables
split as the Schur complement wants them (:mod:`jaxvio.solver.schur`)::

    p side: R blocks of r tangent coordinates (window frames: r = 15; BAL cameras: 9)
    l side: M landmark blocks of b coordinates (inverse depths: b = 1; points: 3)

Each factor contributes, per pair of its block arguments ``(a, c)``,
``J̃_aᵀ J̃_c`` at block ``(idx_a, idx_c)``: one segment sum per group and pair into
``H_pp`` (only the upper half, ``H = A + Aᵀ``; a diagonal pair ``(a, a)`` sums only the
``w(w+1)/2`` distinct entries of its symmetric block), into the coupling ``H_pl``
(:class:`~jaxvio.solver.schur.LeadingRowsCross` — dense over the ``k`` leading
coordinates of each p block that landmarks touch — or, given a pair layout,
:class:`~jaxvio.solver.schur.BlockSparseCross` with one block per factor), and a
segment sum into the landmark blocks ``H_ll``.  Dense terms (a marginalization prior
over all p blocks) add their own ``H_pp``, ``b_p`` and cost.

Blocks that no factor touches get an identity diagonal and a zero gradient (empty
window slots, unobserved points), so the system stays regular and they do not move.

:func:`dense_system` is the engine's dense output: the same weighting
(:func:`~jaxvio.solver.factor_group.weigh`), then ``H`` and ``b`` or the square-root
form for QR.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from . import robust as _robust
from . import factor_group as _fg
from .linear import DenseSystem, QRSystem
from .schur import BlockSparseCross, LeadingRowsCross, SchurSystem

__all__ = ["Layout", "schur_system", "total_cost", "dense_system"]


@dataclasses.dataclass(frozen=True)
class Layout:
    """Block sizes of a Schur-structured problem (static).

    ``p_blocks`` (R) blocks of ``p_dim`` (r) coordinates, ``l_blocks`` (M) of ``l_dim``
    (b); ``cross_rows`` (k): the leading coordinates of a p block that landmark factors
    touch (``H_pl`` is stored for those only; the window's 6 pose coordinates of 15).
    ``cross``: ``"leading_rows"`` or ``"block_sparse"`` (one coupling block per factor,
    for a single group with one p and one l argument, given the pair layout of
    :func:`jaxvio.solver.schur.pair_layout`).
    """

    p_blocks: int
    p_dim: int
    l_blocks: int
    l_dim: int
    cross_rows: int
    cross: str = "leading_rows"


def _outer(A, B):
    """``Aᵀ B`` per factor, factor axis last: ``(d, i, K) × (d, j, K) → (i, j, K)``
    (elementwise over the contiguous factor axis, unrolled over a small ``d``; a batched
    product for a large one, whose unrolled form costs compile time)."""
    if A.shape[0] > 4:
        return jnp.einsum("rik,rjk->ijk", A, B)
    out = A[0, :, None, :] * B[0, None, :, :]
    for r in range(1, A.shape[0]):
        out = out + A[r, :, None, :] * B[r, None, :, :]
    return out


def _gram_packed(A):
    """The upper triangle of ``Aᵀ A`` per factor, row by row: ``(d, w, K) → (w(w+1)/2, K)``
    (a diagonal block is symmetric: summing its ``w(w+1)/2`` distinct entries instead of
    ``w²`` nearly halves the work of the largest sums of the assembly)."""
    iu, ju = np.triu_indices(A.shape[1])
    if A.shape[0] > 4:
        return jnp.einsum("rtk,rtk->tk", A[:, iu], A[:, ju])
    out = A[0, iu] * A[0, ju]
    for r in range(1, A.shape[0]):
        out = out + A[r, iu] * A[r, ju]
    return out


def _unpack_symmetric(Y, w):
    """``(n, w(w+1)/2)`` upper triangles (row by row) → ``(n, w, w)`` symmetric blocks."""
    iu, ju = np.triu_indices(w)
    where = np.zeros((w, w), np.int32)
    where[iu, ju] = where[ju, iu] = np.arange(iu.size)
    return Y[:, where]


def _tdot(J, v):
    """``Jᵀ v`` per factor: ``(d, i, K), (d, K) → (i, K)``."""
    return jnp.sum(J * v[:, None, :], axis=0)


def _spans(group, Js):
    """Per block argument of the factor: ``(side, offset, J_span (d, width, K))``."""
    out = []
    for side, lo, width, members in group.factor.arguments():
        J0 = Js[members[0][0]]
        if len(members) == 1 and members[0][1] == 0 and J0.shape[1] == width:
            J = J0
        else:
            J = jnp.zeros((J0.shape[0], width, J0.shape[2]), J0.dtype)
            for i, col in members:
                J = J.at[:, col: col + Js[i].shape[1]].set(Js[i])
        out.append((side, lo, J))
    return out


ONE_HOT_SEGMENTS = 32  # up to this many segments a sum is a one-hot matrix product, not a scatter


def _segment_sum(X, seg, n):
    """``Σ_k`` of the factor-last ``X (…, K)`` by segment ``seg (K,)``: ``(n, …)``.

    Few segments (window frames, BAL cameras): one product with the one-hot ``(n, K)``
    matrix (XLA's CPU scatter is serial, ~3-6 ns per added element, and adding 80 000
    9×9 blocks into 16 cameras took 40 ms that way).  Otherwise one scatter-add of
    contiguous rows (faster on the CPU than windows inside a larger block)."""
    shape = X.shape[:-1]
    if n <= ONE_HOT_SEGMENTS:
        E = (seg[None, :] == jnp.arange(n, dtype=seg.dtype)[:, None]).astype(X.dtype)
        return jnp.einsum("nk,wk->nw", E, X.reshape(-1, X.shape[-1])).reshape((n,) + shape)
    Y = jnp.zeros((n, int(np.prod(shape))), X.dtype).at[seg].add(X.reshape(-1, X.shape[-1]).T,
                                                             mode="promise_in_bounds")
    return Y.reshape((n,) + shape)


def _place(Y, lo, width, full, axis):
    """Pad axis ``axis`` of ``Y`` from ``width`` to ``full`` coordinates starting at ``lo``."""
    pad = [(0, 0)] * Y.ndim
    pad[axis] = (lo, full - lo - width)
    return jnp.pad(Y, pad)


def schur_system(groups, x, layout: Layout, *, dense_terms=(), p_live=None, pairs=None, autodiff=False, x_jac=None):
    """``(SchurSystem, cost)`` of ``groups`` at ``x``.

    ``dense_terms``: objects with ``normal_equations(x) -> (H_pp, b_p, cost)`` (e.g. a
    marginalization prior); ``p_live (R,)``: p blocks that hold a variable (the others
    get an identity block; default all); ``pairs``: ``(pair_a, pair_c, chunk_block)`` for
    ``layout.cross == "block_sparse"``; ``autodiff``: ``jax.jacfwd`` Jacobians for every
    group instead of the analytic ones; ``x_jac``: where the groups' Jacobians are evaluated,
    when not at ``x`` (first-estimate Jacobians; the residuals, weights and cost stay at ``x``).
    """
    R, r, M, b, k = layout.p_blocks, layout.p_dim, layout.l_blocks, layout.l_dim, layout.cross_rows
    dt = jnp.result_type(float)
    A = jnp.zeros((R, R, r, r), dt)  # upper half of H_pp by blocks: H_pp = A + Aᵀ
    b_p = jnp.zeros((R, r), dt)
    H_pl = jnp.zeros((R, M, k, b), dt)
    H_ll = jnp.zeros((M, b, b), dt)
    b_l = jnp.zeros((M, b), dt)
    cost = jnp.zeros((), dt)
    sparse_blocks = None
    for g in groups:
        f, Js, active = _fg.evaluate(g, x, autodiff, x_jac)
        rho, Jt, rf = _fg.weigh(g.factor.kernel, g.factor.robust_mode, f, Js)
        cost = cost + 0.5 * jnp.sum(jnp.where(active, rho, 0.0))
        spans_t, spans_raw = _spans(g, Jt), _spans(g, Js)
        args = [(g.index[a], side, lo, Jw, J0) for a, ((side, lo, Jw), (_, _, J0)) in enumerate(zip(spans_t, spans_raw))]
        ps = [a for a in args if a[1] == "p"]
        ls = [a for a in args if a[1] == "l"]
        if len(ls) > 1:
            raise ValueError(f"factor {g.factor.name}: at most one landmark argument per factor")
        # p side, per block argument: its gradient −J_aᵀρ'f and the distinct entries of its
        # diagonal block J̃_aᵀJ̃_a (symmetric), both summed by idx_a; arguments with the same
        # tangent span (a visual factor's host and target poses, an IMU factor's two
        # frames) are stacked along the factor axis into one segment sum
        spans = {}
        for ia, _, la, Ja, J0 in ps:
            X = jnp.concatenate([-_tdot(J0, rf), _gram_packed(Ja)], axis=0)
            spans.setdefault((la, Ja.shape[1]), []).append((ia, X))
        for (la, wa), items in spans.items():
            Y = _segment_sum(jnp.concatenate([X for _, X in items], axis=-1),
                             jnp.concatenate([i for i, _ in items]), R)
            b_p = b_p + _place(Y[:, :wa], la, wa, r, 1)
            Yd = _unpack_symmetric(Y[:, wa:], wa)
            A = A.at[jnp.arange(R), jnp.arange(R)].add(_place(_place(0.5 * Yd, la, wa, r, 1), la, wa, r, 2))
        # H_pp off the diagonal: the pairs (a < c), at block (idx_a, idx_c)
        for i, (ia, _, la, Ja, _) in enumerate(ps):
            wa = Ja.shape[1]
            for ic, _, lc, Jc, _ in ps[i + 1:]:
                wc = Jc.shape[1]
                Y = _segment_sum(_outer(Ja, Jc), ia * R + ic, R * R).reshape(R, R, wa, wc)
                A = A + _place(_place(Y, la, wa, r, 2), lc, wc, r, 3)
        for il, _, lo_l, Jl, Jl0 in ls:
            wl = Jl.shape[1]
            H_ll = H_ll + _place(_place(_segment_sum(_outer(Jl, Jl), il, M), lo_l, wl, b, 1), lo_l, wl, b, 2)
            b_l = b_l + _place(_segment_sum(-_tdot(Jl0, rf), il, M), lo_l, wl, b, 1)
            if layout.cross == "block_sparse":
                if len(ps) != 1 or sparse_blocks is not None:
                    raise ValueError("block_sparse coupling needs one group with one p and one l argument")
                (ip, _, lo_p, Jp, _), = ps
                W = _place(_place(_outer(Jp, Jl), lo_p, Jp.shape[1], r, 0), lo_l, wl, b, 1)
                sparse_blocks = (jnp.moveaxis(W, -1, 0), ip, il)
                continue
            for ip, _, lo_p, Jp, _ in ps:
                wp = Jp.shape[1]
                if lo_p + wp > k:
                    raise ValueError(f"factor {g.factor.name}: couples landmarks to p coordinates beyond "
                                     f"the {k} cross rows of the layout")
                Y = _segment_sum(_outer(Jp, Jl), ip * M + il, R * M).reshape(R, M, wp, wl)
                H_pl = H_pl + _place(_place(Y, lo_p, wp, k, 2), lo_l, wl, b, 3)
    H = A + jnp.transpose(A, (1, 0, 3, 2))
    H_pp = jnp.transpose(H, (0, 2, 1, 3)).reshape(R * r, R * r)
    b_p = b_p.reshape(-1)
    for term in dense_terms:
        Ht, bt, ct = term.normal_equations(x)
        H_pp, b_p, cost = H_pp + Ht, b_p + bt, cost + ct
    if p_live is not None:
        H_pp = H_pp + jnp.diag(jnp.repeat(jnp.where(p_live, 0.0, 1.0), r))
    # landmark blocks that no factor touches: identity (they stay put)
    untouched = jnp.all(jnp.diagonal(H_ll, axis1=1, axis2=2) <= 0, axis=1)
    H_ll = jnp.where(untouched[:, None, None], jnp.eye(b, dtype=dt), H_ll)
    if layout.cross == "block_sparse":
        blocks, row, col = sparse_blocks
        pa, pc, cb = pairs
        cross = BlockSparseCross(blocks, row, col, pa, pc, cb)
    else:
        cross = LeadingRowsCross(jnp.transpose(H_pl, (0, 2, 1, 3)).reshape(R, k, M * b))
    H_ll = H_ll[:, 0, 0] if b == 1 else H_ll
    return SchurSystem(H_pp, cross, H_ll, jnp.concatenate([b_p, b_l.reshape(-1)])), cost


def total_cost(groups, x, dense_terms=()):
    """``F(x) = ½ Σ ρ`` over every group, plus the dense terms' costs."""
    c = sum((_fg.cost(g, x) for g in groups), jnp.zeros(()))
    for term in dense_terms:
        c = c + term.cost(x)
    return c


def dense_system(kernel, robust_mode: str, f, J, linear_solver: str = "qr"):
    """The engine's dense output for whitened blocks ``f (K, d)``, ``J (K, d, n)``:
    ``(QRSystem | DenseSystem, cost)``.  ``"qr"`` keeps the square-root form
    (first-order weights, :func:`jaxvio.solver.robust.weigh_first_order`); ``"cholesky"`` forms
    ``H = Σ J̃ᵀJ̃``, ``b = −Σ Jᵀρ'f`` with the kernel's mode."""
    n = J.shape[2]
    fs, Js = f.T, jnp.transpose(J, (1, 2, 0))  # factor axis last
    if linear_solver == "qr":
        rho, (Jt,), rf = _fg.weigh(kernel, _robust.FIRST_ORDER, fs, (Js,))
        s = jnp.sum(fs * fs, axis=0)
        d1 = jnp.ones_like(s) if isinstance(kernel, _robust.L2) else jnp.maximum(kernel(s)[1], 0.0)
        ft = jnp.sqrt(d1) * fs
        return QRSystem.from_jacobian(jnp.transpose(Jt, (2, 0, 1)).reshape(-1, n), ft.T.reshape(-1)), 0.5 * jnp.sum(rho)
    rho, (Jt,), rf = _fg.weigh(kernel, robust_mode, fs, (Js,))
    H = jnp.einsum("dik,djk->ij", Jt, Jt)
    bvec = -jnp.einsum("dik,dk->i", Js, rf)
    return DenseSystem(H, bvec), 0.5 * jnp.sum(rho)
