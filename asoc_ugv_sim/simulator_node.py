"""``simulator``: the ASOC vehicle model as a ROS 2 node (ground truth, wheel odometry, joint states).

Integrates the forward dynamics (``AsocModel.step``, RK4 at ``physics_rate``)
under the wheel torques received on ``/wheel_torque_controller/commands``
(std_msgs/Float64MultiArray, 2n values [N m], joint order of docs/architecture.md, as
ros2_control's forward effort controller takes them) and publishes

* ``/odom`` (nav_msgs/Odometry): ground truth, ``odom`` -> ``base_link``, twist in
  ``base_link`` (REP 105);
* ``/wheel_odom`` (nav_msgs/Odometry): dead reckoning from the wheel angle
  increments and the swivel angles only (eq. (5) inverted by least squares, see
  :class:`WheelOdometry`);
* ``/joint_states`` (sensor_msgs/JointState): n swivel joints (``alpha_i - phi``
  wrapped, rate, effort 0) then 2n wheel joints (angle, rate, applied torque);
* ``/clock`` in the ``sim`` and ``lockstep`` time modes; ``/diagnostics``.

Service ``/simulator/reset`` (std_srvs/Trigger): back to the initial pose, at rest.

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
zero torque, so that the loop goes on); values beyond ``torque_limit`` are
clamped and counted.
"""

from __future__ import annotations

import array
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from numba import njit
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from ._kernels import _solve3_sym
from .model import AsocModel, wrap_angle
from .params import ParameterError, VehicleParams
from .ros_params import config_help, declare_config, declare_vehicle_params, ns_to_stamp, param, run_node, vehicle_help

__all__ = ["CommandGate", "SimulatorConfig", "SimulatorNode", "WheelOdometry", "joint_names", "main"]

TIME_MODES = ("wall", "sim", "lockstep")
_BRAKE_HOLD_SPEED = 1e-3  # [rad/s] wheel speed below which a braked wheel counts as stopped
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"


def joint_names(n: int) -> list[str]:
    """JointState names for n casters: n swivel joints, then right/left wheel of each caster."""
    names = [f"caster{i}_swivel_joint" for i in range(n)]
    for i in range(n):
        names += [f"caster{i}_right_wheel_joint", f"caster{i}_left_wheel_joint"]
    return names


@dataclass(frozen=True)
class SimulatorConfig:
    """Parameters of the simulator node (read once at start-up)."""

    time_mode: str = param("wall", "time source and pacing: wall, sim (publishes /clock) or lockstep", choices=TIME_MODES)
    model: str = param("exact", "dynamics variant of the plant", choices=("exact", "paper"))
    physics_rate: float = param(1000.0, "RK4 integration rate", unit="Hz", lo=10.0, hi=100000.0)
    lockstep_period: float = param(0.005, "lockstep: simulated time per command (a whole number of physics steps)",
                                   unit="s", lo=1e-4, hi=1.0)
    publish_rate: float = param(100.0, "wall/sim: rate of /odom, /wheel_odom, /joint_states", unit="Hz", lo=1.0, hi=1000.0)
    clock_rate: float = param(200.0, "sim: rate of /clock (keep it >= the controller's control_rate)", unit="Hz",
                              lo=1.0, hi=1000.0)
    command_timeout: float = param(0.25, "wall/sim: a command older than this means zero torque", unit="s",
                                   lo=0.001, hi=3600.0)
    torque_limit: float = param(100.0, "wheel torque commands beyond +-this are clamped", unit="N m", gt=0.0, hi=1e6)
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
    def substeps(self) -> int:
        """Physics steps per lockstep period."""
        return round(self.lockstep_period * self.physics_rate)

    @property
    def tick_rate(self) -> float:
        """Rate [Hz] of the pacing timer in wall and sim modes."""
        return max(self.publish_rate, self.clock_rate) if self.time_mode == "sim" else self.publish_rate


class WheelOdometry:
    """Dead reckoning from wheel angle increments and swivel angles (no ground truth used).

    In the body frame (phi = 0, swivel angles ``beta_i = alpha_i - phi``) the
    wheel speeds are linear in the body velocity ``v = (v_x, v_y, w)``,
    ``omega = A G v`` (eq. (5); for caster i at ``p_i = (p_x, p_y)``, with
    ``c = cos beta_i``, ``s = sin beta_i``, ``h = L_S / 2``)::

        u_i = c v_x + s v_y + (p_x s - p_y c) w           # swivel point speed along c1
        a_i = (-s v_x + c v_y + (p_x c + p_y s) w) / L_O  # alpha_dot_i, eq. (2)
        omega_ir = (u_i + h a_i) / r,  omega_il = (u_i - h a_i) / r   # eq. (1)

    :meth:`update` takes the wheel angle increments over ``dt`` (what encoders
    give) and the swivel angles at both ends, estimates ``v = pinv(A G) omega``
    by least squares at the mid swivel angles, and integrates the pose with the
    mid-step heading. With n >= 2 casters ``A G`` has full column rank, so on a
    no-slip vehicle the estimate is exact up to the O(dt^2) integration error.
    """

    def __init__(self, params: VehicleParams) -> None:
        pts = params.mount_points
        self.n = params.n_casters
        self._px = np.ascontiguousarray(pts[:, 0])
        self._py = np.ascontiguousarray(pts[:, 1])
        self._r = params.wheel_radius
        self._h_lo = 0.5 * params.wheel_split / params.caster_offset
        self._m = np.empty((2 * self.n, 3))
        self.pose = np.zeros(3)  # X [m], Y [m], phi [rad] in odom
        self.velocity = np.zeros(3)  # v_x [m/s], v_y [m/s], w [rad/s] in base_link

    def reset(self, pose: np.ndarray | tuple[float, float, float]) -> None:
        """Restart at ``pose`` (3,), at rest."""
        self.pose[:] = pose
        self.velocity[:] = 0.0

    def jacobian(self, swivel: np.ndarray) -> np.ndarray:
        """``A G`` at phi = 0: wheel speeds (2n,) [rad/s] = this (2n, 3) @ body velocity. A view, reused."""
        c = np.cos(swivel)
        s = np.sin(swivel)
        m = self._m
        px, py, hl, r = self._px, self._py, self._h_lo, self._r
        u_w = px * s - py * c
        a_w = px * c + py * s
        m[0::2, 0] = (c - hl * s) / r
        m[0::2, 1] = (s + hl * c) / r
        m[0::2, 2] = (u_w + hl * a_w) / r
        m[1::2, 0] = (c + hl * s) / r
        m[1::2, 1] = (s - hl * c) / r
        m[1::2, 2] = (u_w - hl * a_w) / r
        return m

    def body_velocity(self, wheel_speeds: np.ndarray, swivel: np.ndarray) -> np.ndarray:
        """Least-squares body velocity (3,) from wheel speeds (2n,) at swivel angles (n,)."""
        m = self.jacobian(swivel)
        return np.linalg.solve(m.T @ m, m.T @ wheel_speeds)

    def update(self, dtheta: np.ndarray, swivel0: np.ndarray, swivel1: np.ndarray, dt: float) -> None:
        """Integrate one interval ``dt`` [s] with wheel angle increments ``dtheta`` (2n,) [rad].

        Compiled (the simulator calls it at every physics step); :meth:`body_velocity`
        is the same least-squares estimate in numpy, which the tests compare it with.
        """
        _odometry_step(self.pose, self.velocity, dtheta, swivel0, swivel1, dt, self._px, self._py, self._r, self._h_lo)


@njit(cache=True, nogil=True)
def _odometry_step(pose, vel, dtheta, sw0, sw1, dt, px, py, r, hl):  # noqa: ANN001, ANN202, PLR0913
    """Least-squares body velocity from wheel increments at the mid swivel angles, then a midpoint pose step."""
    a00 = a01 = a02 = a11 = a12 = a22 = 0.0
    b0 = b1 = b2 = 0.0
    two_pi = 2.0 * math.pi
    for i in range(px.shape[0]):
        d = sw1[i] - sw0[i]
        d = d - two_pi * math.floor((d + math.pi) / two_pi)  # wrapped to [-pi, pi)
        beta = sw0[i] + 0.5 * d
        c = math.cos(beta)
        s = math.sin(beta)
        u_w = px[i] * s - py[i] * c
        a_w = px[i] * c + py[i] * s
        for side in range(2):
            sign = 1.0 if side == 0 else -1.0  # right wheel +, left wheel -
            m0 = (c - sign * hl * s) / r
            m1 = (s + sign * hl * c) / r
            m2 = (u_w + sign * hl * a_w) / r
            w = dtheta[2 * i + side] / dt
            a00 += m0 * m0
            a01 += m0 * m1
            a02 += m0 * m2
            a11 += m1 * m1
            a12 += m1 * m2
            a22 += m2 * m2
            b0 += m0 * w
            b1 += m1 * w
            b2 += m2 * w
    _solve3_sym(a00, a01, a02, a11, a12, a22, b0, b1, b2, vel)  # normal equations, SPD
    vx = vel[0]
    vy = vel[1]
    wz = vel[2]
    dphi = wz * dt
    heading = pose[2] + 0.5 * dphi
    ch = math.cos(heading)
    sh = math.sin(heading)
    pose[0] += (ch * vx - sh * vy) * dt
    pose[1] += (sh * vx + ch * vy) * dt
    phi = pose[2] + dphi
    pose[2] = math.pi - (math.pi - phi) % two_pi  # wrapped to (-pi, pi]


class CommandGate:
    """Checks of incoming torque commands: length, finiteness, clamping; counts what it refused or changed."""

    def __init__(self, n_torques: int, limit: float) -> None:
        self.n = n_torques
        self.limit = limit
        self.tau = np.zeros(n_torques)  # last accepted command [N m], clamped
        self.accepted = 0
        self.rejected_length = 0
        self.rejected_nonfinite = 0
        self.clamped_values = 0
        self.clamped_messages = 0
        self.last_clamped = False  # the last accepted command had values clamped

    def check(self, data: Any) -> str | None:
        """Accept ``data`` into :attr:`tau` and return None, or return why it is rejected."""
        values = np.frombuffer(data, dtype=np.float64) if isinstance(data, array.array) else np.asarray(data, float)
        if values.shape != (self.n,):
            self.rejected_length += 1
            return f"expected {self.n} torques, got {values.size}"
        if not np.isfinite(values).all():
            self.rejected_nonfinite += 1
            bad = int(np.argmax(~np.isfinite(values)))
            return f"torque {bad} is {float(values[bad])!r}"
        over = int(np.count_nonzero(np.abs(values) > self.limit))
        self.last_clamped = over > 0
        if over:
            self.clamped_values += over
            self.clamped_messages += 1
        np.clip(values, -self.limit, self.limit, out=self.tau)
        self.accepted += 1
        return None

    @property
    def rejected(self) -> int:
        return self.rejected_length + self.rejected_nonfinite


class SimulatorNode(Node):
    """The simulator; see the module docstring. ``Node`` kwargs (e.g. ``context``) pass through."""

    def __init__(self, node_name: str = "simulator", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.config = cfg = declare_config(self, SimulatorConfig)
        self.vehicle = declare_vehicle_params(self)
        self.model = AsocModel(self.vehicle, cfg.model)
        n = self.n = self.model.n
        self._dt = 1.0 / cfg.physics_rate
        self._lockstep = cfg.time_mode == "lockstep"
        self._sim_stamps = cfg.time_mode != "wall"

        # state and preallocated work arrays
        self._x0 = self.model.initial_state(
            pose=(cfg.initial_x, cfg.initial_y, cfg.initial_yaw),
            caster_headings=cfg.initial_yaw + cfg.initial_swivel,
        )
        self._x = self._x0.copy()
        self._x_prev = np.empty_like(self._x)
        self._zero = np.zeros(2 * n)
        self._applied = self._zero  # torque applied during the last step [N m] (a view, not a copy)
        self._swivel0 = np.empty(n)
        self._swivel1 = np.empty(n)
        self._dtheta = np.empty(2 * n)
        self._odometry = WheelOdometry(self.vehicle)
        self._odometry.reset(self._x0[0:3])
        self._gate = CommandGate(2 * n, cfg.torque_limit)

        # Load the compiled kernels now (numba: seconds on first use), not in the first tick.
        scratch = self._x0.copy()
        self.model.step(scratch, self._zero, self._dt)
        self.model.caster_rates(scratch)
        WheelOdometry(self.vehicle).update(np.zeros(2 * n), np.zeros(n), np.zeros(n), self._dt)

        # time: step counter k, t = k dt
        self._k = 0
        self._cmd_k: int | None = None  # step at which the last accepted command arrived
        self._timeout_steps = cfg.command_timeout * cfg.physics_rate
        self._timed_out = True
        self._timeouts = 0
        self._resets = 0
        self._wall0 = time.monotonic()  # pacing origin: step k is due at _wall0 + (k + 1) dt
        # wall mode: stamp = _ros0 + slip + t, from the system clock (the simulator is the clock
        # source of the sim and lockstep modes, so its own use_sim_time must not matter)
        self._ros0_ns = RosClock(clock_type=ClockType.SYSTEM_TIME).now().nanoseconds
        self._slip_ns = 0
        self._slips = 0
        self._tick_period = 1.0 / cfg.tick_rate
        self._late = 0
        self._late_window = 0
        self._max_lateness = 0.0
        self._window_wall = time.monotonic()
        self._window_k = 0
        self._rtf = float("nan")
        self._next_publish = 0.0
        self._next_clock = 0.0
        self._last_publish_wall = 0.0
        self._waiting_since: float | None = None
        self._commands_since_start = 0

        # messages, built once and refilled
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Publishers keep history_depth samples: a reliable KEEP_LAST writer drops what a slow
        # reader (a recorder on a loaded machine, lock-step at several hundred states/s) has not
        # acknowledged yet; 10 would be 15 ms of lock-step output.
        out = QoSProfile(depth=cfg.history_depth, reliability=ReliabilityPolicy.RELIABLE)
        self._pub_odom = self.create_publisher(Odometry, "odom", out)
        self._pub_wheel_odom = self.create_publisher(Odometry, "wheel_odom", out)
        self._pub_joints = self.create_publisher(JointState, "joint_states", out)
        self._pub_diag = self.create_publisher(DiagnosticArray, "diagnostics", out)
        self._pub_clock = self.create_publisher(Clock, "/clock", out) if self._sim_stamps else None
        self._odom_msg = self._make_odom()
        self._wheel_odom_msg = self._make_odom()
        self._joint_msg = JointState()
        self._joint_msg.name = joint_names(n)
        self._clock_msg = Clock()
        self._buf = np.empty(3 * n)

        self.create_subscription(Float64MultiArray, "wheel_torque_controller/commands", self._on_command, qos)
        self.create_service(Trigger, "~/reset", self._on_reset)
        # Timers on the steady clock: pacing is wall time whatever use_sim_time says.
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        if self._lockstep:
            self.create_timer(min(0.1, cfg.discovery_period), self._on_lockstep_timer, clock=steady)
        else:
            self.create_timer(self._tick_period, self._on_tick, clock=steady)
        self.create_timer(cfg.diagnostics_period, self._on_diagnostics, clock=steady)
        if cfg.log_period > 0.0:
            self.create_timer(cfg.log_period, self._log_status, clock=steady)

        self.get_logger().info(
            f"simulator: {n} casters, model {cfg.model}, time mode {cfg.time_mode}, physics {cfg.physics_rate:g} Hz"
            + (f", lockstep period {cfg.lockstep_period:g} s ({cfg.substeps} steps)" if self._lockstep else
               f", publishing at {cfg.publish_rate:g} Hz")
        )
        if self._lockstep:
            self._publish_state()
            self._waiting_since = time.monotonic()

    # -- time ----------------------------------------------------------------------------------

    @property
    def sim_time(self) -> float:
        """Simulated time [s] of the current state."""
        return self._k * self._dt

    def _stamp_ns(self) -> int:
        t_ns = round(self._k * 1e9 / self.config.physics_rate)
        if self._sim_stamps:
            return t_ns
        return self._ros0_ns + self._slip_ns + t_ns

    # -- physics -------------------------------------------------------------------------------

    def _step(self, tau: np.ndarray) -> None:
        """One physics step under ``tau`` with the wheel odometry update."""
        x = self._x
        n = self.n
        np.copyto(self._x_prev, x)
        self.model.step(x, tau, self._dt)
        prev = self._x_prev
        np.subtract(prev[6 : 6 + n], prev[2], out=self._swivel0)
        np.subtract(x[6 : 6 + n], x[2], out=self._swivel1)
        np.subtract(x[6 + n :], prev[6 + n :], out=self._dtheta)
        self._odometry.update(self._dtheta, self._swivel0, self._swivel1, self._dt)
        self._applied = tau
        self._k += 1

    def _command_for_step(self) -> np.ndarray:
        """The torque for the step starting at step ``_k``: the last command, or the brake once it timed out.

        On a command timeout the command is dropped and the simulated motor drivers brake,
        as real drivers do when their command stream stops (the ideal no-slip vehicle has no
        friction: with zero torque it would coast on for ever): each wheel gets
        ``-brake_gain * omega`` clipped to ``+-brake_torque``, which stops the vehicle and
        fades to zero with it (exactly zero once every wheel is below 1e-3 rad/s).
        ``brake_torque = 0`` coasts.
        """
        if self._cmd_k is None or self._k - self._cmd_k >= self._timeout_steps:
            if not self._timed_out and self._cmd_k is not None:
                self._timeouts += 1
                self.get_logger().warning(
                    f"no torque command for {self.config.command_timeout:g} s: command dropped, braking",
                    throttle_duration_sec=5.0,
                )
            self._timed_out = True
            if self.config.brake_torque <= 0.0:
                return self._zero
            _, omega = self.model.caster_rates(self._x)
            omega[np.abs(omega) < _BRAKE_HOLD_SPEED] = 0.0  # stopped: the brake holds, no torque
            omega *= -self.config.brake_gain
            return np.clip(omega, -self.config.brake_torque, self.config.brake_torque, out=omega)
        self._timed_out = False
        return self._gate.tau

    def _catch_up(self) -> None:
        """Compute the physics steps due by now (wall and sim modes), counting late ones."""
        cfg = self.config
        now = time.monotonic()
        due = int((now - self._wall0) * cfg.physics_rate) - self._k
        if due <= 0:
            return
        cap = max(1, int(cfg.max_catchup * cfg.physics_rate))
        if due > cap:
            # Too far behind (overloaded machine, suspended process): give up real time for that much.
            skipped = due - cap
            self._wall0 += skipped * self._dt
            self._slip_ns += round(skipped * self._dt * 1e9)
            self._slips += 1
            self._late += skipped
            self._late_window += skipped
            self.get_logger().warning(
                f"simulation fell {skipped * self._dt:.3f} s behind real time: slipping", throttle_duration_sec=5.0
            )
            due = cap
        # A step computed at a tick may be up to one tick period after its due time by design;
        # it is late if it comes more than one physics period after that.
        allowed = self._tick_period + self._dt
        for _ in range(due):
            self._step(self._command_for_step())
            lateness = time.monotonic() - (self._wall0 + self._k * self._dt)
            if lateness > allowed:
                self._late += 1
                self._late_window += 1
            if lateness > self._max_lateness:
                self._max_lateness = lateness

    # -- callbacks -----------------------------------------------------------------------------

    def _on_tick(self) -> None:
        self._catch_up()
        now = time.monotonic() - self._wall0
        if self._pub_clock is not None and now >= self._next_clock:
            self._next_clock = max(self._next_clock + 1.0 / self.config.clock_rate, now - self._tick_period)
            self._publish_clock()
        if now >= self._next_publish:
            self._next_publish = max(self._next_publish + 1.0 / self.config.publish_rate, now - self._tick_period)
            self._publish_state(clock=False)

    def _on_command(self, msg: Float64MultiArray) -> None:
        if not self._lockstep:
            self._catch_up()  # the old command up to now; the new one from the next step on
        why = self._gate.check(msg.data)
        if why is not None:
            self.get_logger().warning(
                f"torque command rejected ({why}); rejected so far: {self._gate.rejected}", throttle_duration_sec=1.0
            )
        elif self._gate.last_clamped:
            self.get_logger().warning(
                f"torque command clamped to +-{self._gate.limit:g} N m; values clamped so far: "
                f"{self._gate.clamped_values}",
                throttle_duration_sec=1.0,
            )
        if self._lockstep:
            tau = self._zero if why is not None else self._gate.tau
            for _ in range(self.config.substeps):
                self._step(tau)
            self._commands_since_start += 1
            self._publish_state()
            self._waiting_since = time.monotonic()
        elif why is None:
            self._cmd_k = self._k

    def _on_lockstep_timer(self) -> None:
        if self._waiting_since is not None and time.monotonic() - self._last_publish_wall >= self.config.discovery_period:
            self._publish_state()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._lockstep:
            self._catch_up()
        np.copyto(self._x, self._x0)
        self._odometry.reset(self._x0[0:3])
        self._applied = self._zero
        self._cmd_k = None
        self._resets += 1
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

    @staticmethod
    def _make_odom() -> Odometry:
        msg = Odometry()
        msg.header.frame_id = ODOM_FRAME
        msg.child_frame_id = BASE_FRAME
        return msg

    @staticmethod
    def _fill_odom(msg: Odometry, stamp_ns: int, x: float, y: float, yaw: float, vx: float, vy: float, w: float) -> None:
        ns_to_stamp(stamp_ns, msg.header.stamp)
        pose = msg.pose.pose
        pose.position.x = x
        pose.position.y = y
        half = 0.5 * yaw
        pose.orientation.z = math.sin(half)
        pose.orientation.w = math.cos(half)
        twist = msg.twist.twist
        twist.linear.x = vx
        twist.linear.y = vy
        twist.angular.z = w

    def _publish_clock(self) -> None:
        ns_to_stamp(self._stamp_ns(), self._clock_msg.clock)
        self._pub_clock.publish(self._clock_msg)  # type: ignore[union-attr]

    def _publish_state(self, clock: bool = True) -> None:
        """Publish /clock (sim stamps), /joint_states, /wheel_odom and /odom for the current state."""
        stamp = self._stamp_ns()
        if clock and self._pub_clock is not None:
            self._publish_clock()
        x = self._x
        n = self.n
        phi = float(x[2])
        cph = math.cos(phi)
        sph = math.sin(phi)
        vx, vy, w = float(x[3]), float(x[4]), float(x[5])
        # joint states: rates from the model's kinematics at this state, eqs. (1)-(2)
        alpha_dot, omega = self.model.caster_rates(x)
        js = self._joint_msg
        ns_to_stamp(stamp, js.header.stamp)
        buf = self._buf
        buf[:n] = wrap_angle(x[6 : 6 + n] - phi)
        buf[n:] = x[6 + n :]
        js.position = array.array("d", buf.tobytes())
        buf[:n] = alpha_dot - w
        buf[n:] = omega
        js.velocity = array.array("d", buf.tobytes())
        buf[:n] = 0.0
        buf[n:] = self._applied
        js.effort = array.array("d", buf.tobytes())
        self._pub_joints.publish(js)
        odo = self._odometry
        self._fill_odom(self._wheel_odom_msg, stamp, float(odo.pose[0]), float(odo.pose[1]), float(odo.pose[2]),
                        float(odo.velocity[0]), float(odo.velocity[1]), float(odo.velocity[2]))
        self._pub_wheel_odom.publish(self._wheel_odom_msg)
        # ground truth, twist in base_link (REP 105)
        self._fill_odom(self._odom_msg, stamp, float(x[0]), float(x[1]), phi,
                        cph * vx + sph * vy, -sph * vx + cph * vy, w)
        self._pub_odom.publish(self._odom_msg)
        self._last_publish_wall = time.monotonic()

    # -- diagnostics ---------------------------------------------------------------------------

    def statistics(self) -> dict[str, float | int | str]:
        """Counters and rates (what /diagnostics carries), for tests and tools."""
        g = self._gate
        return {
            "time_mode": self.config.time_mode,
            "sim_time_s": self.sim_time,
            "steps": self._k,
            "real_time_factor": self._rtf,
            "late_steps": self._late,
            "late_steps_window": self._late_window,
            "max_lateness_ms": 1e3 * self._max_lateness,
            "slips": self._slips,
            "commands_accepted": g.accepted,
            "commands_rejected_length": g.rejected_length,
            "commands_rejected_nonfinite": g.rejected_nonfinite,
            "torque_values_clamped": g.clamped_values,
            "command_timeouts": self._timeouts,
            "resets": self._resets,
        }

    def _on_diagnostics(self) -> None:
        now = time.monotonic()
        if not self._lockstep:
            self._catch_up()
        wall = now - self._window_wall
        if wall > 0.0:
            self._rtf = (self._k - self._window_k) * self._dt / wall
        stats = self.statistics()
        status = DiagnosticStatus()
        status.name = f"{self.get_name()}: physics"
        status.hardware_id = "asoc_ugv_sim"
        late = self._late_window > 0 or (not self._lockstep and self._rtf < 0.95)
        status.level = DiagnosticStatus.WARN if late else DiagnosticStatus.OK
        if self._lockstep:
            status.message = f"lockstep, {self._rtf:.2f} x real time"
        else:
            status.message = f"real-time factor {self._rtf:.2f}, {self._late_window} late steps"

        status.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v)) for k, v in stats.items()]
        msg = DiagnosticArray()
        ns_to_stamp(self._stamp_ns(), msg.header.stamp)
        msg.status = [status]
        self._pub_diag.publish(msg)
        self._window_wall = now
        self._window_k = self._k
        self._late_window = 0
        self._max_lateness = 0.0

    def _log_status(self) -> None:
        g = self._gate
        self.get_logger().info(
            f"t_sim {self.sim_time:.2f} s, real-time factor {self._rtf:.2f}, late steps {self._late}, "
            f"commands {g.accepted} (rejected {g.rejected}, clamped values {g.clamped_values}), "
            f"timeouts {self._timeouts}"
        )


USAGE = f"""
usage: simulator [--help] [--ros-args --params-file config/asoc_ugv.yaml -p name:=value ...]

The ASOC vehicle simulator node: ground truth /odom, /wheel_odom, /joint_states,
torques in on /wheel_torque_controller/commands, /simulator/reset, /diagnostics,
/clock (sim, lockstep). See docs/ros_interface.md.

parameters:
{config_help(SimulatorConfig)}
{vehicle_help()}
"""


def main(args: list[str] | None = None) -> int:
    """Entry point (``args`` as ``sys.argv``, program name first)."""
    return run_node("simulator", USAGE, SimulatorNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
