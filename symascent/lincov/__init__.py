"""Linear covariance analysis: the one propagation engine over the nominal's operation list, the
square-root forward sweep, the onboard filter covariance, the error budget and design sensitivities.

``from symascent import lincov``: ``lincov.run(cl)`` → :class:`LinCovResult`, ``lincov.summary(cl, res)``."""
from symascent.closedloop.outputs import DISP_BLOCKS, KEY_POINTS, NAV_PAIRS, OUTPUTS, nav_error_matrix, output_function
from symascent.closedloop.sources import noise_variances, source_variances
from symascent.lincov.engine import LinOp, Propagator, active_coordinates, row_variances
from symascent.lincov.propagate import LinCovResult, run
from symascent.lincov.summary import SEED_TABLE_7_7_LC, key_point_summary, summary

__all__ = ["DISP_BLOCKS", "KEY_POINTS", "NAV_PAIRS", "OUTPUTS", "nav_error_matrix", "output_function",
           "noise_variances", "source_variances", "LinOp", "Propagator", "active_coordinates", "row_variances",
           "LinCovResult", "run", "SEED_TABLE_7_7_LC", "key_point_summary", "summary"]
