"""report.html: one self-contained file (no external references), the run's metadata, warnings and
figures; rendered in a real headless Chromium (every image decoded, no script errors)."""
import base64
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from symascent import config
from symascent.cli.main import main
from symascent.io import report, results

SC = config.load("baseline")


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def render(html: Path, shot: Path | None = None) -> dict:
    """Load html in headless Chromium; returns the body's data attributes after the load event."""
    exe = chromium()
    base = [exe, "--headless", "--disable-gpu", "--no-sandbox", "--window-size=1200,3000",
            f"--user-data-dir={html.parent / '.chromium'}"]
    if shot is not None:
        subprocess.run(base + [f"--screenshot={shot}", html.resolve().as_uri()], capture_output=True, timeout=180,
                       check=False)
        assert shot.exists() and shot.stat().st_size > 10_000
    r = subprocess.run(base + ["--dump-dom", html.resolve().as_uri()], capture_output=True, text=True, timeout=180,
                       check=False)
    body = re.search(r"<body([^>]*)>", r.stdout)
    assert body, r.stderr[-2000:]
    return dict(re.findall(r'data-([a-z-]+)="([^"]*)"', body.group(1)))


def png(path: Path, seed: int):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(3, 2))
    FigureCanvasAgg(fig)
    fig.add_subplot().plot(np.random.default_rng(seed).standard_normal(20))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def fake_run(d: Path, kind: str, alt: float, failed=()) -> Path:
    summ = {"case": "baseline", "n_samples": 10, "insertion_3sigma": {"altitude_m": alt, "speed_mps": 1.2},
            "key_points": {"t_meco": {"dispersion_3sigma": {"position_m": [1.0, 2.0, 3.0, 3.74], "mass_kg": 4.0},
                                      "nav_error_3sigma": {"position_m": [1.0, 1.0, 1.0, 1.73]}}}}
    results.save(d, kind, {"x": np.arange(3)}, results.metadata(SC, kind, summary=summ, seed=7,
                                                                   failed=list(failed), timing={"total_s": 1.5}))
    for i in range(3):
        png(d / "figures" / f"fig_{i}.png", i)
    return d


def test_report_is_self_contained_and_shows_metadata_warnings_and_figures(tmp_path):
    d = fake_run(tmp_path / "run", "montecarlo", 413.25, failed=[{"index": 3, "reason": "non-finite state"}])
    p = report.write_report(d)
    text = p.read_text()
    assert p == d / "report.html"
    assert not re.search(r'(src|href)="(?!data:)', text)          # nothing fetched from outside
    assert text.count('src="data:image/png;base64,') == 3
    b64 = re.search(r'src="data:image/png;base64,([^"]+)"', text).group(1)
    assert base64.b64decode(b64) == (d / "figures" / "fig_0.png").read_bytes()
    assert results.git_hash() in text and "413.25" in text and "montecarlo" in text
    assert "1 sample(s) failed" in text and "non-finite state" in text
    assert "vehicle.wet_mass_kg" in text                          # the scenario as run


def test_comparison_puts_runs_side_by_side_with_scenario_differences(tmp_path):
    a = fake_run(tmp_path / "a", "lincov", 413.0)
    b = tmp_path / "b"
    results.save(b, "lincov", {"x": np.arange(2)},
                 results.metadata(SC.replace(**{"control.damping": 0.5}), "lincov",
                                  summary={"insertion_3sigma": {"altitude_m": 999.5}}))
    assert main(["report", str(a), str(b), "--out", str(tmp_path / "cmp.html")]) == 0
    text = (tmp_path / "cmp.html").read_text()
    assert "999.5" in text and "413" in text and "control.damping" in text
    assert main(["report", str(tmp_path / "missing")]) == 2


@pytest.mark.skipif(chromium() is None, reason="chromium not installed (apt-get install chromium)")
def test_synthetic_report_renders_in_headless_chromium(tmp_path):
    d = fake_run(tmp_path / "run", "lincov", 400.0)
    p = report.write_report(d)
    attrs = render(p, tmp_path / "shot.png")
    assert attrs["images-ok"] == "3/3" and attrs["errors"] == "0"
    # a broken image is caught: the check can fail
    p.write_text(p.read_text().replace("data:image/png;base64,", "data:image/png;base64,AAAA", 1))
    assert render(p)["images-ok"] == "2/3"


@pytest.mark.slow
@pytest.mark.skipif(chromium() is None, reason="chromium not installed (apt-get install chromium)")
def test_lincov_report_renders_in_headless_chromium(tmp_path):
    out = tmp_path / "lc"
    assert main(["lincov", "--out", str(out), "--quiet"]) == 0
    p = out / "report.html"
    n = len(list((out / "figures").glob("*.png")))
    assert n >= 5 and p.exists()
    meta = json.loads((out / "lincov.json").read_text())
    text = p.read_text()
    assert f"{meta['summary']['insertion_3sigma']['altitude_m']:.6g}" in text
    attrs = render(p, tmp_path / "lincov_report.png")
    assert attrs["images-ok"] == f"{n}/{n}" and attrs["errors"] == "0"
    if os.environ.get("SYMASCENT_REPORT_SHOT"):                  # keep the screenshot for a human look
        shutil.copy(tmp_path / "lincov_report.png", os.environ["SYMASCENT_REPORT_SHOT"])


@pytest.mark.slow
@pytest.mark.skipif(chromium() is None, reason="chromium not installed (apt-get install chromium)")
def test_compare_report_renders_in_headless_chromium(tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", "-n", "12", "--batch", "6", "--out", str(out), "--quiet"]) == 0
    n = len(list((out / "figures").glob("*.png")))
    text = (out / "report.html").read_text()
    assert n >= 5 and "compare_baseline.md" in text and "% Diff." in text
    attrs = render(out / "report.html", tmp_path / "compare_report.png")
    assert attrs["images-ok"] == f"{n}/{n}" and attrs["errors"] == "0"
