"""``symascent nominal`` of an open-loop vehicle (``vehicle.kind = "nesc_two_stage"``, e.g. ``--case
nesc_two_stage``): fly it, print the event times, final orbit and max dynamic pressure, and with ``--out``
write ``nominal.npz``/``nominal.json`` (histories and metadata) and the figures.  ``--json``: the summary,
schema ``symascent/io/schemas/nominal_open_loop.json``."""
from __future__ import annotations

import time
from pathlib import Path

from symascent.config.environment import table_path
from symascent.config.scenario import ConfigError
from symascent.truth.earth import twostage
from symascent.truth.earth.dml import DmlError

#: scenario key -> the two-stage model it holds
TABLES = {"aero_tables": "aero", "mass_tables": "inertia", "propulsion_tables": "prop"}


def report_lines(s: dict) -> list[str]:
    """The human-readable summary."""
    e, o = s["events"], s["orbit"]
    return [f"case {s['case']}: {s['vehicle']} open loop, flown to {e['end_s']:.2f} s in {s['wall_s']:.2f} s",
            f"  stage-1 burnout  {e['stage1_burnout_s']:9.3f} s",
            f"  staging          {e['staging_s']:9.3f} s (stage-2 ignition)",
            f"  stage-2 burnout  {e['stage2_burnout_s']:9.3f} s, mass {s['final_mass_kg']:.1f} kg",
            f"  max dynamic pressure {s['max_qbar_pa'] / 1e3:.1f} kPa at {s['t_max_qbar_s']:.2f} s",
            f"  orbit at stage-2 burnout: perigee {o['perigee_alt_m'] / 1e3:.1f} km, apogee "
            f"{o['apogee_alt_m'] / 1e3:.1f} km, inclination {o['inclination_deg']:.3f} deg"]


def cmd_nominal_open_loop(args, sc) -> dict:
    from symascent.closedloop import open_loop
    from symascent.io import results
    t0 = time.perf_counter()
    for key, kind in TABLES.items():      # a file that is not the DAVE-ML model the vehicle reads: bad input
        try:
            twostage.check_model(kind, table_path(getattr(sc.vehicle, key)))
        except DmlError as exc:
            raise ConfigError(f"vehicle.{key}: {exc}") from None
    fl = open_loop.fly(sc)
    wall = time.perf_counter() - t0
    summ = {**fl.summary, "wall_s": wall}
    quiet = args.quiet or args.json
    if args.out:
        meta = results.metadata(sc, "nominal", summary=summ, wall_s=wall)
        paths = results.save(args.out, "nominal", fl.history, meta)
        if not quiet:
            print(f"results: {paths[0]} {paths[1]}")
        if not args.no_plots:
            from symascent.plotting.open_loop import open_loop_figures
            figs = open_loop_figures(fl.history, summ["events"], Path(args.out) / "figures", sc.meta.name)
            if not quiet:
                print(f"figures: {len(figs)} in {Path(args.out) / 'figures'}")
    if not quiet:
        for line in report_lines(summ):
            print(line)
    return summ
