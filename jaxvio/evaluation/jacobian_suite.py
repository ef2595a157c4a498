"""Every built-in analytic Jacobian, checked against ``jax.jacfwd`` (``jaxvio check``).

Each entry builds a random linearization point and returns
``(residual_fn, jacobian_fn, args, manifolds, wrt, names)`` for
:func:`jaxvio.evaluation.jacobians.check_jacobian`.  A new factor adds one function here.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .jacobians import check_jacobian
from ..lie.manifold import EUCLIDEAN

RTOL = 1e-8


def _curve_exp(rng):
    from ..factors import curve

    x = np.arange(50) / 50.0
    y = rng.normal(size=50)
    p = rng.normal(size=3) * 0.5
    return (lambda p: curve.exp_residual(p, x, y), lambda p: curve.exp_jacobian(p, x, y), (p,), (EUCLIDEAN,),
            None, ["p"])


def _curve_poly(rng):
    from ..factors import curve

    x = np.arange(50) / 50.0
    y = rng.normal(size=50)
    return (lambda p: curve.poly_residual(p, x, y), lambda p: curve.poly_jacobian(p, x, y), (rng.normal(size=3),),
            (EUCLIDEAN,), None, ["p"])


def _vision(rng):
    from ..lie import pose, so3
    from ..factors import vision
    from ..lie.manifold import POSE

    j = jnp.asarray  # the test points are built in JAX (as every release built them), so the table keeps its digits
    q = rng.normal(size=4)
    pose_i = pose.make(j(rng.normal(size=3)), j(q / np.linalg.norm(q)))
    pose_j = pose.compose(pose_i, pose.make(j(rng.normal(scale=0.3, size=3)), so3.exp(j(rng.normal(scale=0.1, size=3)))))
    T_bc = pose.make(j(rng.normal(scale=0.05, size=3)), so3.exp(j(rng.normal(size=3))))
    uv_i, uv_j = rng.uniform(-0.4, 0.4, size=2), rng.uniform(-0.4, 0.4, size=2)
    lam = np.array([rng.uniform(0.1, 0.5)])
    return (lambda a, b, c, l: vision.residual(a, b, c, l[0], uv_i, uv_j),
            lambda a, b, c, l: vision.jacobians(a, b, c, l[0], uv_i, uv_j),
            (np.asarray(pose_i), np.asarray(pose_j), np.asarray(T_bc), lam), (POSE, POSE, POSE, EUCLIDEAN), None,
            ["pose_i", "pose_j", "T_bc", "inv_depth"])


def _imu(rng):
    from .. import imu
    from ..lie import so3
    from ..factors import imu as imu_factor
    from ..lie.manifold import POSE

    t = np.linspace(0.0, 0.5, 101)
    ba, bg = 0.05 * rng.normal(size=3), 0.01 * rng.normal(size=3)
    acc = np.stack([0.5 * np.sin(3 * t), 0.3 * np.cos(2 * t), 9.81 + 0.2 * np.sin(5 * t)], axis=1) + ba
    gyr = np.stack([0.5 * np.sin(2 * t), -0.3 * np.cos(t), 0.8 + 0.4 * t], axis=1) + bg
    pre = imu.preintegrate(t, acc, gyr, ba, bg, imu.ImuNoise.euroc())
    pose_i = np.concatenate([rng.normal(size=3), np.asarray(so3.exp(jnp.asarray(rng.normal(size=3))))])
    sb_i = np.concatenate([rng.normal(size=3), ba + 0.05 * rng.normal(size=3), bg + 0.02 * rng.normal(size=3)])
    pose_j = np.concatenate([rng.normal(size=3), np.asarray(so3.exp(jnp.asarray(rng.normal(size=3))))])
    sb_j = rng.normal(size=9)
    return (lambda a, b, c, d: imu_factor.residual(a, b, c, d, pre),
            lambda a, b, c, d: imu_factor.jacobians(a, b, c, d, pre),
            (pose_i, sb_i, pose_j, sb_j), (POSE, EUCLIDEAN, POSE, EUCLIDEAN), None,
            ["pose_i", "speed_bias_i", "pose_j", "speed_bias_j"])


def _bal(rng):
    from ..factors import bal

    camera = np.concatenate([rng.normal(scale=0.3, size=3), rng.normal(size=3),
                             [rng.uniform(300.0, 700.0), rng.normal(scale=0.1), rng.normal(scale=0.01)]])
    P = np.array([*rng.uniform(-2.0, 2.0, size=2), -rng.uniform(3.0, 10.0)])  # in front: the camera looks down −z
    point = np.asarray(bal.rotation(camera[:3])).T @ (P - camera[3:6])
    observed = rng.normal(scale=100.0, size=2)
    return (lambda c, X: bal.residual(c, X, observed), lambda c, X: bal.jacobians(c, X, observed), (camera, point),
            (EUCLIDEAN, EUCLIDEAN), None, ["camera", "point"])


CASES = {"curve.exp": _curve_exp, "curve.poly": _curve_poly, "vision": _vision, "imu": _imu, "bal": _bal}


def register(name: str, builder) -> None:
    CASES[name] = builder


def run(echo=print, seed: int = 0, rtol: float = RTOL) -> bool:
    rng = np.random.default_rng(seed)
    ok_all = True
    echo(f"{'factor':<22} {'block':<14} {'max |J|':>10} {'max abs err':>12} {'max rel err':>12}  ok")
    for name, build in CASES.items():
        res, jac, args, manifolds, wrt, names = build(rng)
        rep = check_jacobian(res, jac, args, manifolds=manifolds, wrt=wrt, names=names)
        for b in rep.blocks:
            good = b.max_abs <= rtol * max(b.scale, 1e-300)
            ok_all &= good
            echo(f"{name:<22} {b.name:<14} {b.scale:10.3e} {b.max_abs:12.3e} {b.max_rel:12.3e}  {'yes' if good else 'NO'}")
    echo("all Jacobians agree with jax.jacfwd" if ok_all else "SOME JACOBIANS DISAGREE")
    return ok_all
