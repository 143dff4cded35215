"""Exact linearisation of the closed-loop map by automatic differentiation (no hand partials).

For each operation of a flight (a step of a mode, or an event map) this builds a CasADi Function
returning the nominal next state and the tangent-space Jacobians

    A = ∂ [F(z̄ ⊕ δz, w̄ + δw) ⊖ F(z̄, w̄)] / ∂δz,      B = ∂ [...] / ∂δw        at δ = 0,

so attitude enters through its 3-vector rotation error (design note §1, principle 2).  Also the
derivatives needed by the event-trigger shaping: ∂/∂h of a step (the state rate), ∂/∂t of the
event map, and ∂Ψ/∂δz.
"""
from __future__ import annotations

from functools import cached_property

import casadi as ca

from symascent.closedloop.assembly import MODES, NOISE, SOURCES, STATE, ClosedLoop

#: the derived Functions (step, map, update and trigger Jacobians, the rates, the initial map's Jacobian) by
#: what they derive from (the hashes of their source maps): values are inputs, so every scenario of one
#: structure in a process (a sweep, a design loop) builds each graph once
_DERIVED: dict = {}


def _shared(key: tuple, build):
    """The derived Function ``build()`` for ``key``, built once per process."""
    from symascent.io.compile import function_hash
    key = tuple(function_hash(x) if isinstance(x, ca.Function) else x for x in key)
    if key not in _DERIVED:
        _DERIVED[key] = build()
    return _DERIVED[key]


def _deriving_code() -> str:
    """Hash of the code a derived kernel's graph comes from (this module, the layout's retraction, the
    quaternions, smath): part of its cache link's key (a change of this code relinks them, no compile)."""
    import sys

    from symascent.io.compile import source_hash
    from symascent.math import layout, quaternion, smath
    return source_hash(sys.modules[__name__], layout, quaternion, smath)


class Linearization:
    """Jacobian Functions of one closed-loop model.  Construction stores; properties build lazily."""

    def __init__(self, cl: ClosedLoop):
        self.cl = cl

    @cached_property
    def _sym(self):
        return dict(z=ca.SX.sym("z", STATE.n), dz=ca.SX.sym("dz", STATE.nt), w=ca.SX.sym("w", NOISE.n),
                    t=ca.SX.sym("t"), h=ca.SX.sym("h"), d=ca.SX.sym("d", 2), s=ca.SX.sym("s", SOURCES.n),
                    k=ca.SX.sym("k", self.cl.params.n))

    def _k_of(self, f: ca.Function) -> ca.SX:
        """The parameter symbol for a map's last input ``k`` (the closed loop's, or one of the map's own size)."""
        n = f.size1_in(f.n_in() - 1)
        return self._sym["k"] if n == self.cl.params.n else ca.SX.sym("k", n)

    def _zero(self, expr, var):
        return ca.substitute(expr, var, ca.DM.zeros(var.shape))

    def step_jacobian(self, mode: str) -> ca.Function:
        """(z_next, A, B) of a step of ``mode`` (dense outputs); inputs (z, w, t, h, d, k)."""
        return self._step_jac[mode][0]

    def sparse_step_jacobian(self, mode: str) -> ca.Function:
        """:meth:`step_jacobian` with A and B in their structural sparsity (what the compiled kernels of the
        engine write: ~12 % of A's entries; the others are zero for every state)."""
        return self._step_jac[mode][1]

    @cached_property
    def _step_jac(self) -> dict:
        return {m: _shared(("step", m, self.cl.step_function(m)), lambda m=m: self._build_step_jacobian(m))
                for m in MODES}

    def _build_step_jacobian(self, m: str) -> tuple:
        """(dense, sparse) Functions of :meth:`step_jacobian` of mode ``m``."""
        S = self._sym
        z, dz, w, t, h, d, k = S["z"], S["dz"], S["w"], S["t"], S["h"], S["d"], S["k"]
        dw = ca.SX.sym("dw", NOISE.n)
        zref = ca.SX.sym("zref", STATE.n)
        F = self.cl.step_function(m)
        zn = F(z, w, t, h, d, k)
        g = STATE.local(F(STATE.retract(z, dz), w + dw, t, h, d, k), zref)
        at0 = lambda e: ca.substitute(self._zero(self._zero(e, dz), dw), zref, zn)
        A, B = at0(ca.jacobian(g, dz)), at0(ca.jacobian(g, dw))
        names = (["z", "w", "t", "h", "d", "k"], ["z_next", "A", "B"])
        return (ca.Function(f"jac_step_{m}", [z, w, t, h, d, k], [zn, ca.densify(A), ca.densify(B)], *names),
                ca.Function(f"jacs_step_{m}", [z, w, t, h, d, k], [zn, A, B], *names))

    def compiled_step_jacobians(self, call_maps: dict | None = None) -> dict:
        """mode → the compiled step-Jacobian kernel, and with ``call_maps`` (name → discrete map E(z, t, k) of a
        periodic guidance call) also ``"call:<name>"`` → its compiled :meth:`map_jacobian` (a call runs every
        step, so its Jacobian is worth compiling too).  A warm cache loads each kernel without building its
        graph: it is keyed by the hash of the map it derives from and the source of the code that derives it
        (this module, the layout's retraction, the quaternions), :func:`symascent.io.compile.compile_derived_many`;
        missing ones are compiled together."""
        from symascent.io.compile import compile_derived_many, function_hash
        code = _deriving_code()
        specs = {m: (f"jacs_step_{m}", [function_hash(self.cl.step_function(m)), code],
                     lambda m=m: self.sparse_step_jacobian(m)) for m in MODES}
        specs.update({f"call:{n}": (f"jacs_{n}", [function_hash(E), code],
                                    lambda n=n, E=E: self.map_jacobian(n, E, sparse=True))
                      for n, E in (call_maps or {}).items()})
        return dict(zip(specs, compile_derived_many(list(specs.values()))))

    def compiled(self, kind: str, name: str = "", f: ca.Function | None = None) -> ca.Function:
        """One of :meth:`compiled_many`."""
        return self.compiled_many([(kind, name, f)])[0]

    def compiled_many(self, requests: list) -> list:
        """A derived Function LinCov evaluates a few times a flight, compiled (at
        :data:`~symascent.io.compile.ONCE_FLAGS`) and loaded by a link keyed by what it derives from, so that a
        warm process does not build its graph: ``"map"`` the dense :meth:`map_jacobian` of map ``f`` named
        ``name`` (a jump, an event's jump), ``"trigger"`` the :meth:`trigger_gradient` of trigger ``f``,
        ``"rate"`` :attr:`rate`, ``"initial"`` :attr:`initial`; ``requests`` lists ``(kind, name, f)``, the
        missing ones are compiled together.  The same numbers as the virtual machine's."""
        from symascent.io.compile import ONCE_FLAGS, compile_derived_many, function_hash
        keys, specs = [], {}
        for kind, name, f in requests:
            if kind == "map":
                spec = (f"jac_{name}", [function_hash(f)], lambda name=name, f=f: self.map_jacobian(name, f))
            elif kind == "trigger":
                spec = (f"grad_{name}", [function_hash(f)], lambda name=name, f=f: self.trigger_gradient(name, f))
            elif kind == "rate":
                spec = ("rate", [function_hash(self.cl.step_function(m)) for m in MODES], lambda: self.rate)
            elif kind == "initial":
                spec = ("initial_jac", [function_hash(self.cl.initial)], lambda: self.initial)
            else:
                raise ValueError(f"Linearization.compiled: unknown kind {kind!r}")
            key = ("compiled", kind, *spec[1])
            keys.append(key)
            if key not in _DERIVED:
                specs[key] = (spec[0], [kind, *spec[1]], spec[2])
        if specs:
            code = _deriving_code()
            got = compile_derived_many([(n, [*parts, code], b) for n, parts, b in specs.values()], ONCE_FLAGS)
            _DERIVED.update(zip(specs, got))
        return [_DERIVED[k] for k in keys]

    @cached_property
    def events(self) -> dict:
        """Jacobians of the seed flight's discrete maps (peg_init, peg_update, fc_event): see :meth:`map_jacobian`."""
        return {name: self.map_jacobian(name, self.cl.events[name]) for name in ("peg_init", "peg_update", "fc_event")}

    def map_jacobian(self, name: str, E: ca.Function, sparse: bool = False) -> ca.Function:
        """(z_next, A, G_t) of a discrete map E(z, t, k), G_t = ∂(·)/∂t, in tangent coordinates (built once per
        name and graph of E in a process); inputs (z, t, k).  ``sparse``: A in its structural sparsity
        (function ``jacs_<name>``)."""
        return _shared(("map", name, E), lambda: self._build_map_jacobian(name, E))[1 if sparse else 0]

    def _build_map_jacobian(self, name: str, E: ca.Function) -> tuple:
        S = self._sym
        z, dz, t, k = S["z"], S["dz"], S["t"], self._k_of(E)
        dt = ca.SX.sym("dt_ev")
        zn = E(z, t, k)
        g = STATE.local(E(STATE.retract(z, dz), t + dt, k), zn)
        A = self._zero(self._zero(ca.jacobian(g, dz), dz), dt)
        Gt = ca.densify(self._zero(self._zero(ca.jacobian(g, dt), dz), dt))
        names = (["z", "t", "k"], ["z_next", "A", "G_t"])
        return (ca.Function(f"jac_{name}", [z, t, k], [zn, ca.densify(A), Gt], *names),
                ca.Function(f"jacs_{name}", [z, t, k], [zn, A, Gt], *names))

    def update_jacobian(self, name: str, U: ca.Function) -> ca.Function:
        """(z_next, A, B) of a measurement update U(z, w, t, P, force, k) (aided navigation) with P̂⁻ an input
        held fixed and no forced component: the tangent Jacobians in the state and the noise (the measurement
        noise enters through w); built once per name and graph of U.  About the nominal (zero residual) A is
        I − K H on the estimate and K times the sensor's sensitivity on the truth, B is K on the measurement
        noise."""
        return _shared(("update", name, U), lambda: self._build_update_jacobian(name, U))

    def _build_update_jacobian(self, name: str, U: ca.Function) -> ca.Function:
        S = self._sym
        z, dz, w, t = S["z"], S["dz"], S["w"], S["t"]
        dw = ca.SX.sym("dw", NOISE.n)
        P = ca.SX.sym("P", *U.size_in(3))
        k = S["k"]
        f0 = ca.DM.zeros(U.size_in(4))            # no gate-recovery force: nothing is rejected on the nominal
        zn = U(z, w, t, P, f0, k)[0]
        g = STATE.local(U(STATE.retract(z, dz), w + dw, t, P, f0, k)[0], zn)
        at0 = lambda e: ca.densify(self._zero(self._zero(e, dz), dw))
        return ca.Function(f"jac_{name}", [z, w, t, P, k], [zn, at0(ca.jacobian(g, dz)), at0(ca.jacobian(g, dw))],
                           ["z", "w", "t", "P", "k"], ["z_next", "A", "B"])

    def trigger_gradient(self, name: str, psi: ca.Function) -> ca.Function:
        """Ψ, ∂Ψ/∂δz, ∂Ψ/∂t and ∂Ψ/∂p of a trigger Ψ(z, t, p, k) (built once per name and graph); inputs
        (z, t, p, k)."""
        return _shared(("trigger", name, psi), lambda: self._build_trigger_gradient(name, psi))

    def _build_trigger_gradient(self, name: str, psi: ca.Function) -> ca.Function:
        S = self._sym
        z, dz, t, k = S["z"], S["dz"], S["t"], self._k_of(psi)
        p = ca.SX.sym("p", psi.size1_in(2))
        g = psi(STATE.retract(z, dz), t, p, k)
        return ca.Function(f"grad_{name}", [z, t, p, k],
                           [psi(z, t, p, k), self._zero(ca.jacobian(g, dz), dz),
                            self._zero(ca.jacobian(g, t), dz), self._zero(ca.jacobian(g, p), dz)],
                           ["z", "t", "p", "k"], ["psi", "dpsi_dz", "dpsi_dt", "dpsi_dp"])

    @cached_property
    def rate(self) -> ca.Function:
        """Continuous-time rate of a mode's step in tangent coordinates: ∂[F(z, 0, t, h) ⊖ z]/∂h at h=0;
        inputs (z, t, d, k)."""
        return _shared(("rate", *(self.cl.step_function(m) for m in MODES)), self._build_rate)

    def _build_rate(self) -> ca.Function:
        S = self._sym
        z, t, h, d, k = S["z"], S["t"], S["h"], S["d"], S["k"]
        outs = []
        for m in MODES:
            g = STATE.local(self.cl.step_function(m)(z, ca.DM.zeros(NOISE.n), t, h, d, k), z)
            outs.append(self._zero(ca.jacobian(g, h), h))
        return ca.Function("rate", [z, t, d, k], outs, ["z", "t", "d", "k"], [f"f_{m}" for m in MODES])

    @cached_property
    def psi_gradient(self) -> ca.Function:
        """∂Ψ/∂δz, ∂Ψ/∂t (and ∂Ψ/∂p) of the fine-count trigger Ψ(z, t, p)."""
        return self.trigger_gradient("psi_fc", self.cl.events["psi"])

    @cached_property
    def initial(self) -> ca.Function:
        """z0 and G0 = ∂(initial(s, k) ⊖ initial(0, k))/∂s at s = 0 (design note §3); input k."""
        return _shared(("initial", self.cl.initial), self._build_initial)

    def _build_initial(self) -> ca.Function:
        s, k = self._sym["s"], self._sym["k"]
        f = self.cl.initial
        z0 = f(ca.DM.zeros(SOURCES.n), k)
        G0 = self._zero(ca.jacobian(STATE.local(f(s, k), z0), s), s)
        return ca.Function("initial_jac", [k], [z0, G0], ["k"], ["z0", "G0"])
