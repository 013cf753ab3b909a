"""``controller``: path tracking with wheel torques, as a ROS 2 node.

Subscribes to ``/path`` (nav_msgs/Path, reliable + transient local, so a path
sent before the controller starts still arrives), ``/odom`` and ``/joint_states``
(joints matched by name: caster heading ``alpha_i = swivel_i + phi``; wheel
speeds), and publishes the 2n wheel torques on ``/wheel_torque_controller/commands``
(std_msgs/Float64MultiArray, joint order of docs/architecture.md), the reference it
tracks (``/controller/reference``), its tracking error (``/controller/tracking_error``),
its status (``/controller/status``, transient local) and ``/diagnostics``.

The control law is :class:`~asoc_ugv_control.controllers.InverseDynamicsController`
(eqs. (32)-(34)) or :class:`~asoc_ugv_control.controllers.KinematicController`,
on the controller's own model (its ``vehicle.*`` parameters and ``model`` variant);
the reference is a :class:`~asoc_ugv_control.trajectory.Trajectory` through the path's poses.

Paths
    A new path preempts the old one. Its first pose is where the vehicle should
    start; if the vehicle is farther than ``start_tolerance`` [m] (or
    ``start_yaw_tolerance`` [rad]) from it, the current pose is prepended, so the
    reference starts where the vehicle is and first leads it to the path (timed
    paths: at ``nominal_speed``/``nominal_yaw_rate``, before the first stamp).
    The trajectory time starts at the first control step after receipt. In timer
    mode a path is decoded and its trajectory built in a worker thread, so that a
    long path (10^5 poses: tens of milliseconds, more on a loaded machine) does not
    delay the control ticks: the current path or hold goes on until the new one is
    ready (the current pose prepended is then the one of the latest odometry when
    the build began). A path superseded by a newer one before it is built is
    dropped. In lock-step the build is done at the tick (the simulation waits for
    it), so that a run is reproducible. At the
    end the controller holds the last pose, publishes ``complete`` and logs
    ``path complete``. An empty path stops the vehicle: it holds the pose it is at
    (status ``idle``). A path in another frame than ``odom_frame``, or with a
    pose that cannot be converted (non-finite, zero-norm quaternion), is rejected
    (status ``rejected: <why>``, error log) and the current path, if any, goes on.

Safety
    Odometry or joint states older than ``odom_timeout`` (or none yet, or with a
    non-finite value: the warning names the field or joint) mean zero torque, a
    throttled warning and status ``stale_odometry``, and abort a path being tracked;
    on shutdown a zero-torque command is sent.

Time
    With ``lockstep:=false`` the law runs on a timer at ``control_rate`` (the node
    clock: with ``use_sim_time:=true`` it follows ``/clock``). With
    ``lockstep:=true`` it computes exactly one command per state the simulator
    publishes (``/odom`` and ``/joint_states`` with the same stamp), using that
    stamp as the time; while it has no path it does not answer, so a lock-step
    simulation stays at its initial state until a path arrives.
"""

from __future__ import annotations

import array
import math
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from asoc_ugv_sim.model import AsocModel, wrap_angle
from asoc_ugv_sim.params import ParameterError
from asoc_ugv_sim.ros_params import (
    PathConversionError,
    config_help,
    decode_path,
    declare_config,
    declare_vehicle_params,
    ns_to_stamp,
    param,
    quaternion_to_yaw,
    run_node,
    stamp_to_ns,
    vehicle_help,
)

from .controllers import InverseDynamicsController, KinematicController
from .trajectory import Reference, Trajectory, TrajectoryError

__all__ = ["ControllerConfig", "ControllerNode", "main"]

CONTROLLER_TYPES = ("inverse_dynamics", "kinematic")
_PUBLISH_BLOCKED = 0.05  # [s] a torque publish longer than this is reported as blocked in the middleware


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
    kinematic_kp: float = param(3.0, "kinematic: position gain K", unit="1/s", lo=0.0, hi=1e6)
    wheel_gain: float = param(2.0, "kinematic: wheel velocity servo gain K_w", unit="N m s/rad", gt=0.0, hi=1e6)
    kinematic_feedforward: bool = param(False, "kinematic: add the model's torque for the reference acceleration")
    torque_limit: float = param(0.0, "per-wheel torque limit (0: none)", unit="N m", lo=0.0, hi=1e6)
    nominal_speed: float = param(1.0, "speed of untimed paths", unit="m/s", gt=0.0, hi=100.0)
    nominal_yaw_rate: float = param(1.0, "largest yaw rate of untimed paths", unit="rad/s", gt=0.0, hi=100.0)
    corner: str = param("blend", "corners: blend (continuous velocity) or impulse (velocity jumps, as given)",
                        choices=("blend", "impulse"))
    max_accel: float = param(1.0, "blend: linear acceleration of corner and start/stop ramps", unit="m/s^2",
                             gt=0.0, hi=1000.0)
    max_yaw_accel: float = param(2.0, "blend: yaw acceleration of corner and start/stop ramps", unit="rad/s^2",
                                 gt=0.0, hi=1000.0)
    odom_timeout: float = param(0.25, "odometry or joint states older than this mean zero torque (timer mode)",
                                unit="s", gt=0.0, hi=3600.0)
    start_tolerance: float = param(0.05, "prepend the current pose to a path whose first pose is farther than this",
                                   unit="m", lo=0.0, hi=1e6)
    start_yaw_tolerance: float = param(0.1, "... or whose first heading differs by more than this", unit="rad",
                                       lo=0.0, hi=math.pi)
    odom_frame: str = param("odom", "frame of the odometry; paths in another frame are rejected")
    history_depth: int = param(
        1000, "samples each publisher keeps for a slow reader (reliable, keep-last): a reader (a recorder) may "
        "fall this many commands behind before it loses one", lo=10, hi=100_000)
    diagnostics_period: float = param(1.0, "period of /diagnostics", unit="s", lo=0.1, hi=3600.0)

    def __post_init__(self) -> None:
        if not self.odom_frame:
            raise ParameterError("odom_frame: must not be empty")

    @property
    def period(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_rate


@dataclass
class _Prepared:
    """A path made ready off the control thread: rejected (``why``), or poses and maybe a trajectory."""

    why: str | None = None
    poses: np.ndarray | None = None
    stamps: np.ndarray | None = None
    trajectory: Trajectory | None = None  # None with poses: build at the tick (no state yet, or empty)


@dataclass
class _State:
    """The measured state the law needs, from one /odom and one /joint_states."""

    pose: np.ndarray  # (3,) X, Y, phi [m, m, rad]
    velocity: np.ndarray  # (3,) inertial Xdot, Ydot, phidot
    alpha: np.ndarray  # (n,) absolute caster headings [rad]
    wheel_speeds: np.ndarray  # (2n,) [rad/s]


class ControllerNode(Node):
    """The controller; see the module docstring. ``Node`` kwargs (e.g. ``context``) pass through."""

    def __init__(self, node_name: str = "controller", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.config = cfg = declare_config(self, ControllerConfig)
        self.vehicle = declare_vehicle_params(self)
        self.model = AsocModel(self.vehicle, cfg.model)
        self.n = n = self.model.n
        limit = cfg.torque_limit if cfg.torque_limit > 0.0 else None
        if cfg.controller_type == "inverse_dynamics":
            self.controller: InverseDynamicsController | KinematicController = InverseDynamicsController(
                self.model, kp=cfg.kp, kd=cfg.kd, torque_limit=limit,
                hold_period=cfg.period if cfg.hold_compensation else None,
            )
        else:
            self.controller = KinematicController(
                self.model, kp=cfg.kinematic_kp, wheel_gain=cfg.wheel_gain, torque_limit=limit,
                feedforward=cfg.kinematic_feedforward,
            )
        # Load the compiled model kernels now (numba: up to seconds on first use), not at the first
        # control step of a path, which would stall the loop.
        x0 = self.model.initial_state()
        self.controller.compute(x0[0:3], x0[3:6], x0[6 : 6 + n], np.zeros(2 * n),
                                Reference(np.zeros(3), np.zeros(3), np.zeros(3)))
        self.controller.reset()
        self._hold_sample = cfg.period if (cfg.hold_compensation and cfg.controller_type == "inverse_dynamics") else 0.0
        self._swivel_names = [f"caster{i}_swivel_joint" for i in range(n)]
        self._wheel_names = [f"caster{i}_{side}_wheel_joint" for i in range(n) for side in ("right", "left")]

        # inputs
        self._odom: Odometry | None = None
        self._joints: JointState | None = None
        self._joint_names: tuple[str, ...] = ()
        self._swivel_idx = np.zeros(n, dtype=np.intp)
        self._wheel_idx = np.zeros(2 * n, dtype=np.intp)
        self._joints_ok = False
        # reference
        self._pending: tuple[np.ndarray, np.ndarray] | None = None
        self._trajectory: Trajectory | None = None
        self._hold: Reference | None = None
        self._t0_ns = 0
        self._complete = False
        self._status = ""
        self._base_status = "idle"
        self._paths = 0
        self._last_answered_ns = -1
        # timer mode: paths are decoded and built in a worker thread (see the module docstring)
        self._builder: ThreadPoolExecutor | None = None if cfg.lockstep else ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="path_builder")
        self._building: Future[_Prepared] | None = None
        self._path_seq = 0
        # statistics
        self._ticks = 0
        self._stale_ticks = 0
        self._compute_time = 0.0
        self._compute_max = 0.0
        self._compute_count = 0
        self._publish_max = 0.0
        self._errors = 0

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Publishers keep history_depth samples so that a slow reader (a recorder on a loaded
        # machine, lock-step at several hundred commands/s) loses nothing; subscriptions keep 10.
        out = QoSProfile(depth=cfg.history_depth, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub_cmd = self.create_publisher(Float64MultiArray, "wheel_torque_controller/commands", out)
        self._pub_ref = self.create_publisher(Odometry, "~/reference", out)
        self._pub_err = self.create_publisher(Vector3Stamped, "~/tracking_error", out)
        self._pub_status = self.create_publisher(String, "~/status", latched)
        self._pub_diag = self.create_publisher(DiagnosticArray, "diagnostics", out)
        # Raw: decode_path reads the poses straight into arrays (rclpy's own conversion of a
        # 10^5-pose path into Python objects would stall the control loop for seconds).
        self.create_subscription(Path, "path", self._on_path, latched, raw=True)
        self.create_subscription(Odometry, "odom", self._on_odom, qos)
        self.create_subscription(JointState, "joint_states", self._on_joints, qos)

        self._cmd_msg = Float64MultiArray()
        self._zero = np.zeros(2 * n)
        self._ref_msg = Odometry()
        self._ref_msg.header.frame_id = cfg.odom_frame
        self._ref_msg.child_frame_id = "base_link_desired"
        self._err_msg = Vector3Stamped()
        self._err_msg.header.frame_id = cfg.odom_frame

        if not cfg.lockstep:
            self.create_timer(cfg.period, self._on_timer)  # node clock: sim time with use_sim_time
        # Diagnostics on the wall clock (sim time stands still while a lock-step simulation waits).
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(cfg.diagnostics_period, self._on_diagnostics, clock=steady)
        self._set_status("idle")
        self.get_logger().info(
            f"controller: {cfg.controller_type} on the {cfg.model} model of {n} casters, "
            + ("lockstep (one command per state)" if cfg.lockstep else f"{cfg.control_rate:g} Hz")
        )

    # -- inputs --------------------------------------------------------------------------------

    def _on_odom(self, msg: Odometry) -> None:
        self._odom = msg
        if self.config.lockstep:
            self._answer_lockstep()

    def _on_joints(self, msg: JointState) -> None:
        names = tuple(msg.name)
        if names != self._joint_names:
            self._joint_names = names
            self._map_joints(names)
        self._joints = msg
        if self.config.lockstep:
            self._answer_lockstep()

    def _map_joints(self, names: tuple[str, ...]) -> None:
        index = {name: i for i, name in enumerate(names)}
        missing = [nm for nm in (*self._swivel_names, *self._wheel_names) if nm not in index]
        self._joints_ok = not missing
        if missing:
            self.get_logger().error(f"joint_states lacks joint(s) {', '.join(missing)}: no control until they come")
            return
        self._swivel_idx[:] = [index[nm] for nm in self._swivel_names]
        self._wheel_idx[:] = [index[nm] for nm in self._wheel_names]

    def _on_path(self, data: bytes) -> None:
        if self._builder is None:  # lock-step: decode now, build at the next tick
            prepared = self._decode(data)
            if prepared.why is not None:
                self._set_status(f"rejected: {prepared.why}")
                return
            self._pending = (prepared.poses, prepared.stamps)  # type: ignore[assignment]
            self._paths += 1
            self._answer_lockstep()
            return
        self._path_seq += 1
        self._building = self._builder.submit(self._prepare, data, self._path_seq)

    def _decode(self, data: bytes) -> _Prepared:
        """Decode and check a raw Path; a rejection is logged and published as the status."""
        frame = self.config.odom_frame
        why = None
        try:
            path = decode_path(data, Path)
        except PathConversionError as exc:
            why = str(exc)
        else:
            if path.frame_id != frame:
                why = f"path frame {path.frame_id!r} is not the odometry frame {frame!r}"
            else:
                wrong = path.first_pose_frame_not_in(("", frame))
                if wrong is not None:
                    why = f"pose {wrong[0]}: frame {wrong[1]!r} is not the odometry frame {frame!r}"
        if why is not None:
            self.get_logger().error(f"path rejected: {why}")
            return _Prepared(why=why)
        poses, stamps = path.poses, path.stamps
        if poses.shape[0] > 1 and np.ptp(stamps) > 0.0 and not (np.diff(stamps) > 0.0).all():
            k = int(np.argmax(np.diff(stamps) <= 0.0)) + 1
            how = "repeats" if stamps[k] == stamps[k - 1] else "goes backwards"
            self.get_logger().warning(
                f"path stamps are not strictly increasing (pose {k}'s stamp {how}): the stamps are "
                f"ignored and the path is timed at nominal_speed {self.config.nominal_speed:g} m/s"
            )
        self.get_logger().info(f"path received: {poses.shape[0]} poses" if poses.shape[0] else "empty path: stopping")
        return _Prepared(poses=poses, stamps=stamps)

    def _prepare(self, data: bytes, seq: int) -> _Prepared:
        """Worker thread: decode, check and build; the control thread installs the result."""
        prepared = self._decode(data)
        if prepared.why is not None:
            return prepared
        self._paths += 1  # only this thread counts paths in timer mode
        if prepared.poses is None or prepared.poses.shape[0] == 0:
            return prepared
        if seq != self._path_seq:  # a newer path is queued: its future replaced this one, never collected
            return prepared
        pose = self._latest_pose()
        if pose is not None:
            try:
                prepared.trajectory = self._make_trajectory(prepared.poses, prepared.stamps, pose)  # type: ignore[arg-type]
            except TrajectoryError as exc:
                self.get_logger().error(f"path rejected: {exc}")
                prepared.why = str(exc)
        return prepared

    def _latest_pose(self) -> np.ndarray | None:
        """(X, Y, phi) of the latest odometry, or None if none or not convertible."""
        odom = self._odom
        if odom is None:
            return None
        q = odom.pose.pose.orientation
        try:
            yaw = quaternion_to_yaw(q.x, q.y, q.z, q.w)
        except ValueError:
            return None
        p = odom.pose.pose.position
        pose = np.array((p.x, p.y, yaw))
        return pose if np.isfinite(pose).all() else None

    def _collect(self, now_ns: int) -> None:
        """Control thread: take a path the worker has made ready; it starts at ``now_ns``."""
        fut = self._building
        if fut is None or not fut.done():
            return
        self._building = None
        try:
            prepared = fut.result()
        except Exception as exc:  # noqa: BLE001 - a bug in the worker must not end the control loop
            self.get_logger().error(f"path rejected: {type(exc).__name__}: {exc}")
            self._set_status(f"rejected: {exc}")
            return
        if prepared.why is not None:
            self._set_status(f"rejected: {prepared.why}")
            return
        if prepared.trajectory is None:
            self._pending = (prepared.poses, prepared.stamps)  # type: ignore[assignment]
        else:
            self._pending = None
            self._install(prepared.trajectory, now_ns)

    # -- control -------------------------------------------------------------------------------

    def _active(self) -> bool:
        return (self._trajectory is not None or self._hold is not None or self._pending is not None
                or self._building is not None)

    def _answer_lockstep(self) -> None:
        """One command per simulator state: both inputs carry the same, new stamp."""
        if self._odom is None or self._joints is None or not self._active():
            return
        stamp = stamp_to_ns(self._odom.header.stamp)
        if stamp != stamp_to_ns(self._joints.header.stamp) or stamp <= self._last_answered_ns:
            return
        self._last_answered_ns = stamp
        self._control(stamp)

    def _on_timer(self) -> None:
        self._control(self.get_clock().now().nanoseconds)

    def _read_state(self, now_ns: int) -> _State | None:
        """The measured state, or None (zero torque) if missing, stale or malformed."""
        odom, joints = self._odom, self._joints
        why = None
        if odom is None or joints is None:
            why = "no odometry or joint states yet"
        elif not self._joints_ok:
            why = "joint_states lacks joints of this vehicle"
        elif not self.config.lockstep:
            timeout = self.config.odom_timeout
            age = (now_ns - min(stamp_to_ns(odom.header.stamp), stamp_to_ns(joints.header.stamp))) * 1e-9
            if age > timeout:
                why = (f"odometry or joint states {age:.3f} s old (> odom_timeout {timeout:g} s); "
                       "with the simulator in sim or lockstep mode, run with use_sim_time:=true")
        if why is None:
            q = odom.pose.pose.orientation  # type: ignore[union-attr]
            try:
                yaw = quaternion_to_yaw(q.x, q.y, q.z, q.w)
            except ValueError as exc:
                why = f"odometry orientation: {exc}"
        if why is None:
            return self._state_from(odom, joints, yaw)  # type: ignore[arg-type]
        self._invalid(why)
        return None

    def _invalid(self, why: str) -> None:
        """No valid state this tick: count it, warn, abort a path being tracked, status ``stale_odometry``."""
        self._stale_ticks += 1
        if self._active():
            self.get_logger().warning(f"zero torque: {why}", throttle_duration_sec=2.0)
            if self._trajectory is not None and self._pending is None:
                # The reference runs on in time while the vehicle is not controlled: resuming
                # it later would pull the vehicle towards a point metres away. Abort the path;
                # when the state returns, hold the pose the vehicle is at until a new path.
                self._trajectory = None
                self._hold = None
                self._pending = (np.empty((0, 3)), np.empty(0))
                self._base_status = "idle"
                self.get_logger().error("path aborted: no valid state while tracking; "
                                        "the vehicle will hold its pose until a new path comes")
            self._set_status("stale_odometry")

    def _state_from(self, odom: Odometry, joints: JointState, yaw: float) -> _State | None:
        """The state from one /odom and one /joint_states, or None (counted, warned) if malformed."""
        p = odom.pose.pose.position
        tw = odom.twist.twist
        c, s = math.cos(yaw), math.sin(yaw)
        vx, vy = tw.linear.x, tw.linear.y  # base_link (REP 105) -> odom
        pos = np.frombuffer(joints.position, dtype=np.float64) if isinstance(joints.position, array.array) \
            else np.asarray(joints.position, float)  # type: ignore[union-attr]
        vel = np.frombuffer(joints.velocity, dtype=np.float64) if isinstance(joints.velocity, array.array) \
            else np.asarray(joints.velocity, float)  # type: ignore[union-attr]
        if pos.shape[0] != len(self._joint_names) or vel.shape[0] != len(self._joint_names):
            self._stale_ticks += 1
            self.get_logger().warning("joint_states without positions or velocities for every joint",
                                      throttle_duration_sec=2.0)
            return None
        state = _State(
            pose=np.array((p.x, p.y, yaw)),
            velocity=np.array((c * vx - s * vy, s * vx + c * vy, tw.angular.z)),
            alpha=pos[self._swivel_idx] + yaw,
            wheel_speeds=vel[self._wheel_idx],
        )
        if not (np.isfinite(state.pose).all() and np.isfinite(state.velocity).all()
                and np.isfinite(state.alpha).all() and np.isfinite(state.wheel_speeds).all()):
            self._invalid(self._non_finite(odom, pos, vel))
            return None
        return state

    def _non_finite(self, odom: Odometry, pos: np.ndarray, vel: np.ndarray) -> str:
        """Which input is not finite, named by its message, field or joint (the slow path)."""
        p, tw = odom.pose.pose.position, odom.twist.twist
        if not (math.isfinite(p.x) and math.isfinite(p.y)):
            return f"/odom pose.position (x {p.x!r}, y {p.y!r}) is not finite"
        if not (math.isfinite(tw.linear.x) and math.isfinite(tw.linear.y) and math.isfinite(tw.angular.z)):
            return (f"/odom twist (linear.x {tw.linear.x!r}, linear.y {tw.linear.y!r}, "
                    f"angular.z {tw.angular.z!r}) is not finite")
        for what, values, idx, names in (("position", pos, self._swivel_idx, self._swivel_names),
                                         ("velocity", vel, self._wheel_idx, self._wheel_names)):
            bad = ~np.isfinite(values[idx])
            if bad.any():
                i = int(np.argmax(bad))
                return f"/joint_states {what} of {names[i]} is not finite ({float(values[idx][i])!r})"
        return "odometry or joint states not finite"

    def _start_pending(self, state: _State, now_ns: int) -> None:
        poses, stamps = self._pending  # type: ignore[misc]
        self._pending = None
        if poses.shape[0] == 0:
            self._trajectory = None
            self._hold = Reference(state.pose.copy(), np.zeros(3), np.zeros(3))
            self._complete = False
            self._base_status = "idle"
            self._set_status("idle")
            self.get_logger().info(f"holding x {state.pose[0]:.3f} m, y {state.pose[1]:.3f} m")
            return
        try:
            traj = self._make_trajectory(poses, stamps, state.pose)
        except TrajectoryError as exc:
            self.get_logger().error(f"path rejected: {exc}")
            self._set_status(f"rejected: {exc}")
            return
        self._install(traj, now_ns)

    def _make_trajectory(self, poses: np.ndarray, stamps: np.ndarray, pose: np.ndarray) -> Trajectory:
        """The trajectory of a path for a vehicle at ``pose`` (prepended if away from the start)."""
        cfg = self.config
        first = poses[0]
        dist = math.hypot(pose[0] - first[0], pose[1] - first[1])
        dyaw = float(wrap_angle(pose[2] - first[2]))
        if dist > cfg.start_tolerance or abs(dyaw) > cfg.start_yaw_tolerance:
            here = np.array((pose[0], pose[1], first[2] + dyaw))
            lead = max(dist / cfg.nominal_speed, abs(dyaw) / cfg.nominal_yaw_rate)
            poses = np.vstack((here, poses))
            stamps = np.concatenate(([stamps[0] - lead], stamps))
            self.get_logger().info(f"vehicle {dist:.3f} m, {dyaw:.3f} rad from the path's start: "
                                   "prepending the current pose")
        return Trajectory.from_poses(
            poses, stamps, nominal_speed=cfg.nominal_speed, nominal_yaw_rate=cfg.nominal_yaw_rate,
            corner=cfg.corner, max_accel=cfg.max_accel, max_yaw_accel=cfg.max_yaw_accel,
        )

    def _install(self, traj: Trajectory, now_ns: int) -> None:
        """Track ``traj`` from ``now_ns``."""
        cfg = self.config
        self._trajectory = traj
        self._hold = None
        self._t0_ns = now_ns
        self._complete = False
        self._base_status = "tracking"
        self._set_status("tracking")
        self.controller.reset()
        self.get_logger().info(
            f"tracking {len(traj)} poses over {traj.duration:.2f} s "
            f"({'timed by stamps' if traj.timed_by_stamps else f'at {cfg.nominal_speed:g} m/s'}, corners {traj.corner})"
        )

    def _control(self, now_ns: int) -> None:
        """One control step at time ``now_ns``: read, reference, law, publish."""
        self._ticks += 1
        state = self._read_state(now_ns)
        if state is None:
            self._publish_torque(self._zero)
            return
        if self._status == "stale_odometry":
            self._set_status(self._base_status)
        if self._building is not None:
            self._collect(now_ns)
        if self._pending is not None:
            self._start_pending(state, now_ns)
        if self._trajectory is not None:
            t = (now_ns - self._t0_ns) * 1e-9
            ref = self._trajectory.sample(t, hold=self._hold_sample)
        elif self._hold is not None:
            t = 0.0
            ref = self._hold
        else:
            self._publish_torque(self._zero)
            return
        c0 = time.perf_counter()
        try:
            tau = self.controller.compute(state.pose, state.velocity, state.alpha, state.wheel_speeds, ref)
        except ValueError as exc:
            self._errors += 1
            self.get_logger().error(f"zero torque: {exc}", throttle_duration_sec=2.0)
            tau = self._zero
        dt = time.perf_counter() - c0
        self._compute_time += dt
        self._compute_count += 1
        self._compute_max = max(self._compute_max, dt)
        self._publish_torque(tau)
        self._publish_reference(now_ns, state, ref)
        if self._trajectory is not None and not self._complete and t >= self._trajectory.duration:
            self._complete = True
            self._base_status = "complete"
            self._set_status("complete")
            self.get_logger().info(f"path complete (t = {t:.3f} s); holding the last pose")

    # -- outputs -------------------------------------------------------------------------------

    def _publish_torque(self, tau: np.ndarray) -> None:
        self._cmd_msg.data = array.array("d", np.ascontiguousarray(tau, dtype=np.float64).tobytes())
        t0 = time.perf_counter()
        self._pub_cmd.publish(self._cmd_msg)
        dt = time.perf_counter() - t0
        if dt > self._publish_max:
            self._publish_max = dt
        if dt > _PUBLISH_BLOCKED:
            # The write itself blocked (Fast DDS, e.g. while a large message is being received):
            # say so, so that a late command is not taken for a slow control law.
            self.get_logger().warning(
                f"publishing the torque command blocked {dt * 1e3:.0f} ms in the middleware (DDS write)",
                throttle_duration_sec=1.0,
            )

    def _publish_reference(self, now_ns: int, state: _State, ref: Reference) -> None:
        pd, vd = ref.position, ref.velocity
        m = self._ref_msg
        ns_to_stamp(now_ns, m.header.stamp)
        m.pose.pose.position.x = float(pd[0])
        m.pose.pose.position.y = float(pd[1])
        half = 0.5 * float(pd[2])
        m.pose.pose.orientation.z = math.sin(half)
        m.pose.pose.orientation.w = math.cos(half)
        c, s = math.cos(pd[2]), math.sin(pd[2])  # desired velocity in base_link_desired
        m.twist.twist.linear.x = float(c * vd[0] + s * vd[1])
        m.twist.twist.linear.y = float(-s * vd[0] + c * vd[1])
        m.twist.twist.angular.z = float(vd[2])
        self._pub_ref.publish(m)
        e = self._err_msg
        ns_to_stamp(now_ns, e.header.stamp)
        e.vector.x = float(state.pose[0] - pd[0])
        e.vector.y = float(state.pose[1] - pd[1])
        e.vector.z = float(wrap_angle(state.pose[2] - pd[2]))
        self._pub_err.publish(e)

    def _set_status(self, status: str) -> None:
        if status != self._status:
            self._status = status
            self._pub_status.publish(String(data=status))

    def _on_diagnostics(self) -> None:
        count = max(1, self._compute_count)
        values = {
            "status": self._status,
            "controller_type": self.config.controller_type,
            "ticks": self._ticks,
            "stale_ticks": self._stale_ticks,
            "saturation_count": self.controller.saturation_count,
            "compute_time_mean_ms": 1e3 * self._compute_time / count,
            "compute_time_max_ms": 1e3 * self._compute_max,
            "command_publish_time_max_ms": 1e3 * self._publish_max,
            "law_errors": self._errors,
            "paths": self._paths,
        }
        status = DiagnosticStatus()
        status.name = f"{self.get_name()}: control"
        status.hardware_id = "asoc_ugv_control"
        bad = self._status == "stale_odometry" or self._status.startswith("rejected")
        status.level = DiagnosticStatus.WARN if bad else DiagnosticStatus.OK
        status.message = self._status
        status.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v)) for k, v in values.items()]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status]
        self._pub_diag.publish(msg)
        self._compute_time = 0.0
        self._compute_max = 0.0
        self._compute_count = 0
        self._publish_max = 0.0

    def on_exit(self) -> None:
        """Last words: zero torque (waits up to 0.5 s for it to be acknowledged)."""
        if self._builder is not None:
            self._builder.shutdown(wait=False, cancel_futures=True)
        self._publish_torque(self._zero)
        self._pub_cmd.wait_for_all_acked(Duration(seconds=0.5))
        print("[controller] zero torque sent on shutdown", flush=True)


USAGE = f"""
usage: controller [--help] [--ros-args --params-file config/asoc_ugv.yaml -p name:=value ...]

Path-tracking controller node: /path, /odom, /joint_states in; wheel torques on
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
