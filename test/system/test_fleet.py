"""Two vehicles in one lock-step simulator, each with its own controller and path, over DDS.

One ``simulator`` process with ``vehicles:=[robot1, robot2]`` (robot2 starts 2 m to the left),
one ``controller`` per namespace (``-r __ns:=/robot1``: its relative names are the fleet's
topics), one ``send_path`` per namespace. Both paths complete, there is one /clock publisher,
and each vehicle ends at the end of its own path.
"""

from __future__ import annotations

import math

import numpy as np
from conftest import CONFIG, Processes, executable
from nav_msgs.msg import Odometry
from reliability_common import LATCHED, probe, wait
from std_msgs.msg import String

from asoc_ugv_control.shapes import make_path

START = 60.0  # [s] bound for the nodes to come up on a loaded machine
PATHS = {  # namespace: (send_path arguments, poses of that path)
    "robot1": (["step", "--size", "1.0", "--steps", "2"], make_path("step", size=1.0, steps=2)),
    "robot2": (["step", "--size", "1.0", "--steps", "1", "--y", "2.0"],
               make_path("step", size=1.0, steps=1) + np.array([0.0, 2.0, 0.0])),
}


def _odom(m: Odometry) -> tuple[float, float]:
    return m.pose.pose.position.x, m.pose.pose.position.y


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
        status = {ns: p.record(String, f"/{ns}/controller/status", LATCHED, keep=lambda m: m.data) for ns in PATHS}
        odom = {ns: p.record(Odometry, f"/{ns}/odom", keep=_odom) for ns in PATHS}
        assert wait(lambda: all(s.messages and s.messages[-1] == "idle" for s in status.values()), START), \
            processes.dump_logs()
        assert p.node.count_publishers("/clock") == 1
        for ns, (args, _) in PATHS.items():
            sender = processes.start(f"send_path_{ns}", [executable("send_path"), *args, "--wait", "30",
                                                         "--ros-args", "-r", f"__ns:=/{ns}"])
            assert sender.wait(timeout=60) == 0, processes.log(f"send_path_{ns}")
        assert wait(lambda: all(s.messages and s.messages[-1] == "complete" for s in status.values()), 120.0), \
            ({ns: s.messages for ns, s in status.items()}, processes.dump_logs())
        assert p.node.count_publishers("/clock") == 1
        for ns, (_, poses) in PATHS.items():
            x, y = odom[ns].messages[-1]
            assert math.hypot(x - poses[-1, 0], y - poses[-1, 1]) < 0.05, (ns, (x, y), poses[-1])
            assert "tracking" in status[ns].messages
    for ns in PATHS:
        assert "path complete" in processes.log(f"controller_{ns}")
