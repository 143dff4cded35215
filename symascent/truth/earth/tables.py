"""Gridded tables as CasADi interpolants (the one place here that builds CasADi Functions).

Method ``'linear'`` reproduces a DAVE-ML gridded table exactly (S-119 specifies linear
interpolation); its derivative exists everywhere except on the breakpoints, where it jumps.
Method ``'bspline'`` is CasADi's interpolating B-spline (degree min(3, n − 1) per axis): it passes
through every table point and is C², so Jacobians are continuous.  Inputs are clamped to the
table range (DAVE-ML ``extrapolate="neither"``).  A table evaluates on floats, numpy arrays
(vectorised through ``Function.map``), SX and MX.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from symascent.math import smath as sm


class Table:
    """Gridded table y(x1, …, xn) on breakpoints, clamped to its range, as a CasADi interpolant."""

    def __init__(self, name, breakpoints, values, method="linear"):
        self.breakpoints = [np.asarray(b, dtype=float) for b in breakpoints]
        shape = tuple(len(b) for b in self.breakpoints)
        vals = np.asarray(values, dtype=float).reshape(shape)   # row major, last index fastest
        self.values = vals
        self.method = method
        # CasADi wants column-major (first index fastest) flattened data
        opts = {}
        if method == "bspline":   # cubic where the grid allows it (needs ≥ 4 points), else lower
            opts["degree"] = [min(3, len(b) - 1) for b in self.breakpoints]
        self.fn = ca.interpolant(name, method, [list(b) for b in self.breakpoints],
                                 vals.ravel(order="F").tolist(), opts)

    @property
    def ndim(self):
        return len(self.breakpoints)

    def __call__(self, *x):
        xs = [sm.fmin(sm.fmax(xi, float(b[0])), float(b[-1])) for xi, b in zip(x, self.breakpoints)]
        if sm.is_casadi(*xs):
            return self.fn(sm.vec(*xs))
        shapes = np.broadcast(*[np.asarray(xi, dtype=float) for xi in xs]).shape
        if shapes == ():
            return float(self.fn(np.array(xs, dtype=float)))
        pts = np.vstack([np.broadcast_to(np.asarray(xi, dtype=float), shapes).ravel() for xi in xs])
        return np.asarray(self.fn.map(pts.shape[1])(pts)).reshape(shapes)
