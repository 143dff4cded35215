"""Scenario values as one parameter input ``k`` of every compiled map: kernels are compiled once per model
*structure* (issue 13).

Every number of the scenario that enters the closed-loop map (planet, site and launch geometry, vehicle,
targets, open-loop profile, PEG settings, slosh frequency, Gauss–Markov time constants, the time step) is
a component of one flat vector ``k``, packed and unpacked by the named layout :func:`param_layout`.  The
maps are built over a *symbolic* copy of the parameter bundles (:func:`symbolic_bundle`), so the CasADi
graphs — and the hash of their serialisation, the compile-cache key — depend only on the structure:
which models, which error states, how many PEG passes.  Integers (PEG pass and Kepler iteration counts)
are structure and stay constants.  The numeric ``k`` of a scenario (:func:`param_values`) is an input at
evaluation, so another scenario of the same structure reuses every compiled kernel.

Matrix fields are stored column-major (CasADi's order) and rebuilt with ``ca.reshape``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from symascent.math.layout import Block, Layout


def _is_value(v) -> bool:
    return isinstance(v, (float, np.floating, np.ndarray)) and not isinstance(v, bool)


def _value_fields(obj) -> list[tuple[str, tuple]]:
    """(name, shape) of the float and array fields of a dataclass instance (ints are structure)."""
    return [(f.name, np.shape(getattr(obj, f.name))) for f in dataclasses.fields(obj)
            if _is_value(getattr(obj, f.name))]


@dataclass(frozen=True)
class Bundles:
    """The parameter bundles a closed-loop map reads: plant, flight software, launch geometry, the
    Gauss–Markov time constants by error name, and the time step (numeric or symbolic alike)."""
    pp: object
    fp: object
    geom: object
    taus: dict
    dt: object


def param_layout(b: Bundles) -> Layout:
    """The named layout of ``k`` for bundles of this structure (block names ``pp.<field>``, ``fp.<field>``,
    ``geom.<field>``, ``tau.<error>``, ``dt``)."""
    blocks = []
    for tag in ("pp", "fp", "geom"):
        blocks += [Block(f"{tag}.{n}", int(np.prod(s)) if s else 1) for n, s in _value_fields(getattr(b, tag))]
    blocks += [Block(f"tau.{n}", int(np.size(v))) for n, v in b.taus.items()]
    blocks.append(Block("dt", 1))
    return Layout(blocks)


def param_values(b: Bundles) -> np.ndarray:
    """The numeric ``k`` of numeric bundles."""
    lay = param_layout(b)
    d = {}
    for tag in ("pp", "fp", "geom"):
        obj = getattr(b, tag)
        for n, _ in _value_fields(obj):
            d[f"{tag}.{n}"] = np.asarray(getattr(obj, n), float).ravel(order="F")
    d.update({f"tau.{n}": np.asarray(v, float).ravel() for n, v in b.taus.items()})
    d["dt"] = np.array([float(b.dt)])
    return np.concatenate([np.atleast_1d(d[name]) for name in lay.names])


def symbolic_bundle(b: Bundles, k: ca.SX) -> Bundles:
    """Copies of numeric bundles whose values are the components of the symbol ``k`` (same structure)."""
    lay = param_layout(b)
    if k.numel() != lay.n:
        raise ValueError(f"symbolic_bundle: k has {k.numel()} components, the layout {lay.n}")

    def sym(name, shape):
        x = k[lay.slice(name)]
        if len(shape) == 2:
            return ca.reshape(x, shape[0], shape[1])
        return x if shape else x[0]

    out = {}
    for tag in ("pp", "fp", "geom"):
        obj = getattr(b, tag)
        out[tag] = dataclasses.replace(obj, **{n: sym(f"{tag}.{n}", s) for n, s in _value_fields(obj)})
    taus = {n: sym(f"tau.{n}", np.shape(v)) for n, v in b.taus.items()}
    return Bundles(out["pp"], out["fp"], out["geom"], taus, sym("dt", ()))
