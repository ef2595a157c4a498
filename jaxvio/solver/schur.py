"""Normal equations with a block-diagonal landmark part, solved by the Schur complement.

One class, :class:`SchurSystem`, serves every problem whose variables split into a
small dense part ``p`` (window frames, BAL cameras) and many landmarks ``l`` that are
coupled only through ``p`` (inverse depths, 3-D points)::

    [H_pp   H_pl] [δp]   [b_p]
    [H_plᵀ  H_ll] [δl] = [b_l],     H_ll = blockdiag(H_ll[0], …, H_ll[M−1]),

with landmark blocks of size ``b × b``: ``H_ll`` is ``(M,)`` for ``b = 1`` (the
window's inverse depths) or ``(M, b, b)`` (``b = 3`` for BAL points).  ``solve``
eliminates the landmarks::

    A = H_pp + D_p,   C = H_ll + D_l  (block by block)
    S = A − H_pl C⁻¹ H_plᵀ,   S δp = b_p − H_pl C⁻¹ b_l,   δl = C⁻¹ (b_l − H_plᵀ δp)

and solves ``S`` by a dense Cholesky (:func:`jaxvio.solver.linear.cholesky_solve`).
A landmark block that is not positive definite after damping gets ``C⁻¹ = 0``: that
landmark is held fixed for the step (for ``b = 1``: ``c ≤ 0``).

The coupling ``H_pl`` is one of

* a dense ``(n_p, M·b)`` array;
* a :class:`LeadingRowsCross`: dense, but only the first ``k`` rows of each block
  row are nonzero (the window: every landmark touches the 6 pose entries of up to
  F frames through its host and target poses, never velocities or biases);
* a :class:`BlockSparseCross`: one ``r × b`` block per measurement, at block row
  ``row[k]`` (e.g. camera ``k``'s 9 columns) and landmark ``col[k]`` (bundle
  adjustment, where each observation couples one camera with one point).  The
  product ``H_pl C⁻¹ H_plᵀ`` is then formed from the pairs of measurements that share
  a landmark, never from a dense ``H_pl``.

Both implement ``matvec`` (``H_pl v``), ``rmatvec`` (``H_plᵀ v``) and ``gram``
(``H_pl C⁻¹ H_plᵀ``); everything else (damping, block inverses, the reduced system,
back-substitution, the system protocol of :mod:`jaxvio.solver.linear`) is shared.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import cho_solve

from .linear import cholesky_solve

__all__ = ["SchurSystem", "BlockSparseCross", "DenseCross", "LeadingRowsCross", "landmark_pairs", "pair_layout", "block_inverse"]


# ----------------------------------------------------------------------------- landmark blocks


def block_inverse(C):
    """Inverse of each landmark block: ``(M,)`` → ``(M,)``, ``(M, b, b)`` → ``(M, b, b)``.

    A block that is not positive definite (``c ≤ 0``; a failed Cholesky) gets zero.
    """
    if C.ndim == 1:
        return jnp.where(C > 0, 1.0 / jnp.where(C > 0, C, 1.0), 0.0)
    b = C.shape[-1]

    def one(c):
        L = jnp.linalg.cholesky(c)
        inv = cho_solve((L, True), jnp.eye(b, dtype=c.dtype))
        return jnp.where(jnp.all(jnp.isfinite(inv)), 0.5 * (inv + inv.T), 0.0)

    return jax.vmap(one)(C)


def _apply_blocks(Cb, v):
    """``blockdiag(Cb) v`` for ``v`` of length ``M·b``."""
    if Cb.ndim == 1:
        return Cb * v
    M, b, _ = Cb.shape
    return jnp.einsum("mij,mj->mi", Cb, v.reshape(M, b)).reshape(-1)


def _block_diag_entries(Cb):
    if Cb.ndim == 1:
        return Cb
    return jnp.diagonal(Cb, axis1=1, axis2=2).reshape(-1)


def _add_block_damping(Cb, d):
    """``Cb + diag(d)`` block by block (``d`` of length ``M·b``)."""
    if Cb.ndim == 1:
        return Cb + d
    M, b, _ = Cb.shape
    return Cb + d.reshape(M, b)[:, :, None] * jnp.eye(b, dtype=Cb.dtype)


def _dense_blocks(Cb):
    if Cb.ndim == 1:
        return jnp.diag(Cb)
    M, b, _ = Cb.shape
    out = jnp.zeros((M, b, M, b), Cb.dtype).at[jnp.arange(M), :, jnp.arange(M), :].set(Cb)
    return out.reshape(M * b, M * b)


# ----------------------------------------------------------------------------- coupling H_pl


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class DenseCross:
    """``H_pl`` as a dense ``(n_p, M·b)`` array."""

    H: jnp.ndarray

    def matvec(self, v):
        return self.H @ v

    def rmatvec(self, v):
        return self.H.T @ v

    def gram(self, Cinv):
        """``H_pl blockdiag(Cinv) H_plᵀ``."""
        if Cinv.ndim == 1:
            return (self.H * Cinv) @ self.H.T
        M, b, _ = Cinv.shape
        HC = jnp.einsum("nmi,mij->nmj", self.H.reshape(-1, M, b), Cinv).reshape(self.H.shape)
        return HC @ self.H.T

    def dense(self, n_p=None, M=None):
        return self.H


def landmark_pairs(col) -> tuple[np.ndarray, np.ndarray]:
    """All pairs ``(a, c)``, ``a ≠ c``, of measurements on the same landmark, each once.

    Host-side (numpy); ``col`` is the landmark of each measurement.  Returns int32
    arrays ``pair_a, pair_c`` (``Σ_m n_m(n_m − 1)/2`` pairs for ``n_m`` measurements of
    landmark ``m``).
    """
    col = np.asarray(col)
    order = np.argsort(col, kind="stable")
    s = col[order]
    a, c = [], []
    d = 1
    while d < s.size:
        same = np.flatnonzero(s[d:] == s[:-d])
        if same.size == 0:
            break  # sorted: no landmark has more than d measurements
        a.append(order[same])
        c.append(order[same + d])
        d += 1
    if not a:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    return np.concatenate(a).astype(np.int32), np.concatenate(c).astype(np.int32)


PAIR_CHUNK = 64  # pairs summed per chunk in BlockSparseCross.gram


def pair_layout(row, col, n_rows: int, chunk: int = PAIR_CHUNK):
    """The measurement pairs of :func:`landmark_pairs`, grouped for :class:`BlockSparseCross`.

    Host-side (numpy).  The pairs are sorted by the block ``(row[a], row[c])`` of
    ``H_pl C⁻¹ H_plᵀ`` they add to and padded, block by block, to whole chunks of
    ``chunk`` pairs; padding entries hold the index ``K = len(row)`` (a zero block).
    Returns ``(pair_a, pair_c, chunk_block)``: int32 arrays of length ``n_chunks·chunk``,
    ``n_chunks·chunk`` and ``n_chunks`` (``chunk_block = row[a]·n_rows + row[c]``).
    Summing a chunk is one small matrix product, so no per-pair scatter is needed.
    """
    row, col = np.asarray(row), np.asarray(col)
    K = row.size
    if np.any((row < 0) | (row >= n_rows)):
        raise ValueError(f"pair_layout: row indices must lie in [0, {n_rows})")
    pa, pc = landmark_pairs(col)
    seg = row[pa].astype(np.int64) * n_rows + row[pc]
    order = np.argsort(seg, kind="stable")
    pa, pc, seg = pa[order], pc[order], seg[order]
    counts = np.bincount(seg, minlength=n_rows * n_rows)
    n_chunks = -(-counts // chunk)
    first_pair = np.concatenate([[0], np.cumsum(counts)[:-1]])
    first_slot = chunk * np.concatenate([[0], np.cumsum(n_chunks)[:-1]])
    slot = np.arange(seg.size) - np.repeat(first_pair, counts) + np.repeat(first_slot, counts)
    A = np.full(chunk * int(n_chunks.sum()), K, np.int32)
    Cc = np.full_like(A, K)
    A[slot], Cc[slot] = pa, pc
    chunk_block = np.repeat(np.arange(n_rows * n_rows), n_chunks).astype(np.int32)
    return A, Cc, chunk_block


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BlockSparseCross:
    """``H_pl`` as one ``r × b`` block per measurement.

    ``blocks (K, r, b)``: block ``k`` sits at rows ``r·row[k] … r·row[k]+r−1`` and
    landmark ``col[k]``'s ``b`` columns (blocks at the same place add up).
    ``pair_a, pair_c, chunk_block``: the pairs of measurements that share a landmark, as
    laid out by :func:`pair_layout`; they give the off-diagonal terms of
    ``H_pl C⁻¹ H_plᵀ``.
    """

    blocks: jnp.ndarray
    row: jnp.ndarray
    col: jnp.ndarray
    pair_a: jnp.ndarray
    pair_c: jnp.ndarray
    chunk_block: jnp.ndarray

    @classmethod
    def build(cls, blocks, row, col, n_rows: int, chunk: int = PAIR_CHUNK) -> "BlockSparseCross":
        """From host-side ``row``, ``col`` (computes the pair layout)."""
        pa, pc, cb = pair_layout(row, col, n_rows, chunk)
        return cls(jnp.asarray(blocks), jnp.asarray(row, jnp.int32), jnp.asarray(col, jnp.int32), jnp.asarray(pa),
                   jnp.asarray(pc), jnp.asarray(cb))

    def _sizes(self, n_p):
        r = self.blocks.shape[1]
        return n_p // r, r, self.blocks.shape[2]

    def matvec(self, v, n_p):
        R, r, b = self._sizes(n_p)
        vl = v.reshape(-1, b)[self.col]  # (K, b)
        return jax.ops.segment_sum(jnp.einsum("kij,kj->ki", self.blocks, vl), self.row, num_segments=R).reshape(-1)

    def rmatvec(self, v, M):
        r, b = self.blocks.shape[1:]
        vp = v.reshape(-1, r)[self.row]  # (K, r)
        return jax.ops.segment_sum(jnp.einsum("kij,ki->kj", self.blocks, vp), self.col, num_segments=M).reshape(-1)

    def gram(self, Cinv, n_p):
        """``H_pl blockdiag(Cinv) H_plᵀ`` (n_p, n_p).

        ``Σ_m Σ_{a,c on m} W_a C_m⁻¹ W_cᵀ`` at block ``(row[a], row[c])``: the terms
        ``a = c`` per measurement, the pairs ``a ≠ c`` chunk by chunk, and their
        transposes for ``(c, a)``.
        """
        R, r, b = self._sizes(n_p)
        Cb = Cinv[:, None, None] if Cinv.ndim == 1 else Cinv
        W = self.blocks
        Y = jnp.einsum("kij,kjl->kil", W, Cb[self.col])  # W_k C⁻¹ (K, r, b)
        diag = jax.ops.segment_sum(jnp.einsum("kil,kml->kim", Y, W), self.row, num_segments=R)
        n_chunks = self.chunk_block.shape[0]
        if n_chunks:
            zero = jnp.zeros((1, r, b), W.dtype)
            Ya = jnp.concatenate([Y, zero])[self.pair_a].reshape(n_chunks, -1, r, b)
            Wc = jnp.concatenate([W, zero])[self.pair_c].reshape(n_chunks, -1, r, b)
            off = jax.ops.segment_sum(jnp.einsum("nqil,nqml->nim", Ya, Wc), self.chunk_block, num_segments=R * R)
        else:  # no landmark is measured twice
            off = jnp.zeros((R * R, r, r), W.dtype)
        G = off.reshape(R, R, r, r)
        G = G + jnp.swapaxes(jnp.swapaxes(G, 0, 1), 2, 3)
        G = G.at[jnp.arange(R), jnp.arange(R)].add(diag)
        return G.transpose(0, 2, 1, 3).reshape(R * r, R * r)

    def dense(self, n_p, M):
        R, r, b = self._sizes(n_p)
        out = jnp.zeros((R, r, M, b), self.blocks.dtype).at[self.row, :, self.col, :].add(self.blocks)
        return out.reshape(R * r, M * b)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LeadingRowsCross:
    """``H_pl`` whose block rows are zero below their first ``k`` rows.

    ``H (R, k, M·b)``: rows ``r·i … r·i+k−1`` of ``H_pl`` (``r = n_p / R``); the other
    ``r − k`` rows of each block row are zero.  The window's frames are such rows: a
    landmark couples only to the 6 pose entries ``[δp, δθ]`` of a 15-dim frame, never
    to its velocity or biases, so the Schur product ``H_pl C⁻¹ H_plᵀ`` needs
    ``(R·k)²`` entries instead of ``n_p²`` (``(66/165)² ≈ 1/6`` of the FLOPs).
    """

    H: jnp.ndarray

    def _sizes(self, n_p):
        R, k, _ = self.H.shape
        return R, k, n_p // R

    def matvec(self, v, n_p):
        R, k, r = self._sizes(n_p)
        y = self.H @ v  # (R, k)
        return jnp.zeros((R, r), y.dtype).at[:, :k].set(y).reshape(-1)

    def rmatvec(self, v, M):
        R, k, _ = self.H.shape
        return jnp.einsum("rkm,rk->m", self.H, v.reshape(R, -1)[:, :k])

    def gram(self, Cinv, n_p):
        R, k, r = self._sizes(n_p)
        G = DenseCross(self.H.reshape(R * k, -1)).gram(Cinv).reshape(R, k, R, k)
        return jnp.zeros((R, r, R, r), G.dtype).at[:, :k, :, :k].set(G).reshape(n_p, n_p)

    def dense(self, n_p, M):
        R, k, r = self._sizes(n_p)
        return jnp.zeros((R, r, self.H.shape[2]), self.H.dtype).at[:, :k].set(self.H).reshape(n_p, -1)


def _cross(H_pl):
    return H_pl if isinstance(H_pl, (BlockSparseCross, DenseCross, LeadingRowsCross)) else DenseCross(H_pl)


# ----------------------------------------------------------------------------- the system


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SchurSystem:
    """Normal equations ``H δ = b`` with block-diagonal landmarks (see the module doc).

    ``H_pp (n_p, n_p)``; ``H_pl`` a dense ``(n_p, M·b)`` array, a
    :class:`LeadingRowsCross` or a :class:`BlockSparseCross`; ``H_ll`` ``(M,)`` (1×1 blocks) or ``(M, b, b)``;
    ``b (n_p + M·b,)`` ordered ``[b_p, b_l]``.  Implements the system protocol of
    :mod:`jaxvio.solver.linear` (``diag``, ``gradient``, ``matvec``, ``solve``).
    """

    H_pp: jnp.ndarray
    H_pl: object
    H_ll: jnp.ndarray
    b: jnp.ndarray

    @property
    def h_ll(self):
        """``H_ll`` (the name of the 1×1-block field before blocks were generalized)."""
        return self.H_ll

    @property
    def n_p(self) -> int:
        return self.H_pp.shape[0]

    @property
    def n_landmarks(self) -> int:
        return self.H_ll.shape[0]

    @property
    def block_size(self) -> int:
        return 1 if self.H_ll.ndim == 1 else self.H_ll.shape[-1]

    def _matvec_pl(self, v):
        X = _cross(self.H_pl)
        return X.matvec(v) if isinstance(X, DenseCross) else X.matvec(v, self.n_p)

    def _rmatvec_pl(self, v):
        X = _cross(self.H_pl)
        return X.rmatvec(v) if isinstance(X, DenseCross) else X.rmatvec(v, self.n_landmarks)

    def _gram(self, Cinv):
        X = _cross(self.H_pl)
        return X.gram(Cinv) if isinstance(X, DenseCross) else X.gram(Cinv, self.n_p)

    def diag(self):
        return jnp.concatenate([jnp.diag(self.H_pp), _block_diag_entries(self.H_ll)])

    def gradient(self):
        return -self.b

    def matvec(self, v):
        vp, vl = v[: self.n_p], v[self.n_p :]
        return jnp.concatenate([self.H_pp @ vp + self._matvec_pl(vl), self._rmatvec_pl(vp) + _apply_blocks(self.H_ll, vl)])

    def finite(self):
        """Whether ``H`` and ``b`` are finite, from ``diag(H)`` and ``b`` alone: ``H`` is a
        Gram matrix (a sum of ``J̃ᵀJ̃`` blocks, and the prior's), so ``|H_ij| ≤ √(H_ii H_jj)``
        and a NaN or ∞ anywhere in ``J̃`` shows on the diagonal (no pass over ``H_pp`` and
        the coupling)."""
        return jnp.all(jnp.isfinite(self.diag())) & jnp.all(jnp.isfinite(self.b))

    def _reduced(self, damping):
        bp, bl = self.b[: self.n_p], self.b[self.n_p :]
        cinv = block_inverse(_add_block_damping(self.H_ll, damping[self.n_p :]))
        S = self.H_pp + jnp.diag(damping[: self.n_p]) - self._gram(cinv)
        return S, bp - self._matvec_pl(_apply_blocks(cinv, bl)), cinv

    def reduced(self, damping):
        """``(S, rhs, C⁻¹)``: the Schur complement (symmetrized) and its right-hand side, with damping."""
        S, rhs, cinv = self._reduced(damping)
        return 0.5 * (S + S.T), rhs, cinv

    def solve(self, damping):
        # S is symmetric up to rounding and the Cholesky reads one triangle of it, so
        # the symmetrizing pass of reduced() is skipped
        S, rhs, cinv = self._reduced(damping)
        dp, ok = cholesky_solve(S, rhs)
        dl = _apply_blocks(cinv, self.b[self.n_p :] - self._rmatvec_pl(dp))
        dx = jnp.concatenate([dp, dl])
        ok = ok & jnp.all(jnp.isfinite(dx))
        return jnp.where(ok, dx, 0.0), ok

    def dense(self):
        """The full ``H`` (for tests and pictures; ``(n_p + M·b)²`` entries)."""
        X = _cross(self.H_pl)
        H_pl = X.dense(self.n_p, self.n_landmarks)
        top = jnp.concatenate([self.H_pp, H_pl], axis=1)
        bot = jnp.concatenate([H_pl.T, _dense_blocks(self.H_ll)], axis=1)
        return jnp.concatenate([top, bot], axis=0)
