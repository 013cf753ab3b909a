"""``analyze``: tracking metrics, rates and plots from recorded bags, side by side.

Usage::

    analyze run_id run_kin --labels inverse_dynamics kinematic --out analysis/

Reads only what is in each bag: ``/odom`` (ground truth), ``/controller/reference``
(desired pose; twist = desired velocity in the desired body frame), and, where present,
``/controller/tracking_error``, ``/joint_states``, ``/wheel_torque_controller/commands``,
``/controller/status`` and the bag's metadata (``custom_data``). Prints a table with one
column per bag, writes ``metrics.json`` and PNG plots into ``--out``.

Time base: header stamps [s] (sim time in the ``sim`` and ``lockstep`` modes), from the
window's first stamp. The tracking window runs from the control tick that started the path
(status ``tracking``) to the one that found it complete (status ``complete``): each end is
the stamp of the reference the controller published in that tick (:mod:`.analysis_window`),
clipped to where the reference exists; without status messages it is the span of the
reference. It does not depend on when the recording stopped, so the same lock-step run
gives the same table. Metrics are sampled at the odometry stamps in the window, with the
reference interpolated linearly to them.

Speeds: ``rms_speed_mps`` is taken over the cruise, from the first to the last time the
reference is at 99 % of its peak speed (without the start and stop ramps); corner speeds
are in percent of the desired speed (``--desired-speed``, else the bag's ``desired_speed``
metadata, else the reference's peak speed).

Rates: in simulated time (metadata ``time_mode`` lockstep or sim, else judged from the pace
of the stamps against the receive times) each torque command takes the stamp of its tick
(the reference published after it), which gives the simulated control rate and jitter; the
commands of the window are those ticks. In wall-clock runs the commands of the window are
those received in it. Either way the receive (log) times give the wall-clock rate and
jitter (in lock-step: messages per wall second) and the send (publish) times the send
jitter (the controller's own timing, without the recorder's); the odometry publish rate
comes from the ``/odom`` stamps. Jitter is the standard deviation of the period [ms]. The
table leaves the wall-clock rows out of a simulated run's column (they vary from run to
run); ``metrics.json`` has them all.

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

from .analysis_window import NO_STAMP, command_stamps_ns, is_simulated, status_window_ns
from .analyze_plots import write_plots
from .analyze_table import format_table, write_json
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
    "write_json",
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
    simulated: bool = False  # stamps in simulated time (lock-step, sim): wall-clock rows left out of the table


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


def _tracking_window_ns(reader: BagReader, ref_stamp_ns: np.ndarray, ref_sent_ns: np.ndarray, *,
                        notes: list[str]) -> tuple[int, int]:
    """Window [stamp ns] of the tracking run: the ticks of status tracking..complete, clipped to the reference.

    Both ends are stamps of recorded references (:mod:`.analysis_window`), so the window does
    not move with when the recording stopped. Send times, not receive times: a latched status
    published before the recorder joined is received (logged) late but keeps its send time.
    """
    lo, hi = int(np.min(ref_stamp_ns)), int(np.max(ref_stamp_ns))
    if interface.STATUS_TOPIC not in reader.topics or reader.topics[interface.STATUS_TOPIC].message_count == 0:
        notes.append("no /controller/status: window = span of the reference")
        return lo, hi
    _, texts = read_strings(reader, interface.STATUS_TOPIC)
    _, sent_ns = read_times(reader, interface.STATUS_TOPIC)
    start, end = status_window_ns(texts, sent_ns, ref_sent_ns, ref_stamp_ns, notes=notes)
    return max(lo, start) if start is not None else lo, min(hi, end) if end is not None else hi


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


def _command_window(
    reader: BagReader, ref_sent_ns: np.ndarray, ref_stamp_ns: np.ndarray, window_ns: tuple[int, int], *,
    simulated: bool, odom_log_ns: np.ndarray, odom_stamp_ns: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The torque commands of the window: mask (C,), their stamps [ns] and send times [ns] (all commands).

    Simulated time: each command takes the stamp of its tick's reference (:func:`command_stamps_ns`),
    so that the same run selects the same commands. Wall clock: the receive times, mapped to
    stamp time through ``/odom`` (the commands have no header).
    """
    tau_log_ns, tau_sent_ns = read_times(reader, interface.COMMAND_TOPIC)
    if simulated:
        stamp_ns = command_stamps_ns(tau_sent_ns, ref_sent_ns, ref_stamp_ns)
        paired = stamp_ns != NO_STAMP
    else:
        base_log, base_stamp = int(odom_log_ns[0]), int(odom_stamp_ns[0])
        o_log, o_stamp = (odom_log_ns - base_log) * _NS, (odom_stamp_ns - base_stamp) * _NS
        tau_log_s = (tau_log_ns - base_log) * _NS
        stamp_ns = base_stamp + np.round(np.interp(tau_log_s, o_log, o_stamp) * 1e9).astype(np.int64)
        edges = [(window_ns[0] - base_stamp) * _NS, (window_ns[1] - base_stamp) * _NS]
        log_lo, log_hi = np.interp(edges, o_stamp, o_log)
        paired = (tau_log_s >= log_lo) & (tau_log_s <= log_hi)
    w = paired & (stamp_ns >= window_ns[0]) & (stamp_ns <= window_ns[1])
    return w, stamp_ns, tau_sent_ns


def _torque_metrics(
    reader: BagReader,
    m: dict[str, float],
    series: dict[str, np.ndarray],
    notes: list[str],
    *,
    commands: tuple[np.ndarray, np.ndarray, np.ndarray],
    base_stamp_ns: int,
    simulated: bool,
    torque_limit: float | None,
) -> None:
    """Add the torque peaks, saturation count and control rate of the window's commands to ``m``.

    The torques and their times [s of stamp from the window start] go into ``series``.
    """
    w, stamp_ns, sent_ns = commands
    tau_log_ns, tau = read_float64_arrays(reader, interface.COMMAND_TOPIC)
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
    t_stamp = (stamp_ns[w] - base_stamp_ns) * _NS
    if simulated:  # one command per tick, at the stamps of the simulated clock
        sim = period_stats(t_stamp)
        m["control_rate_sim_hz"], m["control_jitter_sim_ms"] = sim["rate_hz"], sim["jitter_ms"]
    # Receive times: messages per wall second (in lock-step, how fast the loop ran).
    for key, value in period_stats((tau_log_ns[w] - tau_log_ns[0]) * _NS).items():
        m[f"control_{key}"] = value
    # Send (publish) times: the controller's own timing, without the recorder's.
    m["control_send_jitter_ms"] = period_stats((sent_ns[w] - sent_ns[0]) * _NS)["jitter_ms"]
    series["tau_t"] = t_stamp
    series["tau"] = tau_w


def _odom_rates(stamp_s: np.ndarray, log_s: np.ndarray) -> dict[str, float]:
    """Publish rate and jitter of ``/odom`` from its stamps [s], and its receive jitter from the log times [s]."""
    out = {f"odom_{key}": value for key, value in period_stats(stamp_s).items()}
    out["odom_receive_jitter_ms"] = period_stats(log_s)["jitter_ms"]
    return out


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
        _, ref_sent_ns = read_times(reader, interface.REFERENCE_TOPIC)
        o_idx = _strictly_increasing(odom.stamp_ns)
        r_idx = _strictly_increasing(ref.stamp_ns)
        if r_idx.size < 2 or o_idx.size < 2:  # noqa: PLR2004 (a rate needs two stamps)
            which = interface.ODOM_TOPIC if o_idx.size < 2 else interface.REFERENCE_TOPIC  # noqa: PLR2004 (a rate needs two stamps)
            msg = f"{path}: fewer than 2 distinct stamps on {which}"
            raise AnalysisError(msg)
        # Times [s] from the window's first stamp, from integer ns: float seconds since the epoch
        # would round receive times to ~0.2 us, and a base that moved with the start of the
        # recording would move the round-off of every metric with it.
        window_ns = _tracking_window_ns(reader, ref.stamp_ns, ref_sent_ns, notes=notes)
        base_stamp, base_log = window_ns[0], int(odom.log_time_ns[0])
        o_stamp = (odom.stamp_ns[o_idx] - base_stamp) * _NS
        o_log = (odom.log_time_ns[o_idx] - base_log) * _NS
        r_stamp = (ref.stamp_ns[r_idx] - base_stamp) * _NS
        hi = (window_ns[1] - base_stamp) * _NS
        in_win = (o_stamp >= 0.0) & (o_stamp <= hi)
        if np.count_nonzero(in_win) < 2:  # noqa: PLR2004 (an overlap needs two samples)
            msg = f"{path}: odometry and reference do not overlap in time (window 0..{hi:.3f} s of stamps)"
            raise AnalysisError(msg)
        simulated = is_simulated(custom.get("time_mode"), float(o_stamp[-1] - o_stamp[0]),
                                 float(o_log[-1] - o_log[0]), notes)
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
            m["cruise_start_s"], m["cruise_end_s"] = cruise

        # The controller's own error topic, as a cross-check of the recomputed error.
        if interface.TRACKING_ERROR_TOPIC not in absent:
            m.update(_controller_errors(reader, base_stamp_ns=base_stamp, window=(0.0, hi)))
        # Torques and the control rate of the window's commands.
        if interface.COMMAND_TOPIC not in absent:
            commands = _command_window(reader, ref_sent_ns, ref.stamp_ns, window_ns, simulated=simulated,
                                       odom_log_ns=odom.log_time_ns[o_idx], odom_stamp_ns=odom.stamp_ns[o_idx])
            _torque_metrics(reader, m, series, notes, commands=commands, base_stamp_ns=base_stamp,
                            simulated=simulated, torque_limit=torque_limit)
        m.update(_odom_rates(o_stamp[in_win], o_log[in_win]))

    err = np.hypot(pose[:, 0] - pose_d[:, 0], pose[:, 1] - pose_d[:, 1])
    series.update(
        t=t,
        pose=pose,
        pose_d=pose_d,
        speed=np.hypot(velocity[:, 0], velocity[:, 1]),
        speed_d=np.hypot(velocity_d[:, 0], velocity_d[:, 1]),
        error=err,
    )
    return BagAnalysis(label, Path(path), m, notes, series, simulated=simulated)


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
