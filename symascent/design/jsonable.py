"""JSON form of the design results: dict keys starting with ``_`` dropped (in-memory objects such as
a ClosedLoop), numpy scalars and arrays turned into Python numbers and lists."""
from __future__ import annotations

import numpy as np


def jsonable(x):
    """``x`` with every private key dropped and every numpy value turned into plain Python."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items() if not str(k).startswith("_")}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x
