"""Aided-navigation figures (issue 12 item 5): measurement times, P̂ against the true navigation errors ±3σ
(LinCov and Monte Carlo) and the residuals with their predicted 3σ, written headless as real PNGs by the
helper behind ``lincov --out`` and ``compare --out``; none for an unaided case."""
import sys

import numpy as np
import pytest

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
AIDED_FILES = {"aided_measurement_times.png", "aided_navigation_consistency.png", "aided_residuals.png"}


def _check(paths, outdir):
    assert {p.name for p in paths} == AIDED_FILES
    for p in paths:
        assert p.parent == outdir and p.stat().st_size > 10_000, p
        assert p.read_bytes()[:8] == PNG_MAGIC, p
    if "matplotlib.pyplot" in sys.modules:                  # plot functions never use pyplot's figures
        import matplotlib.pyplot as plt
        assert plt.get_fignums() == []


# the samples' own P̂: its Joseph kernels take minutes to compile once per structure (slow)
@pytest.mark.parametrize("filt", ["nominal", pytest.param("own", marks=pytest.mark.slow)])
def test_aided_figures_lincov_and_monte_carlo(lincov_case, tmp_path, filt):
    from symascent import montecarlo
    from symascent.cli.aided import aided_figures
    from symascent.closedloop import flight as simulate
    from symascent.closedloop.assembly import ClosedLoop
    from symascent.config import scenario as config
    from symascent.montecarlo.residuals import residual_histories
    cl, res, _ = lincov_case("baseline_aided")
    _check(aided_figures(cl, res, tmp_path / "lc"), tmp_path / "lc")
    sc = config.load("baseline_aided", {"sensors.monte_carlo_filter": filt})
    cl_mc = ClosedLoop(sc)
    data = montecarlo.run(sc, 4, 1, batch=4)
    fl = simulate.nominal(cl_mc)
    _check(aided_figures(cl, res, tmp_path / "mc", fl, data, 1, cl_mc), tmp_path / "mc")
    # the residuals drawn are those of the run's first samples: their gate decisions are the run's counts
    rh = residual_histories(cl_mc, fl, 1, 4)
    for name in ("star_tracker", "beacon"):
        acc = rh[name]["accepted"].sum(axis=0)
        np.testing.assert_array_equal(acc, data[f"measured_{name}"][:, 2])
    assert rh["beacon"]["t"][0] > 60.0          # no sample's filter used the beacon's first fixes (near the pad)


def test_no_aided_figures_for_an_unaided_case(lincov_case, tmp_path):
    from symascent.cli.aided import aided_figures
    cl, res, _ = lincov_case("baseline")
    assert aided_figures(cl, res, tmp_path) == [] and not any(tmp_path.iterdir())
