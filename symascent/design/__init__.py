"""symascent.design: hardware sizing and nominal trajectory optimisation.

Sizing: ``catalogue`` (hardware items), ``requirements`` (the requirements file), ``budget_cache`` (the
exact error budget, cached), ``sizing`` (grades-only model and its GP solve, grid and Pareto checks),
``sizing_design`` (grades with closed-loop design variables), ``verification`` (fresh LinCov and Monte
Carlo), ``sizing_result`` (the pipeline and its typed result).

Trajectory: ``ascent_opt`` (the optimal point-mass ascent and its re-simulation), ``acs_limits`` (the ACS
capability and a flight's use of it), ``profile_loop`` (the closed loop with its open-loop profile as
an input, with AD), ``profile_opt`` (Ipopt over the profile), ``optimize_nominal`` (the three ascents
compared, its typed result).

Shared: ``ipopt`` (statuses, guarded Opti solve, numpy Callback), ``jsonable``.  The command-line
handlers are in :mod:`symascent.cli.size` and :mod:`symascent.cli.optimize`, the figures in
:mod:`symascent.plotting.sizing` and :mod:`symascent.plotting.trajectory`.
"""
