"""The simulator, controller and send_path nodes as a user runs them: real processes, real DDS.

Each test starts the nodes with the ``processes`` fixture (its own ROS_DOMAIN_ID,
localhost discovery) and watches or drives them from an rclpy node inside the
test process (:class:`Observer`, its own context, spun in a thread). Every wait
is bounded; the bounds are generous for a loaded 2-core machine (start-up of a
node: importing rclpy and numpy, loading the numba kernels, DDS discovery).

What is checked:

* lock-step: the step path is driven to completion; the closed-loop odometry
  equals the offline simulation of the same controller and model (same period,
  zero-order hold) to round-off; two runs are identical bit for bit;
* the simulator alone (wall mode), driven by the test: applied torque in the
  joint efforts, command timeout -> zero torque, wrong-length and NaN commands
  rejected while it keeps running, clamping, the reset service, /diagnostics;
* the controller alone, fed by the test: stale odometry -> zero torque and
  ``stale_odometry``, paths in the wrong frame or with a zero-norm quaternion
  rejected naming why, an empty path holds the vehicle;
* wall-clock closed loop, and zero torque when the controller is stopped;
* a bad parameter stops a node at start-up with exit code 2 and its name;
  ``--help`` exits 0 without starting ROS.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import rclpy
from conftest import CONFIG, Processes, executable, wait_until
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry, Path
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from asoc_ugv_control.controllers import InverseDynamicsController
from asoc_ugv_control.send_path import timed_stamps
from asoc_ugv_control.shapes import make_path
from asoc_ugv_control.timing import Limits, plan
from asoc_ugv_control.trajectory import Trajectory
from asoc_ugv_sim.conversions import path_to_poses, poses_to_path, quaternion_to_yaw, yaw_to_quaternion
from asoc_ugv_sim.interface import joint_names
from asoc_ugv_sim.model import AsocModel, wrap_angle
from asoc_ugv_sim.params import load_vehicle_params

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
DEEP = QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE)  # holds a whole lock-step run
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
START = 60.0  # [s] bound for a node to come up (imports, numba kernels, discovery) on a loaded machine
ROS = ["--ros-args", "--params-file", str(CONFIG)]


def node(name: str, *params: str) -> list[str]:
    """The argv of a node with the params file and node-qualified overrides (``-p simulator:x:=1``).

    Node-qualified, because a plain ``-p x:=1`` is a wildcard override and rcl lets a section
    of the params file named after the node win over it.
    """
    argv = [executable(name), *ROS]
    for p in params:
        argv += ["-p", f"{name}:{p}"]
    return argv

VEHICLE = load_vehicle_params(CONFIG)
N = VEHICLE.n_casters


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def odom_tuple(msg: Odometry) -> tuple[int, float, float, float, float, float, float]:
    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    return (stamp_ns(msg), p.x, p.y, quaternion_to_yaw(q.x, q.y, q.z, q.w), tw.linear.x, tw.linear.y, tw.angular.z)


def joint_tuple(msg: JointState) -> tuple[int, list[str], list[float], list[float], list[float]]:
    return stamp_ns(msg), list(msg.name), list(msg.position), list(msg.velocity), list(msg.effort)


def diag_dict(msg: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for st in msg.status for kv in st.values}


class Observer:
    """An rclpy node in the test process: records topics, publishes, calls services.

    Own context (the default one is never touched), subscriptions declared with
    :meth:`record` before :meth:`start`, then spun in a background thread.
    """

    def __init__(self, name: str = "test_observer") -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.data: dict[str, list[Any]] = {}
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def record(self, msg_type: type, topic: str, qos: QoSProfile = RELIABLE,
               convert: Callable[[Any], Any] = lambda m: m) -> None:
        out: list[Any] = []
        self.data[topic] = out

        def callback(msg: Any) -> None:
            item = convert(msg)
            with self.lock:
                out.append(item)

        self.node.create_subscription(msg_type, topic, callback, qos)

    def start(self) -> Observer:
        self._thread.start()
        return self

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def get(self, topic: str) -> list[Any]:
        with self.lock:
            return list(self.data[topic])

    def last(self, topic: str) -> Any:
        with self.lock:
            items = self.data[topic]
            return items[-1] if items else None

    def clear(self, topic: str) -> None:
        with self.lock:
            self.data[topic].clear()

    def call(self, srv_type: type, name: str, request: Any, timeout: float) -> Any:
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                return None
            future = client.call_async(request)
            deadline = time.monotonic() + timeout
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.02)
            return future.result() if future.done() else None
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self._stop = True
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def observer() -> Any:
    made: list[Observer] = []

    def make(name: str = "test_observer") -> Observer:
        obs = Observer(name)
        made.append(obs)
        return obs

    yield make
    for obs in made:
        obs.close()


def wait(predicate: Callable[[], bool], timeout: float, period: float = 0.02) -> bool:
    return wait_until(predicate, timeout, period)


def assert_alive(processes: Processes, *names: str) -> None:
    for name in names:
        proc = processes.get(name).proc
        assert proc.poll() is None, f"{name} exited with {proc.returncode}:\n{processes.log(name)[-3000:]}"


# -- lock-step closed loop -----------------------------------------------------------------------

# The short step path of the closed-loop tests: two stairs of 1 m (four segments, three right-angle
# corners, 4 m) at 2 m/s, corners blended at 4 m/s^2.
STEP = {"size": 1.0, "steps": 2, "speed": 2.0}
CONTROL = ("corner:=blend", "max_accel:=4.0", "max_yaw_accel:=4.0")
PERIOD = 0.005  # [s] lockstep_period of the simulator = 1 / control_rate of the controller
HOLD_AFTER = 1.0  # [s] of simulated time recorded after completion (the controller holds the last pose)


def _send_path_argv() -> list[str]:
    return [executable("send_path"), "--shape", "step", "--size", str(STEP["size"]), "--steps", str(STEP["steps"]),
            "--speed", str(STEP["speed"]), "--wait", "30"]


def run_lockstep(processes: Processes, observer: Callable[[str], Observer], tag: str) -> dict[str, Any]:
    """One lock-step run of the step path; returns the recorded /odom and /wheel_odom and the wall times."""
    obs = observer(f"obs_{tag}")
    obs.record(Odometry, "/odom", DEEP, odom_tuple)
    obs.record(Odometry, "/wheel_odom", DEEP, odom_tuple)
    obs.record(String, "/controller/status", LATCHED, lambda m: m.data)
    obs.start()
    processes.start(f"simulator_{tag}", node("simulator", "time_mode:=lockstep", f"lockstep_period:={PERIOD}",
                                             "log_period:=0.0", "wheel_odom_decimation:=1"))
    processes.start(f"controller_{tag}", node("controller", "lockstep:=true", f"control_rate:={1.0 / PERIOD}",
                                              *CONTROL))
    # Up: the simulator republishes its initial state while no command comes (discovery), and the
    # controller, without a path, does not answer: the simulation waits at t = 0.
    assert wait(lambda: obs.get("/odom") and obs.last("/controller/status") == "idle", START), processes.dump_logs()
    assert all(o[0] == 0 for o in obs.get("/odom")), "the lock-step simulation must not advance without commands"
    t_start = time.monotonic()
    sender = processes.start(f"send_path_{tag}", _send_path_argv())
    assert wait(lambda: obs.last("/controller/status") == "complete", 120.0), processes.dump_logs()
    t_complete = time.monotonic()
    # The end of the recording, in simulated time: the path's duration (the simulation waited at
    # t = 0 for the path, and the trajectory clock starts with the first command) plus the hold.
    # Not the observer's last /odom at completion: its backlog can lag the status by seconds of
    # simulated time on a loaded machine.
    end_ns = round((step_trajectory().duration + HOLD_AFTER) / PERIOD) * round(PERIOD * 1e9)
    assert wait(lambda: obs.last("/odom")[0] >= end_ns, 60.0), processes.dump_logs()
    assert sender.wait(timeout=30) == 0, processes.log(f"send_path_{tag}")
    assert processes.stop(f"controller_{tag}") == 0
    assert processes.stop(f"simulator_{tag}") == 0
    assert "path complete" in processes.log(f"controller_{tag}")
    return {
        "end_ns": end_ns,
        "odom": obs.get("/odom"),
        "wheel_odom": obs.get("/wheel_odom"),
        "status": obs.get("/controller/status"),
        "wall_s": t_complete - t_start,
    }


def step_trajectory() -> Trajectory:
    """The step path as the controller builds it.

    Through the same Path conversions as send_path and the controller (yaw via quaternion,
    stamps in integer nanoseconds) and with the same trajectory options as the controller's
    parameters.
    """
    poses = make_path("step", size=STEP["size"], steps=STEP["steps"])
    stamps = timed_stamps(poses, STEP["speed"], 1.0)
    msg = poses_to_path(poses, stamps, "odom", 1_234_567_890_123, Path, PoseStamped)
    poses, stamps = path_to_poses(msg)
    # send_path stamps on the wall clock, far from the lock-step sim time: relative stamps, due from t = 0;
    # the controller's limits (max_speed, max_yaw_rate defaults) may time-scale the path.
    limits = Limits(max_speed=5.0, max_accel=4.0, max_yaw_rate=10.0, max_yaw_accel=4.0)
    return plan(poses, stamps, limits=limits, corner="blend").trajectory


def offline_run(t_end: float) -> np.ndarray:
    """The same closed loop without ROS: states (K, 6 + 3n) at t_k = k PERIOD.

    Same path (through the same Path conversions as send_path and the controller:
    yaw via quaternion, stamps in integer nanoseconds), same trajectory options
    as the controller's parameters, the same controller on its own exact model,
    the plant stepped by RK4 at 1 kHz with the torque held over each period
    (zero-order hold); start at rest at the origin, casters at swivel 0; the
    trajectory time starts with the first command (t = 0).
    """
    traj = step_trajectory()
    plant = AsocModel(VEHICLE, "exact")
    ctrl = InverseDynamicsController(AsocModel(VEHICLE, "exact"), kp=3.0, kd=1.0)
    x = plant.initial_state()
    steps = round(t_end / PERIOD) + 1
    out = np.empty((steps, plant.nx))
    sub = round(PERIOD * 1000.0)
    for k in range(steps):
        out[k] = x
        _, omega = plant.caster_rates(x)
        tau = ctrl.compute(x[0:3], x[3:6], x[6 : 6 + N], omega, traj.sample(k * PERIOD))
        plant.step(x, tau, 1e-3, sub)
    return out


def test_lockstep_step_path_completes_matches_offline_and_repeats(processes: Processes, observer: Any) -> None:
    runs = [run_lockstep(processes, observer, tag) for tag in ("a", "b")]
    a, b = runs
    period_ns = round(PERIOD * 1e9)

    # Completion: the controller went idle -> tracking -> complete.
    for run in runs:
        assert run["status"][-2:] == ["tracking", "complete"], run["status"]

    # Every state of the run arrived (lock-step publishes one per period), stamps on the period grid.
    for run in runs:
        stamps = sorted({o[0] for o in run["odom"]})
        assert all(s % period_ns == 0 for s in stamps)
        k_last = stamps[-1] // period_ns
        assert len(stamps) >= 0.95 * (k_last + 1), f"{len(stamps)} of {k_last + 1} states received"

    # Reproducible: the same state at every stamp seen in both runs, bit for bit, up to the end of
    # the recording (after it, the controller's zero-torque command on shutdown may or may not have
    # driven one more lock-step period, depending on when the stop came).
    sa = {o[0]: o[1:] for o in a["odom"]}
    sb = {o[0]: o[1:] for o in b["odom"]}
    # (how far past completion each run was recorded depends on when the test saw "complete").
    end_ns = min(a["end_ns"], b["end_ns"])
    in_a = {s for s in sa if s <= end_ns}
    in_b = {s for s in sb if s <= end_ns}
    common = sorted(in_a & in_b)
    assert len(common) >= 0.95 * max(len(in_a), len(in_b)), (len(common), len(in_a), len(in_b))
    mismatched = [s for s in common if sa[s] != sb[s]]
    assert not mismatched, (
        f"{len(mismatched)} states differ between two lock-step runs, first at t = {mismatched[0] * 1e-9}"
    )

    # Offline oracle: the same loop without ROS. The only differences are round-off in the
    # message conversions (yaw -> quaternion -> yaw, twist to base_link and back, swivel angle
    # alpha - phi wrapped and added back), ~1e-16 per step; the closed loop is stable and the run
    # short, so they stay far below 1 um. Bound: 1e-9 m and 1e-9 rad.
    t_end = common[-1] * 1e-9
    ref = offline_run(t_end)
    err_xy = max(math.hypot(sa[s][0] - ref[s // period_ns, 0], sa[s][1] - ref[s // period_ns, 1]) for s in common)
    err_yaw = max(abs(float(wrap_angle(sa[s][2] - ref[s // period_ns, 2]))) for s in common)
    assert err_xy < 1e-9, f"closed loop departs from the offline run by {err_xy:.3e} m"
    assert err_yaw < 1e-9, f"closed loop departs from the offline run by {err_yaw:.3e} rad"

    # The vehicle ended at the path's last pose (2, 2): the offline loop says 4.2 mm from it at
    # completion and 2.7 mm after the 1 s hold (the ID controller with the paper's soft gains,
    # K_P 3, K_D 1, lags at the corners and then settles).
    last = sa[common[-1]]
    assert math.hypot(last[0] - 2.0, last[1] - 2.0) < 0.01, last
    assert math.hypot(ref[-1, 0] - last[0], ref[-1, 1] - last[1]) < 1e-9

    # Wheel odometry: dead reckoning from the wheel increments and swivel angles only. On a
    # no-slip vehicle its least-squares velocity is exact, so it drifts only by the midpoint
    # integration error, O(dt^2) per 1 ms step: far below 1 mm over this run.
    wo = {o[0]: o[1:] for o in a["wheel_odom"]}
    drift = max(math.hypot(wo[s][0] - sa[s][0], wo[s][1] - sa[s][1]) for s in common if s in wo)
    assert drift < 1e-3, f"wheel odometry drifted {drift:.2e} m from ground truth"
    print(f"\nlock-step: {t_end:.2f} s simulated in {a['wall_s']:.2f} s / {b['wall_s']:.2f} s wall "
          f"(path to completion); offline difference {err_xy:.1e} m; wheel odometry drift {drift:.1e} m")


# -- the simulator alone, driven by the test -----------------------------------------------------


def test_simulator_commands_timeout_rejection_clamp_reset(processes: Processes, observer: Any) -> None:
    obs = observer()
    obs.record(JointState, "/joint_states", RELIABLE, joint_tuple)
    obs.record(Odometry, "/odom", RELIABLE, odom_tuple)
    obs.record(DiagnosticArray, "/diagnostics", RELIABLE, diag_dict)
    pub = obs.node.create_publisher(Float64MultiArray, "/wheel_torque_controller/commands", RELIABLE)
    obs.start()
    timeout = 1.0  # [s] long enough that the test's own 50 ms resends never miss it on a busy machine
    # wheel_speed_limit .inf: a flat +-5 N m clamp here (the speed-dependent envelope: test_reliability_commands)
    processes.start("simulator", node("simulator", f"command_timeout:={timeout}", "torque_limit:=5.0",
                                      "wheel_speed_limit:=.inf", "initial_x:=1.5", "initial_yaw:=0.5",
                                      "diagnostics_period:=0.5"))
    # (the simulator publishes /joint_states before /odom: wait for both)
    assert wait(lambda: obs.last("/joint_states") is not None and obs.last("/odom") is not None
                and pub.get_subscription_count() > 0, START), processes.dump_logs()
    _, names, pos, _, effort = obs.last("/joint_states")
    assert names == joint_names(N)
    assert effort == [0.0] * (3 * N)  # no command yet: zero torque
    first = obs.last("/odom")
    assert first[1:4] == pytest.approx((1.5, 0.0, 0.5), abs=1e-12)  # the initial pose parameters

    def send(values: list[float]) -> None:
        pub.publish(Float64MultiArray(data=values))

    def efforts() -> list[float]:
        return obs.last("/joint_states")[4][N:]

    # A valid command shows as the applied wheel efforts (swivel joints are not actuated: 0).
    tau = [0.5, 0.5, -0.25, 0.25, 0.5, 0.5, -0.25, 0.25][: 2 * N]
    send(tau)
    assert wait(lambda: efforts() == tau, 10.0), efforts()
    # Repeated within the timeout, it stays applied; then stopped: zero torque after the timeout.
    for _ in range(5):
        send(tau)
        time.sleep(0.05)
    assert efforts() == tau
    t_stop = time.monotonic()
    assert wait(lambda: efforts() == [0.0] * (2 * N), 10.0), efforts()
    assert time.monotonic() - t_stop >= 0.5 * timeout  # not before the timeout (generous for jitter)

    # Rejected: wrong length and non-finite values; the last valid command stays in force meanwhile,
    # so re-arm it and check the efforts are still those of the valid one.
    send(tau)
    send([1.0] * (2 * N + 1))
    send([float("nan")] + [1.0] * (2 * N - 1))
    send([1.0, float("inf")] + [1.0] * (2 * N - 2))
    time.sleep(0.1)
    assert efforts() == tau
    # Clamped: beyond torque_limit (5 N m) values are limited, not rejected.
    send([1e9, -1e9] + [0.0] * (2 * N - 2))
    assert wait(lambda: efforts()[:2] == [5.0, -5.0], 10.0), efforts()
    send([0.0] * (2 * N))

    # The simulator kept running through all that, and says what it refused, in /diagnostics.
    def counts() -> dict[str, str] | None:
        d = obs.last("/diagnostics")
        return d if d and int(d["commands_rejected_length"]) >= 1 and int(d["commands_rejected_nonfinite"]) >= 2 \
            and int(d["torque_values_clamped"]) >= 2 else None

    assert wait(lambda: counts() is not None, 10.0), obs.last("/diagnostics")
    d = counts()
    assert int(d["commands_rejected_length"]) == 1
    assert int(d["commands_rejected_nonfinite"]) == 2
    assert int(d["torque_values_clamped"]) == 2
    assert int(d["command_timeouts"]) >= 1
    # Wall mode keeps pace: the simulation never runs ahead of real time (factor 1 up to the
    # tick jitter), and it falls behind only in a window where this busy machine stalled it.
    rtf = [float(x["real_time_factor"]) for x in obs.get("/diagnostics") if x["real_time_factor"] != "nan"]
    assert rtf and max(rtf) < 1.2 and max(rtf) > 0.9, rtf
    assert "late_steps" in d and "max_lateness_ms" in d
    assert_alive(processes, "simulator")
    log = processes.log("simulator")
    assert "torque command rejected (expected 8 torques, got 9)" in log  # the next two: throttled (1 s)

    # The vehicle moved under those torques; the reset service puts it back at the initial pose at rest.
    moved = obs.last("/odom")
    assert math.hypot(moved[1] - 1.5, moved[2]) > 1e-4
    reply = obs.call(Trigger, "/simulator/reset", Trigger.Request(), 20.0)
    assert reply is not None and reply.success, reply
    assert "reset to x 1.5 m" in reply.message
    after = time.monotonic()
    obs.clear("/odom")
    assert wait(lambda: len(obs.get("/odom")) >= 3, 10.0)
    for o in obs.get("/odom"):
        assert o[1:4] == pytest.approx((1.5, 0.0, 0.5), abs=1e-12) and o[4:] == (0.0, 0.0, 0.0), o
    assert time.monotonic() - after < 10.0
    _, _, pos, vel, _ = obs.last("/joint_states")
    assert pos == [0.0] * (3 * N) and vel == [0.0] * (3 * N)
    assert processes.stop("simulator") == 0


# -- the controller alone, fed by the test -------------------------------------------------------


def _odom_msg(t_ns: int, x: float, y: float, yaw: float) -> Odometry:
    m = Odometry()
    m.header.frame_id = "odom"
    m.child_frame_id = "base_link"
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.pose.pose.position.x, m.pose.pose.position.y = x, y
    _, _, m.pose.pose.orientation.z, m.pose.pose.orientation.w = yaw_to_quaternion(yaw)
    return m


def _joints_msg(t_ns: int, shuffle: bool) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    names = joint_names(N)
    if shuffle:  # the controller must match by name, not by position
        names = names[::-1]
    m.name = names
    # Wheel angles are not used by the law; NaN there makes a controller that read the swivel
    # angles by position instead of by name fail (non-finite input -> zero torque).
    m.position = [0.0 if "swivel" in nm else float("nan") for nm in names]
    m.velocity = [0.0] * len(names)
    m.effort = [0.0] * len(names)
    return m


def _path_msg(frame: str, poses: list[tuple[float, float, float]], quat: tuple[float, ...] | None = None) -> Path:
    msg = poses_to_path(np.array(poses, dtype=float).reshape(-1, 3), None, frame, 0, Path, PoseStamped)
    if quat is not None:
        q = msg.poses[1].pose.orientation
        q.x, q.y, q.z, q.w = quat
    return msg


def test_controller_stale_odometry_rejections_and_empty_path(processes: Processes, observer: Any) -> None:
    obs = observer()
    obs.record(String, "/controller/status", LATCHED, lambda m: m.data)
    obs.record(Float64MultiArray, "/wheel_torque_controller/commands", RELIABLE, lambda m: list(m.data))
    obs.record(Odometry, "/controller/reference", RELIABLE, odom_tuple)
    obs.record(Vector3Stamped, "/controller/tracking_error", RELIABLE, lambda m: (m.vector.x, m.vector.y, m.vector.z))
    odom_pub = obs.node.create_publisher(Odometry, "/odom", RELIABLE)
    joint_pub = obs.node.create_publisher(JointState, "/joint_states", RELIABLE)
    path_pub = obs.node.create_publisher(Path, "/path", LATCHED)
    obs.start()
    # The test's odometry stands still while the reference moves: no tracking error bound here.
    processes.start("controller", node("controller", "odom_timeout:=0.2", "max_tracking_error:=.inf"))
    assert wait(lambda: obs.last("/controller/status") == "idle" and odom_pub.get_subscription_count() > 0, START), \
        processes.dump_logs()
    clock = obs.node.get_clock()

    feeding = threading.Event()
    pose = [0.0, 0.0, 0.0]

    def feed() -> None:  # a vehicle at rest at `pose`, fresh stamps at 100 Hz, joints in reversed order
        while feeding.is_set():
            now = clock.now().nanoseconds
            odom_pub.publish(_odom_msg(now, *pose))
            joint_pub.publish(_joints_msg(now, shuffle=True))
            time.sleep(0.01)

    feeding.set()
    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        # Idle, fresh odometry: zero torque, at the control rate.
        assert wait(lambda: len(obs.get("/wheel_torque_controller/commands")) > 20, 20.0)
        assert all(c == [0.0] * (2 * N) for c in obs.get("/wheel_torque_controller/commands"))

        # A path in another frame, and one with a zero-norm quaternion at pose 1: rejected, saying why.
        path_pub.publish(_path_msg("map", [(0, 0, 0), (1, 0, 0)]))
        assert wait(lambda: (obs.last("/controller/status") or "").startswith("rejected"), 10.0)
        assert obs.last("/controller/status") == "rejected: path frame 'map' is not the odometry frame 'odom'"
        path_pub.publish(_path_msg("odom", [(0, 0, 0), (1, 0, 0)], quat=(0.0, 0.0, 0.0, 0.0)))
        assert wait(lambda: "pose 1" in (obs.last("/controller/status") or ""), 10.0), obs.last("/controller/status")
        assert "zero norm" in obs.last("/controller/status")

        # A good path: tracking, the reference starts at the first pose and moves; torque is not zero.
        path_pub.publish(_path_msg("odom", [(0, 0, 0), (2, 0, 0)]))
        assert wait(lambda: obs.last("/controller/status") == "tracking", 10.0), obs.last("/controller/status")
        assert wait(lambda: any(abs(v) > 1e-3 for v in obs.last("/wheel_torque_controller/commands")), 10.0)
        assert wait(lambda: (obs.last("/controller/reference") or (0, 0.0))[1] > 0.05, 10.0)  # it moves on
        refs = obs.get("/controller/reference")
        assert refs[0][1] == pytest.approx(0.0, abs=0.05)
        # The vehicle stays at the origin (the test's odometry), so the error is minus the reference.
        assert obs.last("/controller/tracking_error")[0] == pytest.approx(-obs.last("/controller/reference")[1],
                                                                          abs=0.05)

        # The odometry stops: after odom_timeout, zero torque and stale_odometry.
        feeding.clear()
        feeder.join(timeout=5.0)
        assert wait(lambda: obs.last("/controller/status") == "stale_odometry", 10.0), obs.last("/controller/status")
        time.sleep(0.1)
        assert obs.last("/wheel_torque_controller/commands") == [0.0] * (2 * N)
        assert wait_until(lambda: "zero torque: odometry or joint states" in processes.log("controller"), 10.0), (
            processes.log("controller")[-2000:]
        )

        # It comes back, 0.4 m along. The path was aborted when the state went stale (its
        # reference ran on without the vehicle): the controller stops where the vehicle is
        # (at rest: holds it there, aborted) instead of resuming. An empty path then also
        # holds where it is (idle).
        pose[0] = 0.4
        feeding.set()
        feeder = threading.Thread(target=feed, daemon=True)
        feeder.start()
        assert wait(lambda: obs.last("/controller/status") == "aborted: no valid state while tracking", 10.0), (
            obs.last("/controller/status")
        )
        assert wait_until(lambda: "path aborted" in processes.log("controller"), 10.0), (
            processes.log("controller")[-2000:]
        )
        path_pub.publish(_path_msg("odom", []))
        assert wait(lambda: obs.last("/controller/status") == "idle", 10.0), obs.last("/controller/status")
        time.sleep(0.2)
        ref = obs.last("/controller/reference")
        assert ref[1:4] == pytest.approx((0.4, 0.0, 0.0), abs=1e-9) and ref[4:] == (0.0, 0.0, 0.0)
        # At rest exactly at the held pose: inverse dynamics asks for zero acceleration: zero torque.
        assert obs.last("/wheel_torque_controller/commands") == pytest.approx([0.0] * (2 * N), abs=1e-9)

        # A path that starts 1 m away: the current pose is prepended, so the reference starts at the
        # vehicle (0.4, 0) and not with a 1 m jump at the path's first pose (1.4, 0).
        # (Holding, the reference was (0.4, 0) already: look at the references once it is tracking;
        # starting from rest with 1 m/s^2 ramps it takes 0.4 s to move 8 cm.)
        path_pub.publish(_path_msg("odom", [(1.4, 0, 0), (2.4, 0, 0)]))
        assert wait(lambda: obs.last("/controller/status") == "tracking", 10.0), obs.last("/controller/status")
        obs.clear("/controller/reference")
        assert wait(lambda: any(r[4] > 0.0 for r in obs.get("/controller/reference")), 10.0)
        first_ref = next(r for r in obs.get("/controller/reference") if r[4] > 0.0)
        assert 0.4 <= first_ref[1] < 0.5, first_ref  # moving on from where the vehicle is
        assert wait_until(lambda: "prepending the current pose" in processes.log("controller"), 10.0), processes.log(
            "controller"
        )[-2000:]
    finally:
        feeding.clear()
        feeder.join(timeout=5.0)
    assert processes.stop("controller") == 0
    assert wait_until(lambda: "path rejected" in processes.log("controller"), 10.0), processes.log("controller")[-2000:]


# -- wall-clock closed loop, zero torque on shutdown ---------------------------------------------


def _wait_at_rest(obs: Observer, goal: tuple[float, float], timeout: float) -> float:
    """Wait until /odom is within 2 cm of ``goal`` at under 2 cm/s; returns the wall time it took."""
    t0 = time.monotonic()

    def there() -> bool:
        o = obs.last("/odom")
        return math.hypot(o[1] - goal[0], o[2] - goal[1]) < 0.02 and math.hypot(o[4], o[5]) < 0.02

    assert wait(there, timeout), f"not at rest at {goal} after {timeout} s: {obs.last('/odom')}"
    return time.monotonic() - t0


def test_wall_clock_closed_loop_and_zero_torque_on_controller_shutdown(processes: Processes, observer: Any) -> None:
    obs = observer()
    obs.record(String, "/controller/status", LATCHED, lambda m: m.data)
    obs.record(JointState, "/joint_states", RELIABLE, joint_tuple)
    obs.record(Odometry, "/odom", RELIABLE, odom_tuple)
    obs.record(Vector3Stamped, "/controller/tracking_error", RELIABLE, lambda m: math.hypot(m.vector.x, m.vector.y))
    obs.start()
    # A long command timeout, so that only the controller's last command can zero the torque.
    processes.start("simulator", node("simulator", "command_timeout:=60.0"))
    processes.start("controller", node("controller", *CONTROL))
    assert wait(lambda: obs.last("/controller/status") == "idle" and obs.last("/odom") is not None, START), \
        processes.dump_logs()
    # send_path before anything else moves; the path is short: one stair (2 m, one corner) at 2 m/s.
    sender = processes.start("send_path", [executable("send_path"), "step", "--steps", "1", "--speed", "2.0",
                                           "--wait", "30"])
    assert sender.wait(timeout=60) == 0, processes.log("send_path")
    assert wait(lambda: obs.last("/controller/status") == "complete", 60.0), processes.dump_logs()
    assert wait(lambda: any(abs(e) > 1e-6 for e in obs.last("/joint_states")[4][N:]), 5.0)
    end = obs.last("/odom")
    err_end = math.hypot(end[1] - 1.0, end[2] - 1.0)
    err_max = max(obs.get("/controller/tracking_error"))
    # Offline (and in lock-step) this loop ends 3.4 mm from the path's end (1, 1) and never departs
    # more than 4.2 mm from the reference. In real time the controller acts on a state up to one
    # 10 ms publish period plus the DDS latency old, and on this shared 2-core machine a process
    # can be descheduled for tens or hundreds of milliseconds (the last torque is held, or zeroed
    # after the command timeout); with the paper's soft gains that costs centimetres to decimetres
    # at the corners, depending on the load (measured here: 7 mm to 0.24 m of tracking error).
    # What must hold whatever the load: the loop stays closed (error below 1 m, the path is
    # 2 m long) and, holding the last pose, the controller brings the vehicle to rest there.
    assert err_max < 1.0
    settle = _wait_at_rest(obs, (1.0, 1.0), 30.0)
    print(f"\nwall clock: {err_end * 1e3:.1f} mm from the end at completion, tracking error up to "
          f"{err_max * 1e3:.1f} mm, at rest at the end {settle:.1f} s later")

    # Stop the controller: its last command is zero torque, which the simulator applies.
    assert processes.stop("controller") == 0
    assert "zero torque sent on shutdown" in processes.log("controller")
    assert wait(lambda: obs.last("/joint_states")[4][N:] == [0.0] * (2 * N), 5.0), obs.last("/joint_states")
    assert_alive(processes, "simulator")
    assert processes.stop("simulator") == 0


def test_sim_time_mode_publishes_clock_and_the_controller_follows_it(processes: Processes, observer: Any) -> None:
    from rosgraph_msgs.msg import Clock

    obs = observer()
    obs.record(Clock, "/clock", RELIABLE, lambda m: m.clock.sec * 1_000_000_000 + m.clock.nanosec)
    obs.record(Odometry, "/odom", RELIABLE, odom_tuple)
    obs.record(Odometry, "/controller/reference", RELIABLE, odom_tuple)
    obs.record(String, "/controller/status", LATCHED, lambda m: m.data)
    obs.start()
    processes.start("simulator", node("simulator", "time_mode:=sim"))
    processes.start("controller", node("controller", "use_sim_time:=true", *CONTROL))
    assert wait(lambda: obs.last("/controller/status") == "idle" and len(obs.get("/clock")) > 10, START), \
        processes.dump_logs()
    clock = obs.get("/clock")
    assert clock == sorted(clock) and clock[0] < 100 * 10**9  # simulated time, from 0, monotonic
    sender = processes.start("send_path", [executable("send_path"), "step", "--steps", "1", "--speed", "2.0",
                                           "--wait", "30"])
    assert sender.wait(timeout=60) == 0, processes.log("send_path")
    assert wait(lambda: obs.last("/controller/status") == "complete", 60.0), processes.dump_logs()
    # The controller runs on /clock: its reference is stamped in simulated time, close to the
    # simulator's (within a few control periods of the latest /clock).
    ref_stamp = obs.last("/controller/reference")[0]
    assert abs(ref_stamp - obs.last("/clock")) < 0.5e9
    assert obs.last("/odom")[0] < 1000 * 10**9
    _wait_at_rest(obs, (1.0, 1.0), 30.0)  # as in wall mode (real-time pacing, same reasons)
    assert processes.stop("controller") == 0
    assert processes.stop("simulator") == 0


# -- start-up errors, --help ---------------------------------------------------------------------


def test_bad_parameters_exit_nonzero_naming_them(processes: Processes) -> None:
    cases = {
        "sim_rate": (node("simulator", "physics_rate:=-5.0"), "physics_rate: must be >= 10"),
        "sim_mode": (node("simulator", "time_mode:=fast"), "time_mode: must be one of"),
        "sim_lockstep": (node("simulator", "time_mode:=lockstep", "lockstep_period:=0.0025"),
                         "lockstep_period: must be a whole number of physics steps"),
        "ctl_type": (node("controller", "controller_type:=pid"), "controller_type: must be one of"),
        "ctl_vehicle": (node("controller", "vehicle.wheel_radius:=0.0"),
                        "vehicle.wheel_radius: must be > 0"),
        "ctl_no_params": ([executable("controller"), "--ros-args", "-p", "vehicle.chassis_mass:=1.0"],
                          "vehicle.chassis_inertia: not set"),
        "ctl_kp": (node("controller", "kp:=-1.0"), "kp: must be > 0"),
    }
    procs = {name: processes.start(name, argv) for name, (argv, _) in cases.items()}
    for name, (_, text) in cases.items():
        code = procs[name].wait(timeout=120)
        log = processes.log(name)
        assert code == 2, f"{name}: exit {code}\n{log}"
        assert text in log, f"{name}: {text!r} not in\n{log}"
        assert "Traceback" not in log


def test_help_exits_zero_without_ros() -> None:
    for name in ("simulator", "controller", "send_path"):
        out = subprocess.run([executable(name), "--help"], capture_output=True, text=True, timeout=120, check=False)
        assert out.returncode == 0, out.stderr
        assert out.stdout.startswith("usage:"), out.stdout[:200]
    sim = subprocess.run([executable("simulator"), "--help"], capture_output=True, text=True, timeout=120, check=False)
    for name in ("physics_rate", "time_mode", "command_timeout", "vehicle.chassis_mass"):
        assert name in sim.stdout


def test_send_path_without_subscriber_times_out() -> None:
    out = subprocess.run([executable("send_path"), "square", "--wait", "0.5"], capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 1
    assert "still waiting for controller on /path after 0.5 s (0 subscriber(s) matched)" in out.stderr



def test_send_path_waits_for_the_controller_not_for_any_subscriber(processes: Processes) -> None:
    # A recorder subscribes to /path too. If send_path published as soon as *a* subscriber
    # matched, the recorder alone could take and acknowledge the path, send_path would exit,
    # and a controller still starting would never get it (transient local lives with the
    # publisher). So a subscriber of another name is not enough; '--wait-for ""' accepts it.
    listener = processes.start("listener", [sys.executable, "-c", _PATH_LISTENER])
    assert processes.wait_for_log("listener", "listening", 60), processes.log("listener")
    # --wait 10: long enough for send_path, a new process, to discover the listener on a loaded
    # machine (3 s was not always), so that the message can count it as the other subscriber.
    out = subprocess.run([executable("send_path"), "square", "--wait", "10"], capture_output=True, text=True,
                         timeout=120, check=False, env=processes.env)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "still waiting for controller on /path" in out.stderr and "(1 subscriber(s) matched)" in out.stderr
    out = subprocess.run([executable("send_path"), "square", "--wait", "20", "--wait-for", ""], capture_output=True,
                         text=True, timeout=120, check=False, env=processes.env)
    assert out.returncode == 0, out.stdout + out.stderr
    assert processes.wait_for_log("listener", "got 5 poses", 30), processes.log("listener")
    assert listener.poll() is None


_PATH_LISTENER = """
import rclpy
from nav_msgs.msg import Path
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
rclpy.init()
node = rclpy.create_node("not_the_controller")
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
node.create_subscription(Path, "/path", lambda m: print(f"got {len(m.poses)} poses", flush=True), qos)
print("listening", flush=True)
try:
    rclpy.spin(node)
except BaseException:
    pass
"""
