"""Consistency tier: the AD Jacobians of the step map equal central finite differences.

Finite differences are a test oracle only; the product uses AD.  Evaluated at random off-nominal
states of every mode and at the event maps, in tangent coordinates (quaternion errors by retraction).
"""
import numpy as np
import pytest

from symascent.closedloop.assembly import NOISE, STATE, ClosedLoop
from symascent.closedloop.linearize import Linearization
from symascent.config import scenario as config
from symascent.truth.errors import error_states, white_noises

CL = ClosedLoop(config.load("baseline"))
LIN = Linearization(CL)

# typical magnitudes of a tangent coordinate, used to scale the random state offset and the FD step
SCALE = np.ones(STATE.nt)
for name, s in {"r_i": 50.0, "v_i": 0.5, "q_ib": 0.01, "omega_b": 0.003, "m": 20.0, "rh_i": 50.0,
                "vh_i": 0.5, "qh_ib": 0.01, "dv_i": 0.5, "vgo_i": 1.0, "rd_i": 50.0, "rbias_i": 5.0,
                "rgrav_i": 5.0, "tgo_prev": 0.5, "lam_i": 1e-3, "lamdot_i": 1e-5, "t_lam": 0.1,
                "t_call": 0.1, "tgo_call": 0.1, "qhold_ib": 0.01}.items():
    SCALE[STATE.tslice(name)] = s
for n in ("thr_bias", "acs_bias"):
    SCALE[STATE.tslice(n)] = 1.0
# noise inputs scaled by their own size: a 1-sigma-per-step white-noise sample, and the 1-sigma of the
# error parameter for each Gauss-Markov driver (a zero-sigma component gets the block's largest sigma)
WSCALE = np.ones(NOISE.n)
for wn in white_noises(CL.scenario):
    WSCALE[NOISE.slice(wn.name)] = np.sqrt(wn.psd / CL.dt)
for es in error_states(CL.scenario):
    WSCALE[NOISE.slice("xi_" + es.name)] = np.where(es.sigma > 0, es.sigma, es.sigma.max())


def fd_jacobian(fun, x0, scale, eps=1e-5):
    cols = []
    for j in range(len(x0)):
        e = np.zeros(len(x0))
        e[j] = eps * scale[j]
        cols.append((fun(x0 + e) - fun(x0 - e)) / (2 * e[j]))
    return np.array(cols).T


def rel_err(A, B, scale):
    # column-scaled comparison: compare the responses to typical-size perturbations
    As, Bs = A * scale, B * scale
    return np.linalg.norm(As - Bs) / np.linalg.norm(As)


@pytest.fixture(scope="module")
def FL(baseline_flight):
    """The baseline nominal flight (session fixture, shared with other files)."""
    return baseline_flight


def random_state(FL, op_index, rng):
    z = FL.z[op_index]
    return np.asarray(STATE.retract(z, rng.standard_normal(STATE.nt) * SCALE)).ravel()


@pytest.mark.parametrize("mode", ["vr", "po", "peg", "fc"])
def test_step_jacobian_matches_central_differences(FL, mode):
    rng = np.random.default_rng(7)
    j = next(i for i, op in enumerate(FL.ops) if op.kind == "step" and op.mode == mode and op.t > 2.0
             and (mode != "peg" or op.t > 100))
    op = FL.ops[j]
    z = random_state(FL, j, rng)
    w = rng.standard_normal(NOISE.n) * WSCALE
    d = CL.design0()
    F = CL.step_function(mode)
    zn, A, B = (np.asarray(x) for x in LIN.step_jacobian(mode)(z, w, op.t, op.h, d, CL.k))
    zn = zn.ravel()
    g_z = lambda dz: np.asarray(STATE.local(np.asarray(F(STATE.retract(z, dz), w, op.t, op.h, d, CL.k)).ravel(),
                                            zn)).ravel()
    g_w = lambda dw: np.asarray(STATE.local(np.asarray(F(z, w + dw, op.t, op.h, d, CL.k)).ravel(), zn)).ravel()
    A_fd = fd_jacobian(g_z, np.zeros(STATE.nt), SCALE)
    B_fd = fd_jacobian(g_w, np.zeros(NOISE.n), WSCALE)
    assert rel_err(A, A_fd, SCALE) < 1e-6
    assert rel_err(B, B_fd, WSCALE) < 1e-6


@pytest.mark.parametrize("name", ["peg_init", "peg_update", "fc_event"])
def test_event_jacobian_matches_central_differences(FL, name):
    rng = np.random.default_rng(11)
    j = next(i for i, op in enumerate(FL.ops) if op.kind == name)
    op = FL.ops[j]
    z = random_state(FL, j, rng) if name != "peg_init" else np.asarray(
        STATE.retract(FL.z[j], rng.standard_normal(STATE.nt) * SCALE * 0.2)).ravel()
    E = CL.events[name]
    zn, A, Gt = (np.asarray(x) for x in LIN.events[name](z, op.t, CL.k))
    zn = zn.ravel()
    g = lambda dz: np.asarray(STATE.local(np.asarray(E(STATE.retract(z, dz), op.t, CL.k)).ravel(), zn)).ravel()
    A_fd = fd_jacobian(g, np.zeros(STATE.nt), SCALE)
    assert rel_err(A, A_fd, SCALE) < 1e-6
    gt = lambda dt: np.asarray(STATE.local(np.asarray(E(z, op.t + dt[0], CL.k)).ravel(), zn)).ravel()
    Gt_fd = fd_jacobian(gt, np.zeros(1), np.ones(1), eps=1e-4)
    assert np.linalg.norm(Gt.ravel() - Gt_fd.ravel()) <= 1e-6 * max(np.linalg.norm(Gt_fd), 1e-12) + 1e-12
