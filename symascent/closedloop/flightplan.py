"""The flight plan: phases of a flight and the transitions between them (design note §7).

A **phase** is an interval in which one guidance mode runs (its step map ``step_<mode>``) and, optionally,
a guidance-call map at a fixed period.  A **transition** ends a phase:

* time-triggered, at an absolute time (``at_s``) or a delay after another transition (``after``,
  ``delay_s``);
* state-triggered, when a trigger function Ψ(z, t, p) of the whole state crosses zero from above.  Its
  crossing time is found exactly inside the step: from a closed-form ``crossing(z, p)`` when Ψ is affine
  in time with the state frozen (the fine count: t_go counts down between guidance calls), else by a
  bracketed secant search on the partial step.

Each transition has an optional **jump map** (z, t, k) → z applied at its instant.  Every map of a plan takes
the scenario's parameter vector ``k`` as its last input (:mod:`symascent.closedloop.parameters`: values
are inputs, so that kernels compile once per model structure); a map that needs no value ignores it.  In LinCov a
state-triggered transition is an *event*: the covariance is shaped at the nominal crossing with the AD
gradient of Ψ (seed §5.4, generalised to the whole state), clock-aligned (``align_clock``: post-event
dispersions at equal time since the event, seed §7.1.1) or at equal absolute time.

A **failure transition** (``failure`` set: the cause, e.g. "propellant depleted") is a terminal state-
triggered transition from any phase (``source="*"``): when its trigger crosses zero the flight ends
*failed* with the cause, the time and the phase (the nominal raises
:class:`~symascent.closedloop.flight.FlightFailed`, a Monte Carlo sample is marked failed).  It is not
an event of LinCov (it never fires on a flight that succeeds).  A trigger that is one state
component minus a level (``state_index``: Ψ = z[state_index] − params[0]) is checked on the numpy state
after every step, with no map call; the seed's burnout (Ψ = m − m_dry) is one.

A **measurement** (issue 12) is a periodic update of the navigation state by an aiding sensor: its map
``update_<sensor>(z, w, t, P, force)`` → (z⁺, accepted, valid, used, passed) reads the sensor (truth side,
with the noise of the step's sample and the sensor's own data-valid flag: geometry, e.g. the beacon's
elevation mask, decides whether there is a measurement) and applies the flight software's gated EKF update
with the filter covariance P̂⁻ given.  It is applied at the step starts every ``period_s`` (after the time-triggered
transitions, before the guidance call, which then sees the updated estimate) from lift-off to the end of
the flight, in every phase; each is an operation of the flight (role "update").  A measurement can
carry a **use condition** ``available(z, t, p, k)``, a margin of the flight software's own state (the
beacon: predicted range minus ``sensors.beacon.min_range_m``): where it is negative the filter does not
use the measurement (the state and P̂ unchanged), on the nominal (LinCov's update map is then the
identity) and in every Monte Carlo sample alike.  Its **gate recovery** ``recover_after`` (the
scenario's ``sensors.gate_recovery_after``) is flight-software memory the Walker keeps beside the state:
per residual component the count of delivered fixes rejected in a row; once it reaches ``recover_after``
the next delivered fix is used without the gate for that component (the map's ``force`` input) and the
count restarts (on the nominal nothing is rejected: force is zero).

Fine count and MECO are two declarations of :func:`ascent_plan`; adding an event is declaring one
more transition (see :meth:`FlightPlan.with_transition`).  All maps are CasADi Functions held by name
in :attr:`FlightPlan.maps`; every analysis (nominal, Monte Carlo, LinCov, budget, design
sensitivities) walks the plan through :mod:`symascent.closedloop.flight` and the operation list it
yields.  A plan can instead be *optimised* (:func:`symascent.design.multiphase.problem_from_plan`): its
phases then carry a continuous-time ``rates`` map, their ``propulsion`` and, when a state trigger ends
them, a ``max_duration_s`` (the Delta III benchmark, :func:`symascent.design.delta3.delta3_plan`).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca

from symascent.closedloop.assembly import STATE
from symascent.config.scenario import ConfigError

EPS_S = 1e-9     # time tolerance of the event logic (s)


@dataclass(frozen=True)
class Phase:
    """An interval of one guidance mode, with an optional periodic guidance call."""
    name: str
    mode: str                          # steps use the map ``step_<mode>``
    call: str | None = None            # guidance-call map name, applied at step starts every period
    call_period_s: float = 0.0         # call period (a whole number of steps); first call one period after entry
    # trajectory optimisation (design/multiphase.py); a phase with ``rates`` needs no step map
    rates: str | None = None           # continuous-time dynamics map (x, u, π) -> ẋ of this phase
    propulsion: tuple = ()             # π of ``rates``: this phase's own propulsion (e.g. thrust, mass flow)
    max_duration_s: float | None = None  # bound (and guess) of the duration when a state trigger ends the phase


@dataclass(frozen=True)
class Transition:
    """The end of phase ``source``: time- or state-triggered, with an optional jump map."""
    name: str
    source: str
    target: str | None                 # None: the end of the flight (a final partial step ends there)
    jump: str | None = None            # map (z, t, k) -> z at the transition instant
    at_s: float | None = None          # time-triggered at an absolute time ...
    after: str | None = None           # ... or ``delay_s`` after the transition named here
    delay_s: float = 0.0
    trigger: str | None = None         # state-triggered: Ψ(z, t, p, k) map name (fires when Ψ crosses 0 from above)
    crossing: str | None = None        # optional closed-form crossing time (z, p, k) -> t (Ψ affine in t, state frozen)
    params: tuple = ()                 # p of the trigger (e.g. the fine-count duration)
    align_clock: bool = False          # clock-aligned shaping (statistics at equal time since the event)
    failure: str | None = None         # a terminal failure with this cause (source "*": any phase)
    state_index: int | None = None     # Ψ = z[state_index] − params[0] (checked in numpy, no map call)

    @property
    def state_triggered(self) -> bool:
        return self.trigger is not None


@dataclass(frozen=True)
class Measurement:
    """A periodic measurement update by one aiding sensor."""
    name: str                          # the sensor, e.g. "star_tracker"
    map: str                           # update map (z, w, t, P, force) -> (z_next, accepted, valid, used, passed)
    period_s: float                    # a whole number of steps; the first one period after lift-off
    available: str | None = None       # use condition: map (z, t, p, k) -> margin; the update applies where ≥ 0
    params: tuple = ()                 # p of ``available`` (e.g. the beacon's minimum range)
    recover_after: int = 0             # gate recovery: force the next fix after this many rejections in a row
    size: int = 1                      # residual components (the force input's and the counters' size)


class LazyMaps(Mapping):
    """A plan's maps by name, some built on first use (``builders``: name → () → Function): a flight builds
    only the maps its analysis evaluates (the nominal-gain and per-sample-P̂ update maps of an aided plan
    are a second of graph building that LinCov never uses).  Membership and iteration do not build; plans
    derived by :meth:`merged` share the lazily built Functions (each is built once)."""

    def __init__(self, built: Mapping, builders: Mapping | None = None, _shared: tuple | None = None):
        self._built = dict(built)
        self._builders, self._cache = _shared if _shared is not None else (dict(builders or {}), {})

    def __getitem__(self, name):
        if name in self._built:
            return self._built[name]
        if name not in self._cache:
            self._cache[name] = self._builders[name]()      # KeyError for an unknown name, as a dict
        return self._cache[name]

    def __contains__(self, name) -> bool:
        return name in self._built or name in self._builders

    def __iter__(self):
        yield from list(self._built)
        yield from [k for k in list(self._builders) if k not in self._built]

    def __len__(self) -> int:
        return len(set(self._built) | set(self._builders))

    def merged(self, more: Mapping | None) -> "LazyMaps":
        """These maps with ``more`` added (replacing same names); the unbuilt ones stay unbuilt, shared."""
        return LazyMaps(self._built | dict(more or {}), _shared=(self._builders, self._cache))


@dataclass(frozen=True)
class FlightPlan:
    """Phases, transitions and the named maps they use.  Constructing stores; :mod:`flight` walks it."""
    phases: tuple
    transitions: tuple
    maps: Mapping = field(compare=False)       # name -> ca.Function (a dict, or LazyMaps)
    key_points: tuple = ()                     # (key-point name, transition name | "start" | "end")
    dt_s: float = 0.1
    t_max_s: float = 600.0
    max_body_rate_dps: float = 60.0            # attitude diverged beyond this true body rate (|ω_b|)
    closed_loop: bool = False                  # the closed-loop state layout: the Walker's failure monitor applies
    measurements: tuple = ()                   # Measurement declarations (aided navigation)

    def __post_init__(self):
        names = {p.name for p in self.phases}
        known = {t.name for t in self.transitions}
        for tr in self.transitions:
            if tr.failure is not None:
                if not tr.state_triggered or tr.target is not None:
                    raise ConfigError(f"flight plan: failure transition '{tr.name}' must be state-triggered and "
                                      "terminal (target None)")
                if tr.source != "*" and tr.source not in names:
                    raise ConfigError(f"flight plan: transition '{tr.name}' leaves unknown phase '{tr.source}'")
                if tr.trigger is not None and tr.trigger not in self.maps:
                    raise ConfigError(f"flight plan: transition '{tr.name}' uses unknown map '{tr.trigger}'")
                continue
            if tr.source not in names:
                raise ConfigError(f"flight plan: transition '{tr.name}' leaves unknown phase '{tr.source}'")
            if tr.target is not None and tr.target not in names:
                raise ConfigError(f"flight plan: transition '{tr.name}' enters unknown phase '{tr.target}'")
            timed = tr.at_s is not None or tr.after is not None
            if timed == tr.state_triggered:
                raise ConfigError(f"flight plan: transition '{tr.name}' needs exactly one of a time (at_s/after) "
                                  "or a trigger")
            if tr.after is not None and tr.after not in known:
                raise ConfigError(f"flight plan: transition '{tr.name}' follows unknown transition '{tr.after}'")
            if tr.after is not None:
                ref = self.transition(tr.after)
                if ref.state_triggered and not ref.align_clock:
                    raise ConfigError(f"flight plan: transition '{tr.name}' is timed after '{tr.after}', a state-"
                                      "triggered event without a clock-aligned shaping (its time would be random)")
            for m in (tr.jump, tr.trigger, tr.crossing):
                if m is not None and m not in self.maps:
                    raise ConfigError(f"flight plan: transition '{tr.name}' uses unknown map '{m}'")
        self._check_arity()
        for me in self.measurements:
            for m in (me.map, me.available):
                if m is not None and m not in self.maps:
                    raise ConfigError(f"flight plan: measurement '{me.name}' uses unknown map '{m}'")
            n = me.period_s / self.dt_s
            if not me.period_s > 0 or abs(n - round(n)) > 1e-9:
                raise ConfigError(f"flight plan: measurement '{me.name}' period {me.period_s} s is not a whole "
                                  f"number of {self.dt_s} s steps")
        for ph in self.phases:
            if "step_" + ph.mode not in self.maps and ph.rates is None:
                raise ConfigError(f"flight plan: phase '{ph.name}' has no step map 'step_{ph.mode}'")
            if ph.rates is not None and ph.rates not in self.maps:
                raise ConfigError(f"flight plan: phase '{ph.name}' has unknown rates map '{ph.rates}'")
            if ph.call is not None and ph.call not in self.maps:
                raise ConfigError(f"flight plan: phase '{ph.name}' calls unknown map '{ph.call}'")

    def _check_arity(self):
        """Every map takes the parameter vector k last: jumps and calls (z, t, k), triggers (z, t, p, k),
        crossings (z, p, k), and on the closed-loop layout the steps (z, w, t, h, d, k)."""
        want = {}
        for tr in self.transitions:
            want.update({tr.jump: 3, tr.trigger: 4, tr.crossing: 3})
        want.update({ph.call: 3 for ph in self.phases})
        want.update({me.available: 4 for me in self.measurements})
        if self.closed_loop:
            want.update({"step_" + ph.mode: 6 for ph in self.phases})
        for name, n in want.items():
            f = self.maps.get(name) if name is not None else None
            if f is not None and f.n_in() != n:
                raise ConfigError(f"flight plan: map '{name}' takes {f.n_in()} inputs, expected {n} "
                                  "(the parameter vector k is the last input of every map)")

    # -- queries ------------------------------------------------------------------------------------
    def phase(self, name: str) -> Phase:
        return next(p for p in self.phases if p.name == name)

    def phase_index(self, name: str) -> int:
        return next(i for i, p in enumerate(self.phases) if p.name == name)

    def transition(self, name: str) -> Transition:
        return next(t for t in self.transitions if t.name == name)

    def leaving(self, phase: str) -> list:
        """The (non-failure) transitions that end phase ``phase``."""
        return [t for t in self.transitions if t.source == phase and t.failure is None]

    @property
    def end(self) -> Transition:
        """The transition that ends the flight successfully (its target is None)."""
        return next(t for t in self.transitions if t.target is None and t.failure is None)

    @property
    def failures(self) -> list:
        """The failure transitions (a flight crossing one of their triggers ends failed)."""
        return [t for t in self.transitions if t.failure is not None]

    def failures_of(self, phase: str) -> list:
        return [t for t in self.failures if t.source in ("*", phase)]

    @property
    def events(self) -> list:
        """The state-triggered transitions of a successful flight (LinCov shapes the covariance at each)."""
        return [t for t in self.transitions if t.state_triggered and t.failure is None]

    @property
    def aligned_event(self) -> Transition | None:
        """The last clock-aligned event (Monte Carlo statistics after it are aligned to each sample's own
        crossing time, seed §7.1.1)."""
        al = [t for t in self.events if t.align_clock]
        return al[-1] if al else None

    def call_steps(self, phase: Phase) -> int:
        return int(round(phase.call_period_s / self.dt_s))

    def measurement_steps(self, me: Measurement) -> int:
        return int(round(me.period_s / self.dt_s))

    def replace_transition(self, name: str, **changes) -> "FlightPlan":
        """The same plan with fields of one transition changed (values only: the maps stay)."""
        trans = tuple(dataclasses.replace(t, **changes) if t.name == name else t for t in self.transitions)
        return dataclasses.replace(self, transitions=trans)

    # -- declaring more ---------------------------------------------------------------------------
    def with_transition(self, tr: Transition, maps: dict | None = None, *, split: Phase | None = None) -> "FlightPlan":
        """A plan with one more transition.  With ``split``, the transition ends ``tr.source`` and enters a
        new phase ``split`` that inherits every transition leaving the source (so the rest of the flight is
        unchanged, e.g. a jettison inside powered flight)."""
        maps = (self.maps.merged(maps) if isinstance(self.maps, LazyMaps) else dict(self.maps) | dict(maps or {}))
        phases, trans = list(self.phases), list(self.transitions)
        if split is not None:
            phases.insert(self.phase_index(tr.source) + 1, split)
            trans = [dataclasses.replace(t, source=split.name) if t.source == tr.source else t for t in trans]
        return dataclasses.replace(self, phases=tuple(phases), transitions=tuple(trans + [tr]), maps=maps)


def ascent_plan(cl) -> FlightPlan:
    """The seed's flight (§6.2): vertical rise, pitch-over, PEG (engaged by a cold start, then one call
    every guidance period), fine count when t_go reaches t_fc (state-triggered, clock-aligned), MECO t_fc
    later (time-triggered after the fine count, a final partial step); burnout (the truth mass reaching
    the dry mass, Ψ = m − m_dry) from any phase is a failure."""
    sc = cl.scenario
    p, g = sc.profile, sc.guidance
    maps = {"step_" + m: cl.step_function(m) for m in ("vr", "po", "peg", "fc")}
    maps.update({k: cl.events[k] for k in ("peg_init", "peg_update", "fc_event")})
    maps["psi_fc"] = cl.events["psi"]
    maps["crossing_fc"] = cl.events["crossing_fc"]
    phases = (Phase("vertical_rise", "vr"), Phase("pitch_over", "po"),
              Phase("peg", "peg", call="peg_update", call_period_s=g.period_s), Phase("fine_count", "fc"))
    trans = (Transition("pitch_over", "vertical_rise", "pitch_over", at_s=p.vertical_rise_s),
             Transition("peg_engage", "pitch_over", "peg", jump="peg_init", at_s=p.peg_start_s),
             Transition("fine_count", "peg", "fine_count", jump="fc_event", trigger="psi_fc", crossing="crossing_fc",
                        params=(p.fine_count_s,), align_clock=True),
             Transition("meco", "fine_count", None, after="fine_count", delay_s=p.fine_count_s),
             Transition("depletion", "*", None, trigger="psi_depleted", params=(sc.vehicle.dry_mass_kg,),
                        state_index=STATE.slice("m").start, failure="propellant depleted"))
    im = STATE.slice("m").start
    maps["psi_depleted"] = cl.graph("psi_depleted", lambda: trigger_function(
        "psi_depleted", ca.SX.sym("z", STATE.n), ca.SX.sym("t"), lambda z, t, p_: z[im] - p_[0], cl.k_sym))
    kp = (("t0", "start"), ("t_po", "pitch_over"), ("t_peg", "peg_engage"), ("t_fc", "fine_count"), ("t_meco", "meco"))
    use = {"beacon": ("use_beacon", (sc.sensors.beacon.min_range_m,))}       # the filter's use conditions
    meas = tuple(Measurement(s, "update_" + s, getattr(sc.sensors, s).period_s, *use.get(s, (None, ())),
                             recover_after=sc.sensors.gate_recovery_after,
                             size=cl.update_function(s).size1_in(4))
                 for s in sc.sensors.enabled)
    maps.update({me.map: cl.update_function(me.name) for me in meas})
    maps.update({me.available: cl.use_function(me.name) for me in meas if me.available is not None})
    # built when a Monte Carlo asks for them: P̂⁺ (per-sample EKF) and the update with LinCov's gains
    lazy = {"filter_" + me.map: (lambda s=me.name: cl.filter_update_function(s)) for me in meas}
    lazy.update({"nominal_gain_" + me.map: (lambda s=me.name: cl.nominal_gain_update_function(s)) for me in meas})
    return FlightPlan(phases, trans, LazyMaps(maps, lazy), kp, sc.sim.dt_s, sc.sim.t_max_s, sc.sim.max_body_rate_dps,
                      closed_loop=True, measurements=meas)


def trigger_function(name: str, z: ca.SX, t: ca.SX, expr, k: ca.SX, n_params: int = 1) -> ca.Function:
    """A trigger Ψ(z, t, p, k) Function from an expression builder ``expr(z, t, p)`` (``k``: the closed loop's
    parameter symbol, :attr:`ClosedLoop.k_sym`, which the expression may use)."""
    p = ca.SX.sym("p", n_params)
    return ca.Function(name, [z, t, p, k], [expr(z, t, p)], ["z", "t", "p", "k"], ["psi"])


def jump_function(name: str, z: ca.SX, t: ca.SX, expr, k: ca.SX) -> ca.Function:
    """A jump map (z, t, k) → z⁺ Function from an expression builder ``expr(z, t)``."""
    return ca.Function(name, [z, t, k], [expr(z, t)], ["z", "t", "k"], ["z_next"])
