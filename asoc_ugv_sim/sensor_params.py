"""The simulator's wheel odometry sensor parameters (ROS side of :mod:`asoc_ugv_sim.sensors`).

Declared on the simulator node next to :class:`~asoc_ugv_sim.simulator_node.SimulatorConfig`
(read once at start-up, read-only); :meth:`WheelOdometryParams.sensor_config` hands them to
the ROS-free models. All zero (the defaults): ideal sensors, see :mod:`asoc_ugv_sim.sensors`
for why they are off by default.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .node_params import param
from .sensors import SensorConfig

__all__ = ["WheelOdometryParams"]


@dataclass(frozen=True)
class WheelOdometryParams:
    """Wheel odometry sensor parameters of the simulator node (see :mod:`asoc_ugv_sim.sensors`)."""

    encoder_counts_per_rev: int = param(
        0, "wheel encoder resolution: the wheel angle the odometry reads is a whole number of counts (0: ideal)",
        unit="counts/rev", lo=0, hi=2**30)
    wheel_radius_error: tuple[float, ...] = param(
        (), "relative radius error of each wheel (2n values, joint order): the odometry counts (1 + e) times the "
        "true rolling (empty: none, or drawn with wheel_radius_error_sd)", lo=-0.49, hi=0.49)
    wheel_radius_error_sd: float = param(
        0.0, "sd of a per-wheel relative radius error drawn (normal, clipped at 3 sd) from sensor_seed, if "
        "wheel_radius_error is empty", lo=0.0, hi=0.16)
    wheel_slip_noise: float = param(
        0.0, "slip noise on the wheel angle: a random walk of sd wheel_slip_noise |omega| sqrt(t)", unit="1/sqrt(s)",
        lo=0.0, hi=10.0)
    wheel_odom_rate: float = param(
        0.0, "rate of /wheel_odom samples, velocity averaged over the sample period (0: one per published state)",
        unit="Hz", lo=0.0, hi=100000.0)
    wheel_odom_latency: float = param(
        0.0, "delay from a /wheel_odom sample's measurement (its stamp) to its publication", unit="s", lo=0.0, hi=10.0)
    sensor_seed: int = param(0, "seed of the drawn radius errors and of the slip noise", lo=0, hi=2**31 - 1)

    def sensor_config(self) -> SensorConfig:
        """The ROS-free settings of :class:`~asoc_ugv_sim.sensors.OdometrySensor`."""
        return SensorConfig(**asdict(self))
