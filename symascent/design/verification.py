"""Verification of a sizing: the scenario with the chosen grades applied to its error table, flown by a
fresh LinCov and by a Monte Carlo with percentile-bootstrap 95 % intervals of each 3σ (docs/sizing.md
defines ``all_met_95``)."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from symascent import lincov, montecarlo
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import ClosedLoop
from symascent.config.units import DEG
from symascent.design.catalogue import GROUP_KEYS, Catalogue
from symascent.montecarlo.runner import DEFAULT_BATCH

#: columns of ``montecarlo.statistics(...).insertion_deviations``
MC_INSERTION_COLUMNS = ("burn_time_s", "altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg",
                        "propellant_kg")
MC_LEVEL = 0.95


def sized_overrides(sc, catalogue: Catalogue, grades: dict) -> dict:
    """``{dotted scenario key: value}`` scaling the scenario's 3σ of every item's groups by its grade; an
    aiding sensor among the items (:meth:`~symascent.design.catalogue.Catalogue.with_sensors`) is switched on."""
    out = {f"sensors.{s}.enabled": True for s in catalogue.installed()}
    for name, it in catalogue.items.items():
        g = float(grades[name])
        for grp in it.groups:
            for key in GROUP_KEYS[grp]:
                v = sc.get(key)
                out[key] = [float(x) * g for x in v] if isinstance(v, tuple) else float(v) * g
    return out


def sized_scenario(sc, catalogue: Catalogue, grades: dict):
    """The scenario with every item's groups scaled by its grade, renamed ``<case>_sized``."""
    ov = sized_overrides(sc, catalogue, grades)
    ov["meta.name"] = f"{sc.meta.name}_sized"
    ov["meta.description"] = "sized hardware grades: " + ", ".join(f"{k} {v:.4g}" for k, v in grades.items())
    return sc.replace(**ov)


def lookup(summary: dict, name: str) -> float:
    """A requirement's 3σ in a LinCov or Monte Carlo summary (``insertion_3sigma.*``, ``key_points.*``)."""
    parts = name.split(".")
    if parts[0] == "insertion_3sigma":
        return float(summary["insertion_3sigma"][parts[1]])
    v = summary["key_points"][parts[1]][parts[2]][parts[3]]
    return float(v[3] if len(parts) > 4 and parts[4] == "rss" else v)


@dataclass
class LinCovCheck:
    """A fresh LinCov of a sized scenario against the limits (the summary and the ClosedLoop are kept for
    reuse by the Monte Carlo; :meth:`to_json` leaves them out)."""
    three_sigma: dict
    rel_violation: dict
    max_rel_violation: float
    all_met: bool
    wall_s: float
    summary: dict
    closed_loop: ClosedLoop

    def to_json(self) -> dict:
        return {"three_sigma": self.three_sigma, "rel_violation": self.rel_violation,
                "max_rel_violation": self.max_rel_violation, "all_met": self.all_met, "wall_s": self.wall_s}


def verify_lincov(sc_sized, limits: dict) -> LinCovCheck:
    """Fresh LinCov of the sized scenario: each requirement's 3σ, its relative violation and ``all_met``
    (violation ≤ 1e-6)."""
    t0 = time.perf_counter()
    cl = ClosedLoop(sc_sized)
    res = lincov.run(cl)
    summ = lincov.summary(cl, res)
    vals = {n: lookup(summ, n) for n in limits}
    rel = {n: vals[n] / limits[n] - 1 for n in limits}
    return LinCovCheck(vals, rel, max(rel.values()), bool(max(rel.values()) <= 1e-6), time.perf_counter() - t0,
                       summ, cl)


def mc_samples(stats, name: str) -> np.ndarray:
    """Per-sample deviations whose 3σ about zero is the Monte Carlo value of requirement ``name``;
    for an RSS entry the per-sample norm (its second moment is the sum of the axes')."""
    parts = name.split(".")
    if parts[0] == "insertion_3sigma":
        return np.asarray(stats.insertion_deviations)[:, MC_INSERTION_COLUMNS.index(parts[1])]
    kp, grp, q = parts[1], parts[2], parts[3]
    pre = "e_" if grp == "nav_error_3sigma" else "d_"
    e = np.asarray(stats.sample_errors[kp][pre + q], float)
    if q in ("attitude_deg", "angular_velocity_dps"):
        e = e / DEG
    if e.ndim == 2 and e.shape[1] > 1:
        return np.linalg.norm(e, axis=1)
    return e.reshape(-1)


def verify_montecarlo(sc_sized, limits: dict, n: int = 500, seed: int = 1, batch: int = DEFAULT_BATCH, workers: int = 1,
                      progress=None, cl=None) -> dict:
    """Monte Carlo of the sized scenario; per requirement the MC 3σ, its percentile-bootstrap 95 % interval
    and met_95 = (lower bound ≤ limit): the MC does not show, at 95 % confidence, that the requirement is
    exceeded.  ``demonstrated_95`` = (upper bound ≤ limit) is the stronger statement that it is met."""
    t0 = time.perf_counter()
    data = montecarlo.run(sc_sized, n, seed, batch=batch, workers=workers, progress=progress)
    cl = cl or ClosedLoop(sc_sized)
    st = montecarlo.statistics(cl, simulate.nominal(cl), data, seed)
    reqs = {}
    for name, L in limits.items():
        x = mc_samples(st, name)[:, None]
        val = float(montecarlo.three_sigma(x)[0])
        lo, hi = (float(v) for v in montecarlo.bootstrap_ci(x, MC_LEVEL, seed=seed)[0])
        reqs[name] = {"limit": L, "mc_3sigma": val, "lo95": lo, "hi95": hi, "met_95": bool(lo <= L),
                      "demonstrated_95": bool(hi <= L)}
    return {"n_samples": int(st.n_samples), "n_failed": int(st.n_failed), "seed": int(seed),
            "all_met_95": bool(all(r["met_95"] for r in reqs.values())),
            "all_demonstrated_95": bool(all(r["demonstrated_95"] for r in reqs.values())),
            "fractional_error": float(st.fractional_error),
            "definition": "met_95: lower bound of the percentile-bootstrap 95 % interval of the MC 3σ <= limit",
            "requirements": reqs, "wall_s": time.perf_counter() - t0}

