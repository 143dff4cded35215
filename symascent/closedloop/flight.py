"""Walking a flight plan: the one forward walk behind the nominal, the Monte Carlo and (through the
operation list it records) LinCov, the budget and the design sensitivities.

:func:`walk` steps a batch of states (one for the nominal, B for a Monte Carlo batch) through the phases
of a :class:`~symascent.closedloop.flightplan.FlightPlan`: at each step start the time-triggered
transitions due there, the phase's guidance call when due, then the step; a transition that falls inside
a step (a state trigger crossing zero, a transition timed after an event, the end of the flight) splits
that step exactly: partial step to the crossing, the jump map, the rest of the step in the next phase
with the same noise sample.  With ``record`` it returns the operation list and the state before every
operation (:class:`Flight`); LinCov replays that list with Jacobians.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from symascent.closedloop.assembly import MEM_BLOCKS, NOISE, STATE, ClosedLoop
from symascent.closedloop.flightplan import EPS_S, FlightPlan, ascent_plan
from symascent.closedloop.kernels import NumericMaps, SingleKernels, wrap
from symascent.closedloop.oplist import Flight, FlightFailed, Op
from symascent.closedloop.span import SpanRunner
from symascent.fsw.ekf import count_rejections, recovery_force
from symascent.math import orbit

_EPS = EPS_S
_TRUTH_NAMES = {"r_i", "v_i", "q_ib", "omega_b", "m"}
_PEG_NAMES = {b.name for b in MEM_BLOCKS}
_OMEGA = STATE.slice("omega_b")
_TGO = STATE.slice("tgo_prev").start


def _block_at(i: int) -> str:
    return next(bl.name for bl in STATE.blocks if STATE.slice(bl.name).start <= i < STATE.slice(bl.name).stop)


# ------------------------------------------------------------------------------------------------
# the walk

@dataclass
class WalkState:
    """Per-sample bookkeeping of a batch walk."""
    phase: np.ndarray                 # (B,) phase index
    k_entry: np.ndarray               # (B,) step of the phase entry
    times: dict                       # transition name -> (B,) time (NaN until it happened)
    done: np.ndarray
    reason: list
    marks: dict = field(default_factory=dict)   # transition name -> (B, n) state right after it
    measured: dict = field(default_factory=dict)   # sensor -> (B, 4) counts: scheduled, delivered, accepted, forced
    #                                                (a component beyond the gate used by the recovery rule)
    rejected: dict = field(default_factory=dict)   # sensor -> (B, m) consecutive rejections per component (FSW memory)


def _time_of(plan: FlightPlan, tr, ws: WalkState, b: int) -> float | None:
    if tr.at_s is not None:
        return tr.at_s
    if tr.after is not None:
        t0 = ws.times[tr.after][b]
        return None if np.isnan(t0) else t0 + tr.delay_s
    return None


class Walker:
    """One forward walk of a flight plan over a batch of states (see the module docstring)."""

    def __init__(self, plan: FlightPlan, kern, noise, record: bool = False, observer=None,
                 max_steps: int | None = None, gains=None, ekf=None, const_noise: np.ndarray | None = None):
        """``kern``: how maps are evaluated (:class:`SingleKernels` or a batch); ``noise(k)`` → (B, nw);
        ``observer``: an object with ``before(k, t, Z, act, ws)`` and ``after(k, t, t_end, Z, Znew, act, ws)``
        called around every step (Monte Carlo histories); ``gains(sensor, k)``: the nominal's (P̂⁻, H) of the
        measurement update of step k, LinCov's gain, applied to every sample's own residual (the
        ``nominal_gain_`` map; default: the update with a zero P̂⁻, a gain of zero: the nominal, whose residuals
        are zero, is the same for any gain); ``ekf``: instead, every sample carries its own filter covariance
        (a :class:`~symascent.closedloop.aiding.FilterCovariances` of the nominal: P̂(t0) and the transitions
        between updates), updated by its own measurements.  ``const_noise``: the one noise sample (B, nw) that
        ``noise`` returns at every step (the nominal's zeros): runs of plain steps may then go in one compiled
        call (:mod:`symascent.closedloop.span`)."""
        self.plan, self.kern, self.noise, self.record, self.observer = plan, kern, noise, record, observer
        self.const_noise = const_noise
        self.max_steps = max_steps
        self.gains, self.ekf = gains, ekf
        self.ops, self.zs = [], []

    # recording (nominal only: a batch of one)
    def _rec(self, op: Op, z):
        if self.record:
            self.ops.append(op)
            self.zs.append(np.array(z, float))

    def run(self, Z0: np.ndarray):
        plan = self.plan
        Z = np.array(Z0, float)
        B = Z.shape[0]
        ws = WalkState(np.zeros(B, int), np.zeros(B, int), {t.name: np.full(B, np.nan) for t in plan.transitions},
                       np.zeros(B, bool), [""] * B)
        ws.marks = {t.name: np.full((B, Z.shape[1]), np.nan) for t in plan.transitions}
        ws.measured = {me.name: np.zeros((B, 4), int) for me in plan.measurements}
        ws.rejected = {me.name: np.zeros((B, me.size), int) for me in plan.measurements}
        self.P = None if self.ekf is None else np.repeat(self.ekf.P0[None], B, axis=0)   # per-sample P̂
        self.ws = ws
        self.stale = np.ones(B, bool)          # closed-form crossing times to evaluate again
        self.guided = np.array([ph.call is not None for ph in plan.phases])   # phases with PEG calls
        if any(tr.state_index is None for tr in plan.failures):
            self._healthy = lambda Znew, act: False         # a general failure trigger: always look
        fl = [tr for tr in plan.failures if tr.state_index is not None]
        self.mon_cols = np.r_[np.arange(_OMEGA.start, _OMEGA.stop), _TGO, [tr.state_index for tr in fl]].astype(int)
        self.mon_levels = [float(tr.params[0]) for tr in fl]
        self.cross = {}
        # per phase: its time-triggered exits, and whether a trigger without a closed form leaves it
        # (only the phases that have any); those into another phase are what _grid_transitions applies
        self.timed = {i: trs for i, ph in enumerate(plan.phases)
                      if (trs := [tr for tr in plan.leaving(ph.name) if not tr.state_triggered])}
        self.grid = {i: g for i, trs in self.timed.items() if (g := [tr for tr in trs if tr.target is not None])}
        self.generic = np.array([any(tr.state_triggered and tr.crossing is None for tr in plan.leaving(ph.name))
                                 for ph in plan.phases])
        end = plan.end.name
        span = None
        if self.const_noise is not None and SpanRunner.applies(self, self.kern, B):
            span = SpanRunner(self, self.kern, self.const_noise[0])
        k = 0
        while not ws.done.all():
            t = k * plan.dt_s
            if t > plan.t_max_s or (self.max_steps is not None and k >= self.max_steps):
                for b in np.where(~ws.done)[0]:
                    ph = plan.phases[ws.phase[b]]
                    tgo = f", PEG t_go {Z[b, _TGO]:.4g} s" if ph.call is not None else ""
                    ws.reason[b] = ws.reason[b] or (f"{'MECO' if end == 'meco' else end} not reached by "
                                                    f"sim.t_max_s = {plan.t_max_s} s (still in phase {ph.name}{tgo})")
                    ws.done[b] = True
                break
            if span is not None:
                n = span.run(k, Z)
                if n:
                    k += n
                    continue
            Z = self.step(k, t, Z)
            k += 1
        self.n_steps = k
        return Z

    def step(self, k: int, t: float, Z: np.ndarray) -> np.ndarray:
        # (what makes a step plain is decided again, for runs of them, by span.SpanRunner: keep the two in step)
        plan, kern, ws = self.plan, self.kern, self.ws
        t_end = (k + 1) * plan.dt_s
        act = ~ws.done
        Wk = self.noise(k)
        if self.observer is not None:
            self.observer.before(k, t, Z, act, ws)
        self._start_maps = []                  # (map name, samples) applied at this step start
        self._grid_transitions(k, t, Z, act)
        self._measurements(k, t, Z, Wk, act)
        self._calls(k, t, Z, act)
        t_cross = self._crossings(t, t_end, Z, act)
        special = self._due_inside(t, t_end, t_cross, act)
        H = np.full(len(Z), plan.dt_s)
        i0 = ws.phase[0]
        if (ws.phase == i0).all() and act.all() and not special.any():
            # the whole batch in one phase (most steps): no masking, one copy of the kernel's output
            Znew = np.array(kern.step(plan.phases[i0].mode, Z, Wk, t, H))
        else:
            Znew = Z.copy()
            for i, ph in enumerate(plan.phases):
                sel = (ws.phase == i) & act & ~special
                if sel.any():
                    Znew[sel] = kern.step(ph.mode, Z, Wk, t, H)[sel]
        # generic state triggers without a closed form: a sign change over the full step
        if self.generic.any():
            for b in np.where(act & ~special & self.generic[ws.phase])[0]:
                if self._bracketed(b, t, t_end, Z[b], Znew[b], t_cross):
                    special[b] = True
        if self.record and act[0] and not special[0]:
            self._rec(Op("step", t, plan.dt_s, plan.phases[ws.phase[0]].mode, k), Z[0])
        for b in np.where(special & act)[0]:
            Znew[b] = self._split_step(b, k, t, t_end, Z[b], Wk[b], t_cross)
        if plan.closed_loop:
            self._monitor(t, t_end, Z, Znew, act)
        else:
            self._nonfinite(t, Znew, act)
        if self.observer is not None:
            self.observer.after(k, t, t_end, Z, Znew, act, ws)
        return Znew

    # -- physical failures ---------------------------------------------------------------------------
    def _fail(self, b, cause, te, detail=""):
        ws = self.ws
        ph = self.plan.phases[ws.phase[b]].name
        ws.reason[b] = ws.reason[b] or f"{cause} at t = {te:.2f} s in phase {ph}{f' ({detail})' if detail else ''}"
        ws.done[b] = True

    def _nonfinite(self, t, Znew, act):
        """The only failure a plan over another state layout (e.g. a truth-only flight) is checked for."""
        for b in np.where(act & ~np.isfinite(Znew).all(axis=1))[0]:
            self._fail(b, "non-finite state", t)

    def _healthy(self, Znew, act) -> bool:
        """A conservative quick test that no sample needs :meth:`_monitor`'s look (most steps): one sum
        for finiteness and the few monitored components (scalar arithmetic for a batch of one)."""
        plan = self.plan
        if not math.isfinite(float(Znew.sum())) and not np.isfinite(Znew[act]).all():
            return False
        lim2 = np.radians(plan.max_body_rate_dps) ** 2
        if len(Znew) == 1:
            if not act[0]:
                return True
            w0, w1, w2, tgo, *lev = Znew[0, self.mon_cols].tolist()
            if w0 * w0 + w1 * w1 + w2 * w2 > lim2 or (self.guided[self.ws.phase[0]] and not tgo > 0):
                return False
            return all(v > lv for v, lv in zip(lev, self.mon_levels))
        V = Znew[:, self.mon_cols]
        bad = np.einsum("ij,ij->i", V[:, :3], V[:, :3]) > lim2
        bad |= self.guided[self.ws.phase] & ~(V[:, 3] > 0)
        for j, lv in enumerate(self.mon_levels):
            bad |= V[:, 4 + j] <= lv
        return not (bad & act).any()

    def _monitor(self, t, t_end, Z, Znew, act):
        """Physical failures over the step [t, t_end] of the samples active at its start, named with their
        cause, time and phase: a non-finite state (by the part of it that went first: guidance memory,
        attitude, or the state blocks named), a true body rate beyond ``plan.max_body_rate_dps``, PEG
        t_go non-finite or non-positive in a guidance phase, and the plan's failure transitions
        (propellant depletion).  Numpy on the batch (no map call for ``state_index`` triggers)."""
        if self._healthy(Znew, act):
            return
        plan, ws = self.plan, self.ws
        live = act.copy()
        for ZZ, tt, start in ((Z, t, True), (Znew, t_end, False)):
            fin = np.isfinite(ZZ)
            for b in np.where(live & ~fin.all(axis=1))[0]:
                blocks = [bl.name for bl in STATE.blocks if not fin[b, STATE.slice(bl.name)].all()]
                truth = [n for n in blocks if n in _TRUTH_NAMES]
                maps = [nm for nm, sel in getattr(self, "_start_maps", []) if sel[b]] if start else []
                where = f"after {', '.join(maps)}" if maps else ""
                sep = " " if where else ""
                if not truth and set(blocks) & _PEG_NAMES:
                    self._fail(b, "guidance did not converge", tt, f"PEG {', '.join(blocks)} non-finite{sep}{where}")
                elif "omega_b" in blocks or "q_ib" in blocks:
                    self._fail(b, "attitude diverged", tt, "body rate non-finite")
                else:
                    self._fail(b, "non-finite state", tt, ", ".join(blocks))
                live[b] = False
        rate = np.degrees(np.sqrt(np.sum(Znew[:, _OMEGA] ** 2, axis=1)))
        for b in np.where(live & (rate > plan.max_body_rate_dps))[0]:
            self._fail(b, "attitude diverged", t_end,
                       f"body rate {rate[b]:.4g} deg/s > sim.max_body_rate_dps = {plan.max_body_rate_dps:g}")
            live[b] = False
        guided = self.guided[ws.phase]
        tgo = Znew[:, _TGO]
        for b in np.where(live & guided & ~(tgo > 0))[0]:
            self._fail(b, "guidance did not converge", t_end, f"PEG t_go = {tgo[b]:.4g} s")
            live[b] = False
        for tr in plan.failures:
            p = np.array(tr.params, float)
            sel = live if tr.source == "*" else live & (ws.phase == plan.phase_index(tr.source))
            if tr.state_index is not None:          # vectorised, no map call
                F0, F1 = Z[:, tr.state_index] - p[0], Znew[:, tr.state_index] - p[0]
            else:
                F0, F1 = np.full(len(Z), np.nan), np.full(len(Z), np.nan)
                for b in np.where(sel)[0]:
                    F0[b] = self.kern.trigger1(tr.trigger, Z[b], t, p)
                    F1[b] = self.kern.trigger1(tr.trigger, Znew[b], t_end, p)
            for b in np.where(sel & (F0 > 0) & (F1 <= 0))[0]:
                t1 = min(t_end, ws.times[plan.end.name][b]) if ws.done[b] else t_end
                te = t + (t1 - t) * F0[b] / (F0[b] - F1[b])
                what = (f"{_block_at(tr.state_index)} fell to {p[0]:g} before {plan.end.name}"
                        if tr.state_index is not None else f"trigger {tr.trigger} crossed zero")
                self._fail(b, tr.failure, te, what)
                ws.times[tr.name][b] = te
                live[b] = False

    # -- pieces of a step ---------------------------------------------------------------------------
    def _grid_transitions(self, k, t, Z, act):
        """Time-triggered transitions due at this step start (a chain of them is applied in order)."""
        plan, ws = self.plan, self.ws
        for _ in range(len(plan.transitions)):
            fired = False
            for i, trs in self.grid.items():       # (phase order; the others have none to apply)
                sel = (ws.phase == i) & act
                if not sel.any():
                    continue
                for tr in trs:
                    if tr.at_s is not None:
                        due = sel if abs(tr.at_s - t) < _EPS else np.zeros_like(sel)
                    else:
                        ts = ws.times[tr.after] + tr.delay_s
                        due = sel & (np.abs(ts - t) < _EPS)
                    if due.any():
                        self._apply(tr, due, k, t, Z)
                        fired = True
            if not fired:
                return

    def _apply(self, tr, sel, k, t, Z):
        """A transition at a step start for the selected samples (jump map, phase switch, time, mark)."""
        ws = self.ws
        if tr.jump is not None:
            if self.record:
                self._rec(Op(tr.jump, t, k=k, role="jump", transition=tr.name), Z[0])
            Zj = self.kern.map(tr.jump, Z, t)
            Z[sel] = Zj[sel]
            self._start_maps.append((f"{tr.jump} (transition {tr.name})", sel))
        self.stale |= sel
        ws.phase[sel] = self.plan.phase_index(tr.target)
        ws.k_entry[sel] = k
        ws.times[tr.name][sel] = t
        ws.marks[tr.name][sel] = Z[sel]

    def _measurements(self, k, t, Z, W, act):
        """The measurement updates due at this step start (every sensor's period from lift-off), applied to
        the samples whose filter use condition holds (``Measurement.available``; the others keep their state
        and P̂: their measurement is scheduled, not delivered).  The gate-recovery rule
        (``Measurement.recover_after``, :func:`symascent.fsw.ekf.recovery_force`): each sample's count of
        delivered fixes rejected in a row, per residual component, is flight-software memory kept here
        beside the state (like P̂); a component whose count has reached it is forced into the update."""
        plan, ws = self.plan, self.ws
        for me in plan.measurements:
            if k == 0 or k % plan.measurement_steps(me):
                continue
            use = act
            if me.available is not None:
                use = act & (self.kern.use(me.available, Z, t, np.array(me.params, float)) >= 0)
            if self.record:
                self._rec(Op(me.map, t, k=k, role="update", sensor=me.name, used=bool(use[0])), Z[0])
            if self.ekf is not None:                 # the sample's own P̂: propagate it to now, update it
                tr = self.ekf.transition.get((me.name, k))
                if tr is not None and act.all():       # (no fancy-indexed copies of the B P̂s: same numbers)
                    self.P = tr(self.P)
                elif tr is not None:
                    self.P[act] = tr(self.P[act])
            if not use.any():
                ws.measured[me.name][act, 0] += 1
                if self.record:
                    self.ops[-1].valid = False
                continue
            rej = ws.rejected[me.name]
            F = recovery_force(rej, me.recover_after)
            if self.ekf is not None:
                Zu, acc, valid, used, passed, Pn = self.kern.update_own(me.map, Z, W, t, self.P, F)
                self.P[use] = Pn[use]
            elif self.gains is not None:
                Zu, acc, valid, used, passed = self.kern.update_gain("nominal_gain_" + me.map, Z, W, t,
                                                                     *self.gains(me.name, k), F)
            else:
                Zu, acc, valid, used, passed = self.kern.update(me.map, Z, W, t, None, F)
            Z[use] = Zu[use]
            delivered = (valid > 0.5) & use
            forced = delivered & ((used > 0.5) & ~(passed > 0.5)).any(axis=1)   # used beyond the gate
            ws.measured[me.name][act] += np.stack([np.ones(len(Z), int), delivered, (acc > 0.5) & use,
                                                   forced], axis=1)[act]
            rej[act] = count_rejections(rej, delivered, used)[act]
            if self.record:
                self.ops[-1].valid = bool(valid[0] > 0.5 and use[0])
            self._start_maps.append((f"{me.map} (measurement)", use))
            self.stale |= use

    def _calls(self, k, t, Z, act):
        plan, ws = self.plan, self.ws
        for i, ph in enumerate(plan.phases):
            if ph.call is None:
                continue
            kp = plan.call_steps(ph)
            need = (ws.phase == i) & act & (k > ws.k_entry) & ((k - ws.k_entry) % kp == 0)
            if need.any():
                if self.record:
                    self._rec(Op(ph.call, t, k=k, role="call"), Z[0])
                Zu = self.kern.map(ph.call, Z, t)
                if need.all():
                    Z[:] = Zu
                else:
                    Z[need] = Zu[need]
                self._start_maps.append((f"{ph.call} (guidance call)", need))
                self.stale |= need

    def _crossings(self, t, t_end, Z, act) -> dict:
        """Closed-form crossing times of the state triggers leaving each sample's phase (NaN: none).

        A closed form is valid while the state it reads is frozen (between guidance calls and jumps), so it
        is evaluated again only after a call, a jump or a phase entry (``self.stale``)."""
        plan, ws = self.plan, self.ws
        out = {}
        for tr in plan.events:
            if tr.crossing is None:
                continue
            sel = (ws.phase == plan.phase_index(tr.source)) & act
            te = np.full(len(Z), np.nan)
            if sel.any():
                cache = self.cross.setdefault(tr.name, np.full(len(Z), np.nan))
                if (self.stale & sel).any():
                    tc = self.kern.crossing(tr.crossing, Z, np.array(tr.params, float))
                    upd = self.stale & sel
                    cache[upd] = tc[upd]
                tc = cache
                due = sel & (tc < t_end - _EPS)
                te[due] = np.maximum(tc[due], t)
            out[tr.name] = te
        self.stale[:] = False
        return out

    def _due_inside(self, t, t_end, t_cross, act) -> np.ndarray:
        """Samples with a transition inside this step (closed-form triggers, times after events, the end)."""
        ws = self.ws
        due = np.zeros(len(act), bool)
        for te in t_cross.values():
            due |= ~np.isnan(te)
        for i, timed in self.timed.items():
            sel = (ws.phase == i) & act
            if not sel.any():
                continue
            for tr in timed:
                T = tr.at_s if tr.at_s is not None else ws.times[tr.after] + tr.delay_s
                inside = (T < t_end + _EPS) if tr.target is None else ((t + _EPS < T) & (T < t_end - _EPS))
                due |= sel & inside
        return due & act

    def _bracketed(self, b, t, t_end, z0, z1, t_cross) -> bool:
        ph = self.plan.phases[self.ws.phase[b]]
        for tr in self.plan.leaving(ph.name):
            if tr.state_triggered and tr.crossing is None:
                p = np.array(tr.params, float)
                if self.kern.trigger1(tr.trigger, z0, t, p) > 0 >= self.kern.trigger1(tr.trigger, z1, t_end, p):
                    return True
        return False

    def _next_transition(self, b, t0, ts, t_end, z, w, t_cross):
        """The first transition of sample b's phase in (ts, t_end]: (transition, time) or (None, None)."""
        plan, ws = self.plan, self.ws
        ph = plan.phases[ws.phase[b]]
        best = (None, None)
        for tr in plan.leaving(ph.name):
            if tr.state_triggered:
                if tr.crossing is not None:
                    tc = t_cross.get(tr.name)
                    te = tc[b] if tc is not None and not np.isnan(tc[b]) else None
                    if te is None and ts > t0:            # phase entered inside this step: evaluate it now
                        tcb = self.kern.crossing1(tr.crossing, z, np.array(tr.params, float))
                        te = max(tcb, ts) if tcb < t_end - _EPS else None
                else:
                    te = self._secant(tr, ph.mode, z, w, ts, t_end)
                if te is not None and (best[1] is None or te < best[1]):
                    best = (tr, te)
                continue
            T = _time_of(plan, tr, ws, b)
            if T is None:
                continue
            lim = t_end + _EPS if tr.target is None else t_end - _EPS
            if T < lim and T > ts - _EPS and (best[1] is None or T < best[1]):
                best = (tr, T)
        return best

    def _secant(self, tr, mode, z, w, ts, t_end, tol_s: float = 1e-12, iters: int = 60):
        """Crossing time of a trigger inside [ts, t_end] by the Illinois (bracketed secant) method on the
        partial step (a root finder, not a derivative)."""
        kern, p = self.kern, np.array(tr.params, float)

        def psi(tau):
            zz = z if tau == 0.0 else kern.step1(mode, z, w, ts, tau)
            return kern.trigger1(tr.trigger, zz, ts + tau, p)

        a, b = 0.0, t_end - ts
        fa, fb = psi(a), psi(b)
        if not (fa > 0 >= fb):
            return None
        side = 0
        for _ in range(iters):
            c = (a * fb - b * fa) / (fb - fa)
            fc = psi(c)
            if abs(fc) == 0.0 or (b - a) < tol_s:
                break
            if fc > 0:
                a, fa = c, fc
                if side == 1:
                    fb /= 2
                side = 1
            else:
                b, fb = c, fc
                if side == -1:
                    fa /= 2
                side = -1
        return ts + c

    def _split_step(self, b, k, t, t_end, z, w, t_cross):
        """The step of sample b cut at every transition inside it (partial steps, jump maps)."""
        plan, kern, ws = self.plan, self.kern, self.ws
        ts, ref = t, ""
        while True:
            tr, te = self._next_transition(b, t, ts, t_end, z, w, t_cross)
            mode = plan.phases[ws.phase[b]].mode
            if tr is None:
                if self.record:
                    self._rec(Op("step", ts, t_end - ts, mode, k, t_ref=ref), z)
                return kern.step1(mode, z, w, ts, t_end - ts)
            if self.record:
                self._rec(Op("step", ts, te - ts, mode, k, t_ref=ref, end_ref=tr.name), z)
            z = kern.step1(mode, z, w, ts, te - ts)
            ws.times[tr.name][b] = te
            if tr.target is None:
                ws.marks[tr.name][b] = z
                ws.done[b] = True
                return z
            if self.record:
                self._rec(Op(tr.jump or "identity", te, k=k, role="event" if tr.state_triggered else "jump",
                             transition=tr.name), z)
            if tr.jump is not None:
                z = kern.map1(tr.jump, z, te)
            ws.marks[tr.name][b] = z
            ws.phase[b] = plan.phase_index(tr.target)
            ws.k_entry[b] = k
            self.stale[b] = True
            ts, ref = te, tr.name


# ------------------------------------------------------------------------------------------------
# the nominal (a batch of one)

def fly(cl: ClosedLoop, z0: np.ndarray, noise=None, funcs=None, design=None, record=True,
        plan: FlightPlan | None = None, gains=None, ekf=None) -> Flight:
    """Fly one trajectory.  ``noise(k)`` gives the noise sample of step k (default: none); ``gains`` the
    nominal's gains of the measurement updates (:class:`Walker`; an aided Monte Carlo sample with the
    nominal gains flies with ``nominal.filter_cov.gains``), ``ekf`` its own filter covariance instead.

    ``funcs`` maps map names ('step_vr', ..., 'peg_init', 'peg_update', 'fc_event', ...) to numeric
    callables returning numpy; by default the plan's CasADi Functions are used."""
    t_wall = time.perf_counter()
    plan = plan or ascent_plan(cl)
    funcs = NumericMaps(plan, funcs)
    d = cl.design0() if design is None else np.asarray(design, float)
    w0 = np.zeros((1, NOISE.n))
    nz = (lambda k: w0) if noise is None else (lambda k: np.asarray(noise(k), float).reshape(1, -1))
    wk = Walker(plan, SingleKernels(funcs, d, cl.k), nz, record=record, gains=gains, ekf=ekf,
                const_noise=w0 if noise is None else None)
    Z = wk.run(np.asarray(z0, float).reshape(1, -1))
    ws = wk.ws
    if ws.reason[0]:
        raise FlightFailed(ws.reason[0])
    zs = wk.zs + [Z[0].copy()]
    times = {n: float(v[0]) for n, v in ws.times.items()}
    marks = {}
    if record:
        marks = _marks(wk.ops, plan)
    fl = Flight(wk.ops, np.array(zs) if record else Z, times, marks, wk.n_steps, plan, time.perf_counter() - t_wall)
    if record and plan.measurements and gains is None and ekf is None:
        from symascent.closedloop.aiding import nominal_filter_covariances
        fl.filter_cov = nominal_filter_covariances(cl, fl)
    return fl


def _marks(ops: list, plan: FlightPlan) -> dict:
    """Index of the state right after each transition in a recorded op list."""
    out = {}
    for j, op in enumerate(ops):
        if op.transition:
            out[op.transition] = j + 1
        if op.end_ref and plan.transition(op.end_ref).target is None:
            out[op.end_ref] = j + 1
    # transitions without a jump at a step start: the state before the first op at their time
    for tr in plan.transitions:
        if tr.name not in out and tr.jump is None and tr.at_s is not None:
            out[tr.name] = next(j for j, op in enumerate(ops) if op.t >= tr.at_s - _EPS)
    return out


def numeric_functions(plan_or_cl, compiled: bool = False) -> dict:
    """Numeric callables (numpy in, numpy out) of a plan's maps, for :func:`fly`."""
    from symascent.io.compile import compile_many
    plan = plan_or_cl if isinstance(plan_or_cl, FlightPlan) else ascent_plan(plan_or_cl)
    pre = {}
    if compiled:                      # compiled together: one compiler process per core
        # the steps, the guidance calls, the jumps and the closed-form crossing times: every map of a step
        # without a transition (the span runs, :mod:`symascent.closedloop.span`, need all of them compiled)
        own = ({ph.call for ph in plan.phases} | {tr.jump for tr in plan.transitions}
               | {tr.crossing for tr in plan.transitions}) - {None}
        names = [k for k in plan.maps if k.startswith("step_") or k in own]
        pre = dict(zip(names, (wrap(f) for f in compile_many([plan.maps[k] for k in names]))))
    return NumericMaps(plan, pre)


def nominal(cl: ClosedLoop, compiled: bool = False, plan: FlightPlan | None = None) -> Flight:
    """The error-free, noise-free reference flight."""
    z0 = cl.initial_state()
    plan = plan or ascent_plan(cl)
    return fly(cl, z0, funcs=numeric_functions(plan, compiled), plan=plan)


def summary(cl: ClosedLoop, fl: Flight) -> dict:
    """The nominal summary of design note §5 (without wall_s)."""
    sc = cl.scenario
    zm = STATE.unpack(fl.z_meco)
    ins = orbit.insertion_dict(zm["r_i"], zm["v_i"], sc.planet.radius_m)
    m_meco = float(zm["m"][0])
    return {"case": sc.meta.name, "burn_time_s": float(fl.t_meco), "t_fine_count_s": float(fl.t_fc),
            "meco_mass_kg": m_meco, "propellant_kg": sc.vehicle.wet_mass_kg - m_meco,
            "insertion": ins, "insertion_error": orbit.insertion_error(ins, sc.target)}
