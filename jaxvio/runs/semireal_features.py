"""Synthetic landmarks and feature tracks for a semi-real run (:mod:`jaxvio.runs.semireal`,
step 3): what a tracker would observe from the camera poses ``T_wc`` of the ground truth.

Landmark model.  The points fill "the room": the bounding box of the camera
positions grown by ``margin`` on every side.  A fraction ``wall_fraction`` lies on the six faces of that box (walls, floor, ceiling; area
weighted), the rest inside it (clutter), none closer than ``clearance`` to any
camera position.  A point is *visible* in a frame when its depth is in
``(min_depth, max_depth)`` and its noise-free pixel ``(fu x/z + cu, fv y/z + cv)``
lies in the image (no occlusion).  The tracker works like VINS-Mono's front end: it
keeps at most ``max_features`` tracks; each frame, a track continues while its point
stays visible, but breaks with probability ``1 / mean_track_length`` (so track
lengths are geometric with that mean when visibility does not end them first); the
free places are filled with new tracks on visible, untracked points chosen at
random (a point whose track just broke is not picked again in the same frame).
Every track gets a fresh landmark id, as a re-detected corner would.  Pixel noise
``N(0, σ_px²)`` per pixel axis becomes ``σ_px / fu`` and ``σ_px / fv`` on the
normalized plane.  ``outlier_fraction`` replaces exactly
``round(outlier_fraction · N)`` of the N observations, chosen at random, by a
uniformly random pixel of the image (flagged in ``FeatureTracks.outlier``).

All randomness comes from ``numpy.random.SeedSequence(seed)``: one stream for the
points, one for the tracker, one for the noise and outliers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..lie import so3

__all__ = ["FEATURE_DEFAULTS", "FeatureTracks", "synthesize_features"]

#: Default landmark and tracker settings (see :func:`synthesize_features`).
FEATURE_DEFAULTS = dict(n_landmarks=3000, margin=3.0, wall_fraction=0.5, clearance=0.5, min_depth=0.3,
                        max_depth=10.0, max_features=150, mean_track_length=20.0, pixel_noise_px=1.0,
                        outlier_fraction=0.0)


@dataclass(frozen=True)
class FeatureTracks:
    """Synthetic observations, sorted by frame then track.

    ``frame`` (N,) frame index; ``track`` (N,) landmark id given to the estimator
    (one per track); ``point`` (N,) index into ``points`` (P, 3) world points;
    ``uv`` (N, 2) noisy observations (outliers included), ``uv_true`` (N, 2)
    noise-free projections, both on the normalized plane; ``outlier`` (N,) bool;
    ``n_frames``; ``n_visible`` (F,) visible points per frame; ``settings``.
    """

    frame: np.ndarray
    track: np.ndarray
    point: np.ndarray
    uv: np.ndarray
    uv_true: np.ndarray
    outlier: np.ndarray
    points: np.ndarray
    n_frames: int
    n_visible: np.ndarray
    settings: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def frame_observations(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.searchsorted(self.frame, [j, j + 1])
        return self.track[lo:hi], self.uv[lo:hi]

    def track_lengths(self) -> np.ndarray:
        """Observations per track (frames a track lasted), indexed by track id."""
        return np.bincount(self.track)

    def summary(self) -> dict:
        lengths = self.track_lengths()
        lengths = lengths[lengths > 0]
        per_frame = np.bincount(self.frame, minlength=self.n_frames)
        return dict(observations=len(self), tracks=int(lengths.size), points=int(self.points.shape[0]),
                    mean_track_length=float(lengths.mean()) if lengths.size else 0.0,
                    median_track_length=float(np.median(lengths)) if lengths.size else 0.0,
                    features_per_frame_median=float(np.median(per_frame)),
                    features_per_frame_min=int(per_frame.min()),
                    visible_per_frame_median=float(np.median(self.n_visible)),
                    outliers=int(self.outlier.sum()))


def _room_points(rng, centres, n, margin, wall_fraction, clearance):
    """``n`` points: ``wall_fraction`` on the faces of the grown bounding box, the rest inside."""
    lo, hi = centres.min(axis=0) - margin, centres.max(axis=0) + margin
    size = hi - lo
    n_wall = int(round(wall_fraction * n))
    areas = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]])  # faces normal to x, y, z
    axis = rng.choice(3, size=n_wall, p=areas / areas.sum())
    side = rng.integers(0, 2, size=n_wall)
    wall = lo + rng.uniform(size=(n_wall, 3)) * size
    wall[np.arange(n_wall), axis] = np.where(side == 0, lo[axis], hi[axis])
    inner = []
    need = n - n_wall
    while need > 0:  # rejection of points within `clearance` of a camera position
        cand = lo + rng.uniform(size=(2 * need + 16, 3)) * size
        d2 = np.concatenate([((c[:, None, :] - centres[None]) ** 2).sum(-1).min(1)
                             for c in np.array_split(cand, max(1, cand.shape[0] // 256))])
        cand = cand[d2 >= clearance**2][:need]
        inner.append(cand)
        need -= cand.shape[0]
    return np.concatenate([wall] + inner, axis=0)


def _project(T_wc, points, intr, size, min_depth, max_depth):
    """Normalized ``uv`` (P, 2) of ``points`` in camera ``T_wc`` and their visibility (P,)."""
    pc = so3.rotate(np.broadcast_to(so3.conj(T_wc[3:]), (points.shape[0], 4)), points - T_wc[:3])
    z = pc[:, 2]
    front = (z > min_depth) & (z < max_depth)
    zs = np.where(front, z, 1.0)
    uv = pc[:, :2] / zs[:, None]
    px, py = intr[0] * uv[:, 0] + intr[2], intr[1] * uv[:, 1] + intr[3]
    vis = front & (px >= 0) & (px < size[0]) & (py >= 0) & (py < size[1])
    return uv, vis


def synthesize_features(cam_poses, intrinsics, resolution, *, seed=0, points=None, **options) -> FeatureTracks:
    """Synthetic landmarks and feature tracks seen from the camera poses ``T_wc`` (F, 7).

    ``intrinsics`` ``(fu, fv, cu, cv)`` [px], ``resolution`` ``(width, height)``.
    ``options`` override :data:`FEATURE_DEFAULTS` (the model is in the module
    docstring): ``n_landmarks``, ``margin`` [m], ``wall_fraction``, ``clearance``
    [m], ``min_depth``, ``max_depth`` [m], ``max_features``, ``mean_track_length``
    [frames], ``pixel_noise_px``, ``outlier_fraction``.  ``points`` (P, 3) replaces
    the generated landmarks.
    """
    unknown = set(options) - set(FEATURE_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown feature option(s) {sorted(unknown)}; choose from {sorted(FEATURE_DEFAULTS)}")
    o = {**FEATURE_DEFAULTS, **options}
    for key in ("margin", "clearance", "min_depth", "max_depth", "mean_track_length", "pixel_noise_px"):
        v = o[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{key} must be a finite non-negative number, got {v!r}")
    if not o["max_depth"] > o["min_depth"]:
        raise ValueError(f"max_depth ({o['max_depth']}) must exceed min_depth ({o['min_depth']})")
    if o["mean_track_length"] < 1:
        raise ValueError(f"mean_track_length must be >= 1 frame, got {o['mean_track_length']!r}")
    if not 0.0 <= o["outlier_fraction"] <= 1.0 or not 0.0 <= o["wall_fraction"] <= 1.0:
        raise ValueError("outlier_fraction and wall_fraction must lie in [0, 1], got "
                         f"{o['outlier_fraction']!r}, {o['wall_fraction']!r}")
    for key in ("n_landmarks", "max_features"):
        if isinstance(o[key], bool) or int(o[key]) != o[key] or o[key] < 1:
            raise ValueError(f"{key} must be a positive integer, got {o[key]!r}")
    C = np.asarray(cam_poses, dtype=np.float64)
    if C.ndim != 2 or C.shape[1] != 7 or not np.all(np.isfinite(C)):
        raise ValueError(f"cam_poses must be finite (F, 7) poses T_wc, got shape {C.shape}")
    intr = np.asarray(intrinsics, dtype=np.float64).reshape(4)
    size = tuple(int(v) for v in resolution)
    rng_pts, rng_trk, rng_obs = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    if points is None:
        points = _room_points(rng_pts, C[:, :3], int(o["n_landmarks"]), o["margin"], o["wall_fraction"],
                              o["clearance"])
    points = np.asarray(points, dtype=np.float64)
    P, F = points.shape[0], C.shape[0]
    p_break = 1.0 / o["mean_track_length"]
    track_of = np.full(P, -1, dtype=np.int64)
    next_id = 0
    frames, tracks, pts, uvs, n_visible = [], [], [], [], np.zeros(F, np.int64)
    for j in range(F):
        uv, vis = _project(C[j], points, intr, size, o["min_depth"], o["max_depth"])
        n_visible[j] = vis.sum()
        alive = (track_of >= 0) & vis
        broke = alive & (rng_trk.uniform(size=P) < p_break)
        cont = alive & ~broke
        track_of[~cont] = -1
        free = int(o["max_features"]) - int(cont.sum())
        cand = np.flatnonzero(vis & ~cont & ~broke)
        if free > 0 and cand.size:
            new = rng_trk.choice(cand, size=min(free, cand.size), replace=False)
            track_of[new] = next_id + np.arange(new.size)
            next_id += new.size
        seen = np.flatnonzero(track_of >= 0)
        seen = seen[np.argsort(track_of[seen])]
        frames.append(np.full(seen.size, j, np.int64))
        tracks.append(track_of[seen])
        pts.append(seen)
        uvs.append(uv[seen])
    frame, track, point = (np.concatenate(a) for a in (frames, tracks, pts))
    uv_true = np.concatenate(uvs).reshape(-1, 2)
    sigma = o["pixel_noise_px"] / intr[:2]
    uv = uv_true + rng_obs.standard_normal(uv_true.shape) * sigma
    n_out = int(round(o["outlier_fraction"] * frame.size))
    outlier = np.zeros(frame.size, bool)
    if n_out:
        idx = rng_obs.choice(frame.size, size=n_out, replace=False)
        px = rng_obs.uniform(size=(n_out, 2)) * np.array(size, dtype=np.float64)
        uv[idx] = (px - intr[2:]) / intr[:2]
        outlier[idx] = True
    settings = {**o, "seed": seed, "intrinsics": intr.tolist(), "resolution": list(size)}
    return FeatureTracks(frame, track, point, uv, uv_true, outlier, points, F, n_visible, settings)

