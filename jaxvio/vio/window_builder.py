"""A window from raw measurements: pose a sliding-window problem without running the estimator.

:func:`build_window` takes what a user or a benchmark has — initial states of the
frames, the IMU samples (or preintegrations) between consecutive frames, the feature
observations as flat arrays, and optionally the landmarks' world points — and returns
the ``(WindowState, WindowData)`` pair that :func:`jaxvio.vio.estimator.solve_window` and
:func:`jaxvio.vio.batch.solve_windows` take::

    x, data = build_window(poses, speed_biases, imu_segments, (landmark_id, frame_index, uv),
                           T_bc=T_bc, noise=noise)
    res = solve_window(WindowProblem(), x, data)

Each landmark is hosted in the first frame that sees it; its inverse depth comes from
``points`` (world coordinates, one row per distinct landmark id in increasing order)
or, by default, from a linear triangulation over the frames' initial poses (a landmark
seen only once, or that triangulates behind a camera, is left inactive and reported in
``WindowInfo``).  A first-frame prior fixes the gauge (position and yaw) and, as
:meth:`jaxvio.vio.estimator.SlidingWindowEstimator.initialize` does, holds tilt, velocity and
biases with the given sigmas.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import imu as _imu
from .. import validate as _validate
from ..factors import imu as _imu_factor
from .prior import Prior, empty_prior, first_frame_prior
from .problem import WindowData, WindowState
from ..factors.state_layout import POSE_P, POSE_Q, POSE_SIZE, SB_BA, SB_BG, SPEED_BIAS_DIM
from .triangulation import camera_from_body, triangulate

__all__ = ["build_window", "window_from_sequence", "WindowInfo", "DEFAULT_PRIOR_SIGMAS"]

#: Sigmas of the default first-frame prior (those of :class:`jaxvio.vio.estimator.WindowConfig`).
DEFAULT_PRIOR_SIGMAS = dict(position=1e-3, yaw=1e-3, tilt=1e-3, velocity=1e-2, acc_bias=0.1, gyro_bias=0.01)


@dataclasses.dataclass(frozen=True)
class WindowInfo:
    """What :func:`build_window` made of the input: ``landmark_ids`` (the id of each
    landmark slot, ``-1`` for empty capacity), ``active`` (slots with a depth and at least
    one observation besides the host's), ``observations_used`` (entries in the window),
    ``inactive_ids`` (landmarks left out: one view only, or no valid triangulation)."""

    landmark_ids: np.ndarray
    active: np.ndarray
    observations_used: int
    inactive_ids: np.ndarray


def _err(msg):
    raise ValueError(f"build_window: {msg}")


def build_window(poses, speed_biases, imu, observations, *, T_bc, noise=None, gravity=None, points=None,
                 point_ids=None, prior="gauge", prior_sigmas=None, vis_sqrt_info=460.0 / 1.5, capacity=None, min_depth=0.1,
                 return_info=False):
    """``(WindowState, WindowData)`` of a window posed from raw measurements (validated).

    Args:
      poses: ``(n, 7)`` initial ``T_wb = [p, q_wxyz]`` of the ``n ≥ 2`` frames.
      speed_biases: ``(n, 9)`` initial ``[v, b_a, b_g]``.
      imu: ``n − 1`` items, item ``k`` between frames ``k`` and ``k+1``: either a
        :class:`jaxvio.imu.Preintegrated` or raw samples ``(t, acc, gyr)``, then
        preintegrated at frame ``k``'s biases with ``noise`` (a :class:`jaxvio.imu.ImuNoise`).
      observations: ``(landmark_id (N,), frame_index (N,), uv (N, 2))``: integer landmark
        ids, frame indices in ``[0, n)``, normalized image coordinates; one observation
        per landmark and frame.
      T_bc: ``(7,)`` camera-in-body pose.
      gravity: ``(3,)`` world gravity (default :data:`jaxvio.imu.G_W`).
      points: ``(L, 3)`` world points, one per distinct landmark id (``np.unique`` order),
        or one per entry of ``point_ids``; default: triangulate from the initial poses.
      point_ids: ``(P,)`` the landmark id of each row of ``points`` (every observed id
        must be among them).
      prior: ``"gauge"`` (first-frame prior with ``prior_sigmas``, default
        :data:`DEFAULT_PRIOR_SIGMAS`; ``tilt`` / ``velocity`` may be ``None``), ``None``
        (no prior: the gauge is then free) or a :class:`jaxvio.vio.prior.Prior`.
      vis_sqrt_info: whitening of the reprojection error (focal / pixel sigma).
      capacity: ``(F, M, K)`` frame, landmark and observation slots (≥ the sizes used;
        larger values pad with masked slots, so windows of different sizes share one
        compilation); default exactly the sizes of this window.
      min_depth: triangulated points closer than this to a camera [m] are left inactive.
      return_info: also return a :class:`WindowInfo`.

    Raises ``ValueError`` naming the argument: wrong shapes, non-finite values, non-unit
    quaternions, frame indices outside ``[0, n)``, landmark ids without a point, a
    landmark observed twice in one frame, more observations than the capacity ``K``.
    """
    _validate.require_x64("build_window")
    poses = _validate.as_float64_array(poses, "build_window: poses")
    if poses.ndim != 2 or poses.shape[1] != POSE_SIZE or poses.shape[0] < 2:
        _err(f"poses must have shape (n, 7) with n >= 2, got {poses.shape}")
    n = poses.shape[0]
    poses[:, POSE_Q] = _validate.unit_quaternions(poses[:, POSE_Q], "build_window: poses quaternions")
    sbs = _validate.as_float64_array(speed_biases, "build_window: speed_biases", (n, SPEED_BIAS_DIM))
    T_bc = _validate.as_float64_array(T_bc, "build_window: T_bc", (POSE_SIZE,))
    T_bc[POSE_Q] = _validate.unit_quaternions(T_bc[POSE_Q], "build_window: T_bc quaternion")
    gravity = _validate.as_float64_array(_imu.G_W if gravity is None else gravity, "build_window: gravity", (3,))
    vis = float(vis_sqrt_info)
    if not (np.isfinite(vis) and vis > 0):
        _err(f"vis_sqrt_info must be a finite number > 0, got {vis_sqrt_info!r}")

    # ---- IMU
    if len(imu) != n - 1:
        _err(f"imu needs n - 1 = {n - 1} items (one per pair of consecutive frames), got {len(imu)}")
    pres = []
    for k, item in enumerate(imu):
        if isinstance(item, _imu.Preintegrated):
            pres.append(dataclasses.replace(item, samples=None))
            continue
        if not (isinstance(item, (tuple, list)) and len(item) == 3):
            _err(f"imu[{k}] must be a jaxvio.imu.Preintegrated or raw samples (t, acc, gyr)")
        if not isinstance(noise, _imu.ImuNoise):
            _err(f"imu[{k}] is raw samples: pass noise=jaxvio.imu.ImuNoise(...) to preintegrate them")
        try:
            pre = _imu.preintegrate(*item, sbs[k, SB_BA], sbs[k, SB_BG], noise, keep_samples=False)
        except ValueError as e:
            _err(f"imu[{k}]: {e}")
        pres.append(dataclasses.replace(pre, samples=None))

    # ---- observations
    if not (isinstance(observations, (tuple, list)) and len(observations) == 3):
        _err("observations must be a tuple (landmark_id, frame_index, uv)")
    lid, fidx = np.asarray(observations[0]), np.asarray(observations[1])
    uv = _validate.as_float64_array(observations[2], "build_window: observations uv", finite=False)
    N = lid.shape[0] if lid.ndim == 1 else -1
    for name, a in (("landmark_id", lid), ("frame_index", fidx)):
        if a.shape != (N,) or (a.size and not np.issubdtype(a.dtype, np.integer)):
            _err(f"observations {name} must be a 1-D integer array of one entry per observation, got "
                 f"dtype {a.dtype}, shape {a.shape}")
    if uv.shape != (N, 2):
        _err(f"observations uv must have shape ({N}, 2), got {uv.shape}")
    if not np.all(np.isfinite(uv)):
        _err(f"observations uv: {int(np.sum(~np.isfinite(uv).all(axis=1)))} entries are not finite")
    bad = np.flatnonzero((fidx < 0) | (fidx >= n))
    if bad.size:
        _err(f"observations frame_index[{bad[0]}] = {fidx[bad[0]]} is not a frame in [0, {n}) ({bad.size} such)")
    ids = np.unique(lid)
    slot = np.searchsorted(ids, lid)
    pair = slot.astype(np.int64) * n + fidx
    if np.unique(pair).size != pair.size:
        _err("observations: a landmark is observed twice in the same frame; pass one observation per "
             "landmark and frame")

    # ---- landmarks: host = first frame that sees it, depth from points or triangulation
    L = ids.size
    order = np.lexsort((fidx, slot))  # by landmark, then frame
    first = np.ones(N, bool)
    first[1:] = slot[order][1:] != slot[order][:-1]
    host_obs = order[first]  # the host observation of each landmark (landmark order)
    host = fidx[host_obs]
    uv_host = uv[host_obs]
    cams = [camera_from_body(p, T_bc) for p in poses]
    if points is not None:
        pts = _validate.as_float64_array(points, "build_window: points")
        if point_ids is not None:
            pid = np.asarray(point_ids)
            if pid.ndim != 1 or pts.shape != (pid.size, 3) or not np.issubdtype(pid.dtype, np.integer):
                _err(f"points must be (P, 3) for P integer point_ids, got points {pts.shape}, point_ids {pid.shape}")
            if np.unique(pid).size != pid.size:
                _err("point_ids must be distinct")
            missing = ids[~np.isin(ids, pid)]
            if missing.size:
                _err(f"observations landmark_id {missing[0]} has no row in points/point_ids "
                     f"({missing.size} unknown landmark ids)")
            by_id = np.argsort(pid)
            pts = pts[by_id[np.searchsorted(pid, ids, sorter=by_id)]]  # the rows of the observed ids, in id order
        if pts.shape != (L, 3):
            _err(f"points must have one row per distinct landmark id: shape ({L}, 3) for ids {ids[:5]}..., got "
                 f"{pts.shape}")
    views = np.bincount(slot, minlength=L)
    inv_depth = np.ones(L)
    active = views >= 2
    for m in np.flatnonzero(active):
        if points is not None:
            X = pts[m]
        else:
            obs_m = order[slot[order] == m]
            X = triangulate([cams[j] for j in fidx[obs_m]], uv[obs_m])
        R, p = cams[host[m]]
        z = (R.T @ (X - p))[2]
        if not (np.isfinite(z) and z > min_depth):
            active[m] = False
            continue
        inv_depth[m] = 1.0 / z

    # ---- capacity
    use = active[slot] & (fidx != host[slot])
    n_used = int(use.sum())
    F, M, K = (n, L, max(n_used, 1)) if capacity is None else capacity
    if capacity is not None:
        for name, v, need in (("frames F", F, n), ("landmarks M", M, L), ("observations K", K, n_used)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < max(need, 1):
                _err(f"capacity {name} = {v!r} is below the {need} this window needs"
                     + (f"; {n_used} observations besides the hosts' exceed the capacity K" if name.endswith("K") else ""))
    if n_used > K:
        _err(f"observations: {n_used} entries exceed the capacity K = {K}")

    ent = np.flatnonzero(use)
    o_lm, o_fr, o_uv, o_mask = np.zeros(K, np.int32), np.zeros(K, np.int32), np.zeros((K, 2)), np.zeros(K, bool)
    o_lm[:n_used], o_fr[:n_used], o_uv[:n_used], o_mask[:n_used] = slot[ent], fidx[ent], uv[ent], True
    pose_cap = np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (F, 1))
    pose_cap[:n] = poses
    sb_cap = np.zeros((F, SPEED_BIAS_DIM))
    sb_cap[:n] = sbs
    lam_cap = np.ones(M)
    lam_cap[:L] = inv_depth
    host_cap, uvh_cap, lm_mask = np.zeros(M, np.int32), np.zeros((M, 2)), np.zeros(M, bool)
    host_cap[:L], uvh_cap[:L], lm_mask[:L] = host, uv_host, active

    # ---- IMU factors of the capacity (empty slots: a copy of the first, masked)
    pres = pres + [pres[0]] * (F - 1 - len(pres))
    stacked = jax.tree_util.tree_map(lambda *a: np.stack([np.asarray(v) for v in a]), *pres)
    L_imu = np.stack([np.asarray(_imu_factor.sqrt_information(p.covariance)) for p in pres])
    if not np.all(np.isfinite(L_imu[: n - 1])):
        _err("imu: a preintegrated covariance gives a non-finite square-root information")

    # ---- prior
    if isinstance(prior, Prior):
        pr = prior
    elif prior is None:
        pr = empty_prior(pose_cap, sb_cap)
    elif prior == "gauge":
        sig = dict(DEFAULT_PRIOR_SIGMAS)
        unknown = set(prior_sigmas or {}) - set(sig)
        if unknown:
            _err(f"prior_sigmas: unknown keys {sorted(unknown)}; use {sorted(sig)}")
        sig.update(prior_sigmas or {})
        for k_, v in sig.items():
            if v is not None and not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v > 0):
                _err(f"prior_sigmas[{k_!r}] must be a finite number > 0{' or None' if k_ in ('tilt', 'velocity') else ''}, "
                     f"got {v!r}")
            if v is None and k_ not in ("tilt", "velocity"):
                _err(f"prior_sigmas[{k_!r}] must be a finite number > 0, got None")
        pr = first_frame_prior(F, pose_cap, sb_cap, **sig)
    else:
        _err(f"prior must be 'gauge', None or a jaxvio.vio.prior.Prior, got {prior!r}")

    x = WindowState(jnp.asarray(pose_cap), jnp.asarray(sb_cap), jnp.asarray(lam_cap))
    data = WindowData(
        frame_mask=jnp.asarray(np.arange(F) < n), imu_pre=stacked, imu_sqrt_info=L_imu,
        imu_mask=jnp.asarray(np.arange(F - 1) < n - 1), host=jnp.asarray(host_cap), uv_host=jnp.asarray(uvh_cap),
        lm_mask=jnp.asarray(lm_mask), obs_landmark=jnp.asarray(o_lm), obs_frame=jnp.asarray(o_fr),
        obs_uv=jnp.asarray(o_uv), obs_mask=jnp.asarray(o_mask), T_bc=jnp.asarray(T_bc),
        gravity=jnp.asarray(gravity), vis_sqrt_info=jnp.asarray(vis),
        prior=jax.tree_util.tree_map(jnp.asarray, pr))
    if not return_info:
        return x, data
    lm_ids = np.full(M, -1, np.int64)
    lm_ids[:L] = ids
    return x, data, WindowInfo(lm_ids, lm_mask.copy(), n_used, ids[~active])


def window_from_sequence(seq, frames, *, position_sigma: float = 0.0, seed: int = 0, **build_kw):
    """:func:`build_window` over camera frames ``frames`` (indices, increasing) of a sequence
    with ground truth (:func:`jaxvio.sim.simulate`, a semi-real EuRoC sequence): its IMU
    segments between those frames, its feature observations, its ``T_bc``, noise model and
    gravity.  The initial state is the ground truth, with the positions of every frame but
    the first perturbed by ``position_sigma`` [m] (seeded); ``build_kw`` go to
    :func:`build_window` (``capacity``, ``points``, ``prior``, ``return_info`` …)."""
    frames = np.asarray(frames)
    if frames.ndim != 1 or frames.size < 2 or np.any(np.diff(frames) <= 0):
        _err(f"frames must be at least two increasing frame indices, got {frames}")
    gt = np.asarray(seq.body_poses)[frames]
    poses = gt.copy()
    poses[1:, POSE_P] += np.random.default_rng(seed).normal(scale=position_sigma, size=(frames.size - 1, 3))
    sbs = np.array([seq.speed_bias(int(j)) for j in frames])
    t = np.asarray(seq.t_cam)
    imu = [seq.imu_segment(t[a], t[b]) for a, b in zip(frames[:-1], frames[1:])]
    ids, idx, uvs = [], [], []
    for i, j in enumerate(frames):
        lid, uv = seq.frame(int(j))
        ids.append(np.asarray(lid))
        idx.append(np.full(len(lid), i))
        uvs.append(np.asarray(uv))
    obs = (np.concatenate(ids), np.concatenate(idx), np.concatenate(uvs))
    kw = dict(T_bc=seq.T_bc, noise=seq.imu_noise_model(), gravity=seq.gravity)
    kw.update(build_kw)
    return build_window(poses, sbs, imu, obs, **kw)
