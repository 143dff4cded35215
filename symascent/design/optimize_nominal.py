"""Nominal ascent trajectory optimisation (``symascent optimize-nominal``).

Three trajectories from the pad to the Table 6.1 insertion conditions are compared:

``optimal``
    The propellant-optimal ascent (:mod:`symascent.design.ascent_opt`): direct multiple shooting of
    the point-mass ascent with free final time and the thrust direction as a controlled state,
    within the ACS limits, re-simulated from the pad through the truth model's rigid-body dynamics;
    the insertion errors reported are those of the re-simulation.

``closed_loop_optimised``
    The seed's closed loop with the open-loop profile (pitch-over angle, azimuth, slew ramp) optimised
    by Ipopt with exact AD gradients through the whole flight and the PEG engage time chosen by a
    1-D scan, within the same ACS limits (:mod:`symascent.design.profile_opt`,
    :mod:`symascent.design.profile_loop`).  The optimised profile is then flown by the standard
    closed-loop simulator.

``seed_profile``
    The closed loop with the scenario's own profile (the baseline reference).

ACS limits (chosen and justified in :mod:`symascent.design.acs_limits`): **8 deg/s and 5 deg/s²**, the
delivered peaks of the seed's nominal pitch-over rounded up.  Each closed-loop entry reports
``within_acs_limits``.

Results (baseline; ``symascent optimize-nominal``):

=========================  ================  ============  =====================
ascent                     propellant (kg)   burn (s)      solve (s, warm cache)
=========================  ================  ============  =====================
optimal                    2654.822          325.436       ≈ 4 (39 Ipopt iter.)
closed loop, optimised     2655.792          325.555       ≈ 27 (scan of 4)
closed loop, seed profile  2655.999          325.581       0.5 (one flight)
=========================  ================  ============  =====================

The gap of the seed's closed loop to the optimum is 1.18 kg (0.044 %).  PEG accounts for almost
none of it: the optimal ascent flown from the seed run's own state at PEG engagement (13 s) uses
only 0.007 kg less than PEG does from there.  The gap is spent before PEG: the optimal pitch-over
is bang–coast–bang at the full 5 deg/s² and 8 deg/s and reaches the PEG attitude at ≈ 11.9 s,
about 1 s before the seed's (and every second spent at a steep attitude costs ≈ 0.9 kg).  The
closed loop cannot follow that: the commanded trapezoid has no acceleration feed-forward, so the
PD attitude loop overshoots the commanded rate by ≈ 8 % and the commanded acceleration by ≈ 27 %,
and any mismatch δ between the pitch-over end attitude and PEG's first command gives an
engagement transient of ω_n² δ ≈ 10 deg/s² per degree.  Within the limits the best profile
(PEG at 12.8 s, θ_PO = 58.28°, azimuth 292.83°, ramp 1.87 s; truth peaks exactly 8 deg/s and
5 deg/s²) saves 0.21 kg; PEG at 12.7 s cannot meet the limits at all.

Non-convergence raises :class:`OptimizationFailed` with Ipopt's return status (and so do a
re-simulation that misses the targets and an optimised closed loop outside the insertion
tolerances).  The result is a :class:`NominalOptimisation`; the CLI (:mod:`symascent.cli.optimize`)
writes its arrays and figures.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import ClosedLoop
from symascent.config.scenario import Scenario
from symascent.config.units import DEG
from symascent.design.acs_limits import ALPHA_MAX_DPS2, OMEGA_MAX_DPS, peak_acs_usage
from symascent.design.ascent_opt import OptimalAscent, closed_loop_guess, resimulate, solve_optimal
from symascent.design.ipopt import OptimizationFailed
from symascent.design.jsonable import jsonable
from symascent.design.profile_loop import ProfileLoop, with_profile
from symascent.design.profile_opt import optimise_closed_loop

#: insertion tolerances of the closed-loop nominal (magnitudes of the seed's Table 6.1 errors)
CLOSED_LOOP_TOLERANCES = {"altitude_m": 0.3, "speed_mps": 0.03, "fpa_deg": 0.007,
                          "inclination_deg": 1e-4, "raan_deg": 1e-4}
#: required accuracy of the re-simulated optimal ascent
RESIM_TOLERANCES = {"altitude_m": 1.0, "speed_mps": 0.05, "fpa_deg": 0.01,
                    "inclination_deg": 1e-3, "raan_deg": 1e-3}


def closed_loop_entry(cl: ClosedLoop, fl, status: str, solve_s: float) -> dict:
    """The summary of one closed-loop nominal: propellant, burn time, insertion errors, profile, ACS peaks."""
    s = simulate.summary(cl, fl)
    p = cl.scenario.profile
    dur = p.peg_start_s - p.vertical_rise_s
    w_pk = p.pitch_angle_deg / (dur - p.slew_ramp_s)
    pk = peak_acs_usage(cl, fl)
    return {"status": status, "propellant_kg": s["propellant_kg"], "burn_time_s": s["burn_time_s"],
            "insertion_error": s["insertion_error"], "solve_s": solve_s,
            "profile": {"pitch_angle_deg": p.pitch_angle_deg, "azimuth_deg": p.azimuth_deg,
                        "slew_ramp_s": p.slew_ramp_s, "peg_start_s": p.peg_start_s,
                        "commanded_peak_rate_dps": w_pk, "commanded_accel_dps2": w_pk / p.slew_ramp_s},
            "acs_peak": pk,
            "within_acs_limits": bool(pk["rate_dps"] <= OMEGA_MAX_DPS * (1 + 1e-5)
                                      and pk["accel_dps2"] <= ALPHA_MAX_DPS2 * (1 + 1e-5))}


def beyond(err: dict, tol: dict) -> dict:
    """The entries of err beyond tol (empty if all within)."""
    return {k: err[k] for k in tol if not abs(err[k]) <= tol[k]}



@dataclass
class NominalOptimisation:
    """The three ascents (their summaries are the ``--json`` entries), the gap analysis and the solutions
    and flights behind them (for the arrays and figures the CLI writes)."""
    wall_s: float
    optimal: dict
    closed_loop_optimised: dict
    seed_profile: dict
    limits: dict                 # omega_max_dps, alpha_max_dps2
    gap: dict                    # where the seed's extra propellant goes (kg)
    scenario: Scenario
    ascent: OptimalAscent        # the optimal ascent's NLP solution
    resimulation: dict           # its re-simulation (:func:`~symascent.design.ascent_opt.resimulate`)
    seed: tuple                  # (ClosedLoop, Flight) of the seed profile
    optimised: tuple             # (ClosedLoop, Flight) of the optimised closed-loop profile

    def to_json(self) -> dict:
        """The ``--json`` summary (plain Python numbers, lists and dicts)."""
        return jsonable({"wall_s": self.wall_s, "optimal": self.optimal,
                         "closed_loop_optimised": self.closed_loop_optimised, "seed_profile": self.seed_profile,
                         "limits": self.limits, "gap": self.gap})


def optimal_entry(opt: OptimalAscent, rs: dict) -> dict:
    """The summary of the optimal ascent, with the re-simulation's insertion errors and its agreement
    with the transcription at the nodes."""
    Xr = rs["X"][:: 4][: len(opt.t)]
    return {"status": opt.status, "propellant_kg": opt.propellant_kg, "burn_time_s": opt.burn_time_s,
            "insertion_error": rs["insertion_error"], "solve_s": opt.solve_s,
            "iterations": opt.iterations,
            "resimulation": {"max_position_diff_m": float(np.abs(Xr[:, 0:3] - opt.X[:, 0:3]).max()),
                             "max_velocity_diff_mps": float(np.abs(Xr[:, 3:6] - opt.X[:, 3:6]).max())},
            "peak_rate_dps": float(np.linalg.norm(opt.X[:, 10:13], axis=1).max() / DEG),
            "peak_accel_dps2": float(np.linalg.norm(opt.A, axis=1).max() / DEG)}


def optimize_nominal(sc: Scenario, say=lambda msg: None, max_scan_points: int = 12) -> NominalOptimisation:
    """The three ascents and the gap analysis; ``say`` receives one progress line per stage.

    ``max_scan_points`` bounds the engage-time scan of the closed-loop profile (1: the scenario's
    own engage time only)."""
    t_wall = time.perf_counter()
    lim = {"omega_max_dps": OMEGA_MAX_DPS, "alpha_max_dps2": ALPHA_MAX_DPS2}

    # seed profile, closed loop
    t0 = time.perf_counter()
    cl_seed = ClosedLoop(sc)
    fl_seed = simulate.nominal(cl_seed)
    seed = closed_loop_entry(cl_seed, fl_seed, "simulated", time.perf_counter() - t0)
    say(f"seed profile: propellant {seed['propellant_kg']:.3f} kg, burn {seed['burn_time_s']:.3f} s")

    # optimal ascent and its independent re-simulation
    opt = solve_optimal(sc, guess=(cl_seed, fl_seed))
    rs = resimulate(sc, opt)
    miss = beyond(rs["insertion_error"], RESIM_TOLERANCES)
    if miss:
        raise OptimizationFailed("optimal ascent", "Resimulation_Missed_Targets",
                                 f"re-simulated insertion errors {miss} beyond {RESIM_TOLERANCES}")
    optimal = optimal_entry(opt, rs)
    say(f"optimal: {opt.status} in {opt.solve_s:.2f} s ({opt.iterations} iterations), propellant "
        f"{opt.propellant_kg:.3f} kg, burn {opt.burn_time_s:.3f} s")

    # PEG's share of the gap: optimal ascent from the seed run's state at PEG engagement
    t_e = sc.profile.peg_start_s
    x_e = closed_loop_guess(cl_seed, fl_seed, np.array([t_e]))[0]
    opt_e = solve_optimal(sc, guess=(cl_seed, fl_seed), start=(t_e, x_e))

    # optimised open-loop profile for the closed loop
    loop = ProfileLoop(sc)
    res = optimise_closed_loop(sc, loop, prop_ref=seed["propellant_kg"], max_points=max_scan_points)
    b = res.best
    sc_opt = with_profile(sc, b.p3, b.t_peg)
    cl_opt = ClosedLoop(sc_opt)
    fl_opt = simulate.nominal(cl_opt)
    clo = closed_loop_entry(cl_opt, fl_opt, b.status, res.solve_s)
    clo["scan"] = [{"peg_start_s": s.t_peg, "status": s.status, "propellant_kg": s.propellant_kg,
                    "iterations": s.iterations, "solve_s": s.solve_s,
                    "pitch_angle_deg": float(s.p3[0] / DEG), "azimuth_deg": float(s.p3[1] / DEG),
                    "slew_ramp_s": float(s.p3[2])} for s in res.scan]
    miss = beyond(clo["insertion_error"], CLOSED_LOOP_TOLERANCES)
    if miss:
        raise OptimizationFailed("closed-loop profile", "Insertion_Tolerance_Violated",
                                 f"insertion errors {miss} beyond {CLOSED_LOOP_TOLERANCES}")
    say(f"closed loop optimised: PEG at {b.t_peg:g} s, pitch {clo['profile']['pitch_angle_deg']:.3f} deg, "
        f"azimuth {clo['profile']['azimuth_deg']:.3f} deg, ramp {b.p3[2]:.3f} s: propellant "
        f"{clo['propellant_kg']:.3f} kg ({res.solve_s:.1f} s)")

    gap = {"seed_minus_optimal_kg": seed["propellant_kg"] - opt.propellant_kg,
           "optimised_minus_optimal_kg": clo["propellant_kg"] - opt.propellant_kg,
           "saved_by_profile_kg": seed["propellant_kg"] - clo["propellant_kg"],
           "peg_phase_loss_kg": seed["propellant_kg"] - opt_e.propellant_kg,
           "pre_peg_loss_kg": opt_e.propellant_kg - opt.propellant_kg,
           "optimal_from_seed_engagement_kg": opt_e.propellant_kg,
           "optimal_from_seed_engagement_status": opt_e.status}
    say(f"gap seed - optimal {gap['seed_minus_optimal_kg']:.3f} kg: PEG phase {gap['peg_phase_loss_kg']:.4f} kg, "
        f"open-loop phase {gap['pre_peg_loss_kg']:.3f} kg; profile optimisation saves "
        f"{gap['saved_by_profile_kg']:.3f} kg")
    return NominalOptimisation(time.perf_counter() - t_wall, optimal, clo, seed, lim, gap, sc, opt, rs,
                               (cl_seed, fl_seed), (cl_opt, fl_opt))
