"""The kneed walker model (thesis Chapter 3), free of ROS.

Modules: ``params`` (WalkerParams, presets, YAML), ``derivation`` (sympy, the source of truth),
``dynamics`` and ``core`` (compiled kernels and the hybrid integrator), ``model`` (SimConfig,
Walker, events, terrain, step map), ``analysis`` (fixed point, eigenvalues, energy balance),
``regressor`` (the estimator's linear regressor), ``sweep`` (local pool or Dask), ``basin``
(basin of attraction slice), ``terrain_mc`` (rough-terrain Monte Carlo), ``plots`` (limit cycle,
energy), ``cli`` (``kw_walker``). Nothing is imported
here so that importing the package stays cheap.
"""
