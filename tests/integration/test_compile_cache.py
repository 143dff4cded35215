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
