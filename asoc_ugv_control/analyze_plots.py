"""The PNG plots of ``analyze``: XY path, error, speed, heading, caster headings and torques, every bag in each.

Split from :mod:`asoc_ugv_control.analyze` (which re-exports :func:`write_plots`); it reads
only the ``series`` of each :class:`~asoc_ugv_control.analyze.BagAnalysis`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from asoc_ugv_sim import interface

if TYPE_CHECKING:
    from .analyze import BagAnalysis

__all__ = ["min_span_limits", "wheel_labels", "write_plots"]

_MIN_HEADING_SPAN = 2.0  # [deg] a heading axis spans at least +-1 deg: round-off (1e-15) is not drawn as a signal


def min_span_limits(values: list[np.ndarray], span: float) -> tuple[float, float] | None:
    """Axis limits of at least ``span`` around the data's middle, or None when the data spans more already."""
    finite = [v[np.isfinite(v)] for v in values]
    finite = [v for v in finite if v.size]
    if not finite:
        return None
    lo, hi = min(float(np.min(v)) for v in finite), max(float(np.max(v)) for v in finite)
    if hi - lo >= span:
        return None
    mid = 0.5 * (lo + hi)
    return mid - 0.5 * span, mid + 0.5 * span


def wheel_labels(n_wheels: int) -> list[str]:
    """Labels of the 2n torque columns by caster and side: ``c0 R``, ``c0 L``, ``c1 R``, ... (interface order)."""
    sides = [side[0].upper() for side in interface.WHEEL_SIDES]
    return [f"c{k // len(sides)} {sides[k % len(sides)]}" for k in range(n_wheels)]


@dataclass
class _Plots:
    """The figures of one ``write_plots`` call: pyplot, the bags, the output directory, what was written."""

    plt: Any
    results: list[BagAnalysis]
    out: Path
    paths: list[Path] = field(default_factory=list)

    def save(self, fig: Any, name: str) -> None:
        fig.tight_layout()
        p = self.out / name
        fig.savefig(p, dpi=110)
        self.plt.close(fig)
        self.paths.append(p)

    def over_time(
        self, name: str, title: str, ylabel: str, key: str, *, scale: float = 1.0, desired: str | None = None,
        min_span: float = 0.0,
    ) -> None:
        """One plot over the tracking window with every bag (and the desired series)."""
        fig, ax = self.plt.subplots(figsize=(8, 4))
        drawn = []
        several = len(self.results) > 1
        for r in self.results:
            s = r.series
            drawn.append(s[key] * scale)
            (line,) = ax.plot(s["t"], s[key] * scale, lw=1.1, label=r.label)
            if desired is not None:
                drawn.append(s[desired] * scale)
                ax.plot(s["t"], s[desired] * scale, "--", lw=1.0, color=line.get_color() if several else "k",
                        label=f"{r.label} desired" if several else "desired")
        limits = min_span_limits(drawn, min_span) if min_span > 0 else None
        if limits is not None:
            ax.set_ylim(*limits)
        ax.set(xlabel="time in the tracking window [s]", ylabel=ylabel, title=title)
        ax.grid(alpha=0.3)
        ax.legend()
        self.save(fig, name)

    def per_bag(self, name: str, title: str, ylabel: str, keys: tuple[str, str], *, scale: float,
                labels: Callable[[int], list[str]]) -> None:
        """One panel per bag, one line per column of the series ``keys[1]`` over ``keys[0]``, named by ``labels``."""
        tkey, ykey = keys
        have = [r for r in self.results if ykey in r.series]
        if not have:
            return
        # The legend beside the axes, not over the data (the torque peaks are at the corners).
        fig, axes = self.plt.subplots(len(have), 1, figsize=(9, 3 * len(have)), squeeze=False, sharex=True)
        for ax, r in zip(axes[:, 0], have, strict=True):
            y = r.series[ykey]
            for c, text in enumerate(labels(y.shape[1])):
                ax.plot(r.series[tkey], y[:, c] * scale, lw=1.0, label=text)
            ax.set(ylabel=ylabel, title=f"{title}: {r.label}")
            ax.grid(alpha=0.3)
            ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        axes[-1, 0].set_xlabel("time in the tracking window [s]")
        self.save(fig, name)


def write_plots(results: list[BagAnalysis], out: Path) -> list[Path]:
    """PNG plots (XY, error, speed, heading, casters, torques) with every bag; returns the paths."""
    import matplotlib as mpl  # noqa: PLC0415 (lazy: only the plots need matplotlib)

    mpl.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (lazy: only the plots need matplotlib)

    plots = _Plots(plt, results, out)
    fig, ax = plt.subplots(figsize=(6.5, 6))
    for k, r in enumerate(results):
        s = r.series
        if k == 0:
            ax.plot(s["pose_d"][:, 0], s["pose_d"][:, 1], "k--", lw=1.2, label="desired")
        ax.plot(s["pose"][:, 0], s["pose"][:, 1], lw=1.2, label=r.label)
    ax.set(xlabel="X [m]", ylabel="Y [m]", title="path: desired vs actual", aspect="equal")
    ax.grid(alpha=0.3)
    ax.legend()
    plots.save(fig, "xy.png")

    plots.over_time("error.png", "position error |(X, Y) - (X_d, Y_d)|", "error [mm]", "error", scale=1e3)
    plots.over_time("speed.png", "absolute speed", "speed [m/s]", "speed", desired="speed_d")
    for r in results:
        r.series["phi"] = r.series["pose"][:, 2]
        r.series["phi_d"] = r.series["pose_d"][:, 2]
    plots.over_time("heading.png", "heading phi", "phi [deg]", "phi", scale=180 / math.pi, desired="phi_d",
                    min_span=_MIN_HEADING_SPAN)
    plots.per_bag("casters.png", "absolute caster headings alpha", "alpha [deg]", ("t", "alpha"),
                  scale=180 / math.pi, labels=lambda n: [f"caster {k}" for k in range(n)])
    plots.per_bag("torques.png", "wheel torque commands (c = caster, R/L = right/left wheel)", "torque [N m]",
                  ("tau_t", "tau"), scale=1.0, labels=wheel_labels)
    return plots.paths
