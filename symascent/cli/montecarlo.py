"""``symascent montecarlo`` and ``symascent compare``."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from symascent import lincov, montecarlo
from symascent.analysis import compare
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.config.scenario import ConfigError
from symascent.io import results
from symascent.montecarlo.statistics import measurement_counts

_LINE = {"open": False}


def close_progress_line() -> None:
    """End an unfinished progress line (before an error message, which must start on its own line)."""
    if _LINE["open"]:
        sys.stderr.write("\n")
        sys.stderr.flush()
        _LINE["open"] = False


def progress_bar(done: int, total: int, t0: float) -> None:
    """One progress line on stderr, rewritten in place."""
    el = time.perf_counter() - t0
    eta = el / max(done, 1) * (total - done)
    bar = "#" * int(30 * done / total)
    sys.stderr.write(f"\rmontecarlo [{bar:<30s}] {done}/{total} samples  {el:6.1f} s elapsed  ETA {eta:6.1f} s")
    sys.stderr.flush()
    _LINE["open"] = True
    if done == total:
        close_progress_line()


class Progress:
    """The runner's progress callback: remembers how many samples were already done when it first reported
    (the ones a ``--resume`` loaded rather than computed) and forwards to the bar unless quiet."""

    def __init__(self, show: bool):
        self.show, self.resumed = show, None

    def __call__(self, done: int, total: int, t0: float) -> None:
        if self.resumed is None:
            self.resumed = done
        if self.show:
            progress_bar(done, total, t0)


def _mc(args, sc):
    if args.resume and not args.out:
        raise ConfigError("--resume: needs --out DIR (where the interrupted run wrote its batches)")
    t0 = time.perf_counter()
    resumed = 0
    if getattr(args, "until_ci", None) is not None:             # precision-driven sample count
        from symascent.analysis.verify import run_until_ci
        if args.resume or args.scheduler:
            raise ConfigError("--until-ci: cannot be combined with --resume or --scheduler")
        cl = ClosedLoop(sc)
        fl = simulate.nominal(cl)
        data, st, prec = run_until_ci(sc, cl, fl, args.until_ci, args.samples, args.seed, args.batch,
                                      args.workers, args.max_n, quiet=args.quiet or args.json)
        st.extra["until_ci"] = prec
    else:
        prog = Progress(show=not (args.quiet or args.json))
        try:
            data = montecarlo.run(sc, args.samples, args.seed, batch=args.batch, workers=args.workers,
                                  scheduler=args.scheduler, out=args.out, resume=args.resume, progress=prog,
                                  keep_batches=getattr(args, "keep_batches", False))
        except BaseException:
            close_progress_line()             # a failure's message on its own line, not on the bar's
            raise
        resumed = prog.resumed or 0
        cl = ClosedLoop(sc)
        fl = simulate.nominal(cl)
        st = montecarlo.statistics(cl, fl, data, args.seed)
    wall = time.perf_counter() - t0
    st.wall_s = wall
    st.extra["n_resumed"] = int(resumed)          # loaded from --out by --resume, not computed now
    # aided navigation: the measurements of every sample, summed (the gate's rejections = delivered − accepted;
    # forced: fixes with a component used without the gate by the gate-recovery rule, sensors.gate_recovery_after)
    meas = {k[len("measured_"):]: data[k] for k in data if k.startswith("measured_")}
    if meas:
        st.extra["measurements"] = {n: measurement_counts(c) for n, c in meas.items()}
    st.samples_per_s = (len(data["ok"]) - resumed) / wall      # over the samples computed in this run
    failed = [{"index": int(i), "reason": str(r)}
              for i, r, ok in zip(data["indices"], data["reason"], data["ok"]) if not ok]
    st.failed = failed
    if args.out:
        keep = ("indices", "ok", "sources", "t_fc", "t_meco", "z_key") + tuple(
            k for k in data if k.startswith("measured_"))
        results.save(args.out, "montecarlo", {k: data[k] for k in keep},
                     results.metadata(sc, "montecarlo", summary=st.to_json(), seed=args.seed,
                                      failed=failed))
    return cl, fl, data, st


def _rerun(args, sc) -> dict:
    r = montecarlo.run_batch(sc, args.seed, [args.rerun], 1)
    zm = r["z_key"][0, -1]
    u = STATE.unpack(zm)
    from symascent.math import orbit
    return {"index": args.rerun, "seed": args.seed, "ok": bool(r["ok"][0]), "reason": str(r["reason"][0]),
            "t_fine_count_s": float(r["t_fc"][0]), "burn_time_s": float(r["t_meco"][0]),
            "meco_mass_kg": float(u["m"][0]), "insertion": orbit.insertion_dict(u["r_i"], u["v_i"], sc.planet.radius_m)}


def _mc_figures(cl, fl, data, outdir: Path, case: str) -> list:
    """The Monte Carlo's own dispersion figures (the LinCov figure set drawn from the MC σ histories)
    and its altitude hair plot."""
    from types import SimpleNamespace

    from symascent.plotting.covariance import hair_plot, lincov_figures
    ov = montecarlo.sigma_histories(fl, data, cl)
    res = SimpleNamespace(t=ov["t"], sigma_disp=ov["sigma_disp"], sigma_nav=ov["sigma_nav"],
                          sigma_out=ov["sigma_out"], sigma_filter=None, nominal=fl)
    return lincov_figures(res, outdir, label="MC", case=case, prefix="mc") + [hair_plot(fl, data, outdir, case=case)]


def cmd_montecarlo(args, sc) -> dict:
    if args.rerun is not None:
        out = _rerun(args, sc)
        if not args.json and not args.quiet:
            print(json.dumps(out, indent=1))
        return out
    cl, fl, data, st = _mc(args, sc)
    pub = st.to_json()
    if args.out and not args.no_plots:
        _mc_figures(cl, fl, data, Path(args.out) / "figures", sc.meta.name)
    if not args.json and not args.quiet:
        res = f", {st.extra['n_resumed']} resumed" if st.extra.get("n_resumed") else ""
        print(f"case {sc.meta.name}: {st.n_samples} samples ({st.n_failed} failed{res}) in {st.wall_s:.1f} s "
              f"({st.samples_per_s:.1f} computed samples/s); fractional error {100 * st.fractional_error:.2f} %")
        if "until_ci" in st.extra:
            u = st.extra["until_ci"]
            print(f"  --until-ci {u['rel']:g}: N = {u['n_reached']} ({'met' if u['met'] else 'cap reached'}; worst "
                  f"relative 95 % half-width {u['worst_rel_half_width']:.4f} at {u['worst_entry']})")
        for k, v in st.insertion_3sigma.items():
            print(f"  insertion 3σ {k:16s} {v:.6g}")
        for n, c in st.extra.get("measurements", {}).items():
            print(f"  {n}: {c['delivered']} fixes delivered, {c['rejected']} rejected by the gate, {c['forced']} "
                  f"forced by the gate recovery ({c['samples_with_forced']} samples)")
    return pub


def cmd_compare(args, sc) -> dict:
    t0 = time.perf_counter()
    cl = ClosedLoop(sc)
    res = lincov.run(cl)
    lc = lincov.summary(cl, res)
    t_lc = time.perf_counter() - t0
    cl_mc, fl, data, st = _mc(args, sc)
    mc = st.to_json()
    pd = compare.percent_diff(lc, mc)
    worst, where = compare.worst_entry(pd)
    boot = compare.bootstrap_table(st, lc, 0.99)
    out = {"lincov": lc, "montecarlo": mc, "percent_diff": pd, "max_percent_diff": worst, "worst_entry": where,
           "wall_s": {"lincov": t_lc, "montecarlo": st.wall_s},
           "lincov_to_mc_time_ratio": t_lc / st.wall_s,
           "bootstrap99_lincov_inside_fraction": float(np.mean([v["inside"] for v in boot.values()]))}
    if args.out:
        compare.write_tables(lc, mc, pd, args.out)
        (Path(args.out) / f"bootstrap99_{sc.meta.name}.json").write_text(json.dumps(boot, indent=1))
        if not args.no_plots:
            from symascent.plotting.covariance import hair_plot, lincov_figures
            ov = montecarlo.sigma_histories(fl, data, cl_mc)
            lincov_figures(res, Path(args.out) / "figures", overlay=ov, case=sc.meta.name, prefix="mc_vs_lc")
            hair_plot(fl, data, Path(args.out) / "figures", res=res, case=sc.meta.name)
            from symascent.cli.aided import aided_figures
            aided_figures(cl, res, Path(args.out) / "figures", fl, data, args.seed, cl_mc)
    if not args.json and not args.quiet:
        print(f"case {sc.meta.name}: max percent diff {worst:.2f} % at {where}; LinCov {t_lc:.1f} s, "
              f"MC {st.wall_s:.1f} s (ratio {t_lc / st.wall_s:.3f}); LinCov inside the MC 99 % bootstrap "
              f"interval for {100 * out['bootstrap99_lincov_inside_fraction']:.0f} % of entries")
    return out
