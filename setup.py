"""ament_python build of the asoc_ugv package (both Python packages)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "asoc_ugv"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["asoc_ugv_sim", "asoc_ugv_sim.*", "asoc_ugv_control", "asoc_ugv_control.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*.urdf")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="asoc_ugv maintainers",
    maintainer_email="maintainers@asoc-ugv.dev",
    description="Simulation and control of omnidirectional ASOC ground vehicles.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            # ROS nodes (ros2 run asoc_ugv <name>)
            "simulator = asoc_ugv_sim.simulator_node:main",
            "controller = asoc_ugv_control.controller_node:main",
            "lockstep = asoc_ugv_control.lockstep_runner:main",
            "send_path = asoc_ugv_control.send_path:main",
            "recorder = asoc_ugv_sim.recorder_node:main",
            "replay = asoc_ugv_sim.replay_node:main",
            "viewer = asoc_ugv_control.viewer_node:main",
            # Offline tools
            "analyze = asoc_ugv_control.analyze:main",
            "reproduce = asoc_ugv_control.reproduce:main",
            "simulate = asoc_ugv_sim.cli:main",
            "run_demo = asoc_ugv_control.demo:main",
            "sweep = asoc_ugv_control.sweep:main",
        ],
    },
)
