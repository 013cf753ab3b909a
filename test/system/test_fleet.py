"""Two vehicles in one lock-step simulator, each with its own controller and path, over DDS.

One ``simulator`` process with ``vehicles:=[robot1, robot2]`` (robot2 starts 2 m to the left),
one ``controller`` per namespace (``-r __ns:=/robot1``: its relative names are the fleet's
topics), one ``send_path`` per namespace. Both paths complete, there is one /clock publisher,
and each vehicle ends at the end of its own path.
"""

from __future__ import annotations

from conftest import CONFIG, Processes, executable
from reliability_common import fleet_idle, fleet_paths_complete, probe, step_path

START = 60.0  # [s] bound for the nodes to come up on a loaded machine
PATHS = {"robot1": step_path(2), "robot2": step_path(1, y=2.0)}  # namespace: (send_path arguments, poses)


def test_two_vehicles_two_controllers_one_clock(processes: Processes) -> None:
    ros = ["--ros-args", "--params-file", str(CONFIG)]
    processes.start("simulator", [
        executable("simulator"), *ros, "-p", "simulator:time_mode:=lockstep", "-p", "simulator:log_period:=0.0",
        "-p", "simulator:vehicles:=[robot1, robot2]", "-p", "simulator:initial_poses:=[0.0, 0.0, 0.0, 0.0, 2.0, 0.0]",
    ])
    for ns in PATHS:
        processes.start(f"controller_{ns}", [executable("controller"), *ros, "-r", f"__ns:=/{ns}",
                                             "-p", "lockstep:=true", "-p", "use_sim_time:=true"])
    with probe("fleet_probe") as p:
        status, odom = fleet_idle(processes, p, PATHS, START)
        fleet_paths_complete(processes, p, status, odom, PATHS)
    for ns in PATHS:
        assert "path complete" in processes.log(f"controller_{ns}")
