"""The ACS capability bounding every ascent of ``optimize-nominal``, and the true body rate and angular
acceleration a closed-loop flight uses.

The limits (chosen): the seed's nominal pitch-over commands a 7.3 deg/s, 3.65 deg/s² trapezoid, and the
attitude control delivers a true peak body rate of 7.90 deg/s and a true peak angular acceleration of
4.64 deg/s² (PD tracking overshoot).  The ACS capability is taken as these delivered peaks rounded up:
**8 deg/s and 5 deg/s²**.  With these the seed's own profile is admissible, and the optimal ascent, whose
thrust direction obeys the same bounds, is a lower bound (to within its transcription error, about
0.02 kg) for any closed-loop ascent that stays within them.  A scenario whose own profile exceeds the
limits can need more propellant once the limits are enforced.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from symascent.closedloop.assembly import STATE
from symascent.config.units import DEG

#: ACS capability: peak body rate (deg/s).  The seed's nominal pitch-over delivers 7.90 deg/s.
OMEGA_MAX_DPS = 8.0
#: ACS capability: peak body angular acceleration (deg/s²).  The seed's nominal delivers 4.64 deg/s².
ALPHA_MAX_DPS2 = 5.0


def limit_rows(run, dt: float, t_end: float):
    """Indices j of the ops of ``run.flight`` that are full steps (h = dt) starting before t_end."""
    ops = run.flight.ops
    return [j for j, op in enumerate(ops) if op.kind == "step" and op.t < t_end - 1e-9
            and abs(op.h - dt) < 1e-9]


def acs_usage(run, dt: float, t_end: float | None = None, grad: bool = True):
    """True body rate |ω_b| at step starts and angular acceleration |Δω_b|/h over full steps.

    Returns (rate², accel², d rate²/dp₃, d accel²/dp₃) for the steps starting before t_end (all
    steps if None); gradients from the forward sensitivities ``run.S`` of a
    :class:`~symascent.design.profile_loop.ProfileRun` (only ``run.flight`` is read when ``grad`` is False)."""
    t_end = run.flight.t_meco if t_end is None else t_end
    rows = limit_rows(run, dt, t_end)
    sl = STATE.slice("omega_b")
    Z = run.flight.z
    w0 = Z[rows][:, sl]
    w1 = Z[[j + 1 for j in rows]][:, sl]
    rate2 = np.sum(w0 ** 2, axis=1)
    dw = (w1 - w0) / dt
    acc2 = np.sum(dw ** 2, axis=1)
    if not grad:
        return rate2, acc2, None, None
    S0 = np.array([run.S[j][sl] for j in rows])            # (k, 3, 3)
    S1 = np.array([run.S[j + 1][sl] for j in rows])
    drate2 = 2 * np.einsum("ki,kij->kj", w0, S0)
    dacc2 = 2 * np.einsum("ki,kij->kj", dw, (S1 - S0) / dt)
    return rate2, acc2, drate2, dacc2


def peak_acs_usage(cl, fl) -> dict:
    """Peak true body rate (deg/s) and angular acceleration (deg/s², over full steps) of a flight."""
    r2, a2, _, _ = acs_usage(SimpleNamespace(flight=fl, S=None), cl.dt, grad=False)
    return {"rate_dps": float(np.sqrt(r2.max()) / DEG), "accel_dps2": float(np.sqrt(a2.max()) / DEG)}

