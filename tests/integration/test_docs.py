"""Docs and help (issue 14 item 7): the generated scenario-key reference is current, the how-to's example
flies, docs point at nothing outside the repository, every command has a description, shown defaults
and an example, ``--version``, and the ratios to the seed's Table 7.7 only for the seed's own cases."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from symascent.cli.main import COMMAND_HELP, main
from symascent.config import keys

ROOT = Path(__file__).resolve().parents[2]
BOUNDS = {"altitude_m": 0.3, "speed_mps": 0.03, "fpa_deg": 0.007, "inclination_deg": 1e-4, "raan_deg": 1e-4}


def test_scenario_key_reference_is_current():
    committed = (ROOT / "docs" / "scenario-keys.md").read_text()
    assert committed == keys.render(), "regenerate: python3 -m symascent.config.keys > docs/scenario-keys.md"


def test_key_reference_covers_every_key_with_a_meaning():
    rows = keys.rows()
    assert len(rows) == len({r["key"] for r in rows}) >= 70
    assert all(r["meaning"] and r["range"] for r in rows)
    assert all("|" not in r["meaning"] + r["range"] for r in rows)        # Markdown table stays intact


def test_how_to_example_flies(tmp_path, capsys):
    text = (ROOT / "docs" / "how-to-new-vehicle.md").read_text()
    block = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    assert 'extends = "baseline"' in block and '"first_opportunity"' in block and '"in_plane"' in block
    f = tmp_path / "my_lander.toml"
    f.write_text(block)
    assert main(["nominal", "--json", "--case", str(f)]) == 0
    cap = capsys.readouterr()
    d = json.loads(cap.out)
    assert d["case"] == "my_lander" and cap.err == ""
    err = d["insertion_error"]
    assert all(abs(err[k]) <= BOUNDS[k] for k in BOUNDS), err
    assert main(["geometry", "--json", "--case", str(f)]) == 0
    g = json.loads(capsys.readouterr().out)
    assert abs(g["plane_offset_m"]) < 1e-3 and g["pass_direction"] == "northerly"


def test_docs_point_at_nothing_outside_the_repository():
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    bad = [f"{f.name}: {m.group(0)}" for f in files
           for m in re.finditer(r"reference/|design[- ]notes?\b|\bnotes §", f.read_text())]
    assert not bad, bad


@pytest.mark.parametrize("command", sorted(COMMAND_HELP))
def test_every_command_has_description_defaults_and_example(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert COMMAND_HELP[command][0][1:] in " ".join(out.split())
    assert "example:" in out and COMMAND_HELP[command][1].split()[1] in out
    if command not in ("report",):
        assert "(default: baseline)" in out
    assert not re.search(r"``|%%|:class:|:func:|\*\*", out), "raw markup in --help"


def test_top_level_help_and_version(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for c in COMMAND_HELP:
        assert c in out
    assert "``" not in out
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    from symascent import __version__
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"symascent {__version__}"


def test_seed_ratios_only_for_the_seed_cases():
    from symascent.cli.lincov import is_seed_case
    from symascent.config import scenario as config
    assert is_seed_case(config.load("baseline")) and is_seed_case(config.load("low_cost"))
    assert not is_seed_case(config.load("baseline", {"control.damping": 0.8}))
    assert not is_seed_case(config.load("baseline", {"meta.name": "mine"}))


def test_resume_rate_counts_only_computed_samples(capsys):
    """The runner reports the samples already on disk in its first progress call; the CLI's callback keeps
    that count (so samples/s is over the samples computed now) and draws the bar only when asked."""
    from symascent.cli.montecarlo import Progress, close_progress_line
    p = Progress(show=False)
    for done in (300, 350, 400, 500):
        p(done, 500, 0.0)
    assert p.resumed == 300
    q = Progress(show=True)
    q(0, 10, 0.0)
    q(5, 10, 0.0)
    close_progress_line()                                   # an error now starts on its own line
    err = capsys.readouterr().err
    assert err.endswith("\n") and err.count("\n") == 1 and q.resumed == 0
