"""NESC atmospheric check cases: definitions, the sphere vehicle, flying a case and the metric.

Case definitions are in ``symascent/scenarios/nesc_atmos.toml`` (US customary, as NESC gives
them); this module is their single conversion point to SI.  The reference data directory defaults
to the copy shipped in ``symascent/data/nesc`` (see its NOTICE.md) and can be overridden with
``SYMASCENT_NESC_DIR``.

Metric (issue 11): for every column that the tools report, our worst |difference| against each
tool (our history interpolated at that tool's times) and the tools' spread (largest difference
between two tools over the case, on the first tool's time grid).  A column passes when
ours ≤ max(spread, 1e-6 × S) + ε_fp ("the spread, or 1e-6 relative where the tools agree to better
than that"), with

* S = max|value| of the column over the tools (the clause's "relative"), except for a
  **zero-valued column**: one whose tools' values all lie within 1e-6 of the scale G of the
  vector it is a component of (max|value| ≤ 1e-6 G), i.e. a column that is zero at the clause's
  own resolution (latitude of an equatorial drop, V_E without rotation or wind).  Relative to
  zero is undefined, so there S = G: the absolute floor is 1e-6 × G.  G is the case's scale of the
  vector: for velocity components the largest Earth-relative speed over the case; for latitude
  and longitude the largest distance of the vehicle from its start over the case, as an angle
  at the Earth's radius (both from the tools' data).  No non-zero column is affected.
* ε_fp = 16 ε_double × Q, a floating-point tie allowance: Q is the magnitude the column is
  computed from (1 rad for angles, R for altitude, speed + ω R for Earth-relative velocities,
  max|value| for the atmosphere), so ε_fp (≈ 2e-13 deg, 7e-8 ft, 1e-11 ft/s) only decides exact
  ties, e.g. our latitude of 7e-21 deg against tools at 0 and 7.83e-7 deg.
"""
from __future__ import annotations

import glob
import os
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from symascent.math import smath as sm
from symascent.truth.earth import aero, dml, geodesy, sixdof, winds
from symascent.truth.earth.units import FT_M, PSF_PA, RANKINE_PER_K, SLUG_KG, SLUGFT2_KGM2, SLUGFT3_KGM3

NESC_DIR = Path(os.environ.get("SYMASCENT_NESC_DIR", Path(__file__).resolve().parents[2] / "data" / "nesc"))
CASES_TOML = Path(__file__).resolve().parents[2] / "scenarios" / "nesc_atmos.toml"
DEG = np.pi / 180.0
REL_FLOOR = 1e-6
FP_TIE = 16.0 * float(np.finfo(float).eps)
R_SCALE_FT = 6378137.0 / FT_M               # Earth radius for the metric's scales (ft)
OMEGA_R_FTPS = 7.292115e-5 * R_SCALE_FT     # Earth-rotation speed at the equator (ft/s)
_VEL = ("feVelocity_ft_s_X", "feVelocity_ft_s_Y", "feVelocity_ft_s_Z")
_ANG = ("latitude_deg", "longitude_deg")

# NESC column -> (our output name, factor from our SI value to the NESC unit)
COLUMNS = {
    "altitudeMsl_ft": ("alt_m", 1.0 / FT_M),
    "latitude_deg": ("lat_rad", 1.0 / DEG),
    "longitude_deg": ("lon_rad", 1.0 / DEG),
    "feVelocity_ft_s_X": ("v_north_mps", 1.0 / FT_M),
    "feVelocity_ft_s_Y": ("v_east_mps", 1.0 / FT_M),
    "feVelocity_ft_s_Z": ("v_down_mps", 1.0 / FT_M),
    "airDensity_slug_ft3": ("rho_kgpm3", 1.0 / SLUGFT3_KGM3),
    "ambientPressure_lbf_ft2": ("p_pa", 1.0 / PSF_PA),
    "ambientTemperature_dgR": ("t_k", RANKINE_PER_K),
    "speedOfSound_ft_s": ("a_mps", 1.0 / FT_M),
}


@dataclass(frozen=True)
class Sphere:
    """Constant-coefficient sphere (NESC cannonball): drag only, no moments, constant mass."""
    mass_kg: float
    inertia_kgm2: tuple
    s_ref_m2: float
    cd: float

    def loads(self, ctx):
        f_b = aero.force_b(ctx.air.density_kgpm3, ctx.v_air_b_mps, self.s_ref_m2, self.cd)
        return f_b, 0.0 * f_b, 0.0

    def inertia_b(self, ctx):
        return np.diag(np.asarray(self.inertia_kgm2, dtype=float))


def sphere_from_dml(models_dir: Path = NESC_DIR / "models", cd_override: float = -1.0) -> Sphere:
    """The cannonball of ``cannonball_aero.dml`` and ``cannonball_inertia.dml`` in SI."""
    a = dml.load(str(models_dir / "cannonball_aero.dml")).evaluate({})
    m = dml.load(str(models_dir / "cannonball_inertia.dml")).evaluate({})
    cd = a["CD"] if cd_override < 0 else cd_override
    inertia = tuple(m[k] * SLUGFT2_KGM2 for k in ("XIXX", "XIYY", "XIZZ"))
    return Sphere(m["XMASS"] * SLUG_KG, inertia, a["SWING"] * FT_M ** 2, float(cd))


def load_cases(path: Path = CASES_TOML) -> dict:
    with open(path, "rb") as fh:
        raw = tomllib.load(fh)
    out = {}
    for cid, c in raw["cases"].items():
        d = dict(raw["defaults"])
        d.update(c)
        out[cid] = d
    return out


def environment(case: dict) -> sixdof.Environment:
    r_m = case["round_radius_ft"] * FT_M
    earth = {"wgs84": geodesy.WGS84, "round_fixed": geodesy.round_fixed(r_m),
             "round_rotating": geodesy.round_rotating(r_m)}[case["earth"]]
    wind = None
    if case["wind"] == "steady":
        w = np.asarray(case["wind_ned_ftps"], float) * FT_M

        def wind(alt_m, w=w):
            return sm.vec(*(float(x) + 0.0 * alt_m for x in w))
    elif case["wind"] == "nesc08":
        wind = winds.nesc08_shear_ned
    return sixdof.Environment(earth, case["gravity"], case["atmosphere"], wind)


def initial_state(case: dict, vehicle: Sphere, env: sixdof.Environment) -> np.ndarray:
    return sixdof.initial_state(case["lat_deg"] * DEG, case["lon_deg"] * DEG,
                                case["alt_ft"] * FT_M, np.asarray(case["v_ned_ftps"]) * FT_M,
                                np.asarray(case["euler_ypr_deg"]) * DEG,
                                np.asarray(case["omega_b_dps"]) * DEG, vehicle.mass_kg, env.earth)


def fly(case: dict, h_s: float = 0.01):
    """Fly one case; returns (t, X, outputs dict in SI, wall time of the flight in s)."""
    env = environment(case)
    veh = sphere_from_dml(cd_override=case["cd_override"])
    x0 = initial_state(case, veh, env)
    t0 = time.perf_counter()
    t, X = sixdof.simulate(env, veh, x0, case["t_end_s"], h_s)
    y = sixdof.evaluate_outputs(env, t, X)
    return t, X, y, time.perf_counter() - t0


def read_tools(case: dict) -> dict:
    """{tool name: structured array} of the case's CSV files."""
    files = sorted(glob.glob(str(NESC_DIR / "checkcases" / case["dir"] / "*.csv")))
    return {Path(f).stem.split("_sim_")[-1]: np.genfromtxt(f, delimiter=",", names=True)
            for f in files}


def _interp(t_src, y_src, t_dst):
    return CubicSpline(t_src, y_src)(t_dst)


@dataclass
class ColumnResult:
    column: str
    ours_worst: float              # max over tools of max |ours − tool|
    ours_by_tool: dict
    spread: float
    scale: float                   # S of the module docstring (max|value|, or G if zero-valued)
    tools: tuple
    zero_valued: bool = False
    fp_tie: float = 0.0            # ε_fp

    @property
    def threshold(self) -> float:
        return max(self.spread, REL_FLOOR * self.scale)

    @property
    def passed(self) -> bool:
        return self.ours_worst <= self.threshold + self.fp_tie


def compare(t, y, tools: dict) -> list[ColumnResult]:
    """Metric of every validated column present in at least two tools."""
    res = []
    for col, (name, k) in COLUMNS.items():
        have = {s: d for s, d in tools.items() if col in d.dtype.names}
        if len(have) < 2:
            continue
        ours = y[name] * k
        by_tool = {s: float(np.max(np.abs(_interp(t, ours, d["time"]) - d[col])))
                   for s, d in have.items()}
        names = sorted(have)
        spread = 0.0
        for i, a in enumerate(names):
            ta, ya = have[a]["time"], have[a][col]
            for b in names[i + 1:]:
                tb, yb = have[b]["time"], have[b][col]
                m = (ta >= tb[0] - 1e-9) & (ta <= tb[-1] + 1e-9)
                spread = max(spread, float(np.max(np.abs(_interp(tb, yb, ta[m]) - ya[m]))))
        scale = max(float(np.max(np.abs(d[col]))) for d in have.values())
        g, q = _vector_scale(col, tools), _fp_magnitude(col, tools, scale)
        zero = g is not None and scale <= REL_FLOOR * g
        res.append(ColumnResult(col, max(by_tool.values()), by_tool, spread,
                                g if zero else scale, tuple(names), zero, FP_TIE * q))
    return res


def _vector_scale(col, tools):
    """G: the case's scale of the vector the column is a component of (None: not a component)."""
    if col in _VEL:
        v = [np.sqrt(sum(d[c] ** 2 for c in _VEL)) for d in tools.values()
             if all(c in d.dtype.names for c in _VEL)]
        return max(float(np.max(x)) for x in v) if v else None
    if col in _ANG:
        ext = []
        for d in tools.values():
            if not all(c in d.dtype.names for c in (*_ANG, "altitudeMsl_ft")):
                continue
            lat, lon, alt = np.radians(d["latitude_deg"]), np.radians(d["longitude_deg"]), \
                d["altitudeMsl_ft"]
            horiz = R_SCALE_FT * np.hypot(lat - lat[0], np.cos(lat[0]) * (lon - lon[0]))
            ext.append(float(np.max(np.hypot(horiz, alt - alt[0]))))
        return float(np.degrees(max(ext) / R_SCALE_FT)) if ext else None
    return None


def _fp_magnitude(col, tools, scale):
    """Q: the magnitude the column is computed from (for the floating-point tie allowance)."""
    if col in _ANG:
        return float(np.degrees(1.0))
    if col == "altitudeMsl_ft":
        return R_SCALE_FT
    if col in _VEL:
        return (_vector_scale(col, tools) or 0.0) + OMEGA_R_FTPS
    return scale
