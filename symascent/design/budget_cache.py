"""The exact error budget the sizing works from: V[output, group], the 1σ² contribution of every
source group to every output (:func:`symascent.lincov.budget.variance_contributions`), computed once and
cached on disk by a hash of the scenario and of the package source."""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from symascent import lincov
from symascent.closedloop.assembly import ClosedLoop
from symascent.config.scenario import ConfigError
from symascent.design.jsonable import jsonable
from symascent.io.compile import cache_dir
from symascent.lincov import budget as lincov_budget


@dataclass
class Budget:
    names: list
    groups: list
    V: np.ndarray                # (outputs, groups) 1σ² contributions
    case: str
    lincov: dict | None = None   # lincov.summary at the scenario's own error levels
    wall_s: float = 0.0
    cached: bool = False

    def row(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ConfigError(f"requirements.{name}: unknown output (use an insertion_3sigma.* entry or a key-point "
                              f"RSS such as key_points.t_meco.nav_error_3sigma.position_m.rss; known: "
                              f"{', '.join(n for n in self.names if n.startswith('insertion') or 't_meco' in n)})"
                              ) from None

    def three_sigma(self) -> dict:
        return {n: float(3 * np.sqrt(self.V[i].sum())) for i, n in enumerate(self.names)}


#: source files the error budget depends on (the closed-loop map, LinCov and the budget sweep)
BUDGET_SOURCES = ("__init__.py", "math/*.py", "config/*.py", "truth/*.py", "fsw/*.py", "closedloop/*.py", "lincov/*.py",
                  "io/compile.py", "scenarios/*.toml")


def _code_hash() -> str:
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for pattern in BUDGET_SOURCES:
        for f in sorted(root.glob(pattern)):
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def _budget_key(sc) -> str:
    h = hashlib.sha256(json.dumps(sc.to_dict(), sort_keys=True).encode())
    h.update(_code_hash().encode())
    return h.hexdigest()[:20]


def compute_budget(sc, cache: bool = True) -> Budget:
    """Exact variance contributions of every source group to every output (one LinCov + one adjoint
    sweep, ~10-60 s), cached on disk under the compile cache directory by a hash of the scenario and
    of the package source."""
    path = cache_dir() / f"sizing_budget_{_budget_key(sc)}.json" if cache else None
    t0 = time.perf_counter()
    if path is not None and path.exists():
        try:
            d = json.loads(path.read_text())
            return Budget(d["names"], d["groups"], np.array(d["V"], float), d["case"], d["lincov"],
                          time.perf_counter() - t0, True)
        except (ValueError, KeyError):
            pass
    cl = ClosedLoop(sc)
    bt = lincov_budget.variance_contributions(cl)
    names, groups, V, res = bt.names, bt.groups, bt.V, bt.lincov
    summ = lincov.summary(cl, res)
    b = Budget(list(names), list(groups), np.asarray(V, float), sc.meta.name, jsonable(summ),
               time.perf_counter() - t0, False)
    if path is not None:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")     # process-unique, then an atomic rename
        tmp.write_text(json.dumps({"names": b.names, "groups": b.groups, "V": b.V.tolist(), "case": b.case,
                                   "lincov": b.lincov}))
        tmp.replace(path)
    return b

