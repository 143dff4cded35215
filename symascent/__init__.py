"""symascent: statistical analysis and design of launch-vehicle ascent GN&C.

One closed-loop discrete map built in CasADi (:mod:`symascent.closedloop`) serves the nominal
simulation, linear covariance analysis (exact AD Jacobians) and the compiled Monte Carlo.
"""
__version__ = "0.1.0"
