"""Compilation of CasADi Functions to C, cached on disk by a hash of the serialised Function.

Cache directory: ``$SYMASCENT_CACHE_DIR`` or ``~/.cache/symascent``.  When no C compiler is found
(or compilation fails) the CasADi virtual machine is used, with a warning.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

CFLAGS = ["-O1", "-fPIC", "-shared"]  # -O1: ~9 s for a 70k-instruction Jacobian, ~2x the speed of -O0
_warned = False


def cache_dir() -> Path:
    d = Path(os.environ.get("SYMASCENT_CACHE_DIR", Path.home() / ".cache" / "symascent"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def compiler() -> str | None:
    cc = os.environ.get("CC")
    for c in ([cc] if cc else []) + ["gcc", "cc", "clang"]:
        if shutil.which(c):
            return c
    return None


def function_hash(f: ca.Function) -> str:
    h = hashlib.sha256(f.serialize().encode() if isinstance(f.serialize(), str) else f.serialize())
    h.update(" ".join(CFLAGS).encode())
    h.update(ca.__version__.encode())
    return h.hexdigest()[:20]


def maybe_compile(f: ca.Function, flags: list[str] | None = None) -> ca.Function:
    """The compiled version of f (from the cache if present), or f itself with a warning."""
    global _warned
    cc = compiler()
    if cc is None or os.environ.get("SYMASCENT_NO_COMPILE"):
        if cc is None and not _warned:
            warnings.warn("symascent: no C compiler found; using the CasADi virtual machine (slower)")
            _warned = True
        return f
    key = function_hash(f)
    name = f"{f.name()}_{key}"
    d = cache_dir()
    so = d / f"{name}.so"
    if not so.exists():
        src = d / f"{name}.c"
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(f)
        tmp_src = Path(cg.generate(str(d) + os.sep))
        tmp = d / f"{name}.{os.getpid()}.so"
        try:
            subprocess.run([cc, *(flags or CFLAGS), str(tmp_src), "-o", str(tmp), "-lm"], check=True,
                           capture_output=True, text=True)
            os.replace(tmp, so)
        except (subprocess.CalledProcessError, OSError) as exc:
            warnings.warn(f"symascent: compiling {f.name()} failed ({exc}); using the CasADi virtual machine")
            return f
        finally:
            if src.exists():
                src.unlink()
    return ca.external(f.name(), str(so))


def numpy_call(f: ca.Function):
    """Fast numeric evaluation of a Function with dense outputs through CasADi's zero-copy buffer.

    Returns ``call(*args) -> tuple of numpy arrays`` (outputs in CasADi's column-major layout,
    reshaped to their (rows, cols)); avoids the slow DM → numpy conversion."""
    shapes_in = [f.size_in(i) for i in range(f.n_in())]
    shapes_out = [f.size_out(i) for i in range(f.n_out())]
    for i in range(f.n_out()):
        if f.nnz_out(i) != shapes_out[i][0] * shapes_out[i][1]:
            raise ValueError(f"numpy_call: output {i} of {f.name()} is not dense")
    buf, trigger = f.buffer()
    ins = [np.zeros(r * c) for r, c in shapes_in]
    outs = [np.zeros(r * c) for r, c in shapes_out]
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    for i, a in enumerate(outs):
        buf.set_res(i, memoryview(a))

    def call(*args):
        for a, x, (r, c) in zip(ins, args, shapes_in):
            a[:] = np.asarray(x, dtype=float).ravel(order="F")   # CasADi is column-major
        trigger()
        return tuple(o.reshape(c, r).T.copy() for o, (r, c) in zip(outs, shapes_out))

    call.keepalive = (f, buf, trigger, ins, outs)   # the buffer points into these
    return call
