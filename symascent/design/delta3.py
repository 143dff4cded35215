"""Betts' Delta III launch to GTO (Betts 2010, Example 6.15) on :mod:`symascent.design.multiphase`.

The mission is a :class:`~symascent.closedloop.flightplan.FlightPlan` built from the scenario
(:func:`delta3_plan`): four phases (6 boosters + stage 1, 3 boosters + stage 1, stage 1, stage 2), each
with the one point-mass ``rates`` map (x, u, π) → ẋ and its own propulsion π = (thrust, mass flow);
time-triggered transitions at 75.2 s, 75.2 s later and 110.6 s later whose jump maps drop the spent
casings and the first stage; the last phase ends state-triggered on reaching the target orbit (free
duration ≤ 700 s).  The transcription takes its phases, propulsion, durations and jump maps from that
plan (:func:`symascent.design.multiphase.problem_from_plan`).  State x = (r, v, m) in an Earth-centred
inertial frame, control the thrust direction û (|û| = 1); dynamics from
:mod:`symascent.truth.earth.exponential`.
Terminal orbit: the five elements a, e, i, Ω, ω as the smooth equalities h(r, v) = h* (angular
momentum vector: p, i, Ω) and e(r, v)·P̂* = e*, e(r, v)·Q̂* = 0 (eccentricity vector in the target
perifocal frame: e, ω), so no atan2/acos branch enters the NLP.  Objective: maximum final mass.

Units: length R_e, speed √(μ/R_e), time √(R_e³/μ) (806.8 s), mass the lift-off mass.

The initial guess (:func:`honest_guess`) uses none of the solution: Betts' strategy of interpolating
between the pad and a point on the target orbit, here the target's perigee (the natural place to
raise the apogee), with the radius interpolated linearly and the direction along the great circle
(so the guess never goes underground), the velocity linear, the exact mass history (no throttle)
and the thrust along the mean acceleration required minus gravity; stage 2 burns its full 700 s.
"""
from __future__ import annotations

import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from symascent.closedloop.flightplan import FlightPlan, Phase, Transition
from symascent.config import ConfigError
from symascent.design import multiphase as mp
from symascent.truth.earth import exponential as ex

DEFAULT_CASE = Path(__file__).resolve().parents[1] / "scenarios" / "delta3_gto.toml"
DEG = np.pi / 180.0

_SCHEMA = {
    "meta": {"name": str, "source": str},
    "earth": {k: float for k in ("mu_m3ps2", "radius_m", "omega_radps", "rho0_kgpm3",
                                 "scale_height_m", "g0_mps2")},
    "vehicle": {"cd": float, "area_m2": float, "payload_kg": float, "mass_flow": str, "booster": dict,
                "stage1": dict, "stage2": dict},
    "launch": {"latitude_deg": float},
    "target": {k: float for k in ("semi_major_axis_m", "eccentricity", "inclination_deg",
                                  "raan_deg", "arg_perigee_deg")},
    "reference": {"final_mass_kg": float, "asset_final_mass_kg": float},
}
_ENGINE = {"thrust_n": float, "isp_s": float, "mass_kg": float, "propellant_kg": float, "burn_s": float}
MASS_FLOW = ("propellant/burn", "thrust/(isp*g0)")
_PHASE = {"name": str, "boosters": int, "stage": int, "duration_s": float}


def _typed(table: dict, schema: dict, where: str, required=True) -> dict:
    """Check a TOML table against {key: type}: unknown, missing and mistyped keys are named."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    for k in table:
        if k not in schema:
            raise ConfigError(f"{where}.{k}: unknown key (expected one of {', '.join(schema)})")
    out = {}
    for k, typ in schema.items():
        if k not in table:
            if required and not (where == "phases" and k == "duration_s"):
                raise ConfigError(f"{where}.{k}: missing")
            continue
        v = table[k]
        ok = isinstance(v, typ) or (typ is float and isinstance(v, int) and not isinstance(v, bool))
        if not ok or isinstance(v, bool):
            raise ConfigError(f"{where}.{k}: expected {typ.__name__}, got {v!r}")
        if typ is float and not float(v) > 0 and k not in ("raan_deg", "arg_perigee_deg", "latitude_deg"):
            raise ConfigError(f"{where}.{k}: must be positive, got {v!r}")
        out[k] = float(v) if typ is float else v
    return out


def _override(data: dict, overrides: dict) -> dict:
    """Apply {"dotted.key": value} overrides to the raw TOML tables (tables must exist)."""
    for key, val in (overrides or {}).items():
        *path, last = key.split(".")
        node = data
        for part in path:
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"--set: '{key}': no table '{part}'")
            node = node[part]
        node[last] = val
    return data


def load_case(path: str | Path | None = None, overrides: dict | None = None) -> dict:
    """Read and validate the Delta III scenario TOML; every error names the key at fault."""
    p = Path(path) if path is not None else DEFAULT_CASE
    try:
        data = _override(tomllib.loads(p.read_text()), overrides)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"case: cannot read {p}: {exc}") from None
    allowed = set(_SCHEMA) | {"phases"}
    for k in data:
        if k not in allowed:
            raise ConfigError(f"{k}: unknown table (expected one of {', '.join(sorted(allowed))})")
    case = {k: _typed(data.get(k), s, k) for k, s in _SCHEMA.items()}
    if case["vehicle"]["mass_flow"] not in MASS_FLOW:
        raise ConfigError(f"vehicle.mass_flow: expected one of {MASS_FLOW}, got {case['vehicle']['mass_flow']!r}")
    for e in ("booster", "stage1", "stage2"):
        case["vehicle"][e] = _typed(case["vehicle"][e], _ENGINE | ({"count": int} if e == "booster" else {}),
                                    f"vehicle.{e}")
        eng = case["vehicle"][e]
        mdot_isp = eng["thrust_n"] / (eng["isp_s"] * case["earth"]["g0_mps2"])
        if abs(mdot_isp * eng["burn_s"] - eng["propellant_kg"]) > 1e-3 * eng["propellant_kg"]:
            raise ConfigError(f"vehicle.{e}: thrust/(Isp g0) × burn_s = {mdot_isp * eng['burn_s']:.1f} kg "
                              f"differs from propellant_kg = {eng['propellant_kg']} by more than 0.1 %")
    phases = data.get("phases")
    if not isinstance(phases, list) or not phases:
        raise ConfigError("phases: expected an array of tables [[phases]]")
    case["phases"] = [_typed(ph, _PHASE, "phases") for ph in phases]
    _check_phases(case)
    return case


def _check_phases(case: dict) -> None:
    v = case["vehicle"]
    used = 0
    for k, ph in enumerate(case["phases"]):
        if ph["stage"] not in (1, 2):
            raise ConfigError(f"phases[{k}].stage: expected 1 or 2, got {ph['stage']}")
        if not 0 <= ph["boosters"] <= v["booster"]["count"] - used:
            raise ConfigError(f"phases[{k}].boosters: {ph['boosters']} but only "
                              f"{v['booster']['count'] - used} boosters remain")
        if ph["boosters"] and abs(ph.get("duration_s", -1) - v["booster"]["burn_s"]) > 1e-9:
            raise ConfigError(f"phases[{k}].duration_s: a phase burning boosters lasts their burn "
                              f"time {v['booster']['burn_s']} s")
        if "duration_s" not in ph and k != len(case["phases"]) - 1:
            raise ConfigError(f"phases[{k}].duration_s: only the last phase may have a free duration")
        used += ph["boosters"]
    if used != v["booster"]["count"]:
        raise ConfigError(f"phases: {used} boosters burn but vehicle.booster.count = {v['booster']['count']}")
    s1 = sum(ph.get("duration_s", 0.0) for ph in case["phases"] if ph["stage"] == 1)
    if abs(s1 - v["stage1"]["burn_s"]) > 1e-9:
        raise ConfigError(f"phases: stage 1 burns {s1} s but vehicle.stage1.burn_s = {v['stage1']['burn_s']}")


@dataclass(frozen=True)
class Units:
    """Nondimensionalisation: L = R_e, V = √(μ/R_e), T = L/V, M = lift-off mass; ``mu`` is μ in these
    units (1 by their definition; the SI value in :func:`si_units`)."""
    L: float
    V: float
    T: float
    M: float
    mu: float = 1.0

    @property
    def F(self) -> float:
        return self.M * self.L / self.T ** 2


def mdot(eng: dict, g0: float, mode: str = MASS_FLOW[0]) -> float:
    """Mass flow of one engine: its propellant load over its burn time (default: then every engine
    burns exactly its load and drops exactly its stated inert mass), or T/(Isp g0)."""
    return eng["propellant_kg"] / eng["burn_s"] if mode == MASS_FLOW[0] else eng["thrust_n"] / (eng["isp_s"] * g0)


def vehicle_masses(case: dict) -> dict:
    """Lift-off mass, per-phase (thrust N, mass flow kg/s) and inert mass dropped after each phase."""
    v, g0 = case["vehicle"], case["earth"]["g0_mps2"]
    mode = v["mass_flow"]
    b, s1, s2 = v["booster"], v["stage1"], v["stage2"]
    m0 = b["count"] * b["mass_kg"] + s1["mass_kg"] + s2["mass_kg"] + v["payload_kg"]
    prop, drops = [], []
    phases = case["phases"]
    for k, ph in enumerate(phases):
        st = s1 if ph["stage"] == 1 else s2
        prop.append((ph["boosters"] * b["thrust_n"] + st["thrust_n"],
                     ph["boosters"] * mdot(b, g0, mode) + mdot(st, g0, mode)))
        drop = ph["boosters"] * (b["mass_kg"] - b["propellant_kg"])
        if k + 1 < len(phases) and phases[k + 1]["stage"] != ph["stage"]:
            drop += st["mass_kg"] - st["propellant_kg"]
        drops.append(drop)
    return {"m0": m0, "propulsion": prop, "drops": drops[:-1]}


def pad_state(case: dict):
    """Pad position on the inertial x–z plane and its velocity ω × r (at rest on the surface)."""
    e = case["earth"]
    lat = case["launch"]["latitude_deg"] * DEG
    r = e["radius_m"] * np.array([np.cos(lat), 0.0, np.sin(lat)])
    return r, np.cross([0.0, 0.0, e["omega_radps"]], r)


def target_frame(case: dict):
    """Target semi-latus rectum p, unit normal ŵ, perigee P̂ and Q̂ = ŵ × P̂."""
    t = case["target"]
    a, e = t["semi_major_axis_m"], t["eccentricity"]
    i, raan, w = (t[k] * DEG for k in ("inclination_deg", "raan_deg", "arg_perigee_deg"))
    cO, sO, ci, si, cw, sw = np.cos(raan), np.sin(raan), np.cos(i), np.sin(i), np.cos(w), np.sin(w)
    P = np.array([cO * cw - sO * sw * ci, sO * cw + cO * sw * ci, sw * si])
    W = np.array([si * sO, -si * cO, ci])
    return a * (1 - e * e), W, P, np.cross(W, P)


def scaled_units(case: dict) -> Units:
    """The optimiser's nondimensional units."""
    e = case["earth"]
    return Units(e["radius_m"], np.sqrt(e["mu_m3ps2"] / e["radius_m"]),
                 np.sqrt(e["radius_m"] ** 3 / e["mu_m3ps2"]), vehicle_masses(case)["m0"])


def si_units(case: dict) -> Units:
    return Units(1.0, 1.0, 1.0, 1.0, case["earth"]["mu_m3ps2"])


def environment(case: dict, u: Units) -> dict:
    """The constants of the truth model :func:`~symascent.truth.earth.exponential.rocket_rates` in units u."""
    e, v = case["earth"], case["vehicle"]
    return {"mu": u.mu, "r_e": e["radius_m"] / u.L, "rho0": e["rho0_kgpm3"] * u.L ** 3 / u.M,
            "h_scale": e["scale_height_m"] / u.L, "cd_s": v["cd"] * v["area_m2"] / u.L ** 2,
            "omega_e": e["omega_radps"] * u.T}


def insertion_conditions(case: dict, u: Units):
    """ψ(r, v) of the target orbit in units u (angular momentum vector, eccentricity vector in the
    target perifocal frame; see the module docstring) as an SX expression builder."""
    p, W, P, Q = target_frame(case)
    ecc_t = case["target"]["eccentricity"]

    def psi(z, t, params):
        r, vv = z[0:3], z[3:6]
        h = ca.cross(r, vv)
        ecc = ca.cross(vv, h) / u.mu - r / ca.norm_2(r)
        return ca.vertcat(h - np.sqrt(u.mu * p / u.L) * W, ca.dot(ecc, P) - ecc_t, ca.dot(ecc, Q))
    return psi


def _jettison(ph: dict, nxt: dict) -> str:
    parts = ([f"{ph['boosters']} booster casings"] if ph["boosters"] else []) \
        + ([f"stage {ph['stage']}"] if nxt["stage"] != ph["stage"] else [])
    return "jettison " + " and ".join(parts) if parts else f"end of {ph['name']}"


def delta3_plan(case: dict, u: Units | None = None) -> FlightPlan:
    """The mission as a flight plan in units ``u`` (default SI; the optimiser uses :func:`scaled_units`):
    per phase the truth model's rates map and its propulsion (thrust, mass flow); time-triggered
    jettisons with mass-drop jump maps (z, t, k) → z (k empty); the last phase ends when the target orbit is reached
    (state-triggered, Ψ = the insertion conditions; free duration up to its stage's burn time) or, if
    the scenario gives its duration, at that time."""
    u = si_units(case) if u is None else u
    v, ms, rows = case["vehicle"], vehicle_masses(case), case["phases"]
    x, uu, pi = ca.SX.sym("x", 7), ca.SX.sym("u", 3), ca.SX.sym("p", 2)
    rd, vd, md = ex.rocket_rates(x[0:3], x[3:6], x[6], uu, thrust=pi[0], mdot=pi[1], **environment(case, u))
    z, t, p_, k_ = ca.SX.sym("z", 7), ca.SX.sym("t"), ca.SX.sym("p", 0), ca.SX.sym("k", 0)   # k: no parameters
    psi = insertion_conditions(case, u)(z, t, p_)
    maps = {"rates": ca.Function("f", [x, uu, pi], [ca.vertcat(rd, vd, md)]),
            "psi_insertion": ca.Function("psi_insertion", [z, t, p_, k_], [psi], ["z", "t", "p", "k"], ["psi"])}
    phases, trans, prev = [], [], None
    for k, ph in enumerate(rows):
        thrust, mdot_ = ms["propulsion"][k]
        free = "duration_s" not in ph
        st = v["stage1"] if ph["stage"] == 1 else v["stage2"]
        phases.append(Phase(ph["name"], "point_mass", rates="rates",
                            propulsion=(float(thrust / u.F), float(mdot_ * u.T / u.M)),
                            max_duration_s=float(st["burn_s"] / u.T) if free else None))
        timing = {} if free else ({"at_s": float(ph["duration_s"] / u.T)} if prev is None
                                  else {"after": prev, "delay_s": float(ph["duration_s"] / u.T)})
        if k + 1 == len(rows):
            trans.append(Transition("insertion", ph["name"], None, trigger="psi_insertion" if free else None,
                                    **timing))
            continue
        name, jump = _jettison(ph, rows[k + 1]), f"drop_{k}"
        maps[jump] = ca.Function(jump, [z, t, k_], [ca.vertcat(z[0:6], z[6] - ms["drops"][k] / u.M)])
        trans.append(Transition(name, ph["name"], rows[k + 1]["name"], jump=jump, **timing))
        prev = name
    t_max = sum(p_.max_duration_s or 0.0 for p_ in phases) + sum(r.get("duration_s", 0.0) for r in rows) / u.T
    return FlightPlan(tuple(phases), tuple(trans), maps, t_max_s=t_max)


def build_problem(case: dict) -> tuple[mp.Problem, Units]:
    """The nondimensional multi-phase problem of :func:`delta3_plan` (in :func:`scaled_units`) and its units."""
    u = scaled_units(case)
    plan = delta3_plan(case, u)
    xf, tf = ca.SX.sym("xf", 7), ca.SX.sym("tf")
    objective = ca.Function("objective", [xf, tf], [-xf[6]])
    path = ca.Function("path", [xf], [ca.sumsqr(xf[0:3])])
    r0, v0 = pad_state(case)
    x0 = np.r_[r0 / u.L, v0 / u.V, 1.0]
    lb = np.r_[np.full(6, -np.inf), 0.0]
    prob = mp.problem_from_plan(plan, x0, objective, path=path, path_lb=np.array([1.0]),
                                path_ub=np.array([np.inf]), x_lb=lb)
    if not plan.end.state_triggered:      # a fixed-duration last phase: the orbit is a terminal condition
        psi = insertion_conditions(case, u)
        prob.terminal = ca.Function("terminal", [xf], [psi(xf, 0.0, ())])
    return prob, u


class HonestGuess:
    """The pad-to-target-perigee interpolation described in the module docstring (no solution used).

    ``anomaly_deg`` moves the guessed end point along the target orbit (true anomaly; 0 = perigee,
    the default) — only to show that the optimum does not depend on the choice."""

    def __init__(self, case: dict, prob: mp.Problem, units: Units, anomaly_deg: float = 0.0):
        self.prob, self.u = prob, units
        self.durations = np.array([ph.duration for ph in prob.phases])
        self.tf = float(np.sum(self.durations))
        p, _, P, Q = target_frame(case)
        ecc, nu, pl = case["target"]["eccentricity"], anomaly_deg * DEG, p / units.L
        self.r0, self.v0 = prob.x0[0:3], prob.x0[3:6]
        self.rf = pl / (1 + ecc * np.cos(nu)) * (np.cos(nu) * P + np.sin(nu) * Q)
        self.vf = np.sqrt(1.0 / pl) * (-np.sin(nu) * P + (ecc + np.cos(nu)) * Q)
        self.m_start = [prob.x0[6]]
        for k, ph in enumerate(prob.phases[:-1]):
            m_end = self.m_start[-1] - ph.params[1] * self.durations[k]
            self.m_start.append(float(np.array(mp.call_map(prob.jumps[k], np.r_[np.zeros(6), m_end], 0.0))[6, 0]))

    def __call__(self, k, t, T):
        s = np.clip((np.asarray(t) - self.prob.t0) / self.tf, 0.0, 1.0)
        a0, a1 = self.r0 / np.linalg.norm(self.r0), self.rf / np.linalg.norm(self.rf)
        ang = np.arccos(np.clip(a0 @ a1, -1, 1))
        dirs = (np.outer(np.sin((1 - s) * ang), a0) + np.outer(np.sin(s * ang), a1)) / np.sin(ang)
        rad = np.linalg.norm(self.r0) + s * (np.linalg.norm(self.rf) - np.linalg.norm(self.r0))
        r = (dirs * rad[:, None]).T
        v = (self.v0[:, None] + np.outer(self.vf - self.v0, s).reshape(3, -1))
        t_start = self.prob.t0 + np.sum(self.durations[:k])
        m = self.m_start[k] - self.prob.phases[k].params[1] * (np.asarray(t) - t_start)
        acc = (self.vf - self.v0)[:, None] / self.tf + r / np.linalg.norm(r, axis=0) ** 3
        u = acc / np.linalg.norm(acc, axis=0)
        return np.vstack([r, v, m]), u


def elements(r, v, mu) -> dict:
    """Classical elements (a, e, i, Ω, ω, ν; angles in degrees) of one inertial state (numpy)."""
    r, v = np.asarray(r, float), np.asarray(v, float)
    h = np.cross(r, v)
    n = np.cross([0.0, 0.0, 1.0], h)
    ev = np.cross(v, h) / mu - r / np.linalg.norm(r)
    e = np.linalg.norm(ev)
    a = 1.0 / (2.0 / np.linalg.norm(r) - v @ v / mu)
    i = np.arccos(h[2] / np.linalg.norm(h))
    raan = np.arctan2(n[1], n[0]) % (2 * np.pi)
    w = np.arccos(np.clip(n @ ev / (np.linalg.norm(n) * e), -1, 1))
    w = w if ev[2] >= 0 else 2 * np.pi - w
    nu = np.arctan2(np.cross(ev, r) @ h / np.linalg.norm(h), ev @ r)
    return {"a_m": float(a), "e": float(e), "i_deg": float(i / DEG), "raan_deg": float(raan / DEG),
            "argp_deg": float(w / DEG), "true_anomaly_deg": float(nu / DEG)}


def resimulate(case: dict, sol: mp.Solution, units: Units, rtol: float = 1e-12) -> dict:
    """Fly the optimal thrust direction through the SI truth model (numpy) with DOP853, interval by
    interval, phase by phase of the SI flight plan (its propulsion, its jump maps at the transitions);
    return the SI history and the terminal elements."""
    e = case["earth"]
    env = environment(case, si_units(case))
    plan = delta3_plan(case)
    chain = mp.plan_chain(plan)
    if [ph.name for ph, _ in chain] != [ph.name for ph in sol.problem.phases]:
        raise ValueError("resimulate: the solution's phases are not the flight plan's")
    r0, v0 = pad_state(case)
    x = np.r_[r0, v0, vehicle_masses(case)["m0"]]
    ts, xs, us, phase = [], [], [], []
    for p, (ph, tr) in enumerate(chain):
        T, md = ph.propulsion
        for j in range(len(sol.mesh[p])):
            ta, tb, u = sol.interval_control(p, j)

            def rhs(t, y, u=u, T=T, md=md):
                rd, vd, mdot_ = ex.rocket_rates(y[0:3], y[3:6], y[6], u(t / units.T), thrust=T, mdot=md, **env)
                return np.r_[rd, vd, mdot_]
            r = solve_ivp(rhs, (ta * units.T, tb * units.T), x, method="DOP853", rtol=rtol,
                          atol=np.r_[np.full(3, 1e-6), np.full(3, 1e-9), 1e-9])
            ts.append(r.t), xs.append(r.y), phase.append(np.full(r.t.size, p))
            us.append(np.array([u(tt / units.T) for tt in r.t]).T)
            x = r.y[:, -1]
        if tr.jump is not None:
            x = np.array(mp.call_map(plan.maps[tr.jump], x, ts[-1][-1])).ravel()
    t, X, U = np.concatenate(ts), np.hstack(xs), np.hstack(us)
    return {"t_s": t, "phase": np.concatenate(phase), "r_m": X[0:3], "v_mps": X[3:6], "m_kg": X[6],
            "u": U / np.linalg.norm(U, axis=0), "final_mass_kg": float(X[6, -1]),
            "final": elements(X[0:3, -1], X[3:6, -1], e["mu_m3ps2"])}


def element_errors(achieved: dict, case: dict) -> dict:
    """Achieved minus target elements (a in m, angles in degrees wrapped to (−180, 180])."""
    t = case["target"]
    out = {"a_m": achieved["a_m"] - t["semi_major_axis_m"], "e": achieved["e"] - t["eccentricity"]}
    for k, tk in (("i_deg", "inclination_deg"), ("raan_deg", "raan_deg"), ("argp_deg", "arg_perigee_deg")):
        out[k] = (achieved[k] - t[tk] + 180.0) % 360.0 - 180.0
    return out


#: Re-simulation acceptance of issue 16 (a in m, e, angles in degrees)
RESIM_TOL = {"a_m": 1000.0, "e": 1e-4, "i_deg": 0.01, "raan_deg": 0.01, "argp_deg": 0.01}
#: Default starting mesh (intervals per phase), interval error tolerance, optimum-moved tolerance
MESH0 = (3, 3, 4, 10)
ERR_TOL = 1e-8
MASS_TOL_KG = 1e-3


@dataclass
class Result:
    summary: dict
    solution: mp.Solution
    resim: dict
    units: Units
    case: dict


def optimize_delta3(case: dict | str | Path | None = None, *, mesh=MESH0, err_tol: float = ERR_TOL,
                    mass_tol_kg: float = MASS_TOL_KG, refine: bool = True, ipopt: dict | None = None,
                    say=lambda s: None) -> Result:
    """Solve the benchmark (refined unless ``refine`` is False), re-solve the final mesh from the
    honest guess for its timing, re-simulate, and summarise (JSON-able ``Result.summary``)."""
    case = case if isinstance(case, dict) else load_case(case)
    t_all = time.perf_counter()
    prob, u = build_problem(case)
    guess = HonestGuess(case, prob, u)
    mesh0 = mp.uniform_mesh(mesh)
    if refine:
        sol, hist = mp.solve_refined(prob, mesh0, guess, err_tol=err_tol, obj_tol=mass_tol_kg / u.M,
                                     ipopt=ipopt, say=say)
    else:
        sol = mp.Transcription(prob, mesh0, ipopt=ipopt).solve(guess)
        hist = [{"round": 0, "intervals": sol.n_intervals, "objective": sol.objective, "moved": None,
                 "max_error": float(max(e.max() for e in mp.interval_errors(sol))),
                 "iterations": sol.iterations, "build_s": sol.build_s, "solve_s": sol.solve_s,
                 "status": sol.status}]
    total_s = time.perf_counter() - t_all
    final = mp.Transcription(prob, sol.mesh, ipopt=ipopt)     # the final mesh, cold from the guess
    cold = final.solve(guess)
    t0 = time.perf_counter()
    rs = resimulate(case, sol, u)
    resim_s = time.perf_counter() - t0
    m_f = -sol.objective * u.M
    ref = case["reference"]["final_mass_kg"]
    err = element_errors(rs["final"], case)
    summary = {
        "final_mass_kg": m_f, "betts_final_mass_kg": ref,
        "asset_final_mass_kg": case["reference"]["asset_final_mass_kg"],
        "difference_kg": m_f - ref, "difference_pct": 100.0 * (m_f - ref) / ref,
        "mass_flow": case["vehicle"]["mass_flow"],
        "phases": [{"name": ph.name, "start_s": float(t0_ * u.T), "end_s": float((t0_ + T) * u.T)}
                   for ph, t0_, T in zip(prob.phases, sol.t_starts, sol.durations)],
        "ipopt_status": sol.status, "iterations": sol.iterations,
        "intervals": sol.n_intervals, "degree": sol.degree, "nlp_variables": int(final.w.shape[0]),
        "refinement": [{**h, "final_mass_kg": -h["objective"] * u.M,
                        "moved_kg": None if h["moved"] is None else h["moved"] * u.M} for h in hist],
        "final_mesh_from_guess": {"build_s": final.build_s, "solve_s": cold.solve_s,
                                  "iterations": cold.iterations, "status": cold.status,
                                  "final_mass_kg": -cold.objective * u.M},
        "total_s": total_s, "resim_s": resim_s,
        "resim": {"final_mass_kg": rs["final_mass_kg"], "elements": rs["final"], "errors": err,
                  "within_tolerance": {k: bool(abs(err[k]) <= RESIM_TOL[k]) for k in RESIM_TOL}},
    }
    return Result(summary, sol, rs, u, case)
