"""Build script of the kw_contract ament_python package."""
from setuptools import find_packages, setup

PACKAGE = "kw_contract"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs pytest for a package with this extra
    zip_safe=True,
    maintainer="Kneed walker maintainers",
    maintainer_email="maintainers@kneed-walker.invalid",
    description="What crosses the kneed walker stack's process boundaries: topic and service names, QoS, "
                "state codes, joint and leg-pair conventions, and the helpers every node shares.",
    license="Apache-2.0",
)
