"""NESC case 17 vehicle: the two-stage rocket of ``twostage_{aero,inertia,prop}.dml``.

The three DAVE-ML models are evaluated on the symbolic state inside the 6-DOF rates.  A phase
fixes the discrete inputs (``stagedFlag``, ``stg1firing``, ``stg2firing``); the fuel consumed is
the mass drop from the phase's reference mass (314 000 kg lift-off, 99 000 kg second-stage
ignition), so the state mass m carries the propellant.  Aerodynamic forces and moments are computed
about the moment reference centre and transferred to the c.m. with the DAVE-ML
``bodyPositionOfCmWrtMrc`` (+fwd, +right, +down = body axes).  Thrust acts along body x through
the c.m. (the model's thrust moments are zero).  Chosen (default): the rotational equation is
J ω̇ = M − ω × J ω with the current J — no J̇ω and no jet-damping term, as the NESC model defines
neither.  ``inertia_rate=True`` instead integrates d(J ω)/dt = M, i.e. adds −J̇ ω to the moment
(J̇ = dJ/dm ṁ, exact because the DAVE-ML inertia is linear in the fuel consumed): some simulations
do this, and it is not negligible here — in vacuum it keeps J ω constant, so a residual pitch rate
grows by J_ignition / J_burnout (×4.4 over the stage-2 burn).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.math import smath as sm
from symascent.truth.earth import aero, dml
from symascent.truth.earth.nesc import NESC_DIR

RAD2DEG = 180.0 / np.pi


@dataclass(frozen=True)
class Phase:
    name: str
    staged: float          # 0 before, 1 after dropping stage 1
    firing1: float
    firing2: float


LIFTOFF = Phase("stage 1 burn", 0.0, 1.0, 0.0)
COAST = Phase("coast", 0.0, 0.0, 0.0)
STAGE2 = Phase("stage 2 burn", 1.0, 0.0, 1.0)


class TwoStage:
    """Vehicle with ``loads(ctx)`` and ``inertia_b(ctx)`` for :func:`sixdof.rates`."""

    def __init__(self, phase: Phase, models_dir=NESC_DIR / "models", method="linear",
                 lift_scale: float = 1.0, inertia_rate: bool = False, files: dict | None = None):
        """``files`` may name other DAVE-ML files for ``"aero"``, ``"inertia"``, ``"prop"`` (default: the
        ``twostage_*.dml`` of ``models_dir``)."""
        self.phase = phase
        self.lift_scale = lift_scale     # 1: the model; other values only for diagnostics
        self.inertia_rate = inertia_rate
        path = {k: models_dir / f"twostage_{k}.dml" for k in ("aero", "inertia", "prop")} | (files or {})
        self.aero = dml.load(str(path["aero"]), method)
        self.inertia = dml.load(str(path["inertia"]), method)
        self.prop = dml.load(str(path["prop"]), method)
        c = self.inertia.evaluate({"stagedFlag": 0.0, "stg1fuelUsed": 0.0, "stg2fuelUsed": 0.0},
                                  ["stg1igniteMass", "stg1burnoutMass", "stg2igniteMass",
                                   "stg2burnoutMass"])
        self.m_liftoff_kg = c["stg1igniteMass"]
        self.m_stage1_burnout_kg = c["stg1burnoutMass"]
        self.m_stage2_ignition_kg = c["stg2igniteMass"]
        self.m_stage2_burnout_kg = c["stg2burnoutMass"]
        m_full, m_empty = ((self.m_liftoff_kg, self.m_stage1_burnout_kg) if phase.staged == 0.0
                           else (self.m_stage2_ignition_kg, self.m_stage2_burnout_kg))
        j_full, j_empty = (np.diag([float(v) for v in (mp["XIXX"], mp["XIYY"], mp["XIZZ"])])
                           for mp in (self.mass_properties(m_full), self.mass_properties(m_empty)))
        self.dJ_dm = (j_full - j_empty) / (m_full - m_empty)     # constant within a phase

    def mass_properties(self, m_kg):
        ph = self.phase
        used1 = (self.m_liftoff_kg - m_kg) if ph.staged == 0.0 else \
            self.m_liftoff_kg - self.m_stage1_burnout_kg
        used2 = 0.0 * m_kg if ph.staged == 0.0 else self.m_stage2_ignition_kg - m_kg
        return self.inertia.evaluate({"stagedFlag": ph.staged, "stg1fuelUsed": used1,
                                      "stg2fuelUsed": used2})

    def inertia_b(self, ctx):
        mp = self.mass_properties(ctx.m_kg)
        return sm.diag(sm.vec(mp["XIXX"], mp["XIYY"], mp["XIZZ"]))

    def aero_loads(self, ctx, mp):
        """(F_b, M_cm_b, q̄) of the aerodynamics about the current c.m."""
        speed, alpha, beta, _ = aero.air_angles(ctx.v_air_b_mps)
        c = self.aero.evaluate({"alpha": alpha * RAD2DEG, "beta": beta * RAD2DEG})
        rho = ctx.air.density_kgpm3
        f_b = aero.force_b(rho, ctx.v_air_b_mps, c["sref"], c["totalCoefficientOfDrag"],
                           self.lift_scale * c["totalCoefficientOfLift"],
                           c["aeroBodyForceCoefficient_Y"])
        qbar = aero.dynamic_pressure(rho, speed)
        m_ref = aero.moment_ref_b(qbar, c["sref"], c["bspan"], c["cbar"],
                                  c["aeroBodyMomentCoefficient_Roll"],
                                  c["aeroBodyMomentCoefficient_Pitch"],
                                  c["aeroBodyMomentCoefficient_Yaw"])
        d_b = sm.vec(mp["DXCG"], mp["DYCG"], mp["DZCG"])
        return f_b, aero.transfer_moment(m_ref, f_b, d_b), qbar

    def loads(self, ctx):
        mp = self.mass_properties(ctx.m_kg)
        f_a, m_a, _ = self.aero_loads(ctx, mp)
        p = self.prop.evaluate({"stg1firing": self.phase.firing1,
                                "stg2firing": self.phase.firing2})
        f_t = sm.vec(p["thrust"], p["thrustY"], p["thrustZ"])
        m_t = sm.vec(p["thrustll"], p["thrustlm"], p["thrustln"])
        m_cm = m_a + m_t
        if self.inertia_rate:            # d(Jω)/dt = M:  −J̇ω = (dJ/dm) ṁ_prop ω
            m_cm = m_cm + p["mdot"] * sm.mtimes(sm.mat(self.dJ_dm.tolist()), ctx.omega_b)
        return f_a + f_t, m_cm, p["mdot"]


#: the variables :class:`TwoStage` reads from each of its DAVE-ML models (inputs and outputs)
NEEDS = {
    "aero": ("alpha", "beta", "sref", "bspan", "cbar", "totalCoefficientOfDrag", "totalCoefficientOfLift",
             "aeroBodyForceCoefficient_Y", "aeroBodyMomentCoefficient_Roll", "aeroBodyMomentCoefficient_Pitch",
             "aeroBodyMomentCoefficient_Yaw"),
    "inertia": ("stagedFlag", "stg1fuelUsed", "stg2fuelUsed", "stg1igniteMass", "stg1burnoutMass", "stg2igniteMass",
                "stg2burnoutMass", "XIXX", "XIYY", "XIZZ", "DXCG", "DYCG", "DZCG"),
    "prop": ("stg1firing", "stg2firing", "thrust", "thrustY", "thrustZ", "thrustll", "thrustlm", "thrustln", "mdot"),
}


def check_model(kind: str, path) -> None:
    """Raise :class:`~symascent.truth.earth.dml.DmlError` naming the file unless it is a DAVE-ML model that
    defines every variable of ``NEEDS[kind]`` (a wrong or swapped file fails here, not inside a flight)."""
    import xml.etree.ElementTree as ET
    try:
        model = dml.load(str(path))
    except (ET.ParseError, OSError) as exc:
        raise dml.DmlError(f"{path}: not a readable DAVE-ML file ({exc})") from None
    missing = [n for n in NEEDS[kind] if n not in model.variables
               and all(v.name != n for v in model.variables.values())]
    if missing:
        raise dml.DmlError(f"{path}: not a two-stage {kind} model (no variable {', '.join(missing)})")


COAST_S = 96.79          # NESC: coast between stage-1 depletion and staging


def orbit_elements(r_i, v_i, mu, r_ref_m):
    """Perigee/apogee altitude above r_ref_m, inclination (deg), semi-major axis, eccentricity."""
    r, v = np.linalg.norm(r_i), np.linalg.norm(v_i)
    h = np.cross(r_i, v_i)
    a = 1.0 / (2.0 / r - v * v / mu)
    e_vec = np.cross(v_i, h) / mu - r_i / r
    e = np.linalg.norm(e_vec)
    return {"perigee_alt_m": a * (1 - e) - r_ref_m, "apogee_alt_m": a * (1 + e) - r_ref_m,
            "inclination_deg": float(np.degrees(np.arccos(h[2] / np.linalg.norm(h)))),
            "sma_m": a, "ecc": e}


def initial_state(env, vehicle, pitch_deg=55.220, v_body_ftps=0.1):
    """Sea level, equator, heading east, pitch 55.22°, 0.1 ft/s along body x (Earth-relative),
    zero rate w.r.t. the launch site (ω_b = Earth rate in body axes)."""
    from symascent.truth.earth import sixdof
    from symascent.truth.earth.units import FT_M
    th = np.radians(pitch_deg)
    v_ned = v_body_ftps * FT_M * np.array([0.0, np.cos(th), -np.sin(th)])
    T_ned2b = sixdof.T_ned2b_euler(np.pi / 2, th, 0.0)
    w_ned = np.array([env.earth.omega_radps, 0.0, 0.0])     # Earth rate at the equator, NED
    return sixdof.initial_state(0.0, 0.0, 0.0, v_ned, (np.pi / 2, th, 0.0), T_ned2b @ w_ned,
                                vehicle.m_liftoff_kg, env.earth)


def max_dynamic_pressure(env, phases):
    """(max q̄ in Pa, time) over the sampled history of all phases."""
    from symascent.truth.earth import sixdof
    best = (0.0, 0.0)
    for _, T, X in phases:
        q = sixdof.evaluate_outputs(env, T, X)["qbar_pa"]
        k = int(np.argmax(q))
        if q[k] > best[0]:
            best = (float(q[k]), float(T[k]))
    return best


ORBIT_COAST = Phase("orbit coast", 1.0, 0.0, 0.0)
T_NESC_END_S = 200.0     # the NESC tools' case-17 histories end at 200 s


def pitch_deg_of(env, t_s, x):
    """Euler pitch of body x above the local horizontal (deg) at state x (numpy)."""
    from symascent.math import quaternion as qt
    from symascent.truth.earth import geodesy, sixdof
    y = sixdof.evaluate_outputs(env, np.array([t_s]), np.asarray(x)[None, :])
    T_i2b = np.asarray(qt.qdcm(x[6:10]), float)
    T_i2ned = geodesy.T_e2ned(y["lat_rad"][0], y["lon_rad"][0]) @ geodesy.T_i2e(t_s, env.earth)
    xb_ned = (T_i2ned @ T_i2b.T)[:, 0]
    return float(np.degrees(np.arcsin(-xb_ned[2])))
