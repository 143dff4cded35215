"""Fixed-step flight with state- and time-triggered events (numeric driver, not a model).

The model stays a fixed-step RK4 CasADi Function; an event ends the phase exactly at its crossing
time: once a full step takes the event function g(x) from g > 0 to g ≤ 0, the length τ of the
partial step with g(x(τ)) = 0 is found by the secant method on τ ∈ (0, h] (for a burnout, where the
mass is linear in time within a phase, the first secant iterate is already exact).
"""
from __future__ import annotations

import numpy as np


def _call(step_h, x, t, h):
    return np.asarray(step_h(x, t, h)).ravel()


def until_event(step_h, x0, t0, h, g, t_max, iters=8, tol=1e-9):
    """Integrate from (t0, x0) until g(x) crosses zero; returns (t_event, x_event, T, X).

    ``g`` maps a numpy state to a float that is positive before the event.  Raises if no crossing
    occurs before ``t_max``."""
    ts, xs = [t0], [np.asarray(x0, float)]
    x, t = xs[0], t0
    while t < t_max:
        xn = _call(step_h, x, t, h)
        if g(xn) <= 0.0:
            a, ga, b, gb = 0.0, g(x), h, g(xn)
            tau, xt = b, xn
            for _ in range(iters):
                if gb == ga:
                    break
                tau = b - gb * (b - a) / (gb - ga)
                xt = _call(step_h, x, t, tau)
                gt = g(xt)
                a, ga, b, gb = b, gb, tau, gt
                if abs(gt) <= tol:
                    break
            ts.append(t + tau)
            xs.append(xt)
            return t + tau, xt, np.array(ts), np.array(xs)
        x, t = xn, t + h
        ts.append(t)
        xs.append(x)
    raise RuntimeError(f"no event before t = {t_max} s")


def for_duration(step_h, x0, t0, h, duration):
    """Integrate for exactly ``duration`` s (whole steps, then one partial step)."""
    n = int(np.floor(duration / h + 1e-9))
    ts, xs = [t0], [np.asarray(x0, float)]
    x, t = xs[0], t0
    for _ in range(n):
        x = _call(step_h, x, t, h)
        t = t + h
        ts.append(t)
        xs.append(x)
    rest = t0 + duration - t
    if rest > 1e-12:
        x = _call(step_h, x, t, rest)
        ts.append(t0 + duration)
        xs.append(x)
    return t0 + duration, x, np.array(ts), np.array(xs)
