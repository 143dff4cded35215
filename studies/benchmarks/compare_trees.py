"""Side-by-side timing of two checkouts of symascent (e.g. before/after a refactor), alternating runs in one
session so that machine load affects both alike; prints the new/old ratio (min over repeats) of the wall
time and of the process CPU time (less sensitive to other load on the machine).

    python3 studies/benchmarks/compare_trees.py --old /path/to/old/checkout [--repeats 3]

Each measurement runs in a fresh interpreter with the checkout first on sys.path; kernels come from the
shared compile cache (warm-up runs first, untimed).  Timed: LinCov (``run`` + summary, baseline), a
100-sample Monte Carlo (serial), the error budget, and the grades-only sizing of studies/sizing.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

NEW = Path(__file__).resolve().parents[2]

SNIPPETS = {
    "new": {
        "lincov": "from symascent.closedloop.assembly import ClosedLoop\nfrom symascent import lincov\n"
                  "cl = ClosedLoop(load('baseline'))\nT()\nlincov.summary(cl, lincov.run(cl))\nT()",
        "montecarlo_100": "from symascent import montecarlo\nT()\nmontecarlo.run(load('baseline'), 100, 1)\nT()",
        "budget": "from symascent.closedloop.assembly import ClosedLoop\nfrom symascent.lincov import budget\n"
                  "cl = ClosedLoop(load('baseline'))\nT()\nbudget.variance_contributions(cl)\nT()",
        "sizing": "from symascent.cli.main import main\nT()\nmain(['size', '--requirements', REQ, '--no-montecarlo', "
                  "'--quiet', '--no-plots'])\nT()",
        "design_sens": "from symascent.lincov.design_sens import DesignSensitivity\n"
                       "ds = DesignSensitivity(load('baseline'))\nds.evaluate()\nT()\nds.evaluate()\nT()",
    },
    "old": {
        "lincov": "from symascent.closedloop import ClosedLoop\nfrom symascent import lincov\n"
                  "cl = ClosedLoop(load('baseline'))\nT()\nlincov.summary(cl, lincov.run(cl))\nT()",
        "montecarlo_100": "from symascent import montecarlo\nT()\nmontecarlo.run(load('baseline'), 100, 1)\nT()",
        "budget": "from symascent.closedloop import ClosedLoop\nfrom symascent import budget\n"
                  "cl = ClosedLoop(load('baseline'))\nT()\nbudget.variance_contributions(cl)\nT()",
        "sizing": "from symascent.cli import main\nT()\nmain(['size', '--requirements', REQ, '--no-montecarlo', "
                  "'--quiet', '--no-plots'])\nT()",
        "design_sens": "from symascent.design_sens import DesignSensitivity\n"
                       "ds = DesignSensitivity(load('baseline'))\nds.evaluate()\nT()\nds.evaluate()\nT()",
    },
}

PRELUDE = """import sys, time
sys.path.insert(0, {root!r})
from symascent.config import load
REQ = {req!r}
_t, _c = [], []
def T():
    _t.append(time.perf_counter())
    _c.append(time.process_time())
{body}
print(_t[-1] - _t[-2], _c[-1] - _c[-2])
"""


def timed(root: Path, flavour: str, job: str) -> tuple[float, float]:
    """(wall, process CPU) seconds of one job in a fresh interpreter."""
    code = PRELUDE.format(root=str(root), req=str(root / "studies" / "sizing" / "requirements.toml"),
                          body=SNIPPETS[flavour][job])
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root)
    if out.returncode != 0:
        raise RuntimeError(f"{flavour} {job} failed:\n{out.stderr[-2000:]}")
    wall, cpu = (float(x) for x in out.stdout.strip().splitlines()[-1].split())
    return wall, cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, type=Path, help="path of the old checkout")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--jobs", default=",".join(SNIPPETS["new"]), help="comma-separated subset of jobs")
    a = ap.parse_args(argv)
    res = {}
    for job in a.jobs.split(","):
        timed(NEW, "new", job)                 # warm the caches (compile, budget cache, imports)
        timed(a.old, "old", job)
        t_new, t_old = [], []
        for _ in range(a.repeats):
            t_old.append(timed(a.old, "old", job))
            t_new.append(timed(NEW, "new", job))
        w_old, w_new = min(t[0] for t in t_old), min(t[0] for t in t_new)
        c_old, c_new = min(t[1] for t in t_old), min(t[1] for t in t_new)
        res[job] = {"old_wall_s": w_old, "new_wall_s": w_new, "ratio_wall": w_new / w_old,
                    "old_cpu_s": c_old, "new_cpu_s": c_new, "ratio_cpu": c_new / c_old}
        print(job, json.dumps(res[job]), flush=True)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
