"""asoc_ugv_control: trajectories, controllers (inverse dynamics, kinematic) and the control-side ROS tools.

The trajectory and controller code is ROS-free; only the ``*_node`` and CLI modules import rclpy.
"""

from __future__ import annotations

__all__: list[str] = []
