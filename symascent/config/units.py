"""Unit conversion factors at the edges (everything inside symascent is SI)."""
from __future__ import annotations

import numpy as np

DEG = np.pi / 180.0
ARCSEC = DEG / 3600.0
PPM = 1e-6
