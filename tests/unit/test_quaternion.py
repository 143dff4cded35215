"""The quaternion convention of :mod:`symascent.quaternion` (Rose 2012, Eq. 3.6, App. A/B.2).

* storage [v; s], q_a^b = [-u sin(θ/2), cos(θ/2)] for b rotated by +θ about u,
* natural-order products T(p ⊗ q) = T(p) T(q),
* kinematics q̇ = −½ [ω; 0] ⊗ q  ⇔  Ṫ_i^b = −[ω_b×] T_i^b,
* small rotations T(qexp(δθ)) ≈ I − [δθ×],
and the same functions on numpy and CasADi, plus the layout retraction.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from symascent.math import quaternion as qt

RNG = np.random.default_rng(20120501)


def rand_unit_q(rng=RNG):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def rand_axis(rng=RNG):
    u = rng.normal(size=3)
    return u / np.linalg.norm(u)


def skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def frame_rotation(u, th):
    """Coordinate transformation a→b of a frame b rotated by +θ about u (u in a coordinates):
    x_b = (cos θ I + (1 − cos θ) u uᵀ − sin θ [u×]) x_a."""
    return np.cos(th) * np.eye(3) + (1 - np.cos(th)) * np.outer(u, u) - np.sin(th) * skew(u)


def D(x):
    return np.asarray(x, dtype=float).ravel() if not isinstance(x, ca.DM) else np.array(x.full()).ravel()


def M(x):
    return np.array(x.full()) if isinstance(x, ca.DM) else np.asarray(x, dtype=float)


# -- (a) composition order -------------------------------------------------------------------------

def test_composition_natural_order():
    for _ in range(50):
        p, q = rand_unit_q(), rand_unit_q()
        np.testing.assert_allclose(qt.qdcm(qt.qmul(p, q)), qt.qdcm(p) @ qt.qdcm(q), atol=1e-14)


def test_qdcm_is_rotation_and_inverse_is_transpose():
    for _ in range(20):
        q = rand_unit_q()
        T = qt.qdcm(q)
        np.testing.assert_allclose(T @ T.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(T) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(qt.qdcm(qt.qinv(q)), T.T, atol=1e-14)
        np.testing.assert_allclose(qt.qmul(q, qt.qinv(q)), [0, 0, 0, 1], atol=1e-15)


def test_qmul_associative():
    p, q, r = rand_unit_q(), rand_unit_q(), rand_unit_q()
    np.testing.assert_allclose(qt.qmul(qt.qmul(p, q), r), qt.qmul(p, qt.qmul(q, r)), atol=1e-15)


# -- (b) sign of the vector part: q_a^b = [-u sin(θ/2), cos(θ/2)] --------------------------------

def test_rotation_about_z_matches_seed_A1():
    th = np.radians(30.0)
    c, s = np.cos(th), np.sin(th)
    q = np.array([0.0, 0.0, -np.sin(th / 2), np.cos(th / 2)])
    expected = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # seed Eq. (A.1) form
    np.testing.assert_allclose(qt.qdcm(q), expected, atol=1e-15)
    np.testing.assert_allclose(qt.qrot_axis(np.array([0.0, 0.0, 1.0]), th), q, atol=1e-15)
    np.testing.assert_allclose(qt.qexp(th * np.array([0.0, 0.0, 1.0])), q, atol=1e-15)


def test_rotation_about_random_axis_is_frame_rotation():
    for _ in range(30):
        u, th = rand_axis(), RNG.uniform(-np.pi, np.pi)
        q = np.concatenate([-u * np.sin(th / 2), [np.cos(th / 2)]])
        T = frame_rotation(u, th)
        np.testing.assert_allclose(qt.qdcm(q), T, atol=1e-14)
        np.testing.assert_allclose(qt.qdcm(qt.qrot_axis(u, th)), T, atol=1e-14)
        np.testing.assert_allclose(qt.qdcm(qt.qexp(th * u)), T, atol=1e-14)
        # the axis is fixed and a vector along the rotated b1 axis has a-coordinates T[0, :]
        np.testing.assert_allclose(T @ u, u, atol=1e-14)


# -- (c) kinematics ---------------------------------------------------------------------------------

def _omega(t):
    return np.array([0.3 * np.sin(0.7 * t) + 0.1, -0.2 + 0.05 * t, 0.4 * np.cos(1.3 * t)])


def _rk4_q(q, t0, t1, n):
    h = (t1 - t0) / n
    t = t0
    for _ in range(n):
        k1 = qt.qrate(q, _omega(t))
        k2 = qt.qrate(q + 0.5 * h * k1, _omega(t + 0.5 * h))
        k3 = qt.qrate(q + 0.5 * h * k2, _omega(t + 0.5 * h))
        k4 = qt.qrate(q + h * k3, _omega(t + h))
        q = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    return q


def test_kinematics_dcm_rate():
    """Finite difference of T(q(t)) with q integrated by qrate equals −[ω_b×] T_i^b."""
    q0 = rand_unit_q()
    t, dt = 2.0, 1e-3
    q_c = _rk4_q(q0, 0.0, t, 2000)
    q_p = _rk4_q(q_c, t, t + dt, 10)
    q_m = _rk4_q(q_c, t, t - dt, 10)
    Tdot_fd = (qt.qdcm(q_p) - qt.qdcm(q_m)) / (2 * dt)
    Tdot = -skew(_omega(t)) @ qt.qdcm(q_c)
    # central difference error O(dt² |ω|³) ~ 1e-7
    np.testing.assert_allclose(Tdot_fd, Tdot, atol=1e-6)
    assert np.linalg.norm(Tdot) > 0.1  # not trivially zero
    # and the opposite sign is clearly rejected
    assert np.linalg.norm(Tdot_fd + Tdot) > 0.1


def test_kinematics_constant_rate_is_exponential():
    """With constant ω_b, q(t) = qexp(ω t) ⊗ q0 (body rotates by +|ω|t about ω)."""
    w = np.array([0.2, -0.1, 0.3])
    q0 = rand_unit_q()
    q = q0.copy()
    h, n = 0.01, 500
    for _ in range(n):
        k1 = qt.qrate(q, w)
        k2 = qt.qrate(q + 0.5 * h * k1, w)
        k3 = qt.qrate(q + 0.5 * h * k2, w)
        k4 = qt.qrate(q + h * k3, w)
        q = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(q, qt.qmul(qt.qexp(w * h * n), q0), atol=1e-12)


# -- (d) small rotations ----------------------------------------------------------------------------

def test_small_rotation_sign():
    d = rand_axis() * 1e-2
    errs = []
    for k in range(4):
        dth = d / 2 ** k
        E = qt.qdcm(qt.qexp(dth)) - (np.eye(3) - skew(dth))
        errs.append(np.linalg.norm(E))
        assert errs[-1] <= np.dot(dth, dth)  # O(|δθ|²) with constant ≤ 1 (exact: |δθ|²/2 terms)
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=1e-3)
    # the opposite sign would be first order
    dth = d
    assert np.linalg.norm(qt.qdcm(qt.qexp(dth)) - (np.eye(3) + skew(dth))) > 1.9 * np.linalg.norm(dth)


def test_small_rotation_quaternion():
    dth = np.array([1e-4, -2e-4, 3e-4])
    np.testing.assert_allclose(qt.qexp(dth), np.concatenate([-dth / 2, [1.0]]), atol=1e-11)


# -- (e) log/exp and DCM → quaternion ---------------------------------------------------------------

def _theta_samples():
    out = []
    for mag in [0.0, 1e-14, 1e-12, 1e-10, 3e-9, 1e-8, 1.5e-8, 1e-7, 1e-4, 0.1, 1.0, 2.0, 3.0,
                np.pi - 1e-3, np.pi - 1e-6]:
        for _ in range(3):
            out.append(mag * rand_axis())
    for _ in range(30):
        out.append(RNG.uniform(0, np.pi) * rand_axis())
    return out


@pytest.mark.parametrize("theta", _theta_samples())
def test_qlog_inverts_qexp(theta):
    q = qt.qexp(theta)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
    back = qt.qlog(q)
    np.testing.assert_allclose(back, theta, rtol=1e-9, atol=1e-15)


def test_qlog_of_negated_quaternion_is_same_rotation():
    for _ in range(10):
        th = RNG.uniform(0, 3.0) * rand_axis()
        np.testing.assert_allclose(qt.qlog(-qt.qexp(th)), th, rtol=1e-12, atol=1e-15)


def _q_with_largest(k, rng=RNG):
    q = rng.uniform(-0.4, 0.4, size=4)
    q[k] = rng.choice([-1.0, 1.0]) * rng.uniform(0.75, 1.0)
    q /= np.linalg.norm(q)
    assert np.argmax(np.abs(q)) == k
    return q


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_dcm_to_q_roundtrip_each_pivot(k):
    for _ in range(20):
        q = _q_with_largest(k)
        r = np.asarray(qt.dcm_to_q(qt.qdcm(q)), dtype=float)
        sign = 1.0 if np.dot(r, q) >= 0 else -1.0
        np.testing.assert_allclose(sign * r, q, atol=1e-14)
        # documented sign: the largest-magnitude component is positive
        assert r[np.argmax(np.abs(r))] > 0


def test_dcm_to_q_random_and_special():
    qs = [rand_unit_q() for _ in range(100)]
    qs += [np.array(v, float) for v in ([0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                        [0.5, 0.5, 0.5, 0.5], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])]
    for q in qs:
        r = np.asarray(qt.dcm_to_q(qt.qdcm(q)), dtype=float)
        assert min(np.linalg.norm(r - q), np.linalg.norm(r + q)) < 1e-14
        np.testing.assert_allclose(qt.qdcm(r), qt.qdcm(q), atol=1e-14)


def test_qalign():
    q = rand_unit_q()
    np.testing.assert_allclose(qt.qalign(-q, q), q)
    np.testing.assert_allclose(qt.qalign(q, q), q)


# -- (f) CasADi inputs ------------------------------------------------------------------------------

def _cases():
    out = []
    for _ in range(5):
        out.append((rand_unit_q(), rand_unit_q(), RNG.uniform(0, 3) * rand_axis(), RNG.normal(size=3)))
    out.append((np.array([0, 0, 0, 1.0]), rand_unit_q(), np.array([1e-10, -2e-10, 0.0]), RNG.normal(size=3)))
    return out


@pytest.mark.parametrize("case", _cases())
def test_casadi_dm_matches_numpy(case):
    p, q, th, w = case
    P, Q, TH, W = (ca.DM(x) for x in (p, q, th, w))
    np.testing.assert_allclose(D(qt.qmul(P, Q)), qt.qmul(p, q), atol=1e-15)
    np.testing.assert_allclose(D(qt.qinv(P)), qt.qinv(p), atol=1e-15)
    np.testing.assert_allclose(M(qt.qdcm(P)), qt.qdcm(p), atol=1e-15)
    np.testing.assert_allclose(D(qt.qexp(TH)), qt.qexp(th), atol=1e-15)
    np.testing.assert_allclose(D(qt.qlog(P)), qt.qlog(p), atol=1e-14)
    np.testing.assert_allclose(D(qt.qrate(Q, W)), qt.qrate(q, w), atol=1e-15)
    np.testing.assert_allclose(D(qt.dcm_to_q(ca.DM(qt.qdcm(p)))), qt.dcm_to_q(qt.qdcm(p)), atol=1e-15)
    np.testing.assert_allclose(D(qt.qrot_axis(ca.DM(w / np.linalg.norm(w)), ca.DM(0.7))),
                               qt.qrot_axis(w / np.linalg.norm(w), 0.7), atol=1e-15)


@pytest.mark.parametrize("case", _cases())
def test_casadi_sx_matches_numpy(case):
    p, q, th, w = case
    P, Q = ca.SX.sym("p", 4), ca.SX.sym("q", 4)
    TH, W = ca.SX.sym("th", 3), ca.SX.sym("w", 3)
    Tm = ca.SX.sym("T", 3, 3)
    f = ca.Function("f", [P, Q, TH, W, Tm],
                    [qt.qmul(P, Q), qt.qdcm(P), qt.qexp(TH), qt.qlog(P), qt.qrate(Q, W), qt.dcm_to_q(Tm),
                     qt.qalign(P, Q)])
    out = f(p, q, th, w, qt.qdcm(p))
    np.testing.assert_allclose(D(out[0]), qt.qmul(p, q), atol=1e-15)
    np.testing.assert_allclose(M(out[1]), qt.qdcm(p), atol=1e-15)
    np.testing.assert_allclose(D(out[2]), qt.qexp(th), atol=1e-15)
    np.testing.assert_allclose(D(out[3]), qt.qlog(p), atol=1e-14)
    np.testing.assert_allclose(D(out[4]), qt.qrate(q, w), atol=1e-15)
    np.testing.assert_allclose(D(out[5]), qt.dcm_to_q(qt.qdcm(p)), atol=1e-15)
    np.testing.assert_allclose(D(out[6]), qt.qalign(p, q), atol=1e-15)


def test_casadi_derivatives_finite_at_identity():
    """qexp/qlog are smooth at the identity: their Jacobians there are −½I and −2I (series branch)."""
    th = ca.SX.sym("th", 3)
    q = ca.SX.sym("q", 4)
    Je = ca.Function("Je", [th], [ca.jacobian(qt.qexp(th), th)])(np.zeros(3))
    Jl = ca.Function("Jl", [q], [ca.jacobian(qt.qlog(q), q)])(np.array([0, 0, 0, 1.0]))
    np.testing.assert_allclose(M(Je)[:3], -0.5 * np.eye(3), atol=1e-15)
    np.testing.assert_allclose(M(Je)[3], 0.0, atol=1e-15)
    np.testing.assert_allclose(M(Jl)[:, :3], -2.0 * np.eye(3), atol=1e-15)
    assert np.all(np.isfinite(M(Jl)))


# -- (g) layout retract / local ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def z_nominal():
    from symascent.closedloop.assembly import ClosedLoop
    from symascent.config import scenario as config
    cl = ClosedLoop(config.load("baseline"))
    return cl.initial_state()


def test_retract_local_inverse(z_nominal):
    from symascent.closedloop.assembly import STATE
    z = z_nominal
    assert z.shape == (STATE.n,)
    quats = [b.name for b in STATE.blocks if b.kind == "quat"]
    assert set(quats) == {"q_ib", "qh_ib", "qhold_ib"}
    for n in quats:
        assert np.linalg.norm(z[STATE.slice(n)]) == pytest.approx(1.0, abs=1e-14)
    for scale in (1e-9, 1e-3, 1.0):
        dz = scale * RNG.normal(size=STATE.nt)
        for n in quats:  # keep rotations inside the injectivity radius |δθ| < π
            t = STATE.tslice(n)
            dz[t] = dz[t] / max(1.0, np.linalg.norm(dz[t]) / 2.5)
        z2 = np.asarray(STATE.retract(z, dz), dtype=float)
        for n in quats:
            assert np.linalg.norm(z2[STATE.slice(n)]) == pytest.approx(1.0, abs=1e-14)
        back = np.asarray(STATE.local(z2, z), dtype=float)
        # atol: vector blocks of size ~1.7e6 m lose ~4e-10 to rounding in (z + δz) − z
        np.testing.assert_allclose(back, dz, rtol=1e-9, atol=1e-9)
        # batch version agrees
        np.testing.assert_allclose(STATE.local_batch(z2[None, :], z)[0], back, atol=1e-9)
        # and the other way round: retract(z, local(z2, z)) == z2
        np.testing.assert_allclose(np.asarray(STATE.retract(z, back), dtype=float), z2, atol=1e-9)


def test_retract_is_body_side(z_nominal):
    """A tangent δθ on q_ib rotates the body frame: T(q ⊕ δθ) = T(qexp(δθ)) T(q) ≈ (I − [δθ×]) T(q)."""
    from symascent.closedloop.assembly import STATE
    z = z_nominal
    dz = np.zeros(STATE.nt)
    dth = np.array([1e-3, -2e-3, 5e-4])
    dz[STATE.tslice("q_ib")] = dth
    z2 = np.asarray(STATE.retract(z, dz), dtype=float)
    T0 = qt.qdcm(z[STATE.slice("q_ib")])
    T1 = qt.qdcm(z2[STATE.slice("q_ib")])
    np.testing.assert_allclose(T1, frame_rotation(dth / np.linalg.norm(dth), np.linalg.norm(dth)) @ T0,
                               atol=1e-14)
    np.testing.assert_allclose(T1, (np.eye(3) - skew(dth)) @ T0, atol=1e-5)


def test_retract_local_symbolic(z_nominal):
    """retract/local build as CasADi SX and agree with numpy."""
    from symascent.closedloop.assembly import STATE
    zs, dzs = ca.SX.sym("z", STATE.n), ca.SX.sym("dz", STATE.nt)
    f = ca.Function("f", [zs, dzs], [STATE.local(STATE.retract(zs, dzs), zs)])
    dz = 1e-2 * RNG.normal(size=STATE.nt)
    np.testing.assert_allclose(D(f(z_nominal, dz)), dz, rtol=1e-9, atol=1e-9)
