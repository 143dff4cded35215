"""The onboard filter covariance P̂ along the nominal (seed §3.2.1), from the AD Jacobian of the flight
software's own filter design model, fed by the measurements the flight computer sees."""
from __future__ import annotations

import numpy as np

from symascent.closedloop.aiding import filter_step_function
from symascent.closedloop.assembly import NOISE, ClosedLoop
from symascent.closedloop.flight import Flight
from symascent.closedloop.outputs import nav_error_matrix
from symascent.closedloop.sources import noise_variances
from symascent.fsw.errormodel import NAV_MODELED
from symascent.fsw.filtercov import filter_covariance_function
from symascent.io.compile import numpy_map

CHUNK = 16      # steps a batched kernel call: its outputs (~0.6 MB) stay in cache (256: slower than a call a step)


def filter_covariance_history(cl: ClosedLoop, fl: Flight, C0: np.ndarray) -> dict:
    """Onboard filter covariance P̂ along the nominal (seed §3.2.1), initialised P̂(t0) = P(t0).  An aided
    flight carries its own (with the measurement updates, :mod:`symascent.closedloop.aiding`)."""
    if fl.filter_cov is not None:
        H = fl.filter_cov.sigma
        return {"r": H[:, 0:3], "v": H[:, 3:6], "theta": H[:, 6:9], "P_meco": fl.filter_cov.P_end}
    sc = cl.scenario
    f = filter_step_function(cl, filter_covariance_function, NAV_MODELED, "filter_cov_step")
    E = nav_error_matrix()
    P = E @ C0 @ E.T                                   # same ordering as FILTER's tangent space
    q_all = noise_variances(sc)
    qf = np.concatenate([q_all[NOISE.slice("eta_acc")], q_all[NOISE.slice("eta_gyro")]] +
                        [q_all[NOISE.slice("xi_" + n)] for n in NAV_MODELED])
    # (Φ̂, Γ) of CHUNK steps a kernel call and their Γ Q Γᵀ in one stacked product: the same products as a
    # step at a time (each Φ̂, Γ in numpy_call's row-major layout: BLAS rounds the transposed one
    # differently), without ~15 µs of per-step call overhead
    js = [j for j, op in enumerate(fl.ops) if op.kind == "step"]
    Z, T, Hs = fl.z[js], np.array([fl.ops[j].t for j in js]), np.array([fl.ops[j].h for j in js])
    (rp, cp), (rg, cg) = f.size_out(0), f.size_out(1)
    var = np.empty((len(js) + 1, 9))
    calls: dict = {}
    for e0 in range(0, len(js), CHUNK):
        m = min(CHUNK, len(js) - e0)
        if m not in calls:
            calls[m] = numpy_map(f, m)
        Phis, Gams = calls[m](Z[e0:e0 + m], T[e0:e0 + m], Hs[e0:e0 + m], cl.k)
        Gam = np.ascontiguousarray(Gams.reshape(m, cg, rg).transpose(0, 2, 1))
        GQG = np.matmul(Gam * qf, np.swapaxes(Gam, 1, 2))
        for i, Phi in enumerate(Phis.reshape(m, cp, rp)):
            var[e0 + i] = P.diagonal()[:9]
            Phi = Phi.T.copy()
            P = Phi @ P @ Phi.T + GQG[i]
            P = 0.5 * (P + P.T)
    var[-1] = P.diagonal()[:9]
    H = np.sqrt(np.maximum(var, 0))
    return {"r": H[:, 0:3], "v": H[:, 3:6], "theta": H[:, 6:9], "P_meco": P}
