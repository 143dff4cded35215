"""A batch of Monte Carlo samples flown through the flight plan by the one forward walk
(:class:`symascent.closedloop.flight.Walker`) on compiled kernels mapped over the batch; per-sample
phases, exact event crossings (split steps) and exact end times."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.closedloop.flight import Flight, Walker
from symascent.closedloop.flightplan import EPS_S, FlightPlan, ascent_plan
from symascent.closedloop.outputs import KEY_POINTS
from symascent.io.compile import compile_many, numpy_call
from symascent.montecarlo.sampling import draw, max_steps

HIST_EVERY_S = 1.0   # decimation of the stored time histories (plots); key points are exact


class BatchKernels:
    """Compiled maps of a flight plan mapped over a batch of B samples (numpy in/out, zero-copy)."""

    def __init__(self, cl: ClosedLoop, B: int, plan: FlightPlan | None = None):
        self.B = B
        plan = plan or ascent_plan(cl)
        base = {k: f for k, f in plan.maps.items() if k.startswith("step_") or
                any(k in (t.jump, t.crossing, t.trigger if t.state_index is None else None)
                    for t in plan.transitions) or
                any(k == ph.call for ph in plan.phases)}
        compiled = dict(zip(base, compile_many(list(base.values()))))
        self.single = {k: numpy_call(f) for k, f in compiled.items()}
        # a serial map: for kernels this small (1–3 µs per sample-step) CasADi's thread map costs
        # 4–7x more than it saves; parallelism comes from --workers / Dask instead
        self.batch = {k: numpy_call(f.map(B)) for k, f in compiled.items()}
        self.d = cl.design0()

    def step(self, mode, Z, W, t, H):
        B = Z.shape[0]
        (zn,) = self.batch["step_" + mode](Z.T, W.T, np.full((1, B), t), np.asarray(H, float).reshape(1, B),
                                           np.tile(self.d[:, None], (1, B)))
        return zn.T

    def map(self, name, Z, t):
        B = Z.shape[0]
        (zn,) = self.batch[name](Z.T, np.broadcast_to(np.asarray(t, float), (B,)).reshape(1, B))
        return zn.T

    def crossing(self, name, Z, p):
        B = Z.shape[0]
        (tc,) = self.batch[name](Z.T, np.tile(np.asarray(p, float).reshape(-1, 1), (1, B)))
        return tc.ravel()

    def step1(self, mode, z, w, t, h):
        return self.single["step_" + mode](z, w, t, h, self.d)[0].ravel()

    def map1(self, name, z, t):
        return self.single[name](z, t)[0].ravel()

    def trigger1(self, name, z, t, p) -> float:
        return float(self.single[name](z, t, p)[0].ravel()[0])

    def crossing1(self, name, z, p) -> float:
        return float(self.single[name](z, p)[0].ravel()[0])


@dataclass
class BatchResult:
    indices: np.ndarray          # (B,)
    ok: np.ndarray               # (B,) bool
    reason: list                 # per sample '' or failure reason
    sources: np.ndarray          # (B, SOURCES.n)
    t_fc: np.ndarray             # (B,) crossing time of the clock-aligned event
    t_meco: np.ndarray           # (B,) end time
    z_key: np.ndarray            # (B, 5, n) states at the key points (right after their transitions)
    z_hist: np.ndarray           # (B, H, n) states at the decimated history times (aligned after the event)


class HistoryObserver:
    """Decimated state histories (every HIST_EVERY_S, plots and σ histories); after the clock-aligned
    event at each sample's own time since its crossing (seed §7.1.1), by linear interpolation in a step."""

    def __init__(self, plan: FlightPlan, nominal: Flight, B: int):
        self.plan = plan
        self.aligned = plan.aligned_event.name
        self.end = plan.end.name
        self.hist_k = int(round(HIST_EVERY_S / plan.dt_s))
        self.t_nom_ev = nominal.event_times[self.aligned]
        ht = np.arange(0.0, nominal.t_end + 1e-9, HIST_EVERY_S)
        self.hist_times = np.append(ht[ht < nominal.t_end - 1e-9], nominal.t_end)
        self.post = self.hist_times > self.t_nom_ev
        self.z_hist = np.full((B, len(self.hist_times), STATE.n), np.nan)

    def before(self, k, t, Z, act, ws):
        if k % self.hist_k == 0:
            hi = int(round(t / HIST_EVERY_S))
            if hi < len(self.hist_times) and not self.post[hi]:
                pre = np.isnan(ws.times[self.aligned]) & act
                self.z_hist[pre, hi] = Z[pre]

    def after(self, k, t, t_end, Z, Znew, act, ws):
        t_ev = ws.times[self.aligned]
        for b in np.where(act & ~np.isnan(t_ev))[0]:
            for hi in np.where(self.post)[0]:
                ts = t_ev[b] + (self.hist_times[hi] - self.t_nom_ev)
                if t < ts <= t_end + EPS_S and np.isnan(self.z_hist[b, hi, 0]):
                    if hi == len(self.hist_times) - 1:
                        self.z_hist[b, hi] = ws.marks[self.end][b]
                    else:
                        a = (ts - t) / self.plan.dt_s
                        self.z_hist[b, hi] = (1 - a) * Z[b] + a * Znew[b]


def fly_batch(cl: ClosedLoop, kern: BatchKernels, nominal: Flight, root_seed: int, indices, force_fail=(),
              plan: FlightPlan | None = None) -> BatchResult:
    """Fly a batch of samples; the batch size must equal ``kern.B`` (pad with repeats)."""
    sc = cl.scenario
    plan = plan or nominal.plan
    B = kern.B
    indices = np.asarray(indices)
    K = max_steps(sc)
    draws = [draw(sc, root_seed, int(i), K) for i in indices]
    Z = np.array([np.asarray(cl.initial(d_.sources)).ravel() for d_ in draws])
    W = np.stack([d_.noise for d_ in draws], axis=1)      # (K, B, nw)
    for b, i in enumerate(indices):
        if int(i) in force_fail:
            Z[b, STATE.slice("m")] = np.nan                 # a sample forced to fail (tests)
    obs = HistoryObserver(plan, nominal, B)
    Z0 = Z.copy()
    wk = Walker(plan, kern, lambda k: W[min(k, K - 1)], observer=obs)
    wk.run(Z)
    ws = wk.ws
    z_key = np.full((B, len(KEY_POINTS), STATE.n), np.nan)
    for i, (name, ref) in enumerate(plan.key_points):
        z_key[:, i] = Z0 if ref == "start" else ws.marks[ref]
    reason = list(ws.reason)
    ok = np.array([r == "" for r in reason]) & np.all(np.isfinite(z_key[:, -1]), axis=1)
    for b in np.where(~ok)[0]:
        reason[b] = reason[b] or "incomplete"
    end = plan.end.name
    return BatchResult(indices, ok, reason, np.array([d_.sources for d_ in draws]), ws.times[plan.aligned_event.name],
                       ws.times[end], z_key, obs.z_hist)
