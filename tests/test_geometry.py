"""The geometry layer (jaxvio.lie.so3, jaxvio.lie.pose) on batches, NumPy and JAX, against scipy.

scipy's ``Rotation`` is the independent oracle (it stores quaternions ``[x, y, z, w]``,
jaxvio ``[w, x, y, z]``).  Every function is called twice, with NumPy and with JAX
arrays: NumPy in gives NumPy out, JAX in gives JAX out, and the two agree to rounding.
Batch shapes ``()``, ``(5,)`` and ``(2, 3)``; rotation angles include 0, 1e-9, 9e-5, 1e-4,
π − 1e-6 and π.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jaxvio.lie import pose, so3

# 9e-5: just inside the small-angle series (θ² < 1e-8), 1e-4 just outside it
EDGE_ANGLES = [0.0, 1e-9, 9e-5, 1e-4, np.pi - 1e-6, np.pi]
# (batch shape, angle): a single element at each edge angle, and batches whose angles
# run through the edge angles (then random ones).
CASES = [((), a) for a in EDGE_ANGLES] + [((5,), None), ((2, 3), None)]
IDS = [f"single-{a:.3g}" for a in EDGE_ANGLES] + ["batch5", "batch2x3"]


# ----------------------------------------------------------------------- helpers
close = functools.partial(np.testing.assert_allclose, rtol=0)  # absolute tolerances only


def to_scipy(q):
    """scipy Rotation of quaternions ``[w, x, y, z]`` (..., 4), flattened over the batch."""
    q = np.asarray(q).reshape(-1, 4)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]])


def wxyz(r, shape):
    """Quaternions ``[w, x, y, z]`` of a scipy Rotation, in the batch shape."""
    return r.as_quat()[:, [3, 0, 1, 2]].reshape(shape + (4,))


def rotvecs(case, seed=0):
    """Rotation vectors (shape, 3): random axes, angles from ``case``."""
    shape, angle = case
    rng = np.random.default_rng(seed)
    n = int(np.prod(shape))
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    if angle is None:
        angles = np.concatenate([EDGE_ANGLES, rng.uniform(0.0, np.pi, n)])[:n]
    else:
        angles = np.full(n, angle)
    return (axes * angles[:, None]).reshape(shape + (3,))


def quats(case, seed=0):
    """Unit quaternions (shape, 4) of :func:`rotvecs`, from scipy."""
    return wxyz(Rotation.from_rotvec(rotvecs(case, seed).reshape(-1, 3)), case[0])


def poses(case, seed=0):
    rng = np.random.default_rng(seed + 100)
    return np.concatenate([rng.normal(size=case[0] + (3,)), quats(case, seed)], axis=-1)


def both(f, *args):
    """``f`` on NumPy and on JAX arrays: NumPy out, JAX out, equal to rounding; the NumPy result."""
    out_np = f(*args)
    out_jx = jax.jit(f)(*(jnp.asarray(a) for a in args))
    leaves_np, leaves_jx = jax.tree_util.tree_leaves(out_np), jax.tree_util.tree_leaves(out_jx)
    assert len(leaves_np) == len(leaves_jx)
    for a, b in zip(leaves_np, leaves_jx):
        assert isinstance(a, (np.ndarray, np.generic)) and not isinstance(a, jax.Array), type(a)
        assert isinstance(b, jax.Array), type(b)
        assert a.shape == b.shape
        np.testing.assert_allclose(a, np.asarray(b), rtol=1e-12, atol=1e-13)
    return out_np


def same_rotation(q1, q2, atol=1e-12):
    """``q1 = ±q2`` row by row."""
    d = np.minimum(np.abs(q1 - q2).max(axis=-1), np.abs(q1 + q2).max(axis=-1))
    assert np.all(d < atol), d.max()


# ------------------------------------------------------------------------ SO(3)
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_exp_to_matrix_and_rotate_match_scipy(case):
    shape = case[0]
    phi = rotvecs(case)
    r = Rotation.from_rotvec(phi.reshape(-1, 3))
    q = both(so3.exp, phi)
    close(q, wxyz(r, shape), atol=1e-15)  # θ ≤ π: both have w ≥ 0
    close(both(so3.to_matrix, q), r.as_matrix().reshape(shape + (3, 3)), atol=1e-14)
    close(both(so3.exp_matrix, phi), r.as_matrix().reshape(shape + (3, 3)), atol=1e-14)
    v = np.random.default_rng(1).normal(size=shape + (3,))
    close(both(so3.rotate, q, v), r.apply(v.reshape(-1, 3)).reshape(shape + (3,)), atol=1e-14)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_log_and_from_matrix_invert_exp_and_to_matrix(case):
    shape = case[0]
    phi = rotvecs(case)
    q = quats(case)
    back = both(so3.log, q)
    # at θ = π, ±φ are the same rotation
    err = np.minimum(np.abs(back - phi).max(axis=-1), np.abs(back + phi).max(axis=-1))
    assert np.all(err < 1e-14), err.max()
    assert np.all(np.linalg.norm(back, axis=-1) <= np.pi + 1e-12)
    close(both(so3.log, -q), back, atol=1e-15)  # q and −q: one rotation
    close(both(so3.angle, q), np.linalg.norm(phi, axis=-1), atol=1e-9)
    close(both(so3.angle, -q), np.linalg.norm(phi, axis=-1), atol=1e-9)
    R = Rotation.from_rotvec(phi.reshape(-1, 3)).as_matrix().reshape(shape + (3, 3))
    qm = both(so3.from_matrix, R)
    assert np.all(qm[..., 0] >= 0)
    same_rotation(qm, q, 1e-12)
    close(both(so3.log_matrix, R), both(so3.log, qm), atol=1e-15)


def test_from_matrix_every_branch_matches_scipy():
    # 400 random rotations and the four 180° turns that make each branch the largest
    rng = np.random.default_rng(2)
    r = Rotation.concatenate([Rotation.random(400, random_state=3),
                              Rotation.from_rotvec(np.pi * np.eye(3)),
                              Rotation.from_rotvec(np.pi * np.array([[0.6, 0.8, 0.0]]))])
    R = r.as_matrix()
    q = both(so3.from_matrix, R)
    expect = wxyz(r, (len(r),))
    same_rotation(q, expect, 1e-12)
    branch = np.argmax(np.abs(expect), axis=1)
    assert set(branch) == {0, 1, 2, 3}
    # a single matrix takes the same path as a row of the batch
    for k in rng.choice(len(r), 20, replace=False):
        np.testing.assert_array_equal(so3.from_matrix(R[k]), q[k])


@pytest.mark.parametrize("case", CASES[-2:], ids=IDS[-2:])
def test_mul_conj_plus_minus_match_scipy(case):
    shape = case[0]
    q1, q2 = quats(case, 0), quats(case, 1)
    r1, r2 = to_scipy(q1), to_scipy(q2)
    m = both(so3.mul, q1, q2)
    same_rotation(m, wxyz(r1 * r2, shape), 1e-14)
    same_rotation(both(so3.conj, q1), wxyz(r1.inv(), shape), 1e-15)
    assert so3.inverse is so3.conj
    same_rotation(both(so3.mul, q1, so3.conj(q1)), np.broadcast_to([1.0, 0, 0, 0], shape + (4,)), 1e-15)
    d = 0.7 * rotvecs(case, 2) / np.pi  # |δθ| < 1
    qp = both(so3.plus, q1, d)
    same_rotation(qp, wxyz(r1 * Rotation.from_rotvec(d.reshape(-1, 3)), shape), 1e-14)
    close(both(so3.minus, qp, q1), d, atol=1e-12)
    # q1 ⊟ q2 is the rotation vector of q2⁻¹ q1
    close(both(so3.minus, q1, q2), (r2.inv() * r1).as_rotvec().reshape(shape + (3,)), atol=1e-12)
    close(both(so3.normalize, 3.0 * q1), q1, atol=1e-15)


def test_broadcasting_of_batch_axes():
    q, Q = quats(((), 0.3)), quats(((2, 3), None))
    v = np.random.default_rng(4).normal(size=(4, 1, 1, 3))
    close(so3.mul(q, Q), so3.mul(np.broadcast_to(q, Q.shape), Q), atol=0)
    out = so3.rotate(Q, v)
    assert out.shape == (4, 2, 3, 3)
    close(out[2, 1, 0], so3.rotate(Q[1, 0], v[2, 0, 0]), atol=1e-15)
    T = poses(((5,), None))
    assert pose.compose(T[:, None], T[None, :3]).shape == (5, 3, 7)


@pytest.mark.parametrize("case", CASES[-2:], ids=IDS[-2:])
def test_hat_vee_and_jacobians_batched(case):
    shape = case[0]
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=shape + (3,)), rng.normal(size=shape + (3,))
    K = both(so3.hat, a)
    close(np.einsum("...ij,...j->...i", K, b), np.cross(a, b), atol=1e-15)
    close(both(so3.vee, K), a, atol=0)
    phi = rotvecs(case)
    Jr, Jri, Jl = both(so3.right_jacobian, phi), both(so3.right_jacobian_inv, phi), both(so3.left_jacobian, phi)
    close(Jr @ Jri, np.broadcast_to(np.eye(3), shape + (3, 3)), atol=1e-9)
    series = np.sum(phi * phi, axis=-1) < 1e-8  # the small-angle branches: accurate to rounding
    close((Jr @ Jri)[series], np.broadcast_to(np.eye(3), (series.sum(), 3, 3)), atol=1e-15)
    close(Jl, so3.to_matrix(so3.exp(phi)) @ Jr, atol=1e-12)
    # each row of the batch is the single-element result (JAX, as inside vmap)
    flat = phi.reshape(-1, 3)
    q, p = so3.exp(flat), so3.exp(flat[::-1])
    for f, x in [(so3.right_jacobian, flat), (so3.right_jacobian_inv, flat), (so3.exp, flat), (so3.quat_left, q),
                 (so3.quat_right, q)]:
        np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(f))(jnp.asarray(x))), f(x), rtol=1e-13, atol=1e-15)
    close(np.einsum("nij,nj->ni", both(so3.quat_left, q), p), so3.mul(q, p), atol=1e-15)
    close(np.einsum("nij,nj->ni", both(so3.quat_right, p), q), so3.mul(q, p), atol=1e-15)


def test_derivatives_at_zero_stay_finite_in_batches():
    z = jnp.zeros((2, 3))
    J = jax.jit(jax.jacfwd(so3.exp))(z)  # (2, 4, 2, 3)
    close(J[0, :, 0], np.vstack([np.zeros((1, 3)), 0.5 * np.eye(3)]), atol=1e-12)
    assert np.all(np.asarray(J[0, :, 1]) == 0)
    Jl = jax.jit(jax.jacfwd(so3.log))(so3.exp(z))
    close(Jl[1, :, 1], np.hstack([np.zeros((3, 1)), 2.0 * np.eye(3)]), atol=1e-12)
    for f in (so3.right_jacobian, so3.right_jacobian_inv, lambda p: so3.angle(so3.exp(p))):
        assert np.all(np.isfinite(np.asarray(jax.jit(jax.jacfwd(f))(z))))


# ------------------------------------------------------------------------ poses
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_compose_inverse_act_match_scipy(case):
    shape = case[0]
    A, B = poses(case, 0), poses(case, 1)
    rA, rB = to_scipy(A[..., 3:]), to_scipy(B[..., 3:])
    x = np.random.default_rng(6).normal(size=shape + (3,))
    fl = lambda a: a.reshape(-1, 3)  # noqa: E731
    close(both(pose.act, A, x), (rA.apply(fl(x)) + fl(A[..., :3])).reshape(x.shape), atol=1e-13)
    C = both(pose.compose, A, B)
    close(C[..., :3], (rA.apply(fl(B[..., :3])) + fl(A[..., :3])).reshape(x.shape), atol=1e-13)
    same_rotation(C[..., 3:], wxyz(rA * rB, shape), 1e-14)
    close(both(pose.camera_from_body, A, B), C, atol=0)
    I = both(pose.compose, A, both(pose.inverse, A))
    close(I[..., :3], 0.0, atol=1e-13)
    same_rotation(I[..., 3:], np.broadcast_to([1.0, 0, 0, 0], shape + (4,)), 1e-15)
    close(both(pose.act, pose.inverse(A), pose.act(A, x)), x, atol=1e-13)
    M = both(pose.to_matrix, A)
    close(M[..., :3, :3], rA.as_matrix().reshape(shape + (3, 3)), atol=1e-14)
    close(M[..., :3, 3], A[..., :3], atol=0)
    close(M[..., 3, :], np.broadcast_to([0.0, 0, 0, 1], shape + (4,)), atol=0)
    close(both(pose.make, A[..., :3], A[..., 3:]), A, atol=0)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_pose_plus_minus_roundtrip(case):
    shape = case[0]
    T = poses(case)
    d = np.concatenate([np.random.default_rng(7).normal(size=shape + (3,)), 0.9 * rotvecs(case, 3) / np.pi], -1)
    Tp = both(pose.plus, T, d)
    close(Tp[..., :3], T[..., :3] + d[..., :3], atol=1e-15)
    same_rotation(Tp[..., 3:], wxyz(to_scipy(T[..., 3:]) * Rotation.from_rotvec(d[..., 3:].reshape(-1, 3)), shape), 1e-14)
    close(both(pose.minus, Tp, T), d, atol=1e-12)


@pytest.mark.parametrize("case", CASES[-2:], ids=IDS[-2:])
def test_project_matches_scipy(case):
    shape = case[0]
    T_wc = poses(case)
    rng = np.random.default_rng(8)
    x_c = rng.normal(size=shape + (3,)) + [0.0, 0.0, 3.0]  # in front (z > 0)
    x_c[..., -1, 2] *= -1.0  # the last one behind the camera
    r = to_scipy(T_wc[..., 3:])
    x_w = (r.apply(x_c.reshape(-1, 3)) + T_wc[..., :3].reshape(-1, 3)).reshape(x_c.shape)
    uv, z = both(pose.project, T_wc, x_w)
    assert uv.shape == shape + (2,) and z.shape == shape
    close(z, x_c[..., 2], atol=1e-13)
    front = x_c[..., 2] > 0
    close(uv[front], x_c[front][:, :2] / x_c[front][:, 2:], atol=1e-13)
    assert np.all(np.isfinite(uv))
    # one camera, many points
    uv1, z1 = pose.project(T_wc.reshape(-1, 7)[0], x_w.reshape(-1, 3))
    close(z1[0], z.reshape(-1)[0], atol=0)


# ----------------------------------------------------------- arrays and jit
def test_mixed_inputs_give_jax_and_lists_numpy():
    q = quats(((), 0.4))
    assert isinstance(so3.mul(q, jnp.asarray(q)), jax.Array)
    assert isinstance(pose.act(jnp.asarray(poses(((), 0.4))), np.ones(3)), jax.Array)
    out = so3.rotate(list(q), [1.0, 2.0, 3.0])
    assert isinstance(out, np.ndarray) and out.shape == (3,)


def test_jit_of_batched_functions_equals_numpy():
    case = ((2, 3), None)
    phi, q, T, T2 = rotvecs(case), quats(case), poses(case), poses(case, 1)
    x = np.random.default_rng(9).normal(size=(2, 3, 3))
    for f, args in [(so3.exp, (phi,)), (so3.log, (q,)), (so3.to_matrix, (q,)), (so3.mul, (q, q[::-1])),
                    (so3.from_matrix, (so3.to_matrix(q),)), (so3.right_jacobian, (phi,)),
                    (pose.compose, (T, T2)), (pose.inverse, (T,)), (pose.act, (T, x)),
                    (pose.minus, (T, T2)), (pose.project, (T, x))]:
        got = jax.jit(f)(*(jnp.asarray(a) for a in args))
        for g, e in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(f(*args))):
            assert isinstance(g, jax.Array)
            np.testing.assert_allclose(np.asarray(g), e, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("call, message", [
    (lambda: so3.exp(np.zeros(4)), r"phi must have shape \(\.\.\., 3\), got \(4,\)"),
    (lambda: so3.mul(np.zeros(4), np.zeros((2, 3))), r"q2 must have shape \(\.\.\., 4\)"),
    (lambda: so3.from_matrix(np.zeros((2, 3))), r"R must have shape \(\.\.\., 3, 3\)"),
    (lambda: pose.compose(np.zeros(7), jnp.zeros(6)), r"T_bc must have shape \(\.\.\., 7\)"),
    (lambda: pose.project(np.zeros(7), np.zeros(2)), r"x_w must have shape \(\.\.\., 3\)"),
])
def test_wrong_shapes_raise_naming_the_argument(call, message):
    with pytest.raises(ValueError, match=message):
        call()
