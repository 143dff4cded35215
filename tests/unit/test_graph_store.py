"""The graph store (symascent.io.graphs): a warm process reads the closed loop's graphs back instead of
building them; the same Functions (serialisation and hash), found by the scenario and the code."""

import casadi as ca
import numpy as np
import pytest

from symascent.closedloop.assembly import ClosedLoop
from symascent.config import scenario as config
from symascent.io import compile as cc
from symascent.io import graphs


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setenv("SYMASCENT_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("SYMASCENT_NO_GRAPH_CACHE", raising=False)
    monkeypatch.setattr(graphs, "_MEMO", {})
    monkeypatch.setattr(graphs, "_INDEX", {})
    monkeypatch.setattr(graphs, "_BY_HASH", {})
    return tmp_path / "graphs"


def _fresh_process(monkeypatch):
    monkeypatch.setattr(graphs, "_MEMO", {})
    monkeypatch.setattr(graphs, "_INDEX", {})
    monkeypatch.setattr(graphs, "_BY_HASH", {})


def _build(calls):
    calls.append(1)
    x = ca.SX.sym("x", 3)
    return ca.Function("store_test", [x], [ca.sin(x) * x[0] + ca.exp(x[1])], ["x"], ["y"])


def test_a_stored_graph_is_read_back_not_built(store, monkeypatch):
    calls = []
    f = graphs.get("key1", "store_test", lambda: _build(calls))
    assert calls == [1] and graphs.get("key1", "store_test", lambda: _build(calls)) is f   # the process's own
    _fresh_process(monkeypatch)
    g = graphs.get("key1", "store_test", lambda: _build(calls))
    assert calls == [1] and g is not f
    assert g.serialize() == f.serialize()
    assert cc.function_hash(g) == cc.serial_hash(f.serialize())        # seeded, and right
    x = np.array([0.3, -1.2, 2.0])
    assert np.array_equal(np.asarray(g(x)), np.asarray(f(x)))
    h = graphs.get("key2", "store_test", lambda: _build(calls))         # another key: built, same file,
    assert calls == [1, 1] and len(list(store.glob("store_test_*.casadi"))) == 1
    assert h is g                                                       # and the process's one object for it


def test_a_corrupt_graph_file_is_rebuilt(store, monkeypatch):
    calls = []
    graphs.get("key1", "store_test", lambda: _build(calls))
    (p,) = store.glob("store_test_*.casadi")
    p.write_text(p.read_text()[:-40])
    _fresh_process(monkeypatch)
    graphs.get("key1", "store_test", lambda: _build(calls))
    assert calls == [1, 1]
    _fresh_process(monkeypatch)                        # written again: the next process reads it
    graphs.get("key1", "store_test", lambda: _build(calls))
    assert calls == [1, 1]
    (p,) = store.glob("store_test_*.casadi")
    p.write_bytes(b"\xff\xfe not text")                 # not even text: the same
    _fresh_process(monkeypatch)
    graphs.get("key1", "store_test", lambda: _build(calls))
    assert calls == [1, 1, 1]


def test_no_store_when_switched_off(store, monkeypatch):
    monkeypatch.setenv("SYMASCENT_NO_GRAPH_CACHE", "1")
    calls = []
    graphs.get("key1", "store_test", lambda: _build(calls))
    graphs.get("key1", "store_test", lambda: _build(calls))
    assert calls == [1, 1] and not store.exists()


def test_the_closed_loop_maps_come_back_the_same(store, monkeypatch):
    sc = config.load("baseline")
    a = ClosedLoop(sc)
    built = {m: a.step_function(m).serialize() for m in ("vr", "peg")} | {"peg_init": a.events["peg_init"].serialize()}
    assert ClosedLoop(sc).step_function("vr") is a.step_function("vr")          # one object a process
    _fresh_process(monkeypatch)
    b = ClosedLoop(sc)
    assert b.graph_key == a.graph_key
    assert {m: b.step_function(m).serialize() for m in ("vr", "peg")} | {"peg_init": b.events["peg_init"].serialize()} \
        == built
    c = ClosedLoop(config.load("baseline", {"vehicle.thrust_n": 27000.0}))        # another value: its own entry
    assert c.graph_key != a.graph_key


def test_a_warm_process_builds_no_graph_for_lincov(lincov_case, monkeypatch):
    """After one LinCov of the baseline (graphs stored, kernels compiled and linked), a process that holds
    nothing — every in-process memo emptied — runs it again without building a single graph: every
    expression builder of the closed loop and every derivation of the linearisation is made to fail."""
    from symascent import lincov
    from symascent.closedloop import assembly, linearize, outputs
    _, ref, _ = lincov_case("baseline")          # (first: it may build and link what a code change invalidated)
    monkeypatch.setattr(graphs, "_MEMO", {})
    monkeypatch.setattr(graphs, "_INDEX", {})
    monkeypatch.setattr(graphs, "_BY_HASH", {})
    monkeypatch.setattr(linearize, "_DERIVED", {})

    def no_build(*a, **k):
        raise AssertionError("a graph was built")
    for name in ("step_expr", "peg_init_expr", "peg_update_expr", "fc_event_expr", "psi_expr", "crossing_fc_expr",
                 "initial_expr"):
        monkeypatch.setattr(assembly.ClosedLoop, name, no_build)
    for name in ("_build_step_jacobian", "_build_map_jacobian", "_build_rate", "_build_initial",
                 "_build_trigger_gradient"):
        monkeypatch.setattr(linearize.Linearization, name, no_build)
    monkeypatch.setattr(outputs, "_output_function", no_build)
    res = lincov.run(ClosedLoop(config.load("baseline")))
    np.testing.assert_array_equal(res.C_meco, ref.C_meco)


def test_a_subclass_of_the_closed_loop_is_not_stored():
    class Other(ClosedLoop):
        pass
    sc = config.load("baseline")
    assert Other(sc).graph_key is None and ClosedLoop(sc).graph_key is not None
