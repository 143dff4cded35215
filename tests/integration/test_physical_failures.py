"""Physical failures are named: cause, time and phase (issue 14 items 1, 2).  Each exits 1 with its
message; propellant depletion is a failure transition of the flight plan, isolated per Monte Carlo sample."""

import re

import numpy as np
import pytest

from symascent.cli.main import main
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.config import scenario as config

DEPLETED = r"propellant depleted at t = 367\.\d\d s in phase peg \(m fell to 3100 before meco\)"
CASES = [
    (["nominal", "--set", "target.speed_mps=2050"], DEPLETED),
    (["lincov", "--set", "target.speed_mps=2050"], DEPLETED),
    (["montecarlo", "-n", "2", "--set", "target.speed_mps=2050"], DEPLETED),
    (["compare", "-n", "2", "--set", "target.speed_mps=2050"], DEPLETED),
    (["nominal", "--set", "target.speed_mps=3000"],
     r"guidance did not converge at t = 342\.00 s in phase peg \(PEG .* non-finite "
     r"after peg_update \(guidance call\)\)"),
    (["nominal", "--set", "target.inclination_deg=10"],
     r"target plane cannot contain the pad at t = 0\.00 s in phase vertical_rise \(target\.inclination_deg: .*"
     r"site\.latitude_deg = 26\)"),
    (["nominal", "--set", "control.damping=50"],
     r"attitude diverged at t = 1\.00 s in phase vertical_rise \(body "
     r"rate 172\.3 deg/s > sim\.max_body_rate_dps = 60\)"),
    (["nominal", "--set", "control.natural_freq_radps=100"],
     r"attitude diverged at t = 0\.90 s in phase vertical_rise \(body "
     r"rate \d+ deg/s > sim\.max_body_rate_dps = 60\)"),
    (["nominal", "--set", "control.damping=50", "--set", "sim.max_body_rate_dps=1000"],
     r"attitude diverged at t = 1\.\d0 s in phase vertical_rise \(body "
     r"rate \d+ deg/s > sim\.max_body_rate_dps = 1000\)"),
    (["nominal", "--set", "sim.t_max_s=200"],
     r"MECO not reached by sim\.t_max_s = 200\.0 s \(still in phase peg, PEG t_go 125\.\d s\)"),
]


@pytest.mark.parametrize("argv,pattern", CASES, ids=[" ".join(c[0][2:]) + " " + c[0][0] for c in CASES])
def test_physical_failure_exits_1_naming_cause_time_and_phase(argv, pattern, capsys):
    assert main(argv) == 1
    err = capsys.readouterr().err
    last = err.splitlines()[-1]
    assert last.startswith("symascent: failed: ") and err.count("symascent: failed") == 1, err
    assert re.search(pattern, last), err
    assert "Traceback" not in err


def test_bad_body_rate_limit_is_bad_input(capsys):
    assert main(["nominal", "--set", "sim.max_body_rate_dps=0"]) == 2
    assert "sim.max_body_rate_dps" in capsys.readouterr().err


def test_depletion_is_a_failure_transition_that_never_fires_on_the_seed(baseline_flight):
    plan = baseline_flight.plan
    dep = plan.transition("depletion")
    assert dep.failure == "propellant depleted" and dep.target is None and dep.source == "*"
    assert plan.end.name == "meco" and dep not in plan.events and dep not in plan.leaving("peg")
    assert np.isnan(baseline_flight.event_times["depletion"])
    m = baseline_flight.z[:, STATE.slice("m")]
    assert m.min() > 3100.0 + 200.0         # well above dry: the trigger stays positive


def test_depletion_in_the_monte_carlo_isolates_the_samples_that_deplete():
    from symascent.montecarlo.batch import BatchKernels, fly_batch
    sc = config.load("baseline")
    cl = ClosedLoop(sc)
    nom = simulate.nominal(cl)
    kern = BatchKernels(cl, 6)
    idx = list(range(6))
    clean = fly_batch(cl, kern, nom, 3, idx)
    assert clean.ok.all()
    m_meco = clean.z_key[:, -1, STATE.slice("m").start]
    level = float(np.median(m_meco))                # half the samples end below this "dry mass"
    plan = nom.plan.replace_transition("depletion", params=(level,))
    r = fly_batch(cl, kern, nom, 3, idx, plan=plan)
    low = m_meco < level
    assert low.any() and (~low).any()
    np.testing.assert_array_equal(r.ok, ~low)
    for b in np.where(low)[0]:
        assert re.match(r"propellant depleted at t = \d+\.\d\d s in phase (peg|fine_count) \(m fell to", r.reason[b])
    np.testing.assert_array_equal(r.z_key[~low], clean.z_key[~low])
