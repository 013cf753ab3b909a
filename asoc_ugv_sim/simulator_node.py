"""``simulator``: the ASOC vehicle model as a ROS 2 node (ground truth, wheel odometry, joint states).

Integrates the forward dynamics (``AsocModel.step``, RK4 at ``physics_rate``)
under the wheel torques received on ``/wheel_torque_controller/commands``
(std_msgs/Float64MultiArray, 2n values [N m], joint order of docs/architecture.md, as
ros2_control's forward effort controller takes them) and publishes

* ``/odom`` (nav_msgs/Odometry): ground truth, ``odom`` -> ``base_link``, twist in
  ``base_link`` (REP 105);
* ``/wheel_odom`` (nav_msgs/Odometry): dead reckoning from the wheel angle
  increments and the swivel angles only (eq. (5) inverted by least squares, see
  :class:`asoc_ugv_sim.wheel_odometry.WheelOdometry`), through the sensor models of
  :mod:`asoc_ugv_sim.sensors` (encoder counts, radius errors, slip, rate, latency; off by default);
* ``/joint_states`` (sensor_msgs/JointState): n swivel joints (``alpha_i - phi``
  wrapped, rate, effort 0) then 2n wheel joints (angle, rate, applied torque);
* ``/clock`` in the ``sim`` and ``lockstep`` time modes; ``/diagnostics``;
* ``/tf`` (tf2_msgs/TFMessage) with every state, same stamp: ``odom`` -> ``base_link``
  (ground truth, or the wheel odometry with ``tf_odometry: wheel``) and every moving
  joint (swivels, wheels); ``/tf_static`` (``base_link`` -> ``chassis``) and
  ``robot_description`` (std_msgs/String, the URDF of :mod:`asoc_ugv_sim.urdf`), both
  transient local, once; ``tf_frame_prefix`` goes before every frame (a fleet). The
  transforms are ROS-free, in :mod:`asoc_ugv_sim.transforms`.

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
    ``/wheel_odom``, ``/joint_states``, one stamp), then the simulator waits for
    one command, applies it for ``lockstep_period`` and publishes t_{k+1}. While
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
speeds. These rules are ROS-free, in :mod:`asoc_ugv_sim.command_gate`.

Fail-safe warnings: the vehicle faster than ``max_speed_warning`` (throttled); more than one
publisher on the command topic (once per set of publishing nodes, naming them; checked at
every diagnostics period).
"""

from __future__ import annotations

import array
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt32
from std_srvs.srv import Trigger

from . import interface
from .command_gate import CommandGate, CommandTimeout
from .conversions import ns_to_stamp
from .model import AsocModel, wrap_angle
from .node_params import config_help, declare_config, declare_vehicle_params, param, vehicle_help
from .node_runtime import run_node
from .params import ParameterError
from .sensor_params import WheelOdometryParams
from .sensors import OdometrySensor
from .tf_output import TfOutput
from .wheel_odometry import WheelOdometry

__all__ = ["SimulatorConfig", "SimulatorNode", "main"]

TIME_MODES = ("wall", "sim", "lockstep")
TF_ODOMETRY = ("ground_truth", "wheel")
_RTF_WARN = 0.95  # wall/sim: /diagnostics warns below this real-time factor
_RESETS = "~/" + interface.RESETS.rpartition("/")[2]  # private ~/resets: the controller's simulator/resets
_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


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
                                 "/wheel_odom, e.g. robot1/ for a fleet (a '/' is added at the end)")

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


class _Pacer:
    """Real-time pacing of the physics steps (wall and sim modes): which steps are due, slips, lateness.

    Step k (counted from 0) is due at wall time ``wall0 + (k + 1) dt``. ROS-free: the
    node passes ``time.monotonic()`` readings [s] and its step counter.

    Parameters
    ----------
    physics_rate : float
        [Hz], ``1 / dt``.
    tick_period : float
        Period of the pacing timer [s]: a step computed at a tick may be that much late by design.
    max_catchup : float
        Most simulated time [s] computed in one go; beyond it the simulation slips.
    wall0 : float
        Pacing origin, a ``time.monotonic()`` reading [s].
    """

    def __init__(self, physics_rate: float, tick_period: float, max_catchup: float, wall0: float) -> None:
        self.rate = physics_rate  # [Hz]
        self.dt = 1.0 / physics_rate  # [s]
        self.tick_period = tick_period  # [s]
        self.cap = max(1, int(max_catchup * physics_rate))  # [steps]
        # A step computed at a tick may be up to one tick period after its due time by design;
        # it is late if it comes more than one physics period after that.
        self.allowed = tick_period + self.dt  # [s]
        self.wall0 = wall0  # [s], moves on at each slip
        self.slip_ns = 0  # simulated time given up to slips [ns]
        self.slips = 0
        self.late = 0  # late steps since the start
        self.late_window = 0  # late steps in the current diagnostics window
        self.max_lateness = 0.0  # [s] in the current window

    def due(self, now: float, k: int) -> tuple[int, int]:
        """Return (steps to compute now, steps skipped by a slip) at wall time ``now`` [s] after step ``k``.

        Too far behind real time (an overloaded machine, a suspended process), the steps
        beyond ``max_catchup`` are given up: the pacing origin moves on by that much,
        counted as late steps and one slip.
        """
        due = int((now - self.wall0) * self.rate) - k
        if due <= self.cap:
            return max(due, 0), 0
        skipped = due - self.cap
        self.wall0 += skipped * self.dt
        self.slip_ns += round(skipped * self.dt * 1e9)
        self.slips += 1
        self.late += skipped
        self.late_window += skipped
        return self.cap, skipped

    def record(self, now: float, k: int) -> None:
        """Step ``k`` was computed at wall time ``now`` [s]: count it late if it is."""
        lateness = now - (self.wall0 + k * self.dt)
        if lateness > self.allowed:
            self.late += 1
            self.late_window += 1
        self.max_lateness = max(self.max_lateness, lateness)

    def new_window(self) -> None:
        """Start a diagnostics window (late steps and maximum lateness from zero)."""
        self.late_window = 0
        self.max_lateness = 0.0


def _odometry_message(prefix: str = "") -> Odometry:
    """Make an Odometry message in ``odom`` -> ``base_link`` (REP 105, ``prefix`` before both), to be refilled."""
    msg = Odometry()
    msg.header.frame_id = prefix + interface.ODOM_FRAME
    msg.child_frame_id = prefix + interface.BASE_FRAME
    return msg


def _fill_odometry(msg: Odometry, stamp_ns: int, pose: Sequence[float], twist: Sequence[float]) -> None:
    """Stamp ``msg`` and set its pose (X [m], Y [m], yaw [rad]) and body twist (v_x [m/s], v_y [m/s], w [rad/s])."""
    ns_to_stamp(stamp_ns, msg.header.stamp)
    p = msg.pose.pose
    p.position.x = float(pose[0])
    p.position.y = float(pose[1])
    half = 0.5 * float(pose[2])
    p.orientation.z = math.sin(half)
    p.orientation.w = math.cos(half)
    t = msg.twist.twist
    t.linear.x = float(twist[0])
    t.linear.y = float(twist[1])
    t.angular.z = float(twist[2])


def _fill_joints(msg: JointState, buf: np.ndarray, position: tuple[Any, np.ndarray], velocity: tuple[Any, np.ndarray],
                 torque: np.ndarray) -> None:
    """Set a JointState's arrays: n swivel joints then 2n wheel joints, in ``buf`` (3n,) as scratch.

    ``position`` is (swivel angles [rad], wheel angles [rad]), ``velocity`` their rates
    [rad/s]; the effort is 0 for the swivels and ``torque`` [N m] for the wheels.
    """
    n = buf.shape[0] // 3
    buf[:n], buf[n:] = position
    msg.position = array.array("d", buf.tobytes())
    buf[:n], buf[n:] = velocity
    msg.velocity = array.array("d", buf.tobytes())
    buf[:n] = 0.0
    buf[n:] = torque
    msg.effort = array.array("d", buf.tobytes())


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


def _check_command_sources(node: Node, last: tuple[str, ...]) -> tuple[str, ...]:
    """Warn once per set of nodes when more than one publishes on the command topic; return the set now.

    Two controllers (or a controller and a replay) feeding one vehicle make the applied
    torque flip between them at their rates, with no error anywhere else.
    """
    topic = node.resolve_topic_name(interface.COMMAND)
    infos = node.get_publishers_info_by_topic(topic)
    sources = tuple(sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos))
    if len(sources) > 1 and sources != last:
        node.get_logger().warning(
            f"{len(sources)} publishers on {topic}: {', '.join(sources)}; the torques applied switch between them "
            "(one controller per vehicle)"
        )
    return sources


class SimulatorNode(Node):
    """The simulator; see the module docstring. ``Node`` kwargs (e.g. ``context``) pass through."""

    def __init__(self, node_name: str = "simulator", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.config = cfg = declare_config(self, SimulatorConfig)
        self.sensors = declare_config(self, WheelOdometryParams)
        self.vehicle = declare_vehicle_params(self)
        self.model = AsocModel(self.vehicle, cfg.model)
        n = self.n = self.model.n
        self._dt = 1.0 / cfg.physics_rate
        self._lockstep = cfg.time_mode == "lockstep"
        self._sim_stamps = cfg.time_mode != "wall"

        # state and preallocated work arrays; the split views stay valid (x is only written in place)
        self._x0 = self.model.initial_state(
            pose=(cfg.initial_x, cfg.initial_y, cfg.initial_yaw),
            caster_headings=cfg.initial_yaw + cfg.initial_swivel,
        )
        self._x = self._x0.copy()
        self._x_prev = np.empty_like(self._x)
        self._state = self.model.split(self._x)  # pose, velocity, alpha, wheel angles
        self._state_prev = self.model.split(self._x_prev)
        self._zero = np.zeros(2 * n)
        self._applied = self._zero  # torque applied during the last step [N m] (a view, not a copy)
        self._swivel0 = np.empty(n)
        self._swivel1 = np.empty(n)
        self._dtheta = np.empty(2 * n)
        self._odometry = OdometrySensor(self.vehicle, self.sensors.sensor_config())
        self._odometry.reset(self.model.split(self._x0)[0])
        self._gate = CommandGate(2 * n, cfg.torque_limit, cfg.wheel_speed_limit)
        self._timeout = CommandTimeout(2 * n, cfg.command_timeout * cfg.physics_rate, cfg.brake_torque, cfg.brake_gain)

        # Load the compiled kernels now (numba: seconds on first use), not in the first tick.
        scratch = self._x0.copy()
        self.model.step(scratch, self._zero, self._dt)
        self.model.caster_rates(scratch)
        WheelOdometry(self.vehicle).update(np.zeros(2 * n), np.zeros(n), np.zeros(n), self._dt)
        self._gate.motor.clamp(self._zero, self._zero)

        # time: step counter k, t = k dt
        self._k = 0
        self._resets = 0
        # wall/sim pacing; in wall mode stamp = _ros0 + slip + t, from the system clock (the simulator
        # is the clock source of the sim and lockstep modes, so its own use_sim_time must not matter)
        self._pacer = _Pacer(cfg.physics_rate, 1.0 / cfg.tick_rate, cfg.max_catchup, time.monotonic())
        self._ros0_ns = RosClock(clock_type=ClockType.SYSTEM_TIME).now().nanoseconds
        self._window_wall = time.monotonic()
        self._window_k = 0
        self._rtf = float("nan")
        self._next_publish = 0.0
        self._next_clock = 0.0
        self._last_publish_wall = 0.0
        self._waiting_since: float | None = None
        self._commands_since_start = 0
        self._command_sources: tuple[str, ...] = ()  # publishing nodes on the command topic, last check
        self._create_interfaces()

        self.get_logger().info(
            f"simulator: {n} casters, model {cfg.model}, time mode {cfg.time_mode}, physics {cfg.physics_rate:g} Hz"
            + (f", lockstep period {cfg.lockstep_period:g} s ({cfg.substeps} steps)" if self._lockstep else
               f", publishing at {cfg.publish_rate:g} Hz")
        )
        if self._lockstep:
            self._publish_state()
            self._waiting_since = time.monotonic()

    def _create_interfaces(self) -> None:
        """Create the publishers, messages (built once, refilled), the command subscription, service and timers."""
        cfg = self.config
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Publishers keep history_depth samples: a reliable KEEP_LAST writer drops what a slow
        # reader (a recorder on a loaded machine, lock-step at several hundred states/s) has not
        # acknowledged yet; 10 would be 15 ms of lock-step output.
        out = QoSProfile(depth=cfg.history_depth, reliability=ReliabilityPolicy.RELIABLE)
        self._pub_odom = self.create_publisher(Odometry, interface.ODOM, out)
        self._pub_wheel_odom = self.create_publisher(Odometry, interface.WHEEL_ODOM, out)
        self._pub_joints = self.create_publisher(JointState, interface.JOINT_STATES, out)
        self._pub_diag = self.create_publisher(DiagnosticArray, interface.DIAGNOSTICS, out)
        self._pub_clock = self.create_publisher(Clock, interface.CLOCK_TOPIC, out) if self._sim_stamps else None
        self._pub_resets = self.create_publisher(UInt32, _RESETS, _LATCHED)
        self._pub_resets.publish(UInt32(data=0))
        self._odom_msg = _odometry_message(cfg.frame_prefix)
        self._wheel_odom_msg = _odometry_message(cfg.frame_prefix)
        self._tf = TfOutput(self, self.model, cfg.frame_prefix, cfg.history_depth, self._stamp_ns()) \
            if cfg.publish_tf else None
        self._joint_msg = JointState()
        self._joint_msg.name = interface.joint_names(self.n)
        self._clock_msg = Clock()
        self._buf = np.empty(3 * self.n)

        self.create_subscription(Float64MultiArray, interface.COMMAND, self._on_command, qos)
        self.create_service(Trigger, "~/reset", self._on_reset)
        # Timers on the steady clock: pacing is wall time whatever use_sim_time says.
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        if self._lockstep:
            self.create_timer(min(0.1, cfg.discovery_period), self._on_lockstep_timer, clock=steady)
        else:
            self.create_timer(self._pacer.tick_period, self._on_tick, clock=steady)
        self.create_timer(cfg.diagnostics_period, self._on_diagnostics, clock=steady)
        if cfg.log_period > 0.0:
            self.create_timer(cfg.log_period, self._log_status, clock=steady)

    # -- time ----------------------------------------------------------------------------------

    @property
    def sim_time(self) -> float:
        """Simulated time [s] of the current state."""
        return self._k * self._dt

    def _stamp_ns(self) -> int:
        t_ns = round(self._k * 1e9 / self.config.physics_rate)
        if self._sim_stamps:
            return t_ns
        return self._ros0_ns + self._pacer.slip_ns + t_ns

    # -- physics -------------------------------------------------------------------------------

    def _step(self, tau: np.ndarray) -> None:
        """One physics step under ``tau`` with the wheel odometry update."""
        pose, _, alpha, wheels = self._state
        pose0, _, alpha0, wheels0 = self._state_prev
        np.copyto(self._x_prev, self._x)
        self.model.step(self._x, tau, self._dt)
        np.subtract(alpha0, pose0[2], out=self._swivel0)  # swivel angles alpha_i - phi, not wrapped
        np.subtract(alpha, pose[2], out=self._swivel1)
        np.subtract(wheels, wheels0, out=self._dtheta)
        self._applied = tau
        self._k += 1
        self._odometry.update(self._dtheta, self._swivel0, self._swivel1, self._dt, self._stamp_ns())

    def _wheel_speeds(self) -> np.ndarray:
        """Wheel speeds (2n,) [rad/s] of the current state, eqs. (1)-(5) (a new array)."""
        return self.model.caster_rates(self._x)[1]

    def _command_for_step(self) -> np.ndarray:
        """Choose the torque for the step starting at step ``_k``: the last command, or the brake once it timed out."""
        timeouts = self._timeout.timeouts
        tau = self._timeout.torque(self._k, self._gate.tau, self._wheel_speeds)
        if self._timeout.timeouts != timeouts:
            self.get_logger().warning(
                f"no torque command for {self.config.command_timeout:g} s: command dropped, braking",
                throttle_duration_sec=5.0,
            )
        return self._gate.limit_step(tau, self._wheel_speeds)

    def _catch_up(self) -> None:
        """Compute the physics steps due by now (wall and sim modes), counting late ones."""
        pacer = self._pacer
        due, skipped = pacer.due(time.monotonic(), self._k)
        if skipped:
            self.get_logger().warning(
                f"simulation fell {skipped * self._dt:.3f} s behind real time: slipping", throttle_duration_sec=5.0
            )
        for _ in range(due):
            self._step(self._command_for_step())
            pacer.record(time.monotonic(), self._k)

    # -- callbacks -----------------------------------------------------------------------------

    def _on_tick(self) -> None:
        self._catch_up()
        tick_period = self._pacer.tick_period
        now = time.monotonic() - self._pacer.wall0
        if self._pub_clock is not None and now >= self._next_clock:
            self._next_clock = max(self._next_clock + 1.0 / self.config.clock_rate, now - tick_period)
            self._publish_clock()
        if now >= self._next_publish:
            self._next_publish = max(self._next_publish + 1.0 / self.config.publish_rate, now - tick_period)
            self._publish_state(clock=False)

    def _on_command(self, msg: Float64MultiArray) -> None:
        if not self._lockstep:
            self._catch_up()  # the old command up to now; the new one from the next step on
        why = self._gate.check(msg.data, self._wheel_speeds())
        if why is not None:
            self.get_logger().warning(
                f"torque command rejected ({why}); rejected so far: {self._gate.rejected}", throttle_duration_sec=1.0
            )
        elif self._gate.last_clamped:
            self.get_logger().warning(_clamp_text(self._gate), throttle_duration_sec=1.0)
        if self._lockstep:
            tau = self._zero if why is not None else self._gate.tau  # a rejected period runs with zero torque
            for _ in range(self.config.substeps):
                self._step(self._gate.limit_step(tau, self._wheel_speeds))
            self._commands_since_start += 1
            self._publish_state()
            self._waiting_since = time.monotonic()
        elif why is None:
            self._timeout.arrived(self._k)

    def _on_lockstep_timer(self) -> None:
        idle = time.monotonic() - self._last_publish_wall  # [s]
        if self._waiting_since is not None and idle >= self.config.discovery_period:
            self._publish_state()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._lockstep:
            self._catch_up()
        np.copyto(self._x, self._x0)
        self._odometry.reset(self._state[0], self._stamp_ns())
        self._applied = self._zero
        self._timeout.forget()
        self._resets += 1
        self._pub_resets.publish(UInt32(data=self._resets))  # before the next state: the controller drops its path
        self._publish_state()
        response.success = True
        cfg = self.config
        response.message = (
            f"reset to x {cfg.initial_x:g} m, y {cfg.initial_y:g} m, yaw {cfg.initial_yaw:g} rad at rest "
            f"(t = {self.sim_time:.3f} s)"
        )
        self.get_logger().info(response.message)
        return response

    # -- publishing ----------------------------------------------------------------------------

    def _publish_clock(self) -> None:
        ns_to_stamp(self._stamp_ns(), self._clock_msg.clock)
        self._pub_clock.publish(self._clock_msg)  # type: ignore[union-attr]

    def _publish_state(self, clock: bool = True) -> None:
        """Publish /clock (sim stamps), /joint_states, /wheel_odom, /odom and /tf for the current state."""
        stamp = self._stamp_ns()
        if clock and self._pub_clock is not None:
            self._publish_clock()
        pose, vel, alpha, wheels = self._state
        phi = float(pose[2])
        cph = math.cos(phi)
        sph = math.sin(phi)
        vx, vy, w = float(vel[0]), float(vel[1]), float(vel[2])
        if math.hypot(vx, vy) > self.config.max_speed_warning:
            self.get_logger().warning(_speed_text(vx, vy, self.config.max_speed_warning), throttle_duration_sec=2.0)
        # joint states: rates from the model's kinematics at this state, eqs. (1)-(2)
        alpha_dot, omega = self.model.caster_rates(self._x)
        ns_to_stamp(stamp, self._joint_msg.header.stamp)
        _fill_joints(self._joint_msg, self._buf, (wrap_angle(alpha - phi), wheels), (alpha_dot - w, omega),
                     self._applied)
        self._pub_joints.publish(self._joint_msg)
        for sample in self._odometry.deliver(stamp):  # sensor rate and latency (by default: the estimate now)
            _fill_odometry(self._wheel_odom_msg, sample.stamp_ns, sample.pose, sample.velocity)
            self._pub_wheel_odom.publish(self._wheel_odom_msg)
        # ground truth, twist in base_link (REP 105)
        _fill_odometry(self._odom_msg, stamp, (pose[0], pose[1], phi), (cph * vx + sph * vy, -sph * vx + cph * vy, w))
        self._pub_odom.publish(self._odom_msg)
        if self._tf is not None:
            self._tf.publish(stamp, self._x, self._odometry.pose if self.config.tf_odometry == "wheel" else None)
        self._last_publish_wall = time.monotonic()

    # -- diagnostics ---------------------------------------------------------------------------

    def statistics(self) -> dict[str, float | int | str]:
        """Counters and rates (what /diagnostics carries), for tests and tools."""
        g = self._gate
        pacer = self._pacer
        return {
            "time_mode": self.config.time_mode,
            "sim_time_s": self.sim_time,
            "steps": self._k,
            "real_time_factor": self._rtf,
            "late_steps": pacer.late,
            "late_steps_window": pacer.late_window,
            "max_lateness_ms": 1e3 * pacer.max_lateness,
            "slips": pacer.slips,
            "commands_accepted": g.accepted,
            "commands_rejected_length": g.rejected_length,
            "commands_rejected_nonfinite": g.rejected_nonfinite,
            "torque_values_clamped": g.clamped_values,
            "command_timeouts": self._timeout.timeouts,
            "resets": self._resets,
            "command_publishers": len(self._command_sources),
        }

    def _on_diagnostics(self) -> None:
        now = time.monotonic()
        if not self._lockstep:
            self._catch_up()
        self._command_sources = _check_command_sources(self, self._command_sources)
        wall = now - self._window_wall
        if wall > 0.0:
            self._rtf = (self._k - self._window_k) * self._dt / wall
        msg = DiagnosticArray()
        ns_to_stamp(self._stamp_ns(), msg.header.stamp)
        msg.status = [_physics_status(f"{self.get_name()}: physics", self.statistics(), self._lockstep)]
        self._pub_diag.publish(msg)
        self._window_wall = now
        self._window_k = self._k
        self._pacer.new_window()

    def _log_status(self) -> None:
        g = self._gate
        self.get_logger().info(
            f"t_sim {self.sim_time:.2f} s, real-time factor {self._rtf:.2f}, late steps {self._pacer.late}, "
            f"commands {g.accepted} (rejected {g.rejected}, clamped values {g.clamped_values}), "
            f"timeouts {self._timeout.timeouts}"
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
