"""Compile the kernels ahead of time: ``python -m kw_walker.aot [--out-dir DIR]``.

numba's ``pycc`` compiles the same numba functions the JIT runs (:data:`.kernels.EXPORTS`, from
:mod:`.dynamics` and :mod:`.core`) into one extension module, named after the hash of their
sources (:func:`.kernels.module_name`), which :mod:`.kernels` then loads without numba. It needs
a C compiler; it takes about 30 s of one CPU. Modules built from older sources are removed.
(``pycc`` is deprecated in numba, but is its one way to a module that loads without numba.)
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import warnings
from importlib import import_module
from pathlib import Path

from . import kernels

__all__ = ["build", "main"]


def build(out_dir: Path | None = None) -> Path:
    """Compile the exported kernels into ``out_dir`` (default: the package's folder), unless the
    module of these sources is there already; remove the modules of other sources; return its path.

    The compiler runs in a process of its own with an empty numba cache: numba's cache of a
    kernel is not invalidated by a change in a kernel it calls from another file, so compiling
    from it could put older code into the module.
    """
    out_dir = Path(out_dir).resolve() if out_dir is not None else Path(kernels.__file__).resolve().parent
    target = kernels.module_path(out_dir)
    if not target.exists():
        with tempfile.TemporaryDirectory(dir=out_dir) as tmp:  # built aside, then moved in whole
            package_parent = Path(kernels.__file__).resolve().parents[1]  # this copy of kw_walker first on sys.path
            subprocess.run([sys.executable, "-c", f"from kw_walker.aot import _compile; _compile({tmp!r})"],
                           cwd=package_parent, env={**os.environ, "NUMBA_CACHE_DIR": tmp}, check=True)
            Path(tmp, target.name).replace(target)
    for old in out_dir.glob(kernels.MODULE_PREFIX + "*"):
        if old != target:
            old.unlink()
    return target


def _compile(out_dir: str) -> None:
    """pycc's compilation of :data:`.kernels.EXPORTS` into ``out_dir`` (run by :func:`build`)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's deprecation notice: said in the module's docstring
        from numba.pycc import CC
    modules = {m: import_module(f".{m}", __package__) for m in ("core", "dynamics")}
    cc = CC(kernels.module_name())
    cc.output_dir = out_dir
    cc.target_cpu = "host"  # as the JIT compiles; the module's name carries the processor's signature
    for name, (module, signature) in kernels.EXPORTS.items():
        cc.export(name, signature)(getattr(modules[module], name).py_func)
    cc.compile()


def main(argv: list[str] | None = None) -> int:
    """The command: build, print the module's path and the time taken."""
    ap = argparse.ArgumentParser(prog="python -m kw_walker.aot", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out-dir", type=Path, help="folder of the module (default: the kw_walker package's)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        path = build(args.out_dir)
    except (OSError, subprocess.CalledProcessError) as exc:  # a folder that cannot be written, no compiler
        print(f"python -m kw_walker.aot: {exc}", file=sys.stderr)
        return 1
    print(f"{path} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
