"""Earth shapes, frames and geodetic coordinates (SI, radians).

Frames (design notes §8, docs/conventions.md §1): ``_i`` Earth-centred inertial, aligned with the
Earth-fixed frame ``_e`` at t = 0, axis 3 the spin axis; T_i2e = R3(ω t).  ``_ned`` is the local
north-east-down frame at the geodetic latitude/longitude of the current position.

Geodetic coordinates from Earth-fixed position use Bowring's (1976) method with a FIXED number of
iterations of the reduced-latitude update (3 by default): no data-dependent loop, smooth
everywhere except on the spin axis and at the centre.  One iteration is already within 1.3e-11 rad
for −5 km < h < 100 km (measured); three reach double-precision round-off (3e-16 rad).  For a
round Earth (f = 0) the same formulas give the geocentric latitude and h = |r| − R exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

from symascent.math import smath as sm

OMEGA_WGS84_RADPS = 7.292115e-5
A_WGS84_M = 6378137.0
F_WGS84 = 1.0 / 298.257223563


@dataclass(frozen=True)
class EarthShape:
    """Earth model: equatorial radius, flattening (0: sphere) and rotation rate (0: fixed)."""
    a_m: float = A_WGS84_M
    f: float = F_WGS84
    omega_radps: float = OMEGA_WGS84_RADPS

    @property
    def b_m(self) -> float:
        return self.a_m * (1.0 - self.f)

    @property
    def e2(self) -> float:
        return self.f * (2.0 - self.f)


WGS84 = EarthShape()


def round_fixed(radius_m: float) -> EarthShape:
    return EarthShape(radius_m, 0.0, 0.0)


def round_rotating(radius_m: float, omega_radps: float = OMEGA_WGS84_RADPS) -> EarthShape:
    return EarthShape(radius_m, 0.0, omega_radps)


def R3(angle):
    """Frame rotation about axis 3 by +angle (passive): x^b = R3 x^a."""
    c, s = sm.cos(angle), sm.sin(angle)
    return sm.mat([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def T_i2e(t_s, earth: EarthShape):
    """Inertial → Earth-fixed at time t (Earth rotation angle ω t, zero at t = 0)."""
    return R3(earth.omega_radps * t_s)


def omega_e_i(earth: EarthShape):
    return sm.vec(0.0, 0.0, earth.omega_radps)


def ecef_from_geodetic(lat_rad, lon_rad, alt_m, earth: EarthShape):
    """Earth-fixed position of a geodetic latitude, longitude and ellipsoidal height."""
    sl, cl = sm.sin(lat_rad), sm.cos(lat_rad)
    n = earth.a_m / sm.sqrt(1.0 - earth.e2 * sl * sl)
    return sm.vec((n + alt_m) * cl * sm.cos(lon_rad), (n + alt_m) * cl * sm.sin(lon_rad),
                  (n * (1.0 - earth.e2) + alt_m) * sl)


def geodetic_from_ecef(r_e, earth: EarthShape, iterations: int = 3):
    """(lat_rad, lon_rad, alt_m) from Earth-fixed position, Bowring with fixed iterations."""
    a, b, e2 = earth.a_m, earth.b_m, earth.e2
    ep2 = e2 / (1.0 - e2)
    x, y, z = r_e[0], r_e[1], r_e[2]
    p = sm.sqrt(x * x + y * y)
    beta = sm.atan2(a * z, b * p)            # reduced-latitude start (Bowring 1976)
    lat = beta
    for _ in range(iterations):
        sb, cb = sm.sin(beta), sm.cos(beta)
        lat = sm.atan2(z + ep2 * b * sb ** 3, p - e2 * a * cb ** 3)
        beta = sm.atan2((1.0 - earth.f) * sm.sin(lat), sm.cos(lat))
    sl, cl = sm.sin(lat), sm.cos(lat)
    alt = p * cl + z * sl - a * sm.sqrt(1.0 - e2 * sl * sl)
    return lat, sm.atan2(y, x), alt


def T_e2ned(lat_rad, lon_rad):
    """Earth-fixed → local north-east-down at (lat, lon)."""
    sl, cl = sm.sin(lat_rad), sm.cos(lat_rad)
    so, co = sm.sin(lon_rad), sm.cos(lon_rad)
    return sm.mat([[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]])


def v_rel_e(r_i, v_i, t_s, earth: EarthShape):
    """Earth-relative velocity in Earth-fixed axes: T_i2e (v_i − ω × r_i)."""
    return sm.mtimes(T_i2e(t_s, earth), v_i - sm.cross(omega_e_i(earth), r_i))


def inertial_from_ned(lat_rad, lon_rad, alt_m, v_ned_mps, t_s, earth: EarthShape):
    """(r_i, v_i) of a geodetic position and Earth-relative NED velocity at time t."""
    r_e = ecef_from_geodetic(lat_rad, lon_rad, alt_m, earth)
    v_e = sm.mtimes(sm.T(T_e2ned(lat_rad, lon_rad)), v_ned_mps)
    T_e2i = sm.T(T_i2e(t_s, earth))
    r_i = sm.mtimes(T_e2i, r_e)
    return r_i, sm.mtimes(T_e2i, v_e) + sm.cross(omega_e_i(earth), r_i)


def navigation_outputs(r_i, v_i, t_s, earth: EarthShape):
    """Geodetic lat/lon/alt and Earth-relative NED velocity of an inertial state."""
    r_e = sm.mtimes(T_i2e(t_s, earth), r_i)
    lat, lon, alt = geodetic_from_ecef(r_e, earth)
    v_ned = sm.mtimes(T_e2ned(lat, lon), v_rel_e(r_i, v_i, t_s, earth))
    return lat, lon, alt, v_ned
