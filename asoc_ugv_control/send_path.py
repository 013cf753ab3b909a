"""``send_path``: publish a nav_msgs/Path for the controller, then exit.

The path is a named shape (``asoc_ugv_control.shapes.make_path``: step, square,
circle, figure_eight, trajectory1, line) or a CSV/YAML file of poses
``x [m], y [m], yaw [rad][, t [s]]``; every pose carries the frame id (``odom``).

Timing: with ``--speed`` the poses are stamped from their arc length at that
speed (strictly increasing, so the controller follows these times; a pure turn
on the spot takes ``|dyaw| / --yaw-rate``); without it all poses carry the
path's stamp (untimed: the controller's ``nominal_speed`` applies). A file with
a ``t`` column is timed by it (relative times, strictly increasing) unless
``--speed`` is given.

Delivery: ``/path`` is reliable and transient local (depth 1), so a controller
that starts later still gets it, as long as this publisher is alive. The tool
waits up to ``--wait`` seconds until every node named in ``--wait-for`` (comma
separated, default ``controller``; empty: any subscriber) subscribes and every
subscriber the graph shows is matched (it says what it waits for), publishes,
waits until every subscriber acknowledged the path (at most ``--linger`` seconds)
and exits; with a named node missing after ``--wait`` it exits with code 1
(``--wait 0``: publish anyway, linger and exit 0). Waiting by name matters: a
subscriber that has not subscribed yet when this publisher is gone never gets
the path. ``--wait-for controller,recorder`` makes sure the goal is in the bag too
(the demo does so; the controller also republishes the path it accepted on the
latched ``/controller/plan``).

Action: with ``--action`` the path goes as a nav2_msgs/action/FollowPath goal to
the controller's ``follow_path`` server (``--action-name``) instead: the tool waits
up to ``--wait`` seconds for the server, sends the goal, prints its feedback
(distance to goal, speed; at most once a second) and waits for the result; on
Ctrl-C it tries to cancel the goal (the controller then stops the vehicle).

Exit codes: 0 sent (and acknowledged by every subscriber); 1 no subscriber or
not acknowledged in time; 2 bad options or file. With ``--action``: 0 the goal
succeeded; its ``error_code`` (100-107, nav2_msgs FollowPath) if it failed with
one; 1 no server, the goal refused, canceled or aborted without a code.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path as FilePath

import numpy as np
import yaml

from asoc_ugv_sim import interface
from asoc_ugv_sim.conversions import poses_to_path
from asoc_ugv_sim.node_runtime import wants_help

from .shapes import SHAPES, ShapeError, make_path

__all__ = ["PathFileError", "load_poses", "main", "timed_stamps"]

_STAMPED_COLUMNS = 4  # x, y, yaw, t: a file pose with its time stamp
# action_msgs/GoalStatus terminal states (rclpy's own dependency; named here, not imported)
_GOAL_STATES = {4: "succeeded", 5: "canceled", 6: "aborted"}


class PathFileError(ValueError):
    """A pose file that cannot be read; the message names the row."""


def timed_stamps(poses: np.ndarray, speed: float, yaw_rate: float) -> np.ndarray:
    """Stamps (N,) [s] from arc length at ``speed`` [m/s]; turns on the spot at ``yaw_rate`` [rad/s].

    Each segment lasts ``max(length / speed, |dyaw| / yaw_rate)``; repeated poses
    are given 1 ms so that the stamps stay strictly increasing.
    """
    p = np.asarray(poses, dtype=float)
    d = np.diff(p, axis=0)
    turn = np.abs(np.diff(np.unwrap(p[:, 2])))
    dur = np.maximum(np.maximum(np.hypot(d[:, 0], d[:, 1]) / speed, turn / yaw_rate), 1e-3)
    return np.concatenate(([0.0], np.cumsum(dur)))


def load_poses(path: FilePath) -> tuple[np.ndarray, np.ndarray | None]:  # noqa: PLR0912 (one check per way a path file can be wrong)
    """Poses (N, 3) and stamps (N,) or None from a CSV or YAML file.

    CSV: columns ``x, y, yaw[, t]``, an optional header row naming them, ``#`` comments.
    YAML: a list of ``{x, y, yaw[, t]}`` mappings or of ``[x, y, yaw[, t]]`` lists,
    or a mapping with such a list under ``poses``.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PathFileError(f"{path}: cannot be read ({exc.strerror})") from None
    rows: list[list[float]] = []
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise PathFileError(f"{path}: not valid YAML ({exc})") from None
        if isinstance(doc, dict):
            doc = doc.get("poses")
        if not isinstance(doc, list):
            raise PathFileError(f"{path}: expected a list of poses (or 'poses: [...]')")
        for i, item in enumerate(doc):
            if isinstance(item, dict):
                try:
                    row = [item["x"], item["y"], item.get("yaw", 0.0)] + ([item["t"]] if "t" in item else [])
                except KeyError as exc:
                    raise PathFileError(f"{path}: pose {i}: missing {exc.args[0]!r}") from None
            elif isinstance(item, list):
                row = list(item)
            else:
                raise PathFileError(f"{path}: pose {i}: expected a mapping or a list, got {item!r}")
            rows.append(_numbers(path, i, row))
    else:
        lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        reader = list(csv.reader(lines))
        if reader and reader[0] and reader[0][0].strip().lower() == "x":
            reader = reader[1:]
        for i, row in enumerate(reader):
            rows.append(_numbers(path, i, row))
    if not rows:
        raise PathFileError(f"{path}: no poses")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        raise PathFileError(f"{path}: every pose needs the same columns (x, y, yaw[, t])")
    a = np.array(rows)
    stamps = a[:, 3] - a[0, 3] if a.shape[1] == _STAMPED_COLUMNS else None
    if stamps is not None and not np.all(np.diff(stamps) > 0.0):
        i = int(np.argmax(np.diff(stamps) <= 0.0)) + 1
        raise PathFileError(f"{path}: pose {i}: t must be strictly increasing")
    return a[:, :3], stamps


def _numbers(path: FilePath, i: int, row: list[object]) -> list[float]:
    if len(row) not in (3, 4):
        raise PathFileError(f"{path}: pose {i}: expected x, y, yaw[, t], got {len(row)} values")
    out = []
    for v in row:
        try:
            f = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise PathFileError(f"{path}: pose {i}: {v!r} is not a number") from None
        if not math.isfinite(f):
            raise PathFileError(f"{path}: pose {i}: {v!r} is not finite")
        out.append(f)
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="send_path",
        description="Publish a nav_msgs/Path (a named shape or a pose file) on /path for the controller.",
        epilog=f"Shapes: {', '.join(SHAPES)}. ROS arguments go after --ros-args. See docs/ros_interface.md.",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("shape_pos", nargs="?", metavar="SHAPE", help="shape name (same as --shape)")
    src.add_argument("--shape", help="shape name (default: step)")
    src.add_argument("--file", type=FilePath, help="CSV or YAML file of poses x, y, yaw[, t]")
    p.add_argument("--size", type=float, default=None, help="shape size [m] (step length, side, radius; default 1)")
    p.add_argument("--steps", type=int, default=None, help="step shape: number of stairs (default 3)")
    p.add_argument("--points", type=int, default=None, help="circle/figure_eight: number of samples (default 73)")
    p.add_argument("--heading", type=float, default=0.0, help="yaw of every pose of a shape [rad] (default 0)")
    p.add_argument("--speed", type=float, default=None, help="timed path at this speed [m/s] (default: untimed)")
    p.add_argument("--yaw-rate", type=float, default=1.0, help="timed path: turn rate on the spot [rad/s] (default 1)")
    p.add_argument("--x", type=float, default=0.0, help="shift the path by this in X [m]")
    p.add_argument("--y", type=float, default=0.0, help="shift the path by this in Y [m]")
    p.add_argument("--frame", default=interface.ODOM_FRAME,
                   help=f"frame id of the path and of every pose (default: {interface.ODOM_FRAME})")
    p.add_argument("--topic", default=interface.PATH, help=f"topic (default: {interface.PATH})")
    p.add_argument("--wait", type=float, default=10.0, help="wait this long for a subscriber [s] (default 10; 0: none)")
    p.add_argument("--wait-for", default="controller", metavar="NODE[,NODE...]",
                   help="wait for a subscriber of each of these node names, comma separated "
                        "(default: controller; '' for any subscriber)")
    p.add_argument("--linger", type=float, default=2.0,
                   help="after publishing, wait this long at most for acknowledgement [s] (default 2)")
    p.add_argument("--action", action="store_true",
                   help="send a nav2_msgs/action/FollowPath goal instead, print its feedback, exit with its result")
    p.add_argument("--action-name", default=interface.FOLLOW_PATH,
                   help=f"--action: the action server (default: {interface.FOLLOW_PATH})")
    return p


def _build(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray | None]:
    if args.file is not None:
        poses, stamps = load_poses(args.file)
    else:
        kw: dict[str, object] = {"heading": args.heading}
        if args.size is not None:
            kw["size"] = args.size
        if args.steps is not None:
            kw["steps"] = args.steps
        if args.points is not None:
            kw["points"] = args.points
        poses = make_path(args.shape or args.shape_pos or "step", **kw)  # type: ignore[arg-type]
        stamps = None
    poses = poses + np.array([args.x, args.y, 0.0])
    if args.speed is not None:
        stamps = timed_stamps(poses, args.speed, args.yaw_rate)
    return poses, stamps


def main(args: list[str] | None = None) -> int:
    """Entry point (``args`` as ``sys.argv``, program name first)."""
    argv = list(sys.argv if args is None else args)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    parser = _parser()
    if wants_help(argv):
        parser.print_help()
        return 0
    opts = parser.parse_args(argv[1:])
    for name in ("speed", "yaw_rate"):
        v = getattr(opts, name)
        if v is not None and not (math.isfinite(v) and v > 0.0):
            print(f"send_path: --{name.replace('_', '-')} must be > 0, got {v}", file=sys.stderr)
            return 2
    if not (opts.wait >= 0.0 and opts.linger >= 0.0):
        print("send_path: --wait and --linger must be >= 0", file=sys.stderr)
        return 2
    try:
        poses, stamps = _build(opts)
    except (ShapeError, PathFileError) as exc:
        print(f"send_path: {exc}", file=sys.stderr)
        return 2
    if opts.action:
        return _send_goal(opts, poses, stamps, [argv[0], *ros_args])
    return _send(opts, poses, stamps, [argv[0], *ros_args])


def _send_goal(opts: argparse.Namespace, poses: np.ndarray, stamps: np.ndarray | None, ros_argv: list[str]) -> int:
    """Send the path as a FollowPath goal and wait for its result (the exit code, see the module docstring)."""
    import rclpy  # noqa: PLC0415 (lazy: rclpy is slow to import, --help stays fast)
    from geometry_msgs.msg import PoseStamped  # noqa: PLC0415 (lazy: rclpy is slow to import, --help stays fast)
    from nav2_msgs.action import FollowPath  # noqa: PLC0415 (lazy: rclpy is slow to import, --help stays fast)
    from nav_msgs.msg import Path  # noqa: PLC0415 (lazy: rclpy is slow to import, --help stays fast)
    from rclpy.action import ActionClient  # noqa: PLC0415 (lazy: rclpy is slow to import, --help stays fast)

    rclpy.init(args=ros_argv)
    node = rclpy.create_node("send_path")
    client = ActionClient(node, FollowPath, opts.action_name)
    handle = None
    last_print = [0.0]

    def on_feedback(msg: object) -> None:
        fb = msg.feedback  # type: ignore[attr-defined]
        if time.monotonic() - last_print[0] >= 1.0:
            last_print[0] = time.monotonic()
            print(f"send_path: distance to goal {fb.distance_to_goal:.2f} m, speed {fb.speed:.2f} m/s", flush=True)

    try:
        if not client.wait_for_server(timeout_sec=max(opts.wait, 0.1)):
            print(f"send_path: no {opts.action_name} action server after {opts.wait:g} s", file=sys.stderr)
            return 1
        goal = FollowPath.Goal()
        goal.path = poses_to_path(poses, stamps, opts.frame, node.get_clock().now().nanoseconds, Path, PoseStamped)
        sent = client.send_goal_async(goal, feedback_callback=on_feedback)
        rclpy.spin_until_future_complete(node, sent)
        handle = sent.result()
        if handle is None or not handle.accepted:
            print("send_path: goal refused", file=sys.stderr)
            return 1
        print(f"send_path: goal of {len(goal.path.poses)} poses accepted by {opts.action_name}", flush=True)
        done = handle.get_result_async()
        rclpy.spin_until_future_complete(node, done)
        res = done.result()
        code = int(res.result.error_code)  # type: ignore[union-attr]
        state = _GOAL_STATES.get(res.status, f"status {res.status}")  # type: ignore[union-attr]
        print(f"send_path: goal {state}, error_code {code}"
              + (f": {res.result.error_msg}" if res.result.error_msg else ""), flush=True)  # type: ignore[union-attr]
        if state == "succeeded":
            return 0
        return code if code else 1
    except KeyboardInterrupt:
        if handle is not None and handle.accepted:
            rclpy.spin_until_future_complete(node, handle.cancel_goal_async(), timeout_sec=2.0)
        return 1
    finally:
        client.destroy()
        node.destroy_node()
        rclpy.try_shutdown()


def _send(opts: argparse.Namespace, poses: np.ndarray, stamps: np.ndarray | None, ros_argv: list[str]) -> int:
    import rclpy  # noqa: PLC0415 (lazy: rclpy is slow to import, --help stays fast)
    from geometry_msgs.msg import PoseStamped  # noqa: PLC0415 (lazy: rclpy is slow to import, --help stays fast)
    from nav_msgs.msg import Path  # noqa: PLC0415 (lazy: rclpy is slow to import, --help stays fast)
    from rclpy.duration import Duration  # noqa: PLC0415 (lazy: rclpy is slow to import, --help stays fast)
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: PLC0415 (lazy: rclpy is slow to import, --help stays fast)

    rclpy.init(args=ros_argv)
    node = rclpy.create_node("send_path")
    code = 0
    try:
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        pub = node.create_publisher(Path, opts.topic, latched)
        deadline = time.monotonic() + opts.wait
        names = [n.strip() for n in opts.wait_for.split(",") if n.strip()]
        if opts.wait > 0.0:
            who = f"node(s) {', '.join(names)}" if names else "any node"
            print(f"send_path: waiting up to {opts.wait:g} s for a subscriber of {who} on {pub.topic_name}, "
                  "and for every subscriber seen to be matched", flush=True)

        def missing() -> list[str]:
            infos = node.get_subscriptions_info_by_topic(pub.topic_name)
            seen = {i.node_name for i in infos}
            out = [n for n in names if n not in seen] if names else ([] if infos else ["any node"])
            if not out and len(infos) > pub.get_subscription_count():
                out = [f"{len(infos) - pub.get_subscription_count()} subscriber(s) to be matched"]
            return out

        while missing() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        subscribers = pub.get_subscription_count()
        if missing() and opts.wait > 0.0:
            print(f"send_path: still waiting for {', '.join(missing())} on {pub.topic_name} after {opts.wait:g} s "
                  f"({subscribers} subscriber(s) matched)", file=sys.stderr)
            return 1
        msg = poses_to_path(poses, stamps, opts.frame, node.get_clock().now().nanoseconds, Path, PoseStamped)
        pub.publish(msg)
        # Acknowledged by every matched subscriber, or (none matched) stay for late joiners.
        end = time.monotonic() + opts.linger
        acked = False
        while True:
            if pub.get_subscription_count() > 0 and pub.wait_for_all_acked(Duration(seconds=0.05)):
                acked = True
                break
            if time.monotonic() >= end:
                break
            rclpy.spin_once(node, timeout_sec=0.05)
        subscribers = pub.get_subscription_count()
        kind = f"timed, {stamps[-1]:.2f} s" if stamps is not None else "untimed"
        print(f"send_path: sent {len(msg.poses)} poses in {opts.frame!r} on {pub.topic_name} ({kind}) "
              f"to {subscribers} subscriber(s)" + ("" if acked or not subscribers else "; not acknowledged in time"),
              flush=True)
        if subscribers and not acked:
            code = 1
    except KeyboardInterrupt:
        code = 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
