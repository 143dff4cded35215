"""The compile cache: compiles are announced on stderr (not with --quiet), and two processes sharing a
cold cache both end with compiled kernels (per-kernel locks, unique temporary names, atomic renames)."""

import json
import os
import subprocess
import sys
import time

import casadi as ca
import pytest

from symascent.cli.main import main
from symascent.io import compile as cc


def _tiny(name):
    x = ca.SX.sym("x", 2)
    return ca.Function(name, [x], [ca.sin(x) * 3.0])


def test_compile_is_announced_unless_quiet(tmp_path, monkeypatch, capsys):
    if cc.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("SYMASCENT_CACHE_DIR", str(tmp_path))
    main(["nominal", "--quiet"])                 # configures the logger from --quiet: nothing said
    capsys.readouterr()
    cc.maybe_compile(_tiny("tiny_quiet"))
    assert "compiling" not in capsys.readouterr().err
    main(["nominal"])                            # not quiet: compiles are said on stderr
    capsys.readouterr()
    cc.maybe_compile(_tiny("tiny_loud"))
    err = capsys.readouterr().err
    assert "compiling 1 kernel(s) to C (tiny_loud)" in err and "compiled 1 kernel(s) in" in err
    cc.maybe_compile(_tiny("tiny_loud"))         # cached: silent
    assert "compiling" not in capsys.readouterr().err


@pytest.mark.slow
def test_two_concurrent_lincov_runs_on_a_cold_cache_both_compile(tmp_path, repo_root):
    """Minutes on 2 cores (the LinCov kernels compiled cold).  Marked slow: run with ``-m slow``."""
    if cc.compiler() is None:
        pytest.skip("no C compiler")
    env = dict(os.environ, SYMASCENT_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(repo_root))
    cmd = [sys.executable, "-m", "symascent", "lincov", "--case", "baseline", "--json"]
    t0 = time.perf_counter()
    procs = [subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=3600) for p in procs]
    wall = time.perf_counter() - t0
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert "virtual machine" not in err and "fatal error" not in err, err
    said = "".join(err for _, err in outs)
    assert "compiling" in said
    a, b = (json.loads(out) for out, _ in outs)
    assert a["insertion_3sigma"] == b["insertion_3sigma"]
    left = [p.name for p in (tmp_path / "cache").iterdir() if p.suffix not in (".so", ".lock")]
    assert not left, left                        # no C source or temporary library left behind
    print(f"two concurrent cold lincov runs: {wall:.0f} s")


def test_derived_kernels_missing_together_are_compiled_in_one_batch_then_loaded_without_building(
        tmp_path, monkeypatch):
    """compile_derived_many builds only the missing graphs, compiles them in one batch (one compiler per
    core), links them, and a second call loads every kernel from its link without calling build()."""
    if cc.compiler() is None:
        pytest.skip("no C compiler")
    import logging

    import numpy as np
    monkeypatch.setenv("SYMASCENT_CACHE_DIR", str(tmp_path))
    built = []

    def spec(name, scale):
        def build():
            built.append(name)
            x = ca.SX.sym("x", 2)
            return ca.Function(name, [x], [ca.sin(x) * scale])
        return (name, ["parent-hash", f"code-{scale}"], build)

    class Said(logging.Handler):
        def __init__(self):
            super().__init__(logging.INFO)
            self.msgs = []

        def emit(self, record):
            self.msgs.append(record.getMessage())

    said = Said()
    logger = logging.getLogger("symascent.compile")
    level = logger.level
    logger.addHandler(said)
    logger.setLevel(logging.INFO)
    try:
        f1, f2 = cc.compile_derived_many([spec("derived_a", 2.0), spec("derived_b", 5.0)])
        msgs = [m for m in said.msgs if "compiling" in m]
        said.msgs.clear()
        built_first = list(built)
        built.clear()
        g1, g2 = cc.compile_derived_many([spec("derived_a", 2.0), spec("derived_b", 5.0)])
        again = [m for m in said.msgs if "compiling" in m]
    finally:
        logger.removeHandler(said)
        logger.setLevel(level)
    assert msgs == [f"symascent: compiling 2 kernel(s) to C (derived_a, derived_b) in {tmp_path} ..."]
    assert built_first == ["derived_a", "derived_b"]
    assert f1.is_a("External") and f2.is_a("External")
    assert np.array_equal(np.asarray(f2(np.array([0.3, 1.0]))).ravel(), 5.0 * np.sin([0.3, 1.0]))
    assert built == [] and again == []
    assert np.array_equal(np.asarray(g1(np.array([0.3, 1.0]))).ravel(), 2.0 * np.sin([0.3, 1.0]))


def test_compiled_kernel_is_bit_identical_to_the_virtual_machine(tmp_path, monkeypatch):
    """The compiler flags keep every operation rounded as written (-ffp-contract=off, no fast-math): a
    compiled kernel with products feeding sums equals the CasADi VM bit for bit."""
    if cc.compiler() is None:
        pytest.skip("no C compiler")
    import numpy as np
    monkeypatch.setenv("SYMASCENT_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x", 6)
    y = ca.vertcat(x[0] * x[1] + x[2], ca.dot(x[:3], x[3:]), ca.sin(x[4]) * x[5] - x[0] * x[3], ca.sqrt(x.T @ x))
    f = ca.Function("fma_probe", [x], [y])
    (g,) = cc.compile_many([f])
    assert g.is_a("External") and "-ffp-contract=off" in cc.CFLAGS
    rng = np.random.default_rng(5)
    for _ in range(200):
        v = rng.standard_normal(6) * 10.0 ** rng.integers(-8, 8, 6)
        assert np.array_equal(np.asarray(f(v)).ravel(), np.asarray(g(v)).ravel())
