"""The controller's safety monitor, ROS-free: when to stop following the reference.

A controller that follows time blindly turns every disturbance into a runaway:
after a simulator reset, a pause of the controller process or a jump of the
state, the reference is metres from the vehicle and the law drives it there at
full torque. :class:`SafetyMonitor` is fed by the node each control tick and
returns the reason to abort (None: carry on); the node then hands the reason to
:meth:`~asoc_ugv_control.path_tracker.PathTracker.abort`, which ends the path in
the active stop (:class:`~asoc_ugv_control.stop.StopProfile`) from where the
vehicle is.

Rules (parameters of ``ControllerConfig``)
    * Control clock: a tick later than ``max_tick_gap`` [s] after the previous one
      (the process was paused, or the machine stalled) or earlier than it (the clock
      went backwards) aborts: ``control paused 1.02 s``, ``control clock went
      backwards 0.5 s``.
    * State stamp: a state stamped more than ``max_tick_gap`` after the previous
      valid state (also after a spell without a valid state) or before it aborts:
      ``state stamp jumped 1.00 s``, ``state stamp went backwards 0.2 s``.
    * Pose: a position farther from the previous one than the faster of the two
      measured speeds allows over the stamps' interval, plus ``pose_jump_margin``
      [m], aborts: ``pose jumped 2.3 m``.
    * Reset count: any change of ``simulator/resets`` (std_msgs/UInt32, latched;
      the first value seen is the baseline) aborts: ``simulator reset``. A change
      seen while there is no valid state is reported with the next valid one.
    * Tracking error (only while a path is tracked): a position error beyond
      ``max_tracking_error`` [m] (``math.inf``: none) aborts: ``tracking error 1.23 m
      > max_tracking_error 1 m``.
    * Non-finite output: a torque or reference that is not finite aborts (that
      tick's command is zero torque): ``non-finite torque`` / ``non-finite reference``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asoc_ugv_sim.model import all_finite

from .trajectory import Reference

__all__ = ["SafetyConfig", "SafetyMonitor", "non_finite_output"]


@dataclass(frozen=True)
class SafetyConfig:
    """The monitor's share of the controller's parameters."""

    max_tick_gap: float = 0.25  # [s] largest control tick interval and state stamp step
    pose_jump_margin: float = 0.1  # [m] position step allowed beyond speed * interval
    max_tracking_error: float = 1.0  # [m] math.inf: no bound


def _interval(backwards: str, jumped: str, dt: float, limit: float) -> str | None:
    """Why an interval ``dt`` [s] between two ticks or stamps is a discontinuity (< 0 or > ``limit``), or None."""
    if dt < 0.0:
        return f"{backwards} {-dt:.3f} s"
    if dt > limit:
        return f"{jumped} {dt:.2f} s"
    return None


class SafetyMonitor:
    """Discontinuity and error checks of the control loop; see the module docstring.

    Parameters
    ----------
    config : SafetyConfig
        The bounds.
    """

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self._last_tick_ns: int | None = None
        self._last_stamp_ns: int | None = None
        self._last_position: np.ndarray | None = None  # (2,) [m]
        self._last_speed = 0.0  # [m/s]
        self._resets: int | None = None  # the reset count last seen (None: none yet)
        self._held: str | None = None  # a reason found without a valid state, for the next valid tick

    def tick(self, now_ns: int) -> str | None:
        """Check the control clock at a tick at ``now_ns`` [ns] (every tick, with a state or not)."""
        last, self._last_tick_ns = self._last_tick_ns, now_ns
        if last is None:
            return None
        dt = (now_ns - last) * 1e-9  # [s]
        return _interval("control clock went backwards", "control paused", dt, self.config.max_tick_gap)

    def resets(self, count: int | None) -> str | None:
        """Check the simulator's reset count (None: none received yet)."""
        if count is None:
            return None
        last, self._resets = self._resets, count
        if last is not None and count != last:
            return "simulator reset"
        return None

    def observe(self, now_ns: int, stamp_ns: int | None, position: np.ndarray | None, speed: float = 0.0,
                resets: int | None = None) -> str | None:
        """Run the clock, stamp, pose and reset checks of one tick; return the first reason to abort.

        Parameters
        ----------
        now_ns : int
            [ns] the control time of the tick.
        stamp_ns : int or None
            [ns] the stamp of the valid state, or None: no valid state this tick (only the
            clock and the reset count are checked; a reason is kept for the next valid tick).
        position : ndarray (2,) or None
            Measured ``X, Y`` [m] (None with ``stamp_ns`` None).
        speed : float
            [m/s] measured speed ``|(Xdot, Ydot)|``.
        resets : int or None
            The latest ``simulator/resets`` count, None: none received.
        """
        why = self.tick(now_ns)
        why = self.resets(resets) or why
        if stamp_ns is None or position is None:
            self._held = self._held or why
            return None
        held, self._held = self._held, None
        return held or why or self._state(stamp_ns, position, speed)

    def tracking_error(self, position: np.ndarray, reference: Reference) -> str | None:
        """Check the position error bound while tracking: the reason if ``|X - X_d|`` [m] exceeds it."""
        bound = self.config.max_tracking_error
        error = math.hypot(position[0] - reference.position[0], position[1] - reference.position[1])
        if error > bound:  # NaN compares False: a non-finite reference is non_finite_output's
            return f"tracking error {error:.2f} m > max_tracking_error {bound:g} m"
        return None

    def _state(self, stamp_ns: int, position: np.ndarray, speed: float) -> str | None:
        last_stamp, last_pos, last_speed = self._last_stamp_ns, self._last_position, self._last_speed
        self._last_stamp_ns = stamp_ns
        self._last_position = np.array(position[:2], dtype=float)
        self._last_speed = speed
        if last_stamp is None or last_pos is None:
            return None
        ds = (stamp_ns - last_stamp) * 1e-9  # [s]
        why = _interval("state stamp went backwards", "state stamp jumped", ds, self.config.max_tick_gap)
        if why is not None:
            return why
        step = math.hypot(position[0] - last_pos[0], position[1] - last_pos[1])  # [m]
        if step > max(speed, last_speed) * ds + self.config.pose_jump_margin:
            return f"pose jumped {step:.2f} m"
        return None


def non_finite_output(tau: np.ndarray, reference: Reference) -> str | None:
    """Return the reason to abort if the torque or the reference of a tick is not finite, else None."""
    if not all_finite(reference.position, reference.velocity, reference.acceleration):
        return "non-finite reference"
    if not all_finite(tau):
        return "non-finite torque"
    return None
