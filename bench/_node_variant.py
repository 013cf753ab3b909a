"""Run a node's ``main`` with a runtime variant: the benchmarks' what-if experiments.

The nodes (simulator, controller, recorder) have since adopted both variants
(``node_runtime._spin`` spins the EventsExecutor and freezes the collector; they no longer
call ``rclpy.spin``), so for them ``gc_freeze`` and ``events`` change nothing: the variants
measure code that still spins with ``rclpy.spin`` (an older source tree). The lock-step
what-ifs of the current nodes are in ``_whatif.py``.

Not part of the nodes: this wraps them, unchanged, to measure what a change
would buy before anyone makes it. Usage (by ``bench_nodes.py --variant``)::

    python bench/_node_variant.py VARIANTS MODULE [--no-program-name] [ARGS ...]

``MODULE.main`` gets ``[program name, *ARGS]`` (the nodes' ``main(args)`` take
``sys.argv``), or only ``ARGS`` with ``--no-program-name`` (the recorder's ``main``
takes ``sys.argv[1:]``).

``VARIANTS`` is a comma-separated list of

* ``stock``: nothing changed;
* ``gc_freeze``: ``gc.freeze()`` just before spinning, so that the objects of
  the imports and of the node's construction (tens of thousands: numba, numpy,
  rclpy) are no longer traversed by every full garbage collection;
* ``events``: ``rclpy.spin`` / ``spin_until_future_complete`` replaced by rclpy's ``EventsExecutor`` driven by
  ``spin_once`` (its ``spin()`` busy-loops in these wheels, see
  ``bench_rclpy_floor.py``). It does not support guard conditions either: the node's
  are hidden from it, and the stop future is polled every 0.1 s.
"""

from __future__ import annotations

import gc
import importlib
import sys
from typing import Any

VARIANTS = ("stock", "gc_freeze", "events")


def main() -> int:
    variants = set(sys.argv[1].split(","))
    unknown = variants - set(VARIANTS)
    if unknown:
        print(f"_node_variant: unknown variant(s) {sorted(unknown)}; known: {VARIANTS}", file=sys.stderr)
        return 2
    target = sys.argv[2]
    module = importlib.import_module(target)
    import rclpy

    original_spin = rclpy.spin
    original_until = rclpy.spin_until_future_complete

    def prepare(node: Any) -> Any:
        """Apply the variants just before spinning; the events executor, or None for the stock path."""
        if "gc_freeze" in variants:
            gc.freeze()
            print(f"[_node_variant] {node.get_name()}: gc.freeze() ({gc.get_freeze_count()} objects)",
                  file=sys.stderr, flush=True)
        if "events" not in variants:
            return None
        from rclpy.experimental import EventsExecutor

        # The EventsExecutor refuses guard conditions ("Guard conditions not supported"): hide
        # run_node's wake-up guard from it (the guard stays valid, so the signal handler can still
        # trigger it); the loops below see the stop future within 0.1 s instead.
        hidden = list(node.guards)
        for guard in hidden:
            node._guards.remove(guard)
        ex = EventsExecutor()
        ex.add_node(node)
        print(f"[_node_variant] {node.get_name()}: spinning with the EventsExecutor", file=sys.stderr, flush=True)
        return ex

    def spin(node: Any, executor: Any = None) -> None:
        ex = prepare(node)
        if ex is None:
            original_spin(node, executor)
            return
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)

    def spin_until_future_complete(node: Any, future: Any, executor: Any = None, timeout_sec: Any = None) -> None:
        ex = prepare(node)
        if ex is None:
            original_until(node, future, executor, timeout_sec)
            return
        while rclpy.ok() and not future.done():
            ex.spin_once(timeout_sec=0.1)

    # The nodes' run_node calls one of these (rclpy.spin or rclpy.spin_until_future_complete).
    rclpy.spin = spin
    rclpy.spin_until_future_complete = spin_until_future_complete
    rest = sys.argv[3:]
    if rest[:1] == ["--no-program-name"]:
        return int(module.main(rest[1:]) or 0)
    return int(module.main([target.rsplit(".", 1)[-1], *rest]) or 0)


if __name__ == "__main__":
    sys.exit(main())
