"""Imported once by the sweep pool's fork server (see :mod:`.sweep`): loading the compiled
kernels here, before any worker is forked, lets every worker start with them in memory instead
of each reading numba's cache (about 0.3 s per worker and per sweep)."""
from .model import SimConfig, StepMapper, state_from_reduced
from .params import PRESETS


def _load_kernels() -> None:
    p = PRESETS["default"]
    for integrator in ("accurate", "thesis"):
        StepMapper(p, SimConfig(integrator=integrator)).step(state_from_reduced((0.4772, -1.1096, -0.0571), p.slope))


_load_kernels()
