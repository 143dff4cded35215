"""Nominal-trajectory figures (seed Figures 6.1–6.15) are written headless as real PNGs."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def nominal(baseline_cl, baseline_flight):
    return baseline_cl, baseline_flight


def test_nominal_figures_written(nominal, tmp_path):
    from symascent.plotting import nominal as plots
    cl, fl = nominal
    paths = plots.nominal_figures(cl, fl, tmp_path / "figs")
    assert len(paths) == 15
    numbers = sorted(int(p.name.split("_")[1]) for p in paths)
    assert numbers == list(range(1, 16))
    for p in paths:
        assert p.parent == tmp_path / "figs"
        assert p.suffix == ".png" and p.exists(), p
        assert p.stat().st_size > 10_000, p
        assert p.read_bytes()[:8] == PNG_MAGIC, p
    # headless: no pyplot figures left open (pyplot may have been imported by other tests)
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt
        assert plt.get_fignums() == []


PLOT_MODULES = sorted(f"symascent.plotting.{p.stem}" for p in
                      (Path(__file__).resolve().parents[2] / "symascent" / "plotting").glob("[!_]*.py"))


def test_plot_modules_found():
    assert PLOT_MODULES == [f"symascent.plotting.{m}" for m in
                            ("aided", "budget", "covariance", "delta3", "nominal", "open_loop", "sizing", "sweep",
                             "trajectory")]


@pytest.mark.parametrize("module", PLOT_MODULES)
def test_plots_never_imports_pyplot(module):
    """The plot modules draw on Figure + the Agg canvas only: no GUI backend can ever be selected."""
    code = (f"import sys, {module}, matplotlib; "
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'")
    root = Path(__file__).resolve().parents[2]
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    env["PYTHONPATH"] = os.pathsep.join([str(root)] + [p for p in [env.get("PYTHONPATH")] if p])
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root)
    assert res.returncode == 0, res.stderr


def test_histories_consistent(nominal):
    import numpy as np

    from symascent.plotting import nominal as plots
    cl, fl = nominal
    H = plots.nominal_histories(cl, fl)
    n = len(fl.step_index())
    assert H["t"].shape == (n,) and np.all(np.diff(H["t"]) > 0)
    assert H["t"][-1] == pytest.approx(fl.t_meco)
    for key in ("r_km", "v_mps", "att_deg", "att_cmd_deg", "w_dps", "w_cmd_dps", "J_kgm2", "m_acs_nm"):
        assert H[key].shape == (n, 3) and np.all(np.isfinite(H[key])), key
    assert H["downrange_km"][0] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(H["downrange_km"]) >= 0)
    tg = cl.scenario.target
    assert H["alt_km"][-1] == pytest.approx(tg.altitude_m / 1e3, abs=0.01)
    assert H["raan_deg"][-1] == pytest.approx(tg.raan_deg, abs=0.01)
    # the vehicle tracks its attitude command closely in the nominal flight
    assert np.max(np.abs(H["att_deg"] - H["att_cmd_deg"])[H["t"] > 20.0]) < 0.5
    assert [m for m, _, _ in plots.mode_spans(fl)] == ["vr", "po", "peg", "fc"]
