"""A disk store of the closed loop's CasADi graphs, so that a warm process does not build them again.

Building the closed-loop graphs (the step maps of every mode, PEG's maps, the triggers, the filter's step,
their Jacobians' graphs) costs ~0.25–0.45 s of Python expression building a process, while reading them back
(``Function.deserialize``) costs a few ms each.  A graph is a deterministic function of the package's code,
the CasADi/NumPy/Python versions and the scenario, so it is stored content-addressed — file
``graphs/<name>_<hash>.casadi`` holds its serialisation, ``<hash>`` the compile cache's
:func:`~symascent.io.compile.function_hash` of it (so a loaded graph finds its compiled kernel without being
serialised again) — and found through an index by a key of everything it derives from (:func:`scenario_key`):
the code and the whole scenario (every value, not only the structure: a graph may fold a value, and one
structure's graphs are shared anyway, the index is a few hundred bytes).  So a graph's ``name`` under a key must
determine how it is built (the caller's contract: :meth:`~symascent.closedloop.assembly.ClosedLoop.graph`).  A
file whose content does not hash to its name is deleted and rebuilt.  A process holds one object per distinct
graph, whatever the number of scenarios that use it (a sweep).  The results are the same: a deserialised
Function is the same algorithm (tests/unit/test_graph_store.py).  Off with ``SYMASCENT_NO_GRAPH_CACHE``.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import threading
from pathlib import Path

import casadi as ca
import numpy as np

from symascent.io import compile as _compile

_CODE: list = []
_MEMO: dict = {}          # (key, name) → Function
_BY_HASH: dict = {}       # hash → Function: one object per distinct graph in a process
_INDEX: dict = {}         # key → {name: hash} as read from disk


def code_hash() -> str:
    """Hash of every source file of the package and of the CasADi, NumPy and Python versions (once a process)."""
    if not _CODE:
        root = Path(__file__).resolve().parent.parent
        h = hashlib.sha256()
        for f in sorted(root.rglob("*.py")):
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
        h.update(f"{ca.__version__} {np.__version__} {sys.version}".encode())
        _CODE.append(h.hexdigest()[:20])
    return _CODE[0]


def scenario_key(sc) -> str | None:
    """The index key of a scenario's graphs (None: the scenario does not serialise, no store)."""
    try:
        text = json.dumps(sc.to_dict(), sort_keys=True, allow_nan=True)
    except (TypeError, ValueError):
        return None
    return hashlib.sha256((code_hash() + "\n" + text).encode()).hexdigest()[:20]


def _dir() -> Path:
    d = _compile.cache_dir() / "graphs"
    d.mkdir(exist_ok=True)
    return d


def _enabled() -> bool:
    return not os.environ.get("SYMASCENT_NO_GRAPH_CACHE")


def _index(key: str) -> dict:
    if key not in _INDEX:
        p = _dir() / f"index_{key}.json"
        try:
            idx = json.loads(p.read_text()) if p.exists() else {}
        except (OSError, ValueError):
            idx = {}
        _INDEX[key] = idx if isinstance(idx, dict) else {}
    return _INDEX[key]


def _load(name: str, h: str) -> ca.Function | None:
    if h in _BY_HASH:
        return _BY_HASH[h]
    p = _dir() / f"{name}_{h}.casadi"
    try:
        ser = p.read_text()
    except (OSError, ValueError):                 # (missing, or not text)
        ser = None
    if ser is None or _compile.serial_hash(ser) != h:     # truncated or foreign: rebuilt, then written again
        p.unlink(missing_ok=True)
        return None
    f = ca.Function.deserialize(ser)
    _compile.seed_hash(f, h)
    _BY_HASH[h] = f
    return f


def _save(key: str, name: str, f: ca.Function) -> ca.Function:
    """Store a built graph; returns the process's object for its content (f, or an equal one held already)."""
    ser, h = _compile.serialise(f)
    d = _dir()
    tag = f"{os.getpid()}_{threading.get_ident()}"
    p = d / f"{name}_{h}.casadi"
    if not p.exists():
        tmp = p.with_name(f"{p.name}.{tag}")
        tmp.write_text(ser)
        os.replace(tmp, p)
    idx = dict(_index(key))
    idx[name] = h
    ip = d / f"index_{key}.json"
    try:                                          # another process may have added entries meanwhile
        idx = {**json.loads(ip.read_text()), **idx} if ip.exists() else idx
    except ValueError:
        pass
    tmp = ip.with_name(f"{ip.name}.{tag}")
    tmp.write_text(json.dumps(idx, sort_keys=True))
    os.replace(tmp, ip)
    _INDEX[key] = idx
    return _BY_HASH.setdefault(h, f)


def get(key: str | None, name: str, build) -> ca.Function:
    """The graph ``name`` under ``key``: this process's, else the store's, else ``build()`` (then stored)."""
    if key is None or not _enabled():
        return build()
    hit = _MEMO.get((key, name))
    if hit is not None:
        return hit
    f = None
    h = _index(key).get(name)
    if h is not None:
        f = _load(name, h)
    if f is None:
        f = _save(key, name, build())
    _MEMO[(key, name)] = f
    return f
