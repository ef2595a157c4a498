"""The IMU between consecutive frame slots: raw samples, their preintegration at the
current bias estimate, and the whitening of each IMU factor.

Interval ``k`` joins frame slots ``k`` and ``k + 1``.  ``None`` marks an interval
without an IMU factor (not filled yet, or left out because it grew longer than
``WindowConfig.max_imu_span``).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ... import imu as _imu
from ...factors.state_layout import FRAME_DIM, SB_BA, SB_BG
from .config import WindowConfig
from .solve import sqrt_information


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
