"""Block-structured propagation of the deltas, ``J ← F J`` (seed eq. 78) and ``Σ`` (seed eq. 44).

:func:`~jaxvio.imu.preintegrate` and :func:`~jaxvio.imu.preintegrate_batch` share one implementation
(``_propagate``): the deltas, ``J`` and ``Σ`` are propagated as 3×3 blocks, without
forming F (15×15), G (15×18) or the 21-dim state in the scan.  Most blocks of F and G
are I or 0 (rows/columns ``[α, θ, β, b_a, b_g]``): with them, and with ``P_{θ b_a} = 0``,
``P_{b_a b_g} = 0``, ``P_{bb}`` diagonal, ``J_{θ b_a} = 0``, a step needs about 30 3×3
products instead of the dense ``A Σ Aᵀ`` (2·21³ multiply-adds).  The θ error is
carried in frame i (``δθ̃ = R_k δθ``), where f22 becomes I for ``jacobian="exact"``;
the accelerometer columns of G are rotations times scalars, so with the isotropic
sample noise of :class:`~jaxvio.imu.ImuNoise` they add multiples of I.  The correlated noise is
carried as the pending gyro columns of the last step instead of the 21-dim state.
Derivations: the comment block above ``_left_blocks``; the result equals the dense
``F Σ Fᵀ + G Q Gᵀ`` with F, G of :func:`~jaxvio.imu.midpoint_step` to round-off (measured ≤ 1e-14
relative, ``tests/test_imu_batch.py``).  The dense builders ``_jacobians_exact`` /
``_jacobians_first_order`` (:mod:`jaxvio.imu.midpoint`) stay as the reference and for
:func:`~jaxvio.imu.midpoint_step`.

All arrays in ``_propagate`` put the segment axis last (structure of arrays), so every
operation is a loop over contiguous segments (:mod:`jaxvio.imu.soa`); the batched driver is
:mod:`jaxvio.imu.batch`.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from .midpoint import _midpoint
from .soa import _at, _eye3, _hat, _mm, _mmT, _mTm, _right_jacobian, _take


def _sample_periods(dts, sample_period, xp=jnp):
    """Period ``Δt_k`` of each sample (K+1, *B): the mean of its adjacent intervals
    (``xp``: the array module, ``jnp`` or numpy)."""
    if sample_period is not None:
        return xp.full((dts.shape[0] + 1,) + dts.shape[1:], float(sample_period))
    left = xp.concatenate([dts[:1], dts])
    right = xp.concatenate([dts, dts[-1:]])
    return 0.5 * (left + right)


# The error state is propagated with the θ error expressed in frame i,
# δθ̃ = R_k δθ (T_k = diag(I, R_k, I, I, I)), so that the step matrices are
# F̃ = T_{k+1} F T_kᵀ and G̃ = T_{k+1} G; at the end P = T_K⁻¹ P̃ T_K⁻ᵀ and
# J = T_K⁻¹ J̃ (T_0 = I).  With R_{k+1} = R_k exp([φ]×), φ = ω δt, the blocks of seed
# eqs. 45-47 (as in midpoint's ``_jacobians_exact`` / ``_jacobians_first_order``) become,
# with ã_k = R_k â_k, ã_{k+1} = R_{k+1} â_{k+1}:
#
#     f̃22 = R_{k+1} f22 R_kᵀ          = I   ("exact"),  R_{k+1}(I − [ω]×δt)R_kᵀ ("first_order")
#     f̃25 = R_{k+1} f25               = −Ĵ,   Ĵ = R_{k+1} J_r δt  (J_r = I for "first_order")
#     f̃32 = f32 R_kᵀ                 = −½([ã_k]× + [ã_{k+1}]× f̃22) δt   (= −[a]× δt when f̃22 = I)
#     f̃34 = f34 = −½(R_k + R_{k+1}) δt,   f̃35 = f35 = ½ [ã_{k+1}]× Ĵ δt,   f̃1j = ½δt f̃3j
#     g̃22 = g̃24 = R_{k+1} g22 = ½ Ĵ,   g̃32 = g̃34 = g32 = −½ f̃35,   g̃12 = ½δt g̃32
#
# and the accelerometer columns g11, g13, g31, g33 are R_k or R_{k+1} times a scalar.
# Since the sample noise is isotropic (σ² I per axis, :class:`ImuNoise`) and R Rᵀ = I,
# those columns add scalar multiples of I to P.  The non-zero 3×3 blocks of P (bias
# rows: P_{θ b_a} = 0, P_{b_a b_g} = 0, P_{bb} = σ_b² t I) and of J (J_{θ b_a} = 0, bias
# rows = I, J_{αβ} = (t − t_0) I) are propagated as 3×3 products; nothing 15×15 is formed
# inside the scan.  The correlated propagation (:mod:`jaxvio.imu.noise`) keeps, instead of the
# 21-dim state, the "pending" gyro columns E = G_{k+1}[:, n_g] of the last step: the noise
# of sample k enters P once, with the gain U_k = F̃_k E_{k−1} + G̃_k[:, n_g,k] (and
# U_k = R_k·scalars for its accelerometer part), which is F Σ Fᵀ + G Q Gᵀ on the 21-dim
# state with the rows and columns of m_k eliminated.  The result equals the dense
# propagation to round-off (tests/test_imu_batch.py compares with F, G of
# :func:`~jaxvio.imu.midpoint.midpoint_step`).
#
# Materialisation.  XLA:CPU fuses a cheap elementwise producer into every consumer, and
# here most values feed several 3×3 products, which then recompute them (measured 2×
# slower in total).  ``mat`` divides by a runtime 1.0 (exact), which XLA treats as an
# expensive operation and therefore computes once and stores.


def _materializer(ref):
    """``mat`` (above): a division by ``ref / ref``, exactly 1 but not a constant for XLA."""
    one = ref / ref

    def mat(x):
        return x / one

    return mat


def _lm(Phi, X):
    """f̃22 X (``Phi is None`` means f̃22 = I)."""
    return X if Phi is None else _mm(Phi, X)


def _rmT(X, Phi):
    """X f̃22ᵀ."""
    return X if Phi is None else _mmT(X, Phi)


def _left_blocks(method, dt, aux, mat):
    """The blocks of F̃, G̃ listed above, for one step."""
    R0, R1, at0, at1 = aux["R0"], aux["R1"], aux["at0"], aux["at1"]
    A1 = mat(_hat(at1))
    if method == "exact":
        Jh = mat(_mm(R1, mat(_right_jacobian(aux["phi"], aux["ang"]))) * dt)
        Phi = None
        M = mat(-_hat(aux["a"]) * dt)
    else:
        Jh = mat(R1 * dt)
        Phi = mat(_mmT(_mm(R1, _eye3(dt) - _hat(aux["w"]) * dt), R0))
        M = mat(-0.5 * (_hat(at0) + _mm(A1, Phi)) * dt)
    L = mat(0.5 * dt * _mm(A1, Jh))
    return dict(Phi=Phi, Psi=mat(-Jh), M=M, N=mat(-0.5 * (R0 + R1) * dt), L=L, H=mat(0.5 * Jh), K=mat(-0.5 * L))


def _jac_step(J, b, h, dt, mat):
    """``J̃ ← F̃ J̃`` (seed eq. 78) on the non-trivial blocks ``tt tg vt va vg pt pv pa pg``
    (``pv`` is the scalar of J_{αβ} = (t − t_0) I; ``tt`` is None while it is I)."""
    Phi, M = b["Phi"], b["M"]
    tt = None if Phi is None else mat(_mm(Phi, J["tt"]))
    tg = mat(_lm(Phi, J["tg"]) + b["Psi"])
    vt = J["vt"] + (M if Phi is None else _mm(M, J["tt"]))
    va = J["va"] + b["N"]
    vg = J["vg"] + _mm(M, J["tg"]) + b["L"]
    return dict(tt=tt, tg=tg, vt=vt, va=va, vg=vg, pt=J["pt"] + h * (J["vt"] + vt), pv=J["pv"] + dt,
                pa=J["pa"] + h * (J["va"] + va), pg=J["pg"] + h * (J["vg"] + vg))


def _fpf(P, b, h, mat):
    """``F̃ P̃ F̃ᵀ`` (the covariance of seed eq. 44 without its noise) on the blocks of P̃.

    Blocks (row, column) ∈ p = α, t = θ, v = β, a = b_a, g = b_g, stored as pp pt vp pa pg
    tt vt tg vv va vg and the per-axis bias variances a, g; with T = F̃ P̃ and rows
    θ: f̃22, f̃25;  β: I, f̃32, f̃34, f̃35;  α: α + ½δt(β + β')."""
    Phi, Psi, M, N, L = b["Phi"], b["Psi"], b["M"], b["N"], b["L"]
    Ptt, Pvt, Ptg, Pvv, Pva, Pvg = P["tt"], P["vt"], P["tg"], P["vv"], P["va"], P["vg"]
    Ppp, Ppt, Pvp, Ppa, Ppg = P["pp"], P["pt"], P["vp"], P["pa"], P["pg"]
    da, dg = P["a"], P["g"]
    T = {}
    T["tt"] = mat(_lm(Phi, Ptt) + _mmT(Psi, Ptg))
    T["tg"] = mat(_lm(Phi, Ptg) + Psi * dg)
    T["vt"] = mat(Pvt + _mm(M, Ptt) + _mmT(L, Ptg))
    T["vv"] = mat(Pvv + _mmT(M, Pvt) + _mmT(N, Pva) + _mmT(L, Pvg))
    T["vp"] = mat(Pvp + _mmT(M, Ppt) + _mmT(N, Ppa) + _mmT(L, Ppg))
    T["va"] = mat(Pva + N * da)
    T["vg"] = mat(Pvg + _mm(M, Ptg) + L * dg)
    T["pt"] = mat(Ppt + h * (Pvt + T["vt"]))
    T["pp"] = mat(Ppp + h * (Pvp + T["vp"]))
    T["pa"] = mat(Ppa + h * (Pva + T["va"]))
    T["pg"] = mat(Ppg + h * (Pvg + T["vg"]))
    # P_pv = P_vpᵀ, as a product with I (a transpose inside the fused loop is slow)
    T["pv"] = mat(_mTm(Pvp, jnp.broadcast_to(_eye3(h), Pvp.shape)) + h * (Pvv + T["vv"]))
    out = dict(tg=T["tg"], va=T["va"], vg=T["vg"], pa=T["pa"], pg=T["pg"], a=da, g=dg)
    out["tt"] = _rmT(T["tt"], Phi) + _mmT(T["tg"], Psi)
    out["vt"] = _rmT(T["vt"], Phi) + _mmT(T["vg"], Psi)
    out["vv"] = mat(T["vv"] + _mmT(T["vt"], M) + _mmT(T["va"], N) + _mmT(T["vg"], L))
    out["pt"] = _rmT(T["pt"], Phi) + _mmT(T["pg"], Psi)
    out["vp"] = T["vp"] + h * (T["vv"] + out["vv"])
    pv = T["pv"] + _mmT(T["pt"], M) + _mmT(T["pa"], N) + _mmT(T["pg"], L)
    out["pp"] = T["pp"] + h * (T["pv"] + pv)
    return out


def _add_noise(P, W, u, va, vg):
    """``P̃ + W diag(va I₃, vg I₃) Wᵀ`` for one sample's noise (the ``G Q Gᵀ`` of seed eq. 44).

    Its accelerometer gain is ``R·(u_α, u_β)`` (no θ part), its gyro gain has the
    blocks ``W = {pg, tg, vg}``; ``va``, ``vg`` are the per-axis variances."""
    I = _eye3(va)
    out = dict(P)
    out["pp"] = P["pp"] + (va * u[0] * u[0]) * I + vg * _mmT(W["pg"], W["pg"])
    out["pt"] = P["pt"] + vg * _mmT(W["pg"], W["tg"])
    out["vp"] = P["vp"] + (va * u[1] * u[0]) * I + vg * _mmT(W["vg"], W["pg"])
    out["tt"] = P["tt"] + vg * _mmT(W["tg"], W["tg"])
    out["vt"] = P["vt"] + vg * _mmT(W["vg"], W["tg"])
    out["vv"] = P["vv"] + (va * u[1] * u[1]) * I + vg * _mmT(W["vg"], W["vg"])
    return out


def _gyro_columns(b, h):
    """g̃·2 = g̃·4 (the two samples' gyro columns of G̃): blocks pg, tg, vg."""
    return dict(pg=h * b["K"], tg=b["H"], vg=b["K"])


def _pack(tree):
    """Stack the leaves of a flat dict by shape, so that the scan carries a few arrays (each
    carried array costs a copy kernel per step on XLA:CPU).  Returns ``(arrays, spec)``."""
    groups, spec = {}, []
    for name in sorted(tree):
        v = tree[name]
        if v is None:
            spec.append((name, None, None))
            continue
        g = groups.setdefault(v.shape, [])
        spec.append((name, v.shape, len(g)))
        g.append(v)
    shapes = sorted(groups)
    return tuple(jnp.stack(groups[sh]) for sh in shapes), (tuple(shapes), tuple(spec))


def _unpack(arrays, spec):
    shapes, entries = spec
    by_shape = dict(zip(shapes, arrays))
    return {name: None if sh is None else by_shape[sh][i] for name, sh, i in entries}


def _flat(st, J, P, E):
    """The recursion's state as one flat dict of arrays (a pytree, ``None`` for an absent block)."""
    d = {"s_" + k: v for k, v in zip(_STATE_NAMES, st)}
    for pre, tree in (("J_", J), ("P_", P), ("E_", E)):
        d.update({pre + k: v for k, v in tree.items()})
    return d


def _unflat(d):
    st = tuple(d["s_" + k] for k in _STATE_NAMES)
    J, P, E = ({k[2:]: v for k, v in d.items() if k.startswith(pre)} for pre in ("J_", "P_", "E_"))
    return st, J, P, E


_STATE_NAMES = ("qw", "qv", "alpha", "beta", "R", "at")


def _start(acc0, b_a, method):
    """The recursion's state before the first step: identity deltas, ``J`` of the identity,
    ``P = 0``, no pending sample noise.  ``acc0`` (3, *B) the first accelerometer sample."""
    batch = b_a.shape[1:]
    z3 = jnp.zeros((3, 3) + batch)
    zs = jnp.zeros(batch)
    zv = jnp.zeros((3,) + batch)
    I3 = jnp.broadcast_to(_eye3(zs), (3, 3) + batch)
    state0 = (jnp.ones(batch), zv, zv, zv, I3, acc0 - b_a)  # qw, qv, α, β, R_k, R_k â_k
    J0 = dict(tt=None if method == "exact" else I3, tg=z3, vt=z3, va=z3, vg=z3, pt=z3, pv=zs, pa=z3, pg=z3)
    P0 = dict(pp=z3, pt=z3, vp=z3, pa=z3, pg=z3, tt=z3, vt=z3, tg=z3, vv=z3, va=z3, vg=z3, a=zs, g=zs)
    E0 = dict(pg=z3, tg=z3, vg=z3, dt=zs)
    return _flat(state0, J0, P0, E0)


def _steps(carry, t, acc, gyr, per, b_a, b_g, noise, method, propagation, n_steps, dynamic=False):
    """Run the recursion from ``carry`` over the K intervals of ``t`` (K+1, *B) (the first
    ``n_steps`` (*B) of them, or all with ``None``): one ``lax.scan``.  ``per`` (K+1, *B)
    the sample periods.  ``dynamic`` (one segment, ``n_steps`` a scalar): a loop of
    ``n_steps`` iterations instead, so the cost is that of the samples, not of the
    capacity.  Returns the state after the last step."""
    K = t.shape[0] - 1
    dts = t[1:] - t[:-1]
    mat = _materializer(dts.reshape(-1)[0])
    correlated = propagation == "correlated"
    packed0, spec = _pack(carry)

    def body(packed, k):
        st, J, P, E = _unflat(_unpack(packed, spec))
        qw, qv, alpha, beta, R0, at0 = st
        dt = _take(dts, k)
        h = 0.5 * dt
        (qw1, qv1, alpha1, beta1), aux = _midpoint(qw, qv, alpha, beta, b_a, b_g, _take(acc, k), _take(gyr, k),
                                                   _take(acc, k + 1), _take(gyr, k + 1), dt, R0, at0, mat)
        b = _left_blocks(method, dt, aux, mat)
        Jn = _jac_step(J, b, h, dt, mat)
        Pn = _fpf(P, b, h, mat)
        wa, wg = noise._bias_scalars(dt)
        Pn["a"] = P["a"] + wa * dt * dt  # G_b Q_b G_bᵀ, G_b = I δt
        Pn["g"] = P["g"] + wg * dt * dt
        va, vg = noise._sample_scalars(_take(per, k))
        if correlated:
            # sample k: acc gain R_k (u_α, u_β), gyro gain U = F̃ E + g̃·2
            hp = 0.5 * E["dt"]
            u_v = hp + h
            u_p = hp * hp + h * (hp + u_v)
            U = dict(tg=mat(_lm(b["Phi"], E["tg"]) + b["H"]), vg=mat(E["vg"] + _mm(b["M"], E["tg"]) + b["K"]))
            U["pg"] = mat(E["pg"] + h * (E["vg"] + U["vg"]))
            Pn = _add_noise(Pn, U, (u_p, u_v), va, vg)
            En = dict(_gyro_columns(b, h), dt=dt)
        else:
            G = _gyro_columns(b, h)
            va1, vg1 = noise._sample_scalars(_take(per, k + 1))
            Pn = _add_noise(Pn, G, (h * h, h), va, vg)
            Pn = _add_noise(Pn, G, (h * h, h), va1, vg1)
            En = E
        new = ((qw1, qv1, alpha1, beta1, aux["R1"], aux["at1"]), Jn, Pn, En)
        new_packed, _ = _pack(_flat(*new))
        if n_steps is not None and not dynamic:
            ok = k < n_steps
            new_packed = tuple(jnp.where(ok, u_, v_) for u_, v_ in zip(new_packed, packed))
        return new_packed, None

    if dynamic:
        packed = lax.fori_loop(0, n_steps, lambda k, p: body(p, k)[0], packed0)
    else:
        packed, _ = lax.scan(body, packed0, jnp.arange(K))
    return _unpack(packed, spec)


def _finish(carry, per_last, noise, method, propagation):
    """The deltas, ``J`` (15×15) and ``P`` (15×15) from the recursion's final state;
    ``per_last`` (*B) the period of the segment's last sample (whose noise is still
    pending in the correlated model)."""
    (qw, qv, alpha, beta, RK, _), J, P, E = _unflat(carry)
    batch = qw.shape
    mat = _materializer(per_last)
    if propagation == "correlated":  # the last sample's noise, still pending
        hp = 0.5 * E["dt"]
        P = _add_noise(P, E, (hp * hp, hp), *noise._sample_scalars(per_last))
    # back to the right-perturbed θ (comment above _lm): θ rows and columns times R_Kᵀ
    T = lambda a: jnp.swapaxes(a, 0, 1)  # noqa: E731  (outside the loop)
    Jtt = T(RK) if J["tt"] is None else mat(_mTm(RK, J["tt"]))
    Jtg = mat(_mTm(RK, J["tg"]))
    Ptt = mat(_mm(mat(_mTm(RK, P["tt"])), RK))
    Ptt, Pvv, Ppp = (mat(0.5 * (x + T(x))) for x in (Ptt, P["vv"], P["pp"]))
    Pvt, Ppt, Ptg = mat(_mm(P["vt"], RK)), mat(_mm(P["pt"], RK)), mat(_mTm(RK, P["tg"]))
    Pvp, Ppa, Ppg, Pva, Pvg = P["vp"], P["pa"], P["pg"], P["va"], P["vg"]
    zero = jnp.zeros((3, 3) + batch)
    eye = jnp.broadcast_to(_eye3(jnp.zeros(batch)), (3, 3) + batch)

    def blocks(rows):
        return jnp.concatenate([jnp.concatenate(r, axis=1) for r in rows], axis=0)

    jac = blocks([
        [eye, J["pt"], eye * J["pv"], J["pa"], J["pg"]],
        [zero, Jtt, zero, zero, Jtg],
        [zero, J["vt"], eye, J["va"], J["vg"]],
        [zero, zero, zero, eye, zero],
        [zero, zero, zero, zero, eye],
    ])
    cov = blocks([
        [Ppp, Ppt, T(Pvp), Ppa, Ppg],
        [T(Ppt), Ptt, T(Pvt), zero, Ptg],
        [Pvp, Pvt, Pvv, Pva, Pvg],
        [T(Ppa), zero, T(Pva), eye * P["a"], zero],
        [T(Ppg), T(Ptg), T(Pvg), zero, eye * P["g"]],
    ])
    return dict(alpha=alpha, q=jnp.concatenate([qw[None], qv]), beta=beta, jacobian=jac, covariance=cov)


def _propagate(t, acc, gyr, b_a, b_g, noise, method, propagation, sample_period, n_steps, dynamic=False):
    """Midpoint preintegration with block-structured J and P, on structure-of-arrays data.

    ``t`` (K+1, *B), ``acc``, ``gyr`` (K+1, 3, *B), ``b_a``, ``b_g`` (3, *B); ``n_steps``
    (*B) integers or ``None`` (all K intervals); ``dynamic``: see :func:`_steps`.  Returns
    a dict of ``alpha``, ``q``, ``beta`` (·, *B), ``jacobian``, ``covariance``
    (15, 15, *B), ``dt``, ``max_gap`` (*B).
    """
    batch = t.shape[1:]
    K = t.shape[0] - 1
    dts = t[1:] - t[:-1]
    per = _sample_periods(dts, sample_period)
    carry = _steps(_start(acc[0], b_a, method), t, acc, gyr, per, b_a, b_g, noise, method, propagation, n_steps,
                   dynamic)
    last = jnp.full(batch, K) if n_steps is None else n_steps
    out = _finish(carry, _at(per, last), noise, method, propagation)
    valid = jnp.arange(K).reshape((K,) + (1,) * len(batch)) < last
    out.update(dt=_at(t, last) - t[0], max_gap=jnp.max(jnp.where(valid, dts, 0.0), axis=0))
    return out

