"""The --json contracts shipped in symascent/io/schemas (design notes §5): the schemas are valid JSON Schema,
they accept what the commands print (budget and size here; nominal, lincov in test_cli.py; montecarlo and
compare in test_cli_montecarlo.py), and they reject broken objects.  An optional cross-check against the
shared stdlib checker (../shared/tools/check_summary.py) runs only where that checkout exists."""
import copy
import json
import subprocess
import sys
import types

import jsonschema
import pytest

from symascent.cli.main import cmd_nominal, main
from symascent.config import scenario as config
from symascent.io import schemas


@pytest.fixture(scope="module")
def nominal_json():
    args = types.SimpleNamespace(out=None, no_plots=True, quiet=True, json=True)
    return json.loads(json.dumps(cmd_nominal(args, config.load("baseline"))))


@pytest.fixture(scope="module")
def lincov_json(lincov_case):
    return json.loads(json.dumps(lincov_case("baseline")[2]))


@pytest.mark.parametrize("kind", schemas.KINDS + ("common",))
def test_schemas_are_valid_json_schema_with_ids(kind):
    s = schemas.load_schema(kind)
    jsonschema.validators.validator_for(s).check_schema(s)
    assert s["$id"].endswith(f"/{kind}.json")
    with pytest.raises(ValueError, match="unknown schema 'nope'"):
        schemas.load_schema("nope")


def test_schemas_ship_as_package_data(repo_root):
    """Every schema file is listed in pyproject's package-data (an installed package must carry them)."""
    import fnmatch
    import tomllib
    cfg = tomllib.loads((repo_root / "pyproject.toml").read_text())
    patterns = cfg["tool"]["setuptools"]["package-data"]["symascent"]
    shipped = sorted(p.relative_to(repo_root / "symascent").as_posix()
                     for p in (repo_root / "symascent" / "io" / "schemas").glob("*.json"))
    assert shipped == sorted(f"io/schemas/{k}.json" for k in schemas.KINDS + ("common",))
    for f in shipped:
        assert any(fnmatch.fnmatch(f, pat) for pat in patterns), (f, patterns)
    assert "jsonschema" in " ".join(cfg["project"]["optional-dependencies"]["test"])


def test_schemas_name_every_key_of_the_design_notes():
    """The required keys written in the schemas are those of design notes §5 (a typo in a schema fails)."""
    c = schemas.load_schema("common")["$defs"]
    assert set(c["key_points"]["required"]) == {"t0", "t_po", "t_peg", "t_fc", "t_meco"}
    kp = c["key_point"]["properties"]
    assert set(kp["dispersion_3sigma"]["required"]) == {"position_m", "velocity_mps", "attitude_deg",
                                                         "angular_velocity_dps", "mass_kg"}
    assert set(kp["nav_error_3sigma"]["required"]) == {"position_m", "velocity_mps", "attitude_deg"}
    assert set(c["insertion_3sigma"]["required"]) == {"burn_time_s", "altitude_m", "speed_mps", "fpa_deg",
                                                      "inclination_deg", "raan_deg", "propellant_kg"}
    assert set(c["insertion"]["required"]) == {"altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg"}
    assert c["quad"]["minItems"] == c["quad"]["maxItems"] == 4


def test_lincov_summary_and_nominal_are_accepted(lincov_json, nominal_json):
    schemas.validate("lincov", lincov_json)
    schemas.validate("nominal", nominal_json)
    with pytest.raises(jsonschema.ValidationError):
        schemas.validate("montecarlo", lincov_json)        # no n_samples, method is 'lincov'


def _set(path, value):
    def f(d):
        *head, last = path
        for k in head:
            d = d[k]
        d[last] = value
    return f


def _del(path):
    def f(d):
        *head, last = path
        for k in head:
            d = d[k]
        del d[last]
    return f


KP = ("key_points", "t_fc", "dispersion_3sigma")
BROKEN = {
    "missing key point": _del(("key_points", "t_meco")),
    "missing insertion entry": _del(("insertion_3sigma", "raan_deg")),
    "three components, no rss": lambda d: d["key_points"]["t0"]["nav_error_3sigma"]["position_m"].pop(),
    "rss not the root-sum-square": lambda d: d["key_points"]["t_peg"]["dispersion_3sigma"]["velocity_mps"]
    .__setitem__(3, 2 * d["key_points"]["t_peg"]["dispersion_3sigma"]["velocity_mps"][3]),
    "negative 3σ": _set(KP + ("mass_kg",), -1.0),
    "string for a number": _set(("insertion_3sigma", "speed_mps"), "1.08"),
    "NaN": _set(("insertion_3sigma", "fpa_deg"), float("nan")),
    "infinity in an array": lambda d: d["key_points"]["t0"]["dispersion_3sigma"]["attitude_deg"].__setitem__(
        0, float("inf")),
    "wrong method": _set(("method",), "montecarlo"),
    "wall_s inside nominal": _set(("nominal", "wall_s"), 1.0),
    "misspelt insertion key": lambda d: d["nominal"]["insertion"].__setitem__(
        "altitude", d["nominal"]["insertion"].pop("altitude_m")),
    "case not a string": _set(("case",), 3),
}


@pytest.mark.parametrize("what", BROKEN)
def test_schema_rejects_a_broken_lincov_summary(lincov_json, what):
    d = copy.deepcopy(lincov_json)
    BROKEN[what](d)
    with pytest.raises(jsonschema.ValidationError):
        schemas.validate("lincov", d)


@pytest.mark.parametrize("what", ["burn_time_s", "wall_s", "insertion_error"])
def test_schema_rejects_a_nominal_without(nominal_json, what):
    d = copy.deepcopy(nominal_json)
    del d[what]
    with pytest.raises(jsonschema.ValidationError, match=what):
        schemas.validate("nominal", d)


def test_budget_cli_json(tmp_path, capsys):
    assert main(["budget", "--out", str(tmp_path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    schemas.validate("budget", d)
    assert d["case"] == "baseline" and "initial.mass" in d["groups"]
    assert (tmp_path / "budget_baseline.csv").exists() and (tmp_path / "budget_baseline.md").exists()
    assert len(list((tmp_path / "figures").glob("budget_*.png"))) == 2


def test_size_cli_json(repo_root, capsys):
    """Sizing with the LinCov verification only (~10 s with the budget cached; the N = 500 Monte Carlo
    verification is in tests/consistency/test_sizing.py, marked slow)."""
    req = repo_root / "studies" / "sizing" / "requirements.toml"
    assert main(["size", "--requirements", str(req), "--json", "--no-montecarlo"]) == 0
    d = json.loads(capsys.readouterr().out)
    schemas.validate("size", d)
    assert d["status"] == "Solve_Succeeded" and d["verification"]["montecarlo"] is None
    bad = copy.deepcopy(d)
    bad["requirements"][0]["active"] = "yes"
    with pytest.raises(jsonschema.ValidationError):
        schemas.validate("size", bad)


def test_agrees_with_the_shared_checker(repo_root, tmp_path, lincov_json, nominal_json):
    """Extra cross-check only: the package schemas are the contract the suite relies on."""
    checker = repo_root.parent / "shared" / "tools" / "check_summary.py"
    if not checker.exists():
        pytest.skip(f"shared checker not present at {checker} (outside this repository)")
    for kind, d in (("lincov", lincov_json), ("nominal", nominal_json)):
        f = tmp_path / f"{kind}.json"
        f.write_text(json.dumps(d))
        r = subprocess.run([sys.executable, str(checker), kind, str(f)], capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr
        bad = copy.deepcopy(d)
        del bad["insertion" if kind == "nominal" else "key_points"]
        f.write_text(json.dumps(bad))
        r = subprocess.run([sys.executable, str(checker), kind, str(f)], capture_output=True, text=True)
        assert r.returncode == 1, r.stdout
