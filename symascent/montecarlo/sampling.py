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


#: the aiding sensors' source and noise columns, and the others (the seed's, drawn as they always were)
_AID_S = _columns(SOURCES, AID_SOURCES)
_AID_W = _columns(NOISE, AID_NOISE)
_BASE_S = np.setdiff1d(np.arange(SOURCES.n), _AID_S)
_BASE_W = np.setdiff1d(np.arange(NOISE.n), _AID_W)
#: as a slice when contiguous (they are: the aiding noise is appended), which assigns ~25 % faster
_BASE_WS = slice(_BASE_W[0], _BASE_W[-1] + 1) if np.array_equal(_BASE_W, np.arange(_BASE_W[0], _BASE_W[-1] + 1)) \
    else _BASE_W


def _streams(root_seed: int, index: int):
    """The sample's stream, and its second stream for the aiding sensors' draws (issue 12): a case without
    aiding draws exactly what it drew before they existed."""
    return (np.random.default_rng(np.random.SeedSequence(root_seed, spawn_key=(index,))),
            np.random.default_rng(np.random.SeedSequence(root_seed, spawn_key=(index, 1))))


def _sources(sc, rng, rng_aid) -> np.ndarray:
    s = np.zeros(SOURCES.n)
    s[_BASE_S] = rng.standard_normal(len(_BASE_S))
    if sc.sensors.enabled:
        s[_AID_S] = rng_aid.standard_normal(len(_AID_S))
    return s * np.sqrt(source_variances(sc))


def _noise_into(sc, rng, rng_aid, w: np.ndarray) -> np.ndarray:
    """Unit normals into ``w`` (n steps, NOISE.n; scale by √Q after): the seed's columns from the sample's
    stream, the aiding sensors' from its second stream (zero while they are off)."""
    n = len(w)
    w[:, _BASE_WS] = rng.standard_normal((n, len(_BASE_W)))
    w[:, _AID_W] = rng_aid.standard_normal((n, len(_AID_W))) if sc.sensors.enabled else 0.0
    return w


def draw(sc, root_seed: int, index: int, n_steps: int) -> SampleDraw:
    rng, rng_aid = _streams(root_seed, index)
    s = _sources(sc, rng, rng_aid)
    w = _noise_into(sc, rng, rng_aid, np.empty((n_steps, NOISE.n)))
    return SampleDraw(index, s, w * np.sqrt(noise_variances(sc)))


def max_steps(sc) -> int:
    return int(np.ceil(sc.sim.t_max_s / sc.sim.dt_s)) + 2


class NoiseStream:
    """The noise of a batch of samples, drawn lazily in blocks of steps: row k is exactly row k of
    :func:`draw`'s ``noise`` for each sample (NumPy's Generator fills normals sequentially, so drawing a
    prefix of the stream block by block gives the same numbers), but only the steps a flight reaches are
    drawn and no (K, B, nw) array is built.  ``stream(k)`` → (B, NOISE.n), valid until the next call; k
    must not decrease below the current block (the walk only moves forward).

    A block keeps the seed's channels and the aiding sensors' apart, (B, n, ·) each, so that every sample's
    normals are drawn straight into their contiguous rows (``out=``) and scaled by √Q in place: the same
    numbers x·√q as :func:`draw`, without a temporary and a strided copy per sample (~25 % of the drawing
    time); a step's row is assembled from the two, the off aiding columns zero."""

    def __init__(self, sc, root_seed: int, indices, block: int = 256):
        self.K = max_steps(sc)
        self.block = block
        sq = np.sqrt(noise_variances(sc))
        self.sq_base, self.sq_aid = sq[_BASE_WS], sq[_AID_W]
        self.aiding = bool(sc.sensors.enabled)
        self.rngs, src = [], []
        for i in indices:
            rng, rng_aid = _streams(root_seed, int(i))
            src.append(_sources(sc, rng, rng_aid))
            self.rngs.append((rng, rng_aid))
        self.sources = np.array(src).reshape(len(self.rngs), SOURCES.n)
        self.row = np.zeros((len(self.rngs), NOISE.n))
        self.row[:, _AID_W] = 0.0 * self.sq_aid           # the off aiding sensors' columns: 0·√q
        self.k0 = 0
        self.base, self.aid = self._draw(0)

    def _draw(self, k0: int) -> tuple:
        """The next block: the seed's channels (B, n, ·) and the aiding sensors' (or None while off)."""
        n = min(self.block, self.K - k0)
        B = len(self.rngs)
        base = np.empty((B, n, len(_BASE_W)))
        aid = np.empty((B, n, len(_AID_W))) if self.aiding else None
        for b, (rng, rng_aid) in enumerate(self.rngs):
            rng.standard_normal(out=base[b])
            base[b] *= self.sq_base
            if aid is not None:
                rng_aid.standard_normal(out=aid[b])
                aid[b] *= self.sq_aid
        return base, aid

    def __call__(self, k: int) -> np.ndarray:
        k = min(k, self.K - 1)
        if k < self.k0:
            raise ValueError(f"NoiseStream: step {k} is before the current block (from {self.k0})")
        while k >= self.k0 + self.base.shape[1]:
            self.k0 += self.base.shape[1]
            self.base, self.aid = self._draw(self.k0)
        self.row[:, _BASE_WS] = self.base[:, k - self.k0]
        if self.aid is not None:
            self.row[:, _AID_W] = self.aid[:, k - self.k0]
        return self.row
