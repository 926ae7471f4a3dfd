"""Build script of kw_walker: a plain Python package (``pip install ./kw_walker``, no ROS needed)
that is also an ament_python package, so that colcon builds it in a workspace."""
import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.install import install

PACKAGE = "kw_walker"


class InstallAndCompile(install):
    """``setup.py install`` (what colcon runs), then the kernels made ready in the installed copy.

    The module of the kernels compiled ahead of time (``_kernels_aot_<hash>``, built in the source
    tree by ``python -m kw_walker.aot``) is copied beside the installed modules: it is named after
    their sources, so the copy serves the install space, and a stale one is said and not used.
    numba keys its JIT cache to the module's file (the ``__pycache__`` beside it, checked against
    the file's time and size), so the cache filled in the source tree does not serve an install
    space: without a fill, a process from it that runs the JIT (no compiled module) compiles for
    about 10 s. The source tree's cache files, if any, are copied first: setuptools keeps the
    modules' times, so numba takes the entries that still match the installed modules and compiles
    the rest (20 s of CPU saved when the source tree was used before). Skipped for a staged install
    (``--root``: a wheel, a distribution package), whose files are copied again later.
    """

    def run(self) -> None:
        """Install, copy the compiled kernels, then import the installed copy (its folder as the
        working folder, so that it, not the source tree, is first on sys.path) and fill its JIT cache."""
        super().run()
        if self.root is None:
            source = Path(__file__).resolve().parent / PACKAGE
            installed = Path(self.install_lib) / PACKAGE
            for old in installed.glob("_kernels_aot_*"):  # of an earlier install's sources
                old.unlink()
            for module in sorted(source.glob("_kernels_aot_*.so")):
                shutil.copy2(module, installed / module.name)
            for cached in sorted((source / "__pycache__").glob("*.nb[ic]")):
                (installed / "__pycache__").mkdir(exist_ok=True)
                shutil.copy2(cached, installed / "__pycache__" / cached.name)
            subprocess.run([sys.executable, "-c", f"import {PACKAGE}; {PACKAGE}.compile_kernels()"],
                           cwd=self.install_lib, check=True)

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    python_requires=">=3.10",
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    # What the library imports (numba compiles the integrator; sympy derives the equations; yaml
    # reads parameter files; tqdm draws the sweeps' progress); dask's distributed only for
    # sweeps on a cluster (--scheduler); pytest for `colcon test` (it runs pytest for a package with a
    # "test" extra).
    install_requires=["numpy", "scipy", "sympy", "numba", "matplotlib", "pillow", "pyyaml", "tqdm"],
    extras_require={"dask": ["distributed"], "mp4": ["imageio_ffmpeg"], "test": ["pytest"]},
    zip_safe=False,  # numba writes its cache of compiled kernels next to the modules
    maintainer="Kneed walker maintainers",
    maintainer_email="maintainers@kneed-walker.invalid",
    description="The kneed passive dynamic walker model (thesis Chapter 3): derivation, hybrid simulation, "
                "fixed point, basin of attraction, rough terrain, the estimator's regressor; the kw_walker CLI.",
    license="Apache-2.0",
    cmdclass={"install": InstallAndCompile},
    entry_points={
        "console_scripts": [
            "kw_walker = kw_walker.cli:main",
        ],
    },
)
