"""Uncertainty sources of the closed-loop map (design note §3): the variances of the independent
initial sources S0 and of the per-step noise inputs Q, shared by LinCov and the Monte Carlo sampler."""
from __future__ import annotations

import numpy as np

from symascent.closedloop.assembly import NOISE, SOURCES
from symascent.config.units import DEG
from symascent.truth.errors import error_states, measurement_noises, sensor_error_states, white_noises


def source_variances(sc) -> np.ndarray:
    """Diagonal of S0: variances of the independent initial sources (SOURCES layout), SI."""
    e = sc.errors
    k = e.scale / 3.0
    v = np.zeros(SOURCES.n)
    i, n = e.initial, e.knowledge
    v[SOURCES.slice("dr_ned")] = (k * np.array([i.position_north_m, i.position_east_m, i.position_down_m])) ** 2
    v[SOURCES.slice("er_ned")] = (k * np.array([n.position_north_m, n.position_east_m, n.position_down_m])) ** 2
    v[SOURCES.slice("dth_b")] = (k * np.array(i.attitude_deg) * DEG) ** 2
    v[SOURCES.slice("eth_b")] = (k * np.array(n.attitude_deg) * DEG) ** 2
    v[SOURCES.slice("dm")] = (k * i.mass_kg) ** 2
    for es in error_states(sc) + sensor_error_states(sc):
        v[SOURCES.slice("p_" + es.name)] = es.sigma ** 2
    return v


def noise_variances(sc) -> np.ndarray:
    """Diagonal of Q: variance of each noise input held over a step of dt (design note §1)."""
    dt = sc.sim.dt_s
    q = np.zeros(NOISE.n)
    for wn in white_noises(sc):
        q[NOISE.slice(wn.name)] = wn.psd / dt
    for es in error_states(sc) + sensor_error_states(sc):      # (a sensor switched off has σ = 0)
        q[NOISE.slice("xi_" + es.name)] = es.sigma ** 2 * (1 - np.exp(-2 * dt / es.tau_s))
    # measurement noise: one draw per measurement, N(0, σ²) (not a density: no 1/dt)
    on = dict(zip(("nu_st", "nu_bcn", "nu_alt"), (sc.sensors.star_tracker.enabled, sc.sensors.beacon.enabled,
                                                  sc.sensors.altimeter.enabled)))
    for mn in measurement_noises(sc):
        q[NOISE.slice(mn.name)] = float(on[mn.name]) * mn.sigma ** 2
    return q
