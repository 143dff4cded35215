"""Earth flight environment and atmospheric 6-DOF truth models (issue 11).

Modules: :mod:`units` (US customary conversions, used only at the edges), :mod:`atmosphere`
(US Standard Atmosphere 1976, exponential), :mod:`gravity` (point mass, J2), :mod:`geodesy`
(round/WGS-84 Earth, frames, geodetic coordinates), :mod:`winds` (steady, profile, Gauss–Markov),
:mod:`aero` (tables, air-relative angles, forces and moments), :mod:`dml` (DAVE-ML reader) and
:mod:`sixdof` (fixed-step RK4 6-DOF step).  Everything is SI inside and evaluates on floats, numpy
and CasADi through :mod:`symascent.smath`.  See ``docs/earth.md``.
"""
