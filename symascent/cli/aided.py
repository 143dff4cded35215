"""The aided-navigation figures of ``lincov --out`` and ``compare --out`` (issue 12): measurement times,
P̂ against the true navigation errors ±3σ, residuals with their predicted 3σ (:mod:`symascent.plotting.aided`)."""
from __future__ import annotations

from pathlib import Path

#: samples whose residuals ``compare --out`` records (a second walk of the first samples of the run)
RESIDUAL_SAMPLES = 20


def aided_figures(cl, res, outdir, fl_mc=None, data=None, seed: int = 1, cl_mc=None) -> list:
    """Write the figures of an aided case (none for an unaided one): LinCov's, and with a Monte Carlo
    (``fl_mc``: its nominal, ``data``: its merged samples, ``seed``) its σ histories, the navigation errors of
    some samples and the residuals of the first :data:`RESIDUAL_SAMPLES` samples."""
    if not res.nominal.plan.measurements:
        return []
    from symascent.closedloop.aiding import nominal_measurements
    from symascent.plotting.aided import aided_figures as draw
    schedule = nominal_measurements(cl, res.nominal)
    mc = samples = resid = None
    if data is not None:
        from symascent.montecarlo.residuals import residual_histories
        from symascent.montecarlo.statistics import nav_error_samples, sigma_histories
        cl_mc = cl_mc or cl
        mc = sigma_histories(fl_mc, data, cl_mc)
        samples = nav_error_samples(fl_mc, data)
        resid = residual_histories(cl_mc, fl_mc, seed, min(RESIDUAL_SAMPLES, len(data["ok"])))
    return draw(schedule, res.t, res.sigma_nav, res.sigma_filter, Path(outdir), cl.scenario.meta.name, mc, samples,
                resid, cl.scenario.sensors.gate_sigma)
