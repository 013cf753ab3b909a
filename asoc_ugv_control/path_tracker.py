"""The controller's path state machine, ROS-free: which reference to track, and its status.

:class:`PathTracker` takes decoded paths (poses ``(N, 3)``, stamps ``(N,)`` [s]
or NaN; an empty path means stop and hold; or the reason a path was rejected),
the measured pose each control tick (or why there is no valid state) and the
time ``now_ns`` [ns]. Each call returns an :class:`Output`: the
:class:`~asoc_ugv_control.trajectory.Reference` to track this tick (None: zero
torque), the status changes to publish in order, and the log lines
(:class:`Event`) the node emits. The node only converts messages and runs the
control law.

Outcomes (for the goal bookkeeping, :mod:`~asoc_ugv_control.goal_tracker`)
    A path may carry a ``tag`` (who sent it: an action goal; None for ``/path``).
    :attr:`Output.taken` lists the paths taken in a call, ``(tag, None)`` started
    (an empty path: its stop began) or ``(tag, why)`` rejected; :attr:`Output.ended`
    is ``(tag, outcome)`` when the tracked path ended: ``complete`` or ``aborted:
    <why>`` (a path aborted, not a hold). :meth:`PathTracker.release` hands the
    vehicle to another source of references (velocity commands) and
    :meth:`PathTracker.stop_from` starts the active stop whatever was tracked.

States (the status strings)
    ``idle`` (no path yet, or stopping and holding after an empty path),
    ``tracking``, ``complete`` (the reference ended and the vehicle is within
    ``xy_goal_tolerance`` [m] and ``yaw_goal_tolerance`` [rad] of the last pose,
    which is held), ``aborted: <why>`` (the path or hold was aborted: the vehicle
    stops from where it is and holds), ``stale_odometry`` (no valid state this
    tick, while there is something to track; the status before it comes back
    with the state) and ``rejected: <why>`` (the last path was rejected; the
    current one goes on).

Rules
    * Prepend: a path whose first pose is farther than ``start_tolerance`` [m]
      (or ``start_yaw_tolerance`` [rad]) from the vehicle starts at the vehicle:
      its current pose is prepended, due ``max(dist / nominal_speed, |dyaw| /
      nominal_yaw_rate)`` before the first stamp (untimed paths: timed at the
      nominal rates anyway).
    * A path starts at the first tick with a valid state after its receipt (the
      trajectory time is 0 there); a new path preempts the current one.
    * Stop: an empty path, and every abort, end in the active stop
      (:class:`~asoc_ugv_control.stop.StopProfile`): from the measured pose and
      velocity, decelerate along the velocity at ``max_decel`` [m/s^2] (yaw rate
      at ``max_yaw_decel`` [rad/s^2]) to rest, then hold that pose.
    * Abort: no valid state while tracking aborts the path (its reference runs on
      in time while the vehicle is not controlled: resuming it later would pull
      the vehicle towards a point metres away); when the state returns the
      vehicle stops from where it is, status ``aborted: no valid state while
      tracking``. The node aborts with the reasons of the
      :class:`~asoc_ugv_control.safety.SafetyMonitor` (:meth:`PathTracker.abort`).
    * Completion: ``complete`` only once the reference has ended and the vehicle
      is within the goal tolerances of its last pose; until then ``tracking``,
      the last pose held.
    * Progress (Nav2's SimpleProgressChecker): while tracking, the vehicle must
      move ``required_movement_radius`` [m] within ``movement_time_allowance`` [s]
      whenever it should be moving (the reference moved that far in the window,
      or it has ended with the vehicle outside the goal tolerances); else the
      path aborts: ``aborted: no progress: ...``.
    * Validation (:func:`check_path`, once where a decoded path enters): a
      non-finite pose or stamp, a coordinate beyond ``max_coordinate`` [m], or a
      duration (stamps, or the built trajectory's) beyond ``max_path_duration``
      [s] is rejected, ``rejected: <why>``.

:class:`PathBuilder` (timer mode) decodes and builds paths on one worker thread
so that a long path does not delay the control ticks; the latest path wins, a
path superseded before it is built is dropped. In lock-step the node hands the
decoded path to :meth:`PathTracker.set_path` and it is built at the tick (a
reproducible run).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from asoc_ugv_sim.model import wrap_angle

from .stop import StopProfile
from .timing import InfeasibleMode, Limits, due_times, plan
from .trajectory import CornerMode, Reference, Trajectory, TrajectoryError

__all__ = [
    "Event",
    "Output",
    "PathBuilder",
    "PathTracker",
    "PreparedPath",
    "TrackerConfig",
    "build_trajectory",
    "check_path",
    "describe_path",
]

IDLE = "idle"
TRACKING = "tracking"
COMPLETE = "complete"
STALE = "stale_odometry"
REJECTED = "rejected: "  # + why
ABORTED = "aborted: "  # + why
STALE_ABORT = "no valid state while tracking"


class Event(NamedTuple):
    """One log line for the node: ``level`` is a :mod:`logging` level (INFO, WARNING, ERROR)."""

    level: int
    text: str
    throttle: bool = False  # repeated every tick while the cause lasts: the node rate-limits it


@dataclass(frozen=True)
class TrackerConfig:
    """What the tracker needs of the controller's parameters (see ``ControllerConfig``)."""

    nominal_speed: float = 1.0  # [m/s] untimed paths, and the lead-in to a prepended pose
    nominal_yaw_rate: float = 1.0  # [rad/s] likewise, for the heading
    corner: CornerMode = "blend"
    max_accel: float = 1.0  # [m/s^2] blend ramps
    max_yaw_accel: float = 2.0  # [rad/s^2] blend ramps
    start_tolerance: float = 0.05  # [m] prepend the current pose beyond this distance from the first pose
    start_yaw_tolerance: float = 0.1  # [rad] ... or beyond this heading difference
    sample_hold: float = 0.0  # [s] ``hold`` of Trajectory.sample (zero-order-hold compensation), 0: off
    max_decel: float = 2.0  # [m/s^2] the active stop
    max_yaw_decel: float = 4.0  # [rad/s^2] the active stop, yaw
    xy_goal_tolerance: float = 0.05  # [m] complete within this distance of the last pose
    yaw_goal_tolerance: float = 0.1  # [rad] ... and this heading difference
    required_movement_radius: float = 0.5  # [m] progress check: move this far ...
    movement_time_allowance: float = 10.0  # [s] ... within this time (math.inf: no check)
    max_coordinate: float = 1e5  # [m] largest |x|, |y| of a path
    max_path_duration: float = 86_400.0  # [s] longest path (stamps or built trajectory)
    max_speed: float = math.inf  # [m/s] limits of the reference (asoc_ugv_control.timing)
    max_yaw_rate: float = math.inf  # [rad/s]
    torque_limit: float = math.inf  # [N m] per wheel, checked on torque_model
    infeasible_path: InfeasibleMode = "scale"  # a path over the limits: time-scaled, or rejected
    torque_model: Any = field(default=None, compare=False, repr=False)  # AsocModel for the torque check

    def limits(self) -> Limits:
        """Return the limits of the reference."""
        return Limits(max_speed=self.max_speed, max_accel=self.max_accel, max_yaw_rate=self.max_yaw_rate,
                      max_yaw_accel=self.max_yaw_accel, torque_limit=self.torque_limit, model=self.torque_model)


@dataclass
class PreparedPath:
    """A decoded path: rejected (``why``), or poses and stamps and maybe its trajectory, already built."""

    why: str | None = None
    poses: np.ndarray | None = None  # (N, 3) x [m], y [m], yaw [rad]; N = 0: stop and hold
    stamps: np.ndarray | None = None  # (N,) [s]
    trajectory: Trajectory | None = None  # None with poses: built at the tick (no state yet, or empty)
    tag: Any = None  # who sent the path (an action goal), None: /path


@dataclass
class Output:
    """What one call of the tracker asks of the node, in order."""

    reference: Reference | None = None  # to track this tick; None: zero torque
    t: float = 0.0  # [s] trajectory time of ``reference`` (0 while holding)
    started: bool = False  # a trajectory was installed (the law's counters start again)
    statuses: list[str] = field(default_factory=list)  # status changes to publish
    events: list[Event] = field(default_factory=list)  # log lines
    taken: list[tuple[Any, str | None]] = field(default_factory=list)  # (tag, None: started | why: rejected)
    ended: tuple[Any, str] | None = None  # (tag, "complete" or "aborted: <why>") of the path that ended


def describe_path(poses: np.ndarray, stamps: np.ndarray, nominal_speed: float) -> list[Event]:
    """Log lines of a path just decoded: stamps that will be ignored, and its size.

    Parameters
    ----------
    poses : ndarray (N, 3)
        The path's poses.
    stamps : ndarray (N,)
        Their stamps [s].
    nominal_speed : float
        [m/s] the speed the path is timed at if its stamps are ignored.
    """
    events = []
    if poses.shape[0] > 1 and np.ptp(stamps) > 0.0 and not (np.diff(stamps) > 0.0).all():
        k = int(np.argmax(np.diff(stamps) <= 0.0)) + 1
        how = "repeats" if stamps[k] == stamps[k - 1] else "goes backwards"
        events.append(Event(logging.WARNING, (
            f"path stamps are not strictly increasing (pose {k}'s stamp {how}): the stamps are "
            f"ignored and the path is timed at nominal_speed {nominal_speed:g} m/s")))
    text = f"path received: {poses.shape[0]} poses" if poses.shape[0] else "empty path: stopping"
    events.append(Event(logging.INFO, text))
    return events


def check_path(poses: np.ndarray, stamps: np.ndarray, max_coordinate: float, max_duration: float) -> str | None:
    """Why a decoded path must be rejected (None: it may be tracked).

    Parameters
    ----------
    poses : ndarray (N, 3)
        ``x [m], y [m], yaw [rad]``.
    stamps : ndarray (N,)
        [s] relative to the first pose.
    max_coordinate : float
        [m] the largest ``|x|``, ``|y|`` accepted.
    max_duration : float
        [s] the largest stamp span accepted.
    """
    if poses.shape[0] == 0:
        return None
    bad = ~np.isfinite(poses).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        return f"pose {i} is not finite: {poses[i].tolist()}"
    bad = ~np.isfinite(stamps)
    if bad.any():
        return f"pose {int(np.argmax(bad))}: stamp {stamps[int(np.argmax(bad))]!r} is not finite"
    far = (np.abs(poses[:, :2]) > max_coordinate).any(axis=1)
    if far.any():
        i = int(np.argmax(far))
        return (f"pose {i}: coordinate ({poses[i, 0]:.6g}, {poses[i, 1]:.6g}) m beyond "
                f"max_coordinate {max_coordinate:g} m")
    span = float(np.ptp(stamps))
    if span > max_duration:
        return f"path stamps span {span:.6g} s > max_path_duration {max_duration:g} s"
    return None


def build_trajectory(config: TrackerConfig, poses: np.ndarray, stamps: np.ndarray, pose: np.ndarray, *,
                     velocity: np.ndarray | None = None, now_ns: int | None = None,
                     last_tick_ns: int = 0) -> tuple[Trajectory, list[Event]]:
    """Build the trajectory of a path for a vehicle at ``pose`` (prepended if away from the start).

    Reads only the configuration, so a worker thread may call it (:meth:`PathTracker.build`).
    ``velocity`` (3,): the vehicle's inertial velocity (a preemption at speed
    starts the reference with it); ``now_ns`` [ns]: the time the path is
    taken (absolute stamps are due relative to it; the trajectory starts
    there). Without it (the worker thread) ``last_tick_ns`` [ns] resolves
    absolute stamps and the trajectory starts when installed.

    Raises
    ------
    TrajectoryError
        If the poses or stamps cannot make a trajectory, it lasts beyond ``max_path_duration``,
        or it exceeds the limits with ``infeasible_path`` "reject".
    """
    cfg = config
    events = []
    now = (last_tick_ns if now_ns is None else now_ns) * 1e-9  # [s]
    stamps, kind = due_times(stamps, now)
    first = poses[0]
    dist = math.hypot(pose[0] - first[0], pose[1] - first[1])
    dyaw = float(wrap_angle(pose[2] - first[2]))
    if dist > cfg.start_tolerance or abs(dyaw) > cfg.start_yaw_tolerance:
        here = np.array((pose[0], pose[1], first[2] + dyaw))
        lead = max(dist / cfg.nominal_speed, abs(dyaw) / cfg.nominal_yaw_rate)  # [s]
        poses = np.vstack((here, poses))
        stamps = np.concatenate(([stamps[0] - lead], stamps))
        events.append(Event(logging.INFO, f"vehicle {dist:.3f} m, {dyaw:.3f} rad from the path's start: "
                                          "prepending the current pose"))
    planned = plan(
        poses, stamps, limits=cfg.limits(), kind=kind, infeasible=cfg.infeasible_path,
        nominal_speed=cfg.nominal_speed, nominal_yaw_rate=cfg.nominal_yaw_rate, corner=cfg.corner,
        first_due=float(stamps[0]) if kind != "untimed" else 0.0, start_velocity=velocity, start_pose=pose,
    )
    events.extend(Event(logging.WARNING, text) for text in planned.warnings)
    traj = planned.trajectory
    traj.origin_ns = now_ns
    if not traj.duration <= cfg.max_path_duration:  # also NaN
        raise TrajectoryError(f"path duration {traj.duration:.6g} s > max_path_duration "
                              f"{cfg.max_path_duration:g} s")
    return traj, events


class ProgressChecker:
    """Nav2's SimpleProgressChecker for a reference: the vehicle must move when it should.

    Within every window of ``allowance`` [s] the vehicle must move ``radius`` [m]
    from where the window began, if the reference moved that far in it (or the
    caller says the vehicle should move, e.g. the reference ended short of the goal).
    """

    def __init__(self, radius: float, allowance: float) -> None:
        self.radius = radius  # [m]
        self.allowance = allowance  # [s]
        self._pose = np.zeros(2)  # [m] the vehicle at the window's start
        self._ref = np.zeros(2)  # [m] the reference at the window's start
        self._t_ns = 0

    def start(self, now_ns: int, position: np.ndarray, reference: np.ndarray) -> None:
        """Begin a window at ``now_ns`` [ns] with the vehicle and reference at these ``X, Y`` [m]."""
        self._pose = np.array(position[:2], dtype=float)
        self._ref = np.array(reference[:2], dtype=float)
        self._t_ns = now_ns

    def check(self, now_ns: int, position: np.ndarray, reference: np.ndarray, should_move: bool) -> str | None:
        """One tick: the reason to abort, or None (a new window begins when the last one passed)."""
        moved = math.hypot(position[0] - self._pose[0], position[1] - self._pose[1])
        if moved > self.radius:
            self.start(now_ns, position, reference)
            return None
        waited = (now_ns - self._t_ns) * 1e-9  # [s]
        if waited <= self.allowance:
            return None
        led = math.hypot(reference[0] - self._ref[0], reference[1] - self._ref[1])
        if should_move or led > self.radius:
            return (f"no progress: moved {moved:.2f} m < required_movement_radius {self.radius:g} m in "
                    f"movement_time_allowance {self.allowance:g} s")
        self.start(now_ns, position, reference)
        return None


class PathTracker:
    """The path state machine; see the module docstring.

    Parameters
    ----------
    config : TrackerConfig
        Trajectory options, the prepend and goal tolerances, the stop and the progress check.
    """

    def __init__(self, config: TrackerConfig) -> None:
        self.config = config
        self._pending: tuple[np.ndarray, np.ndarray, Any] | None = None  # to build at the next valid tick, tag
        self._tag: Any = None  # the tag of the path tracked or held after completion
        self._trajectory: Trajectory | None = None
        self._stop: StopProfile | None = None  # stopping, then holding its rest pose
        self._stop_t0_ns = 0  # [ns] when the stop began
        self._restop: str | None = None  # abort with this reason at the next valid tick (the state was lost)
        self._t0_ns = 0  # [ns] when the trajectory started
        self._last_tick_ns = 0  # [ns] time of the last update (absolute stamps of paths built off the tick)
        self._complete = False
        self._progress = ProgressChecker(config.required_movement_radius, config.movement_time_allowance)
        self._status = IDLE
        self._base_status = IDLE  # the status a valid state brings back after stale_odometry
        self._prefetched: tuple[Trajectory, float, Reference] | None = None  # (trajectory, t, its sample)

    # -- state -----------------------------------------------------------------------------------

    @property
    def status(self) -> str:
        """The current status string."""
        return self._status

    @property
    def trajectory(self) -> Trajectory | None:
        """The trajectory being tracked (also once complete), or None."""
        return self._trajectory

    @property
    def holding(self) -> Reference | None:
        """The pose a stop comes to and holds at rest (after an empty path or an abort), or None."""
        return self._stop.sample(math.inf) if self._stop is not None else None

    @property
    def stop(self) -> StopProfile | None:
        """The active stop (after an empty path or an abort), or None."""
        return self._stop

    @property
    def pending(self) -> bool:
        """Whether a path waits to be started at the next tick with a valid state."""
        return self._pending is not None

    @property
    def active(self) -> bool:
        """Whether there is anything to track or start (a trajectory, a stop or hold, a pending path)."""
        return (self._trajectory is not None or self._stop is not None or self._pending is not None
                or self._restop is not None)

    @property
    def tag(self) -> Any:
        """The tag of the path being tracked (also once complete), None otherwise."""
        return self._tag if self._trajectory is not None else None

    def stopped(self, now_ns: int) -> bool:
        """Whether an active stop has brought the reference to rest by ``now_ns`` [ns]."""
        return self._stop is not None and (now_ns - self._stop_t0_ns) * 1e-9 >= self._stop.duration

    @property
    def tracking(self) -> bool:
        """Whether a path is being tracked and not complete (the tracking error bound applies)."""
        return self._trajectory is not None and not self._complete

    # -- paths -----------------------------------------------------------------------------------

    def check(self, poses: np.ndarray, stamps: np.ndarray) -> str | None:
        """Why a decoded path is rejected under this configuration (:func:`check_path`), or None."""
        return check_path(poses, stamps, self.config.max_coordinate, self.config.max_path_duration)

    def build(self, poses: np.ndarray, stamps: np.ndarray, pose: np.ndarray, velocity: np.ndarray | None = None,
              now_ns: int | None = None) -> tuple[Trajectory, list[Event]]:
        """Build the trajectory of a path for a vehicle at ``pose`` (:func:`build_trajectory`; any thread).

        Without ``now_ns`` (the worker thread) the last tick's time resolves absolute stamps.
        """
        return build_trajectory(self.config, poses, stamps, pose, velocity=velocity, now_ns=now_ns,
                                last_tick_ns=self._last_tick_ns)

    def reject(self, why: str, tag: Any = None) -> Output:
        """Reject a path (``why``): status ``rejected: <why>``; the current path, if any, goes on."""
        out = Output(taken=[(tag, why)])
        self._set_status(REJECTED + why, out)
        return out

    def set_path(self, poses: np.ndarray, stamps: np.ndarray, tag: Any = None) -> None:
        """Take a new decoded path (N = 0: stop and hold); it is built and started at the next valid tick."""
        self._pending = (poses, stamps, tag)

    def release(self, status: str) -> Output:
        """Hand the vehicle to another source of references: drop the path, stop or hold and what is pending."""
        out = Output()
        self._trajectory = self._stop = self._pending = self._restop = None
        self._complete = False
        self._base_status = status
        self._set_status(status, out)
        return out

    def stop_from(self, now_ns: int, pose: np.ndarray, velocity: np.ndarray, status: str, event: Event) -> Output:
        """Begin the active stop from the measured ``pose``/``velocity`` whatever is tracked; log ``event``."""
        out = Output(events=[event])
        self._pending = self._restop = None
        self._begin_stop(now_ns, pose, velocity, status, out)
        out.reference = self._stop.sample(0.0)  # type: ignore[union-attr]
        return out

    def abort(self, why: str, now_ns: int, pose: np.ndarray, velocity: np.ndarray) -> Output:
        """Abort what is tracked or held (``why``): stop from ``pose``/``velocity``, status ``aborted: <why>``.

        Nothing happens with nothing to track or hold; a pending path still starts at the next tick.
        """
        out = Output()
        if self._trajectory is None and self._stop is None and self._restop is None:
            return out
        what = "path" if self.tracking or self._restop is not None else "hold"
        why = self._restop or why  # the state was lost first: that is the cause
        if self.tracking:  # (a lost state reported its path's end already)
            out.ended = (self._tag, ABORTED + why)
        self._restop = None
        self._begin_stop(now_ns, pose, velocity, ABORTED + why, out)
        rest = self._stop.rest  # type: ignore[union-attr]
        out.events.append(Event(logging.ERROR, f"{what} aborted: {why}; stopping at x {rest[0]:.3f} m, "
                                               f"y {rest[1]:.3f} m until a new path comes"))
        out.reference = self._stop.sample(0.0)  # type: ignore[union-attr]
        return out

    # -- ticks -----------------------------------------------------------------------------------

    def update(self, now_ns: int, pose: np.ndarray, ready: PreparedPath | None = None,
               velocity: np.ndarray | None = None) -> Output:
        """One tick with a valid state: start what is pending, sample the reference, detect completion.

        Parameters
        ----------
        now_ns : int
            [ns] the time of the tick.
        pose : ndarray (3,)
            The measured pose ``X [m], Y [m], phi [rad]``.
        ready : PreparedPath, optional
            A path the worker has made ready since the last tick; it starts now.
        velocity : ndarray (3,), optional
            The measured inertial velocity ``Xdot, Ydot [m/s], phidot [rad/s]`` (a stop starts from it;
            default at rest).
        """
        out = Output()
        self._last_tick_ns = now_ns
        velocity = np.zeros(3) if velocity is None else velocity
        if self._status == STALE:
            self._set_status(self._base_status, out)
        if ready is not None:
            self._accept(ready, now_ns, out)
        if self._pending is not None:
            self._restop = None  # a new path preempts the abort of the lost one
            self._start_pending(now_ns, pose, velocity, out)
        elif self._restop is not None:
            self._merge(self.abort(self._restop, now_ns, pose, velocity), out)
        traj = self._trajectory
        if traj is not None:
            out.t = t = (now_ns - self._t0_ns) * 1e-9
            out.reference = self._sample(traj, t)
            if not self._complete:
                self._check_goal(now_ns, t, pose, velocity, out)
        if self._stop is not None:
            out.reference = self._stop.sample((now_ns - self._stop_t0_ns) * 1e-9)
        return out

    def prefetch(self, now_ns: int) -> None:
        """Sample the reference of a coming tick at ``now_ns`` [ns] ahead of it.

        The lock-step controller calls it for the next state's time right after publishing a
        command, so that the sampling is done while the simulator steps. :meth:`update` uses
        the sample only if it is of the same trajectory and time (a new path, a restart or
        another time: sampled anew), so the result is the same either way.
        """
        traj = self._trajectory
        if traj is not None and self._pending is None and self._stop is None:
            t = (now_ns - self._t0_ns) * 1e-9
            self._prefetched = (traj, t, traj.sample(t, hold=self.config.sample_hold))

    def _sample(self, traj: Trajectory, t: float) -> Reference:
        """``traj.sample(t)`` (with the configured hold), or its prefetched value."""
        cached, self._prefetched = self._prefetched, None
        if cached is not None and cached[0] is traj and cached[1] == t:
            return cached[2]
        return traj.sample(t, hold=self.config.sample_hold)

    def no_state(self, why: str, *, building: bool = False) -> Output:
        """One tick without a valid state (``why``): zero torque; abort a path being tracked.

        ``building``: a path is being built elsewhere (it counts as something to track).
        """
        out = Output()
        if not (self.active or building):
            return out
        out.events.append(Event(logging.WARNING, f"zero torque: {why}", throttle=True))
        if self._trajectory is not None and self._pending is None:
            if not self._complete:
                out.ended = (self._tag, ABORTED + STALE_ABORT)
            self._trajectory = None
            self._stop = None
            self._restop = STALE_ABORT  # stop from where the vehicle is when the state comes back
            self._base_status = ABORTED + STALE_ABORT
            out.events.append(Event(logging.ERROR, f"path aborted: {STALE_ABORT}; the vehicle will stop "
                                                   "where it is when the state comes back"))
        self._set_status(STALE, out)
        return out

    # -- internals -------------------------------------------------------------------------------

    @staticmethod
    def _merge(inner: Output, out: Output) -> None:
        out.statuses += inner.statuses
        out.events += inner.events
        out.ended = inner.ended or out.ended

    def _set_status(self, status: str, out: Output) -> None:
        if status != self._status:
            self._status = status
            out.statuses.append(status)

    def _check_goal(self, now_ns: int, t: float, pose: np.ndarray, velocity: np.ndarray, out: Output) -> None:
        """Completion by tolerance once the reference has ended; the progress check until then."""
        cfg = self.config
        ref = out.reference.position  # type: ignore[union-attr]
        ended = t >= self._trajectory.duration  # type: ignore[union-attr]
        # (reached only matters once the reference has ended)
        if ended and (math.hypot(pose[0] - ref[0], pose[1] - ref[1]) <= cfg.xy_goal_tolerance
                      and abs(float(wrap_angle(pose[2] - ref[2]))) <= cfg.yaw_goal_tolerance):
            self._complete = True
            self._base_status = COMPLETE
            self._set_status(COMPLETE, out)
            out.ended = (self._tag, COMPLETE)
            out.events.append(Event(logging.INFO, f"path complete (t = {t:.3f} s); holding the last pose"))
            return
        why = self._progress.check(now_ns, pose, ref, should_move=ended)
        if why is not None:
            self._merge(self.abort(why, now_ns, pose, velocity), out)

    def _begin_stop(self, now_ns: int, pose: np.ndarray, velocity: np.ndarray, status: str, out: Output) -> None:
        cfg = self.config
        self._trajectory = None
        self._complete = False
        self._stop = StopProfile(pose, velocity, cfg.max_decel, cfg.max_yaw_decel)
        self._stop_t0_ns = now_ns
        self._base_status = status
        self._set_status(status, out)

    def _accept(self, ready: PreparedPath, now_ns: int, out: Output) -> None:
        if ready.why is not None:
            out.taken.append((ready.tag, ready.why))
            self._set_status(REJECTED + ready.why, out)
        elif ready.trajectory is None:
            self._pending = (ready.poses, ready.stamps, ready.tag)  # type: ignore[assignment]
        else:
            self._pending = None
            self._restop = None
            self._install(ready.trajectory, now_ns, out, tag=ready.tag)

    def _start_pending(self, now_ns: int, pose: np.ndarray, velocity: np.ndarray, out: Output) -> None:
        poses, stamps, tag = self._pending  # type: ignore[misc]
        self._pending = None
        if poses.shape[0] == 0:
            out.taken.append((tag, None))
            self._begin_stop(now_ns, pose, velocity, IDLE, out)
            stop = self._stop
            if stop.speed > 0.0 or stop.yaw_rate != 0.0:  # type: ignore[union-attr]
                out.events.append(Event(logging.INFO, f"stopping from {stop.speed:.3f} m/s "  # type: ignore[union-attr]
                                                      f"within {stop.distance:.3f} m"))  # type: ignore[union-attr]
            rest = stop.rest  # type: ignore[union-attr]
            out.events.append(Event(logging.INFO, f"holding x {rest[0]:.3f} m, y {rest[1]:.3f} m"))
            return
        try:
            traj, events = self.build(poses, stamps, pose, velocity, now_ns)
        except TrajectoryError as exc:
            out.events.append(Event(logging.ERROR, f"path rejected: {exc}"))
            out.taken.append((tag, str(exc)))
            self._set_status(REJECTED + str(exc), out)
            return
        out.events.extend(events)
        self._install(traj, now_ns, out, pose, tag)

    def _install(self, traj: Trajectory, now_ns: int, out: Output, pose: np.ndarray | None = None,
                 tag: Any = None) -> None:
        out.taken.append((tag, None))
        self._tag = tag
        self._trajectory = traj
        self._stop = None
        self._t0_ns = now_ns if traj.origin_ns is None else traj.origin_ns
        self._complete = False
        start = traj.sample(0.0).position
        self._progress.start(now_ns, start if pose is None else pose, start)
        self._base_status = TRACKING
        self._set_status(TRACKING, out)
        out.started = True
        timing = "timed by stamps" if traj.timed_by_stamps else f"at {self.config.nominal_speed:g} m/s"
        if traj.time_scale != 1.0:
            timing += f", time-scaled x{traj.time_scale:.2f} to the limits"
        out.events.append(Event(logging.INFO, f"tracking {len(traj)} poses over {traj.duration:.2f} s "
                                              f"({timing}, corners {traj.corner})"))


class PathBuilder:
    """Timer mode: paths decoded and built on one worker thread, the latest path wins.

    Parameters
    ----------
    tracker : PathTracker
        Whose :meth:`PathTracker.build` makes the trajectories.
    latest_pose : callable
        ``() -> ndarray (3,) or None``: the vehicle's latest pose, read when a build begins.
    log : callable
        ``(events) -> None``: emits log lines (from the worker thread too).
    latest_velocity : callable, optional
        ``() -> ndarray (3,) or None``: the vehicle's latest inertial velocity, read with the pose,
        so that a path taken at speed starts from it (as in lock-step).
    """

    def __init__(self, tracker: PathTracker, latest_pose: Callable[[], np.ndarray | None],
                 log: Callable[[list[Event]], None],
                 latest_velocity: Callable[[], np.ndarray | None] | None = None) -> None:
        self.tracker = tracker
        self.executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="path_builder")
        self.paths = 0  # paths decoded and accepted (counted on the worker thread only)
        self._latest_pose = latest_pose
        self._latest_velocity = latest_velocity
        self._log = log
        self._future: Future[PreparedPath] | None = None
        self._seq = 0

    @property
    def busy(self) -> bool:
        """Whether a path was submitted and not yet taken."""
        return self._future is not None

    @property
    def future(self) -> Future[PreparedPath] | None:
        """The build of the latest path submitted, until it is taken."""
        return self._future

    def submit(self, decode: Callable[[], PreparedPath]) -> None:
        """Queue a path: ``decode()`` runs on the worker and returns it decoded (it logs its own rejections)."""
        self._seq += 1
        self._future = self.executor.submit(self._prepare, decode, self._seq)

    def take(self) -> PreparedPath | None:
        """Control thread: the latest path if the worker has made it ready, else None."""
        fut = self._future
        if fut is None or not fut.done():
            return None
        self._future = None
        try:
            return fut.result()
        except Exception as exc:  # noqa: BLE001 (a bug in the worker must not end the control loop)
            self._log([Event(logging.ERROR, f"path rejected: {type(exc).__name__}: {exc}")])
            return PreparedPath(why=str(exc))

    def drop(self) -> None:
        """Forget the path being built (a newer input supersedes it): it is never taken."""
        self._seq += 1
        self._future = None

    def shutdown(self) -> None:
        """Stop the worker without waiting for a build."""
        self.executor.shutdown(wait=False, cancel_futures=True)

    def _prepare(self, decode: Callable[[], PreparedPath], seq: int) -> PreparedPath:
        """Worker thread: decode, check and build; the control thread installs the result."""
        prepared = decode()
        if prepared.why is not None:
            return prepared
        self.paths += 1
        if prepared.poses is None or prepared.poses.shape[0] == 0:
            return prepared
        if seq != self._seq:  # a newer path is queued: its future replaced this one, never taken
            return prepared
        pose = self._latest_pose()
        velocity = self._latest_velocity() if self._latest_velocity is not None else None
        if pose is not None:
            try:
                prepared.trajectory, events = self.tracker.build(
                    prepared.poses, prepared.stamps, pose, velocity)  # type: ignore[arg-type]
            except TrajectoryError as exc:
                events = [Event(logging.ERROR, f"path rejected: {exc}")]
                prepared.why = str(exc)
            self._log(events)
        return prepared
