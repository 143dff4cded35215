"""Sampling of a Monte Carlo (seed §2.3.2): sample i draws from ``SeedSequence(root, spawn_key=(i,))``
(= the i-th child of ``SeedSequence(root).spawn``), so results never depend on how samples are batched
or distributed.  It draws the independent initial sources (design note §3) — mapped through the
nonlinear initialiser — and the white-noise/Gauss–Markov driver sequence w_k ~ N(0, Q) of every step,
with the same discretisation LinCov uses (:mod:`symascent.closedloop.sources`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.closedloop.assembly import AID_NOISE, AID_SOURCES, NOISE, SOURCES
from symascent.closedloop.sources import noise_variances, source_variances


@dataclass
class SampleDraw:
    index: int
    sources: np.ndarray       # (SOURCES.n,) initial-uncertainty sources
    noise: np.ndarray         # (K, NOISE.n) noise inputs per step


def _columns(layout, names) -> np.ndarray:
    return np.concatenate([np.arange(layout.slice(n).start, layout.slice(n).stop) for n in names])


_AID_S = _columns(SOURCES, AID_SOURCES)
_AID_W = _columns(NOISE, AID_NOISE)
_BASE_S = np.setdiff1d(np.arange(SOURCES.n), _AID_S)
_BASE_W = np.setdiff1d(np.arange(NOISE.n), _AID_W)


def draw(sc, root_seed: int, index: int, n_steps: int) -> SampleDraw:
    """The draws of one sample: the seed's sources and noises first, in the order they always had, then the
    aiding sensors' (issue 12), so that a case without aiding draws exactly what it drew before them."""
    rng = np.random.default_rng(np.random.SeedSequence(root_seed, spawn_key=(index,)))
    s, w = np.zeros(SOURCES.n), np.zeros((n_steps, NOISE.n))
    s[_BASE_S] = rng.standard_normal(len(_BASE_S))
    w[:, _BASE_W] = rng.standard_normal((n_steps, len(_BASE_W)))
    if sc.sensors.enabled:
        s[_AID_S] = rng.standard_normal(len(_AID_S))
        w[:, _AID_W] = rng.standard_normal((n_steps, len(_AID_W)))
    return SampleDraw(index, s * np.sqrt(source_variances(sc)), w * np.sqrt(noise_variances(sc)))


def max_steps(sc) -> int:
    return int(np.ceil(sc.sim.t_max_s / sc.sim.dt_s)) + 2
