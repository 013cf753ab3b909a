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
import dataclasses
import functools
import importlib
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosReliability
from rosgraph_msgs.msg import Clock

from .bag import BagEmptyError, BagError, BagReader
from .bag.integrity import describe_damage
from .bag.reader import BagMessage
from .interface import CLOCK_TOPIC
from .node_params import ParameterError, config_help, declare_config, node_parser, param, parameter_overrides
from .node_runtime import run_node, split_ros_args

__all__ = ["ReplayConfig", "ReplayNode", "main", "replay_qos"]



@dataclass(frozen=True)
class ReplayConfig:
    """The replay's ROS parameters (``--ros-args -p name:=value``; the command-line options set them too)."""

    bag: str = param("", "bag directory or .mcap file to replay")
    rate: float = param(1.0, "rate factor: bag seconds per wall second", unit="-", lo=0.01, hi=100.0)
    start_offset: float = param(0.0, "start this many s after the bag's first message", unit="s", lo=0.0)
    loop: bool = param(False, "start over at the end, forever")
    topics: tuple[str, ...] = param((), "topics to replay; empty = all")
    remap: tuple[str, ...] = param((), "/from:=/to topic renames")
    clock_rate: float = param(100.0, "rate of /clock with the bag time; 0 = no /clock", unit="Hz", lo=0.0, hi=1000.0)
    tick_period: float = param(0.001, "period of the publishing timer (timing resolution)", unit="s",
                               lo=0.0002, hi=0.1)
    wait_for_subscribers: bool = param(False, "start only when every topic has a subscriber (or wait_timeout passes)")
    wait_timeout: float = param(10.0, "longest wait for subscribers", unit="s", gt=0.0)
    delay: float = param(0.0, "wait before the first message (after any wait for subscribers)", unit="s", lo=0.0)
    skip_damaged: bool = param(False, "replay a damaged bag without its damaged chunks (else refuse it, exit 1)")

    def __post_init__(self) -> None:
        if not self.bag:
            raise ParameterError("bag: a bag path is required")
        self.renames()  # /from:=/to entries

    def renames(self) -> dict[str, str]:
        """Return the ``remap`` entries as a mapping: recorded topic -> published topic."""
        out = {}
        for item in self.remap:
            a, sep, b = item.partition(":=")
            if not sep or not a.startswith("/") or not b.startswith("/"):
                raise ParameterError(f"remap: entries are /from:=/to with absolute names, got {item!r}")
            out[a] = b
        return out


def replay_qos(profiles: Sequence[Qos]) -> QoSProfile:
    """Choose the publisher QoS of a topic from the offered profiles stored in the bag.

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

    def __init__(self, overrides: list[Parameter] | None = None, **kwargs: Any) -> None:
        super().__init__("replay", parameter_overrides=overrides or [], **kwargs)
        self.config = cfg = declare_config(self, ReplayConfig)
        if self.get_parameter("use_sim_time").value:
            raise ParameterError("use_sim_time: must be false (the replay is the clock source)")
        self.done: Future = Future()  # the end of the bag: run_node ends the run
        self.reader = BagReader(cfg.bag, skip_damaged=cfg.skip_damaged)
        self.reader.open()  # named BagErrors for missing, empty, truncated, damaged, non-MCAP bags
        try:
            if self.reader.damage:
                self.get_logger().warning(
                    f"skipping damage in {cfg.bag}: {describe_damage(self.reader.damage, self.reader.start_ns)}"
                )
            duration = self.reader.duration_s
            if cfg.start_offset > duration:
                raise ParameterError(
                    f"start_offset: {cfg.start_offset:g} s is past the end of {cfg.bag} ({duration:.3f} s long)"
                )
            self.topics = self._select_topics()
            self.publishers_by_topic = self._make_publishers()
            n = sum(self.reader.topics[t].message_count for t in self.topics)
            if n == 0:
                on = f" on {', '.join(self.topics)}" if self.topics else ""
                raise BagEmptyError(f"{cfg.bag}: no messages to replay{on}")
        except (ParameterError, BagError):
            self.reader.close()
            raise
        self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, 10) if cfg.clock_rate > 0 else None
        topics = self.topics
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
        self.get_logger().info(
            f"replaying {n} messages on {len(topics)} topics from {cfg.bag} "
            f"({self.reader.duration_s:.2f} s, rate {cfg.rate:g}, start +{cfg.start_offset:g} s"
            f"{', loop' if cfg.loop else ''})",
        )

    def _select_topics(self) -> list[str]:
        """List the topics to publish: those asked for (all in the bag by default), without the bag's /clock."""
        cfg = self.config
        topics = list(cfg.topics) or list(self.reader.topics)
        missing = [t for t in topics if t not in self.reader.topics]
        if missing:
            raise ParameterError(
                f"topics: not in {cfg.bag}: {', '.join(missing)} (bag has: {', '.join(self.reader.topics)})"
            )
        if cfg.clock_rate > 0 and CLOCK_TOPIC in topics:
            topics.remove(CLOCK_TOPIC)
            self.get_logger().warning("the bag's own /clock is not replayed: the replay publishes /clock from bag time")
        return topics

    def _make_publishers(self) -> dict[str, Any]:
        """Create one publisher per topic, on its new name, with the QoS its recorded publishers offered."""
        renames = self.config.renames()
        out = {}
        for topic in self.topics:
            info = self.reader.topics[topic]
            try:
                msg_class = _import_message_class(info.msgtype)
            except (ImportError, AttributeError, ValueError) as exc:
                msg = f"topics: cannot publish {topic}: type {info.msgtype} unavailable ({exc})"
                raise ParameterError(msg) from None
            out[topic] = self.create_publisher(msg_class, renames.get(topic, topic), replay_qos(info.qos))
        return out

    def on_shutdown(self) -> None:
        """Close the bag once the spin ended (:func:`~asoc_ugv_sim.node_runtime.run_node` calls it)."""
        self.reader.close()

    # -- time

    def bag_time_ns(self) -> int:
        """Return the current bag time [ns] (the first message's time before the start)."""
        if not self._started:
            return self.first_ns
        return self.first_ns + round((time.monotonic_ns() - self._wall0_ns) * self.config.rate)

    def _publish_clock(self) -> None:
        if self.clock_pub is None:  # pragma: no cover - the clock timer exists only with the publisher
            return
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
    p = node_parser("replay",
                    "Republish a bag's messages with their recorded timing and QoS, and /clock from bag time.",
                    f"parameters (the options set them; --ros-args -p name:=value too):\n{config_help(ReplayConfig)}",
                    see="docs/bags.md")
    d = {f.name: f.default for f in dataclasses.fields(ReplayConfig)}  # the defaults, shown in the help
    p.add_argument("bag", nargs="?", help="bag directory (or .mcap file)")
    p.add_argument("--rate", type=float, help=f"rate factor: bag seconds per wall second (default: {d['rate']:g})")
    p.add_argument("--start", dest="start_offset", type=float,
                   help=f"start this many s after the bag's first message (default: {d['start_offset']:g})")
    p.add_argument("--loop", action="store_true", default=None, help="start over at the end")
    p.add_argument("--topics", nargs="+", help="replay only these topics")
    p.add_argument("--remap", nargs="+", metavar="FROM:=TO", help="publish topic FROM on TO")
    p.add_argument("--clock-rate", type=float, help=f"/clock rate [Hz], 0 = none (default: {d['clock_rate']:g})")
    p.add_argument("--tick-period", type=float, help=f"publishing timer period [s] (default: {d['tick_period']:g})")
    p.add_argument("--wait-for-subscribers", action="store_true", default=None,
                   help="start when every topic has a subscriber")
    p.add_argument("--wait-timeout", type=float,
                   help=f"longest wait for subscribers [s] (default: {d['wait_timeout']:g})")
    p.add_argument("--delay", type=float, help=f"wait this many s before the first message (default: {d['delay']:g})")
    p.add_argument("--skip-damaged", action="store_true", default=None,
                   help="replay a damaged bag without its damaged chunks (default: refuse it, exit 1)")
    return p


def _overrides(args: argparse.Namespace) -> list[Parameter]:
    """Turn the command-line options into parameter overrides (an option not given leaves its parameter alone)."""
    names = ("bag", "rate", "start_offset", "loop", "topics", "remap", "clock_rate", "tick_period",
             "wait_for_subscribers", "wait_timeout", "delay", "skip_damaged")
    return parameter_overrides({name: getattr(args, name) for name in names})


def main(args: list[str] | None = None) -> int:
    """Entry point (``args`` as ``sys.argv[1:]``: the options, then any ``--ros-args ...``).

    Exit codes: 0 the bag was replayed (or SIGINT, SIGTERM); 1 the bag cannot be read (missing,
    empty, truncated, damaged without ``--skip-damaged``, not MCAP); 2 a bad option or parameter
    (a topic not in the bag, a start past its end too).
    """
    argv, ros_args = split_ros_args(sys.argv[1:] if args is None else args)
    parser = _parser()
    factory = functools.partial(ReplayNode, _overrides(parser.parse_args(argv)))
    # The single-threaded executor, as before: the tick timer's work is the publishing itself.
    return run_node("replay", parser.format_help(), factory, ["replay", *ros_args], errors={BagError: 1},
                    executor="single")


if __name__ == "__main__":
    sys.exit(main())
