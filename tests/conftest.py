"""Shared test configuration.

Tiers (one folder each): ``unit`` (pure model and maths), ``consistency`` (AD vs differences, LinCov
vs Monte Carlo, linearity, self-agreement), ``validation`` (published numbers of the seed, Rose 2012,
each with its table and tolerance) and ``integration`` (CLI, README, ``--json`` contracts, plots, Dask).

The session fixtures below are shared by several files: one baseline ClosedLoop, its nominal flight and
the baseline / high-cost LinCov runs (about 20 s each) are computed once per session.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from symascent import lincov

ROOT = Path(__file__).resolve().parents[1]


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: heavy tests excluded from the default suite (run with -m slow)")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def baseline_cl():
    from symascent.closedloop.assembly import ClosedLoop
    from symascent.config import scenario as config
    return ClosedLoop(config.load("baseline"))


@pytest.fixture(scope="session")
def baseline_flight(baseline_cl):
    from symascent.closedloop import flight as simulate
    return simulate.nominal(baseline_cl)


@pytest.fixture(scope="session")
def lincov_case(baseline_cl, baseline_flight):
    """``lincov_case(name)`` → (ClosedLoop, LinCovResult, summary), computed once per case per session."""
    from symascent.closedloop.assembly import ClosedLoop
    from symascent.config import scenario as config
    cache = {}

    def get(case: str = "baseline"):
        if case not in cache:
            cl = baseline_cl if case == "baseline" else ClosedLoop(config.load(case))
            res = lincov.run(cl, baseline_flight if case == "baseline" else None)
            cache[case] = (cl, res, lincov.summary(cl, res))
        return cache[case]
    return get
