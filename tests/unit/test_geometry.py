"""Launch geometry from the target (issue 14 item 3): the closed-form first opportunity and in-plane
azimuth, their resolution at load (the scenario stays frozen, downstream sees floats), the baseline's
explicit geometry against the resolved one, and the off-plane warning."""
from __future__ import annotations

import math
import warnings

import pytest

from symascent.config import geometry
from symascent.config import scenario as config
from symascent.config.scenario import ConfigError, GeometryWarning

OPT = {"site.rotation_angle_deg": "first_opportunity", "profile.azimuth_deg": "in_plane"}


def wrap(d):
    return (d + 180.0) % 360.0 - 180.0


@pytest.mark.parametrize("over", [
    {"site.latitude_deg": 10.0},
    {"site.latitude_deg": -20.0, "site.opportunity": "southerly"},
    {"site.latitude_deg": 40.0, "target.inclination_deg": 120.0},
    {"site.latitude_deg": 0.0, "site.longitude_deg": 20.0, "target.inclination_deg": 30.0, "target.raan_deg": 100.0},
    {"site.latitude_deg": 60.0, "target.inclination_deg": 70.0, "site.opportunity": "southerly"},
])
def test_resolved_geometry_puts_the_pad_in_the_plane(over):
    sc = config.load("baseline", {**over, **OPT})
    assert isinstance(sc.site.rotation_angle_deg, float) and isinstance(sc.profile.azimuth_deg, float)
    assert 0.0 <= sc.site.rotation_angle_deg < 360.0
    assert abs(geometry.plane_offset_m(sc)) < 1e-3
    assert geometry.pass_direction(sc) == sc.site.opportunity
    # the in-plane azimuth satisfies the spherical-trig identity cos i = cos φ sin Az
    i, lat = sc.target.inclination_deg, sc.site.latitude_deg
    assert math.cos(math.radians(i)) == pytest.approx(
        math.cos(math.radians(lat)) * math.sin(math.radians(sc.profile.azimuth_deg)), abs=1e-12)
    # northerly: heading has a north component
    north = math.cos(math.radians(sc.profile.azimuth_deg))
    assert (north > 0) == (sc.site.opportunity == "northerly")


def test_two_opportunities_differ_and_both_are_in_plane():
    base = config.load("baseline", {"site.latitude_deg": 10.0, "site.plane_tolerance_m": 1e7})
    n, s = (geometry.first_opportunity_rotation_deg(base, o) for o in ("northerly", "southerly"))
    assert abs(wrap(n - s)) > 1.0
    for xi in (n, s):
        assert abs(geometry.plane_offset_m(base.replace(**{"site.rotation_angle_deg": xi}))) < 1e-3


def test_baseline_explicit_geometry_against_the_resolved_one():
    """The baseline keeps its explicit numbers (0° and 293.1°, the seed's); the options give the exact
    in-plane geometry, 4.7e-4° of rotation and 1.3e-3° of azimuth away (the pad is 5 m off the plane)."""
    b = config.load("baseline")
    r = config.load("baseline", OPT)
    assert (b.site.rotation_angle_deg, b.profile.azimuth_deg) == (0.0, 293.1)
    assert abs(wrap(r.site.rotation_angle_deg - b.site.rotation_angle_deg)) < 1e-3
    assert abs(wrap(r.profile.azimuth_deg - b.profile.azimuth_deg)) < 2e-3
    assert abs(geometry.plane_offset_m(b)) == pytest.approx(5.0, abs=0.1)
    assert geometry.pass_direction(b) == "northerly"
    assert geometry.argument_of_latitude_deg(b) == pytest.approx(51.19, abs=0.01)
    # everything else identical
    d1, d2 = b.to_dict(), r.to_dict()
    for d in (d1, d2):
        d["site"].pop("rotation_angle_deg")
        d["profile"].pop("azimuth_deg")
    assert d1 == d2


def test_explicit_values_still_accepted_and_replace_keeps_numbers():
    sc = config.load("baseline", {"site.latitude_deg": 10.0, **OPT})
    sc2 = sc.replace(**{"profile.azimuth_deg": 300.0})
    assert sc2.profile.azimuth_deg == 300.0 and sc2.site.rotation_angle_deg == sc.site.rotation_angle_deg


def test_off_plane_warning():
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        config.load("baseline")                                  # 5 m: no warning
        config.load("baseline", {"site.latitude_deg": 10.0, **OPT})
    assert not w
    with pytest.warns(GeometryWarning, match="440.*km off the target plane"):
        config.load("baseline", {"site.latitude_deg": 10.0})
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        config.load("baseline", {"site.latitude_deg": 10.0, "site.plane_tolerance_m": 1e6})
    assert not w


@pytest.mark.parametrize("over,named", [
    ({"target.inclination_deg": 10.0}, "target.inclination_deg"),
    ({"target.inclination_deg": 170.0}, "target.inclination_deg"),       # retrograde: reaches 10°
    ({"site.rotation_angle_deg": "later"}, "site.rotation_angle_deg"),
    ({"site.opportunity": "east"}, "site.opportunity"),
])
def test_geometry_bad_input(over, named):
    with pytest.raises(ConfigError, match=named):
        config.load("baseline", over)


def test_extending_file_takes_its_stem_as_name(tmp_path):
    f = tmp_path / "my_lander.toml"
    f.write_text('extends = "baseline"\n[vehicle]\nthrust_n = 26000.0\n')
    assert config.load(f).meta.name == "my_lander"
    f.write_text('extends = "baseline"\n[meta]\nname = "mine"\n')
    assert config.load(f).meta.name == "mine"
    g = tmp_path / "child.toml"
    g.write_text('extends = "my_lander.toml"\n')
    assert config.load(g).meta.name == "child"
    assert config.load("high_cost").meta.name == "high_cost"
