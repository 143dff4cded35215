"""Scenario configuration: TOML files read into validated, frozen dataclasses.

A scenario file may ``extends = "baseline"`` (a built-in name or a path) and then override any key.
``overrides`` given as ``{"dotted.key": value}`` (the CLI's ``--set``) are applied last.  Every
error names the offending key.  Units are in the key names (SI inside, degrees etc. only here, at the
edge; :mod:`symascent.config.units`, :mod:`symascent.config.geometry` and :mod:`symascent.truth.errors` convert).
"""
from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
import warnings
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any, get_type_hints

from symascent.config.sensors import Sensors, first_problem

BUILTIN = ("baseline", "high_cost", "low_cost", "nesc_two_stage")
SHIPPED = BUILTIN + ("baseline_aided",)                  # every built-in closed-loop case name

#: float keys that also accept a word, resolved to a number by :func:`build` (symascent.config.geometry)
GEOMETRY_OPTIONS = {"site.rotation_angle_deg": "first_opportunity", "profile.azimuth_deg": "in_plane"}
OPPORTUNITIES = ("northerly", "southerly")


class ConfigError(ValueError):
    """Bad scenario input; the message names the key at fault."""


class InfeasibleGeometry(ConfigError):
    """A target plane that cannot contain the pad: not a typo but a flight that cannot succeed (the CLI
    reports it as a physical failure at lift-off, status 1)."""


Vec3 = tuple[float, float, float]
Floats = tuple[float, ...]                # a list of numbers of any length (e.g. a wind-profile table)


@dataclass(frozen=True)
class Meta:
    name: str = "custom"
    description: str = ""


@dataclass(frozen=True)
class Planet:
    """The planet and its environment models; the defaults are the seed's Moon (point-mass gravity, sphere,
    no atmosphere).  Option words and their checks: :mod:`symascent.config.environment`."""
    name: str = "moon"                    # "moon" | "earth"
    radius_m: float = 1738090.18          # spherical radius (the equatorial radius of an ellipsoid)
    rate_dps: float = 1.52504146e-4       # rotation rate about inertial z, deg/s
    mu_m3ps2: float = 4.902777969e12      # gravitational parameter
    rotating: bool = True                 # false: the planet does not turn (rate_dps unused)
    gravity: str = "point_mass"           # "point_mass" | "inverse_square" | "j2"
    j2: float = 0.0                       # zonal coefficient of the "j2" gravity model
    shape: str = "sphere"                 # "sphere" | "wgs84"
    atmosphere: str = "none"              # "none" | "us1976" | "exponential"
    wind: str = "none"                    # "none" | "steady" | "profile"
    wind_ned_mps: Vec3 = (0.0, 0.0, 0.0)  # steady wind: air velocity w.r.t. the surface, north-east-down
    wind_profile_alt_m: Floats = ()       # profile wind: altitudes of the table, increasing
    wind_profile_north_mps: Floats = ()   # air velocity north at those altitudes (linear between)
    wind_profile_east_mps: Floats = ()    # air velocity east at those altitudes


@dataclass(frozen=True)
class Site:
    latitude_deg: float = 26.0
    longitude_deg: float = 311.0
    altitude_m: float = 0.0
    rotation_angle_deg: float = 0.0       # planet rotation angle Ξ at lift-off, or "first_opportunity"
    opportunity: str = "northerly"        # pass used by "first_opportunity" (and "in_plane"): or "southerly"
    plane_tolerance_m: float = 100.0      # warn when an explicit geometry leaves the pad farther off the plane


@dataclass(frozen=True)
class Vehicle:
    wet_mass_kg: float = 6100.0
    dry_mass_kg: float = 3100.0
    inertia_wet_kgm2: Vec3 = (4540.0, 7491.6, 8491.6)   # principal, body x, y, z at lift-off
    inertia_dry_kgm2: Vec3 = (3000.0, 4400.0, 5400.0)   # principal at burnout (chosen; docs/models.md)
    thrust_n: float = 25600.0
    isp_s: float = 320.0
    g0_mps2: float = 9.80665
    kind: str = "lunar_single_stage"      # or "nesc_two_stage" (DAVE-ML vehicle, open loop)
    aero_tables: str = ""                 # DAVE-ML aerodynamic model ("": none, a vacuum vehicle)
    mass_tables: str = ""                 # DAVE-ML mass-properties model (nesc_two_stage)
    propulsion_tables: str = ""           # DAVE-ML propulsion model (nesc_two_stage)


@dataclass(frozen=True)
class Target:
    altitude_m: float = 15240.0
    speed_mps: float = 1686.156
    fpa_deg: float = 0.0
    inclination_deg: float = 145.765
    raan_deg: float = 356.786


@dataclass(frozen=True)
class Profile:
    vertical_rise_s: float = 3.0          # end of vertical rise
    peg_start_s: float = 13.0             # end of pitch-over, PEG engaged
    pitch_angle_deg: float = 58.4         # pitch-over eigenaxis slew angle from the vertical
    azimuth_deg: float = 293.1            # heading of the pitch plane, from north through east, or "in_plane"
    slew_ramp_s: float = 2.0              # accel/decel time of the trapezoidal rate profile
    fine_count_s: float = 4.0             # t_fc: PEG → fine count when t_go reaches this


@dataclass(frozen=True)
class Guidance:
    period_s: float = 0.1                 # PEG call period (every control step; docs/models.md)
    cold_start_passes: int = 12           # passes on the frozen state at engagement
    limiter_passes: int = 4               # of those, how many with the smooth λ̇ limiter
    limiter_deg: float = 45.0             # limit on K|λ̇| in the limited passes
    kepler_iterations: int = 8            # unrolled Newton steps of the coast-arc Kepler solve
    cold_start_angle_deg: float = 20.0    # prograde guess of the cutoff position


@dataclass(frozen=True)
class Control:
    natural_freq_radps: float = 3.2       # ω_acs, Eqs. (3.114)–(3.115)
    damping: float = 0.7                  # ζ_acs


@dataclass(frozen=True)
class Sim:
    dt_s: float = 0.1                     # step of the discrete map (control/navigation rate)
    t_max_s: float = 600.0                # give up if MECO has not happened by then
    max_body_rate_dps: float = 60.0       # attitude diverged: true |ω_b| beyond this (seed nominal peak 7.9)


@dataclass(frozen=True)
class OpenLoop:
    """The open-loop flight of ``vehicle.kind = "nesc_two_stage"`` (NESC case 17; unused by the closed loop)."""
    initial_pitch_deg: float = 55.220     # body x above the local horizontal at lift-off
    initial_speed_mps: float = 0.03048    # Earth-relative speed along body x at lift-off (NESC: 0.1 ft/s)
    coast_s: float = 96.79                # from stage-1 depletion to staging
    t_end_s: float = 200.0                # end of the flight (the NESC histories end at 200 s)
    inertia_rate: bool = False            # integrate d(J w)/dt = M instead of J dw/dt = M - w x J w


@dataclass(frozen=True)
class InitialErrors:
    """3σ of the initial true-state dispersions (Table 7.1) or navigation knowledge errors (7.2)."""
    position_north_m: float = 100.0
    position_east_m: float = 100.0
    position_down_m: float = 10.0
    attitude_deg: Vec3 = (1.0, 1.0, 1.0)
    mass_kg: float = 60.0


@dataclass(frozen=True)
class KnowledgeErrors:
    position_north_m: float = 100.0
    position_east_m: float = 100.0
    position_down_m: float = 10.0
    attitude_deg: Vec3 = (0.1, 0.1, 0.1)


@dataclass(frozen=True)
class Gyro:
    scale_factor_ppm: float = 4.8
    misalignment_arcsec: float = 60.0     # both orthogonal ε and non-orthogonal γ, per axis
    bias_dph: float = 0.06
    noise_deg_rtsec: float = 1.5e-4       # angle random walk
    tau_s: float = 1e8


@dataclass(frozen=True)
class Accelerometer:
    scale_factor_ppm: float = 198.0
    misalignment_arcsec: float = 60.0
    bias_ug: float = 90.0
    noise_mps_rtsec: float = 5.1e-4       # velocity random walk
    tau_s: float = 1e8


@dataclass(frozen=True)
class Thruster:
    scale_factor_ppm: float = 1e4
    misalignment_rad: float = 0.01
    misalignment_tau_s: float = 10.0
    bias_n: Vec3 = (256.0, 0.0, 0.0)
    noise_n_rtsec: float = 256.0
    tau_s: float = 1e8


@dataclass(frozen=True)
class ACS:
    scale_factor_ppm: float = 1e4
    misalignment_rad: float = 0.01
    bias_nm: float = 4.45
    noise_nm_rtsec: float = 4.45
    tau_s: float = 1e8


@dataclass(frozen=True)
class Slosh:
    frequency_radps: float = 2.33
    translational_mps2: float = 0.03      # amplitudes c1, c2 per axis
    rotational_radps2: float = 0.015      # amplitudes d1, d2 per axis
    tau_s: float = 1e8


@dataclass(frozen=True)
class Atmosphere:
    """3σ Gauss–Markov atmosphere dispersions (truth/environment.py; not yet error states of the map)."""
    wind_mps: Vec3 = (15.0, 15.0, 1.5)    # wind error north, east, down
    wind_corr_alt_m: float = 2000.0       # its correlation altitude
    density_rel: float = 0.09             # relative density error
    density_corr_alt_m: float = 5000.0    # its correlation altitude


@dataclass(frozen=True)
class Errors:
    """All 3σ values of Tables 7.1–7.2; ``scale`` multiplies every one of them."""
    scale: float = 1.0
    initial: InitialErrors = InitialErrors()
    knowledge: KnowledgeErrors = KnowledgeErrors()
    gyro: Gyro = Gyro()
    accelerometer: Accelerometer = Accelerometer()
    thruster: Thruster = Thruster()
    acs: ACS = ACS()
    slosh: Slosh = Slosh()
    atmosphere: Atmosphere = Atmosphere()


@dataclass(frozen=True)
class Scenario:
    meta: Meta = Meta()
    planet: Planet = Planet()
    site: Site = Site()
    vehicle: Vehicle = Vehicle()
    target: Target = Target()
    profile: Profile = Profile()
    guidance: Guidance = Guidance()
    control: Control = Control()
    sim: Sim = Sim()
    open_loop: OpenLoop = OpenLoop()
    errors: Errors = Errors()
    sensors: Sensors = Sensors()          # aiding sensors (issue 12), all off by default

    def get(self, dotted: str):
        """The value at a dotted key, e.g. ``sc.get("control.damping")``."""
        obj = self
        for part in dotted.split("."):
            obj = getattr(obj, part)
        return obj

    def replace(self, **overrides) -> "Scenario":
        """A copy with ``{"dotted.key": value}`` overrides applied and validated."""
        return build(merge(to_dict(self), _nest(overrides)))

    def to_dict(self) -> dict:
        return to_dict(self)


# ------------------------------------------------------------------------------------------------
# reading and validation

def to_dict(obj) -> dict:
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        out[f.name] = to_dict(v) if dataclasses.is_dataclass(v) else (list(v) if isinstance(v, tuple) else v)
    return out


def merge(base: dict, over: dict, prefix: str = "") -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v, prefix + k + ".")
        else:
            out[k] = v
    return out


def _nest(flat: dict) -> dict:
    out: dict = {}
    for key, v in flat.items():
        parts = key.split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
            if not isinstance(d, dict):
                raise ConfigError(f"{key}: '{p}' is not a table")
        d[parts[-1]] = v
    return out


def _coerce(cls, data: dict, prefix: str):
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'scenario'}: expected a table, got {data!r}")
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    for k in data:
        if k not in names:
            raise ConfigError(f"{prefix}{k}: unknown key (known: {', '.join(sorted(names))})")
    kwargs = {}
    for f in fields(cls):
        key = prefix + f.name
        if f.name not in data:
            continue
        v = data[f.name]
        t = hints[f.name]
        if dataclasses.is_dataclass(t):
            kwargs[f.name] = _coerce(t, v, key + ".")
        elif t == Vec3:
            if not isinstance(v, (list, tuple)) or len(v) != 3 or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                raise ConfigError(f"{key}: expected a list of 3 numbers, got {v!r}")
            if not all(math.isfinite(x) for x in v):
                raise ConfigError(f"{key}: must be finite, got {v!r}")
            kwargs[f.name] = tuple(float(x) for x in v)
        elif t is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{key}: expected a number, got {v!r}")
            if not math.isfinite(v):
                raise ConfigError(f"{key}: must be finite, got {v!r}")
            kwargs[f.name] = float(v)
        elif t == Floats:
            if not isinstance(v, (list, tuple)) or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                raise ConfigError(f"{key}: expected a list of numbers, got {v!r}")
            if not all(math.isfinite(x) for x in v):
                raise ConfigError(f"{key}: must be finite, got {v!r}")
            kwargs[f.name] = tuple(float(x) for x in v)
        elif t is bool:
            if not isinstance(v, bool):
                raise ConfigError(f"{key}: expected true or false, got {v!r}")
            kwargs[f.name] = v
        elif t is int:
            if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
                raise ConfigError(f"{key}: expected an integer, got {v!r}")
            kwargs[f.name] = int(v)
        elif t is str:
            if not isinstance(v, str):
                raise ConfigError(f"{key}: expected a string, got {v!r}")
            kwargs[f.name] = v
        else:  # pragma: no cover
            raise ConfigError(f"{key}: unsupported type {t}")
    return cls(**kwargs)


def _check(sc: Scenario) -> None:
    """Every cross-key and range check, one line each naming its key (one flat list is the reviewable form:
    splitting it by section would scatter checks that relate sections, e.g. the pad latitude and the plane)."""
    def pos(key, v, strict=True):
        vals = v if isinstance(v, tuple) else (v,)
        for x in vals:
            if not math.isfinite(x) or (x <= 0 if strict else x < 0):
                raise ConfigError(f"{key}: must be {'positive' if strict else 'non-negative'}, got {v!r}")

    pos("planet.radius_m", sc.planet.radius_m)
    pos("planet.mu_m3ps2", sc.planet.mu_m3ps2)
    if not -90 <= sc.site.latitude_deg <= 90:
        raise ConfigError(f"site.latitude_deg: must be within [-90, 90], got {sc.site.latitude_deg}")
    if sc.site.altitude_m <= -sc.planet.radius_m:
        raise ConfigError(f"site.altitude_m: must exceed -planet.radius_m, got {sc.site.altitude_m}")
    v = sc.vehicle
    pos("vehicle.wet_mass_kg", v.wet_mass_kg)
    pos("vehicle.dry_mass_kg", v.dry_mass_kg)
    if v.dry_mass_kg >= v.wet_mass_kg:
        raise ConfigError(f"vehicle.dry_mass_kg: must be below vehicle.wet_mass_kg "
                          f"({v.dry_mass_kg} >= {v.wet_mass_kg})")
    pos("vehicle.inertia_wet_kgm2", v.inertia_wet_kgm2)
    pos("vehicle.inertia_dry_kgm2", v.inertia_dry_kgm2)
    pos("vehicle.thrust_n", v.thrust_n)
    pos("vehicle.isp_s", v.isp_s)
    pos("vehicle.g0_mps2", v.g0_mps2)
    from symascent.config.environment import check_environment
    check_environment(sc)                 # planet models, vehicle kind and tables, open-loop flight
    g_pad = sc.planet.mu_m3ps2 / (sc.planet.radius_m + sc.site.altitude_m) ** 2
    twr = v.thrust_n / (v.wet_mass_kg * g_pad)
    if v.kind == "lunar_single_stage" and twr <= 1.0:     # a DAVE-ML vehicle's thrust is in its tables
        raise ConfigError(f"vehicle.thrust_n: thrust-to-weight at lift-off is {twr:.3f} (must exceed 1)")
    pos("target.altitude_m", sc.target.altitude_m)
    pos("target.speed_mps", sc.target.speed_mps)
    if not -90 < sc.target.fpa_deg < 90:
        raise ConfigError(f"target.fpa_deg: must be within (-90, 90), got {sc.target.fpa_deg}")
    if not 0 <= sc.target.inclination_deg <= 180:
        raise ConfigError(f"target.inclination_deg: must be within [0, 180], got {sc.target.inclination_deg}")
    inc, lat = sc.target.inclination_deg, sc.site.latitude_deg
    reach = inc if inc <= 90 else 180.0 - inc           # highest latitude the plane reaches
    if abs(lat) > reach + 1e-9:
        raise InfeasibleGeometry(f"target.inclination_deg: a plane of inclination {inc:g} deg reaches latitudes up to "
                          f"{reach:g} deg only and cannot contain the pad (site.latitude_deg = {lat:g})")
    if sc.site.opportunity not in OPPORTUNITIES:
        raise ConfigError(f"site.opportunity: expected one of {', '.join(OPPORTUNITIES)}, got {sc.site.opportunity!r}")
    pos("site.plane_tolerance_m", sc.site.plane_tolerance_m)
    p = sc.profile
    pos("profile.vertical_rise_s", p.vertical_rise_s)
    if p.peg_start_s <= p.vertical_rise_s:
        raise ConfigError(f"profile.peg_start_s: must follow profile.vertical_rise_s ({p.peg_start_s})")
    pos("profile.slew_ramp_s", p.slew_ramp_s)
    if 2 * p.slew_ramp_s > p.peg_start_s - p.vertical_rise_s:
        raise ConfigError(f"profile.slew_ramp_s: two ramps ({2 * p.slew_ramp_s} s) exceed the pitch-over")
    pos("profile.fine_count_s", p.fine_count_s)
    g = sc.guidance
    pos("guidance.period_s", g.period_s)
    pos("guidance.cold_start_passes", g.cold_start_passes)
    pos("guidance.limiter_passes", g.limiter_passes, strict=False)
    if g.limiter_passes > g.cold_start_passes:
        raise ConfigError("guidance.limiter_passes: cannot exceed guidance.cold_start_passes")
    pos("guidance.limiter_deg", g.limiter_deg)
    pos("guidance.kepler_iterations", g.kepler_iterations)
    pos("control.natural_freq_radps", sc.control.natural_freq_radps)
    pos("control.damping", sc.control.damping)
    pos("sim.dt_s", sc.sim.dt_s)
    pos("sim.t_max_s", sc.sim.t_max_s)
    pos("sim.max_body_rate_dps", sc.sim.max_body_rate_dps)
    for name, val in (("guidance.period_s", g.period_s), ("profile.vertical_rise_s", p.vertical_rise_s),
                      ("profile.peg_start_s", p.peg_start_s)):
        n = val / sc.sim.dt_s
        if abs(n - round(n)) > 1e-9:
            raise ConfigError(f"{name}: must be a whole number of sim.dt_s steps ({val} / {sc.sim.dt_s})")
    e = sc.errors
    pos("errors.scale", e.scale, strict=False)

    def walk(obj, prefix):
        for f in fields(obj):
            val = getattr(obj, f.name)
            key = prefix + f.name
            if dataclasses.is_dataclass(val):
                walk(val, key + ".")
            elif f.name.startswith("tau") or f.name.endswith("tau_s") or f.name.endswith("corr_alt_m"):
                pos(key, val)
            elif f.name == "frequency_radps":
                pos(key, val, strict=False)
            else:
                pos(key, val, strict=False)

    walk(e, "errors.")
    problem = first_problem(sc.sensors, sc.sim.dt_s)
    if problem:
        raise ConfigError(problem)


def _take_options(data: dict) -> tuple[dict, dict]:
    """``data`` with the geometry words (:data:`GEOMETRY_OPTIONS`) replaced by 0.0, and the words found."""
    data = copy.deepcopy(data)
    found = {}
    for key, word in GEOMETRY_OPTIONS.items():
        table, name = key.split(".")
        sub = data.get(table)
        if isinstance(sub, dict) and isinstance(sub.get(name), str):
            if sub[name] != word:
                raise ConfigError(f"{key}: expected a number or \"{word}\", got {sub[name]!r}")
            found[key] = word
            sub[name] = 0.0
    return data, found


def build(data: dict) -> Scenario:
    """The validated scenario of a merged dictionary; the geometry words are resolved to numbers here (the
    scenario is frozen and everything downstream sees floats)."""
    data = dict(data)
    data.pop("extends", None)
    data, options = _take_options(data)
    sc = _coerce(Scenario, data, "")
    _check(sc)
    if options:
        from symascent.config.geometry import resolve
        sc = resolve(sc, options)
    return sc


def _read(source: str | Path, depth: int = 0) -> dict:
    if depth > 8:
        raise ConfigError("extends: chain too deep")
    p = Path(str(source))
    if str(source) in SHIPPED:
        text = resources.files("symascent").joinpath(f"scenarios/{source}.toml").read_text()
        where = f"built-in case '{source}'"
    elif p.suffix == ".toml" and p.is_file():
        try:
            text = p.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"case: cannot read {p}: {exc}") from None
        where = str(p)
    else:
        raise ConfigError(f"case: '{source}' is neither a built-in case ({', '.join(SHIPPED)}) "
                          f"nor an existing .toml file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"case: {where} is not valid TOML: {exc}") from None
    parent = data.get("extends")
    if parent is not None:
        if not isinstance(parent, str):
            raise ConfigError(f"extends: expected a case name or path, got {parent!r}")
        if parent not in SHIPPED and not Path(parent).is_absolute() and p.exists():
            parent = str(p.parent / parent)
    named = isinstance(data.get("meta"), dict) and "name" in data["meta"]
    if parent is not None:
        data = merge(_read(parent, depth + 1), {k: v for k, v in data.items() if k != "extends"})
    if str(source) not in SHIPPED and not named and isinstance(data.get("meta", {}), dict):
        data.setdefault("meta", {})["name"] = p.stem          # a file's own name, not its parent's
    return data


def parse_value(text: str) -> Any:
    """A ``--set`` value: TOML syntax (numbers, booleans, strings, arrays); bare words are strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def load(case: str | Path = "baseline", overrides: dict | None = None) -> Scenario:
    """Read a scenario (built-in name or TOML path) and apply ``{"dotted.key": value}`` overrides."""
    data = _read(case)
    if overrides:
        for key in overrides:
            if not key or any(not part for part in key.split(".")):
                raise ConfigError(f"--set: malformed key '{key}'")
        data = merge(data, _nest(overrides))
    sc = build(data)
    if sc.vehicle.kind == "lunar_single_stage":      # an open-loop vehicle has no target plane to fly
        _warn_off_plane(sc)
    return sc


def _warn_off_plane(sc: Scenario) -> None:
    """Warn when an explicit launch geometry leaves the pad more than ``site.plane_tolerance_m`` off the
    target plane (PEG then has to fly the plane change; the seed's geometry has the pad in the plane)."""
    from symascent.config.geometry import plane_offset_m
    off = plane_offset_m(sc)
    if abs(off) > sc.site.plane_tolerance_m:
        warnings.warn(f"site: the pad is {abs(off) / 1000:.3f} km off the target plane at lift-off (more than "
                      f"site.plane_tolerance_m = {sc.site.plane_tolerance_m:g} m); set site.rotation_angle_deg = "
                      f"\"first_opportunity\" and profile.azimuth_deg = \"in_plane\" to launch in plane",
                      GeometryWarning, stacklevel=3)


class GeometryWarning(UserWarning):
    """An explicit launch geometry that leaves the pad off the target plane."""
