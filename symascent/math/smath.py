"""The one numerics boundary of symascent.

Every model in :mod:`symascent.truth` and :mod:`symascent.fsw` does its arithmetic through this
module, so the same function evaluates on Python floats, numpy arrays and CasADi symbols (SX, MX) or
numeric matrices (DM).  Only this module knows which backend is in play.

Conventions: numpy vectors are 1-D arrays of shape ``(n,)``; CasADi vectors are column vectors
``(n, 1)``.  Matrices are ``(n, m)`` in both.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

_CA_TYPES = (ca.SX, ca.MX, ca.DM)


def is_casadi(*xs) -> bool:
    """True if any argument is a CasADi object (then the result must be CasADi too)."""
    return any(isinstance(x, _CA_TYPES) for x in xs)


def vec(*xs):
    """Stack scalars or vectors into one column vector."""
    if is_casadi(*xs):
        return ca.vertcat(*xs)
    return np.concatenate([np.atleast_1d(np.asarray(x, dtype=float)).ravel() for x in xs])


vertcat = vec


def hcat(*cols):
    """Matrix from column vectors."""
    if is_casadi(*cols):
        return ca.horzcat(*cols)
    return np.column_stack([np.asarray(c, dtype=float).ravel() for c in cols])


def mat(rows):
    """Matrix from a nested list of scalars (row major)."""
    flat = [x for row in rows for x in row]
    if is_casadi(*flat):
        return ca.vertcat(*[ca.horzcat(*row) for row in rows])
    return np.array(rows, dtype=float)


def _u(np_f, ca_f):
    def f(x):
        return ca_f(x) if is_casadi(x) else np_f(x)
    f.__name__ = np_f.__name__
    return f


sin = _u(np.sin, ca.sin)
cos = _u(np.cos, ca.cos)
tan = _u(np.tan, ca.tan)
asin = _u(np.arcsin, ca.asin)
acos = _u(np.arccos, ca.acos)
atan = _u(np.arctan, ca.atan)
sqrt = _u(np.sqrt, ca.sqrt)
exp = _u(np.exp, ca.exp)
log = _u(np.log, ca.log)
fabs = _u(np.abs, ca.fabs)
sign = _u(np.sign, ca.sign)


def atan2(y, x):
    return ca.atan2(y, x) if is_casadi(y, x) else np.arctan2(y, x)


def fmax(a, b):
    return ca.fmax(a, b) if is_casadi(a, b) else np.maximum(a, b)


def fmin(a, b):
    return ca.fmin(a, b) if is_casadi(a, b) else np.minimum(a, b)


def dot(a, b):
    return ca.dot(a, b) if is_casadi(a, b) else float(np.dot(a, b)) if np.ndim(a) == 1 else np.dot(a, b)


def cross(a, b):
    if is_casadi(a, b):
        return ca.cross(ca.vec(a), ca.vec(b))
    return np.cross(a, b)


def sumsq(a):
    return ca.sumsqr(a) if is_casadi(a) else float(np.dot(a, a))


def norm(a):
    return ca.norm_2(a) if is_casadi(a) else float(np.linalg.norm(a))


def unit(a):
    return a / norm(a)


def mtimes(*ms):
    if is_casadi(*ms):
        return ca.mtimes(list(ms)) if len(ms) > 2 else ca.mtimes(ms[0], ms[1])
    out = ms[0]
    for m in ms[1:]:
        out = out @ m
    return out


def T(m):
    """Transpose."""
    return m.T


def skew(a):
    """Skew-symmetric cross-product matrix [a×] of seed Eq. (3.24)."""
    return mat([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def diag(a):
    if is_casadi(a):
        return ca.diag(a)
    return np.diag(np.asarray(a, dtype=float))


def inv(a):
    """Inverse of a small square matrix (innovation covariances: 1×1 to 3×3)."""
    if is_casadi(a):
        return ca.inv(a)
    return np.linalg.inv(np.asarray(a, dtype=float))


def symm_lower(a):
    """The symmetric matrix of a square matrix's lower triangle (diagonal included): entry (i, j) and (j, i)
    are both a[max(i, j), min(i, j)] (for CasADi the same expression, so it is computed once)."""
    if is_casadi(a):
        return ca.densify(ca.tril2symm(ca.tril(a)))
    a = np.asarray(a, dtype=float)
    return np.tril(a) + np.tril(a, -1).T


def eye(n):
    return np.eye(n)


def zeros(n, like=None):
    if like is not None and is_casadi(like):
        return ca.DM.zeros(n, 1)
    return np.zeros(n)


def if_else(c, a, b):
    """Branch-free select; for CasADi the untaken branch's NaNs and their derivatives are masked."""
    if is_casadi(c, a, b):
        return ca.if_else(c, a, b)
    return np.where(c, a, b) if np.ndim(c) else (a if c else b)


def dense(x) -> np.ndarray:
    """Numeric value as a flat numpy array (from DM, numpy, float)."""
    if isinstance(x, ca.DM):
        return np.array(x.full()).ravel()
    return np.asarray(x, dtype=float).ravel()


def nonortho(g):
    """Non-orthogonal misalignment form Γ(γ) of seed Eq. (3.26), γ = (γ12, γ13, γ21, γ23, γ31, γ32)."""
    return mat([[0, -g[1], g[0]], [g[3], 0, -g[2]], [-g[5], g[4], 0]])


def rk4(f, x, t, h):
    """One classical Runge–Kutta step of ẋ = f(x, t) over [t, t + h] (numpy or CasADi)."""
    k1 = f(x, t)
    k2 = f(x + 0.5 * h * k1, t + 0.5 * h)
    k3 = f(x + 0.5 * h * k2, t + 0.5 * h)
    k4 = f(x + h * k3, t + h)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
