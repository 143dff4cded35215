"""Exact error budgets (issue: error budgets and sizing): the variance contribution of every
independent error source to every insertion 3σ and to the RSS values at the key points.

LinCov is linear in the initial covariance S0 and the noise covariance Q, so the variance of any
output y = r δz at a probe point splits exactly into per-source terms.  One adjoint sweep backward
through the same op-by-op linear maps that LinCov propagated (A of each step, the PEG-call maps, the
fine-count shaping) gives, for all outputs at once,

    var(y) = Σ_sources (λ₀ G0)_s² S0_s + Σ_steps Σ_channels (λ_{k+1} B_k)_c² Q_c ,

with λ the adjoint row of the output.  Contributions are grouped as in Tables 7.1–7.2.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.closedloop.assembly import NOISE, SOURCES, ClosedLoop
from symascent.closedloop.outputs import KEY_POINTS, nav_error_matrix
from symascent.config.units import DEG
from symascent.lincov.propagate import LinCovResult
from symascent.lincov.propagate import run as run_lincov
from symascent.truth.errors import error_states, measurement_noises, sensor_error_states, white_noises

R2D2 = (1 / DEG) ** 2


def source_groups(sc) -> list[str]:
    """Budget group of every initial source (SOURCES order)."""
    g = [""] * SOURCES.n
    named = {"dr_ned": "initial.position", "er_ned": "knowledge.position", "dth_b": "initial.attitude",
             "eth_b": "knowledge.attitude", "dm": "initial.mass"}
    for b, name in named.items():
        for i in range(SOURCES.slice(b).start, SOURCES.slice(b).stop):
            g[i] = name
    for es in error_states(sc) + sensor_error_states(sc):
        for i in range(SOURCES.slice("p_" + es.name).start, SOURCES.slice("p_" + es.name).stop):
            g[i] = es.group
    return g


def noise_groups(sc) -> list[str]:
    g = [""] * NOISE.n
    for wn in white_noises(sc):
        for i in range(NOISE.slice(wn.name).start, NOISE.slice(wn.name).stop):
            g[i] = wn.group
    for es in error_states(sc) + sensor_error_states(sc):
        for i in range(NOISE.slice("xi_" + es.name).start, NOISE.slice("xi_" + es.name).stop):
            g[i] = es.group
    for mn in measurement_noises(sc):                     # the aiding sensors' measurement noise
        for i in range(NOISE.slice(mn.name).start, NOISE.slice(mn.name).stop):
            g[i] = mn.group
    return g


def output_rows(res: LinCovResult) -> tuple[list[str], list[tuple[int, list, float]]]:
    """Named outputs as (probe state index, rows, unit factor); RSS outputs are sums of rows."""
    na = len(res.act)
    di = res.disp_index()
    E = nav_error_matrix()[:, res.act]
    rows, names = [], []

    def unit_row(sl, k):
        r = np.zeros(na)
        r[sl.start + k] = 1.0
        return r

    def add(name, idx, rlist, f):
        names.append(name)
        rows.append((idx, np.array(rlist), f))

    tr, j = res.end_event()
    add("insertion_3sigma.burn_time_s", j, [res.propagator.ops[j].time_row()], 1.0)
    H = res.H_end()
    probes = res.probes
    end = probes["t_meco"]
    for i, q in enumerate(("altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg")):
        add(f"insertion_3sigma.{q}", end, [H[i]], 1.0)
    add("insertion_3sigma.propellant_kg", end, [unit_row(di["m"], 0)], 1.0)
    for kp in KEY_POINTS:
        idx = probes[kp]
        for q, b in (("position_m", "r_i"), ("velocity_mps", "v_i"), ("attitude_deg", "q_ib"),
                     ("angular_velocity_dps", "omega_b")):
            f = R2D2 if b in ("q_ib", "omega_b") else 1.0
            add(f"key_points.{kp}.dispersion_3sigma.{q}.rss", idx, [unit_row(di[b], k) for k in range(3)], f)
        add(f"key_points.{kp}.dispersion_3sigma.mass_kg", idx, [unit_row(di["m"], 0)], 1.0)
        for n, q in enumerate(("position_m", "velocity_mps", "attitude_deg")):
            f = R2D2 if q == "attitude_deg" else 1.0
            add(f"key_points.{kp}.nav_error_3sigma.{q}.rss", idx, [E[3 * n + k] for k in range(3)], f)
    return names, rows


@dataclass
class Budget:
    """Exact variance contributions V[output, group] (1σ², output units; 3σ² = 9 V)."""
    case: str
    names: list
    groups: list
    V: np.ndarray
    lincov: LinCovResult | None = None

    def table(self) -> dict:
        tot = self.V.sum(axis=1)
        out = {}
        for i, n in enumerate(self.names):
            out[n] = {"total_3sigma": float(3 * np.sqrt(tot[i])),
                      "contributions_3sigma": {g: float(3 * np.sqrt(max(self.V[i, k], 0)))
                                               for k, g in enumerate(self.groups)},
                      "variance_fraction": {g: float(self.V[i, k] / tot[i]) if tot[i] > 0 else 0.0
                                            for k, g in enumerate(self.groups)}}
        return out

    def to_json(self) -> dict:
        return {"case": self.case, "groups": self.groups, "outputs": self.table()}


def group_sum(sc, src: np.ndarray, nwc: np.ndarray) -> tuple[list, np.ndarray]:
    """Per-group sums of per-source (m, n_sources) and per-noise-channel (m, nw) contributions."""
    groups = sorted(set(source_groups(sc)) | set(noise_groups(sc)))
    gi = {g: i for i, g in enumerate(groups)}
    Vrow = np.zeros((src.shape[0], len(groups)))
    for c, g in enumerate(source_groups(sc)):
        Vrow[:, gi[g]] += src[:, c]
    for c, g in enumerate(noise_groups(sc)):
        Vrow[:, gi[g]] += nwc[:, c]
    return groups, Vrow


def variance_contributions(cl: ClosedLoop, res: LinCovResult | None = None) -> Budget:
    """The exact budget from one forward LinCov and one adjoint sweep through the same maps."""
    sc = cl.scenario
    res = res or run_lincov(cl)
    names, outs = output_rows(res)
    # stack all output rows into one adjoint matrix, remembering which rows belong to which output
    inject, owner = {}, []
    for o, (idx, R, f) in enumerate(outs):
        for r in R:
            inject.setdefault(idx, []).append((len(owner), r * np.sqrt(f)))
            owner.append(o)
    Lam, nwc = res.propagator.adjoint(inject, len(owner), res.Q)
    src = (Lam @ res.G0) ** 2 * res.S0
    groups, Vrow = group_sum(sc, src, nwc)
    V = np.zeros((len(names), len(groups)))
    for row, o in enumerate(owner):
        V[o] += Vrow[row]
    return Budget(sc.meta.name, names, groups, V, res)
