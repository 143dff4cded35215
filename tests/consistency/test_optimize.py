"""Nominal ascent optimisation (issue 6): the optimal ascent and its independent re-simulation, the
profile-parametrised closed loop and its AD sensitivities (finite differences only as the oracle),
the closed-loop profile optimisation, non-convergence reporting and the --json shape."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from symascent.cli.optimize import cmd_optimize_nominal, write_outputs
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.config import scenario as config
from symascent.config.units import DEG
from symascent.design.acs_limits import ALPHA_MAX_DPS2, OMEGA_MAX_DPS, acs_usage, peak_acs_usage
from symascent.design.ascent_opt import ascent_rates, closed_loop_guess, resimulate, solve_optimal, truth_rates
from symascent.design.ipopt import CONVERGED, OptimizationFailed
from symascent.design.optimize_nominal import optimize_nominal
from symascent.design.profile_loop import ProfileLoop, profile_vector, with_profile
from symascent.design.profile_opt import optimise_profile_at
from symascent.plotting.trajectory import optimal_history

RESIM_TOL = {"altitude_m": 1.0, "speed_mps": 0.05, "fpa_deg": 0.01, "inclination_deg": 1e-3, "raan_deg": 1e-3}
CL_TOL = {"altitude_m": 0.3, "speed_mps": 0.03, "fpa_deg": 0.007, "inclination_deg": 1e-4, "raan_deg": 1e-4}


def beyond(err, tol):
    return {k: err[k] for k in tol if not abs(err[k]) <= tol[k]}


@pytest.fixture(scope="module")
def sc():
    return config.load("baseline")


@pytest.fixture(scope="module")
def seed(sc):
    cl = ClosedLoop(sc)
    fl = simulate.nominal(cl)
    return cl, fl, simulate.summary(cl, fl)


@pytest.fixture(scope="module")
def optimal(sc, seed):
    cl, fl, _ = seed
    opt = solve_optimal(sc, guess=(cl, fl))
    return opt, resimulate(sc, opt)


@pytest.fixture(scope="module")
def loop(sc):
    pl = ProfileLoop(sc)
    pl.kernels, pl.value_kernels          # compile (or load from the cache) once
    return pl


# -- optimal ascent ----------------------------------------------------------------------------------

def test_optimal_converges_and_beats_the_seed_profile(optimal, seed):
    opt, _ = optimal
    _, _, s = seed
    assert opt.status in CONVERGED
    gap = s["propellant_kg"] - opt.propellant_kg
    # PEG is near-optimal in vacuum: the gap is positive and small (about 1.2 kg of 2656 kg)
    assert 0.0 <= gap <= 5.0, f"seed {s['propellant_kg']:.3f} kg, optimal {opt.propellant_kg:.3f} kg"
    assert opt.propellant_kg == pytest.approx(opt.model.mdot_kgps * opt.burn_time_s, rel=1e-12)
    assert opt.solve_s <= 120.0


def test_optimal_resimulation_reaches_the_targets(optimal):
    opt, rs = optimal
    bad = beyond(rs["insertion_error"], RESIM_TOL)
    assert not bad, f"re-simulated insertion errors beyond {RESIM_TOL}: {bad}"
    # the independent integrator agrees with the transcription at the nodes
    Xr = rs["X"][::4][: len(opt.t)]
    assert np.abs(Xr[:, 0:3] - opt.X[:, 0:3]).max() < 0.1           # m
    assert np.abs(Xr[:, 3:6] - opt.X[:, 3:6]).max() < 1e-3           # m/s
    assert rs["propellant_kg"] == pytest.approx(opt.propellant_kg, abs=1e-6)


def test_optimal_honours_vertical_rise_and_acs_limits(optimal, sc):
    opt, rs = optimal
    am = opt.model
    w = np.linalg.norm(opt.X[:, 10:13], axis=1)
    a = np.linalg.norm(opt.A, axis=1)
    assert w.max() <= am.omega_max * (1 + 1e-6)
    assert a.max() <= am.alpha_max * (1 + 1e-6)
    assert am.omega_max == pytest.approx(OMEGA_MAX_DPS * DEG)
    assert am.alpha_max == pytest.approx(ALPHA_MAX_DPS2 * DEG)
    # vertical rise: attitude fixed to the rotating planet (thrust along the rotating local up)
    vr = rs["t"] <= sc.profile.vertical_rise_s + 1e-12
    H = optimal_history(sc, rs)
    up_rot = np.array([_rotz(am.omega_p_i[2] * t) @ am.u0 for t in rs["t"][vr]])
    assert np.abs(rs["X"][vr][:, 7:10] - up_rot).max() < 1e-9
    assert H["pitch_deg"][vr].max() < 1e-3
    assert np.all(opt.A[: opt.n_vr] == 0.0)
    # the pitch-over starts right after the vertical rise
    assert H["pitch_deg"][rs["t"] >= 5.0][0] > 1.0


def _rotz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_transcription_and_resimulation_dynamics_agree(sc, optimal):
    """The NLP's model and the truth model's rigid-body translational dynamics (the re-simulation)."""
    opt, _ = optimal
    am = opt.model
    rhs = truth_rates(sc, am)
    rng = np.random.default_rng(3)
    for i in rng.integers(0, len(opt.t) - 1, 5):
        x, a = opt.X[i], opt.A[min(i, len(opt.A) - 1)]
        assert np.allclose(rhs(0.0, x, a), ascent_rates(x, a, am), rtol=1e-12, atol=1e-15)


def test_optimal_from_a_later_state(sc, seed):
    """Started from the seed run's state at PEG engagement, the optimum is within grams of PEG."""
    cl, fl, s = seed
    t_e = sc.profile.peg_start_s
    x_e = closed_loop_guess(cl, fl, np.array([t_e]))[0]
    o = solve_optimal(sc, guess=(cl, fl), start=(t_e, x_e))
    assert o.t[0] == t_e
    assert 0.0 <= s["propellant_kg"] - o.propellant_kg < 0.05


def test_non_convergence_raises_with_ipopt_status(sc, seed):
    cl, fl, _ = seed
    with pytest.raises(OptimizationFailed) as exc:
        solve_optimal(sc, guess=(cl, fl), max_iter=2)
    assert exc.value.status == "Maximum_Iterations_Exceeded"
    assert "Maximum_Iterations_Exceeded" in str(exc.value)
    # an unreachable target: the pitch-over cannot even start with a negligible acceleration limit
    with pytest.raises(OptimizationFailed) as exc:
        solve_optimal(sc, guess=(cl, fl), alpha_max_dps2=1e-4, max_iter=60)
    assert exc.value.status not in CONVERGED


# -- profile-parametrised closed loop ---------------------------------------------------------------

def test_profile_loop_reproduces_the_closed_loop(sc, seed, loop):
    _, fl, _ = seed
    run = loop.run(profile_vector(sc), sc.profile.peg_start_s, sens=False)
    assert run.flight.z.shape == fl.z.shape
    assert np.abs(run.flight.z - fl.z).max() < 1e-6
    assert run.t_meco == pytest.approx(fl.t_meco, abs=1e-9)
    # another profile and engage time, against the standard map of that scenario
    p3 = np.array([56.5 * DEG, 293.4 * DEG, 1.73])
    sc2 = with_profile(sc, p3, 12.6)
    cl2 = ClosedLoop(sc2)
    fl2 = simulate.nominal(cl2)
    run2 = loop.run(p3, 12.6, sens=True)
    assert np.abs(run2.flight.z - fl2.z).max() < 1e-6
    assert run2.t_meco == pytest.approx(fl2.t_meco, abs=1e-9)


def test_profile_sensitivities_match_finite_differences(sc, loop):
    """AD forward sensitivities against central differences (oracle) at a generic profile."""
    p3 = np.array([58.1 * DEG, 293.05 * DEG, 1.93])
    t_peg = 12.9
    run = loop.run(p3, t_peg, sens=True)
    r2, a2, dr2, da2 = acs_usage(run, sc.sim.dt_s, t_peg + 8.0)
    steps = [1e-6, 1e-6, 1e-5]
    for i, h in enumerate(steps):
        dp = np.zeros(3)
        dp[i] = h
        rp, rm = loop.run(p3 + dp, t_peg, sens=False), loop.run(p3 - dp, t_peg, sens=False)
        fd = (rp.t_meco - rm.t_meco) / (2 * h)
        assert run.dt_meco_dp[i] == pytest.approx(fd, rel=2e-4, abs=1e-7)
        r2p, a2p, _, _ = acs_usage(rp, sc.sim.dt_s, t_peg + 8.0, grad=False)
        r2m, a2m, _, _ = acs_usage(rm, sc.sim.dt_s, t_peg + 8.0, grad=False)
        for g, gp, gm in ((dr2, r2p, r2m), (da2, a2p, a2m)):
            fdg = (gp - gm) / (2 * h)
            scale = np.abs(fdg).max()
            assert np.abs(g[:, i] - fdg).max() <= 1e-3 * scale + 1e-12
    # the state sensitivity at MECO (position), a whole-flight check
    sl = STATE.slice("r_i")
    dp = np.zeros(3)
    dp[0] = 1e-6
    zp = loop.run(p3 + dp, t_peg, sens=False).flight.z
    zm = loop.run(p3 - dp, t_peg, sens=False).flight.z
    j = max(k for k, o in enumerate(run.flight.ops) if o.kind == "peg_update")
    fd = (zp[j][sl] - zm[j][sl]) / 2e-6
    assert np.allclose(run.S[j][sl, 0], fd, rtol=1e-4, atol=1e-3)


def test_seed_acs_usage_is_within_the_chosen_limits(seed):
    cl, fl, _ = seed
    pk = peak_acs_usage(cl, fl)
    assert pk["rate_dps"] == pytest.approx(7.90, abs=0.01)
    assert pk["accel_dps2"] == pytest.approx(4.64, abs=0.01)
    assert pk["rate_dps"] <= OMEGA_MAX_DPS and pk["accel_dps2"] <= ALPHA_MAX_DPS2


def test_closed_loop_profile_at_seed_engage_time(sc, seed, loop):
    """Ipopt over (θ_PO, azimuth, ramp) at the seed's engage time: converges, saves propellant,
    and the standard closed loop flying the result meets the limits and insertion tolerances."""
    _, _, s = seed
    sol = optimise_profile_at(loop, sc.profile.peg_start_s, profile_vector(sc), s["propellant_kg"],
                                 free=(0, 1, 2))
    assert sol.success, sol.status
    assert sol.propellant_kg <= s["propellant_kg"]
    sc2 = with_profile(sc, sol.p3, sol.t_peg)
    cl2 = ClosedLoop(sc2)
    fl2 = simulate.nominal(cl2)
    s2 = simulate.summary(cl2, fl2)
    assert s2["propellant_kg"] == pytest.approx(sol.propellant_kg, abs=1e-6)
    assert s2["propellant_kg"] <= s["propellant_kg"]
    assert not beyond(s2["insertion_error"], CL_TOL), s2["insertion_error"]
    pk = peak_acs_usage(cl2, fl2)           # over the whole flight, not only the constrained window
    assert pk["rate_dps"] <= OMEGA_MAX_DPS * (1 + 1e-5)
    assert pk["accel_dps2"] <= ALPHA_MAX_DPS2 * (1 + 1e-5)


def test_closed_loop_non_convergence_raises(sc, seed, loop):
    _, _, s = seed
    with pytest.raises(OptimizationFailed) as exc:
        optimise_profile_at(loop, sc.profile.peg_start_s, profile_vector(sc), s["propellant_kg"],
                               max_iter=1)
    assert exc.value.status == "Maximum_Iterations_Exceeded"


# -- command -----------------------------------------------------------------------------------------

def _check_entry(R):
    assert isinstance(R["status"], str)
    for k in ("propellant_kg", "burn_time_s", "solve_s"):
        assert isinstance(R[k], float) and math.isfinite(R[k])
    assert set(R["insertion_error"]) == set(RESIM_TOL)
    assert all(math.isfinite(v) for v in R["insertion_error"].values())


def test_command_json_shape_and_figures(sc, tmp_path):
    """The end-to-end command, with the engage-time scan cut to the seed's engage time."""
    res = optimize_nominal(sc, max_scan_points=1)
    write_outputs(res, tmp_path, plots=True)
    d = json.loads(json.dumps(res.to_json()))
    assert {"wall_s", "optimal", "closed_loop_optimised", "seed_profile"} <= set(d)
    for k in ("optimal", "closed_loop_optimised", "seed_profile"):
        _check_entry(d[k])
    prop = {k: d[k]["propellant_kg"] for k in ("optimal", "closed_loop_optimised", "seed_profile")}
    assert prop["optimal"] <= prop["closed_loop_optimised"] <= prop["seed_profile"]
    assert not beyond(d["optimal"]["insertion_error"], RESIM_TOL)
    assert not beyond(d["closed_loop_optimised"]["insertion_error"], CL_TOL)
    g = d["gap"]
    assert g["seed_minus_optimal_kg"] == pytest.approx(g["peg_phase_loss_kg"] + g["pre_peg_loss_kg"])
    assert (tmp_path / "optimize_nominal.npz").exists() and (tmp_path / "optimize_nominal.json").exists()
    figs = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    assert figs == ["optimize_altitude_downrange.png", "optimize_mass.png", "optimize_pitch.png"]
    assert d["seed_profile"]["within_acs_limits"] and d["closed_loop_optimised"]["within_acs_limits"]


@pytest.mark.slow
def test_full_command_acceptance(sc):
    """Issue 6 acceptance with the full engage-time scan (about a minute)."""
    import types
    args = types.SimpleNamespace(case="baseline", sets=[], out=None, json=True, quiet=True, no_plots=True)
    d = cmd_optimize_nominal(args, sc)
    o, c, s = d["optimal"], d["closed_loop_optimised"], d["seed_profile"]
    assert o["propellant_kg"] <= s["propellant_kg"]
    assert c["propellant_kg"] <= s["propellant_kg"]
    assert not beyond(o["insertion_error"], RESIM_TOL)
    assert not beyond(c["insertion_error"], CL_TOL)
    assert o["solve_s"] <= 120.0 and c["solve_s"] <= 120.0
    assert c["acs_peak"]["rate_dps"] <= OMEGA_MAX_DPS * (1 + 1e-5)
    assert c["acs_peak"]["accel_dps2"] <= ALPHA_MAX_DPS2 * (1 + 1e-5)
