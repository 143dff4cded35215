"""Hardware sizing (issue 5): the cheapest hardware grades that meet 3σ requirements.

A catalogue item (``symascent/catalogue/hardware.toml``) scales the baseline 3σ of every error
source in its budget groups by a grade multiplier g ∈ [g_min, g_max] (g = 1 baseline hardware, g < 1
better) at a cost c₀ g^(−k).  LinCov is exactly linear in the error variances and the closed-loop
map contains no error level, so with the exact error budget V[output, group] of
:func:`symascent.budget.variance_contributions` (1σ², computed once) every output's 3σ² at any grades
is a posynomial of the grades,

    3σ_j(g)² = Σ_items g_i² A_ji + b_j,   A_ji = 9 Σ_{groups of item i} V[j, group],
                                           b_j  = 9 Σ_{groups of no item} V[j, group].

Sizing solves   min Σ_i c₀_i g_i^(−k_i)   s.t.  3σ_j(g)² / L_j² − 1 ≤ 0,  g_min ≤ g ≤ g_max
in log grades x = ln g with CasADi's Ipopt.  In x the objective and every constraint are sums of
exponentials, i.e. a geometric program in convex form: the KKT point Ipopt finds is the global
minimum.  Feasibility is decided exactly before solving: every 3σ increases with every grade, so the
requirements can be met iff each is met with every item at g_min.

Duals.  With μ_j ≥ 0 the multiplier of constraint j (Lagrangian cost/C + Σ μ_j r_j, C the baseline
catalogue cost used to normalise the objective), the envelope theorem gives
d cost*/d L_j = −2 C μ_j (3σ_j/L_j)² / L_j.  We report ``dual`` = −d cost*/d L_j ≥ 0: the cost
saved per unit of relaxation of the limit (cost units per output unit), equivalently the marginal
cost of tightening it.  It is zero for inactive requirements.

Verification: a fresh LinCov of the scenario with the chosen grades applied to its error table, and
a Monte Carlo (N = 500 by default) with percentile-bootstrap 95 % intervals of each 3σ
(docs/sizing.md defines ``all_met_95``).
"""
from __future__ import annotations

import hashlib
import json
import math
import time
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from symascent.config.scenario import ConfigError

#: scenario keys holding the 3σ values of each budget group (what a grade multiplies)
GROUP_KEYS = {
    "gyro.scale_factor": ("errors.gyro.scale_factor_ppm",),
    "gyro.misalignment": ("errors.gyro.misalignment_arcsec",),
    "gyro.bias": ("errors.gyro.bias_dph",),
    "gyro.noise": ("errors.gyro.noise_deg_rtsec",),
    "accelerometer.scale_factor": ("errors.accelerometer.scale_factor_ppm",),
    "accelerometer.misalignment": ("errors.accelerometer.misalignment_arcsec",),
    "accelerometer.bias": ("errors.accelerometer.bias_ug",),
    "accelerometer.noise": ("errors.accelerometer.noise_mps_rtsec",),
    "thruster.scale_factor": ("errors.thruster.scale_factor_ppm",),
    "thruster.misalignment": ("errors.thruster.misalignment_rad",),
    "thruster.bias": ("errors.thruster.bias_n",),
    "thruster.noise": ("errors.thruster.noise_n_rtsec",),
    "acs.scale_factor": ("errors.acs.scale_factor_ppm",),
    "acs.misalignment": ("errors.acs.misalignment_rad",),
    "acs.bias": ("errors.acs.bias_nm",),
    "acs.noise": ("errors.acs.noise_nm_rtsec",),
    "slosh.translational": ("errors.slosh.translational_mps2",),
    "slosh.rotational": ("errors.slosh.rotational_radps2",),
    "initial.position": ("errors.initial.position_north_m", "errors.initial.position_east_m",
                         "errors.initial.position_down_m"),
    "initial.attitude": ("errors.initial.attitude_deg",),
    "initial.mass": ("errors.initial.mass_kg",),
    "knowledge.position": ("errors.knowledge.position_north_m", "errors.knowledge.position_east_m",
                           "errors.knowledge.position_down_m"),
    "knowledge.attitude": ("errors.knowledge.attitude_deg",),
}

#: columns of ``montecarlo.statistics(...)["_insertion_dev"]``
MC_INSERTION_COLUMNS = ("burn_time_s", "altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg",
                        "propellant_kg")

ACTIVE_RTOL = 1e-6          # a requirement is active when its slack is below this fraction of the limit
MC_LEVEL = 0.95


class SizingError(RuntimeError):
    """Ipopt did not converge (the message carries its return status)."""


class InfeasibleRequirement(ConfigError):
    """A requirement tighter than the best grades allow (exit status 2 in the CLI)."""

    def __init__(self, message: str, name: str, limit: float, best: float):
        super().__init__(message)
        self.name, self.limit, self.best = name, limit, best


# ------------------------------------------------------------------------------------------------
# catalogue and requirements files

@dataclass(frozen=True)
class Item:
    name: str
    groups: tuple[str, ...]
    g_min: float
    g_max: float
    cost0: float
    exponent: float
    description: str = ""

    def cost(self, g):
        return self.cost0 * np.asarray(g, float) ** (-self.exponent)


@dataclass(frozen=True)
class Catalogue:
    items: dict            # name → Item (file order)
    units: str = "k$"
    source: str = ""

    @property
    def names(self) -> list[str]:
        return list(self.items)

    def baseline_cost(self) -> float:
        return float(sum(it.cost0 for it in self.items.values()))


_ITEM_KEYS = {"description", "groups", "g_min", "g_max", "cost0", "exponent"}


def _num(v, key):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{key}: expected a finite number, got {v!r}")
    return float(v)


def load_catalogue(path: str | Path | None = None) -> Catalogue:
    """Read and validate a hardware catalogue (default: the shipped ``catalogue/hardware.toml``)."""
    if path is None:
        try:
            text = resources.files("symascent").joinpath("catalogue/hardware.toml").read_text()
        except (FileNotFoundError, OSError):
            text = (Path(__file__).resolve().parent.parent / "catalogue" / "hardware.toml").read_text()
        where = "built-in catalogue"
    else:
        p = Path(path)
        if not p.exists():
            raise ConfigError(f"catalogue: file '{p}' not found")
        text, where = p.read_text(), str(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"catalogue: {where} is not valid TOML: {exc}") from None
    for k in data:
        if k not in ("items", "units"):
            raise ConfigError(f"catalogue {k}: unknown key (known: items, units)")
    items_d = data.get("items")
    if not isinstance(items_d, dict) or not items_d:
        raise ConfigError(f"catalogue items: {where} defines no [items.<name>] tables")
    claimed: dict[str, str] = {}
    items = {}
    for name, d in items_d.items():
        pre = f"catalogue items.{name}"
        if not isinstance(d, dict):
            raise ConfigError(f"{pre}: expected a table")
        for k in d:
            if k not in _ITEM_KEYS:
                raise ConfigError(f"{pre}.{k}: unknown key (known: {', '.join(sorted(_ITEM_KEYS))})")
        for k in ("groups", "g_min", "g_max", "cost0", "exponent"):
            if k not in d:
                raise ConfigError(f"{pre}.{k}: missing")
        groups = d["groups"]
        if not isinstance(groups, list) or not groups or not all(isinstance(g, str) for g in groups):
            raise ConfigError(f"{pre}.groups: expected a non-empty list of budget group names")
        for g in groups:
            if g not in GROUP_KEYS:
                raise ConfigError(f"{pre}.groups: unknown budget group '{g}' (known: {', '.join(sorted(GROUP_KEYS))})")
            if g in claimed:
                raise ConfigError(f"{pre}.groups: '{g}' already belongs to item '{claimed[g]}'")
            claimed[g] = name
        g_min, g_max = _num(d["g_min"], pre + ".g_min"), _num(d["g_max"], pre + ".g_max")
        if not 0 < g_min < g_max:
            raise ConfigError(f"{pre}.g_min: need 0 < g_min < g_max, got g_min = {g_min}, g_max = {g_max}")
        c0, k = _num(d["cost0"], pre + ".cost0"), _num(d["exponent"], pre + ".exponent")
        if c0 <= 0:
            raise ConfigError(f"{pre}.cost0: must be positive, got {c0}")
        if k <= 0:
            raise ConfigError(f"{pre}.exponent: must be positive, got {k}")
        desc = d.get("description", "")
        if not isinstance(desc, str):
            raise ConfigError(f"{pre}.description: expected a string")
        items[name] = Item(name, tuple(groups), g_min, g_max, c0, k, desc)
    units = data.get("units", "k$")
    if not isinstance(units, str):
        raise ConfigError("catalogue units: expected a string")
    return Catalogue(items, units, where)


@dataclass(frozen=True)
class Requirements:
    limits: dict                 # requirement name (as written) → 3σ limit, output units
    design: dict = field(default_factory=dict)
    variables: dict = field(default_factory=dict)   # closed-loop design variable → (min, max), SI
    catalogue: str | None = None
    source: str = ""
    description: str = ""


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, prefix + k + "."))
        else:
            out[prefix + k] = v
    return out


def load_requirements(path: str | Path) -> Requirements:
    """Read ``[requirements] "insertion_3sigma.altitude_m" = 250.0 ...`` (3σ limits, output units).

    Optional: top-level ``description``, ``catalogue = "path"`` (relative to this file), a
    ``[design]`` table of fixed closed-loop design values (scenario keys, applied as overrides) and
    ``[design_variables.NAME] min = …, max = …`` for closed-loop design variables optimised together
    with the grades (NAME one of ``omega_acs_radps``, ``zeta_acs``, ``t_fc_s``; SI units)."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"--requirements: file '{p}' not found")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--requirements: {p} is not valid TOML: {exc}") from None
    for k in data:
        if k not in ("requirements", "design", "design_variables", "catalogue", "description"):
            raise ConfigError(f"requirements file {k}: unknown key (known: requirements, design, design_variables, "
                              f"catalogue, description)")
    req = data.get("requirements")
    if not isinstance(req, dict) or not req:
        raise ConfigError(f"requirements: {p} has no [requirements] table of 3σ limits")
    limits = {}
    for name, v in _flatten(req).items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"requirements.{name}: expected a positive 3σ limit, got {v!r}")
        limits[name] = float(v)
    design = data.get("design", {})
    if not isinstance(design, dict):
        raise ConfigError("design: expected a table")
    design = _flatten(design)
    for k, v in design.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"design.{k}: only fixed numeric design values are supported here, got {v!r}")
    variables = {}
    dv = data.get("design_variables", {})
    if not isinstance(dv, dict):
        raise ConfigError("design_variables: expected a table of [design_variables.NAME] tables")
    from symascent.lincov.design_sens import DESIGN_VARIABLES
    for name, spec in dv.items():
        key = f"design_variables.{name}"
        if name not in DESIGN_VARIABLES:
            raise ConfigError(f"{key}: unknown design variable (known: {', '.join(DESIGN_VARIABLES)})")
        if not isinstance(spec, dict) or set(spec) != {"min", "max"}:
            raise ConfigError(f"{key}: expected exactly the keys min and max")
        lo, hi = _num(spec["min"], key + ".min"), _num(spec["max"], key + ".max")
        if not lo < hi:
            raise ConfigError(f"{key}: min ({lo}) must be below max ({hi})")
        if lo <= 0:
            raise ConfigError(f"{key}.min: must be positive, got {lo}")
        if DESIGN_VARIABLES[name][0] in design:
            raise ConfigError(f"{key}: also fixed in [design] as {DESIGN_VARIABLES[name][0]}")
        variables[name] = (lo, hi)
    cat = data.get("catalogue")
    if cat is not None:
        if not isinstance(cat, str):
            raise ConfigError("catalogue: expected a path")
        cat = str(Path(cat) if Path(cat).is_absolute() else p.parent / cat)
    desc = data.get("description", "")
    return Requirements(limits, design, variables, cat, str(p), desc if isinstance(desc, str) else "")


# ------------------------------------------------------------------------------------------------
# the error budget (computed once, cached on disk)

@dataclass
class Budget:
    names: list
    groups: list
    V: np.ndarray                # (outputs, groups) 1σ² contributions
    case: str
    lincov: dict | None = None   # lincov.summary at the scenario's own error levels
    wall_s: float = 0.0
    cached: bool = False

    def row(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ConfigError(f"requirements.{name}: unknown output (use an insertion_3sigma.* entry or a key-point "
                              f"RSS such as key_points.t_meco.nav_error_3sigma.position_m.rss; known: "
                              f"{', '.join(n for n in self.names if n.startswith('insertion') or 't_meco' in n)})") from None

    def three_sigma(self) -> dict:
        return {n: float(3 * np.sqrt(self.V[i].sum())) for i, n in enumerate(self.names)}


#: source files the error budget depends on (the closed-loop map, LinCov and the budget sweep)
BUDGET_SOURCES = ("__init__.py", "math/*.py", "config/*.py", "truth/*.py", "fsw/*.py", "closedloop/*.py", "lincov/*.py",
                  "io/compile.py", "scenarios/*.toml")


def _code_hash() -> str:
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for pattern in BUDGET_SOURCES:
        for f in sorted(root.glob(pattern)):
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def _budget_key(sc) -> str:
    h = hashlib.sha256(json.dumps(sc.to_dict(), sort_keys=True).encode())
    h.update(_code_hash().encode())
    return h.hexdigest()[:20]


def compute_budget(sc, cache: bool = True) -> Budget:
    """Exact variance contributions of every source group to every output (one LinCov + one adjoint
    sweep, ~10-60 s), cached on disk under the compile cache directory by a hash of the scenario and
    of the package source."""
    from symascent.io.compile import cache_dir
    path = cache_dir() / f"sizing_budget_{_budget_key(sc)}.json" if cache else None
    t0 = time.perf_counter()
    if path is not None and path.exists():
        try:
            d = json.loads(path.read_text())
            return Budget(d["names"], d["groups"], np.array(d["V"], float), d["case"], d["lincov"],
                          time.perf_counter() - t0, True)
        except (ValueError, KeyError):
            pass
    from symascent.lincov import budget, propagate as lincov
    from symascent.closedloop.assembly import ClosedLoop
    cl = ClosedLoop(sc)
    names, groups, V, res = budget.variance_contributions(cl)
    summ = lincov.summary(cl, res)
    b = Budget(list(names), list(groups), np.asarray(V, float), sc.meta.name, _jsonable(summ),
               time.perf_counter() - t0, False)
    if path is not None:
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"names": b.names, "groups": b.groups, "V": b.V.tolist(), "case": b.case,
                                   "lincov": b.lincov}))
        tmp.replace(path)
    return b


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items() if not str(k).startswith("_")}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


# ------------------------------------------------------------------------------------------------
# the sizing problem

def _item_arrays(items) -> tuple[np.ndarray, ...]:
    """(g_min, g_max, cost0, exponent) of catalogue items, in order."""
    return tuple(np.array([getattr(it, a) for it in items], float) for a in ("g_min", "g_max", "cost0", "exponent"))


def item_matrix(groups: list, catalogue: Catalogue) -> tuple[np.ndarray, np.ndarray]:
    """(M, free): M[group, item] = 1 if the item's grade scales the group; free[group] = 1 for groups
    of no item.  A = 9 V M and b = 9 V free turn a budget V[output, group] into 3σ² = (g²) Aᵀ + b."""
    items = list(catalogue.items.values())
    M = np.zeros((len(groups), len(items)))
    for i, it in enumerate(items):
        for g in it.groups:
            if g not in groups:
                raise ConfigError(f"catalogue: group {g} not in the error budget (budget groups: {', '.join(groups)})")
            M[groups.index(g), i] = 1.0
    return M, 1.0 - M.sum(axis=1)


class Model:
    """3σ of each requirement as a function of the grades: 3σ² = (g²) Aᵀ + b."""

    def __init__(self, budget: Budget, catalogue: Catalogue, limits: dict):
        self.budget, self.catalogue = budget, catalogue
        self.req_names = list(limits)
        self.limits = np.array([limits[n] for n in self.req_names], float)
        rows = [budget.row(n) for n in self.req_names]
        items = list(catalogue.items.values())
        self.items = items
        unknown = [g for it in items for g in it.groups if g not in budget.groups]
        if unknown:
            raise ConfigError(f"catalogue: group(s) {', '.join(unknown)} not in the error budget "
                              f"(budget groups: {', '.join(budget.groups)})")
        self.M, self.free = item_matrix(budget.groups, catalogue)
        Vr = budget.V[rows]
        self.A = 9 * Vr @ self.M
        self.b = 9 * Vr @ self.free
        self.g_min, self.g_max, self.c0, self.k = _item_arrays(items)

    @property
    def item_names(self) -> list[str]:
        return [it.name for it in self.items]

    def var3(self, g) -> np.ndarray:
        g = np.asarray(g, float)
        return (g ** 2) @ self.A.T + self.b

    def three_sigma(self, g) -> np.ndarray:
        return np.sqrt(np.maximum(self.var3(g), 0))

    def cost(self, g) -> np.ndarray:
        return (self.c0 * np.asarray(g, float) ** (-self.k)).sum(axis=-1)

    def best(self) -> np.ndarray:
        """3σ of every requirement with every item at its best grade (the lowest achievable)."""
        return self.three_sigma(self.g_min)

    def with_limits(self, limits: dict) -> "Model":
        return Model(self.budget, self.catalogue, limits)


@dataclass
class Solution:
    status: str
    grades: dict
    g: np.ndarray
    cost: float
    item_costs: dict
    names: list
    limits: np.ndarray
    achieved: np.ndarray
    active: np.ndarray
    duals: np.ndarray            # −d cost*/d limit ≥ 0, cost units per output unit
    multipliers: np.ndarray      # raw Ipopt multipliers of the normalised constraints
    iterations: int
    solve_s: float
    design: dict = field(default_factory=dict)   # closed-loop design variables: values, bounds, gradients

    def requirements(self) -> list[dict]:
        return [{"name": n, "limit": float(L), "achieved": float(a), "active": bool(act), "dual": float(d)}
                for n, L, a, act, d in zip(self.names, self.limits, self.achieved, self.active, self.duals)]


def check_feasible(model: Model) -> None:
    """Raise :class:`InfeasibleRequirement` naming every requirement the best grades cannot meet."""
    best = model.best()
    bad = [j for j in range(len(best)) if best[j] > model.limits[j] * (1 + 1e-12)]
    if bad:
        j = bad[0]
        parts = [f"{model.req_names[i]} = {model.limits[i]:.6g} (best achievable {best[i]:.6g})" for i in bad]
        msg = (f"requirements: {model.req_names[j]} = {model.limits[j]:.6g} cannot be met: the best achievable 3σ, "
               f"with every catalogue item at its best grade g_min, is {best[j]:.6g}")
        if len(bad) > 1:
            msg += "; also infeasible: " + ", ".join(parts[1:])
        raise InfeasibleRequirement(msg, model.req_names[j], float(model.limits[j]), float(best[j]))


def solve(model: Model, x0=None) -> Solution:
    """Minimum-cost grades meeting every requirement (Ipopt on the log grades)."""
    import casadi as ca
    check_feasible(model)
    t0 = time.perf_counter()
    n = len(model.items)
    lo, hi = np.log(model.g_min), np.log(model.g_max)
    C = float(model.c0.sum())
    # constraints whose 3σ no item changes are constants (and, after the feasibility check, met)
    live = np.where(np.any(model.A > 0, axis=1))[0]
    opti = ca.Opti()
    x = opti.variable(n)
    opti.minimize(ca.dot(ca.DM(model.c0 / C), ca.exp(-ca.DM(model.k) * x)))
    con = None
    if len(live):
        L2 = model.limits[live] ** 2
        r = ca.mtimes(ca.DM(model.A[live] / L2[:, None]), ca.exp(2 * x)) + ca.DM(model.b[live] / L2) - 1
        con = r <= 0
        opti.subject_to(con)
    opti.subject_to(opti.bounded(ca.DM(lo), x, ca.DM(hi)))
    opti.set_initial(x, np.clip(np.zeros(n) if x0 is None else np.log(np.asarray(x0, float)), lo, hi))
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                          "ipopt.tol": 1e-11, "ipopt.constr_viol_tol": 1e-11, "ipopt.max_iter": 500})
    try:
        sol = opti.solve()
        stats = opti.stats()
    except RuntimeError:
        stats = opti.stats()
        raise SizingError(f"sizing: Ipopt did not converge (return status {stats.get('return_status', '?')}, "
                          f"{stats.get('iter_count', '?')} iterations)") from None
    status = stats.get("return_status", "")
    if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        raise SizingError(f"sizing: Ipopt did not converge (return status {status})")
    xs = np.atleast_1d(np.asarray(sol.value(x), float)).ravel()
    g = np.clip(np.exp(xs), model.g_min, model.g_max)
    mu = np.zeros(len(model.limits))
    if con is not None:
        mu[live] = np.maximum(np.atleast_1d(np.asarray(sol.value(opti.dual(con)), float)).ravel(), 0.0)
    return _solution(model, g, mu, status, int(stats.get("iter_count", -1)), time.perf_counter() - t0)


def _solution(model: Model, g, mu, status: str, iterations: int, solve_s: float) -> Solution:
    """Grades g and the multipliers μ of the normalised constraints → the reported solution: achieved
    3σ, activity and the duals −d cost*/d limit = 2 C μ (3σ/L)² / L (envelope theorem)."""
    C = float(model.c0.sum())
    ach = model.three_sigma(g)
    duals = 2 * C * mu * (ach / model.limits) ** 2 / model.limits
    active = (model.limits - ach) <= ACTIVE_RTOL * model.limits
    ic = {it.name: float(it.cost(gi)) for it, gi in zip(model.items, g)}
    return Solution(status, {nm: float(gi) for nm, gi in zip(model.item_names, g)}, g, float(model.cost(g)), ic,
                    list(model.req_names), model.limits.copy(), ach, active, duals, mu, iterations, solve_s)


# ------------------------------------------------------------------------------------------------
# sizing with closed-loop design variables (ACS natural frequency and damping, fine-count duration)

class DesignModel:
    """3σ_j² = Σ_i g_i² A_ji(d) + b_j(d): A, b and their exact derivatives in d from the tangent of the
    budget's adjoint sweep (:mod:`symascent.design_sens`), one evaluation per design point (cached)."""

    def __init__(self, sc, catalogue: Catalogue, limits: dict, variables: dict):
        from symascent.lincov.design_sens import DESIGN_VARIABLES, DesignSensitivity
        self.sc, self.catalogue = sc, catalogue
        self.req_names = list(limits)
        self.limits = np.array([limits[n] for n in self.req_names], float)
        self.var_names = list(variables)
        self.lo = np.array([variables[n][0] for n in self.var_names], float)
        self.hi = np.array([variables[n][1] for n in self.var_names], float)
        self.sens = DesignSensitivity(sc, design=tuple(self.var_names), outputs=self.req_names)
        d0 = self.sens.design0()
        for n, v, lo, hi in zip(self.var_names, d0, self.lo, self.hi):
            if not lo <= v <= hi:
                raise ConfigError(f"design_variables.{n}: the scenario's value {v:g} ({DESIGN_VARIABLES[n][0]}) "
                                  f"lies outside [min, max] = [{lo:g}, {hi:g}]")
        self.d0 = d0
        items = list(catalogue.items.values())
        self.items = items
        self.g_min, self.g_max, self.c0, self.k = _item_arrays(items)
        self._cache: dict = {}
        self.eval_s: list = []

    def at(self, d) -> dict:
        d = np.asarray(d, float).ravel()
        key = d.tobytes()
        if key not in self._cache:
            sens = self.sens.evaluate(d)
            self.eval_s.append(sens.wall_s)
            M, free = item_matrix(sens.groups, self.catalogue)
            self._cache[key] = {"A": 9 * sens.V @ M, "b": 9 * sens.V @ free,
                                "dA": 9 * np.einsum("jgp,gi->jip", sens.dV, M),
                                "db": 9 * np.einsum("jgp,g->jp", sens.dV, free), "sens": sens}
        return self._cache[key]

    def fixed(self, d) -> Model:
        """The grades-only model at design d."""
        s = self.at(d)["sens"]
        return Model(Budget(s.names, s.groups, s.V, self.sc.meta.name), self.catalogue,
                     dict(zip(self.req_names, self.limits)))


def _constraint_callback(dm: DesignModel, n: int):
    """r(x, u) = 3σ²(e^x, d(u)) / L² − 1 with d = lo + (hi − lo) u, and its exact Jacobian, as CasADi
    Callbacks for Ipopt."""
    import casadi as ca
    nd, m = len(dm.var_names), len(dm.limits)
    L2 = dm.limits ** 2
    span = dm.hi - dm.lo

    def parts(x, u):
        e = dm.at(dm.lo + span * np.asarray(u, float).ravel())
        g2 = np.exp(2 * np.asarray(x, float).ravel())
        return e, g2

    class Jac(ca.Callback):
        def __init__(self, name, opts):
            ca.Callback.__init__(self)
            self.construct(name, opts)

        def get_n_in(self): return 3
        def get_n_out(self): return 2
        def get_sparsity_in(self, i): return ca.Sparsity.dense([n, nd, m][i], 1)
        def get_sparsity_out(self, i): return ca.Sparsity.dense(m, [n, nd][i])

        def eval(self, arg):
            e, g2 = parts(arg[0], arg[1])
            jx = 2 * e["A"] * g2[None, :] / L2[:, None]
            ju = (np.einsum("jip,i->jp", e["dA"], g2) + e["db"]) * span[None, :] / L2[:, None]
            return [ca.DM(jx), ca.DM(ju)]

    class Con(ca.Callback):
        def __init__(self, name, opts=None):
            ca.Callback.__init__(self)
            self._jac = None
            self.construct(name, opts or {})

        def get_n_in(self): return 2
        def get_n_out(self): return 1
        def get_sparsity_in(self, i): return ca.Sparsity.dense([n, nd][i], 1)
        def get_sparsity_out(self, i): return ca.Sparsity.dense(m, 1)

        def eval(self, arg):
            e, g2 = parts(arg[0], arg[1])
            return [ca.DM((e["A"] @ g2 + e["b"]) / L2 - 1)]

        def has_jacobian(self): return True

        def get_jacobian(self, name, inames, onames, opts):
            self._jac = Jac(name, opts)
            return self._jac

    return Con("sizing_constraints")


def solve_design(dm: DesignModel) -> tuple[Solution, dict]:
    """Minimum-cost grades and closed-loop design values meeting every requirement: Ipopt over the
    log grades and the scaled design variables, with exact gradients (quasi-Newton Hessian)."""
    import casadi as ca
    t0 = time.perf_counter()
    n, nd = len(dm.items), len(dm.var_names)
    lo, hi = np.log(dm.g_min), np.log(dm.g_max)
    C = float(dm.c0.sum())
    # start: the grades-only optimum at the scenario's design (or the best grades if that is infeasible)
    try:
        x0 = np.log(np.asarray(solve(dm.fixed(dm.d0)).g))
    except InfeasibleRequirement:
        x0 = lo.copy()
    u0 = (dm.d0 - dm.lo) / (dm.hi - dm.lo)
    con = _constraint_callback(dm, n)
    opti = ca.Opti()
    x, u = opti.variable(n), opti.variable(nd)
    opti.minimize(ca.dot(ca.DM(dm.c0 / C), ca.exp(-ca.DM(dm.k) * x)))
    r = con(x, u)
    c = r <= 0
    opti.subject_to(c)
    opti.subject_to(opti.bounded(ca.DM(lo), x, ca.DM(hi)))
    opti.subject_to(opti.bounded(0, u, 1))
    opti.set_initial(x, x0)
    opti.set_initial(u, u0)
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                          "ipopt.hessian_approximation": "limited-memory", "ipopt.tol": 1e-8,
                          "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 200})
    try:
        sol = opti.solve()
        stats = opti.stats()
    except RuntimeError:
        stats = opti.stats()
        status = stats.get("return_status", "?")
        if status == "Infeasible_Problem_Detected":
            ds = dm.lo + (dm.hi - dm.lo) * np.clip(np.asarray(opti.debug.value(u), float).ravel(), 0, 1)
            check_feasible(dm.fixed(ds))
        raise SizingError(f"sizing: Ipopt did not converge (return status {status}, "
                          f"{stats.get('iter_count', '?')} iterations)") from None
    status = stats.get("return_status", "")
    xs = np.atleast_1d(np.asarray(sol.value(x), float)).ravel()
    us = np.atleast_1d(np.asarray(sol.value(u), float)).ravel()
    g = np.clip(np.exp(xs), dm.g_min, dm.g_max)
    dval = dm.lo + (dm.hi - dm.lo) * np.clip(us, 0, 1)
    mu = np.maximum(np.atleast_1d(np.asarray(sol.value(opti.dual(c)), float)).ravel(), 0.0)
    out = _solution(dm.fixed(dval), g, mu, status, int(stats.get("iter_count", -1)), time.perf_counter() - t0)
    e = dm.at(dval)
    dvar3 = np.einsum("jip,i->jp", e["dA"], g ** 2) + e["db"]          # ∂(3σ_j²)/∂d_k at the optimum
    grad = dvar3 / (2 * np.maximum(out.achieved, 1e-300))[:, None]    # ∂(3σ_j)/∂d_k
    # envelope theorem: d cost*/d d_k = C Σ_j μ_j ∂r_j/∂d_k — what moving a design bound by one unit
    # would save or cost (zero for a design variable strictly inside its bounds)
    marginal = C * mu @ (dvar3 / (dm.limits ** 2)[:, None])
    info = {"values": {nm: float(v) for nm, v in zip(dm.var_names, dval)},
            "marginal_cost_per_unit": {nm: float(v) for nm, v in zip(dm.var_names, marginal)},
            "bounds": {nm: [float(a), float(b)] for nm, a, b in zip(dm.var_names, dm.lo, dm.hi)},
            "at_bound": {nm: bool(min(v - a, b - v) <= 1e-6 * (b - a)) for nm, v, a, b in
                         zip(dm.var_names, dval, dm.lo, dm.hi)},
            "d_three_sigma": {nm: {r: float(v) for r, v in zip(dm.req_names, grad[:, p])}
                              for p, nm in enumerate(dm.var_names)},
            "evaluations": len(dm.eval_s), "evaluation_s": float(np.sum(dm.eval_s)),
            "start": {nm: float(v) for nm, v in zip(dm.var_names, dm.d0)}}
    return out, info


def pairwise_grid_check(model: Model, sol: Solution, n: int = 25) -> dict:
    """Brute force: for every pair of items, an n×n grid in log grade over [g_min, g_max] with the other
    items at the optimum.  Returns the cheapest feasible grid point found relative to the optimum
    (``best_rel_gain`` > 0 means a grid point beats the reported optimum by that fraction)."""
    names = model.item_names
    worst = {"best_rel_gain": -np.inf, "pair": None, "grades": None}
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            ga = np.exp(np.linspace(np.log(model.g_min[a]), np.log(model.g_max[a]), n))
            gb = np.exp(np.linspace(np.log(model.g_min[b]), np.log(model.g_max[b]), n))
            G = np.tile(sol.g, (n * n, 1))
            A_, B_ = np.meshgrid(ga, gb, indexing="ij")
            G[:, a], G[:, b] = A_.ravel(), B_.ravel()
            feas = np.all(model.three_sigma(G) <= model.limits, axis=1)
            if not feas.any():
                continue
            c = model.cost(G)[feas]
            gain = (sol.cost - c.min()) / sol.cost
            if gain > worst["best_rel_gain"]:
                worst = {"best_rel_gain": float(gain), "pair": (names[a], names[b]),
                         "grades": G[feas][np.argmin(c)].tolist()}
    return worst


def pareto_front(model: Model, name: str, limits=None, n: int = 25) -> dict:
    """Minimum cost as one requirement ``name`` is tightened over ``limits`` (default: n values from just
    above its best achievable 3σ up to its current limit), the others held at their limits."""
    j = model.req_names.index(name)
    others = dict(zip(model.req_names, model.limits))
    # the best achievable value of this requirement alone (the others still hold)
    best_j = float(model.best()[j])
    if limits is None:
        top = float(model.limits[j])
        limits = np.exp(np.linspace(np.log(best_j * 1.01), np.log(max(top, best_j * 1.05)), n))
    limits = np.sort(np.asarray(limits, float))[::-1]
    cost, grades, duals, feas = [], [], [], []
    x0 = None
    for L in limits:
        m = model.with_limits({**others, name: float(L)})
        try:
            s = solve(m, x0)
        except InfeasibleRequirement:
            cost.append(np.nan); grades.append([np.nan] * len(model.items)); duals.append(np.nan); feas.append(False)
            continue
        x0 = s.g
        cost.append(s.cost); grades.append(s.g.tolist()); duals.append(float(s.duals[j])); feas.append(True)
    order = np.argsort(limits)
    return {"name": name, "limits": limits[order].tolist(), "cost": np.array(cost)[order].tolist(),
            "grades": np.array(grades)[order].tolist(), "duals": np.array(duals)[order].tolist(),
            "feasible": np.array(feas)[order].tolist(), "items": model.item_names, "best_achievable": best_j,
            "units": model.catalogue.units}


def pareto_figure(front: dict, path, mark: tuple[float, float] | None = None, baseline: float | None = None,
                  unit: str = ""):
    """Cost versus limit (top) and the grades along the front (bottom); Agg canvas, no pyplot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    L = np.array(front["limits"])
    c = np.array(front["cost"], float)
    G = np.array(front["grades"], float)
    fig = Figure(figsize=(7.5, 7.5))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(L, c, "o-", color="tab:blue", ms=3, label="minimum cost (Pareto front)")
    best = front["best_achievable"]
    left = best - 0.06 * (np.nanmax(L) - best)
    for ax in (ax1, ax2):
        ax.axvspan(left, best, color="0.85", label="unreachable (all items at g_min)" if ax is ax1 else None)
        ax.set_xlim(left, np.nanmax(L) + 0.02 * (np.nanmax(L) - best))
        if baseline is not None:
            ax.axvline(baseline, color="0.4", ls=":", label="baseline hardware 3σ" if ax is ax1 else None)
    if mark is not None:
        ax1.plot([mark[0]], [mark[1]], "*", color="tab:red", ms=12, label="study requirement")
    ax1.set_ylabel(f"total cost [{front['units']}]")
    ax1.set_title(f"Cost vs 3σ requirement on {front['name']}")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    for i, it in enumerate(front["items"]):
        ax2.semilogy(L, G[:, i], "-", label=it)
    ax2.axhline(1.0, color="k", lw=0.6)
    ax2.set_ylabel("grade g (1 = baseline)")
    ax2.set_xlabel(f"3σ limit on {front['name']}" + (f" [{unit}]" if unit else ""))
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


# ------------------------------------------------------------------------------------------------
# verification

def sized_overrides(sc, catalogue: Catalogue, grades: dict) -> dict:
    """``{dotted scenario key: value}`` scaling the scenario's 3σ of every item's groups by its grade."""
    out = {}
    for name, it in catalogue.items.items():
        g = float(grades[name])
        for grp in it.groups:
            for key in GROUP_KEYS[grp]:
                v = sc.get(key)
                out[key] = [float(x) * g for x in v] if isinstance(v, tuple) else float(v) * g
    return out


def sized_scenario(sc, catalogue: Catalogue, grades: dict):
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


def verify_lincov(sc_sized, limits: dict) -> dict:
    from symascent import lincov
    from symascent.closedloop.assembly import ClosedLoop
    t0 = time.perf_counter()
    cl = ClosedLoop(sc_sized)
    res = lincov.run(cl)
    summ = lincov.summary(cl, res)
    vals = {n: lookup(summ, n) for n in limits}
    rel = {n: vals[n] / limits[n] - 1 for n in limits}
    return {"three_sigma": vals, "rel_violation": rel, "max_rel_violation": max(rel.values()),
            "all_met": bool(max(rel.values()) <= 1e-6), "wall_s": time.perf_counter() - t0,
            "_summary": summ, "_cl": cl}


def mc_samples(stats: dict, name: str) -> np.ndarray:
    """Per-sample deviations whose 3σ about zero is the Monte Carlo value of requirement ``name``;
    for an RSS entry the per-sample norm (its second moment is the sum of the axes')."""
    from symascent.config.units import DEG
    parts = name.split(".")
    if parts[0] == "insertion_3sigma":
        return np.asarray(stats["_insertion_dev"])[:, MC_INSERTION_COLUMNS.index(parts[1])]
    kp, grp, q = parts[1], parts[2], parts[3]
    pre = "e_" if grp == "nav_error_3sigma" else "d_"
    e = np.asarray(stats["_errors"][kp][pre + q], float)
    if q in ("attitude_deg", "angular_velocity_dps"):
        e = e / DEG
    if e.ndim == 2 and e.shape[1] > 1:
        return np.linalg.norm(e, axis=1)
    return e.reshape(-1)


def verify_montecarlo(sc_sized, limits: dict, n: int = 500, seed: int = 1, batch: int = 50, workers: int = 1,
                      quiet: bool = True, cl=None) -> dict:
    """Monte Carlo of the sized scenario; per requirement the MC 3σ, its percentile-bootstrap 95 % interval
    and met_95 = (lower bound ≤ limit): the MC does not show, at 95 % confidence, that the requirement is
    exceeded.  ``demonstrated_95`` = (upper bound ≤ limit) is the stronger statement that it is met."""
    from symascent import montecarlo
    from symascent.closedloop import flight as simulate
    from symascent.closedloop.assembly import ClosedLoop
    t0 = time.perf_counter()
    data = montecarlo.run(sc_sized, n, seed, batch=batch, workers=workers, quiet=quiet)
    cl = cl or ClosedLoop(sc_sized)
    st = montecarlo.statistics(cl, simulate.nominal(cl), data, seed)
    reqs = {}
    for name, L in limits.items():
        x = mc_samples(st, name)[:, None]
        val = float(montecarlo.three_sigma(x)[0])
        lo, hi = (float(v) for v in montecarlo.bootstrap_ci(x, MC_LEVEL, seed=seed)[0])
        reqs[name] = {"limit": L, "mc_3sigma": val, "lo95": lo, "hi95": hi, "met_95": bool(lo <= L),
                      "demonstrated_95": bool(hi <= L)}
    return {"n_samples": int(st["n_samples"]), "n_failed": int(st["n_failed"]), "seed": int(seed),
            "all_met_95": bool(all(r["met_95"] for r in reqs.values())),
            "all_demonstrated_95": bool(all(r["demonstrated_95"] for r in reqs.values())),
            "fractional_error": float(st["fractional_error"]),
            "definition": "met_95: lower bound of the percentile-bootstrap 95 % interval of the MC 3σ <= limit",
            "requirements": reqs, "wall_s": time.perf_counter() - t0}


# ------------------------------------------------------------------------------------------------
# the CLI command

def _design_values(sc) -> dict:
    """The closed-loop design actually used, by design-variable name (SI)."""
    from symascent.lincov.design_sens import DESIGN_VARIABLES
    return {n: float(sc.get(key)) for n, (key, _) in DESIGN_VARIABLES.items()}


def size(sc, requirements: Requirements, catalogue: Catalogue | None = None, cache: bool = True):
    """Budget → model → Ipopt; returns (scenario used, budget, model, solution).  With design variables
    the scenario returned carries the optimal design values, and the budget and the (grades-only) model
    are those at that design."""
    if requirements.design:
        sc = sc.replace(**requirements.design)
    catalogue = catalogue or load_catalogue(requirements.catalogue)
    if not requirements.variables:
        bud = compute_budget(sc, cache=cache)
        model = Model(bud, catalogue, requirements.limits)
        return sc, bud, model, solve(model)
    from symascent.lincov.design_sens import DESIGN_VARIABLES
    dm = DesignModel(sc, catalogue, requirements.limits, requirements.variables)
    t0 = time.perf_counter()
    dm.sens._kernels                                   # compile/load the kernels outside the solve time
    kernels_s = time.perf_counter() - t0
    sol, info = solve_design(dm)
    info["kernels_s"] = kernels_s
    sol.design = info
    sc = sc.replace(**{DESIGN_VARIABLES[n][0]: v for n, v in info["values"].items()})
    dval = np.array(list(info["values"].values()))
    s = dm.at(dval)["sens"]
    bud = Budget(s.names, s.groups, s.V, sc.meta.name, None, float(np.sum(dm.eval_s)), False)
    return sc, bud, dm.fixed(dval), sol


def add_size_arguments(q) -> None:
    """The ``size`` sub-command's own options (the CLI adds the common ones: --case, --set, --out, --json,
    --quiet, --no-plots)."""
    q.add_argument("--requirements", required=True, metavar="FILE", help="TOML file of 3σ requirements")
    q.add_argument("-n", "--samples", type=int, default=500, help="Monte Carlo verification samples")
    q.add_argument("--seed", type=int, default=1, help="root seed of the Monte Carlo verification")
    q.add_argument("--no-montecarlo", dest="montecarlo", action="store_false",
                   help="verify with LinCov only (skip the Monte Carlo)")


def cmd_size(args, sc) -> dict:
    """``symascent size --requirements FILE [--json] [--quiet] [--out DIR] [--no-plots] [--no-montecarlo]
    [-n 500] [--seed 1]``."""
    t0 = time.perf_counter()
    quiet = getattr(args, "quiet", False) or getattr(args, "json", False)
    say = (lambda *a: None) if quiet else print
    if getattr(args, "montecarlo", True) and int(getattr(args, "samples", 500) or 500) < 2:
        raise ConfigError(f"--samples: the Monte Carlo verification needs at least 2 samples, got {args.samples}")
    reqs = load_requirements(args.requirements)
    cat = load_catalogue(reqs.catalogue)
    sc, bud, model, sol = size(sc, reqs, cat, cache=getattr(args, "cache", True))
    if sol.design:
        dv = sol.design
        say(f"case {sc.meta.name}: grades and closed-loop design ({', '.join(dv['values'])}) by Ipopt with exact "
            f"gradients: {sol.status} in {sol.solve_s:.1f} s ({sol.iterations} iterations, {dv['evaluations']} LinCov "
            f"sensitivity evaluations, {dv['evaluation_s']:.1f} s; kernels {dv['kernels_s']:.1f} s)")
        for n, v in dv["values"].items():
            say(f"  {n:16s} = {v:.6g}   (start {dv['start'][n]:.6g}, bounds {dv['bounds'][n]}"
                f"{', at a bound' if dv['at_bound'][n] else ''}; d cost*/d {n} = "
                f"{dv['marginal_cost_per_unit'][n]:+.4g} {cat.units} per unit)")
    else:
        say(f"case {sc.meta.name}: error budget in {bud.wall_s:.1f} s{' (cached)' if bud.cached else ''}; "
            f"Ipopt {sol.status} in {sol.solve_s:.3f} s ({sol.iterations} iterations)")
    sized = sized_scenario(sc, cat, sol.grades)
    lc = verify_lincov(sized, reqs.limits)
    say(f"verifying LinCov in {lc['wall_s']:.1f} s: every requirement met: {lc['all_met']} "
        f"(max relative violation {lc['max_rel_violation']:+.2e})")
    mc = None
    if getattr(args, "montecarlo", True):
        mc = verify_montecarlo(sized, reqs.limits, int(getattr(args, "samples", 500) or 500),
                               int(getattr(args, "seed", 1) or 1), quiet=quiet, cl=lc["_cl"])
        say(f"Monte Carlo N = {mc['n_samples']} ({mc['n_failed']} failed) in {mc['wall_s']:.1f} s: every requirement "
            f"met at 95 %: {mc['all_met_95']} (demonstrated: {mc['all_demonstrated_95']})")
    say(f"total cost {sol.cost:.6g} {cat.units} (baseline grades: {cat.baseline_cost():.6g} {cat.units})")
    for it in cat.items:
        say(f"  {it:14s} g = {sol.grades[it]:.4f}   cost {sol.item_costs[it]:9.3f}")
    say(f"  {'requirement':52s} {'limit':>11s} {'LinCov 3σ':>11s} active  dual [{cat.units}/unit]")
    for r in sol.requirements():
        say(f"  {r['name']:52s} {r['limit']:11.5g} {r['achieved']:11.5g}  {'yes' if r['active'] else 'no ':5s} "
            f"{r['dual']:.5g}")
    mc_pub = None
    if mc is not None:
        mc_pub = {k: v for k, v in mc.items() if k != "wall_s"}
    out = {"wall_s": None, "status": sol.status, "cost": sol.cost, "grades": sol.grades,
           "design": _design_values(sc), "requirements": sol.requirements(),
           "design_variables": sol.design or None,
           "verification": {"lincov_all_met": lc["all_met"], "montecarlo": mc_pub,
                            "lincov_3sigma": lc["three_sigma"], "lincov_max_rel_violation": lc["max_rel_violation"]},
           "timing_s": {"budget": bud.wall_s, "budget_cached": bud.cached, "solve": sol.solve_s,
                        "lincov_verification": lc["wall_s"], "montecarlo": None if mc is None else mc["wall_s"]}}
    if getattr(args, "out", None):
        d = Path(args.out)
        d.mkdir(parents=True, exist_ok=True)
        if not getattr(args, "no_plots", False):
            act = [j for j in range(len(sol.names)) if sol.active[j]]
            if act:
                j = max(act, key=lambda i: sol.duals[i] * sol.limits[i])
                name = sol.names[j]
                front = pareto_front(model, name)
                p = pareto_figure(front, d / "figures" / f"pareto_{name.replace('.', '_')}.png",
                                  mark=(sol.limits[j], sol.cost), baseline=bud.three_sigma()[name])
                (d / f"pareto_{name.replace('.', '_')}.json").write_text(json.dumps(_jsonable(front), indent=1))
                say(f"figure: {p}")
    out["wall_s"] = time.perf_counter() - t0
    if getattr(args, "out", None):
        (Path(args.out) / "sizing.json").write_text(json.dumps(_jsonable(out), indent=1))
    return _jsonable(out)
