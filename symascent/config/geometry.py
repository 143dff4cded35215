"""Launch geometry (seed Appendix A): frames of the pad and the target plane, from the scenario.

The scenario's geometry words are resolved here, in closed form (spherical trigonometry, no root
finding): ``site.rotation_angle_deg = "first_opportunity"`` is the planet rotation angle Ξ at lift-off
that puts the pad in the target plane on the first (smallest Ξ in [0°, 360°)) pass of the selected
direction (``site.opportunity``), and ``profile.azimuth_deg = "in_plane"`` is the heading of the target
plane's direction of motion at the pad.
"""
from __future__ import annotations

import dataclasses
import math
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
    w = sc.planet.rate_dps * DEG if sc.planet.rotating else 0.0      # planet.rotating = false: a fixed planet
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


# ------------------------------------------------------------------------------------------------
# closed-form launch geometry from the site and the target plane

def _plane_unit_and_node(sc: Scenario):
    inc, raan = sc.target.inclination_deg * DEG, sc.target.raan_deg * DEG
    return plane_normal(inc, raan), np.array([np.cos(raan), np.sin(raan), 0.0])


def first_opportunity_rotation_deg(sc: Scenario, opportunity: str | None = None) -> float:
    """Planet rotation angle Ξ (deg, in [0, 360)) at lift-off that puts the pad in the target plane on the
    first pass of the given direction ("northerly": the orbit moves north over the pad, argument of latitude
    u in (-90°, 90°); "southerly": u in (90°, 270°)).

    A point of the orbit at argument of latitude u has latitude φ with sin φ = sin i sin u and inertial
    longitude Ω + atan2(cos i sin u, cos u); the pad's inertial longitude at lift-off is λ + Ξ."""
    opportunity = opportunity or sc.site.opportunity
    inc, raan = sc.target.inclination_deg * DEG, sc.target.raan_deg * DEG
    lat = sc.site.latitude_deg * DEG
    si = math.sin(inc)
    if si < 1e-12:                       # equatorial plane: the pad must be on the equator, any Ξ
        return 0.0
    su = max(-1.0, min(1.0, math.sin(lat) / si))
    cu = math.sqrt(max(0.0, 1.0 - su * su)) * (1.0 if opportunity == "northerly" else -1.0)
    lon_i = raan + math.atan2(math.cos(inc) * su, cu)
    xi = math.degrees(lon_i) - sc.site.longitude_deg
    return float(xi % 360.0)


def argument_of_latitude_deg(sc: Scenario) -> float:
    """Argument of latitude (deg, [0, 360)) of the pad's projection onto the target plane at lift-off."""
    h, node = _plane_unit_and_node(sc)
    r = geometry(sc).r0_i
    return float(math.degrees(math.atan2(r @ np.cross(h, node), r @ node)) % 360.0)


def pass_direction(sc: Scenario) -> str:
    """"northerly" or "southerly": the direction of the orbit's motion where it passes the pad."""
    u = argument_of_latitude_deg(sc) * DEG
    return "northerly" if math.cos(u) >= 0 else "southerly"


def resolve(sc: Scenario, options: dict) -> Scenario:
    """The scenario with the geometry words of ``options`` (``{"site.rotation_angle_deg":
    "first_opportunity", "profile.azimuth_deg": "in_plane"}``, either or both) replaced by numbers; the
    rotation angle first, since the in-plane azimuth depends on it."""
    if "site.rotation_angle_deg" in options:
        sc = dataclasses.replace(sc, site=dataclasses.replace(
            sc.site, rotation_angle_deg=first_opportunity_rotation_deg(sc)))
    if "profile.azimuth_deg" in options:
        sc = dataclasses.replace(sc, profile=dataclasses.replace(sc.profile, azimuth_deg=in_plane_azimuth_deg(sc)))
    return sc


def describe(sc: Scenario) -> dict:
    """The launch geometry of a (resolved) scenario: what ``symascent geometry`` prints."""
    s, t = sc.site, sc.target
    inc = t.inclination_deg
    return {
        "case": sc.meta.name,
        "site": {"latitude_deg": s.latitude_deg, "longitude_deg": s.longitude_deg, "altitude_m": s.altitude_m},
        "target_plane": {"inclination_deg": inc, "raan_deg": t.raan_deg,
                         "max_latitude_deg": inc if inc <= 90 else 180.0 - inc},
        "rotation_angle_deg": s.rotation_angle_deg,
        "first_opportunity_rotation_deg": {o: first_opportunity_rotation_deg(sc, o)
                                           for o in ("northerly", "southerly")},
        "azimuth_deg": sc.profile.azimuth_deg,
        "in_plane_azimuth_deg": in_plane_azimuth_deg(sc),
        "plane_offset_m": plane_offset_m(sc),
        "plane_tolerance_m": s.plane_tolerance_m,
        "argument_of_latitude_deg": argument_of_latitude_deg(sc),
        "pass_direction": pass_direction(sc),
    }
