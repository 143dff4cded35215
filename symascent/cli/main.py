"""symascent: statistical analysis and design of launch-vehicle ascent GN&C (nominal, LinCov, Monte Carlo, sizing).

Usage: symascent COMMAND [--case] [--set k=v] [--out DIR] [--json] [--quiet].

Bad input exits with status 2 and a one-line message naming the key or value at fault.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

from symascent.cli.argtypes import nonnegative_int, positive_int
from symascent.cli.verify import add_until_ci_arguments, add_verify_arguments
from symascent.closedloop.flight import FlightFailed
from symascent.config.environment import CLOSED_LOOP_KIND, require_closed_loop
from symascent.config.scenario import ConfigError, InfeasibleGeometry, load, parse_value
from symascent.design.ipopt import OptimizationFailed
from symascent.montecarlo.runner import DEFAULT_BATCH

COMMANDS = ("nominal", "lincov", "montecarlo", "compare")


class ArgParser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2
        close_progress_line()
        print(f"symascent: error: {message}", file=sys.stderr)
        raise SystemExit(2)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults shown (except for flags and unset options); descriptions and examples kept as written."""

    def _get_help_string(self, action):
        if action.nargs == 0 or action.default in (None, argparse.SUPPRESS) or action.default == []:
            return action.help
        return super()._get_help_string(action)


def close_progress_line() -> None:
    """End the Monte Carlo progress line, if one is open, so that a message starts on its own line."""
    mod = sys.modules.get("symascent.cli.montecarlo")
    if mod is not None:
        mod.close_progress_line()


def _common(p, out=True, plots=True):
    p.add_argument("--case", default="baseline", help="built-in case (baseline, high_cost, low_cost, "
                   "nesc_two_stage) or a TOML path")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override any scenario key, e.g. --set control.damping=0.8 (repeatable)")
    if out:
        p.add_argument("--out", default=None, metavar="DIR", help="directory for results, plots and reports")
    p.add_argument("--json", action="store_true", help="print the machine-readable summary")
    p.add_argument("--quiet", action="store_true", help="no progress, warnings or human-readable output")
    if plots:
        p.add_argument("--no-plots", action="store_true", help="skip the figures")


#: name → (one-line description, example)
COMMAND_HELP = {
    "nominal": ("fly the error-free, noise-free nominal ascent and report its insertion errors",
                "symascent nominal --case baseline --out out/baseline"),
    "lincov": ("linear covariance analysis about the nominal (exact AD Jacobians, event shaping)",
               "symascent lincov --case high_cost --out out/high_cost"),
    "budget": ("exact error budget: each source group's share of every insertion 3-sigma",
               "symascent budget --out out/budget"),
    "size": ("cheapest sensor/actuator grades meeting 3-sigma requirements (Ipopt over the LinCov budget)",
             "symascent size --requirements studies/sizing/requirements.toml --no-montecarlo"),
    "optimize-nominal": ("propellant-optimal ascent (Ipopt) and the optimised closed-loop open-loop profile",
                         "symascent optimize-nominal --out out/optimize"),
    "montecarlo": ("compiled Monte Carlo of the same closed-loop map",
                   "symascent montecarlo -n 100 --seed 1 --out out/mc"),
    "compare": ("LinCov against Monte Carlo (Rose 2012 Tables 7.3-7.7 layout)",
                "symascent compare -n 500 --seed 1 --out out/compare"),
    "verify": ("verify probabilistic requirements from Monte Carlo samples (order statistics)",
               "symascent verify --requirements studies/sizing/requirements.toml"),
    "geometry": ("print the launch geometry: site, target plane, rotation angle, in-plane azimuth, offset",
                 "symascent geometry --set site.latitude_deg=10 "
                 "--set site.rotation_angle_deg=first_opportunity --set profile.azimuth_deg=in_plane"),
    "report": ("self-contained HTML report of one or more output folders",
               "symascent report out/baseline"),
    "sweep": ("LinCov (and optionally a small Monte Carlo) over a grid of scenario values, with the top error sources",
              "symascent sweep --set errors.slosh.frequency_radps=1.86,2.33,2.8 "
              "--set errors.gyro.bias_dph=0.03,0.06 --out out/sweep"),
}


def _sub(sub, name):
    desc, example = COMMAND_HELP[name]
    return sub.add_parser(name, help=desc, description=desc[0].upper() + desc[1:] + ".",
                          epilog=f"example:\n  {example}", formatter_class=HelpFormatter)


def parser() -> argparse.ArgumentParser:
    from symascent import __version__
    p = ArgParser(prog="symascent", description=__doc__.splitlines()[0], formatter_class=HelpFormatter,
                  epilog="example:\n  symascent nominal --case baseline --out out/baseline\n"
                         "run 'symascent COMMAND --help' for a command's options")
    p.add_argument("--version", action="version", version=f"symascent {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=ArgParser, metavar="COMMAND")
    _common(_sub(sub, "nominal"))
    _common(_sub(sub, "lincov"))
    _common(_sub(sub, "budget"))
    from symascent.cli.size import add_size_arguments
    q = _sub(sub, "size")
    _common(q)
    add_size_arguments(q)
    _common(_sub(sub, "optimize-nominal"))
    for name in ("montecarlo", "compare"):
        q = _sub(sub, name)
        _common(q)
        q.add_argument("-n", "--samples", type=positive_int, default=500, help="number of samples")
        q.add_argument("--seed", type=nonnegative_int, default=1,
                       help="root seed (sample i uses SeedSequence(seed).spawn index i)")
        q.add_argument("--batch", type=positive_int, default=DEFAULT_BATCH,
                       help="samples stepped together per kernel call")
        q.add_argument("--workers", type=positive_int, default=1, help="local worker processes")
        q.add_argument("--scheduler", default=None, help="Dask scheduler address ('local' starts a local cluster)")
        q.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
        q.add_argument("--keep-batches", action="store_true", help="keep --out/mc_batches/ after a complete run")
        q.add_argument("--rerun", type=nonnegative_int, default=None, metavar="I",
                       help="re-run sample I alone and print it")
        add_until_ci_arguments(q)
    q = _sub(sub, "verify")
    _common(q)
    add_verify_arguments(q)
    from symascent.cli.sweep import add_sweep_arguments
    add_sweep_arguments(_sub(sub, "sweep"))
    _common(_sub(sub, "geometry"), out=False, plots=False)
    q = _sub(sub, "report")
    q.add_argument("dirs", nargs="+", metavar="DIR", help="output folders written with --out")
    q.add_argument("--out", default=None, metavar="FILE",
                   help="HTML file to write (default: DIR/report.html for one folder, ./report.html for several)")
    return p


def check_out(path, option: str = "--out") -> None:
    """Bad-input check of an output directory before any work: it is created now if missing; a file in its
    place, a directory that cannot be created or one that is not writable is a ConfigError naming the option."""
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise ConfigError(f"{option}: '{path}' exists and is not a directory")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{option}: cannot create directory '{path}': {exc.strerror or exc}") from None
    if not os.access(d, os.W_OK | os.X_OK):
        raise ConfigError(f"{option}: directory '{path}' is not writable")


def _overrides(sets: list[str]) -> dict:
    out = {}
    for s in sets:
        if "=" not in s:
            raise ConfigError(f"--set: expected KEY=VALUE, got '{s}'")
        k, v = s.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def _say(args, msg):
    if not args.quiet and not args.json:
        print(msg)


def cmd_nominal(args, sc) -> dict:
    if sc.vehicle.kind != CLOSED_LOOP_KIND:          # an open-loop vehicle (NESC case 17)
        from symascent.cli.open_loop import cmd_nominal_open_loop
        return cmd_nominal_open_loop(args, sc)
    from symascent.closedloop import flight as simulate
    from symascent.closedloop.assembly import STATE, ClosedLoop
    from symascent.io import results
    t0 = time.perf_counter()
    cl = ClosedLoop(sc)
    fl = simulate.nominal(cl)
    summ = simulate.summary(cl, fl)
    wall = time.perf_counter() - t0
    if args.out:
        idx = fl.step_index()
        t = fl.times[idx]
        arrays = {"t_s": t, "z": fl.z[idx]}
        meta = results.metadata(sc, "nominal", summary=summ, wall_s=wall,
                                layout={b.name: [STATE.slice(b.name).start, STATE.slice(b.name).stop]
                                        for b in STATE.blocks})
        paths = results.save(args.out, "nominal", arrays, meta)
        _say(args, f"results: {paths[0]} {paths[1]}")
        if not args.no_plots:
            from symascent.plotting.nominal import nominal_figures
            figs = nominal_figures(cl, fl, Path(args.out) / "figures")
            _say(args, f"figures: {len(figs)} in {Path(args.out) / 'figures'}")
    _say(args, f"case {sc.meta.name}: burn time {summ['burn_time_s']:.3f} s, MECO mass "
               f"{summ['meco_mass_kg']:.2f} kg, propellant {summ['propellant_kg']:.2f} kg")
    for k, v in summ["insertion_error"].items():
        _say(args, f"  insertion error {k:16s} {v:+.6g}")
    return {"case": summ["case"], "wall_s": wall, **{k: v for k, v in summ.items() if k != "case"}}


def is_multiphase_case(case: str) -> bool:
    """A multi-phase launch benchmark scenario (its own schema, e.g. ``delta3_gto``) rather than a closed-loop one."""
    if case == "delta3_gto":
        return True
    p = Path(case)
    return p.suffix == ".toml" and p.exists() and "[[phases]]" in p.read_text()


def cmd_geometry(args, sc) -> dict:
    from symascent.config.geometry import describe
    g = describe(sc)
    s, t = g["site"], g["target_plane"]
    fo = g["first_opportunity_rotation_deg"]
    for line in (
            f"case {g['case']}: launch geometry",
            f"  site            latitude {s['latitude_deg']:.6f} deg, longitude {s['longitude_deg']:.6f} deg, "
            f"altitude {s['altitude_m']:.1f} m",
            f"  target plane    inclination {t['inclination_deg']:.6f} deg, RAAN {t['raan_deg']:.6f} deg "
            f"(reaches latitude {t['max_latitude_deg']:.6f} deg)",
            f"  rotation angle  {g['rotation_angle_deg']:.9f} deg at lift-off (first opportunity: northerly "
            f"{fo['northerly']:.9f} deg, southerly {fo['southerly']:.9f} deg)",
            f"  azimuth         {g['azimuth_deg']:.9f} deg (in-plane at the pad: {g['in_plane_azimuth_deg']:.9f} deg)",
            f"  plane offset    {g['plane_offset_m']:.3f} m (tolerance {g['plane_tolerance_m']:g} m)",
            f"  pass            {g['pass_direction']}, argument of latitude at the pad "
            f"{g['argument_of_latitude_deg']:.6f} deg"):
        _say(args, line)
    return g


def _error(exc) -> int:
    close_progress_line()
    if isinstance(exc, InfeasibleGeometry):       # a flight that cannot succeed: a named failure, status 1
        print(f"symascent: failed: target plane cannot contain the pad at t = 0.00 s in phase vertical_rise "
              f"({exc})", file=sys.stderr)
        return 1
    print(f"symascent: error: {exc}", file=sys.stderr)
    return 2


def _load(args):
    """The scenario, with load-time warnings (an off-plane geometry) as one line each on stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc = load(args.case, _overrides(args.sets))
    for w in caught:
        if not args.quiet:
            print(f"symascent: warning: {w.message}", file=sys.stderr)
    return sc


def _compile_messages(args) -> None:
    """Kernel compiles announced on stderr (io/compile.py's logger) unless --quiet."""
    import logging

    from symascent.io.compile import log
    for h in [h for h in log.handlers if getattr(h, "symascent_cli", False)]:
        log.removeHandler(h)
    if getattr(args, "quiet", False):
        log.setLevel(logging.WARNING)
        return
    h = logging.StreamHandler(sys.stderr)
    h.symascent_cli = True
    h.setFormatter(logging.Formatter("%(message)s"))
    log.addHandler(h)
    log.setLevel(logging.INFO)
    log.propagate = False


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["report"] and not {"-h", "--help"} & set(argv):      # no scenario to load
        from symascent.cli.verify import cmd_report
        return cmd_report(argv[1:])
    args = parser().parse_args(argv)
    _compile_messages(args)
    if args.command == "optimize-nominal" and is_multiphase_case(args.case):
        from symascent.cli.delta3 import cmd_optimize_delta3
        try:
            if args.out:
                check_out(args.out)
            out = cmd_optimize_delta3(args, args.case)
        except ConfigError as exc:
            return _error(exc)
        if args.json:
            print(json.dumps(out))
        return 0
    try:
        sc = _load(args)
        if args.command != "nominal":             # the other commands fly the closed loop
            require_closed_loop(sc, args.command)
        if getattr(args, "out", None):            # before any work: a bad --out must not cost a run
            check_out(args.out)
    except ConfigError as exc:
        return _error(exc)
    handler = {"nominal": cmd_nominal, "geometry": cmd_geometry}.get(args.command)
    if args.command == "lincov":
        from symascent.cli.lincov import cmd_lincov as handler
    elif args.command == "budget":
        from symascent.cli.budget import cmd_budget as handler
    elif args.command == "size":
        from symascent.cli.size import cmd_size as handler
    elif args.command == "optimize-nominal":
        from symascent.cli.optimize import cmd_optimize_nominal as handler
    elif args.command in ("montecarlo", "compare"):
        from symascent.cli import montecarlo as mc_cli
        handler = mc_cli.cmd_montecarlo if args.command == "montecarlo" else mc_cli.cmd_compare
    elif args.command == "verify":
        from symascent.cli.verify import cmd_verify as handler
    elif args.command == "sweep":
        from symascent.cli.sweep import cmd_sweep as handler
    try:
        out = handler(args, sc)
    except ConfigError as exc:        # bad input: one line naming the key or option, status 2
        return _error(exc)
    except (FlightFailed, OptimizationFailed) as exc:     # a physical or solver failure, named: status 1
        close_progress_line()
        print(f"symascent: failed: {exc}", file=sys.stderr)
        return 1
    # anything else is a bug and keeps its traceback
    if getattr(args, "out", None):                               # a self-contained HTML report of the run
        from symascent.io.report import write_report
        write_report(args.out)
    if args.json:
        print(json.dumps(out))
    if args.command == "verify":                                  # 1: a requirement fails, 3: undecided
        from symascent.cli.verify import exit_status
        return exit_status(out)
    if args.command == "sweep":                                   # 1: every grid point failed
        from symascent.cli.sweep import exit_status as sweep_status
        return sweep_status(out)
    return 0
