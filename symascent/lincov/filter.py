"""The onboard filter covariance P̂ along the nominal (seed §3.2.1), from the AD Jacobian of the flight
software's own filter design model, fed by the measurements the flight computer sees."""
from __future__ import annotations

import numpy as np

from symascent.closedloop.aiding import filter_step_function, filter_step_terms
from symascent.closedloop.assembly import NOISE, ClosedLoop
from symascent.closedloop.flight import Flight
from symascent.closedloop.outputs import nav_error_matrix
from symascent.closedloop.sources import noise_variances
from symascent.fsw.errormodel import NAV_MODELED
from symascent.fsw.filtercov import filter_covariance_function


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
    js = [j for j, op in enumerate(fl.ops) if op.kind == "step"]
    var = np.empty((len(js) + 1, 9))
    for i, (_, Phi, GQG) in enumerate(filter_step_terms(f, fl, cl.k, qf)):
        var[i] = P.diagonal()[:9]
        P = Phi @ P @ Phi.T + GQG
        P = 0.5 * (P + P.T)
    var[-1] = P.diagonal()[:9]
    H = np.sqrt(np.maximum(var, 0))
    return {"r": H[:, 0:3], "v": H[:, 3:6], "theta": H[:, 6:9], "P_meco": P}
