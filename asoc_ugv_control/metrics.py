"""Tracking metrics from sampled arrays (pure numpy), used by ``reproduce`` and by the bag analysis.

Every input is a time series sampled at the times ``t`` (T,) [s]; the metrics are
plain sample statistics (RMS = root of the mean of the squares over the
samples), so sample uniformly in time for time averages.

The quantities are those of the paper's Section III-B:

* position error ``|(X, Y) - (X_d, Y_d)|`` [m] (the paper's "total path tracking error"),
* heading error ``phi - phi_d`` wrapped to (-pi, pi] [rad],
* absolute speed ``|(Xdot, Ydot)|`` [m/s] (the paper's "absolute velocity"),

and, around each corner of the reference (where the direction of travel
changes), on the window that reaches halfway to the neighbouring corners
(for the first and the last corner, as far outwards as inwards, so that a
start or a stop is not taken for a corner; a single corner's window is the
whole record), and inside ``speed_window`` if one is given:

* ``min_corner_speed_pct``: the lowest speed in any corner window, as a
  percentage of ``desired_speed`` (the paper: "does not fall below 44 % of
  the desired 3 m/s");
* ``time_to_regain_speed_s``: duration of the speed dip, from the first time
  the speed falls below ``(1 - speed_tolerance) desired_speed`` in the window
  to the first time after the window's minimum that it is back above it
  (0 if it never dips; NaN if it is not back within the window), averaged
  over the corners (``max_time_to_regain_speed_s``: the worst);
* ``caster_quarter_turn_time_s``: how long a caster takes to turn at a
  corner, from 5 % to 95 % of its heading change across the window (the
  change is the heading at the window's end minus at its start; on the step
  trajectory a quarter turn, pi/2), averaged over the corners, for caster
  ``caster_index`` (the paper plots one caster).

Corners are taken from ``corner_times`` if given. The bag analysis gets them from the
goal path's geometry (:func:`path_corners`: the interior poses where the direction of
travel turns by more than ``min_angle``, as ``Trajectory.corner_times``), timed where the
reference passes them (:func:`corner_times_from_points`), which holds whatever the
corner blending and its acceleration. Otherwise they are found in the reference:
the direction of the desired velocity (``velocity_d`` if given, else differences
of ``pose_d``) turns by more than ``corner_angle`` [rad]
within ``corner_window`` [s]; each run of such samples is one corner at its
middle. Sharp corners and short blends are found; smooth curves turning slower
than ``corner_angle / corner_window`` are not corners.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from asoc_ugv_sim.model import wrap_angle

__all__ = [
    "MetricsError",
    "corner_times_from_points",
    "detect_corners",
    "jsonable",
    "path_corners",
    "tracking_metrics",
]

_SAME_POINT = 1e-9  # [m] consecutive path points closer than this are one point
_NO_TURN = 1e-3  # [rad] a heading change smaller than this across a corner's window is no turn
_MIN_SAMPLES = 2  # a difference (a speed, a corner's window) needs two samples


class MetricsError(ValueError):
    """The arrays given to a metric have inconsistent shapes or are empty."""


def jsonable(value: Any) -> Any:
    """``value`` (metrics, nested in dicts, lists and tuples) for JSON: non-finite floats become ``None``.

    A metric that could not be measured is NaN (e.g. a speed never regained); JSON has no NaN.
    """
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    return value


def _series(name: str, a: np.ndarray | None, n: int, width: int | None) -> np.ndarray | None:
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    want = (n,) if width is None else (n, width)
    if width == -1:
        if a.ndim != 2 or a.shape[0] != n:  # noqa: PLR2004 (a 2-D array, not a magic value)
            raise MetricsError(f"{name} must have shape ({n}, k), got {a.shape}")
        return a
    if a.shape != want:
        raise MetricsError(f"{name} must have shape {want}, got {a.shape}")
    return a


def detect_corners(
    t: np.ndarray,
    velocity_d: np.ndarray,
    *,
    corner_angle: float = math.radians(30.0),
    corner_window: float = 0.5,
    min_speed: float = 1e-3,
) -> np.ndarray:
    """Times [s] of the corners of a reference velocity ``velocity_d`` (T, >= 2), see the module docstring.

    Samples slower than ``min_speed`` [m/s] have no direction and are skipped.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(velocity_d, dtype=float)[:, :2]
    moving = np.hypot(v[:, 0], v[:, 1]) > min_speed
    if np.count_nonzero(moving) < _MIN_SAMPLES:
        return np.zeros(0)
    tm = t[moving]
    theta = np.unwrap(np.arctan2(v[moving, 1], v[moving, 0]))
    half = 0.5 * corner_window
    ahead = np.interp(tm + half, tm, theta)
    behind = np.interp(tm - half, tm, theta)
    turning = np.abs(ahead - behind) > corner_angle
    if not turning.any():
        return np.zeros(0)
    edges = np.diff(turning.astype(np.int8), prepend=0, append=0)
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1) - 1
    return 0.5 * (tm[starts] + tm[stops])


def path_corners(poses: np.ndarray, min_angle: float = math.radians(20.0)) -> np.ndarray:
    """Corner points (C, 2) [m] of a path: interior poses where the direction of travel turns by > ``min_angle``.

    ``poses`` (N, >= 2) holds x, y [m] (and yaw, unused); repeated points are dropped first,
    so that a turn on the spot is no corner. The same rule as ``Trajectory.corner_times``
    (turning angle between the incoming and the outgoing segment at a pose), from the path
    alone: no speed, acceleration or blend setting enters.
    """
    p = np.asarray(poses, dtype=float)[:, :2]
    if p.shape[0] < 3:  # noqa: PLR2004 (a corner needs an incoming and an outgoing segment)
        return np.zeros((0, 2))
    keep = np.concatenate(([True], np.hypot(*np.diff(p, axis=0).T) > _SAME_POINT))
    p = p[keep]
    if p.shape[0] < 3:  # noqa: PLR2004
        return np.zeros((0, 2))
    d = np.diff(p, axis=0)
    vin, vout = d[:-1], d[1:]
    turn = np.abs(np.arctan2(vin[:, 0] * vout[:, 1] - vin[:, 1] * vout[:, 0], np.einsum("ij,ij->i", vin, vout)))
    return p[1:-1][turn > min_angle]


def corner_times_from_points(t: np.ndarray, position_d: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Time the passing of each corner point (C, 2) [m] by the reference ``position_d`` (T, >= 2), in order [s].

    For each corner in turn (from where the previous one was passed), the reference's closest
    approach while it is within half the shorter neighbouring segment of the corner (a blend
    cuts a corner by less), else its closest approach in the rest of the record. Corners the
    record does not pass (closest approach at its last sample) are left out.
    """
    t = np.asarray(t, dtype=float)
    pos = np.asarray(position_d, dtype=float)[:, :2]
    c = np.asarray(corners, dtype=float).reshape(-1, 2)
    out: list[float] = []
    start = 0
    for k in range(c.shape[0]):
        neighbours = [c[k - 1]] if k > 0 else []
        neighbours += [c[k + 1]] if k + 1 < c.shape[0] else []
        reach = 0.5 * min((float(np.hypot(*(c[k] - q))) for q in neighbours), default=math.inf)
        d = np.hypot(pos[start:, 0] - c[k, 0], pos[start:, 1] - c[k, 1])
        if d.size == 0:
            break
        near = np.flatnonzero(d < reach)
        if near.size:
            i0 = int(near[0])
            gaps = np.flatnonzero(d[i0:] >= reach)
            i1 = i0 + int(gaps[0]) if gaps.size else d.size
            j = i0 + int(np.argmin(d[i0:i1]))
        else:
            j = int(np.argmin(d))
        if j == d.size - 1:
            break  # still approaching at the end of the record: not passed
        out.append(float(t[start + j]))
        start += j
    return np.asarray(out)


def _windows(t: np.ndarray, corners: np.ndarray, bounds: tuple[float, float] | None) -> list[tuple[int, int, int]]:
    """(first sample, corner sample, last sample + 1) of each corner's window."""
    out = []
    gaps = np.diff(corners)
    for k, tc in enumerate(corners):
        # halfway to the neighbouring corners; at the first and last corner as far out as in
        before = gaps[k - 1] if k > 0 else (gaps[0] if gaps.size else np.inf)
        after = gaps[k] if k < gaps.size else (gaps[-1] if gaps.size else np.inf)
        lo, hi = tc - 0.5 * before, tc + 0.5 * after
        if bounds is not None:
            lo, hi = max(lo, bounds[0]), min(hi, bounds[1])
        i0 = int(np.searchsorted(t, lo, side="left"))
        i1 = int(np.searchsorted(t, hi, side="left"))
        ic = int(np.searchsorted(t, tc, side="left"))
        if i1 - i0 >= _MIN_SAMPLES:
            out.append((i0, min(max(ic, i0), i1 - 1), i1))
    return out


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float, rising: bool) -> float:
    """First time y crosses ``level`` (linear interpolation), NaN if never."""
    hit = y >= level if rising else y <= level
    idx = np.flatnonzero(hit)
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    y0, y1 = y[i - 1], y[i]
    frac = (level - y0) / (y1 - y0) if y1 != y0 else 0.0
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def tracking_metrics(
    t: np.ndarray,
    pose: np.ndarray,
    pose_d: np.ndarray,
    velocity: np.ndarray,
    *,
    desired_speed: float | None = None,
    alpha: np.ndarray | None = None,
    velocity_d: np.ndarray | None = None,
    corner_times: np.ndarray | None = None,
    caster_index: int = 0,
    speed_tolerance: float = 0.05,
    corner_angle: float = math.radians(30.0),
    corner_window: float = 0.5,
    speed_window: tuple[float, float] | None = None,
) -> dict[str, float]:
    """Tracking metrics of one run; see the module docstring for each quantity.

    Parameters
    ----------
    t : (T,) [s], increasing
    pose, pose_d : (T, 3)
        Measured and desired ``X [m], Y [m], phi [rad]``.
    velocity : (T, 3)
        Measured inertial velocity ``Xdot, Ydot [m/s], phidot [rad/s]``.
    desired_speed : float, optional
        The path's nominal speed [m/s]; needed for the corner speed metrics.
    alpha : (T, n), optional
        Absolute caster headings [rad] (any wrapping; they are unwrapped).
    velocity_d : (T, 3), optional
        Desired velocity, to find the corners (else differences of ``pose_d``).
    corner_times : (C,) [s], optional
        The corners, if known (then no detection).
    speed_window : (t0, t1) [s], optional
        Compute ``rms_speed_mps`` and ``mean_speed_mps`` over ``t0 <= t <= t1`` only
        (e.g. the cruise between a blended start and stop), and keep the corner
        windows inside it; default the whole record.

    Returns
    -------
    dict
        ``rms_position_error_m``, ``max_position_error_m``, ``final_position_error_m``,
        ``rms_heading_error_rad``, ``max_heading_error_rad``, ``rms_speed_mps``,
        ``mean_speed_mps``, ``duration_s``, ``n_corners``, and with ``desired_speed``:
        ``min_corner_speed_pct``, ``time_to_regain_speed_s``, ``max_time_to_regain_speed_s``,
        and with ``alpha`` also ``caster_quarter_turn_time_s``. Values that cannot be
        computed (no corners) are NaN.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < _MIN_SAMPLES:
        raise MetricsError(f"t must be a 1-D array of at least 2 samples, got shape {t.shape}")
    if not np.all(np.diff(t) > 0.0):
        raise MetricsError("t must be strictly increasing")
    n = t.shape[0]
    pose = _series("pose", pose, n, 3)
    pose_d = _series("pose_d", pose_d, n, 3)
    velocity = _series("velocity", velocity, n, 3)
    velocity_d = _series("velocity_d", velocity_d, n, 3)
    alpha = _series("alpha", alpha, n, -1)

    err = np.hypot(pose[:, 0] - pose_d[:, 0], pose[:, 1] - pose_d[:, 1])
    head = np.abs(wrap_angle(pose[:, 2] - pose_d[:, 2]))
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    cruise = speed
    if speed_window is not None:
        cruise = speed[(t >= speed_window[0]) & (t <= speed_window[1])]
        if cruise.size == 0:
            raise MetricsError(f"speed_window {tuple(speed_window)} holds no sample")
    out: dict[str, float] = {
        "rms_position_error_m": float(np.sqrt(np.mean(err**2))),
        "max_position_error_m": float(np.max(err)),
        "final_position_error_m": float(err[-1]),
        "rms_heading_error_rad": float(np.sqrt(np.mean(head**2))),
        "max_heading_error_rad": float(np.max(head)),
        "rms_speed_mps": float(np.sqrt(np.mean(cruise**2))),
        "mean_speed_mps": float(np.mean(cruise)),
        "duration_s": float(t[-1] - t[0]),
    }
    if corner_times is None:
        vd = velocity_d if velocity_d is not None else np.gradient(pose_d, t, axis=0)
        corners = detect_corners(t, vd, corner_angle=corner_angle, corner_window=corner_window)
    else:
        corners = np.sort(np.asarray(corner_times, dtype=float).reshape(-1))
    windows = _windows(t, corners, speed_window)
    out["n_corners"] = float(len(windows))
    if desired_speed is not None:
        out.update(_corner_speed_metrics(t, speed, windows, desired_speed, speed_tolerance))
    if alpha is not None:
        out["caster_quarter_turn_time_s"] = _caster_turn_time(t, alpha, windows, caster_index)
    return out


def _corner_speed_metrics(
    t: np.ndarray, speed: np.ndarray, windows: list[tuple[int, int, int]], desired_speed: float, tolerance: float,
) -> dict[str, float]:
    """``min_corner_speed_pct``, ``time_to_regain_speed_s``, ``max_time_to_regain_speed_s`` over the windows."""
    if not desired_speed > 0.0:
        raise MetricsError(f"desired_speed [m/s] must be > 0, got {desired_speed!r}")
    level = (1.0 - tolerance) * desired_speed  # [m/s]
    lows, regains = [], []
    for i0, _ic, i1 in windows:
        tw, sw = t[i0:i1], speed[i0:i1]
        j = int(np.argmin(sw))
        lows.append(float(sw[j]))
        if sw[j] >= level:
            regains.append(0.0)
            continue
        t_drop = _first_crossing(tw, sw, level, rising=False)
        t_back = _first_crossing(tw[j:], sw[j:], level, rising=True)
        regains.append(t_back - t_drop)
    finite = [r for r in regains if math.isfinite(r)]
    nan_any = len(finite) < len(regains)
    return {
        "min_corner_speed_pct": 100.0 * min(lows) / desired_speed if lows else math.nan,
        "time_to_regain_speed_s": math.nan if (not regains or nan_any) else float(np.mean(finite)),
        "max_time_to_regain_speed_s": math.nan if (not regains or nan_any) else float(np.max(finite)),
    }


def _caster_turn_time(
    t: np.ndarray, alpha: np.ndarray, windows: list[tuple[int, int, int]], caster_index: int,
) -> float:
    """``caster_quarter_turn_time_s``: mean 5 % to 95 % time of one caster's heading change over the windows."""
    if not 0 <= caster_index < alpha.shape[1]:
        raise MetricsError(f"caster_index must be in [0, {alpha.shape[1]}), got {caster_index}")
    a = np.unwrap(alpha[:, caster_index])
    turns = []
    for i0, _ic, i1 in windows:
        tw, aw = t[i0:i1], a[i0:i1]
        change = aw[-1] - aw[0]
        if abs(change) < _NO_TURN:
            continue
        rel = (aw - aw[0]) / change  # 0 before the turn, 1 after it
        t05 = _first_crossing(tw, rel, 0.05, rising=True)
        t95 = _first_crossing(tw, rel, 0.95, rising=True)
        if math.isfinite(t05) and math.isfinite(t95):
            turns.append(t95 - t05)
    return float(np.mean(turns)) if turns else math.nan
