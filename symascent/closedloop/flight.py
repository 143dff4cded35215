"""Flying the closed-loop map: the mode schedule and exact event times (design note §2).

:func:`fly` walks the discrete map from an initial state, applying the guidance events at their
exact times: PEG engagement at t_peg, one PEG call every guidance period, the fine-count event
inside the step where Ψ = t_go − t_fc crosses zero (found exactly: between calls t_go decreases
linearly, so the crossing is t_call + t_go,call − t_fc), and MECO exactly t_fc later (a final
partial step).  It records the sequence of operations so that LinCov can replay the same sequence
with Jacobians.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from symascent.closedloop.assembly import ClosedLoop, NOISE, STATE
from symascent.config.scenario import Scenario
from symascent.math import orbit

_EPS = 1e-9


@dataclass
class Op:
    """One operation of a flight: a (partial) step of a mode, or a discrete event map."""
    kind: str           # "step" | "peg_init" | "peg_update" | "fc_event"
    t: float            # start time
    h: float = 0.0      # step length (steps only)
    mode: str = ""      # guidance mode of a step
    k: int = 0          # index of the noise sample (the full step this op belongs to)


@dataclass
class Flight:
    """Result of one flight: the states before every op and after the last, and the op list."""
    ops: list
    z: np.ndarray                    # (len(ops)+1, n) states: z[j] before op j
    t_fc: float
    t_meco: float
    n_steps: int
    wall_s: float = 0.0

    @property
    def times(self) -> np.ndarray:
        return np.array([op.t for op in self.ops] + [self.t_meco])

    def step_index(self) -> np.ndarray:
        """Indices into z of the states at step starts (one per op of kind 'step') plus the final one."""
        idx = [j for j, op in enumerate(self.ops) if op.kind == "step"]
        return np.array(idx + [len(self.ops)])

    @property
    def z_meco(self) -> np.ndarray:
        return self.z[-1]


class Schedule:
    """Mode schedule logic shared by the nominal, LinCov and Monte Carlo drivers."""

    def __init__(self, sc: Scenario):
        p, g = sc.profile, sc.guidance
        self.dt = sc.sim.dt_s
        self.t_vr = p.vertical_rise_s
        self.t_peg = p.peg_start_s
        self.period = g.period_s
        self.t_fc_s = p.fine_count_s
        self.t_max = sc.sim.t_max_s
        self.k_vr = int(round(self.t_vr / self.dt))
        self.k_peg = int(round(self.t_peg / self.dt))
        self.k_period = int(round(self.period / self.dt))

    def event_time(self, t_call: float, tgo_call: float) -> float | None:
        """Fine-count trigger time if it falls before the next PEG call, else None."""
        te = t_call + tgo_call - self.t_fc_s
        if te < t_call + self.period - _EPS:
            return max(te, t_call)
        return None


def fly(cl: ClosedLoop, z0: np.ndarray, noise=None, funcs=None, design=None, record=True) -> Flight:
    """Fly one trajectory.  ``noise(k)`` gives the noise sample of step k (default: none).

    ``funcs`` maps names ('step_vr', ..., 'peg_init', 'peg_update', 'fc_event') to numeric callables
    returning numpy; by default the CasADi Functions of ``cl`` are used."""
    t_wall = time.perf_counter()
    sc = cl.scenario
    S = Schedule(sc)
    if funcs is None:
        funcs = numeric_functions(cl)
    d = cl.design0() if design is None else np.asarray(design, float)
    w0 = np.zeros(NOISE.n)
    sl_call, sl_tgo = STATE.slice("t_call"), STATE.slice("tgo_call")
    z = np.asarray(z0, float).copy()
    ops, zs = [], []

    def apply(op: Op, w=None):
        nonlocal z
        if record:
            zs.append(z.copy())
            ops.append(op)
        if op.kind == "step":
            z = funcs["step_" + op.mode](z, w, op.t, op.h, d)
        else:
            z = funcs[op.kind](z, op.t)

    mode, k = "vr", 0
    t_event = t_meco = None
    while True:
        t = k * S.dt
        if t > S.t_max:
            raise RuntimeError(f"MECO not reached by sim.t_max_s = {S.t_max} s")
        w = w0 if noise is None else noise(k)
        if mode == "vr" and k >= S.k_vr:
            mode = "po"
        if mode == "po" and k >= S.k_peg:
            apply(Op("peg_init", t, k=k))
            mode = "peg"
            t_event = S.event_time(float(z[sl_call][0]), float(z[sl_tgo][0]))
        elif mode == "peg" and t_event is None and (k - S.k_peg) % S.k_period == 0:
            apply(Op("peg_update", t, k=k))
            t_event = S.event_time(float(z[sl_call][0]), float(z[sl_tgo][0]))
        t_end = (k + 1) * S.dt
        if mode == "peg" and t_event is not None and t_event < t_end - _EPS:
            apply(Op("step", t, t_event - t, "peg", k), w)
            apply(Op("fc_event", t_event, k=k))
            mode, t_meco = "fc", t_event + S.t_fc_s
            if t_meco < t_end - _EPS:  # pragma: no cover - t_fc shorter than a step
                apply(Op("step", t_event, t_meco - t_event, "fc", k), w)
                break
            apply(Op("step", t_event, t_end - t_event, "fc", k), w)
        elif mode == "fc" and t_meco < t_end + _EPS:
            apply(Op("step", t, t_meco - t, "fc", k), w)
            break
        else:
            apply(Op("step", t, S.dt, mode, k), w)
        k += 1
    zs.append(z.copy())
    return Flight(ops, np.array(zs) if record else z[None, :], t_event, t_meco, k + 1,
                  time.perf_counter() - t_wall)


def numeric_functions(cl: ClosedLoop, compiled: bool = False) -> dict:
    """Numeric callables (numpy in, numpy out) for :func:`fly`."""
    from symascent.io.compile import maybe_compile
    fs = {"step_" + m: cl.step_function(m) for m in ("vr", "po", "peg", "fc")}
    fs.update({k: cl.events[k] for k in ("peg_init", "peg_update", "fc_event")})
    if compiled:
        fs = {k: maybe_compile(f) for k, f in fs.items()}
    return {k: _wrap(f) for k, f in fs.items()}


def _wrap(f):
    def call(*args):
        return np.asarray(f(*args)).ravel()
    return call


def nominal(cl: ClosedLoop, compiled: bool = False) -> Flight:
    """The error-free, noise-free reference flight."""
    z0 = np.asarray(cl.initial(np.zeros(cl.initial.size1_in(0)))).ravel()
    return fly(cl, z0, funcs=numeric_functions(cl, compiled))


def summary(cl: ClosedLoop, fl: Flight) -> dict:
    """The nominal summary of design note §5 (without wall_s)."""
    sc = cl.scenario
    zm = STATE.unpack(fl.z_meco)
    ins = orbit.insertion_dict(zm["r_i"], zm["v_i"], sc.planet.radius_m)
    m_meco = float(zm["m"][0])
    return {"case": sc.meta.name, "burn_time_s": float(fl.t_meco), "t_fine_count_s": float(fl.t_fc),
            "meco_mass_kg": m_meco, "propellant_kg": sc.vehicle.wet_mass_kg - m_meco,
            "insertion": ins, "insertion_error": orbit.insertion_error(ins, sc.target)}
