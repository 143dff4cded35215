"""Command-line interface: ``symascent <command> [--case] [--set k=v] [--out DIR] [--json] [--quiet]``.

Bad input exits with status 2 and a one-line message naming the key or value at fault.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from symascent.cli.verify import add_until_ci_arguments, add_verify_arguments
from symascent.closedloop.flight import FlightFailed
from symascent.config.scenario import ConfigError, load, parse_value
from symascent.design.ipopt import OptimizationFailed

COMMANDS = ("nominal", "lincov", "montecarlo", "compare")


class ArgParser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2
        print(f"symascent: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _common(p):
    p.add_argument("--case", default="baseline", help="built-in case (baseline, high_cost, low_cost) or a TOML path")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override any scenario key, e.g. --set control.damping=0.8 (repeatable)")
    p.add_argument("--out", default=None, help="directory for results, plots and reports")
    p.add_argument("--json", action="store_true", help="print the machine-readable summary")
    p.add_argument("--quiet", action="store_true", help="no progress or human-readable output")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")


def parser() -> argparse.ArgumentParser:
    p = ArgParser(prog="symascent", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=ArgParser)
    _common(sub.add_parser("nominal", help="fly the error-free nominal ascent"))
    _common(sub.add_parser("lincov", help="linear covariance analysis about the nominal"))
    _common(sub.add_parser("budget", help="exact error budget: each source group's share of every 3σ"))
    from symascent.cli.size import add_size_arguments
    q = sub.add_parser("size", help="cheapest hardware grades meeting 3σ requirements (Ipopt over LinCov)")
    _common(q)
    add_size_arguments(q)
    _common(sub.add_parser("optimize-nominal",
                           help="propellant-optimal ascent (Ipopt) and optimised closed-loop profile"))
    for name, hlp in (("montecarlo", "compiled Monte Carlo of the same closed-loop map"),
                      ("compare", "LinCov against Monte Carlo (seed Tables 7.3-7.7)")):
        q = sub.add_parser(name, help=hlp)
        _common(q)
        q.add_argument("-n", "--samples", type=_positive_int, default=500, help="number of samples")
        q.add_argument("--seed", type=int, default=1, help="root seed (sample i uses SeedSequence(seed).spawn index i)")
        q.add_argument("--batch", type=_positive_int, default=50, help="samples stepped together per kernel call")
        q.add_argument("--workers", type=_positive_int, default=1, help="local worker processes")
        q.add_argument("--scheduler", default=None, help="Dask scheduler address ('local' starts a local cluster)")
        q.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
        q.add_argument("--keep-batches", action="store_true", help="keep --out/mc_batches/ after a complete run")
        q.add_argument("--rerun", type=int, default=None, metavar="I", help="re-run sample I alone and print it")
        add_until_ci_arguments(q)
    q = sub.add_parser("verify", help="verify probabilistic requirements from Monte Carlo samples (order statistics)")
    _common(q)
    add_verify_arguments(q)
    sub.add_parser("report",
                   help="self-contained HTML report of output folders: symascent report DIR [DIR …] [--out FILE]")
    return p


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got '{text}'") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got '{text}'")
    return v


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
    if argv[:1] == ["report"]:                                   # no scenario to load
        from symascent.cli.verify import cmd_report
        return cmd_report(argv[1:])
    args = parser().parse_args(argv)
    _compile_messages(args)
    if args.command == "optimize-nominal" and is_multiphase_case(args.case):
        from symascent.cli.delta3 import cmd_optimize_delta3
        try:
            out = cmd_optimize_delta3(args, args.case)
        except ConfigError as exc:
            print(f"symascent: error: {exc}", file=sys.stderr)
            return 2
        if args.json:
            print(json.dumps(out))
        return 0
    try:
        sc = load(args.case, _overrides(args.sets))
    except ConfigError as exc:
        print(f"symascent: error: {exc}", file=sys.stderr)
        return 2
    handler = {"nominal": cmd_nominal}.get(args.command)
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
    try:
        out = handler(args, sc)
    except ConfigError as exc:        # bad input: one line naming the key or option, status 2
        print(f"symascent: error: {exc}", file=sys.stderr)
        return 2
    except (FlightFailed, OptimizationFailed) as exc:     # a physical or solver failure, named: status 1
        print(f"symascent: failed: {exc}", file=sys.stderr)
        return 1
    # anything else is a bug and keeps its traceback
    if args.out:                                                 # a self-contained HTML report of the run
        from symascent.io.report import write_report
        write_report(args.out)
    if args.json:
        print(json.dumps(out))
    return 0
