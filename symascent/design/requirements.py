"""The requirements file of ``symascent size``: 3σ limits, fixed closed-loop design values and closed-loop
design variables with their bounds (docs/sizing.md)."""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from symascent.config.scenario import ConfigError
from symascent.design.catalogue import AIDING_SENSORS, finite_number
from symascent.lincov.design_sens import DESIGN_VARIABLES


@dataclass(frozen=True)
class Requirements:
    limits: dict                 # requirement name (as written) → 3σ limit, output units
    design: dict = field(default_factory=dict)
    variables: dict = field(default_factory=dict)   # closed-loop design variable → (min, max), SI
    catalogue: str | None = None
    source: str = ""
    description: str = ""
    verification: dict = field(default_factory=dict)   # name → {"probability": p, "confidence": c} (verify)
    aiding: tuple = ()           # candidate aiding sensors: every subset is sized (docs/sizing.md, section 7)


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
        if k not in ("requirements", "design", "design_variables", "catalogue", "description", "aiding"):
            raise ConfigError(f"requirements file {k}: unknown key (known: requirements, design, design_variables, "
                              f"catalogue, description, aiding)")
    req = data.get("requirements")
    if not isinstance(req, dict) or not req:
        raise ConfigError(f"requirements: {p} has no [requirements] table of 3σ limits")
    limits = {}
    verification = verification_keys(req)          # optional probability / confidence per requirement
    for name, v in _flatten(req).items():
        if name.rpartition(".")[2] in ("probability", "confidence") and name.rpartition(".")[0] in verification:
            continue
        if name.endswith(".limit") and name[:-6] in verification:
            name = name[:-6]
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
    for name, spec in dv.items():
        key = f"design_variables.{name}"
        if name not in DESIGN_VARIABLES:
            raise ConfigError(f"{key}: unknown design variable (known: {', '.join(DESIGN_VARIABLES)})")
        if not isinstance(spec, dict) or set(spec) != {"min", "max"}:
            raise ConfigError(f"{key}: expected exactly the keys min and max")
        lo, hi = finite_number(spec["min"], key + ".min"), finite_number(spec["max"], key + ".max")
        if not lo < hi:
            raise ConfigError(f"{key}: min ({lo}) must be below max ({hi})")
        if lo <= 0:
            raise ConfigError(f"{key}.min: must be positive, got {lo}")
        if DESIGN_VARIABLES[name][0] in design:
            raise ConfigError(f"{key}: also fixed in [design] as {DESIGN_VARIABLES[name][0]}")
        variables[name] = (lo, hi)
    aiding = aiding_candidates(data.get("aiding", []), "aiding")
    if aiding and variables:
        raise ConfigError("aiding: sizing aiding subsets together with [design_variables] is not supported")
    cat = data.get("catalogue")
    if cat is not None:
        if not isinstance(cat, str):
            raise ConfigError("catalogue: expected a path")
        cat = str(Path(cat) if Path(cat).is_absolute() else p.parent / cat)
    desc = data.get("description", "")
    return Requirements(limits, design, variables, cat, str(p), desc if isinstance(desc, str) else "",
                        verification={n: v for n, v in verification.items() if v}, aiding=aiding)


def aiding_candidates(v, key: str) -> tuple:
    """The candidate aiding sensors (a list of sensor names, each at most once), or a ConfigError naming ``key``."""
    if not isinstance(v, (list, tuple)) or not all(isinstance(s, str) for s in v):
        raise ConfigError(f"{key}: expected a list of aiding sensor names ({', '.join(AIDING_SENSORS)}), got {v!r}")
    for s in v:
        if s not in AIDING_SENSORS:
            raise ConfigError(f"{key}: unknown aiding sensor '{s}' (known: {', '.join(AIDING_SENSORS)})")
    if len(set(v)) != len(v):
        raise ConfigError(f"{key}: a sensor is listed twice: {list(v)!r}")
    return tuple(v)


def verification_keys(req: dict) -> dict:
    """Requirements written as tables ``"NAME" = {limit = L, probability = p, confidence = c}``: name → the
    optional {probability, confidence} given (checked in :mod:`symascent.analysis.verify`)."""
    out = {}
    for name, v in _flatten(req).items():
        base, _, last = name.rpartition(".")
        if last == "limit":
            out.setdefault(base, {})
    for name, v in _flatten(req).items():
        base, _, last = name.rpartition(".")
        if last in ("probability", "confidence"):
            if base not in out:
                raise ConfigError(f"requirements.{name}: a requirement with {last} needs a limit "
                                  f"(write \"{base}\" = {{limit = …, {last} = …}})")
            out[base][last] = v
    return out
