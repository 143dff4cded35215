"""Sizing (issue 5): the study requirements converge and verify in a fresh LinCov, the optimum survives a
brute-force 2-item grid, infeasible requirements name themselves and the best value, duals agree with a
finite-difference re-solve, the --json shape."""
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from symascent.cli.size import cmd_size
from symascent.config import scenario as config
from symascent.config.scenario import ConfigError
from symascent.design import sizing
from symascent.design.catalogue import load_catalogue
from symascent.design.requirements import load_requirements
from symascent.design.sizing_result import size
from symascent.design.verification import sized_scenario, verify_montecarlo
from symascent.plotting.sizing import pareto_figure

ROOT = Path(__file__).resolve().parents[2]
STUDY = ROOT / "studies" / "sizing" / "requirements.toml"


@pytest.fixture(scope="module")
def study():
    sc = config.load("baseline")
    reqs = load_requirements(STUDY)
    cat = load_catalogue()
    sc, bud, model, sol = size(sc, reqs, cat)      # the budget is computed once (and cached on disk)
    return sc, reqs, cat, bud, model, sol


@pytest.fixture(scope="module")
def cli_run(study, tmp_path_factory):
    sc = study[0]
    out = tmp_path_factory.mktemp("size")
    args = SimpleNamespace(requirements=str(STUDY), json=True, quiet=True, out=str(out), no_plots=False,
                           montecarlo=False, samples=500, seed=1)
    return cmd_size(args, sc), out


def _args(path, **kw):
    a = dict(requirements=str(path), json=True, quiet=True, out=None, no_plots=True, montecarlo=False,
             samples=500, seed=1)
    a.update(kw)
    return SimpleNamespace(**a)


def test_catalogue_items_and_cost_model():
    cat = load_catalogue()
    for name in ("gyro", "accelerometer", "thruster", "acs", "pad_alignment", "pad_survey"):
        assert name in cat.items
    assert cat.items["pad_alignment"].groups == ("knowledge.attitude",)
    assert cat.items["pad_survey"].groups == ("knowledge.position",)
    it = cat.items["gyro"]
    assert it.cost(1.0) == pytest.approx(it.cost0)
    assert it.cost(0.5) == pytest.approx(it.cost0 * 2 ** it.exponent)
    for it in cat.items.values():
        assert 0 < it.g_min < 1 < it.g_max


def test_bad_catalogue_and_requirements_name_the_key(tmp_path, study):
    p = tmp_path / "cat.toml"
    p.write_text('[items.x]\ngroups = ["gyro.bogus"]\ng_min = 0.1\ng_max = 2.0\ncost0 = 1.0\nexponent = 1.0\n')
    with pytest.raises(ConfigError, match=r"items\.x\.groups.*gyro\.bogus"):
        load_catalogue(p)
    r = tmp_path / "req.toml"
    r.write_text('[requirements]\n"insertion_3sigma.altitude_m" = -1.0\n')
    with pytest.raises(ConfigError, match=r"requirements\.insertion_3sigma\.altitude_m"):
        load_requirements(r)
    r.write_text('[requirements]\n"insertion_3sigma.nonsense" = 1.0\n')
    with pytest.raises(ConfigError, match=r"requirements\.insertion_3sigma\.nonsense: unknown output"):
        sizing.Model(study[3], study[2], load_requirements(r).limits)


def test_study_requirements_are_60_percent_of_baseline(study):
    _, reqs, _, bud, _, _ = study
    base = bud.three_sigma()
    for name, L in reqs.limits.items():
        f = 0.6 if name.split(".")[-1] in ("altitude_m", "speed_mps", "fpa_deg") else 1.0
        assert L == pytest.approx(f * base[name], rel=1e-6), name


def test_study_converges_fast_and_meets_every_requirement_in_the_model(study):
    _, _, _, _, model, sol = study
    assert sol.status == "Solve_Succeeded"
    assert sol.solve_s < 60.0
    assert np.all(sol.achieved <= sol.limits * (1 + 1e-6))
    assert sol.active.any()
    assert np.all(sol.g >= model.g_min) and np.all(sol.g <= model.g_max)
    print("grades", sol.grades, "cost", sol.cost, "active", [n for n, a in zip(sol.names, sol.active) if a])


def test_fresh_lincov_at_the_chosen_grades_verifies(cli_run, study):
    out, _ = cli_run
    sol = study[5]
    v = out["verification"]
    assert v["lincov_all_met"] is True
    assert v["lincov_max_rel_violation"] <= 1e-6
    # the budget's posynomial model is exact: the fresh LinCov reproduces every predicted 3σ
    for name, a in zip(sol.names, sol.achieved):
        assert v["lincov_3sigma"][name] == pytest.approx(a, rel=1e-6), name


def test_optimum_not_beaten_by_a_pairwise_brute_force_grid(study):
    _, _, _, _, model, sol = study
    chk = sizing.pairwise_grid_check(model, sol, n=25)
    print("best grid point relative to the optimum:", chk)
    assert chk["best_rel_gain"] <= 1e-6, chk


def test_infeasible_requirement_names_itself_and_the_best_value(tmp_path, study, capfd):
    sc, reqs, _, _, model, _ = study
    j = model.req_names.index("insertion_3sigma.altitude_m")
    best = float(model.best()[j])
    text = STUDY.read_text().replace('"insertion_3sigma.altitude_m" = 247.8851',
                                     f'"insertion_3sigma.altitude_m" = {0.5 * best!r}')
    p = tmp_path / "tight.toml"
    p.write_text(text)
    capfd.readouterr()
    with pytest.raises(ConfigError) as ei:
        cmd_size(_args(p), sc)
    msg = str(ei.value)
    assert "insertion_3sigma.altitude_m" in msg and f"{best:.6g}" in msg and "cannot be met" in msg
    assert isinstance(ei.value, sizing.InfeasibleRequirement)
    assert ei.value.name == "insertion_3sigma.altitude_m" and ei.value.best == pytest.approx(best)
    cap = capfd.readouterr()
    assert "Ipopt" not in cap.out + cap.err and "EXIT" not in cap.out + cap.err


def test_duals_are_the_marginal_cost_of_each_limit(study):
    _, _, _, _, model, sol = study
    limits = dict(zip(model.req_names, model.limits))
    checked = 0
    for j in np.where(sol.active)[0]:
        name = model.req_names[j]
        dL = 1e-3 * limits[name]
        relaxed = sizing.solve(model.with_limits({**limits, name: limits[name] + dL}))
        fd = (sol.cost - relaxed.cost) / dL             # cost saved per unit of relaxation
        print(name, "dual", sol.duals[j], "finite difference", fd)
        assert sol.duals[j] > 0
        assert sol.duals[j] == pytest.approx(fd, rel=2e-2)
        checked += 1
    assert checked >= 1
    for j in np.where(~sol.active)[0]:
        assert sol.duals[j] <= 1e-6 * max(sol.duals.max(), 1.0)


def test_pareto_front_is_monotone_and_plots(study, tmp_path):
    _, _, _, bud, model, sol = study
    name = "insertion_3sigma.altitude_m"
    front = sizing.pareto_front(model, name, n=12)
    c = np.array(front["cost"])
    assert np.all(np.isfinite(c))
    assert np.all(np.diff(c) <= 1e-6 * c[:-1])              # looser limit never costs more
    assert c[-1] == pytest.approx(sol.cost, rel=1e-6)
    p = pareto_figure(front, tmp_path / "pareto.png", mark=(model.limits[0], sol.cost),
                             baseline=bud.three_sigma()[name])
    assert p.exists() and p.stat().st_size > 1000


def test_json_shape(cli_run):
    out, d = cli_run
    json.dumps(out)
    for k in ("wall_s", "status", "cost", "grades", "design", "requirements", "verification"):
        assert k in out, k
    assert out["status"] == "Solve_Succeeded"
    assert set(out["grades"]) == set(load_catalogue().items)
    assert isinstance(out["design"], dict)
    reqs = load_requirements(STUDY)
    assert [r["name"] for r in out["requirements"]] == list(reqs.limits)
    for r in out["requirements"]:
        assert set(r) == {"name", "limit", "achieved", "active", "dual"}
        assert isinstance(r["active"], bool) and r["dual"] >= 0
    v = out["verification"]
    assert isinstance(v["lincov_all_met"], bool) and v["montecarlo"] is None
    assert (d / "sizing.json").exists()
    assert list((d / "figures").glob("pareto_*.png"))


@pytest.mark.slow
def test_montecarlo_verification_of_the_study(study):
    sc, reqs, cat, _, _, sol = study
    mc = verify_montecarlo(sized_scenario(sc, cat, sol.grades), reqs.limits, 500, 1)
    print(json.dumps(mc, indent=1))
    assert mc["n_samples"] == 500 and mc["n_failed"] == 0
    assert mc["all_met_95"]
