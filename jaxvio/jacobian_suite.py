"""Every built-in analytic Jacobian, checked against ``jax.jacfwd`` (``jaxvio check``).

Each entry builds a random linearization point and returns
``(residual_fn, jacobian_fn, args, manifolds, wrt, names)`` for
:func:`jaxvio.check.check_jacobian`.  A new factor adds one function here.
"""

from __future__ import annotations

import numpy as np

from .check import check_jacobian
from .manifold import EUCLIDEAN

RTOL = 1e-8


def _curve_exp(rng):
    from .factors import curve

    x = np.arange(50) / 50.0
    y = rng.normal(size=50)
    p = rng.normal(size=3) * 0.5
    return (lambda p: curve.exp_residual(p, x, y), lambda p: curve.exp_jacobian(p, x, y), (p,), (EUCLIDEAN,),
            None, ["p"])


def _curve_poly(rng):
    from .factors import curve

    x = np.arange(50) / 50.0
    y = rng.normal(size=50)
    return (lambda p: curve.poly_residual(p, x, y), lambda p: curve.poly_jacobian(p, x, y), (rng.normal(size=3),),
            (EUCLIDEAN,), None, ["p"])


def _vision(rng):
    from . import pose, so3, vision
    from .manifold import POSE

    q = rng.normal(size=4)
    pose_i = pose.make(rng.normal(size=3), q / np.linalg.norm(q))
    pose_j = pose.compose(pose_i, pose.make(rng.normal(scale=0.3, size=3), so3.exp(rng.normal(scale=0.1, size=3))))
    T_bc = pose.make(rng.normal(scale=0.05, size=3), so3.exp(rng.normal(size=3)))
    uv_i, uv_j = rng.uniform(-0.4, 0.4, size=2), rng.uniform(-0.4, 0.4, size=2)
    lam = np.array([rng.uniform(0.1, 0.5)])
    return (lambda a, b, c, l: vision.residual(a, b, c, l[0], uv_i, uv_j),
            lambda a, b, c, l: vision.jacobians(a, b, c, l[0], uv_i, uv_j),
            (np.asarray(pose_i), np.asarray(pose_j), np.asarray(T_bc), lam), (POSE, POSE, POSE, EUCLIDEAN), None,
            ["pose_i", "pose_j", "T_bc", "inv_depth"])


CASES = {"curve.exp": _curve_exp, "curve.poly": _curve_poly, "vision": _vision}


def register(name: str, builder) -> None:
    CASES[name] = builder


def _optional_cases():
    """Factors that live in modules which may not be importable (optional parts)."""
    try:
        from . import imu  # noqa: F401

        if hasattr(imu, "jacobian_cases"):
            for name, fn in imu.jacobian_cases().items():
                CASES.setdefault(name, fn)
    except ImportError:
        pass


def run(echo=print, seed: int = 0, rtol: float = RTOL) -> bool:
    _optional_cases()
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
