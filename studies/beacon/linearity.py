"""Where the beacon's linearised update holds on the nominal of baseline_aided (issue 12): at each beacon
time, the nominal range and range rate, and the second-order term of each component in the filter's prior
P̂⁻ (the tracker-aided P̂, no beacon fix used yet: ``sensors.beacon.min_range_m`` huge) relative to the
predicted σ √S_ii: mean ½ tr(∇²h P̂) and standard deviation √(½ tr((∇²h P̂)²)) of the quadratic term for
an error δx ~ N(0, P̂).  A 3σ gate sees the linearised residual only when both are well below one.

    PYTHONPATH=. python3 studies/beacon/linearity.py
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.config import scenario as config
from symascent.fsw.aiding import noise_covariance, predict, residual
from symascent.fsw.errormodel import AIDING_MODELED, NAV_MODELED
from symascent.fsw.filtercov import AIDED_FILTER


def index_function(cl):
    x, dx, t = ca.SX.sym("x", AIDED_FILTER.n), ca.SX.sym("dx", AIDED_FILTER.nt), ca.SX.sym("t")
    y0 = predict("beacon", AIDED_FILTER.unpack(x), t, cl.ap)
    y = residual("beacon", predict("beacon", AIDED_FILTER.unpack(AIDED_FILTER.retract(x, dx)), t, cl.ap), y0)
    z = ca.DM.zeros(AIDED_FILTER.nt)
    H = ca.substitute(ca.jacobian(y, dx), dx, z)
    Hs = [ca.substitute(ca.hessian(y[i], dx)[0], dx, z) for i in range(2)]
    return ca.Function("nl", [x, t], [y0, H, *Hs])


def main():
    cl = ClosedLoop(config.load("baseline_aided", {"sensors.beacon.min_range_m": 1e12}))
    fl = simulate.nominal(cl)
    f = index_function(cl)
    R = noise_covariance("beacon", cl.ap)
    est = NAV_MODELED + AIDING_MODELED
    print(f"{'t':>6} {'rho_m':>9} {'rhodot':>8} {'sig_pos':>7} {'sqrtS_r':>8} {'mean2_r':>8} {'std2_r':>8} "
          f"{'sqrtS_rr':>9} {'mean2_rr':>9} {'std2_rr':>9}")
    for j, op in enumerate(fl.ops):
        if op.role != "update" or op.sensor != "beacon":
            continue
        if not (op.t < 12 or op.t % 10 == 0):
            continue
        u = STATE.unpack(fl.z[j])
        x = np.concatenate([u["rh_i"], u["vh_i"], u["qh_ib"]] + [u["h_" + n] for n in est])
        P = fl.filter_cov.before[j]
        y0, H, H0, H1 = (np.asarray(a) for a in f(x, op.t))
        S = H @ P @ H.T + R
        row = [op.t, y0[0, 0], y0[1, 0], np.sqrt(np.trace(P[:3, :3]))]
        for i, Hi in enumerate((H0, H1)):
            M = Hi @ P
            row += [np.sqrt(S[i, i]), 0.5 * np.trace(M) / np.sqrt(S[i, i]),
                    np.sqrt(0.5 * np.trace(M @ M)) / np.sqrt(S[i, i])]
        print(f"{row[0]:6.0f} {row[1]:9.1f} {row[2]:8.2f} {row[3]:7.1f} {row[4]:8.3f} {row[5]:8.3f} {row[6]:8.3f} "
              f"{row[7]:9.5f} {row[8]:9.3f} {row[9]:9.3f}")


if __name__ == "__main__":
    main()
