"""Analytic body trajectories and the named scenarios.

Position, velocity, acceleration, attitude and body angular rate are closed forms
(never finite differences); the standard trajectory's formulas are in the package
docstring (:mod:`jaxvio.sim`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..lie import so3

K_STANDARD = math.pi / 10.0
SCENARIOS = ("standard", "static", "constant_twist", "pure_rotation")


# ---------------------------------------------------------------------------
# Rotation helpers (jnp, differentiable; scalar inputs)
# ---------------------------------------------------------------------------


def euler_zyx_to_quat(rpy) -> jnp.ndarray:
    """Quaternion of ``R = Rz(yaw) Ry(pitch) Rx(roll)``, i.e. ``qz ⊗ qy ⊗ qx``.

    ``rpy = (roll, pitch, yaw)``.  Smooth in the angles (no sign normalization).
    """
    r, p, y = rpy[0], rpy[1], rpy[2]
    z0 = jnp.zeros_like(r)
    qx = jnp.stack([jnp.cos(r / 2), jnp.sin(r / 2), z0, z0])
    qy = jnp.stack([jnp.cos(p / 2), z0, jnp.sin(p / 2), z0])
    qz = jnp.stack([jnp.cos(y / 2), z0, z0, jnp.sin(y / 2)])
    return so3.mul(qz, so3.mul(qy, qx))


def euler_rates_to_body_rates(rpy, rpy_dot) -> jnp.ndarray:
    """Body angular velocity ``ω_b = E(roll, pitch) · rpy_dot`` for the ZYX convention.

    From ``R_wbᵀ Ṙ_wb = [ω_b]×`` with ``R = Rz Ry Rx``:
    ``ω_b = ṙ e_x + ṗ Rxᵀ e_y + ẏ Rxᵀ Ryᵀ e_z``.
    """
    r, p = rpy[0], rpy[1]
    cr, sr, cp, sp = jnp.cos(r), jnp.sin(r), jnp.cos(p), jnp.sin(p)
    zero, one = jnp.zeros_like(r), jnp.ones_like(r)
    E = jnp.array([[one, zero, -sp], [zero, cr, sr * cp], [zero, -sr, cr * cp]])
    return E @ jnp.asarray(rpy_dot)


# ---------------------------------------------------------------------------
# Trajectories
# ---------------------------------------------------------------------------

_KEYS = ("position", "velocity", "acceleration", "quaternion", "angular_velocity")
_CHUNK = 1024


@dataclass(frozen=True)
class Trajectory:
    """An analytic body trajectory; every callable takes a scalar time ``t`` [s].

    ``position`` ``p_wb(t)`` (3,), ``velocity`` ``v_w(t)`` (3,), ``acceleration``
    ``a_w(t)`` (3,), ``quaternion`` ``q_wb(t)`` (4,) and ``angular_velocity``
    ``ω_b(t)`` (3,, body frame).  They are written with ``jax.numpy`` so that
    ``jax.jacfwd`` can check the closed-form derivatives against the position and
    rotation functions.
    """

    name: str
    position: Callable
    velocity: Callable
    acceleration: Callable
    quaternion: Callable
    angular_velocity: Callable

    @functools.cached_property
    def _evaluator(self):
        # One compiled program per trajectory (fixed chunk size) instead of
        # one eager dispatch -- and one compilation -- per operation and shape.
        def ev(t, g):
            out = {k: jax.vmap(getattr(self, k))(t) for k in _KEYS}
            out["specific_force"] = jax.vmap(lambda q, a: so3.rotate(so3.conj(q), a + g))(
                out["quaternion"], out["acceleration"]
            )
            return out

        return jax.jit(ev)

    def evaluate(self, t, gravity=(0.0, 0.0, 9.81)) -> dict:
        """Every quantity at the times ``t`` (N,), as float64 numpy arrays.

        Keys: ``position``, ``velocity``, ``acceleration``, ``quaternion``,
        ``angular_velocity`` and ``specific_force`` ``R_wbᵀ (a_w + g_w)``.
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        n = t.shape[0]
        # Fixed-size chunks: a single compilation per trajectory, whatever N is.
        n_pad = max(_CHUNK, -(-n // _CHUNK) * _CHUNK)
        tp = np.concatenate([t, np.full(n_pad - n, t[-1] if n else 0.0)])
        g = jnp.asarray(np.asarray(gravity, dtype=np.float64).reshape(3))
        parts = [self._evaluator(jnp.asarray(tp[i : i + _CHUNK]), g) for i in range(0, n_pad, _CHUNK)]
        return {
            k: np.concatenate([np.asarray(p[k], dtype=np.float64) for p in parts])[:n] for k in parts[0]
        }

    def imu(self, t, gravity=(0.0, 0.0, 9.81)) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free, bias-free ``(gyro, acc)`` at times ``t``: ``ω_b`` and ``R_wbᵀ(a_w + g_w)``."""
        s = self.evaluate(t, gravity)
        return s["angular_velocity"], s["specific_force"]


def _euler_trajectory(name, pos, vel, acc, rpy, rpy_dot) -> Trajectory:
    return Trajectory(
        name=name,
        position=pos,
        velocity=vel,
        acceleration=acc,
        quaternion=lambda t: euler_zyx_to_quat(rpy(t)),
        angular_velocity=lambda t: euler_rates_to_body_rates(rpy(t), rpy_dot(t)),
    )


def _zeros(t):
    return jnp.zeros(3) * t  # (keeps t in the graph)


def _fixed_point_trajectory(name, p0, rpy, rpy_dot) -> Trajectory:
    """The body at rest at ``p0`` with the attitude ``rpy(t)``."""
    p0 = jnp.asarray(p0, dtype=jnp.float64)
    return _euler_trajectory(name, lambda t: p0 + 0.0 * t, _zeros, _zeros, rpy, rpy_dot)


def _standard_rpy(t):
    return jnp.stack([0.1 * jnp.cos(t), 0.2 * jnp.sin(t), K_STANDARD * t])


def _standard_rpy_dot(t):
    return jnp.stack([-0.1 * jnp.sin(t), 0.2 * jnp.cos(t), K_STANDARD * jnp.ones_like(t)])


def standard_trajectory() -> Trajectory:
    """The course's ellipse: ``p = (15 cos Kt + 5, 20 sin Kt + 5, sin 10Kt + 5)``."""
    K = K_STANDARD

    def pos(t):
        return jnp.stack([15 * jnp.cos(K * t) + 5, 20 * jnp.sin(K * t) + 5, jnp.sin(10 * K * t) + 5])

    def vel(t):
        return jnp.stack([-15 * K * jnp.sin(K * t), 20 * K * jnp.cos(K * t), 10 * K * jnp.cos(10 * K * t)])

    def acc(t):
        return jnp.stack(
            [-15 * K**2 * jnp.cos(K * t), -20 * K**2 * jnp.sin(K * t), -100 * K**2 * jnp.sin(10 * K * t)]
        )

    return _euler_trajectory("standard", pos, vel, acc, _standard_rpy, _standard_rpy_dot)


def static_trajectory(p0=(20.0, 5.0, 5.0), rpy=(0.1, 0.0, 0.0)) -> Trajectory:
    """Standing still; by default at the standard sequence's start pose."""
    rpy = jnp.asarray(rpy, dtype=jnp.float64)
    return _fixed_point_trajectory("static", p0, lambda t: rpy + 0.0 * t, _zeros)


def pure_rotation_trajectory(p0=(5.0, 5.0, 5.0)) -> Trajectory:
    """The standard attitude (roll, pitch, yaw) = (0.1 cos t, 0.2 sin t, Kt) at a fixed point."""
    return _fixed_point_trajectory("pure_rotation", p0, _standard_rpy, _standard_rpy_dot)


def constant_twist_trajectory(
    omega_b=(0.0, 0.0, K_STANDARD),
    v_b=(0.0, 15.0 * K_STANDARD, 0.0),
    p0=(20.0, 5.0, 5.0),
    q0=(1.0, 0.0, 0.0, 0.0),
) -> Trajectory:
    """Constant body angular velocity ``ω_b`` and constant body-frame velocity ``v_b``.

    ``R(t) = R0 Exp(ω t)``, ``p(t) = p0 + R0 J_l(ω t) v_b t`` (since
    ``∫₀ᵗ Exp(ω s) ds = J_l(ω t) t``), ``v_w = R(t) v_b``, ``a_w = R(t) (ω × v_b)``.
    The defaults give a level circle of radius 15 m about (5, 5, 5), the camera
    looking at its centre.
    """
    w, vb, p0, q0 = (jnp.asarray(x, dtype=jnp.float64) for x in (omega_b, v_b, p0, q0))
    q0 = so3.normalize(q0)
    wxv = jnp.cross(w, vb)

    def quat(t):
        return so3.mul(q0, so3.exp(w * t))

    return Trajectory(
        name="constant_twist",
        position=lambda t: p0 + so3.rotate(q0, so3.left_jacobian(w * t) @ vb * t),
        velocity=lambda t: so3.rotate(quat(t), vb),
        acceleration=lambda t: so3.rotate(quat(t), wxv),
        quaternion=quat,
        angular_velocity=lambda t: w + 0.0 * t,
    )


_FACTORIES = {
    "standard": standard_trajectory,
    "static": static_trajectory,
    "constant_twist": constant_twist_trajectory,
    "pure_rotation": pure_rotation_trajectory,
}


def trajectory(name: str = "standard", **kwargs) -> Trajectory:
    """The named scenario's trajectory (``kwargs`` go to its factory)."""
    if name not in _FACTORIES:
        raise ValueError(f"unknown scenario {name!r}; choose one of {SCENARIOS}")
    if not kwargs:
        return _default_trajectory(name)
    return _FACTORIES[name](**kwargs)


@functools.lru_cache(maxsize=None)
def _default_trajectory(name: str) -> Trajectory:
    # Shared instances, so their compiled evaluators are reused across calls.
    return _FACTORIES[name]()
