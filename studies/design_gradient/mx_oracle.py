"""Closed-loop design parameters (ACS natural frequency and damping) as differentiable inputs of LinCov.

The whole LinCov, as executed along the nominal's operation list, is written once as a CasADi MX graph
of the design vector d: the nominal flight z̄_k(d), the exact fine-count event time t_e(d) (and so the
lengths of the split steps), every step Jacobian A_k(z̄_k(d), d), the PEG-call maps, the shaping
matrix and the output Jacobian at MECO.  Its derivative by AD is the exact derivative of LinCov's
3σ outputs with respect to d (finite differences are only the test oracle).  The op schedule (which
step holds the event) is the nominal's, so the graph is valid while d stays close enough that the
event stays inside the same step.

Superseded in the package by :mod:`symascent.lincov.design_sens` (the tangent of the budget's adjoint
sweep, seconds instead of minutes); kept here as an independent oracle for the design-gradient study and
tests/test_design_gradient.py.
"""
from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from symascent import lincov
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import DESIGN, NOISE, STATE, ClosedLoop
from symascent.closedloop.linearize import Linearization

INSERTION = ("burn_time_s", "altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg", "propellant_kg")


class DesignLinCov:
    """f(d) = insertion 3σ of LinCov as an MX Function, and its Jacobian by AD."""

    def __init__(self, cl: ClosedLoop):
        self.cl = cl

    @cached_property
    def function(self) -> ca.Function:
        cl = self.cl
        sc = cl.scenario
        lin = Linearization(cl)
        fl = simulate.nominal(cl)
        d = ca.MX.sym("d", len(DESIGN))
        act = [int(i) for i in lincov.active_coordinates()]
        G0 = np.asarray(lin.initial(cl.k)[1])
        C = ca.DM((G0 @ np.diag(lincov.source_variances(sc)) @ G0.T)[np.ix_(act, act)])
        Q = ca.DM(lincov.noise_variances(sc))
        w0 = ca.DM.zeros(NOISE.n)
        z = ca.DM(fl.z[0])
        t_fc = sc.profile.fine_count_s
        sl_call, sl_tgo = STATE.slice("t_call"), STATE.slice("tgo_call")
        jac = {m: lin.step_jacobian(m) for m in ("vr", "po", "peg", "fc")}
        ev = lin.events
        te = None
        burn_var = None
        sel = lambda M: M[act, act]
        for j, op in enumerate(fl.ops):
            if op.kind == "step":
                t, h = op.t, op.h
                if op.mode == "peg" and j + 1 < len(fl.ops) and fl.ops[j + 1].kind == "fc_event":
                    h = te - op.t                              # split step up to the exact event
                elif op.mode == "fc" and j > 0 and fl.ops[j - 1].kind == "fc_event":
                    t, h = te, (op.t + op.h) - te              # rest of the step after the event
                elif op.mode == "fc" and j == len(fl.ops) - 1:
                    h = te + t_fc - op.t                       # final partial step to MECO
                zn, A, B = jac[op.mode](z, w0, t, h, d, cl.k)
                A, B = sel(A), B[act, :]
                C = ca.mtimes([A, C, A.T]) + ca.mtimes(B * ca.repmat(Q.T, B.shape[0], 1), B.T)
                z = zn
            elif op.kind in ("peg_init", "peg_update"):
                zn, A, _ = ev[op.kind](z, op.t, cl.k)
                A = sel(A)
                C = ca.mtimes([A, C, A.T])
                z = zn
                te_k = z[sl_call.start] + z[sl_tgo.start] - t_fc
                if j + 2 < len(fl.ops) and fl.ops[j + 2].kind == "fc_event" or (
                        j + 1 < len(fl.ops) and fl.ops[j + 1].kind == "step" and j + 2 < len(fl.ops)
                        and fl.ops[j + 2].kind == "fc_event"):
                    te = te_k
            elif op.kind == "fc_event":
                zm = z
                zp, G, Gt = ev["fc_event"](zm, te, cl.k)
                f_minus = lin.rate(zm, te, d, cl.k)[2][act]
                _, dpsi, dpsi_dt, _ = lin.psi_gradient(zm, te, t_fc, cl.k)
                dpsi = dpsi[act].T if dpsi.shape[0] == 1 else dpsi[act]
                dpsi = ca.reshape(dpsi, len(act), 1)
                G, Gt = sel(G), Gt[act]
                psidot = ca.dot(dpsi, f_minus) + dpsi_dt
                burn_var = ca.mtimes([dpsi.T, C, dpsi]) / psidot ** 2
                S = G + ca.mtimes(ca.mtimes(G, f_minus) + Gt, (-dpsi / psidot).T)
                C = ca.mtimes([S, C, S.T])
                z = zp
        y, H = lincov.output_function(cl)(z)
        H = H[:, act]
        var = [burn_var] + [ca.mtimes([H[i, :], C, H[i, :].T]) for i in range(5)]
        m = act.index(STATE.tslice("m").start)
        var.append(C[m, m])
        out = 3 * ca.sqrt(ca.vertcat(*var))
        return ca.Function("lincov_insertion_3sigma", [d], [out, ca.jacobian(out, d)], ["d"], ["y", "dy_dd"])

    def evaluate(self, d=None):
        d = self.cl.design0() if d is None else np.asarray(d, float)
        y, J = self.function(d)
        return np.asarray(y).ravel(), np.asarray(J)
