"""What the compiled estimator step is compiled for and what it is given: the static
:class:`StepSpec` (the configuration's structure, the window problem, the IMU model, the
interval buffer's size) and the run's traced :class:`Params` (sensors, tolerances and the
configuration's numbers, :data:`TRACED`), so that settings that differ only in those
numbers share one compiled program (:mod:`jaxvio.vio.estimator.step`)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from ... import imu as _imu
from ..problem import WindowProblem
from .config import WindowConfig, check_config

#: The numbers of :class:`WindowConfig` the step reads as traced values (``Params.thresholds``),
#: so that settings that differ only in them share one compiled program.
TRACED = ("vis_sqrt_info", "min_parallax", "min_views", "max_reprojection", "outlier_chi2", "min_depth", "max_depth",
          "bias_repropagate_acc", "bias_repropagate_gyro", "marginalization_eps", "keyframe_parallax", "max_imu_span",
          "prior_acc_bias_sigma", "prior_gyro_bias_sigma")
_HOST_ONLY = ("ftol", "tau", "prior_position_sigma", "prior_yaw_sigma", "prior_tilt_sigma", "prior_velocity_sigma")


def _structure(c: WindowConfig) -> WindowConfig:
    """``c`` as the compiled program depends on it: the traced numbers reduced to whether they
    are set, the ones only :func:`~jaxvio.vio.estimator.step.initial` reads (the gauge prior;
    ``Params.tol``) left out."""
    return dataclasses.replace(c, **{k: None if getattr(c, k) is None else 0 for k in TRACED},
                               **{k: None for k in _HOST_ONLY})


@dataclasses.dataclass(frozen=True, eq=False)
class StepSpec:
    """What the step is compiled for (static): the ``config``, the window ``problem`` built
    from it, the IMU ``propagation`` model, and the IMU samples one interval can hold
    (``interval_samples``; a joined interval that would need more has no IMU factor).
    Two specs are equal when their configs differ only in :data:`TRACED` numbers (apart
    from whether each is set) or in what :func:`~jaxvio.vio.estimator.step.initial` reads:
    they compile to one program."""

    config: WindowConfig
    problem: WindowProblem
    propagation: str
    interval_samples: int

    def _key(self):
        return _structure(self.config), self.problem, self.propagation, self.interval_samples

    def __eq__(self, other):
        return isinstance(other, StepSpec) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())

    @classmethod
    def create(cls, config: WindowConfig, noise: _imu.ImuNoise, interval_samples: int = 2048) -> "StepSpec":
        check_config(config)
        if isinstance(interval_samples, bool) or not isinstance(interval_samples, int) or interval_samples < 2:
            raise ValueError(f"interval_samples must be an integer >= 2, got {interval_samples!r}")
        propagation = "independent" if noise.mode == "vins" else "correlated"
        problem = config.problem()
        return cls(config, problem, propagation, interval_samples)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Params:
    """The run's constants: IMU ``noise``, ``T_bc``, ``gravity``, the solve's tolerances, the
    placeholder preintegration of an interval without a factor, and the config's
    ``thresholds`` (its :data:`TRACED` numbers that are set)."""

    noise: _imu.ImuNoise
    T_bc: jnp.ndarray
    gravity: jnp.ndarray
    tol: object
    placeholder: _imu.Preintegrated
    thresholds: dict


def config(spec: StepSpec, params: Params) -> WindowConfig:
    """The config the traced step reads: ``spec.config`` with the ``params.thresholds``, and
    None for what only :func:`~jaxvio.vio.estimator.step.initial` may read (a traced read of
    it fails, instead of taking the value of whichever equal spec compiled first)."""
    return dataclasses.replace(spec.config, **params.thresholds, **{k: None for k in _HOST_ONLY})
