"""The ``[sensors]`` section of a scenario: the aiding sensors of the navigation filter (issue 12).

Each sensor is switched on with ``enabled`` (every one is off by default, so a scenario without the
section flies exactly as before), measures every ``period_s`` while it is available, and carries its
error levels as **3σ** values, like ``[errors]`` (``errors.scale`` does not apply to them: it is the level
of the seed's IMU and actuator errors).  The defaults
and their sources are in ``docs/models.md`` (section "Aiding sensors").  Read by
:mod:`symascent.config.scenario` (validation here, one line naming the key at fault).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

#: the same alias as :data:`symascent.config.scenario.Vec3` (three numbers)
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class StarTracker:
    """Attitude of the tracker frame (boresight = tracker z) relative to inertial space."""
    enabled: bool = False
    period_s: float = 1.0                  # one attitude fix a second
    max_rate_dps: float = 2.0              # no fix while the true body rate exceeds this
    boresight_b: Vec3 = (0.0, 1.0, 0.0)    # body y: normal to the pitch plane, horizontal through the ascent
    noise_cross_arcsec: float = 15.0       # 3σ white noise about the two cross-boresight axes (1σ 5″)
    noise_boresight_arcsec: float = 210.0  # 3σ white noise about the boresight (1σ 70″)
    bias_arcsec: float = 15.0              # 3σ slowly varying error, tracker axes (1σ 5″)
    bias_tau_s: float = 1000.0             # its correlation time (thermo-elastic drift)
    misalignment_arcsec: float = 60.0      # 3σ mounting misalignment to the IMU, body axes
    tau_s: float = 1e8                     # the misalignment is a random constant, like the IMU's


#: default of ``sensors.beacon.min_range_m`` (docs/models.md §3.6: where the update's linearisation holds)
MIN_RANGE_M = 10_000.0


@dataclass(frozen=True)
class Beacon:
    """Two-way range and range rate to a transponder at the pad."""
    enabled: bool = False
    period_s: float = 1.0
    elevation_mask_deg: float = 5.0        # no measurement while the vehicle is below this, seen from the pad
    min_range_m: float = MIN_RANGE_M       # the filter uses no fix while its predicted range is shorter (linearity)
    range_noise_m: float = 3.0             # 3σ (1σ 1 m)
    range_rate_noise_mps: float = 0.003    # 3σ (1σ 1 mm/s)
    range_bias_m: float = 3.0              # 3σ transponder-delay calibration residual
    range_rate_bias_mps: float = 0.003     # 3σ reference-oscillator offset
    tau_s: float = 1e8


@dataclass(frozen=True)
class Altimeter:
    """Laser altimeter: height above the reference sphere (planet.radius_m)."""
    enabled: bool = False
    period_s: float = 1.0
    max_range_m: float = 10000.0           # no return above this height
    noise_m: float = 1.5                   # 3σ (1σ 0.5 m)
    scale_factor_ppm: float = 3000.0       # 3σ (1σ 0.1 %)
    tau_s: float = 1e8


@dataclass(frozen=True)
class Sensors:
    star_tracker: StarTracker = StarTracker()
    beacon: Beacon = Beacon()
    altimeter: Altimeter = Altimeter()
    gate_sigma: float = 3.0                # residual gate: reject a measurement beyond this many σ of its prediction
    monte_carlo_filter: str = "own"        # Monte Carlo gains: "own" (each sample's P̂) or "nominal" (LinCov's)
    gate_recovery_after: int = 1           # after this many fixes in a row rejected (per component), use the next

    @property
    def enabled(self) -> tuple:
        """Names of the sensors switched on."""
        return tuple(n for n in ("star_tracker", "beacon", "altimeter") if getattr(self, n).enabled)


def first_problem(s: Sensors, dt_s: float) -> str | None:
    """The first invalid value of the section, as a one-line message naming its key (None: valid)."""
    if not s.gate_sigma > 0:
        return f"sensors.gate_sigma: must be positive, got {s.gate_sigma!r}"
    if s.monte_carlo_filter not in ("own", "nominal"):
        return f"sensors.monte_carlo_filter: expected \"own\" or \"nominal\", got {s.monte_carlo_filter!r}"
    if s.gate_recovery_after < 0:
        return f"sensors.gate_recovery_after: must be a whole number ≥ 0 (0: never), got {s.gate_recovery_after!r}"
    for name in ("star_tracker", "beacon", "altimeter"):
        sub = getattr(s, name)
        for f in fields(sub):
            key, v = f"sensors.{name}.{f.name}", getattr(sub, f.name)
            if isinstance(v, (bool, tuple, str)):
                continue
            strict = f.name.endswith("period_s") or f.name.endswith("tau_s") or f.name.startswith("max_")
            if not math.isfinite(v) or (v <= 0 if strict else v < 0):
                return f"{key}: must be {'positive' if strict else 'non-negative'}, got {v!r}"
        n = sub.period_s / dt_s
        if abs(n - round(n)) > 1e-9:
            return f"sensors.{name}.period_s: must be a whole number of sim.dt_s steps ({sub.period_s} / {dt_s})"
    b = s.star_tracker.boresight_b
    if math.hypot(*b) < 1e-9:
        return f"sensors.star_tracker.boresight_b: must be a non-zero direction, got {list(b)!r}"
    if not -90.0 < s.beacon.elevation_mask_deg < 90.0:
        return f"sensors.beacon.elevation_mask_deg: must be within [0, 90), got {s.beacon.elevation_mask_deg!r}"
    return None


def tracker_T_b2s(boresight_b) -> np.ndarray:
    """Nominal body-to-tracker transformation: tracker z along the boresight, tracker x the body axis
    least aligned with it (x, then z) made orthogonal, y = z × x.  The mounting both the truth and the
    flight software start from (the truth adds its misalignment)."""
    z = np.asarray(boresight_b, float) / np.linalg.norm(boresight_b)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = ref - (ref @ z) * z
    x /= np.linalg.norm(x)
    return np.vstack([x, np.cross(z, x), z])
