"""Monte Carlo statistics (seed Eqs. 7.1–7.3): second moments about the nominal of the true dispersions
and true navigation errors; post-event quantities aligned to each sample's own event time (§7.1.1);
percentile-bootstrap intervals."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.closedloop.flight import Flight
from symascent.closedloop.outputs import DISP_BLOCKS, KEY_POINTS, NAV_PAIRS
from symascent.config.units import DEG
from symascent.math import orbit
from symascent.math.layout import quat_local_batch
from symascent.montecarlo.batch import history_states, history_times


def nominal_key_states(fl: Flight) -> np.ndarray:
    """The nominal's states at the key points (right after their transitions)."""
    idx = fl.key_index()
    return np.array([fl.z[idx[k]] for k in KEY_POINTS])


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


def statistics(cl: ClosedLoop, fl: Flight, data: dict, seed: int) -> "MonteCarloStats":
    """The design-note §5 summary of a Monte Carlo, plus bootstrap intervals and per-entry arrays."""
    sc = cl.scenario
    ok = data["ok"].astype(bool)
    N = int(ok.sum())
    zbar = nominal_key_states(fl)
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
        kps[name] = {"time_s": float(fl.key_time(name)), "dispersion_3sigma": disp, "nav_error_3sigma": nav}
        boot[name] = err
    nom = simulate.summary(cl, fl)
    nvals = np.array([nom["insertion"][k] for k in orbit.QUANTITIES])
    iv = insertion_values(data["z_key"][ok, -1], sc.planet.radius_m) - nvals
    iv[:, 4] = (iv[:, 4] + 180.0) % 360.0 - 180.0
    ins = {"burn_time_s": float(three_sigma((data["t_meco"][ok] - fl.t_meco)[:, None])[0])}
    for j, k in enumerate(orbit.QUANTITIES):
        ins[k] = float(three_sigma(iv[:, j:j + 1])[0])
    ins["propellant_kg"] = kps["t_meco"]["dispersion_3sigma"]["mass_kg"]
    dev = np.column_stack([(data["t_meco"][ok] - fl.t_meco), iv,
                           data["z_key"][ok, -1][:, STATE.slice("m")][:, 0] - fl.z[-1][STATE.slice("m")][0]])
    return MonteCarloStats(sc.meta.name, int(len(ok)), int((~ok).sum()), int(seed), dict(nom), kps, ins,
                           fractional_error(max(N, 2)), boot, dev)


#: columns of :attr:`MonteCarloStats.insertion_deviations`
INSERTION_COLUMNS = ("burn_time_s",) + orbit.QUANTITIES + ("propellant_kg",)


@dataclass
class MonteCarloStats:
    """Statistics of a Monte Carlo (seed §7.1): the design-note §5 summary fields, and the per-sample
    arrays behind them (for bootstrap intervals, order statistics and requirement verification)."""
    case: str
    n_samples: int
    n_failed: int
    seed: int
    nominal: dict
    key_points: dict                 # design-note §5 KP objects
    insertion_3sigma: dict
    fractional_error: float          # seed Eq. 7.3 at the number of successful samples
    sample_errors: dict              # key point → {"d_<quantity>" | "e_<quantity>": (N, k) per-sample errors, SI}
    insertion_deviations: np.ndarray  # (N, 7) sample − nominal, columns INSERTION_COLUMNS (deg for angles)
    wall_s: float = 0.0
    samples_per_s: float = 0.0
    failed: list = field(default_factory=list)       # [{"index", "reason"}] of the failed samples
    extra: dict = field(default_factory=dict)        # e.g. the --until-ci stopping record

    def to_json(self) -> dict:
        """The design-note §5 ``montecarlo`` summary (plus wall time, rate, failures)."""
        return {"case": self.case, "method": "montecarlo", "n_samples": self.n_samples, "n_failed": self.n_failed,
                "seed": self.seed, "nominal": self.nominal, "key_points": self.key_points,
                "insertion_3sigma": self.insertion_3sigma, "fractional_error": self.fractional_error,
                "wall_s": self.wall_s, "samples_per_s": self.samples_per_s, "failed": self.failed, **self.extra}


def mc_history_times(fl: Flight) -> np.ndarray:
    """The times of the Monte Carlo histories of a nominal flight (the grid its batches recorded)."""
    return history_times(fl.t_end, fl.event_times[fl.plan.aligned_event.name], fl.plan.dt_s)


def sigma_histories(fl: Flight, data: dict, cl: ClosedLoop | None = None) -> dict:
    """MC 1σ time histories (about the nominal) on the history grid (:func:`history_times`: every step
    where LinCov's transients are), in the structure of :class:`symascent.lincov.LinCovResult` (``t``,
    ``sigma_disp``, ``sigma_nav``), for overlays.  Post-event points are aligned to each sample's own event
    time (seed §7.1.1)."""
    ok = data["ok"].astype(bool)
    Zh = data["z_hist"][ok]
    H = Zh.shape[1]
    t_grid = fl.times[fl.step_index()]
    hist_times = mc_history_times(fl)[:H]
    zs = fl.z[fl.step_index()]
    disp = {b: np.full((H, 1 if b == "m" else 3), np.nan) for b in ("r_i", "v_i", "q_ib", "omega_b", "m")}
    nav = {k: np.full((H, 3), np.nan) for k in ("r", "v", "theta")}
    names = dict(zip(DISP_BLOCKS.values(), DISP_BLOCKS.keys()))
    yfun, out = None, None
    if cl is not None:                       # output quantities (of r_i, v_i) too: ``sigma_out``
        import casadi as ca

        from symascent.closedloop.outputs import OUTPUTS, output_function
        zs_ = ca.SX.sym("z", STATE.n)
        yfun = ca.Function("y", [zs_], [output_function(cl)(zs_)[0]])
        out = np.full((H, len(OUTPUTS)), np.nan)
        iraan = OUTPUTS.index("raan_deg")
    for hi, th in enumerate(hist_times):
        rows = np.all(np.isfinite(Zh[:, hi]), axis=1)
        if rows.sum() < 2:
            continue
        zbar = zs[np.argmin(np.abs(t_grid - th))]
        Zf = history_states(Zh[rows, hi])
        e = sample_errors(Zf, zbar)
        if yfun is not None:
            Zy = np.where(np.isnan(Zf), zbar[None, :], Zf)
            dy = np.asarray(yfun.map(len(Zy))(Zy.T)).T - np.asarray(yfun(zbar)).ravel()[None, :]
            dy[:, iraan] = (dy[:, iraan] + 180.0) % 360.0 - 180.0
            out[hi] = three_sigma(dy) / 3
        for b in disp:
            key = "d_mass_kg" if b == "m" else "d_" + names[b]
            disp[b][hi] = three_sigma(e[key]) / 3
        for k, key in (("r", "e_position_m"), ("v", "e_velocity_mps"), ("theta", "e_attitude_deg")):
            nav[k][hi] = three_sigma(e[key]) / 3
    res = {"t": hist_times, "sigma_disp": disp, "sigma_nav": nav, "label": "MC"}
    if out is not None:
        res["sigma_out"] = out
    return res


def nav_error_samples(fl: Flight, data: dict, n_max: int = 30) -> tuple:
    """The true navigation errors (truth ⊖ navigation, SI) of up to ``n_max`` successful samples on the
    history grid: (t (H,), {"r", "v", "theta"} → (n, H, 3)), for hair plots against ±3σ."""
    ok = data["ok"].astype(bool)
    Zh = data["z_hist"][ok][:n_max]
    H = Zh.shape[1]
    t = mc_history_times(fl)[:H]
    out = {k: np.full((len(Zh), H, 3), np.nan) for k in ("r", "v", "theta")}
    zbar = fl.z[0]
    for hi in range(H):
        rows = np.all(np.isfinite(Zh[:, hi]), axis=1)
        if not rows.any():
            continue
        e = sample_errors(history_states(Zh[rows, hi]), zbar)
        for k, key in (("r", "e_position_m"), ("v", "e_velocity_mps"), ("theta", "e_attitude_deg")):
            out[k][rows, hi] = e[key]
    return t, out


def measurement_counts(c: np.ndarray) -> dict:
    """The measurement counts of an aided Monte Carlo, summed over its samples, from the per-sample counts
    ``c`` (N, 4) (scheduled, delivered, accepted, forced; :class:`~symascent.montecarlo.batch.BatchResult`):
    rejected = delivered − accepted (a fix with a component the gate kept out), forced = fixes with a
    component used without the gate by the gate-recovery rule (``sensors.gate_recovery_after``), and the
    samples with any of either."""
    c = np.asarray(c, int).reshape(-1, 4)
    s = c.sum(axis=0)
    return {"scheduled": int(s[0]), "delivered": int(s[1]), "accepted": int(s[2]), "rejected": int(s[1] - s[2]),
            "forced": int(s[3]), "samples_with_rejections": int(np.sum(c[:, 1] > c[:, 2])),
            "samples_with_forced": int(np.sum(c[:, 3] > 0))}
