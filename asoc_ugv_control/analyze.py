"""``analyze``: tracking metrics, rates and plots from recorded bags, side by side.

Usage::

    analyze run_id run_kin --labels inverse_dynamics kinematic --out analysis/

Reads only what is in each bag: ``/odom`` (ground truth), ``/controller/reference``
(desired pose; twist = desired velocity in the desired body frame), and, where present,
``/controller/tracking_error``, ``/joint_states``, ``/wheel_torque_controller/commands``,
``/controller/status`` and the bag's metadata (``custom_data``). Prints a table with one
column per bag, writes ``metrics.json`` and PNG plots into ``--out``.

Time base: header stamps [s] (sim time in the ``sim`` and ``lockstep`` modes). The tracking
window runs from the status ``tracking`` to ``complete`` (their send times mapped to
stamp time through ``/odom``), clipped to where the reference exists; without status
messages it is the span of the reference. Metrics are sampled at the odometry stamps in
the window, with the reference interpolated linearly to them.

Speeds: ``rms_speed_mps`` is taken over the cruise, from the first to the last time the
reference is at 99 % of its peak speed (without the start and stop ramps); corner speeds
are in percent of the desired speed (``--desired-speed``, else the bag's ``desired_speed``
metadata, else the reference's peak speed).

Rates: the control rate and its jitter come from the receive (log) times of the torque
commands (the message has no header), with the jitter of their send (publish) times as well
(the controller's own timing, without the recorder's); the physics/publish rate from the
``/odom`` header stamps. Jitter is the standard deviation of the period [ms].

Corners: from the goal path's geometry (``/controller/plan``, else ``/path``: interior poses
where the direction turns by more than 20 degrees), timed where the reference passes them;
without a path in the bag, from the reference's turning rate (noted).

Integrity: a damaged bag (a chunk, the data section or the summary fails its CRC) is refused
with a message naming the damaged chunk, its topics and time range (exit 1), unless
``--skip-damaged``: then it is analysed without the damaged chunks (noted).

Exit codes: 0 success, 1 a bag is missing, empty, truncated, damaged, not MCAP or lacks a
needed topic (the message names the bag and what is missing), 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from asoc_ugv_sim import interface
from asoc_ugv_sim.bag import BagEmptyError, BagError, BagReader, BagTopicError
from asoc_ugv_sim.bag.integrity import describe_damage
from asoc_ugv_sim.bag.views import (
    read_float64_arrays,
    read_joint_states,
    read_odometry,
    read_paths,
    read_strings,
    read_times,
    read_vector3_stamped,
)
from asoc_ugv_sim.model import wrap_angle as wrap

from .analyze_plots import write_plots
from .bag_animation import add_animation_arguments, write_animations
from .metrics import MetricsError, corner_times_from_points, path_corners, tracking_metrics

__all__ = [
    "NEEDED_TOPICS",
    "OPTIONAL_TOPICS",
    "AnalysisError",
    "BagAnalysis",
    "analyze_bag",
    "format_table",
    "main",
    "period_stats",
    "write_plots",
]

NEEDED_TOPICS = (interface.ODOM_TOPIC, interface.REFERENCE_TOPIC)
OPTIONAL_TOPICS = (
    interface.TRACKING_ERROR_TOPIC,
    interface.JOINT_STATES_TOPIC,
    interface.COMMAND_TOPIC,
    interface.STATUS_TOPIC,
)
_NS = 1e-9


class AnalysisError(BagError):
    """A bag cannot be analysed (no messages, no overlap of odometry and reference, ...)."""


@dataclass
class BagAnalysis:
    """Metrics and the series behind the plots of one bag (times [s] from the window start)."""

    label: str
    path: Path
    metrics: dict[str, float]
    notes: list[str] = field(default_factory=list)
    series: dict[str, np.ndarray] = field(default_factory=dict)


def period_stats(times_s: np.ndarray) -> dict[str, float]:
    """Rate [Hz] = 1 / mean period, jitter = std of the period [ms], max period [ms]."""
    t = np.asarray(times_s, dtype=float)
    if t.size < 3:  # noqa: PLR2004 (a period std needs two periods: three samples)
        return {"rate_hz": math.nan, "jitter_ms": math.nan, "max_period_ms": math.nan}
    dt = np.diff(np.sort(t))
    mean = float(np.mean(dt))
    return {
        "rate_hz": 1.0 / mean if mean > 0 else math.nan,
        "jitter_ms": 1e3 * float(np.std(dt)),
        "max_period_ms": 1e3 * float(np.max(dt)),
    }


def _float(custom: dict[str, str], *keys: str) -> float | None:
    for key in keys:
        if key in custom:
            try:
                return float(custom[key])
            except ValueError:
                continue
    return None


def _strictly_increasing(t: np.ndarray) -> np.ndarray:
    """Return the indices of samples whose time is later than every earlier one (drops repeats)."""
    keep = np.ones(t.size, bool)
    if t.size:
        keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return np.flatnonzero(keep)


def _tracking_window(
    reader: BagReader,
    odom_log_s: np.ndarray,
    odom_stamp_s: np.ndarray,
    ref_stamp_s: np.ndarray,
    base_log_ns: int,
    *,
    notes: list[str],
) -> tuple[float, float]:
    """Window [stamp s] of the tracking run: status tracking..complete, clipped to the reference."""
    lo, hi = float(ref_stamp_s[0]), float(ref_stamp_s[-1])
    if interface.STATUS_TOPIC not in reader.topics or reader.topics[interface.STATUS_TOPIC].message_count == 0:
        notes.append("no /controller/status: window = span of the reference")
        return lo, hi
    # Send times, not receive times: a latched status published before the recorder joined
    # is received (logged) late but keeps its send time.
    _, texts = read_strings(reader, interface.STATUS_TOPIC)
    _, sent_ns = read_times(reader, interface.STATUS_TOPIC)
    log_s = (sent_ns - base_log_ns) * _NS

    def to_stamp(t_log: float) -> float:
        return float(np.interp(t_log, odom_log_s, odom_stamp_s))

    starts = [to_stamp(t) for t, s in zip(log_s, texts, strict=True) if s == "tracking"]
    if starts:
        lo = max(lo, starts[0])
        ends = [to_stamp(t) for t, s in zip(log_s, texts, strict=True) if s == "complete" and to_stamp(t) > lo]
        if ends:
            hi = min(hi, ends[0])
        else:
            notes.append("no 'complete' status after 'tracking': window ends with the reference")
    else:
        notes.append("no 'tracking' status: window = span of the reference")
    return lo, hi


def _absent_topics(reader: BagReader, path: Path) -> list[str]:
    """Topics of the analysis that are not in the bag or have no messages.

    Raises
    ------
    BagEmptyError
        The bag holds no messages.
    BagTopicError
        A needed topic is absent (the message lists the bag's topics).
    """
    if reader.message_count == 0:
        msg = f"{path}: the bag holds no messages"
        raise BagEmptyError(msg)
    absent = [
        t
        for t in (*NEEDED_TOPICS, *OPTIONAL_TOPICS)
        if reader.topics.get(t) is None or reader.topics[t].message_count == 0
    ]
    missing = [t for t in NEEDED_TOPICS if t in absent]
    if missing:
        have = ", ".join(f"{n} ({i.message_count})" for n, i in reader.topics.items()) or "no topics"
        msg = f"{path}: needed topic(s) missing or without messages: {', '.join(missing)} (the bag has: {have})"
        raise BagTopicError(msg)
    return absent


def _caster_headings(
    reader: BagReader,
    t: np.ndarray,
    *,
    odom_stamp_s: np.ndarray,
    odom_phi: np.ndarray,
    base_stamp_ns: int,
    notes: list[str],
) -> np.ndarray | None:
    """Absolute caster headings alpha_i = swivel_i + phi [rad] (T, n) at the stamps ``t`` [s], or None.

    The swivel angles come from the joint states (matched by name), the heading phi from
    the odometry interpolated to their stamps; the sum is unwrapped before interpolation.
    """
    js = read_joint_states(reader, interface.JOINT_STATES_TOPIC)
    index = {name: j for j, name in enumerate(js.names)}
    cols = [index[name] for name in interface.swivel_joint_names(len(js.names)) if name in index]
    if not cols:
        notes.append(f"{interface.JOINT_STATES_TOPIC} has no caster*_swivel_joint")
        return None
    j_idx = _strictly_increasing(js.stamp_ns)
    js_t = (js.stamp_ns[j_idx] - base_stamp_ns) * _NS
    phi_js = np.interp(js_t, odom_stamp_s, odom_phi)
    abs_heading = js.position[np.ix_(j_idx, cols)] + phi_js[:, None]  # alpha_i = swivel_i + phi
    ok = np.all(np.isfinite(abs_heading), axis=1)
    if np.count_nonzero(ok) < 2:  # noqa: PLR2004 (interpolation needs two samples)
        return None
    unwrapped = np.unwrap(abs_heading[ok], axis=0)
    return np.column_stack([np.interp(t, js_t[ok], unwrapped[:, k]) for k in range(len(cols))])


def _desired_speed(custom: dict[str, str], r_vel: np.ndarray, notes: list[str]) -> float:
    """Nominal path speed [m/s]: the metadata's, else the peak speed of the reference velocity ``r_vel``."""
    speed = _float(custom, "desired_speed", "asoc_ugv.desired_speed")
    if speed is None:
        speed = float(np.max(np.hypot(r_vel[:, 0], r_vel[:, 1])))
        notes.append(f"desired speed = peak reference speed {speed:.3f} m/s")
    return speed


def _controller_errors(reader: BagReader, *, base_stamp_ns: int, window: tuple[float, float]) -> dict[str, float]:
    """RMS position [m] and heading [rad] errors of the controller's own topic in the window [stamp s].

    One sample per state: the error is stamped with the stamp of the state it was computed from,
    and of the control ticks that used one state (in wall mode, a tick that found no newer
    /odom) the first is taken, as the recomputed error takes the first reference of a stamp.
    """
    te = read_vector3_stamped(reader, interface.TRACKING_ERROR_TOPIC)
    idx = _strictly_increasing(te.stamp_ns)
    te_t = (te.stamp_ns[idx] - base_stamp_ns) * _NS
    vec = te.vector[idx]
    w = (te_t >= window[0]) & (te_t <= window[1])
    if not np.any(w):
        return {}
    return {
        "controller_rms_position_error_m": float(np.sqrt(np.mean(vec[w, 0] ** 2 + vec[w, 1] ** 2))),
        "controller_rms_heading_error_rad": float(np.sqrt(np.mean(wrap(vec[w, 2]) ** 2))),
    }


def _tracking_metrics(
    path: Path,
    t: np.ndarray,
    pose: np.ndarray,
    pose_d: np.ndarray,
    velocity: np.ndarray,
    *,
    velocity_d: np.ndarray,
    desired_speed: float,
    alpha: np.ndarray | None,
    corner_times: np.ndarray | None = None,
) -> tuple[dict[str, float], tuple[float, float] | None]:
    """Tracking metrics, with each caster's swing time, and the cruise interval [stamp s] (None if none).

    Raises
    ------
    AnalysisError
        The metrics cannot be computed (:class:`MetricsError`).
    """
    # Cruise: from the first to the last time the reference is at (99 % of) its peak speed,
    # which leaves out a start and a stop ramp of the trajectory's time scaling.
    speed_d = np.hypot(velocity_d[:, 0], velocity_d[:, 1])
    at_peak = np.flatnonzero(speed_d >= 0.99 * float(np.max(speed_d))) if np.max(speed_d) > 0 else np.zeros(0, int)
    cruise = (float(t[at_peak[0]]), float(t[at_peak[-1]])) if at_peak.size >= 2 else None  # noqa: PLR2004 (a cruise is from one sample to another)
    try:
        common = {"velocity_d": velocity_d, "speed_window": cruise, "corner_times": corner_times}
        m = tracking_metrics(t, pose, pose_d, velocity, desired_speed=desired_speed, alpha=alpha, **common)
        if alpha is not None:
            swings = [
                tracking_metrics(t, pose, pose_d, velocity, alpha=alpha, caster_index=k, **common)[
                    "caster_quarter_turn_time_s"
                ]
                for k in range(alpha.shape[1])
            ]
            for k, s in enumerate(swings):
                m[f"caster{k}_swing_time_s"] = s
            finite = [s for s in swings if math.isfinite(s)]
            m["max_caster_swing_time_s"] = max(finite) if finite else math.nan
    except MetricsError as exc:
        msg = f"{path}: {exc}"
        raise AnalysisError(msg) from exc
    return m, cruise


def _reference_at(
    t: np.ndarray, r_stamp: np.ndarray, r_pose: np.ndarray, r_vel: np.ndarray, pose: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate the reference pose and inertial velocity (T, 3) to the stamps ``t`` [s] of ``pose``."""
    pose_d = np.column_stack([np.interp(t, r_stamp, r_pose[:, k]) for k in range(3)])
    velocity_d = np.column_stack([np.interp(t, r_stamp, r_vel[:, k]) for k in range(3)])
    # The controller may keep phi within (-pi, pi] and the odometry unwrapped: compare mod 2 pi.
    pose_d[:, 2] = pose[:, 2] - wrap(pose[:, 2] - pose_d[:, 2])
    return pose_d, velocity_d


def _path_corner_times(
    reader: BagReader, t: np.ndarray, pose_d: np.ndarray, *, log_end_ns: int, notes: list[str]
) -> np.ndarray | None:
    """Time [stamp s] the goal path's corners, where the reference passes them; None without a path.

    The goal is the controller's ``/controller/plan`` (the path it accepted), else ``/path``:
    the last one received before the window's end ``log_end_ns`` [ns].
    """
    for topic in (interface.PLAN_TOPIC, interface.PATH_TOPIC):
        info = reader.topics.get(topic)
        if info is None or info.message_count == 0 or info.msgtype != "nav_msgs/msg/Path":
            continue
        log_ns, paths = read_paths(reader, topic)
        before = np.flatnonzero(log_ns <= log_end_ns)
        poses = paths[int(before[-1]) if before.size else 0]
        corners = path_corners(poses)
        times = corner_times_from_points(t, pose_d, corners)
        notes.append(f"corners from the path on {topic}: {corners.shape[0]} in the path, {times.size} passed")
        return times
    notes.append(f"no {interface.PLAN_TOPIC} or {interface.PATH_TOPIC}: corners found from the reference's turning")
    return None


def _torque_metrics(
    reader: BagReader,
    m: dict[str, float],
    series: dict[str, np.ndarray],
    notes: list[str],
    *,
    log_window: tuple[float, float],
    base_log_ns: int,
    odom_log_s: np.ndarray,
    odom_stamp_s: np.ndarray,
    lo: float,
    torque_limit: float | None,
) -> None:
    """Add the torque peaks, saturation count and control rate of the window [receive s] to ``m``.

    The torques and their times (mapped to stamp time from the window start) go into ``series``.
    """
    log_lo, log_hi = log_window
    tau_log_ns, tau = read_float64_arrays(reader, interface.COMMAND_TOPIC)
    tau_t = (tau_log_ns - base_log_ns) * _NS
    w = (tau_t >= log_lo) & (tau_t <= log_hi)
    tau_w = tau[w]
    if not tau_w.size:
        return
    mag = np.abs(tau_w)
    m["max_abs_torque_nm"] = float(np.max(mag))
    for k in range(tau_w.shape[1]):
        m[f"wheel{k}_max_abs_torque_nm"] = float(np.max(mag[:, k]))
    m["rms_torque_nm"] = float(np.sqrt(np.mean(tau_w**2)))
    if torque_limit is not None:
        # Saturated commands sit at the limit (clipped); allow rounding of the stored double.
        m["torque_limit_nm"] = float(torque_limit)
        m["saturation_count"] = float(np.count_nonzero(mag >= torque_limit * (1.0 - 1e-9)))
    else:
        notes.append("no torque limit (metadata torque_limit or --torque-limit): saturation not counted")
    for key, value in period_stats(tau_t[w]).items():
        m[f"control_{key}"] = value
    # Send (publish) times: the controller's own timing, without the recorder's.
    _, tau_sent_ns = read_times(reader, interface.COMMAND_TOPIC)
    m["control_send_jitter_ms"] = period_stats((tau_sent_ns[w] - base_log_ns) * _NS)["jitter_ms"]
    # Receive times of the window, mapped back to stamp time for the plots.
    series["tau_t"] = np.interp(tau_t[w], odom_log_s, odom_stamp_s) - lo
    series["tau"] = tau_w


def analyze_bag(  # noqa: PLR0915 (one pass over the open bag; its parts are the helpers above)
    path: Path,
    label: str | None = None,
    *,
    desired_speed: float | None = None,
    torque_limit: float | None = None,
    skip_damaged: bool = False,
) -> BagAnalysis:
    """Metrics of one bag (see the module docstring).

    Parameters
    ----------
    path
        Bag directory or .mcap file.
    label
        Name in the table (default: the bag's ``label`` metadata or its directory name).
    desired_speed
        Nominal path speed [m/s] (default: metadata ``desired_speed``, else the reference's
        peak speed).
    torque_limit
        Torque limit [N m] for the saturation count (default: metadata ``torque_limit``;
        without one the count is not computed).
    skip_damaged
        Analyse a damaged bag without its damaged chunks (noted), instead of raising
        :class:`~asoc_ugv_sim.bag.BagCorruptError`.

    Raises
    ------
    BagError
        Missing, empty, truncated or non-MCAP bag, or a needed topic is missing
        (:class:`BagTopicError`, naming it), or no overlap of odometry and reference.
    """
    notes: list[str] = []
    with BagReader(path, skip_damaged=skip_damaged) as reader:
        if reader.damage:
            notes.append(f"skipped: {describe_damage(reader.damage, reader.start_ns)}")
        absent = _absent_topics(reader, path)
        notes += [f"{t} not in the bag" for t in absent]
        custom = reader.custom_data
        label = label or custom.get("label") or custom.get("controller") or Path(path).name

        odom = read_odometry(reader, interface.ODOM_TOPIC)
        ref = read_odometry(reader, interface.REFERENCE_TOPIC)
        o_idx = _strictly_increasing(odom.stamp_ns)
        r_idx = _strictly_increasing(ref.stamp_ns)
        # Times [s] relative to the first odometry message, from integer ns: float seconds
        # since the epoch would round receive times to ~0.2 us.
        base_stamp, base_log = int(odom.stamp_ns[0]), int(odom.log_time_ns[0])
        o_stamp = (odom.stamp_ns[o_idx] - base_stamp) * _NS
        o_log = (odom.log_time_ns[o_idx] - base_log) * _NS
        r_stamp = (ref.stamp_ns[r_idx] - base_stamp) * _NS
        if r_stamp.size < 2 or o_stamp.size < 2:  # noqa: PLR2004 (a rate needs two stamps)
            which = interface.ODOM_TOPIC if o_stamp.size < 2 else interface.REFERENCE_TOPIC  # noqa: PLR2004 (a rate needs two stamps)
            msg = f"{path}: fewer than 2 distinct stamps on {which}"
            raise AnalysisError(msg)
        lo, hi = _tracking_window(reader, o_log, o_stamp, r_stamp, base_log, notes=notes)
        in_win = (o_stamp >= lo) & (o_stamp <= hi)
        if np.count_nonzero(in_win) < 2:  # noqa: PLR2004 (an overlap needs two samples)
            msg = f"{path}: odometry and reference do not overlap in time (window {lo:.3f}..{hi:.3f} s of stamps)"
            raise AnalysisError(msg)
        sel = o_idx[in_win]
        t = o_stamp[in_win]
        pose = odom.pose[sel]
        velocity = odom.velocity_inertial()[sel]
        r_vel = ref.velocity_inertial()[r_idx]
        pose_d, velocity_d = _reference_at(t, r_stamp, ref.pose[r_idx], r_vel, pose)

        if desired_speed is None:
            desired_speed = _desired_speed(custom, r_vel, notes)
        if torque_limit is None:
            torque_limit = _float(custom, "torque_limit", "asoc_ugv.torque_limit")

        alpha = None
        series: dict[str, np.ndarray] = {}
        if interface.JOINT_STATES_TOPIC not in absent:
            alpha = _caster_headings(
                reader, t, odom_stamp_s=o_stamp, odom_phi=odom.pose[o_idx, 2], base_stamp_ns=base_stamp, notes=notes
            )
            if alpha is not None:
                series["alpha"] = alpha

        log_end_ns = base_log + round(float(np.interp(hi, o_stamp, o_log)) * 1e9)
        corner_times = _path_corner_times(reader, t, pose_d, log_end_ns=log_end_ns, notes=notes)
        m, cruise = _tracking_metrics(
            path, t, pose, pose_d, velocity, velocity_d=velocity_d, desired_speed=desired_speed, alpha=alpha,
            corner_times=corner_times,
        )
        m["desired_speed_mps"] = float(desired_speed)
        if cruise is not None:
            m["cruise_start_s"], m["cruise_end_s"] = cruise[0] - lo, cruise[1] - lo

        # The controller's own error topic, as a cross-check of the recomputed error.
        if interface.TRACKING_ERROR_TOPIC not in absent:
            m.update(_controller_errors(reader, base_stamp_ns=base_stamp, window=(lo, hi)))

        # Torques and the control rate, on the window mapped to receive time.
        if interface.COMMAND_TOPIC not in absent:
            log_window = (float(np.interp(lo, o_stamp, o_log)), float(np.interp(hi, o_stamp, o_log)))
            _torque_metrics(reader, m, series, notes, log_window=log_window, base_log_ns=base_log, odom_log_s=o_log,
                            odom_stamp_s=o_stamp, lo=lo, torque_limit=torque_limit)
        for key, value in period_stats(o_stamp[in_win]).items():
            m[f"odom_{key}"] = value
        m["odom_receive_jitter_ms"] = period_stats(o_log[in_win])["jitter_ms"]

    err = np.hypot(pose[:, 0] - pose_d[:, 0], pose[:, 1] - pose_d[:, 1])
    series.update(
        t=t - lo,
        pose=pose,
        pose_d=pose_d,
        speed=np.hypot(velocity[:, 0], velocity[:, 1]),
        speed_d=np.hypot(velocity_d[:, 0], velocity_d[:, 1]),
        error=err,
    )
    return BagAnalysis(label, Path(path), m, notes, series)


# ---------------------------------------------------------------------------- output

_ROWS: tuple[tuple[str, str, float], ...] = (
    # (metric key, row title, scale for display)
    ("duration_s", "tracking time [s]", 1.0),
    ("rms_position_error_m", "RMS position error [mm]", 1e3),
    ("max_position_error_m", "max position error [mm]", 1e3),
    ("final_position_error_m", "final position error [mm]", 1e3),
    ("rms_heading_error_rad", "RMS heading error [deg]", 180 / math.pi),
    ("max_heading_error_rad", "max heading error [deg]", 180 / math.pi),
    ("controller_rms_position_error_m", "RMS error, controller's topic [mm]", 1e3),
    ("desired_speed_mps", "desired speed [m/s]", 1.0),
    ("rms_speed_mps", "RMS absolute speed, cruise [m/s]", 1.0),
    ("n_corners", "corners", 1.0),
    ("min_corner_speed_pct", "min corner speed [% desired]", 1.0),
    ("time_to_regain_speed_s", "time to regain speed [s]", 1.0),
    ("caster_quarter_turn_time_s", "caster 0 swing time [s]", 1.0),
    ("max_caster_swing_time_s", "slowest caster swing [s]", 1.0),
    ("max_abs_torque_nm", "torque peak [N m]", 1.0),
    ("rms_torque_nm", "RMS torque [N m]", 1.0),
    ("saturation_count", "saturated torque values", 1.0),
    ("control_rate_hz", "control rate [Hz]", 1.0),
    ("control_jitter_ms", "control period jitter [ms]", 1.0),
    ("control_max_period_ms", "control max period [ms]", 1.0),
    ("control_send_jitter_ms", "control send jitter [ms]", 1.0),
    ("odom_rate_hz", "odom (physics) rate [Hz]", 1.0),
    ("odom_jitter_ms", "odom stamp jitter [ms]", 1.0),
    ("odom_receive_jitter_ms", "odom receive jitter [ms]", 1.0),
)


def _fmt(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    if value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):  # noqa: PLR2004 (the range printed without an exponent)
        return f"{value:.3e}"
    return f"{value:.4g}"


def format_table(results: list[BagAnalysis]) -> str:
    """Plain-text table: one row per metric, one column per bag."""
    head = ["metric", *[r.label for r in results]]
    rows = [head]
    for key, title, scale in _ROWS:
        if any(key in r.metrics for r in results):
            rows.append([title, *[_fmt(r.metrics[key] * scale) if key in r.metrics else "-" for r in results]])
    widths = [max(len(row[c]) for row in rows) for c in range(len(head))]
    lines = [
        "  ".join(cell.ljust(widths[c]) if c == 0 else cell.rjust(widths[c]) for c, cell in enumerate(row))
        for row in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _json_value(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def write_json(results: list[BagAnalysis], path: Path) -> None:
    """Metrics as JSON (NaN as null), with each bag's label, path and notes."""
    data = {
        "bags": [
            {
                "label": r.label,
                "path": str(r.path),
                "metrics": {k: _json_value(v) for k, v in r.metrics.items()},
                "notes": r.notes,
            }
            for r in results
        ],
    }
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="analyze",
        description="Tracking metrics, control/physics rates and plots from recorded bags, side by side.",
        epilog="Needs /odom and /controller/reference in each bag; see docs/bags.md.",
    )
    p.add_argument("bags", nargs="+", type=Path, help="bag directories (or .mcap files)")
    p.add_argument("--labels", nargs="+", help="column names, one per bag (default: metadata label or bag name)")
    p.add_argument(
        "--out", type=Path, help="directory for metrics.json and the PNG plots (created; default: none written)"
    )
    p.add_argument("--json", type=Path, help="write the metrics JSON here (default: OUT/metrics.json)")
    p.add_argument(
        "--desired-speed",
        type=float,
        help="nominal path speed [m/s] (default: bag metadata, else peak reference speed)",
    )
    p.add_argument(
        "--torque-limit", type=float, help="torque limit [N m] for the saturation count (default: bag metadata)"
    )
    p.add_argument("--no-plots", action="store_true", help="do not write PNG plots")
    p.add_argument("--skip-damaged", action="store_true",
                   help="analyse a damaged bag without its damaged chunks (default: refuse it, exit 1)")
    add_animation_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the ``analyze`` command line; returns the exit code (see the module docstring)."""
    args = _parser().parse_args(argv)
    if args.labels is not None and len(args.labels) != len(args.bags):
        print(f"analyze: {len(args.labels)} labels for {len(args.bags)} bags", file=sys.stderr)
        return 2
    if args.desired_speed is not None and not args.desired_speed > 0:
        print("analyze: --desired-speed must be > 0 [m/s]", file=sys.stderr)
        return 2
    if args.torque_limit is not None and not args.torque_limit > 0:
        print("analyze: --torque-limit must be > 0 [N m]", file=sys.stderr)
        return 2
    results = []
    for k, bag in enumerate(args.bags):
        try:
            results.append(
                analyze_bag(
                    bag,
                    args.labels[k] if args.labels else None,
                    desired_speed=args.desired_speed,
                    torque_limit=args.torque_limit,
                    skip_damaged=args.skip_damaged,
                ),
            )
        except BagError as exc:
            print(f"analyze: {exc}", file=sys.stderr)
            return 1
    print(format_table(results))
    for r in results:
        for note in r.notes:
            print(f"note [{r.label}]: {note}")
    json_path = args.json or (args.out / "metrics.json" if args.out else None)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        write_json(results, json_path)
        print(f"metrics: {json_path}")
    if args.out and not args.no_plots:
        for p in write_plots(results, args.out):
            print(f"plot: {p}")
    return write_animations(results, args)


if __name__ == "__main__":
    sys.exit(main())
