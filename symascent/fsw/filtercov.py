"""Onboard filter covariance P̂ (seed Eqs. 3.87–3.94) from the AD Jacobian of the filter model, and the
filter's measurement update (issue 12) with its measurement Jacobian H by AD.

Filter error state δê = (δr, δv, δθ, δp̂) with δθ the body-side rotation error of q = qexp(δθ) ⊗ q̂;
P̂⁺ = Φ̂ P̂ Φ̂ᵀ + Γ Ŝ/dt Γᵀ with Φ̂, Γ the Jacobians of one filter-model step (held measurements).
At a measurement: ŷ, H = ∂[ŷ(x̂ ⊕ δx) ⊖ ŷ(x̂)]/∂δx at 0, then the gated Joseph update of
:func:`symascent.fsw.ekf.update`, x̂⁺ = x̂ ⊕ K r."""
from __future__ import annotations

import casadi as ca

from symascent.fsw import ekf
from symascent.fsw.aiding import MEASUREMENTS, AidingParams, noise_covariance, predict, residual
from symascent.fsw.errormodel import AIDING_MODELED, AIDING_MODELED_SIZES, NAV_MODELED
from symascent.fsw.errormodel import NAV_MODELED_SIZES as ERROR_SIZES
from symascent.fsw.navigation import filter_step
from symascent.math.layout import Block, Layout

FILTER = Layout([Block("r_i", 3), Block("v_i", 3), Block("q_ib", 4, "quat")] +
                [Block(n, ERROR_SIZES[n]) for n in NAV_MODELED])
#: the filter state with the aiding sensors' modelled errors (issue 12)
AIDED_FILTER = Layout(list(FILTER.blocks) + [Block(n, AIDING_MODELED_SIZES[n]) for n in AIDING_MODELED])
FILTER_NOISE = Layout([Block("eta_acc", 3), Block("eta_gyro", 3)] +
                      [Block("xi_" + n, ERROR_SIZES[n]) for n in NAV_MODELED])


def filter_covariance_function(mu, taus: dict, dt, k: ca.SX | None = None) -> ca.Function:
    """(x, acc, gyr, h[, k]) → (x⁺, Φ̂, Γ).  When mu, taus, dt are expressions of a parameter symbol ``k``,
    pass it: it becomes the last input (values as inputs, one compiled kernel per structure)."""
    x = ca.SX.sym("x", FILTER.n)
    dx = ca.SX.sym("dx", FILTER.nt)
    w = ca.SX.sym("w", FILTER_NOISE.n)
    acc, gyr, h = ca.SX.sym("acc", 3), ca.SX.sym("gyr", 3), ca.SX.sym("h")

    def prop(xv, wv):
        xd = FILTER.unpack(xv)
        wd = FILTER_NOISE.unpack(wv)
        out = filter_step(xd, acc, gyr, wd["eta_acc"], wd["eta_gyro"], h, mu, {n: taus[n] for n in NAV_MODELED})
        for n in NAV_MODELED:
            out[n] = out[n] + (h / dt) * wd["xi_" + n]
        return FILTER.pack(out)

    xn = prop(x, ca.DM.zeros(FILTER_NOISE.n))
    g = FILTER.local(prop(FILTER.retract(x, dx), w), xn)
    zero = lambda e: ca.densify(ca.substitute(ca.substitute(e, dx, ca.DM.zeros(FILTER.nt)),
                                              w, ca.DM.zeros(FILTER_NOISE.n)))
    ks = [] if k is None else [k]
    return ca.Function("filter_cov_jac", [x, acc, gyr, h, *ks],
                       [xn, zero(ca.jacobian(g, dx)), zero(ca.jacobian(g, w))],
                       ["x", "acc", "gyr", "h", *(["k"] if ks else [])], ["x_next", "Phi", "Gamma"])


def measurement_function(sensor: str, ap: AidingParams) -> ca.Function:
    """(x̂, t) → (ŷ, H): the predicted measurement of a sensor and its Jacobian in the filter's tangent
    coordinates (AD, the residual's own ⊖)."""
    x, dx, t = ca.SX.sym("x", AIDED_FILTER.n), ca.SX.sym("dx", AIDED_FILTER.nt), ca.SX.sym("t")
    y = predict(sensor, AIDED_FILTER.unpack(x), t, ap)
    yp = predict(sensor, AIDED_FILTER.unpack(AIDED_FILTER.retract(x, dx)), t, ap)
    H = ca.densify(ca.substitute(ca.jacobian(residual(sensor, yp, y), dx), dx, ca.DM.zeros(AIDED_FILTER.nt)))
    return ca.Function(f"meas_{sensor}", [x, t], [y, H], ["x", "t"], ["y_pred", "H"])


def update_function(sensor: str, ap: AidingParams) -> ca.Function:
    """The filter's measurement update of one sensor: (x̂⁻, P̂⁻, ỹ, valid, t, force) → (x̂⁺, P̂⁺, accepted, r,
    S, used, passed).

    ``valid`` is the sensor's own data-valid flag (1/0); a measurement component beyond the residual gate
    (``sensors.gate_sigma``) is rejected (accepted = 0: with every component rejected x̂ and P̂ unchanged)
    unless ``force`` (per component, 1/0: the gate-recovery rule, ``sensors.gate_recovery_after``) says to
    use it anyway; ``used`` (per component) is the mask the update applied, ``passed`` the gate's own
    verdict (without the force: a forced acceptance is used and not passed)."""
    n, nt, ny, nr = AIDED_FILTER.n, AIDED_FILTER.nt, MEASUREMENTS[sensor][1], MEASUREMENTS[sensor][2]
    x, P, t = ca.SX.sym("x", n), ca.SX.sym("P", nt, nt), ca.SX.sym("t")
    y, valid, force = ca.SX.sym("y", ny), ca.SX.sym("valid"), ca.SX.sym("force", nr)
    y_pred, H = measurement_function(sensor, ap)(x, t)
    res = residual(sensor, y, y_pred)
    dx, P_plus, acc, S, used, passed = ekf.update(P, H, ca.DM(noise_covariance(sensor, ap)), res, valid,
                                                  ap.gate_sigma, force)
    return ca.Function(f"update_{sensor}", [x, P, y, valid, t, force],
                       [AIDED_FILTER.retract(x, dx), P_plus, acc, res, S, used, passed],
                       ["x", "P", "y", "valid", "t", "force"],
                       ["x_plus", "P_plus", "accepted", "residual", "S", "used", "passed"])


def nominal_gain_update_function(sensor: str, ap: AidingParams) -> ca.Function:
    """The same update with the gain of a reference (LinCov's nominal-gain assumption, issue 12):
    (x̂⁻, P̂⁻, H, ỹ, valid, t, force) → (x̂⁺, accepted, used, passed): the residual from this estimate's own
    prediction, but the gain and the gate's S from the given P̂⁻ and measurement Jacobian H (the nominal's),
    so that the correction is x̂ ⊕ K_nom r — the map whose Jacobian about the nominal is LinCov's update
    map; ``force`` as in :func:`update_function`."""
    n, nt, ny, nr = AIDED_FILTER.n, AIDED_FILTER.nt, MEASUREMENTS[sensor][1], MEASUREMENTS[sensor][2]
    x, P, t = ca.SX.sym("x", n), ca.SX.sym("P", nt, nt), ca.SX.sym("t")
    H, y, valid = ca.SX.sym("H", nr, nt), ca.SX.sym("y", ny), ca.SX.sym("valid")
    force = ca.SX.sym("force", nr)
    y_pred, _ = measurement_function(sensor, ap)(x, t)
    res = residual(sensor, y, y_pred)
    dx, _, acc, _, used, passed = ekf.update(P, H, ca.DM(noise_covariance(sensor, ap)), res, valid,
                                             ap.gate_sigma, force)
    return ca.Function(f"nominal_gain_update_{sensor}", [x, P, H, y, valid, t, force],
                       [AIDED_FILTER.retract(x, dx), acc, used, passed],
                       ["x", "P", "H", "y", "valid", "t", "force"], ["x_plus", "accepted", "used", "passed"])


#: the process noise of the aided filter: the IMU noises, then one driver per modelled error parameter
AIDED_FILTER_NOISE = Layout(list(FILTER_NOISE.blocks) +
                            [Block("xi_" + n, AIDING_MODELED_SIZES[n]) for n in AIDING_MODELED])


def aided_filter_covariance_function(mu, taus: dict, dt, k: ca.SX | None = None) -> ca.Function:
    """:func:`filter_covariance_function` over the aided filter state (the aiding sensors' modelled errors
    decay as e^{−h/τ}, each driven by its Gauss–Markov noise): (x, acc, gyr, h[, k]) → (x⁺, Φ̂, Γ)."""
    x = ca.SX.sym("x", AIDED_FILTER.n)
    dx = ca.SX.sym("dx", AIDED_FILTER.nt)
    w = ca.SX.sym("w", AIDED_FILTER_NOISE.n)
    acc, gyr, h = ca.SX.sym("acc", 3), ca.SX.sym("gyr", 3), ca.SX.sym("h")
    est = NAV_MODELED + AIDING_MODELED

    def prop(xv, wv):
        xd = AIDED_FILTER.unpack(xv)
        wd = AIDED_FILTER_NOISE.unpack(wv)
        out = filter_step(xd, acc, gyr, wd["eta_acc"], wd["eta_gyro"], h, mu, {n: taus[n] for n in est})
        for n in est:
            out[n] = out[n] + (h / dt) * wd["xi_" + n]
        return AIDED_FILTER.pack(out)

    xn = prop(x, ca.DM.zeros(AIDED_FILTER_NOISE.n))
    g = AIDED_FILTER.local(prop(AIDED_FILTER.retract(x, dx), w), xn)
    zero = lambda e: ca.densify(ca.substitute(ca.substitute(e, dx, ca.DM.zeros(AIDED_FILTER.nt)),
                                              w, ca.DM.zeros(AIDED_FILTER_NOISE.n)))
    ks = [] if k is None else [k]
    return ca.Function("aided_filter_cov_jac", [x, acc, gyr, h, *ks],
                       [xn, zero(ca.jacobian(g, dx)), zero(ca.jacobian(g, w))],
                       ["x", "acc", "gyr", "h", *(["k"] if ks else [])], ["x_next", "Phi", "Gamma"])
