"""A health monitor for the window estimator: after each window solve, a few cheap
tests of whether the estimate still agrees with its own noise model and with the
images, combined into bit flags.

The checks (:func:`assess`; thresholds in :class:`HealthConfig`):

* :data:`IMU_CHI2`: the largest whitened IMU residual of the solved window,
  ``χ²_k = |r_k|²`` (15 degrees of freedom per factor: δp, δθ, δv, δb_a, δb_g), above
  ``imu_chi2``.  After a solve that fits, each is a χ²(15) draw (smaller, in fact: the
  solve has fitted them); a factor far out in the tail means the window could not
  reconcile the IMU with the rest (a wrong gravity, a bias jump, a broken timestamp).
* :data:`BIAS`: the bias estimates against the noise model.  The run starts from
  biases ``b₀`` known to the prior's σ (``WindowConfig.prior_acc_bias_sigma``,
  ``prior_gyro_bias_sigma``); since then each bias has moved by a random walk of
  variance ``σ_w² T`` (``ImuNoise.acc_random_walk``, ``gyro_random_walk``, ``T`` the
  seconds since the start).  ``d² = |b − b₀|² / (σ_prior² + σ_w² T)`` is a χ²(3) draw;
  above ``bias_chi2`` the estimator is forcing a bias to absorb something the model
  does not have, or the start was not what its prior claims.
* :data:`COST_JUMP`: the final cost per residual degree of freedom, ``2F / (15 n_imu +
  2 n_vis)``, against the median of the last ``cost_history`` solves: above
  ``cost_ratio`` times that median and above ``cost_floor`` (for a window that fits,
  ``2F`` is at most a χ² with that many degrees of freedom, so per degree about 1 or
  less; the floor keeps a window that goes from pure dead reckoning, cost 0, to its
  first landmarks from counting as a jump).
* :data:`STILL_TURN`: the images stand still but the estimate turns.  Over the tracks
  seen in both the newest frame and the oldest frame of the window that shares at least
  ``still_min_tracks`` with it (:func:`still_turn`), the median displacement
  on the normalized plane is below ``still_flow``: a camera rotation of θ moves every
  image point by about θ (more towards the edges), so the camera turned by little more
  than ``still_flow``.  If the estimated rotation between those two frames exceeds
  ``still_rotation``, the estimate contradicts the images.  This is the check that sees
  a drifting start at rest: with no parallax nothing is triangulated, every factor of
  the window is consistent with IMU dead reckoning (IMU χ² and cost zero), and a wrong
  gyro bias turns the estimate while the camera sees the same picture.

A check with too little evidence (no IMU factor, no common tracks) does not fire.
:func:`describe` and :func:`summarize` turn the flags into words and a run summary.
Everything in :func:`assess` is ``jnp`` (reductions over arrays the step already has):
the compiled step calls it inside ``jit``; :func:`window_assess_jit` is the same on its
own, for a window at hand.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ...lie import so3
from ...factors.state_layout import POSE_Q, SB_BA, SB_BG, SB_BIASES

IMU_CHI2 = 1  # an IMU factor's whitened χ² above HealthConfig.imu_chi2
BIAS = 2  # a bias estimate beyond its prior and random walk (HealthConfig.bias_chi2)
COST_JUMP = 4  # the cost per degree of freedom jumped (HealthConfig.cost_ratio, cost_floor)
STILL_TURN = 8  # the images stand still but the estimate turns (HealthConfig.still_flow, still_rotation)

#: Each flag's name, as :func:`describe` and :func:`summarize` give it.
NAMES = {IMU_CHI2: "imu_chi2", BIAS: "bias", COST_JUMP: "cost_jump", STILL_TURN: "still_turn"}
_WORDS = {IMU_CHI2: "an IMU factor's chi-square is far beyond its noise model",
          BIAS: "a bias estimate moved beyond its prior and random walk",
          COST_JUMP: "the window cost per degree of freedom jumped",
          STILL_TURN: "the camera sees a still image but the estimate turns"}


@dataclasses.dataclass(frozen=True)
class HealthConfig:
    """Thresholds of the health checks (module docstring), ``enabled=False`` turns all off.

    Defaults and why:

    * ``imu_chi2 = 56.5``: the 1 − 10⁻⁶ quantile of χ²(15).  A run has thousands of
      factors; at 10⁻⁶ a consistent run of ~10⁴ solves × 10 factors raises it about
      once in ten runs, while a broken factor is usually hundreds or more.
    * ``bias_chi2 = 30.7``: the 1 − 10⁻⁶ quantile of χ²(3), 5.5 σ of the prior and the
      random walk combined.
    * ``cost_ratio = 10``, ``cost_floor = 3``, ``cost_history = 20``: a jump is a
      tenfold rise above the median of the last 20 solves (1 s at 20 Hz, long enough
      for a median to ignore one bad frame) to more than 3 per degree of freedom (for
      15 degrees of freedom χ²/15 > 3 has probability below 10⁻⁴).
    * ``still_flow = 3/460`` (3 px at EuRoC's focal length, normalized plane): above the
      median displacement that 1 px of noise per axis and per frame gives (~1.7 px).
    * ``still_rotation = 9/460`` (≈ 1.1°): three times ``still_flow``, so that a turn
      the image could hide (at most ``still_flow`` and a little more at the edges) is
      well inside it.
    * ``still_min_tracks = 10``: a median of fewer tracks is not evidence.
    """

    enabled: bool = True
    imu_chi2: float = 56.5
    bias_chi2: float = 30.7
    cost_ratio: float = 10.0
    cost_floor: float = 3.0
    cost_history: int = 20
    still_flow: float = 3.0 / 460.0
    still_rotation: float = 9.0 / 460.0
    still_min_tracks: int = 10


def check_health_config(h: HealthConfig) -> None:
    """``ValueError`` naming a setting of :class:`HealthConfig` that would break the monitor."""
    if not isinstance(h, HealthConfig):
        raise ValueError(f"WindowConfig.health must be a HealthConfig, got {type(h).__name__}")
    if not isinstance(h.enabled, bool):
        raise ValueError(f"HealthConfig.enabled must be True or False, got {h.enabled!r}")
    for name in ("imu_chi2", "bias_chi2", "cost_ratio", "cost_floor", "still_flow", "still_rotation"):
        v = getattr(h, name)
        if isinstance(v, bool) or not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
            raise ValueError(f"HealthConfig.{name} must be a finite positive number, got {v!r}")
    for name in ("cost_history", "still_min_tracks"):
        v = getattr(h, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"HealthConfig.{name} must be an integer >= 1, got {v!r}")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class HealthState:
    """What the monitor carries from solve to solve: the run's start ``t0`` and first
    biases ``bias0 (6,)`` ``[b_a, b_g]``; the last costs per degree of freedom
    ``history (H,)`` (NaN where empty) and the next slot to write ``slot``; ``flags``,
    every flag raised so far (OR), and ``first_t``, the time of the first flagged solve
    (NaN while none)."""

    t0: jnp.ndarray
    bias0: jnp.ndarray
    history: jnp.ndarray
    slot: jnp.ndarray
    flags: jnp.ndarray
    first_t: jnp.ndarray


def start(h: HealthConfig, t0, speed_bias0) -> HealthState:
    """The monitor at the start of a run at ``t0`` from ``speed_bias0 (9,)``."""
    return HealthState(jnp.asarray(t0, jnp.float64), jnp.asarray(np.asarray(speed_bias0, np.float64)[SB_BIASES]),
                       jnp.full(h.cost_history, jnp.nan), jnp.asarray(0, jnp.int32), jnp.asarray(0, jnp.int32),
                       jnp.asarray(jnp.nan, jnp.float64))


def imu_chi2(imu_residuals, imu_mask):
    """``(F−1,)`` whitened χ² of each IMU factor (``|r_k|²``, 15 dof), zero where masked."""
    return jnp.where(imu_mask, jnp.sum(imu_residuals**2, axis=-1), 0.0)


def bias_distance2(speed_bias, frame_mask, bias0, elapsed, prior_sigma, walk_density):
    """``(d²_a, d²_g)``: the largest over the filled frames of ``|b − b₀|² / (σ_prior² +
    σ_w² T)`` for the accelerometer and the gyro bias (``prior_sigma``, ``walk_density``:
    pairs ``(acc, gyro)``; ``elapsed`` = T [s])."""
    out = []
    for i, (part, sp, sw) in enumerate(zip((SB_BA, SB_BG), prior_sigma, walk_density)):
        b = speed_bias[:, part] - bias0[3 * i: 3 * i + 3]  # bias0 = [b_a, b_g]
        var = jnp.asarray(sp, jnp.float64) ** 2 + jnp.asarray(sw, jnp.float64) ** 2 * jnp.maximum(elapsed, 0.0)
        out.append(jnp.max(jnp.where(frame_mask, jnp.sum(b**2, axis=1), 0.0)) / var)
    return tuple(out)


def still_turn(poses, uv, seen, live, n, min_tracks: int):
    """``(median flow, tracks, rotation)`` between the newest frame slot ``n − 1`` and the
    oldest slot ``j`` that shares at least ``min_tracks`` live tracks with it (the widest
    baseline with evidence; the first frame of a run has no observations): the median
    displacement of those tracks' normalized observations, their number (0 and a NaN
    median when no slot qualifies), and the angle [rad] of the estimated rotation from
    ``j`` to ``n − 1`` (the body's and the camera's are the same angle)."""
    F = seen.shape[1]
    last = n - 1
    common = seen & (live & jnp.take(seen, last, axis=1))[:, None]  # (M, F)
    counts = jnp.sum(common, axis=0)
    ok = (counts >= min_tracks) & (jnp.arange(F) < last)
    j = jnp.argmax(ok)  # the first qualifying slot
    flow = jnp.linalg.norm(jnp.take(uv, last, axis=1) - jnp.take(uv, j, axis=1), axis=-1)
    med = jnp.nanmedian(jnp.where(jnp.take(common, j, axis=1) & ok[j], flow, jnp.nan))
    rot = jnp.linalg.norm(so3.minus(jnp.take(poses, last, axis=0)[POSE_Q], jnp.take(poses, j, axis=0)[POSE_Q]))
    return med, jnp.where(ok[j], counts[j], 0), rot


def assess(h: HealthConfig, hs: HealthState, t, *, imu_residuals, imu_mask, speed_bias, frame_mask, cost,
           visual_active, poses, uv, seen, live, n, prior_sigma, walk_density):
    """One solve's health: ``(new HealthState, report)``.  ``report`` is a dict of
    scalars: ``flags`` (int32, the bits of the checks that fired), ``imu_chi2_max``,
    ``bias_acc_d2``, ``bias_gyro_d2``, ``cost_per_dof``, ``cost_median`` (of the earlier
    solves), ``still_flow``, ``still_tracks``, ``still_rotation``.

    ``t``: the newest frame's time; ``imu_residuals (F−1, 15)`` whitened, ``imu_mask``;
    ``speed_bias (F, 9)``, ``frame_mask (F,)``, ``poses (F, 7)`` of the solved window;
    ``cost`` its final cost, ``visual_active (K,)`` the visual residuals in it; ``uv
    (M, F, 2)``, ``seen (M, F)``, ``live (M,)`` the landmark table, ``n`` the filled
    frames; ``prior_sigma``, ``walk_density``: ``(acc, gyro)`` of the bias prior and
    random walk."""
    chi2 = imu_chi2(imu_residuals, imu_mask)
    chi2_max = jnp.max(chi2, initial=0.0)
    d2a, d2g = bias_distance2(speed_bias, frame_mask, hs.bias0, t - hs.t0, prior_sigma, walk_density)
    dof = 15.0 * jnp.sum(imu_mask) + 2.0 * jnp.sum(visual_active)
    per_dof = jnp.where(dof > 0, 2.0 * cost / jnp.maximum(dof, 1.0), 0.0)
    median = jnp.nanmedian(hs.history)
    jump = (per_dof > h.cost_floor) & (per_dof > h.cost_ratio * jnp.where(jnp.isnan(median), jnp.inf, median))
    flow, tracks, rot = still_turn(poses, uv, seen, live, n, h.still_min_tracks)
    turn = (tracks >= h.still_min_tracks) & (flow < h.still_flow) & (rot > h.still_rotation)
    bits = (jnp.where(chi2_max > h.imu_chi2, IMU_CHI2, 0) | jnp.where((d2a > h.bias_chi2) | (d2g > h.bias_chi2), BIAS, 0)
            | jnp.where(jump, COST_JUMP, 0) | jnp.where(turn, STILL_TURN, 0)).astype(jnp.int32)
    bits = bits if h.enabled else jnp.zeros((), jnp.int32)
    new = dataclasses.replace(
        hs, history=hs.history.at[hs.slot].set(per_dof), slot=(hs.slot + 1) % h.cost_history,
        flags=hs.flags | bits, first_t=jnp.where(jnp.isnan(hs.first_t) & (bits != 0), t, hs.first_t))
    report = dict(flags=bits, imu_chi2_max=chi2_max, bias_acc_d2=d2a, bias_gyro_d2=d2g, cost_per_dof=per_dof,
                  cost_median=median, still_flow=flow, still_tracks=tracks.astype(jnp.int32), still_rotation=rot)
    return new, report


def window_assess(problem, h: HealthConfig, hs: HealthState, t, x, data, cost, visual_active, uv, seen, live, n,
                  prior_sigma, walk_density):
    """:func:`assess` of a solved window: ``problem`` (:class:`jaxvio.vio.problem.WindowProblem`),
    its state ``x`` and data ``data``, the final ``cost``, ``visual_active (K,)``, and the
    landmark table's ``uv``, ``seen``, ``live``; ``n`` filled frames.  The IMU residuals
    are evaluated once more at ``x`` (``F − 1`` factors, no Jacobians)."""
    return assess(h, hs, t, imu_residuals=problem.imu_residuals(x, data), imu_mask=data.imu_mask,
                  speed_bias=x.speed_bias, frame_mask=data.frame_mask, cost=cost, visual_active=visual_active,
                  poses=x.poses, uv=uv, seen=seen, live=live, n=n, prior_sigma=prior_sigma,
                  walk_density=walk_density)


#: :func:`window_assess` compiled, for a window at hand (the step inlines :func:`window_assess`).
window_assess_jit = jax.jit(window_assess, static_argnames=("problem", "h"))


def bias_noise(config, noise):
    """``(prior_sigma, walk_density)``, the ``(acc, gyro)`` pairs of the bias check, from a
    :class:`WindowConfig` and an :class:`jaxvio.imu.ImuNoise`."""
    return ((config.prior_acc_bias_sigma, config.prior_gyro_bias_sigma),
            (noise.acc_random_walk, noise.gyro_random_walk))


def flag_names(flags: int) -> list[str]:
    """The names (:data:`NAMES`) of the bits set in ``flags``."""
    return [name for bit, name in NAMES.items() if int(flags) & bit]


def describe(flags: int) -> str:
    """The checks set in ``flags`` in words ("" when none)."""
    return "; ".join(words for bit, words in _WORDS.items() if int(flags) & bit)


def summarize(flags, t, t0: float) -> dict:
    """The run's health from the per-solve ``flags (N,)`` at frame times ``t (N,)`` of a
    run that started at ``t0``: ``ok``, ``flags`` (OR of all, int), ``checks`` (their
    names), ``flagged_solves`` and per check ``counts``, ``first_flagged_frame`` (index
    into the solves) and ``first_flagged_t`` / ``first_flagged_after_s`` (seconds of data
    since ``t0``; None while unflagged), and ``message`` (what fired first, in words)."""
    f = np.asarray(flags, np.int64).reshape(-1)
    t = np.asarray(t, np.float64).reshape(-1)
    total = int(np.bitwise_or.reduce(f)) if f.size else 0
    hit = np.flatnonzero(f != 0)
    out = dict(ok=total == 0, flags=total, checks=flag_names(total), flagged_solves=int(hit.size),
               counts={name: int(np.count_nonzero(f & bit)) for bit, name in NAMES.items()},
               first_flagged_frame=None, first_flagged_t=None, first_flagged_after_s=None, message="")
    if hit.size:
        i = int(hit[0])
        out.update(first_flagged_frame=i, first_flagged_t=float(t[i]), first_flagged_after_s=float(t[i] - t0),
                   message=f"{describe(int(f[i]))} (first at t = {t[i]:.2f} s, {t[i] - t0:.2f} s after the start)")
    return out
