"""Requirement verification from Monte Carlo samples (issue 15) and precision-driven Monte Carlo.

``symascent verify --requirements FILE``: each requirement of the sizing file (a 3σ limit L on a
LinCov output) is read, for verification, as the per-sample two-sided bound |x − x_nominal| ≤ L on
that output (for an RSS entry: the norm of the per-sample 3-vector deviation ≤ L), to hold with
probability at least p, demonstrated at confidence c (optional per-requirement ``probability`` and
``confidence``; defaults 0.9973 / 0.90).  Per requirement:

* the failures f among the N Monte Carlo samples (a sample that did not reach MECO counts as a
  failure of every requirement), the zero-failure sample size N₀ and the order-statistics verdict
  (:func:`symascent.verify_stats.verdict`);
* beside it the LinCov Gaussian probability of meeting the limit — 2Φ(L/σ) − 1 for a scalar, the
  generalised χ² probability P(‖e‖ ≤ L), e ~ N(0, Σ) (:func:`gchisq_cdf`) for an RSS entry — and the margin
  in σ, m = L/σ − 3 = (L − 3σ)/σ, with σ the LinCov 1σ (for RSS entries σ = √tr Σ, i.e. the LinCov
  RSS 3σ over 3).  m ≥ 0 iff the LinCov 3σ is within the limit.

Samples not enough for a verdict are extended (unless ``--no-extend``) with the same per-index seeds
(sample i always draws from SeedSequence(root) spawn i), so a larger run begins with the smaller one.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from symascent.analysis import order_statistics as vs
from symascent.config import ConfigError
from symascent.montecarlo.runner import DEFAULT_BATCH

DEFAULT_PROBABILITY = 0.9973
DEFAULT_CONFIDENCE = 0.90
INSERTION = ("burn_time_s", "altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg", "propellant_kg")
KP_VECTORS = {"dispersion_3sigma": ("position_m", "velocity_mps", "attitude_deg", "angular_velocity_dps"),
              "nav_error_3sigma": ("position_m", "velocity_mps", "attitude_deg")}
BOOT_LEVEL, BOOT_N, BOOT_SEED = 0.95, 1000, 0        # --until-ci: fixed-seed percentile bootstrap


def supported_names() -> list[str]:
    """Outputs that can be verified per sample: every insertion entry and, at every key point, each
    RSS entry and the mass."""
    from symascent.lincov import KEY_POINTS
    out = [f"insertion_3sigma.{k}" for k in INSERTION]
    for kp in KEY_POINTS:
        for grp, qs in KP_VECTORS.items():
            out += [f"key_points.{kp}.{grp}.{q}.rss" for q in qs]
        out.append(f"key_points.{kp}.dispersion_3sigma.mass_kg")
    return out


def specs(reqs) -> list[dict]:
    """Requirement name, limit, probability and confidence, checked (ConfigError names the key)."""
    ok = set(supported_names())
    out = []
    for name, L in reqs.limits.items():
        if name not in ok:
            raise ConfigError(f"requirements.{name}: cannot be verified per sample (supported: insertion_3sigma.*, "
                              f"key_points.KP.dispersion_3sigma.{{position_m,velocity_mps,attitude_deg,"
                              f"angular_velocity_dps}}.rss, key_points.KP.nav_error_3sigma.{{position_m,velocity_mps,"
                              f"attitude_deg}}.rss, key_points.KP.dispersion_3sigma.mass_kg)")
        v = reqs.verification.get(name, {})
        p, c = v.get("probability", DEFAULT_PROBABILITY), v.get("confidence", DEFAULT_CONFIDENCE)
        for key, x in (("probability", p), ("confidence", c)):
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise ConfigError(f"requirements.{name}.{key}: expected a number, got {x!r}")
        try:
            vs.zero_failure_n(float(p), float(c))
        except ValueError as exc:
            raise ConfigError(f"requirements.{name}.{exc}") from None
        out.append({"name": name, "limit": float(L), "probability": float(p), "confidence": float(c)})
    return out


# ------------------------------------------------------------------------------------------------
# LinCov side: Gaussian probability of meeting the limit and the margin in σ

def gchisq_cdf(x: float, lam) -> float:
    """P(Σ λᵢ zᵢ² ≤ x), zᵢ ~ N(0, 1) independent, for up to three λᵢ ≥ 0: with z = r ω (r² ~ χ²₃, ω
    uniform on the sphere), P = (1/4π) ∮ F_χ²₃(x / Σ λᵢ ωᵢ²) dω — a smooth integrand, integrated over one
    octant by adaptive quadrature.  Near 1 the complement is integrated (survival function), so
    probabilities like 1 − 10⁻⁹ keep their digits."""
    from scipy.integrate import dblquad
    from scipy.stats import chi2
    lam = np.zeros(3) + np.pad(np.maximum(np.asarray(lam, float), 0), (0, 3 - len(lam)))
    if x <= 0 or lam.max() <= 0:
        return 1.0 if lam.max() <= 0 and x >= 0 else 0.0
    lam, x = lam / lam.max(), x / lam.max()              # scale-free: λmax = 1

    def integral(F):
        def f(th, ph):
            st = math.sin(th)
            s = lam[0] * (st * math.cos(ph)) ** 2 + lam[1] * (st * math.sin(ph)) ** 2 + lam[2] * math.cos(th) ** 2
            return F(x / s) * st if s > 0 else (F(math.inf) * st)
        v, _ = dblquad(f, 0, math.pi / 2, 0, math.pi / 2, epsabs=1e-15, epsrel=1e-10)
        return 2 / math.pi * v

    if x < lam.sum():                                    # below the mean of Σ λᵢ zᵢ²: integrate the cdf
        return float(integral(lambda t: chi2.cdf(t, 3)))
    return float(1.0 - integral(lambda t: chi2.sf(t, 3)))


def lincov_covariances(res, name: str):
    """Σ of the 3-vector behind an RSS requirement (output units), from the key point's factor L."""
    from symascent.closedloop.assembly import STATE
    from symascent.config.units import DEG
    from symascent.lincov import DISP_BLOCKS, nav_error_matrix
    _, kp, grp, q, _ = name.split(".")
    Lf = res.key[kp]["L"]
    scale = 1 / DEG if q in ("attitude_deg", "angular_velocity_dps") else 1.0
    if grp == "dispersion_3sigma":
        M = Lf[STATE.tslice(DISP_BLOCKS[q])]
    else:
        k = list(KP_VECTORS["nav_error_3sigma"]).index(q)
        M = (nav_error_matrix() @ Lf)[3 * k:3 * k + 3]
    M = M * scale
    return M @ M.T


def lincov_side(sp: dict, summ: dict, res) -> dict:
    from symascent.design.verification import lookup
    three = lookup(summ, sp["name"])
    sigma = three / 3
    L = sp["limit"]
    if sp["name"].endswith(".rss"):
        lam = np.linalg.eigvalsh(lincov_covariances(res, sp["name"]))
        prob = gchisq_cdf(L ** 2, np.maximum(lam, 0))
    else:
        prob = math.erf(L / (sigma * math.sqrt(2))) if sigma > 0 else 1.0
    margin = L / sigma - 3 if sigma > 0 else math.inf
    return {"lincov_3sigma": three, "lincov_sigma": sigma, "lincov_probability": prob, "margin_sigma": margin,
            "lincov_meets_probability": bool(prob >= sp["probability"])}


# ------------------------------------------------------------------------------------------------
# Monte Carlo side

def run_range(sc, seed: int, start: int, stop: int, batch: int = DEFAULT_BATCH, workers: int = 1) -> dict:
    """Samples start … stop−1 (sample i from SeedSequence(seed) spawn i), merged like montecarlo.run."""
    from symascent import montecarlo
    B = max(1, min(batch, stop - start, -(-(stop - start) // max(workers, 1))))   # a batch per worker at least
    chunks = [list(range(i, min(i + B, stop))) for i in range(start, stop, B)]
    if workers > 1 and len(chunks) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
            parts = list(ex.map(montecarlo.run_batch, [sc] * len(chunks), [seed] * len(chunks), chunks,
                                [B] * len(chunks)))
    else:
        parts = [montecarlo.run_batch(sc, seed, ch, B) for ch in chunks]
    return merge(parts)


def merge(parts: list[dict]) -> dict:
    parts = [p for p in parts if p]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def failures(st, data: dict, sp: dict) -> tuple[int, float]:
    """(failures, largest |deviation| among the samples that reached MECO) of one requirement."""
    from symascent.design.verification import mc_samples
    x = np.abs(mc_samples(st, sp["name"]))
    n_bad_runs = int((~data["ok"].astype(bool)).sum())
    return int(np.sum(~(x <= sp["limit"]))) + n_bad_runs, float(np.max(x)) if x.size else math.nan


def mc_side(sp: dict, st, data: dict) -> dict:
    from symascent import montecarlo
    from symascent.design.verification import mc_samples
    n = len(data["ok"])
    f, worst = failures(st, data, sp)
    p, c = sp["probability"], sp["confidence"]
    lo, hi = vs.clopper_pearson(n, f, c)
    return {"n_samples": n, "n_failures": f, "n_zero_failure": vs.zero_failure_n(p, c),
            "n_needed_for_observed": vs.needed_n(f, p, c), "k_max": vs.k_max(n, p, c),
            "verdict": vs.verdict(n, f, p, c), "cp_lower": lo, "cp_upper": hi,
            "mc_3sigma": float(montecarlo.three_sigma(mc_samples(st, sp["name"])[:, None])[0]),
            "mc_max_abs_deviation": worst}


def next_n(rows: list[dict], n: int, max_n: int) -> int:
    """The sample count at which every undecided requirement would pass if no further failure
    occurred (capped at max_n); n when nothing is undecided."""
    need = [r["n_needed_for_observed"] for r in rows if r["verdict"] == vs.MORE]
    return min(max(need), max_n) if need else n


_LINCOV: dict = {}


def verify(sc, reqs, n: int | None = None, seed: int = 1, batch: int = DEFAULT_BATCH, workers: int = 1,
           extend: bool = True, max_n: int = 20000, say=lambda *a: None) -> dict:
    """The verify analysis (module docstring); returns the JSON-ready result."""
    from symascent import lincov, montecarlo
    from symascent.closedloop import flight as simulate
    from symascent.closedloop.assembly import ClosedLoop
    sp_list = specs(reqs)
    n0 = int(n) if n else max(vs.zero_failure_n(s["probability"], s["confidence"]) for s in sp_list)
    if n0 > max_n:
        raise ConfigError(f"--max-n: {max_n} is below the initial sample count {n0}")
    t0 = time.perf_counter()
    key = json.dumps(sc.to_dict(), sort_keys=True)
    if key not in _LINCOV:                        # one LinCov per scenario and process (tests verify twice)
        _LINCOV.clear()
        cl = ClosedLoop(sc)
        res = lincov.run(cl)
        _LINCOV[key] = (cl, res, lincov.summary(cl, res))
    cl, res, summ = _LINCOV[key]
    lc = {s["name"]: lincov_side(s, summ, res) for s in sp_list}
    t_lc = time.perf_counter() - t0
    fl = simulate.nominal(cl)
    t1 = time.perf_counter()
    data = run_range(sc, seed, 0, n0, batch, workers)
    rounds = [n0]
    while True:
        st = montecarlo.statistics(cl, fl, data, seed)
        rows = [{**s, **mc_side(s, st, data), **lc[s["name"]]} for s in sp_list]
        N = len(data["ok"])
        target = next_n(rows, N, max_n) if extend else N
        if target <= N:
            break
        say(f"  {N} samples leave {sum(r['verdict'] == vs.MORE for r in rows)} requirement(s) undecided: "
            f"extending to {target}")
        data = merge([data, run_range(sc, seed, N, target, batch, workers)])
        rounds.append(target)
    from symascent.design.verification import mc_samples
    samples = {s["name"]: np.abs(mc_samples(st, s["name"])) for s in sp_list}
    gauss = {s["name"]: (np.linalg.eigvalsh(lincov_covariances(res, s["name"])) if s["name"].endswith(".rss")
                         else np.array([lc[s["name"]]["lincov_sigma"] ** 2])) for s in sp_list}
    verdicts = [r["verdict"] for r in rows]
    overall = vs.FAIL if vs.FAIL in verdicts else vs.MORE if vs.MORE in verdicts else vs.PASS
    return {"case": sc.meta.name, "seed": int(seed), "n_samples": len(data["ok"]), "n_initial": n0,
            "n_rounds": rounds, "extended": len(rounds) > 1, "max_n": int(max_n),
            "n_failed_runs": int((~data["ok"].astype(bool)).sum()), "verdict": overall,
            "all_pass": overall == vs.PASS, "requirements": rows,
            "wall_s": {"lincov": t_lc, "montecarlo": time.perf_counter() - t1},
            "definitions": DEFINITIONS, "_samples": samples, "_gauss_eigenvalues": gauss}


DEFINITIONS = {
    "failure": "a sample with |x - x_nominal| > limit (RSS entries: norm of the 3-vector deviation > limit), "
               "or a sample that did not reach MECO",
    "verdict": "pass iff P(X <= f | N, 1-p) <= 1-c (Clopper-Pearson lower bound >= p); fail iff "
               "P(X >= f | N, 1-p) <= 1-c (upper bound < p); otherwise not-enough-samples",
    "lincov_probability": "scalar: 2*Phi(limit/sigma) - 1; RSS: P(|e| <= limit), e ~ N(0, Sigma) (sphere "
                          "integral of the chi-square(3) cdf)",
    "margin_sigma": "limit/sigma - 3 with sigma the LinCov 1-sigma (RSS: sqrt(trace Sigma))",
}


def exceedance_figure(out: dict, path) -> Path:
    """Per requirement: the fraction of samples with |deviation| > t·limit against t (MC, steps), the
    LinCov Gaussian curve (scalar: erfc; RSS: 2·10⁵ fixed-seed Gaussian draws of N(0, Σ)) and the
    allowed failure fraction 1 − p.  Agg canvas, no pyplot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from scipy.special import erfc
    rows = out["requirements"]
    nc = min(len(rows), 3)
    nr = -(-len(rows) // nc)
    fig = Figure(figsize=(4.2 * nc, 3.0 * nr), layout="constrained")
    FigureCanvasAgg(fig)
    t = np.linspace(0, 3, 301)
    rng = np.random.default_rng(0)
    for j, r in enumerate(rows):
        ax = fig.add_subplot(nr, nc, j + 1)
        x = np.sort(out["_samples"][r["name"]] / r["limit"])
        N = len(out["_samples"][r["name"]]) + out["n_failed_runs"]
        ex = 1 - np.searchsorted(x, t, side="right") / N
        ax.step(t, np.where(ex > 0, ex, np.nan), where="post", label=f"MC (N = {N})")   # none beyond: no line
        lam = np.asarray(out["_gauss_eigenvalues"][r["name"]]) / r["limit"] ** 2
        if lam.size == 1:
            g = erfc(t / np.sqrt(2 * lam[0]))
        else:
            q = np.sort(np.sum(rng.standard_normal((200_000, 3)) ** 2 * np.maximum(lam, 0), axis=1))
            g = 1 - np.searchsorted(q, t ** 2, side="right") / q.size
        ax.semilogy(t, np.maximum(g, 1e-6), "--", label="LinCov Gaussian")
        ax.axhline(1 - r["probability"], color="k", lw=0.8, label="allowed 1 − p")
        ax.axvline(1.0, color="r", lw=0.8)
        ax.set_ylim(max(0.2 / N, 1e-6), 1.2)
        ax.set_title(f"{r['name']}\n{r['verdict']} ({r['n_failures']} of {N})", fontsize=8)
        ax.set_xlabel("|deviation| / limit", fontsize=8)
        ax.set_ylabel("fraction exceeding", fontsize=8)
        ax.tick_params(labelsize=7)
        if j == 0:
            ax.legend(fontsize=7)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110)
    return p


# ------------------------------------------------------------------------------------------------
# precision-driven Monte Carlo (--until-ci REL)

def precision_entries(st) -> dict:
    """Per-sample values whose 3σ about zero is each reported insertion and key-point RSS/mass 3σ."""
    from symascent.design.verification import mc_samples
    return {n: mc_samples(st, n) for n in supported_names()}


def half_widths(st) -> dict:
    """name → (3σ, bootstrap half-width): percentile bootstrap, BOOT_LEVEL, BOOT_N resamples, fixed seed."""
    from symascent.montecarlo import bootstrap_ci, three_sigma
    out = {}
    for n, x in precision_entries(st).items():
        x = np.asarray(x, float)[:, None]
        lo, hi = bootstrap_ci(x, BOOT_LEVEL, BOOT_N, BOOT_SEED)[0]
        out[n] = (float(three_sigma(x)[0]), float(hi - lo) / 2)
    return out


def precise_enough(hw: dict, rel: float) -> tuple[bool, str, float]:
    """(every half-width ≤ rel × its 3σ, the worst entry, its relative half-width)."""
    worst, wv = "", -1.0
    for n, (v, h) in hw.items():
        r = h / v if v > 0 else (0.0 if h == 0 else math.inf)
        if r > wv:
            worst, wv = n, r
    return wv <= rel, worst, wv


def run_until_ci(sc, cl, fl, rel: float, n0: int, seed: int, batch: int = DEFAULT_BATCH, workers: int = 1,
                 max_n: int = 20000, quiet: bool = True):
    """Batches of ``batch`` samples after the first ``n0`` until :func:`precise_enough` or ``max_n``;
    returns (data, statistics, precision record).  The samples are those of a fixed-N run of the N reached."""
    from symascent import montecarlo
    if not rel > 0:
        raise ValueError(f"--until-ci: expected a positive relative half-width, got {rel}")
    n = min(n0, max_n)
    data = run_range(sc, seed, 0, n, batch, workers)
    while True:
        st = montecarlo.statistics(cl, fl, data, seed)
        ok, worst, wv = precise_enough(half_widths(st), rel)
        if not quiet:
            print(f"  until-ci: N = {n}: worst relative half-width {wv:.4f} ({worst})", flush=True)
        if ok or n >= max_n:
            break
        m = min(n + batch, max_n)
        data = merge([data, run_range(sc, seed, n, m, batch, workers)])
        n = m
    return data, st, {"rel": rel, "n_reached": n, "met": bool(ok), "max_n": int(max_n), "worst_entry": worst,
                      "worst_rel_half_width": wv, "level": BOOT_LEVEL, "n_boot": BOOT_N, "boot_seed": BOOT_SEED}
