"""``symascent lincov``: linear covariance analysis about the nominal."""
from __future__ import annotations

from pathlib import Path

from symascent.closedloop.assembly import ClosedLoop
from symascent.closedloop.outputs import OUTPUTS
from symascent.config.scenario import BUILTIN, load
from symascent.io import results
from symascent.lincov.propagate import run
from symascent.lincov.summary import SEED_TABLE_7_7_LC, summary


def is_seed_case(sc) -> bool:
    """The scenario is one of the seed's own cases (by name) and equal to it key for key: only then are the
    seed's published Table 7.7 values a reference for it."""
    return sc.meta.name in BUILTIN and sc == load(sc.meta.name)


def cmd_lincov(args, sc) -> dict:
    cl = ClosedLoop(sc)
    res = run(cl)
    out = summary(cl, res)
    if args.out:
        arrays = {"t_s": res.t, "sigma_out": res.sigma_out, "C_meco": res.C_meco}
        arrays.update({f"sigma_disp_{k}": v for k, v in res.sigma_disp.items()})
        arrays.update({f"sigma_nav_{k}": v for k, v in res.sigma_nav.items()})
        arrays.update({f"sigma_filter_{k}": v for k, v in res.sigma_filter.items() if k != "P_meco"})
        results.save(args.out, "lincov", arrays, results.metadata(sc, "lincov", summary=out, outputs=list(OUTPUTS),
                                                                  timing=res.timing))
        if not args.no_plots:
            from symascent.plotting.covariance import lincov_figures
            lincov_figures(res, Path(args.out) / "figures", case=sc.meta.name)
    if not args.quiet and not args.json:
        print(f"case {sc.meta.name}: LinCov in {res.wall_s:.2f} s ({res.timing})")
        seed = is_seed_case(sc)
        for k, v in out["insertion_3sigma"].items():
            ref = SEED_TABLE_7_7_LC.get(k) if seed else None
            scale = sc.errors.scale
            ratio = f"  ratio to seed LC x{scale:g}: {v / (ref * scale):.3f}" if ref else ""
            print(f"  insertion 3σ {k:16s} {v:.6g}{ratio}")
    return out
