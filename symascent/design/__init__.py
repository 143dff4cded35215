"""Trajectory design (multi-phase optimal control).

Compatibility shim, to be deleted when the lead moves ``symascent/design.py`` into this package: a
package directory takes precedence over the module ``symascent/design.py`` of the same name, so its
public names (``DesignLinCov``, ``INSERTION``) are re-exported lazily from that file here, keeping
``from symascent.design import DesignLinCov`` working.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

_LEGACY = "symascent._design_lincov"


def _legacy():
    if _LEGACY not in sys.modules:
        spec = importlib.util.spec_from_file_location(_LEGACY, Path(__file__).parent.parent / "design.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[_LEGACY] = mod
        spec.loader.exec_module(mod)
    return sys.modules[_LEGACY]


def __getattr__(name):
    if name in ("DesignLinCov", "INSERTION"):
        return getattr(_legacy(), name)
    raise AttributeError(f"module 'symascent.design' has no attribute {name!r}")
