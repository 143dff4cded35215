"""CLI: the README Quickstart, nominal/lincov --json against the package schemas, bad input → exit 2 naming the key."""
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from symascent.cli.main import main
from symascent.io import schemas

ROOT = Path(__file__).resolve().parents[2]


def quickstart() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quickstart\s+```bash\n(.*?)```", text, re.S).group(1)
    return [line for line in block.strip().splitlines() if line.strip()]


def test_readme_quickstart_has_exactly_two_commands_and_ci_runs_the_test_one():
    cmds = quickstart()
    assert len(cmds) == 2
    assert "pytest" in cmds[1]
    assert cmds[1] in (ROOT / ".ci" / "run").read_text()


def test_readme_main_job_runs(tmp_path, capsys):
    install_and_run = quickstart()[0]
    job = install_and_run.split("&&")[1].strip()
    argv = shlex.split(job)
    assert argv[0] == "symascent"
    i = argv.index("--out")
    argv[i + 1] = str(tmp_path / "out")
    assert main(argv[1:]) == 0
    out = tmp_path / "out"
    assert (out / "nominal.npz").exists() and (out / "nominal.json").exists()
    meta = json.loads((out / "nominal.json").read_text())
    assert meta["scenario"]["meta"]["name"] == "baseline" and "git" in meta
    assert len(list((out / "figures").glob("*.png"))) >= 15


def test_console_script_entry_point_is_the_cli_main(tmp_path):
    """The Quickstart runs the installed ``symascent`` script: pyproject's entry point must name a callable
    (``symascent.cli`` is a package, so ``symascent.cli:main`` would import the submodule, not the function),
    and the script it generates must run."""
    import importlib
    import tomllib
    target = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]["symascent"]
    module, func = target.split(":")
    entry = getattr(importlib.import_module(module), func)
    assert callable(entry) and entry is main
    script = tmp_path / "symascent_script.py"      # what pip writes for a console script
    script.write_text(f"import sys\nfrom {module} import {func}\nsys.exit({func}())\n")
    run = subprocess.run([sys.executable, str(script), "--version"], capture_output=True, text=True, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "symascent" in run.stdout + run.stderr


def test_nominal_json_shape(capsys):
    assert main(["nominal", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    schemas.validate("nominal", d)
    assert d["case"] == "baseline" and d["wall_s"] > 0


@pytest.mark.parametrize("setting,key", [
    ("vehicle.wet_mass_kg=-1", "vehicle.wet_mass_kg"),
    ("vehicle.dry_mass_kg=7000", "vehicle.dry_mass_kg"),
    ("vehicle.thrust_n=0", "vehicle.thrust_n"),
    ("vehicle.thrust_n=9000", "vehicle.thrust_n"),
    ("errors.accelerometer.bias_ug=-5", "errors.accelerometer.bias_ug"),
    ("vehicle.colour=3", "vehicle.colour"),
    ("vehicle.isp_s=fast", "vehicle.isp_s"),
])
def test_bad_input_exits_2_naming_the_key(setting, key):
    r = subprocess.run([sys.executable, "-m", "symascent", "nominal", "--set", setting],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0]


def test_unknown_case_exits_2():
    r = subprocess.run([sys.executable, "-m", "symascent", "nominal", "--case", "no_such_case"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "no_such_case" in r.stderr


def test_lincov_json_through_the_cli(tmp_path, capsys):
    assert main(["lincov", "--json", "--out", str(tmp_path)]) == 0
    d = json.loads(capsys.readouterr().out)
    schemas.validate("lincov", d)
    assert d["case"] == "baseline"
    assert (tmp_path / "lincov.npz").exists() and (tmp_path / "lincov.json").exists()
