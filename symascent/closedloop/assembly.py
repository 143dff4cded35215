"""The closed-loop assembly: one discrete-time step map z_{k+1} = Φ(z_k, w_k, t_k, h; mode, d).

This is the only module that sees both the plant (:mod:`symascent.truth`) and the flight software
(:mod:`symascent.fsw`).  They meet here through IMU measurements and ACS commands.  The map is built
once as CasADi SX expressions over a named :class:`~symascent.layout.Layout`:

* ``step_<mode>(z, w, t, h, d)`` for mode ∈ {vr, po, peg, fc}: the flight software computes its
  commands at t from its navigation state and memory (zero-order hold over the step), then truth and
  navigation are integrated together with RK4 over [t, t+h] (the continuous IMU measurements of the
  truth drive the navigation equations at every RK stage), and the Gauss–Markov error parameters take
  their exact discrete step.  ``h`` may be shorter than ``dt`` (the partial steps of the events).
* ``peg_init(z, t)``: PEG engagement (cold start + frozen-state passes).
* ``peg_update(z, t)``: one guidance call (v_go −= sensed Δv, one pass).
* ``fc_event(z, t)``: the fine-count event: hold the attitude command of that instant.
* ``psi(z, t, p)``: the fine-count trigger function Ψ = t_go(t) − p, p = t_fc (PEG memory only).

The white-noise input w = (η_gyro, η_acc, w_thr, w_acs, then one driver per error parameter) is held
over a step; η ~ N(0, S/dt) for white noise of PSD S and the Gauss–Markov drivers ~ N(0, σ²(1−e^{−2dt/τ})).
The map itself never contains an error level (σ), so LinCov's A, B do not depend on it.

The design vector d = (ω_acs, ζ_acs) enters as an input so that its derivatives are available.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from symascent.closedloop.parameters import Bundles, param_layout, param_values, symbolic_bundle
from symascent.config.geometry import geometry
from symascent.config.scenario import Scenario
from symascent.config.sensors import tracker_T_b2s
from symascent.fsw import control, guidance, navigation, peg
from symascent.fsw.aiding import aiding_params, use_margin
from symascent.fsw.aiding import residual as fsw_residual
from symascent.fsw.errormodel import AIDING_MODELED, AIDING_MODELED_SIZES, NAV_MODELED
from symascent.fsw.filtercov import AIDED_FILTER, measurement_function, nominal_gain_update_function, update_function
from symascent.fsw.params import fsw_params
from symascent.math import quaternion as qt
from symascent.math import smath as sm
from symascent.math.layout import Block, Layout
from symascent.truth import environment
from symascent.truth import models as plant
from symascent.truth import sensors as sensor_models
from symascent.truth.errors import (
    ERROR_SIZES,
    MEASUREMENT_NOISE_SIZES,
    NOISE_SIZES,
    SENSOR_ERROR_SIZES,
    error_states,
    sensor_error_states,
)

MODES = ("vr", "po", "peg", "fc")
SENSORS = ("star_tracker", "beacon", "altimeter")
DESIGN = ("omega_acs_radps", "zeta_acs")

TRUTH_BLOCKS = [Block("r_i", 3, doc="inertial position, m"), Block("v_i", 3, doc="inertial velocity, m/s"),
                Block("q_ib", 4, "quat", "inertial-to-body attitude"),
                Block("omega_b", 3, doc="body angular velocity wrt inertial, body axes, rad/s"),
                Block("m", 1, doc="wet mass, kg")] + [
                Block(n, s, doc="error parameter (Gauss-Markov)") for n, s in ERROR_SIZES.items()]
NAV_BLOCKS = [Block("rh_i", 3, doc="navigated inertial position, m"),
              Block("vh_i", 3, doc="navigated inertial velocity, m/s"),
              Block("qh_ib", 4, "quat", "navigated attitude")] + [
              Block("h_" + n, ERROR_SIZES[n], doc="filter estimate of " + n) for n in NAV_MODELED]
MEM_BLOCKS = [Block("dv_i", 3, doc="sensed thrust Δv since the last PEG call, inertial, m/s"),
              Block("vgo_i", 3, doc="PEG velocity-to-be-gained, m/s"),
              Block("rd_i", 3, doc="PEG desired cutoff position, m"),
              Block("rbias_i", 3, doc="PEG position bias, m"),
              Block("rgrav_i", 3, doc="PEG gravity position integral, m"),
              Block("tgo_prev", 1, doc="PEG t_go of the last pass (not decremented), s"),
              Block("lam_i", 3, doc="PEG reference thrust direction λ"),
              Block("lamdot_i", 3, doc="PEG turning rate λ̇, 1/s"),
              Block("t_lam", 1, doc="PEG reference time t_λ, s"),
              Block("t_call", 1, doc="time of the last PEG call, s"),
              Block("tgo_call", 1, doc="t_go computed at the last PEG call, s"),
              Block("qhold_ib", 4, "quat", "attitude command held in fine count")]

# the aiding sensors (issue 12), last so that every other block keeps its index: their truth error
# parameters, then the filter's estimates of them (identically zero while no sensor is installed)
AID_BLOCKS = [Block(n, s, doc="aiding-sensor error (Gauss-Markov)") for n, s in SENSOR_ERROR_SIZES.items()] + [
              Block("h_" + n, AIDING_MODELED_SIZES[n], doc="filter estimate of " + n) for n in AIDING_MODELED]

STATE = Layout(TRUTH_BLOCKS + NAV_BLOCKS + MEM_BLOCKS + AID_BLOCKS)
NOISE = Layout([Block(n, s) for n, s in NOISE_SIZES.items()] + [Block("xi_" + n, s) for n, s in ERROR_SIZES.items()] +
               [Block(n, s) for n, s in MEASUREMENT_NOISE_SIZES.items()] +
               [Block("xi_" + n, s) for n, s in SENSOR_ERROR_SIZES.items()])
TRUTH = [b.name for b in TRUTH_BLOCKS]
NAV = [b.name for b in NAV_BLOCKS]
MEM = [b.name for b in MEM_BLOCKS]
AID = [b.name for b in AID_BLOCKS]
#: each aiding sensor's truth error blocks (its filter estimates are ``h_`` + these)
SENSOR_BLOCKS = {"star_tracker": ("st_bias", "st_misalign"), "beacon": ("bcn_range_bias", "bcn_rate_bias"),
                 "altimeter": ("alt_sf",)}
#: initial-uncertainty sources (design note §3), in order (the aiding sensors' last)
SOURCES = Layout([Block("dr_ned", 3), Block("er_ned", 3), Block("dth_b", 3), Block("eth_b", 3),
                  Block("dm", 1)] + [Block("p_" + n, s) for n, s in ERROR_SIZES.items()] +
                 [Block("p_" + n, s) for n, s in SENSOR_ERROR_SIZES.items()])
#: the noise and source blocks of the aiding sensors (the Monte Carlo draws them from a second stream per sample)
AID_NOISE = [n for n in NOISE.names if n in MEASUREMENT_NOISE_SIZES or n[3:] in SENSOR_ERROR_SIZES]
AID_SOURCES = ["p_" + n for n in SENSOR_ERROR_SIZES]

_ODE = Layout([Block("r_i", 3), Block("v_i", 3), Block("q_ib", 4), Block("omega_b", 3), Block("m", 1),
               Block("rh_i", 3), Block("vh_i", 3), Block("qh_ib", 4), Block("dv_i", 3)])


class _PerSensor(dict):
    """Sensor name → a Function of that sensor, built on first lookup (``build(name)``): a plan builds the
    graphs of the sensors it flies only.  A name that is not a sensor is a KeyError, as in a dict."""

    def __init__(self, build):
        super().__init__()
        self._build = build

    def __missing__(self, name):
        if name not in SENSORS:
            raise KeyError(name)
        value = self[name] = self._build(name)
        return value


@dataclass(frozen=True)
class ClosedLoop:
    """Symbolic closed-loop model of one scenario.  Construction stores; properties build lazily."""
    scenario: Scenario

    @cached_property
    def pp(self):
        return plant.plant_params(self.scenario)

    @cached_property
    def fp(self):
        return fsw_params(self.scenario)

    @cached_property
    def taus(self) -> dict:
        sc = self.scenario
        return {e.name: np.full(e.size, e.tau_s) for e in error_states(sc) + sensor_error_states(sc)}

    @cached_property
    def ap(self):
        """The flight software's aiding-sensor data (:func:`symascent.fsw.aiding.aiding_params`)."""
        return aiding_params(self.scenario)

    @property
    def dt(self) -> float:
        return self.scenario.sim.dt_s

    @cached_property
    def bundles(self) -> Bundles:
        """The numeric parameter bundles of the scenario (plant, flight software, geometry, τ, dt)."""
        return Bundles(self.pp, self.fp, geometry(self.scenario), self.taus, self.dt)

    @cached_property
    def params(self) -> Layout:
        """Layout of the parameter input ``k`` of every map (:mod:`symascent.closedloop.parameters`)."""
        return param_layout(self.bundles)

    @cached_property
    def k(self) -> np.ndarray:
        """The scenario's values: the numeric parameter input of every map."""
        return param_values(self.bundles)

    @cached_property
    def sym(self) -> Bundles:
        """The bundles the expressions read: symbolic, components of the input ``k`` (so that the graphs,
        hence the compiled kernels, depend on the model structure only)."""
        return symbolic_bundle(self.bundles, self._sym["k"])

    def design0(self) -> np.ndarray:
        c = self.scenario.control
        return np.array([c.natural_freq_radps, c.damping])

    # ---------------------------------------------------------------------------------------------
    # pieces of the map (symbolic or numeric; pure functions of their inputs)

    def _measure(self, x, z, eta_acc, eta_gyro, a_ng_b):
        acc = plant.imu_measure(a_ng_b, z["acc_sf"], z["acc_nonortho"], z["acc_ortho"], z["acc_bias"], eta_acc)
        gyr = plant.imu_measure(x["omega_b"], z["gyro_sf"], z["gyro_nonortho"], z["gyro_ortho"], z["gyro_bias"],
                                eta_gyro)
        return acc, gyr

    def _compensate(self, z, acc, gyr):
        a = navigation.compensate(acc, z["h_acc_sf"], z["h_acc_nonortho"], z["h_acc_ortho"], z["h_acc_bias"])
        w = navigation.compensate(gyr, z["h_gyro_sf"], z["h_gyro_nonortho"], z["h_gyro_ortho"], z["h_gyro_bias"])
        return a, w

    def _thrust_and_slosh(self, z, wn, t):
        """Applied thrust force (3.19) and translational slosh acceleration (3.10), body axes."""
        f_b = plant.thrust_force(z["thr_sf"], z["thr_ma"], z["thr_bias"], wn["w_thr"], self.sym.pp)
        return f_b, plant.slosh(t, z["slosh_c1"], z["slosh_c2"], self.sym.pp.slosh_freq_radps)

    def _rates(self, X, t, z, wn, m_cmd):
        """Joint truth + navigation derivatives over one step (commands and parameters held)."""
        x = _ODE.unpack(X)
        pp = self.sym.pp
        f_b, a_d = self._thrust_and_slosh(z, wn, t)
        al_d = plant.slosh(t, z["slosh_d1"], z["slosh_d2"], pp.slosh_freq_radps)
        m_b = plant.acs_moment(m_cmd, z["acs_sf"], z["acs_ma"], z["acs_bias"], wn["w_acs"])
        spec = environment.gravity_spec(self.scenario.planet)           # the model word: structure
        g_i = environment.acceleration(x["r_i"], pp.mu_m3ps2, environment.GravitySpec(spec.model, pp.j2, pp.radius_m))
        rd, vd, qd, wd, md, a_ng_b = plant.rigid_body_rates(
            x["r_i"], x["v_i"], x["q_ib"], x["omega_b"], x["m"], f_b, m_b, a_d, al_d, pp, g_i=g_i)
        acc, gyr = self._measure(x, z, wn["eta_acc"], wn["eta_gyro"], a_ng_b)
        a_hat, w_hat = self._compensate(z, acc, gyr)
        rhd, vhd, qhd, dvd = navigation.nav_rates(x["rh_i"], x["vh_i"], x["qh_ib"], a_hat, w_hat, self.sym.fp.mu_m3ps2)
        return sm.vec(rd, vd, qd, wd, md, rhd, vhd, qhd, dvd)

    def command(self, z: dict, t, mode: str):
        """Guidance attitude and rate commands of a mode (flight software only)."""
        fp = self.sym.fp
        if mode == "vr":
            return guidance.vertical_rise_command(t, fp)
        if mode == "po":
            return guidance.pitchover_command(t, fp)
        if mode == "peg":
            return guidance.peg_command(z["lam_i"], z["lamdot_i"], z["t_lam"], t, z["rh_i"])
        if mode == "fc":
            return z["qhold_ib"], 0 * z["lam_i"]
        raise ValueError(f"mode: unknown guidance mode '{mode}' (known: {', '.join(MODES)})")

    def acs_command(self, z: dict, wn: dict, t, mode: str, d):
        """ACS moment command at t from navigation, the gyro measurement at t, and guidance."""
        q_c, w_c = self.command(z, t, mode)
        _, gyr = self._measure(z, z, 0 * z["r_i"], wn["eta_gyro"], 0 * z["r_i"])
        w_hat = navigation.compensate(gyr, z["h_gyro_sf"], z["h_gyro_nonortho"], z["h_gyro_ortho"], z["h_gyro_bias"])
        return control.acs_command(q_c, w_c, z["qh_ib"], w_hat, t, z["h_acs_sf"], z["h_acs_ma"],
                                   z["h_acs_bias"], d[0], d[1], self.sym.fp)

    def step_expr(self, zv, wv, t, h, d, mode: str):
        """Expression of the step map of one mode."""
        z = STATE.unpack(zv)
        wn = NOISE.unpack(wv)
        m_cmd = self.acs_command(z, wn, t, mode, d)
        X = sm.vec(*[z[b.name] for b in _ODE.blocks])
        Xn = _ODE.unpack(sm.rk4(lambda X_, t_: self._rates(X_, t_, z, wn, m_cmd), X, t, h))
        Xn["q_ib"] = qt.qnormalize(Xn["q_ib"])
        Xn["qh_ib"] = qt.qnormalize(Xn["qh_ib"])
        out = dict(z)
        out.update(Xn)
        for n in ERROR_SIZES:
            out[n] = plant.gauss_markov_step(z[n], wn["xi_" + n], h, self.sym.dt, self.sym.taus[n])
        for n in NAV_MODELED:
            out["h_" + n] = sm.exp(-h / self.sym.taus[n]) * z["h_" + n]
        for n in SENSOR_ERROR_SIZES:
            out[n] = plant.gauss_markov_step(z[n], wn["xi_" + n], h, self.sym.dt, self.sym.taus[n])
        for n in AIDING_MODELED:        # the filter's τ of the aiding errors: the same keys as the truth's
            out["h_" + n] = sm.exp(-h / self.sym.taus[n]) * z["h_" + n]
        return STATE.pack(out)

    def measurement(self, z: dict, wn: dict, t, sensor: str):
        """What an aiding sensor reports at t (truth side): the measurement ỹ and its data-valid flag."""
        sc, radius = self.scenario.sensors, self.scenario.planet.radius_m
        if sensor == "star_tracker":
            q_bs = qt.dcm_to_q(tracker_T_b2s(sc.star_tracker.boresight_b))
            y = sensor_models.star_tracker_measure(z["q_ib"], q_bs, z["st_bias"], z["st_misalign"], wn["nu_st"])
            return y, sensor_models.star_tracker_available(z["omega_b"], np.radians(sc.star_tracker.max_rate_dps))
        if sensor == "beacon":
            g = self.sym.geom
            r_pad, v_pad = sensor_models.pad_state_i(g.r0_i, g.omega_p_i, t)
            y = sensor_models.beacon_measure(z["r_i"], z["v_i"], r_pad, v_pad, z["bcn_range_bias"],
                                             z["bcn_rate_bias"], wn["nu_bcn"])
            return y, sensor_models.beacon_available(z["r_i"], r_pad, np.radians(sc.beacon.elevation_mask_deg))
        if sensor == "altimeter":
            y = sensor_models.altimeter_measure(z["r_i"], radius, z["alt_sf"], wn["nu_alt"])
            return y, sensor_models.altimeter_available(z["r_i"], radius, sc.altimeter.max_range_m)
        raise ValueError(f"sensors: unknown sensor '{sensor}' (known: {', '.join(SENSORS)})")

    def update_expr(self, zv, wv, t, P, sensor: str, force):
        """A measurement update of the navigation state (issue 12): the truth's sensor reading, then the
        flight software's gated EKF update (:func:`symascent.fsw.filtercov.update_function`) with the filter
        covariance P̂⁻ given (an input: the nominal's for LinCov, the sample's own in the Monte Carlo) and the
        gate-recovery rule's ``force`` (per residual component; zero on the nominal).
        Returns (z⁺, accepted, P̂⁺, valid, used, passed); the truth and the memory are unchanged."""
        z = STATE.unpack(zv)
        y, valid = self.measurement(z, NOISE.unpack(wv), t, sensor)
        x = filter_state(z)
        x_plus, P_plus, accepted, _, _, used, passed = self._updates_fsw[sensor](x, P, y, valid, t, force)
        return STATE.pack(with_filter_state(z, x_plus)), accepted, ca.densify(P_plus), valid, used, passed

    def nominal_gain_update_function(self, sensor: str) -> ca.Function:
        """``nominal_gain_update_<sensor>``: (z, w, t, P, H, force, k) → (z_next, accepted, valid, used, passed),
        the same update with the gain (and the gate's S) of the nominal's P̂⁻ and measurement Jacobian H
        (:func:`symascent.fsw.filtercov.nominal_gain_update_function`): the Monte Carlo's nominal gains."""
        memo = self.__dict__.setdefault("_gain_maps", {})

        def build():
            S = self._sym
            P = ca.SX.sym("P", AIDED_FILTER.nt, AIDED_FILTER.nt)
            H = ca.SX.sym("H", self._meas_jac[sensor].size1_out(1), AIDED_FILTER.nt)
            f = ca.SX.sym("force", self._meas_jac[sensor].size1_out(1))
            z = STATE.unpack(S["z"])
            y, valid = self.measurement(z, NOISE.unpack(S["w"]), S["t"], sensor)
            x_plus, acc, used, passed = nominal_gain_update_function(sensor, self.ap)(filter_state(z), P, H, y,
                                                                                      valid, S["t"], f)
            return ca.Function(f"nominal_gain_update_{sensor}", [S["z"], S["w"], S["t"], P, H, f, S["k"]],
                               [STATE.pack(with_filter_state(z, x_plus)), acc, valid, used, passed],
                               ["z", "w", "t", "P", "H", "force", "k"],
                               ["z_next", "accepted", "valid", "used", "passed"])
        if sensor not in memo:
            memo[sensor] = self.graph(f"nominal_gain_update_{sensor}", build)
        return memo[sensor]

    def residual_function(self, sensor: str) -> ca.Function:
        """``residual_<sensor>``: (z, w, t, k) → (r, valid, H): the filter's residual ỹ ⊖ ŷ(x̂) of the sensor's
        reading, the sensor's data-valid flag and H at the estimate (diagnostics and figures; the update maps
        compute the same residual inside)."""
        memo = self.__dict__.setdefault("_res_maps", {})
        if sensor not in memo:
            S = self._sym
            z = STATE.unpack(S["z"])
            y, valid = self.measurement(z, NOISE.unpack(S["w"]), S["t"], sensor)
            y_pred, H = self._meas_jac[sensor](filter_state(z), S["t"])
            memo[sensor] = ca.Function(f"residual_{sensor}", [S["z"], S["w"], S["t"], S["k"]],
                                       [fsw_residual(sensor, y, y_pred), valid, H], ["z", "w", "t", "k"],
                                       ["r", "valid", "H"])
        return memo[sensor]

    def measurement_jacobians(self, Z: np.ndarray, ts, sensor: str) -> np.ndarray:
        """H (N, m, n) of a sensor at the navigated states of the numeric states Z (N, n) at times ts: one
        mapped evaluation (the same Function per column, so the same numbers as one call each)."""
        f = self._meas_jac[sensor]
        X = np.array([np.asarray(filter_state(STATE.unpack(z)), float).ravel() for z in Z]).T
        N = X.shape[1]
        H = np.asarray(f.map(N)(X, np.asarray(ts, float).reshape(1, N))[1])       # m × (N n), blocks by column
        m, n = f.size_out(1)
        return H.reshape(m, N, n).transpose(1, 0, 2)

    @cached_property
    def _meas_jac(self) -> "_PerSensor":
        return _PerSensor(lambda s: self.graph(f"measurement_{s}", lambda: measurement_function(s, self.ap)))

    def use_function(self, sensor: str) -> ca.Function:
        """``use_<sensor>``: (z, t, p, k) → margin, the flight software's condition for using the sensor's
        measurement (:func:`symascent.fsw.aiding.use_margin`, from the navigated state: ≥ 0, use it)."""
        memo = self.__dict__.setdefault("_use_maps", {})
        def build():
            S = self._sym
            z, p = STATE.unpack(S["z"]), ca.SX.sym("p", 1)
            m = use_margin(sensor, {"r_i": z["rh_i"], "v_i": z["vh_i"]}, S["t"], self.ap, p)
            return ca.Function(f"use_{sensor}", [S["z"], S["t"], p, S["k"]], [m], ["z", "t", "p", "k"], ["margin"])
        if sensor not in memo:
            memo[sensor] = self.graph(f"use_{sensor}", build)
        return memo[sensor]

    def residual_expr(self, zv, wv, t, sensor: str):
        """(r, valid, x̂) of a measurement: the residual ỹ ⊖ ŷ(x̂) the update of :meth:`update_expr` corrects
        with (its correction is x̂ ⊕ K r), the sensor's data-valid flag and the filter state x̂."""
        z = STATE.unpack(zv)
        y, valid = self.measurement(z, NOISE.unpack(wv), t, sensor)
        x = filter_state(z)
        y_pred, _ = measurement_function(sensor, self.ap)(x, t)
        return fsw_residual(sensor, y, y_pred), valid, x

    @cached_property
    def _updates_fsw(self) -> "_PerSensor":
        return _PerSensor(lambda s: update_function(s, self.ap))

    def _peg_outputs(self, z: dict, mem: peg.PegMemory, out, t):
        lam, ldot, K, T = out
        z = dict(z)
        z.update(vgo_i=mem.vgo_i, rd_i=mem.rd_i, rbias_i=mem.rbias_i, rgrav_i=mem.rgrav_i,
                 tgo_prev=mem.tgo_prev, lam_i=lam, lamdot_i=ldot, t_lam=t + K, t_call=t + 0 * K,
                 tgo_call=T, dv_i=0 * z["dv_i"])
        return STATE.pack(z)

    def peg_init_expr(self, zv, t):
        z = STATE.unpack(zv)
        m = peg.onboard_mass(t, self.sym.fp)
        mem, out = peg.cold_start(z["rh_i"], z["vh_i"], m, self.sym.fp)
        return self._peg_outputs(z, mem, out, t)

    def peg_update_expr(self, zv, t):
        z = STATE.unpack(zv)
        m = peg.onboard_mass(t, self.sym.fp)
        mem = peg.PegMemory(z["vgo_i"] - z["dv_i"], z["rd_i"], z["rbias_i"], z["rgrav_i"], z["tgo_prev"])
        mem, out = peg.peg_pass(z["rh_i"], z["vh_i"], m, mem, self.sym.fp)
        return self._peg_outputs(z, mem, out, t)

    def fc_event_expr(self, zv, t):
        z = STATE.unpack(zv)
        q_c, _ = self.command(z, t, "peg")
        z = dict(z)
        z["qhold_ib"] = qt.qalign(q_c, z["qh_ib"])
        return STATE.pack(z)

    def psi_expr(self, zv, t, t_fc):
        """Fine-count trigger Ψ = t_go(t) − t_fc (PEG memory only; t_go counts down between calls)."""
        z = STATE.unpack(zv)
        return z["tgo_call"] - (t - z["t_call"]) - t_fc

    def crossing_fc_expr(self, zv, t_fc):
        """The exact zero of Ψ in time with the memory frozen: t_call + t_go,call − t_fc."""
        z = STATE.unpack(zv)
        return z["t_call"] + z["tgo_call"] - t_fc

    def initial_expr(self, s):
        """Initialiser: independent sources (design note §3) → initial state.

        Truth: r = r̄ + T_g2i δr_NED, v = ω_p × r, q = qexp(δθ) ⊗ q̄, ω_b = T(q) ω_p, m = m̄ + δm,
        p = p0.  Navigation: r̂ = r + T_g2i e_NED, v̂ = ω_p × r̂, q̂ = qexp(e_θ) ⊗ q, p̂ = 0."""
        g = self.sym.geom
        S = SOURCES.unpack(s)
        om = g.omega_p_i
        r = g.r0_i + sm.mtimes(g.T_g2i, S["dr_ned"])
        q = qt.qmul(qt.qexp(S["dth_b"]), g.q0_ib)
        rh = r + sm.mtimes(g.T_g2i, S["er_ned"])
        qh = qt.qmul(qt.qexp(S["eth_b"]), q)
        z = {"r_i": r, "v_i": sm.cross(om, r), "q_ib": q, "omega_b": sm.mtimes(qt.qdcm(q), om),
             "m": self.sym.pp.wet_mass_kg + S["dm"],
             "rh_i": rh, "vh_i": sm.cross(om, rh), "qh_ib": qh}
        for n in ERROR_SIZES:
            z[n] = S["p_" + n]
        for n in NAV_MODELED:
            z["h_" + n] = 0 * S["p_" + n]
        for n in SENSOR_ERROR_SIZES:
            z[n] = S["p_" + n]
        for n in AIDING_MODELED:
            z["h_" + n] = 0 * S["p_" + n]
        zero3 = 0 * S["dr_ned"]
        z.update(dv_i=zero3, vgo_i=zero3, rd_i=zero3, rbias_i=zero3, rgrav_i=zero3, tgo_prev=1 + 0 * S["dm"],
                 lam_i=zero3, lamdot_i=zero3, t_lam=0 * S["dm"], t_call=0 * S["dm"], tgo_call=0 * S["dm"],
                 qhold_ib=g.q0_ib + 0 * q)
        return STATE.pack(z)

    # ---------------------------------------------------------------------------------------------
    # named CasADi Functions (built once per model, lazily)

    @cached_property
    def _sym(self):
        return dict(z=ca.SX.sym("z", STATE.n), w=ca.SX.sym("w", NOISE.n), t=ca.SX.sym("t"),
                    h=ca.SX.sym("h"), d=ca.SX.sym("d", len(DESIGN)), s=ca.SX.sym("s", SOURCES.n),
                    k=ca.SX.sym("k", self.params.n))

    @cached_property
    def graph_key(self) -> str | None:
        """The key of this scenario's graphs in the graph store (:mod:`symascent.io.graphs`); None (no store)
        for a subclass, whose overrides and own fields the scenario does not describe."""
        from symascent.io.graphs import scenario_key
        return scenario_key(self.scenario) if type(self) is ClosedLoop else None

    def graph(self, name: str, build) -> ca.Function:
        """The named Function ``build()`` of this model, built once: this process's, or the graph store's
        (:func:`symascent.io.graphs.get`), or built now.  ``name`` must determine what ``build`` builds for
        this model (one builder per name)."""
        from symascent.io import graphs
        return graphs.get(self.graph_key, name, build)

    @property
    def k_sym(self) -> ca.SX:
        """The symbol of the parameter input ``k`` (last input of every map)."""
        return self._sym["k"]

    def step_function(self, mode: str) -> ca.Function:
        return self._steps[mode]

    @cached_property
    def _steps(self) -> dict:
        S = self._sym
        return {m: self.graph(f"step_{m}", lambda m=m: ca.Function(
                    f"step_{m}", [S["z"], S["w"], S["t"], S["h"], S["d"], S["k"]],
                    [self.step_expr(S["z"], S["w"], S["t"], S["h"], S["d"], m)],
                    ["z", "w", "t", "h", "d", "k"], ["z_next"])) for m in MODES}

    @cached_property
    def events(self) -> dict:
        """Discrete maps at guidance events: peg_init, peg_update, fc_event (z, t, k); the fine-count
        trigger psi(z, t, p, k) (p = t_fc) and its closed-form crossing time crossing_fc(z, p, k)."""
        S = self._sym
        z, t, k = S["z"], S["t"], S["k"]
        p = ca.SX.sym("p", 1)
        ev = lambda name, e: self.graph(name, lambda: ca.Function(name, [z, t, k], [e()], ["z", "t", "k"], ["z_next"]))
        return {
            "peg_init": ev("peg_init", lambda: self.peg_init_expr(z, t)),
            "peg_update": ev("peg_update", lambda: self.peg_update_expr(z, t)),
            "fc_event": ev("fc_event", lambda: self.fc_event_expr(z, t)),
            "psi": self.graph("psi", lambda: ca.Function("psi", [z, t, p, k], [self.psi_expr(z, t, p)],
                                                         ["z", "t", "p", "k"], ["psi"])),
            "crossing_fc": self.graph("crossing_fc", lambda: ca.Function(
                "crossing_fc", [z, p, k], [self.crossing_fc_expr(z, p)], ["z", "p", "k"], ["t_cross"])),
        }

    def update_function(self, sensor: str) -> ca.Function:
        """``update_<sensor>``: (z, w, t, P, force, k) → (z_next, accepted, valid, used, passed), the
        measurement-update operation (see :meth:`update_expr`); the Monte Carlo applies it, LinCov its AD
        Jacobian (force 0)."""
        return self._update_maps[sensor][0]

    def filter_update_function(self, sensor: str) -> ca.Function:
        """``filter_update_<sensor>``: (z, w, t, P, force, k) → P_plus, the filter covariance after the same
        update (the same expressions, a separate Function so that the operation does not carry the Joseph form)."""
        return self._update_maps[sensor][1]

    @cached_property
    def _update_maps(self) -> "_PerSensor":
        return _PerSensor(self._build_update_maps)

    def _build_update_maps(self, s: str) -> tuple:
        """(update_<s>, filter_update_<s>) of one sensor (the Joseph form's graph is most of an aided plan's
        building: only the sensors a plan flies build theirs; not in the graph store: reading their 4.7 / 2.8 MB
        back takes as long as building them, 0.05 / 0.03 s)."""
        S = self._sym
        P = ca.SX.sym("P", AIDED_FILTER.nt, AIDED_FILTER.nt)
        f = ca.SX.sym("force", self._meas_jac[s].size1_out(1))
        zn, acc, Pp, valid, used, passed = self.update_expr(S["z"], S["w"], S["t"], P, s, f)
        ins, names = [S["z"], S["w"], S["t"], P, f, S["k"]], ["z", "w", "t", "P", "force", "k"]
        return (ca.Function(f"update_{s}", ins, [zn, acc, valid, used, passed], names,
                            ["z_next", "accepted", "valid", "used", "passed"]),
                ca.Function(f"filter_update_{s}", ins, [Pp], names, ["P_plus"]))

    @cached_property
    def initial(self) -> ca.Function:
        """initial(s, k) → z0."""
        s, k = self._sym["s"], self._sym["k"]
        return self.graph("initial", lambda: ca.Function("initial", [s, k], [self.initial_expr(s)], ["s", "k"], ["z0"]))

    def command_function(self, mode: str) -> ca.Function:
        """(z, w, t, d, k) → (q_cmd, ω_cmd_i, m_cmd_b): the guidance and ACS commands of a mode, for numeric
        use (figures, diagnostics)."""
        memo = self.__dict__.setdefault("_cmd_funcs", {})
        if mode not in memo:
            S = self._sym
            z, wn = STATE.unpack(S["z"]), NOISE.unpack(S["w"])
            q_c, w_c = self.command(z, S["t"], mode)
            m_c = self.acs_command(z, wn, S["t"], mode, S["d"])
            memo[mode] = ca.Function(f"commands_{mode}", [S["z"], S["w"], S["t"], S["d"], S["k"]], [q_c, w_c, m_c],
                                     ["z", "w", "t", "d", "k"], ["q_cmd", "w_cmd_i", "m_cmd_b"])
        return memo[mode]

    def initial_state(self, sources=None) -> np.ndarray:
        """The numeric initial state of the scenario for independent sources ``s`` (default: none)."""
        s = np.zeros(SOURCES.n) if sources is None else sources
        return np.asarray(self.initial(s, self.k)).ravel()


def imu_measurements(cl: ClosedLoop, zv, wv, t, mode: str, d):
    """Accelerometer and gyro measurements at the start of a step (what the flight computer sees): symbolic
    in the parameter symbol ``cl.k_sym`` for symbolic inputs, numeric (the scenario's values) for numbers."""
    if not sm.is_casadi(zv, wv, t):
        zs, ws, ts = ca.SX.sym("z", STATE.n), ca.SX.sym("w", NOISE.n), ca.SX.sym("t")
        f = ca.Function("imu", [zs, ws, ts, cl.k_sym], list(imu_measurements(cl, zs, ws, ts, mode, d)))
        return tuple(np.asarray(x).ravel() for x in f(zv, wv, t, cl.k))
    z = STATE.unpack(zv)
    wn = NOISE.unpack(wv)
    f_b, a_d = cl._thrust_and_slosh(z, wn, t)
    return cl._measure(z, z, wn["eta_acc"], wn["eta_gyro"], f_b / z["m"] + a_d)


def filter_state(z: dict):
    """The navigation filter's state x̂ (:data:`~symascent.fsw.filtercov.AIDED_FILTER`) held in a state dict."""
    est = NAV_MODELED + AIDING_MODELED
    return AIDED_FILTER.pack({"r_i": z["rh_i"], "v_i": z["vh_i"], "q_ib": z["qh_ib"]} | {n: z["h_" + n] for n in est})


def with_filter_state(z: dict, x) -> dict:
    """The state dict ``z`` with its filter state replaced by ``x`` (AIDED_FILTER)."""
    xp = AIDED_FILTER.unpack(x)
    z = dict(z)
    est = NAV_MODELED + AIDING_MODELED
    z.update(rh_i=xp["r_i"], vh_i=xp["v_i"], qh_ib=xp["q_ib"], **{"h_" + n: xp[n] for n in est})
    return z
