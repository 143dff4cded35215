"""Linear covariance analysis (seed Chapter 5) from the exact AD linearisation of the closed-loop map.

The augmented covariance C of the tangent state δz (truth dispersions, navigation dispersions and
flight-software memory, design note §1) is propagated along the nominal flight's operation list:

* a step:        C ← A C Aᵀ + B Q Bᵀ,  Q = diag(S/dt for white noise, σ²(1−e^{−2dt/τ}) for GM drivers),
                 carried in square-root form C = L Lᵀ: L ← [A L, B Q^½], QR-compressed (docs/models.md §8)
* a PEG call:    C ← A C Aᵀ, i.e. L ← A L  (the seed's attitude-command pseudo-state and its covariance correction,
  §4.4.3/§5.5.3, fall out of differentiating the memory update)
* the fine-count event: covariance shaping at the nominal event time (seed §5.4), generalised to the
  trigger Ψ(z, t) = t_go,call − (t − t_call) − t_fc of the whole state with its AD gradient:
  δz⁺ = [G + (G f⁻ + G_t) (−∂Ψ/∂z)/Ψ̇] δz⁻,  δt_e = −(∂Ψ/∂z δz⁻)/Ψ̇, where post-event dispersions
  are measured at equal time since the event (each sample's clock aligned to its own trigger, as the
  seed's Monte Carlo post-processing does, §7.1.1); MECO follows t_fc after the trigger, so its
  aligned time is the nominal one.  The explicit time dependence of the post-event dynamics (slosh
  phase, stored inertia schedule) over the ≤ 0.02 s event-time offsets is neglected.

C0 = G0 S0 G0ᵀ from the independent initial sources (design note §3).  True navigation errors
P = [M, −I] C [M, −I]ᵀ (seed §5.3).  Output 3σ by AD of the output functions (seed §5.5.5).
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from symascent.closedloop.assembly import ClosedLoop, NOISE, SOURCES, STATE
from symascent.closedloop.linearize import Linearization
from symascent.config.units import DEG
from symascent.truth.errors import error_states, white_noises
from symascent.math import orbit
from symascent.closedloop import flight as simulate
from symascent.math import smath as sm

KEY_POINTS = ("t0", "t_po", "t_peg", "t_fc", "t_meco")
DISP_BLOCKS = {"position_m": "r_i", "velocity_mps": "v_i", "attitude_deg": "q_ib", "angular_velocity_dps": "omega_b"}
NAV_PAIRS = {"position_m": ("r_i", "rh_i"), "velocity_mps": ("v_i", "vh_i"), "attitude_deg": ("q_ib", "qh_ib")}
OUTPUTS = ("altitude_m", "speed_mps", "fpa_deg", "inclination_deg", "raan_deg", "rel_speed_mps", "rel_fpa_deg")


def source_variances(sc) -> np.ndarray:
    """Diagonal of S0: variances of the independent initial sources (SOURCES layout), SI."""
    e = sc.errors
    k = e.scale / 3.0
    v = np.zeros(SOURCES.n)
    i, n = e.initial, e.knowledge
    v[SOURCES.slice("dr_ned")] = (k * np.array([i.position_north_m, i.position_east_m, i.position_down_m])) ** 2
    v[SOURCES.slice("er_ned")] = (k * np.array([n.position_north_m, n.position_east_m, n.position_down_m])) ** 2
    v[SOURCES.slice("dth_b")] = (k * np.array(i.attitude_deg) * DEG) ** 2
    v[SOURCES.slice("eth_b")] = (k * np.array(n.attitude_deg) * DEG) ** 2
    v[SOURCES.slice("dm")] = (k * i.mass_kg) ** 2
    for es in error_states(sc):
        v[SOURCES.slice("p_" + es.name)] = es.sigma ** 2
    return v


def noise_variances(sc) -> np.ndarray:
    """Diagonal of Q: variance of each noise input held over a step of dt (design note §1)."""
    dt = sc.sim.dt_s
    q = np.zeros(NOISE.n)
    for wn in white_noises(sc):
        q[NOISE.slice(wn.name)] = wn.psd / dt
    for es in error_states(sc):
        q[NOISE.slice("xi_" + es.name)] = es.sigma ** 2 * (1 - np.exp(-2 * dt / es.tau_s))
    return q


def active_coordinates() -> np.ndarray:
    """Tangent coordinates LinCov propagates.  The filter's error-parameter estimates p̂ start at zero,
    are driven by no noise and decay only through themselves, so their dispersions are identically
    zero in every flight: dropping them is exact (and ~2.5x cheaper)."""
    from symascent.fsw.errormodel import NAV_MODELED
    pruned = set(STATE.tindex(["h_" + n for n in NAV_MODELED]).tolist())
    return np.array([i for i in range(STATE.nt) if i not in pruned])


def row_variances(M: np.ndarray) -> np.ndarray:
    """Diagonal of M Mᵀ as row sums of squares (M = L, E L or H L of a factor C = L Lᵀ)."""
    return (M * M).sum(axis=1)


def nav_error_matrix() -> np.ndarray:
    """[M, −I]: maps δz (tangent) to the true navigation errors δe = δx − δx̂ of (r, v, θ, p̂-modelled)."""
    from symascent.fsw.errormodel import NAV_MODELED
    pairs = [("r_i", "rh_i"), ("v_i", "vh_i"), ("q_ib", "qh_ib")] + [(n, "h_" + n) for n in NAV_MODELED]
    rows = sum(STATE.block(a).tsize for a, _ in pairs)
    E = np.zeros((rows, STATE.nt))
    r = 0
    for a, b in pairs:
        ta, tb = STATE.tslice(a), STATE.tslice(b)
        k = ta.stop - ta.start
        E[r:r + k, ta] = np.eye(k)
        E[r:r + k, tb] = -np.eye(k)
        r += k
    return E


def output_function(cl: ClosedLoop) -> ca.Function:
    """Output quantities of the truth state and their tangent Jacobian H (seed §5.5.5)."""
    z = ca.SX.sym("z", STATE.n)
    dz = ca.SX.sym("dz", STATE.nt)

    def outs(zz):
        u = STATE.unpack(zz)
        alt, v, fpa, inc, raan = orbit.elements(u["r_i"], u["v_i"], cl.scenario.planet.radius_m)
        vrel = u["v_i"] - ca.cross(cl.fp.omega_p_i, u["r_i"])
        rel_fpa = ca.asin(ca.dot(u["r_i"], vrel) / (ca.norm_2(u["r_i"]) * ca.norm_2(vrel)))
        return ca.vertcat(alt, v, fpa / DEG, inc / DEG, raan / DEG, ca.norm_2(vrel), rel_fpa / DEG)

    y = outs(z)
    H = ca.substitute(ca.jacobian(outs(STATE.retract(z, dz)), dz), dz, ca.DM.zeros(STATE.nt))
    return ca.Function("outputs", [z], [y, H], ["z"], ["y", "H"])


@dataclass
class LinCovResult:
    """Time histories (at each step start and at MECO) and key-point covariances."""
    t: np.ndarray                       # (K,) nominal times
    sigma_disp: dict                    # block → (K, k) 1σ of true dispersions (SI)
    sigma_nav: dict                     # block → (K, k) 1σ of true navigation errors
    sigma_filter: dict                  # block → (K, k) 1σ from the onboard filter covariance P̂
    sigma_out: np.ndarray               # (K, 7) 1σ of OUTPUTS
    key: dict                           # key point → dict(time_s, C)
    burn_time_sigma_s: float
    C_meco: np.ndarray
    nominal: simulate.Flight
    wall_s: float = 0.0
    min_eig_rel: float = 0.0
    timing: dict = field(default_factory=dict)
    linear: dict = field(default_factory=dict)


def _batched(f: ca.Function, args: list[np.ndarray]):
    """Evaluate f over many argument columns in one mapped call; returns list of outputs per call."""
    N = args[0].shape[0]
    fm = f.map(N, "thread", 2)
    res = fm(*[a.T for a in args])
    res = res if isinstance(res, (list, tuple)) else [res]
    return [np.asarray(r) for r in res]


def run(cl: ClosedLoop, flight: simulate.Flight | None = None, lin: Linearization | None = None,
        keep_maps: bool = False) -> LinCovResult:
    """LinCov about the nominal.  ``keep_maps`` also returns the op-by-op linear maps (for the exact
    error budget's adjoint sweep, :mod:`symascent.budget`)."""
    # the ~10⁴ small (110 × 110…180) matmuls and QRs run 2–4x faster on one BLAS thread than on
    # several (thread start-up dominates at this size)
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):
        return _run(cl, flight, lin, keep_maps)


def _run(cl, flight, lin, keep_maps) -> LinCovResult:
    t_wall = time.perf_counter()
    timing = {}
    sc = cl.scenario
    lin = lin or Linearization(cl)
    fl = flight or simulate.nominal(cl)
    timing["nominal_s"] = time.perf_counter() - t_wall
    d = cl.design0()
    nt = STATE.nt
    Q = noise_variances(sc)

    act = active_coordinates()

    def full(Ca):
        Cf = np.zeros((nt, nt))
        Cf[np.ix_(act, act)] = Ca
        return Cf

    def full_rows(La):
        Lf = np.zeros((nt, La.shape[1]))
        Lf[act] = La
        return Lf

    # -- Jacobians of every step: compiled kernels (cached), one call per step ------------------------
    from symascent.io.compile import maybe_compile, numpy_call
    t1 = time.perf_counter()
    from symascent.io.compile import compile_many
    modes = ("vr", "po", "peg", "fc")
    jf = dict(zip(modes, compile_many([lin.step_jacobian(m) for m in modes])))
    # the PEG-call Jacobians stay in the CasADi virtual machine: peg_update is cheap there through the
    # zero-copy buffer (0.12 ms a call) but takes minutes to compile; peg_init runs once
    evj = {"peg_update": numpy_call(lin.events["peg_update"]),
           "peg_init": lambda z, t: tuple(np.asarray(x) for x in lin.events["peg_init"](z, t))}
    timing["compile_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    from symascent.io.compile import numpy_call
    jac = {}
    calls = {m: numpy_call(f) for m, f in jf.items()}
    w0 = np.zeros(NOISE.n)
    for j, op in enumerate(fl.ops):
        if op.kind == "step":
            _, A, B = calls[op.mode](fl.z[j], w0, op.t, op.h, d)
            jac[j] = (A[np.ix_(act, act)], B[act])
    timing["jacobians_s"] = time.perf_counter() - t1

    # -- initial covariance ------------------------------------------------------------------------
    G0 = np.asarray(lin.initial()["G0"])
    S0 = source_variances(sc)
    # square-root form: C = L Lᵀ with L (na × ≤na).  Variances are then sums of squares of rows of
    # L (or of E L, H L), so a small variance obtained by cancellation of large correlated terms (the
    # clock-aligned angular velocity at t_fc, the navigation errors δx − δx̂) carries round-off of
    # eps·κ instead of eps·κ² as in C-form (κ: ratio of the contributing to the resulting 1σ)
    L = G0[act] * np.sqrt(S0)
    L = L[:, np.any(L != 0, axis=0)]
    sqQ = np.sqrt(Q)
    nzq = np.flatnonzero(Q > 0)

    def compress(M):
        """n × m → n × n factor of M Mᵀ by a QR of Mᵀ (Householder, backward stable); done once the
        factor has grown by two steps' noise columns (one QR per two steps is ~35 % cheaper)."""
        if M.shape[1] <= M.shape[0] + len(nzq):
            return M
        return np.linalg.qr(M.T, mode="r").T

    E = nav_error_matrix()[:, act]
    yfun = output_function(cl)

    # -- propagation -----------------------------------------------------------------------------
    t2 = time.perf_counter()
    lin.rate, lin.psi_gradient  # build the event-shaping derivatives outside the timed loop
    timing["build_s"] = time.perf_counter() - t2
    t2 = time.perf_counter()
    steps = fl.step_index()
    times, Cs_disp, Cs_nav, sig_out = [], [], [], []
    key = {}
    kp_times = {"t0": 0.0, "t_po": sc.profile.vertical_rise_s, "t_peg": sc.profile.peg_start_s}
    pos = {int(i): n for n, i in enumerate(act)}
    disp_idx = {b: slice(pos[STATE.tslice(b).start], pos[STATE.tslice(b).stop - 1] + 1)
                for b in ("r_i", "v_i", "q_ib", "omega_b", "m")}
    min_eig = np.inf
    burn_sigma = 0.0
    H_all = None
    # output Jacobians at all recorded states in one call
    Y = _batched(yfun, [fl.z[steps]])
    H_all = Y[1].reshape(len(OUTPUTS), len(steps), nt).transpose(1, 0, 2)[:, :, act]
    step_pos = {j: n for n, j in enumerate(steps)}

    def record(j):
        n = step_pos[j]
        times.append(fl.ops[j].t if j < len(fl.ops) else fl.t_meco)
        dC = row_variances(L)
        Cs_disp.append(np.concatenate([dC[disp_idx[b]] for b in disp_idx]))
        Cs_nav.append(row_variances(E @ L))
        sig_out.append(row_variances(H_all[n] @ L))

    def keypoint(t_k):
        C = L @ L.T
        return {"time_s": t_k, "C": full(0.5 * (C + C.T)), "L": full_rows(L)}

    maps, probes = [], {}
    for j, op in enumerate(fl.ops):
        if op.kind == "step":
            for name, tk in kp_times.items():
                if name not in key and abs(op.t - tk) < 1e-9:
                    key[name] = keypoint(tk)
                    probes[name] = j            # state before op j
            record(j)
            A, B = jac[j]
            L = compress(np.hstack([A @ L, B[:, nzq] * sqQ[nzq]]))
            if keep_maps:
                maps.append((A, B))
        elif op.kind in ("peg_init", "peg_update"):
            _, A, _ = evj[op.kind](fl.z[j], op.t)
            A = A[np.ix_(act, act)]
            L = A @ L
            if keep_maps:
                maps.append((A, None))
        elif op.kind == "fc_event":
            zm, te = fl.z[j], op.t
            zp, G, Gt = (np.asarray(x) for x in lin.events["fc_event"](zm, te))
            zp = zp.ravel()
            rates = lin.rate(zm, te, d)
            f_minus = np.asarray(rates[2]).ravel()[act]      # PEG-mode rate before the event
            _, dpsi, dpsi_dt = (np.asarray(x) for x in lin.psi_gradient(zm, te))
            dpsi = dpsi.ravel()[act]
            G, Gt = G[np.ix_(act, act)], Gt.ravel()[act]
            psidot = float(dpsi @ f_minus + dpsi_dt.ravel()[0])
            burn_sigma = float(np.linalg.norm(dpsi @ L)) / abs(psidot)
            # clock-aligned shaping (seed §5.4, §7.1.1): post-event dispersions are taken at the same
            # time since the event, so δz⁺ = G(δz⁻ + f⁻ δt_e) + G_t δt_e
            shaping = G + np.outer(G @ f_minus + Gt.ravel(), -dpsi / psidot)
            L = shaping @ L
            key["t_fc"] = keypoint(te)
            probes["t_fc"] = j + 1
            burn_row = (j, dpsi / abs(psidot))
            if keep_maps:
                maps.append((shaping, None))
        if op.kind == "fc_event" or j % 200 == 0:
            C = L @ L.T
            ev = np.linalg.eigvalsh(0.5 * (C + C.T))
            min_eig = min(min_eig, ev[0] / max(ev[-1], 1e-300))
    record(len(fl.ops))
    sig_filter = filter_covariance_history(cl, fl, (G0 * S0) @ G0.T)
    key["t_meco"] = keypoint(fl.t_meco)
    timing["propagation_s"] = time.perf_counter() - t2
    if min_eig < -1e-9:
        warnings.warn(f"lincov: augmented covariance lost positive semi-definiteness "
                      f"(min eigenvalue / max = {min_eig:.3g})")

    Dd = np.sqrt(np.maximum(np.array(Cs_disp), 0))
    Nn = np.sqrt(np.maximum(np.array(Cs_nav), 0))
    off, sig_disp = 0, {}
    for b in disp_idx:
        k = disp_idx[b].stop - disp_idx[b].start
        sig_disp[b] = Dd[:, off:off + k]
        off += k
    sig_nav = {"r": Nn[:, 0:3], "v": Nn[:, 3:6], "theta": Nn[:, 6:9]}
    res = LinCovResult(np.array(times), sig_disp, sig_nav, sig_filter, np.sqrt(np.maximum(np.array(sig_out), 0)),
                       key, burn_sigma, key["t_meco"]["C"], fl, min_eig_rel=min_eig, timing=timing)
    if keep_maps:
        probes["t_meco"] = len(fl.ops)
        res.linear = {"act": act, "G0": G0[act], "S0": source_variances(sc), "Q": Q, "maps": maps,
                      "probes": probes, "burn_row": burn_row, "E": E, "H_meco": H_all[-1], "disp_idx": disp_idx}
    res.wall_s = time.perf_counter() - t_wall
    return res


def filter_covariance_history(cl: ClosedLoop, fl: simulate.Flight, C0: np.ndarray) -> dict:
    """Onboard filter covariance P̂ along the nominal (seed §3.2.1), initialised P̂(t0) = P(t0)."""
    from symascent.closedloop.assembly import imu_measurements
    from symascent.fsw.filtercov import FILTER, FILTER_NOISE, filter_covariance_function
    from symascent.fsw.errormodel import NAV_MODELED
    sc = cl.scenario
    from symascent.io.compile import maybe_compile, numpy_call
    f = filter_covariance_function(cl.fp.mu_m3ps2, cl.taus, cl.dt)
    # assembly: the measurements the flight computer sees at the step start feed the filter model
    zs, ts, hs = ca.SX.sym("z", STATE.n), ca.SX.sym("t"), ca.SX.sym("h")
    acc, gyr = imu_measurements(cl, zs, ca.DM.zeros(NOISE.n), ts, "peg", cl.design0())
    u = STATE.unpack(zs)
    x = ca.vertcat(u["rh_i"], u["vh_i"], u["qh_ib"], *[u["h_" + n] for n in NAV_MODELED])
    _, Phi, Gam = f(x, acc, gyr, hs)
    step = numpy_call(maybe_compile(ca.Function("filter_cov_step", [zs, ts, hs], [Phi, Gam])))
    E = nav_error_matrix()
    P = E @ C0 @ E.T                                   # same ordering as FILTER's tangent space
    q_all = noise_variances(sc)
    qf = np.concatenate([q_all[NOISE.slice("eta_acc")], q_all[NOISE.slice("eta_gyro")]] +
                        [q_all[NOISE.slice("xi_" + n)] for n in NAV_MODELED])
    hist = []
    for j, op in enumerate(fl.ops):
        if op.kind != "step":
            continue
        hist.append(np.sqrt(np.maximum(np.diag(P)[:9], 0)))
        Phi, Gam = step(fl.z[j], op.t, op.h)
        P = Phi @ P @ Phi.T + (Gam * qf) @ Gam.T
        P = 0.5 * (P + P.T)
    hist.append(np.sqrt(np.maximum(np.diag(P)[:9], 0)))
    H = np.array(hist)
    return {"r": H[:, 0:3], "v": H[:, 3:6], "theta": H[:, 6:9], "P_meco": P}


def _kp(kp: dict, E) -> dict:
    """3σ at a key point from its covariance factor L (C = L Lᵀ): row sums of squares, no cancellation."""
    dC = row_variances(kp["L"])
    dP = row_variances(E @ kp["L"])

    def three(idx_slice, scale=1.0):
        s = 3 * np.sqrt(np.maximum(dC[idx_slice], 0)) * scale
        return [float(x) for x in s] + [float(np.sqrt(np.sum(s ** 2)))]

    def nav(k, scale=1.0):
        s = 3 * np.sqrt(np.maximum(dP[3 * k:3 * k + 3], 0)) * scale
        return [float(x) for x in s] + [float(np.sqrt(np.sum(s ** 2)))]

    r2d = 1 / DEG
    return {"dispersion_3sigma": {"position_m": three(STATE.tslice("r_i")),
                                  "velocity_mps": three(STATE.tslice("v_i")),
                                  "attitude_deg": three(STATE.tslice("q_ib"), r2d),
                                  "angular_velocity_dps": three(STATE.tslice("omega_b"), r2d),
                                  "mass_kg": float(3 * np.sqrt(max(dC[STATE.tslice("m")][0], 0)))},
            "nav_error_3sigma": {"position_m": nav(0), "velocity_mps": nav(1), "attitude_deg": nav(2, r2d)}}


def summary(cl: ClosedLoop, res: LinCovResult) -> dict:
    E = nav_error_matrix()
    nom = simulate.summary(cl, res.nominal)
    kps = {k: {"time_s": float(res.key[k]["time_s"]), **_kp(res.key[k], E)} for k in KEY_POINTS}
    s_out = res.sigma_out[-1]
    ins = {"burn_time_s": 3 * res.burn_time_sigma_s}
    for i, name in enumerate(OUTPUTS[:5]):
        ins[name] = float(3 * s_out[i])
    ins["propellant_kg"] = kps["t_meco"]["dispersion_3sigma"]["mass_kg"]
    return {"case": cl.scenario.meta.name, "wall_s": res.wall_s, "method": "lincov",
            "nominal": {k: v for k, v in nom.items() if k != "case"} | {"case": nom["case"]},
            "key_points": kps, "insertion_3sigma": ins}


#: the seed's baseline LC column of Table 7.7 (inclination misprint corrected, design note §6)
SEED_TABLE_7_7_LC = {"burn_time_s": 4.81843, "altitude_m": 409.697, "speed_mps": 1.08708, "fpa_deg": 0.099958,
                     "inclination_deg": 0.068274, "raan_deg": 0.151769, "propellant_kg": 44.0551}


def cmd_lincov(args, sc) -> dict:
    from symascent.io import results
    cl = ClosedLoop(sc)
    res = run(cl)
    out = summary(cl, res)
    if args.out:
        arrays = {"t_s": res.t, "sigma_out": res.sigma_out, "C_meco": res.C_meco}
        arrays.update({f"sigma_disp_{k}": v for k, v in res.sigma_disp.items()})
        arrays.update({f"sigma_nav_{k}": v for k, v in res.sigma_nav.items()})
        arrays.update({f"sigma_filter_{k}": v for k, v in res.sigma_filter.items() if k != "P_meco"})
        results.save(args.out, "lincov", arrays, results.metadata(sc, "lincov", summary=out, outputs=list(OUTPUTS),
                                                                  timing=res.timing))
        if not args.no_plots:
            from pathlib import Path
            from symascent.plotting.covariance import lincov_figures
            lincov_figures(res, Path(args.out) / "figures", case=sc.meta.name)
    if not args.quiet and not args.json:
        print(f"case {sc.meta.name}: LinCov in {res.wall_s:.2f} s ({res.timing})")
        for k, v in out["insertion_3sigma"].items():
            ref = SEED_TABLE_7_7_LC.get(k)
            scale = sc.errors.scale
            ratio = f"  ratio to seed LC x{scale:g}: {v / (ref * scale):.3f}" if ref else ""
            print(f"  insertion 3σ {k:16s} {v:.6g}{ratio}")
    return out
