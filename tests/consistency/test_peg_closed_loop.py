"""PEG flown in the error-free closed loop: the fine-count trigger is a zero of Ψ, the schedule, MECO
mass, navigation = truth, targets other than the seed's, and step-size convergence.  (The baseline
acceptance numbers of Rose 2012 §6.2 / Table 6.1 are in tests/validation/test_seed_nominal.py.)"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.config import geometry
from symascent.config import scenario as config

#: insertion-error bounds (magnitudes of the seed's Table 6.1 values, rounded up)
BOUNDS = {"altitude_m": 0.3, "speed_mps": 0.03, "fpa_deg": 0.007,
          "inclination_deg": 1e-4, "raan_deg": 1e-4}


def fly(sc):
    cl = ClosedLoop(sc)
    fl = simulate.nominal(cl)
    return cl, fl, simulate.summary(cl, fl)


def assert_inserted(s):
    err = s["insertion_error"]
    bad = {k: err[k] for k in BOUNDS if not abs(err[k]) <= BOUNDS[k]}
    assert not bad, f"insertion errors beyond bounds {BOUNDS}: {bad} (all: {err})"


def in_plane(sc):
    """The scenario with the pitch-over heading set to the target plane's heading at the pad."""
    return sc.replace(**{"profile.azimuth_deg": geometry.in_plane_azimuth_deg(sc)})


def plane_through_pad(inc_deg, raan_guess_deg, base):
    """RAAN (near the guess) for which the plane of inclination inc_deg contains the pad."""
    off = lambda raan: geometry.plane_offset_m(
        base.replace(**{"target.inclination_deg": inc_deg, "target.raan_deg": raan % 360.0}))
    return brentq(off, raan_guess_deg - 10.0, raan_guess_deg + 10.0, xtol=1e-10) % 360.0


@pytest.fixture(scope="module")
def baseline(baseline_cl, baseline_flight):
    return baseline_cl, baseline_flight, simulate.summary(baseline_cl, baseline_flight)


# -- nominal baseline -------------------------------------------------------------------------------

def _psi(z, t, t_fc_s):
    """Ψ = t_go,call − (t − t_call) − t_fc from the PEG memory states, independently of the schedule code."""
    u = STATE.unpack(z)
    return float(u["tgo_call"][0]) - (t - float(u["t_call"][0])) - t_fc_s


def test_fine_count_trigger_is_a_zero_of_psi(baseline):
    """The recorded fine-count time (was: compared with burn_time − 4 s, true by construction) is where the
    PEG time-to-go reaches t_fc: Ψ recomputed from the memory states of the pre-event state is 0 to 1e-9,
    Ψ > 0 at the start of the partial step that contains it, the t_go of the last PEG call minus the time
    elapsed since that call is t_fc, and the event lies within one guidance period of that call."""
    cl, fl, s = baseline
    t_fc_s = cl.scenario.profile.fine_count_s
    j = next(i for i, op in enumerate(fl.ops) if op.kind == "fc_event")
    t_e = fl.ops[j].t
    assert s["t_fine_count_s"] == t_e
    assert abs(_psi(fl.z[j], t_e, t_fc_s)) < 1e-9
    assert abs(float(cl.events["psi"](fl.z[j], t_e, t_fc_s, cl.k))) < 1e-9   # the model's Ψ (LinCov's shaping) too
    step = fl.ops[j - 1]
    assert step.kind == "step" and step.mode == "peg" and 0 < t_e - step.t < cl.scenario.sim.dt_s
    assert _psi(fl.z[j - 1], step.t, t_fc_s) > 0
    # the last PEG call: its own output (state after the call), not the memory carried to the event
    u = max(i for i, op in enumerate(fl.ops[:j]) if op.kind == "peg_update")
    call = STATE.unpack(fl.z[u + 1])
    assert float(call["t_call"][0]) == pytest.approx(fl.ops[u].t, abs=1e-12)
    assert float(call["tgo_call"][0]) - (t_e - fl.ops[u].t) == pytest.approx(t_fc_s, abs=1e-9)
    assert 0 <= t_e - fl.ops[u].t < cl.scenario.guidance.period_s
    # and MECO follows exactly t_fc later (the final partial step ends there)
    last = fl.ops[-1]
    assert last.t + last.h == pytest.approx(t_e + t_fc_s, abs=1e-9) and fl.t_meco == s["burn_time_s"]


def test_baseline_meco_mass(baseline):
    cl, _, s = baseline
    v = cl.scenario.vehicle
    mdot = v.thrust_n / (v.isp_s * v.g0_mps2)
    assert abs(s["meco_mass_kg"] - (v.wet_mass_kg - mdot * s["burn_time_s"])) < 1e-6
    assert s["propellant_kg"] == pytest.approx(v.wet_mass_kg - s["meco_mass_kg"])
    assert s["meco_mass_kg"] > v.dry_mass_kg


def test_baseline_nav_equals_truth(baseline):
    """With no errors and no noise, the navigation state tracks the truth."""
    _, fl, _ = baseline
    z = STATE.unpack(fl.z_meco)
    assert np.linalg.norm(z["rh_i"] - z["r_i"]) < 1e-3
    assert np.linalg.norm(z["vh_i"] - z["v_i"]) < 1e-6


def test_baseline_schedule(baseline):
    cl, fl, _ = baseline
    kinds = [op.kind for op in fl.ops]
    assert kinds.count("peg_init") == 1 and kinds.count("fc_event") == 1
    t_init = next(op.t for op in fl.ops if op.kind == "peg_init")
    assert t_init == pytest.approx(cl.scenario.profile.peg_start_s)
    # one PEG call per guidance period from engagement until fine count
    n_upd = kinds.count("peg_update")
    assert abs(n_upd - (fl.t_fc - t_init) / cl.scenario.guidance.period_s) <= 1.0


# -- other targets ----------------------------------------------------------------------------------

def test_other_altitude_and_speed():
    sc = in_plane(config.load("baseline", {"target.altitude_m": 20000.0, "target.speed_mps": 1690.0}))
    _, _, s = fly(sc)
    assert s["insertion"]["altitude_m"] == pytest.approx(20000.0, abs=1.0)
    assert_inserted(s)


def test_lower_altitude_and_speed():
    sc = in_plane(config.load("baseline", {"target.altitude_m": 12000.0, "target.speed_mps": 1680.0}))
    _, _, s = fly(sc)
    assert_inserted(s)


def test_nonzero_flight_path_angle():
    sc = in_plane(config.load("baseline", {"target.altitude_m": 18000.0, "target.speed_mps": 1700.0,
                                           "target.fpa_deg": 0.5}))
    _, _, s = fly(sc)
    assert_inserted(s)


@pytest.mark.parametrize("inc_deg,raan_guess", [(140.0, 346.5), (145.0, 355.2), (150.0, 368.6)])
def test_other_plane_through_pad(inc_deg, raan_guess):
    """A different plane that contains the pad (offset < 1 m), flown with the in-plane azimuth.

    Planes used: i = 140° Ω ≈ 346.539°, i = 145° Ω ≈ 355.151°, i = 150° Ω ≈ 8.648°."""
    base = config.load("baseline")
    raan = plane_through_pad(inc_deg, raan_guess, base)
    sc = in_plane(base.replace(**{"target.inclination_deg": inc_deg, "target.raan_deg": raan}))
    assert abs(geometry.plane_offset_m(sc)) < 1.0
    _, _, s = fly(sc)
    assert_inserted(s)


def test_other_plane_and_orbit_together():
    base = config.load("baseline")
    raan = plane_through_pad(140.0, 346.5, base)
    sc = in_plane(base.replace(**{"target.inclination_deg": 140.0, "target.raan_deg": raan,
                                  "target.altitude_m": 20000.0, "target.speed_mps": 1690.0}))
    _, _, s = fly(sc)
    assert_inserted(s)


# -- step size --------------------------------------------------------------------------------------

def test_halving_dt(baseline):
    _, _, s1 = baseline
    _, _, s2 = fly(config.load("baseline", {"sim.dt_s": 0.05}))
    assert abs(s2["burn_time_s"] / s1["burn_time_s"] - 1) < 1e-3
    assert abs(s2["insertion"]["altitude_m"] - s1["insertion"]["altitude_m"]) < 1.0
    assert_inserted(s2)
