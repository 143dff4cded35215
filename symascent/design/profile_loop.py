"""The seed's closed loop (vertical rise, trapezoidal pitch-over, PEG, fine count) with its open-loop
profile as an input, p = (θ_PO, azimuth, slew ramp, duration), and the exact forward-mode sensitivities
of the whole flight with respect to the first three (:class:`ProfileLoop`)."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from types import SimpleNamespace

import casadi as ca
import numpy as np

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import NOISE, SOURCES, STATE, ClosedLoop
from symascent.config.scenario import Scenario
from symascent.config.units import DEG
from symascent.fsw import guidance
from symascent.io.compile import compile_many, numpy_call
from symascent.math import quaternion as qt
from symascent.math import smath as sm


def pad_T_g2b(az):
    """Pad attitude (body x up, body z toward the azimuth), :func:`symascent.config.geometry.T_g2b_pad`,
    for a numeric or symbolic azimuth."""
    ca_, sa = sm.cos(az), sm.sin(az)
    return sm.mat([[0.0, 0.0, -1.0], [-sa, ca_, 0.0], [ca_, sa, 0.0]])


def vertical_rise_command(t, az, fp):
    """:func:`symascent.fsw.guidance.vertical_rise_command` with the azimuth as an input."""
    w = sm.norm(fp.omega_p_i)
    T = sm.mtimes(sm.mtimes(pad_T_g2b(az), fp.pad_T_p2g), guidance.T_i2p(fp.xi0 + w * t))
    return qt.dcm_to_q(T), fp.omega_p_i + 0 * t


def pitchover_command(t, p, fp):
    """:func:`symascent.fsw.guidance.pitchover_command` with p = (θ_PO, azimuth, ramp, duration)."""
    th_po, az, ramp, dur = p[0], p[1], p[2], p[3]
    q0, _ = vertical_rise_command(fp.t_vr_s, az, fp)
    prof = SimpleNamespace(t_vr_s=fp.t_vr_s, t_peg_s=fp.t_vr_s + dur, slew_ramp_s=ramp, pitch_rad=th_po)
    th, w = guidance.slew_profile(t - fp.t_vr_s, prof)
    q = qt.qmul(qt.qrot_axis(fp.slew_axis_b, th), q0)
    e_i = sm.mtimes(sm.T(qt.qdcm(q0)), fp.slew_axis_b)
    return q, w * e_i


@dataclass(frozen=True, eq=False)
class _ProfileModel(ClosedLoop):
    """The closed loop whose open-loop guidance reads the profile from the symbol ``p``."""
    p: object = None

    def command(self, z, t, mode):
        if mode == "vr":
            return vertical_rise_command(t, self.p[1], self.sym.fp)
        if mode == "po":
            return pitchover_command(t, self.p, self.sym.fp)
        return super().command(z, t, mode)


def profile_vector(sc: Scenario) -> np.ndarray:
    """(θ_PO rad, azimuth rad, slew ramp s) of a scenario."""
    p = sc.profile
    return np.array([p.pitch_angle_deg * DEG, p.azimuth_deg * DEG, p.slew_ramp_s])


def with_profile(sc: Scenario, p3, t_peg: float) -> Scenario:
    """The scenario flying the profile p3 = (θ_PO rad, azimuth rad, ramp s) with PEG engaged at t_peg."""
    return sc.replace(**{"profile.pitch_angle_deg": float(p3[0] / DEG),
                         "profile.azimuth_deg": float((p3[1] / DEG) % 360.0),
                         "profile.slew_ramp_s": float(p3[2]), "profile.peg_start_s": float(t_peg)})


@dataclass
class ProfileRun:
    """One closed-loop nominal flown with a profile, with sensitivities if requested."""
    p3: np.ndarray
    t_peg: float
    flight: object
    t_meco: float
    propellant_kg: float
    dt_meco_dp: np.ndarray | None      # (3,)
    S: list | None                      # S[j] = ∂z[j]/∂p3 (n × 3), for every recorded state


class ProfileLoop:
    """Closed-loop nominal as a function of the open-loop profile, with exact forward-mode AD.

    The vertical-rise and pitch-over steps and the initial state take p = (θ_PO, azimuth, ramp,
    duration) as an input; every op of the flight has a kernel that maps (z, ∂z/∂p₃) to
    (z⁺, ∂z⁺/∂p₃) with ∂z⁺/∂p₃ = (∂Φ/∂z) ∂z/∂p₃ + ∂Φ/∂p₃ (CasADi ``jtimes``, forward mode with three
    directions), compiled and cached like the other kernels.  Flying these along the ordinary
    schedule (:func:`symascent.closedloop.flight.fly`) gives the derivative of every state of the flight,
    hence of the burn time t_MECO = t_call + t_go,call of the last PEG call, with respect to the
    pitch-over angle, azimuth and ramp.  The sensitivities are those of the flight's op sequence:
    the event times (fine count, MECO) are held, which is exact for t_MECO itself and for every
    state before the fine-count event.  The duration, tied to the PEG engage step, is discrete and
    not differentiated.

    Measured (baseline, 6344 ops with PEG at 10 Hz, compiled kernels): a value-only flight takes
    0.05–0.1 s, a flight with the three-direction sensitivities 0.1–0.2 s; building and compiling
    the kernels the first time about 20–30 s (cached on disk afterwards)."""

    def __init__(self, sc: Scenario, compiled: bool = True):
        self.scenario = sc
        self.compiled = compiled
        self.p3 = ca.SX.sym("p3", 3)
        self.dur = ca.SX.sym("dur")
        self.model = _ProfileModel(sc, ca.vertcat(self.p3, self.dur))
        self.base = ClosedLoop(sc)

    # -- symbolic pieces ------------------------------------------------------------------------
    def initial_expr(self, p3):
        """Initial state (zero dispersions) with the pad attitude of the azimuth p3[1] (the other values from
        the parameter input k)."""
        M = self.model
        g = M.sym.geom
        z = STATE.unpack(self.base.initial(ca.DM.zeros(SOURCES.n), M.k_sym))
        q0 = qt.dcm_to_q(sm.mtimes(sm.mtimes(pad_T_g2b(p3[1]), g.T_p2g), guidance.T_i2p(g.xi0)))
        z.update(q_ib=q0, omega_b=sm.mtimes(qt.qdcm(q0), g.omega_p_i), qh_ib=q0, qhold_ib=q0)
        return STATE.pack(z)

    @cached_property
    def functions(self) -> dict:
        """Value and value+sensitivity Functions of every op (uncompiled)."""
        M = self.model
        z, w, t, h, d = (ca.SX.sym("z", STATE.n), ca.SX.sym("w", NOISE.n), ca.SX.sym("t"),
                         ca.SX.sym("h"), ca.SX.sym("d", 2))
        S = ca.SX.sym("S", STATE.n, 3)
        p3, dur, k = self.p3, self.dur, M.k_sym
        out = {}
        for mode in ("vr", "po", "peg", "fc"):
            zn = M.step_expr(z, w, t, h, d, mode)
            if mode in ("vr", "po"):
                Sn = ca.jtimes(zn, z, S) + ca.jacobian(zn, p3)
                out["step_" + mode] = ca.Function(f"prof_step_{mode}", [z, w, t, h, d, p3, dur, k], [zn])
                out["sens_" + mode] = ca.Function(f"prof_sens_{mode}", [z, w, t, h, d, p3, dur, S, k],
                                                  [zn, ca.densify(Sn)])
            else:
                out["sens_" + mode] = ca.Function(f"prof_sens_{mode}", [z, w, t, h, d, S, k],
                                                  [zn, ca.densify(ca.jtimes(zn, z, S))])
        for ev, expr in (("peg_init", M.peg_init_expr), ("peg_update", M.peg_update_expr),
                         ("fc_event", M.fc_event_expr)):
            zn = expr(z, t)
            out["sens_" + ev] = ca.Function(f"prof_sens_{ev}", [z, t, S, k], [zn, ca.densify(ca.jtimes(zn, z, S))])
        z0 = self.initial_expr(p3)
        out["initial"] = ca.Function("prof_initial", [p3, k], [ca.densify(z0), ca.densify(ca.jacobian(z0, p3))])
        return out

    @cached_property
    def kernels(self) -> dict:
        """Numeric callables of :attr:`functions` (compiled C when available, cached on disk)."""
        fs = self.functions
        if self.compiled:
            fs = dict(zip(fs, compile_many(list(fs.values()))))
        return {k: numpy_call(f) for k, f in fs.items()}

    @cached_property
    def value_kernels(self) -> dict:
        """Value-only numeric callables of every op (compiled, zero-copy evaluation)."""
        fs = {"step_vr": self.functions["step_vr"], "step_po": self.functions["step_po"]}
        fs.update({"step_" + m: self.base.step_function(m) for m in ("peg", "fc")})
        fs.update({k: self.base.events[k] for k in ("peg_init", "peg_update", "fc_event")})
        if self.compiled:
            fs = dict(zip(fs, compile_many(list(fs.values()))))
        return {k: numpy_call(f) for k, f in fs.items()}

    # -- flying ---------------------------------------------------------------------------------
    def run(self, p3, t_peg: float, sens: bool = True) -> ProfileRun:
        """Fly the closed-loop nominal with profile p3 = (θ_PO rad, azimuth rad, ramp s), PEG at t_peg."""
        K = self.kernels
        p3 = np.asarray(p3, float)
        dur = float(t_peg) - self.scenario.profile.vertical_rise_s
        cl = ClosedLoop(with_profile(self.scenario, p3, t_peg))     # its schedule (and metadata)
        z0, S0 = K["initial"](p3, cl.k)
        z0 = z0.ravel()
        if sens:
            S = [S0]
            cur = {"S": S0}

            def prof(mode):
                f = K["sens_" + mode]

                def call(z, w, t, h, d, k):
                    zn, Sn = f(z, w, t, h, d, p3, dur, cur["S"].ravel(order="F"), k)
                    cur["S"] = Sn
                    S.append(Sn)
                    return zn.ravel()
                return call

            def plain(name, step):
                f = K["sens_" + name]
                if step:
                    def call(z, w, t, h, d, k):
                        zn, Sn = f(z, w, t, h, d, cur["S"].ravel(order="F"), k)
                        cur["S"] = Sn
                        S.append(Sn)
                        return zn.ravel()
                else:
                    def call(z, t, k):
                        zn, Sn = f(z, t, cur["S"].ravel(order="F"), k)
                        cur["S"] = Sn
                        S.append(Sn)
                        return zn.ravel()
                return call

            funcs = {"step_vr": prof("vr"), "step_po": prof("po"),
                     "step_peg": plain("peg", True), "step_fc": plain("fc", True),
                     "peg_init": plain("peg_init", False), "peg_update": plain("peg_update", False),
                     "fc_event": plain("fc_event", False)}
        else:
            S = None
            V = self.value_kernels
            funcs = {n: (lambda f_: lambda z, t, k: f_(z, t, k)[0].ravel())(V[n])
                     for n in ("peg_init", "peg_update", "fc_event")}
            funcs.update({"step_" + m: (lambda f_: lambda z, w, t, h, d, k: f_(z, w, t, h, d, k)[0].ravel())(
                V["step_" + m]) for m in ("peg", "fc")})
            funcs.update({"step_" + m: (lambda f_: lambda z, w, t, h, d, k: f_(z, w, t, h, d, p3, dur, k)[0].ravel())(
                V["step_" + m]) for m in ("vr", "po")})
        fl = simulate.fly(cl, z0, funcs=funcs)
        grad = None
        if sens:
            j = max(i for i, op in enumerate(fl.ops) if op.kind in ("peg_init", "peg_update"))
            grad = S[j + 1][STATE.slice("tgo_call")][0].copy()
        t_meco = float(fl.t_meco)
        mdot = self.base.pp.mdot_kgps
        return ProfileRun(p3, float(t_peg), fl, t_meco, mdot * t_meco, grad, S)

