"""``controller``: path tracking with wheel torques, as a ROS 2 node.

Subscribes to ``/path`` (nav_msgs/Path, reliable + transient local, so a path
sent before the controller starts still arrives), ``/odom`` and ``/joint_states``
(joints matched by name: caster heading ``alpha_i = swivel_i + phi``; wheel
speeds), and publishes the 2n wheel torques on ``/wheel_torque_controller/commands``
(std_msgs/Float64MultiArray, joint order of docs/architecture.md), the reference it
tracks (``/controller/reference``), its tracking error (``/controller/tracking_error``),
its status (``/controller/status``, transient local) and ``/diagnostics``.

Layout (as ros2_controllers' controllers: the update loop reads, calls, writes)
    The node is a thin shell: it declares the parameters, converts messages,
    and owns the timers, publishers and subscriptions. Each control tick reads
    the measured state (:func:`~asoc_ugv_control.state_input.read_state`), asks
    the ROS-free :class:`~asoc_ugv_control.path_tracker.PathTracker` for the
    reference (it holds the path state machine: prepend, hold, completion,
    abort), runs the control law on it and publishes. The law is
    :class:`~asoc_ugv_control.controllers.InverseDynamicsController` (eqs.
    (32)-(34)) or :class:`~asoc_ugv_control.controllers.KinematicController`,
    on the controller's own model (its ``vehicle.*`` parameters and ``model``
    variant); the reference is a :class:`~asoc_ugv_control.trajectory.Trajectory`
    through the path's poses.

Paths
    A new path preempts the old one. Its first pose is where the vehicle should
    start; if the vehicle is farther than ``start_tolerance`` [m] (or
    ``start_yaw_tolerance`` [rad]) from it, the current pose is prepended, so the
    reference starts where the vehicle is and first leads it to the path (timed
    paths: at ``nominal_speed``/``nominal_yaw_rate``, before the first stamp).
    The trajectory time starts at the first control step after receipt. In timer
    mode a path is decoded and its trajectory built in a worker thread
    (:class:`~asoc_ugv_control.path_tracker.PathBuilder`), so that a long path
    (10^5 poses: tens of milliseconds, more on a loaded machine) does not delay
    the control ticks: the current path or hold goes on until the new one is
    ready (the current pose prepended is then the one of the latest odometry when
    the build began). A path superseded by a newer one before it is built is
    dropped. In lock-step the build is done at the tick (the simulation waits for
    it), so that a run is reproducible. At the
    end (the reference ended and the vehicle within ``xy_goal_tolerance`` /
    ``yaw_goal_tolerance``) the controller holds the last pose, publishes
    ``complete`` and logs ``path complete``. An empty path stops the vehicle with
    the active stop (:class:`~asoc_ugv_control.stop.StopProfile`, status ``idle``).
    A path in another frame than ``odom_frame``, with a pose that cannot be
    converted (non-finite, zero-norm quaternion), beyond ``max_coordinate`` or
    ``max_path_duration``, or a message that does not decode, is rejected (status
    ``rejected: <why>``, error log) and the current path, if any, goes on.
    ``/path`` is taken from transient-local and volatile publishers alike (two
    subscriptions, copies paired by :class:`PathDeduplicator`).

Action and velocity commands
    The node serves Nav2's ``follow_path`` action (nav2_msgs/action/FollowPath;
    :class:`~asoc_ugv_control.follow_path_server.FollowPathServer` over the
    ROS-free :class:`~asoc_ugv_control.goal_tracker.GoalTracker`): a goal's path
    goes through the ``/path`` pipeline tagged with the goal, which ends from the
    control tick (success on ``complete``, aborted with a code on a rejection or an
    abort, canceled after the active stop; a new goal, a ``/path`` that starts or a
    velocity command preempts it). ``~/cmd_vel`` (TwistStamped, or Twist with
    ``cmd_vel_stamped:=false``) drives the body velocity through
    :class:`~asoc_ugv_control.velocity_command.VelocityCommand` (status
    ``cmd_vel``) until a path starts or the command is older than
    ``cmd_vel_timeout`` (then the active stop). docs/ros_interface.md, Action and
    Velocity commands.

Safety
    Odometry or joint states older than ``odom_timeout`` (or none yet, or with a
    non-finite value: the warning names the field or joint) mean zero torque, a
    throttled warning and status ``stale_odometry``, and abort a path being tracked;
    on shutdown a zero-torque command is sent. Each tick feeds the
    :class:`~asoc_ugv_control.safety.SafetyMonitor` (control time, state stamp,
    pose, speed, the ``simulator/resets`` count); a pause, a jump, a reset, a
    tracking error beyond ``max_tracking_error``, no progress or a non-finite
    torque aborts into the active stop (status ``aborted: <why>``). A second
    publisher of ``odom``, ``joint_states`` or ``path`` is named once in a warning
    (:class:`PublisherWatch`, on the diagnostics timer). ``torque_limit`` ``.inf`` (the
    default) means no limit, as everywhere in the package.

Time
    With ``lockstep:=false`` the law runs on a timer at ``control_rate`` (the node
    clock: with ``use_sim_time:=true`` it follows ``/clock``). With
    ``lockstep:=true`` it computes exactly one command per state the simulator
    publishes (``/odom`` and ``/joint_states`` with the same stamp), using that
    stamp as the time; while it has no path it does not answer, so a lock-step
    simulation stays at its initial state until a path arrives. The node clock
    (the stamps of ``/diagnostics``, the action's goals) is then the simulation's
    either way: with ``use_sim_time:=true`` rclpy sets it from ``/clock``, without,
    the node sets it to each state's stamp (:class:`StateClock`: the same times,
    without taking ``/clock``, which costs a lock-step period 10-30 %).
"""

from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String, UInt32

from asoc_ugv_sim import interface
from asoc_ugv_sim.cdr_templates import float64_array_template, joint_state_template, odometry_template
from asoc_ugv_sim.model import AsocModel
from asoc_ugv_sim.node_params import config_help, declare_config, declare_vehicle_params, param, vehicle_help
from asoc_ugv_sim.node_runtime import run_node
from asoc_ugv_sim.params import ParameterError
from asoc_ugv_sim.state_codec import JointSample, JointStateDecoder, OdometrySample, StateDecodeError, decode_odometry

from . import _path_kernels
from .controller_io import (
    ControlStats,
    PathDeduplicator,
    PublisherWatch,
    decode_checked,
    diagnostics_message,
    error_values,
    incompatible_path_qos,
    log_events,
    publish_timed,
    reference_templates,
    reference_values,
    take_velocity,
)
from .controllers import InverseDynamicsController, KinematicController
from .distribution import DISTRIBUTIONS
from .follow_path_server import FollowPathServer
from .goal_tracker import PREEMPTED_BY_VELOCITY
from .path_tracker import (
    ABORTED,
    IDLE,
    Event,
    Output,
    PathBuilder,
    PathTracker,
    PreparedPath,
    TrackerConfig,
    describe_path,
)
from .safety import SafetyConfig, SafetyMonitor, non_finite_output
from .state_input import JointMap, MeasuredState, NoState, odom_pose, read_state
from .trajectory import Reference
from .velocity_command import VelocityCommand, VelocityLimits

# PathDeduplicator: imported from here by older code and tests (it lives in controller_io).
__all__ = ["ControllerConfig", "ControllerNode", "PathDeduplicator", "StateClock", "main"]

CONTROLLER_TYPES = ("inverse_dynamics", "kinematic")
_THROTTLE = 2.0  # [s] between repeats of a warning that would come every tick
VELOCITY_STATUS = "cmd_vel"  # status while velocity commands drive the vehicle


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of the controller node (read once at start-up)."""

    controller_type: str = param("inverse_dynamics", "control law", choices=CONTROLLER_TYPES)
    model: str = param("exact", "variant of the controller's internal model", choices=("exact", "paper"))
    control_rate: float = param(200.0, "control rate (timer mode); in lockstep, 1 / control_rate should equal "
                                "the simulator's lockstep_period", unit="Hz", lo=1.0, hi=1000.0)
    lockstep: bool = param(False, "one command per simulator state (the simulator's lockstep time mode)")
    kp: float = param(3.0, "inverse dynamics: position gain K_P", unit="1/s^2", gt=0.0, hi=1e6)
    kd: float = param(1.0, "inverse dynamics: velocity gain K_D", unit="1/s", lo=0.0, hi=1e6)
    hold_compensation: bool = param(False, "inverse dynamics: compensate the zero-order hold of one control period "
                                    "(law at the mid-period state, hold-averaged reference acceleration)")
    torque_distribution: str = param("paper", "inverse dynamics: wheel torques for the body acceleration: paper "
                                     "(eq. 27), min_norm (smallest) or bounded (smallest within torque_limit, a QP)",
                                     choices=DISTRIBUTIONS)
    kinematic_kp: float = param(3.0, "kinematic: position gain K", unit="1/s", lo=0.0, hi=1e6)
    wheel_gain: float = param(2.0, "kinematic: wheel velocity servo gain K_w", unit="N m s/rad", gt=0.0, hi=1e6)
    kinematic_feedforward: bool = param(False, "kinematic: add the model's torque for the reference acceleration")
    torque_limit: float = param(math.inf, "per-wheel torque limit of the law (.inf: none, as in the simulator)",
                                unit="N m", gt=0.0, allow_inf=True)
    nominal_speed: float = param(1.0, "speed of untimed paths", unit="m/s", gt=0.0, hi=100.0)
    nominal_yaw_rate: float = param(1.0, "largest yaw rate of untimed paths", unit="rad/s", gt=0.0, hi=100.0)
    corner: str = param("blend", "corners: blend (continuous velocity) or impulse (velocity jumps, as given)",
                        choices=("blend", "impulse"))
    max_accel: float = param(1.0, "blend: linear acceleration of corner and start/stop ramps", unit="m/s^2",
                             gt=0.0, hi=1000.0)
    max_yaw_accel: float = param(2.0, "blend: yaw acceleration of corner and start/stop ramps", unit="rad/s^2",
                                 gt=0.0, hi=1000.0)
    max_speed: float = param(5.0, "speed limit of the reference: faster paths are time-scaled (.inf: none)",
                             unit="m/s", gt=0.0, allow_inf=True)
    max_yaw_rate: float = param(10.0, "yaw rate limit of the reference: faster paths are time-scaled (.inf: none)",
                                unit="rad/s", gt=0.0, allow_inf=True)
    infeasible_path: str = param("scale", "a path over the limits (speed, acceleration, torque_limit): time-scaled "
                                 "to them with a warning, or rejected", choices=("scale", "reject"))
    odom_timeout: float = param(0.25, "odometry or joint states older than this mean zero torque (timer mode)",
                                unit="s", gt=0.0, hi=3600.0)
    start_tolerance: float = param(0.05, "prepend the current pose to a path whose first pose is farther than this",
                                   unit="m", lo=0.0, hi=1e6)
    start_yaw_tolerance: float = param(0.1, "... or whose first heading differs by more than this", unit="rad",
                                       lo=0.0, hi=math.pi)
    odom_frame: str = param(interface.ODOM_FRAME, "frame of the odometry; paths in another frame are rejected")
    history_depth: int = param(
        1000, "samples each publisher keeps for a slow reader (reliable, keep-last): a reader (a recorder) may "
        "fall this many commands behind before it loses one", lo=10, hi=100_000)
    diagnostics_period: float = param(1.0, "period of /diagnostics", unit="s", lo=0.1, hi=3600.0)
    # Fail-safe (asoc_ugv_control.safety, .stop; docs/ros_interface.md). ".inf" is "none", as for every limit.
    max_tracking_error: float = param(1.0, "abort a path whose position error exceeds this (.inf: no bound)",
                                      unit="m", gt=0.0, allow_inf=True)
    max_tick_gap: float = param(0.25, "abort on a control tick or state stamp this much later than the last "
                                "(or earlier)", unit="s", gt=0.0, hi=3600.0)
    pose_jump_margin: float = param(0.1, "abort on a position step beyond speed * interval + this", unit="m",
                                    gt=0.0, hi=1e6)
    max_decel: float = param(2.0, "active stop: linear deceleration", unit="m/s^2", gt=0.0, hi=1000.0)
    max_yaw_decel: float = param(4.0, "active stop: yaw deceleration", unit="rad/s^2", gt=0.0, hi=1000.0)
    xy_goal_tolerance: float = param(0.05, "complete once the reference ended within this of the last pose",
                                     unit="m", gt=0.0, hi=1e6)
    yaw_goal_tolerance: float = param(0.1, "... and within this heading", unit="rad", gt=0.0, hi=math.pi)
    required_movement_radius: float = param(0.5, "progress check: the vehicle must move this far ...", unit="m",
                                            gt=0.0, hi=1e6)
    movement_time_allowance: float = param(10.0, "... within this time while it should move (.inf: no check)",
                                           unit="s", gt=0.0, allow_inf=True)
    max_coordinate: float = param(1e5, "reject a path with a coordinate beyond this", unit="m", gt=0.0, hi=1e12)
    max_path_duration: float = param(86_400.0, "reject a path lasting longer than this", unit="s", gt=0.0,
                                     hi=1e9)
    # Velocity commands (asoc_ugv_control.velocity_command; docs/ros_interface.md).
    cmd_vel_timeout: float = param(0.5, "a velocity command older than this ends in the active stop", unit="s",
                                   gt=0.0, hi=3600.0)
    cmd_vel_stamped: bool = param(True, "~/cmd_vel is geometry_msgs/TwistStamped (false: Twist, as Nav2 Jazzy's "
                                  "default enable_stamped_cmd_vel: false)")
    reference_decimation: int = param(
        0, "publish ~/reference and ~/tracking_error with every k-th control step; 0: every step on the timer, in "
        "lockstep every 20 ms of control time (every 4th step at 200 Hz)", lo=0, hi=100_000)

    def __post_init__(self) -> None:
        if not self.odom_frame:
            raise ParameterError("odom_frame: must not be empty")

    @property
    def period(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_rate

    @property
    def reference_every(self) -> int:
        """Publish the reference and the tracking error with every so many control steps (``reference_decimation``)."""
        if self.reference_decimation > 0:
            return self.reference_decimation
        return max(1, round(0.02 * self.control_rate)) if self.lockstep else 1

    def tracker_config(self, model: AsocModel | None = None) -> TrackerConfig:
        """Return the path tracker's share of the parameters (``model``: its own, for the torque check)."""
        compensate = self.hold_compensation and self.controller_type == "inverse_dynamics"
        return TrackerConfig(
            nominal_speed=self.nominal_speed, nominal_yaw_rate=self.nominal_yaw_rate,
            corner=self.corner,  # type: ignore[arg-type]  (checked against the choices)
            max_accel=self.max_accel, max_yaw_accel=self.max_yaw_accel, start_tolerance=self.start_tolerance,
            start_yaw_tolerance=self.start_yaw_tolerance, sample_hold=self.period if compensate else 0.0,
            max_decel=self.max_decel, max_yaw_decel=self.max_yaw_decel, xy_goal_tolerance=self.xy_goal_tolerance,
            yaw_goal_tolerance=self.yaw_goal_tolerance, required_movement_radius=self.required_movement_radius,
            movement_time_allowance=self.movement_time_allowance,
            max_coordinate=self.max_coordinate, max_path_duration=self.max_path_duration,
            max_speed=self.max_speed, max_yaw_rate=self.max_yaw_rate, torque_limit=self.torque_limit,
            infeasible_path=self.infeasible_path,  # type: ignore[arg-type]  (checked against the choices)
            torque_model=model,
        )

    def velocity_limits(self) -> VelocityLimits:
        """Return the velocity commands' share of the parameters."""
        return VelocityLimits(max_speed=self.max_speed, max_yaw_rate=self.max_yaw_rate, max_accel=self.max_accel,
                              max_yaw_accel=self.max_yaw_accel, timeout=self.cmd_vel_timeout, period=self.period)

    def safety_config(self) -> SafetyConfig:
        """Return the safety monitor's share of the parameters."""
        return SafetyConfig(max_tick_gap=self.max_tick_gap, pose_jump_margin=self.pose_jump_margin,
                            max_tracking_error=self.max_tracking_error)


def make_law(model: AsocModel, cfg: ControllerConfig) -> InverseDynamicsController | KinematicController:
    """Build the control law the parameters ask for, on ``model``, its compiled kernels loaded."""
    law = _law_of(model, cfg)
    # Load the compiled model kernels now (numba: up to seconds on first use), not at the first
    # control step of a path, which would stall the loop.
    pose, velocity, alpha, _ = model.split(model.initial_state())
    law.compute(pose, velocity, alpha, np.zeros(2 * model.n), Reference(np.zeros(3), np.zeros(3), np.zeros(3)))
    law.reset()
    return law


def _load_period_kernels(n: int) -> None:
    """Load the compiled kernels of a tick besides the law's (make_law): now, not at the first tick of a path.

    read_state's (one state read as the simulator sends it) and the reference's samples
    (numba compiles at the first call: seconds on a fresh install, a pause the monitor aborts on).
    """
    _path_kernels.load()
    joints = JointStateDecoder()(joint_state_template(n).fill(0, np.zeros(9 * n)))
    joint_map = JointMap(n)
    joint_map.match_sample(joints)
    odom = decode_odometry(odometry_template().fill(0, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)))
    read_state(odom, joints, joint_map, 0, None)


def _law_of(model: AsocModel, cfg: ControllerConfig) -> InverseDynamicsController | KinematicController:
    if cfg.controller_type == "inverse_dynamics":
        return InverseDynamicsController(
            model, kp=cfg.kp, kd=cfg.kd, torque_limit=cfg.torque_limit,
            hold_period=cfg.period if cfg.hold_compensation else None,
            torque_distribution=cfg.torque_distribution,  # type: ignore[arg-type]  (checked against the choices)
        )
    return KinematicController(
        model, kp=cfg.kinematic_kp, wheel_gain=cfg.wheel_gain, torque_limit=cfg.torque_limit,
        feedforward=cfg.kinematic_feedforward,
    )


class StateClock:
    """A node clock that is set to the stamps of the states (lock-step without ``use_sim_time``).

    It runs on ROS time, as with ``use_sim_time:=true``, but no ``/clock`` subscription sets
    it: :meth:`set` does, with each state's stamp (the simulator's ``/clock`` carries the same
    times). Before the first state it reads 0, as a sim-time clock before the first ``/clock``.
    """

    def __init__(self, clock: Any) -> None:
        from rclpy.time_source import TimeSource  # noqa: PLC0415 (the lock-step controller only)

        self._source = TimeSource()  # (no node: it subscribes to nothing)
        self._source.ros_time_is_active = True
        self._source.attach_clock(clock)
        self._clock = clock

    def set(self, stamp_ns: int) -> None:
        """The clock reads ``stamp_ns`` [ns] from now on."""
        self._clock.set_ros_time_override(Time(nanoseconds=stamp_ns, clock_type=ClockType.ROS_TIME))


class ControllerNode(Node):
    """The controller; see the module docstring. ``Node`` kwargs (e.g. ``context``) pass through."""

    def __init__(self, node_name: str = "controller", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.config = cfg = declare_config(self, ControllerConfig)
        self.vehicle = declare_vehicle_params(self)
        self.model = AsocModel(self.vehicle, cfg.model)
        self.n = n = self.model.n
        self.controller = make_law(self.model, cfg)
        # The tracker's own model: paths may be built (torque check) on the worker thread.
        self.tracker = PathTracker(cfg.tracker_config(AsocModel(self.vehicle, cfg.model)))
        self.monitor = SafetyMonitor(cfg.safety_config())
        self._resets: int | None = None  # the simulator's reset count (simulator/resets), None: none yet
        self._dedup = PathDeduplicator()
        # inputs (the latest of each)
        # (taken raw and decoded by asoc_ugv_sim.state_codec: rclpy's Odometry costs ~50 us a message)
        self._odom: OdometrySample | None = None
        self._joints: JointSample | None = None
        self._joint_map = JointMap(n)
        self._decode_joints = JointStateDecoder()  # (the simulator's layout remembered: the fast path)
        _load_period_kernels(n)
        self._paths = 0  # paths accepted in lock-step (timer mode: the builder counts)
        self._last_answered_ns = -1
        self._log = functools.partial(log_events, self.get_logger(), throttle=_THROTTLE)  # (any thread)
        # timer mode: paths are decoded and built in a worker thread (see the module docstring)
        self._velocity_now: np.ndarray | None = None  # inertial velocity of the last valid state (the worker reads it)
        self._builder = None if cfg.lockstep else PathBuilder(self.tracker, lambda: odom_pose(self._odom), self._log,
                                                               lambda: self._velocity_now)
        self._stats = ControlStats()
        self.velocity = VelocityCommand(cfg.velocity_limits())
        self._now_ns = 0  # [ns] the last control time
        self._period_ns = round(cfg.period * 1e9)  # [ns] control period (lock-step: the simulator's, if they agree)
        sim_time = bool(self.get_parameter("use_sim_time").value)
        self._state_clock = StateClock(self.get_clock()) if cfg.lockstep and not sim_time else None

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Publishers keep history_depth samples so that a slow reader (a recorder on a loaded
        # machine, lock-step at several hundred commands/s) loses nothing; subscriptions keep 10.
        out = QoSProfile(depth=cfg.history_depth, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub_cmd = self.create_publisher(Float64MultiArray, interface.COMMAND, out)
        self._pub_ref = self.create_publisher(Odometry, "~/reference", out)
        self._pub_err = self.create_publisher(Vector3Stamped, "~/tracking_error", out)
        self._pub_status = self.create_publisher(String, "~/status", latched)
        self._pub_plan = self.create_publisher(Path, interface.PLAN, latched)  # the accepted path, for bags
        self._pub_diag = self.create_publisher(DiagnosticArray, interface.DIAGNOSTICS, out)
        self._subscribe(qos, latched)
        self._watch = PublisherWatch(self, (interface.ODOM, interface.JOINT_STATES, interface.PATH))
        self.action = FollowPathServer(self, self._on_path, self._stop_for)

        self._cmd_msg = float64_array_template(2 * n)  # the command, serialized once
        self._zero = np.zeros(2 * n)
        self._ref_msg, self._err_msg = reference_templates(cfg.odom_frame)
        self._ref_values, self._err_values = np.empty(7), np.empty(3)

        if not cfg.lockstep:
            self.create_timer(cfg.period, self._on_timer)  # node clock: sim time with use_sim_time
        # Diagnostics on the wall clock (sim time stands still while a lock-step simulation waits).
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(cfg.diagnostics_period, self._on_diagnostics, clock=steady)
        self._pub_status.publish(String(data=self.tracker.status))
        self.get_logger().info(
            f"controller: {cfg.controller_type} on the {cfg.model} model of {n} casters, "
            + ("lockstep (one command per state)" if cfg.lockstep else f"{cfg.control_rate:g} Hz")
        )

    # -- inputs --------------------------------------------------------------------------------

    def _subscribe(self, qos: QoSProfile, latched: QoSProfile) -> None:
        # Raw: decode_path reads the poses straight into arrays (rclpy's own conversion of a
        # 10^5-pose path into Python objects would stall the control loop for seconds). Two
        # subscriptions: transient local (a path sent before the controller starts) and volatile
        # (a volatile publisher, incompatible with the first); a latched publisher feeds both,
        # so each message is taken once (PathDeduplicator).
        events = SubscriptionEventCallbacks(incompatible_qos=functools.partial(self._on_incompatible, True))
        self.create_subscription(Path, interface.PATH, functools.partial(self._on_path_from, 0), latched, raw=True,
                                 event_callbacks=events)
        volatile = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        events = SubscriptionEventCallbacks(incompatible_qos=functools.partial(self._on_incompatible, False))
        self.create_subscription(Path, interface.PATH, functools.partial(self._on_path_from, 1), volatile, raw=True,
                                 event_callbacks=events)
        self.create_subscription(Odometry, interface.ODOM, self._on_odom, qos, raw=True)
        self.create_subscription(JointState, interface.JOINT_STATES, self._on_joints, qos, raw=True)
        self.create_subscription(UInt32, interface.RESETS, self._on_resets, latched)
        self.create_subscription(TwistStamped if self.config.cmd_vel_stamped else Twist, interface.CMD_VEL,
                                 self._on_cmd_vel, qos)

    def _on_odom(self, data: bytes) -> None:
        try:
            self._odom = decode_odometry(data)
        except StateDecodeError as exc:  # dropped, as a message the middleware could not deserialize
            self.get_logger().error(f"{interface.ODOM}: {exc}", throttle_duration_sec=_THROTTLE)
            return
        self._answer_lockstep()  # (lock-step only)

    def _on_joints(self, data: bytes) -> None:
        try:
            msg = self._decode_joints(data)
        except StateDecodeError as exc:
            self.get_logger().error(f"{interface.JOINT_STATES}: {exc}", throttle_duration_sec=_THROTTLE)
            return
        error = self._joint_map.match_sample(msg)
        if error is not None:
            self.get_logger().error(error)
        self._joints = msg
        self._answer_lockstep()

    def _on_resets(self, msg: UInt32) -> None:
        self._resets = int(msg.data)

    def _on_incompatible(self, latched: bool, event: Any) -> None:
        text = incompatible_path_qos(latched, event.last_policy_kind)
        if text is not None:
            self.get_logger().error(text)

    def _on_path_from(self, source: int, data: bytes) -> None:
        if self._dedup.first(source, data):
            self._on_path(data)

    def _on_path(self, data: bytes, tag: Any = None) -> None:
        """A raw path from /path or an action goal (``tag``: its key)."""
        if self._builder is not None:  # timer mode: decode and build in the worker
            self._builder.submit(functools.partial(self._decode, data, tag))
            return
        prepared = self._decode(data, tag)  # lock-step: decode now, build at the next tick
        if prepared.why is not None:
            self._apply(self.tracker.reject(prepared.why, tag))
            return
        self.tracker.set_path(prepared.poses, prepared.stamps, tag)  # type: ignore[arg-type]
        self._paths += 1
        self._answer_lockstep()

    def _stop_for(self, tag: Any) -> None:
        """The active stop at the next tick (a cancel, a failed goal): it supersedes a path being built."""
        if self._builder is not None:
            self._builder.drop()
        self.tracker.set_path(np.zeros((0, 3)), np.zeros(0), tag)
        self._answer_lockstep()

    def _on_cmd_vel(self, msg: TwistStamped | Twist) -> None:
        now_ns = self._odom.stamp_ns if self.config.lockstep and self._odom is not None \
            else self.get_clock().now().nanoseconds  # receipt, on the control clock
        started = not self.velocity.active
        log = self.get_logger()
        for text in take_velocity(self.velocity, msg, now_ns):
            log.warning(text, throttle_duration_sec=_THROTTLE)
        if started and self.velocity.active:  # a velocity command preempts a path, a goal and a path being built
            if self._builder is not None:
                self._builder.drop()
            self.action.preempt(PREEMPTED_BY_VELOCITY)
            self._apply(self.tracker.release(VELOCITY_STATUS))
            log.info(f"velocity commands on {interface.CMD_VEL} (timeout {self.config.cmd_vel_timeout:g} s)")
        self._answer_lockstep()

    def _decode(self, data: bytes, tag: Any = None) -> PreparedPath:
        """Decode and check a raw Path (any thread); a rejection is logged here, its status set later."""
        path, why = decode_checked(data, self.config.odom_frame, self.tracker.check)
        if why is not None:
            self.get_logger().error(f"path rejected: {why}")
            return PreparedPath(why=why, tag=tag)
        self._pub_plan.publish(data)  # raw: the path as received, on the latched ~/plan
        self._log(describe_path(path.poses, path.stamps, self.config.nominal_speed))  # type: ignore[union-attr]
        return PreparedPath(poses=path.poses, stamps=path.stamps, tag=tag)  # type: ignore[union-attr]

    # -- control -------------------------------------------------------------------------------

    def _building(self) -> bool:
        return self._builder is not None and self._builder.busy

    def _answer_lockstep(self) -> None:
        """One command per simulator state: both inputs carry the same, new stamp."""
        if not (self.config.lockstep and self._odom is not None and self._joints is not None
                and (self.tracker.active or self._building() or self.velocity.active)):
            return
        stamp = self._odom.stamp_ns
        if stamp != self._joints.stamp_ns or stamp <= self._last_answered_ns:
            return
        self._last_answered_ns = stamp
        if self._state_clock is not None:
            self._state_clock.set(stamp)
        self._control(stamp)

    def _on_timer(self) -> None:
        self._control(self.get_clock().now().nanoseconds)

    def _control(self, now_ns: int) -> None:
        """One control step at time ``now_ns``: read the state, ask the tracker, run the law, publish."""
        self._stats.ticks += 1
        self._now_ns = now_ns
        timeout = None if self.config.lockstep else self.config.odom_timeout
        state = read_state(self._odom, self._joints, self._joint_map, now_ns, timeout)
        self._velocity_now = None if isinstance(state, NoState) else state.velocity.copy()
        if isinstance(state, NoState):
            self.monitor.observe(now_ns, None, None, resets=self._resets)
            self._stats.stale_ticks += 1
            if state.malformed:  # as before: zero torque and a warning, the status stays
                self.get_logger().warning(state.why, throttle_duration_sec=_THROTTLE)
            else:
                if self.velocity.active:  # its reference would run on: stop when the state comes back
                    self.velocity.end()
                    self._stop_for(None)
                self._apply(self.tracker.no_state(state.why, building=self._building()))
            self._publish_torque(self._zero)
            return
        speed = math.hypot(state.velocity[0], state.velocity[1])
        why = self.monitor.observe(now_ns, self._odom.stamp_ns, state.pose, speed,  # type: ignore[union-attr]
                                   self._resets)
        if why is not None:
            self._abort(why, state)
        ready = self._builder.take() if self._builder is not None else None
        step = self.tracker.update(now_ns, state.pose, ready, velocity=state.velocity)
        self._apply(step)
        if step.started:
            self.controller.reset()
        ref = self._velocity_reference(state) if self.velocity.active and not step.taken else step.reference
        if self.velocity.active and step.taken:  # a path (or a stop) took over from the velocity commands
            self.velocity.end()
        tracking = self.tracker.tracking or self.velocity.active
        why = self.monitor.tracking_error(state.pose, ref) if ref is not None and tracking else None
        if why is not None:
            ref = self._abort(why, state).reference
        if ref is None:
            self._publish_torque(self._zero)
            return
        tau = self._law(state, ref)
        why = non_finite_output(tau, ref)
        if why is not None:  # zero torque now, the active stop from the next tick
            self._abort(why, state)
            self._publish_torque(self._zero)
            return
        self._publish_torque(tau)
        if self.config.lockstep:  # the next state's reference, while the simulator steps (used if the time matches)
            self.tracker.prefetch(now_ns + self._period_ns)
        self.action.feedback(now_ns, state.pose, speed)
        # Stamped with the state's time, not the tick's: the reference is what the state of that
        # stamp was compared with (in wall mode the latest /odom is up to one publish period older
        # than the tick), so /controller/reference pairs with /odom as the error does. Lock-step: equal.
        # Decimated (reference_decimation): in lock-step two messages per step would cost as much as the loop.
        if (self._stats.ticks - 1) % self.config.reference_every:
            return
        self._publish_reference(self._odom.stamp_ns if self._odom is not None else now_ns, state.pose, ref)

    def _velocity_reference(self, state: MeasuredState) -> Reference | None:
        """The reference of the velocity commands; the active stop once the last one is too old."""
        ref = self.velocity.update(self._now_ns, state.pose, state.velocity)
        if ref is not None:
            return ref
        text = f"velocity command older than cmd_vel_timeout {self.config.cmd_vel_timeout:g} s: stopping"
        out = self.tracker.stop_from(self._now_ns, state.pose, state.velocity, IDLE, Event(logging.INFO, text))
        self._apply(out)
        return out.reference

    def _abort(self, why: str, state: MeasuredState) -> Output:
        """Abort what is tracked (a path, a hold or the velocity commands) into the active stop."""
        if self.velocity.active:
            self.velocity.end()
            event = Event(logging.ERROR, f"velocity commands aborted: {why}; stopping")
            out = self.tracker.stop_from(self._now_ns, state.pose, state.velocity, ABORTED + why, event)
        else:
            out = self.tracker.abort(why, self._now_ns, state.pose, state.velocity)
        self._apply(out)
        return out

    def _law(self, state: MeasuredState, ref: Reference) -> np.ndarray:
        """Run the control law (timed for /diagnostics); zero torque if it refuses the inputs."""
        c0 = time.perf_counter()
        try:
            tau = self.controller.compute(state.pose, state.velocity, state.alpha, state.wheel_speeds, ref)
        except ValueError as exc:
            self._stats.law_errors += 1
            self.get_logger().error(f"zero torque: {exc}", throttle_duration_sec=_THROTTLE)
            tau = self._zero
        self._stats.computed(time.perf_counter() - c0)
        return tau

    # -- outputs -------------------------------------------------------------------------------

    def _apply(self, out: Output) -> None:
        """Log what the tracker said, publish its status changes in order, end the goals it decided."""
        self._log(out.events)
        for status in out.statuses:
            self._pub_status.publish(String(data=status))
        self.action.observe(out, self.tracker.stopped(self._now_ns))

    def _publish_reference(self, stamp_ns: int, pose: np.ndarray, ref: Reference) -> None:
        """~/reference and ~/tracking_error stamped ``stamp_ns`` (volatile: while nobody subscribes, not built)."""
        if self._pub_ref.get_subscription_count():
            self._pub_ref.publish(self._ref_msg.fill(stamp_ns, reference_values(self._ref_values, ref)))
        if self._pub_err.get_subscription_count():
            self._pub_err.publish(self._err_msg.fill(stamp_ns, error_values(self._err_values, pose, ref)))

    def _publish_torque(self, tau: np.ndarray) -> None:
        publish_timed(self._pub_cmd, self._cmd_msg, tau, self._stats, self.get_logger())

    def _on_diagnostics(self) -> None:
        for text in self._watch.check():
            self.get_logger().warning(text)
        current = self.tracker.status
        paths = self._paths + (self._builder.paths if self._builder is not None else 0)
        stats = self._stats.values()
        values = {"status": current, "controller_type": self.config.controller_type, "ticks": stats.pop("ticks"),
                  "stale_ticks": stats.pop("stale_ticks"), "saturation_count": self.controller.saturation_count,
                  **stats, "paths": paths,  # (in this order)
                  # the uniform time scale of the path being tracked (> 1: slowed to the limits)
                  "time_scale": self.tracker.trajectory.time_scale if self.tracker.trajectory is not None else 1.0}
        self._pub_diag.publish(diagnostics_message(f"{self.get_name()}: control", current, values,
                                                   self.get_clock().now().to_msg()))

    def on_exit(self) -> None:
        """Last words: zero torque (waits up to 0.5 s for it to be acknowledged)."""
        if self._builder is not None:
            self._builder.shutdown()
        self.action.shutdown()
        self._publish_torque(self._zero)
        self._pub_cmd.wait_for_all_acked(Duration(seconds=0.5))
        # A decimated reference and error are sparse: a lost sample waits longer for its repair, so
        # a recorder may still be missing the last ones; give them the time (nothing waits if acked).
        for pub in (self._pub_ref, self._pub_err):
            pub.wait_for_all_acked(Duration(seconds=2.0))
        print("[controller] zero torque sent on shutdown", flush=True)


USAGE = f"""
usage: controller [--help] [--ros-args --params-file config/asoc_ugv.yaml -p name:=value ...]

Path-tracking controller node: /path, the follow_path action, ~/cmd_vel, /odom, /joint_states in; wheel torques on
/wheel_torque_controller/commands, /controller/reference, /controller/tracking_error,
/controller/status, /diagnostics out. See docs/ros_interface.md.

parameters:
{config_help(ControllerConfig)}
{vehicle_help()}
"""


def main(args: list[str] | None = None) -> int:
    """Entry point (``args`` as ``sys.argv``, program name first)."""
    return run_node("controller", USAGE, ControllerNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
