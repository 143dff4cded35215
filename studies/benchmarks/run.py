"""The interactive-speed benchmark (issue 13), in one process: prints a JSON table.

    python3 studies/benchmarks/run.py [--mc-samples 500] [--skip-design]

Measured, warm (the baseline LinCov and each Monte Carlo and sizing run once untimed first, so kernels come
from the compile cache):

* ``symascent lincov --case baseline --json`` — the wall it prints, and the split of LinCov's time; the
  same in three fresh processes (as from a shell: graphs read from the graph store, kernel libraries
  loaded, which a warm process already holds);
* LinCov on high_cost, low_cost and a changed-value scenario (site, azimuth, vehicle, target, profile,
  gains, slosh frequency), each on its first run in the process, with the number of kernels compiled for
  it (0: values are kernel inputs; a value set never seen on the machine builds its graphs once, ~0.25 s);
* a serial Monte Carlo of ``--mc-samples`` baseline samples: wall, samples per second, and LinCov's
  time over one MC sample's time;
* the grades-only sizing of ``studies/sizing/requirements.toml`` including its verification LinCov (no
  MC), and the sizing with the ACS ω/ζ as design variables (``requirements_design.toml``);
* the speed-up over the seed's published times (Rose 2012 §7.3: LinCov 357 s, one MC run 740 s);
* aided navigation (issue 12, unless ``--skip-aided``): LinCov of ``baseline_aided`` and its wall over the
  baseline's, and the Monte Carlo's time per sample with each sample's own P̂ and with the nominal gains
  over the baseline's (``--aided-samples``, default 200);
* the machine's load average at the start and the end.

``--first-compile`` instead measures the first-ever compile on this machine: with an empty temporary
compile cache, in fresh processes, the commands a user's first session runs on the baseline structure
(``lincov``, ``montecarlo``, ``budget``, and the sizing with ACS design variables unless
``--skip-design``), each command's wall and every compile the cache announces (kernel names, seconds).
"""
from __future__ import annotations

import argparse
import io
import json
import logging
import os
import sys
import time
from contextlib import redirect_stdout
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

SEED_LINCOV_S = 357.0          # Rose (2012) §7.3: one LinCov run
SEED_MC_RUN_S = 740.0          # Rose (2012) §7.3: one Monte Carlo run (sample)
CHANGED = {"site.latitude_deg": 10.0, "site.rotation_angle_deg": "first_opportunity", "profile.azimuth_deg": "in_plane",
           "vehicle.thrust_n": 27000.0, "target.altitude_m": 16240.0, "profile.pitch_angle_deg": 57.0,
           "control.natural_freq_radps": 4.0, "errors.slosh.frequency_radps": 1.8}


class _Compiles(logging.Handler):
    """Counts the kernels the compile cache builds (the ``symascent.compile`` logger announces them)."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.n = 0

    def emit(self, record):
        msg = record.getMessage()
        if "compiling" in msg:
            self.n += int(msg.split("compiling ")[1].split(" ")[0])


def _cli_json(argv: list[str]) -> dict:
    from symascent.cli.main import main
    buf = io.StringIO()
    with redirect_stdout(buf):
        main(argv)
    return json.loads(buf.getvalue())


def _lincov(case_args: list[str], counter: _Compiles) -> dict:
    """The wall the CLI prints, the call's wall and the kernels compiled for it."""
    n0 = counter.n
    t0 = time.perf_counter()
    out = _cli_json(["lincov", *case_args, "--json", "--quiet"])
    return {"wall_printed_s": out["wall_s"], "wall_call_s": time.perf_counter() - t0,
            "kernels_compiled": counter.n - n0}


def _lincov_split() -> dict:
    """Where LinCov's time goes (baseline, warm, through the API: the same run the CLI makes)."""
    from symascent import lincov
    from symascent.closedloop.assembly import ClosedLoop
    from symascent.config import load
    res = lincov.run(ClosedLoop(load("baseline")))
    return {"wall_s": res.wall_s, **{k: v for k, v in res.timing.items()}}


def _lincov_fresh(runs: int = 3) -> dict:
    """``symascent lincov --case baseline --json`` in fresh processes (warm cache), as from a shell: the wall
    it prints (which then also reads the graphs from the graph store and loads every kernel library, which a
    warm process already holds) and the process's wall (with Python start-up and imports)."""
    import subprocess
    printed, proc = [], []
    for _ in range(runs):
        t0 = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "symascent", "lincov", "--case", "baseline", "--json", "--quiet"],
                             capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, check=True)
        proc.append(time.perf_counter() - t0)
        printed.append(json.loads(run.stdout)["wall_s"])
    return {"wall_printed_s": printed, "process_wall_s": proc}


def _aided(n: int, lc_s: float, mc_sample_s: float, counter: _Compiles) -> dict:
    """LinCov and Monte Carlo of baseline_aided (both filter modes) as ratios to the baseline's walls."""
    from symascent import montecarlo
    from symascent.config import load
    _lincov(["--case", "baseline_aided"], counter)        # warm-up
    lc = _lincov(["--case", "baseline_aided"], counter)
    out = {"lincov": lc, "lincov_over_baseline": lc["wall_printed_s"] / lc_s}
    for mode in ("own", "nominal"):
        sc = load("baseline_aided", {"sensors.monte_carlo_filter": mode})
        montecarlo.run(sc, 10, 1)                         # warm-up
        t0 = time.perf_counter()
        montecarlo.run(sc, n, 1)
        per = (time.perf_counter() - t0) / n
        out[f"montecarlo_{mode}"] = {"samples": n, "s_per_sample": per, "over_baseline": per / mc_sample_s}
    return out


def first_compile(skip_design: bool) -> dict:
    """Cold-cache walls and compiles of a first session's commands (fresh processes, empty cache)."""
    import re
    import subprocess
    import tempfile
    req = ROOT / "studies" / "sizing"
    cmds = {"lincov": ["lincov", "--case", "baseline", "--json"],
            "montecarlo": ["montecarlo", "--case", "baseline", "-n", "20", "--json"],
            "budget": ["budget", "--case", "baseline", "--json"]}
    if not skip_design:
        cmds["sizing_design"] = ["size", "--no-montecarlo", "--no-plots", "--json",
                                 "--requirements", str(req / "requirements_design.toml")]
    out = {"machine": {"cpus": os.cpu_count(), "load_avg_start": os.getloadavg()}, "commands": {}}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "SYMASCENT_CACHE_DIR": cache, "PYTHONPATH": str(ROOT)}
        total = 0.0
        for name, argv in cmds.items():
            t0 = time.perf_counter()
            run = subprocess.run([sys.executable, "-m", "symascent", *argv], env=env, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            total += wall
            names = re.findall(r"compiling \d+ kernel\(s\) to C \(([^)]*)\)", run.stderr)
            secs = [float(x) for x in re.findall(r"compiled \d+ kernel\(s\) in ([0-9.]+) s", run.stderr)]
            out["commands"][name] = {"wall_s": wall, "exit": run.returncode, "compile_s": sum(secs),
                                     "compiles": [{"kernels": n, "s": t} for n, t in zip(names, secs)]}
        out["total_wall_s"] = total
    out["machine"]["load_avg_end"] = os.getloadavg()
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mc-samples", type=int, default=500)
    ap.add_argument("--skip-design", action="store_true", help="skip the sizing with ACS design variables")
    ap.add_argument("--skip-aided", action="store_true", help="skip the aided-navigation ratios")
    ap.add_argument("--aided-samples", type=int, default=200)
    ap.add_argument("--first-compile", action="store_true",
                    help="measure the first-ever compile (empty temporary cache) instead")
    a = ap.parse_args(argv)
    if a.first_compile:
        table = first_compile(a.skip_design)
        print(json.dumps(table, indent=1))
        return table
    counter = _Compiles()
    logging.getLogger("symascent.compile").addHandler(counter)
    logging.getLogger("symascent.compile").setLevel(logging.INFO)
    table = {"machine": {"cpus": os.cpu_count(), "load_avg_start": os.getloadavg()}}

    sets = [x for k, v in CHANGED.items() for x in ("--set", f"{k}={v}")]
    cases = {"baseline": ["--case", "baseline"], "high_cost": ["--case", "high_cost"],
             "low_cost": ["--case", "low_cost"], "changed_values": ["--case", "baseline", *sets]}
    _lincov(cases["baseline"], counter)                    # warm-up (compiles on a cold cache)
    table["first_run_kernels_compiled"] = counter.n
    table["lincov"] = {name: _lincov(args, counter) for name, args in cases.items()}
    table["lincov_split_s"] = _lincov_split()
    table["lincov_fresh_process"] = _lincov_fresh()

    from symascent import montecarlo
    from symascent.config import load
    sc = load("baseline")
    montecarlo.run(sc, 10, 1)                             # warm-up
    t0 = time.perf_counter()
    montecarlo.run(sc, a.mc_samples, 1)
    mc_s = time.perf_counter() - t0
    lc_s = table["lincov"]["baseline"]["wall_printed_s"]
    table["montecarlo"] = {"samples": a.mc_samples, "wall_s": mc_s, "samples_per_s": a.mc_samples / mc_s,
                           "lincov_over_one_sample": lc_s / (mc_s / a.mc_samples)}
    table["speedup_over_seed"] = {"lincov": SEED_LINCOV_S / lc_s, "mc_sample": SEED_MC_RUN_S / (mc_s / a.mc_samples)}

    if not a.skip_aided:
        table["aided"] = _aided(a.aided_samples, lc_s, mc_s / a.mc_samples, counter)

    req = ROOT / "studies" / "sizing"
    size = ["size", "--no-montecarlo", "--quiet", "--no-plots", "--json"]
    _cli_json([*size, "--requirements", str(req / "requirements.toml")])      # warm-up (budget cache)
    t0 = time.perf_counter()
    _cli_json([*size, "--requirements", str(req / "requirements.toml")])
    table["sizing_grades_s"] = time.perf_counter() - t0
    if not a.skip_design:
        _cli_json([*size, "--requirements", str(req / "requirements_design.toml")])
        t0 = time.perf_counter()
        _cli_json([*size, "--requirements", str(req / "requirements_design.toml")])
        table["sizing_design_s"] = time.perf_counter() - t0
    table["machine"]["load_avg_end"] = os.getloadavg()
    print(json.dumps(table, indent=1))
    return table


if __name__ == "__main__":
    main()
