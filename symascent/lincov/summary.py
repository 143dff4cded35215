"""The design-note §5 summary of a LinCov result (3σ at the key points and at insertion)."""
from __future__ import annotations

import numpy as np

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.closedloop.outputs import KEY_POINTS, OUTPUTS, nav_error_matrix
from symascent.config.units import DEG
from symascent.lincov.engine import row_variances
from symascent.lincov.propagate import LinCovResult


def key_point_summary(kp: dict, E) -> dict:
    """3σ at a key point from its covariance factor L (C = L Lᵀ): row sums of squares, no cancellation."""
    dC = row_variances(kp["L"])
    dP = row_variances(E @ kp["L"])

    def three(idx_slice, scale=1.0):
        s = 3 * np.sqrt(np.maximum(dC[idx_slice], 0)) * scale
        return [float(x) for x in s] + [float(np.sqrt(np.sum(s ** 2)))]

    def nav(k, scale=1.0):
        s = 3 * np.sqrt(np.maximum(dP[3 * k:3 * k + 3], 0)) * scale
        return [float(x) for x in s] + [float(np.sqrt(np.sum(s ** 2)))]

    r2d = 1 / DEG
    return {"dispersion_3sigma": {"position_m": three(STATE.tslice("r_i")),
                                  "velocity_mps": three(STATE.tslice("v_i")),
                                  "attitude_deg": three(STATE.tslice("q_ib"), r2d),
                                  "angular_velocity_dps": three(STATE.tslice("omega_b"), r2d),
                                  "mass_kg": float(3 * np.sqrt(max(dC[STATE.tslice("m")][0], 0)))},
            "nav_error_3sigma": {"position_m": nav(0), "velocity_mps": nav(1), "attitude_deg": nav(2, r2d)}}


def summary(cl: ClosedLoop, res: LinCovResult) -> dict:
    E = nav_error_matrix()
    nom = simulate.summary(cl, res.nominal)
    kps = {k: {"time_s": float(res.key[k]["time_s"]), **key_point_summary(res.key[k], E)} for k in KEY_POINTS}
    s_out = res.sigma_out[-1]
    ins = {"burn_time_s": 3 * res.burn_time_sigma_s}
    for i, name in enumerate(OUTPUTS[:5]):
        ins[name] = float(3 * s_out[i])
    ins["propellant_kg"] = kps["t_meco"]["dispersion_3sigma"]["mass_kg"]
    return {"case": cl.scenario.meta.name, "wall_s": res.wall_s, "method": "lincov",
            "nominal": {k: v for k, v in nom.items() if k != "case"} | {"case": nom["case"]},
            "key_points": kps, "insertion_3sigma": ins}


#: the seed's baseline LC column of Table 7.7 (inclination misprint corrected, design note §6)
SEED_TABLE_7_7_LC = {"burn_time_s": 4.81843, "altitude_m": 409.697, "speed_mps": 1.08708, "fpa_deg": 0.099958,
                     "inclination_deg": 0.068274, "raan_deg": 0.151769, "propellant_kg": 44.0551}
