"""LinCov's once-a-flight derived maps, compiled at -O0 and loaded by link (Linearization.compiled_many),
equal the virtual machine's Functions bit for bit: the jump and event Jacobians, the rates, the trigger
gradient, the initial map's Jacobian; and the output Jacobians of every step start, evaluated in one C
driver call, equal one virtual-machine call a state (issue 13)."""

import numpy as np
import pytest

from symascent.closedloop.assembly import ClosedLoop
from symascent.closedloop.linearize import Linearization
from symascent.closedloop.outputs import output_function
from symascent.config import scenario as config
from symascent.io.compile import compiler, library_of, maybe_compile, numpy_views
from symascent.lincov.propagate import output_jacobians

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")


def _same(f, g, *args):
    a, b = f(*args), g(*args)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)


def test_once_kernels_equal_the_virtual_machine(baseline_flight):
    fl = baseline_flight
    cl = ClosedLoop(config.load("baseline"))
    lin = Linearization(cl)
    plan = fl.plan
    j = next(j for j, op in enumerate(fl.ops) if op.transition == "fine_count")
    z, t, k, d = fl.z[j], fl.ops[j].t, cl.k, cl.design0()
    reqs = [("map", "peg_init", plan.maps["peg_init"]), ("map", "fc_event", plan.maps["fc_event"]),
            ("rate", "", None), ("trigger", "psi_fc", plan.maps["psi_fc"]), ("initial", "", None)]
    got = lin.compiled_many(reqs)
    assert all(library_of(g) is not None for g in got)            # compiled, from the cache
    _same(got[0], lin.map_jacobian("peg_init", plan.maps["peg_init"]), z, t, k)
    _same(got[1], lin.map_jacobian("fc_event", plan.maps["fc_event"]), z, t, k)
    _same(got[2], lin.rate, z, t, d, k)
    _same(got[3], lin.trigger_gradient("psi_fc", plan.maps["psi_fc"]), z, t, np.array([3.0]), k)
    _same(got[4], lin.initial, k)


def test_output_jacobians_in_one_driver_call_equal_one_call_a_state(baseline_flight):
    cl = ClosedLoop(config.load("baseline"))
    yfun = output_function(cl)
    assert library_of(maybe_compile(yfun)) is not None       # the driver path, not the fallback
    Z = baseline_flight.z[::97]
    H = output_jacobians(yfun, Z)
    call = numpy_views(yfun)
    for n, z in enumerate(Z):
        assert np.array_equal(H[n], call(z)[1].reshape(yfun.size_out(1), order="F"), equal_nan=True)  # (RAAN at rest)
