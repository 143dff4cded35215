"""The onboard filter covariance P̂ of an aided flight along its nominal (issue 12).

The gain of every measurement update comes from P̂⁻, the filter's own covariance just before it.  On the
nominal the residuals are zero, so the nominal trajectory does not depend on the gains: it is flown first
(with zero gains), then P̂ is carried through its operation list — P̂⁺ = Φ̂ P̂ Φ̂ᵀ + Γ Q̂ Γᵀ over each step
(the filter's design model, :func:`symascent.fsw.filtercov.aided_filter_covariance_function`, fed by the
IMU measurements the flight computer sees), and at each update the P̂⁺ output of the update map itself
(the Joseph form of :func:`symascent.fsw.ekf.update`, the very map the Monte Carlo applies).  LinCov
linearises each update with its P̂⁻ (the nominal-gain assumption: exact to first order because the gain
multiplies a zero residual), and the Monte Carlo applies the same gains.

P̂(t0): the navigation and IMU/ACS blocks from the initial covariance of the true navigation errors
(as :mod:`symascent.lincov.filter` does for the unaided filter), the aiding sensors' errors from the
filter's design priors (``[sensors]``), uncorrelated.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from symascent.closedloop.assembly import NOISE, STATE, ClosedLoop, imu_measurements
from symascent.closedloop.linearize import Linearization
from symascent.closedloop.sources import noise_variances, source_variances
from symascent.fsw.errormodel import AIDING_MODELED, NAV_MODELED
from symascent.fsw.filtercov import AIDED_FILTER, AIDED_FILTER_NOISE, aided_filter_covariance_function
from symascent.io.compile import maybe_compile, numpy_call


@dataclass
class FilterCovariances:
    """P̂ of an aided nominal: before each update op, and its navigation 1σ at every step start."""
    before: dict              # op index of an update → P̂⁻ (AIDED_FILTER tangent)
    by_step: dict             # (sensor, step k) → P̂⁻ (what the Monte Carlo's walk asks for)
    sigma: np.ndarray         # (n_steps + 1, 9) 1σ of (r, v, θ) at each step start and at the end
    P_end: np.ndarray
    P0: np.ndarray | None = None      # P̂(t0)
    jacobian: dict | None = None      # (sensor, k) → the nominal's measurement Jacobian H
    transitions_from: object = field(default=None, repr=False, compare=False)   # () → :attr:`transition`

    @cached_property
    def transition(self) -> dict | None:
        """(sensor, k) → :class:`Transition`: P̂ from the previous update (or t0) to this one (what a Monte Carlo
        sample's own P̂ propagates with; none where no step lies between, as for the second sensor of a step:
        Φ = I, Q = 0).  Computed on first use: only the own-P̂ Monte Carlo needs it."""
        return self.transitions_from() if self.transitions_from is not None else None

    def at(self, sensor: str, k: int):
        """P̂⁻ of the update of step k (a sample flying past the nominal's end: the nominal's last)."""
        P = self.by_step.get((sensor, k))
        if P is None:
            last = max((kk for s, kk in self.by_step if s == sensor), default=None)
            P = None if last is None or k < last else self.by_step[(sensor, last)]
        return P

    def gains(self, sensor: str, k: int):
        """(P̂⁻, H) of the nominal's update of step k: LinCov's gain, applied by the Monte Carlo's nominal-gain
        update (a sample flying past the nominal's end: the nominal's last update)."""
        key = (sensor, k)
        if key not in self.jacobian:
            ks = [kk for s, kk in self.jacobian if s == sensor]
            key = (sensor, max(ks) if ks and k > max(ks) else min(ks))
        return self.by_step[key], self.jacobian[key]


class Transition:
    """P̂ ↦ Φ P̂ Φᵀ + Q of the filter's design model from one update to the next, for a batch of symmetric
    P̂ (B, n, n).  Only Φ's first rows (the navigation errors r, v, θ: 9 of 57) have off-diagonal entries;
    every error parameter maps onto itself.  So Φ P̂ Φᵀ needs the product of those rows alone and a scaling
    of the rest (Φ_ii P̂_ij Φ_jj), a third of the time of the two batched n × n products.  The result is the
    same matrix to round-off (1e-15 in correlation scale) and symmetric bit for bit (one triangle of the
    coupled block mirrored, the other blocks by construction), so P̂ stays exactly symmetric in the walk."""

    def __init__(self, Phi: np.ndarray, Q: np.ndarray):
        self.Phi, self.Q = Phi, Q
        off = np.any(Phi - np.diag(np.diag(Phi)) != 0, axis=1)
        self.nc = int(np.max(np.where(off)[0]) + 1) if off.any() else 0     # rows [0, nc) coupled
        d = np.diag(Phi)
        self.Phi_c, self.dv, self.dd = np.ascontiguousarray(Phi[:self.nc]), d[self.nc:], np.outer(d, d)

    def __call__(self, P: np.ndarray) -> np.ndarray:
        c = self.nc
        Y = np.matmul(self.Phi_c, P)                   # (B, c, n): the coupled rows of Φ P̂
        out = P * self.dd                              # Φ_ii P̂_ij Φ_jj (the coupled rows and columns overwritten)
        Pcc = np.matmul(Y, self.Phi_c.T)
        out[:, :c, :c] = np.tril(Pcc) + np.swapaxes(np.tril(Pcc, -1), 1, 2)
        Pcd = Y[:, :, c:] * self.dv                    # (Φ P̂)_rj Φ_jj
        out[:, :c, c:] = Pcd
        out[:, c:, :c] = np.swapaxes(Pcd, 1, 2)
        out += self.Q
        return out


def aided_nav_error_matrix() -> np.ndarray:
    """δz (tangent) → the filter's error state δe = x ⊖ x̂ over AIDED_FILTER (truth minus estimate)."""
    pairs = [("r_i", "rh_i"), ("v_i", "vh_i"), ("q_ib", "qh_ib")] + [
        (n, "h_" + n) for n in NAV_MODELED + AIDING_MODELED]
    E = np.zeros((AIDED_FILTER.nt, STATE.nt))
    r = 0
    for a, b in pairs:
        ta, tb = STATE.tslice(a), STATE.tslice(b)
        k = ta.stop - ta.start
        E[r:r + k, ta] = np.eye(k)
        E[r:r + k, tb] = -np.eye(k)
        r += k
    return E


def initial_filter_covariance(cl: ClosedLoop) -> np.ndarray:
    G0 = np.asarray(Linearization(cl).initial(cl.k)[1])
    E = aided_nav_error_matrix()
    P = E @ (G0 * source_variances(cl.scenario)) @ G0.T @ E.T
    for n in AIDING_MODELED:
        sl = AIDED_FILTER.tslice(n)
        P[sl, :] = 0.0
        P[:, sl] = 0.0
        P[sl, sl] = np.diag(cl.ap.error_sigma[n] ** 2)
    return 0.5 * (P + P.T)


def filter_process_noise(cl: ClosedLoop) -> np.ndarray:
    """The filter's assumed noise variances per step (AIDED_FILTER_NOISE): the truth's IMU noises and
    Gauss–Markov drivers (as for the unaided filter), the aiding errors' drivers from the design priors."""
    q_all = noise_variances(cl.scenario)
    dt = cl.dt
    q = np.zeros(AIDED_FILTER_NOISE.n)
    for b in AIDED_FILTER_NOISE.blocks:
        n = b.name[3:] if b.name.startswith("xi_") else b.name
        if n in AIDING_MODELED:
            decay = 1 - np.exp(-2 * dt / cl.ap.error_tau_s[n])
            q[AIDED_FILTER_NOISE.slice(b.name)] = cl.ap.error_sigma[n] ** 2 * decay
        else:
            q[AIDED_FILTER_NOISE.slice(b.name)] = q_all[NOISE.slice(b.name)]
    return q


def filter_step_kernel(cl: ClosedLoop, cov_function, modeled: list, name: str):
    """(z, t, h) → (Φ̂, Γ) of one step of a filter design model (``cov_function``, estimating the blocks
    ``modeled``), fed by the measurements the flight computer sees at the step start.  The parameters
    enter symbolically: one compiled kernel per structure.  Used by the unaided and the aided P̂."""
    call = numpy_call(filter_step_function(cl, cov_function, modeled, name))
    return lambda z, t, h: call(z, t, h, cl.k)


def filter_step_function(cl: ClosedLoop, cov_function, modeled: list, name: str) -> ca.Function:
    """The compiled Function (z, t, h, k) → (Φ̂, Γ) behind :func:`filter_step_kernel` (for batched evaluation).
    ``name`` names the design model (``cov_function``, ``modeled``): the graph store finds it by that name."""
    def build():
        sym = cl.sym
        f = cov_function(sym.fp.mu_m3ps2, sym.taus, sym.dt, cl.k_sym)
        zs, ts, hs = ca.SX.sym("z", STATE.n), ca.SX.sym("t"), ca.SX.sym("h")
        acc, gyr = imu_measurements(cl, zs, ca.DM.zeros(NOISE.n), ts, "peg", cl.design0())
        u = STATE.unpack(zs)
        x = ca.vertcat(u["rh_i"], u["vh_i"], u["qh_ib"], *[u["h_" + n] for n in modeled])
        _, Phi, Gam = f(x, acc, gyr, hs, cl.k_sym)
        return ca.Function(name, [zs, ts, hs, cl.k_sym], [Phi, Gam])
    return maybe_compile(cl.graph(name, build))


#: steps of a batched filter-kernel call: its outputs (~0.6 MB) stay in cache (256: slower than a call a step)
FILTER_CHUNK = 16


def filter_step_terms(f: ca.Function, fl, k: np.ndarray, q: np.ndarray):
    """(op index, Φ̂, Γ Q Γᵀ) of every step of the nominal ``fl``, in order, from the compiled filter step
    kernel ``f`` (:func:`filter_step_function`) evaluated :data:`FILTER_CHUNK` steps a call, and Γ Q Γᵀ of
    those steps in one stacked product: the same products as a call a step (each Φ̂ in numpy_call's
    row-major layout: BLAS rounds the transposed one differently), without ~15 µs of call overhead a step."""
    from symascent.io.compile import numpy_map
    js = [j for j, op in enumerate(fl.ops) if op.kind == "step"]
    Z, T, Hs = fl.z[js], np.array([fl.ops[j].t for j in js]), np.array([fl.ops[j].h for j in js])
    (rp, cp), (rg, cg) = f.size_out(0), f.size_out(1)
    # CasADi's map into buffers reused by every chunk (the C driver, with fresh output arrays a chunk, was
    # measured no faster: 0.19–0.20 s against 0.17–0.19 s for the unaided history)
    calls: dict = {}
    for e0 in range(0, len(js), FILTER_CHUNK):
        m = min(FILTER_CHUNK, len(js) - e0)
        if m not in calls:
            calls[m] = numpy_map(f, m)
        Phis, Gams = calls[m](Z[e0:e0 + m], T[e0:e0 + m], Hs[e0:e0 + m], k)
        Gam = np.ascontiguousarray(Gams.reshape(m, cg, rg).transpose(0, 2, 1))
        GQG = np.matmul(Gam * q, np.swapaxes(Gam, 1, 2))
        for i, Phi in enumerate(Phis.reshape(m, cp, rp)):
            yield js[e0 + i], Phi.T.copy(), GQG[i]


def _step_function(cl: ClosedLoop) -> ca.Function:
    """The aided filter's step (the filter's τ of the aiding errors are the truth's: the same keys)."""
    return filter_step_function(cl, aided_filter_covariance_function, NAV_MODELED + AIDING_MODELED,
                                "aided_filter_cov_step")


def nominal_filter_covariances(cl: ClosedLoop, fl) -> FilterCovariances:
    """P̂ along a recorded aided nominal ``fl`` (the update's P̂⁺ from
    :meth:`~symascent.closedloop.assembly.ClosedLoop.filter_update_function`: the same update expressions)."""
    step = _step_function(cl)
    q = filter_process_noise(cl)
    P = initial_filter_covariance(cl)
    w0 = np.zeros(NOISE.n)
    P0 = P
    before, by_step, sig, joseph, jac = {}, {}, [], {}, {}
    no_force = {me.name: np.zeros(me.size) for me in fl.plan.measurements}     # nothing forced on the nominal
    for me in fl.plan.measurements:            # every update's H in one evaluation per sensor
        js = [j for j, op in enumerate(fl.ops) if op.role == "update" and op.sensor == me.name]
        if js:
            Hs = cl.measurement_jacobians(fl.z[js], [fl.ops[j].t for j in js], me.name)
            jac.update({(me.name, fl.ops[j].k): H for j, H in zip(js, Hs)})
    terms = filter_step_terms(step, fl, cl.k, q)
    for j, op in enumerate(fl.ops):
        if op.kind == "step":
            sig.append(np.sqrt(np.maximum(np.diag(P)[:9], 0)))
            _, Phi, GQG = next(terms)
            P = Phi @ P @ Phi.T + GQG
            P = 0.5 * (P + P.T)
        elif op.role == "update":
            before[j] = P
            by_step[(op.sensor, op.k)] = P
            if not op.used:                  # the filter's use condition kept the measurement out
                continue
            if op.sensor not in joseph:
                joseph[op.sensor] = numpy_call(cl.filter_update_function(op.sensor))
            P = joseph[op.sensor](fl.z[j], w0, op.t, P, no_force[op.sensor], cl.k)[0]
            P = 0.5 * (P + P.T)
    sig.append(np.sqrt(np.maximum(np.diag(P)[:9], 0)))
    return FilterCovariances(before, by_step, np.array(sig), P, P0, jac,
                             transitions_from=lambda: _filter_transitions(fl, step, cl.k, q, len(P)))


def _filter_transitions(fl, step: ca.Function, k: np.ndarray, q, n: int) -> dict:
    """(sensor, k) → :class:`Transition` of the filter's design model from the previous update op (or t0) to
    each update op of the nominal ``fl`` that has steps before it (the same step kernel and noise as
    :func:`nominal_filter_covariances`)."""
    trans = {}
    Phi_i, Q_i, steps = np.eye(n), np.zeros((n, n)), 0
    terms = filter_step_terms(step, fl, k, q)
    for j, op in enumerate(fl.ops):
        if op.kind == "step":
            _, Phi, GQG = next(terms)
            Phi_i, Q_i, steps = Phi @ Phi_i, Phi @ Q_i @ Phi.T + GQG, steps + 1
        elif op.role == "update":
            if steps:                 # after another update of the same step: Φ = I, Q = 0, nothing to do
                trans[(op.sensor, op.k)] = Transition(Phi_i, 0.5 * (Q_i + Q_i.T))
            Phi_i, Q_i, steps = np.eye(n), np.zeros((n, n)), 0
    return trans


def nominal_measurements(cl: ClosedLoop, fl) -> dict:
    """The measurement schedule of an aided nominal and its predicted residual σ: sensor → {"t" (M,),
    "delivered" (M,) the sensor reported and the filter used it, "used" (M,) the filter's use condition held,
    "sigma" (M, m) √diag(H P̂⁻ Hᵀ + R), the σ of LinCov's residual (and the gate's, with the nominal gains)}."""
    from symascent.fsw.aiding import noise_covariance
    fc = fl.filter_cov
    out = {}
    for me in fl.plan.measurements:
        ops = [op for op in fl.ops if op.role == "update" and op.sensor == me.name]
        R = np.diag(noise_covariance(me.name, cl.ap))
        sig = []
        for op in ops:
            P, H = fc.gains(me.name, op.k)
            sig.append(np.sqrt(np.diag(H @ P @ H.T) + R))
        out[me.name] = {"t": np.array([op.t for op in ops]), "delivered": np.array([op.valid for op in ops]),
                        "used": np.array([op.used for op in ops]), "sigma": np.array(sig)}
    return out
