"""Navigation-error histories of baseline_aided: LinCov's true 3σ, the filter's P̂ 3σ and a small Monte
Carlo's sample 3σ (RSS of position, velocity), at a few times — where the two part, if they do.

    PYTHONPATH=. python3 studies/beacon/history.py [-n 40] [--seed 11] [--set KEY=VALUE ...]
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from symascent import lincov
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.config import scenario as config
from symascent.montecarlo.batch import HIST_COLS, BatchKernels, fly_batch, history_times


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=40)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args(argv)
    sets = {k: config.parse_value(v) for k, v in (s.split("=", 1) for s in a.set)}
    sc = config.load("baseline_aided", sets)
    cl = ClosedLoop(sc)
    fl = simulate.nominal(cl)
    res = lincov.run(cl, fl)
    kern = BatchKernels(cl, a.n)
    r = fly_batch(cl, kern, fl, a.seed, list(range(a.n)))
    ht = history_times(fl.t_end, fl.t_fc, cl.dt)
    cols = {n: np.searchsorted(HIST_COLS, np.arange(STATE.slice(n).start, STATE.slice(n).stop)) for n in
            ("r_i", "rh_i", "v_i", "vh_i")}
    print(f"filter {sc.sensors.monte_carlo_filter}, N = {a.n}, failed {int((~r.ok).sum())}")
    print(f"{'t':>7} {'LC pos':>8} {'P^ pos':>8} {'MC pos':>8} {'LC vel':>7} {'P^ vel':>7} {'MC vel':>7}")
    for tq in (1, 50, 100, 101, 102, 105, 110, 150, 200, 228, 230, 300, 350, fl.t_end):
        hi = int(np.argmin(np.abs(ht - tq)))
        ki = int(np.argmin(np.abs(res.t - ht[hi])))
        out = [ht[hi]]
        for a_, b_ in (("r_i", "rh_i"), ("v_i", "vh_i")):
            e = r.z_hist[r.ok, hi][:, cols[b_]] - r.z_hist[r.ok, hi][:, cols[a_]]
            mc = 3 * np.sqrt(np.trace(np.cov(e.T)))
            key = {"r_i": "r", "v_i": "v"}[a_]
            lc = 3 * np.sqrt(np.sum(res.sigma_nav[key][ki] ** 2))
            ph = 3 * np.sqrt(np.sum(res.sigma_filter[key][ki] ** 2))
            out += [lc, ph, mc]
        print(f"{out[0]:7.1f} {out[1]:8.1f} {out[2]:8.1f} {out[3]:8.1f} {out[4]:7.3f} {out[5]:7.3f} {out[6]:7.3f}")




def cross_plane(argv=None):
    """The Monte Carlo's navigation position error at a few times, split along the nominal's orbit normal
    (out of the pad's plane, unobservable to the beacon on the nominal) and in the plane."""
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=40)
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args(argv)
    sc = config.load("baseline_aided", {k: config.parse_value(v) for k, v in (s.split("=", 1) for s in a.set)})
    cl = ClosedLoop(sc)
    fl = simulate.nominal(cl)
    r = fly_batch(cl, BatchKernels(cl, a.n), fl, 11, list(range(a.n)))
    ht = history_times(fl.t_end, fl.t_fc, cl.dt)
    c = {n: np.searchsorted(HIST_COLS, np.arange(STATE.slice(n).start, STATE.slice(n).stop)) for n in ("r_i", "rh_i")}
    u = STATE.unpack(fl.z[-1])
    nrm = np.cross(u["r_i"], u["v_i"])
    nrm /= np.linalg.norm(nrm)
    for tq in (100, 110, 150, 228, fl.t_end):
        hi = int(np.argmin(np.abs(ht - tq)))
        e = r.z_hist[:, hi][:, c["rh_i"]] - r.z_hist[:, hi][:, c["r_i"]]
        e = e - e.mean(axis=0)
        out = e @ nrm
        print(f"t {ht[hi]:6.1f}: 3σ out of plane {3 * out.std():7.1f} m, in plane "
              f"{3 * np.sqrt(np.sum(e.var(axis=0)) - out.var()):7.1f} m")


if __name__ == "__main__":
    cross_plane(sys.argv[2:]) if sys.argv[1:2] == ["cross-plane"] else main()
