"""Earth flight environment and atmospheric 6-DOF truth models (issue 11).

Modules: :mod:`units` (US customary conversions, used only at the edges), :mod:`atmosphere`
(US Standard Atmosphere 1976, exponential), :mod:`gravity` (point mass, J2), :mod:`geodesy`
(round/WGS-84 Earth, frames, geodetic coordinates), :mod:`winds` (steady, profile, Gauss–Markov),
:mod:`tables` (CasADi interpolants), :mod:`aero` (air-relative angles, forces and moments),
:mod:`dml` (DAVE-ML reader), :mod:`eom` (6-DOF equations of motion), :mod:`sixdof` (RK4 step as a
CasADi Function), :mod:`events` (event-terminated flight), :mod:`nesc` (check cases 01–10) and
:mod:`twostage` (case 17).  Everything is SI inside and evaluates on floats, numpy
and CasADi through :mod:`symascent.math.smath`.  See ``docs/earth.md``.
"""
