"""Error budget: per-source contributions from one adjoint sweep add up to the LinCov variances.
(The budget CLI test is in tests/integration/test_json_contracts.py.)"""
import pytest

from symascent import lincov
from symascent.closedloop.assembly import ClosedLoop
from symascent.config import scenario as config
from symascent.lincov import budget


@pytest.fixture(scope="module")
def bt():
    cl = ClosedLoop(config.load("baseline"))
    return cl, budget.variance_contributions(cl)


def _lincov_value(summary, name):
    p = name.split(".")
    if p[0] == "insertion_3sigma":
        return summary["insertion_3sigma"][p[1]]
    v = summary["key_points"][p[1]][p[2]][p[3]]
    return v[-1] if p[-1] == "rss" else v


def test_contributions_add_up_to_the_lincov_variance(bt):
    cl, t = bt
    s = lincov.summary(cl, t.lincov)
    worst = 0.0
    for i, n in enumerate(t.names):
        total_var = t.V[i].sum()
        ref = (_lincov_value(s, n) / 3) ** 2
        if ref == 0:
            assert total_var == pytest.approx(0, abs=1e-30)
            continue
        worst = max(worst, abs(total_var / ref - 1))
        if n.startswith("insertion"):
            assert total_var == pytest.approx(ref, rel=1e-9), n
    print("worst relative variance mismatch over all outputs:", worst)


def test_every_quantity_adds_up_to_1e9(bt):
    cl, t = bt
    s = lincov.summary(cl, t.lincov)
    for i, n in enumerate(t.names):
        ref = (_lincov_value(s, n) / 3) ** 2
        if ref > 0:
            assert t.V[i].sum() == pytest.approx(ref, rel=1e-9), n


def test_groups_follow_the_seed_tables(bt):
    _, t = bt
    g = set(t.groups)
    for need in ("gyro.scale_factor", "gyro.misalignment", "gyro.bias", "gyro.noise", "accelerometer.bias",
                 "thruster.misalignment", "acs.noise", "slosh.rotational", "initial.position", "initial.mass",
                 "knowledge.attitude"):
        assert need in g
    # initial mass dominates the propellant 3σ (seed: 60 kg initial mass 3σ → 44 kg at MECO)
    prop = t.table()["insertion_3sigma.propellant_kg"]["variance_fraction"]
    assert max(prop, key=prop.get) == "initial.mass"
