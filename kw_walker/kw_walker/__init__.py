"""The kneed walker model (thesis Chapter 3), free of ROS: the public API of the library.

Other packages use only the names below (``from kw_walker import Walker, fixed_point``); the
modules behind them are the library's own business:

- ``params``: :class:`WalkerParams` (Table 3.1), :data:`PRESETS`, :func:`preset`, :func:`load_params`;
- ``model``: :class:`SimConfig`, :class:`Walker` (always given a state), :class:`WalkerState`,
  events and phases, terrains, :class:`StepMapper`, :func:`energies`, the named points
  (:data:`POINT_NAMES`, :func:`points`), :func:`down_slope` (a point's place along the slope) and :func:`accelerations` from the equations of motion;
- ``pairs``: :class:`LegPair`;
- ``analysis``: :data:`PRINTED_FIXED_POINT` (the thesis's), :func:`fixed_point` (the accurate
  one, with its eigenvalues, found without a guess for any walker: :func:`find_fixed_point`,
  :func:`search_gaits` for every gait, :class:`GaitNotFound` naming what was tried),
  :func:`default_state`, :func:`walker_at_fixed_point` and :func:`compile_kernels`;
- ``continuation``: the gait traced along one parameter (:func:`trace_branch`) and the
  bifurcation diagram by simulation (:func:`attractor`), plotted by :func:`plot_branch`;
- ``animation``: a walk as a GIF or MP4 (:func:`walk_frames` from a simulation,
  :func:`frames_from_states` from recorded or measured states, :func:`write_animation`);
- ``regressor``: the estimator's linear regressor (:func:`regressor_matrix`,
  :func:`base_parameters`, ...); ``derivation``: :func:`derive`, the symbolic source of truth;
- ``figures``: :func:`pyplot` (matplotlib on Agg) and :func:`save_figure`.

Inside the library: ``dynamics`` and ``core`` (compiled kernels, the hybrid integrator; ``kernels``
runs them compiled ahead of time by ``aot``, else by numba's JIT; ``_layout`` holds their constants),
``sweep`` (local pool or Dask), ``basin``, ``terrain_mc``, ``metastability`` (the mean
first-passage time by the stochastic step-to-step map), ``plots``, ``cli`` (``kw_walker``).

Nothing is imported until a name is asked for (PEP 562): ``import kw_walker`` stays as cheap as
importing an empty package, and a name costs only its own module (the compiled model loads with
``model``; ``figures`` loads matplotlib alone).
"""
from __future__ import annotations

_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("WalkerParams", "PRESETS", "MODELS", "ParameterError", "preset", "load_params"), "params"),
    **dict.fromkeys(("SimConfig", "Walker", "WalkerState", "Phase", "EventType", "FallReason", "Event", "Samples",
                     "Terrain", "FlatTerrain", "RandomTerrain", "ProfileTerrain", "StepMapper", "StepResult",
                     "INTEGRATORS", "SCUFF_POLICIES", "KNEE_MODES", "energies", "POINT_NAMES", "points", "down_slope",
                     "accelerations", "slope_point", "state_from_reduced", "reduced_from_state"), "model"),
    "LegPair": "pairs",
    **dict.fromkeys(("PRINTED_FIXED_POINT", "FixedPoint", "GaitNotFound", "fixed_point", "find_fixed_point",
                     "search_gaits", "default_state", "walker_at_fixed_point", "compile_kernels", "step_energy_balance",
                     "lsq_eigenvalues"), "analysis"),
    **dict.fromkeys(("Branch", "trace_branch", "Attractor", "attractor", "plot_branch"), "continuation"),
    **dict.fromkeys(("Frames", "frames_from_states", "walk_frames", "write_animation"), "animation"),
    **dict.fromkeys(("PARAMETER_NAMES", "regressor_matrix", "base_parameters", "reduced_regressor",
                     "reduced_parameters"), "regressor"),
    **dict.fromkeys(("derive", "numeric"), "derivation"),
    **dict.fromkeys(("pyplot", "save_figure"), "figures"),
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> object:
    """The public name ``name``, imported from its module on first use."""
    from importlib import import_module  # here, not above: the package's own import stays empty

    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'kw_walker' has no attribute {name!r}")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value  # the next lookup is a plain attribute
    return value


def __dir__() -> list[str]:
    """The public names, for completion and ``help``."""
    return sorted(set(globals()) | set(_EXPORTS))
