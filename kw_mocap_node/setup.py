"""Build script of the kw_mocap_node ament_python package."""
from setuptools import find_packages, setup

PACKAGE = "kw_mocap_node"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["**/*.yaml", "**/*.urdf", "**/*.json"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs pytest for a package with this extra
    zip_safe=True,
    maintainer="Kneed walker maintainers",
    maintainer_email="maintainers@kneed-walker.invalid",
    description="Vicon CSV and C3D ingest, sagittal projection, derivatives, replay and parameter estimation for the kneed walker.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "kw_mocap_node = kw_mocap_node.mocap_node:main",
            "kw_estimate = kw_mocap_node.estimate_cli:main",
            "kw_mocap_info = kw_mocap_node.info_cli:main",
        ],
    },
)
