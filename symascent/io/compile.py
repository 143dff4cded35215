"""Compilation of CasADi Functions to C, cached on disk by a hash of the serialised Function.

Cache directory: ``$SYMASCENT_CACHE_DIR`` or ``~/.cache/symascent``.  When no C compiler is found
(or compilation fails) the CasADi virtual machine is used, with a warning.

Compiles are announced on the ``symascent.compile`` logger (which kernels, and how long the compile
took); the CLI sends it to stderr unless ``--quiet``.
"""
from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import threading
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

# -O2: for the 100k-instruction step Jacobians gcc 12 takes 61 s CPU at -O2 against 133 s at -O1 (10 s at
# -O0, whose code runs 2–3x slower), and the -O2 code runs 3x faster than the -O1 (0.032 vs 0.09–0.13 ms a
# call).  -march=native would gain another ~10 % on those and nothing on the Monte Carlo's step maps (measured),
# not worth a cache that differs by machine.  -ffp-contract=off keeps each operation rounded as written (no
# fused multiply-add where the target has one, e.g. aarch64), so a compiled kernel's results are
# bit-identical to the CasADi virtual machine's.
CFLAGS = ["-O2", "-ffp-contract=off", "-fPIC", "-shared"]
# for derived kernels called a few times a flight (a jump's Jacobian, the event rates): -O0 compiles the
# 100k-instruction PEG cold-start Jacobian in ~7 s (its -O0 call ~2 ms, once a flight) and a warm process then
# loads it instead of building its graph (0.13 s); the same IEEE operations as written, like CFLAGS
ONCE_FLAGS = ["-O0", "-ffp-contract=off", "-fPIC", "-shared"]
_warned = False
log = logging.getLogger("symascent.compile")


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


_HASHES: dict = {}


def flags_key(flags: list[str] | None = None) -> str:
    """The compiler flags as they enter the cache keys."""
    return " ".join(list(flags or CFLAGS))


def serial_hash(ser, flags: list[str] | None = None) -> str:
    """The cache key of a Function from its serialisation, the compiler flags and the CasADi version."""
    h = hashlib.sha256(ser.encode() if isinstance(ser, str) else ser)
    h.update(flags_key(flags).encode())
    h.update(ca.__version__.encode())
    return h.hexdigest()[:20]


def function_hash(f: ca.Function, flags: list[str] | None = None) -> str:
    """Hash of the serialised Function, the compiler flags and the CasADi version (memoised)."""
    flags = list(flags or CFLAGS)
    key = (id(f), tuple(flags))
    if key in _HASHES and _HASHES[key][0] is f:
        return _HASHES[key][1]
    _HASHES[key] = (f, serial_hash(f.serialize(), flags))
    return _HASHES[key][1]


def serialise(f: ca.Function) -> tuple:
    """(serialisation, :func:`function_hash`) of f (with the default flags), memoising the hash."""
    ser = f.serialize()
    h = serial_hash(ser)
    _HASHES[(id(f), tuple(CFLAGS))] = (f, h)
    return ser, h


def seed_hash(f: ca.Function, h: str) -> None:
    """Record ``h`` as f's :func:`function_hash` (default flags): f was deserialised from a serialisation
    whose hash is h (:mod:`symascent.io.graphs`), so it need not be serialised again."""
    _HASHES[(id(f), tuple(CFLAGS))] = (f, h)


def compile_many(fs: list[ca.Function], flags: list[str] | None = None, jobs: int | None = None) -> list[ca.Function]:
    """The compiled versions of several Functions (cached ones loaded, the others compiled with up to
    ``jobs`` concurrent compiler processes, default: the number of cores).  A Function that cannot be
    compiled (no compiler, or the compiler fails) is returned as it is, with a warning."""
    global _warned
    flags = list(flags or CFLAGS)
    cc = compiler()
    if cc is None or os.environ.get("SYMASCENT_NO_COMPILE"):
        if cc is None and not _warned:
            warnings.warn("symascent: no C compiler found; using the CasADi virtual machine (slower)")
            _warned = True
        return list(fs)
    d = cache_dir()
    sos = [d / f"{f.name()}_{function_hash(f, flags)}.so" for f in fs]
    todo = {}
    for f, so in zip(fs, sos):
        if not so.exists() and so not in todo:
            todo[so] = f
    if todo:
        # one compiler per kernel across processes sharing the cache: a lock file per kernel, the C
        # source and the library written under names unique to this process, renamed atomically
        t0 = time.perf_counter()
        locks = _Locks([so.with_suffix(".lock") for so in todo])
        with locks:
            if locks.waited:
                log.info("symascent: waited %.1f s for another process compiling the same kernels",
                         time.perf_counter() - t0)
            todo = {so: f for so, f in todo.items() if not so.exists()}   # another process may have finished it
            if todo:
                names = ", ".join(f.name() for f in todo.values())
                log.info("symascent: compiling %d kernel(s) to C (%s) in %s ...", len(todo), names, d)
                t1 = time.perf_counter()
                _compile_all(todo, d, cc, flags, jobs or os.cpu_count() or 1)
                log.info("symascent: compiled %d kernel(s) in %.1f s", len(todo), time.perf_counter() - t1)
    return [_external(f.name(), so) if so.exists() else f for f, so in zip(fs, sos)]


_LOADED: dict = {}


def _external(name: str, so: Path) -> ca.Function:
    """A compiled kernel, loaded once per process."""
    if so not in _LOADED:
        _LOADED[so] = ca.external(name, str(so))
    return _LOADED[so]


def library_of(f: ca.Function) -> Path | None:
    """The cached library a compiled kernel was loaded from (None: not a compiled kernel of this cache)."""
    return next((so for so, g in _LOADED.items() if g is f), None)


def _compile_all(todo: dict, d: Path, cc: str, flags: list[str], jobs: int) -> None:
    tag = f"{os.getpid()}_{threading.get_ident()}"
    srcs = {}
    for so, f in todo.items():
        cg = ca.CodeGenerator(f"{so.stem}_{tag}.c", {"with_header": False})
        cg.add(f)
        srcs[so] = Path(cg.generate(str(d) + os.sep))
    running = []
    for so, src in srcs.items():
        while len(running) >= jobs:
            _finish(*running.pop(0))
        tmp = so.with_name(f"{so.stem}.{tag}.so")
        running.append((subprocess.Popen([cc, *flags, str(src), "-o", str(tmp), "-lm"], stdout=subprocess.DEVNULL,
                                         stderr=subprocess.PIPE), src, so, tmp))
    for r in running:
        _finish(*r)


class _Locks:
    """Exclusive advisory locks (fcntl) on several lock files, taken in sorted order (no deadlock)."""

    def __init__(self, paths):
        self.paths = sorted(paths)
        self.files = []

    def __enter__(self):
        import fcntl
        self.waited = False
        for p in self.paths:
            fh = open(p, "a")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:          # another process holds it: wait (and say so)
                self.waited = True
                fcntl.flock(fh, fcntl.LOCK_EX)
            self.files.append(fh)
        return self

    def __exit__(self, *exc):
        for fh in reversed(self.files):
            fh.close()
        self.files = []
        return False


def _finish(proc, src: Path, so: Path, tmp: Path):
    _, err = proc.communicate()
    if proc.returncode == 0:
        os.replace(tmp, so)
    else:
        tmp.unlink(missing_ok=True)
        warnings.warn(f"symascent: compiling {src.name} failed ({err.decode()[:200]}); "
                      "using the CasADi virtual machine")
    src.unlink(missing_ok=True)


def maybe_compile(f: ca.Function, flags: list[str] | None = None) -> ca.Function:
    """The compiled version of f (from the cache if present), or f itself with a warning."""
    return compile_many([f], flags)[0]


def numpy_call(f: ca.Function):
    """Fast numeric evaluation of a Function with dense outputs through CasADi's zero-copy buffer.

    Returns ``call(*args) -> tuple of numpy arrays`` (outputs in CasADi's column-major layout,
    reshaped to their (rows, cols), copied); avoids the slow DM → numpy conversion."""
    views = numpy_views(f)
    shapes_out = [f.size_out(i) for i in range(f.n_out())]

    def call(*args):
        return tuple(o.reshape(c, r).T.copy() for o, (r, c) in zip(views(*args), shapes_out))

    call.keepalive = views.keepalive
    return call


def numpy_views(f: ca.Function, sparse: bool = False):
    """Like :func:`numpy_call`, but ``call(*args)`` returns the flat output buffers themselves (column-major,
    no copy): valid until the next call.  For loops that take a few entries of large outputs.  A wrong
    number of arguments is refused (a missing input would otherwise keep its last value).  ``sparse``:
    outputs may be sparse; each buffer holds the nonzeros (``f.sparsity_out(i)`` order) and one trailing
    zero, so a gather can point structural zeros at index nnz."""
    for i in range(f.n_out()):
        if not sparse and f.nnz_out(i) != f.numel_out(i):
            raise ValueError(f"numpy_call: output {i} of {f.name()} is not dense")
    buf, trigger = f.buffer()
    ins = [np.zeros(f.numel_in(i)) for i in range(f.n_in())]
    outs = [np.zeros(f.nnz_out(i) + (1 if sparse else 0)) for i in range(f.n_out())]
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    for i, a in enumerate(outs):
        buf.set_res(i, memoryview(a[:f.nnz_out(i)]) if sparse else memoryview(a))
    n_in = len(ins)

    def call(*args):
        if len(args) != n_in:
            raise TypeError(f"{f.name()}: {len(args)} arguments given, {n_in} expected")
        for a, x in zip(ins, args):
            a[:] = np.asarray(x, dtype=float).ravel(order="F")   # CasADi is column-major
        trigger()
        return outs

    call.keepalive = (f, buf, trigger, ins, outs)   # the buffer points into these
    return call


def compile_derived_many(specs: list, flags: list[str] | None = None) -> list[ca.Function]:
    """Compiled kernels derived deterministically from other graphs (e.g. the Jacobians of step maps), one per
    spec ``(name, key_parts, build)``.  A kernel is loaded without building its graph when a link file of
    the cache maps ``key_parts`` (the hashes of what it is derived from, and of the code deriving it) to the
    compiled library; the missing ones are built (``build()`` makes the Function) and then compiled
    together, one compiler process per core (:func:`compile_many`, with ``flags``), and linked."""
    if compiler() is None or os.environ.get("SYMASCENT_NO_COMPILE"):
        return compile_many([build() for _, _, build in specs], flags)
    out: list = [None] * len(specs)
    links, todo = {}, {}
    for i, (name, key_parts, build) in enumerate(specs):
        h = hashlib.sha256("\n".join([name, *key_parts, flags_key(flags), ca.__version__]).encode()).hexdigest()[:20]
        link = links[i] = cache_dir() / f"{name}_{h}.link"
        if link.exists():
            so = cache_dir() / link.read_text().strip()
            if so.exists():
                out[i] = _external(name, so)
                continue
        todo[i] = build()
    for i, cf in zip(todo, compile_many(list(todo.values()), flags)):
        f, link = todo[i], links[i]
        so = cache_dir() / f"{f.name()}_{function_hash(f, flags)}.so"
        if so.exists():
            tmp = link.with_name(f"{link.name}.{os.getpid()}_{threading.get_ident()}")
            tmp.write_text(so.name)
            os.replace(tmp, link)
        out[i] = cf
    return out


def source_hash(*modules) -> str:
    """Hash of the source files of some modules (the code a derived kernel's graph comes from)."""
    h = hashlib.sha256()
    for m in modules:
        h.update(Path(m.__file__).read_bytes())
    return h.hexdigest()[:20]


_MAPS: dict = {}


def numpy_map(f: ca.Function, n: int):
    """Evaluate f n times in one call: ``f.map(n, "serial")`` (CasADi's loop over the loaded — e.g. compiled —
    Function: no code is generated) through zero-copy buffers, for loops whose per-call Python/NumPy
    overhead exceeds the kernel's own time.  ``call(*args)``: each argument either per evaluation, an
    (n × numel_in) array (row e: evaluation e's input, column-major), or one value shared by all (numel_in
    entries, repeated).  Returns the output nonzero buffers as (n × nnz_out) arrays (row e: evaluation e's
    nonzeros in ``f.sparsity_out(i)`` order), valid until the next call."""
    key = (id(f), n)
    if key not in _MAPS or _MAPS[key][0] is not f:
        _MAPS[key] = (f, f.map(n, "serial"))         # built once a process (its cost grows with n)
    fm = _MAPS[key][1]
    buf, trigger = fm.buffer()
    ins = [np.zeros((n, f.numel_in(i))) for i in range(f.n_in())]
    outs = [np.zeros((n, f.nnz_out(i))) for i in range(f.n_out())]
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a.reshape(-1)))
    for i, a in enumerate(outs):
        buf.set_res(i, memoryview(a.reshape(-1)))

    def call(*args):
        if len(args) != len(ins):
            raise TypeError(f"{f.name()}: {len(args)} arguments given, {len(ins)} expected")
        for a, x in zip(ins, args):
            x = np.asarray(x, dtype=float)
            if x.size == a.shape[1] and n > 1:
                a[:] = x.ravel(order="F")              # shared: every evaluation's copy
            else:
                a[:] = x.reshape(n, a.shape[1])
        trigger()
        return outs

    call.keepalive = (fm, buf, trigger, ins, outs)   # the buffer points into these
    return call


def numpy_map_rows(f: ca.Function, n: int, *args, chunk: int = 32, trailing_zero: bool = False) -> list:
    """f evaluated n times: a compiled kernel by the C driver in one call (:func:`symascent.io.cmap.evaluate_rows`),
    another Function by :func:`numpy_map`, ``chunk`` evaluations a call (its buffers stay in cache, and
    building the map costs ~0.1 ms an evaluation for a step Jacobian, once a process: 30 ms at 256);
    each argument per evaluation (n × numel_in) or shared (numel_in).  Returns per output a new
    (n × nnz_out) array of the evaluations' nonzeros; ``trailing_zero``: with one more column of zeros (a
    gather index for structural zeros, as :func:`numpy_views` with ``sparse``)."""
    pad = 1 if trailing_zero else 0
    from symascent.io.cmap import evaluate_rows
    res = evaluate_rows(f, n, args, pad)          # a compiled kernel: all n in one C loop, no copies
    if res is not None:
        return res
    per = [n > 1 and np.asarray(a, float).size == n * f.numel_in(i) for i, a in enumerate(args)]
    args = [np.asarray(a, float).reshape(n, -1) if p else a for a, p in zip(args, per)]
    res = [np.zeros((n, f.nnz_out(i) + pad)) for i in range(f.n_out())]
    calls: dict = {}
    for e0 in range(0, n, chunk):
        m = min(chunk, n - e0)
        if m not in calls:
            calls[m] = numpy_map(f, m)
        outs = calls[m](*[a[e0:e0 + m] if p else a for a, p in zip(args, per)])
        for r, o in zip(res, outs):
            r[e0:e0 + m, :o.shape[1]] = o
    return res
