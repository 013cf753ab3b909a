"""``recorder``: record ROS topics to a rosbag2 bag with MCAP storage, without decoding them.

Usage::

    recorder -o run1                       # every topic, now and appearing later
    recorder -o run1 /odom /joint_states   # these topics only
    recorder -o run1 --compression lz4 --meta controller=inverse_dynamics
    recorder --recover run1                # after a crash: rewrite run1 as a complete bag

Subscriptions are raw (the CDR bytes go to the bag as received); the ROS graph is polled
every ``discovery_period`` [s] so that topics that appear later are recorded too. Each
message is stored with its receive time (the middleware's reception timestamp) as log time
and its source timestamp as publish time [ns]. The offered QoS of each topic's publishers
is stored with the topic. The bag is written in chunks; the chunk in progress is written
out every ``flush_period`` [s], which bounds what a SIGKILL loses (see docs/bags.md).
SIGINT and SIGTERM close the bag cleanly. Options map to the node's ROS parameters of the
same name (``--ros-args -p name:=value`` works too).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib
import os
import re
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import rclpy
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from .bag import BagError, BagWriteError, BagWriter, UnknownMessageTypeError, recover_bag
from .bag.metadata import message_definition
from .node_params import ParameterError, config_help, declare_config, node_parser, param, parameter_overrides
from .node_runtime import run_node, split_ros_args

__all__ = ["RecorderConfig", "RecorderNode", "main", "to_bag_qos"]

_COMPRESSIONS = ("none", "lz4", "zstd")
_DRAIN_MAX = 1000  # most messages taken from one subscription per write batch
_GATHER_PERIOD = 0.002  # [s] pause of the take thread after it took messages


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's ROS parameters (``--ros-args -p name:=value``; the command-line options set them too)."""

    output: str = param("", "bag directory to create (must not exist); '' = asoc_ugv_<UTC time>")
    topics: tuple[str, ...] = param((), "topics to record (absolute names); empty = all")
    exclude: str = param("", "regular expression of topics not to record")
    include_hidden: bool = param(False, "also record hidden topics (a name part starting with _)")
    compression: str = param("zstd", "MCAP chunk compression", choices=_COMPRESSIONS)
    chunk_size: int = param(256 * 1024, "chunk size (uncompressed)", unit="bytes", lo=1024, hi=64 * 2**20)
    flush_period: float = param(0.5, "period of writing out the chunk in progress (bounds SIGKILL loss)", unit="s",
                                lo=0.01, hi=60.0)
    discovery_period: float = param(0.5, "period of polling the ROS graph for new topics", unit="s", lo=0.05, hi=60.0)
    queue_depth: int = param(1000, "subscription queue depth", unit="messages", lo=1, hi=100_000)
    metadata: tuple[str, ...] = param((), "KEY=VALUE pairs stored in the bag's custom_data")
    status_period: float = param(5.0, "period of the progress log line; 0 = never", unit="s", lo=0.0, hi=3600.0)

    def __post_init__(self) -> None:
        for t in self.topics:
            if not t.startswith("/"):
                raise ParameterError(f"topics: topic names must be absolute (start with '/'), got {t!r}")
        try:
            re.compile(self.exclude)
        except re.error as exc:
            raise ParameterError(f"exclude: not a regular expression: {exc}") from None
        self.custom_data()  # KEY=VALUE entries

    def custom_data(self) -> dict[str, str]:
        """Return the ``metadata`` entries as a mapping (a later KEY wins)."""
        out = {}
        for item in self.metadata:
            key, sep, value = item.partition("=")
            if not sep or not key:
                raise ParameterError(f"metadata: entries are KEY=VALUE, got {item!r}")
            out[key] = value
        return out


def _default_output() -> str:
    return "asoc_ugv_" + datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")


def _import_message_class(msgtype: str) -> Any:
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _hidden(topic: str) -> bool:
    return any(part.startswith("_") for part in topic.split("/"))


def to_bag_qos(q: QoSProfile) -> Qos:
    """Rclpy QoS profile (as the ROS graph reports it) -> rosbags ``Qos`` (as the bag stores it)."""

    def t(d: Any) -> QosTime:
        return QosTime(*divmod(int(d.nanoseconds), 1_000_000_000))

    def enum(cls: Any, value: Any) -> Any:
        try:
            return cls(int(value))
        except ValueError:
            return cls.UNKNOWN

    return Qos(
        enum(QosHistory, q.history),
        int(q.depth),
        enum(QosReliability, q.reliability),
        enum(QosDurability, q.durability),
        t(q.deadline),
        t(q.lifespan),
        enum(QosLiveliness, q.liveliness),
        t(q.liveliness_lease_duration),
        bool(q.avoid_ros_namespace_conventions),
    )


class RecorderNode(Node):
    """Records topics raw into a :class:`~asoc_ugv_sim.bag.BagWriter`."""

    def __init__(self, overrides: list[Parameter] | None = None, **kwargs: Any) -> None:
        super().__init__("recorder", parameter_overrides=overrides or [], **kwargs)
        cfg = declare_config(self, RecorderConfig)
        if not cfg.output:
            cfg = dataclasses.replace(cfg, output=_default_output())
        self.config = cfg
        self.started_ns = time.time_ns()
        custom = {
            "asoc_ugv.recorder.started_ns": str(self.started_ns),
            "asoc_ugv.recorder.topics": ",".join(cfg.topics) or "(all)",
            "asoc_ugv.recorder.exclude": cfg.exclude,
            "asoc_ugv.recorder.compression": cfg.compression,
            "asoc_ugv.recorder.chunk_size": str(cfg.chunk_size),
            "asoc_ugv.recorder.flush_period_s": repr(cfg.flush_period),
            "asoc_ugv.recorder.discovery_period_s": repr(cfg.discovery_period),
            "asoc_ugv.recorder.queue_depth": str(cfg.queue_depth),
            "asoc_ugv.host": socket.gethostname(),
            "asoc_ugv.ros_distro": os.environ.get("ROS_DISTRO", "jazzy"),
            "asoc_ugv.rmw_implementation": os.environ.get("RMW_IMPLEMENTATION", ""),
            "asoc_ugv.ros_domain_id": os.environ.get("ROS_DOMAIN_ID", "0"),
            **cfg.custom_data(),
        }
        self.writer = BagWriter(
            cfg.output,
            compression=cfg.compression,  # type: ignore[arg-type]
            chunk_size=cfg.chunk_size,
            custom_data=custom,
        )
        self.writer.open()  # raises BagExistsError: the bag is never overwritten
        self._exclude = re.compile(cfg.exclude) if cfg.exclude else None
        self._subs: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self._received = 0
        self._last_status = (time.monotonic(), 0)
        self._lock = threading.Lock()  # the writer: the take thread writes, the timers flush
        self.write_error: BagWriteError | None = None  # the bag could not be written: stop, exit 1
        self._taker = _TakeThread(self.context, self.writer, self._lock, self.get_logger(), self._fail)
        self._taker.start()
        self._discover()
        self.create_timer(cfg.discovery_period, self._discover)
        self.create_timer(cfg.flush_period, self._flush)
        if cfg.status_period > 0:
            self.create_timer(cfg.status_period, self._status)
        self.get_logger().info(
            f"recording to {self.writer.path} ({cfg.compression}, flush every {cfg.flush_period} s); "
            f"topics: {', '.join(cfg.topics) or 'all'}",
        )

    # -- discovery

    def _wanted(self, topic: str) -> bool:
        cfg = self.config
        if cfg.topics:
            return topic in cfg.topics
        if not cfg.include_hidden and _hidden(topic):
            return False
        return not (self._exclude and self._exclude.search(topic))

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._skipped or not self._wanted(topic):
                continue
            if len(types) != 1:
                self.get_logger().warning(f"not recording {topic}: several types {types}")
                self._skipped.add(topic)
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: the offered QoS is not known yet
            self._subscribe(topic, types[0], publishers)

    def _subscribe(self, topic: str, msgtype: str, publishers: list[Any]) -> None:
        try:
            msg_class = _import_message_class(msgtype)
            msgdef, store_hash = message_definition(msgtype)
        except (ImportError, AttributeError, ValueError, UnknownMessageTypeError) as exc:
            self.get_logger().warning(f"not recording {topic}: type {msgtype} unavailable ({exc})")
            self._skipped.add(topic)
            return
        offered = [to_bag_qos(p.qos_profile) for p in publishers]
        hashes = {str(p.topic_type_hash) for p in publishers}
        type_hash = hashes.pop() if len(hashes) == 1 else store_hash
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
        latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.config.queue_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        with self._lock:
            self.writer.add_topic(topic, msgtype, qos=offered, msgdef=msgdef, type_hash=type_hash)
        sub = self.create_subscription(msg_class, topic, _unused_callback, qos, raw=True)
        # Taken by the take thread, not by the executor: hide it (and its QoS event handlers,
        # which would keep the executor's wait returning) from the executor's wait set.
        self._subscriptions.remove(sub)
        for handler in sub.event_handlers:
            self.remove_waitable(handler)
        self._subs[topic] = sub
        self._taker.add(topic, sub, msg_class)
        self.get_logger().info(
            f"recording {topic} [{msgtype}] ({'reliable' if reliable else 'best effort'}"
            f"{', transient local' if latched else ''}; {len(publishers)} publisher(s))",
        )

    # -- timers

    def _flush(self) -> None:
        try:
            with self._lock:
                if self.writer.is_open:
                    self.writer.flush()
        except BagWriteError as exc:
            self._fail(exc)

    def _fail(self, exc: BagWriteError) -> None:
        """Stop recording, exit 1: the bag cannot be written (disk full, file too large).

        Called from the executor or the take thread. Shutting the context down ends the
        spin; :meth:`on_shutdown` then closes what can be closed and reports the error.
        """
        if self.write_error is not None:
            return
        self.write_error = exc
        self.get_logger().error(f"recording stopped: {exc}")
        rclpy.try_shutdown(context=self.context)

    def _status(self) -> None:
        now = time.monotonic()
        self._received = self._taker.received
        t0, n0 = self._last_status
        rate = (self._received - n0) / max(now - t0, 1e-9)
        self._last_status = (now, self._received)
        self.get_logger().info(
            f"{self._received} messages on {len(self._subs)} topics ({rate:.0f} msg/s, "
            f"{self.writer.bytes_written / 1e6:.1f} MB)",
        )

    def on_shutdown(self) -> None:
        """Close the bag once the spin ended (:func:`~asoc_ugv_sim.node_runtime.run_node` calls it).

        Raises
        ------
        BagWriteError
            The bag could not be written (while recording or now); ``main`` exits with code 1.
        """
        try:
            self.close()
        except BagWriteError as exc:
            self.write_error = self.write_error or exc
        if self.write_error is not None:
            raise self.write_error

    def close(self) -> None:
        """Close the bag (summary, footer, metadata.yaml); safe to call twice."""
        if not self.writer.is_open:
            return
        self._taker.stop()
        self._received = self._taker.received
        for sub in list(self._subs.values()):
            self._subscriptions.append(sub)  # hidden from the executor; the node destroys it
            for handler in sub.event_handlers:
                self.add_waitable(handler)
            self.destroy_subscription(sub)
        self._subs.clear()
        self.writer.close()
        missing = [t for t in self.config.topics if t not in self.writer.topics]
        if missing:
            _say(f"warning: topics never seen: {', '.join(missing)}")
        counts = ", ".join(f"{t} {i.message_count}" for t, i in self.writer.topics.items())
        _say(f"bag closed: {self.writer.path}, {self.writer.message_count} messages ({counts})")


def _unused_callback(data: bytes) -> None:  # the take thread takes the messages, not the executor
    msg = "recorder: a subscription was handed to the executor"
    raise AssertionError(msg)


class _TakeThread:
    """Takes the raw messages of every recorded subscription and writes them to the bag.

    Why not the executor: rclpy's ``SingleThreadedExecutor`` spends 0.1-0.3 ms of Python per
    message (it rebuilds its wait set from every entity of the node on every wake-up), and the
    ``EventsExecutor`` of these wheels rejects callbacks that take the message info (the bag
    needs its reception and source timestamps and sequence number). This thread waits on a wait
    set of the subscriptions only (the GIL is released while it waits), takes every message
    queued on a ready subscription (with its info) and writes the batch under the writer's lock.
    The executor keeps the timers (discovery, flush, status) and the node's services.
    """

    def __init__(self, context: Any, writer: BagWriter, lock: threading.Lock, logger: Any,
                 on_write_error: Any) -> None:
        self._on_write_error = on_write_error
        self._context = context
        self._writer = writer
        self._lock = lock
        self._logger = logger
        self._entries: tuple[tuple[str, Any, Any], ...] = ()
        self._wake = GuardCondition(None, None, context=context)
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="recorder-take", daemon=True)
        self.received = 0

    def start(self) -> None:
        self._thread.start()

    def add(self, topic: str, sub: Any, msg_class: Any) -> None:
        """Record ``sub`` (a raw subscription on ``topic``) from now on."""
        self._entries = (*self._entries, (topic, sub, msg_class))
        self._wake.trigger()

    def stop(self) -> None:
        """Take what is queued, then end the thread (safe to call twice)."""
        self._stopping = True
        self._wake.trigger()
        self._thread.join(timeout=10.0)

    def _run(self) -> None:
        try:
            self._loop()
        except BagWriteError as exc:
            self._on_write_error(exc)
        except Exception as exc:  # noqa: BLE001  (rcl errors once the context is shut down)
            if not self._stopping and self._context.ok():
                self._logger.error(f"take thread failed: {type(exc).__name__}: {exc}")

    def _loop(self) -> None:
        entries: tuple[tuple[str, Any, Any], ...] = ()
        wait_set = None
        while True:
            stopping = self._stopping
            if entries is not self._entries or wait_set is None:
                entries = self._entries
                wait_set = _rclpy.WaitSet(len(entries), 1, 0, 0, 0, 0, self._context.handle)
            wait_set.clear_entities()
            for _, sub, _ in entries:
                wait_set.add_subscription(sub.handle)
            wait_set.add_guard_condition(self._wake.handle)
            wait_set.wait(0 if stopping else 100_000_000)  # [ns]
            ready = wait_set.get_ready_entities("subscription")
            taken = 0
            for topic, sub, msg_class in entries:
                if stopping or sub.handle.pointer in ready:
                    taken += self._drain(topic, sub.handle, msg_class)
            if stopping:
                return
            if taken:
                # Let messages gather: one wake-up per message costs more than the message
                # (the queue, queue_depth deep, holds what arrives meanwhile).
                time.sleep(_GATHER_PERIOD)

    def _drain(self, topic: str, handle: Any, msg_class: Any) -> int:
        """Take and write what is queued on one subscription; returns how many messages."""
        now_ns = time.time_ns
        count = 0
        while True:
            batch = []
            for _ in range(_DRAIN_MAX):
                taken = handle.take_message(msg_class, True)
                if taken is None:
                    break
                batch.append(taken)
            if not batch:
                return count
            write = self._writer.write
            with self._lock:
                if not self._writer.is_open:
                    return count
                for data, info in batch:
                    received = info.get("received_timestamp") or now_ns()
                    write(topic, received, data, info.get("source_timestamp") or received,
                          info.get("publication_sequence_number") or 0)
            self.received += len(batch)
            count += len(batch)
            if len(batch) < _DRAIN_MAX or self._stopping:
                return count


def _say(text: str) -> None:
    # Used after spin, when a signal may have shut the context down, and /rosout with it.
    print(f"[recorder] {text}", file=sys.stderr, flush=True)


def _parser() -> argparse.ArgumentParser:
    p = node_parser("recorder", "Record ROS topics to a rosbag2 bag (metadata.yaml v9 + MCAP), raw, with their QoS.",
                    f"parameters (the options set them; --ros-args -p name:=value too):\n{config_help(RecorderConfig)}",
                    see="docs/bags.md")
    d = RecorderConfig()  # the defaults, shown in the help
    p.add_argument("topics", nargs="*", help="topics to record (default: all, including ones that appear later)")
    p.add_argument("-o", "--output",
                   help="bag directory to create; refused if it exists (default: asoc_ugv_<UTC time>)")
    p.add_argument("--compression", choices=_COMPRESSIONS, help=f"MCAP chunk compression (default: {d.compression})")
    p.add_argument("--chunk-size", type=int, help=f"chunk size [bytes] (default: {d.chunk_size})")
    p.add_argument("--flush-period", type=float,
                   help=f"write out the chunk in progress every this many s (default: {d.flush_period:g})")
    p.add_argument("--discovery-period", type=float,
                   help=f"poll the ROS graph for new topics every this many s (default: {d.discovery_period:g})")
    p.add_argument("--exclude", help="regular expression of topics not to record")
    p.add_argument("--include-hidden", action="store_true", default=None, help="also record hidden topics")
    p.add_argument("--queue-depth", type=int, help=f"subscription queue depth (default: {d.queue_depth})")
    p.add_argument("--meta", action="append", metavar="KEY=VALUE",
                   help="store KEY=VALUE in the bag's metadata (repeatable)")
    p.add_argument("--status-period", type=float,
                   help=f"progress log period [s], 0 = never (default: {d.status_period:g})")
    p.add_argument("--recover", metavar="BAG", type=Path,
                   help="do not record: rewrite a bag left by a killed recorder as a complete bag")
    return p


def _overrides(args: argparse.Namespace) -> list[Parameter]:
    """Turn the command-line options into parameter overrides (an option not given leaves its parameter alone)."""
    return parameter_overrides({
        "output": args.output,
        "topics": args.topics or None,
        "compression": args.compression,
        "chunk_size": args.chunk_size,
        "flush_period": args.flush_period,
        "discovery_period": args.discovery_period,
        "exclude": args.exclude,
        "include_hidden": args.include_hidden,
        "queue_depth": args.queue_depth,
        "metadata": args.meta,
        "status_period": args.status_period,
    })


def _recover(path: Path) -> int:
    try:
        report = recover_bag(path)
    except BagError as exc:
        print(f"recorder: cannot recover {path}: {exc}", file=sys.stderr)
        return 1
    if not report.recovered:
        print(f"{path}: complete already ({report.message_count} messages), nothing to do")
        return 0
    why = f" ({report.truncation})" if report.truncation else " (damaged, with its footer)"
    print(f"{path}: recovered {report.message_count} messages{why}")
    for topic, n in report.topics.items():
        print(f"  {topic}: {n}")
    if report.damage:
        lost = report.dropped_messages
        print(f"  left out {len(report.damage)} damaged part(s)"
              + (f", {lost} messages lost" if lost is not None else ", message count unknown") + ":")
        for d in report.damage:
            print(f"    {d.describe(report.start_ns)}")
    if report.dropped_bytes:
        tail = f"dropped {report.dropped_bytes} bytes of an incomplete last record"
    else:
        tail = "no incomplete record at the end"
    print(f"  {tail}; original kept as {report.backup}")
    return 0


def main(args: list[str] | None = None) -> int:
    """Entry point (``args`` as ``sys.argv[1:]``: the options, then any ``--ros-args ...``).

    Exit codes: 0 the bag closed cleanly (SIGINT, SIGTERM); 1 a bag error (the output
    exists already or cannot be written, a failed write while recording); 2 a bad
    option or parameter.
    """
    argv, ros_args = split_ros_args(sys.argv[1:] if args is None else args)
    parser = _parser()
    opts = parser.parse_args(argv)
    if opts.recover is not None:
        return _recover(opts.recover)
    # With a file size limit (RLIMIT_FSIZE) the kernel would kill the process with SIGXFSZ;
    # ignored, the write fails with EFBIG and the recorder closes what it can and says why.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    factory = functools.partial(RecorderNode, _overrides(opts))
    # The single-threaded executor: the messages go through the take thread, not the executor,
    # and rclpy's EventsExecutor would see the subscriptions the recorder hides from it.
    return run_node("recorder", parser.format_help(), factory, ["recorder", *ros_args], errors={BagError: 1},
                    executor="single")


if __name__ == "__main__":
    sys.exit(main())
