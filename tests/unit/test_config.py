"""Scenario configuration: validation names the key at fault; shipped cases; launch geometry."""
from __future__ import annotations

import re

import pytest

from symascent.config import geometry
from symascent.config import scenario as config
from symascent.config.scenario import ConfigError
from symascent.truth import errors as truth_errors


@pytest.mark.parametrize("key,value,named", [
    ("vehicle.wet_mass_kg", -1.0, "vehicle.wet_mass_kg"),          # negative mass
    ("vehicle.dry_mass_kg", -5.0, "vehicle.dry_mass_kg"),
    ("vehicle.dry_mass_kg", 6100.0, "vehicle.dry_mass_kg"),        # dry == wet
    ("vehicle.dry_mass_kg", 7000.0, "vehicle.dry_mass_kg"),        # dry > wet
    ("vehicle.thrust_n", 0.0, "vehicle.thrust_n"),                 # zero thrust
    ("vehicle.thrust_n", 9000.0, "vehicle.thrust_n"),              # T/W < 1 at lift-off
    ("errors.gyro.bias_dph", -1.0, "errors.gyro.bias_dph"),        # negative sigma
    ("errors.scale", -0.5, "errors.scale"),
    ("errors.thruster.bias_n", [256.0, -1.0, 0.0], "errors.thruster.bias_n"),
    ("vehicle.foo", 1.0, "vehicle.foo"),                           # unknown key
    ("foo", 1.0, "foo"),
    ("vehicle.wet_mass_kg", "abc", "vehicle.wet_mass_kg"),         # wrong type
    ("vehicle.inertia_wet_kgm2", [1.0, 2.0], "vehicle.inertia_wet_kgm2"),
    ("guidance.cold_start_passes", 2.5, "guidance.cold_start_passes"),
    ("vehicle", 3.0, "vehicle"),
])
def test_bad_input_names_key(key, value, named):
    with pytest.raises(ConfigError, match=re.escape(named)):
        config.load("baseline", {key: value})


def test_thrust_to_weight_message():
    with pytest.raises(ConfigError, match=r"vehicle\.thrust_n.*thrust-to-weight"):
        config.load("baseline", {"vehicle.thrust_n": 9000.0})
    # just above 1 is accepted
    g = 4.902777969e12 / 1738090.18 ** 2
    config.load("baseline", {"vehicle.thrust_n": 6100.0 * g * 1.01})


def test_config_error_is_value_error():
    assert issubclass(ConfigError, ValueError)


def test_unknown_case():
    with pytest.raises(ConfigError, match="case"):
        config.load("no_such_case")


@pytest.mark.parametrize("name", config.BUILTIN)
def test_shipped_scenarios_load(name):
    sc = config.load(name)
    assert sc.meta.name == name
    assert truth_errors.error_states(sc)


def test_cost_cases_scale():
    assert config.load("baseline").errors.scale == 1.0
    assert config.load("high_cost").errors.scale == pytest.approx(0.1)
    assert config.load("low_cost").errors.scale == pytest.approx(10.0)
    # everything else is inherited from the baseline
    b, h = config.load("baseline").to_dict(), config.load("high_cost").to_dict()
    for d in (b, h):
        d.pop("meta")
        d["errors"].pop("scale")
    assert b == h


def test_scenario_replace():
    sc = config.load("baseline")
    sc2 = sc.replace(**{"vehicle.thrust_n": 26000.0, "target.altitude_m": 20000.0})
    assert sc2.vehicle.thrust_n == 26000.0
    assert sc2.target.altitude_m == 20000.0
    assert sc.vehicle.thrust_n == 25600.0            # original untouched (frozen)
    assert sc2.vehicle.wet_mass_kg == sc.vehicle.wet_mass_kg
    assert sc2 == config.load("baseline", {"vehicle.thrust_n": 26000.0, "target.altitude_m": 20000})
    with pytest.raises(ConfigError, match=re.escape("vehicle.thrust_n")):
        sc.replace(**{"vehicle.thrust_n": 9000.0})
    with pytest.raises(ConfigError, match=re.escape("vehicle.foo")):
        sc.replace(**{"vehicle.foo": 1.0})


def test_overrides_are_coerced():
    sc = config.load("baseline", {"vehicle.wet_mass_kg": 6000, "guidance.cold_start_passes": 10.0})
    assert isinstance(sc.vehicle.wet_mass_kg, float) and sc.vehicle.wet_mass_kg == 6000.0
    assert isinstance(sc.guidance.cold_start_passes, int) and sc.guidance.cold_start_passes == 10


def test_baseline_launch_geometry():
    sc = config.load("baseline")
    az = geometry.in_plane_azimuth_deg(sc)
    assert abs((az - sc.profile.azimuth_deg + 180.0) % 360.0 - 180.0) < 0.01
    assert abs(geometry.plane_offset_m(sc)) < 10.0
