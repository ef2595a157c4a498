"""The window's landmarks: a fixed table of ``M`` slots over the ``F`` frame slots.

A slot holds one feature track: its id, the frame that hosts it, its inverse depth
in that frame, and its normalized observations ``uv`` in every frame that sees it.
A track gets a slot when its id is first seen (:meth:`Landmarks.add`); it enters the
window solve once it is triangulated (:func:`triangulate_pending`); when its host
frame leaves the window it moves to a later frame with its depth transferred
(:meth:`Landmarks.rehost`); it is freed when no frame in the window sees it any more,
or when a gate rejects it (:mod:`jaxvio.vio.estimator.gates`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..triangulation import triangulate
from .config import WindowConfig


@dataclasses.dataclass
class Landmarks:
    """The slot table.  ``track (M,)`` id of the track in each slot, −1 when free;
    ``active (M,)`` triangulated, so in the window solve; ``host (M,)`` frame slot of the
    depth; ``inv_depth (M,)``; ``uv (M, F, 2)`` and ``seen (M, F)`` the observations;
    ``slot_of`` the slot of each live track id."""

    track: np.ndarray
    active: np.ndarray
    host: np.ndarray
    inv_depth: np.ndarray
    uv: np.ndarray
    seen: np.ndarray
    slot_of: dict

    @classmethod
    def empty(cls, M: int, F: int) -> "Landmarks":
        return cls(np.full(M, -1, np.int64), np.zeros(M, bool), np.zeros(M, np.int32), np.ones(M),
                   np.zeros((M, F, 2)), np.zeros((M, F), bool), {})

    @property
    def live(self) -> np.ndarray:
        """``(M,)`` slots that hold a track."""
        return self.track >= 0

    def add(self, k: int, ids, uv) -> None:
        """Store frame slot ``k``'s observations (``ids`` unique); ids not seen before take
        the free slots in the order given, hosted in ``k``.  With every slot taken, the
        remaining new ids are ignored."""
        slots = np.fromiter((self.slot_of.get(int(i), -1) for i in ids), np.int64, len(ids))
        new = np.flatnonzero(slots < 0)
        free = np.flatnonzero(self.track < 0)[: new.size]
        new = new[: free.size]
        slots[new] = free
        self.slot_of.update(zip(np.asarray(ids)[new].tolist(), free.tolist()))
        self.track[free], self.active[free], self.host[free] = np.asarray(ids)[new], False, k
        self.seen[free] = False
        ok = slots >= 0
        self.uv[slots[ok], k] = np.asarray(uv)[ok]
        self.seen[slots[ok], k] = True

    def free(self, s: int) -> None:
        self.slot_of.pop(int(self.track[s]), None)
        self.track[s], self.active[s] = -1, False
        self.seen[s] = False

    def entries(self, n: int, K: int):
        """``(slot, frame, left_out)``: the observations that enter the window solve (active
        landmarks, the ``n`` live frames, not the host), at most ``K`` of them, the lowest
        slots first; ``left_out`` counts those beyond ``K``."""
        use = self.seen & self.active[:, None]
        use[:, n:] = False
        use[np.arange(self.track.size), self.host] = False
        m, f = np.nonzero(use)
        return m[:K], f[:K], max(int(m.size) - K, 0)

    def uv_host(self) -> np.ndarray:
        return self.uv[np.arange(self.track.size), self.host]

    def rehost(self, slots, old: int, new, cameras, cfg: WindowConfig) -> None:
        """Hand the landmarks ``slots`` from host slot ``old`` to the slots ``new`` (one each),
        transferring their depths (VINS-Mono's depth shift)::

            X_c1 = R_wc1ᵀ (R_wc0 f_c0 / λ + p_wc0 − p_wc1),   λ_new = 1 / z(X_c1)

        ``cameras = (R_wc (F, 3, 3), p_wc (F, 3))``.  Frees those whose transferred depth
        is outside ``[min_depth, max_depth]``."""
        slots, new = np.asarray(slots, np.int64), np.asarray(new, np.int64)
        act = self.active[slots]
        if act.any():
            s, n = slots[act], new[act]
            R_wc, p_wc = cameras
            R0, p0, R1, p1 = R_wc[old], p_wc[old], R_wc[n], p_wc[n]
            f_c0 = np.concatenate([self.uv[s, old], np.ones((s.size, 1))], axis=1) / self.inv_depth[s, None]
            Xc = np.einsum("kji,kj->ki", R1, f_c0 @ R0.T + p0 - p1)
            ok = (cfg.min_depth < Xc[:, 2]) & (Xc[:, 2] < cfg.max_depth)
            self.inv_depth[s[ok]] = 1.0 / Xc[ok, 2]
            for k in s[~ok]:
                self.free(k)
            keep = np.ones(slots.size, bool)
            keep[np.flatnonzero(act)[~ok]] = False
            slots, new = slots[keep], new[keep]
        self.host[slots] = new

    def slide_oldest(self, n: int, cameras, cfg: WindowConfig) -> None:
        """Frame slot 0 leaves: its landmarks move to the next frame that sees them (freed
        where none does), and every frame column shifts down by one.  With
        ``cfg.landmark_handoff == "restart"`` its triangulated landmarks, whose every
        observation went into the prior with it, are freed instead: their tracks start again
        from their next observation."""
        if cfg.landmark_handoff == "restart":
            for s in np.flatnonzero(self.live & (self.host == 0) & self.active):
                self.free(s)
        hosted = np.flatnonzero(self.live & (self.host == 0))
        later = self.seen[hosted, 1:n]
        seen = later.any(axis=1)
        self.rehost(hosted[seen], 0, np.argmax(later[seen], axis=1) + 1, cameras, cfg)
        for s in hosted[~seen]:
            self.free(s)
        M = self.track.size
        self.uv = np.concatenate([self.uv[:, 1:], np.zeros((M, 1, 2))], axis=1)
        self.seen = np.concatenate([self.seen[:, 1:], np.zeros((M, 1), bool)], axis=1)
        self.host = np.where(self.live, self.host - 1, 0).astype(np.int32)

    def drop(self, c: int, newest: int, cameras, cfg: WindowConfig) -> None:
        """Frame slot ``c`` leaves without a visual trace: its observations are discarded, the
        landmarks it hosts move to ``newest`` if it sees them (freed otherwise), and column
        ``newest`` moves into ``c``."""
        hosted = np.flatnonzero(self.live & (self.host == c))
        seen = self.seen[hosted, newest]
        self.rehost(hosted[seen], c, np.full(int(seen.sum()), newest), cameras, cfg)
        for s in hosted[~seen]:
            self.free(s)
        self.uv[:, c], self.seen[:, c] = self.uv[:, newest], self.seen[:, newest]
        self.uv[:, newest], self.seen[:, newest] = 0.0, False
        self.host = np.where(self.host == newest, c, self.host).astype(np.int32)


def _parallax(R_wc, rays, first: int, last: int) -> float:
    """Angle [rad] between the first and last rays of a track, rotated into the world."""
    a, b = R_wc[first] @ rays[0], R_wc[last] @ rays[-1]
    return float(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def triangulate_pending(lms: Landmarks, n: int, camera_poses, cfg: WindowConfig) -> None:
    """Give a depth to each track not yet in the solve that has ``min_views`` views in the
    ``n`` live frames, with ``min_parallax`` between its first and last ray: linear
    triangulation (:func:`jaxvio.vio.triangulation.triangulate`) from all of them, hosted in
    the first.  The point must lie in front of every camera (beyond ``min_depth``, its
    host depth below ``max_depth``) and reproject within ``max_reprojection``.  With the
    chi-square gate on (``outlier_chi2``), the worst view is dropped from the track while
    one fails and more than ``min_views`` remain.  ``camera_poses()`` gives
    ``(R_wc, p_wc)`` of every slot; it is called only when a track needs it."""
    cams = None
    for s in np.flatnonzero(lms.live & ~lms.active):
        frames = np.flatnonzero(lms.seen[s, :n])
        if frames.size < 2:
            continue
        rays = np.concatenate([lms.uv[s, frames], np.ones((frames.size, 1))], axis=1)
        if cams is None:
            cams = camera_poses()
        R_wc, p_wc = cams
        if _parallax(R_wc, rays, frames[0], frames[-1]) < cfg.min_parallax or frames.size < cfg.min_views:
            continue
        while True:
            X = triangulate(list(zip(R_wc[frames], p_wc[frames])), lms.uv[s, frames])
            Xcs = np.array([R_wc[j].T @ (X - p_wc[j]) for j in frames])  # each view's camera frame
            with np.errstate(all="ignore"):  # a point at depth 0 is rejected below
                err = np.linalg.norm(Xcs[:, :2] / Xcs[:, 2:3] - lms.uv[s, frames], axis=1)
            if (cfg.outlier_chi2 is None or frames.size <= cfg.min_views or not np.all(np.isfinite(err))
                    or err.max() <= cfg.max_reprojection):
                break
            worst = int(np.argmax(err))
            lms.seen[s, frames[worst]] = False
            frames = np.delete(frames, worst)
        if not (np.all(np.isfinite(Xcs)) and np.all(Xcs[:, 2] > cfg.min_depth) and Xcs[0, 2] < cfg.max_depth):
            continue
        if err.max() > cfg.max_reprojection:
            continue
        lms.host[s] = int(frames[0])
        lms.inv_depth[s] = 1.0 / Xcs[0, 2]
        lms.active[s] = True
