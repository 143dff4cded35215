"""``symascent nominal --case nesc_two_stage`` (issue 11): NESC case 17 as a built-in scenario, flown through
symascent.closedloop.case17; its --json contract (schemas/nominal_open_loop.json), its --out files and
figures; the [planet] section reaching the flight (each model choice changes it), and the lunar defaults."""
from __future__ import annotations

import copy
import functools
import json

import jsonschema
import numpy as np
import pytest

from symascent.cli.main import main
from symascent.closedloop import case17, open_loop
from symascent.config import scenario as config
from symascent.io import results, schemas
from symascent.truth.earth import geodesy, sixdof, twostage
from symascent.truth.earth.units import FT_M

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = {"altitude", "speed", "dynamic_pressure", "mach", "angle_of_attack", "mass"}


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("nesc17")
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["nominal", "--case", "nesc_two_stage", "--json", "--out", str(out)])
    assert rc == 0
    return json.loads(buf.getvalue()), out


@functools.cache
def _fly(**overrides):
    return open_loop.fly(config.load("nesc_two_stage", {"sim.dt_s": 0.02, **overrides})).summary


def test_json_follows_its_schema_and_the_events_follow_the_dave_ml_data(cli_run):
    d, _ = cli_run
    schemas.validate("nominal_open_loop", d)
    v = twostage.TwoStage(twostage.LIFTOFF)
    mdot1 = v.prop.evaluate({"stg1firing": 1.0, "stg2firing": 0.0})["mdot"]
    mdot2 = v.prop.evaluate({"stg1firing": 0.0, "stg2firing": 1.0})["mdot"]
    e = d["events"]
    assert e["stage1_burnout_s"] == pytest.approx((v.m_liftoff_kg - v.m_stage1_burnout_kg) / mdot1, abs=1e-9)
    assert e["staging_s"] - e["stage1_burnout_s"] == pytest.approx(config.load("nesc_two_stage").open_loop.coast_s,
                                                                   abs=1e-9)
    assert e["stage2_burnout_s"] - e["staging_s"] == pytest.approx(
        (v.m_stage2_ignition_kg - v.m_stage2_burnout_kg) / mdot2, abs=1e-9)
    assert d["final_mass_kg"] == pytest.approx(v.m_stage2_burnout_kg, abs=1e-6)
    assert d["orbit"]["inclination_deg"] < 1e-6                 # launched east along the equator
    assert 0 < d["t_max_qbar_s"] < e["stage1_burnout_s"]         # max q̄ in the stage-1 burn


def test_scenario_is_the_case17_flight_of_the_nesc_definition(cli_run):
    """The built-in scenario's [planet], site, heading and open_loop keys reproduce the NESC case-17 flight
    (round rotating Earth, 1/R², US 1976, 55.22°, 0.1 ft/s) as case17.fly_case17 flies it from its own
    definition: same events, orbit and max q̄ to round-off."""
    d, _ = cli_run
    env = sixdof.Environment(geodesy.round_rotating(20902255.199 * FT_M), "point", "us76")
    ref = case17.fly_case17(env, 0.01)
    x = ref["x_final"]
    oe = twostage.orbit_elements(x[0:3], x[3:6], 3.986004418e14, 20902255.199 * FT_M)
    for k in ("stage1_burnout", "staging", "stage2_burnout"):
        assert d["events"][f"{k}_s"] == pytest.approx(ref[f"t_{k}_s"], abs=1e-9)
    assert d["orbit"]["perigee_alt_m"] == pytest.approx(oe["perigee_alt_m"], rel=1e-9)
    assert d["orbit"]["apogee_alt_m"] == pytest.approx(oe["apogee_alt_m"], rel=1e-9)
    qmax, t_q = twostage.max_dynamic_pressure(env, ref["phases"])
    assert d["max_qbar_pa"] == pytest.approx(qmax, rel=1e-9) and d["t_max_qbar_s"] == pytest.approx(t_q)


def test_wgs84_and_j2_keys_are_the_nesc_ellipsoidal_earth():
    """planet.shape = wgs84 + gravity j2 (J2, a of WGS-84) fly the flight of the WGS-84 + J2 environment the
    NESC cases use (truth.earth.geodesy.WGS84, gravity.j2), not a round Earth with a J2 term."""
    s = _fly(**{"planet.shape": "wgs84", "planet.radius_m": 6378137.0, "planet.gravity": "j2",
                "planet.j2": 1.08262668e-3})
    env = sixdof.Environment(geodesy.WGS84, "j2", "us76")
    ref = case17.fly_case17(env, 0.02)
    x = ref["x_final"]
    oe = twostage.orbit_elements(x[0:3], x[3:6], 3.986004418e14, geodesy.A_WGS84_M)
    assert s["orbit"]["perigee_alt_m"] == pytest.approx(oe["perigee_alt_m"], rel=1e-9)
    assert s["orbit"]["apogee_alt_m"] == pytest.approx(oe["apogee_alt_m"], rel=1e-9)


def test_out_writes_histories_metadata_and_the_six_figures(cli_run):
    d, out = cli_run
    arrays, meta = results.load(out, "nominal")
    assert meta["kind"] == "nominal" and meta["scenario"]["vehicle"]["kind"] == "nesc_two_stage"
    assert meta["summary"]["events"] == d["events"]
    t = arrays["t_s"]
    assert np.all(np.diff(t) >= 0) and t[0] == 0.0 and t[-1] == pytest.approx(d["events"]["end_s"])
    assert float(arrays["qbar_pa"].max()) == d["max_qbar_pa"]
    assert arrays["m_kg"][0] == twostage.TwoStage(twostage.LIFTOFF).m_liftoff_kg
    figs = sorted((out / "figures").glob("*.png"))
    assert {p.stem.removeprefix("open_loop_") for p in figs} == FIGURES
    for p in figs:
        assert p.read_bytes()[:8] == PNG_MAGIC and p.stat().st_size > 10_000, p
    assert (out / "report.html").exists()


def test_human_readable_summary(capsys):
    assert main(["nominal", "--case", "nesc_two_stage", "--no-plots", "--set", "sim.dt_s=0.02"]) == 0
    text = capsys.readouterr().out
    for word in ("stage-1 burnout", "staging", "stage-2 burnout", "max dynamic pressure", "perigee", "apogee",
                 "inclination"):
        assert word in text, text


@pytest.mark.parametrize("pitch_deg", [-10.0, 5.0])
def test_a_lift_off_into_the_ground_is_a_named_failure(pitch_deg, capsys):
    """Pitched into the ground (or too flat to lift off at T/W 5.5): status 1, one line with cause, time and
    phase, instead of a trajectory through the planet."""
    rc = main(["nominal", "--case", "nesc_two_stage", "--no-plots", "--set", "sim.dt_s=0.02",
               "--set", f"open_loop.initial_pitch_deg={pitch_deg}"])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 1 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("symascent: failed: the vehicle hit the ground") and "in phase stage1" in lines[0]
    t = float(lines[0].split("t = ")[1].split(" s")[0])
    assert 0 < t < 2.0


BROKEN = {
    "missing event": lambda d: d["events"].pop("staging_s"),
    "missing perigee": lambda d: d["orbit"].pop("perigee_alt_m"),
    "string for a number": lambda d: d.__setitem__("max_qbar_pa", "394.7"),
    "NaN": lambda d: d["orbit"].__setitem__("apogee_alt_m", float("nan")),
    "negative time": lambda d: d["events"].__setitem__("end_s", -1.0),
    "unknown key": lambda d: d.__setitem__("burn_time_s", 1.0),
    "inclination beyond 180": lambda d: d["orbit"].__setitem__("inclination_deg", 181.0),
}


@pytest.mark.parametrize("what", BROKEN)
def test_schema_rejects_a_broken_summary(cli_run, what):
    d = copy.deepcopy(cli_run[0])
    BROKEN[what](d)
    with pytest.raises(jsonschema.ValidationError):
        schemas.validate("nominal_open_loop", d)
    with pytest.raises(jsonschema.ValidationError):
        schemas.validate("nominal", cli_run[0])           # not the lunar nominal's contract


@pytest.mark.parametrize("overrides", [
    {"planet.gravity": "j2", "planet.j2": 1.08262668e-3},
    {"planet.rotating": False},
    {"planet.atmosphere": "exponential"},
    {"planet.wind": "steady", "planet.wind_ned_mps": [0.0, 20.0, 0.0]},
    {"planet.wind": "profile", "planet.wind_profile_alt_m": [0.0, 10000.0],
     "planet.wind_profile_north_mps": [0.0, 30.0], "planet.wind_profile_east_mps": [0.0, 0.0]},
    {"planet.shape": "wgs84", "planet.radius_m": 6378137.0},
    {"planet.mu_m3ps2": 3.986e14},
    {"open_loop.initial_pitch_deg": 50.0},
    {"profile.azimuth_deg": 45.0},
    {"open_loop.inertia_rate": True},
    {"open_loop.initial_speed_mps": 3.0},
    {"open_loop.coast_s": 90.0},
], ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
def test_every_planet_model_choice_reaches_the_flight(overrides):
    """Each [planet] choice (and the lift-off keys) changes the flown orbit: none is silently ignored."""
    base, other = _fly(), _fly(**{k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()})
    assert other["orbit"]["apogee_alt_m"] != base["orbit"]["apogee_alt_m"], overrides
    if "profile.azimuth_deg" in overrides:
        assert other["orbit"]["inclination_deg"] > 1.0
    if overrides.get("planet.wind") == "profile":        # a north wind pushes an eastward flight off the equator
        assert other["orbit"]["inclination_deg"] > base["orbit"]["inclination_deg"]


def test_the_defaults_are_the_moon_of_the_lunar_cases():
    """The [planet] and vehicle defaults reproduce today's Moon: set explicitly, the scenario is the same."""
    explicit = {"planet.name": "moon", "planet.gravity": "point_mass", "planet.shape": "sphere",
                "planet.rotating": True, "planet.atmosphere": "none", "planet.wind": "none", "planet.j2": 0.0,
                "vehicle.kind": "lunar_single_stage", "vehicle.aero_tables": ""}
    for case in ("baseline", "high_cost", "low_cost"):
        assert config.load(case, explicit) == config.load(case)
    sc = config.load("baseline")
    assert (sc.planet.name, sc.planet.gravity, sc.planet.atmosphere) == ("moon", "point_mass", "none")
