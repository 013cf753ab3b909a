"""``lockstep``: the simulator and a controller for each of its vehicles in one process, in lock-step.

ROS 2's answer to the cost of messages between processes is composition: nodes that talk
at every step run in one process, where the middleware hands a message from publisher to
subscription in memory. A lock-step simulation is that case: each period the simulator's
state goes to the controller and its command comes back, nothing overlaps, and two
processes spend most of a period passing messages between them (docs/benchmarks.md,
"Lock-step with margin"). Here the nodes run on one executor in one process:

* ``simulator``, with ``time_mode`` ``lockstep``;
* for each vehicle of its ``vehicles`` (one at the root by default) a ``controller`` in that
  namespace, with ``lockstep:=true`` and ``control_rate`` = 1 / ``lockstep_period``.

Topics, services, the action and the parameters are those of the nodes run apart: ``ros2
topic echo``, the recorder, ``send_path`` and ``ros2 param`` see the same graph. The
controllers' clocks follow the states' stamps
(:class:`~asoc_ugv_control.controller_node.StateClock`): no node of the process needs
``use_sim_time`` (with it, a controller also takes ``/clock``: the same times, slower).

Parameters: ``--params-file`` (its ``/**`` block for every node, a ``simulator:`` section
for the simulator, a ``controller:`` section for the controller at the root),
``-p simulator:NAME:=VALUE``, ``-p controller:NAME:=VALUE`` (every controller, whatever
its namespace) or ``-p NAME:=VALUE`` (every node that declares NAME, e.g. ``vehicle.*``).
Set here, and refused if given: the simulator's ``time_mode``, the controllers' ``lockstep``
and ``control_rate``. ``-r`` rules are refused (the nodes' names and namespaces are set here).
"""

from __future__ import annotations

from typing import Any

from rclpy.parameter import Parameter

from asoc_ugv_sim.node_params import NodeContext, config_help, vehicle_help
from asoc_ugv_sim.node_runtime import run_node
from asoc_ugv_sim.params import ParameterError
from asoc_ugv_sim.simulator_node import SimulatorConfig, SimulatorNode

from .controller_node import ControllerConfig, ControllerNode

__all__ = ["NODES", "LockstepProcess", "main"]

NODES = ("simulator", "controller")
_SET_HERE = {"simulator": ("time_mode",), "controller": ("lockstep", "control_rate")}


def _refuse_set_here(context: Any) -> None:
    """Refuse a parameter the runner sets (in a ``-p`` rule or a params-file section for that node)."""
    if not isinstance(context, NodeContext):
        return
    for node, names in _SET_HERE.items():
        sections, qualified = context.for_node(node)
        given = set(qualified) | set(context.override_names)  # (override_names: the plain rules)
        given |= {key for _, _, values in sections for key in values}  # (/** and the node's own)
        for name in names:
            if name in given:
                raise ParameterError(f"{node}.{name}: set by lockstep (the simulator in lockstep, a controller "
                                     "per vehicle answering each state); do not give it")


class LockstepProcess(SimulatorNode):
    """The simulator of the process, holding its controllers (:attr:`companions`, one per vehicle).

    ``Node`` keyword arguments (``context``) go to every node.
    """

    def __init__(self, **kwargs: Any) -> None:
        _refuse_set_here(kwargs.get("context"))
        overrides = [*kwargs.pop("parameter_overrides", []), Parameter("time_mode", value="lockstep")]
        super().__init__(parameter_overrides=overrides, **kwargs)
        self.companions: list[ControllerNode] = []
        rate = 1.0 / self.config.lockstep_period
        try:
            for ns in self.config.namespaces:
                self.companions.append(ControllerNode(
                    namespace="/" + ns, parameter_overrides=[Parameter("lockstep", value=True),
                                                            Parameter("control_rate", value=rate)], **kwargs))
        except BaseException:
            self.on_shutdown()
            self.destroy_node()
            raise
        names = ", ".join(c.get_fully_qualified_name() for c in self.companions)
        self.get_logger().info(f"lockstep: simulator and {names} in one process")

    def on_exit(self) -> None:
        """Every controller's last words (zero torque)."""
        for ctl in self.companions:
            ctl.on_exit()

    def on_shutdown(self) -> None:
        """Destroy the controllers (the simulator is destroyed by the runner)."""
        for ctl in self.companions:
            ctl.destroy_node()
        self.companions = []


USAGE = f"""
usage: lockstep [--help] [--ros-args --params-file config/asoc_ugv.yaml -p simulator:NAME:=VALUE
                 -p controller:NAME:=VALUE -p NAME:=VALUE ...]

The simulator (time_mode lockstep) and a controller (lockstep:=true) for each of its vehicles in one
process: the same topics, services and parameters as the nodes run apart, several times faster per period.
Set here: simulator time_mode, controller lockstep and control_rate (1 / lockstep_period).
See docs/ros_interface.md.

simulator parameters:
{config_help(SimulatorConfig)}

controller parameters:
{config_help(ControllerConfig)}

both:
{vehicle_help()}
"""


def main(args: list[str] | None = None) -> int:
    """Entry point (``args`` as ``sys.argv``, program name first)."""
    return run_node("lockstep", USAGE, LockstepProcess, args, nodes=NODES)


if __name__ == "__main__":
    import sys

    sys.exit(main())
