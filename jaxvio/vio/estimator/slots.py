"""The window's landmarks: a table of ``M`` slots over the ``F`` frame slots, as
fixed-shape JAX arrays for the compiled step (:mod:`jaxvio.vio.estimator.step`).

A slot holds one feature track: its id, the frame that hosts it, its inverse depth in
that frame, and its normalized observations ``uv`` in every frame that sees it.  The
rules are pure functions of a :class:`SlotTable` pytree, so that they run under ``jit``,
``lax.scan`` and ``vmap``: a frame's new track ids take free slots (:func:`add`), pending tracks are triangulated (:func:`triangulate`,
the ones that are tried only, vmapped), the solve's observation list is compacted from the table
(:func:`entries`), gates free what a solve shows to be wrong (:func:`gate`), and the two
slides hand landmarks to later frames (:func:`slide_oldest`, :func:`drop`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .config import WindowConfig

MIN_COMMON = 20  # fewer landmarks seen in both frames than this: a keyframe (tracking is thin)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SlotTable:
    """``track (M,)`` id per slot (−1 free), ``active (M,)`` in the solve, ``host (M,)``,
    ``inv_depth (M,)``, ``uv (M, F, 2)`` and ``seen (M, F)`` the observations."""

    track: jnp.ndarray
    active: jnp.ndarray
    host: jnp.ndarray
    inv_depth: jnp.ndarray
    uv: jnp.ndarray
    seen: jnp.ndarray

    @classmethod
    def empty(cls, M: int, F: int) -> "SlotTable":
        return cls(jnp.full(M, -1, jnp.int64), jnp.zeros(M, bool), jnp.zeros(M, jnp.int32), jnp.ones(M),
                   jnp.zeros((M, F, 2)), jnp.zeros((M, F), bool))

    @property
    def live(self):
        return self.track >= 0


def _replace(t: SlotTable, **kw) -> SlotTable:
    return dataclasses.replace(t, **kw)


def free(t: SlotTable, mask) -> SlotTable:
    """The slots ``mask (M,)`` emptied."""
    return _replace(t, track=jnp.where(mask, -1, t.track), active=t.active & ~mask, seen=t.seen & ~mask[:, None])


def add(t: SlotTable, k, ids, uv, valid) -> SlotTable:
    """Store frame slot ``k``'s observations (``ids (n,)`` unique where ``valid``): ids not in
    the table take the free slots in the order given, hosted in ``k``; beyond the free
    slots, new ids are ignored until slots free up (the drop policy for more tracks than
    ``max_landmarks``: first come, first served)."""
    M = t.track.shape[0]
    eq = (ids[:, None] == t.track[None, :]) & valid[:, None] & t.live[None, :]
    found = eq.any(axis=1)
    new = valid & ~found
    rank = jnp.cumsum(new) - 1
    free_slots = jnp.nonzero(~t.live, size=M, fill_value=M)[0]
    take = new & (rank < (~t.live).sum())
    slot = jnp.where(found, jnp.argmax(eq, axis=1), jnp.where(take, free_slots[jnp.clip(rank, 0, M - 1)], -1))
    fresh = jnp.where(take, slot, M)  # M: out of range, dropped by the scatters
    started = jnp.zeros(M, bool).at[fresh].set(True, mode="drop")
    seen = t.seen & ~started[:, None]
    at = jnp.where(slot >= 0, slot, M)
    return _replace(t, track=t.track.at[fresh].set(ids, mode="drop"), active=t.active & ~started,
                    host=jnp.where(started, jnp.asarray(k, t.host.dtype), t.host),
                    uv=t.uv.at[at, k].set(uv, mode="drop"), seen=seen.at[at, k].set(True, mode="drop"))


def _dlt(R_wc, p_wc, uv, views):
    """Linear triangulation (:func:`jaxvio.vio.triangulation.triangulate`) from the ``views (F,)``
    of one track: the rows ``u P₃ − P₁``, ``v P₃ − P₂`` of each view, zero for the others."""
    P = jnp.concatenate([jnp.swapaxes(R_wc, 1, 2), -jnp.einsum("fji,fj->fi", R_wc, p_wc)[:, :, None]], axis=2)
    rows = jnp.stack([uv[:, :1] * P[:, 2] - P[:, 0], uv[:, 1:] * P[:, 2] - P[:, 1]], axis=1)
    rows = jnp.where(views[:, None, None], rows, 0.0).reshape(-1, 4)
    X = jnp.linalg.svd(rows, full_matrices=False)[2][-1]
    return X[:3] / X[3]


def _views_check(R_wc, p_wc, uv, views):
    X = _dlt(R_wc, p_wc, uv, views)
    Xc = jnp.einsum("fji,fj->fi", R_wc, X - p_wc)  # each view's camera frame
    err = jnp.linalg.norm(Xc[:, :2] / Xc[:, 2:3] - uv, axis=1)
    return Xc, jnp.where(views, err, 0.0)


def _ready(R_wc, uv, views, cfg: WindowConfig):
    """Whether a pending track is tried: ``min_views`` views (at least 2) and
    ``min_parallax`` between the rays of its first and last view."""
    F = views.shape[0]
    nv = views.sum()
    first, last = jnp.argmax(views), F - 1 - jnp.argmax(views[::-1])
    rays = jnp.concatenate([uv, jnp.ones((F, 1))], axis=1)
    a, b = R_wc[first] @ rays[first], R_wc[last] @ rays[last]
    parallax = jnp.arccos(jnp.clip(a @ b / jnp.linalg.norm(a) / jnp.linalg.norm(b), -1, 1))
    return (nv >= 2) & (parallax >= cfg.min_parallax) & (nv >= cfg.min_views)


def _triangulate_one(R_wc, p_wc, uv, views, cfg: WindowConfig):
    """One track that is tried (:func:`_ready`): ``(ok, host, inv_depth, views)``."""
    F = views.shape[0]
    Xc, err = _views_check(R_wc, p_wc, uv, views)
    if cfg.outlier_chi2 is not None:  # drop the worst view while one fails and more than min_views remain

        def body(_, c):
            views, Xc, err = c
            bad = ((views.sum() > cfg.min_views) & jnp.all(jnp.where(views, jnp.isfinite(err), True))
                   & (jnp.max(err) > cfg.max_reprojection))
            views = jnp.where(bad, views & (jnp.arange(F) != jnp.argmax(err)), views)
            Xc2, err2 = _views_check(R_wc, p_wc, uv, views)
            return views, jnp.where(bad, Xc2, Xc), jnp.where(bad, err2, err)

        views, Xc, err = jax.lax.fori_loop(0, F, body, (views, Xc, err))
    host = jnp.argmax(views)
    z = Xc[:, 2]
    ok = (jnp.all(jnp.where(views[:, None], jnp.isfinite(Xc), True))
          & jnp.all(jnp.where(views, z > cfg.min_depth, True))
          & (z[host] < cfg.max_depth) & (jnp.max(err) <= cfg.max_reprojection))
    return ok, host, 1.0 / z[host], views


#: Tracks triangulated per pass of :func:`triangulate`'s loop.
TRIANGULATION_CHUNK = 16


def triangulate(t: SlotTable, n, cameras, cfg: WindowConfig) -> SlotTable:
    """Give a depth to the pending tracks, every slot at once: each
    live, inactive track with ``min_views`` views in the ``n`` live frames and
    ``min_parallax`` between its first and last ray is triangulated from all its views
    and hosted in the first; it enters the solve if the point lies beyond ``min_depth`` in
    every view, its host depth is below ``max_depth`` and every view reprojects within
    ``max_reprojection``.  With the chi-square gate on (``outlier_chi2``), the worst view
    leaves the track while one fails and more than ``min_views`` remain.
    ``cameras = (R_wc (F, 3, 3), p_wc (F, 3))``.

    Only the tracks that are tried reach the SVDs: they are compacted, the lowest slots
    first, and triangulated :data:`TRIANGULATION_CHUNK` at a time in a loop that runs as
    often as they need (a few per frame; an SVD of every slot cost more than the rest of
    the step's bookkeeping)."""
    M, F = t.seen.shape
    pending = t.live & ~t.active
    views = t.seen & (jnp.arange(F) < n)[None, :] & pending[:, None]
    go = jax.vmap(_ready, in_axes=(None, 0, 0, None))(cameras[0], t.uv, views, cfg) & pending
    C = TRIANGULATION_CHUNK
    order = jnp.nonzero(go, size=-(-M // C) * C, fill_value=M)[0]  # M: no slot (dropped by the scatters)

    def chunk(i, acc):
        sl = jax.lax.dynamic_slice(order, (i * C,), (C,))
        at = jnp.clip(sl, 0, M - 1)
        res = jax.vmap(_triangulate_one, in_axes=(None, None, 0, 0, None))(*cameras, t.uv[at], views[at], cfg)
        return tuple(a.at[sl].set(r.astype(a.dtype), mode="drop") for a, r in zip(acc, res))

    init = (jnp.zeros(M, bool), t.host, t.inv_depth, views)
    ok, host, lam, kept = jax.lax.fori_loop(0, -(-go.sum() // C), chunk, init)
    # with the chi-square gate the views dropped in the attempt leave the track, kept or not
    seen = jnp.where(go[:, None], t.seen & (kept | ~views), t.seen)
    return _replace(t, active=t.active | ok, host=jnp.where(ok, host, t.host),
                    inv_depth=jnp.where(ok, lam, t.inv_depth), seen=seen)


def entries(t: SlotTable, n, K: int):
    """The solve's observation list: ``(slot, frame, uv, mask (K,), left_out)`` of the
    observations of active landmarks in the ``n`` live frames but their host, the lowest
    slots first, at most ``K``; ``left_out`` counts those beyond ``K``."""
    M, F = t.seen.shape
    use = t.seen & t.active[:, None] & (jnp.arange(F) < n)[None, :] & (jnp.arange(F)[None, :] != t.host[:, None])
    count = use.sum()
    idx = jnp.nonzero(use.reshape(-1), size=K, fill_value=0)[0]
    mask = jnp.arange(K) < count
    m, f = jnp.where(mask, idx // F, 0), jnp.where(mask, idx % F, 0)
    uv = jnp.where(mask[:, None], t.uv[m, f], 0.0)
    return m.astype(jnp.int32), f.astype(jnp.int32), uv, mask, jnp.maximum(count - K, 0)


def gate(t: SlotTable, errors, act, m, f, cfg: WindowConfig):
    """The outlier gates after a solve (VINS-Mono's, or the per-observation chi-square test),
    from the solve's unwhitened error norms ``errors (K,)`` of the entries ``(m, f)`` and their
    active flags ``act`` (false for unused capacity); returns ``(table, freed, rejected)``
    (counts).  A landmark is freed when its depth left ``[min_depth, max_depth]``, or when
    its mean error is above ``max_reprojection``.  With ``outlier_chi2`` set the test is on
    the (lower) *median* error instead (a wrong depth or host observation), and in the
    landmarks kept each observation whose whitened error ``s = (|r| · vis_sqrt_info)²``
    exceeds ``outlier_chi2`` leaves its track."""
    M, F = t.seen.shape
    lam = t.inv_depth
    bad = t.active & ((lam < 1.0 / cfg.max_depth) | (lam > 1.0 / cfg.min_depth))
    m = jnp.where(act, m, M)  # inactive entries out of range: dropped by the scatters
    r = jnp.zeros((M, F)).at[m, f].set(errors, mode="drop")
    a = jnp.zeros((M, F), bool).at[m, f].set(True, mode="drop")
    n_obs = a.sum(axis=1)
    rejected = jnp.zeros((), jnp.int64)
    seen = t.seen
    if cfg.outlier_chi2 is None:
        mean_err = jnp.where(n_obs > 0, (r * a).sum(axis=1) / jnp.maximum(n_obs, 1), 0.0)
        bad = bad | (t.active & (mean_err > cfg.max_reprojection))
    else:
        srt = jnp.sort(jnp.where(a, r, jnp.inf), axis=1)
        med = jnp.take_along_axis(srt, (jnp.maximum(n_obs - 1, 0) // 2)[:, None], axis=1)[:, 0]
        bad = bad | (t.active & (n_obs > 0) & (med > cfg.max_reprojection))
        out = a & ~bad[:, None] & ((r * cfg.vis_sqrt_info) ** 2 > cfg.outlier_chi2)
        seen, rejected = seen & ~out, out.sum()
    return free(_replace(t, seen=seen), bad), bad.sum(), rejected


def rehost(t: SlotTable, mask, old, new, cameras, cfg: WindowConfig) -> SlotTable:
    """Hand the landmarks ``mask`` from host slot ``old`` to the slots ``new (M,)`` (VINS-Mono's
    depth shift): the depths are transferred, ``λ_new = 1 / z(R_wc1ᵀ (R_wc0 f_c0 / λ + p_wc0 − p_wc1))``, and
    the active ones whose new depth leaves ``(min_depth, max_depth)`` are freed."""
    R_wc, p_wc = cameras
    R1, p1 = R_wc[new], p_wc[new]
    f_c0 = jnp.concatenate([t.uv[:, old], jnp.ones((t.uv.shape[0], 1))], axis=1) / t.inv_depth[:, None]
    Xc = jnp.einsum("kji,kj->ki", R1, f_c0 @ R_wc[old].T + p_wc[old] - p1)
    moved = mask & t.active
    ok = (cfg.min_depth < Xc[:, 2]) & (Xc[:, 2] < cfg.max_depth)
    t = _replace(t, inv_depth=jnp.where(moved & ok, 1.0 / Xc[:, 2], t.inv_depth))
    t = free(t, moved & ~ok)
    return _replace(t, host=jnp.where(mask & ~(moved & ~ok), new.astype(t.host.dtype), t.host))


def slide_oldest(t: SlotTable, n, cameras, cfg: WindowConfig) -> SlotTable:
    """Frame slot 0 leaves: its landmarks move to the next live frame that sees them (freed
    where none does); every frame column shifts down by one.  With
    ``landmark_handoff == "restart"`` its triangulated landmarks, whose every observation
    went into the prior with it, are freed instead: their tracks start again from their
    next observation."""
    M, F = t.seen.shape
    if cfg.landmark_handoff == "restart":  # their observations are in the prior: the tracks start again
        t = free(t, t.live & (t.host == 0) & t.active)
    hosted = t.live & (t.host == 0)
    later = t.seen[:, 1:] & (jnp.arange(1, F) < n)[None, :]
    seen_later = later.any(axis=1)
    t = rehost(t, hosted & seen_later, 0, jnp.argmax(later, axis=1) + 1, cameras, cfg)
    t = free(t, hosted & ~seen_later)
    uv = jnp.concatenate([t.uv[:, 1:], jnp.zeros((M, 1, 2))], axis=1)
    seen = jnp.concatenate([t.seen[:, 1:], jnp.zeros((M, 1), bool)], axis=1)
    return _replace(t, uv=uv, seen=seen, host=jnp.where(t.live, t.host - 1, 0).astype(t.host.dtype))


def drop(t: SlotTable, c: int, newest: int, cameras, cfg: WindowConfig) -> SlotTable:
    """Frame slot ``c`` leaves without a visual trace (its observations are discarded); its landmarks move to
    ``newest`` if it sees them (freed otherwise), and column ``newest`` moves into ``c``."""
    hosted = t.live & (t.host == c)
    seen_new = t.seen[:, newest]
    t = rehost(t, hosted & seen_new, c, jnp.full(t.track.shape, newest), cameras, cfg)
    t = free(t, hosted & ~seen_new)
    uv = t.uv.at[:, c].set(t.uv[:, newest]).at[:, newest].set(0.0)
    seen = t.seen.at[:, c].set(t.seen[:, newest]).at[:, newest].set(False)
    return _replace(t, uv=uv, seen=seen, host=jnp.where(t.host == newest, c, t.host).astype(t.host.dtype))


def is_keyframe(t: SlotTable, a: int, b: int, parallax: float | None):
    """Whether frame slot ``b`` is a keyframe after slot ``a`` (VINS-Mono's parallax test, a
    traced bool): the landmarks seen in both moved on average by at least ``parallax`` on
    the normalized plane, ``mean_l |uv_l,a − uv_l,b| ≥ parallax``, or fewer than
    :data:`MIN_COMMON` are seen in both.  ``parallax=None``: every frame is a keyframe.  A
    full window marginalizes its oldest frame when the second-newest is a keyframe, and
    drops the second-newest otherwise."""
    if parallax is None:
        return jnp.asarray(True)
    both = t.seen[:, a] & t.seen[:, b] & t.live
    moved = jnp.linalg.norm(t.uv[:, a] - t.uv[:, b], axis=1)
    mean = jnp.where(both, moved, 0.0).sum() / jnp.maximum(both.sum(), 1)
    return (both.sum() < MIN_COMMON) | (mean >= parallax)
