"""How the Walker evaluates maps for a batch of one (numeric CasADi Functions through zero-copy buffers);
the Monte Carlo's compiled batch kernels are :class:`symascent.montecarlo.batch.BatchKernels`."""
from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np


class SingleKernels:
    """A batch of one: numeric callables (numpy in, numpy out) by map name; every map takes the scenario's
    parameter vector ``k`` as its last input (:mod:`symascent.closedloop.parameters`)."""
    B = 1

    def __init__(self, funcs: dict, d: np.ndarray, k: np.ndarray):
        self.f = funcs
        self.d = d
        self.k = np.asarray(k, float)

    def step(self, mode, Z, W, t, H):
        return self.step1(mode, Z[0], W[0], t, H[0])[None, :]

    def map(self, name, Z, t):
        return self.map1(name, Z[0], t)[None, :]

    def step1(self, mode, z, w, t, h):
        return self.f["step_" + mode](z, w, t, h, self.d, self.k)

    def map1(self, name, z, t):
        return self.f[name](z, t, self.k)

    def chain(self, stages, nmax: int):
        """A compiled chain of maps (:func:`symascent.io.cmap.chain`): stages ``(map name, inputs, advances)``,
        inputs as there, with ``"d"`` and ``"k"`` for the design and parameter vectors; None if a map is not
        a compiled kernel."""
        from symascent.io.cmap import chain
        out = []
        for name, inputs, adv in stages:
            f = getattr(self.f[name], "function", None)
            if f is None:
                return None
            sub = {"d": self.d, "k": self.k}
            out.append((f, [sub.get(x, x) if isinstance(x, str) else x for x in inputs], adv))
        return chain(out, nmax)

    def crossing(self, name, Z, p):
        return np.array([float(self.f[name](Z[0], p, self.k)[0])])

    def trigger1(self, name, z, t, p) -> float:
        return float(self.f[name](z, t, p, self.k)[0])

    def crossing1(self, name, z, p) -> float:
        return float(self.f[name](z, p, self.k)[0])

    def use(self, name, Z, t, p):
        """A measurement's use condition (z, t, p) → margin (1,)."""
        return np.array([float(self.f[name](Z[0], t, p, self.k)[0])])

    def update(self, name, Z, W, t, P, F):
        """A measurement update (z, w, t, P, force) → (z⁺, accepted, valid, used, passed): (Z⁺, accepted (1,),
        valid (1,), used (1, m), passed (1, m)).  P None: a zero filter covariance; F (1, m) the gate-recovery
        force."""
        P = np.zeros(self.f[name].P_shape) if P is None else P
        zn, acc, valid, used, passed = self.f[name](Z[0], W[0], t, P, F[0], self.k)
        return zn[None, :], acc, valid, used[None, :], passed[None, :]

    def update_gain(self, name, Z, W, t, P, H, F):
        """The nominal-gain update (z, w, t, P, H, force) → (z⁺, accepted, valid, used, passed) with the
        nominal's P̂⁻ and H."""
        zn, acc, valid, used, passed = self.f[name](Z[0], W[0], t, P, H, F[0], self.k)
        return zn[None, :], acc, valid, used[None, :], passed[None, :]

    def update_own(self, name, Z, W, t, P, F):
        """The same update with the sample's own filter covariance P (1, n, n): also returns its P̂⁺."""
        zn, acc, valid, used, passed = self.f[name](Z[0], W[0], t, P[0], F[0], self.k)
        (Pp,) = self.f["filter_" + name](Z[0], W[0], t, P[0], F[0], self.k)
        return zn[None, :], acc, valid, used[None, :], passed[None, :], Pp.reshape(P.shape[1:], order="F")[None]


_WRAPPED: dict = {}


def wrap_all(f):
    """Like :func:`wrap`, for a map with several outputs: numpy in, every output flat (a measurement update's
    (z⁺, accepted, valid, used, passed); ``.P_shape`` is the shape of its covariance input, the fourth)."""
    from symascent.io.compile import numpy_call
    ins = [f.sx_in(i) if f.is_a("SXFunction") else f.mx_in(i) for i in range(f.n_in())]
    call1 = numpy_call(ca.Function(f.name(), ins, [ca.densify(o) for o in f.call(ins)]))

    def call(*args):
        return tuple(o.ravel(order="F") for o in call1(*args))
    call.P_shape = f.size_in(3)
    call.function = f
    return call


def wrap(f):
    """numpy in, flat numpy out, through CasADi's zero-copy buffer (the same evaluation as ``f(*args)``).
    Built once per Function (memoised: the dense copy is a graph, not to be rebuilt on every flight)."""
    hit = _WRAPPED.get(id(f))
    if hit is not None and hit[0] is f:
        return hit[1]
    call = _wrap(f)
    _WRAPPED[id(f)] = (f, call)
    return call


def _wrap(f):
    from symascent.io.compile import numpy_call
    ins = [f.sx_in(i) if f.is_a("SXFunction") else f.mx_in(i) for i in range(f.n_in())]
    dense = ca.Function(f.name(), ins, [ca.densify(o) for o in f.call(ins)])
    call1 = numpy_call(dense)

    def call(*args):
        return call1(*args)[0].ravel(order="F")
    call.function = f                     # (the compiled kernel behind it, for a chain of calls)
    return call


class NumericMaps(Mapping):
    """Numeric callables (numpy in, numpy out) of a plan's maps by name: ``given`` ones as they are, the others
    wrapped from the plan's Functions on first use (a measurement's maps with all their outputs), so that a
    flight builds and wraps only what it evaluates."""

    def __init__(self, plan, given: Mapping | None = None):
        self.plan = plan
        self._f = dict(given._f) if isinstance(given, NumericMaps) else dict(given or {})   # (no wrapping here)
        self._multi = {m for me in plan.measurements for m in (me.map, "filter_" + me.map, "nominal_gain_" + me.map)}

    def __getitem__(self, name):
        if name not in self._f:
            f = self.plan.maps[name]
            self._f[name] = wrap_all(f) if name in self._multi else wrap(f)
        return self._f[name]

    def __contains__(self, name) -> bool:
        return name in self._f or name in self.plan.maps

    def __iter__(self):
        yield from list(self._f)
        yield from [k for k in self.plan.maps if k not in self._f]

    def __len__(self) -> int:
        return len(set(self._f) | set(self.plan.maps))
