"""Launch geometry (seed Appendix A): frames of the pad and the target plane, from the scenario."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.config.scenario import Scenario
from symascent.config.units import DEG
from symascent.math import quaternion as qt


def T_i2p(xi):
    """Inertial-to-planet transformation, Eq. (A.1)."""
    c, s = np.cos(xi), np.sin(xi)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def T_p2g(lat, lon):
    """Planet-to-planetographic (north-east-down), Eq. (A.3)."""
    sp, cp, sl, cl = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-sp * cl, -sp * sl, cp], [-sl, cl, 0.0], [-cp * cl, -cp * sl, -sp]])


def T_g2b_pad(azimuth):
    """Planetographic-to-body on the pad: body x up, body z toward the azimuth, y = z × x."""
    ca, sa = np.cos(azimuth), np.sin(azimuth)
    return np.array([[0.0, 0.0, -1.0], [-sa, ca, 0.0], [ca, sa, 0.0]])


def plane_normal(inc, raan):
    """Unit angular-momentum vector of the orbit (i, Ω) in the inertial frame."""
    return np.array([np.sin(inc) * np.sin(raan), -np.sin(inc) * np.cos(raan), np.cos(inc)])


@dataclass(frozen=True)
class Geometry:
    omega_p_i: np.ndarray     # planet angular velocity, inertial, rad/s
    xi0: float                # planet rotation angle at lift-off, rad
    T_p2g: np.ndarray
    T_g2b: np.ndarray         # pad attitude relative to local NED
    r0_i: np.ndarray          # nominal pad position, inertial, m
    v0_i: np.ndarray
    q0_ib: np.ndarray         # nominal pad attitude
    omega0_b: np.ndarray
    T_g2i: np.ndarray         # NED-to-inertial at lift-off


def geometry(sc: Scenario) -> Geometry:
    w = sc.planet.rate_dps * DEG
    om = np.array([0.0, 0.0, w])
    xi0 = sc.site.rotation_angle_deg * DEG
    lat, lon = sc.site.latitude_deg * DEG, sc.site.longitude_deg * DEG
    Tpg = T_p2g(lat, lon)
    Tgb = T_g2b_pad(sc.profile.azimuth_deg * DEG)
    R = sc.planet.radius_m + sc.site.altitude_m
    r_p = R * np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    Tip = T_i2p(xi0)
    r0 = Tip.T @ r_p
    Tib = Tgb @ Tpg @ Tip
    q0 = np.asarray(qt.dcm_to_q(Tib), dtype=float)
    return Geometry(om, xi0, Tpg, Tgb, r0, np.cross(om, r0), q0, Tib @ om, (Tpg @ Tip).T)


def in_plane_azimuth_deg(sc: Scenario) -> float:
    """Heading (deg from north through east) of the target plane's along-track direction at the pad,
    on the pass the orbit makes over the site in its direction of motion."""
    g = geometry(sc)
    h = plane_normal(sc.target.inclination_deg * DEG, sc.target.raan_deg * DEG)
    along = np.cross(h, g.r0_i / np.linalg.norm(g.r0_i))
    ned = g.T_g2i.T @ along
    return float(np.degrees(np.arctan2(ned[1], ned[0])) % 360.0)


def plane_offset_m(sc: Scenario) -> float:
    """Distance of the pad from the target plane at lift-off, m."""
    g = geometry(sc)
    h = plane_normal(sc.target.inclination_deg * DEG, sc.target.raan_deg * DEG)
    return float(g.r0_i @ h)
