"""Build script of the kw_controller_node ament_python package."""
from setuptools import find_packages, setup

PACKAGE = "kw_controller_node"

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
    description="The walker's four-state knee-clutch controller, its serial and CAN board adapters, and a board emulator.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "kw_controller_node = kw_controller_node.controller_node:main",
            "kw_board_emulator = kw_controller_node.emulator_node:main",
        ],
    },
)
