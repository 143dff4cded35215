"""Diagnosis of the pad beacon in the aided Monte Carlo (issue 12): at every beacon update of every sample,
the true and predicted range, the residuals, their predicted σ (√S_ii, with the P̂⁻ the update uses),
whether the sensor delivered and which components the 3σ gate used.  Wraps the batch kernels' update
call (nothing of the walk changes).

    PYTHONPATH=. python3 studies/beacon/diagnose.py [-n 40] [--seed 11] [--own] [--set KEY=VALUE ...]
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import casadi as ca
import numpy as np

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import NOISE, STATE, ClosedLoop
from symascent.config import scenario as config
from symascent.fsw.aiding import noise_covariance, residual
from symascent.fsw.errormodel import AIDING_MODELED, NAV_MODELED
from symascent.fsw.filtercov import measurement_function
from symascent.montecarlo.batch import BatchKernels, fly_batch


class Recorder:
    """A proxy of the batch kernels recording every beacon update's residuals (same results)."""

    def __init__(self, kern, cl):
        self.kern, self.cl, self.rows = kern, cl, []
        z, w, t = ca.SX.sym("z", STATE.n), ca.SX.sym("w", NOISE.n), ca.SX.sym("t")
        y, valid = cl.measurement(STATE.unpack(z), NOISE.unpack(w), t, "beacon")
        self.meas = ca.Function("m", [z, w, t, cl.k_sym], [y, valid])
        self.pred = measurement_function("beacon", cl.ap)
        self.R = noise_covariance("beacon", cl.ap)

    def __getattr__(self, name):
        return getattr(self.kern, name)

    def _record(self, Z, W, t, P, acc, valid, H_gain=None):
        est = NAV_MODELED + AIDING_MODELED
        for b in range(len(Z)):
            u = STATE.unpack(Z[b])
            x = np.concatenate([u["rh_i"], u["vh_i"], u["qh_ib"]] + [u["h_" + n] for n in est])
            y, _ = self.meas(Z[b], W[b], t, self.cl.k)
            yp, H = self.pred(x, t)
            r = np.asarray(residual("beacon", np.asarray(y).ravel(), np.asarray(yp).ravel())).ravel()
            Pb = P if P.ndim == 2 else P[b]
            Hg = np.asarray(H) if H_gain is None else H_gain     # the gate's S: the gain's H
            S = Hg @ Pb @ Hg.T + self.R
            self.rows.append((b, t, float(np.asarray(yp)[0, 0]), float(np.asarray(y)[0, 0]), r[0], r[1],
                              np.sqrt(S[0, 0]), np.sqrt(S[1, 1]), float(valid[b]), float(acc[b]),
                              np.sqrt(np.trace(Pb[:3, :3]))))

    def update(self, name, Z, W, t, P, F):
        out = self.kern.update(name, Z, W, t, P, F)
        if name == "update_beacon":
            self._record(Z, W, t, P if P is not None else np.zeros(self.kern.P_shape[name]), out[1], out[2])
        return out

    def update_gain(self, name, Z, W, t, P, H, F):
        out = self.kern.update_gain(name, Z, W, t, P, H, F)
        if name == "nominal_gain_update_beacon":
            self._record(Z, W, t, P, out[1], out[2], H)
        return out

    def update_own(self, name, Z, W, t, P, F):
        out = self.kern.update_own(name, Z, W, t, P, F)
        if name == "update_beacon":
            self._record(Z, W, t, P, out[1], out[2])
        return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=40)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--own", action="store_true")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    sets = dict(s.split("=", 1) for s in a.set)
    sets["sensors.monte_carlo_filter"] = "own" if a.own else "nominal"
    sc = config.load("baseline_aided", {k: config.parse_value(v) for k, v in sets.items()})
    cl = ClosedLoop(sc)
    t0 = time.perf_counter()
    nom = simulate.nominal(cl)
    kern = BatchKernels(cl, a.n, own=a.own)
    rec = Recorder(kern, cl)
    t1 = time.perf_counter()
    r = fly_batch(cl, rec, nom, a.seed, list(range(a.n)))
    print(f"nominal+kernels {t1 - t0:.1f} s, batch {time.perf_counter() - t1:.1f} s; failed {int((~r.ok).sum())}",
          file=sys.stderr)
    rows = np.array(rec.rows)
    b, t, rho_p, rho_m, r0, r1, s0, s1, valid, acc, sig_r = rows.T
    v = valid > 0.5
    used0 = v & (np.abs(r0) <= sc.sensors.gate_sigma * s0)
    used1 = v & (np.abs(r1) <= sc.sensors.gate_sigma * s1)
    out = {"n": a.n, "own": a.own, "sets": sets}
    # per-sample counts
    per = []
    for i in range(a.n):
        m = (b == i) & v
        per.append((int(m.sum()), int((used0 & (b == i)).sum()), int((used1 & (b == i)).sum()),
                    int(((acc > 0.5) & (b == i)).sum())))
    per = np.array(per)
    out["per_sample_delivered_range_rate_both_median"] = np.median(per, axis=0).tolist()
    out["per_sample_min"] = per.min(axis=0).tolist()
    out["fraction_rejected_range"] = float(1 - used0[v].mean())
    out["fraction_rejected_rate"] = float(1 - used1[v].mean())
    # by time bin: rejection rate, normalised residual statistics
    bins = [(0, 5), (5, 10), (10, 20), (20, 40), (40, 60), (60, 100), (100, 150), (150, 230)]
    tab = []
    for lo, hi in bins:
        m = v & (t >= lo) & (t < hi)
        if not m.any():
            continue
        n0, n1 = r0[m] / s0[m], r1[m] / s1[m]
        tab.append({"t": f"{lo}-{hi}", "range_km": [round(float(rho_p[m].min()) / 1e3, 3),
                                                    round(float(rho_p[m].max()) / 1e3, 3)],
                    "rej_range_%": round(100 * float(1 - used0[m].mean()), 1),
                    "rej_rate_%": round(100 * float(1 - used1[m].mean()), 1),
                    "range_res/sqrtS mean,std": [round(float(n0.mean()), 2), round(float(n0.std()), 2)],
                    "rate_res/sqrtS mean,std": [round(float(n1.mean()), 2), round(float(n1.std()), 2)],
                    "sqrtS_rate_mmps": round(1e3 * float(np.median(s1[m])), 2),
                    "sigma_pos_rss_m": round(float(np.median(sig_r[m])), 2)})
    out["by_time"] = tab
    first = v & (t < 3.5)
    out["first_fixes"] = [{"t": float(tt), "range_m": round(float(np.median(rho_p[first & (t == tt)])), 1),
                           "rate_res_over_sqrtS_abs_median":
                               round(float(np.median(np.abs(r1 / s1)[first & (t == tt)])), 2)}
                          for tt in sorted(set(t[first]))]
    zm = r.z_key[:, -1]
    err = np.array([STATE.unpack(z)["rh_i"] - STATE.unpack(z)["r_i"] for z in zm])
    out["nav_pos_rss_3sigma_meco_m"] = float(3 * np.sqrt(np.trace(np.cov(err.T))))
    e = np.linalg.norm(err - err.mean(axis=0), axis=1)
    out["nav_pos_err_meco_m_sorted_top"] = np.round(np.sort(e)[::-1][:8], 1).tolist()
    out["nav_pos_err_meco_m_median"] = float(np.median(e))
    out["worst_samples"] = np.argsort(e)[::-1][:5].tolist()
    out["rejections_of_worst"] = [per[i].tolist() for i in out["worst_samples"]]
    print(json.dumps(out, indent=1))
    if a.out:
        np.save(a.out, rows)


if __name__ == "__main__":
    main()
