"""Events are declarations (issue 10): a test scenario declares two extra transitions — a time-triggered
jettison inside a step (a mass drop at an off-grid time) and a state-triggered event when the navigated
altitude reaches 5 km (a second mass drop, shaped at equal absolute time, crossing found by the bracketed
secant) — with no code change outside the declaration.  Nominal, LinCov and the Monte Carlo batch walk
use them through the one flight plan; the shaping is checked against brute-force re-triggered nonlinear
flights, as the fine-count shaping is."""
import casadi as ca
import numpy as np
import pytest

from symascent import lincov
from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import SOURCES, STATE, ClosedLoop
from symascent.closedloop.flightplan import Phase, Transition, ascent_plan, jump_function, trigger_function
from symascent.config import load
from symascent.montecarlo.batch import BatchKernels, fly_batch
from symascent.montecarlo.sampling import draw, max_steps

ALT_M = 5000.0
T_JETTISON_S = 150.05         # inside the step [150.0, 150.1), after the altitude event (≈ 111 s)
DM_ALT_KG, DM_JET_KG = 20.0, 25.0


def _drop(cl, name, dm):
    def expr(z, t):
        u = dict(STATE.unpack(z))
        u["m"] = u["m"] - dm
        return STATE.pack(u)
    return jump_function(name, ca.SX.sym("z", STATE.n), ca.SX.sym("t"), expr, cl.k_sym)


def _psi_alt(cl, radius_m):
    z, t = ca.SX.sym("z", STATE.n), ca.SX.sym("t")
    return trigger_function("psi_alt", z, t, lambda zz, tt, p: p[0] - (ca.norm_2(STATE.unpack(zz)["rh_i"]) - radius_m),
                            cl.k_sym)


def declared_plan(cl, alt_jump: bool = True, align_clock: bool = False):
    """The seed's flight plus two declared events (the declaration is all there is)."""
    plan = ascent_plan(cl)
    dt = cl.scenario.sim.dt_s
    maps = {"psi_alt": _psi_alt(cl, cl.scenario.planet.radius_m)} | ({"drop_alt": _drop(cl, "drop_alt", DM_ALT_KG)}
                                                               if alt_jump else {})
    plan = plan.with_transition(
        Transition("altitude_5km", "peg", "peg_high", jump="drop_alt" if alt_jump else None, trigger="psi_alt",
                   params=(ALT_M,), align_clock=align_clock), maps,
        split=Phase("peg_high", "peg", call="peg_update", call_period_s=dt))
    return plan.with_transition(
        Transition("jettison", "peg_high", "peg_light", jump="drop_jet", at_s=T_JETTISON_S),
        {"drop_jet": _drop(cl, "drop_jet", DM_JET_KG)},
        split=Phase("peg_light", "peg", call="peg_update", call_period_s=dt))


@pytest.fixture(scope="module")
def setup():
    cl = ClosedLoop(load("baseline"))
    plan = declared_plan(cl)
    fl = simulate.nominal(cl, plan=plan)
    return cl, plan, fl


def test_declared_events_happen_exactly(setup):
    cl, plan, fl = setup
    base = simulate.nominal(cl)
    te = fl.event_times["altitude_5km"]
    # the navigated altitude is 5 km at the crossing (secant to 1e-12 s)
    j = next(j for j, op in enumerate(fl.ops) if op.transition == "altitude_5km")
    alt = np.linalg.norm(STATE.unpack(fl.z[j])["rh_i"]) - cl.scenario.planet.radius_m
    assert alt == pytest.approx(ALT_M, abs=1e-6)
    assert fl.ops[j].t == te and not np.isclose(te / cl.dt, round(te / cl.dt))
    # the jettison at its exact off-grid time, splitting its step; both masses dropped
    jj = next(j for j, op in enumerate(fl.ops) if op.transition == "jettison")
    assert fl.ops[jj].t == T_JETTISON_S and fl.ops[jj - 1].h == pytest.approx(0.05)
    m = STATE.unpack(fl.z[-1])["m"][0]
    m0 = STATE.unpack(base.z[-1])["m"][0]
    # lighter vehicle, same propellant flow: MECO mass ≈ base − drops + the propellant saved by a shorter burn
    assert m0 - m > 0 and m0 - m < DM_ALT_KG + DM_JET_KG
    assert fl.t_meco < base.t_meco
    assert set(fl.marks) >= {"altitude_5km", "jettison", "fine_count", "meco"}


def _linear_maps_to(res, j_end):
    M = np.eye(len(res.act))
    for lop in res.propagator.ops[:j_end]:
        M = lop.A @ M
    return M


def test_event_time_shaping_against_retriggered_nonlinear_flights(setup):
    """δt_e = −∂Ψ/∂z δz⁻ / Ψ̇ with δz⁻ the linearly propagated dispersion at the nominal crossing, against
    the crossing time of the re-triggered nonlinear flight (first order: relative error O(ε))."""
    cl, plan, _ = setup
    fl, res = _lincov(cl, plan, (True, False))
    j = next(j for j, op in enumerate(fl.ops) if op.transition == "altitude_5km")
    lop = res.propagator.ops[j]
    assert lop.event == "altitude_5km"
    rng = np.random.default_rng(5)
    xi = rng.standard_normal(SOURCES.n) * np.sqrt(lincov.source_variances(cl.scenario))
    errs = []
    for eps in (0.2, 0.1):
        s = eps * xi
        fl2 = simulate.fly(cl, cl.initial_state(s), plan=plan)
        dte = fl2.event_times["altitude_5km"] - fl.event_times["altitude_5km"]
        dz = _linear_maps_to(res, j) @ (res.G0 @ s)
        pred = -(lop.dpsi @ dz) / lop.psidot
        assert abs(dte) > 1e-4
        errs.append(abs(pred / dte - 1))
    assert errs[1] < 2e-2 and errs[1] < 0.7 * errs[0], errs      # first order: halves with ε


_RUNS: dict = {}


def _lincov(cl, plan, key):
    """Nominal and LinCov of a declared plan, once per variant for the whole module."""
    if key not in _RUNS:
        fl = simulate.nominal(cl, plan=plan)
        _RUNS[key] = (fl, lincov.run(cl, fl))
    return _RUNS[key]


def _residuals(cl, plan, key):
    """(relative residual, dispersion) of the final state at ε = 0.02 and 0.01 of one random draw of all
    initial sources: nonlinear flight vs the product of LinCov's op maps."""
    fl, res = _lincov(cl, plan, key)
    rng = np.random.default_rng(3)
    xi = rng.standard_normal(SOURCES.n) * np.sqrt(lincov.source_variances(cl.scenario))
    truth = np.concatenate([np.arange(STATE.tslice(b).start, STATE.tslice(b).stop)
                            for b in ("r_i", "v_i", "q_ib", "omega_b", "m")])
    sel = np.isin(res.act, truth)
    M = _linear_maps_to(res, len(fl.ops))
    out = []
    for eps in (0.02, 0.01):
        s = eps * xi
        fl2 = simulate.fly(cl, cl.initial_state(s), plan=plan)
        assert abs(fl2.event_times["altitude_5km"] - fl.event_times["altitude_5km"]) > 1e-4   # the event moved
        d_nl = np.asarray(STATE.local(fl2.z[-1], fl.z[-1])).ravel()[res.act]
        d = M @ (res.G0 @ s)
        scale = np.abs(d[sel]) / eps + 1e-12          # ε-independent per-component scale
        out.append((np.linalg.norm((d_nl[sel] - d[sel]) / scale), np.linalg.norm(d[sel] / scale)))
    return out


@pytest.mark.parametrize("alt_jump", [False, True])
def test_whole_flight_with_declared_events_is_second_order(alt_jump):
    """The dispersed nonlinear flight through both declared events, the fine count and MECO against the
    product of LinCov's op maps (absolute-time shaping at the altitude event, clock-aligned at the fine
    count): the residual shrinks 4x when the dispersion is halved.  Measured: without the altitude jump
    map the relative residual is 1.6 % at ε = 0.02; with the 20 kg drop at the crossing the flight is far
    more nonlinear (55 %, in the nearly vanishing ω_z component) but still exactly second order."""
    cl = ClosedLoop(load("baseline"))
    (r1, n1), (r2, n2) = _residuals(cl, declared_plan(cl, alt_jump), (alt_jump, False))
    assert r1 / r2 == pytest.approx(4.0, rel=0.15)
    if not alt_jump:
        assert r1 / n1 < 2e-2


def test_clock_aligned_shaping_is_wrong_at_equal_absolute_time():
    """The f⁺ term of the absolute-time shaping matters: shaping the altitude event clock-aligned (the
    fine count's convention) leaves a first-order residual against the flight at equal absolute time
    (measured: residual ratio 1.0 on halving ε instead of 4)."""
    cl = ClosedLoop(load("baseline"))
    (r1, n1), (r2, n2) = _residuals(cl, declared_plan(cl, alt_jump=False, align_clock=True), (False, True))
    assert r1 / r2 < 2.5


def test_monte_carlo_batch_walk_equals_single_flights(setup):
    """The batch walk of the Monte Carlo (compiled kernels, per-sample crossing times of the declared
    events) flies each sample exactly as a single flight of the same draws does."""
    cl, plan, fl = setup
    kern = BatchKernels(cl, 2, plan)
    r = fly_batch(cl, kern, fl, 11, [0, 1], plan=plan)
    assert r.ok.all()
    for b, i in enumerate((0, 1)):
        d = draw(cl.scenario, 11, i, max_steps(cl.scenario))
        single = simulate.fly(cl, cl.initial_state(d.sources), noise=lambda k, w=d.noise: w[k],
                              plan=plan, funcs={k: (lambda *a, f=f: f(*a)[0].ravel()) for k, f in kern.single.items()
                                                if k.startswith("step_") or k in plan.maps})
        np.testing.assert_allclose(r.z_key[b, -1], single.z[-1], rtol=0, atol=1e-9)
        assert r.t_meco[b] == pytest.approx(single.t_meco, abs=1e-12)
