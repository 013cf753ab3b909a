"""``replay``: republish a bag's messages with their recorded timing, and ``/clock`` from bag time.

Usage::

    replay run1                           # every topic at recorded speed, /clock at 100 Hz
    replay run1 --rate 2 --start 5 --loop
    replay run1 --topics /odom /joint_states --remap /odom:=/odom_replayed
    controller --ros-args -p use_sim_time:=true   # follows the bag's clock

Messages are published as the serialized bytes stored in the bag (rclpy's
``Publisher.publish`` takes ``bytes`` and publishes them raw), in log-time order; a
message with log time ``t`` goes out at wall time ``start + (t - t_first) / rate``
(``t_first`` the bag start plus ``start_offset``), checked every ``tick_period`` [s]
(the spacing is kept to within about one tick). Each topic is published with the QoS
its publishers offered when it was recorded: reliable or best effort, transient local
or volatile, and the recorded depth (10 if unknown; 1 for transient local). ``/clock``
(rosgraph_msgs/Clock) carries the bag time at ``clock_rate`` [Hz]; a ``/clock`` topic
recorded in the bag is then not replayed. Options map to the node's ROS parameters.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosReliability
from rosgraph_msgs.msg import Clock

from .ros_params import float_range, read_only_descriptor
from .bag import BagEmptyError, BagError, BagReader
from .bag.reader import BagMessage

__all__ = ["ReplayConfig", "ReplayNode", "main", "replay_qos"]

_CLOCK = "/clock"


@dataclass(frozen=True)
class ReplayConfig:
    """Validated parameters of the replay (see the parameter descriptions for units)."""

    bag: str
    rate: float  # [-], bag seconds per wall second
    start_offset: float  # [s] after the bag's first message
    loop: bool
    topics: tuple[str, ...]
    remap: tuple[tuple[str, str], ...]
    clock_rate: float  # [Hz], 0: no /clock
    tick_period: float  # [s]
    wait_for_subscribers: bool
    wait_timeout: float  # [s]
    delay: float  # [s]

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            msg = f"parameter {name!r}: {why}"
            raise ValueError(msg)

        if not self.bag:
            bad("bag", "a bag path is required")
        if not 0.01 <= self.rate <= 100.0:  # noqa: PLR2004
            bad("rate", f"must be in [0.01, 100], got {self.rate}")
        if self.start_offset < 0:
            bad("start_offset", f"must be >= 0 s, got {self.start_offset}")
        if not 0 <= self.clock_rate <= 1000.0:  # noqa: PLR2004
            bad("clock_rate", f"must be in [0, 1000] Hz, got {self.clock_rate}")
        if not 0.0002 <= self.tick_period <= 0.1:  # noqa: PLR2004
            bad("tick_period", f"must be in [0.0002, 0.1] s, got {self.tick_period}")
        if self.wait_timeout <= 0:
            bad("wait_timeout", f"must be > 0 s, got {self.wait_timeout}")
        if self.delay < 0:
            bad("delay", f"must be >= 0 s, got {self.delay}")
        for a, b in self.remap:
            if not a.startswith("/") or not b.startswith("/"):
                bad("remap", f"entries are /from:=/to with absolute names, got {a}:={b}")


def _parse_remap(items: Sequence[str]) -> tuple[tuple[str, str], ...]:
    out = []
    for item in items:
        a, sep, b = item.partition(":=")
        if not sep or not a or not b:
            msg = f"parameter 'remap': entries are /from:=/to, got {item!r}"
            raise ValueError(msg)
        out.append((a, b))
    return tuple(out)


def replay_qos(profiles: Sequence[Qos]) -> QoSProfile:
    """Publisher QoS for a topic from the offered profiles stored in the bag.

    Reliable if every recorded publisher was (or none was recorded), transient local if every
    one was; keep-last with the largest known depth (the graph often reports depth 0 =
    unknown: then 10, or 1 for transient local, the depth of every latched topic we use).
    """
    reliable = all(p.reliability != QosReliability.BEST_EFFORT for p in profiles)
    latched = bool(profiles) and all(p.durability == QosDurability.TRANSIENT_LOCAL for p in profiles)
    depths = [p.depth for p in profiles if p.history == QosHistory.KEEP_LAST and p.depth > 0]
    depth = max(depths) if depths else (1 if latched else 10)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _import_message_class(msgtype: str) -> Any:
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class ReplayNode(Node):
    """Publishes the messages of a bag in time, and the bag's clock."""

    def __init__(self, overrides: list[Parameter] | None = None) -> None:
        super().__init__("replay", parameter_overrides=overrides or [])
        self.config = self._read_parameters()
        cfg = self.config
        if self.get_parameter("use_sim_time").value:
            raise SystemExit("replay: use_sim_time must be false (the replay is the clock source)")
        self.done: Future = Future()
        self.reader = BagReader(cfg.bag)
        self.reader.open()  # named BagErrors for missing, empty, truncated, non-MCAP bags
        topics = list(cfg.topics) or list(self.reader.topics)
        missing = [t for t in topics if t not in self.reader.topics]
        if missing:
            raise SystemExit(f"replay: topics not in {cfg.bag}: {', '.join(missing)} (bag has: {', '.join(self.reader.topics)})")
        if cfg.clock_rate > 0 and _CLOCK in topics:
            topics.remove(_CLOCK)
            self.get_logger().warning("the bag's own /clock is not replayed: the replay publishes /clock from bag time")
        remap = dict(cfg.remap)
        self.topics = topics
        self.publishers_by_topic: dict[str, Any] = {}
        for topic in topics:
            info = self.reader.topics[topic]
            try:
                msg_class = _import_message_class(info.msgtype)
            except (ImportError, AttributeError, ValueError) as exc:
                raise SystemExit(f"replay: cannot publish {topic}: type {info.msgtype} unavailable ({exc})") from None
            self.publishers_by_topic[topic] = self.create_publisher(msg_class, remap.get(topic, topic), replay_qos(info.qos))
        self.clock_pub = self.create_publisher(Clock, _CLOCK, 10) if cfg.clock_rate > 0 else None
        self.first_ns = self.reader.start_ns + round(cfg.start_offset * 1e9)
        self.count = 0
        self.loops = 0
        self._iter: Iterator[BagMessage] | None = None
        self._next: BagMessage | None = None
        self._wall0_ns = 0  # monotonic time [ns] of bag time first_ns
        self._waiting_since = time.monotonic()
        self._matched_at: float | None = None  # [s] after start-up when subscribers were there
        self._started = False
        self._finishing = False
        self._tick = self.create_timer(cfg.tick_period, self._on_tick)
        self._clock_timer = self.create_timer(1.0 / cfg.clock_rate, self._publish_clock) if self.clock_pub else None
        n = sum(self.reader.topics[t].message_count for t in topics)
        if n == 0:
            msg = f"{cfg.bag}: no messages to replay" + (f" on {', '.join(topics)}" if topics else "")
            raise BagEmptyError(msg)
        self.get_logger().info(
            f"replaying {n} messages on {len(topics)} topics from {cfg.bag} "
            f"({self.reader.duration_s:.2f} s, rate {cfg.rate:g}, start +{cfg.start_offset:g} s"
            f"{', loop' if cfg.loop else ''})",
        )

    def _read_parameters(self) -> ReplayConfig:
        try:
            return self._declare_and_validate()
        except (ParameterException, ValueError) as exc:
            raise SystemExit(f"replay: {exc}") from None

    def _declare_and_validate(self) -> ReplayConfig:
        desc, frange = read_only_descriptor, float_range
        p = self.declare_parameter
        arr = Parameter.Type.STRING_ARRAY
        v = {
            "bag": p("bag", "", desc("bag directory or .mcap file to replay")).value,
            "rate": p("rate", 1.0, desc("rate factor [-]: bag seconds per wall second", floating_point_range=frange(0.01, 100.0))).value,
            "start_offset": p("start_offset", 0.0, desc("start this many s [s] after the bag's first message")).value,
            "loop": p("loop", False, desc("start over at the end, forever")).value,
            "topics": p("topics", arr, desc("topics to replay; empty = all")).value,
            "remap": p("remap", arr, desc("/from:=/to topic renames")).value,
            "clock_rate": p("clock_rate", 100.0, desc("rate [Hz] of /clock with the bag time; 0 = no /clock", floating_point_range=frange(0.0, 1000.0))).value,
            "tick_period": p("tick_period", 0.001, desc("period [s] of the publishing timer (timing resolution)", floating_point_range=frange(0.0002, 0.1))).value,
            "wait_for_subscribers": p("wait_for_subscribers", False, desc("start only when every topic has a subscriber (or wait_timeout passes)")).value,
            "wait_timeout": p("wait_timeout", 10.0, desc("longest wait [s] for subscribers")).value,
            "delay": p("delay", 0.0, desc("wait [s] before the first message (after any wait for subscribers)")).value,
        }
        return ReplayConfig(
            bag=v["bag"],
            rate=float(v["rate"]),
            start_offset=float(v["start_offset"]),
            loop=bool(v["loop"]),
            topics=tuple(v["topics"] or ()),
            remap=_parse_remap(v["remap"] or ()),
            clock_rate=float(v["clock_rate"]),
            tick_period=float(v["tick_period"]),
            wait_for_subscribers=bool(v["wait_for_subscribers"]),
            wait_timeout=float(v["wait_timeout"]),
            delay=float(v["delay"]),
        )

    # -- time

    def bag_time_ns(self) -> int:
        """Current bag time [ns] (the first message's time before the start)."""
        if not self._started:
            return self.first_ns
        return self.first_ns + round((time.monotonic_ns() - self._wall0_ns) * self.config.rate)

    def _publish_clock(self) -> None:
        assert self.clock_pub is not None
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(self.bag_time_ns(), 1_000_000_000)
        self.clock_pub.publish(msg)

    # -- publishing

    def _restart(self) -> None:
        self._iter = self.reader.messages(self.topics, start_ns=self.first_ns)
        self._next = next(self._iter, None)
        self._wall0_ns = time.monotonic_ns()

    def _ready(self) -> bool:
        """Whether to start: subscribers matched (if asked for, bounded by wait_timeout), delay passed."""
        cfg = self.config
        waited = time.monotonic() - self._waiting_since
        if self._matched_at is None:
            subscribed = all(p.get_subscription_count() > 0 for p in self.publishers_by_topic.values())
            if cfg.wait_for_subscribers and not subscribed:
                if waited < cfg.wait_timeout:
                    return False
                self.get_logger().warning(f"not every topic has a subscriber after {cfg.wait_timeout:g} s; starting")
            self._matched_at = waited
        return waited >= self._matched_at + cfg.delay

    def _on_tick(self) -> None:
        if self._finishing:
            return
        if not self._started:
            if not self._ready():
                return
            self._started = True
            self._restart()
            self.get_logger().info("publishing")
        now_ns = self.bag_time_ns()
        while self._next is not None and self._next.log_time_ns <= now_ns:
            m = self._next
            self.publishers_by_topic[m.topic].publish(m.data)
            self.count += 1
            self._next = next(self._iter, None) if self._iter is not None else None
        if self._next is None:
            self.loops += 1
            if self.config.loop and self.count:
                self._restart()
                return
            self._finish()

    def _finish(self) -> None:
        self._finishing = True
        self._tick.cancel()
        for pub in self.publishers_by_topic.values():
            pub.wait_for_all_acked(Duration(seconds=2.0))
        self.get_logger().info(f"replay finished: {self.count} messages published")
        self.done.set_result(self.count)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="replay",
        description="Republish a bag's messages with their recorded timing and QoS, and /clock from bag time.",
        epilog="ROS arguments (--ros-args ...) are passed to the node. See docs/bags.md.",
    )
    p.add_argument("bag", nargs="?", help="bag directory (or .mcap file)")
    p.add_argument("--rate", type=float, help="rate factor: bag seconds per wall second (default: 1)")
    p.add_argument("--start", dest="start_offset", type=float, help="start this many s after the bag's first message (default: 0)")
    p.add_argument("--loop", action="store_true", default=None, help="start over at the end")
    p.add_argument("--topics", nargs="+", help="replay only these topics")
    p.add_argument("--remap", nargs="+", metavar="FROM:=TO", help="publish topic FROM on TO")
    p.add_argument("--clock-rate", type=float, help="/clock rate [Hz], 0 = none (default: 100)")
    p.add_argument("--tick-period", type=float, help="publishing timer period [s] (default: 0.001)")
    p.add_argument("--wait-for-subscribers", action="store_true", default=None, help="start when every topic has a subscriber")
    p.add_argument("--wait-timeout", type=float, help="longest wait for subscribers [s] (default: 10)")
    p.add_argument("--delay", type=float, help="wait this many s before the first message (default: 0)")
    return p


def _overrides(args: argparse.Namespace) -> list[Parameter]:
    given = {k: getattr(args, k) for k in ("bag", "rate", "start_offset", "loop", "clock_rate", "tick_period", "wait_for_subscribers", "wait_timeout", "delay")}
    out = [Parameter(k, value=v) for k, v in given.items() if v is not None]
    for name in ("topics", "remap"):
        value = getattr(args, name)
        if value is not None:
            out.append(Parameter(name, Parameter.Type.STRING_ARRAY, list(value)))
    return out


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    opts = _parser().parse_args(argv)
    if opts.bag is not None and not Path(opts.bag).exists():
        print(f"replay: {opts.bag}: no such bag", file=sys.stderr)
        return 1
    rclpy.init(args=["replay", *ros_args])
    node = None
    try:
        try:
            node = ReplayNode(_overrides(opts))
        except BagError as exc:
            print(f"replay: {exc}", file=sys.stderr)
            return 1
        except SystemExit as exc:
            print(exc, file=sys.stderr)
            return 2
        try:
            rclpy.spin_until_future_complete(node, node.done)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
    finally:
        if node is not None:
            node.reader.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
