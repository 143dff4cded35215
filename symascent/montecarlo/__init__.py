"""Compiled Monte Carlo of the same closed-loop map (seed §2.3.2, §7.1): sampling, batches flown by the
one forward walk, the runner (serial, processes, Dask) and the statistics."""
from symascent.montecarlo.batch import HIST_EVERY_S, HIST_FULL_UNTIL_S, BatchKernels, BatchResult, fly_batch
from symascent.montecarlo.runner import run, run_batch
from symascent.montecarlo.sampling import SampleDraw, draw, max_steps
from symascent.montecarlo.statistics import (
    INSERTION_COLUMNS,
    MonteCarloStats,
    bootstrap_ci,
    fractional_error,
    insertion_values,
    nominal_key_states,
    sample_errors,
    sigma_histories,
    statistics,
    three_sigma,
)

__all__ = ["HIST_EVERY_S", "HIST_FULL_UNTIL_S", "BatchKernels", "BatchResult", "fly_batch", "run", "run_batch",
           "SampleDraw", "draw", "max_steps", "INSERTION_COLUMNS", "MonteCarloStats", "bootstrap_ci",
           "fractional_error",
           "insertion_values", "nominal_key_states", "sample_errors", "sigma_histories", "statistics", "three_sigma"]
