"""The torque-distribution study of ``reproduce``: paper (eq. (27)) against min_norm and bounded.

For each trajectory of the study (both corner modes, exact-model plant, inverse
dynamics with the exact model) and each distribution, without a limit and
under a per-wheel limit of 1 N m (``paper`` and ``min_norm`` clipped per wheel,
``bounded`` by its QP): peak and RMS wheel torque, RMS and max position error,
max heading error. Runs on the compiled closed loop
(:func:`asoc_ugv_control.closed_loop.simulate_batch`, equal to ``reproduce.simulate``).
Writes ``distribution.json`` and ``torque_distribution.png`` into the output directory.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from asoc_ugv_sim.model import wrap_angle
from asoc_ugv_sim.params import VehicleParams

from .closed_loop import BatchRun, simulate_batch
from .distribution import DISTRIBUTIONS
from .trajectory import Trajectory

__all__ = ["LIMIT", "DistributionRow", "format_distribution_table", "run_distribution_study", "study_main"]

LIMIT = 1.0  # [N m] per-wheel limit of the limited runs


@dataclass(frozen=True)
class DistributionRow:
    """One run: a trajectory, a distribution, with or without the limit."""

    scenario: str
    distribution: str
    limit_nm: float  # math.inf: none
    peak_torque_nm: float
    rms_torque_nm: float  # RMS over ticks and wheels
    rms_position_error_m: float
    max_position_error_m: float
    max_heading_error_rad: float
    limited_count: int  # torques clipped (paper, min_norm) or held at the bound (bounded)


def _row(scenario: str, dist: str, limit: float, run: BatchRun, traj: Trajectory) -> DistributionRow:
    assert run.state is not None  # noqa: S101 (logged runs by construction)
    assert run.tau is not None  # noqa: S101 (logged runs by construction)
    heading_d = traj.sample_many(run.t)[0][:, 2]
    return DistributionRow(
        scenario=scenario, distribution=dist, limit_nm=limit,
        peak_torque_nm=float(run.peak_torque[0]), rms_torque_nm=float(np.sqrt(np.mean(run.tau[0] ** 2))),
        rms_position_error_m=float(run.rms_position_error()[0]),
        max_position_error_m=float(run.max_position_error[0]),
        max_heading_error_rad=float(np.max(np.abs(wrap_angle(run.state[0, :, 2] - heading_d)))),
        limited_count=int(run.saturation_count[0]),
    )


def run_distribution_study(
    params: VehicleParams, trajectories: dict[str, Trajectory]
) -> tuple[list[DistributionRow], dict[tuple[str, str, float], BatchRun]]:
    """Every (trajectory, distribution, limit) run; returns the rows and the logged runs."""
    rows = []
    runs = {}
    for name, traj in trajectories.items():
        for limit in (math.inf, LIMIT):
            for dist in DISTRIBUTIONS:
                run = simulate_batch([traj], params, t_end=traj.duration, torque_limit=limit,
                                     torque_distribution=dist)  # type: ignore[arg-type]
                rows.append(_row(name, dist, limit, run, traj))
                runs[name, dist, limit] = run
    return rows, runs


def format_distribution_table(rows: list[DistributionRow]) -> str:
    """The study as one text table."""
    head = ["scenario", "limit N m", "distribution", "peak tau", "RMS tau", "RMS err mm", "max err mm",
            "max head mrad", "limited"]
    body = [
        [r.scenario, "none" if math.isinf(r.limit_nm) else f"{r.limit_nm:g}", r.distribution,
         f"{r.peak_torque_nm:.3g}", f"{r.rms_torque_nm:.3g}", f"{1e3 * r.rms_position_error_m:.3g}",
         f"{1e3 * r.max_position_error_m:.3g}", f"{1e3 * r.max_heading_error_rad:.3g}", str(r.limited_count)]
        for r in rows
    ]
    widths = [max(len(c) for c in col) for col in zip(head, *body, strict=True)]
    lines = [" | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip() for cells in (head, *body)]
    lines.insert(1, "-+-".join("-" * w for w in widths))
    return "\n".join(lines)


def _plot(out: Path, runs: dict[tuple[str, str, float], BatchRun], trajectories: dict[str, Trajectory]) -> Path:
    import matplotlib  # noqa: PLC0415 (plotting stays out of the study)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (plotting stays out of the study)

    fig, axes = plt.subplots(2, len(trajectories), figsize=(5 * len(trajectories), 7), squeeze=False)
    colors = dict(zip(DISTRIBUTIONS, ("C0", "C1", "C2"), strict=True))
    for col, (name, traj) in enumerate(trajectories.items()):
        for dist in DISTRIBUTIONS:
            free = runs[name, dist, math.inf]
            assert free.tau is not None  # noqa: S101 (logged runs by construction)
            axes[0, col].plot(free.t, np.abs(free.tau[0]).max(axis=1), color=colors[dist], lw=1.0, label=dist)
            lim = runs[name, dist, LIMIT]
            assert lim.state is not None  # noqa: S101 (logged runs by construction)
            pd = traj.sample_many(lim.t)[0]
            err = np.hypot(lim.state[0, :, 0] - pd[:, 0], lim.state[0, :, 1] - pd[:, 1])
            axes[1, col].semilogy(lim.t, np.maximum(err * 1e3, 1e-6), color=colors[dist], lw=1.0, label=dist)
        axes[0, col].set_title(f"{name}: largest wheel torque, no limit")
        axes[0, col].set_ylabel("max |tau_i| [N m]")
        axes[1, col].set_title(f"{name}: position error, limit {LIMIT:g} N m")
        axes[1, col].set_ylabel("position error [mm]")
        for ax in axes[:, col]:
            ax.set_xlabel("t [s]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "torque_distribution.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def study_main(out: Path, params: VehicleParams, scenarios: list, *, plots: bool = True) -> list[DistributionRow]:
    """Run the study on ``reproduce``'s scenarios (blended corners), print its table, write JSON and the plot."""
    trajectories = {
        f"{sc.name} {corner}": Trajectory.from_poses(
            sc.poses, nominal_speed=sc.speed, corner=corner, max_accel=sc.max_accel
        )
        for sc in scenarios
        for corner in ("blend", "impulse")
    }
    rows, runs = run_distribution_study(params, trajectories)
    print("\nTorque distribution (exact plant, ID with the exact model):")
    print(format_distribution_table(rows))
    doc = [{k: (v if not (isinstance(v, float) and math.isinf(v)) else None) for k, v in asdict(r).items()}
           for r in rows]
    (out / "distribution.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {out / 'distribution.json'}")
    if plots:
        print(f"wrote {_plot(out, runs, trajectories)}")
    return rows
