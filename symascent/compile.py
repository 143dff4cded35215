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

CFLAGS = ["-O2", "-fPIC", "-shared"]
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
