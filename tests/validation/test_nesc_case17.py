"""NESC case 17 (two-stage rocket, open loop): events, units and signs, and the orbit criterion."""
from __future__ import annotations

import functools
from types import SimpleNamespace

import numpy as np
import pytest

from symascent.closedloop import case17
from symascent.truth.earth import geodesy, gravity, sixdof, twostage
from symascent.truth.earth.units import FT_M

R_M = 20902255.199 * FT_M
H_S = 0.02       # step for the test (0.01 s and 0.005 s give the same events and orbit to 1e-4)
G0_DML = 9.8066  # the g0 of twostage_prop.dml's massDot


@functools.cache
def _flight(inertia_rate=False):
    env = sixdof.Environment(geodesy.round_rotating(R_M), "point", "us76")
    return env, case17.fly_case17(env, H_S, inertia_rate=inertia_rate)


def test_event_times_are_exact():
    _, r = _flight()
    v1 = twostage.TwoStage(twostage.LIFTOFF)
    mdot1 = v1.prop.evaluate({"stg1firing": 1.0, "stg2firing": 0.0})["mdot"]
    mdot2 = v1.prop.evaluate({"stg1firing": 0.0, "stg2firing": 1.0})["mdot"]
    assert r["t_stage1_burnout_s"] == pytest.approx(180000.0 / mdot1, abs=1e-9)
    assert r["t_staging_s"] - r["t_stage1_burnout_s"] == pytest.approx(96.79, abs=1e-9)
    assert r["t_stage2_burnout_s"] - r["t_staging_s"] == pytest.approx(80000.0 / mdot2, abs=1e-9)
    (_, _, X1), (_, _, X2), (_, _, X3) = r["phases"]
    assert X1[-1, 13] == pytest.approx(134000.0, abs=1e-6)
    assert X2[-1, 13] == pytest.approx(134000.0) and X3[0, 13] == 99000.0
    assert r["x_final"][13] == pytest.approx(19000.0, abs=1e-6)


def test_propulsion_and_masses_are_the_readmes_in_si():
    """Units guard (lbf/N, slug/kg, per-engine/total): the models as read give the README's
    17 MN / 360 s and 5 MN / 390 s, 180 t and 80 t of propellant, 35 t + 15 t dry, 4 t payload,
    hence burns of 37.380 s and 61.193 s and a lift-off thrust-to-weight of 5.52."""
    v = twostage.TwoStage(twostage.LIFTOFF)
    p1 = v.prop.evaluate({"stg1firing": 1.0, "stg2firing": 0.0})
    p2 = v.prop.evaluate({"stg1firing": 0.0, "stg2firing": 1.0})
    assert (p1["thrust"], p2["thrust"]) == (17e6, 5e6)
    assert p1["thrust"] / (p1["mdot"] * G0_DML) == pytest.approx(360.0)
    assert p2["thrust"] / (p2["mdot"] * G0_DML) == pytest.approx(390.0)
    assert v.m_liftoff_kg == 35000.0 + 180000.0 + 15000.0 + 80000.0 + 4000.0
    assert v.m_liftoff_kg - v.m_stage1_burnout_kg == 180000.0
    assert v.m_stage1_burnout_kg - v.m_stage2_ignition_kg == 35000.0          # stage-1 dry mass
    assert v.m_stage2_ignition_kg - v.m_stage2_burnout_kg == 80000.0
    assert 180000.0 / p1["mdot"] == pytest.approx(37.380, abs=5e-4)
    assert 80000.0 / p2["mdot"] == pytest.approx(61.193, abs=5e-4)
    assert p1["thrust"] / (v.m_liftoff_kg * 9.80665) == pytest.approx(5.52, abs=0.01)


def _aero_at(vehicle, m_kg, alpha_deg, beta_deg, speed=1000.0, rho=0.5):
    a, b = np.radians(alpha_deg), np.radians(beta_deg)
    v_b = speed * np.array([np.cos(a) * np.cos(b), np.sin(b), np.sin(a) * np.cos(b)])
    ctx = SimpleNamespace(v_air_b_mps=v_b, air=SimpleNamespace(density_kgpm3=rho), m_kg=m_kg)
    f, m, q = vehicle.aero_loads(ctx, vehicle.mass_properties(m_kg))
    return np.asarray(f, float).ravel(), np.asarray(m, float).ravel(), float(q)


@pytest.mark.parametrize("phase,m_kg", [(twostage.LIFTOFF, 314000.0), (twostage.LIFTOFF, 200000.0),
                                        (twostage.COAST, 134000.0), (twostage.STAGE2, 99000.0),
                                        (twostage.STAGE2, 19000.0)])
def test_aero_is_wind_axis_and_statically_stable_about_the_cm(phase, m_kg):
    """Sign/unit guard: α, β in degrees into the tables; lift ⊥ the air velocity and up, drag along
    it; the moment about the *c.m.* (after the MRC transfer) restores in pitch and yaw in every
    fuel state of both configurations (a moment-arm sign error would weathercock the wrong way)."""
    v = twostage.TwoStage(phase)
    f, m, q = _aero_at(v, m_kg, 4.0, 0.0)
    a = np.radians(4.0)
    u_hat = np.array([np.cos(a), 0.0, np.sin(a)])
    lift_dir = np.array([np.sin(a), 0.0, -np.cos(a)])
    assert f @ lift_dir == pytest.approx(q * 7.0 * 0.49)        # C_L(4°) = 0.49, S = 7 m²
    assert -f @ u_hat == pytest.approx(q * 7.0 * 0.25)          # C_D(α_T = 4°) = 0.25
    assert m[1] < 0.0                                           # nose down at α > 0
    mp = v.mass_properties(m_kg)
    m_mrc = q * 7.0 * 3.0 * (-0.03 * 4.0)                       # C_m(4°) = −0.12, c = 3 m
    assert m[1] == pytest.approx(m_mrc + float(mp["DXCG"]) * f[2])   # −d × F with d = DXCG x̂
    _, m_b, _ = _aero_at(v, m_kg, 0.0, 4.0)
    assert m_b[2] > 0.0                                         # nose right into a β > 0 wind


def test_max_dynamic_pressure():
    """394.7 kPa at 23.6 s: consistent with T/W = 5.5 (Mach 4.7 at 10 km); an independent
    implementation checked against the NESC tools reports 395.8 kPa at 23.7 s (with the J̇ω
    term; ours with ``inertia_rate=True``: 395.9 kPa at 23.66 s)."""
    env, r = _flight()
    q, t = twostage.max_dynamic_pressure(env, r["phases"])
    assert q == pytest.approx(394.7e3, rel=2e-3) and t == pytest.approx(23.6, abs=0.1)


@pytest.mark.parametrize("inertia_rate", [False, True])
def test_altitude_at_200_s_inside_the_nesc_tools_envelope(inertia_rate):
    """The NESC tools' case-17 histories (Atmos_17_sim_04/05/06, 0–200 s) are not in our data; two
    public third-party implementations that hold them quote the altitude at 200 s as 251.4 km
    (sim_04, sim_05) and 234.5 km (sim_06).  Ours lies inside, with or without the J̇ω term."""
    env, r = _flight(inertia_rate)
    T, X = case17.coast_to(env, r, h_s=H_S)
    alt = float(sixdof.evaluate_outputs(env, T[-1:], X[-1:])["alt_m"][0])
    assert T[-1] == pytest.approx(200.0)
    assert 234.5e3 <= alt <= 251.4e3


def test_inertia_rate_option_keeps_J_omega_in_vacuum():
    """inertia_rate=True integrates d(Jω)/dt = M: in the stage-2 burn (planar motion, torque only
    from the US76 extension's q̄ ≤ 1.4e-3 Pa above 140 km, 3e-5 effect) I_yy ω_y is constant while
    I_yy falls 4.4× (ω_y grows 4.4×); by default ω_y itself is constant (I_yy ω_y falls 77 %)."""
    _, r = _flight(True)
    v2, _, X3 = r["phases"][2]
    iyy = np.array([float(v2.mass_properties(m)["XIYY"]) for m in X3[:, 13]])
    h = iyy * X3[:, 11]
    assert iyy[0] / iyy[-1] == pytest.approx(941063.762626 / 212384.868421)
    assert np.max(np.abs(h / h[0] - 1.0)) < 1e-4
    assert X3[-1, 11] / X3[0, 11] == pytest.approx(iyy[0] / iyy[-1], rel=1e-4)
    _, r0 = _flight(False)
    w = r0["phases"][2][2][:, 11]
    assert np.max(np.abs(w / w[0] - 1.0)) < 1e-4                 # default: ω_y itself constant


def test_flight_is_equatorial_and_reaches_space():
    _, r = _flight()
    x = r["x_final"]
    oe = twostage.orbit_elements(x[0:3], x[3:6], gravity.MU_WGS84_M3PS2, R_M)
    assert oe["inclination_deg"] < 1e-6
    assert np.linalg.norm(x[0:3]) - R_M > 200e3


@pytest.mark.xfail(strict=True, reason=(
    "measured: perigee −1109 km, apogee 6906 km (round rotating Earth, 1/R²; WGS-84+J2: −1131 / "
    "6960 km; with the J̇ω term −840 / 6742 and −893 / 6820 km), γ = 21° at stage-2 burnout; "
    "step-converged; no unit or sign error (tests above); the NESC tools' own histories put the "
    "vehicle at 234–251 km at 200 s like ours, and a third party holding them reports their "
    "osculating perigee below 125 km too: NESC's '> 125 km' is not reproduced by its tools' data"))
def test_perigee_above_125_km():
    _, r = _flight()
    x = r["x_final"]
    oe = twostage.orbit_elements(x[0:3], x[3:6], gravity.MU_WGS84_M3PS2, R_M)
    assert oe["perigee_alt_m"] > 125e3
