"""When a path's poses are due, and its time scaling to the limits, ROS-free.

Absolute or relative stamps (:func:`due_times`)
    Strictly increasing stamps are arrival times. They are *relative* (time
    from the moment the path is taken, counted from the first stamp) if the
    first stamp is exactly 0, or if it is more than :data:`ABSOLUTE_WINDOW`
    (one day) away from the controller's clock ``now`` (a sender on another
    clock: wall-clock stamps to a simulation-time controller, or the
    reverse). Otherwise they are *absolute*, in the controller's clock (sim
    time with ``use_sim_time``; in lock-step the state's stamps are the
    clock): pose ``k`` is due ``stamps[k] - now`` seconds after the path is
    taken. A first stamp in the past makes the path late; see
    :mod:`asoc_ugv_control.trajectory` for the lead-in and the lateness rule.

Limits and time scaling (:func:`plan`)
    :class:`Limits` holds ``max_speed`` [m/s], ``max_accel`` [m/s^2],
    ``max_yaw_rate`` [rad/s], ``max_yaw_accel`` [rad/s^2] and the wheel
    ``torque_limit`` [N m] (checked with ``AsocModel.inverse_dynamics``,
    eqs. (29)-(31), along the reference sampled every 5 ms, the caster
    headings integrated along it from swivel 0). :func:`plan` builds the
    trajectory, samples its peaks (speeds and accelerations over the path
    itself, between its first and last pose; untimed paths: speeds only,
    their ramps and blends are at ``max_accel`` by construction; torques over
    the same part of the trajectory) and, if a limit is exceeded by more than
    0.1 %, rebuilds it with the path slowed uniformly by the factor ``f`` that
    meets them all: its speeds scale with ``1 / f``, its accelerations (and,
    for this model without friction, torques) with ``1 / f^2``, so ``f =
    max(v / v_max, w / w_max, sqrt(a / a_max), sqrt(dw / dw_max), sqrt(tau /
    tau_max))``. Lead-ins and lead-outs keep ``max_accel`` whatever ``f``: a
    ``max_accel`` the torque limit cannot give is the user's to lower. The torque
    is checked again after scaling (the caster headings change with the
    timing) and ``f`` raised until it keeps the limit. It is never silent: a
    warning names the factor and the limit; with ``infeasible="reject"`` the
    path is rejected instead (:class:`InfeasiblePathError`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from asoc_ugv_sim.model import AsocModel

from .trajectory import CornerMode, Trajectory, TrajectoryError

__all__ = [
    "ABSOLUTE_WINDOW",
    "InfeasiblePathError",
    "Limits",
    "Peaks",
    "Plan",
    "due_times",
    "peaks",
    "plan",
]

ABSOLUTE_WINDOW = 86_400.0  # [s] a first stamp farther than this from now is on another clock: relative
InfeasibleMode = Literal["scale", "reject"]
_TOL = 1e-3  # [-] a limit exceeded by less than this is kept
_DT = 0.005  # [s] sampling of the peaks
_MAX_SAMPLES = 20_000  # a longer trajectory is sampled more coarsely
_TORQUE_ROUNDS = 4  # re-checks of the torque after scaling


class InfeasiblePathError(TrajectoryError):
    """A path exceeds the limits and ``infeasible_path`` is ``reject``; the message names the factor."""


@dataclass(frozen=True)
class Limits:
    """The limits a reference keeps; ``inf`` (or no model for the torque): none."""

    max_speed: float = math.inf  # [m/s]
    max_accel: float = 1.0  # [m/s^2]
    max_yaw_rate: float = math.inf  # [rad/s]
    max_yaw_accel: float = 2.0  # [rad/s^2]
    torque_limit: float = math.inf  # [N m] per wheel
    model: AsocModel | None = field(default=None, compare=False, repr=False)  # for the torque; own instance


@dataclass(frozen=True)
class Peaks:
    """Sampled peaks of a reference (NaN: not checked)."""

    speed: float  # [m/s]
    accel: float  # [m/s^2]
    yaw_rate: float  # [rad/s]
    yaw_accel: float  # [rad/s^2]
    torque: float  # [N m]


@dataclass
class Plan:
    """A trajectory planned to the limits, and what was done to it."""

    trajectory: Trajectory
    peaks: Peaks
    kind: str  # "absolute", "relative" or "untimed"
    warnings: list[str]


def due_times(stamps: np.ndarray, now: float) -> tuple[np.ndarray, str]:
    """Convert stamps to the times [s] after ``now`` [s] at which the poses are due, and their kind.

    ``kind`` is "absolute", "relative" (rule in the module docstring) or
    "untimed" (not strictly increasing: the stamps are returned as they are,
    the trajectory ignores them).
    """
    s = np.asarray(stamps, dtype=float).reshape(-1)
    if s.shape[0] < 2 or not bool(np.all(np.diff(s) > 0.0)):  # noqa: PLR2004 (a timed path has two poses)
        return s, "untimed"
    if s[0] == 0.0 or abs(s[0] - now) > ABSOLUTE_WINDOW:
        return s - s[0], "relative"
    return s - now, "absolute"


def _torque_peak(traj: Trajectory, model: AsocModel) -> float:
    """Largest |wheel torque| [N m] of the inverse dynamics along the path (headings integrated from t = 0)."""
    t = np.linspace(0.0, traj.duration, int(min(_MAX_SAMPLES, max(2, math.ceil(traj.duration / _DT) + 1))))
    pos, vel, acc = traj.sample_many(t)
    x = model.initial_state(pos[0], vel[0], caster_headings=pos[0, 2])  # swivel 0
    pose, velocity, alpha, _ = model.split(x)
    lo, hi = traj.stamped_window
    peak = 0.0
    for k in range(t.shape[0]):
        pose[:] = pos[k]
        velocity[:] = vel[k]
        if lo <= t[k] <= hi:
            peak = max(peak, float(np.max(np.abs(model.inverse_dynamics(x, acc[k])))))
        if k + 1 < t.shape[0]:
            alpha_dot, _ = model.caster_rates(x)
            alpha += alpha_dot * (t[k + 1] - t[k])
    return peak


def peaks(traj: Trajectory, limits: Limits | None = None) -> Peaks:
    """Sample the peaks of ``traj`` (see the module docstring); the torque needs ``limits.model``."""
    length = float(traj.knot_times[-1])
    vel, acc = traj.path_samples(int(min(_MAX_SAMPLES, math.ceil(length / _DT) + 1)))
    accel = float(np.max(np.hypot(acc[:, 0], acc[:, 1]))) if traj.timed_by_stamps else math.nan
    yaw_accel = float(np.max(np.abs(acc[:, 2]))) if traj.timed_by_stamps else math.nan
    torque = math.nan
    if limits is not None and limits.model is not None and math.isfinite(limits.torque_limit):
        torque = _torque_peak(traj, limits.model)
    return Peaks(float(np.max(np.hypot(vel[:, 0], vel[:, 1]))), accel, float(np.max(np.abs(vel[:, 2]))),
                 yaw_accel, torque)


def _needed(pk: Peaks, lim: Limits) -> tuple[float, str]:
    """Find the factor [-] that meets every limit, and the name of the limit that sets it."""
    ratios = {
        "max_speed": pk.speed / lim.max_speed,
        "max_accel": math.sqrt(pk.accel / lim.max_accel) if math.isfinite(pk.accel) else 0.0,
        "max_yaw_rate": pk.yaw_rate / lim.max_yaw_rate,
        "max_yaw_accel": math.sqrt(pk.yaw_accel / lim.max_yaw_accel) if math.isfinite(pk.yaw_accel) else 0.0,
        "torque_limit": math.sqrt(pk.torque / lim.torque_limit) if math.isfinite(pk.torque) else 0.0,
    }
    name = max(ratios, key=lambda k: ratios[k])
    return ratios[name], name


def plan(
    poses: np.ndarray | Sequence[Sequence[float]],
    stamps: np.ndarray | Sequence[float] | None,
    *,
    limits: Limits,
    kind: str = "relative",
    infeasible: InfeasibleMode = "scale",
    nominal_speed: float = 1.0,
    nominal_yaw_rate: float = 1.0,
    corner: CornerMode = "blend",
    first_due: float = 0.0,
    start_velocity: np.ndarray | Sequence[float] | None = None,
    start_pose: np.ndarray | Sequence[float] | None = None,
) -> Plan:
    """Build the trajectory of a path within ``limits``, time-scaled if it exceeds them.

    ``stamps`` and ``first_due`` as :meth:`Trajectory.from_poses` takes them
    (the due times of :func:`due_times`); ``kind`` is only reported.

    Raises
    ------
    InfeasiblePathError
        If the path exceeds a limit and ``infeasible`` is "reject".
    TrajectoryError
        If the poses or stamps cannot make a trajectory.
    """
    def build(scale: float) -> Trajectory:
        return Trajectory.from_poses(
            poses, stamps, nominal_speed=nominal_speed, nominal_yaw_rate=nominal_yaw_rate, corner=corner,
            max_accel=limits.max_accel, max_yaw_accel=limits.max_yaw_accel, max_speed=limits.max_speed,
            max_yaw_rate=limits.max_yaw_rate, first_due=first_due, start_velocity=start_velocity,
            start_pose=start_pose, time_scale=scale,
        )

    traj = build(1.0)
    pk = peaks(traj, limits)
    factor, name = _needed(pk, limits)
    warnings: list[str] = []
    if not traj.timed_by_stamps:
        kind = "untimed"
    if factor > 1.0 + _TOL:
        if infeasible == "reject":
            raise InfeasiblePathError(f"path exceeds {name} (needs a time scale x{factor:.2f})")
        scale = factor * (1.0 + _TOL)
        traj = build(scale)
        pk = peaks(traj, limits)
        for _ in range(_TORQUE_ROUNDS):
            again, _ = _needed(pk, limits)
            if again <= 1.0 + _TOL:
                break
            scale *= again * (1.0 + _TOL)
            traj = build(scale)
            pk = peaks(traj, limits)
        warnings.append(f"path exceeds {name} (x{factor:.2f}): time-scaled x{scale:.2f} to the limits")
    if traj.lateness > 0.0:
        warnings.append(f"path is late by {traj.lateness:.3f} s (no time for the lead-in before its first "
                        f"stamp): the whole path is shifted late by {traj.lateness:.3f} s")
    return Plan(traj, pk, kind, warnings)
