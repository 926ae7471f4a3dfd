"""Build script of the kw_tools ament_python package."""
from setuptools import find_packages, setup

PACKAGE = "kw_tools"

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
    description="ros2cli's verbs (topics, nodes, services, parameters, interfaces), rosbag2 recording and playback, bringup and the Foxglove live view for the kneed walker stack.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "kw_topic = kw_tools.topic:main",
            "kw_node = kw_tools.node:main",
            "kw_service = kw_tools.service:main",
            "kw_param = kw_tools.param:main",
            "kw_interface = kw_tools.interface:main",
            "kw_record = kw_tools.record:main",
            "kw_play = kw_tools.play:main",
            "kw_bringup = kw_tools.bringup:main",
            "kw_foxglove = kw_tools.foxglove_node:main",
        ],
    },
)
