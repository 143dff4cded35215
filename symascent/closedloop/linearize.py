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

#: step-Jacobian graphs by the hash of their step map: values are inputs, so every scenario of one structure
#: in a process (a sweep, a design loop) builds them once
_STEP_JACS: dict = {}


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
        return self._step_jac[mode]

    @cached_property
    def _step_jac(self) -> dict:
        S = self._sym
        z, dz, w, t, h, d, k = S["z"], S["dz"], S["w"], S["t"], S["h"], S["d"], S["k"]
        out = {}
        dw = ca.SX.sym("dw", NOISE.n)
        zref = ca.SX.sym("zref", STATE.n)
        from symascent.io.compile import function_hash
        for m in MODES:
            F = self.cl.step_function(m)
            key = function_hash(F)               # the structure: another scenario's values share the graph
            if key in _STEP_JACS:
                out[m] = _STEP_JACS[key]
                continue
            zn = F(z, w, t, h, d, k)
            g = STATE.local(F(STATE.retract(z, dz), w + dw, t, h, d, k), zref)
            at0 = lambda e: ca.substitute(self._zero(self._zero(e, dz), dw), zref, zn)
            A = ca.densify(at0(ca.jacobian(g, dz)))
            B = ca.densify(at0(ca.jacobian(g, dw)))
            out[m] = _STEP_JACS[key] = ca.Function(f"jac_step_{m}", [z, w, t, h, d, k], [zn, A, B],
                                                   ["z", "w", "t", "h", "d", "k"], ["z_next", "A", "B"])
        return out

    def compiled_step_jacobians(self, call_maps: dict | None = None) -> dict:
        """mode → the compiled step-Jacobian kernel, and with ``call_maps`` (name → discrete map E(z, t, k) of a
        periodic guidance call) also ``"call:<name>"`` → its compiled :meth:`map_jacobian` (a call runs every
        step, so its Jacobian is worth compiling too).  A warm cache loads each kernel without building its
        graph: it is keyed by the hash of the map it derives from and the source of the code that derives it
        (this module, the layout's retraction, the quaternions), :func:`symascent.io.compile.compile_derived_many`;
        missing ones are compiled together."""
        import sys

        from symascent.io.compile import compile_derived_many, function_hash, source_hash
        from symascent.math import layout, quaternion, smath
        code = source_hash(sys.modules[__name__], layout, quaternion, smath)
        specs = {m: (f"jac_step_{m}", [function_hash(self.cl.step_function(m)), code],
                     lambda m=m: self.step_jacobian(m)) for m in MODES}
        specs.update({f"call:{n}": (f"jac_{n}", [function_hash(E), code], lambda n=n, E=E: self.map_jacobian(n, E))
                      for n, E in (call_maps or {}).items()})
        return dict(zip(specs, compile_derived_many(list(specs.values()))))

    @cached_property
    def events(self) -> dict:
        """Jacobians of the seed flight's discrete maps (peg_init, peg_update, fc_event): see :meth:`map_jacobian`."""
        return {name: self.map_jacobian(name, self.cl.events[name]) for name in ("peg_init", "peg_update", "fc_event")}

    def map_jacobian(self, name: str, E: ca.Function) -> ca.Function:
        """(z_next, A, G_t) of a discrete map E(z, t, k), G_t = ∂(·)/∂t, in tangent coordinates (memoised by
        name); inputs (z, t, k)."""
        memo = self.__dict__.setdefault("_map_jac", {})
        if name not in memo:
            S = self._sym
            z, dz, t, k = S["z"], S["dz"], S["t"], self._k_of(E)
            dt = ca.SX.sym("dt_ev")
            zn = E(z, t, k)
            g = STATE.local(E(STATE.retract(z, dz), t + dt, k), zn)
            A = ca.densify(self._zero(self._zero(ca.jacobian(g, dz), dz), dt))
            Gt = ca.densify(self._zero(self._zero(ca.jacobian(g, dt), dz), dt))
            memo[name] = ca.Function(f"jac_{name}", [z, t, k], [zn, A, Gt], ["z", "t", "k"], ["z_next", "A", "G_t"])
        return memo[name]

    def update_jacobian(self, name: str, U: ca.Function) -> ca.Function:
        """(z_next, A, B) of a measurement update U(z, w, t, P, force, k) (aided navigation) with P̂⁻ an input
        held fixed and no forced component: the tangent Jacobians in the state and the noise (the measurement
        noise enters through w); memoised by name.  About the nominal (zero residual) A is I − K H on the
        estimate and K times the sensor's sensitivity on the truth, B is K on the measurement noise."""
        memo = self.__dict__.setdefault("_upd_jac", {})
        if name not in memo:
            S = self._sym
            z, dz, w, t = S["z"], S["dz"], S["w"], S["t"]
            dw = ca.SX.sym("dw", NOISE.n)
            P = ca.SX.sym("P", *U.size_in(3))
            k = S["k"]
            f0 = ca.DM.zeros(U.size_in(4))        # no gate-recovery force: nothing is rejected on the nominal
            zn = U(z, w, t, P, f0, k)[0]
            g = STATE.local(U(STATE.retract(z, dz), w + dw, t, P, f0, k)[0], zn)
            at0 = lambda e: ca.densify(self._zero(self._zero(e, dz), dw))
            memo[name] = ca.Function(f"jac_{name}", [z, w, t, P, k],
                                     [zn, at0(ca.jacobian(g, dz)), at0(ca.jacobian(g, dw))],
                                     ["z", "w", "t", "P", "k"], ["z_next", "A", "B"])
        return memo[name]

    def trigger_gradient(self, name: str, psi: ca.Function) -> ca.Function:
        """Ψ, ∂Ψ/∂δz, ∂Ψ/∂t and ∂Ψ/∂p of a trigger Ψ(z, t, p, k) (memoised by name); inputs (z, t, p, k)."""
        memo = self.__dict__.setdefault("_trig_grad", {})
        if name not in memo:
            S = self._sym
            z, dz, t, k = S["z"], S["dz"], S["t"], self._k_of(psi)
            p = ca.SX.sym("p", psi.size1_in(2))
            g = psi(STATE.retract(z, dz), t, p, k)
            memo[name] = ca.Function(f"grad_{name}", [z, t, p, k],
                                     [psi(z, t, p, k), self._zero(ca.jacobian(g, dz), dz),
                                      self._zero(ca.jacobian(g, t), dz), self._zero(ca.jacobian(g, p), dz)],
                                     ["z", "t", "p", "k"], ["psi", "dpsi_dz", "dpsi_dt", "dpsi_dp"])
        return memo[name]

    @cached_property
    def rate(self) -> ca.Function:
        """Continuous-time rate of a mode's step in tangent coordinates: ∂[F(z, 0, t, h) ⊖ z]/∂h at h=0;
        inputs (z, t, d, k)."""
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
        s, k = self._sym["s"], self._sym["k"]
        f = self.cl.initial
        z0 = f(ca.DM.zeros(SOURCES.n), k)
        G0 = self._zero(ca.jacobian(STATE.local(f(s, k), z0), s), s)
        return ca.Function("initial_jac", [k], [z0, G0], ["k"], ["z0", "G0"])
