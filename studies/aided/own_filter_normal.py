"""Issue 12, own-P̂ Monte Carlo: is each sample's own filter covariance consistent with its own error?

    python3 studies/aided/own_filter_normal.py [-n 200] [--seed 1]

Flies ``baseline_aided`` with every sample's own EKF (``sensors.monte_carlo_filter = "own"``) and, at
three beacon-update times, compares along the nominal's radial, downrange and orbit-normal directions:
the nominal's P̂ (LinCov's, equal to the true navigation-error covariance with the nominal gains), the
mean of the samples' own P̂, and the Monte Carlo's actual navigation position error (3σ, RMS about zero).
The nominal P̂ and the MC error are those just before the updates of that step, the samples' own P̂ just
after them (so in the plane, where the beacon informs, the own column is slightly lower by construction;
along the orbit normal the nominal's beacon geometry gives no information).  Prints a table; writes
nothing.  Result (N = 200, seed 1) in docs/models.md §3.6.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from symascent.closedloop import flight as simulate  # noqa: E402
from symascent.closedloop.assembly import STATE, ClosedLoop  # noqa: E402
from symascent.config import load  # noqa: E402
from symascent.montecarlo.batch import HIST_COLS, BatchKernels, HistoryObserver  # noqa: E402
from symascent.montecarlo.sampling import NoiseStream  # noqa: E402

TIMES_S = (80.0, 161.0, 220.0)


class _OwnCovariance(HistoryObserver):
    """The histories, and every sample's own P̂ (position block) after the updates of the chosen steps
    (read at the next step's start, before anything else changes it)."""

    def __init__(self, plan, nominal, B, ks):
        super().__init__(plan, nominal, B)
        self.ks, self.P, self.walker = set(ks), {}, None

    def before(self, k, t, Z, act, ws):
        super().before(k, t, Z, act, ws)
        if k - 1 in self.ks:
            self.P[k - 1] = self.walker.P[:, :3, :3].copy()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    sc = load("baseline_aided", {"sensors.monte_carlo_filter": "own"})
    cl = ClosedLoop(sc)
    nom = simulate.nominal(cl, compiled=True)
    ks = [int(round(t / sc.sim.dt_s)) for t in TIMES_S]
    B = a.n
    kern = BatchKernels(cl, B, own=True)
    noise = NoiseStream(sc, a.seed, np.arange(B))
    obs = _OwnCovariance(nom.plan, nom, B, ks)
    wk = simulate.Walker(nom.plan, kern, noise, observer=obs, ekf=nom.filter_cov)
    obs.walker = wk
    wk.run(np.array([cl.initial_state(s) for s in noise.sources]))
    cols = list(HIST_COLS)
    ir = [cols.index(i) for i in range(STATE.slice("r_i").start, STATE.slice("r_i").stop)]
    irh = [cols.index(i) for i in range(STATE.slice("rh_i").start, STATE.slice("rh_i").stop)]
    print(f"baseline_aided, each sample's own P̂, N = {B}, seed {a.seed}; navigation position error, 3σ (m)")
    print("| t (s) | direction | nominal P̂ (= LinCov) | samples' own P̂ (RMS) | MC error |")
    print("|---|---|---|---|---|")
    for k in ks:
        j = next(j for j, op in enumerate(nom.ops) if op.role == "update" and op.k == k)
        z = STATE.unpack(nom.z[j])
        r, v = np.asarray(z["r_i"]).ravel(), np.asarray(z["v_i"]).ravel()
        n = np.cross(r, v)
        n /= np.linalg.norm(n)
        ur = r / np.linalg.norm(r)
        Pn = nom.filter_cov.before[j][:3, :3]
        h = int(np.argmin(np.abs(obs.hist_times - k * sc.sim.dt_s)))
        e = obs.z_hist[:, h, irh] - obs.z_hist[:, h, ir]
        for name, u in (("radial", ur), ("downrange", np.cross(n, ur)), ("orbit normal", n)):
            own = 3 * np.sqrt(np.mean(np.einsum("i,bij,j->b", u, obs.P[k], u)))
            print(f"| {k * sc.sim.dt_s:.0f} | {name} | {3 * np.sqrt(u @ Pn @ u):.2f} | {own:.2f} | "
                  f"{3 * np.sqrt(np.mean((e @ u) ** 2)):.2f} |")


if __name__ == "__main__":
    main()
