"""Output quantities of the closed loop: key points, dispersion and navigation-error blocks, the
insertion quantities and their tangent Jacobian (seed §5.5.5), the navigation-error map [M, −I]."""
from __future__ import annotations

import casadi as ca
import numpy as np

from symascent.closedloop.assembly import STATE, ClosedLoop
from symascent.config.units import DEG
from symascent.fsw.errormodel import NAV_MODELED
from symascent.math import orbit

KEY_POINTS = ("t0", "t_po", "t_peg", "t_fc", "t_meco")
DISP_BLOCKS = {"position_m": "r_i", "velocity_mps": "v_i", "attitude_deg": "q_ib", "angular_velocity_dps": "omega_b"}
NAV_PAIRS = {"position_m": ("r_i", "rh_i"), "velocity_mps": ("v_i", "vh_i"), "attitude_deg": ("q_ib", "qh_ib")}
OUTPUTS = ("altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg", "rel_speed_mps", "rel_fpa_deg")


def nav_error_matrix(parameters: bool = True) -> np.ndarray:
    """[M, −I]: maps δz (tangent) to the true navigation errors δe = δx − δx̂ of (r, v, θ) and, with
    ``parameters``, of the error parameters the filter models (p̂)."""
    pairs = [("r_i", "rh_i"), ("v_i", "vh_i"), ("q_ib", "qh_ib")] + \
        ([(n, "h_" + n) for n in NAV_MODELED] if parameters else [])
    rows = sum(STATE.block(a).tsize for a, _ in pairs)
    E = np.zeros((rows, STATE.nt))
    r = 0
    for a, b in pairs:
        ta, tb = STATE.tslice(a), STATE.tslice(b)
        k = ta.stop - ta.start
        E[r:r + k, ta] = np.eye(k)
        E[r:r + k, tb] = -np.eye(k)
        r += k
    return E


def output_function(cl: ClosedLoop) -> ca.Function:
    """Output quantities of the truth state and their tangent Jacobian H (seed §5.5.5)."""
    return cl.graph("outputs", lambda: _output_function(cl))


def _output_function(cl: ClosedLoop) -> ca.Function:
    z = ca.SX.sym("z", STATE.n)
    dz = ca.SX.sym("dz", STATE.nt)

    def outs(zz):
        u = STATE.unpack(zz)
        alt, v, fpa, inc, raan = orbit.elements(u["r_i"], u["v_i"], cl.scenario.planet.radius_m)
        vrel = u["v_i"] - ca.cross(cl.fp.omega_p_i, u["r_i"])
        rel_fpa = ca.asin(ca.dot(u["r_i"], vrel) / (ca.norm_2(u["r_i"]) * ca.norm_2(vrel)))
        return ca.vertcat(alt, v, fpa / DEG, inc / DEG, raan / DEG, ca.norm_2(vrel), rel_fpa / DEG)

    y = outs(z)
    H = ca.substitute(ca.jacobian(outs(STATE.retract(z, dz)), dz), dz, ca.DM.zeros(STATE.nt))
    return ca.Function("outputs", [z], [y, ca.densify(H)], ["z"], ["y", "H"])
