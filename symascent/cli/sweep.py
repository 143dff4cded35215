"""``symascent sweep --set KEY=V1,V2,… [--set …]``: LinCov (and with ``-n`` a small Monte Carlo) over the
grid of scenario values (:mod:`symascent.analysis.sweep`), serial or on Dask."""
from __future__ import annotations

import argparse
from pathlib import Path

from symascent.cli.argtypes import nonnegative_int, positive_int
from symascent.montecarlo.runner import DEFAULT_BATCH


def mc_size(text: str) -> int:
    """-n: 0 (LinCov only) or at least 2 samples."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 0 or an integer of at least 2, got '{text}'") from None
    if v < 0 or v == 1:
        raise argparse.ArgumentTypeError(f"expected 0 (LinCov only) or an integer of at least 2, got '{text}'")
    return v


def add_sweep_arguments(q) -> None:
    q.add_argument("--case", default="baseline", help="built-in case (baseline, high_cost, low_cost) or a TOML path")
    q.add_argument("--set", dest="axes", action="append", default=[], metavar="KEY=V1,V2,...", required=True,
                   help="a swept scenario key and its values, comma-separated (repeatable: the grid is the cartesian "
                        "product; one value fixes a key), e.g. --set errors.slosh.frequency_radps=1.86,2.33,2.8")
    q.add_argument("--out", default=None, metavar="DIR", help="directory for the tables, figures and report")
    q.add_argument("--json", action="store_true", help="print the machine-readable summary")
    q.add_argument("--quiet", action="store_true", help="no progress, warnings or human-readable output")
    q.add_argument("--no-plots", action="store_true", help="skip the figures")
    q.add_argument("-n", "--samples", type=mc_size, default=0,
                   help="Monte Carlo samples at every point beside LinCov (0: LinCov only)")
    q.add_argument("--seed", type=nonnegative_int, default=1, help="root seed of the Monte Carlo (same at every point)")
    q.add_argument("--batch", type=positive_int, default=DEFAULT_BATCH, help="Monte Carlo samples stepped together")
    q.add_argument("--top", type=positive_int, default=3, help="error-budget contributors kept per output and point")
    q.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the points as Dask tasks on this scheduler ('local' starts a local cluster)")
    q.add_argument("--workers", type=positive_int, default=1,
                   help="local worker processes, one point each (with --scheduler local: the cluster's workers)")
    q.set_defaults(sets=[])          # the base case is loaded without overrides; the axes are checked here


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def cmd_sweep(args, sc) -> dict:
    import sys

    from symascent.analysis import sweep
    from symascent.analysis.sweep_tables import write_tables
    from symascent.io import results
    quiet = args.quiet or args.json
    say = (lambda *a: None) if quiet else print
    axes = sweep.parse_axes(args.axes)
    pts, warns = sweep.grid_points(args.case, axes)          # every bad key or value before any work
    if not args.quiet:
        for w in warns:
            print(f"symascent: warning: {w}", file=sys.stderr)
    say(f"case {sc.meta.name}: sweep of {len(pts)} point(s) over " + ", ".join(k for k, _ in axes)
        + (f" on Dask ({args.scheduler})" if args.scheduler else ""))

    def progress(p, done, total):
        vals = ", ".join(f"{k}={_fmt(v)}" for k, v in p["values"].items())
        ins = p["insertion_3sigma"]
        what = (f"failed: {p['failed']}" if p["failed"] else
                f"3σ altitude {ins['altitude_m']:.4g} m, speed {ins['speed_mps']:.4g} m/s, "
                f"burn time {ins['burn_time_s']:.4g} s")
        say(f"  [{done}/{total}] {vals}: {sum(p['wall_s'].values()):.1f} s, {p['compiled_kernels']} kernel(s) "
            f"compiled; {what}")

    res = sweep.run(args.case, axes, n_mc=args.samples, seed=args.seed, batch=args.batch, top=args.top,
                    scheduler=args.scheduler, workers=args.workers, progress=progress)
    out = res.to_json()
    say(f"sweep: {len(res.points)} point(s) in {res.wall_s:.1f} s ({res.wall_s / len(res.points):.1f} s per point), "
        f"{res.compiled_kernels} kernel(s) compiled")
    if args.out:
        warns = res.warnings + [f"point {f['index']} failed: {f['reason']}" for f in res.failed]
        meta = results.metadata(sc, "sweep", summary=out, seed=args.seed, columns=res.columns(), wall_s=res.wall_s,
                                warnings=warns)
        paths = results.save(args.out, "sweep", res.arrays(), meta)
        paths = list(paths) + write_tables(res, args.out)
        say("results: " + " ".join(str(p) for p in paths))
        if not args.no_plots:
            from symascent.plotting.sweep import sweep_figures
            figs = sweep_figures(res, Path(args.out) / "figures", top=args.top)
            say(f"figures: {len(figs)} in {Path(args.out) / 'figures'}")
    if res.failed and not args.quiet:
        f = res.failed[0]
        what = "failed: every grid point failed" if len(res.failed) == len(res.points) else \
            f"warning: {len(res.failed)} of {len(res.points)} grid point(s) failed"
        print(f"symascent: {what}, e.g. point {f['index']}: {f['reason']}", file=sys.stderr)
    return out


def exit_status(out: dict) -> int:
    """0 when at least one grid point flew (failed points are marked, as failed Monte Carlo samples are);
    1 when every point failed."""
    return 1 if out["n_failed"] == out["n_points"] else 0
