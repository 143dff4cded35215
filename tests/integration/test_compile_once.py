"""Kernels are compiled once per model *structure* (issue 13): every scenario value that enters the map is
the parameter input ``k``, so two scenarios that differ only in values share every compiled kernel (the
same cache keys), a changed-value run compiles nothing, and the values do reach the results."""
import logging

import numpy as np
import pytest

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import MODES, STATE, ClosedLoop
from symascent.closedloop.flightplan import ascent_plan
from symascent.closedloop.linearize import Linearization
from symascent.config import load
from symascent.io.compile import function_hash

# one value of every kind that enters the map: planet, site and geometry, vehicle, targets, profile,
# guidance settings, control gains, slosh frequency, a Gauss–Markov time constant, the time step
CHANGED = {"planet.mu_m3ps2": 4.95e12, "site.latitude_deg": 10.0, "site.longitude_deg": 20.0,
           "site.rotation_angle_deg": "first_opportunity", "profile.azimuth_deg": "in_plane",
           "vehicle.thrust_n": 27000.0, "vehicle.wet_mass_kg": 6200.0, "vehicle.isp_s": 325.0,
           "vehicle.inertia_wet_kgm2": [4600.0, 7500.0, 8500.0], "target.altitude_m": 16240.0,
           "target.inclination_deg": 150.0, "profile.pitch_angle_deg": 57.0, "profile.slew_ramp_s": 2.5,
           "guidance.limiter_deg": 40.0, "guidance.cold_start_angle_deg": 25.0,
           "control.natural_freq_radps": 4.0, "control.damping": 0.8, "errors.slosh.frequency_radps": 1.8,
           "errors.thruster.misalignment_tau_s": 20.0, "sim.dt_s": 0.05}


def _kernel_hashes(sc) -> dict:
    """Cache key of every kernel family the analyses compile or evaluate, by name."""
    cl = ClosedLoop(sc)
    lin = Linearization(cl)
    plan = ascent_plan(cl)
    fs = {f"step_{m}": cl.step_function(m) for m in MODES}
    fs.update({f"jac_step_{m}": lin.step_jacobian(m) for m in MODES})
    fs.update({f"jacs_step_{m}": lin.sparse_step_jacobian(m) for m in MODES})       # the engine's kernels
    fs.update(plan.maps)
    fs.update({f"jac_{n}": lin.map_jacobian(n, plan.maps[n]) for n in ("peg_init", "peg_update", "fc_event")})
    fs["jacs_peg_update"] = lin.map_jacobian("peg_update", plan.maps["peg_update"], sparse=True)
    fs.update(rate=lin.rate, initial=cl.initial, initial_jac=lin.initial)
    return {n: function_hash(f) for n, f in fs.items()}


@pytest.fixture(scope="module")
def base_hashes():
    return _kernel_hashes(load("baseline"))


def test_value_changes_share_every_kernel(base_hashes):
    changed = _kernel_hashes(load("baseline", CHANGED))
    assert changed == base_hashes
    assert len(base_hashes) >= 20


def test_j2_constants_are_values():
    """With J2 gravity selected, another J2 and reference radius share every kernel, and reach the flight."""
    j2 = {"planet.gravity": "j2", "planet.j2": 2.03e-4}
    a = _kernel_hashes(load("baseline", j2))
    assert _kernel_hashes(load("baseline", {**j2, "planet.j2": 1.0e-4, "planet.radius_m": 1.7375e6})) == a
    alt = []
    for v in (2.03e-4, 1.0e-4):
        cl = ClosedLoop(load("baseline", {**j2, "planet.j2": v}))
        alt.append(np.linalg.norm(STATE.unpack(simulate.nominal(cl, compiled=True).z_meco)["r_i"]))
    assert alt[0] != alt[1]


def test_a_structural_change_is_a_new_kernel(base_hashes):
    """The negative control: another number of PEG cold-start passes is another graph."""
    other = _kernel_hashes(load("baseline", {"guidance.cold_start_passes": 10}))
    assert other["peg_init"] != base_hashes["peg_init"]
    assert other["step_peg"] == base_hashes["step_peg"]


def test_the_values_reach_the_flight():
    """Same kernels, other values: the nominal follows the values (target altitude +1 km → insertion +1 km)."""
    sc0 = load("baseline")
    sc1 = load("baseline", {"target.altitude_m": sc0.target.altitude_m + 1000.0})
    ins = []
    for sc in (sc0, sc1):
        cl = ClosedLoop(sc)
        ins.append(simulate.summary(cl, simulate.nominal(cl))["insertion"]["altitude_m"])
    assert ins[1] - ins[0] == pytest.approx(1000.0, abs=1.0)


def test_a_changed_value_lincov_compiles_nothing(caplog):
    from symascent import lincov
    cl0 = ClosedLoop(load("baseline"))
    lincov.run(cl0)                                           # warm (compiles only on a cold cache)
    sets = {"control.natural_freq_radps": 4.0, "errors.slosh.frequency_radps": 1.8,
            "site.latitude_deg": 10.0, "site.rotation_angle_deg": "first_opportunity",
            "profile.azimuth_deg": "in_plane"}
    cl1 = ClosedLoop(load("baseline", sets))
    with caplog.at_level(logging.INFO, logger="symascent.compile"):
        r1 = lincov.run(cl1)
    assert not [r for r in caplog.records if "compiling" in r.getMessage()]
    r0 = lincov.run(cl0)
    a0, a1 = lincov.summary(cl0, r0)["insertion_3sigma"], lincov.summary(cl1, r1)["insertion_3sigma"]
    assert np.isfinite(list(a1.values())).all()
    assert abs(a1["inclination_deg"] - a0["inclination_deg"]) > 1e-3 * a0["inclination_deg"]
