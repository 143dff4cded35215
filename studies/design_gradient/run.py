"""AD gradient of LinCov's insertion 3σ with respect to the ACS natural frequency and damping
(through the nominal, the event time, every step Jacobian and the shaping), against central finite
differences of the numeric LinCov (Richardson-extrapolated; FD is the oracle only).  Two independent
AD implementations: the whole LinCov as one MX graph (mx_oracle.py beside this script, minutes) and the
tangent of the budget's adjoint sweep with compiled kernels (symascent/lincov/design_sens.py, seconds).

    python3 studies/design_gradient/run.py
"""
import argparse
import json
import time

import numpy as np
from mx_oracle import INSERTION, DesignLinCov  # this folder (sys.path[0] when run as a script)

from symascent import lincov
from symascent.closedloop.assembly import ClosedLoop
from symascent.config import scenario as config

KEYS = {0: "control.natural_freq_radps", 1: "control.damping"}


def numeric(d):
    cl = ClosedLoop(config.load("baseline", {KEYS[0]: float(d[0]), KEYS[1]: float(d[1])}))
    s = lincov.summary(cl, lincov.run(cl))
    return np.array([s["insertion_3sigma"][k] for k in INSERTION])


def fd_column(d0, i, rel):
    def central(h):
        e = np.zeros(2)
        e[i] = h
        return (numeric(d0 + e) - numeric(d0 - e)) / (2 * h)
    h = rel * d0[i]
    return (4 * central(h / 2) - central(h)) / 3


def main(argv=None):
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("\n", " "),
                            epilog="example: python3 studies/design_gradient/run.py > gradient.json").parse_args(argv)
    cl = ClosedLoop(config.load("baseline"))
    d0 = cl.design0()
    t0 = time.perf_counter()
    dl = DesignLinCov(cl)
    y, J = dl.evaluate(d0)
    t_ad = time.perf_counter() - t0
    t0 = time.perf_counter()
    fd = np.column_stack([fd_column(d0, i, 1e-2) for i in range(2)])
    t_fd = time.perf_counter() - t0
    rel = np.abs(J - fd) / np.maximum(np.abs(fd), 1e-300)
    from symascent.lincov.design_sens import DesignSensitivity
    t0 = time.perf_counter()
    ds = DesignSensitivity(cl.scenario, design=("omega_acs_radps", "zeta_acs"),
                           outputs=[f"insertion_3sigma.{k}" for k in INSERTION])
    Jf = ds.evaluate(d0).d_three_sigma()
    t_fast = time.perf_counter() - t0
    rel_fast = np.abs(Jf - fd) / np.maximum(np.abs(fd), 1e-300)
    out = {"d0": d0.tolist(), "y": dict(zip(INSERTION, y.tolist())),
           "ad": {k: J[n].tolist() for n, k in enumerate(INSERTION)},
           "fd": {k: fd[n].tolist() for n, k in enumerate(INSERTION)},
           "rel_err": {k: rel[n].tolist() for n, k in enumerate(INSERTION)}, "ad_s": t_ad, "fd_s": t_fd,
           "ad_fast": {k: Jf[n].tolist() for n, k in enumerate(INSERTION)},
           "rel_err_fast": {k: rel_fast[n].tolist() for n, k in enumerate(INSERTION)}, "ad_fast_s": t_fast}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
