"""Sizing with aiding (issue 12, item 6): the aided budget as a function of the grades and its exact gradient
through LinCov (:mod:`symascent.lincov.aided_sens`), on a small configuration — the baseline with a star
tracker, three catalogue items (gyro: moves the filter's P̂; thruster: truth only; star tracker: moves R and
P̂) and three requirements.

* at g = 1 the rebuilt update maps A = I + M K N_z, B = M K N_w and the carried P̂⁻ reproduce the engine's
  AD Jacobians of the update maps and the nominal's P̂⁻, and V the error budget;
* at other grades V equals a fresh LinCov of the sized scenario (its own nominal P̂, its own update maps):
  the level parts and the P̂ sweep are right, not only their derivatives;
* ∂V/∂g² equals Richardson-extrapolated central differences of V; freezing the gains (no P̂/K tangent)
  does not — the test can tell the gradient through the filter from the linear one.
"""
from __future__ import annotations

import numpy as np
import pytest

from symascent import lincov
from symascent.closedloop.assembly import ClosedLoop
from symascent.config import scenario as config
from symascent.design.catalogue import load_catalogue
from symascent.design.sizing_aided import AidedModel
from symascent.design.verification import sized_scenario
from symascent.lincov import budget

CATALOGUE = """
[items.gyro]
groups = ["gyro.scale_factor", "gyro.misalignment", "gyro.bias", "gyro.noise"]
g_min = 0.1
g_max = 10.0
cost0 = 150.0
exponent = 1.5
[items.thruster]
groups = ["thruster.scale_factor", "thruster.misalignment", "thruster.bias", "thruster.noise"]
g_min = 0.2
g_max = 5.0
cost0 = 250.0
exponent = 1.0
[aiding.star_tracker]
groups = ["star_tracker.noise", "star_tracker.bias", "star_tracker.misalignment"]
g_min = 0.2
g_max = 5.0
cost0 = 150.0
exponent = 1.0
"""
LIMITS = {"insertion_3sigma.altitude_m": 200.0, "insertion_3sigma.speed_mps": 1.0,
          "key_points.t_meco.nav_error_3sigma.attitude_deg.rss": 0.1}


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    p = tmp_path_factory.mktemp("cat") / "cat.toml"
    p.write_text(CATALOGUE)
    return AidedModel(config.load("baseline"), load_catalogue(p), LIMITS, ("star_tracker",))


def test_update_maps_filter_covariance_and_budget_at_unit_grades(small):
    se = small.sens
    assert [small.item_names[i] for i in se.moving] == ["gyro", "star_tracker"]      # the thruster: truth only
    sweep = se.filter_sweep(np.ones(3))
    delivered = 0
    for j, (P, K, _, _) in sweep.items():
        base, mine = se.base_ops[j], se.update_op(j, K)
        delivered += K is not None
        assert np.abs(mine.A - base.A).max() <= 1e-9 * max(np.abs(base.A - np.eye(len(base.A))).max(), 1e-300)
        assert np.abs(mine.B - base.B).max() <= 1e-9 * max(np.abs(base.B).max(), 1e-300)
        Pn = se.fl.filter_cov.before[j]
        assert np.abs(P - Pn).max() <= 1e-10 * np.abs(Pn).max()
    assert delivered > 300                       # the tracker's fixes (blanked in the pitch-over)
    ev = small.at(np.ones(3))
    bud = budget.variance_contributions(se.cl, se.res)
    ref = np.array([bud.V[bud.names.index(n)].sum() for n in LIMITS])
    assert np.abs(ev.V / ref - 1).max() <= 1e-10


def test_budget_at_other_grades_is_a_fresh_lincov(small):
    g = np.array([2.0, 0.5, 0.4])
    ev = small.at(g)
    cl = ClosedLoop(sized_scenario(small.sc, small.catalogue, dict(zip(small.item_names, g))))
    assert cl.scenario.sensors.enabled == ("star_tracker",)
    bud = budget.variance_contributions(cl, lincov.run(cl))
    ref = np.array([bud.V[bud.names.index(n)].sum() for n in LIMITS])
    assert np.abs(ev.V / ref - 1).max() <= 1e-9
    # and it is not the linear (frozen-gain) prediction: the gains moved
    e1 = small.at(np.ones(3))
    assert np.abs((e1.V + e1.dV @ (g ** 2 - 1)) / ref - 1).max() > 0.05


def test_gradient_matches_central_differences(small):
    """Richardson extrapolation of central differences with steps h = 2e-3 and h/2 in g²: truncation
    O(h⁴) ≈ 1e-11 and round-off ≈ 1e-13 / h ≈ 1e-10 of V, so 1e-7 of the item's largest |∂V/∂g²| is a
    bound the exact gradient meets with margin; a missing term of the filter tangent is O(1e-2) or more
    (the frozen-gain gradient below misses some requirement's derivative by more than 1 %)."""
    se = small.sens
    s0 = np.array([1.3, 0.8, 0.7])
    ev = se.evaluate(s0)
    h = 2e-3

    def cd(i, h):
        sp, sm = s0.copy(), s0.copy()
        sp[i] += h
        sm[i] -= h
        return (se.evaluate(sp).V - se.evaluate(sm).V) / (2 * h)

    moving = list(se.moving)
    try:
        se.moving = []                          # the gains frozen: only the linear terms of S0 and Q
        frozen = se.evaluate(s0).dV
    finally:
        se.moving = moving
    for i in range(3):
        fd = (4 * cd(i, h / 2) - cd(i, h)) / 3
        scale = np.abs(fd).max()
        assert np.abs(ev.dV[:, i] - fd).max() <= 1e-7 * scale, (small.item_names[i], ev.dV[:, i], fd)
        if i in moving:                          # per output: the gains matter for some requirement
            rel = np.abs(frozen[:, i] - fd) / np.maximum(np.abs(fd), 1e-6 * scale)
            assert rel.max() > 1e-2, (small.item_names[i], rel)
        else:
            assert np.abs(frozen[:, i] - fd).max() <= 1e-7 * scale


@pytest.mark.slow
def test_size_cli_with_aiding_end_to_end(tmp_path):
    """``symascent size`` with a candidate sensor (two subsets, ~2 min): the unaided part is unchanged, the
    aided optimum meets every requirement in a fresh LinCov, the JSON follows the package schema."""
    from types import SimpleNamespace

    from symascent.cli.size import cmd_size
    from symascent.io import schemas
    study = __import__("pathlib").Path(__file__).resolve().parents[2] / "studies" / "sizing" / "requirements.toml"
    args = SimpleNamespace(requirements=str(study), json=True, quiet=True, out=str(tmp_path), no_plots=True,
                           montecarlo=False, samples=500, seed=1, aiding="star_tracker")
    d = cmd_size(args, config.load("baseline"))
    schemas.validate("size", d)
    a = d["aiding"]
    assert [s["sensors"] for s in a["subsets"]] == [[], ["star_tracker"]]
    assert a["subsets"][0]["cost"] == d["cost"]
    st = a["subsets"][1]
    assert st["feasible"] and st["lincov_all_met"] and st["lincov_max_rel_violation"] <= 1e-6
    assert set(st["grades"]) == set(d["grades"]) | {"star_tracker"}
    assert (tmp_path / "aiding_subsets.md").read_text().count("\n") == 4
