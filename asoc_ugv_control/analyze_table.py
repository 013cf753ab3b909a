"""The printed table and the JSON of ``analyze``: one row per metric, one column per bag.

Split from :mod:`asoc_ugv_control.analyze` (which re-exports :func:`format_table` and
:func:`write_json`). Each row says what it measures and on which clock: a run in
simulated time (lock-step, sim) shows its rates from the header stamps ("simulated");
the wall-clock rows (receive and send times, which vary from run to run of the same
lock-step run) are left out of such a run's column and kept in ``metrics.json``, so
that the same run prints the same table every time.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .analyze import BagAnalysis

__all__ = ["ROWS", "format_table", "write_json"]

#: (metric key, row title, scale for display, wall clock only). ``{stamps}`` in a title is
#: "simulated" when every bag of the table is in simulated time, else "stamp time".
ROWS: tuple[tuple[str, str, float, bool], ...] = (
    ("duration_s", "tracking time [s]", 1.0, False),
    ("rms_position_error_m", "RMS position error [mm]", 1e3, False),
    ("max_position_error_m", "max position error [mm]", 1e3, False),
    ("final_position_error_m", "final position error [mm]", 1e3, False),
    ("rms_heading_error_rad", "RMS heading error [mrad]", 1e3, False),
    ("max_heading_error_rad", "max heading error [mrad]", 1e3, False),
    ("controller_rms_position_error_m", "RMS error, controller's topic [mm]", 1e3, False),
    ("desired_speed_mps", "desired speed [m/s]", 1.0, False),
    ("rms_speed_mps", "RMS absolute speed, cruise [m/s]", 1.0, False),
    ("n_corners", "corners", 1.0, False),
    ("min_corner_speed_pct", "min corner speed [% desired]", 1.0, False),
    ("time_to_regain_speed_s", "time to regain speed [s]", 1.0, False),
    ("caster_quarter_turn_time_s", "caster 0 swing time [s]", 1.0, False),
    ("max_caster_swing_time_s", "slowest caster swing [s]", 1.0, False),
    ("max_abs_torque_nm", "torque peak [N m]", 1.0, False),
    ("rms_torque_nm", "RMS torque [N m]", 1.0, False),
    ("saturation_count", "saturated torque values", 1.0, False),
    ("control_rate_sim_hz", "control rate, simulated [Hz]", 1.0, False),
    ("control_jitter_sim_ms", "control period jitter, simulated [ms]", 1.0, False),
    ("control_rate_hz", "control rate, wall clock [Hz]", 1.0, True),
    ("control_jitter_ms", "control period jitter, wall clock [ms]", 1.0, True),
    ("control_max_period_ms", "control max period, wall clock [ms]", 1.0, True),
    ("control_send_jitter_ms", "control send jitter, wall clock [ms]", 1.0, True),
    ("odom_rate_hz", "odom publish rate, {stamps} [Hz]", 1.0, False),
    ("odom_jitter_ms", "odom stamp jitter [ms]", 1.0, False),
    ("odom_receive_jitter_ms", "odom receive jitter, wall clock [ms]", 1.0, True),
)


_ROUND_OFF = 1e-9  # a shown value below this is floating-point round-off of a zero (a jitter of exact 5 ms steps)


def _fmt(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    if abs(value) < _ROUND_OFF:
        return "0"
    if value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):  # noqa: PLR2004 (the range printed without an exponent)
        return f"{value:.3e}"
    return f"{value:.4g}"


def format_table(results: list[BagAnalysis]) -> str:
    """Plain-text table: one row per metric, one column per bag (wall-clock rows not for simulated runs)."""
    head = ["metric", *[r.label for r in results]]
    rows = [head]
    stamps = "simulated" if results and all(r.simulated for r in results) else "stamp time"
    for key, title, scale, wall in ROWS:
        shown = [key in r.metrics and not (wall and r.simulated) for r in results]
        if any(shown):
            cells = [_fmt(r.metrics[key] * scale) if s else "-" for r, s in zip(results, shown, strict=True)]
            rows.append([title.format(stamps=stamps), *cells])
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
    """Metrics as JSON (NaN as null), with each bag's label, path, clock and notes."""
    data = {
        "bags": [
            {
                "label": r.label,
                "path": str(r.path),
                "simulated_time": r.simulated,
                "metrics": {k: _json_value(v) for k, v in r.metrics.items()},
                "notes": r.notes,
            }
            for r in results
        ],
    }
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
