"""Measurement residuals of a few Monte Carlo samples (issue 12 figures, diagnostics): the batch walk of
:func:`symascent.montecarlo.batch.fly_batch` with its kernels behind a recorder that, at every measurement
update, evaluates each sample's residual r = ỹ ⊖ ŷ(x̂) and the σ the gate compares it with (√S_ii, S = H P̂⁻
Hᵀ + R: the nominal's H and P̂⁻ with the nominal gains, the sample's own with its own P̂).  The walk and its
results are those of the Monte Carlo (the recorder only reads the update calls' inputs)."""
from __future__ import annotations

import numpy as np

from symascent.closedloop.assembly import ClosedLoop
from symascent.closedloop.oplist import Flight
from symascent.fsw.aiding import noise_covariance
from symascent.io.compile import numpy_call
from symascent.montecarlo.batch import BatchKernels, fly_batch


class ResidualRecorder:
    """Batch kernels that also record every update's residuals (attribute access passes through)."""

    def __init__(self, kern: BatchKernels, cl: ClosedLoop, plan):
        self.kern, self.plan = kern, plan
        self.res = {me.name: numpy_call(cl.residual_function(me.name).map(f"residual_{me.name}_map", "serial",
                                                                           kern.B, [3], []))
                    for me in plan.measurements}
        self.R = {me.name: np.diag(noise_covariance(me.name, cl.ap)) for me in plan.measurements}
        self.of = {}
        for me in plan.measurements:
            self.of[me.map] = self.of["nominal_gain_" + me.map] = me
        self.rows = {me.name: [] for me in plan.measurements}

    def __getattr__(self, name):
        return getattr(self.kern, name)

    def _record(self, name, Z, W, t, P, F, H_nom=None):
        me = self.of[name]
        r, valid, H = self.res[me.name](Z.T, W.T, np.full((1, len(Z)), t), self.kern.k)
        m = self.R[me.name].size
        H = H.reshape(m, len(Z), -1).transpose(1, 0, 2) if H_nom is None else None
        if H_nom is not None:
            s2 = np.diag(H_nom @ P @ H_nom.T)[None, :] + self.R[me.name][None, :]
            s2 = np.repeat(s2, len(Z), axis=0)
        else:
            s2 = np.einsum("bij,bjk,bik->bi", H, P, H) + self.R[me.name][None, :]
        used = np.ones(len(Z), bool)
        if me.available is not None:
            used = self.kern.use(me.available, Z, t, np.array(me.params, float)) >= 0
        self.rows[me.name].append((t, r.T.copy(), np.sqrt(s2), valid.ravel() > 0.5, used, np.asarray(F) > 0.5))

    def update_gain(self, name, Z, W, t, P, H, F):
        self._record(name, Z, W, t, P, F, H)
        return self.kern.update_gain(name, Z, W, t, P, H, F)

    def update_own(self, name, Z, W, t, P, F):
        self._record(name, Z, W, t, P, F)
        return self.kern.update_own(name, Z, W, t, P, F)


def residual_histories(cl: ClosedLoop, nominal: Flight, root_seed: int, n: int, own: bool | None = None) -> dict:
    """Residuals of samples 0 … n−1 of the Monte Carlo of ``root_seed``: sensor → {"t" (M,), "r" (M, n, m),
    "sigma" (M, n, m) the gate's σ, "valid", "used" (M, n) the sensor's flag and the filter's use condition
    (both False once the sample's flight has ended), "forced" (M, n, m) the gate-recovery rule's forced
    components (:func:`symascent.fsw.ekf.recovery_force`, the Walker's counts), "accepted" (M, n): every
    component within the gate or forced — the update's own rule}, and "failed" (n,)."""
    own = (cl.scenario.sensors.monte_carlo_filter == "own") if own is None else bool(own)
    kern = BatchKernels(cl, n, nominal.plan, own=own)
    rec = ResidualRecorder(kern, cl, nominal.plan)
    r = fly_batch(cl, rec, nominal, root_seed, list(range(n)), own_filter=own)
    gate = cl.scenario.sensors.gate_sigma
    out = {"failed": ~r.ok}
    for name, rows in rec.rows.items():
        t = np.array([x[0] for x in rows])
        R, Sg = np.array([x[1] for x in rows]), np.array([x[2] for x in rows])
        flying = t[:, None] < r.t_meco[None, :]           # a sample's updates end with its flight
        valid, used = np.array([x[3] for x in rows]) & flying, np.array([x[4] for x in rows]) & flying
        forced = np.array([x[5] for x in rows]) & (valid & used)[:, :, None]
        acc = valid & used & np.all((np.abs(R) <= gate * Sg) | forced, axis=2)
        out[name] = {"t": t, "r": R, "sigma": Sg, "valid": valid, "used": used, "forced": forced, "accepted": acc}
    return out
