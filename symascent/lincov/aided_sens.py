"""Exact sensitivities of an aided flight's error budget to its error levels (issue 12, sizing with aiding).

Unaided, every 3σ² is linear in the error variances (:mod:`symascent.design.sizing`).  With measurement
updates it is not: the gain K = P̂⁻Hᵀ(HP̂⁻Hᵀ + R)⁻¹ of every update comes from the filter's own covariance
P̂, which follows the filter's assumed levels — its P̂(t0), its process noise q̂ and its R, the same keys as
the truth's, so a hardware grade moves them together with the truth's S0 and Q.

Every level is linear in the variance scales s_i = g_i² of the catalogue items: X(s) = X_rest + Σ s_i X_i
for X = S0, Q, P̂(t0), q̂, R (:class:`Levels`; the parts X_i are differences of :func:`levels` of scenarios,
built by the caller).  For one nominal flight (its schedule and its linearisation do not depend on the
levels: the residuals are zero) this module evaluates, at any s, every requested output's variance
V(s) and its exact gradient ∂V/∂s:

* P̂ along the op list with its tangents Ṗ̂_i: over the steps the filter's design-model transition Φ̂ and
  the accumulated process noise of each part (computed once, the same kernel as
  :func:`symascent.closedloop.aiding.nominal_filter_covariances`), at each update the Joseph form of
  :mod:`symascent.fsw.ekf` with its tangent (:func:`~symascent.fsw.ekf.gain_tangent`,
  :func:`~symascent.fsw.ekf.joseph_tangent`);
* every update op's map about the zero-residual nominal.  The update sets x̂⁺ = x̂ ⊕ K r(z, w), so in the
  tangent coordinates exactly A = I + M K N_z, B = M K N_w with M = ∂(z with x̂ ⊕ δ)/∂δ and N = ∂r/∂(z, w)
  by AD of the closed loop's own update pieces (independent of the levels, once per op).  Their tangents
  are Ȧ_i = M K̇_i N_z, Ḃ_i = M K̇_i N_w.  At s = 1 these reproduce the engine's AD Jacobians of the update
  maps (test);
* the budget by the engine's adjoint sweep with that tangent (:meth:`~symascent.lincov.engine.Propagator.adjoint`,
  one backward sweep with nd tangent directions, the directions that move the filter), plus the direct
  terms of S0 and Q, which enter linearly.

Steps, guidance calls and events do not depend on the levels; only the update ops of the propagator are
replaced (in place, for the sweep, then restored) by their maps at s.  No finite differences.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from symascent.closedloop.aiding import filter_process_noise, filter_step_kernel, initial_filter_covariance
from symascent.closedloop.assembly import NOISE, STATE, ClosedLoop, filter_state, with_filter_state
from symascent.closedloop.sources import noise_variances, source_variances
from symascent.fsw import ekf
from symascent.fsw.aiding import MEASUREMENTS
from symascent.fsw.errormodel import AIDING_MODELED, NAV_MODELED
from symascent.fsw.filtercov import AIDED_FILTER, aided_filter_covariance_function, measurement_function
from symascent.io.compile import numpy_call
from symascent.lincov.budget import output_rows
from symascent.lincov.engine import LinOp
from symascent.lincov.propagate import LinCovResult


@dataclass(frozen=True)
class Levels:
    """The error levels of one configuration: what the truth draws and what the filter assumes (SI)."""
    S0: np.ndarray      # truth initial-source variances (SOURCES)
    Q: np.ndarray       # truth noise variances of one step (NOISE)
    P0: np.ndarray      # the filter's P̂(t0) (AIDED_FILTER tangent)
    q: np.ndarray       # the filter's process-noise variances of one step (AIDED_FILTER_NOISE)
    R: dict             # sensor → the filter's measurement-noise variances (diagonal of R)

    def plus(self, other: "Levels", a: float = 1.0) -> "Levels":
        """self + a · other."""
        return Levels(self.S0 + a * other.S0, self.Q + a * other.Q, self.P0 + a * other.P0, self.q + a * other.q,
                      {s: self.R[s] + a * other.R[s] for s in self.R})

    def moves_filter(self) -> bool:
        """Whether this part changes any assumption of the filter (else it enters the budget linearly)."""
        return bool(np.any(self.P0 != 0) or np.any(self.q != 0) or any(np.any(v != 0) for v in self.R.values()))


def levels(cl: ClosedLoop) -> Levels:
    """The levels of a scenario (its truth sources and the filter's assumptions)."""
    sc = cl.scenario
    return Levels(source_variances(sc), noise_variances(sc), initial_filter_covariance(cl), filter_process_noise(cl),
                  {s: np.asarray(cl.ap.noise_sigma[s], float) ** 2 for s in MEASUREMENTS})


def update_pieces_function(cl: ClosedLoop, sensor: str, act: np.ndarray) -> ca.Function:
    """(z, t, k) → (M, N_z, N_w, H, valid) of one update about a zero-residual state: M = ∂(z with
    x̂ ⊕ δ)/∂δ (active rows), N = ∂r/∂(δz, δw) of the residual the update corrects with (active columns),
    H the filter's measurement Jacobian, the sensor's data-valid flag (CasADi VM; nothing compiled)."""
    z, t, k = ca.SX.sym("z", STATE.n), ca.SX.sym("t"), cl.k_sym
    dz, dw, de = ca.SX.sym("dz", STATE.nt), ca.SX.sym("dw", NOISE.n), ca.SX.sym("de", AIDED_FILTER.nt)
    r, valid, _ = cl.residual_expr(STATE.retract(z, dz), dw, t, sensor)
    at0 = lambda e: ca.densify(ca.substitute(ca.substitute(e, dz, ca.DM.zeros(STATE.nt)), dw, ca.DM.zeros(NOISE.n)))
    zd = STATE.unpack(z)
    x = filter_state(zd)
    moved = STATE.pack(with_filter_state(zd, AIDED_FILTER.retract(x, de)))
    M = ca.densify(ca.substitute(ca.jacobian(STATE.local(moved, z), de), de, ca.DM.zeros(AIDED_FILTER.nt)))
    H = measurement_function(sensor, cl.ap)(x, t)[1]
    ia = [int(i) for i in act]
    return ca.Function(f"update_pieces_{sensor}", [z, t, k],
                       [M[ia, :], at0(ca.jacobian(r, dz))[:, ia], at0(ca.jacobian(r, dw)), H, at0(valid)],
                       ["z", "t", "k"], ["M", "Nz", "Nw", "H", "valid"])


@dataclass
class Evaluation:
    """V (outputs,) 1σ² and dV (outputs, parts) = ∂V/∂s at the scales s."""
    s: np.ndarray
    V: np.ndarray
    dV: np.ndarray
    wall_s: float


class AidedSensitivity:
    """The budget of an aided flight as a function of the variance scales s of the parts, with its exact
    gradient.  ``res``: a LinCov of the configuration at s = 1 (its propagator's ops are re-used; the update
    ops are replaced by their maps at each evaluated s).  ``rest`` + Σ ``parts`` must be the configuration's
    levels at s = 1.  ``outputs``: the requirement names (:func:`symascent.lincov.budget.output_rows`)."""

    def __init__(self, res: LinCovResult, rest: Levels, parts: list, outputs: list):
        t0 = time.perf_counter()
        self.res, self.prop = res, res.propagator
        self.cl, self.fl = self.prop.cl, self.prop.fl
        self.rest, self.parts = rest, list(parts)
        self.moving = [i for i, p in enumerate(self.parts) if p.moves_filter()]
        names, rows = output_rows(res)
        unknown = [n for n in outputs if n not in names]
        if unknown:
            from symascent.config.scenario import ConfigError
            raise ConfigError(f"requirements.{unknown[0]}: unknown output (known: {', '.join(names)})")
        self.outputs = list(outputs)
        self.inject, self.owner = {}, []
        for o, n in enumerate(self.outputs):
            idx, R, f = rows[names.index(n)]
            for r in R:
                self.inject.setdefault(idx, []).append((len(self.owner), r * np.sqrt(f)))
                self.owner.append(o)
        self.owner = np.array(self.owner)
        self.updates = [j for j, op in enumerate(self.fl.ops) if op.role == "update"]
        self.base_ops = {j: self.prop.ops[j] for j in self.updates}
        self._pieces()
        self._transitions()
        self.setup_s = time.perf_counter() - t0

    def _pieces(self):
        fl, cl = self.fl, self.cl
        funcs, self.pieces = {}, {}
        for j in self.updates:
            op = fl.ops[j]
            if op.sensor not in funcs:
                funcs[op.sensor] = numpy_call(update_pieces_function(cl, op.sensor, self.prop.act))
            M, Nz, Nw, H, valid = funcs[op.sensor](fl.z[j], op.t, cl.k)
            # delivered: the sensor reported and the filter's use condition let it in (else the identity, no
            # P̂ update, as in the engine and the nominal filter covariance)
            delivered = bool(float(np.asarray(valid).ravel()[0]) > 0.5) and op.used
            self.pieces[j] = (op.sensor, M, Nz, Nw, H, delivered)

    def _transitions(self):
        """Φ̂ and each part's accumulated process noise from one update (or t0) to the next: the filter's
        design-model steps of :func:`~symascent.closedloop.aiding.nominal_filter_covariances`."""
        cl, fl = self.cl, self.fl
        step = filter_step_kernel(cl, aided_filter_covariance_function, NAV_MODELED + AIDING_MODELED,
                                  "aided_filter_cov_step")
        qs = np.array([self.rest.q] + [p.q for p in self.parts])
        n = AIDED_FILTER.nt
        Phi_i, Q_i = np.eye(n), np.zeros((len(qs), n, n))
        self.trans = {}
        for j, op in enumerate(fl.ops):
            if op.kind == "step":
                Phi, Gam = step(fl.z[j], op.t, op.h)
                Qk = (Gam[None] * qs[:, None, :]) @ Gam.T
                Phi_i, Q_i = Phi @ Phi_i, Phi @ Q_i @ Phi.T + Qk
            elif op.role == "update":
                self.trans[j] = (Phi_i, 0.5 * (Q_i + Q_i.transpose(0, 2, 1)))
                Phi_i, Q_i = np.eye(n), np.zeros_like(Q_i)

    def levels_at(self, s) -> Levels:
        lv = self.rest
        for si, p in zip(s, self.parts):
            lv = lv.plus(p, float(si))
        return lv

    def filter_sweep(self, s):
        """P̂⁻ and the gain K of every update at s, with their tangents along the moving parts:
        {op index: (P⁻, K, [dP⁻_i], [dK_i])} (K None for an update the sensor did not deliver)."""
        s = np.asarray(s, float)
        lv = self.levels_at(s)
        mv = self.moving
        P = lv.P0
        dP = [self.parts[i].P0 for i in mv]
        out = {}
        for j in self.updates:
            Phi, Qc = self.trans[j]
            P = Phi @ P @ Phi.T + Qc[0] + np.tensordot(s, Qc[1:], 1)
            P = 0.5 * (P + P.T)
            dP = [Phi @ d @ Phi.T + Qc[1 + i] for d, i in zip(dP, mv)]
            dP = [0.5 * (d + d.T) for d in dP]
            sensor, _, _, _, H, valid = self.pieces[j]
            if not valid:
                out[j] = (P, None, dP, None)
                continue
            R = np.diag(lv.R[sensor])
            S = ekf.innovation_covariance(P, H, R)
            K = ekf.gain(P, H, S)
            dR = [np.diag(self.parts[i].R[sensor]) for i in mv]
            dK = [ekf.gain_tangent(P, H, R, K, d, r) for d, r in zip(dP, dR)]
            out[j] = (P, K, dP, dK)
            dP = [ekf.joseph_tangent(P, K, H, R, d, k, r) for d, k, r in zip(dP, dK, dR)]
            dP = [0.5 * (d + d.T) for d in dP]
            P = ekf.joseph(P, K, H, R)
            P = 0.5 * (P + P.T)
        return out

    def update_op(self, j: int, K) -> LinOp:
        """The map of update op j with gain K: A = I + M K N_z, B = M K N_w (the engine's op if not delivered)."""
        if K is None:
            return self.base_ops[j]
        _, M, Nz, Nw, _, _ = self.pieces[j]
        MK = M @ K
        return LinOp(np.eye(len(M)) + MK @ Nz, MK @ Nw)

    def evaluate(self, s) -> Evaluation:
        """V(s) and ∂V/∂s of every output (the engine's adjoint sweep and its tangent)."""
        t0 = time.perf_counter()
        s = np.asarray(s, float)
        lv = self.levels_at(s)
        sweep = self.filter_sweep(s)
        ops = self.prop.ops
        for j, (_, K, _, _) in sweep.items():
            ops[j] = self.update_op(j, K)
        nd = len(self.moving)
        none = [None] * nd

        def tangent(j, lop):
            item = sweep.get(j)
            if item is None or item[1] is None:
                return none
            _, M, Nz, Nw, _, _ = self.pieces[j]
            out = []
            for dK in item[3]:
                MdK = M @ dK
                out.append((MdK @ Nz, MdK @ Nw))
            return out

        try:
            Lam, nwc, dLam, dnwc = self.prop.adjoint(self.inject, len(self.owner), lv.Q, tangent=tangent, nd=nd)
        finally:
            for j, lop in self.base_ops.items():        # the propagator is left as it was (the maps at s = 1)
                ops[j] = lop
        G0 = self.res.G0
        LG = Lam @ G0
        src = LG ** 2 * lv.S0
        rows_V = src.sum(axis=1) + nwc.sum(axis=1)
        qpos = lv.Q > 0
        nb2 = np.where(qpos, nwc / np.where(qpos, lv.Q, 1.0), 0.0)      # Σ_k (λB)² per channel
        rows_dV = np.zeros((len(self.owner), len(self.parts)))
        for i, p in enumerate(self.parts):
            rows_dV[:, i] = (LG ** 2 * p.S0).sum(axis=1) + (nb2 * p.Q).sum(axis=1)
        for a, i in enumerate(self.moving):
            rows_dV[:, i] += (2 * LG * (dLam[a] @ G0) * lv.S0).sum(axis=1) + dnwc[a].sum(axis=1)
        V = np.zeros(len(self.outputs))
        dV = np.zeros((len(self.outputs), len(self.parts)))
        np.add.at(V, self.owner, rows_V)
        np.add.at(dV, self.owner, rows_dV)
        return Evaluation(s, V, dV, time.perf_counter() - t0)
