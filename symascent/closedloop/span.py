"""Runs of plain steps of a batch-of-one walk in one compiled call (issue 13: the walk in compiled code).

A step of the nominal at which nothing happens but the phase's guidance call and the step itself — no
transition due at its start or inside it, no measurement, no state trigger crossing inside it, no failure —
is a fixed sequence of compiled kernel calls: the call, the closed-form crossing times it makes stale, the
step.  :class:`SpanRunner` runs up to :data:`SPAN` such steps in one call of the C chain driver
(:func:`symascent.io.cmap.chain`), then decides from the outputs, exactly as the step-by-step walk decides
(the same comparisons on the same numbers), how many of them were plain: the first step whose crossing falls
inside it, or whose state the failure monitor would look at, and every step after it, are discarded and
walked one at a time by :class:`~symascent.closedloop.flight.Walker`.  The kernels are the ones the walk
calls, on the same inputs, so the recorded operations and states are the same, bit for bit.  It runs only
where that holds by construction: a closed-loop plan (its failure monitor's state layout), a batch of one,
noise-free (the nominal), compiled kernels, no observer, no filter covariance carried, every failure trigger
on a state component.
"""
from __future__ import annotations

import numpy as np

from symascent.closedloop.flightplan import EPS_S
from symascent.closedloop.oplist import Op

#: steps a chain call runs (those past the first non-plain one are discarded: at most one call's worth)
SPAN = 64


class SpanRunner:
    """The span fast path of one :class:`~symascent.closedloop.flight.Walker` (see the module docstring)."""

    def __init__(self, walker, kern, w0: np.ndarray):
        self.wk, self.kern, self.w0 = walker, kern, np.asarray(w0, float).ravel()
        self.chains: dict = {}
        plan = walker.plan
        self.dt = plan.dt_s
        self.crossers = {i: [tr for tr in plan.events if tr.crossing is not None and tr.source == ph.name]
                         for i, ph in enumerate(plan.phases)}
        self.lim2 = np.radians(plan.max_body_rate_dps) ** 2

    @staticmethod
    def applies(walker, kern, B: int) -> bool:
        return (B == 1 and walker.plan.closed_loop and walker.observer is None and walker.ekf is None
                and hasattr(kern, "chain") and all(tr.state_index is not None for tr in walker.plan.failures))

    def _chain(self, i: int, with_call: bool):
        key = (i, with_call)
        if key not in self.chains:
            ph = self.wk.plan.phases[i]
            stages = []
            if with_call:
                stages.append((ph.call, ("z", "row", "k"), True))
                stages += [(tr.crossing, ("z", np.array(tr.params, float), "k"), False) for tr in self.crossers[i]]
            stages.append(("step_" + ph.mode, ("z", self.w0, "row", np.array([self.dt]), "d", "k"), True))
            self.chains[key] = self.kern.chain(stages, SPAN)
        return self.chains[key]

    def run(self, k: int, Z: np.ndarray) -> int:
        """Walk the plain steps from step k on (Z (1, n) updated in place); returns how many (0: none)."""
        wk, plan = self.wk, self.wk.plan
        ws = wk.ws
        if ws.done[0]:
            return 0
        i = int(ws.phase[0])
        if wk.generic[i]:
            return 0
        ph = plan.phases[i]
        with_call = False
        if ph.call is not None:
            kp = plan.call_steps(ph)
            with_call = k > ws.k_entry[0] and (k - ws.k_entry[0]) % kp == 0
            if with_call and kp != 1:
                return 0
        ch = self._chain(i, with_call)
        if ch is None:                            # a map not compiled: step by step
            return 0
        n = SPAN
        if wk.max_steps is not None:
            n = min(n, wk.max_steps - k)
        kk = np.arange(k, k + n)
        t = kk * self.dt
        t_end = (kk + 1) * self.dt
        ok = t <= plan.t_max_s
        for me in plan.measurements:
            ms = plan.measurement_steps(me)
            ok &= (kk == 0) | (kk % ms != 0)
        for tr in wk.grid.get(i, ()):
            ts = tr.at_s if tr.at_s is not None else ws.times[tr.after][0] + tr.delay_s
            ok &= ~(np.abs(ts - t) < EPS_S)
        for tr in wk.timed.get(i, ()):
            T = tr.at_s if tr.at_s is not None else ws.times[tr.after][0] + tr.delay_s
            inside = (T < t_end + EPS_S) if tr.target is None else ((t + EPS_S < T) & (T < t_end - EPS_S))
            ok &= ~inside
        if ph.call is not None:
            ok &= ((kk > ws.k_entry[0]) & ((kk - ws.k_entry[0]) % kp == 0)) == with_call
        if not with_call and self.crossers[i]:
            if wk.stale[0] or any(tr.name not in wk.cross for tr in self.crossers[i]):
                return 0                          # the walk evaluates the crossing times first
            for tr in self.crossers[i]:
                ok &= ~(wk.cross[tr.name][0] < t_end - EPS_S)
        n = int(np.argmin(ok)) if not ok.all() else n
        if n == 0:
            return 0
        # the "row" inputs: the call's and the step's time (the crossings have none)
        rows = ([[t[:n]]] + [[] for _ in self.crossers[i]] if with_call else []) + [[t[:n]]]
        outs = ch(Z[0], n, rows)
        Zs = outs[-1][0][:n]
        bad = self._unhealthy(Zs, i)
        if with_call:
            for s, tr in enumerate(self.crossers[i]):
                bad |= outs[1 + s][0][:n, 0] < t_end[:n] - EPS_S
        if bad.any():
            n = int(np.argmax(bad))
            if n == 0:
                return 0
        self._record(k, n, t, Z[0], outs, with_call, ph)
        if with_call:
            for s, tr in enumerate(self.crossers[i]):      # (the walk creates an entry on its first evaluation)
                wk.cross.setdefault(tr.name, np.full(1, np.nan))[0] = outs[1 + s][0][n - 1, 0]
            wk.stale[:] = False
        Z[0] = Zs[n - 1]
        return n

    def _unhealthy(self, Zs: np.ndarray, i: int) -> np.ndarray:
        """The rows the walk's failure monitor would look at (its quick health test for a batch of one, by row)."""
        wk = self.wk
        V = Zs[:, wk.mon_cols]
        with np.errstate(over="ignore", invalid="ignore"):   # (rows past a failure: discarded, not warned about)
            bad = ~np.isfinite(Zs).all(axis=1)
            bad |= V[:, 0] * V[:, 0] + V[:, 1] * V[:, 1] + V[:, 2] * V[:, 2] > self.lim2
            if wk.guided[i]:
                bad |= ~(V[:, 3] > 0)
            for j, lv in enumerate(wk.mon_levels):
                bad |= ~(V[:, 4 + j] > lv)
        return bad

    def _record(self, k, n, t, z0, outs, with_call, ph):
        wk = self.wk
        if not wk.record:
            return
        ts = t[:n].tolist()
        after = outs[-1][0][:n].copy()
        before = np.vstack([z0[None], after[:n - 1]])
        mid = outs[0][0][:n].copy() if with_call else before      # the state the step starts from
        for m in range(n):
            if with_call:
                wk.ops.append(Op(ph.call, ts[m], k=k + m, role="call"))
                wk.zs.append(before[m])
            wk.ops.append(Op("step", ts[m], self.dt, ph.mode, k + m))
            wk.zs.append(mid[m])
