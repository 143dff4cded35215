"""The nominal's runs of plain steps in one compiled chain call (symascent.closedloop.span) record the same
flight as the step-by-step walk, bit for bit, and stop where it stops: at the fine-count crossing inside a
chain, at the measurement steps of an aided plan, at a failure the monitor names (issue 13)."""

import numpy as np
import pytest

from symascent.closedloop import flight as simulate
from symascent.closedloop import span
from symascent.closedloop.assembly import NOISE, ClosedLoop
from symascent.closedloop.flightplan import Phase, Transition
from symascent.closedloop.oplist import FlightFailed
from symascent.config import scenario as config
from symascent.io.compile import compiler

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler: no chain")


def _both(sc, declare=None):
    """(span walk, step walk) of a scenario with the compiled kernels: a flight or the failure message.
    ``declare(cl, plan)``: a plan with more transitions."""
    cl = ClosedLoop(sc)
    plan = simulate.ascent_plan(cl)
    plan = declare(cl, plan) if declare is not None else plan
    funcs = simulate.numeric_functions(plan, compiled=True)
    w0 = np.zeros((1, NOISE.n))
    out = []
    for noise in (None, lambda k: w0):        # a noise function: the walk goes step by step
        try:
            out.append(simulate.fly(cl, cl.initial_state(), noise=noise, funcs=funcs, plan=plan))
        except FlightFailed as e:
            out.append(str(e))
    return out


def _same(a, b):
    assert a.ops == b.ops and np.array_equal(a.z, b.z) and a.n_steps == b.n_steps and a.marks == b.marks
    assert a.event_times.keys() == b.event_times.keys()
    for k, v in a.event_times.items():
        assert v == b.event_times[k] or (np.isnan(v) and np.isnan(b.event_times[k])), k


def test_span_walk_is_the_step_walk_on_the_baseline(monkeypatch):
    calls = []
    run = span.SpanRunner.run
    monkeypatch.setattr(span.SpanRunner, "run", lambda self, k, Z: calls.append(n := run(self, k, Z)) or n)
    a, b = _both(config.load("baseline"))
    _same(a, b)
    steps = sum(calls)
    assert steps > 0.95 * a.n_steps                        # nearly every step went through a chain
    assert len([c for c in calls if c]) < a.n_steps / 10   # many steps a call
    fc = next(j for j, op in enumerate(a.ops) if op.transition == "fine_count")
    assert a.ops[fc].role == "event"                       # the crossing split its step, as step by step


@pytest.mark.parametrize("overrides", [{"target.speed_mps": 2050}, {"sim.t_max_s": 200},
                                       {"control.damping": 50}], ids=lambda o: ",".join(o))
def test_span_walk_fails_where_the_step_walk_fails(overrides):
    a, b = _both(config.load("baseline", overrides))
    assert isinstance(a, str) and a == b, (a, b)


def test_span_walk_is_the_step_walk_with_a_call_every_fifth_step():
    """Spans between the calls, the fine-count crossing time read from the walk's cache."""
    a, b = _both(config.load("baseline", {"guidance.period_s": 0.5}))
    _same(a, b)


def test_span_walk_is_the_step_walk_into_a_guided_phase_entered_inside_a_step():
    """A declared split at 150.05 s (inside a step) into a guided phase that the fine count then leaves: the
    phase's crossing time is first evaluated by a span's chain, not by the walk."""
    def declare(cl, plan):
        return plan.with_transition(Transition("split", "peg", "peg_late", at_s=150.05),
                                    split=Phase("peg_late", "peg", call="peg_update", call_period_s=cl.dt))
    a, b = _both(config.load("baseline"), declare)
    _same(a, b)
    assert any(op.transition == "split" for op in a.ops) and a.ops[-1].t > 150.05


def test_span_walk_stops_at_the_measurements_of_an_aided_plan():
    a, b = _both(config.load("baseline_aided"))
    _same(a, b)
    assert any(op.role == "update" for op in a.ops)
    assert np.array_equal(a.filter_cov.sigma, b.filter_cov.sigma)
