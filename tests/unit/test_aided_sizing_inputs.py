"""Sizing with aiding (issue 12, item 6), the cheap parts: the tangents of the EKF gain and Joseph update
against central differences, the catalogue's [aiding] tables ("not installed" as an option), the subset
enumeration and its table, and bad input naming the key."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from symascent.cli.size import cmd_size
from symascent.config import scenario as config
from symascent.config.scenario import ConfigError
from symascent.design.catalogue import load_catalogue
from symascent.design.requirements import load_requirements
from symascent.design.sizing import Solution
from symascent.design.sizing_aided import SubsetResult, cheapest, subset_table, subsets
from symascent.design.verification import sized_overrides
from symascent.fsw import ekf


def _spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def test_gain_and_joseph_tangents_match_central_differences():
    """Central differences with step 1e-5 along random directions have truncation error ~1e-10 × the
    third derivative and round-off ~1e-11 here: 1e-7 relative leaves margin and still catches a missing
    term (each term is O(1) relative)."""
    rng = np.random.default_rng(3)
    n, m = 9, 3
    P, H, R = _spd(rng, n), rng.normal(size=(m, n)), np.diag(rng.uniform(0.5, 2.0, m))
    dP = rng.normal(size=(n, n))
    dP = dP + dP.T
    dR = np.diag(rng.normal(size=m))
    K = ekf.gain(P, H, ekf.innovation_covariance(P, H, R))
    h = 1e-5

    def K_of(e):
        Pe, Re = P + e * dP, R + e * dR
        return ekf.gain(Pe, H, ekf.innovation_covariance(Pe, H, Re))

    dK = ekf.gain_tangent(P, H, R, K, dP, dR)
    fd = (K_of(h) - K_of(-h)) / (2 * h)
    assert np.abs(dK - fd).max() <= 1e-7 * np.abs(fd).max()
    # the Joseph form along (dP, dK, dR), at the optimal gain and at another one (the dK bracket then counts)
    for K0 in (K, K + 0.1 * rng.normal(size=K.shape)):
        dKr = rng.normal(size=K.shape)
        f = lambda e: ekf.joseph(P + e * dP, K0 + e * dKr, H, R + e * dR)
        fd = (f(h) - f(-h)) / (2 * h)
        d = ekf.joseph_tangent(P, K0, H, R, dP, dKr, dR)
        assert np.abs(d - fd).max() <= 1e-7 * np.abs(fd).max()


def test_catalogue_offers_the_aiding_sensors_as_optional_items():
    cat = load_catalogue()
    assert list(cat.items) == ["gyro", "accelerometer", "thruster", "acs", "pad_alignment", "pad_survey"]
    assert cat.baseline_cost() == pytest.approx(610.0)          # the unaided baseline hardware, as before
    assert set(cat.aiding) == {"star_tracker", "beacon", "altimeter"}
    for it in cat.aiding.values():
        assert 0 < it.g_min < 1 < it.g_max and it.cost0 > 0 and it.sensor == it.name
        assert all(g.startswith(it.name + ".") for g in it.groups)
    conf = cat.with_sensors(("beacon",))
    assert list(conf.items)[-1] == "beacon" and conf.installed() == ("beacon",) and "star_tracker" not in conf.items
    sc = config.load("baseline")
    ov = sized_overrides(sc, conf, {n: 0.5 for n in conf.items})
    assert ov["sensors.beacon.enabled"] is True and "sensors.star_tracker.enabled" not in ov
    assert ov["sensors.beacon.range_noise_m"] == pytest.approx(0.5 * sc.sensors.beacon.range_noise_m)
    assert ov["sensors.beacon.range_rate_bias_mps"] == pytest.approx(0.5 * sc.sensors.beacon.range_rate_bias_mps)
    assert cat.with_sensors(()).items == cat.items


def test_subsets_are_every_combination_smallest_first():
    s = subsets(("altimeter", "beacon", "star_tracker"))
    assert len(s) == 8 and len(set(s)) == 8 and s[0] == ()
    assert [len(x) for x in s] == sorted(len(x) for x in s)
    assert ("star_tracker", "beacon") in s and ("star_tracker", "beacon", "altimeter") in s
    assert subsets(("beacon",)) == [(), ("beacon",)]


def _solution(grades, cost, active):
    names = ["insertion_3sigma.speed_mps", "insertion_3sigma.altitude_m"]
    z = np.zeros(2)
    return Solution("Solve_Succeeded", grades, np.array(list(grades.values())), cost, {}, names, np.ones(2), z,
                    np.array(active), z, z, 7, 0.1)


def test_subset_table_lists_cost_grades_and_active_constraints():
    res = [SubsetResult((), _solution({"gyro": 2.0}, 600.0, [True, False]), 1.0),
           SubsetResult(("star_tracker",), _solution({"gyro": 10.0, "star_tracker": 1.5}, 550.0, [False, True]), 9.0),
           SubsetResult(("beacon",), None, 3.0, "infeasible: altitude")]
    t = subset_table(res).splitlines()
    assert len(t) == 5
    assert "| none (unaided) | 600.0 | 2.000 | not installed | speed_mps |" in t[2]
    assert "| star_tracker | 550.0 | 10.000 | 1.500 | altitude_m |" in t[3]
    assert "infeasible" in t[4]
    assert cheapest(res).sensors == ("star_tracker",)
    assert res[2].to_json()["feasible"] is False and res[1].to_json()["cost"] == 550.0


@pytest.mark.parametrize("text,key", [
    ('[items.gyro]\ngroups = ["gyro.bias"]\ng_min = 0.1\ng_max = 2.0\ncost0 = 1.0\nexponent = 1.0\n'
     '[aiding.radar]\ngroups = ["beacon.noise"]\ng_min = 0.1\ng_max = 2.0\ncost0 = 1.0\nexponent = 1.0\n',
     r"aiding\.radar: unknown aiding sensor"),
    ('[items.gyro]\ngroups = ["gyro.bias"]\ng_min = 0.1\ng_max = 2.0\ncost0 = 1.0\nexponent = 1.0\n'
     '[aiding.beacon]\ngroups = ["star_tracker.noise"]\ng_min = 0.1\ng_max = 2.0\ncost0 = 1.0\nexponent = 1.0\n',
     r"aiding\.beacon\.groups: 'star_tracker\.noise' is not a group of the beacon"),
    ('[items.x]\ngroups = ["beacon.noise"]\ng_min = 0.1\ng_max = 2.0\ncost0 = 1.0\nexponent = 1.0\n',
     r"items\.x\.groups: 'beacon\.noise' is an aiding sensor's group"),
    ('[items.gyro]\ngroups = ["gyro.bias"]\ng_min = 0.1\ng_max = 2.0\ncost0 = 1.0\nexponent = 1.0\n'
     '[aiding.beacon]\ngroups = ["beacon.noise"]\ng_min = 0.1\ng_max = 2.0\ncost0 = -1.0\nexponent = 1.0\n',
     r"aiding\.beacon\.cost0: must be positive"),
])
def test_bad_catalogue_aiding_names_the_key(tmp_path, text, key):
    p = tmp_path / "cat.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=key):
        load_catalogue(p)


@pytest.mark.parametrize("line,key", [
    ('aiding = ["radar"]', r"^aiding: unknown aiding sensor 'radar'"),
    ('aiding = "star_tracker"', r"^aiding: expected a list"),
    ('aiding = ["beacon", "beacon"]', r"^aiding: a sensor is listed twice"),
    ('aiding = ["beacon"]\n[design_variables.zeta_acs]\nmin = 0.5\nmax = 1.0', r"^aiding: .*design_variables"),
])
def test_bad_requirements_aiding_names_the_key(tmp_path, line, key):
    r = tmp_path / "req.toml"
    head, _, tail = line.partition("\n")
    r.write_text(f'{head}\n[requirements]\n"insertion_3sigma.altitude_m" = 100.0\n{tail}\n')
    with pytest.raises(ConfigError, match=key):
        load_requirements(r)


def test_aiding_read_and_bad_flag_or_sensor_name_the_option(tmp_path):
    r = tmp_path / "req.toml"
    r.write_text('aiding = ["beacon", "star_tracker"]\n[requirements]\n"insertion_3sigma.altitude_m" = 100.0\n')
    assert load_requirements(r).aiding == ("beacon", "star_tracker")
    c = tmp_path / "cat.toml"
    c.write_text('[items.gyro]\ngroups = ["gyro.bias"]\ng_min = 0.1\ng_max = 2.0\ncost0 = 1.0\nexponent = 1.0\n'
                 '[aiding.beacon]\ngroups = ["beacon.noise"]\ng_min = 0.1\ng_max = 2.0\ncost0 = 1.0\nexponent = 1.0\n')
    with pytest.raises(ConfigError, match=r"^aiding: sensor 'altimeter' is not in the catalogue.*offered: beacon"):
        load_catalogue(c).with_sensors(("altimeter",))
    args = SimpleNamespace(requirements=str(r), json=True, quiet=True, out=None, no_plots=True, montecarlo=False,
                           samples=500, seed=1, aiding="radar")
    with pytest.raises(ConfigError, match=r"^--aiding: unknown aiding sensor 'radar'"):
        cmd_size(args, config.load("baseline"))


def test_every_sensor_on_keeps_every_coordinate_active():
    """With all three aiding sensors flown nothing is pruned (the empty pruning set was a ValueError)."""
    from symascent.closedloop.assembly import STATE
    from symascent.lincov.engine import active_coordinates
    assert STATE.tindex([]).size == 0
    act = active_coordinates(("star_tracker", "beacon", "altimeter"))
    assert act.tolist() == list(range(STATE.nt))
    assert len(active_coordinates(("star_tracker", "beacon"))) < STATE.nt
