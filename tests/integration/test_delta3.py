"""Betts' Delta III benchmark (issue 16): multi-phase collocation, refinement, re-simulation.

Tolerances (stated, not tuned to pass):
* coarse mesh (3, 3, 4, 10 Radau-3 intervals, no refinement): delivered mass within 0.1 kg of
  Betts' 7529.712 kg (its measured transcription error is +0.02 kg) and so well within 0.05 %;
* refined solve: within 0.05 % of Betts (the issue's acceptance) and within 0.01 kg (measured
  +0.0003 kg), the optimum moved < 1e-3 kg on the last refinement;
* re-simulated terminal elements (DOP853 through the truth model): 1 km in a, 1e-4 in e, 0.01 deg
  in i, Ω, ω (the issue's acceptance; measured 0.4 m, 4e-9, < 2e-7 deg).
"""
import json
import types

import casadi as ca
import numpy as np
import pytest

from symascent.cli.delta3 import cmd_optimize_delta3
from symascent.config import ConfigError
from symascent.design import delta3 as d3
from symascent.design import multiphase as mp
from symascent.truth.earth import exponential as ex

BETTS_KG = 7529.712


@pytest.fixture(scope="module")
def refined(tmp_path_factory):
    out = tmp_path_factory.mktemp("delta3")
    s = cmd_optimize_delta3(types.SimpleNamespace(out=str(out), quiet=True, sets=[]), "delta3_gto")
    return s, out


def test_coarse_mesh_solves_the_benchmark():
    res = d3.optimize_delta3(mesh=(3, 3, 4, 10), refine=False)
    s = res.summary
    assert s["ipopt_status"] in mp.CONVERGED
    assert s["iterations"] < 60
    assert abs(s["final_mass_kg"] - BETTS_KG) < 0.1
    assert abs(s["difference_pct"]) < 0.05
    ends = [ph["end_s"] for ph in s["phases"]]
    assert np.allclose(ends[:3], [75.2, 150.4, 261.0])
    assert 261.0 < ends[3] < 961.0


def test_refined_solution_matches_betts_and_resimulates(refined):
    s, _ = refined
    json.dumps(s)
    assert abs(s["difference_pct"]) < 0.05
    assert abs(s["final_mass_kg"] - BETTS_KG) < 0.01
    last = s["refinement"][-1]
    assert last["moved_kg"] is not None and last["moved_kg"] < d3.MASS_TOL_KG
    assert last["max_error"] <= d3.ERR_TOL
    err = s["resim"]["errors"]
    for k, tol in d3.RESIM_TOL.items():
        assert abs(err[k]) <= tol, (k, err[k])
    assert abs(s["resim"]["final_mass_kg"] - s["final_mass_kg"]) < 1e-3
    fm = s["final_mesh_from_guess"]
    assert fm["status"] in mp.CONVERGED
    assert abs(fm["final_mass_kg"] - s["final_mass_kg"]) < 1e-6


def test_cli_writes_json_and_figures(refined):
    _, out = refined
    assert json.loads((out / "delta3.json").read_text())["betts_final_mass_kg"] == BETTS_KG
    for name in ("delta3_histories.png", "delta3_ground_track.png"):
        assert (out / "figures" / name).stat().st_size > 10_000


def test_terminal_conditions_are_smooth_and_independent():
    """ψ (the trigger of the plan's insertion transition, imposed at the end of the last phase) has a
    finite, rank-5 Jacobian on the target orbit (no atan2/acos branch in the NLP)."""
    case = d3.load_case()
    prob, u = d3.build_problem(case)
    psi = prob.phases[-1].end
    p, _, P, Q = d3.target_frame(case)
    ecc = case["target"]["eccentricity"]
    for nu in (0.0, 0.3, 2.0):                       # states on the target orbit (scaled, μ = 1)
        pp = p / u.L
        r = pp / (1 + ecc * np.cos(nu)) * (np.cos(nu) * P + np.sin(nu) * Q)
        v = np.sqrt(1 / pp) * (-np.sin(nu) * P + (ecc + np.cos(nu)) * Q)
        x = np.r_[r, v, 0.03]
        assert np.allclose(np.array(mp.call_map(psi, x, 0.0, [])).ravel(), 0, atol=1e-12)
        xs = ca.SX.sym("x", 7)
        J = np.array(ca.Function("J", [xs], [ca.jacobian(mp.call_map(psi, xs, 0.0, []), xs)])(x))
        assert np.all(np.isfinite(J)) and np.linalg.matrix_rank(J[:, :6], tol=1e-9) == 5


def test_truth_model_numpy_equals_casadi_and_pad_has_no_drag():
    kw = {"r_e": 6378145.0, "rho0": 1.225, "h_scale": 7200.0, "cd_s": 0.5 * 4 * np.pi, "omega_e": 7.29211585e-5}
    r, v = np.array([6.4e6, 1e5, 2e5]), np.array([100.0, 2000.0, -50.0])
    R, V = ca.SX.sym("r", 3), ca.SX.sym("v", 3)
    f = ca.Function("d", [R, V], [ex.drag_force(R, V, **kw)])
    assert np.allclose(np.array(f(r, v)).ravel(), ex.drag_force(r, v, **kw), rtol=1e-14)
    r0, v0 = d3.pad_state(d3.load_case())
    assert np.allclose(ex.drag_force(r0, v0, **kw), 0.0)
    assert ex.density(np.array([6378145.0 + 7200.0, 0, 0]), **{k: kw[k] for k in ("r_e", "rho0", "h_scale")}) \
        == pytest.approx(1.225 / np.e)


def test_vehicle_masses_follow_the_published_data():
    ms = d3.vehicle_masses(d3.load_case())
    assert ms["m0"] == pytest.approx(301454.0)
    assert ms["drops"] == pytest.approx([6 * 2280.0, 3 * 2280.0, 8830.0])
    assert ms["propulsion"][3][1] * 700.0 == pytest.approx(16820.0)


@pytest.mark.parametrize("sets, key", [
    ({"vehicle.cdd": 0.5}, "vehicle.cdd"),
    ({"earth.mu_m3ps2": "x"}, "earth.mu_m3ps2"),
    ({"vehicle.booster.propellant_kg": 18000.0}, "vehicle.booster"),
    ({"vehicle.mass_flow": "magic"}, "vehicle.mass_flow"),
    ({"target.eccentricity": -0.1}, "target.eccentricity"),
])
def test_bad_case_names_the_key(sets, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        d3.load_case(None, sets)


# -- the generic transcription on problems with known solutions -----------------------------------

def _double_integrator(unit_control, phases, objective, terminal):
    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    f = ca.Function("f", [x, u, p], [ca.vertcat(x[1], p[0] * u, u ** 2)])
    xm, tm = ca.SX.sym("xm", 3), ca.SX.sym("tm")
    jump = ca.Function("J", [xm, tm], [xm])
    xf, tf = ca.SX.sym("xf", 3), ca.SX.sym("tf")
    return mp.Problem(3, 1, f, phases, [jump] * (len(phases) - 1), np.zeros(3),
                      ca.Function("psi", [xf], [terminal(xf)]), ca.Function("phi", [xf, tf], [objective(xf, tf)]),
                      unit_control=unit_control)


class _Guess:
    def __init__(self, durations, u):
        self.durations, self.u = durations, u

    def __call__(self, k, t, T):
        return np.zeros((3, len(t))), np.full((1, len(t)), self.u[k])


def test_two_phase_minimum_energy_matches_the_analytic_solution():
    """Rest to rest over 1 in two fixed phases of 0.5: u = 6 − 12 t, ∫u² = 12 (exact at degree 3)."""
    phases = [mp.PhaseSpec("a", (1.0,), 0.5), mp.PhaseSpec("b", (1.0,), 0.5)]
    prob = _double_integrator(False, phases, lambda xf, tf: xf[2], lambda xf: ca.vertcat(xf[0] - 1, xf[1]))
    sol = mp.Transcription(prob, mp.uniform_mesh([2, 3])).solve(_Guess([0.5, 0.5], [0.0, 0.0]))
    assert sol.objective == pytest.approx(12.0, abs=1e-8)
    t = np.linspace(0.55, 0.95, 5)
    assert np.allclose(sol.control(1, t).ravel(), 6 - 12 * t, atol=1e-7)


def test_free_durations_minimum_time_bang_bang():
    """Rest to rest over 1 with |u| = 1: accelerate (phase a) then brake (b), each lasting 1."""
    phases = [mp.PhaseSpec("a", (1.0,), 0.7, True, (0.1, 5.0)), mp.PhaseSpec("b", (1.0,), 0.7, True, (0.1, 5.0))]
    prob = _double_integrator(True, phases, lambda xf, tf: tf, lambda xf: ca.vertcat(xf[0] - 1, xf[1]))
    sol = mp.Transcription(prob, mp.uniform_mesh([2, 2])).solve(_Guess([0.7, 0.7], [1.0, -1.0]))
    assert np.allclose(sol.durations, [1.0, 1.0], atol=1e-8)


# -- the transcription takes its phases from the flight plan -------------------------------------

def test_transcription_phases_durations_and_links_are_the_flight_plans():
    """Phase list, propulsion, durations and jump maps of the NLP are the FlightPlan's (in the
    optimiser's units); the plan's casing drops and stage separation are the published inert masses."""
    case = d3.load_case()
    prob, u = d3.build_problem(case)
    chain = mp.plan_chain(prob.plan)
    assert [ph.name for ph, _ in chain] == [sp.name for sp in prob.phases] == \
        ["6 boosters + stage 1", "3 boosters + stage 1", "stage 1", "stage 2"]
    assert [sp.params for sp in prob.phases] == [ph.propulsion for ph, _ in chain]
    assert [tr.name for _, tr in chain] == ["jettison 6 booster casings", "jettison 3 booster casings",
                                            "jettison stage 1", "insertion"]
    assert [prob.jumps[k] is prob.plan.maps[tr.jump] for k, (_, tr) in enumerate(chain[:-1])] == [True] * 3
    assert np.allclose([sp.duration * u.T for sp in prob.phases[:3]], [75.2, 75.2, 110.6], rtol=1e-15)
    assert [sp.free for sp in prob.phases] == [False, False, False, True]
    assert prob.phases[3].duration_bounds[1] * u.T == pytest.approx(700.0, rel=1e-15)
    assert prob.phases[3].end is prob.plan.maps["psi_insertion"] and prob.terminal is None
    si = d3.delta3_plan(case)                                     # the same plan in SI
    x = np.r_[np.zeros(6), 2e5]
    drops = [2e5 - float(np.array(mp.call_map(si.maps[tr.jump], x, 0.0))[6, 0]) for _, tr in mp.plan_chain(si)[:-1]]
    assert drops == pytest.approx([6 * 2280.0, 3 * 2280.0, 8830.0], abs=1e-9)
    # the transcription follows the plan object: moving the first jettison moves only phase 1's end
    moved = prob.plan.replace_transition("jettison 6 booster casings", at_s=70.0 / u.T)
    p2 = mp.problem_from_plan(moved, prob.x0, prob.objective)
    assert [sp.duration * u.T for sp in p2.phases[:3]] == pytest.approx([70.0, 75.2, 110.6], rel=1e-14)


THREE_PHASES = """
[[phases]]
name = "9 boosters + stage 1"
boosters = 9
stage = 1
duration_s = 75.2

[[phases]]
name = "stage 1"
boosters = 0
stage = 1
duration_s = 185.8

[[phases]]
name = "stage 2"
boosters = 0
stage = 2
"""


def test_three_phase_plan_solves_and_its_links_hold(tmp_path):
    """A 3-phase variant (all nine boosters with stage 1, then stage 1, then stage 2): the plan built
    from the modified scenario has three phases and the transcription solves it; at the solution the
    linking constraints are the plan's jump maps evaluated (to the NLP tolerance) and the orbit is met."""
    text = d3.DEFAULT_CASE.read_text()
    (tmp_path / "three.toml").write_text(text[: text.index("[[phases]]")] + THREE_PHASES)
    case = d3.load_case(tmp_path / "three.toml")
    prob, u = d3.build_problem(case)
    assert len(prob.phases) == 3 and len(prob.jumps) == 2
    sol = mp.Transcription(prob, mp.uniform_mesh([3, 5, 10])).solve(d3.HonestGuess(case, prob, u))
    assert sol.status in mp.CONVERGED
    ends = np.cumsum(sol.durations) * u.T
    assert np.allclose(ends[:2], [75.2, 261.0]) and 261.0 < ends[2] < 961.0
    plan = prob.plan
    for k, (_, tr) in enumerate(mp.plan_chain(plan)[:-1]):
        after = np.array(mp.call_map(plan.maps[tr.jump], sol.X[k][:, -1], ends[k] / u.T)).ravel()
        assert np.allclose(sol.X[k + 1][:, 0], after, rtol=0, atol=1e-9)
    assert sol.X[0][6, -1] - sol.X[1][6, 0] == pytest.approx(9 * 2280.0 / u.M, rel=1e-9)
    psi = np.array(mp.call_map(plan.maps["psi_insertion"], sol.X[-1][:, -1], ends[-1] / u.T, [])).ravel()
    assert np.max(np.abs(psi)) < 1e-8
    assert 7000.0 < -sol.objective * u.M < 8000.0


def test_state_triggered_transitions_free_the_durations():
    """Minimum time rest to rest over 1 with |u| = 1 as a flight plan: 'accelerate' ends when x = 1/2
    (a state-triggered transition, imposed at the phase's end), 'brake' ends at rest at x = 1; the
    transcription frees both durations (analytic: 1 and 1)."""
    from symascent.closedloop.flightplan import FlightPlan, Phase, Transition

    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    z, t, q, k = ca.SX.sym("z", 3), ca.SX.sym("t"), ca.SX.sym("q", 0), ca.SX.sym("k", 0)   # Ψ(z, t, p, k)
    maps = {"f": ca.Function("f", [x, u, p], [ca.vertcat(x[1], p[0] * u, u ** 2)]),
            "half": ca.Function("half", [z, t, q, k], [z[0] - 0.5]),
            "rest": ca.Function("rest", [z, t, q, k], [ca.vertcat(z[0] - 1.0, z[1])])}
    plan = FlightPlan((Phase("accelerate", "-", rates="f", propulsion=(1.0,), max_duration_s=1.4),
                       Phase("brake", "-", rates="f", propulsion=(1.0,), max_duration_s=1.4)),
                      (Transition("midpoint", "accelerate", "brake", trigger="half"),
                       Transition("arrival", "brake", None, trigger="rest")), maps)
    with pytest.raises(ConfigError, match="unknown rates map 'g'"):
        FlightPlan((Phase("accelerate", "-", rates="g"),), (Transition("end", "accelerate", None, at_s=1.0),), maps)
    xf, tf = ca.SX.sym("xf", 3), ca.SX.sym("tf")
    prob = mp.problem_from_plan(plan, np.zeros(3), ca.Function("phi", [xf, tf], [tf]))
    assert [sp.free for sp in prob.phases] == [True, True]
    sol = mp.Transcription(prob, mp.uniform_mesh([2, 2])).solve(_Guess([1.4, 1.4], [1.0, -1.0]))
    assert np.allclose(sol.durations, [1.0, 1.0], atol=1e-8)
    assert sol.X[0][0, -1] == pytest.approx(0.5, abs=1e-10)
