"""The Python estimator as it was before the class was rebuilt on the compiled step: a
numpy slot table and IMU intervals, driven frame by frame, with one compiled solve per
frame.  Kept here as the oracle of tests/test_step.py: an independent implementation of
the step's bookkeeping (slot allocation, triangulation, gates, re-hosting, the keyframe
test, the IMU intervals' joins and slides) that must make the same decisions.  It shares
the window solve, the marginalization and the health checks with the library, which
have their own oracles (tests/test_window_oracles.py, tests/test_health.py)."""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxvio import imu as _imu
from jaxvio import validate as _validate
from jaxvio.factors.state_layout import FRAME_DIM, SB_BA, SB_BG, SPEED_BIAS_DIM
from jaxvio.lie import pose as _pose
from jaxvio.vio import marginalization as _marginalization
from jaxvio.vio.covariance import covariance_from_system_jit
from jaxvio.vio.estimator import diagnostics as _diag
from jaxvio.vio.estimator import health as _health
from jaxvio.vio.estimator import inputs as _inputs
from jaxvio.vio.estimator.config import WindowConfig, check_config, gauge_prior
from jaxvio.vio.estimator.estimator import FrameEstimate
from jaxvio.vio.estimator.slots import MIN_COMMON
from jaxvio.vio.estimator.solve import solve_failed, solve_window, sqrt_information, visual_errors, window_tolerances
from jaxvio.vio.prior import empty_prior
from jaxvio.vio.problem import WindowData, WindowState
from jaxvio.vio.triangulation import camera_from_body, triangulate

# ---- formerly jaxvio/vio/estimator/landmarks.py ----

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


# ---- formerly jaxvio/vio/estimator/gates.py ----

def apply_gates(lms: Landmarks, errors, active, entries, cfg: WindowConfig) -> tuple[int, int]:
    """Remove what the solved window shows to be wrong; returns ``(landmarks freed,
    observations rejected)``.

    ``errors, active (K,)``: the unwhitened reprojection error norms of the solve's
    observation entries and their active flags (:func:`jaxvio.vio.estimator.solve.visual_errors`),
    ``entries = (slot, frame)`` of those entries.  A landmark is freed when its depth left
    ``[min_depth, max_depth]``, or when its mean error is above ``max_reprojection``.  With
    ``outlier_chi2`` set the test is on the *median* error instead (a wrong depth or host
    observation), and in the landmarks kept each observation whose whitened error
    ``s = (|r| · vis_sqrt_info)²`` exceeds ``outlier_chi2`` leaves its track.
    """
    lam, M, F = lms.inv_depth, lms.track.size, lms.seen.shape[1]
    bad = lms.active & ((lam < 1.0 / cfg.max_depth) | (lam > 1.0 / cfg.min_depth))
    m, f = entries
    r, act = np.zeros((M, F)), np.zeros((M, F), bool)
    r[m, f], act[m, f] = errors[: m.size], active[: m.size]
    n_obs = act.sum(axis=1)
    rejected = 0
    if cfg.outlier_chi2 is None:
        mean_err = np.where(n_obs > 0, (r * act).sum(axis=1) / np.maximum(n_obs, 1), 0.0)
        bad |= lms.active & (mean_err > cfg.max_reprojection)
    else:
        srt = np.sort(np.where(act, r, np.inf), axis=1)
        med = srt[np.arange(M), np.maximum(n_obs - 1, 0) // 2]  # lower median of the active ones
        bad |= lms.active & (n_obs > 0) & (med > cfg.max_reprojection)
        out = act & ~bad[:, None] & ((r * cfg.vis_sqrt_info) ** 2 > cfg.outlier_chi2)
        lms.seen[out] = False
        rejected = int(out.sum())
    for s in np.flatnonzero(bad):
        lms.free(s)
    return int(bad.sum()), rejected


# ---- formerly jaxvio/vio/estimator/keyframes.py ----



def is_keyframe(lms: Landmarks, a: int, b: int, parallax: float | None) -> bool:
    """Whether frame slot ``b`` is a keyframe after slot ``a``: the landmarks seen in both
    moved on average by at least ``parallax`` on the normalized plane,

        mean_l |uv_l,a − uv_l,b| ≥ parallax,

    or fewer than ``MIN_COMMON`` landmarks are seen in both.  ``parallax=None``: every
    frame is a keyframe.  A full window marginalizes its oldest frame when the
    second-newest is a keyframe, and drops the second-newest otherwise."""
    if parallax is None:
        return True
    both = lms.seen[:, a] & lms.seen[:, b] & lms.live
    if both.sum() < MIN_COMMON:
        return True
    return bool(np.linalg.norm(lms.uv[both, a] - lms.uv[both, b], axis=1).mean() >= parallax)


# ---- formerly jaxvio/vio/estimator/imu_intervals.py ----

def _as_numpy(pre):
    # kept as numpy, so that stacking the window's factors needs no device transfer per leaf
    return jax.tree_util.tree_map(np.asarray, dataclasses.replace(pre, samples=None))


@dataclasses.dataclass
class ImuIntervals:
    """``segments[k]`` the samples ``(t, acc, gyr)`` of interval ``k``, ``pres[k]`` their
    :class:`jaxvio.imu.Preintegrated`; ``L_rows[k]`` the 15×15 whitening of its covariance
    (computed once per preintegration).  The preintegrations are also kept stacked, one
    row per interval, for :meth:`stacked`."""

    noise: _imu.ImuNoise
    segments: list
    pres: list
    placeholder: _imu.Preintegrated  # stands in for a missing factor (masked out)
    rows: _imu.Preintegrated  # pres stacked (placeholder rows where None)
    L_rows: np.ndarray  # (F − 1, 15, 15) whitening of each interval (identity where it has no factor)

    @property
    def sqrt_infos(self) -> list:
        """``[L_rows[k]]``, ``None`` where interval ``k`` has no IMU factor."""
        return [None if p is None else L for p, L in zip(self.pres, self.L_rows)]

    @classmethod
    def empty(cls, frames: int, noise: _imu.ImuNoise) -> "ImuIntervals":
        placeholder = _as_numpy(_imu.preintegrate(
            np.array([0.0, 0.005]), np.tile([0.0, 0.0, 9.81], (2, 1)), np.zeros((2, 3)), np.zeros(3), np.zeros(3),
            noise, keep_samples=False))
        n = frames - 1
        rows = jax.tree_util.tree_map(lambda a: np.stack([a] * n), placeholder)
        return cls(noise, [None] * n, [None] * n, placeholder, rows, np.tile(np.eye(FRAME_DIM), (n, 1, 1)))

    def _set_row(self, k: int, pre, L) -> None:
        jax.tree_util.tree_map(lambda rows, v: rows.__setitem__(k, v), self.rows, pre)
        self.L_rows[k] = L

    def integrate(self, k: int, segment, speed_bias) -> _imu.Preintegrated:
        """Preintegrate ``segment`` at the biases of ``speed_bias = [v, b_a, b_g]``
        (midpoint steps, seed eq. 34) as interval ``k``; returns the preintegration."""
        t, acc, gyr = segment
        pre = _imu.preintegrate(t, acc, gyr, speed_bias[SB_BA], speed_bias[SB_BG], self.noise)
        self.segments[k] = segment
        self.pres[k] = _as_numpy(pre)
        self._set_row(k, self.pres[k], np.asarray(sqrt_information(pre.covariance)))
        return pre

    def clear(self, k: int) -> None:
        self.segments[k], self.pres[k] = None, None
        self._set_row(k, self.placeholder, np.eye(FRAME_DIM))

    def repropagate(self, speed_biases, n: int, cfg: WindowConfig) -> None:
        """Integrate again each of the ``n − 1`` live intervals whose start frame's bias
        estimate moved from its linearization point by more than
        ``bias_repropagate_acc`` / ``bias_repropagate_gyro`` (the first-order bias correction,
        seed eq. 77, is trusted below that)."""
        for k in range(n - 1):
            pre = self.pres[k]
            if pre is None:
                continue
            dba = np.max(np.abs(speed_biases[k, SB_BA] - pre.b_a))
            dbg = np.max(np.abs(speed_biases[k, SB_BG] - pre.b_g))
            if dba > cfg.bias_repropagate_acc or dbg > cfg.bias_repropagate_gyro:
                self.integrate(k, self.segments[k], speed_biases[k])

    def join(self, c: int, speed_bias, keep: bool) -> None:
        """Frame slot ``c`` leaves: intervals ``c − 1`` and ``c`` become one (their shared
        sample once), integrated again at ``speed_bias`` of slot ``c − 1``.  With ``keep``
        false, or no factor on ``c − 1`` already, the joined interval has no IMU factor."""
        if self.segments[c - 1] is None or not keep:
            self.clear(c - 1)
        else:
            (t1, a1, g1), (t2, a2, g2) = self.segments[c - 1], self.segments[c]
            seg = (np.concatenate([t1, t2[1:]]), np.concatenate([a1, a2[1:]]), np.concatenate([g1, g2[1:]]))
            self.integrate(c - 1, seg, speed_bias)
        self.clear(c)

    def slide(self) -> None:
        """Interval 0 leaves with frame slot 0; the others shift down by one."""
        for buf in (self.segments, self.pres):
            buf.append(None)
            del buf[0]
        jax.tree_util.tree_map(lambda rows: rows.__setitem__(slice(0, -1), rows[1:].copy()), self.rows)
        self.L_rows[:-1] = self.L_rows[1:].copy()
        self._set_row(len(self.pres) - 1, self.placeholder, np.eye(FRAME_DIM))

    def stacked(self, n: int):
        """``(pre, sqrt_info, mask)`` of every interval for the window's arrays: the
        preintegrations stacked leaf by leaf, ``(F − 1, 15, 15)`` whitening, and which
        intervals of the ``n`` live frames carry an IMU factor."""
        mask = (np.arange(len(self.pres)) < n - 1) & np.array([p is not None for p in self.pres])
        return jax.tree_util.tree_map(np.copy, self.rows), self.L_rows.copy(), mask


# ---- formerly jaxvio/vio/estimator/estimator.py ----

class _Diagnostics(_diag.Diagnostics):
    """The library's records, filled per solve and per frame as this estimator runs."""

    def record_solve(self, res, seconds: float) -> None:
        self.status.append(int(res.status))
        self.iterations.append(int(res.iterations))
        self.costs.append((float(res.initial_cost), float(res.cost)))
        self.solve_times.append(seconds)

    def record_health(self, report: dict, t: float) -> None:
        values = {k: v.item() for k, v in report.items()}
        self.health.append(int(values.pop("flags")))
        self.health_t.append(float(t))
        self.health_values.append(values)


_IDENTITY_POSE = np.asarray(_pose.identity())  # [p, q] of an empty slot (numpy: copied on assignment)




def _numpy(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


class NumpyEstimator:
    """The estimator frame by frame in numpy, with the library's API (``initialize``,
    ``add_frame``, ``online``, ``final``, ``diagnostics``, ``solve_summary``): the window in
    ``poses``, ``sbs``, ``times`` (the first ``n`` filled), ``landmarks``, ``imu``, ``prior``;
    ``last_solve_input`` / ``last_slide_input`` the ``(state, window data)`` of the latest
    solve and slide."""

    def __init__(self, noise, T_bc, config: WindowConfig = WindowConfig(), gravity=None):
        _validate.require_x64("SlidingWindowEstimator")
        check_config(config)
        self.noise, self.T_bc, self.gravity = _inputs.sensors(noise, T_bc, gravity)
        self.cfg = config
        self.problem = config.problem()
        F, M = config.frames, config.max_landmarks
        self.F, self.M, self.K = F, M, config.observations
        self.poses, self.sbs, self.times = np.tile(_IDENTITY_POSE, (F, 1)), np.zeros((F, SPEED_BIAS_DIM)), np.full(F, np.nan)
        self.n = 0  # filled frame slots
        self.landmarks, self.imu = Landmarks.empty(M, F), ImuIntervals.empty(F, noise)
        self.prior = empty_prior(self.poses, self.sbs)
        self.online: list[FrameEstimate] = []
        self.final: list[FrameEstimate] = []
        self.diagnostics = _Diagnostics()
        self.last_solve_input = self.last_slide_input = None
        self._health = None
        self._tol = window_tolerances(ftol=config.ftol, tau=config.tau)

    def initialize(self, t0, pose0, speed_bias0):
        """``SlidingWindowEstimator.initialize``: the first frame and its gauge prior."""
        t0, pose0, sb0 = _inputs.initial_state(t0, pose0, speed_bias0)
        self.poses[0], self.sbs[0], self.times[0], self.n = pose0, sb0, t0, 1
        self.prior = gauge_prior(self.cfg, self.poses, self.sbs)
        self.online.append(FrameEstimate(t0, pose0.copy(), sb0.copy()))
        self._health = _health.start(self.cfg.health, t0, sb0)
        self.diagnostics.health_t0 = float(t0)

    def add_frame(self, t, imu_samples, landmark_ids, uv):
        """``SlidingWindowEstimator.add_frame``: predict, store, triangulate, solve, slide."""
        if self.n == 0:
            raise RuntimeError("call initialize() before add_frame()")
        t, segment, ids, uv = _inputs.frame_input(t, imu_samples, landmark_ids, uv, self.times[self.n - 1])
        k = self.n
        pre = self.imu.integrate(k - 1, segment, self.sbs[k - 1])
        pose_new, sb_new = _imu.predict(self.poses[k - 1], self.sbs[k - 1], pre, self.gravity)
        self.poses[k], self.sbs[k], self.times[k], self.n = np.asarray(pose_new), np.asarray(sb_new), t, k + 1
        self.landmarks.add(k, ids, uv)
        triangulate_pending(self.landmarks, self.n, self.camera_poses, self.cfg)
        self.imu.repropagate(self.sbs, self.n, self.cfg)
        cov = self._solve()
        self.online.append(FrameEstimate(t, self.poses[k].copy(), self.sbs[k].copy(), cov))
        full = self.n == self.F
        keyframe = full and is_keyframe(self.landmarks, self.F - 3, self.F - 2, self.cfg.keyframe_parallax)
        self.diagnostics.slides.append(self._slide(keyframe) if full else "")

    def camera_poses(self):
        """``(R_wc (F, 3, 3), p_wc (F, 3))`` of every frame slot, in one batched pass."""
        return camera_from_body(self.poses, self.T_bc)

    def window_data(self) -> WindowData:
        """The window's measurements as the compiled kernels take them (numpy copies)."""
        return _window_data(self)[0]

    def state(self) -> WindowState:
        """The window's variables ``x`` (device arrays)."""
        return jax.tree_util.tree_map(jnp.asarray, _numpy_state(self))

    def _solve(self):
        """Solve the window, gate, check its health; returns the newest frame's covariance."""
        data, left_out = _window_data(self)
        x0 = _numpy_state(self)
        self.last_solve_input, log = (x0, data), self.diagnostics
        log.observations_truncated += left_out
        t0 = time.perf_counter()
        # check=False: add_frame validated the inputs; inside jit a non-finite start is NON_FINITE
        res = jax.block_until_ready(solve_window(self.problem, x0, data, self.cfg.max_iterations, self._tol,
                                                 check=False))
        log.record_solve(res, time.perf_counter() - t0)
        failed = bool(solve_failed(res))
        x, cost = (x0, res.initial_cost) if failed else (res.x, res.cost)
        # as the compiled step: the visual flags of the solver's result, the rest of the kept state
        errors, active = (np.asarray(a) for a in visual_errors(self.problem, res.x, data))
        lms, t = self.landmarks, float(self.times[self.n - 1])
        self._health, report = _health.window_assess_jit(
            self.problem, self.cfg.health, self._health, t, x, data, cost, active, lms.uv, lms.seen, lms.live, self.n,
            *_health.bias_noise(self.cfg, self.noise))
        log.record_health(jax.device_get(report), t)
        if failed:  # keep the previous state: a failed solve never corrupts the window
            log.failed += 1
        else:
            self.poses, self.sbs, self.landmarks.inv_depth = (np.array(a) for a in (res.x.poses, res.x.speed_bias,
                                                                                     res.x.inv_depth))
            removed, rejected = apply_gates(self.landmarks, errors, active, _entries(data), self.cfg)
            log.landmarks_removed += removed
            log.observations_rejected += rejected
        log.active_landmarks.append(int(self.landmarks.active.sum()))
        if not self.cfg.covariance:
            return None
        if failed:  # no covariance of a state the estimator did not keep
            return np.full((FRAME_DIM, FRAME_DIM), np.nan)
        # a copy: np.asarray of a device array can be a view that keeps the device buffer alive
        return np.array(covariance_from_system_jit(res.system, self.n - 1, data.frame_mask)[0])

    def _slide(self, keyframe: bool) -> str:
        """Slide the full window: marginalize the oldest frame when the second-newest is a
        keyframe (MARGIN_OLD), drop the second-newest otherwise (MARGIN_SECOND_NEW)."""
        F, c, eps = self.F, 0 if keyframe else self.F - 2, self.cfg.marginalization_eps
        x, data = self.last_slide_input = (_numpy_state(self), self.window_data())
        self.prior = _numpy(_marginalization.marginalize_frame(self.problem, x, data, c, eps, factors=keyframe))
        cameras = self.camera_poses()
        if keyframe:
            self.final.append(FrameEstimate(float(self.times[0]), self.poses[0].copy(), self.sbs[0].copy()))
            self.landmarks.slide_oldest(self.n, cameras, self.cfg)
            self.imu.slide()
        else:
            span, limit = self.times[F - 1] - self.times[c - 1], self.cfg.max_imu_span
            self.imu.join(c, self.sbs[c - 1], keep=limit is None or span <= limit)
            self.landmarks.drop(c, F - 1, cameras, self.cfg)
            self.diagnostics.dropped += 1
        self.poses, self.sbs, self.times = _remove_slot(c, self.poses, self.sbs, self.times)
        self.n -= 1
        return _diag.MARGINALIZE_OLDEST if keyframe else _diag.DROP_SECOND_NEWEST


def _remove_slot(c: int, poses, sbs, times):
    """The frame arrays without slot ``c``: the slots above it move down one, the last is empty."""
    keep = np.arange(poses.shape[0]) != c
    return (np.concatenate([poses[keep], _IDENTITY_POSE[None]]), np.concatenate([sbs[keep], np.zeros((1, SPEED_BIAS_DIM))]),
            np.append(times[keep], np.nan))


def _numpy_state(est: NumpyEstimator) -> WindowState:
    # numpy copies for the compiled kernels (jnp.asarray costs a dispatch per array)
    return WindowState(est.poses.copy(), est.sbs.copy(), est.landmarks.inv_depth.copy())


def _entries(data: WindowData):
    n = int(data.obs_mask.sum())
    return data.obs_landmark[:n].astype(np.int64), data.obs_frame[:n].astype(np.int64)


def _window_data(est: NumpyEstimator) -> tuple[WindowData, int]:
    """The estimator's window as :class:`jaxvio.vio.problem.WindowData` (numpy copies; ``jit``
    moves them to the device), and how many observations were left out beyond ``K``."""
    F, K, lms = est.F, est.K, est.landmarks
    pre, L, imu_mask = est.imu.stacked(est.n)
    m, f, left_out = lms.entries(est.n, K)
    o_lm, o_fr, o_uv, o_mask = np.zeros(K, np.int32), np.zeros(K, np.int32), np.zeros((K, 2)), np.zeros(K, bool)
    o_lm[: m.size], o_fr[: m.size], o_uv[: m.size], o_mask[: m.size] = m, f, lms.uv[m, f], True
    return WindowData(
        frame_mask=np.arange(F) < est.n, imu_pre=pre, imu_sqrt_info=L, imu_mask=imu_mask,
        host=lms.host.copy(), uv_host=lms.uv_host(), lm_mask=lms.active.copy(),
        obs_landmark=o_lm, obs_frame=o_fr, obs_uv=o_uv, obs_mask=o_mask,
        T_bc=np.array(est.T_bc, np.float64), gravity=np.array(est.gravity, np.float64),
        vis_sqrt_info=np.float64(est.cfg.vis_sqrt_info),
        prior=jax.tree_util.tree_map(np.array, est.prior),
    ), left_out
