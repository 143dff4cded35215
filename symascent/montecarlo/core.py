"""Compiled Monte Carlo of the same closed-loop map (seed §2.3.2, §7.1).

* Sampling: sample i draws from ``SeedSequence(root, spawn_key=(i,))`` (= the i-th child of
  ``SeedSequence(root).spawn``), so results never depend on how samples are batched or distributed.
  It draws the independent initial sources (design note §3) — mapped through the nonlinear
  initialiser — and the white-noise/Gauss–Markov driver sequence w_k ~ N(0, Q) of every step, with the
  same discretisation LinCov uses (:func:`symascent.lincov.noise_variances`).
* Simulation: batches of samples step together through compiled kernels (``map`` over the batch);
  per-sample mode latches, the exact fine-count event (split step) and exact MECO are handled per
  sample.
* Statistics (seed Eqs. 7.1–7.3): second moments about the nominal of the true dispersions and true
  navigation errors; post-event quantities aligned to each sample's own event time (§7.1.1).
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from symascent.closedloop.assembly import ClosedLoop, NOISE, SOURCES, STATE
from symascent.io.compile import maybe_compile, numpy_call
from symascent.math.layout import quat_local_batch
from symascent.lincov.propagate import DISP_BLOCKS, KEY_POINTS, NAV_PAIRS, noise_variances, source_variances
from symascent.config.units import DEG
from symascent.truth.errors import error_states
from symascent.closedloop.flight import Flight, Schedule, _EPS
from symascent.math import orbit
from symascent.closedloop import flight as simulate

HIST_EVERY_S = 1.0   # decimation of the stored time histories (plots); key points are exact


@dataclass
class SampleDraw:
    index: int
    sources: np.ndarray       # (SOURCES.n,) initial-uncertainty sources
    noise: np.ndarray         # (K, NOISE.n) noise inputs per step


def draw(sc, root_seed: int, index: int, n_steps: int) -> SampleDraw:
    rng = np.random.default_rng(np.random.SeedSequence(root_seed, spawn_key=(index,)))
    s = rng.standard_normal(SOURCES.n) * np.sqrt(source_variances(sc))
    w = rng.standard_normal((n_steps, NOISE.n)) * np.sqrt(noise_variances(sc))
    return SampleDraw(index, s, w)


def max_steps(sc) -> int:
    return int(np.ceil(sc.sim.t_max_s / sc.sim.dt_s)) + 2


class BatchKernels:
    """Compiled step/event kernels mapped over a batch of B samples (numpy in/out, zero-copy)."""

    def __init__(self, cl: ClosedLoop, B: int):
        self.B = B
        base = {"step_" + m: cl.step_function(m) for m in ("vr", "po", "peg", "fc")}
        base.update({k: cl.events[k] for k in ("peg_init", "peg_update", "fc_event")})
        from symascent.io.compile import compile_many
        compiled = dict(zip(base, compile_many(list(base.values()))))
        self.single = {k: numpy_call(f) for k, f in compiled.items()}
        # a serial map: for kernels this small (1–3 µs per sample-step) CasADi's thread map costs
        # 4–7x more than it saves; parallelism comes from --workers / Dask instead
        self.batch = {k: numpy_call(f.map(B)) for k, f in compiled.items()}
        self.d = cl.design0()

    def step(self, mode, Z, W, t, h):
        B = Z.shape[0]
        (zn,) = self.batch["step_" + mode](Z.T, W.T, np.full((1, B), t), np.asarray(h, float).reshape(1, B),
                                           np.tile(self.d[:, None], (1, B)))
        return zn.T

    def event(self, name, Z, t):
        B = Z.shape[0]
        (zn,) = self.batch[name](Z.T, np.broadcast_to(np.asarray(t, float), (B,)).reshape(1, B))
        return zn.T

    def step1(self, mode, z, w, t, h):
        return self.single["step_" + mode](z, w, t, h, self.d)[0].ravel()

    def event1(self, name, z, t):
        return self.single[name](z, t)[0].ravel()


def _event_times(S: Schedule, Z: np.ndarray, sel: np.ndarray, t_event: np.ndarray) -> np.ndarray:
    """Vectorised :meth:`Schedule.event_time` for the selected samples (NaN: not before the next call)."""
    t_call = Z[:, STATE.slice("t_call")][:, 0]
    te = t_call + Z[:, STATE.slice("tgo_call")][:, 0] - S.t_fc_s
    due = te < t_call + S.period - _EPS
    out = t_event.copy()
    out[sel] = np.where(due[sel], np.maximum(te[sel], t_call[sel]), np.nan)
    return out


@dataclass
class BatchResult:
    indices: np.ndarray          # (B,)
    ok: np.ndarray               # (B,) bool
    reason: list                 # per sample '' or failure reason
    sources: np.ndarray          # (B, SOURCES.n)
    t_fc: np.ndarray             # (B,)
    t_meco: np.ndarray
    z_key: np.ndarray            # (B, 5, n) states at the key points (t_fc, t_meco aligned)
    z_hist: np.ndarray           # (B, H, n) states at the decimated history times (aligned after t_fc)


def fly_batch(cl: ClosedLoop, kern: BatchKernels, nominal: Flight, root_seed: int, indices, force_fail=()):
    """Fly a batch of samples; the batch size must equal ``kern.B`` (pad with repeats)."""
    sc = cl.scenario
    S = Schedule(sc)
    B = kern.B
    indices = np.asarray(indices)
    K = max_steps(sc)
    draws = [draw(sc, root_seed, int(i), K) for i in indices]
    Z = np.array([np.asarray(cl.initial(d_.sources)).ravel() for d_ in draws])
    W = np.stack([d_.noise for d_ in draws], axis=1)      # (K, B, nw)
    for b, i in enumerate(indices):
        if int(i) in force_fail:
            Z[b, STATE.slice("m")] = np.nan                 # a sample forced to fail (tests)
    mode = np.array(["vr"] * B, dtype=object)
    t_event = np.full(B, np.nan)
    t_meco = np.full(B, np.nan)
    done = np.zeros(B, bool)
    reason = [""] * B
    # key points: t0, t_po, t_peg at grid times; t_fc / t_meco at each sample's own event / MECO
    kp_k = {"t0": 0, "t_po": S.k_vr, "t_peg": S.k_peg}
    z_key = np.full((B, 5, STATE.n), np.nan)
    hist_k = int(round(HIST_EVERY_S / S.dt))
    t_nom_fc = nominal.t_fc
    hist_times = np.arange(0.0, nominal.t_meco + 1e-9, HIST_EVERY_S)
    hist_times = np.append(hist_times[hist_times < nominal.t_meco - 1e-9], nominal.t_meco)
    z_hist = np.full((B, len(hist_times), STATE.n), np.nan)
    post = hist_times > t_nom_fc                   # aligned post-event history points
    k = 0
    while not done.all():
        t = k * S.dt
        if t > S.t_max:
            for b in np.where(~done)[0]:
                reason[b] = reason[b] or f"MECO not reached by {S.t_max} s"
            break
        for name, kk in kp_k.items():
            if k == kk:
                z_key[:, KEY_POINTS.index(name)] = Z
        if k % hist_k == 0:
            hi = int(round(t / HIST_EVERY_S))
            if hi < len(hist_times) and not post[hi]:
                pre = np.array([m in ("vr", "po", "peg") for m in mode]) & ~done
                z_hist[pre, hi] = Z[pre]
        act = ~done
        if k == S.k_vr:
            mode[mode == "vr"] = "po"
        if k == S.k_peg:
            Z = kern.event("peg_init", Z, t)
            mode[mode == "po"] = "peg"
            t_event = _event_times(S, Z, np.ones(B, bool), t_event)
        elif k > S.k_peg and (k - S.k_peg) % S.k_period == 0:
            need = (mode == "peg") & np.isnan(t_event) & act
            if need.any():
                Zu = kern.event("peg_update", Z, t)
                Z[need] = Zu[need]
                t_event = _event_times(S, Z, need, t_event)
        t_end = (k + 1) * S.dt
        Wk = W[min(k, K - 1)]
        Znew = Z.copy()
        for m in ("vr", "po", "peg", "fc"):
            sel = (mode == m) & act
            if sel.any():
                Znew[sel] = kern.step(m, Z, Wk, t, np.full(B, S.dt))[sel]
        # per-sample special steps: the fine-count split step and the final partial step
        for b in np.where(act)[0]:
            if mode[b] == "peg" and not np.isnan(t_event[b]) and t_event[b] < t_end - _EPS:
                te = t_event[b]
                z1 = kern.step1("peg", Z[b], Wk[b], t, te - t)
                z1 = kern.event1("fc_event", z1, te)
                z_key[b, KEY_POINTS.index("t_fc")] = z1
                mode[b] = "fc"
                t_meco[b] = te + S.t_fc_s
                Znew[b] = kern.step1("fc", z1, Wk[b], te, t_end - te)
            elif mode[b] == "fc" and t_meco[b] < t_end + _EPS:
                Znew[b] = kern.step1("fc", Z[b], Wk[b], t, t_meco[b] - t)
                z_key[b, KEY_POINTS.index("t_meco")] = Znew[b]
                done[b] = True
        # aligned post-event histories: sample time t_e,i + (τ_nominal − t̄_e), by linear interpolation
        for b in np.where(act & (mode == "fc"))[0]:
            for hi in np.where(post)[0]:
                ts = t_event[b] + (hist_times[hi] - t_nom_fc)
                if t < ts <= t_end + _EPS and np.isnan(z_hist[b, hi, 0]):
                    if hi == len(hist_times) - 1:
                        z_hist[b, hi] = z_key[b, KEY_POINTS.index("t_meco")]
                    else:
                        a = (ts - t) / S.dt
                        z_hist[b, hi] = (1 - a) * Z[b] + a * Znew[b]
        bad = act & ~np.all(np.isfinite(Znew), axis=1)
        for b in np.where(bad)[0]:
            reason[b] = f"non-finite state at t = {t:.1f} s"
            done[b] = True
        Z = Znew
        k += 1
    ok = np.array([r == "" for r in reason]) & np.all(np.isfinite(z_key[:, -1]), axis=1)
    for b in np.where(~ok)[0]:
        reason[b] = reason[b] or "incomplete"
    return BatchResult(indices, ok, reason, np.array([d_.sources for d_ in draws]), t_event, t_meco,
                       z_key, z_hist)


# ------------------------------------------------------------------------------------------------
# running batches: serial, local processes, or a Dask cluster (same numbers in every case)

_CACHE: dict = {}


def _context(sc, B: int):
    key = (json.dumps(sc.to_dict(), sort_keys=True), B)
    if key not in _CACHE:
        cl = ClosedLoop(sc)
        _CACHE.clear()
        _CACHE[key] = (cl, BatchKernels(cl, B), simulate.nominal(cl))
    return _CACHE[key]


def run_batch(sc, root_seed: int, indices, B: int, force_fail=()) -> dict:
    """Worker entry point: fly samples ``indices`` (≤ B; padded) and return plain arrays."""
    cl, kern, nom = _context(sc, B)
    idx = list(indices)
    pad = idx + [idx[-1]] * (B - len(idx))
    r = fly_batch(cl, kern, nom, root_seed, pad, force_fail)
    n = len(idx)
    return {"indices": np.asarray(idx), "ok": r.ok[:n], "reason": np.array(r.reason[:n], dtype="U80"),
            "sources": r.sources[:n], "t_fc": r.t_fc[:n], "t_meco": r.t_meco[:n],
            "z_key": r.z_key[:n], "z_hist": r.z_hist[:n]}


def _progress(done: int, total: int, t0: float, quiet: bool):
    if quiet:
        return
    el = time.perf_counter() - t0
    eta = el / max(done, 1) * (total - done)
    bar = "#" * int(30 * done / total)
    sys.stderr.write(f"\rmontecarlo [{bar:<30s}] {done}/{total} samples  {el:6.1f} s elapsed  ETA {eta:6.1f} s")
    sys.stderr.flush()
    if done == total:
        sys.stderr.write("\n")


def run(sc, n: int, seed: int, batch: int = 50, workers: int = 1, scheduler: str | None = None,
        out: str | Path | None = None, resume: bool = False, quiet: bool = True, force_fail=()) -> dict:
    """Run n samples; returns the merged per-sample arrays.  With ``out``, every finished batch is
    written at once to ``out/mc_batches/`` and ``resume`` skips batches already there."""
    B = min(batch, n)
    chunks = [list(range(i, min(i + B, n))) for i in range(0, n, B)]
    bdir = Path(out) / "mc_batches" if out else None
    if bdir:
        bdir.mkdir(parents=True, exist_ok=True)
        stamp = {"n": n, "seed": seed, "batch": B, "scenario": sc.to_dict()}
        sf = bdir / "run.json"
        if resume and sf.exists() and json.loads(sf.read_text()) != json.loads(json.dumps(stamp)):
            raise ValueError(f"--resume: {bdir} holds a different run (n, seed, batch or scenario differ)")
        sf.write_text(json.dumps(stamp))
    results: dict[int, dict] = {}
    todo = []
    for j, ch in enumerate(chunks):
        f = bdir / f"batch_{j:05d}.npz" if bdir else None
        if resume and f is not None and f.exists():
            with np.load(f, allow_pickle=False) as d:
                results[j] = {k: d[k] for k in d.files}
        else:
            todo.append(j)
    t0 = time.perf_counter()
    done = sum(len(chunks[j]) for j in results)
    _progress(done, n, t0, quiet)

    def finish(j, r):
        nonlocal done
        results[j] = r
        if bdir:
            tmp = bdir / f"batch_{j:05d}.tmp.npz"
            np.savez(tmp, **r)
            tmp.replace(bdir / f"batch_{j:05d}.npz")
        done += len(chunks[j])
        _progress(done, n, t0, quiet)

    ff = tuple(force_fail)
    if scheduler:
        try:
            from dask.distributed import Client, as_completed
        except ImportError as exc:  # pragma: no cover
            raise ValueError("--scheduler: Dask is not installed (pip install 'symascent[distributed]')") from exc
        client = Client(scheduler) if isinstance(scheduler, str) and scheduler != "local" else Client(
            processes=True, n_workers=max(workers, 1), threads_per_worker=1)
        try:
            futs = {client.submit(run_batch, sc, seed, chunks[j], B, ff, pure=False): j for j in todo}
            for fut in as_completed(futs):
                finish(futs[fut], fut.result())
        finally:
            client.close()
    elif workers > 1:
        from concurrent.futures import ProcessPoolExecutor, as_completed as as_done
        import multiprocessing as mp
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
            futs = {ex.submit(run_batch, sc, seed, chunks[j], B, ff): j for j in todo}
            for fut in as_done(futs):
                finish(futs[fut], fut.result())
    else:
        for j in todo:
            finish(j, run_batch(sc, seed, chunks[j], B, ff))
    keys = results[0].keys()
    return {k: np.concatenate([results[j][k] for j in range(len(chunks))]) for k in keys}


# ------------------------------------------------------------------------------------------------
# statistics (seed §7.1)

def _nominal_key_states(fl: Flight, sc) -> np.ndarray:
    S = Schedule(sc)
    idx = fl.step_index()
    zk = {}
    for j in idx[:-1]:
        op = fl.ops[j]
        for name, tk in (("t0", 0.0), ("t_po", S.t_vr), ("t_peg", S.t_peg)):
            if name not in zk and abs(op.t - tk) < 1e-9:
                zk[name] = fl.z[j]
    jf = next(j for j, op in enumerate(fl.ops) if op.kind == "fc_event")
    zk["t_fc"] = fl.z[jf + 1]
    zk["t_meco"] = fl.z[-1]
    return np.array([zk[k] for k in KEY_POINTS])


def sample_errors(Z: np.ndarray, zbar: np.ndarray) -> dict:
    """Per-sample dispersions (truth ⊖ nominal) and navigation errors (truth ⊖ navigation), SI."""
    out = {}
    for key, b in DISP_BLOCKS.items():
        if b == "q_ib":
            out["d_" + key] = quat_local_batch(Z[:, STATE.slice(b)], zbar[STATE.slice(b)])
        else:
            out["d_" + key] = Z[:, STATE.slice(b)] - zbar[STATE.slice(b)]
    out["d_mass_kg"] = Z[:, STATE.slice("m")] - zbar[STATE.slice("m")]
    for key, (a, bh) in NAV_PAIRS.items():
        if a == "q_ib":
            e = quat_local_batch(Z[:, STATE.slice(a)], Z[:, STATE.slice(bh)])
        else:
            e = Z[:, STATE.slice(a)] - Z[:, STATE.slice(bh)]
        out["e_" + key] = e
    return out


def three_sigma(x: np.ndarray) -> np.ndarray:
    """3σ about zero (seed Eq. 7.1: second moment about the nominal, N − 1 normalisation)."""
    x = np.asarray(x, float)
    return 3 * np.sqrt(np.sum(x ** 2, axis=0) / (x.shape[0] - 1))


def bootstrap_ci(x: np.ndarray, level: float, n_boot: int = 1000, seed: int = 0) -> np.ndarray:
    """Percentile bootstrap interval of the 3σ of each column of x (rows = samples)."""
    rng = np.random.default_rng(seed)
    x = np.asarray(x, float).reshape(x.shape[0], -1)
    N = x.shape[0]
    idx = rng.integers(0, N, size=(n_boot, N))
    sq = x ** 2
    stats = 3 * np.sqrt(sq[idx].sum(axis=1) / (N - 1))       # (n_boot, M)
    lo, hi = np.percentile(stats, [50 * (1 - level), 100 - 50 * (1 - level)], axis=0)
    return np.stack([lo, hi], axis=-1)


def fractional_error(n: int) -> float:
    """Seed Eq. (7.3)."""
    return 1.0 / np.sqrt(2 * (n - 1))


def insertion_values(Z: np.ndarray, radius_m: float) -> np.ndarray:
    vals = []
    for z in Z:
        u = STATE.unpack(z)
        d = orbit.insertion_dict(u["r_i"], u["v_i"], radius_m)
        vals.append([d[k] for k in orbit.QUANTITIES])
    v = np.array(vals)
    return v


def statistics(cl: ClosedLoop, fl: Flight, data: dict, seed: int) -> dict:
    """The design-note §5 summary of a Monte Carlo, plus bootstrap intervals and per-entry arrays."""
    sc = cl.scenario
    ok = data["ok"].astype(bool)
    N = int(ok.sum())
    zbar = _nominal_key_states(fl, sc)
    kps, boot = {}, {}
    r2d = 1 / DEG
    for i, name in enumerate(KEY_POINTS):
        err = sample_errors(data["z_key"][ok, i], zbar[i])
        disp, nav = {}, {}
        for key in DISP_BLOCKS:
            s = three_sigma(err["d_" + key]) * (r2d if key in ("attitude_deg", "angular_velocity_dps") else 1)
            disp[key] = [float(x) for x in s] + [float(np.sqrt(np.sum(s ** 2)))]
        disp["mass_kg"] = float(three_sigma(err["d_mass_kg"])[0])
        for key in NAV_PAIRS:
            s = three_sigma(err["e_" + key]) * (r2d if key == "attitude_deg" else 1)
            nav[key] = [float(x) for x in s] + [float(np.sqrt(np.sum(s ** 2)))]
        kps[name] = {"time_s": float(zbar_time(fl, sc, name)), "dispersion_3sigma": disp, "nav_error_3sigma": nav}
        boot[name] = err
    nom = simulate.summary(cl, fl)
    nvals = np.array([nom["insertion"][k] for k in orbit.QUANTITIES])
    iv = insertion_values(data["z_key"][ok, -1], sc.planet.radius_m) - nvals
    iv[:, 4] = (iv[:, 4] + 180.0) % 360.0 - 180.0
    ins = {"burn_time_s": float(three_sigma((data["t_meco"][ok] - fl.t_meco)[:, None])[0])}
    for j, k in enumerate(orbit.QUANTITIES):
        ins[k] = float(three_sigma(iv[:, j:j + 1])[0])
    ins["propellant_kg"] = kps["t_meco"]["dispersion_3sigma"]["mass_kg"]
    return {"case": sc.meta.name, "method": "montecarlo", "n_samples": int(len(ok)),
            "n_failed": int((~ok).sum()), "seed": int(seed),
            "nominal": {k: v for k, v in nom.items()},
            "key_points": kps, "insertion_3sigma": ins,
            "fractional_error": fractional_error(max(N, 2)),
            "_errors": boot, "_insertion_dev": np.column_stack([(data["t_meco"][ok] - fl.t_meco), iv,
                                                                 data["z_key"][ok, -1][:, STATE.slice("m")][:, 0]
                                                                 - fl.z[-1][STATE.slice("m")][0]])}


def zbar_time(fl: Flight, sc, name: str) -> float:
    return {"t0": 0.0, "t_po": sc.profile.vertical_rise_s, "t_peg": sc.profile.peg_start_s,
            "t_fc": fl.t_fc, "t_meco": fl.t_meco}[name]


def public(stats: dict) -> dict:
    return {k: v for k, v in stats.items() if not k.startswith("_")}


def sigma_histories(fl: Flight, data: dict) -> dict:
    """MC 1σ time histories (about the nominal) on the decimated history grid, in the structure of
    :class:`symascent.lincov.LinCovResult` (``t``, ``sigma_disp``, ``sigma_nav``), for overlays.
    Post-event points are aligned to each sample's own event time (seed §7.1.1)."""
    ok = data["ok"].astype(bool)
    Zh = data["z_hist"][ok]
    H = Zh.shape[1]
    t_grid = fl.times[fl.step_index()]
    hist_times = np.arange(0.0, fl.t_meco + 1e-9, HIST_EVERY_S)
    hist_times = np.append(hist_times[hist_times < fl.t_meco - 1e-9], fl.t_meco)[:H]
    zs = fl.z[fl.step_index()]
    disp = {b: np.full((H, 1 if b == "m" else 3), np.nan) for b in ("r_i", "v_i", "q_ib", "omega_b", "m")}
    nav = {k: np.full((H, 3), np.nan) for k in ("r", "v", "theta")}
    names = dict(zip(DISP_BLOCKS.values(), DISP_BLOCKS.keys()))
    for hi, th in enumerate(hist_times):
        rows = np.all(np.isfinite(Zh[:, hi]), axis=1)
        if rows.sum() < 2:
            continue
        zbar = zs[np.argmin(np.abs(t_grid - th))]
        e = sample_errors(Zh[rows, hi], zbar)
        for b in disp:
            key = "d_mass_kg" if b == "m" else "d_" + names[b]
            disp[b][hi] = three_sigma(e[key]) / 3
        for k, key in (("r", "e_position_m"), ("v", "e_velocity_mps"), ("theta", "e_attitude_deg")):
            nav[k][hi] = three_sigma(e[key]) / 3
    return {"t": hist_times, "sigma_disp": disp, "sigma_nav": nav, "label": "MC"}
