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
from symascent.io.cmap import serial_map
from symascent.io.compile import compile_many, numpy_call
from symascent.montecarlo.sampling import NoiseStream

HIST_EVERY_S = 1.0   # history spacing in the quiet middle of the flight (plots); key points are exact
HIST_FULL_UNTIL_S = 20.0     # every step before this (the 0–1 s body-rate transient, pitch-over, PEG engagement)
HIST_FULL_BEFORE_EVENT_S = 12.0  # ... and from this long before the nominal event to the end (the zoomed last 16 s)
# the state blocks kept in the histories: what the σ-history and hair figures read (dispersions and
# navigation errors); 24 of the state's 152 components
HIST_BLOCKS = ("r_i", "v_i", "q_ib", "omega_b", "m", "rh_i", "vh_i", "qh_ib")
HIST_COLS = np.concatenate([np.arange(STATE.slice(b).start, STATE.slice(b).stop) for b in HIST_BLOCKS])


def history_times(t_end: float, t_event: float, dt: float) -> np.ndarray:
    """The history grid of a flight ending at ``t_end`` with its clock-aligned event at ``t_event``: LinCov's
    resolution (every step) for t < HIST_FULL_UNTIL_S and from HIST_FULL_BEFORE_EVENT_S before the event,
    HIST_EVERY_S in between, and the end time.  Every point before the end is on the step grid."""
    n = int(np.floor(t_end / dt + 1e-9))
    ts = np.arange(n + 1) * dt
    k_every = int(round(HIST_EVERY_S / dt))
    fine = (ts < HIST_FULL_UNTIL_S - 1e-9) | (ts > t_event - HIST_FULL_BEFORE_EVENT_S - 1e-9)
    keep = fine | (np.arange(n + 1) % k_every == 0)
    ts = ts[keep & (ts < t_end - 1e-9)]
    return np.append(ts, t_end)


def history_states(z_hist_i: np.ndarray) -> np.ndarray:
    """History rows (…, len(HIST_COLS)) back in the full state layout (other components NaN)."""
    out = np.full(z_hist_i.shape[:-1] + (STATE.n,), np.nan)
    out[..., HIST_COLS] = z_hist_i
    return out


class BatchKernels:
    """Compiled maps of a flight plan mapped over a batch of B samples (numpy in/out, zero-copy)."""

    def __init__(self, cl: ClosedLoop, B: int, plan: FlightPlan | None = None, own: bool | None = None):
        """``own``: also the per-sample filter's kernels (each sample's own P̂; default
        ``sensors.monte_carlo_filter == "own"``): the Joseph P̂⁺ maps, minutes of compilation per structure,
        are compiled only then."""
        self.B = B
        plan = plan or ascent_plan(cl)
        self.own = (cl.scenario.sensors.monte_carlo_filter == "own") if own is None else bool(own)
        upd = {me.map for me in plan.measurements}
        use = {me.available for me in plan.measurements if me.available is not None}
        gain = {"nominal_gain_" + m for m in upd} if not self.own else set()
        base = {k: plan.maps[k] for k in plan.maps if k.startswith("step_") or
                any(k in (t.jump, t.crossing, t.trigger if t.state_index is None else None)
                    for t in plan.transitions) or
                any(k == ph.call for ph in plan.phases) or
                k in upd or k in use or k in gain or (self.own and k in {"filter_" + m for m in upd})}
        compiled = dict(zip(base, compile_many(list(base.values()))))
        self.single = {k: numpy_call(f) for k, f in compiled.items()}
        # a serial map, its loop in C (:func:`symascent.io.cmap.serial_map`: CasADi's own serial map costs
        # ~0.2 µs a sample, 1.6x the crossing kernel's whole call); for kernels this small (1–3 µs per
        # sample-step) CasADi's thread map costs 4–7x more than it saves; parallelism comes from --workers /
        # Dask instead.  Inputs the whole batch
        # shares are not repeated: k (always the last), the design vector d of a step, the trigger
        # parameters p of a crossing, a measurement update's filter covariance (input 3, the nominal's
        # P̂⁻) with the nominal gains.  Outputs are read from the kernels' own buffers (no copy)
        self.batch = {}
        for name, f in compiled.items():
            if name.startswith("filter_"):
                continue
            kind = ("update" if name in upd else "use" if name in use else "gain" if name in gain else
                    self._kind(name, plan))
            shared = {"step": [4, 5], "crossing": [1, 2], "update": [3, 5], "use": [2, 3],
                      "gain": [3, 4, 6]}.get(kind, [f.n_in() - 1])
            self.batch[name] = serial_map(f, B, shared)
        self.P_shape = {k: f.size_in(3) for k, f in compiled.items() if k in upd}
        # the per-sample filter (own covariance): the update and its P̂⁺ with P mapped over the batch
        self.batch_own = {k: serial_map(f, B, [5])
                          for k, f in compiled.items() if self.own and (k in upd or k.startswith("filter_"))}
        self.d = cl.design0()
        self.k = cl.k

    @staticmethod
    def _kind(name: str, plan: FlightPlan) -> str:
        if name.startswith("step_"):
            return "step"
        return "crossing" if any(name == t.crossing for t in plan.transitions) else "map"

    # the batch results are (B, n) views of a kernel's output buffer, valid until its next call (the walk
    # copies what it keeps at once); CasADi's column-major (n × B) is row-major (B × n)
    def step(self, mode, Z, W, t, H):
        B = Z.shape[0]
        (zn,) = self.batch["step_" + mode](Z.T, W.T, np.full((1, B), t), np.asarray(H, float).reshape(1, B),
                                           self.d, self.k)
        return zn.reshape(B, -1)

    def map(self, name, Z, t):
        B = Z.shape[0]
        (zn,) = self.batch[name](Z.T, np.broadcast_to(np.asarray(t, float), (B,)).reshape(1, B), self.k)
        return zn.reshape(B, -1)

    def crossing(self, name, Z, p):
        (tc,) = self.batch[name](Z.T, np.asarray(p, float), self.k)
        return tc.copy()

    def use(self, name, Z, t, p):
        """A measurement's use condition over the batch: margins (B,) (≥ 0: the filter uses it)."""
        B = Z.shape[0]
        (m,) = self.batch[name](Z.T, np.full((1, B), t), np.asarray(p, float), self.k)
        return m.ravel().copy()

    def update(self, name, Z, W, t, P, F):
        """A measurement update of the batch: (Z⁺, accepted (B,), valid (B,), used (B, m), passed (B, m));
        P None: zero; F (B, m) the gate-recovery force of every sample."""
        B = Z.shape[0]
        P = np.zeros(self.P_shape[name]) if P is None else P
        zn, acc, valid, used, passed = self.batch[name](Z.T, W.T, np.full((1, B), t), P, F.T, self.k)
        return zn.reshape(B, -1), acc, valid, used.reshape(B, -1), passed.reshape(B, -1)

    def update_gain(self, name, Z, W, t, P, H, F):
        """The nominal-gain update of the batch (the nominal's P̂⁻ and H shared): (Z⁺, accepted, valid, used,
        passed)."""
        B = Z.shape[0]
        zn, acc, valid, used, passed = self.batch[name](Z.T, W.T, np.full((1, B), t), P, H, F.T, self.k)
        return zn.reshape(B, -1), acc, valid, used.reshape(B, -1), passed.reshape(B, -1)

    def update_own(self, name, Z, W, t, P, F):
        """The update with every sample's own filter covariance P (B, n, n), each exactly symmetric (as the walk
        keeps them: the Joseph form's and the transitions' outputs are): (Z⁺, accepted, valid, used, passed,
        P̂⁺)."""
        B = P.shape[0]
        # CasADi's mapped layout [P_1 P_2 … P_B] is column-major: P_b[i, j] at b n² + j n + i, which is P's own
        # row-major buffer for symmetric P_b (no transposed copies: 2 ms of the 5 MB at B = 200); so is P̂⁺'s
        Pm = P.reshape(-1)
        tt = np.full((1, B), t)
        if not self.own:
            raise ValueError("BatchKernels: built without the per-sample filter's kernels (own=False)")
        zn, acc, valid, used, passed = self.batch_own[name](Z.T, W.T, tt, Pm, F.T, self.k)
        (Pp,) = self.batch_own["filter_" + name](Z.T, W.T, tt, Pm, F.T, self.k)
        return (zn.reshape(B, -1), acc, valid, used.reshape(B, -1), passed.reshape(B, -1), Pp.reshape(P.shape))

    def step1(self, mode, z, w, t, h):
        return self.single["step_" + mode](z, w, t, h, self.d, self.k)[0].ravel()

    def map1(self, name, z, t):
        return self.single[name](z, t, self.k)[0].ravel()

    def trigger1(self, name, z, t, p) -> float:
        return float(self.single[name](z, t, p, self.k)[0].ravel()[0])

    def crossing1(self, name, z, p) -> float:
        return float(self.single[name](z, p, self.k)[0].ravel()[0])


@dataclass
class BatchResult:
    indices: np.ndarray          # (B,)
    ok: np.ndarray               # (B,) bool
    reason: list                 # per sample '' or failure reason
    sources: np.ndarray          # (B, SOURCES.n)
    t_fc: np.ndarray             # (B,) crossing time of the clock-aligned event
    t_meco: np.ndarray           # (B,) end time
    z_key: np.ndarray            # (B, 5, n) states at the key points (right after their transitions)
    z_hist: np.ndarray           # (B, H, len(HIST_COLS)) HIST_BLOCKS at history_times (aligned after the event)
    measured: dict | None = None   # sensor → (B, 4) counts of measurements: scheduled, delivered, accepted,
    #                                forced (fixes with a component the gate rejected and the recovery rule used)


class HistoryObserver:
    """State histories on :func:`history_times` (σ histories and hair plots; the blocks HIST_BLOCKS only);
    after the clock-aligned event at each sample's own time since its crossing (seed §7.1.1), by linear
    interpolation in a step."""

    def __init__(self, plan: FlightPlan, nominal: Flight, B: int):
        self.plan = plan
        self.aligned = plan.aligned_event.name
        self.end = plan.end.name
        self.t_nom_ev = nominal.event_times[self.aligned]
        self.hist_times = history_times(nominal.t_end, self.t_nom_ev, plan.dt_s)
        self.post = self.hist_times > self.t_nom_ev
        self.post_idx = np.where(self.post)[0]
        self.post_off = self.hist_times[self.post_idx] - self.t_nom_ev     # increasing
        self.k_of = {int(round(th / plan.dt_s)): hi for hi, th in enumerate(self.hist_times) if not self.post[hi]}
        self.z_hist = np.full((B, len(self.hist_times), len(HIST_COLS)), np.nan)

    def before(self, k, t, Z, act, ws):
        hi = self.k_of.get(k)
        if hi is not None:
            pre = np.isnan(ws.times[self.aligned]) & act
            self.z_hist[pre, hi] = Z[pre][:, HIST_COLS]

    def after(self, k, t, t_end, Z, Znew, act, ws):
        t_ev = ws.times[self.aligned]
        live = act & ~np.isnan(t_ev)
        if not live.any():
            return
        last = len(self.hist_times) - 1
        # only the history points whose sample times t_ev + offset can fall in (t, t_end] for some live
        # sample (a margin on the bounds; the exact test below decides)
        tev = t_ev[live]
        off = self.post_off
        lo = np.searchsorted(off, t - tev.max() - 1e-9, side="left")
        hi_end = np.searchsorted(off, t_end + EPS_S - tev.min() + 1e-9, side="right")
        for hi in self.post_idx[lo:hi_end]:      # the batch at once (the same arithmetic per sample)
            ts = t_ev + (self.hist_times[hi] - self.t_nom_ev)
            sel = live & (t < ts) & (ts <= t_end + EPS_S) & np.isnan(self.z_hist[:, hi, 0])
            if not sel.any():
                continue
            if hi == last:
                self.z_hist[sel, hi] = ws.marks[self.end][sel][:, HIST_COLS]
            else:
                a = ((ts[sel] - t) / self.plan.dt_s)[:, None]
                self.z_hist[sel, hi] = ((1 - a) * Z[sel] + a * Znew[sel])[:, HIST_COLS]


def fly_batch(cl: ClosedLoop, kern: BatchKernels, nominal: Flight, root_seed: int, indices, force_fail=(),
              plan: FlightPlan | None = None, own_filter: bool | None = None) -> BatchResult:
    """Fly a batch of samples; the batch size must equal ``kern.B`` (pad with repeats).  Aided: every sample
    runs its own filter covariance (``own_filter``, default the kernels' ``own``: ``sensors.monte_carlo_filter
    == "own"``) or the nominal's gains."""
    sc = cl.scenario
    plan = plan or nominal.plan
    B = kern.B
    indices = np.asarray(indices)
    noise = NoiseStream(sc, root_seed, indices)            # the samples' own streams, drawn as the walk goes
    Z = np.array([cl.initial_state(s_) for s_ in noise.sources])
    for b, i in enumerate(indices):
        if int(i) in force_fail:
            Z[b, STATE.slice("m")] = np.nan                 # a sample forced to fail (tests)
    obs = HistoryObserver(plan, nominal, B)
    Z0 = Z.copy()
    fc = nominal.filter_cov
    own = kern.own if own_filter is None else own_filter
    gains = fc.gains if fc is not None and not own else None      # the nominal gains
    ekf = fc if fc is not None and own else None                   # or each sample's own P̂
    wk = Walker(plan, kern, noise, observer=obs, gains=gains, ekf=ekf)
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
    return BatchResult(indices, ok, reason, noise.sources, ws.times[plan.aligned_event.name],
                       ws.times[end], z_key, obs.z_hist, ws.measured)
