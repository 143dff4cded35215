"""Exact design sensitivities of the error budget (issue 5 item 4): the budget at the scenario's design equals
the LinCov budget, and the AD derivative of every insertion 3σ with respect to the ACS natural frequency and
the fine-count duration matches central finite differences (acceptance: 1e-4 relative)."""
import numpy as np
import pytest

from symascent.closedloop.assembly import ClosedLoop
from symascent.config import scenario as config
from symascent.config.scenario import ConfigError
from symascent.design import sizing
from symascent.design.budget_cache import compute_budget
from symascent.design.catalogue import load_catalogue
from symascent.design.requirements import load_requirements
from symascent.design.sizing_design import DesignModel
from symascent.design.sizing_result import size
from symascent.design.verification import sized_scenario, verify_lincov
from symascent.lincov import budget
from symascent.lincov.design_sens import DesignSensitivity, supported_outputs


@pytest.fixture(scope="module")
def sens():
    sc = config.load("baseline")
    ds = DesignSensitivity(sc, design=("omega_acs_radps", "t_fc_s"))
    return sc, ds, ds.evaluate()


def test_budget_at_the_scenario_design_is_the_lincov_budget(sens):
    sc, ds, r = sens
    bt = budget.variance_contributions(ClosedLoop(sc))
    names, groups, V = bt.names, bt.groups, bt.V
    assert groups == r.groups
    ref = V[[names.index(n) for n in r.names]]
    rel = np.abs(r.V - ref).max(axis=1) / ref.sum(axis=1)
    assert rel.max() < 1e-10, dict(zip(r.names, rel))


@pytest.mark.parametrize("var,rel_step", [("omega_acs_radps", 1e-3), ("t_fc_s", 1e-4)])
def test_ad_derivative_matches_central_differences(sens, var, rel_step):
    _, ds, r = sens
    p = ds.design.index(var)
    g = r.d_three_sigma()[:, p]
    h = rel_step * r.d[p]
    e = np.zeros(len(r.d))
    e[p] = h
    fd = (ds.evaluate(r.d + e, derivatives=False).three_sigma()
          - ds.evaluate(r.d - e, derivatives=False).three_sigma()) / (2 * h)
    worst = 0.0
    for i, n in enumerate(r.names):
        if not n.startswith("insertion"):
            continue
        if abs(fd[i]) < 1e-12 * max(r.three_sigma()[i], 1e-300):   # 3σ independent of this variable
            assert abs(g[i]) < 1e-9 * r.three_sigma()[i], (n, g[i])
            continue
        err = abs(g[i] / fd[i] - 1)
        worst = max(worst, err)
        assert err < 1e-4, (var, n, g[i], fd[i])
    print(f"{var}: worst relative AD-vs-FD difference over the insertion 3σ: {worst:.2e}")


def test_unsupported_output_and_variable_are_named():
    sc = config.load("baseline")
    with pytest.raises(ConfigError, match="key_points.t_fc"):
        DesignSensitivity(sc, outputs=["key_points.t_fc.dispersion_3sigma.position_m.rss"])
    with pytest.raises(ConfigError, match="'gain'"):
        DesignSensitivity(sc, design=("gain",))
    assert "insertion_3sigma.speed_mps" in supported_outputs()


def _req(tmp_path, body):
    p = tmp_path / "req.toml"
    p.write_text('[requirements]\n"insertion_3sigma.speed_mps" = 1.0\n' + body)
    return p


@pytest.mark.parametrize("body,named", [
    ("[design_variables.gain]\nmin = 1.0\nmax = 2.0\n", "design_variables.gain"),
    ("[design_variables.zeta_acs]\nmin = 0.9\nmax = 0.5\n", "design_variables.zeta_acs"),
    ("[design_variables.zeta_acs]\nmin = 0.5\n", "design_variables.zeta_acs"),
    ("[design_variables.zeta_acs]\nmin = 0.5\nmax = 1.0\n[design]\n\"control.damping\" = 0.7\n",
     "design_variables.zeta_acs"),
])
def test_bad_design_variables_are_named(tmp_path, body, named):
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        load_requirements(_req(tmp_path, body))


def test_start_outside_the_bounds_is_refused(tmp_path):
    reqs = load_requirements(_req(tmp_path, "[design_variables.omega_acs_radps]\nmin = 4.0\nmax = 5.0\n"))
    cat = load_catalogue(reqs.catalogue)
    with pytest.raises(ConfigError, match="omega_acs_radps.*outside"):
        DesignModel(config.load("baseline"), cat, reqs.limits, reqs.variables)


@pytest.mark.slow
def test_sizing_with_acs_design_variables_within_300_s():
    """Issue 5 acceptance: sizing with the ACS natural frequency and damping as Ipopt variables ≤ 300 s with
    kernels cached, every requirement met by a fresh LinCov at the chosen grades and design.  ~2.5 min."""
    import time
    from pathlib import Path
    req = Path(__file__).resolve().parents[2] / "studies" / "sizing" / "requirements_design.toml"
    reqs = load_requirements(req)
    cat = load_catalogue(reqs.catalogue)
    sc0 = config.load("baseline")
    DesignSensitivity(sc0, design=tuple(reqs.variables), outputs=list(reqs.limits))._kernels   # compile/cache
    t0 = time.perf_counter()
    sc, _, _, sol = size(sc0, reqs, cat)
    wall = time.perf_counter() - t0
    assert sol.status == "Solve_Succeeded"
    assert wall <= 300, wall
    fixed = sizing.solve(sizing.Model(compute_budget(sc0), cat, reqs.limits))
    assert sol.cost <= fixed.cost * (1 + 1e-9)          # the design freedom can only help
    lc = verify_lincov(sized_scenario(sc, cat, sol.grades), reqs.limits)
    assert lc.all_met, lc.rel_violation
