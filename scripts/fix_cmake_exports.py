"""Point the ROS 2 wheels' generated cmake exports at this venv's Python and numpy.

The Kilted wheels were built in a manylinux image, and their
``share/**/*__rosidl_generator_pyExport.cmake`` files name that image's Python include folder
and numpy include folder. cmake refuses to generate a build that includes a non-existent path,
so a package that depends on their interfaces (kw_msgs) cannot be built until the two folders
are rewritten to this interpreter's own. Run with the venv's Python; the rewrite is idempotent.
"""
from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

import numpy

# An include folder of some CPython 3.11 that is not this one, and numpy's include folder below
# some site-packages: the two kinds of path the wheels' build machine left behind.
PYTHON_INCLUDE = re.compile(r"/[^;\"\s]*/include/python3\.11")
NUMPY_INCLUDE = re.compile(r"/[^;\"\s]*/site-packages/numpy/(?:_core|core)/include")


def fix_file(path: Path, python_include: str, numpy_include: str) -> bool:
    """Rewrite one export file in place; return whether it changed."""
    text = path.read_text()
    fixed = NUMPY_INCLUDE.sub(numpy_include, text)
    fixed = PYTHON_INCLUDE.sub(python_include, fixed)
    if fixed != text:
        path.write_text(fixed)
        return True
    return False


def main(argv: list[str]) -> int:
    """Fix every export file below the prefix given as the only argument."""
    if len(argv) != 2:
        print("usage: fix_cmake_exports.py VENV_PREFIX", file=sys.stderr)
        return 2
    prefix = Path(argv[1])
    python_include = sysconfig.get_paths()["include"]
    numpy_include = numpy.get_include()
    files = sorted((prefix / "share").glob("**/*__rosidl_generator_pyExport.cmake"))
    if not files:
        print(f"fix_cmake_exports: no *__rosidl_generator_pyExport.cmake below {prefix / 'share'}", file=sys.stderr)
        return 1
    changed = sum(fix_file(f, python_include, numpy_include) for f in files)
    print(f"fix_cmake_exports: {len(files)} export files, {changed} rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
