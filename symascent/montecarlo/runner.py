"""Running Monte Carlo batches: serial, local processes, or a Dask cluster (same numbers in every case),
with every finished batch written atomically so that an interrupted run resumes."""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np

from symascent.closedloop import flight as simulate
from symascent.closedloop.assembly import ClosedLoop
from symascent.config.scenario import ConfigError
from symascent.montecarlo.batch import BatchKernels, fly_batch

_CACHE: dict = {}


#: samples stepped together per kernel call: the walk's Python work per step (~0.3 ms) is shared by the
#: batch (500 baseline samples: 10.3 s CPU at 50 per batch, 9.2 s at 250, 8.4 s at 500, measured at load
#: ~1.3); results do not depend on it, bit for bit
DEFAULT_BATCH = 500

def _context(sc, B: int):
    key = (json.dumps(sc.to_dict(), sort_keys=True), B)
    if key not in _CACHE:
        cl = ClosedLoop(sc)
        _CACHE.clear()
        nom = simulate.nominal(cl)                  # a failing nominal is named before any compile
        _CACHE[key] = (cl, BatchKernels(cl, B), nom)
    return _CACHE[key]


def dask_client(scheduler: str, workers: int = 1):
    """A Dask client of ``scheduler`` (an address; ``"local"`` starts a local cluster of ``workers``
    single-threaded processes).  Dask is the optional ``distributed`` extra: without it, a ConfigError
    naming ``--scheduler``.  The caller closes the client."""
    try:
        from dask.distributed import Client
    except ImportError as exc:  # pragma: no cover
        raise ConfigError("--scheduler: Dask is not installed (pip install 'symascent[distributed]')") from exc
    if not isinstance(scheduler, str) or scheduler == "local":
        return Client(processes=True, n_workers=max(workers, 1), threads_per_worker=1)
    return Client(scheduler)


def run_batch(sc, root_seed: int, indices, B: int, force_fail=()) -> dict:
    """Worker entry point: fly samples ``indices`` (≤ B; padded) and return plain arrays."""
    cl, kern, nom = _context(sc, B)
    idx = list(indices)
    pad = idx + [idx[-1]] * (B - len(idx))
    r = fly_batch(cl, kern, nom, root_seed, pad, force_fail)
    n = len(idx)
    return {"indices": np.asarray(idx), "ok": r.ok[:n], "reason": np.array(r.reason[:n], dtype="U200"),
            "sources": r.sources[:n], "t_fc": r.t_fc[:n], "t_meco": r.t_meco[:n],
            "z_key": r.z_key[:n], "z_hist": r.z_hist[:n],
            # aided navigation: measurements scheduled, delivered, accepted (the gate's rejections) per sample
            **{f"measured_{name}": c[:n] for name, c in (r.measured or {}).items()}}


def run(sc, n: int, seed: int, batch: int = DEFAULT_BATCH, workers: int = 1, scheduler: str | None = None,
        out: str | Path | None = None, resume: bool = False, progress=None, force_fail=(),
        keep_batches: bool = True) -> dict:
    """Run n samples; returns the merged per-sample arrays.  With ``out``, every finished batch is
    written at once (compressed: the per-sample arrays the merge needs, histories of HIST_BLOCKS only) to
    ``out/mc_batches/`` and ``resume`` skips batches already there; ``keep_batches=False`` removes the
    folder once the run is complete (the CLI's default; ``--keep-batches`` keeps it).  ``progress(done,
    total, t0)`` is called as samples finish (the CLI's progress bar)."""
    B = min(batch, n, -(-n // max(workers, 1)))     # at least one batch per local worker
    chunks = [list(range(i, min(i + B, n))) for i in range(0, n, B)]
    bdir = Path(out) / "mc_batches" if out else None
    if bdir:
        bdir.mkdir(parents=True, exist_ok=True)
        stamp = {"n": n, "seed": seed, "batch": B, "scenario": sc.to_dict()}
        sf = bdir / "run.json"
        if resume and sf.exists() and json.loads(sf.read_text()) != json.loads(json.dumps(stamp)):
            raise ConfigError(f"--resume: {bdir} holds a different run (n, seed, batch or scenario differ)")
        sf.write_text(json.dumps(stamp))
    results: dict[int, dict] = {}
    todo = []
    for j, ch in enumerate(chunks):
        f = bdir / f"batch_{j:05d}.npz" if bdir else None
        if resume and f is not None and f.exists():
            with np.load(f, allow_pickle=False) as d:
                results[j] = {k: d[k] for k in d.files}
        else:
            todo.append(j)
    if todo and not scheduler:
        # the nominal and the compiled kernels first, here: a failing nominal or a compile is said before
        # the progress bar starts (and local workers then load the kernels from the cache)
        _context(sc, B)
    t0 = time.perf_counter()
    done = sum(len(chunks[j]) for j in results)
    if progress:
        progress(done, n, t0)

    def finish(j, r):
        nonlocal done
        results[j] = r
        if bdir:
            tmp = bdir / f"batch_{j:05d}.tmp.npz"
            np.savez_compressed(tmp, **r)
            tmp.replace(bdir / f"batch_{j:05d}.npz")
        done += len(chunks[j])
        if progress:
            progress(done, n, t0)

    ff = tuple(force_fail)
    if scheduler:
        client = dask_client(scheduler, workers)      # first: without Dask, a ConfigError naming --scheduler
        from dask.distributed import as_completed
        try:
            futs = {client.submit(run_batch, sc, seed, chunks[j], B, ff, pure=False): j for j in todo}
            for fut in as_completed(futs):
                finish(futs[fut], fut.result())
        finally:
            client.close()
    elif workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures import as_completed as as_done
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
            futs = {ex.submit(run_batch, sc, seed, chunks[j], B, ff): j for j in todo}
            for fut in as_done(futs):
                finish(futs[fut], fut.result())
    else:
        for j in todo:
            finish(j, run_batch(sc, seed, chunks[j], B, ff))
    keys = results[0].keys()
    merged = {k: np.concatenate([results[j][k] for j in range(len(chunks))]) for k in keys}
    if bdir and not keep_batches:            # complete: nothing left to resume
        shutil.rmtree(bdir, ignore_errors=True)
    return merged
