"""A compiled kernel mapped serially over a batch, the loop in C.

CasADi's serial ``Function.map`` of a compiled (external) kernel calls the kernel once per sample from its
virtual machine, which costs ~0.2 µs a sample: for the Monte Carlo's 500-sample batches and three kernel
calls a step (step map, guidance call, crossing time) that is ~1 s of a 9 s run, more than the crossing
kernel's own arithmetic.  :func:`serial_map` runs the same loop in a small C driver compiled once per
machine (cached like the kernels): for sample b it points each mapped input and output at its column b
(shared inputs at the one copy) and calls the kernel's generated C function, exactly what CasADi's map does,
so the results are bit-identical (tests/unit/test_cmap.py).  A kernel that is not compiled (no compiler, the
virtual-machine fallback) or has sparse inputs or outputs gets CasADi's own map instead.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import threading
import warnings

import casadi as ca
import numpy as np

from symascent.io import compile as _compile

_DRIVER_C = r"""
typedef long long casadi_int;
typedef double casadi_real;
typedef int (*kernel_t)(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);

/* Sample b: input i at in[i] + b in_stride[i] (stride 0: shared), output i at out[i] + b out_stride[i]. */
int symascent_serial_map(kernel_t f, int n_in, int n_out, const casadi_real** in, const long long* in_stride,
                         casadi_real** out, const long long* out_stride, const casadi_real** arg,
                         casadi_real** res, casadi_int* iw, casadi_real* w, int mem, long long B) {
  for (long long b = 0; b < B; ++b) {
    for (int i = 0; i < n_in; ++i) arg[i] = in[i] + b * in_stride[i];
    for (int i = 0; i < n_out; ++i) res[i] = out[i] + b * out_stride[i];
    int flag = f(arg, res, iw, w, mem);
    if (flag) return flag;
  }
  return 0;
}

/* A chain of S kernels run n times in order, each stage's inputs either the current state z (in_z) or a row
   of its own (in + i in_stride); stage s's outputs at out + i out_stride; an advancing stage's output 0 is
   the next current state.  Per stage the offsets io/oo into the flat input/output tables, its kernel's own
   arg/res/iw/w buffers and memory. */
int symascent_chain(int S, const kernel_t* f, const int* n_in, const int* n_out, const int* io, const int* oo,
                    const casadi_real** in, const long long* in_stride, const int* in_z,
                    casadi_real** out, const long long* out_stride, const int* adv,
                    const casadi_real*** arg, casadi_real*** res, casadi_int** iw, casadi_real** w,
                    const int* mem, const casadi_real* z0, long long n) {
  const casadi_real* z = z0;
  for (long long i = 0; i < n; ++i) {
    for (int s = 0; s < S; ++s) {
      const casadi_real** a = arg[s];
      casadi_real** r = res[s];
      for (int j = 0; j < n_in[s]; ++j) a[j] = in_z[io[s] + j] ? z : in[io[s] + j] + i * in_stride[io[s] + j];
      for (int j = 0; j < n_out[s]; ++j) r[j] = out[oo[s] + j] + i * out_stride[oo[s] + j];
      int flag = f[s](a, r, iw[s], w[s], mem[s]);
      if (flag) return flag;
      if (adv[s]) z = r[0];
    }
  }
  return 0;
}
"""

_lock = threading.Lock()
_DRIVER = None


def _driver():
    """The compiled driver (``ctypes`` function), built once into the kernel cache; None without a compiler."""
    global _DRIVER
    with _lock:
        if _DRIVER is not None:
            return _DRIVER or None
        cc = _compile.compiler()
        if cc is None or os.environ.get("SYMASCENT_NO_COMPILE"):
            _DRIVER = False
            return None
        flags = _compile.CFLAGS
        h = hashlib.sha256((_DRIVER_C + " ".join(flags)).encode()).hexdigest()[:20]
        so = _compile.cache_dir() / f"serial_map_{h}.so"
        if not so.exists():
            tag = f"{os.getpid()}_{threading.get_ident()}"
            src = so.with_name(f"serial_map_{h}.{tag}.c")
            tmp = so.with_name(f"serial_map_{h}.{tag}.so")
            src.write_text(_DRIVER_C)
            _compile.log.info("symascent: compiling the serial-map driver (%s) ...", so.name)
            proc = subprocess.run([cc, *flags, str(src), "-o", str(tmp)], capture_output=True)
            src.unlink(missing_ok=True)
            if proc.returncode != 0:
                tmp.unlink(missing_ok=True)
                warnings.warn(f"symascent: compiling the serial-map driver failed ({proc.stderr.decode()[:200]}); "
                              "using CasADi's map (slower)")
                _DRIVER = False
                return None
            os.replace(tmp, so)
        lib = ctypes.CDLL(str(so))
        fn = lib.symascent_serial_map
        fn.restype = ctypes.c_int
        P = ctypes.c_void_p
        fn.argtypes = [P, ctypes.c_int, ctypes.c_int, P, P, P, P, P, P, P, P, ctypes.c_int, ctypes.c_longlong]
        fn.chain = lib.symascent_chain
        fn.chain.restype = ctypes.c_int
        fn.chain.argtypes = [ctypes.c_int] + [P] * 17 + [ctypes.c_longlong]
        _DRIVER = fn
        return fn


class _Kernel:
    """A compiled kernel's generated C function with the work buffers its calls need, run by the driver over
    B evaluations: input i at ``in_ptr[i] + b · in_stride[i]`` (stride 0: shared), output i likewise."""

    def __init__(self, f: ca.Function, so, drv):
        self.f, self.drv, self.name = f, drv, f.name()
        self.lib = ctypes.CDLL(str(so))
        sz = [ctypes.c_longlong() for _ in range(4)]
        if self.lib[self.name + "_work"](*(ctypes.byref(x) for x in sz)) != 0:
            raise RuntimeError(f"cmap: {self.name}_work failed")
        sz_arg, sz_res, sz_iw, sz_w = (x.value for x in sz)
        self.arg = np.zeros(max(sz_arg, f.n_in()), np.uintp)
        self.res = np.zeros(max(sz_res, f.n_out()), np.uintp)
        self.iw = np.zeros(max(sz_iw, 1), np.int64)
        self.w = np.zeros(max(sz_w, 1))
        self.kernel = ctypes.cast(self.lib[self.name], ctypes.c_void_p).value
        checkout = getattr(self.lib, self.name + "_checkout", None)
        self.mem = int(checkout()) if checkout is not None else 0

    def bind(self, ins: list, in_stride, outs: list, out_stride, B: int):
        """A call ``() -> None`` of the driver on these arrays (kept alive by it)."""
        in_ptr = np.array([a.ctypes.data for a in ins], np.uintp)
        out_ptr = np.array([a.ctypes.data for a in outs], np.uintp)
        in_st, out_st = np.asarray(in_stride, np.int64), np.asarray(out_stride, np.int64)
        cargs = (self.kernel, self.f.n_in(), self.f.n_out(), in_ptr.ctypes.data, in_st.ctypes.data,
                 out_ptr.ctypes.data, out_st.ctypes.data, self.arg.ctypes.data, self.res.ctypes.data,
                 self.iw.ctypes.data, self.w.ctypes.data, self.mem, B)

        def run():
            flag = self.drv(*cargs)
            if flag:
                raise RuntimeError(f"{self.name}: the compiled kernel returned {flag}")

        run.keepalive = (self, ins, outs, in_ptr, out_ptr, in_st, out_st)
        run.in_ptr = in_ptr                 # (re-pointable: an input read in place, :func:`serial_map`)
        return run


def _kernel(f: ca.Function) -> _Kernel | None:
    """The driver's view of ``f``, or None: not a compiled kernel of the cache, sparse inputs, or no driver."""
    so = _compile.library_of(f)
    if so is None or not all(f.nnz_in(i) == f.numel_in(i) for i in range(f.n_in())):
        return None
    drv = _driver()
    return _Kernel(f, so, drv) if drv is not None else None


def serial_map(f: ca.Function, B: int, shared=(), sparse: bool = False):
    """``call(*args) -> list of flat output buffers`` of ``f`` mapped over B samples, the interface of
    :func:`symascent.io.compile.numpy_views` on ``f.map(name, "serial", B, shared, [])``: a mapped input is
    (n_i × B) (or anything whose column-major ravel is), a ``shared`` input is f's own shape; output i is
    the (nnz_i · B) buffer, sample b's nonzeros at b·nnz_i (column-major for a dense output), valid until
    the next call.  ``sparse`` as for numpy_views: outputs may be sparse, each buffer ends in one zero."""
    kern = _kernel(f)
    if kern is None:
        return _compile.numpy_views(f.map(f.name() + "_map", "serial", B, list(shared), []), sparse=sparse)
    if not sparse:
        for i in range(f.n_out()):
            if f.nnz_out(i) != f.numel_out(i):
                raise ValueError(f"serial_map: output {i} of {f.name()} is not dense")
    shared = set(int(i) for i in shared)
    n_in, n_out, name = f.n_in(), f.n_out(), f.name()
    ins = [np.zeros(f.numel_in(i) * (1 if i in shared else B)) for i in range(n_in)]
    outs = [np.zeros(f.nnz_out(i) * B + (1 if sparse else 0)) for i in range(n_out)]
    run = kern.bind(ins, [0 if i in shared else f.numel_in(i) for i in range(n_in)],
                    outs, [f.nnz_out(i) for i in range(n_out)], B)

    in_ptr, own = run.in_ptr, [a.ctypes.data for a in ins]

    def call(*args):
        if len(args) != n_in:
            raise TypeError(f"{name}: {len(args)} arguments given, {n_in} expected")
        for i, (a, x) in enumerate(zip(ins, args)):
            x = np.asarray(x, dtype=float)
            if (x.size == a.size and x.flags.f_contiguous and x.flags.aligned
                    and not any(np.may_share_memory(x, o) for o in outs)):
                in_ptr[i] = x.ctypes.data          # already column-major: read in place (the same numbers)
            else:
                a[:] = x.ravel(order="F")          # CasADi is column-major
                in_ptr[i] = own[i]
        run()
        return outs

    call.keepalive = (f, run)
    return call


def evaluate_rows(f: ca.Function, n: int, args, pad: int = 0) -> list | None:
    """``f`` evaluated n times in one call of the C driver, straight from and into row arrays: each argument
    per evaluation ((n × numel_in) in any shape whose C-order rows are the evaluations' column-major inputs)
    or shared (numel_in entries).  Returns per output a new (n × (nnz_out + pad)) array, row e evaluation e's
    nonzeros (the ``pad`` trailing columns zero), or None when ``f`` is not a compiled kernel of the cache
    (or has sparse inputs, or no driver): the caller evaluates it another way.  The same compiled call per
    evaluation as CasADi's map, so the same numbers; no chunking and no copies of the inputs or outputs."""
    kern = _kernel(f)
    if kern is None:
        return None
    name = f.name()
    if len(args) != f.n_in():
        raise TypeError(f"{name}: {len(args)} arguments given, {f.n_in()} expected")
    ins, in_stride = [], []
    for i, a in enumerate(args):
        x = np.asarray(a, dtype=float)
        per = n > 1 and x.size == n * f.numel_in(i)
        if per:                                   # row e: evaluation e's input
            x = np.ascontiguousarray(x.reshape(n, -1))
        elif x.size == f.numel_in(i):             # shared: CasADi's column-major order
            x = np.ascontiguousarray(x.ravel(order="F"))
        else:
            raise ValueError(f"{name}: input {i} has {x.size} entries, not {f.numel_in(i)} or {n} × that")
        ins.append(x)
        in_stride.append(f.numel_in(i) if per else 0)
    outs = [np.zeros((n, f.nnz_out(i) + pad)) for i in range(f.n_out())]
    kern.bind(ins, in_stride, outs, [f.nnz_out(i) + pad for i in range(f.n_out())], n)()
    return outs


class Chain:
    """Kernels run one after the other, n times, in one call of the C driver: stage s is ``(f, inputs,
    advances)`` with each input ``"z"`` (the current state: the initial ``z0``, then the output 0 of the last
    advancing stage), ``"row"`` (a row per repetition, set by the call) or an array (shared, fixed here).
    ``call(z0, n, rows) -> outputs``: ``rows[s][j]`` the n per-repetition values (n × numel) of stage s's
    j-th ``"row"`` input; ``outputs[s][j]`` the (nmax × nnz) buffer of stage s's output j, row i repetition
    i's, valid until the next call.  The same compiled call per evaluation as one at a time, so the same
    numbers.  :func:`chain` builds one, or returns None (a kernel not compiled, sparse, or no driver)."""

    def __init__(self, stages: list, kerns: list, nmax: int, drv):
        self.nmax, self.drv, self.kerns = nmax, drv, kerns
        self.outs, self.rowbufs = [], []
        in_ptr, in_st, in_z, out_ptr, out_st = [], [], [], [], []
        io, oo = [], []
        self.keep = []
        for (f, inputs, _), kern in zip(stages, kerns):
            io.append(len(in_ptr))
            oo.append(len(out_ptr))
            rb = []
            for i, spec in enumerate(inputs):
                if isinstance(spec, str) and spec == "z":
                    in_ptr.append(0)
                    in_st.append(0)
                    in_z.append(1)
                    continue
                if isinstance(spec, str) and spec == "row":
                    buf = np.zeros((nmax, f.numel_in(i)))
                    rb.append(buf)
                    stride = f.numel_in(i)
                else:
                    buf = np.ascontiguousarray(np.asarray(spec, float).ravel(order="F"))
                    if buf.size != f.numel_in(i):
                        raise ValueError(f"{f.name()}: input {i} has {buf.size} entries, not {f.numel_in(i)}")
                    stride = 0
                self.keep.append(buf)
                in_ptr.append(buf.ctypes.data)
                in_st.append(stride)
                in_z.append(0)
            self.rowbufs.append(rb)
            ob = [np.zeros((nmax, f.nnz_out(j))) for j in range(f.n_out())]
            self.outs.append(ob)
            for o in ob:
                out_ptr.append(o.ctypes.data)
                out_st.append(o.shape[1])
        S = len(stages)
        arrays = dict(
            f=np.array([k.kernel for k in kerns], np.uintp), n_in=np.array([s[0].n_in() for s in stages], np.int32),
            n_out=np.array([s[0].n_out() for s in stages], np.int32), io=np.array(io, np.int32),
            oo=np.array(oo, np.int32), in_ptr=np.array(in_ptr, np.uintp), in_st=np.array(in_st, np.int64),
            in_z=np.array(in_z, np.int32), out_ptr=np.array(out_ptr, np.uintp), out_st=np.array(out_st, np.int64),
            adv=np.array([int(bool(s[2])) for s in stages], np.int32),
            arg=np.array([k.arg.ctypes.data for k in kerns], np.uintp),
            res=np.array([k.res.ctypes.data for k in kerns], np.uintp),
            iw=np.array([k.iw.ctypes.data for k in kerns], np.uintp),
            w=np.array([k.w.ctypes.data for k in kerns], np.uintp), mem=np.array([k.mem for k in kerns], np.int32))
        self.arrays = arrays
        a = arrays
        self.cargs = (S, a["f"].ctypes.data, a["n_in"].ctypes.data, a["n_out"].ctypes.data, a["io"].ctypes.data,
                      a["oo"].ctypes.data, a["in_ptr"].ctypes.data, a["in_st"].ctypes.data, a["in_z"].ctypes.data,
                      a["out_ptr"].ctypes.data, a["out_st"].ctypes.data, a["adv"].ctypes.data, a["arg"].ctypes.data,
                      a["res"].ctypes.data, a["iw"].ctypes.data, a["w"].ctypes.data, a["mem"].ctypes.data)
        zin = [(f, i) for f, inputs, _ in stages for i, spec in enumerate(inputs)
               if isinstance(spec, str) and spec == "z"]
        if not zin:
            raise ValueError("chain: no stage reads the state")
        self.z0 = np.zeros(zin[0][0].numel_in(zin[0][1]))

    def __call__(self, z0, n: int, rows) -> list:
        if not 0 <= n <= self.nmax:
            raise ValueError(f"chain: {n} repetitions, at most {self.nmax}")
        self.z0[:] = np.asarray(z0, float).ravel()
        if len(rows) != len(self.rowbufs) or any(len(v) != len(b) for b, v in zip(self.rowbufs, rows)):
            raise ValueError("chain: one list of row values per stage, one per 'row' input")
        for bufs, vals in zip(self.rowbufs, rows):
            for buf, v in zip(bufs, vals):
                buf[:n] = np.asarray(v, float).reshape(n, -1)
        flag = self.drv.chain(*self.cargs, self.z0.ctypes.data, n)
        if flag:
            raise RuntimeError(f"chain: a compiled kernel returned {flag}")
        return self.outs


def chain(stages: list, nmax: int) -> Chain | None:
    """A :class:`Chain` of ``stages`` for up to ``nmax`` repetitions a call, or None when a stage's Function is
    not a compiled kernel of the cache (or has sparse inputs) or there is no driver: the caller goes one call
    at a time."""
    kerns = [_kernel(f) for f, _, _ in stages]
    if any(k is None for k in kerns):
        return None
    for f, inputs, adv in stages:                 # an advancing stage's output 0 is the next state, dense
        zi = [i for i, spec in enumerate(inputs) if isinstance(spec, str) and spec == "z"]
        if adv and (f.nnz_out(0) != f.numel_out(0) or (zi and f.numel_out(0) != f.numel_in(zi[0]))):
            return None
    return Chain(stages, kerns, nmax, kerns[0].drv)
