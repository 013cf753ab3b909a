"""The FollowPath goal bookkeeping, ROS-free: which goal is active, how it ends, its feedback.

The controller serves Nav2's ``follow_path`` action (nav2_msgs/action/FollowPath).
:class:`GoalTracker` follows the goals through the
:class:`~asoc_ugv_control.path_tracker.PathTracker`'s outcomes (a goal's path
carries the goal's key as its tag) and says when a goal ends (:class:`Ending`);
the node only wires rclpy's ActionServer to it.

Rules (as Nav2's controller server)
    * One goal at a time: a new goal preempts the active one, which ends
      *aborted* with ``error_code`` NONE (Nav2's SimpleActionServer aborts the
      old goal with an empty result when it accepts the pending one); a path on
      ``/path`` that starts, or a velocity command, preempts it likewise.
    * A goal whose path is rejected ends at once with INVALID_PATH and the
      reason; the vehicle stops (Nav2 stops the robot when a goal fails).
    * Success: the tracker reports ``complete`` for the goal's path.
    * Cancel: the active stop; the goal ends *canceled* once the stop has brought
      the reference to rest (Nav2 cancels once its controller says it stopped).
    * Failure: the tracker aborts the path; the reason maps to an error code
      (:func:`error_code`, the table of docs/ros_interface.md).

Feedback: ``distance_to_goal`` [m], the path length from the pose closest to the
vehicle to the end (Nav2's: ``calculate_path_length`` from the closest pose; the
closest pose is searched ahead of the last one, within ``search_window`` [m] of
path length, so a path that passes a point twice is not cut short), and
``speed`` [m/s], the vehicle's measured speed, every ``feedback_period`` [s] of
control time.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .path_tracker import ABORTED, COMPLETE

__all__ = ["CancelTag", "Ending", "ErrorCode", "GoalTracker", "PathProgress", "error_code"]

FEEDBACK_PERIOD = 0.1  # [s] of control time between feedback messages (10 Hz)
PREEMPTED_BY_GOAL = "preempted by a new goal"
PREEMPTED_BY_PATH = "preempted by a path on the path topic"
PREEMPTED_BY_VELOCITY = "preempted by a velocity command"
EMPTY_PATH = "path is empty"


class ErrorCode(enum.IntEnum):
    """The result codes of nav2_msgs/action/FollowPath (Jazzy), by name."""

    NONE = 0
    UNKNOWN = 100
    INVALID_CONTROLLER = 101
    TF_ERROR = 102
    INVALID_PATH = 103
    PATIENCE_EXCEEDED = 104
    FAILED_TO_MAKE_PROGRESS = 105
    NO_VALID_CONTROL = 106
    CONTROLLER_TIMED_OUT = 107


# Abort reasons (asoc_ugv_control.safety, path_tracker) by their first words, and their codes.
_CODES = (
    ("no progress", ErrorCode.FAILED_TO_MAKE_PROGRESS),
    ("no valid state", ErrorCode.NO_VALID_CONTROL),
    ("non-finite", ErrorCode.NO_VALID_CONTROL),
    ("tracking error", ErrorCode.NO_VALID_CONTROL),
    ("control paused", ErrorCode.CONTROLLER_TIMED_OUT),
    ("control clock went backwards", ErrorCode.CONTROLLER_TIMED_OUT),
)


def error_code(why: str) -> ErrorCode:
    """The FollowPath error code of an abort reason (``why`` without ``aborted: ``); UNKNOWN if unlisted.

    The state's discontinuities (a stamp or pose jump, a simulator reset) are UNKNOWN:
    the world changed under the controller, no control failed.
    """
    for prefix, code in _CODES:
        if why.startswith(prefix):
            return code
    return ErrorCode.UNKNOWN


@dataclass(frozen=True)
class Ending:
    """A goal ends: its ``state`` (the goal handle's terminal call) and its result."""

    key: Any
    state: Literal["succeeded", "aborted", "canceled"]
    error_code: int
    error_msg: str


@dataclass(frozen=True)
class CancelTag:
    """The tag of the empty path (the active stop) that cancels goal ``key``."""

    key: Any


class PathProgress:
    """Distance left along a path, from the pose closest to the vehicle (searched ahead only).

    Parameters
    ----------
    xy : ndarray (N, 2)
        The path's positions [m].
    search_window : float
        [m] path length ahead of the last closest pose searched each time.
    """

    def __init__(self, xy: np.ndarray, search_window: float = 2.0) -> None:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        self._xy = xy
        seg = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        self._s = np.concatenate(([0.0], np.cumsum(seg)))  # [m] arc length at each pose
        self._window = search_window
        self._i = 0

    @property
    def length(self) -> float:
        """[m] the path's length."""
        return float(self._s[-1]) if len(self._s) else 0.0

    def distance_to_goal(self, position: np.ndarray) -> float:
        """[m] the path length from the closest pose to ``position`` (X, Y) to the end; the search moves on."""
        if len(self._xy) == 0:
            return 0.0
        hi = int(np.searchsorted(self._s, self._s[self._i] + self._window, side="right"))
        d = np.hypot(self._xy[self._i:hi, 0] - position[0], self._xy[self._i:hi, 1] - position[1])
        self._i += int(np.argmin(d))
        return float(self._s[-1] - self._s[self._i])


class GoalTracker:
    """Which FollowPath goal is active and when it ends; see the module docstring."""

    def __init__(self, feedback_period: float = FEEDBACK_PERIOD) -> None:
        self.feedback_period = feedback_period  # [s]
        self._active: Any = None
        self._progress: PathProgress | None = None
        self._canceling = False  # a cancel was accepted for the active goal
        self._stopping = False  # ... and its stop has begun
        self._last_feedback_ns: int | None = None

    @property
    def active(self) -> Any:
        """The key of the active goal, or None."""
        return self._active

    @property
    def canceling(self) -> bool:
        """Whether the active goal is being canceled."""
        return self._canceling

    def accept(self, key: Any, xy: np.ndarray) -> list[Ending]:
        """A new goal ``key`` with its path's positions ``xy`` (N, 2) [m]: it preempts the active one.

        An empty path ends the new goal at once (INVALID_PATH, as Nav2: "path is empty");
        the caller stops the vehicle.
        """
        out = self._end_active(PREEMPTED_BY_GOAL)
        self._active = key
        self._progress = PathProgress(xy)
        self._last_feedback_ns = None
        if len(xy) == 0:
            out += self._end("aborted", ErrorCode.INVALID_PATH, EMPTY_PATH)
        return out

    def cancel(self, key: Any) -> bool:
        """A cancel request for ``key``: whether it is accepted (the active goal, not already canceling)."""
        if key != self._active or self._canceling:
            return False
        self._canceling = True
        return True

    def preempt(self, why: str) -> list[Ending]:
        """Another input (``/path``, a velocity command) takes the vehicle: the active goal ends aborted."""
        return self._end_active(why)

    def observe(self, taken: list[tuple[Any, str | None]], ended: tuple[Any, str] | None,
                stopped: bool) -> tuple[list[Ending], bool]:
        """One tracker output: the goals that end, and whether the vehicle must stop (a goal's path rejected).

        Parameters
        ----------
        taken, ended
            :attr:`~asoc_ugv_control.path_tracker.Output.taken` and ``.ended``.
        stopped
            Whether the tracker's active stop has come to rest (:meth:`PathTracker.stopped`).
        """
        out: list[Ending] = []
        stop = False
        for tag, why in taken:
            if self._active is None:
                break
            if tag == self._active and why is not None:
                out += self._end("aborted", ErrorCode.INVALID_PATH, why)
                stop = True
            elif tag == CancelTag(self._active):
                self._stopping = True
            elif tag is None and why is None:  # a /path path started
                out += self._end_active(PREEMPTED_BY_PATH)
        if self._active is not None and ended is not None and ended[0] == self._active:
            if ended[1] == COMPLETE:
                out += self._end("succeeded", ErrorCode.NONE, "")
            else:
                why = ended[1].removeprefix(ABORTED)
                out += self._end("aborted", error_code(why), why)
        if self._stopping and stopped:
            out += self._end("canceled", ErrorCode.NONE, "")
        return out, stop

    def feedback(self, now_ns: int, position: np.ndarray, speed: float) -> tuple[float, float] | None:
        """``(distance_to_goal [m], speed [m/s])`` if feedback is due at ``now_ns`` [ns], else None."""
        if self._active is None or self._progress is None:
            return None
        last = self._last_feedback_ns
        if last is not None and now_ns - last < self.feedback_period * 1e9:
            return None
        self._last_feedback_ns = now_ns
        return self._progress.distance_to_goal(position), float(speed)

    def shutdown(self) -> list[Ending]:
        """The node ends: the active goal ends aborted (UNKNOWN)."""
        return self._end("aborted", ErrorCode.UNKNOWN, "controller shutting down") if self._active else []

    def _end_active(self, why: str) -> list[Ending]:
        if self._active is None:
            return []
        if self._canceling:  # the cancel was asked for: that is how it ends
            return self._end("canceled", ErrorCode.NONE, "")
        return self._end("aborted", ErrorCode.NONE, why)

    def _end(self, state: Literal["succeeded", "aborted", "canceled"], code: int, msg: str) -> list[Ending]:
        ending = Ending(self._active, state, int(code), msg)
        self._active = None
        self._progress = None
        self._canceling = self._stopping = False
        return [ending]
