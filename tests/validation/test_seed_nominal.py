"""Validation: the error-free nominal ascent against the published numbers of the seed, Rose (2012)
dissertation, Chapter 6 (§6.1 vehicle and targets, §6.2 and Table 6.1 nominal performance), and design
notes §6 (the seed's numbers re-derived: mass flow 8.1578 kg/s, MECO mass 3442.8 kg).

Tolerances are stated next to each reference value together with the value measured here.
"""
import math

import pytest

from symascent.closedloop import flight as simulate
from symascent.config import scenario as config

#: Rose (2012) §6.2 / Table 6.1: burn time 325.73 s; measured 325.581 s (ratio 0.99954); tolerance ±0.1 %
SEED_BURN_TIME_S = 325.73
BURN_TIME_REL_TOL = 1e-3
#: Rose (2012) §6.2 and design notes §6: MECO mass 3442.8 kg; measured 3444.0 kg (the 0.15 s shorter burn
#: × 8.1578 kg/s); tolerance ±3 kg (≈ the burn-time tolerance × mass flow)
SEED_MECO_MASS_KG = 3442.8
MECO_MASS_ABS_TOL = 3.0
#: Rose (2012) Table 6.1 insertion errors (achieved − target): bounds are their magnitudes rounded up
TABLE_6_1_BOUNDS = {"altitude_m": 0.3, "speed_mps": 0.03, "fpa_deg": 0.007, "inclination_deg": 1e-4, "raan_deg": 1e-4}


@pytest.fixture(scope="module")
def summary(baseline_cl, baseline_flight):
    return simulate.summary(baseline_cl, baseline_flight)


def test_baseline_inputs_are_the_seeds():
    """Rose (2012) §6.1 and Table 6.1 (RAAN 356.786°, design notes §6): exact values."""
    sc = config.load("baseline")
    assert sc.vehicle.wet_mass_kg == 6100.0 and sc.vehicle.dry_mass_kg == 3100.0
    assert sc.vehicle.thrust_n == 25600.0 and sc.vehicle.isp_s == 320.0
    assert sc.target.altitude_m == 15240.0 and sc.target.speed_mps == 1686.156
    assert sc.target.inclination_deg == 145.765 and sc.target.raan_deg == 356.786
    assert sc.site.latitude_deg == 26.0 and sc.site.longitude_deg == 311.0


def test_target_orbit_is_the_seeds():
    """Rose (2012) §6.1: the Table 6.1 targets are a 15.24 × 75.0 km orbit, a = 1783.2 km, e = 0.0168
    (design notes §6: a = 1783.21 km, e = 0.01676).  Tolerances: a ±0.05 km, e ±5e-5, apoapsis ±0.1 km."""
    sc = config.load("baseline")
    mu, R = sc.planet.mu_m3ps2, sc.planet.radius_m
    r, v = R + sc.target.altitude_m, sc.target.speed_mps
    a = 1 / (2 / r - v * v / mu)
    e = abs(r * v * v / mu - 1)                      # FPA 0: the target point is an apse
    assert a / 1e3 == pytest.approx(1783.21, abs=0.05), a
    assert e == pytest.approx(0.01676, abs=5e-5), e
    assert (a * (1 + e) - R) / 1e3 == pytest.approx(75.0, abs=0.1)


def test_burn_time_against_seed_table_6_1(summary):
    assert summary["burn_time_s"] == pytest.approx(SEED_BURN_TIME_S, rel=BURN_TIME_REL_TOL), (
        f"burn time {summary['burn_time_s']:.3f} s vs Rose (2012) Table 6.1 {SEED_BURN_TIME_S} s "
        f"(tolerance ±{BURN_TIME_REL_TOL:.1%}; measured 325.581 s)")


def test_meco_mass_against_seed(summary):
    assert summary["meco_mass_kg"] == pytest.approx(SEED_MECO_MASS_KG, abs=MECO_MASS_ABS_TOL), (
        f"MECO mass {summary['meco_mass_kg']:.2f} kg vs Rose (2012) §6.2 {SEED_MECO_MASS_KG} kg "
        f"(tolerance ±{MECO_MASS_ABS_TOL} kg; measured 3444.0 kg)")
    v = config.load("baseline").vehicle
    mdot = v.thrust_n / (v.isp_s * v.g0_mps2)
    assert mdot == pytest.approx(8.1578, abs=1e-4)      # design notes §6 (the seed rounds to 8.16 kg/s)


def test_insertion_errors_within_seed_table_6_1(summary):
    """Achieved − target within the magnitudes of Rose (2012) Table 6.1's insertion errors, rounded up."""
    err = summary["insertion_error"]
    bad = {k: err[k] for k in TABLE_6_1_BOUNDS if not abs(err[k]) <= TABLE_6_1_BOUNDS[k]}
    assert not bad, f"insertion errors beyond Rose (2012) Table 6.1 bounds {TABLE_6_1_BOUNDS}: {bad}"
    assert math.isfinite(err["altitude_m"])
