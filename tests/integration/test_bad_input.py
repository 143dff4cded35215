"""Bad-input corpus (issue 14): every case exits with status 2 and ONE line on stderr naming the key or
option at fault, and no traceback.  NaN and ±inf for every float key of the scenario (generated from the
config dataclasses), bad options of every command, and launch geometries that cannot work.  In-process
through ``symascent.cli.main.main`` (fast); a few through a subprocess to prove no traceback reaches the
user."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path
from typing import get_type_hints

import pytest

from symascent.cli.main import main
from symascent.config.scenario import Scenario, Vec3

ROOT = Path(__file__).resolve().parents[2]
REQ = str(ROOT / "studies" / "sizing" / "requirements.toml")


def float_keys() -> list[tuple[str, bool]]:
    """(dotted key, is a 3-vector) for every float field of the scenario dataclasses."""
    out = []

    def walk(cls, prefix):
        hints = get_type_hints(cls)
        for f in dataclasses.fields(cls):
            t = hints[f.name]
            if dataclasses.is_dataclass(t):
                walk(t, prefix + f.name + ".")
            elif t is float or t == Vec3:
                out.append((prefix + f.name, t == Vec3))

    walk(Scenario, "")
    return out


FLOAT_KEYS = float_keys()
#: commands that load the scenario first; the float keys rotate over them (with their required options)
COMMANDS = [["nominal"], ["lincov"], ["budget"], ["montecarlo", "-n", "2"], ["compare", "-n", "2"],
            ["geometry"], ["optimize-nominal"], ["size", "--requirements", REQ, "--no-montecarlo"],
            ["verify", "--requirements", REQ]]


def nonfinite_cases():
    cases = []
    for j, (key, vec) in enumerate(FLOAT_KEYS):
        for k, word in enumerate(("nan", "inf", "-inf")):
            if word == "-inf" and j % 3:            # -inf for a third of the keys is enough
                continue
            value = f"[{word}, 1.0, 1.0]" if vec else word
            cmd = COMMANDS[(j + k) % len(COMMANDS)]
            cases.append(pytest.param([*cmd, "--set", f"{key}={value}"], key, id=f"{key}={word}"))
    return cases


def run(argv, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:                       # argparse errors
        rc = exc.code
    cap = capsys.readouterr()
    return rc, cap.err


def assert_bad_input(rc, err, named):
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2, f"exit {rc}, stderr: {err}"
    assert len(lines) == 1, f"expected one line, got: {err}"
    assert named in lines[0], f"{named!r} not named in: {lines[0]}"
    assert lines[0].startswith("symascent: error: ")
    assert "Traceback" not in err


def test_every_float_key_is_in_the_corpus():
    assert len(FLOAT_KEYS) >= 60
    assert ("profile.peg_start_s", False) in FLOAT_KEYS and ("vehicle.inertia_wet_kgm2", True) in FLOAT_KEYS


@pytest.mark.parametrize("argv,named", nonfinite_cases())
def test_non_finite_value_is_bad_input(argv, named, capsys):
    rc, err = run(argv, capsys)
    assert_bad_input(rc, err, named)
    assert "finite" in err


#: a target plane that cannot contain the pad: a flight that cannot succeed, a named failure (status 1)
INFEASIBLE = [
    ["nominal", "--set", "target.inclination_deg=10"],        # 10° from 26° N
    ["lincov", "--set", "site.latitude_deg=40"],              # plane reaches 34.2°
    ["geometry", "--set", "site.latitude_deg=-35"],
    ["nominal", "--set", "target.inclination_deg=20", "--set", "site.latitude_deg=-21"],
]


@pytest.mark.parametrize("argv", INFEASIBLE, ids=[" ".join(a[1:]) for a in INFEASIBLE])
def test_target_plane_that_cannot_contain_the_pad_is_a_named_failure(argv, capsys):
    rc, err = run(argv, capsys)
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert rc == 1 and len(lines) == 1 and "Traceback" not in err
    assert "cannot contain the pad" in err and "t = 0.00 s" in err and "target.inclination_deg" in err


GEOMETRY = [
    (["nominal", "--set", "site.rotation_angle_deg=soon"], "site.rotation_angle_deg"),
    (["nominal", "--set", "profile.azimuth_deg=north"], "profile.azimuth_deg"),
    (["nominal", "--set", "profile.azimuth_deg=first_opportunity"], "profile.azimuth_deg"),
    (["geometry", "--set", "site.opportunity=westerly"], "site.opportunity"),
    (["nominal", "--set", "site.plane_tolerance_m=0"], "site.plane_tolerance_m"),
    (["nominal", "--set", "site.altitude_m=-2e6"], "site.altitude_m"),
    (["nominal", "--set", "site.latitude_deg=91"], "site.latitude_deg"),
    (["nominal", "--set", "control.damping=0"], "control.damping"),
    (["lincov", "--set", "control.damping=-0.5"], "control.damping"),
    (["nominal", "--set", "control.natural_freq_radps=0"], "control.natural_freq_radps"),
    (["montecarlo", "--set", "control.natural_freq_radps=-3"], "control.natural_freq_radps"),
]


@pytest.mark.parametrize("argv,named", GEOMETRY, ids=[" ".join(a[1:]) for a, _ in GEOMETRY])
def test_impossible_geometry_or_gains_are_bad_input(argv, named, capsys):
    rc, err = run(argv, capsys)
    assert_bad_input(rc, err, named)


NESC = ["--case", "nesc_two_stage"]
#: the [planet] section and the vehicle kinds (issue 11): unknown model names, an atmosphere on the Moon,
#: missing aero tables for an atmospheric vehicle, inconsistent model choices, an open-loop vehicle given to
#: a closed-loop command
PLANET = [
    (["nominal", "--set", "planet.name=mars"], "planet.name"),
    (["nominal", "--set", "planet.gravity=newton"], "planet.gravity"),
    (["lincov", "--set", "planet.shape=oblate"], "planet.shape"),
    (["nominal", "--set", "planet.atmosphere=jacchia"], "planet.atmosphere"),
    (["nominal", *NESC, "--set", "planet.wind=gusty"], "planet.wind"),
    (["nominal", "--set", "vehicle.kind=falcon"], "vehicle.kind"),
    (["nominal", "--set", "planet.atmosphere=us1976"], "planet.atmosphere"),              # the Moon has none
    (["budget", "--set", "planet.atmosphere=exponential"], "planet.atmosphere"),
    (["nominal", *NESC, "--set", "planet.name=moon"], "planet.atmosphere"),
    (["nominal", "--set", "planet.name=earth"], "planet.mu_m3ps2"),                  # with the Moon's constants
    (["nominal", *NESC, "--set", "planet.radius_m=1738e3"], "planet.radius_m"),
    (["nominal", *NESC, "--set", "planet.name=moon", "--set", "planet.atmosphere=none"], "planet.mu_m3ps2"),
    (["nominal", *NESC, "--set", "vehicle.kind=lunar_single_stage", "--set", 'vehicle.aero_tables=""'],
     "vehicle.aero_tables"),
    (["nominal", *NESC, "--set", 'vehicle.aero_tables=""'], "vehicle.aero_tables"),
    (["nominal", *NESC, "--set", "vehicle.aero_tables=no_such_tables.dml"], "vehicle.aero_tables"),
    (["nominal", *NESC, "--set", 'vehicle.propulsion_tables=""'], "vehicle.propulsion_tables"),
    (["nominal", *NESC, "--set", "vehicle.kind=lunar_single_stage"], "planet.atmosphere"),   # closed loop: no aero
    (["nominal", "--set", "planet.gravity=j2"], "planet.j2"),                         # J2 without its coefficient
    (["nominal", "--set", "planet.j2=-1e-3"], "planet.j2"),
    (["nominal", "--set", "planet.shape=wgs84"], "planet.shape"),                     # an Earth ellipsoid on the Moon
    (["nominal", *NESC, "--set", "planet.shape=wgs84"], "planet.radius_m"),
    (["nominal", *NESC, "--set", "planet.atmosphere=none", "--set", "planet.wind=steady"], "planet.wind"),
    (["nominal", *NESC, "--set", "planet.wind=profile"], "planet.wind_profile_alt_m"),
    (["nominal", *NESC, "--set", "planet.wind=profile", "--set", "planet.wind_profile_alt_m=[1000.0, 0.0]",
      "--set", "planet.wind_profile_north_mps=[0.0, 0.0]", "--set", "planet.wind_profile_east_mps=[0.0, 0.0]"],
     "planet.wind_profile_alt_m"),
    (["nominal", *NESC, "--set", "planet.wind=profile", "--set", "planet.wind_profile_alt_m=[0.0, 1000.0]",
      "--set", "planet.wind_profile_north_mps=[1.0]", "--set", "planet.wind_profile_east_mps=[0.0, 0.0]"],
     "planet.wind_profile_north_mps"),
    (["nominal", *NESC, "--set", "planet.wind_profile_east_mps=[0.0, nan]"], "planet.wind_profile_east_mps"),
    (["nominal", *NESC, "--set", 'planet.wind_profile_alt_m=["low"]'], "planet.wind_profile_alt_m"),
    (["nominal", "--set", "planet.rotating=1"], "planet.rotating"),
    (["nominal", *NESC, "--set", "open_loop.t_end_s=0"], "open_loop.t_end_s"),
    (["nominal", *NESC, "--no-plots", "--set", "open_loop.t_end_s=150"], "open_loop.t_end_s"),   # before burnout
    (["nominal", *NESC, "--set", "open_loop.initial_pitch_deg=95"], "open_loop.initial_pitch_deg"),
    (["nominal", *NESC, "--set", "open_loop.coast_s=-1"], "open_loop.coast_s"),
    (["nominal", "--set", "errors.atmosphere.wind_corr_alt_m=0"], "errors.atmosphere.wind_corr_alt_m"),
    (["lincov", "--set", "errors.atmosphere.density_rel=-0.1"], "errors.atmosphere.density_rel"),
    (["lincov", *NESC], "vehicle.kind"),
    (["montecarlo", "-n", "2", *NESC], "vehicle.kind"),
    (["geometry", *NESC], "vehicle.kind"),
]


@pytest.mark.parametrize("argv,named", PLANET, ids=[" ".join(a) for a, _ in PLANET])
def test_bad_planet_or_vehicle_models_are_bad_input(argv, named, capsys):
    rc, err = run(argv, capsys)
    assert_bad_input(rc, err, named)


@pytest.mark.parametrize("text", ["<notDaveML/>", "not xml at all <", None])
def test_a_table_file_that_is_not_the_dave_ml_model_is_bad_input(tmp_path, capsys, text):
    """Not XML, not DAVE-ML, or a real DAVE-ML file of the wrong model (the propulsion file as aero tables)."""
    f = tmp_path / "aero.dml"
    if text is None:
        from symascent.config.environment import table_path
        f = table_path("twostage_prop.dml")
    else:
        f.write_text(text)
    rc, err = run(["nominal", *NESC, "--no-plots", "--set", f"vehicle.aero_tables={f}"], capsys)
    assert_bad_input(rc, err, "vehicle.aero_tables")


def test_impossible_inclination_names_the_site_latitude(capsys):
    rc, err = run(["nominal", "--set", "target.inclination_deg=10"], capsys)
    assert rc == 1 and "site.latitude_deg = 26" in err


def options_cases(tmp: Path):
    afile = tmp / "a_file"
    afile.write_text("x")
    return [
        (["nominal", "--out", str(afile)], "--out"),                        # a file, not a directory
        (["lincov", "--out", str(afile / "sub")], "--out"),                 # cannot be created
        (["budget", "--out", "/proc/symascent_out"], "--out"),
        (["montecarlo", "-n", "2", "--out", str(afile)], "--out"),
        (["size", "--requirements", REQ, "--out", str(afile)], "--out"),
        (["verify", "--requirements", REQ, "--out", str(afile)], "--out"),
        (["optimize-nominal", "--out", str(afile)], "--out"),
        (["montecarlo", "--seed", "-1"], "--seed"),
        (["montecarlo", "--rerun", "-1"], "--rerun"),
        (["montecarlo", "--rerun", "x"], "--rerun"),
        (["compare", "--seed", "-1"], "--seed"),
        (["montecarlo", "-n", "0"], "--samples"),
        (["compare", "-n", "abc"], "--samples"),
        (["montecarlo", "--batch", "0"], "--batch"),
        (["montecarlo", "--workers", "0"], "--workers"),
        (["montecarlo", "--until-ci", "-1"], "--until-ci"),
        (["montecarlo", "--until-ci", "nan"], "--until-ci"),
        (["montecarlo", "--max-n", "0"], "--max-n"),
        (["montecarlo", "--resume"], "--resume"),
        (["size", "--requirements", REQ, "-n", "0"], "--samples"),           # was: silently N = 500
        (["size", "--requirements", REQ, "-n", "1"], "--samples"),
        (["size", "--requirements", REQ, "--seed", "-1"], "--seed"),
        (["size"], "--requirements"),
        (["size", "--requirements", str(tmp / "none.toml")], "--requirements"),
        (["verify", "--requirements", REQ, "-n", "0"], "--samples"),
        (["verify", "--requirements", REQ, "--seed", "-2"], "--seed"),
        (["verify", "--requirements", REQ, "--max-n", "0"], "--max-n"),
        (["verify"], "--requirements"),
        (["geometry", "--bogus"], "--bogus"),
        (["geometry", "--out", "x"], "--out"),                              # geometry writes nothing
        (["nominal", "--case", "no_such_case"], "no_such_case"),
        (["lincov", "--case", str(tmp / "missing.toml")], "case"),
        (["nominal", "--set", "novalue"], "--set"),
        (["nominal", "--set", "=3"], "--set"),
        (["nominal", "--set", "vehicle..thrust_n=1"], "--set"),
        (["nominal", "--set", "vehicle.colour=red"], "vehicle.colour"),
        (["nominal", "--set", "guidance.cold_start_passes=2.5"], "guidance.cold_start_passes"),
        (["nolincov"], "nolincov"),
        (["report", str(tmp / "no_dir")], "report"),
        (["sweep", "--set", "errors.scale=1,2", "--out", str(afile)], "--out"),
        (["sweep", "--set", "vehicle.colour=red,blue"], "vehicle.colour"),
        (["sweep", "--set", "errors.scale=1,2", "--seed", "-1"], "--seed"),
        (["sweep"], "--set"),
    ]


def test_bad_options_of_every_command(tmp_path, capsys):
    cases = options_cases(tmp_path)
    assert {a[0] for a, _ in cases} >= {"nominal", "lincov", "budget", "montecarlo", "compare", "size", "verify",
                                       "optimize-nominal", "geometry", "report", "sweep"}
    bad = []
    for argv, named in cases:
        rc, err = run(argv, capsys)
        try:
            assert_bad_input(rc, err, named)
        except AssertionError as exc:
            bad.append(f"{argv}: {exc}")
    assert not bad, "\n".join(bad)


def test_bad_scenario_file(tmp_path, capsys):
    f = tmp_path / "broken.toml"
    f.write_text('extends = "baseline"\n[site]\nlatitude_deg = nan\n')
    rc, err = run(["nominal", "--case", str(f)], capsys)
    assert_bad_input(rc, err, "site.latitude_deg")
    f.write_text("this is = = not toml")
    rc, err = run(["nominal", "--case", str(f)], capsys)
    assert_bad_input(rc, err, "case")


def corpus_size(tmp_path) -> int:
    return (len(nonfinite_cases()) + len(GEOMETRY) + len(PLANET) + 3 + len(options_cases(tmp_path)) + 2)


def test_corpus_has_at_least_50_cases(tmp_path):
    assert corpus_size(tmp_path) >= 50


@pytest.mark.parametrize("argv,named", [
    (["nominal", "--set", "profile.peg_start_s=nan"], "profile.peg_start_s"),      # was a ValueError traceback
    (["nominal", "--set", "profile.peg_start_s=inf"], "profile.peg_start_s"),      # was an OverflowError
    (["montecarlo", "--seed", "-1"], "--seed"),
    (["lincov", "--out", "/proc/symascent_out"], "--out"),
])
def test_no_traceback_reaches_the_user(argv, named):
    r = subprocess.run([sys.executable, "-m", "symascent", *argv], capture_output=True, text=True, cwd=ROOT)
    assert_bad_input(r.returncode, r.stderr, named)
    assert r.stdout == ""


def test_off_plane_geometry_warns_in_one_line(capsys):
    rc, err = run(["geometry", "--set", "site.latitude_deg=10"], capsys)
    assert rc == 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("symascent: warning:") and "site.plane_tolerance_m" in lines[0]
    rc, err = run(["geometry", "--quiet", "--set", "site.latitude_deg=10"], capsys)
    assert rc == 0 and err == ""
