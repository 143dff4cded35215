"""symascent sweep (issue 15): a grid point equals a separate ``symascent lincov --set`` of that point, the
budget's top contributors agree with the LinCov 3σ, the files / figures / report / --json schema, bad axes
exit 2 naming the key, failed points are marked, the report renders in headless Chromium.  A 2-point sweep
of the slosh frequency, a value that enters the compiled maps as their parameter input: no kernel is
compiled after the first point.  ``slow``: a local Dask cluster and local processes give the serial
numbers; the Monte Carlo variant equals montecarlo --set runs."""
import csv
import json

import numpy as np
import pytest

from symascent.analysis import sweep
from symascent.cli.main import main
from symascent.io import schemas

KEY = "errors.slosh.frequency_radps"
VALUES = ("1.86", "2.8")           # ±20 % about the baseline's 2.33 rad/s: a value inside the compiled maps


def run_cli(capsys, argv):
    capsys.readouterr()
    rc = main(argv)
    return rc, capsys.readouterr()


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    import contextlib
    import io
    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        rc = main(["sweep", "--set", f"{KEY}={','.join(VALUES)}", "--json", "--out", str(out)])
    assert rc == 0, err.getvalue()
    return out, json.loads(buf.getvalue())


def test_a_grid_point_equals_a_separate_lincov_run_of_that_point(serial, capsys):
    _, d = serial
    rc, cap = run_cli(capsys, ["lincov", "--set", f"{KEY}={VALUES[1]}", "--json"])
    assert rc == 0, cap.err
    lc = json.loads(cap.out)
    p = d["points"][1]
    assert p["values"] == {KEY: float(VALUES[1])}
    assert p["insertion_3sigma"] == lc["insertion_3sigma"]
    assert p["key_points"] == lc["key_points"]
    a, b = d["points"]                        # the swept value changes the answer (the test is not vacuous)
    assert a["key_points"] != b["key_points"]
    assert b["compiled_kernels"] == 0         # no kernel compiled after the first point


def test_top_contributors_are_the_exact_budget_of_the_lincov_3sigma(serial):
    _, d = serial
    for p in d["points"]:
        for q, total in p["insertion_3sigma"].items():
            top = p["top_contributors"][f"insertion_3sigma.{q}"]
            assert len(top) == 3
            f = [c["variance_fraction"] for c in top]
            assert f == sorted(f, reverse=True) and 0 < sum(f) <= 1 + 1e-12
            for c in top:       # contribution² / total² is the variance fraction; totals are LinCov's 3σ
                assert (c["contribution_3sigma"] / total) ** 2 == pytest.approx(c["variance_fraction"], rel=1e-6)
        kp = p["top_contributors"]["key_points.t_meco.dispersion_3sigma.position_m.rss"]
        tot = p["key_points"]["t_meco"]["dispersion_3sigma"]["position_m"][3]
        assert sum((c["contribution_3sigma"] / tot) ** 2 for c in kp) <= 1 + 1e-9


def test_files_figures_report_and_json_schema(serial):
    out, d = serial
    schemas.validate("sweep", d)
    assert d["n_points"] == 2 and d["axes"] == [{"key": KEY, "values": [float(v) for v in VALUES]}]
    for name in ("sweep.json", "sweep.npz", "sweep_table.csv", "sweep_table.json", "sweep_budget.csv", "sweep.md",
                 "report.html"):
        assert (out / name).stat().st_size > 0, name
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figs == sorted(f"sweep_{k}_{KEY}.png" for k in ("insertion", "key_points", "budget"))
    with open(out / "sweep_table.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r[KEY]) for r in rows] == [float(v) for v in VALUES]
    for r, p in zip(rows, d["points"]):
        assert float(r["insertion_3sigma.altitude_m"]) == pytest.approx(p["insertion_3sigma"]["altitude_m"], rel=1e-8)
        assert float(r["key_points.t_fc.nav_error_3sigma.attitude_deg.rss"]) == pytest.approx(
            p["key_points"]["t_fc"]["nav_error_3sigma"]["attitude_deg"][3], rel=1e-8)
    with np.load(out / "sweep.npz", allow_pickle=False) as z:
        ins = z["insertion_3sigma"]
        np.testing.assert_array_equal(z["axis0_value"], [float(v) for v in VALUES])
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["kind"] == "sweep" and meta["git"] and meta["columns"]["insertion_3sigma"][1] == "altitude_m"
    assert ins[1, 1] == d["points"][1]["insertion_3sigma"]["altitude_m"]
    md = (out / "sweep.md").read_text()
    assert "## Error budget: top contributors" in md and md.count("\n| 1 |") >= 2
    html = (out / "report.html").read_text()
    assert "sweep.md" in html and html.count("<img") == 3
    broken = json.loads(json.dumps(d))
    broken["points"][0]["insertion_3sigma"].pop("altitude_m")
    import jsonschema
    with pytest.raises(jsonschema.ValidationError):
        schemas.validate("sweep", broken)


def test_a_failed_point_is_marked_and_the_others_fly(tmp_path, capsys, lincov_case):
    """sim.t_max_s = 50 s ends the nominal before MECO (a physical failure, 1 s): that point is marked failed
    with its reason, the baseline point (600 s, the case's own value) equals the baseline LinCov; exit 0.
    Every point failed: exit 1."""
    rc, cap = run_cli(capsys, ["sweep", "--set", "sim.t_max_s=50,600", "--json", "--out", str(tmp_path)])
    assert rc == 0, cap.err
    d = json.loads(cap.out)
    schemas.validate("sweep", d)
    bad, ok = d["points"]
    assert d["n_failed"] == 1 and "sim.t_max_s" in bad["failed"] and bad["insertion_3sigma"] is None
    assert ok["failed"] is None and ok["insertion_3sigma"] == lincov_case("baseline")[2]["insertion_3sigma"]
    assert "1 of 2 grid point(s) failed" in cap.err
    with open(tmp_path / "sweep_table.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0]["insertion_3sigma.altitude_m"] == "" and "sim.t_max_s" in rows[0]["failed"]
    assert float(rows[1]["insertion_3sigma.altitude_m"]) > 0 and rows[1]["failed"] == ""
    assert "point 0 failed" in (tmp_path / "report.html").read_text()
    rc, cap = run_cli(capsys, ["sweep", "--set", "sim.t_max_s=50,60", "--json"])
    assert rc == 1 and json.loads(cap.out)["n_failed"] == 2 and "every grid point failed" in cap.err


def _chromium():
    import shutil
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.mark.skipif(_chromium() is None, reason="chromium not installed (apt-get install chromium)")
def test_sweep_report_renders_in_headless_chromium(serial):
    """Every figure of the sweep's report.html decodes in a real browser, no script error; the screenshot
    is written beside the report (sweep_report.png)."""
    import re
    import subprocess
    out, _ = serial
    html = out / "report.html"
    base = [_chromium(), "--headless", "--disable-gpu", "--no-sandbox", "--window-size=1200,3000",
            f"--user-data-dir={out / '.chromium'}"]
    shot = out / "sweep_report.png"
    subprocess.run(base + [f"--screenshot={shot}", html.resolve().as_uri()], capture_output=True, timeout=180)
    assert shot.exists() and shot.stat().st_size > 10_000
    r = subprocess.run(base + ["--dump-dom", html.resolve().as_uri()], capture_output=True, text=True, timeout=180)
    body = re.search(r"<body([^>]*)>", r.stdout)
    assert body, r.stderr[-2000:]
    attrs = dict(re.findall(r'data-([a-z-]+)="([^"]*)"', body.group(1)))
    assert attrs["images-ok"] == "3/3" and attrs["errors"] == "0"


@pytest.mark.parametrize("argv,named", [
    (["--set", "control.no_such_key=1,2"], "control.no_such_key"),
    (["--set", "control.natural_freq_radps=4,fast"], "control.natural_freq_radps"),
    (["--set", "control.natural_freq_radps=-1,4"], "control.natural_freq_radps"),
    (["--set", "control.damping="], "control.damping"),
    (["--set", "control.damping=0.7,,0.8"], "control.damping"),
    (["--set", "control.damping=0.7,0.7"], "control.damping"),
    (["--set", "control.damping=0.7", "--set", "control.damping=0.8"], "control.damping"),
    (["--set", "control.damping"], "control.damping"),
    (["--set", "vehicle.dry_mass_kg=2000,4000", "--set", "vehicle.wet_mass_kg=3500"], "vehicle.dry_mass_kg"),
])
def test_bad_axes_exit_2_naming_the_key_before_any_work(argv, named, capsys, tmp_path):
    rc, cap = run_cli(capsys, ["sweep", *argv, "--out", str(tmp_path / "o")])
    assert rc == 2, cap
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and named in lines[0] and "Traceback" not in cap.err, cap.err
    assert not (tmp_path / "o" / "sweep.json").exists()


def test_bad_options_exit_2(capsys):
    for argv in (["sweep"], ["sweep", "--set", f"{KEY}=0.1", "-n", "1"], ["sweep", "--set", f"{KEY}=0.1", "-n", "x"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and ("--set" in err[0] or "-n" in err[0]), err


def test_scheduler_without_dask_exits_2_before_any_point(monkeypatch, capsys):
    import sys
    monkeypatch.setitem(sys.modules, "dask.distributed", None)          # as if the extra were not installed
    rc, cap = run_cli(capsys, ["sweep", "--set", f"{KEY}=1.86,2.8", "--scheduler", "local", "--quiet"])
    assert rc == 2 and cap.err.strip().startswith("symascent: error: --scheduler: Dask is not installed"), cap.err
    assert len(cap.err.strip().splitlines()) == 1


def test_axis_parsing():
    assert sweep.parse_axis("a.b=1,2.5,x") == ("a.b", [1, 2.5, "x"])
    assert sweep.parse_axis('a.b=[1,2,3], [4,5,6]') == ("a.b", [[1, 2, 3], [4, 5, 6]])
    assert sweep.parse_axis('a.b="p,q",r') == ("a.b", ["p,q", "r"])
    pts, _ = sweep.grid_points("baseline", [("control.damping", [0.6, 0.7]), ("control.natural_freq_radps", [3, 4, 5])])
    assert [o for o, _ in pts] == [{"control.damping": d, "control.natural_freq_radps": w}
                                   for d in (0.6, 0.7) for w in (3, 4, 5)]
    assert all(sc.control.damping == o["control.damping"] for o, sc in pts)


def test_compile_counter_reads_the_compile_announcements():
    import logging

    from symascent.io.compile import log
    level = log.level
    with sweep.count_compiles() as c:
        log.info("symascent: compiling %d kernel(s) to C (%s) in %s ...", 4, "step_jac", "/cache")
        log.info("symascent: compiled %d kernel(s) in %.1f s", 4, 9.0)          # the end: not counted again
        log.info("symascent: compiling %d kernel(s) to C (%s) in %s ...", 1, "event", "/cache")
    assert c.kernels == 5 and log.level == level and c not in log.handlers
    log.setLevel(logging.WARNING)
    try:
        with sweep.count_compiles() as c:       # counted even when the CLI runs --quiet
            log.info("symascent: compiling %d kernel(s) to C (%s) in %s ...", 2, "x", "/cache")
        assert c.kernels == 2 and log.level == logging.WARNING
    finally:
        log.setLevel(level)


@pytest.mark.slow      # 18 s on an idle 2-core machine, ~60 s when shared; dask_client is in the default suite
def test_dask_and_local_processes_give_the_serial_numbers(serial):
    pytest.importorskip("dask.distributed", reason="Dask is the optional 'distributed' extra")
    _, d = serial
    for scheduler in ("local", None):          # a Dask cluster, then local processes (--workers without it)
        res = sweep.run("baseline", [(KEY, [float(v) for v in VALUES])], scheduler=scheduler, workers=2)
        assert res.scheduler == scheduler and len(res.points) == 2
        for a, b in zip(d["points"], json.loads(json.dumps(res.to_json()))["points"]):
            for k in ("values", "insertion_3sigma", "key_points", "top_contributors"):
                assert a[k] == b[k], (scheduler, k)


@pytest.mark.slow
def test_sweep_with_a_small_monte_carlo_equals_montecarlo_runs(tmp_path, capsys):
    rc, cap = run_cli(capsys, ["sweep", "--set", "errors.slosh.frequency_radps=1.86,2.8", "-n", "4", "--batch", "2",
                               "--seed", "5", "--json", "--out", str(tmp_path)])
    assert rc == 0, cap.err
    d = json.loads(cap.out)
    schemas.validate("sweep", d)
    assert d["method"] == "lincov+montecarlo" and d["montecarlo_samples"] == 4
    rc, cap = run_cli(capsys, ["montecarlo", "-n", "4", "--batch", "2", "--seed", "5", "--set",
                               "errors.slosh.frequency_radps=2.8", "--json"])
    assert rc == 0, cap.err
    mc = json.loads(cap.out)
    p = d["points"][1]["montecarlo"]
    assert p["n_samples"] == 4 and p["insertion_3sigma"] == mc["insertion_3sigma"]
    assert d["points"][0]["montecarlo"]["insertion_3sigma"] != p["insertion_3sigma"]
    assert "montecarlo.insertion_3sigma.altitude_m" in (tmp_path / "sweep_table.csv").read_text()
