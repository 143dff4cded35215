"""Onboard filter covariance P̂ (seed Eqs. 3.87–3.94) from the AD Jacobian of the filter model.

Filter error state δê = (δr, δv, δθ, δp̂) with δθ the body-side rotation error of q = qexp(δθ) ⊗ q̂;
P̂⁺ = Φ̂ P̂ Φ̂ᵀ + Γ Ŝ/dt Γᵀ with Φ̂, Γ the Jacobians of one filter-model step (held measurements)."""
from __future__ import annotations

import casadi as ca

from symascent.fsw.errormodel import NAV_MODELED
from symascent.fsw.errormodel import NAV_MODELED_SIZES as ERROR_SIZES
from symascent.fsw.navigation import filter_step
from symascent.math.layout import Block, Layout

FILTER = Layout([Block("r_i", 3), Block("v_i", 3), Block("q_ib", 4, "quat")] +
                [Block(n, ERROR_SIZES[n]) for n in NAV_MODELED])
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
