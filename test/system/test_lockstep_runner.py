"""``lockstep``: the simulator and one controller per vehicle in one process, over the same topics.

One ``lockstep`` process with ``vehicles:=[robot1, robot2]``: each controller in its vehicle's
namespace tracks its own path (sent by ``send_path`` from another process) to completion,
there is one /clock publisher and the per-node parameter rules reach the nodes they name.
Its command line refuses what it sets itself (``time_mode``, ``lockstep``, ``control_rate``),
``-r`` rules and a ``-p`` no node declares.
"""

from __future__ import annotations

import subprocess

import pytest
from conftest import CONFIG, Processes, executable
from rcl_interfaces.srv import GetParameters
from reliability_common import fleet_idle, fleet_paths_complete, probe, step_path, wait

START = 60.0  # [s] bound for the nodes to come up on a loaded machine
PATHS = {"robot1": step_path(1), "robot2": step_path(1, y=2.0)}  # namespace: (send_path arguments, poses)


def _parameters(node: object, service: str, names: list[str]) -> list[object]:
    """Values of ``names`` from a node's get_parameters service (bounded waits)."""
    client = node.create_client(GetParameters, service)  # type: ignore[attr-defined]
    assert client.wait_for_service(timeout_sec=30.0), service
    future = client.call_async(GetParameters.Request(names=names))
    assert wait(future.done, 30.0), service
    return list(future.result().values)


def test_one_process_two_vehicles_two_controllers_one_clock(processes: Processes) -> None:
    processes.start("lockstep", [
        executable("lockstep"), "--ros-args", "--params-file", str(CONFIG), "-p", "simulator:log_period:=0.0",
        "-p", "simulator:vehicles:=[robot1, robot2]", "-p", "simulator:initial_poses:=[0.0, 0.0, 0.0, 0.0, 2.0, 0.0]",
        "-p", "controller:max_accel:=2.0", "-p", "kp:=4.0",  # every controller; plain: the node that declares it
    ])
    with probe("lockstep_probe") as p:
        status, odom = fleet_idle(processes, p, PATHS, START)
        for ns in PATHS:
            values = _parameters(p.node, f"/{ns}/controller/get_parameters",
                                 ["max_accel", "kp", "lockstep", "control_rate", "use_sim_time"])
            assert [v.double_value for v in values[:2]] == [2.0, 4.0]
            assert values[2].bool_value and values[3].double_value == 200.0 and not values[4].bool_value
        sim = _parameters(p.node, "/simulator/get_parameters", ["time_mode"])
        assert sim[0].string_value == "lockstep"
        fleet_paths_complete(processes, p, status, odom, PATHS)
    processes.stop_all()
    log = processes.log("lockstep")
    assert log.count("path complete") == 2, log
    assert "lockstep: simulator and /robot1/controller, /robot2/controller in one process" in log
    assert log.count("zero torque sent on shutdown") == 2, log


@pytest.mark.parametrize(("rule", "message"), [
    (["-p", "simulator:time_mode:=wall"], "simulator.time_mode: set by lockstep"),
    (["-p", "controller:control_rate:=100.0"], "controller.control_rate: set by lockstep"),
    (["-p", "lockstep:=false"], "controller.lockstep: set by lockstep"),
    (["-r", "__ns:=/robot1"], "-r rules are not for lockstep"),
    (["-p", "kpp:=3.0"], "unknown parameter 'kpp' (did you mean 'kp'?)"),
    (["-p", "controller:torqe_limit:=3.0"], "unknown parameter 'torqe_limit' (did you mean 'torque_limit'?)"),
])
def test_the_command_line_refuses_what_lockstep_sets_and_what_no_node_takes(
        ros_env: dict[str, str], rule: list[str], message: str) -> None:
    run = subprocess.run([executable("lockstep"), "--ros-args", "--params-file", str(CONFIG), *rule],
                         capture_output=True, text=True, timeout=120, env=ros_env, check=False)
    assert run.returncode == 2, (run.stdout, run.stderr)
    assert message in run.stderr, run.stderr
    assert "Traceback" not in run.stderr
