"""Insertion quantities from an inertial state (seed §5.5.5), numpy or CasADi."""
from __future__ import annotations

import numpy as np

from symascent.math import smath as sm

QUANTITIES = ("altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg")


def elements(r_i, v_i, radius_m):
    """Planetocentric altitude, inertial speed, inertial FPA, inclination and RAAN (rad for angles)."""
    rn = sm.norm(r_i)
    vn = sm.norm(v_i)
    h = sm.cross(r_i, v_i)
    hn = sm.norm(h)
    fpa = sm.asin(sm.dot(r_i, v_i) / (rn * vn))
    inc = sm.acos(h[2] / hn)
    raan = sm.atan2(h[0], -h[1])
    return rn - radius_m, vn, fpa, inc, raan


def insertion_dict(r_i, v_i, radius_m) -> dict:
    """Numeric insertion quantities with units at the edge (degrees, RAAN in [0, 360))."""
    alt, v, fpa, inc, raan = elements(np.asarray(r_i, float), np.asarray(v_i, float), radius_m)
    return {"altitude_m": float(alt), "speed_mps": float(v), "fpa_deg": float(np.degrees(fpa)),
            "inclination_deg": float(np.degrees(inc)), "raan_deg": float(np.degrees(raan) % 360.0)}


def insertion_error(achieved: dict, target) -> dict:
    """Achieved minus target (seed Table 6.1); RAAN difference wrapped to (−180, 180]."""
    t = {"altitude_m": target.altitude_m, "speed_mps": target.speed_mps, "fpa_deg": target.fpa_deg,
         "inclination_deg": target.inclination_deg, "raan_deg": target.raan_deg}
    out = {k: achieved[k] - t[k] for k in QUANTITIES}
    out["raan_deg"] = (out["raan_deg"] + 180.0) % 360.0 - 180.0
    return out
