"""LinCov figures (seed Figures 7.5–7.14 and 7.35–7.39) are written headless as real PNGs."""
import sys

import numpy as np
import pytest

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
LC_FILES = {
    "lc_position_dispersion.png", "lc_position_nav.png",
    "lc_velocity_dispersion.png", "lc_velocity_nav.png",
    "lc_attitude_dispersion.png", "lc_attitude_dispersion_zoom.png", "lc_attitude_nav.png",
    "lc_angular_velocity_dispersion.png", "lc_angular_velocity_dispersion_zoom.png",
    "lc_mass_dispersion.png", "lc_outputs.png",
}
CASE_FILES = {f"cases_{s}.png" for s in ("position", "velocity", "attitude", "angular_velocity", "mass")}


@pytest.fixture(scope="module")
def results(lincov_case):
    return {case: lincov_case(case)[1] for case in ("baseline", "high_cost")}


def _check_pngs(paths, outdir, names):
    assert {p.name for p in paths} == names
    assert len(paths) == len(names)
    for p in paths:
        assert p.parent == outdir
        assert p.exists(), p
        assert p.stat().st_size > 10_000, p
        assert p.read_bytes()[:8] == PNG_MAGIC, p


def _no_pyplot_figures():
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt
        assert plt.get_fignums() == []


def test_lincov_figures_written(results, tmp_path):
    from symascent.plotting import covariance as plots_cov
    res = results["baseline"]
    outdir = tmp_path / "lc"
    paths = plots_cov.lincov_figures(res, outdir, case="baseline")
    _check_pngs(paths, outdir, LC_FILES)
    _no_pyplot_figures()


def test_lincov_figures_with_overlay(results, tmp_path):
    """A Monte-Carlo-like overlay on its own (coarser) time grid, with a NaN gap, is drawn too."""
    from symascent.plotting import covariance as plots_cov
    res = results["baseline"]
    sel = slice(None, None, 7)
    t = res.t[sel]
    gap = (t > res.nominal.t_fc - 1.0) & (t < res.nominal.t_fc + 0.5)

    def noisy(d):
        out = {}
        for k, v in d.items():
            if k == "P_meco":
                continue
            w = 1.05 * np.asarray(v)[sel].copy()
            w[gap] = np.nan
            out[k] = w
        return out

    overlay = {"t": t, "sigma_disp": noisy(res.sigma_disp), "sigma_nav": noisy(res.sigma_nav), "label": "MC"}
    outdir = tmp_path / "ov"
    paths = plots_cov.lincov_figures(res, outdir, label="LC", overlay=overlay)
    _check_pngs(paths, outdir, LC_FILES)
    _no_pyplot_figures()


def test_lincov_figures_without_filter_history(results, tmp_path):
    """An empty sigma_filter (no onboard filter covariance) just omits the dashed lines."""
    import dataclasses

    from symascent.plotting import covariance as plots_cov
    res = dataclasses.replace(results["baseline"], sigma_filter={})
    paths = plots_cov.lincov_figures(res, tmp_path / "nf")
    _check_pngs(paths, tmp_path / "nf", LC_FILES)


def test_case_comparison_figures_written(results, tmp_path):
    from symascent.plotting import covariance as plots_cov
    outdir = tmp_path / "cases"
    paths = plots_cov.case_comparison_figures(results, outdir)
    _check_pngs(paths, outdir, CASE_FILES)
    _no_pyplot_figures()


def test_case_ratio_is_the_error_scale(results):
    """Sanity of what the log-scale comparison shows: high cost is the baseline scaled by 0.1."""
    b, h = results["baseline"], results["high_cost"]
    assert np.allclose(h.sigma_disp["r_i"], 0.1 * b.sigma_disp["r_i"], rtol=1e-6, atol=1e-9)


