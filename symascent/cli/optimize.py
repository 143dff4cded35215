"""``symascent optimize-nominal``: its handler, and the results file and figures it writes to ``--out``."""
from __future__ import annotations

from pathlib import Path

from symascent.config.scenario import Scenario
from symascent.design.optimize_nominal import NominalOptimisation, optimize_nominal
from symascent.io import results

#: layout of the optimal ascent's state x
X_LAYOUT = ["r_i"] * 3 + ["v_i"] * 3 + ["m"] + ["u_i"] * 3 + ["omega_i"] * 3


def write_outputs(res: NominalOptimisation, out, plots: bool = True, say=lambda msg: None) -> None:
    """``optimize_nominal.npz/.json`` (the three ascents' histories, the summary as metadata) and, with
    ``plots``, the three comparison figures in ``out/figures``."""
    sc, opt, rs = res.scenario, res.ascent, res.resimulation
    arrays = {"optimal_t_s": opt.t, "optimal_x": opt.X, "optimal_alpha_radps2": opt.A,
              "optimal_resim_t_s": rs["t"], "optimal_resim_x": rs["X"]}
    for key, (_, f_) in (("seed", res.seed), ("closed_loop_optimised", res.optimised)):
        idx = f_.step_index()
        arrays[f"{key}_t_s"] = f_.times[idx]
        arrays[f"{key}_z"] = f_.z[idx]
    meta = results.metadata(sc, "optimize_nominal", summary=res.to_json(), x_layout=X_LAYOUT)
    paths = results.save(out, "optimize_nominal", arrays, meta)
    say(f"results: {paths[0]} {paths[1]}")
    if plots:
        from symascent.plotting.trajectory import flight_history, optimal_history, optimize_figures
        H = {"optimal": optimal_history(sc, rs), "closed_loop_optimised": flight_history(*res.optimised),
             "seed_profile": flight_history(*res.seed)}
        figs = optimize_figures(H, Path(out) / "figures", f" ({sc.meta.name})")
        say(f"figures: {len(figs)} in {Path(out) / 'figures'}")


def cmd_optimize_nominal(args, sc: Scenario) -> dict:
    """``symascent optimize-nominal``: the --json dict (raises
    :class:`~symascent.design.ipopt.OptimizationFailed`)."""
    quiet = getattr(args, "quiet", False) or getattr(args, "json", False)
    say = (lambda msg: None) if quiet else print
    res = optimize_nominal(sc, say=say)
    out = getattr(args, "out", None)
    if out is not None:
        write_outputs(res, out, plots=not getattr(args, "no_plots", False), say=say)
    return res.to_json()
