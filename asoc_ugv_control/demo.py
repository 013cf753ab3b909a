"""``run_demo``: the main job in one command.

Starts the simulator, the controller and the recorder as separate processes on
an isolated DDS domain (random ``ROS_DOMAIN_ID``, localhost discovery), sends
the path (default: the paper's step trajectory at 3 m/s, heading 0), waits for
the controller to report completion while printing progress, stops every
process cleanly, analyses the bag and prints the metrics table with the paths
of the bag and the plots. With ``--controller both`` it runs the
inverse-dynamics and the kinematic controller one after the other and prints
them side by side.

Exit codes: 0 success; 1 a process died or the run timed out; 2 bad options.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import sys
import textwrap
import time
from datetime import UTC, datetime
from pathlib import Path

from asoc_ugv_sim import interface
from asoc_ugv_sim.params import DEFAULT_PARAMS_NAME, ParameterError, default_params_file, load_vehicle_params

from .bag_animation import vehicle_metadata
from .process_group import ProcessGroup, isolated_ros_env

__all__ = ["main"]

CONTROLLERS = ("inverse_dynamics", "kinematic")
_RECORDED_FIRST = (interface.ODOM_TOPIC, interface.COMMAND_TOPIC)  # volatile: recorded before the path is sent
_PROGRESS_PERIOD = 2.0  # [s] between two progress lines of a run


def _default_config() -> Path:
    """The shipped Table II params file (source tree or installed share/), shown as --params' default."""
    try:
        return default_params_file()
    except ParameterError:
        return Path("config") / DEFAULT_PARAMS_NAME  # main() then says that it does not exist


def _ros_float(value: float) -> str:
    """A float as a ROS parameter override reads it (YAML): ``.inf`` for infinity."""
    return ".inf" if value == math.inf else repr(float(value))


_EPILOG = """\
Why these defaults: the paper's step trajectory (Section III-B: three 6 m stairs at 3 m/s,
heading held at 0) on Table II's vehicle, in deterministic lock-step. Corners are blended at
3 m/s^2, not at the controller's own default max_accel of 1 m/s^2 (meant for hand-sent paths):
a 90-degree corner at 3 m/s is a velocity change of 3 sqrt(2) = 4.2 m/s, whose blend takes
1.4 s at 3 m/s^2 and leaves each 2 s leg a cruise at 3 m/s; at 1 m/s^2 it would need 4.2 s, is
cut to the 2 s a leg allows (2.1 m/s^2) and no leg cruises; the start and stop ramps take 1 s
instead of 3 s. Every option is stored in the bag's metadata (run_demo.<option>, params_file).
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="run_demo", description=textwrap.fill(" ".join(__doc__.split("\n\n")[1].split())),
                                epilog=_EPILOG, formatter_class=_HelpFormatter)
    p.add_argument("--controller", choices=(*CONTROLLERS, "both"), default="inverse_dynamics",
                   help="control law (both: one run each, side by side)")
    p.add_argument("--shape", default="step", help="path shape for send_path (step, square, circle, figure_eight, ...)")
    p.add_argument("--speed", type=float, default=3.0, help="path speed [m/s]")
    p.add_argument("--size", type=float, default=6.0, help="path size [m] (step length, side, radius)")
    p.add_argument("--steps", type=int, default=3, help="step shape: number of stairs")
    p.add_argument("--corner", choices=("blend", "impulse"), default="blend", help="corner handling of the controller")
    p.add_argument("--max-accel", type=float, default=3.0,
                   help="blend: acceleration of corner ramps [m/s^2] (the controller's own default is 1)")
    p.add_argument("--heading", type=float, default=0.0, help="vehicle heading along the path [rad]")
    p.add_argument("--torque-limit", type=float, default=math.inf,
                   help="controller's per-wheel torque limit [N m] (inf: none; the simulator clamps at its "
                   "motor limits)")
    p.add_argument("--model", choices=("exact", "paper"), default="exact", help="model of plant and controller")
    p.add_argument("--time-mode", choices=("lockstep", "wall"), default="lockstep", help="simulator time mode")
    p.add_argument("--params", type=Path, default=_default_config(),
                   help="ROS 2 params YAML with the vehicle (e.g. config/three_caster.yaml)")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output directory (a new run folder inside)")
    p.add_argument("--timeout", type=float, default=300.0, help="wall-clock limit per run [s]")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (None: random in 1..100)")
    p.add_argument("--no-animation", action="store_true", help="do not write analysis/animation.gif")
    p.add_argument("--viewer", action="store_true",
                   help="also start the live 3D view (Foxglove WebSocket on ws://localhost:8765)")
    return p


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Every default in --help, and the epilog as written."""


def _options_meta(args: argparse.Namespace) -> dict[str, str]:
    """Every option of the run as bag metadata (``run_demo.<option>``), so that a bag says how it was made."""
    return {f"run_demo.{k}": str(v) for k, v in sorted(vars(args).items())}


def _bin(name: str) -> str:
    """A console script of this package next to the running interpreter, else on PATH."""
    local = Path(sys.executable).parent / name
    if local.exists():
        return str(local)
    found = shutil.which(name)
    if found is None:
        raise SystemExit(f"run_demo: executable {name!r} not found; run scripts/setup.sh first")
    return found


def _vehicle_meta(params: Path) -> dict[str, str]:
    """Return the vehicle as bag metadata, for the animation; none if the file is bad (the nodes then say why)."""
    try:
        return vehicle_metadata(load_vehicle_params(params))
    except ParameterError:
        return {}


def _start_viewer(group: ProcessGroup, args: argparse.Namespace, ros: list[str]) -> None:
    """Start the live view beside the run if ``--viewer`` asks (stopped first, with the others)."""
    if args.viewer:
        group.start("viewer", [_bin("viewer"), *ros])


class _StatusWatcher:
    """Follows /controller/status and /odom from inside this process (rclpy)."""

    def __init__(self) -> None:
        import rclpy  # noqa: PLC0415 (lazy: rclpy is slow to import)
        from nav_msgs.msg import Odometry  # noqa: PLC0415 (lazy: rclpy is slow to import)
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: PLC0415 (lazy: rclpy is slow to import)
        from std_msgs.msg import String  # noqa: PLC0415 (lazy: rclpy is slow to import)

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("run_demo_watcher", context=self.context)
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.status = ""
        self.sim_time = 0.0
        self.position = (0.0, 0.0)
        self.node.create_subscription(String, interface.STATUS_TOPIC, self._on_status, latched)
        self.node.create_subscription(Odometry, interface.ODOM_TOPIC, self._on_odom, 10)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_status(self, msg: object) -> None:
        self.status = msg.data  # type: ignore[attr-defined]

    def _on_odom(self, msg: object) -> None:
        stamp = msg.header.stamp  # type: ignore[attr-defined]
        self.sim_time = stamp.sec + 1e-9 * stamp.nanosec
        p = msg.pose.pose.position  # type: ignore[attr-defined]
        self.position = (p.x, p.y)

    def has_subscriber(self, topic: str, node_name: str) -> bool:
        """Whether node ``node_name`` has a subscription on ``topic`` (graph discovery)."""
        return any(info.node_name == node_name for info in self.node.get_subscriptions_info_by_topic(topic))

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.shutdown(context=self.context)


def _run_one(args: argparse.Namespace, controller: str, run_dir: Path, params: Path) -> Path:  # noqa: PLR0915 (one run: start, send, watch, stop, in that order)
    """One closed-loop run; returns the bag directory. Raises SystemExit(1) on failure."""
    env = isolated_ros_env(args.domain_id)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    bag = run_dir / f"bag_{controller}"
    lockstep = args.time_mode == "lockstep"
    ros = ["--ros-args", "--params-file", str(params)]
    # Node-qualified overrides (`node:name:=value`) beat a node section of the params file;
    # a plain `-p name:=value` would not.
    sim_argv = [
        _bin("simulator"),
        *ros,
        "-p",
        f"simulator:time_mode:={args.time_mode}",
        "-p",
        f"simulator:model:={args.model}",
    ]
    ctl_argv = [
        _bin("controller"),
        *ros,
        "-p",
        f"controller:controller_type:={controller}",
        "-p",
        f"controller:model:={args.model}",
        "-p",
        f"controller:lockstep:={'true' if lockstep else 'false'}",
        "-p",
        f"controller:use_sim_time:={'true' if lockstep else 'false'}",
        "-p",
        f"controller:corner:={args.corner}",
        "-p",
        f"controller:max_accel:={args.max_accel}",
        "-p",
        f"controller:nominal_speed:={args.speed}",
        "-p",
        f"controller:torque_limit:={_ros_float(args.torque_limit)}",
        # The main job's bag is for analysis: every reference and error sample, not the lock-step
        # default of one per 20 ms (which would make analyze's error and rates approximate).
        "-p",
        "controller:reference_decimation:=1",
    ]
    # What the analysis needs to know and cannot see in the messages goes into the bag's metadata.
    meta = {
        "label": controller,
        "controller": controller,
        "model": args.model,
        "desired_speed": args.speed,
        "shape": args.shape,
        "corner": args.corner,
        "time_mode": args.time_mode,
    }
    if math.isfinite(args.torque_limit):
        meta["torque_limit"] = args.torque_limit
    meta.update(_vehicle_meta(params))
    meta.update(_options_meta(args))
    meta["params_file"] = str(params)
    rec_argv = [_bin("recorder"), "--output", str(bag)]
    for key, value in meta.items():
        rec_argv += ["--meta", f"{key}={value}"]
    # Untimed (no send_path --speed): the controller times the path at its nominal_speed with a
    # start and a stop ramp at max_accel. A path stamped at a constant speed would arrive at its
    # last pose at full speed (every stamp is honoured), overshoot it and come back.
    path_argv = [_bin("send_path"), "--shape", args.shape, "--heading", str(args.heading)]
    path_argv += ["--size", str(args.size), "--steps", str(args.steps)]
    path_argv += ["--wait-for", "controller,recorder"]  # the goal must reach the bag as well
    print(f"[{controller}] ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, logs in {run_dir / controller}")
    with ProcessGroup(run_dir / controller, env) as group:
        group.start("recorder", rec_argv)
        group.start("simulator", sim_argv)
        group.start("controller", ctl_argv)
        _start_viewer(group, args, ros)
        watcher = _StatusWatcher()
        try:
            # The path is transient local, but send_path exits once its subscribers have it:
            # start it only when the controller subscribes, and when the recorder records the
            # volatile topics, so that neither misses the start of the run.
            ready_by = time.monotonic() + args.timeout
            while not (
                watcher.has_subscriber(interface.PATH_TOPIC, "controller")
                and all(f"recording {t} " in group.get("recorder").log() for t in _RECORDED_FIRST)
            ):
                watcher.spin(0.1)
                _check_alive(group)
                if time.monotonic() > ready_by:
                    raise _RunError(f"the nodes were not up after {args.timeout:.0f} s")
            group.start("send_path", path_argv)
            start = time.monotonic()
            last_print = 0.0
            while watcher.status != "complete":
                watcher.spin(0.1)
                _check_alive(group)
                if watcher.status.startswith("rejected"):
                    raise _RunError(f"controller rejected the path: {watcher.status}")
                elapsed = time.monotonic() - start
                if elapsed > args.timeout:
                    raise _RunError(f"no completion after {args.timeout:.0f} s (status {watcher.status!r})")
                if elapsed - last_print >= _PROGRESS_PERIOD:
                    last_print = elapsed
                    x, y = watcher.position
                    print(
                        f"[{controller}] t_sim {watcher.sim_time:6.2f} s  wall {elapsed:5.1f} s  "
                        f"x {x:+7.3f} m  y {y:+7.3f} m  status {watcher.status or '-'}",
                        flush=True,
                    )
            print(f"[{controller}] path complete at t_sim {watcher.sim_time:.2f} s")
        except _RunError as exc:
            group.stop_all()
            raise SystemExit(f"run_demo: [{controller}] {exc}\nlogs: {run_dir / controller}") from None
        finally:
            watcher.close()
        # Stop in order: the controller first (zero torque on exit), the recorder last.
        for name in (("viewer",) if args.viewer else ()) + ("controller", "simulator", "recorder"):
            code = group.stop(name)
            if code not in (0, None):
                raise SystemExit(f"run_demo: {name} exited with code {code} on shutdown:\n{group.get(name).log(3000)}")
    return bag


class _RunError(RuntimeError):
    pass


def _check_alive(group: ProcessGroup) -> None:
    """Raise if a node has exited, or if send_path failed."""
    dead = [m for m in group.dead() if m.name != "send_path" or (m.returncode or 0) != 0]
    if dead:
        m = dead[0]
        raise _RunError(f"{m.name} exited with code {m.returncode}:\n{m.log(3000)}")


def _exit_on_signal(signum: int, frame: object) -> None:
    # SIGTERM/SIGHUP unwind like an error, so that every started process is stopped.
    raise SystemExit(f"run_demo: stopped by signal {signum}")


def main(argv: list[str] | None = None) -> int:
    """Run the demo (console script ``demo``); returns the exit code."""
    args = _parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _exit_on_signal)
    signal.signal(signal.SIGHUP, _exit_on_signal)
    params = args.params
    if not params.exists():
        print(f"run_demo: params file {params} does not exist", file=sys.stderr)
        return 2
    if not args.torque_limit > 0:
        print("run_demo: --torque-limit must be > 0 [N m] (inf: none)", file=sys.stderr)
        return 2
    if not args.speed > 0:
        print("run_demo: --speed must be > 0 [m/s]", file=sys.stderr)
        return 2
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    run_dir = args.out / f"run_{stamp}"
    run_dir.mkdir(parents=True, exist_ok=False)
    controllers = CONTROLLERS if args.controller == "both" else (args.controller,)
    try:
        bags = [_run_one(args, c, run_dir, params) for c in controllers]
    except SystemExit as exc:
        print(exc, file=sys.stderr)
        return 1
    from .analyze import main as analyze_main  # noqa: PLC0415 (the analysis loads only once the runs are done)

    plots = run_dir / "analysis"
    animate = [] if args.no_animation else ["--animate", str(plots / "animation.gif")]
    code = analyze_main(
        [*map(str, bags), "--labels", *controllers, "--out", str(plots), "--desired-speed", str(args.speed), *animate]
    )
    if code != 0:
        print(f"run_demo: analysis failed with code {code}", file=sys.stderr)
        return 1
    print("\nbags:")
    for bag in bags:
        print(f"  {bag}")
    print(f"plots and metrics: {plots}")
    for png in sorted([*plots.glob("*.png"), *plots.glob("*.gif")]):
        print(f"  {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
