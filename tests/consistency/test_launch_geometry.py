"""Issue 14 acceptance: a new site or plane set up by the geometry options alone flies the nominal to the
target within the seed's Table 6.1 tolerances (magnitudes rounded up, as in test_peg_closed_loop.py)."""
from __future__ import annotations

import json

import pytest

from symascent.cli.main import main
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import ClosedLoop
from symascent.config import scenario as config

BOUNDS = {"altitude_m": 0.3, "speed_mps": 0.03, "fpa_deg": 0.007, "inclination_deg": 1e-4, "raan_deg": 1e-4}
OPT = ["--set", "site.rotation_angle_deg=first_opportunity", "--set", "profile.azimuth_deg=in_plane"]


def assert_inserted(err):
    bad = {k: err[k] for k in BOUNDS if not abs(err[k]) <= BOUNDS[k]}
    assert not bad, f"insertion errors beyond {BOUNDS}: {bad} (all: {err})"


def test_latitude_10_alone_through_the_cli(capsys):
    """``--set site.latitude_deg=10`` with the two geometry options (and nothing else) reaches the target."""
    assert main(["nominal", "--json", "--set", "site.latitude_deg=10", *OPT]) == 0
    cap = capsys.readouterr()
    assert cap.err == ""                                      # in plane: no warning
    assert_inserted(json.loads(cap.out)["insertion_error"])


@pytest.mark.parametrize("over", [
    {"site.latitude_deg": -20.0, "site.opportunity": "southerly"},
    {"site.latitude_deg": 40.0, "target.inclination_deg": 120.0},
    {"site.latitude_deg": 0.0, "site.longitude_deg": 20.0, "target.inclination_deg": 30.0, "target.raan_deg": 100.0},
], ids=["lat-20-southerly", "lat40-i120", "equator-i30-prograde"])
def test_other_sites_and_planes(over):
    sc = config.load("baseline", {**over, "site.rotation_angle_deg": "first_opportunity",
                                  "profile.azimuth_deg": "in_plane"})
    cl = ClosedLoop(sc)
    s = simulate.summary(cl, simulate.nominal(cl))
    assert_inserted(s["insertion_error"])
