"""The kneed walker model (thesis Chapter 3), free of ROS.

Modules: ``params`` (WalkerParams, presets, YAML), ``derivation`` (sympy, the source of truth),
``dynamics`` and ``core`` (compiled kernels and the hybrid integrator), ``model`` (SimConfig,
Walker, events, terrain, step map), ``analysis`` (fixed point, eigenvalues, energy balance),
``regressor`` (the estimator's linear regressor), ``cli`` (``kw_walker``). Nothing is imported
here so that importing the package stays cheap.
"""
