"""Parameter sweeps (issue 15): LinCov — and optionally a small Monte Carlo — at every point of the
cartesian grid of scenario values given as ``--set KEY=V1,V2,…``, with the exact error budget's top
contributors at each point.

Grid point ``{k₁: v₁, k₂: v₂, …}`` is the scenario ``load(case, {k₁: v₁, k₂: v₂, …})``: exactly the one
``symascent lincov --case CASE --set k₁=v₁ --set k₂=v₂`` flies, analysed through the same public calls
(:func:`symascent.lincov.run`, :func:`symascent.lincov.summary`, then
:func:`symascent.lincov.budget.variance_contributions` on that same result, and
:func:`symascent.montecarlo.run` / :func:`symascent.montecarlo.statistics` with ``-n``).  How kernels
are compiled or cached is not this module's business; the compiles a point causes are counted from the
``symascent.compile`` logger's announcements.

Points run serially, as one Dask task each with a scheduler (the client of
:func:`symascent.montecarlo.runner.dask_client`, as the Monte Carlo uses it), or on local worker processes;
the results are the same.
"""
from __future__ import annotations

import contextlib
import itertools
import logging
import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from symascent.closedloop.outputs import KEY_POINTS
from symascent.config.scenario import ConfigError, Scenario, load, parse_value
from symascent.montecarlo.runner import DEFAULT_BATCH

#: the key-point RSS entries of the table: (group, quantity) of the LinCov summary; mass is a scalar
KP_ENTRIES = (("dispersion_3sigma", "position_m"), ("dispersion_3sigma", "velocity_mps"),
              ("dispersion_3sigma", "attitude_deg"), ("dispersion_3sigma", "angular_velocity_dps"),
              ("dispersion_3sigma", "mass_kg"), ("nav_error_3sigma", "position_m"),
              ("nav_error_3sigma", "velocity_mps"), ("nav_error_3sigma", "attitude_deg"))
INSERTION_KEYS = ("burn_time_s", "altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg",
                  "propellant_kg")


def kp_name(kp: str, group: str, q: str) -> str:
    """The budget's name of a key-point entry (``key_points.t_meco.dispersion_3sigma.position_m.rss``)."""
    return f"key_points.{kp}.{group}.{q}" + ("" if q == "mass_kg" else ".rss")


KP_NAMES = tuple(kp_name(kp, g, q) for kp in KEY_POINTS for g, q in KP_ENTRIES)


# ------------------------------------------------------------------------------------------------
# the grid

def split_values(text: str) -> list[str]:
    """``V1,V2,…`` split at the commas outside brackets and quotes (a value may be a TOML array)."""
    parts, depth, quote, cur = [], 0, "", ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        cur += ch
    return parts + [cur]


def parse_axis(text: str) -> tuple[str, list]:
    """``KEY=V1,V2,…`` → (key, values); each value in ``--set`` syntax (TOML; bare words are strings)."""
    if "=" not in text:
        raise ConfigError(f"--set: expected KEY=V1,V2,..., got '{text}'")
    key, v = (s.strip() for s in text.split("=", 1))
    if not key or any(not p for p in key.split(".")):
        raise ConfigError(f"--set: malformed key '{key}'")
    parts = [p.strip() for p in split_values(v)]
    if not v or not any(parts):
        raise ConfigError(f"--set {key}: empty list of values")
    if not all(parts):
        raise ConfigError(f"--set {key}: empty value in '{v}'")
    values = [parse_value(p) for p in parts]
    seen = []
    for x in values:
        if x in seen:
            raise ConfigError(f"--set {key}: value {x!r} given twice")
        seen.append(x)
    return key, values


def parse_axes(texts: list[str]) -> list[tuple[str, list]]:
    if not texts:
        raise ConfigError("--set: give at least one KEY=V1,V2,... to sweep")
    axes = [parse_axis(t) for t in texts]
    keys = [k for k, _ in axes]
    for k in keys:
        if keys.count(k) > 1:
            raise ConfigError(f"--set {k}: given twice (list all its values in one --set)")
    return axes


def is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def grid_points(case, axes: list[tuple[str, list]]) -> tuple[list[tuple[dict, Scenario]], list[str]]:
    """Every grid point (the first axis varies slowest) with its scenario, all built and checked before
    any work: a bad key or value is a ConfigError naming the key.  Also the load-time warnings (once each)."""
    caught_all = []

    def build(over: dict) -> Scenario:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                sc = load(case, over)
            except ConfigError as exc:
                msg = str(exc)
                if len(over) == 1 and msg.startswith(next(iter(over))):
                    raise ConfigError(f"--set {msg}") from None
                raise ConfigError(" ".join(f"--set {k}={v!r}" for k, v in over.items()) + f": {msg}") from None
        caught_all.extend(str(w.message) for w in caught)
        return sc

    for key, values in axes:                   # each value alone first: the message names its own key
        for v in values:
            build({key: v})
    pts = []
    for combo in itertools.product(*[vals for _, vals in axes]):
        over = {k: v for (k, _), v in zip(axes, combo)}
        pts.append((over, build(over)))
    return pts, list(dict.fromkeys(caught_all))


# ------------------------------------------------------------------------------------------------
# one point

class CompileCounter(logging.Handler):
    """Counts the compile announcements of ``symascent.compile`` (``symascent: compiling N kernel(s)…``)."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.kernels = 0

    def emit(self, record):
        msg = record.getMessage()
        if msg.startswith("symascent: compiling"):
            try:
                self.kernels += int(msg.split()[2])
            except (IndexError, ValueError):
                self.kernels += 1


@contextlib.contextmanager
def count_compiles():
    """``with count_compiles() as c: …`` — ``c.kernels`` kernels were compiled inside (the logger is lifted
    to INFO meanwhile if it was quieter, so that the announcements are made; handlers and level restored)."""
    from symascent.io.compile import log
    counter = CompileCounter()
    level = log.level
    if log.getEffectiveLevel() > logging.INFO:
        log.setLevel(logging.INFO)
    log.addHandler(counter)
    try:
        yield counter
    finally:
        log.removeHandler(counter)
        log.setLevel(level)


def top_contributors(bt, top: int) -> dict:
    """Budget output name → its ``top`` source groups by variance fraction (largest first)."""
    out = {}
    for name, o in bt.table().items():
        best = sorted(o["variance_fraction"].items(), key=lambda kv: -kv[1])[:top]
        out[name] = [{"group": g, "variance_fraction": float(f), "contribution_3sigma": o["contributions_3sigma"][g]}
                     for g, f in best]
    return out


def run_point(sc: Scenario, n_mc: int = 0, seed: int = 1, batch: int = DEFAULT_BATCH, top: int = 3) -> dict:
    """LinCov, its exact budget and (``n_mc`` ≥ 2) a Monte Carlo of one scenario; plain data (a Dask task).
    A nominal flight that fails physically (FlightFailed) marks the point failed with its reason (``failed``;
    the results are then null), as a Monte Carlo marks a failed sample."""
    from symascent import lincov, montecarlo
    from symascent.closedloop.assembly import ClosedLoop
    from symascent.closedloop.flight import FlightFailed
    from symascent.lincov.budget import variance_contributions
    t0 = time.perf_counter()
    out = {"insertion_3sigma": None, "key_points": None, "top_contributors": None, "montecarlo": None,
           "failed": None, "wall_s": {"lincov": 0.0, "budget": 0.0}}
    with count_compiles() as counter:
        try:
            cl = ClosedLoop(sc)
            res = lincov.run(cl)
            s = lincov.summary(cl, res)
            t_lc = time.perf_counter() - t0
            bt = variance_contributions(cl, res)
            out.update(insertion_3sigma=s["insertion_3sigma"], key_points=s["key_points"],
                       top_contributors=top_contributors(bt, top),
                       wall_s={"lincov": t_lc, "budget": time.perf_counter() - t0 - t_lc})
            if n_mc:
                t1 = time.perf_counter()
                data = montecarlo.run(sc, n_mc, seed, batch=batch)
                st = montecarlo.statistics(cl, res.nominal, data, seed)
                out["montecarlo"] = {"n_samples": st.n_samples, "n_failed": st.n_failed, "seed": int(seed),
                                     "insertion_3sigma": st.insertion_3sigma,
                                     "key_point_rss": flat_rss(st.key_points)}
                out["wall_s"]["montecarlo"] = time.perf_counter() - t1
        except FlightFailed as exc:
            out.update(insertion_3sigma=None, key_points=None, top_contributors=None, montecarlo=None,
                       failed=str(exc))
            out["wall_s"]["lincov"] = time.perf_counter() - t0
    out["compiled_kernels"] = counter.kernels
    return out


def flat_rss(key_points: dict | None) -> dict:
    """KP_NAMES → value from a summary's ``key_points`` (RSS of the quads, the scalar mass); NaN for a
    failed point (``None``)."""
    out = {}
    for kp in KEY_POINTS:
        for g, q in KP_ENTRIES:
            v = key_points[kp][g][q] if key_points else math.nan
            out[kp_name(kp, g, q)] = float(v if q == "mass_kg" or not key_points else v[3])
    return out


# ------------------------------------------------------------------------------------------------
# the sweep

@dataclass
class SweepResult:
    """A sweep: its axes, and per grid point the LinCov summary entries, the budget's top contributors and
    the optional Monte Carlo (plain JSON-able data), as arrays by :meth:`arrays`."""
    case: str
    axes: list                       # [(key, [values])]
    points: list                     # per point: {"index", "values", "insertion_3sigma", "key_points", ...}
    wall_s: float
    scheduler: str | None = None
    n_mc: int = 0
    seed: int = 1
    warnings: list = field(default_factory=list)

    @property
    def failed(self) -> list:
        """[{"index", "values", "reason"}] of the points whose nominal flight failed."""
        return [{"index": p["index"], "values": p["values"], "reason": p["failed"]} for p in self.points if p["failed"]]

    @property
    def compiled_kernels(self) -> int:
        return int(sum(p["compiled_kernels"] for p in self.points))

    def insertion_matrix(self, method: str = "lincov") -> np.ndarray:
        """(n_points, 7) insertion 3σ (INSERTION_KEYS order); ``montecarlo`` for the MC's (NaN without)."""
        get = (lambda p: p["insertion_3sigma"] or {}) if method == "lincov" else \
            (lambda p: (p["montecarlo"] or {}).get("insertion_3sigma", {}))
        return np.array([[get(p).get(k, math.nan) for k in INSERTION_KEYS] for p in self.points], dtype=float)

    def rss_matrix(self) -> np.ndarray:
        """(n_points, len(KP_NAMES)) key-point RSS 3σ (and mass 3σ) of LinCov."""
        return np.array([[flat_rss(p["key_points"])[n] for n in KP_NAMES] for p in self.points], dtype=float)

    def numeric_axes(self) -> list[bool]:
        return [all(is_number(v) for v in vals) for _, vals in self.axes]

    def arrays(self) -> dict:
        """Numeric arrays of the sweep (the npz of ``results.save``); names of columns in :meth:`columns`."""
        out = {"insertion_3sigma": self.insertion_matrix(), "key_point_rss_3sigma": self.rss_matrix(),
               "wall_s": np.array([sum(p["wall_s"].values()) for p in self.points]),
               "compiled_kernels": np.array([p["compiled_kernels"] for p in self.points])}
        for j, ((key, vals), num) in enumerate(zip(self.axes, self.numeric_axes())):
            idx = [vals.index(p["values"][key]) for p in self.points]
            out[f"axis{j}_index"] = np.array(idx)
            if num:
                out[f"axis{j}_value"] = np.array([float(p["values"][key]) for p in self.points])
        if self.n_mc:
            out["mc_insertion_3sigma"] = self.insertion_matrix("montecarlo")
        return out

    def columns(self) -> dict:
        return {"insertion_3sigma": list(INSERTION_KEYS), "key_point_rss_3sigma": list(KP_NAMES),
                "axes": [k for k, _ in self.axes]}

    def to_json(self) -> dict:
        """The ``symascent sweep --json`` summary (schema ``sweep``)."""
        return {"case": self.case, "method": "lincov" if not self.n_mc else "lincov+montecarlo",
                "wall_s": self.wall_s, "n_points": len(self.points), "n_failed": len(self.failed),
                "scheduler": self.scheduler,
                "montecarlo_samples": self.n_mc, "seed": self.seed, "compiled_kernels": self.compiled_kernels,
                "axes": [{"key": k, "values": list(v)} for k, v in self.axes], "warnings": list(self.warnings),
                "points": self.points}


def run(case, axes: list[tuple[str, list]], n_mc: int = 0, seed: int = 1, batch: int = DEFAULT_BATCH, top: int = 3,
        scheduler: str | None = None, workers: int = 1, progress=None) -> SweepResult:
    """The sweep of ``axes`` about ``case``: serial, one Dask task per point on ``scheduler``, or (``workers``
    > 1 without a scheduler) one task per point on that many local processes; the numbers are the same.
    ``progress(point, done, total)`` is called as points finish."""
    if n_mc == 1:
        raise ConfigError("-n: a Monte Carlo needs at least 2 samples (0: LinCov only)")
    pts, warns = grid_points(case, axes)
    t0 = time.perf_counter()
    results: dict[int, dict] = {}

    def finish(i, r):
        results[i] = {"index": i, "values": pts[i][0], **r}
        if progress:
            progress(results[i], len(results), len(pts))

    if scheduler:
        from symascent.montecarlo.runner import dask_client
        client = dask_client(scheduler, workers)      # first: without Dask, a ConfigError naming --scheduler
        from dask.distributed import as_completed
        try:
            futs = {client.submit(run_point, sc, n_mc, seed, batch, top, pure=False): i
                    for i, (_, sc) in enumerate(pts)}
            for fut in as_completed(futs):
                finish(futs[fut], fut.result())
        finally:
            client.close()
    elif workers > 1:                          # local processes, as the Monte Carlo runner's --workers
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures import as_completed as as_done
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
            futs = {ex.submit(run_point, sc, n_mc, seed, batch, top): i for i, (_, sc) in enumerate(pts)}
            for fut in as_done(futs):
                finish(futs[fut], fut.result())
    else:
        for i, (_, sc) in enumerate(pts):
            finish(i, run_point(sc, n_mc, seed, batch, top))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")           # said once already, by grid_points
        name = load(case).meta.name
    return SweepResult(name, [(k, list(v)) for k, v in axes], [results[i] for i in range(len(pts))],
                       time.perf_counter() - t0, scheduler, n_mc, seed, warns)
