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


class NoiseStream:
    """The noise of a batch of samples, drawn lazily in blocks of steps: row k is exactly row k of
    :func:`draw`'s ``noise`` for each sample (NumPy's Generator fills normals sequentially, so drawing a
    prefix of the stream block by block gives the same numbers), but only the steps a flight reaches are
    drawn and no (K, B, nw) array is built.  ``stream(k)`` → (B, NOISE.n); k must not decrease below the
    current block (the walk only moves forward)."""

    def __init__(self, sc, root_seed: int, indices, block: int = 256):
        self.K = max_steps(sc)
        self.block = block
        self.sq = np.sqrt(noise_variances(sc))
        self.rngs, src = [], []
        sq_s = np.sqrt(source_variances(sc))
        for i in indices:
            rng = np.random.default_rng(np.random.SeedSequence(root_seed, spawn_key=(int(i),)))
            src.append(rng.standard_normal(SOURCES.n) * sq_s)
            self.rngs.append(rng)
        self.sources = np.array(src).reshape(len(self.rngs), SOURCES.n)
        self.k0 = 0
        self.buf = self._draw(0)

    def _draw(self, k0: int) -> np.ndarray:
        """The next block, (B, n, nw): each sample's rows drawn in place, contiguous."""
        n = min(self.block, self.K - k0)
        out = np.empty((len(self.rngs), n, NOISE.n))
        for b, rng in enumerate(self.rngs):
            rng.standard_normal(out=out[b])
            out[b] *= self.sq
        return out

    def __call__(self, k: int) -> np.ndarray:
        k = min(k, self.K - 1)
        if k < self.k0:
            raise ValueError(f"NoiseStream: step {k} is before the current block (from {self.k0})")
        while k >= self.k0 + self.buf.shape[1]:
            self.k0 += self.buf.shape[1]
            self.buf = self._draw(self.k0)
        return self.buf[:, k - self.k0]
