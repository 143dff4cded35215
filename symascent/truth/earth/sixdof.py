"""Atmospheric 6-DOF as CasADi Functions: fixed-step RK4 step, history, outputs.

The equations of motion are in :mod:`eom` (re-exported here); this module only builds and calls
CasADi Functions of them (one SX graph per step, ``mapaccum`` over the steps).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from symascent.truth.earth import aero
from symascent.truth.earth.eom import (
    MASS,
    NX,
    AirContext,
    Environment,
    T_ned2b_euler,
    context,
    initial_state,
    rates,
    rk4_step,
    unpack,
)

__all__ = ["MASS", "NX", "OUTPUT_NAMES", "AirContext", "Environment", "T_ned2b_euler", "context",
           "evaluate_outputs", "initial_state", "outputs_function", "rates", "rk4_step",
           "simulate", "step_function", "step_function_h", "unpack"]


def step_function(env, vehicle, h_s: float, name="earth6dof_step") -> ca.Function:
    """CasADi Function (x, t) -> x⁺ of one fixed RK4 step of length h_s (SX graph)."""
    x = ca.SX.sym("x", NX)
    t = ca.SX.sym("t")
    return ca.Function(name, [x, t], [rk4_step(x, t, h_s, env, vehicle)], ["x", "t"], ["x_next"])


def simulate(env, vehicle, x0, t_end_s: float, h_s: float):
    """Fixed-step history: (t (N+1,), X (N+1, 14)).  One ``mapaccum`` call over all steps."""
    n = round(t_end_s / h_s)
    if abs(n * h_s - t_end_s) > 1e-9 * max(1.0, t_end_s):
        raise ValueError("t_end_s must be a whole number of steps")
    step = step_function(env, vehicle, h_s)
    xs, ts = ca.SX.sym("x", NX), ca.SX.sym("t")
    acc = ca.Function("acc", [xs, ts], [step(xs, ts), ts + h_s]).mapaccum("hist", n)
    X, _ = acc(ca.DM(x0), 0.0)
    X = np.hstack([np.asarray(x0, float).reshape(-1, 1), np.asarray(X)])
    return np.arange(n + 1) * h_s, X.T


def outputs_function(env) -> ca.Function:
    """(x, t) -> [alt_m, lat_rad, lon_rad, v_ned (3), rho, p, T, a, q̄, Mach, α, α_T] (the NESC columns, then
    the air-data angles)."""
    x = ca.SX.sym("x", NX)
    t = ca.SX.sym("t")
    ctx = context(x, t, env)
    a = ctx.air
    speed = ca.norm_2(ctx.v_air_b_mps)
    _, alpha, _, alpha_t = aero.air_angles(ctx.v_air_b_mps)
    y = ca.vertcat(ctx.alt_m, ctx.lat_rad, ctx.lon_rad, ctx.v_ned_mps, a.density_kgpm3,
                   a.pressure_pa, a.temperature_k, a.sound_speed_mps,
                   aero.dynamic_pressure(a.density_kgpm3, speed), aero.mach(speed, a.sound_speed_mps),
                   alpha, alpha_t)
    return ca.Function("earth6dof_outputs", [x, t], [y])


OUTPUT_NAMES = ("alt_m", "lat_rad", "lon_rad", "v_north_mps", "v_east_mps", "v_down_mps",
                "rho_kgpm3", "p_pa", "t_k", "a_mps", "qbar_pa", "mach", "alpha_rad", "alpha_total_rad")


def evaluate_outputs(env, t, X) -> dict:
    f = outputs_function(env).map(len(t))
    Y = np.asarray(f(X.T, np.asarray(t).reshape(1, -1)))
    return {k: Y[i] for i, k in enumerate(OUTPUT_NAMES)}


def step_function_h(env, vehicle, name="earth6dof_step_h") -> ca.Function:
    """CasADi Function (x, t, h) -> x⁺ of one RK4 step of variable length h (for events)."""
    x = ca.SX.sym("x", NX)
    t = ca.SX.sym("t")
    h = ca.SX.sym("h")
    return ca.Function(name, [x, t, h], [rk4_step(x, t, h, env, vehicle)], ["x", "t", "h"],
                       ["x_next"])
