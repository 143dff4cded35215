"""The onboard filter covariance P̂ along the nominal (seed §3.2.1), from the AD Jacobian of the flight
software's own filter design model, fed by the measurements the flight computer sees."""
from __future__ import annotations

import casadi as ca
import numpy as np

from symascent.closedloop.assembly import NOISE, STATE, ClosedLoop, imu_measurements
from symascent.closedloop.flight import Flight
from symascent.closedloop.outputs import nav_error_matrix
from symascent.closedloop.sources import noise_variances
from symascent.fsw.errormodel import NAV_MODELED
from symascent.fsw.filtercov import filter_covariance_function
from symascent.io.compile import maybe_compile, numpy_call


def filter_covariance_history(cl: ClosedLoop, fl: Flight, C0: np.ndarray) -> dict:
    """Onboard filter covariance P̂ along the nominal (seed §3.2.1), initialised P̂(t0) = P(t0).  An aided
    flight carries its own (with the measurement updates, :mod:`symascent.closedloop.aiding`)."""
    if fl.filter_cov is not None:
        H = fl.filter_cov.sigma
        return {"r": H[:, 0:3], "v": H[:, 3:6], "theta": H[:, 6:9], "P_meco": fl.filter_cov.P_end}
    sc = cl.scenario
    sym = cl.sym         # the parameters enter symbolically: the kernel is compiled once per structure
    f = filter_covariance_function(sym.fp.mu_m3ps2, sym.taus, sym.dt, cl.k_sym)
    # assembly: the measurements the flight computer sees at the step start feed the filter model
    zs, ts, hs = ca.SX.sym("z", STATE.n), ca.SX.sym("t"), ca.SX.sym("h")
    acc, gyr = imu_measurements(cl, zs, ca.DM.zeros(NOISE.n), ts, "peg", cl.design0())
    u = STATE.unpack(zs)
    x = ca.vertcat(u["rh_i"], u["vh_i"], u["qh_ib"], *[u["h_" + n] for n in NAV_MODELED])
    _, Phi, Gam = f(x, acc, gyr, hs, cl.k_sym)
    step = numpy_call(maybe_compile(ca.Function("filter_cov_step", [zs, ts, hs, cl.k_sym], [Phi, Gam])))
    E = nav_error_matrix()
    P = E @ C0 @ E.T                                   # same ordering as FILTER's tangent space
    q_all = noise_variances(sc)
    qf = np.concatenate([q_all[NOISE.slice("eta_acc")], q_all[NOISE.slice("eta_gyro")]] +
                        [q_all[NOISE.slice("xi_" + n)] for n in NAV_MODELED])
    hist = []
    for j, op in enumerate(fl.ops):
        if op.kind != "step":
            continue
        hist.append(np.sqrt(np.maximum(np.diag(P)[:9], 0)))
        Phi, Gam = step(fl.z[j], op.t, op.h, cl.k)
        P = Phi @ P @ Phi.T + (Gam * qf) @ Gam.T
        P = 0.5 * (P + P.T)
    hist.append(np.sqrt(np.maximum(np.diag(P)[:9], 0)))
    H = np.array(hist)
    return {"r": H[:, 0:3], "v": H[:, 3:6], "theta": H[:, 6:9], "P_meco": P}
