"""Run a node's ``main`` with a runtime variant: the benchmarks' what-if experiments.

Not part of the nodes: this wraps them, unchanged, to measure what a change
would buy before anyone makes it. Usage (by ``bench_nodes.py --variant``)::

    python bench/_node_variant.py VARIANTS MODULE [--ros-args ...]

``VARIANTS`` is a comma-separated list of

* ``stock``: nothing changed;
* ``gc_freeze``: ``gc.freeze()`` just before spinning, so that the objects of
  the imports and of the node's construction (tens of thousands: numba, numpy,
  rclpy) are no longer traversed by every full garbage collection;
* ``events``: ``rclpy.spin`` replaced by rclpy's ``EventsExecutor`` driven by
  ``spin_once`` (its ``spin()`` busy-loops in these wheels, see
  ``bench_rclpy_floor.py``).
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

    def spin(node: Any, executor: Any = None) -> None:
        if "gc_freeze" in variants:
            gc.freeze()
        if "events" not in variants:
            original_spin(node, executor)
            return
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor()
        ex.add_node(node)
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)

    rclpy.spin = spin
    return int(module.main([target.rsplit(".", 1)[-1], *sys.argv[3:]]) or 0)


if __name__ == "__main__":
    sys.exit(main())
