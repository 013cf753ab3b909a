"""Where a recorded run's tracking begins and ends, in stamp time, and the stamp of each torque command.

Split from :mod:`asoc_ugv_control.analyze`. The window must not depend on when the
recording stopped, nor on how wall-clock receive times map to simulated stamps: a
lock-step run is deterministic, and so must its table be. Both ends are therefore
taken from the controller's own order of publishing: in one control tick it
publishes its status changes first, then the torque command, then the reference
stamped with the state's time (``controller_node``). So

* the window starts at the stamp of the first reference sent at or after the status
  ``tracking`` (the tick that started the path), and
* ends at the stamp of the first reference sent at or after the status ``complete``
  (the tick that found the path complete),

all from the send (publish) times of one process, which the recorder stores per
message. A torque command takes the stamp of the reference sent next, if that is
sent before the next command (the same tick); ticks without a reference (idle) get none.
"""

from __future__ import annotations

import numpy as np

__all__ = ["command_stamps_ns", "is_simulated", "status_window_ns"]

_SIMULATED_MODES = ("lockstep", "sim")
_WALL_MODES = ("wall",)
_SAME_PACE = 0.05  # stamp span within 5 % of the receive span: stamps are wall-clock times
NO_STAMP = -1  # a command sent in a tick without a reference


def _sorted_by_send(sent_ns: np.ndarray, stamp_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(sent_ns, kind="stable")
    return np.asarray(sent_ns, np.int64)[order], np.asarray(stamp_ns, np.int64)[order]


def _first_reference_after(sent_ns: int, ref_sent_ns: np.ndarray, ref_stamp_ns: np.ndarray) -> int | None:
    """Stamp [ns] of the first reference sent at or after ``sent_ns`` (send-sorted arrays), None if none."""
    j = int(np.searchsorted(ref_sent_ns, sent_ns, side="left"))
    return int(ref_stamp_ns[j]) if j < ref_sent_ns.size else None


def status_window_ns(
    texts: list[str],
    status_sent_ns: np.ndarray,
    ref_sent_ns: np.ndarray,
    ref_stamp_ns: np.ndarray,
    *,
    notes: list[str],
) -> tuple[int | None, int | None]:
    """Stamps [ns] of the tick that started tracking and of the one that completed (see the module docstring).

    Parameters
    ----------
    texts, status_sent_ns
        The ``/controller/status`` strings and their send times [ns].
    ref_sent_ns, ref_stamp_ns
        Send times and header stamps [ns] of every ``/controller/reference`` message.
    notes
        Gets a line for each end that cannot be found this way.

    Returns
    -------
    tuple
        ``(start, end)`` [ns of stamp]; either is None where it cannot be found (the caller falls back).
    """
    ref_sent, ref_stamp = _sorted_by_send(ref_sent_ns, ref_stamp_ns)
    starts = [int(s) for s, text in zip(status_sent_ns, texts, strict=True) if text == "tracking"]
    if not starts:
        notes.append("no 'tracking' status: window = span of the reference")
        return None, None
    start = _first_reference_after(starts[0], ref_sent, ref_stamp)
    if start is None:
        notes.append("no reference after the status 'tracking'")
        return None, None
    ends = [int(s) for s, text in zip(status_sent_ns, texts, strict=True) if text == "complete" and s >= starts[0]]
    end = _first_reference_after(ends[0], ref_sent, ref_stamp) if ends else None
    if not ends:
        notes.append("no 'complete' status after 'tracking': window ends with the reference")
    elif end is None:
        notes.append("no reference after the status 'complete': window ends with the reference")
    return start, end


def command_stamps_ns(cmd_sent_ns: np.ndarray, ref_sent_ns: np.ndarray, ref_stamp_ns: np.ndarray) -> np.ndarray:
    """Stamp [ns] of the state each torque command was computed from, or ``NO_STAMP`` (-1); in the commands' order.

    A command's stamp is that of the reference sent next, when no other command is sent in
    between (one tick: command, then reference).
    """
    cmd_sent = np.asarray(cmd_sent_ns, np.int64)
    ref_sent, ref_stamp = _sorted_by_send(ref_sent_ns, ref_stamp_ns)
    out = np.full(cmd_sent.size, NO_STAMP, np.int64)
    if cmd_sent.size == 0 or ref_sent.size == 0:
        return out
    order = np.argsort(cmd_sent, kind="stable")
    sent = cmd_sent[order]
    j = np.searchsorted(ref_sent, sent, side="left")
    has = j < ref_sent.size
    next_cmd = np.append(sent[1:], np.iinfo(np.int64).max)
    ok = has.copy()
    ok[has] = ref_sent[j[has]] < next_cmd[has]
    stamps = np.full(sent.size, NO_STAMP, np.int64)
    stamps[ok] = ref_stamp[j[ok]]
    out[order] = stamps
    return out


def is_simulated(time_mode: str | None, stamp_span_s: float, log_span_s: float, notes: list[str]) -> bool:
    """Whether the stamps are simulated time: the bag's ``time_mode`` metadata, else their pace against receive times.

    A stamp span within 5 % of the receive span is taken for wall-clock stamps (a ``sim``
    run at real-time factor 1 then counts as wall clock, which its rates then are).
    """
    if time_mode in _SIMULATED_MODES:
        return True
    if time_mode in _WALL_MODES:
        return False
    simulated = not (log_span_s > 0 and abs(stamp_span_s / log_span_s - 1.0) <= _SAME_PACE)
    notes.append(
        f"no time_mode in the metadata: stamps taken for {'simulated' if simulated else 'wall-clock'} time "
        f"(stamp span {stamp_span_s:.3f} s, receive span {log_span_s:.3f} s)"
    )
    return simulated
