"""NESC case 17 (the two-stage rocket to orbit, open loop) as a flight plan flown by the one Walker.

Phases: stage-1 burn, coast, stage-2 burn, orbit coast.  Transitions: stage-1 depletion (state-triggered
on the mass; clock-aligned so that the staging can be timed after it), staging 96.79 s later (time-
triggered, with the stage-drop jump map: the mass jumps to the second stage's ignition mass), stage-2
depletion (state-triggered), the end of the NESC histories (time-triggered).  Steps are the truth
6-DOF RK4 maps of :mod:`symascent.truth.earth.sixdof` for each phase's vehicle; the depletion crossings
are found exactly by the Walker's bracketed secant (one iterate: the mass is linear in time).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from symascent.closedloop.flight import FlightFailed, SingleKernels, Walker, wrap
from symascent.closedloop.flightplan import FlightPlan, Phase, Transition
from symascent.truth.earth import sixdof, twostage

MASS = 13            # index of the mass in the 6-DOF state (sixdof.NX = 14)


def _maps(env, vehicles: dict, m_bo1: float, m_bo2: float, m_ign2: float) -> dict:
    x, t, p, k = ca.SX.sym("x", sixdof.NX), ca.SX.sym("t"), ca.SX.sym("p", 0), ca.SX.sym("k", 0)
    maps = {"step_" + mode: sixdof.step_function_h(env, v, name=f"case17_{mode}") for mode, v in vehicles.items()}
    maps["psi_bo1"] = ca.Function("psi_bo1", [x, t, p, k], [x[MASS] - m_bo1])
    maps["psi_bo2"] = ca.Function("psi_bo2", [x, t, p, k], [x[MASS] - m_bo2])
    drop = ca.vertcat(x[:MASS], m_ign2 + 0 * x[MASS])
    maps["stage_drop"] = ca.Function("stage_drop", [x, t, k], [drop])
    return maps


def case17_plan(env, v1, vc, v2, v4, h_s: float, t_end_s: float, coast_s: float = twostage.COAST_S) -> FlightPlan:
    maps = _maps(env, {"s1": v1, "coast": vc, "s2": v2, "orbit": v4},
                 v1.m_stage1_burnout_kg, v2.m_stage2_burnout_kg, v2.m_stage2_ignition_kg)
    phases = (Phase("stage1", "s1"), Phase("coast", "coast"), Phase("stage2", "s2"), Phase("orbit_coast", "orbit"))
    trans = (Transition("stage1_burnout", "stage1", "coast", trigger="psi_bo1", align_clock=True),
             Transition("staging", "coast", "stage2", jump="stage_drop", after="stage1_burnout",
                        delay_s=coast_s),
             Transition("stage2_burnout", "stage2", "orbit_coast", trigger="psi_bo2", align_clock=True),
             Transition("end", "orbit_coast", None, at_s=t_end_s))
    return FlightPlan(phases, trans, maps, (), h_s, t_end_s + 10.0)


def fly_case17(env, h_s=0.01, models_dir=twostage.NESC_DIR / "models", lift_scale=1.0, pitch_deg=55.220,
               inertia_rate=False, t_end_s=twostage.T_NESC_END_S, files=None, x0=None,
               coast_s=twostage.COAST_S):
    """Fly NESC case 17 to ``t_end_s``; returns the event times, the history per powered/coast phase
    (vehicle, T, X) (states at every step start and at the phase's end), the state at stage-2 depletion
    (``x_final``) and the orbit-coast history (``coast``: T, X).  ``files``: other DAVE-ML files
    (:class:`~symascent.truth.earth.twostage.TwoStage`); ``x0``: a lift-off state in place of the NESC
    pad's (``x0(vehicle)`` -> state); ``coast_s``: stage-1 depletion to staging."""
    v1, vc, v2, v4 = (twostage.TwoStage(p, models_dir, lift_scale=lift_scale, inertia_rate=inertia_rate,
                                        files=files)
                      for p in (twostage.LIFTOFF, twostage.COAST, twostage.STAGE2, twostage.ORBIT_COAST))
    plan = case17_plan(env, v1, vc, v2, v4, h_s, t_end_s, coast_s)
    funcs = {k: wrap(f) for k, f in plan.maps.items()}
    for m in ("s1", "coast", "s2", "orbit"):
        step = funcs["step_" + m]
        funcs["step_" + m] = (lambda s: lambda z, w, t, h, d, k: s(z, t, h))(step)
    # the NESC vehicle's values are constants of its maps: its parameter vector k is empty
    wk = Walker(plan, SingleKernels(funcs, np.zeros(0), np.zeros(0)), lambda k: np.zeros((1, 0)), record=True)
    z0 = twostage.initial_state(env, v1, pitch_deg) if x0 is None else x0(v1)
    Z = wk.run(np.asarray(z0, float)[None, :])
    if wk.ws.reason[0]:
        raise FlightFailed(f"case 17: {wk.ws.reason[0]}")
    times = {n: float(v[0]) for n, v in wk.ws.times.items()}
    zs = np.array(wk.zs + [Z[0]])
    hist = {}
    for j, op in enumerate(wk.ops):
        if op.kind == "step":
            T, X = hist.setdefault(op.mode, ([], []))
            T.append(op.t)
            X.append(zs[j])
    ends = {"s1": "stage1_burnout", "coast": "staging", "s2": "stage2_burnout", "orbit": "end"}
    for m, tr in ends.items():
        T, X = hist[m]
        T.append(times[tr])
        X.append(wk.ws.marks[tr][0] if tr != "staging" else _before_jump(wk, zs, "staging"))
    arr = {m: (np.array(T), np.array(X)) for m, (T, X) in hist.items()}
    return {"t_stage1_burnout_s": times["stage1_burnout"], "t_staging_s": times["staging"],
            "t_stage2_burnout_s": times["stage2_burnout"],
            "phases": [(v1, *arr["s1"]), (vc, *arr["coast"]), (v2, *arr["s2"])],
            "x_final": wk.ws.marks["stage2_burnout"][0].copy(), "coast": arr["orbit"], "t_end_s": t_end_s}


def _before_jump(wk, zs, name):
    """The state just before a transition's jump map (the coast phase ends there)."""
    j = next(j for j, op in enumerate(wk.ops) if op.transition == name)
    return zs[j]


def coast_to(env, res, t_end_s=twostage.T_NESC_END_S, h_s=0.01, models_dir=twostage.NESC_DIR / "models"):
    """History (T, X) from stage-2 depletion to ``t_end_s`` (unpowered, second stage only)."""
    if abs(res.get("t_end_s", np.nan) - t_end_s) < 1e-12:
        return res["coast"]
    raise ValueError(f"coast_to: the flight was flown to {res.get('t_end_s')} s; fly_case17(t_end_s={t_end_s})")
