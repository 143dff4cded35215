"""The hardware catalogue (``symascent/catalogue/hardware.toml``): items whose grade multiplies the
baseline 3σ of their error-budget groups, at a cost c₀ g^(−k) (docs/sizing.md, section 2)."""
from __future__ import annotations

import math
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
    # the aiding sensors (issue 12; their 3σ keys in [sensors])
    "star_tracker.noise": ("sensors.star_tracker.noise_cross_arcsec", "sensors.star_tracker.noise_boresight_arcsec"),
    "star_tracker.bias": ("sensors.star_tracker.bias_arcsec",),
    "star_tracker.misalignment": ("sensors.star_tracker.misalignment_arcsec",),
    "beacon.noise": ("sensors.beacon.range_noise_m", "sensors.beacon.range_rate_noise_mps"),
    "beacon.range_bias": ("sensors.beacon.range_bias_m",),
    "beacon.range_rate_bias": ("sensors.beacon.range_rate_bias_mps",),
    "altimeter.noise": ("sensors.altimeter.noise_m",),
    "altimeter.scale_factor": ("sensors.altimeter.scale_factor_ppm",),
}

#: the aiding sensors a catalogue can offer (``[aiding.<sensor>]``), each also "not installed"
AIDING_SENSORS = ("star_tracker", "beacon", "altimeter")


@dataclass(frozen=True)
class Item:
    name: str
    groups: tuple[str, ...]
    g_min: float
    g_max: float
    cost0: float
    exponent: float
    description: str = ""
    sensor: str = ""           # an aiding sensor (``[aiding.<sensor>]``): installed or not

    def cost(self, g):
        return self.cost0 * np.asarray(g, float) ** (-self.exponent)


@dataclass(frozen=True)
class Catalogue:
    items: dict            # name → Item (file order): the hardware every configuration carries
    units: str = "k$"
    source: str = ""
    aiding: dict = field(default_factory=dict)   # sensor → Item: optional aiding sensors ("not installed": cost 0)

    @property
    def names(self) -> list[str]:
        return list(self.items)

    def baseline_cost(self) -> float:
        return float(sum(it.cost0 for it in self.items.values()))

    def with_sensors(self, sensors) -> "Catalogue":
        """The catalogue of one configuration: every item plus the aiding sensors ``sensors`` installed
        (graded like the rest); the other aiding sensors are not installed (cost 0)."""
        bad = [s for s in sensors if s not in self.aiding]
        if bad:
            raise ConfigError(f"aiding: sensor '{bad[0]}' is not in the catalogue's [aiding] tables "
                              f"(offered: {', '.join(self.aiding) or 'none'})")
        items = dict(self.items) | {s: self.aiding[s] for s in self.aiding if s in sensors}
        return Catalogue(items, self.units, self.source, {})

    def installed(self) -> tuple:
        """The aiding sensors among the items (a configuration from :meth:`with_sensors`)."""
        return tuple(it.sensor for it in self.items.values() if it.sensor)


ITEM_KEYS = {"description", "groups", "g_min", "g_max", "cost0", "exponent"}


def finite_number(v, key: str) -> float:
    """``v`` as a float, or a ConfigError naming ``key`` if it is not a finite number."""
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
        if k not in ("items", "units", "aiding"):
            raise ConfigError(f"catalogue {k}: unknown key (known: items, units, aiding)")
    items_d = data.get("items")
    if not isinstance(items_d, dict) or not items_d:
        raise ConfigError(f"catalogue items: {where} defines no [items.<name>] tables")
    aiding_d = data.get("aiding", {})
    if not isinstance(aiding_d, dict):
        raise ConfigError("catalogue aiding: expected [aiding.<sensor>] tables")
    for name in aiding_d:
        if name not in AIDING_SENSORS:
            raise ConfigError(f"catalogue aiding.{name}: unknown aiding sensor (known: {', '.join(AIDING_SENSORS)})")
        if name in items_d:
            raise ConfigError(f"catalogue aiding.{name}: also an [items.{name}] table")
    claimed: dict[str, str] = {}
    items, aiding = {}, {}
    tables = [("", n, d) for n, d in items_d.items()] + [(n, n, d) for n, d in aiding_d.items()]
    for sensor, name, d in tables:
        pre = f"catalogue {'aiding' if sensor else 'items'}.{name}"
        if not isinstance(d, dict):
            raise ConfigError(f"{pre}: expected a table")
        for k in d:
            if k not in ITEM_KEYS:
                raise ConfigError(f"{pre}.{k}: unknown key (known: {', '.join(sorted(ITEM_KEYS))})")
        for k in ("groups", "g_min", "g_max", "cost0", "exponent"):
            if k not in d:
                raise ConfigError(f"{pre}.{k}: missing")
        groups = d["groups"]
        if not isinstance(groups, list) or not groups or not all(isinstance(g, str) for g in groups):
            raise ConfigError(f"{pre}.groups: expected a non-empty list of budget group names")
        for g in groups:
            if g not in GROUP_KEYS:
                raise ConfigError(f"{pre}.groups: unknown budget group '{g}' (known: {', '.join(sorted(GROUP_KEYS))})")
            if not sensor and g.split(".")[0] in AIDING_SENSORS:
                raise ConfigError(f"{pre}.groups: '{g}' is an aiding sensor's group: "
                                  f"grade it in [aiding.{g.split('.')[0]}]")
            if sensor and not g.startswith(sensor + "."):
                raise ConfigError(f"{pre}.groups: '{g}' is not a group of the {sensor} (its groups: "
                                  f"{', '.join(k for k in GROUP_KEYS if k.startswith(sensor + '.'))})")
            if g in claimed:
                raise ConfigError(f"{pre}.groups: '{g}' already belongs to item '{claimed[g]}'")
            claimed[g] = name
        g_min, g_max = finite_number(d["g_min"], pre + ".g_min"), finite_number(d["g_max"], pre + ".g_max")
        if not 0 < g_min < g_max:
            raise ConfigError(f"{pre}.g_min: need 0 < g_min < g_max, got g_min = {g_min}, g_max = {g_max}")
        c0, k = finite_number(d["cost0"], pre + ".cost0"), finite_number(d["exponent"], pre + ".exponent")
        if c0 <= 0:
            raise ConfigError(f"{pre}.cost0: must be positive, got {c0}")
        if k <= 0:
            raise ConfigError(f"{pre}.exponent: must be positive, got {k}")
        desc = d.get("description", "")
        if not isinstance(desc, str):
            raise ConfigError(f"{pre}.description: expected a string")
        (aiding if sensor else items)[name] = Item(name, tuple(groups), g_min, g_max, c0, k, desc, sensor)
    units = data.get("units", "k$")
    if not isinstance(units, str):
        raise ConfigError("catalogue units: expected a string")
    return Catalogue(items, units, where, aiding)


def item_arrays(items) -> tuple[np.ndarray, ...]:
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
