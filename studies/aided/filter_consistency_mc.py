"""Issue 12 filter consistency, Monte Carlo side: the sample covariance of the navigation error against the
onboard filter's own P̂.

    python3 studies/aided/filter_consistency_mc.py [-n 500] [--seed 1] [--filter own|nominal] [--set K=V]

``baseline_aided`` is the consistent case: its filter models every error that enters its navigation error
(IMU, star tracker and beacon errors; the thruster, slosh and mass-property errors enter the dynamics,
not the navigation error), with the truth's values, so P̂ equals LinCov's true navigation-error
covariance at every delivered measurement (tests/consistency/test_aided_update.py, to 1e-3).  Here, at
each key point after lift-off and per axis of the navigation position, velocity and attitude error, the
MC's 3σ (second moment about zero, N − 1) with its 99 % percentile-bootstrap interval, and P̂'s 3σ at the
same state: is P̂ inside?  Prints a table and the fraction inside; writes nothing.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from symascent.closedloop import flight as simulate  # noqa: E402
from symascent.closedloop.assembly import ClosedLoop  # noqa: E402
from symascent.closedloop.outputs import KEY_POINTS  # noqa: E402
from symascent.config import load  # noqa: E402
from symascent.config.units import DEG  # noqa: E402
from symascent.montecarlo import bootstrap_ci  # noqa: E402
from symascent.montecarlo.runner import run  # noqa: E402
from symascent.montecarlo.statistics import nominal_key_states, sample_errors, three_sigma  # noqa: E402

BLOCKS = (("position_m", slice(0, 3), 1.0, "m"), ("velocity_mps", slice(3, 6), 1.0, "m/s"),
          ("attitude_deg", slice(6, 9), 1 / DEG, "deg"))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=500)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--filter", choices=("own", "nominal"), default="own")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override (repeatable), e.g. sensors.gate_sigma=1000 to take the gate out")
    a = ap.parse_args(argv)
    from symascent.cli.delta3 import parse_overrides
    sc = load("baseline_aided", {"sensors.monte_carlo_filter": a.filter, **parse_overrides(a.set)})
    cl = ClosedLoop(sc)
    fl = simulate.nominal(cl, compiled=True)
    data = run(sc, a.n, a.seed)
    ok = data["ok"].astype(bool)
    zbar = nominal_key_states(fl)
    steps = fl.step_index()
    inside, total, rows = 0, 0, []
    for i, name in enumerate(KEY_POINTS):
        if name == "t0":
            continue
        j = fl.key_index()[name]                         # the key state is the state before op j
        fc = fl.filter_cov
        if j in fc.before:                               # just before a measurement update: its P̂⁻
            sig_f = np.sqrt(np.diag(fc.before[j])[:9])
        else:                                            # P̂'s history is at the step starts
            sig_f = fc.sigma[int(np.searchsorted(steps, j))]
        err = sample_errors(data["z_key"][ok, i], zbar[i])
        for key, sl, scale, _unit in BLOCKS:
            x = err["e_" + key]
            mc = three_sigma(x) * scale
            lo, hi = bootstrap_ci(x, 0.99, seed=a.seed).T * scale
            pf = 3 * sig_f[sl] * scale
            for ax in range(3):
                ins = bool(lo[ax] <= pf[ax] <= hi[ax])
                inside += ins
                total += 1
                rows.append((name, key, "xyz"[ax], pf[ax], mc[ax], lo[ax], hi[ax], ins))
    print(f"baseline_aided, {a.filter} filter, N = {int(ok.sum())} of {a.n}, seed {a.seed}")
    print("| key point | error | axis | P̂ 3σ | MC 3σ | MC 99 % interval | P̂ inside |")
    print("|---|---|---|---|---|---|---|")
    for name, key, ax, pf, mc, lo, hi, ins in rows:
        print(f"| {name} | {key} | {ax} | {pf:.4g} | {mc:.4g} | {lo:.4g} – {hi:.4g} | {'yes' if ins else 'NO'} |")
    print(f"inside: {inside} of {total}")
    return {"inside": inside, "total": total, "rows": rows}


if __name__ == "__main__":
    main()
