"""Run the simulator or controller node's ``main`` patched from outside: where a lock-step period goes.

Not part of the nodes: this wraps them, unchanged in their files (``bench_nodes.py --variant
timeline`` etc.). Usage::

    python bench/_whatif.py MODES OUT_DIR MODULE PROGRAM [ARGS ...]

``MODES``, comma-joined:

* ``timeline``: timestamps at the points of the lock-step round trip, saved to
  ``OUT_DIR/PROGRAM.npy`` (an (N, 2) int64 array of ``time.perf_counter_ns()``, one clock
  for every process of the machine, and a code) when the node exits. The codes
  (:data:`MARKS`), in the order of one period: simulator: a command arrives (10); the state
  topics are about to go out (11); both are out (12); controller: ``/joint_states`` taken
  (20); ``/odom`` taken (21); the control step begins (22); the command is out (23).
  :func:`breakdown` turns the two nodes' marks into the median duration of each leg.
* ``null``: the node's own work per lock-step period removed, its messages kept, once it
  has run 50 periods normally (the path is being tracked): the simulator answers each
  command at once with the same prefilled ``/joint_states`` and ``/odom`` (a new stamp) and
  ``/clock``, no check and no physics; the controller answers each ``/odom`` at once with a
  zero command and ignores ``/joint_states``. What the loop would do if that node's work cost
  nothing: the loop's ceiling set by the other node and the messages.
"""

from __future__ import annotations

import atexit
import functools
import importlib
import itertools
import sys
import time
from typing import Any

import numpy as np

MARKS = {10: "command arrives", 11: "state topics go out", 12: "state topics out", 20: "/joint_states taken",
         21: "/odom taken", 22: "control step begins", 23: "command out"}
_ORDER = tuple(MARKS)  # one period; the next 10 closes it
LEGS = (
    "simulator: command check, physics, state messages",
    "simulator: publish /joint_states and /odom",
    "DDS: /odom out to /joint_states taken",
    "controller: /joint_states handled, /odom taken",
    "controller: /odom handled until the control step",
    "controller: control step until the command is out",
    "DDS: command out to command taken",
)

_buf = np.zeros((0, 2), dtype=np.int64)  # the marks (mode timeline: room for 10^6, about 70 s of lock-step)
_count = [0]


def mark(code: int) -> None:
    """Record ``code`` now (silently nothing once the buffer is full)."""
    i = _count[0]
    if i < len(_buf):
        _buf[i, 0] = time.perf_counter_ns()
        _buf[i, 1] = code
        _count[0] = i + 1


def _before(cls: Any, name: str, code: int) -> None:
    original = getattr(cls, name)

    @functools.wraps(original)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        mark(code)
        return original(*args, **kwargs)

    setattr(cls, name, wrapped)


def _after(cls: Any, name: str, code: int) -> None:
    original = getattr(cls, name)

    @functools.wraps(original)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        out = original(*args, **kwargs)
        mark(code)
        return out

    setattr(cls, name, wrapped)


def _instrument_simulator() -> None:
    from asoc_ugv_sim import simulator_node, vehicle_output

    _before(simulator_node.SimulatorNode, "_on_command", 10)
    init = vehicle_output.VehicleOutput.__init__

    @functools.wraps(init)
    def patched_init(self: Any, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        joints, odom = self.pub_joints.publish, self.pub_odom.publish

        def publish_joints(msg: Any) -> None:
            mark(11)
            joints(msg)

        def publish_odom(msg: Any) -> None:
            odom(msg)
            mark(12)

        self.pub_joints.publish, self.pub_odom.publish = publish_joints, publish_odom

    vehicle_output.VehicleOutput.__init__ = patched_init


def _instrument_controller() -> None:
    from asoc_ugv_control import controller_node

    cls = controller_node.ControllerNode
    _before(cls, "_on_joints", 20)
    _before(cls, "_on_odom", 21)
    _before(cls, "_control", 22)
    _after(cls, "_publish_torque", 23)


def breakdown(*arrays: np.ndarray, skip: float = 0.1) -> tuple[int, list[float], float]:
    """(periods, median of each of :data:`LEGS` [us], median period [us]) from the nodes' marks.

    A period is the marks 10, 11, ..., 23 in this order and the next 10; periods with other
    marks in between (a republished state, a timer tick) are left out, as is the first
    ``skip`` fraction (the start).
    """
    marks = np.concatenate(arrays)
    marks = marks[np.argsort(marks[:, 0], kind="stable")]
    t, code = marks[:, 0], marks[:, 1]
    rows = []
    starts = np.flatnonzero(code == 10)
    for a, b in itertools.pairwise(starts):
        if b - a == len(_ORDER) and tuple(code[a:b]) == _ORDER:
            rows.append(t[a : b + 1])
    if not rows:
        return 0, [], float("nan")
    r = np.array(rows[int(skip * len(rows)):], dtype=float) / 1e3
    return len(r), list(np.median(np.diff(r, axis=1), axis=0)), float(np.median(r[:, -1] - r[:, 0]))


def _null_simulator() -> None:
    from asoc_ugv_sim import simulator_node

    cls = simulator_node.SimulatorNode
    original = cls._on_command

    @functools.wraps(original)
    def on_command(self: Any, index: int, msg: Any) -> None:
        fleet = self.fleet
        if not (self._lockstep and fleet.periods > 50):
            original(self, index, msg)
            return
        if not hasattr(self, "_null_state"):
            self._null_state = (fleet.slots[0].joint_values().copy(), np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
        fleet.k += fleet.substeps
        fleet.periods += 1
        joints, odom = self._null_state
        stamp = self._stamp_ns()
        out = self.outputs[0]
        out.pub_joints.publish(out._joints.fill(stamp, joints))
        out.pub_odom.publish(out._odom.fill(stamp, odom))
        self._publish_clock()

    cls._on_command = on_command


def _null_controller() -> None:
    from asoc_ugv_control import controller_node

    cls = controller_node.ControllerNode
    on_odom, on_joints = cls._on_odom, cls._on_joints

    def null(self: Any) -> bool:
        return self.config.lockstep and self.tracker.active and self._stats.ticks > 50

    @functools.wraps(on_odom)
    def patched_odom(self: Any, data: bytes) -> None:
        if null(self):
            self._pub_cmd.publish(self._cmd_msg.fill(0, self._zero))
        else:
            on_odom(self, data)

    @functools.wraps(on_joints)
    def patched_joints(self: Any, data: bytes) -> None:
        if not null(self):
            on_joints(self, data)

    cls._on_odom, cls._on_joints = patched_odom, patched_joints


MODES = ("timeline", "null")


def main() -> int:
    modes, out_dir, target, program, *rest = sys.argv[1:]
    unknown = set(modes.split(",")) - set(MODES)
    if unknown:
        print(f"_whatif: unknown mode(s) {sorted(unknown)}; known: {MODES}", file=sys.stderr)
        return 2
    module = importlib.import_module(target)
    simulator = target.endswith("simulator_node")
    if "timeline" in modes.split(","):
        global _buf  # noqa: PLW0603  (allocated only when marking)
        _buf = np.zeros((1_000_000, 2), dtype=np.int64)
        (_instrument_simulator if simulator else _instrument_controller)()
        atexit.register(lambda: np.save(f"{out_dir}/{program}.npy", _buf[: _count[0]]))
    if "null" in modes.split(","):
        (_null_simulator if simulator else _null_controller)()
    return int(module.main([program, *rest]) or 0)


if __name__ == "__main__":
    sys.exit(main())
