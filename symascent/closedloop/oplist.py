"""The record of a flight: its operations (steps, calls, jumps, events) and the state before each."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symascent.closedloop.flightplan import FlightPlan


@dataclass
class Op:
    """One operation of a flight: a (partial) step of a mode, or a discrete map."""
    kind: str           # "step", or the name of the map applied ("peg_init", "peg_update", "update_beacon", …)
    t: float            # start time
    h: float = 0.0      # step length (steps only)
    mode: str = ""      # guidance mode of a step
    k: int = 0          # index of the noise sample (the full step this op belongs to)
    role: str = "step"  # step | call (guidance) | jump (time-triggered) | event (state-triggered) | update
    transition: str = ""   # the transition of a jump/event op
    t_ref: str = ""     # a step starting at a transition time: that transition's name ("" = the step grid)
    end_ref: str = ""   # a step ending at a transition time: that transition's name
    sensor: str = ""    # an update op (role "update"): the aiding sensor
    valid: bool = True  # ... and whether it delivered a measurement on this flight
    used: bool = True   # ... and whether the filter's use condition let it in (False: the identity)


@dataclass
class Flight:
    """One recorded flight: the operations, the state before each (and after the last), event times."""
    ops: list
    z: np.ndarray                    # (len(ops)+1, n) states: z[j] before op j
    event_times: dict                # transition name -> time
    marks: dict                      # transition name -> index into z of the state right after it
    n_steps: int
    plan: FlightPlan | None = None
    wall_s: float = 0.0
    filter_cov: dict | None = None   # op index of each update → the nominal filter covariance P̂⁻ (aided)

    @property
    def t_end(self) -> float:
        return self.event_times[self.plan.end.name] if self.plan else self.event_times["meco"]

    @property
    def t_fc(self) -> float:
        return self.event_times["fine_count"]

    @property
    def t_meco(self) -> float:
        return self.event_times["meco"]

    @property
    def times(self) -> np.ndarray:
        return np.array([op.t for op in self.ops] + [self.t_end])

    def step_index(self) -> np.ndarray:
        """Indices into z of the states at step starts (one per op of kind 'step') plus the final one."""
        idx = [j for j, op in enumerate(self.ops) if op.kind == "step"]
        return np.array(idx + [len(self.ops)])

    def key_index(self) -> dict:
        """Key point name -> index into z (seed §7.1.3: the states right after their transitions)."""
        out = {}
        for name, ref in self.plan.key_points:
            out[name] = 0 if ref == "start" else (len(self.ops) if ref == "end" else self.marks[ref])
        return out

    def key_time(self, name: str) -> float:
        ref = dict(self.plan.key_points)[name]
        return 0.0 if ref == "start" else (self.t_end if ref == "end" else self.event_times[ref])

    @property
    def z_meco(self) -> np.ndarray:
        return self.z[-1]


class FlightFailed(RuntimeError):
    """A physical failure of a flight (named, with its time)."""
