"""Sampling of a Monte Carlo (seed §2.3.2): sample i draws from ``SeedSequence(root, spawn_key=(i,))``
(= the i-th child of ``SeedSequence(root).spawn``), so results never depend on how samples are batched
or distributed.  It draws the independent initial sources (design note §3) — mapped through the
nonlinear initialiser — and the white-noise/Gauss–Markov driver sequence w_k ~ N(0, Q) of every step,
with the same discretisation LinCov uses (:mod:`symascent.closedloop.sources`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.closedloop.assembly import NOISE, SOURCES
from symascent.closedloop.sources import noise_variances, source_variances


@dataclass
class SampleDraw:
    index: int
    sources: np.ndarray       # (SOURCES.n,) initial-uncertainty sources
    noise: np.ndarray         # (K, NOISE.n) noise inputs per step


def draw(sc, root_seed: int, index: int, n_steps: int) -> SampleDraw:
    rng = np.random.default_rng(np.random.SeedSequence(root_seed, spawn_key=(index,)))
    s = rng.standard_normal(SOURCES.n) * np.sqrt(source_variances(sc))
    w = rng.standard_normal((n_steps, NOISE.n)) * np.sqrt(noise_variances(sc))
    return SampleDraw(index, s, w)


def max_steps(sc) -> int:
    return int(np.ceil(sc.sim.t_max_s / sc.sim.dt_s)) + 2
