"""Build script of the kw_sim_node ament_python package."""
from setuptools import find_packages, setup

PACKAGE = "kw_sim_node"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["**/*.yaml", "**/*.urdf", "**/*.json"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/urdf", ["urdf/kneed_walker.urdf"]),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs pytest for a package with this extra
    zip_safe=True,
    maintainer="Kneed walker maintainers",
    maintainer_email="maintainers@kneed-walker.invalid",
    description="The kneed passive dynamic walker simulated live on ROS 2: the simulation node (the model is kw_walker).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "kw_sim_node = kw_sim_node.entry:main",
        ],
    },
)
