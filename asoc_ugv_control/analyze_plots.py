"""The PNG plots of ``analyze``: XY path, error, speed, heading, caster headings and torques, every bag in each.

Split from :mod:`asoc_ugv_control.analyze` (which re-exports :func:`write_plots`); it reads
only the ``series`` of each :class:`~asoc_ugv_control.analyze.BagAnalysis`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .analyze import BagAnalysis

__all__ = ["write_plots"]


def write_plots(results: list[BagAnalysis], out: Path) -> list[Path]:
    """PNG plots (XY, error, speed, heading, casters, torques) with every bag; returns the paths."""
    import matplotlib as mpl  # noqa: PLC0415

    mpl.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    paths: list[Path] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    fig, ax = plt.subplots(figsize=(6.5, 6))
    for k, r in enumerate(results):
        s = r.series
        if k == 0:
            ax.plot(s["pose_d"][:, 0], s["pose_d"][:, 1], "k--", lw=1.2, label="desired")
        ax.plot(s["pose"][:, 0], s["pose"][:, 1], lw=1.2, label=r.label)
    ax.set(xlabel="X [m]", ylabel="Y [m]", title="path: desired vs actual", aspect="equal")
    ax.grid(alpha=0.3)
    ax.legend()
    save(fig, "xy.png")

    def over_time(
        name: str, title: str, ylabel: str, key: str, scale: float = 1.0, *, desired: str | None = None
    ) -> None:
        fig, ax = plt.subplots(figsize=(8, 4))
        for r in results:
            s = r.series
            (line,) = ax.plot(s["t"], s[key] * scale, lw=1.1, label=r.label)
            if desired is not None:
                several = len(results) > 1
                ax.plot(
                    s["t"],
                    s[desired] * scale,
                    "--",
                    lw=1.0,
                    color=line.get_color() if several else "k",
                    label=f"{r.label} desired" if several else "desired",
                )
        ax.set(xlabel="time in the tracking window [s]", ylabel=ylabel, title=title)
        ax.grid(alpha=0.3)
        ax.legend()
        save(fig, name)

    over_time("error.png", "position error |(X, Y) - (X_d, Y_d)|", "error [mm]", "error", 1e3)
    over_time("speed.png", "absolute speed", "speed [m/s]", "speed", 1.0, desired="speed_d")
    for r in results:
        r.series["phi"] = r.series["pose"][:, 2]
        r.series["phi_d"] = r.series["pose_d"][:, 2]
    over_time("heading.png", "heading phi", "phi [deg]", "phi", 180 / math.pi, desired="phi_d")

    def per_bag(name: str, title: str, ylabel: str, tkey: str, ykey: str, *, scale: float, legend: str) -> None:
        have = [r for r in results if ykey in r.series]
        if not have:
            return
        fig, axes = plt.subplots(len(have), 1, figsize=(8, 3 * len(have)), squeeze=False, sharex=True)
        for ax, r in zip(axes[:, 0], have, strict=True):
            y = r.series[ykey]
            for c in range(y.shape[1]):
                ax.plot(r.series[tkey], y[:, c] * scale, lw=1.0, label=f"{legend}{c}")
            ax.set(ylabel=ylabel, title=f"{title}: {r.label}")
            ax.grid(alpha=0.3)
            ax.legend(fontsize="small", ncol=4)
        axes[-1, 0].set_xlabel("time in the tracking window [s]")
        save(fig, name)

    per_bag(
        "casters.png",
        "absolute caster headings alpha",
        "alpha [deg]",
        "t",
        "alpha",
        scale=180 / math.pi,
        legend="caster ",
    )
    per_bag("torques.png", "wheel torque commands", "torque [N m]", "tau_t", "tau", scale=1.0, legend="wheel ")
    return paths
