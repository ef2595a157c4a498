"""Validation of a sliding window at the Python boundary (:func:`check_window`).

Everything a compiled window solve cannot check for itself: shapes against the
capacity, dtypes, finiteness, unit quaternions, slot indices, live frames and
positive inverse depths.  The solve (:func:`jaxvio.vio.estimator.solve_window`,
:func:`jaxvio.vio.batch.solve_windows`) calls it first; ``docs/validation.md`` lists the
checks and their messages.
"""

from __future__ import annotations

import jax
import numpy as np

from .. import validate as _validate
from .problem import WindowData, WindowState
from ..solver.factor_group import FactorGroup
from ..factors.state_layout import FRAME_DIM, IMU_RESIDUAL_DIM, POSE_Q, POSE_SIZE, SPEED_BIAS_DIM


def check_window(x: WindowState, data: WindowData) -> None:
    """Validate a window at the Python boundary; raises ``ValueError`` saying what to fix.

    Checks the shapes against the capacity ``F, M, K``; finiteness of the state, of the
    observations that are used and of the IMU whitening; unit quaternions; host slots
    in ``[0, F)`` and on live frames; observation entries with landmark slots in
    ``[0, M)`` and frame slots in ``[0, F)`` (every entry, used or not: they are gathered),
    and used ones only of live frames (an observation in an empty slot has no pose to be
    compared with); positive inverse depths for the active landmarks (a point at or
    behind its host camera cannot be parametrized).  A window without visual factors is
    valid (IMU and prior only).

    Also: JAX's 64-bit mode must be on, every floating array float64 (the solve runs
    in the dtype it is given, so float32 is refused rather than silently used), the
    masks boolean and the indices integer; ``T_bc`` a pose with a unit quaternion,
    ``gravity`` finite, ``vis_sqrt_info`` a finite positive scalar, the prior's
    linearization point finite with unit quaternions on live frames.
    """
    _validate.require_x64("solve_window")
    p = data.prior
    floats = {"poses": x.poses, "speed_bias": x.speed_bias, "inv_depth": x.inv_depth, "obs_uv": data.obs_uv,
              "uv_host": data.uv_host, "imu_sqrt_info": data.imu_sqrt_info, "T_bc": data.T_bc,
              "gravity": data.gravity, "vis_sqrt_info": data.vis_sqrt_info, "prior.J": p.J, "prior.r": p.r,
              "prior.poses_lin": p.poses_lin, "prior.speed_bias_lin": p.speed_bias_lin}
    floats.update({f"imu_pre leaf {i}": a for i, a in enumerate(jax.tree_util.tree_leaves(data.imu_pre))
                   if np.asarray(a).dtype.kind in "fc"})
    for name, a in floats.items():
        dt = np.asarray(a).dtype
        if dt != np.float64:
            raise ValueError(f"window: {name} has dtype {dt}; the window solve runs in float64, so build the window "
                             "from float64 arrays (np.asarray(a, np.float64))")
    for name, a in (("frame_mask", data.frame_mask), ("lm_mask", data.lm_mask), ("obs_mask", data.obs_mask),
                    ("imu_mask", data.imu_mask), ("prior.in_prior", p.in_prior), ("host", data.host),
                    ("obs_landmark", data.obs_landmark),
                    ("obs_frame", data.obs_frame)):
        integer = name in ("host", "obs_landmark", "obs_frame")
        if np.asarray(a).dtype.kind not in ("iu" if integer else "b"):
            raise ValueError(f"window: {name} must be {'an integer' if integer else 'a boolean'} array, "
                             f"got dtype {np.asarray(a).dtype}")
    poses, sb, lam = (np.asarray(a) for a in (x.poses, x.speed_bias, x.inv_depth))
    F, M, K = poses.shape[0], lam.shape[0], np.shape(data.obs_mask)[0] if np.ndim(data.obs_mask) else -1
    fm, lm = np.asarray(data.frame_mask, bool), np.asarray(data.lm_mask, bool)
    obs, uv = np.asarray(data.obs_mask, bool), np.asarray(data.obs_uv)
    o_lm, o_fr = np.asarray(data.obs_landmark), np.asarray(data.obs_frame)
    host = np.asarray(data.host)
    want = {"poses": (poses.shape, (F, POSE_SIZE)), "speed_bias": (sb.shape, (F, SPEED_BIAS_DIM)),
            "frame_mask": (fm.shape, (F,)),
            "lm_mask": (lm.shape, (M,)), "host": (host.shape, (M,)), "obs_mask": (obs.shape, (K,)),
            "obs_landmark": (o_lm.shape, (K,)), "obs_frame": (o_fr.shape, (K,)),
            "obs_uv": (uv.shape, (K, 2)), "uv_host": (np.shape(data.uv_host), (M, 2)),
            "imu_mask": (np.shape(data.imu_mask), (F - 1,)),
            "imu_sqrt_info": (np.shape(data.imu_sqrt_info), (F - 1, IMU_RESIDUAL_DIM, IMU_RESIDUAL_DIM)),
            "prior.J": (np.shape(p.J), (FRAME_DIM * F, FRAME_DIM * F)),
            "prior.r": (np.shape(p.r), (FRAME_DIM * F,)), "prior.poses_lin": (np.shape(p.poses_lin), (F, POSE_SIZE)),
            "prior.speed_bias_lin": (np.shape(p.speed_bias_lin), (F, SPEED_BIAS_DIM)),
            "prior.in_prior": (np.shape(p.in_prior), (F,)),
            "T_bc": (np.shape(data.T_bc), (POSE_SIZE,)), "gravity": (np.shape(data.gravity), (3,)),
            "vis_sqrt_info": (np.shape(data.vis_sqrt_info), ())}
    for name, (got, exp) in want.items():
        if tuple(got) != exp:
            raise ValueError(f"window: {name} has shape {tuple(got)}, expected {exp} for {F} frame, {M} landmark "
                             f"and {K} observation slots")
    T_bc, vis = np.asarray(data.T_bc), float(data.vis_sqrt_info)
    if not (np.all(np.isfinite(T_bc)) and abs(np.linalg.norm(T_bc[POSE_Q]) - 1.0) <= 1e-6):
        raise ValueError(f"window: T_bc must be a finite pose [p, q] with a unit quaternion, got {T_bc}")
    if not np.all(np.isfinite(np.asarray(data.gravity))):
        raise ValueError(f"window: gravity must be finite, got {np.asarray(data.gravity)}")
    if not (np.isfinite(vis) and vis > 0):
        raise ValueError(f"window: vis_sqrt_info must be a finite number > 0, got {vis}")
    live = fm.copy()
    lin_p, lin_sb = np.asarray(p.poses_lin)[live], np.asarray(p.speed_bias_lin)[live]
    if not (np.all(np.isfinite(lin_p)) and np.all(np.isfinite(lin_sb))
            and np.all(np.abs(np.linalg.norm(lin_p[:, POSE_Q], axis=1) - 1.0) <= 1e-6)):
        raise ValueError("window: the prior's linearization point (prior.poses_lin, prior.speed_bias_lin) must be "
                         "finite with unit quaternions on live frames")
    if not np.all(np.isfinite(poses[live])) or not np.all(np.isfinite(sb[live])):
        raise ValueError("window: the state of a live frame is not finite")
    qn = np.linalg.norm(poses[live, POSE_Q], axis=1)
    if np.any(np.abs(qn - 1.0) > 1e-6):
        raise ValueError(f"window: pose quaternions must have unit norm (got norms {qn[np.abs(qn - 1) > 1e-6][:3]}); "
                         "normalize them")
    if np.any((host < 0) | (host >= F)):
        raise ValueError(f"window: host slots must lie in [0, {F}), got {host[(host < 0) | (host >= F)][:5]}")
    bad_host = lm & ~fm[np.clip(host, 0, F - 1)]
    if bad_host.any():
        raise ValueError(f"window: landmarks {np.flatnonzero(bad_host)[:5]} are hosted in empty frame slots")
    for name, idx, n, what in (("obs_landmark", o_lm, M, "landmark"), ("obs_frame", o_fr, F, "frame")):
        bad = np.flatnonzero((idx < 0) | (idx >= n))
        if bad.size:
            raise ValueError(f"window: {name}[{bad[0]}] = {idx[bad[0]]} is not a {what} slot in [0, {n}) "
                             f"({bad.size} such entries)")
    used = obs & lm[o_lm]
    unknown = used & ~fm[o_fr]
    if unknown.any():
        k = int(np.flatnonzero(unknown)[0])
        raise ValueError(f"window: observation {k} (landmark {o_lm[k]}) is in frame slot {o_fr[k]}, which holds no "
                         f"frame ({int(unknown.sum())} such observations); clear obs_mask there")
    if not np.all(np.isfinite(uv[used])) or not np.all(np.isfinite(np.asarray(data.uv_host)[lm])):
        raise ValueError("window: observations (obs_uv / uv_host) of active landmarks must be finite")
    bad_lam = lm & ~(np.isfinite(lam) & (lam > 0))
    if bad_lam.any():
        raise ValueError(f"window: active landmarks need a finite, positive inverse depth; slots "
                         f"{np.flatnonzero(bad_lam)[:5]} have {lam[bad_lam][:5]}")
    if not np.all(np.isfinite(np.asarray(data.imu_sqrt_info)[np.asarray(data.imu_mask, bool)])):
        raise ValueError("window: IMU square-root information is not finite (degenerate preintegration covariance?)")
    if not (np.all(np.isfinite(np.asarray(data.prior.J))) and np.all(np.isfinite(np.asarray(data.prior.r)))):
        raise ValueError("window: the prior (J0, r0) is not finite")
    for i, g in enumerate(data.factors):
        if not isinstance(g, FactorGroup):
            raise ValueError(f"window: factors[{i}] must be a jaxvio.solver.FactorGroup, got {type(g).__name__}")
        for v in g.factor.variables:
            if v.leaf not in ("poses", "speed_bias", "inv_depth"):
                raise ValueError(f"window: factors[{i}] ({g.factor.name}) reads {v.leaf!r}; a window has "
                                 "'poses', 'speed_bias' and 'inv_depth'")
        for a, idx in enumerate(g.index):
            side = g.factor.arguments()[a][0]
            n = F if side == "p" else M
            idx = np.asarray(idx)
            if idx.shape != np.shape(g.mask) or np.any((idx < 0) | (idx >= n)):
                raise ValueError(f"window: factors[{i}] ({g.factor.name}) index {a} must be ({g.size},) slots in "
                                 f"[0, {n})")
        leaves = jax.tree_util.tree_leaves((g.measurement, g.sqrt_info, g.constants))
        if not all(np.all(np.isfinite(np.asarray(a))) for a in leaves if np.asarray(a).dtype.kind == "f"):
            raise ValueError(f"window: factors[{i}] ({g.factor.name}) has non-finite measurements or sqrt_info")
