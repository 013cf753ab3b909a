"""``simulator``: the ASOC vehicle model as a ROS 2 node (ground truth, wheel odometry, joint states).

Integrates the forward dynamics (``AsocModel.step``, RK4 at ``physics_rate``)
under the wheel torques received on ``/wheel_torque_controller/commands``
(std_msgs/Float64MultiArray, 2n values [N m], joint order of docs/architecture.md, as
ros2_control's forward effort controller takes them) and publishes

* ``/odom`` (nav_msgs/Odometry): ground truth, ``odom`` -> ``base_link``, twist in
  ``base_link`` (REP 105);
* ``/wheel_odom`` (nav_msgs/Odometry): dead reckoning from the wheel angle
  increments and the swivel angles only (eq. (5) inverted by least squares, see
  :class:`asoc_ugv_sim.wheel_odometry.WheelOdometry`);
* ``/joint_states`` (sensor_msgs/JointState): n swivel joints (``alpha_i - phi``
  wrapped, rate, effort 0) then 2n wheel joints (angle, rate, applied torque);
* ``/clock`` in the ``sim`` and ``lockstep`` time modes; ``/diagnostics``;
* ``/tf`` (tf2_msgs/TFMessage) with every state (lockstep: every ``tf_decimation``-th, by
  default every 20 ms of simulated time; ``/wheel_odom`` likewise), same stamp: ``odom`` -> ``base_link``
  (ground truth, or the wheel odometry with ``tf_odometry: wheel``) and every moving
  joint (swivels, wheels); ``/tf_static`` (``base_link`` -> ``chassis``) and
  ``robot_description`` (std_msgs/String, the URDF of :mod:`asoc_ugv_sim.urdf`), both
  transient local, once; ``tf_frame_prefix`` goes before every frame (a fleet). The
  transforms are ROS-free, in :mod:`asoc_ugv_sim.transforms`.

A fleet: with ``vehicles:=[robot1, robot2]`` one process simulates every vehicle (a
:class:`~asoc_ugv_sim.fleet.Fleet`, ROS-free; per-vehicle publishers in
:mod:`asoc_ugv_sim.vehicle_output`) on one step counter and one ``/clock``; each vehicle's
topics and services are under its namespace (``robot1/odom``, ``robot1/simulator/reset``, ...),
its frames prefixed by it, its initial pose from ``initial_poses``. In lockstep the fleet steps
once every vehicle's command for the period has come.

Service ``/simulator/reset`` (std_srvs/Trigger): back to the initial pose, at rest; each reset
is announced on ``/simulator/resets`` (std_msgs/UInt32, reliable, transient local, depth 1: the
number of resets since the start, 0 at the start), published after the state is reset and
before the next state, so that a controller drops the reference it was tracking.

Time modes (parameter ``time_mode``), see docs/ros_interface.md:

``wall``
    Real time. A timer at the publish rate catches up the physics steps due
    since the last tick (a command that arrives first catches up to its arrival,
    so it takes effect at the next physics step, not at the next tick). Stamps
    are ROS (system) time. Real-time factor and late steps in /diagnostics and
    in a periodic log line.
``sim``
    Paced like ``wall``, but stamps are simulation time from 0 and ``/clock`` is
    published: other nodes run with ``use_sim_time:=true``.
``lockstep``
    Deterministic. The state at t_k is published (``/clock``, ``/odom``,
    ``/joint_states``, decimated ``/wheel_odom`` and ``/tf``, one stamp), then the simulator
    waits for one command (per vehicle), applies it for ``lockstep_period`` and publishes t_{k+1}. While
    it waits it republishes the current state every ``discovery_period`` of wall
    time (start-up discovery, a restarted controller). Runs as fast as the two
    processes can go.

Command checks: a command older than ``command_timeout`` (time since it
arrived) is dropped and the wheels are braked (``brake_torque``, ``brake_gain``)
until the vehicle stands, then the torque is zero; a message of the wrong length or with a non-finite
value is rejected (throttled warning, counted; in lockstep the period runs with
zero torque, so that the loop goes on). The wheel motors have a torque-speed envelope
(``torque_limit`` the stall torque, ``wheel_speed_limit`` the no-load speed, see
:mod:`asoc_ugv_sim.actuators`): commands beyond it at their arrival are counted and warned
about, and every physics step gets the command clamped to the envelope at that step's wheel
speeds. These rules are ROS-free, in :mod:`asoc_ugv_sim.command_gate`; the pacing of the wall
and sim modes is :class:`~asoc_ugv_sim.pacing.Pacer`.

Fail-safe warnings: the vehicle faster than ``max_speed_warning`` (throttled); more than one
publisher on the command topic (once per set of publishing nodes, naming them; checked at
every diagnostics period).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, UInt32
from std_srvs.srv import Trigger

from . import interface
from .cdr_templates import clock_template
from .command_gate import CommandGate
from .conversions import ns_to_stamp
from .fleet import Fleet, MotorSettings, VehicleSlot, fleet_poses, vehicle_namespaces
from .model import AsocModel
from .node_params import config_help, declare_config, declare_vehicle_params, param, vehicle_help
from .node_runtime import run_node
from .pacing import Pacer
from .params import ParameterError
from .sensor_params import WheelOdometryParams
from .state_codec import StateDecodeError, decode_float64_array
from .vehicle_output import VehicleOutput, vehicle_topic

__all__ = ["SimulatorConfig", "SimulatorNode", "main"]

TIME_MODES = ("wall", "sim", "lockstep")
TF_ODOMETRY = ("ground_truth", "wheel")
_RTF_WARN = 0.95  # wall/sim: /diagnostics warns below this real-time factor


@dataclass(frozen=True)
class SimulatorConfig:
    """Parameters of the simulator node (read once at start-up)."""

    time_mode: str = param("wall", "time source and pacing: wall, sim (publishes /clock) or lockstep",
                           choices=TIME_MODES)
    model: str = param("exact", "dynamics variant of the plant", choices=("exact", "paper"))
    physics_rate: float = param(1000.0, "RK4 integration rate", unit="Hz", lo=10.0, hi=100000.0)
    lockstep_period: float = param(0.005, "lockstep: simulated time per command (a whole number of physics steps)",
                                   unit="s", lo=1e-4, hi=1.0)
    publish_rate: float = param(100.0, "wall/sim: rate of /odom, /wheel_odom, /joint_states", unit="Hz",
                                lo=1.0, hi=1000.0)
    clock_rate: float = param(200.0, "sim: rate of /clock (keep it >= the controller's control_rate)", unit="Hz",
                              lo=1.0, hi=1000.0)
    command_timeout: float = param(0.25, "wall/sim: a command older than this means zero torque", unit="s",
                                   lo=0.001, hi=3600.0)
    torque_limit: float = param(
        10.0, "stall torque of each wheel motor at the wheel: |tau| <= torque_limit (1 - |omega| / wheel_speed_limit) "
        "while driving, up to torque_limit while braking; an assumed 24 V DC gearmotor, 6x the paper's peak 1.6 N m "
        "(docs/model.md, Actuators)", unit="N m", gt=0.0, allow_inf=True)
    wheel_speed_limit: float = param(
        75.0, "no-load speed of each wheel motor: no drive torque beyond it (75 rad/s: 6 m/s at r = 0.08 m, twice the "
        "paper's 3 m/s; docs/model.md, Actuators)", unit="rad/s", gt=0.0, allow_inf=True)
    max_speed_warning: float = param(10.0, "warn (throttled) while the vehicle is faster than this", unit="m/s",
                                     gt=0.0, allow_inf=True)
    brake_torque: float = param(2.0, "wall/sim: after a command timeout the motor drivers brake each wheel with up to "
                                "this torque (0: coast)", unit="N m", lo=0.0, hi=1e6)
    brake_gain: float = param(1.0, "wall/sim: brake torque per wheel speed, -gain * omega clipped to brake_torque",
                              unit="N m s/rad", gt=0.0, hi=1e6)
    initial_x: float = param(0.0, "initial and reset position X", unit="m", lo=-1e6, hi=1e6)
    initial_y: float = param(0.0, "initial and reset position Y", unit="m", lo=-1e6, hi=1e6)
    initial_yaw: float = param(0.0, "initial and reset heading phi", unit="rad", lo=-math.pi, hi=math.pi)
    initial_swivel: float = param(0.0, "initial and reset swivel angle alpha_i - phi of every caster", unit="rad",
                                  lo=-math.pi, hi=math.pi)
    discovery_period: float = param(0.5, "lockstep: republish the state this often while no command comes", unit="s",
                                    lo=0.01, hi=60.0)
    history_depth: int = param(
        1000, "samples each state publisher keeps for a slow reader (reliable, keep-last): a reader (a recorder) "
        "may fall this many states behind before it loses one; 1000 is 1.5 s of lock-step at 650 states/s, "
        "10 s at publish_rate 100 Hz", lo=10, hi=100_000)
    max_catchup: float = param(0.25, "wall/sim: most simulated time computed in one go; beyond it the simulation "
                               "falls behind real time (slips)", unit="s", lo=0.01, hi=10.0)
    diagnostics_period: float = param(1.0, "period of /diagnostics", unit="s", lo=0.1, hi=3600.0)
    log_period: float = param(10.0, "period of the status log line (0: never)", unit="s", lo=0.0, hi=3600.0)
    publish_tf: bool = param(True, "publish /tf with every state, /tf_static and robot_description (false: leave "
                             "them to robot_state_publisher on /joint_states)")
    tf_odometry: str = param("ground_truth", "pose of odom -> base_link on /tf: ground_truth (as /odom) or wheel "
                             "(as /wheel_odom)", choices=TF_ODOMETRY)
    tf_frame_prefix: str = param("", "put before every frame of /tf, /tf_static, robot_description, /odom and "
                                 "/wheel_odom, e.g. robot1/ for a fleet (a '/' is added at the end); with vehicles, "
                                 "before each vehicle's namespace")
    # A fleet in one simulator (asoc_ugv_sim.fleet) and the rates of the auxiliary topics.
    vehicles: tuple[str, ...] = param(
        [], "namespaces of the vehicles this simulator runs, e.g. [robot1, robot2]: one process and one /clock, each "
        "vehicle's topics and services under its namespace, its frames prefixed by it; the vehicle.* parameters are "
        "shared, the vehicles do not collide; empty: one vehicle at the root")
    initial_poses: tuple[float, ...] = param(
        [], "with vehicles: initial and reset pose of each, x0, y0, yaw0, x1, y1, yaw1, ... [m, m, rad]; empty: every "
        "vehicle at initial_x, initial_y, initial_yaw")
    wheel_odom_decimation: int = param(
        0, "publish /wheel_odom with every k-th state; 0: every state in wall and sim, in lockstep every 20 ms of "
        "simulated time (every 4th state at 5 ms periods)", lo=0, hi=100_000)
    tf_decimation: int = param(
        0, "publish /tf with every k-th state; 0: every state in wall and sim, in lockstep every 20 ms of simulated "
        "time (every 4th state at 5 ms periods)", lo=0, hi=100_000)

    def __post_init__(self) -> None:
        steps = self.lockstep_period * self.physics_rate
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps) or round(steps) < 1:
            raise ParameterError(
                f"lockstep_period: must be a whole number of physics steps of 1/physics_rate "
                f"({1.0 / self.physics_rate:g} s), got {self.lockstep_period!r} s ({steps:g} steps)"
            )
        if self.tick_rate > self.physics_rate:
            raise ParameterError(
                f"publish_rate/clock_rate: must not exceed physics_rate ({self.physics_rate:g} Hz), "
                f"got {self.tick_rate:g} Hz"
            )
        fleet_poses(self.initial_poses, len(self.namespaces), (self.initial_x, self.initial_y, self.initial_yaw))

    @property
    def namespaces(self) -> tuple[str, ...]:
        """The vehicles' namespaces, ``("",)`` for one vehicle at the root (``fleet.vehicle_namespaces``)."""
        return vehicle_namespaces(self.vehicles)

    @property
    def poses(self) -> list[tuple[float, float, float]]:
        """Initial pose (X [m], Y [m], yaw [rad]) of each vehicle."""
        return fleet_poses(self.initial_poses, len(self.namespaces), (self.initial_x, self.initial_y, self.initial_yaw))

    def vehicle_prefix(self, namespace: str) -> str:
        """Frame prefix of the vehicle ``namespace``: ``tf_frame_prefix``, then the namespace and '/' (if any)."""
        return self.frame_prefix + (namespace + "/" if namespace else "")

    def every(self, decimation: int) -> int:
        """Publish with every so many states: ``decimation``, or its default (0) for the time mode."""
        if decimation > 0:
            return decimation
        return max(1, round(0.02 / self.lockstep_period)) if self.time_mode == "lockstep" else 1

    @property
    def frame_prefix(self) -> str:
        """``tf_frame_prefix`` as frame names take it: no leading '/', one trailing '/' unless empty."""
        prefix = self.tf_frame_prefix.strip("/")
        return prefix + "/" if prefix else ""

    @property
    def substeps(self) -> int:
        """Physics steps per lockstep period."""
        return round(self.lockstep_period * self.physics_rate)

    @property
    def tick_rate(self) -> float:
        """Rate [Hz] of the pacing timer in wall and sim modes."""
        return max(self.publish_rate, self.clock_rate) if self.time_mode == "sim" else self.publish_rate


def _physics_status(name: str, stats: dict[str, float | int | str], lockstep: bool) -> DiagnosticStatus:
    """Build the /diagnostics status from :meth:`SimulatorNode.statistics`: WARN on late steps or a slow wall clock."""
    rtf = float(stats["real_time_factor"])
    late_window = stats["late_steps_window"]
    status = DiagnosticStatus()
    status.name = name
    status.hardware_id = "asoc_ugv_sim"
    late = late_window > 0 or (not lockstep and rtf < _RTF_WARN)
    status.level = DiagnosticStatus.WARN if late else DiagnosticStatus.OK
    if lockstep:
        status.message = f"lockstep, {rtf:.2f} x real time"
    else:
        status.message = f"real-time factor {rtf:.2f}, {late_window} late steps"
    status.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v)) for k, v in stats.items()]
    return status


def _clamp_text(gate: CommandGate) -> str:
    """Return the warning for a command beyond the motor envelope, with the limits and the count so far."""
    motor = gate.motor
    return (f"torque command clamped to the motor limits (stall torque {motor.stall_torque:g} N m, no-load speed "
            f"{motor.no_load_speed:g} rad/s); values clamped so far: {gate.clamped_values}")


def _speed_text(vx: float, vy: float, limit: float) -> str:
    """Return the warning for a vehicle faster than ``max_speed_warning`` (velocity [m/s], limit [m/s])."""
    return (f"vehicle speed {math.hypot(vx, vy):.3g} m/s exceeds max_speed_warning {limit:g} m/s: "
            "check the torque commands and the motor limits")


def _who(slot: VehicleSlot) -> str:
    """The start of a log line about one vehicle: '' for the vehicle at the root, else ``robot1: ``."""
    return f"{slot.name}: " if slot.name else ""


def _check_command_sources(node: Node, last: tuple[str, ...], command: str = interface.COMMAND) -> tuple[str, ...]:
    """Warn once per set of nodes when more than one publishes on the command topic; return the set now.

    Two controllers (or a controller and a replay) feeding one vehicle make the applied
    torque flip between them at their rates, with no error anywhere else.
    """
    topic = node.resolve_topic_name(command)
    infos = node.get_publishers_info_by_topic(topic)
    sources = tuple(sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos))
    if len(sources) > 1 and sources != last:
        node.get_logger().warning(
            f"{len(sources)} publishers on {topic}: {', '.join(sources)}; the torques applied switch between them "
            "(one controller per vehicle)"
        )
    return sources


def _statistics(node: SimulatorNode, slots: Sequence[VehicleSlot], sources: int) -> dict[str, float | int | str]:
    """The /diagnostics figures of ``slots`` (summed over them) with the node's time and pacing figures."""
    pacer = node.pacer
    return {
        "time_mode": node.config.time_mode,
        "sim_time_s": node.fleet.sim_time,
        "steps": node.fleet.k,
        "real_time_factor": node.rtf,
        "late_steps": pacer.late,
        "late_steps_window": pacer.late_window,
        "max_lateness_ms": 1e3 * pacer.max_lateness,
        "slips": pacer.slips,
        "commands_accepted": sum(s.gate.accepted for s in slots),
        "commands_rejected_length": sum(s.gate.rejected_length for s in slots),
        "commands_rejected_nonfinite": sum(s.gate.rejected_nonfinite for s in slots),
        "torque_values_clamped": sum(s.gate.clamped_values for s in slots),
        "command_timeouts": sum(s.timeout.timeouts for s in slots),
        "resets": sum(s.resets for s in slots),
        "command_publishers": sources,
    }


class SimulatorNode(Node):
    """The simulator; see the module docstring. ``Node`` kwargs (e.g. ``context``) pass through.

    The vehicles are a ROS-free :class:`~asoc_ugv_sim.fleet.Fleet` (one slot at the root by
    default); each has a :class:`~asoc_ugv_sim.vehicle_output.VehicleOutput` (its publishers),
    a command subscription and a reset service.
    """

    def __init__(self, node_name: str = "simulator", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.config = cfg = declare_config(self, SimulatorConfig)
        self.sensors = declare_config(self, WheelOdometryParams)
        self.vehicle = declare_vehicle_params(self)
        self.model = AsocModel(self.vehicle, cfg.model)
        self.n = self.model.n
        self._dt = 1.0 / cfg.physics_rate
        self._lockstep = cfg.time_mode == "lockstep"
        self._sim_stamps = cfg.time_mode != "wall"
        motor = MotorSettings(cfg.torque_limit, cfg.wheel_speed_limit, cfg.command_timeout * cfg.physics_rate,
                              cfg.brake_torque, cfg.brake_gain)
        self.fleet = Fleet(self.model, cfg.namespaces, cfg.poses, dt=self._dt, swivel=cfg.initial_swivel, motor=motor,
                           substeps=cfg.substeps, sensors=self.sensors.sensor_config())

        # wall/sim pacing; in wall mode stamp = _ros0 + slip + t, from the system clock (the simulator
        # is the clock source of the sim and lockstep modes, so its own use_sim_time must not matter)
        self.pacer = Pacer(cfg.physics_rate, 1.0 / cfg.tick_rate, cfg.max_catchup, time.monotonic())
        self._ros0_ns = RosClock(clock_type=ClockType.SYSTEM_TIME).now().nanoseconds
        self._window_wall = time.monotonic()
        self._window_k = 0
        self.rtf = float("nan")
        self._next_publish = 0.0
        self._next_clock = 0.0
        self._last_publish_wall = 0.0
        self._published = 0  # states published in wall/sim mode (the decimation counts them)
        self._sources: list[tuple[str, ...]] = [() for _ in self.fleet.slots]  # command publishers, last check
        self._create_interfaces()

        names = ", ".join(s.name for s in self.fleet.slots)
        self.get_logger().info(
            f"simulator: {self.n} casters, model {cfg.model}, time mode {cfg.time_mode}, "
            f"physics {cfg.physics_rate:g} Hz"
            + (f", lockstep period {cfg.lockstep_period:g} s ({cfg.substeps} steps)" if self._lockstep else
               f", publishing at {cfg.publish_rate:g} Hz")
            + (f", {len(self.fleet)} vehicles: {names}" if names else "")
        )
        if self._lockstep:
            self._publish_states()

    def _create_interfaces(self) -> None:
        """Create the publishers, the vehicles' outputs, command subscriptions, reset services, and the timers."""
        cfg = self.config
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Publishers keep history_depth samples: a reliable KEEP_LAST writer drops what a slow
        # reader (a recorder on a loaded machine, lock-step at several hundred states/s) has not
        # acknowledged yet; 10 would be 15 ms of lock-step output.
        out = QoSProfile(depth=cfg.history_depth, reliability=ReliabilityPolicy.RELIABLE)
        self._pub_diag = self.create_publisher(DiagnosticArray, interface.DIAGNOSTICS, out)
        self._pub_clock = self.create_publisher(Clock, interface.CLOCK_TOPIC, out) if self._sim_stamps else None
        self._clock = clock_template()
        self.outputs = [
            VehicleOutput(self, self.model, slot.name, cfg.vehicle_prefix(slot.name), depth=cfg.history_depth,
                          stamp_ns=self._stamp_ns(), publish_tf=cfg.publish_tf,
                          wheel_odom_every=cfg.every(cfg.wheel_odom_decimation), tf_every=cfg.every(cfg.tf_decimation))
            for slot in self.fleet.slots
        ]
        for slot, output in zip(self.fleet.slots, self.outputs, strict=True):
            output.prepare(slot)  # (the compiled message writer loaded now: seconds on a fresh install)
        for i, slot in enumerate(self.fleet.slots):
            self.create_subscription(Float64MultiArray, vehicle_topic(slot.name, interface.COMMAND),
                                     functools.partial(self._on_command, i), qos, raw=True)
            service = vehicle_topic(slot.name, interface.RESET_TOPIC[1:]) if slot.name else "~/reset"
            self.create_service(Trigger, service, functools.partial(self._on_reset, i))
        # Timers on the steady clock: pacing is wall time whatever use_sim_time says.
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        if self._lockstep:
            self.create_timer(min(0.1, cfg.discovery_period), self._on_lockstep_timer, clock=steady)
        else:
            self.create_timer(self.pacer.tick_period, self._on_tick, clock=steady)
        self.create_timer(cfg.diagnostics_period, self._on_diagnostics, clock=steady)
        if cfg.log_period > 0.0:
            self.create_timer(cfg.log_period, self._log_status, clock=steady)

    # -- time ----------------------------------------------------------------------------------

    @property
    def sim_time(self) -> float:
        """Simulated time [s] of the current state."""
        return self.fleet.sim_time

    def _stamp_ns(self) -> int:
        t_ns = round(self.fleet.k * 1e9 / self.config.physics_rate)
        if self._sim_stamps:
            return t_ns
        return self._ros0_ns + self.pacer.slip_ns + t_ns

    def _catch_up(self) -> None:
        """Compute the physics steps due by now (wall and sim modes), counting late ones."""
        pacer = self.pacer
        due, skipped = pacer.due(time.monotonic(), self.fleet.k)
        if skipped:
            self.get_logger().warning(
                f"simulation fell {skipped * self._dt:.3f} s behind real time: slipping", throttle_duration_sec=5.0
            )
        for _ in range(due):
            self.fleet.step_all(self._warn_timeout)
            pacer.record(time.monotonic(), self.fleet.k)

    def _warn_timeout(self, slot: VehicleSlot) -> None:
        self.get_logger().warning(
            f"{_who(slot)}no torque command for {self.config.command_timeout:g} s: command dropped, braking",
            throttle_duration_sec=5.0,
        )

    # -- callbacks -----------------------------------------------------------------------------

    def _on_tick(self) -> None:
        self._catch_up()
        tick_period = self.pacer.tick_period
        now = time.monotonic() - self.pacer.wall0
        if self._pub_clock is not None and now >= self._next_clock:
            self._next_clock = max(self._next_clock + 1.0 / self.config.clock_rate, now - tick_period)
            self._publish_clock()
        if now >= self._next_publish:
            self._next_publish = max(self._next_publish + 1.0 / self.config.publish_rate, now - tick_period)
            self._publish_states(clock=False)

    def _on_command(self, index: int, msg: bytes | Float64MultiArray) -> None:
        """A torque command of vehicle ``index``: taken raw (``bytes``), or a message (tests, tools)."""
        if not self._lockstep:
            self._catch_up()  # the old command up to now; the new one from the next step on
        slot = self.fleet.slots[index]
        try:
            why = slot.check(decode_float64_array(msg) if isinstance(msg, bytes) else msg.data)
        except StateDecodeError as exc:  # rejected as one of the wrong length (zero torque in lock-step)
            slot.gate.rejected_length += 1
            why = str(exc)
        if why is not None:
            self.get_logger().warning(
                f"{_who(slot)}torque command rejected ({why}); rejected so far: {slot.gate.rejected}",
                throttle_duration_sec=1.0,
            )
        elif slot.gate.last_clamped:
            self.get_logger().warning(_who(slot) + _clamp_text(slot.gate), throttle_duration_sec=1.0)
        if self._lockstep:
            # a rejected period runs with zero torque; every vehicle's command before the step
            if self.fleet.lockstep_command(index, None if why is not None else slot.gate.tau):
                self.fleet.run_period()
                self._publish_states()
        elif why is None:
            slot.timeout.arrived(self.fleet.k)

    def _on_lockstep_timer(self) -> None:
        idle = time.monotonic() - self._last_publish_wall  # [s]
        if idle >= self.config.discovery_period:
            self._publish_states(self.fleet.waiting())

    def _on_reset(self, index: int, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._lockstep:
            self._catch_up()
        slot = self.fleet.slots[index]
        slot.reset(self.fleet.k)
        # before the next state: the controller drops its path
        self.outputs[index].pub_resets.publish(UInt32(data=slot.resets))
        self._publish_states([slot])
        response.success = True
        x, y, yaw = slot.pose0
        response.message = (f"{_who(slot)}reset to x {x:g} m, y {y:g} m, yaw {yaw:g} rad at rest "
                            f"(t = {self.sim_time:.3f} s)")
        self.get_logger().info(response.message)
        return response

    # -- publishing ----------------------------------------------------------------------------

    def _publish_clock(self) -> None:
        # (volatile: while nobody subscribes, as the controllers of the lockstep runner, nothing to send)
        if self._pub_clock.get_subscription_count():  # type: ignore[union-attr]
            self._pub_clock.publish(self._clock.fill(self._stamp_ns(), ()))  # type: ignore[union-attr]

    def _publish_states(self, slots: Sequence[VehicleSlot] | None = None, clock: bool = True) -> None:
        """Publish /clock (sim stamps) and the state topics and /tf of ``slots`` (default: every vehicle).

        In lock-step /clock goes out after the states: the controllers answer the states (their
        control time is the state's stamp), so their time source takes the clock while the
        simulator waits for their commands, not before it.
        """
        stamp = self._stamp_ns()
        clock = clock and self._pub_clock is not None
        if clock and not self._lockstep:
            self._publish_clock()
        number = self.fleet.periods if self._lockstep else self._published
        self._published += 1
        wheel = self.config.tf_odometry == "wheel"
        limit = self.config.max_speed_warning
        for slot in self.fleet.slots if slots is None else slots:
            vel = slot.state[1]
            if math.hypot(vel[0], vel[1]) > limit:
                self.get_logger().warning(_who(slot) + _speed_text(float(vel[0]), float(vel[1]), limit),
                                          throttle_duration_sec=2.0)
            self.outputs[self.fleet.slots.index(slot)].publish(slot, stamp, number, wheel, self.fleet.k)
        if clock and self._lockstep:
            self._publish_clock()
        self._last_publish_wall = time.monotonic()

    # -- diagnostics ---------------------------------------------------------------------------

    def statistics(self) -> dict[str, float | int | str]:
        """Counters and rates (what /diagnostics carries), summed over the vehicles, for tests and tools."""
        return _statistics(self, self.fleet.slots, max((len(s) for s in self._sources), default=0))

    def _on_diagnostics(self) -> None:
        now = time.monotonic()
        if not self._lockstep:
            self._catch_up()
        slots = self.fleet.slots
        for i, slot in enumerate(slots):
            self._sources[i] = _check_command_sources(self, self._sources[i], vehicle_topic(slot.name,
                                                                                            interface.COMMAND))
        wall = now - self._window_wall
        if wall > 0.0:
            self.rtf = (self.fleet.k - self._window_k) * self._dt / wall
        msg = DiagnosticArray()
        ns_to_stamp(self._stamp_ns(), msg.header.stamp)
        msg.status = [_physics_status(f"{self.get_name()}: physics", self.statistics(), self._lockstep)]
        if len(slots) > 1:  # one status more per vehicle, with its own counters
            msg.status += [_physics_status(f"{self.get_name()}: physics {slot.name}",
                                           _statistics(self, [slot], len(self._sources[i])), self._lockstep)
                           for i, slot in enumerate(slots)]
        self._pub_diag.publish(msg)
        self._window_wall = now
        self._window_k = self.fleet.k
        self.pacer.new_window()

    def _log_status(self) -> None:
        st = self.statistics()
        rejected = st["commands_rejected_length"] + st["commands_rejected_nonfinite"]  # type: ignore[operator]
        self.get_logger().info(
            f"t_sim {self.sim_time:.2f} s, real-time factor {self.rtf:.2f}, late steps {self.pacer.late}, "
            f"commands {st['commands_accepted']} (rejected {rejected}, clamped values {st['torque_values_clamped']}), "
            f"timeouts {st['command_timeouts']}"
        )

USAGE = f"""
usage: simulator [--help] [--ros-args --params-file config/asoc_ugv.yaml -p name:=value ...]

The ASOC vehicle simulator node: ground truth {interface.ODOM_TOPIC}, {interface.WHEEL_ODOM_TOPIC}, \
{interface.JOINT_STATES_TOPIC},
torques in on {interface.COMMAND_TOPIC}, {interface.RESET_TOPIC}, {interface.DIAGNOSTICS_TOPIC},
{interface.CLOCK_TOPIC} (sim, lockstep), {interface.TF_TOPIC}, {interface.TF_STATIC_TOPIC}, \
{interface.ROBOT_DESCRIPTION_TOPIC}. See docs/ros_interface.md.

parameters:
{config_help(SimulatorConfig)}
{config_help(WheelOdometryParams)}
{vehicle_help()}
"""


def main(args: list[str] | None = None) -> int:
    """Entry point (``args`` as ``sys.argv``, program name first)."""
    return run_node("simulator", USAGE, SimulatorNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
