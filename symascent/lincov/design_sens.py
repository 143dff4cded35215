"""Exact design sensitivities of the error budget: V[output, group](d) and ∂V/∂d for closed-loop design
parameters d (ACS natural frequency and damping, fine-count duration), by AD through LinCov.

The error budget of :mod:`symascent.lincov.budget` is, for every output row r (an insertion quantity at MECO,
the burn-time row at the fine-count event, a navigation-error row at MECO),

    V_r = Σ_s (λ₀ᵀ G0)_s² S0_s + Σ_k Σ_c (λ_{k+1}ᵀ B_k)_c² Q_c,     λ_k = A_kᵀ λ_{k+1},  λ_N = r,

with A_k, B_k the tangent Jacobians of op k about the nominal z̄_k(d).  Its derivative along a design
direction ḋ is the tangent of this adjoint sweep (forward mode over the reverse sweep):

    λ̇_k = Ȧ_kᵀ λ_{k+1} + A_kᵀ λ̇_{k+1},   V̇_r = 2 Σ (λᵀB)(λ̇ᵀB + λᵀḂ) Q + 2 Σ (λ₀ᵀG0)(λ̇₀ᵀG0) S0,

where Ȧ_k = d/dε A(z̄_k ⊕ εŻ_k, t_k + εṫ_k, h_k + εḣ_k, d + εḋ) is a compiled CasADi forward
derivative of the step-Jacobian kernel (no finite differences), and Ż_k = dz̄_k/dd is the nominal's
tangent (forward JVP kernels through every step and event, including the moving fine-count event
time ṫ_e = ṫ_call + ṫ_go,call − ṫ_fc, the split step lengths and the exact MECO step).  The fine-count
shaping matrix, the burn-time row and the output rows are differentiated once, at the event and at
MECO.  Initial sources and Q do not depend on d.

Cost per evaluation (baseline, kernels cached): a nominal flight, one forward tangent sweep, one
backward sweep with one Jacobian kernel call per step and the Jacobian-derivative kernels of every step
and direction, evaluated in chunks of steps by a map of the compiled kernel
(:mod:`symascent.lincov.tangent_batch`).  The op schedule is the nominal's at d: the result is the exact
derivative of the piecewise-smooth 3σ(d) on the current schedule (the fine-count event stays in its step
for small changes of d).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from symascent import lincov
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import DESIGN, NOISE, STATE, ClosedLoop
from symascent.closedloop.flightplan import ascent_plan
from symascent.closedloop.linearize import Linearization
from symascent.closedloop.sources import noise_variances, source_variances
from symascent.lincov import budget
from symascent.lincov.engine import Propagator, RowGather
from symascent.lincov.tangent_batch import BatchedKernel, SweepTangents

#: design variables: name → (scenario key, index into the map's design vector d or None)
DESIGN_VARIABLES = {"omega_acs_radps": ("control.natural_freq_radps", 0),
                    "zeta_acs": ("control.damping", 1),
                    "t_fc_s": ("profile.fine_count_s", None)}

#: outputs supported (requirement names): insertion entries and MECO key-point RSS values
INSERTION = ("burn_time_s", "altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg", "propellant_kg")


def supported_outputs() -> list[str]:
    out = [f"insertion_3sigma.{q}" for q in INSERTION]
    for q in ("position_m", "velocity_mps", "attitude_deg", "angular_velocity_dps"):
        out.append(f"key_points.t_meco.dispersion_3sigma.{q}.rss")
    out.append("key_points.t_meco.dispersion_3sigma.mass_kg")
    for q in ("position_m", "velocity_mps", "attitude_deg"):
        out.append(f"key_points.t_meco.nav_error_3sigma.{q}.rss")
    return out


@dataclass
class Sensitivity:
    names: list                 # output names
    groups: list                # budget groups (budget.variance_contributions order)
    design: list                # design-variable names (columns of dV)
    d: np.ndarray               # design values (SI)
    V: np.ndarray               # (outputs, groups) 1σ² contributions
    dV: np.ndarray              # (outputs, groups, design) ∂V/∂d
    wall_s: float = 0.0
    timing: dict = field(default_factory=dict)

    def three_sigma(self) -> np.ndarray:
        return 3 * np.sqrt(self.V.sum(axis=1))

    def d_three_sigma(self) -> np.ndarray:
        """∂(3σ)/∂d, (outputs, design)."""
        s = self.three_sigma()
        return 9 * self.dV.sum(axis=1) / (2 * np.maximum(s[:, None], 1e-300))


class DesignSensitivity:
    """Kernels built once for a scenario's map structure; :meth:`evaluate` at any design values.

    The step, event and Jacobian Functions take the ACS gains as the input d and contain no
    fine-count duration, so one set of compiled kernels serves every design point."""

    def __init__(self, sc, design: tuple[str, ...] = ("omega_acs_radps", "zeta_acs"), outputs=None):
        unknown = [n for n in design if n not in DESIGN_VARIABLES]
        if unknown:
            from symascent.config.scenario import ConfigError
            raise ConfigError(f"design variable {unknown[0]!r} unknown (known: {', '.join(DESIGN_VARIABLES)})")
        self.sc = sc
        self.design = tuple(design)
        self.outputs = list(outputs) if outputs is not None else supported_outputs()
        bad = [n for n in self.outputs if n not in supported_outputs()]
        if bad:
            from symascent.config.scenario import ConfigError
            raise ConfigError(f"requirements.{bad[0]}: not available with closed-loop design variables "
                              f"(supported: {', '.join(supported_outputs())})")

    # -- structure --------------------------------------------------------------------------------
    @cached_property
    def cl(self) -> ClosedLoop:
        return ClosedLoop(self.sc)

    @cached_property
    def lin(self) -> Linearization:
        return Linearization(self.cl)

    @cached_property
    def act(self) -> np.ndarray:
        return lincov.active_coordinates()

    @cached_property
    def _kernels(self) -> dict:
        """Compiled: the step Jacobians' forward derivative along one direction, the nominal's forward tangent
        (JVP) for all design directions, the PEG call's Jacobian derivative; and the numeric flight functions.

        The derived kernels are loaded from a warm cache without building their graphs (~3 s of graph
        building and hashing a process otherwise): :func:`symascent.io.compile.compile_derived_many` keys
        each by the hash of the map it derives from, the active coordinates and the source of the code that
        derives it.  The engine's step Jacobians are loaded (or compiled) by its Propagator the same way."""
        import sys

        from symascent.io.compile import compile_derived_many, function_hash, numpy_call, source_hash
        from symascent.math import layout, quaternion, smath
        modes = ("vr", "po", "peg", "fc")
        code = source_hash(sys.modules[__name__], sys.modules[Linearization.__module__], layout, quaternion, smath)
        key = lambda f: [function_hash(f), code, self.act.tobytes().hex()]          # noqa: E731
        steps = {m: self.cl.step_function(m) for m in modes}
        upd = self.cl.events["peg_update"]
        specs = ([(f"tan_jac_step_{m}", key(f), lambda m=m: self._tangent_jacobian(m)) for m, f in steps.items()]
                 + [(f"jvp_step_{m}", key(f), lambda m=m: self._jvp_step(m)) for m, f in steps.items()]
                 # the PEG call's tangent runs every step and direction (0.18 ms a call in the virtual machine)
                 + [("tan_peg_update", key(upd), lambda: self._tangent_event("peg_update"))])
        derived = compile_derived_many(specs)
        k = len(modes)
        # the tangents' outputs are sparse (A's structure: ~12 % of its entries); they run for every step and
        # periodic call: mapped over chunks of them (tangent_batch)
        out = {"tan": {m: BatchedKernel(f, shared=("d", "k"), b_out=1) for m, f in zip(modes, derived[:k])},
               "jvp": {m: numpy_call(f) for m, f in zip(modes, derived[k:2 * k])}}
        out["ev_tan"] = {"peg_init": RowGather(self._tangent_event("peg_init")),
                         "peg_update": BatchedKernel(derived[-1], shared=("k",))}
        out["ev_jvp"] = {n: numpy_call(self._jvp_event(n)) for n in ("peg_init", "peg_update")}
        return out

    def _seed_syms(self):
        return dict(z=ca.SX.sym("z", STATE.n), t=ca.SX.sym("t"), h=ca.SX.sym("h"), d=ca.SX.sym("d", len(DESIGN)),
                    dz=ca.SX.sym("dz", STATE.nt), dt=ca.SX.sym("dt"), dh=ca.SX.sym("dh"),
                    dd=ca.SX.sym("dd", len(DESIGN)), eps=ca.SX.sym("eps"))

    def _tangent_jacobian(self, mode: str) -> ca.Function:
        """(Ȧ[act, act], Ḃ[act, :]) along one direction (ż tangent, ṫ, ḣ, ḋ), by forward AD of the
        step-Jacobian expression."""
        S = self._seed_syms()
        z, t, h, d, dz, dt, dh, dd, eps = (S[k] for k in ("z", "t", "h", "d", "dz", "dt", "dh", "dd", "eps"))
        J = self.lin.sparse_step_jacobian(mode)
        k = self.cl.k_sym
        _, A, B = J(STATE.retract(z, eps * dz), ca.DM.zeros(NOISE.n), t + eps * dt, h + eps * dh, d + eps * dd, k)
        act = [int(i) for i in self.act]
        g = ca.vertcat(ca.vec(A[act, act]), ca.vec(B[act, :]))
        dg = ca.substitute(ca.jtimes(g, eps, ca.SX(1)), eps, ca.SX(0))
        na = len(act)
        dA = ca.reshape(dg[:na * na], na, na)
        dB = ca.reshape(dg[na * na:], na, NOISE.n)
        return ca.Function(f"tan_jac_step_{mode}", [z, t, h, d, dz, dt, dh, dd, k], [dA, dB],
                           ["z", "t", "h", "d", "dz", "dt", "dh", "dd", "k"], ["dA", "dB"])

    def _jvp_step(self, mode: str, p: int = 3) -> ca.Function:
        """Tangent of the next nominal state for p directions: Ż⁺ = A Ż + F_t ṫ + F_h ḣ + F_d ḋ."""
        z, t, h, d = ca.SX.sym("z", STATE.n), ca.SX.sym("t"), ca.SX.sym("h"), ca.SX.sym("d", len(DESIGN))
        dZ, dT, dH, dD = (ca.SX.sym("dZ", STATE.nt, p), ca.SX.sym("dT", 1, p), ca.SX.sym("dH", 1, p),
                          ca.SX.sym("dD", len(DESIGN), p))
        eps = ca.SX.sym("eps", p)
        F = self.cl.step_function(mode)
        k = self.cl.k_sym
        w0 = ca.DM.zeros(NOISE.n)
        zn = F(STATE.retract(z, ca.mtimes(dZ, eps)), w0, t + ca.mtimes(dT, eps), h + ca.mtimes(dH, eps),
               d + ca.mtimes(dD, eps), k)
        g = STATE.local(zn, F(z, w0, t, h, d, k))
        dg = ca.substitute(ca.jtimes(g, eps, ca.SX.eye(p)), eps, ca.SX.zeros(p))
        return ca.Function(f"jvp_step_{mode}", [z, t, h, d, dZ, dT, dH, dD, k], [ca.densify(dg)],
                           ["z", "t", "h", "d", "dZ", "dT", "dH", "dD", "k"], ["dZ_next"])

    def _jvp_event(self, name: str, p: int = 3) -> ca.Function:
        """Tangent of the state after a PEG-call map (at its fixed step time) for p directions."""
        z, t, dZ, eps = ca.SX.sym("z", STATE.n), ca.SX.sym("t"), ca.SX.sym("dZ", STATE.nt, p), ca.SX.sym("eps", p)
        E, k = self.cl.events[name], self.cl.k_sym
        g = STATE.local(E(STATE.retract(z, ca.mtimes(dZ, eps)), t, k), E(z, t, k))
        dg = ca.substitute(ca.jtimes(g, eps, ca.SX.eye(p)), eps, ca.SX.zeros(p))
        return ca.Function(f"jvp_{name}", [z, t, dZ, k], [ca.densify(dg)], ["z", "t", "dZ", "k"], ["dZ_next"])

    def _tangent_event(self, name: str) -> ca.Function:
        """Ȧ[act, act] of a PEG-call map along one state direction (its time is a fixed step time)."""
        z, t, dz, eps = ca.SX.sym("z", STATE.n), ca.SX.sym("t"), ca.SX.sym("dz", STATE.nt), ca.SX.sym("eps")
        k = self.cl.k_sym
        _, A, _ = self.lin.map_jacobian(name, self.cl.events[name], sparse=True)(STATE.retract(z, eps * dz), t, k)
        act = [int(i) for i in self.act]
        dA = ca.substitute(ca.jtimes(ca.vec(A[act, act]), eps, ca.SX(1)), eps, ca.SX(0))
        na = len(act)
        return ca.Function(f"tan_{name}", [z, t, dz, k], [ca.reshape(dA, na, na)], ["z", "t", "dz", "k"], ["dA"])

    @cached_property
    def _event_pieces(self) -> ca.Function:
        """At the fine-count event: shaping S, burn row ρ = ∂Ψ/∂z/|Ψ̇| and their derivatives along
        (ż tangent, ṫ_e, ḋ)."""
        lin = self.lin
        z, t, d = ca.SX.sym("z", STATE.n), ca.SX.sym("t"), ca.SX.sym("d", len(DESIGN))
        dz, dt, dd, eps = ca.SX.sym("dz", STATE.nt), ca.SX.sym("dt"), ca.SX.sym("dd", len(DESIGN)), ca.SX.sym("eps")
        act = [int(i) for i in self.act]
        k = self.cl.k_sym
        fc_jac = lin.map_jacobian("fc_event", self.cl.events["fc_event"])    # (not lin.events: builds all three)

        def pieces(zz, tt, ddd):
            _, G, Gt = fc_jac(zz, tt, k)
            f = lin.rate(zz, tt, ddd, k)[2]
            _, dpsi, dpsi_dt, _ = lin.psi_gradient(zz, tt, self.sc.profile.fine_count_s, k)
            dpsi = ca.reshape(dpsi, STATE.nt, 1)[act]
            G, Gt, f = G[act, act], Gt[act], f[act]
            psidot = ca.dot(dpsi, f) + dpsi_dt
            S = G + ca.mtimes(ca.mtimes(G, f) + Gt, (-dpsi / psidot).T)
            return ca.vertcat(ca.vec(S), dpsi / ca.fabs(psidot))

        g0 = pieces(z, t, d)
        ge = pieces(STATE.retract(z, eps * dz), t + eps * dt, d + eps * dd)
        dg = ca.substitute(ca.jtimes(ge, eps, ca.SX(1)), eps, ca.SX(0))
        return ca.Function("fc_event_pieces", [z, t, d, dz, dt, dd, k], [ca.densify(g0), ca.densify(dg)])

    @cached_property
    def _output_rows(self) -> ca.Function:
        """Output Jacobian H[:, act] at MECO and its derivative along a tangent direction."""
        yfun = lincov.output_function(self.cl)
        z, dz, eps = ca.SX.sym("z", STATE.n), ca.SX.sym("dz", STATE.nt), ca.SX.sym("eps")
        act = [int(i) for i in self.act]
        H = yfun(z)[1][:, act]
        He = yfun(STATE.retract(z, eps * dz))[1][:, act]
        dH = ca.substitute(ca.jtimes(ca.vec(He), eps, ca.SX(1)), eps, ca.SX(0))
        return ca.Function("output_rows", [z, dz], [ca.densify(H), ca.densify(ca.reshape(dH, H.shape[0], H.shape[1]))])

    # -- evaluation -------------------------------------------------------------------------------
    def design0(self) -> np.ndarray:
        return np.array([float(self.sc.get(DESIGN_VARIABLES[n][0])) for n in self.design])

    def evaluate(self, values=None, derivatives: bool = True) -> Sensitivity:
        """V and ∂V/∂d at design ``values`` (order of ``design``; default: the scenario's).  With
        ``derivatives=False`` only V (dV is returned empty), at the cost of a budget sweep."""
        t_wall = time.perf_counter()
        timing = {}
        vals = self.design0() if values is None else np.asarray(values, float).ravel()
        if vals.shape != (len(self.design),):
            raise ValueError(f"design values: expected {len(self.design)} numbers for {self.design}")
        self._kernels                         # (loaded, or compiled, before the timed parts)
        timing["kernels_s"] = time.perf_counter() - t_wall
        sc = self.sc
        d, t_fc, dD, dTfc, nd, P = self._directions(vals, derivatives)

        # -- nominal flight at d ------------------------------------------------------------------
        t1 = time.perf_counter()
        plan = ascent_plan(self.cl)
        if t_fc != sc.profile.fine_count_s:
            plan = plan.replace_transition("fine_count", params=(t_fc,)).replace_transition("meco", delay_s=t_fc)
        funcs = simulate.numeric_functions(plan, compiled=True)
        z0 = self.cl.initial_state()
        fl = simulate.fly(self.cl, z0, funcs=funcs, design=d, plan=plan)
        timing["nominal_s"] = time.perf_counter() - t1
        # how each transition's parameters and delay move along the design directions
        pdot = {tr.name: (dTfc[None, :] if tr.name == "fine_count" else np.zeros((len(tr.params), P)))
                for tr in plan.transitions}
        delay_dot = {tr.name: (dTfc if tr.name == "meco" else np.zeros(P)) for tr in plan.transitions}

        # -- forward tangent of the nominal through the op list -----------------------------------
        t1 = time.perf_counter()
        Zd, seeds, te_dot = self._forward_tangent(plan, fl, d, dD, pdot, delay_dot, P)
        ops, Z = fl.ops, fl.z
        timing["forward_s"] = time.perf_counter() - t1

        # -- output rows and their tangents ---------------------------------------------------------
        rows_meco, rows_ev = self._output_columns(Z, Zd, nd)

        # -- backward sweep with its tangent: the engine's adjoint sweep over the same linear maps --------
        t1 = time.perf_counter()
        eng = Propagator(self.cl, fl, self.lin, d)
        Q = noise_variances(sc)
        dd_cols = [dD[:, p] for p in range(nd)]
        inject = {len(ops): [(c, r * np.sqrt(f), [dr[p] * np.sqrt(f) for p in range(nd)])
                             for c, (o, r, dr, f) in enumerate(rows_meco)]}
        ev_op = next(j for j, op in enumerate(ops) if op.role == "event" and op.transition == "fine_count")
        ev_p = self._event_tangents(plan, fl, ev_op, d, Zd, te_dot, pdot, dd_cols, nd)
        inject.setdefault(ev_op, []).extend(
            (c, ev_p["rho"], ev_p["drho"]) for c in range(len(rows_meco), len(rows_meco) + len(rows_ev)))

        tans = self._sweep_tangents(ops, Z, Zd, seeds, d, dd_cols, nd)

        def tangent(j, lop):
            if ops[j].role == "event":
                return [(ev_p["dS"][p], None) for p in range(nd)]
            return tans.at(j)

        Lam, nwc, dLam, dnwc = eng.adjoint(inject, len(rows_meco) + len(rows_ev), Q, tangent=tangent, nd=nd)
        timing["backward_s"] = time.perf_counter() - t1

        V, dV, groups = self._grouped(Lam, nwc, dLam, dnwc, [r[0] for r in rows_meco] + rows_ev, nd)
        return Sensitivity(list(self.outputs), groups, list(self.design[:nd]), vals, V, dV,
                           time.perf_counter() - t_wall, timing)

    def _sweep_tangents(self, ops, Z, Zd, seeds, d, dd_cols, nd) -> SweepTangents:
        """(Ȧ, Ḃ) of every step and (Ȧ, None) of every guidance call or jump per direction for the tangent
        sweep, None where the map does not move along a direction (Ż, ṫ, ḣ and ḋ zero there).  The compiled
        kernels' items are queued for chunked evaluation (:mod:`symascent.lincov.tangent_batch`); a kernel
        without a compiled version (the once-only PEG initialisation) is called here."""
        K, kv = self._kernels, self.cl.k
        out = SweepTangents(len(ops), nd)
        if nd == 0:
            return out
        moves = np.any(Zd[:-1, :, :nd] != 0, axis=1)                       # (ops, directions)
        d_moves = np.array([np.any(c) for c in dd_cols])
        tdot, hdot = np.zeros((len(ops), nd)), np.zeros((len(ops), nd))
        for j, s in enumerate(seeds):
            if s is not None:
                tdot[j], hdot[j] = s[0][:nd], s[1][:nd]
        step_moves = moves | (tdot != 0) | (hdot != 0) | d_moves[None, :]
        dD = np.array(dd_cols)                                              # (directions, design)
        t = np.array([op.t for op in ops])
        h = np.array([op.h for op in ops])
        by_kernel: dict = {}
        for j, op in enumerate(ops):
            if op.role == "step":
                by_kernel.setdefault(("step", op.mode), []).append(j)
            elif op.role in ("call", "jump"):
                by_kernel.setdefault(("event", op.kind), []).append(j)
        for (role, kind), js in by_kernel.items():
            js = np.array(js)
            at, pp = np.nonzero((step_moves if role == "step" else moves)[js])
            jj = js[at]
            if role == "step":
                out.queue(K["tan"][kind], jj, pp, lambda a, b: {
                    "z": Z[a], "t": t[a], "h": h[a], "dz": Zd[a, :, b], "dt": tdot[a, b], "dh": hdot[a, b],
                    "dd": dD[b]}, {"d": d, "k": kv})
            elif isinstance(K["ev_tan"][kind], BatchedKernel):
                out.queue(K["ev_tan"][kind], jj, pp, lambda a, b: {"z": Z[a], "t": t[a], "dz": Zd[a, :, b]},
                          {"k": kv})
            else:
                for j, p in zip(jj.tolist(), pp.tolist()):
                    out.put(j, p, (K["ev_tan"][kind](Z[j], t[j], Zd[j][:, p], kv)[0], None))
        return out

    def _grouped(self, Lam, nwc, dLam, dnwc, col_owner, nd):
        """V[output, group] and ∂V/∂d from the adjoint columns: initial sources through G0, noise channels."""
        G0 = np.asarray(self.lin.initial(self.cl.k)[1])[self.act]
        S0 = source_variances(self.sc)
        s_ = Lam @ G0
        groups, Vrow = budget.group_sum(self.sc, S0 * s_ * s_, nwc)
        dVrow = [budget.group_sum(self.sc, 2 * S0 * s_ * (dLam[p] @ G0), dnwc[p])[1] for p in range(nd)]
        V = np.zeros((len(self.outputs), len(groups)))
        dV = np.zeros((len(self.outputs), len(groups), nd))
        for c, o in enumerate(col_owner):
            V[o] += Vrow[c]
            for p in range(nd):
                dV[o, :, p] += dVrow[p][c]
        return V, dV, groups

    def _directions(self, vals, derivatives: bool):
        """The map's design vector d and t_fc at ``vals``, and the seed directions: ḋ per direction (dD),
        ṫ_fc (dTfc), their number nd and the JVP kernels' width P (3, unused directions zero)."""
        d = self.cl.design0().copy()
        t_fc = self.sc.profile.fine_count_s
        for n, v in zip(self.design, vals):
            idx = DESIGN_VARIABLES[n][1]
            if idx is None:
                t_fc = float(v)
            else:
                d[idx] = v
        nd = len(self.design) if derivatives else 0
        P = 3
        dD = np.zeros((len(DESIGN), P))
        dTfc = np.zeros(P)
        for p, n in enumerate(self.design[:nd]):
            idx = DESIGN_VARIABLES[n][1]
            if idx is None:
                dTfc[p] = 1.0
            else:
                dD[idx, p] = 1.0
        return d, t_fc, dD, dTfc, nd, P

    def _output_columns(self, Z, Zd, nd):
        """Adjoint columns of the requested outputs: (output, row, d row per direction, unit factor) at MECO,
        and the burn-time outputs (their row is the fine-count event's time row, injected at the event)."""
        act = self.act
        na = len(act)
        pos = {int(i): n for n, i in enumerate(act)}
        E = lincov.nav_error_matrix()[:, act]
        Hf = self._output_rows
        H = np.asarray(Hf(Z[-1], np.zeros(STATE.nt))[0])
        dH = [np.asarray(Hf(Z[-1], Zd[-1][:, p])[1]) for p in range(nd)]
        m_row = np.zeros(na)
        m_row[pos[STATE.tslice("m").start]] = 1.0
        r2d2 = budget.R2D2
        rows_meco, rows_ev = [], []      # (output, row, d row per direction, factor); burn-time outputs

        def unit(b, k):
            r = np.zeros(na)
            r[pos[STATE.tslice(b).start + k]] = 1.0
            return r

        zero = [np.zeros(na)] * nd
        for o, name in enumerate(self.outputs):
            parts = name.split(".")
            if parts[0] == "insertion_3sigma":
                q = parts[1]
                if q == "burn_time_s":
                    rows_ev.append(o)
                elif q == "propellant_kg":
                    rows_meco.append((o, m_row, zero, 1.0))
                else:
                    i = INSERTION.index(q) - 1
                    rows_meco.append((o, H[i], [dH[p][i] for p in range(nd)], 1.0))
            elif parts[2] == "dispersion_3sigma":
                q = parts[3]
                if q == "mass_kg":
                    rows_meco.append((o, m_row, zero, 1.0))
                else:
                    b = {"position_m": "r_i", "velocity_mps": "v_i", "attitude_deg": "q_ib",
                         "angular_velocity_dps": "omega_b"}[q]
                    f = r2d2 if b in ("q_ib", "omega_b") else 1.0
                    for k in range(3):
                        rows_meco.append((o, unit(b, k), zero, f))
            else:
                n = ("position_m", "velocity_mps", "attitude_deg").index(parts[3])
                f = r2d2 if n == 2 else 1.0
                for k in range(3):
                    rows_meco.append((o, E[3 * n + k], zero, f))
        return rows_meco, rows_ev

    def _forward_tangent(self, plan, fl, d, dD, pdot, delay_dot, P):
        """Ż_j = dz̄_j/dd along P directions through every op: steps by the JVP kernels with their start and
        length tangents (ṫ, ḣ) from the moving transition times; calls and jumps by their JVPs; at a state-
        triggered event ṫ_e = −(∂Ψ/∂z Ż⁻ + ∂Ψ/∂p ṗ)/Ψ̇ (Ż⁻ with the event at its nominal time), then the step up
        to it again with ḣ including ṫ_e, and Ż⁺ = G Ż⁻ + G_t ṫ_e."""
        K, lin, kv = self._kernels, self.lin, self.cl.k
        ops, Z = fl.ops, fl.z
        nops = len(ops)
        Zd = np.zeros((nops + 1, STATE.nt, P))
        seeds = [None] * nops
        tdot_ev = {}

        def time_dot(name):
            if not name:
                return np.zeros(P)
            tr = plan.transition(name)
            if tr.after:
                return time_dot(tr.after) + delay_dot[name]
            return tdot_ev.get(name, np.zeros(P))

        for j, op in enumerate(ops):
            Zj = Zd[j]
            if op.role == "step":
                tdot = time_dot(op.t_ref)
                end = plan.transition(op.end_ref) if op.end_ref else None
                if end is not None and end.state_triggered:
                    (z0d,) = K["jvp"][op.mode](Z[j], op.t, op.h, d, Zj, tdot[None, :], -tdot[None, :], dD, kv)
                    tdot_ev[end.name] = self._crossing_dot(plan, end, Z[j + 1], ops[j + 1].t, d, z0d, pdot)
                hdot = time_dot(op.end_ref) - tdot if op.end_ref else -tdot
                seeds[j] = (tdot, hdot)
                (Zd[j + 1],) = K["jvp"][op.mode](Z[j], op.t, op.h, d, Zj, tdot[None, :], hdot[None, :], dD, kv)
            elif op.role in ("call", "jump"):
                (Zd[j + 1],) = K["ev_jvp"][op.kind](Z[j], op.t, Zj, kv)
            else:
                tr = plan.transition(op.transition)
                if tr.jump is None:
                    Zd[j + 1] = Zj
                else:
                    _, G, Gt = (np.asarray(x) for x in lin.map_jacobian(tr.jump, plan.maps[tr.jump])(Z[j], op.t, kv))
                    Zd[j + 1] = G @ Zj + Gt.reshape(-1, 1) * tdot_ev[tr.name][None, :]
        return Zd, seeds, tdot_ev

    def _crossing_dot(self, plan, tr, zm, te, d, z0d, pdot) -> np.ndarray:
        """ṫ_e of a state-triggered transition from the tangent of the state at its nominal crossing."""
        from symascent.closedloop.assembly import MODES
        p = np.array(tr.params, float)
        _, dpsi, dpsi_dt, dpsi_dp = (np.asarray(x) for x in
                                     self.lin.trigger_gradient(tr.trigger, plan.maps[tr.trigger])(zm, te, p, self.cl.k))
        f = np.asarray(self.lin.rate(zm, te, d, self.cl.k)[MODES.index(plan.phase(tr.source).mode)]).ravel()
        psidot = float(dpsi.ravel() @ f + dpsi_dt.ravel()[0])
        return -(dpsi.ravel() @ z0d + dpsi_dp.ravel() @ pdot[tr.name]) / psidot

    def _event_tangents(self, plan, fl, j, d, Zd, te_dot, pdot, dd_cols, nd) -> dict:
        """The burn-time row ρ of the event op j and the tangents of its shaping and of ρ per direction."""
        op = fl.ops[j]
        tr = plan.transition(op.transition)
        na = len(self.act)
        P = Zd.shape[2]
        dirs = [(Zd[j][:, p], te_dot[tr.name][p], dd_cols[p]) for p in range(nd)] or \
            [(np.zeros(STATE.nt), 0.0, np.zeros(len(DESIGN)))]
        ev = [[np.asarray(x).ravel() for x in self._event_pieces(fl.z[j], op.t, d, *dr, self.cl.k)] for dr in dirs]
        del P
        return {"rho": ev[0][0][na * na:],
                "dS": [e[1][:na * na].reshape(na, na, order="F") for e in ev[:nd]],
                "drho": [e[1][na * na:] for e in ev[:nd]]}
