"""Named state layouts: one object packs/unpacks every flat vector (numeric or symbolic).

A layout is an ordered list of blocks.  Vector blocks live in R^n; quaternion blocks (kind
``"quat"``) have 4 ambient and 3 tangent components: dispersions and errors of a quaternion are
body-side rotation vectors applied by the retraction ``q = qexp(δθ) ⊗ q̄``
(:mod:`symascent.quaternion`).  Covariances are indexed in tangent coordinates via :meth:`tslice`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.math import quaternion as qt
from symascent.math import smath as sm


@dataclass(frozen=True)
class Block:
    name: str
    size: int              # ambient size
    kind: str = "vec"      # "vec" | "quat"
    doc: str = ""

    @property
    def tsize(self) -> int:
        return 3 if self.kind == "quat" else self.size


class Layout:
    def __init__(self, blocks: list[Block]):
        names = [b.name for b in blocks]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate block names in layout: {names}")
        self.blocks = tuple(blocks)
        self._amb, self._tan = {}, {}
        i = j = 0
        for b in blocks:
            if b.kind == "quat" and b.size != 4:
                raise ValueError(f"quaternion block {b.name} must have size 4")
            self._amb[b.name] = slice(i, i + b.size)
            self._tan[b.name] = slice(j, j + b.tsize)
            i += b.size
            j += b.tsize
        self.n = i
        self.nt = j

    # -- indexing -------------------------------------------------------------------------------
    def __contains__(self, name: str) -> bool:
        return name in self._amb

    @property
    def names(self) -> list[str]:
        return [b.name for b in self.blocks]

    def block(self, name: str) -> Block:
        return self.blocks[self.names.index(name)]

    def slice(self, name: str) -> slice:
        """Ambient slice of a block."""
        return self._amb[name]

    def tslice(self, name: str) -> slice:
        """Tangent slice of a block (for covariance blocks)."""
        return self._tan[name]

    def tindex(self, names) -> np.ndarray:
        """Tangent indices of several blocks, concatenated (none: an empty index)."""
        return np.concatenate([np.arange(self._tan[n].start, self._tan[n].stop) for n in names] +
                              [np.zeros(0, dtype=int)])

    # -- packing --------------------------------------------------------------------------------
    def unpack(self, z) -> dict:
        """Dict of named blocks from a flat vector (numpy or CasADi)."""
        if not sm.is_casadi(z) and np.ndim(z) == 2:
            return {b.name: z[..., self._amb[b.name]] for b in self.blocks}
        return {b.name: z[self._amb[b.name]] for b in self.blocks}

    def pack(self, d: dict, like=None):
        """Flat vector from a dict of named blocks; every block must be given."""
        missing = [b.name for b in self.blocks if b.name not in d]
        extra = [k for k in d if k not in self._amb]
        if missing or extra:
            raise KeyError(f"pack: missing blocks {missing}, unknown blocks {extra}")
        return sm.vec(*[d[b.name] for b in self.blocks])

    def zeros(self) -> np.ndarray:
        z = np.zeros(self.n)
        for b in self.blocks:
            if b.kind == "quat":
                z[self._amb[b.name].start + 3] = 1.0
        return z

    # -- manifold -------------------------------------------------------------------------------
    def retract(self, z, dz):
        """z ⊕ δz: vector blocks add, quaternion blocks rotate on the body side."""
        parts = []
        for b in self.blocks:
            a, t = self._amb[b.name], self._tan[b.name]
            if b.kind == "quat":
                parts.append(qt.qmul(qt.qexp(dz[t]), z[a]))
            else:
                parts.append(z[a] + dz[t])
        return sm.vec(*parts)

    def local(self, z, zbar):
        """z ⊖ z̄ (inverse of :meth:`retract`): rotation vector of q ⊗ q̄⁻¹ for quaternions."""
        parts = []
        for b in self.blocks:
            a = self._amb[b.name]
            if b.kind == "quat":
                parts.append(qt.qlog(qt.qmul(z[a], qt.qinv(zbar[a]))))
            else:
                parts.append(z[a] - zbar[a])
        return sm.vec(*parts)

    def local_batch(self, Z: np.ndarray, zbar: np.ndarray) -> np.ndarray:
        """Numpy batch version of :meth:`local` (rows of Z against one z̄)."""
        out = np.empty((Z.shape[0], self.nt))
        for b in self.blocks:
            a, t = self._amb[b.name], self._tan[b.name]
            if b.kind == "quat":
                out[:, t] = quat_local_batch(Z[:, a], zbar[a])
            else:
                out[:, t] = Z[:, a] - zbar[a]
        return out


def quat_local_batch(Q: np.ndarray, qbar: np.ndarray) -> np.ndarray:
    """Rotation vectors of Q_k ⊗ q̄⁻¹ for many quaternions (numpy); q̄ is one quaternion (4,) or one
    per row (N, 4)."""
    qb = np.broadcast_to(np.asarray(qbar, float), Q.shape)
    qiv, qis = -qb[:, :3], qb[:, 3:4]
    pv, ps = Q[:, :3], Q[:, 3:4]
    v = ps * qiv + qis * pv + np.cross(pv, qiv)
    s = ps[:, 0] * qis[:, 0] - np.sum(pv * qiv, axis=1)
    sg = np.where(s >= 0, 1.0, -1.0)
    v = v * sg[:, None]
    s = s * sg
    n = np.linalg.norm(v, axis=1)
    k = np.where(n < 1e-8, 2.0 / s, 2.0 * np.arctan2(n, s) / np.where(n < 1e-8, 1.0, n))
    return -k[:, None] * v
