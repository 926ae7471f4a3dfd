"""The compiled kernels the library calls from Python: compiled ahead of time when that module is
built and current, else numba's JIT.

The kernels have one source, the numba functions of :mod:`.dynamics` and :mod:`.core`. Compiled
by numba's JIT they cost every process numba's start (about 0.8 s: numba itself, its registries,
the cache); :mod:`.aot` compiles the same functions, with the signatures of :data:`EXPORTS`, into
an extension module that loads in milliseconds without numba, compiled for the processor it is
built on (as the JIT compiles: for pycc's generic x86-64 a kneed step took twice the JIT's time).
That module's name carries the hash of the kernels' sources and of the processor's instruction
sets (:func:`source_hash`), so code compiled from other sources, or for another processor (a
container image built elsewhere), is never loaded: a missing or stale module is said once on
stderr and the JIT runs instead.

``KW_WALKER_KERNELS=jit`` in the environment chooses the JIT without a word (``aot`` or unset:
the compiled module if current). :func:`using_jit` swaps in the JIT kernels for a block (to fill
numba's cache, or to compare the two).
"""
from __future__ import annotations

import hashlib
import os
import platform
import sys
from contextlib import contextmanager
from importlib import import_module
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path
from typing import Callable, Iterator

_V = "float64[::1]"
_M = "float64[:, ::1]"

EXPORTS: dict[str, tuple[str, str]] = {
    # name: (module of its source, signature compiled ahead of time)
    "run": ("core", f"UniTuple(int64, 4)({_V}, int64[::1], {_V}, {_V}, {_V}, {_V}, float64, int64, {_M}, {_M})"),
    "dense_eval": ("core", f"void({_V}, {_M}, float64, {_V})"),
    "_fall": ("core", f"int64({_V}, {_M}, int64, int64, float64, {_V})"),
    "flex_acceleration": ("core", f"float64({_V}, {_V})"),
    "constants": ("dynamics", f"{_V}({_V})"),
    "accel_unlocked": ("dynamics", f"void({_V}, {_V}, {_V})"),
    "accel_locked": ("dynamics", f"void({_V}, {_V}, {_V})"),
    "foot_height": ("dynamics", f"UniTuple(float64, 2)({_V}, {_V})"),
    "point_kinematics": ("dynamics", f"Tuple(({_M}, float64[:, :, ::1]))({_V}, {_V})"),
    "kinetic_energy": ("dynamics", f"float64({_V}, {_V}, {_V})"),
    "potential_energy": ("dynamics", f"float64({_V}, {_V}, float64)"),
}
"""The kernels called from Python, each with the module that defines it and its signature."""

SOURCES: tuple[str, ...] = ("_layout.py", "_dop853_tableau.py", "dynamics.py", "core.py")
"""The files the kernels are compiled from (beside this module)."""

MODULE_PREFIX = "_kernels_aot_"
"""The compiled module's name is this and the start of :func:`source_hash`."""

__all__ = ["EXPORTS", "SOURCES", "MODULE_PREFIX", "source_hash", "module_name", "module_path", "jit_kernels",
           "load", "using_jit", *EXPORTS]

_HERE = Path(__file__).resolve().parent
_ENV = "KW_WALKER_KERNELS"


def processor_signature() -> str:
    """The machine's architecture and the instruction sets its processor offers (the ``flags``
    of /proc/cpuinfo, where Linux has it): what code compiled for this processor may use."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as info:
            flags = next((line.split(":", 1)[1].split() for line in info if line.startswith("flags")), [])
    except OSError:
        flags = []
    return platform.machine() + ":" + " ".join(sorted(flags))


def source_hash() -> str:
    """SHA-256 (hex) of the kernels' sources, their exported signatures and the processor's
    signature (:func:`processor_signature`)."""
    h = hashlib.sha256()
    for name in SOURCES:
        h.update((_HERE / name).read_bytes())
    h.update(repr(sorted(EXPORTS.items())).encode())
    h.update(processor_signature().encode())
    return h.hexdigest()


def module_name() -> str:
    """The name of the ahead-of-time compiled module of these sources (``_kernels_aot_`` + hash)."""
    return MODULE_PREFIX + source_hash()[:16]


def module_path(folder: Path = _HERE) -> Path:
    """Where that module is, or is built: the package's folder unless told."""
    return folder / (module_name() + EXTENSION_SUFFIXES[0])


def jit_kernels() -> dict[str, Callable]:
    """The exported kernels as numba's JIT compiles them (this imports numba)."""
    modules = {m: import_module(f".{m}", __package__) for m in ("core", "dynamics")}
    return {name: getattr(modules[m], name) for name, (m, _sig) in EXPORTS.items()}


def _select() -> tuple[dict[str, Callable], str]:
    """The kernels to run and their kind ("aot" or "jit"), saying on stderr why not the compiled ones."""
    choice = os.environ.get(_ENV, "")
    if choice not in ("", "aot", "jit"):
        raise ValueError(f"{_ENV}={choice!r}: expected 'aot' or 'jit' (or unset)")
    if choice == "jit":
        return jit_kernels(), "jit"
    name = module_name()
    try:
        module = import_module(f".{name}", __package__)
        return {n: getattr(module, n) for n in EXPORTS}, "aot"
    except ImportError as exc:
        others = sorted(p.name for p in _HERE.glob(MODULE_PREFIX + "*") if not p.name.startswith(name))
        if isinstance(exc, ModuleNotFoundError) and exc.name == f"{__package__}.{name}":
            why = (f"the compiled kernels ({', '.join(others)}) were built from other sources than these "
                   "or for another processor" if others
                   else "the kernels are not compiled ahead of time")
        else:
            why = f"the compiled kernels {name} could not be loaded ({exc})"
        print(f"kw_walker: {why}; numba's JIT runs them instead (about 1 s more at start-up). "
              f"Build them with: python -m kw_walker.aot", file=sys.stderr)
        return jit_kernels(), "jit"


def load() -> str:
    """Choose the kernels now, if not done yet (and with the JIT, import and compile them); return
    which ones run, "aot" or "jit". :mod:`.model` calls it at its import: a node's imports come
    before rclpy takes over SIGINT, so a Ctrl-C during a compilation still ends the process."""
    if "KIND" not in globals():
        active, kind = _select()
        globals().update(active, KIND=kind)  # the lookups that follow are plain attributes
    return globals()["KIND"]


def __getattr__(name: str) -> object:
    """The kernels (and ``KIND``: which ones run, "aot" or "jit"), chosen at the first use of one
    (:func:`load`): importing this module (as :mod:`.aot` does to build) loads and says nothing."""
    if name not in EXPORTS and name != "KIND":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    load()
    return globals()[name]


@contextmanager
def using_jit() -> Iterator[None]:
    """Inside the block, the JIT kernels run in place of the compiled ones (callers look them up
    here at each call)."""
    saved = {name: getattr(sys.modules[__name__], name) for name in EXPORTS}
    globals().update(jit_kernels())
    try:
        yield
    finally:
        globals().update(saved)
