"""``reproduce``: the paper's Section III offline, no ROS.

Runs the inverse-dynamics controller (eqs. (32)-(34)) and the kinematic
baseline on the Table II vehicle along the two trajectories of Section III-B
and prints ONE table of the paper's numbers beside ours; writes PNG plots like
Figs. 6-11 and a JSON of every number into ``--out`` (default ``out/reproduce``).

The loop is the direct one a real vehicle would run: the controller at
200 Hz, its torque held (zero-order hold) over five RK4 steps of the plant at
1 kHz (``AsocModel.step``, compiled). The trajectories are reconstructed (the
paper's figures are not in its text), see docs/control.md:

* trajectory 1: ``shapes.make_path("trajectory1")`` (a hexagon with corners
  of 45-67 degrees, 10 m) at 1 m/s;
* the step trajectory: a staircase of three 6 m stairs at 3 m/s, heading
  held at 0.

Each is run with its corners as given (``"impulse"``: velocity jumps, no
feed-forward impulse) and blended (``"blend"``: continuous velocity), on a
plant that follows the paper's model and on one that follows the exact model,
with the controllers: inverse dynamics whose internal model is the paper's or
the exact one, the same with zero-order-hold compensation, and the
kinematic controller.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from asoc_ugv_sim.model import AsocModel
from asoc_ugv_sim.params import VehicleParams, add_vehicle_argument, vehicle_or_report

from .controllers import InverseDynamicsController, KinematicController
from .metrics import jsonable, tracking_metrics
from .shapes import make_path
from .trajectory import Trajectory

__all__ = ["PAPER", "ClosedLoopRun", "aligned_headings", "is_table2", "main", "run_study", "simulate", "vehicle_line"]

Controller = InverseDynamicsController | KinematicController

CONTROL_RATE = 200.0  # [Hz] controller, zero-order hold
PHYSICS_RATE = 1000.0  # [Hz] RK4 steps of the plant
_STILL = 1e-9  # [m/s] a caster point slower than this gives no direction to align with
_INTEGER_TOL = 1e-9  # a rate ratio this close to an integer is that integer

#: The paper's Section III-B numbers, by trajectory and controller ("id" or "kinematic").
PAPER: dict[str, dict[str, dict[str, float]]] = {
    "trajectory1": {
        "id": {"rms_position_error_m": 1.3e-3},
        "kinematic": {"rms_position_error_m": 21.7e-3},
    },
    "step": {
        # "orientation ... with negligible error for both"
        "id": {
            "rms_speed_mps": 3.21,
            "min_corner_speed_pct": 44.0,
            "time_to_regain_speed_s": 1.0,
            "caster_quarter_turn_time_s": 0.5,
            "max_heading_error_rad": 0.0,
        },
        "kinematic": {
            "rms_speed_mps": 3.20,
            "min_corner_speed_pct": 0.0,
            "time_to_regain_speed_s": 1.0,
            "caster_quarter_turn_time_s": 0.5,
            "max_heading_error_rad": 0.0,
        },
    },
}


@dataclass(frozen=True)
class ClosedLoopRun:
    """Logged samples of one closed-loop run, one row per control step (T rows)."""

    t: np.ndarray  # (T,) [s]
    pose: np.ndarray  # (T, 3) X, Y [m], phi [rad]
    velocity: np.ndarray  # (T, 3) inertial [m/s, m/s, rad/s]
    alpha: np.ndarray  # (T, n) absolute caster headings [rad]
    pose_d: np.ndarray  # (T, 3)
    velocity_d: np.ndarray  # (T, 3)
    tau: np.ndarray  # (T, 2n) [N m] commanded (held until the next row)
    saturation_count: int
    compute_time_s: float  # [s] mean time of one controller.compute
    wheel_angles: np.ndarray | None = None  # (T, 2n) [rad], what the wheel encoders turn (sweep's odometry)


def aligned_headings(model: AsocModel, pose: np.ndarray, velocity: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """Caster headings (n,) [rad] aligned with each swivel point's velocity (``hint`` if the vehicle is at rest).

    A trailing caster settles with its wheels rolling along its swivel point's
    velocity; starting there means no initial swivel transient.
    """
    phi = float(pose[2])
    c, s = math.cos(phi), math.sin(phi)
    pts = model.params.mount_points
    out = np.empty(model.n)
    for i, (px, py) in enumerate(pts):
        rx, ry = c * px - s * py, s * px + c * py
        for v in (velocity, hint):
            vx = v[0] - v[2] * ry
            vy = v[1] + v[2] * rx
            if math.hypot(vx, vy) > _STILL:
                out[i] = math.atan2(vy, vx)
                break
        else:
            out[i] = 0.0
    return out


def simulate(
    plant: AsocModel,
    controller: Controller,
    trajectory: Trajectory,
    *,
    t_end: float,
    control_rate: float = 200.0,
    physics_rate: float = 1000.0,
    hold: bool = False,
) -> ClosedLoopRun:
    """Run ``controller`` on ``plant`` along ``trajectory`` from the reference's initial state.

    The controller runs at ``control_rate`` [Hz]; its torque is held (zero-order
    hold) over ``physics_rate / control_rate`` RK4 steps of the plant at
    ``physics_rate`` [Hz]. The plant starts at the reference at ``t = 0``
    (pose and velocity; for ``"impulse"`` corners already moving), casters
    aligned with their swivel points' velocities. ``hold`` samples the
    reference with ``Trajectory.sample(t, hold=1 / control_rate)`` (the
    acceleration averaged over the hold, for a hold-compensated controller).
    """
    sub = physics_rate / control_rate
    if abs(sub - round(sub)) > _INTEGER_TOL or sub < 1:
        msg = f"physics_rate / control_rate must be a positive integer, got {sub}"
        raise ValueError(msg)
    sub = round(sub)
    dt = 1.0 / physics_rate
    steps = round(t_end * control_rate) + 1
    ref0 = trajectory.sample(0.0)
    hint = trajectory.sample(min(trajectory.duration, 0.5)).velocity
    x = plant.initial_state(pose=ref0.position, velocity=ref0.velocity)
    n = plant.n
    x[6 : 6 + n] = aligned_headings(plant, ref0.position, ref0.velocity, hint)
    t = np.arange(steps) / control_rate
    log_x = np.empty((steps, plant.nx))
    log_pd = np.empty((steps, 3))
    log_vd = np.empty((steps, 3))
    log_tau = np.empty((steps, 2 * n))
    controller.reset()
    busy = 0.0
    for k in range(steps):
        ref = trajectory.sample(t[k], hold=1.0 / control_rate) if hold else trajectory.sample(t[k])
        _, omega = plant.caster_rates(x)
        c0 = time.perf_counter()
        tau = controller.compute(x[0:3], x[3:6], x[6 : 6 + n], omega, ref)
        busy += time.perf_counter() - c0
        log_x[k] = x
        log_pd[k] = ref.position
        log_vd[k] = ref.velocity
        log_tau[k] = tau
        plant.step(x, tau, dt, sub)
    return ClosedLoopRun(
        t=t,
        pose=log_x[:, 0:3].copy(),
        velocity=log_x[:, 3:6].copy(),
        alpha=log_x[:, 6 : 6 + n].copy(),
        pose_d=log_pd,
        velocity_d=log_vd,
        tau=log_tau,
        saturation_count=controller.saturation_count,
        compute_time_s=busy / steps,
        wheel_angles=log_x[:, 6 + n :].copy(),
    )


# -- the study ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scenario:
    """One trajectory of Section III-B, as reconstructed."""

    name: str  # "trajectory1" or "step"
    poses: np.ndarray  # (N, 3) untimed path
    speed: float  # [m/s] nominal speed
    max_accel: float  # [m/s^2] of the blends
    label: str


@dataclass(frozen=True)
class ControllerSpec:
    """A controller of the study: how to build it, and which of the paper's controllers it stands for."""

    key: str
    label: str
    paper_key: str  # "id" or "kinematic"
    build: Callable[[VehicleParams], Controller]
    hold: bool = False  # sample the reference with the hold-averaged acceleration


@dataclass
class Row:
    """One run of the study and its metrics."""

    scenario: str
    corner: str
    plant: str
    controller: str
    controller_label: str
    paper_key: str
    metrics: dict[str, float]
    saturation_count: int
    peak_torque_nm: float
    compute_time_us: float
    run: ClosedLoopRun | None = field(default=None, repr=False)


def scenarios(quick: bool = False) -> list[Scenario]:
    """The reconstructed trajectories (``quick``: shorter versions for tests)."""
    step_size, stairs = (6.0, 1) if quick else (6.0, 3)
    t1_size = 0.5 if quick else 1.0
    return [
        Scenario("trajectory1", make_path("trajectory1", size=t1_size), 1.0, 1.0, "trajectory 1"),
        Scenario("step", make_path("step", size=step_size, steps=stairs, heading=0.0), 3.0, 3.0, "step"),
    ]


def controllers() -> list[ControllerSpec]:
    """The controllers of the study; the model variant is the controller's own, independent of the plant."""
    period = 1.0 / CONTROL_RATE
    return [
        ControllerSpec("id_paper", "ID, paper model", "id", lambda p: InverseDynamicsController(AsocModel(p, "paper"))),
        ControllerSpec("id_exact", "ID, exact model", "id", lambda p: InverseDynamicsController(AsocModel(p, "exact"))),
        ControllerSpec(
            "id_exact_zoh",
            "ID, exact model, ZOH comp.",
            "id",
            lambda p: InverseDynamicsController(AsocModel(p, "exact"), hold_period=period),
            hold=True,
        ),
        ControllerSpec(
            "kinematic", "kinematic K_w=2", "kinematic", lambda p: KinematicController(AsocModel(p, "paper"))
        ),
    ]


#: (plant, controller key) pairs run for every trajectory and corner mode
PAIRS: tuple[tuple[str, str], ...] = (
    ("paper", "id_paper"),
    ("paper", "kinematic"),
    ("exact", "id_paper"),
    ("exact", "id_exact"),
    ("exact", "id_exact_zoh"),
    ("exact", "kinematic"),
)

#: softer wheel servos, on trajectory 1 blended, paper plant: how the baseline's error scales with K_w
SERVO_SWEEP: tuple[float, ...] = (0.5, 0.2)


def _run(
    params: VehicleParams, sc: Scenario, corner: str, plant_variant: str, spec: ControllerSpec, *, keep: bool
) -> Row:
    traj = Trajectory.from_poses(sc.poses, nominal_speed=sc.speed, corner=corner, max_accel=sc.max_accel)
    plant = AsocModel(params, plant_variant)
    ctrl = spec.build(params)
    run = simulate(
        plant, ctrl, traj, t_end=traj.duration, control_rate=CONTROL_RATE, physics_rate=PHYSICS_RATE, hold=spec.hold
    )
    m = tracking_metrics(
        run.t,
        run.pose,
        run.pose_d,
        run.velocity,
        desired_speed=sc.speed,
        alpha=run.alpha,
        corner_times=traj.corner_times(),
        speed_window=traj.cruise_window,
    )
    return Row(
        scenario=sc.name,
        corner=corner,
        plant=plant_variant,
        controller=spec.key,
        controller_label=spec.label,
        paper_key=spec.paper_key,
        metrics=m,
        saturation_count=run.saturation_count,
        peak_torque_nm=float(np.max(np.abs(run.tau))),
        compute_time_us=1e6 * run.compute_time_s,
        run=run if keep else None,
    )


def run_study(params: VehicleParams | None = None, *, quick: bool = False) -> list[Row]:
    """Every run of the study (see :data:`PAIRS`, :data:`SERVO_SWEEP`), with logs kept for plotting."""
    params = params or VehicleParams.table2()
    specs = {s.key: s for s in controllers()}
    rows = []
    for sc in scenarios(quick):
        for corner in ("impulse", "blend"):
            for plant_variant, key in PAIRS:
                rows.append(_run(params, sc, corner, plant_variant, specs[key], keep=True))
            if sc.name == "trajectory1" and corner == "blend" and not quick:
                for gain in SERVO_SWEEP:
                    spec = ControllerSpec(
                        f"kinematic_kw{gain:g}",
                        f"kinematic K_w={gain:g}",
                        "kinematic",
                        lambda p, g=gain: KinematicController(AsocModel(p, "paper"), wheel_gain=g),
                    )
                    rows.append(_run(params, sc, corner, "paper", spec, keep=False))
    return rows


# -- output ------------------------------------------------------------------------------------

_COLUMNS: tuple[tuple[str, str, float, str], ...] = (
    # metric key, header, scale, format
    ("rms_position_error_m", "RMS err mm", 1e3, "{:.3g}"),
    ("max_position_error_m", "max err mm", 1e3, "{:.3g}"),
    ("max_heading_error_rad", "max head mrad", 1e3, "{:.2g}"),
    ("rms_speed_mps", "RMS speed m/s", 1.0, "{:.2f}"),
    ("min_corner_speed_pct", "min corner speed %", 1.0, "{:.0f}"),
    ("time_to_regain_speed_s", "regain s", 1.0, "{:.2f}"),
    ("caster_quarter_turn_time_s", "caster turn s", 1.0, "{:.2f}"),
)
_PAPER_PLANT_COMPARED = "paper"  # rows on this plant carry the paper's value beside ours


def _fmt(value: float | None, fmt: str, scale: float) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return fmt.format(value * scale)


def is_table2(params: VehicleParams) -> bool:
    """Whether ``params`` is Table II's vehicle (to rounding of the YAML): the only one the paper's values are for."""
    ours, table2 = params.to_mapping(), VehicleParams.table2().to_mapping()
    return ours.keys() == table2.keys() and all(
        np.shape(ours[k]) == np.shape(table2[k]) and np.allclose(ours[k], table2[k], rtol=1e-9, atol=1e-12)
        for k in ours
    )


def vehicle_line(params: VehicleParams, source: Path | None) -> str:
    """The vehicle a study ran, in one line: its casters, where it came from, whether it is Table II's."""
    where = f"from {source}" if source is not None else "built in (VehicleParams.table2())"
    kind = "Table II's vehicle" if is_table2(params) else "not Table II's vehicle: the paper's values are not shown"
    return f"vehicle: {params.n_casters} casters, {where}; {kind}"


def format_table(rows: list[Row], *, paper_values: bool = True) -> str:
    """The one table: ours, with the paper's value in brackets where the paper reports it (``paper_values``).

    The paper's values are for Table II's vehicle only: pass ``paper_values=False`` for another.
    """
    head = ["trajectory", "corners", "plant", "controller"] + [c[1] for c in _COLUMNS] + ["peak tau N m"]
    body = []
    for r in rows:
        paper = PAPER[r.scenario][r.paper_key] if r.plant == _PAPER_PLANT_COMPARED and r.controller in (
            "id_paper",
            "kinematic",
        ) and paper_values else {}
        cells = [r.scenario, r.corner, r.plant, r.controller_label]
        for key, _, scale, fmt in _COLUMNS:
            text = _fmt(r.metrics.get(key), fmt, scale)
            if key in paper:
                text += f" [{_fmt(paper[key], fmt, scale)}]"
            cells.append(text)
        cells.append(f"{r.peak_torque_nm:.3g}")
        body.append(cells)
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
    line = lambda cells: " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()  # noqa: E731 (a one-line helper of this table)
    out = [line(head), "-+-".join("-" * w for w in widths)]
    out += [line(c) for c in body]
    return "\n".join(out)


def _default_gains(params: VehicleParams) -> dict[str, dict[str, Any]]:
    """The gains the study's controllers run with (their defaults), read back from instances."""
    ident = InverseDynamicsController(AsocModel(params, "exact"))
    kin = KinematicController(AsocModel(params, "exact"))
    return {
        "id": {"kp": ident.kp.tolist(), "kd": ident.kd.tolist()},
        "kinematic": {"kp": kin.kp.tolist(), "wheel_gain": kin.wheel_gain, "servo_sweep": list(SERVO_SWEEP)},
    }


def write_json(path: Path, rows: list[Row], params: VehicleParams, *, quick: bool, elapsed_s: float) -> None:
    """All numbers of the study as JSON (NaN as null)."""
    doc = {
        "settings": {
            "control_rate_hz": CONTROL_RATE,
            "physics_rate_hz": PHYSICS_RATE,
            "integrator": "RK4, zero-order hold of the torque over each control period",
            "quick": quick,
            "vehicle": params.to_mapping(),
            "scenarios": [
                {"name": s.name, "poses": s.poses.tolist(), "nominal_speed_mps": s.speed, "max_accel_mps2": s.max_accel}
                for s in scenarios(quick)
            ],
            "gains": _default_gains(params),
        },
        "paper": PAPER,
        "runs": [
            {
                "trajectory": r.scenario,
                "corners": r.corner,
                "plant": r.plant,
                "controller": r.controller,
                "controller_label": r.controller_label,
                "metrics": r.metrics,
                "saturation_count": r.saturation_count,
                "peak_torque_nm": r.peak_torque_nm,
                "compute_time_us": r.compute_time_us,
            }
            for r in rows
        ],
        "elapsed_s": elapsed_s,
    }
    path.write_text(json.dumps(jsonable(doc), indent=2) + "\n", encoding="utf-8")


def _find(rows: list[Row], scenario: str, corner: str, plant: str, controller: str) -> ClosedLoopRun:
    for r in rows:
        if (r.scenario, r.corner, r.plant, r.controller) == (scenario, corner, plant, controller) and r.run:
            return r.run
    msg = f"no run {scenario}/{corner}/{plant}/{controller}"
    raise KeyError(msg)


def write_plots(out: Path, rows: list[Row]) -> list[Path]:  # noqa: PLR0915 (one figure after the other)
    """PNG figures like the paper's Figs. 6-11, plus the model-mismatch comparison; returns the paths."""
    import matplotlib  # noqa: PLC0415 (plotting stays out of the model and the loop)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (plotting stays out of the model and the loop)

    written: list[Path] = []
    corners = ("impulse", "blend")
    paper_runs = (("id_paper", "inverse dynamics", "C0"), ("kinematic", "kinematic", "C3"))

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    for scenario, prefix in (("trajectory1", "fig6_7_trajectory1"), ("step", "fig8_step")):
        fig, axes = plt.subplots(1, 2, figsize=(11, 5))
        for ax, corner in zip(axes, corners, strict=True):
            ref = _find(rows, scenario, corner, "paper", "id_paper")
            ax.plot(ref.pose_d[:, 0], ref.pose_d[:, 1], "k--", lw=1.2, label="desired")
            for key, label, color in paper_runs:
                run = _find(rows, scenario, corner, "paper", key)
                ax.plot(run.pose[:, 0], run.pose[:, 1], color=color, lw=1.0, label=label)
            ax.set_title(f"{scenario}, corners {corner} (paper-model plant)")
            ax.set_xlabel("X [m]")
            ax.set_ylabel("Y [m]")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        save(fig, f"{prefix}_xy.png")

    def series(
        scenario: str, name: str, ylabel: str, value: Callable[[ClosedLoopRun], np.ndarray], *, log: bool
    ) -> None:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=not log)
        for ax, corner in zip(axes, corners, strict=True):
            for key, label, color in paper_runs:
                run = _find(rows, scenario, corner, "paper", key)
                y = value(run)
                (ax.semilogy if log else ax.plot)(
                    run.t, np.maximum(y, 1e-9) if log else y, color=color, lw=1.0, label=label
                )
            if name.endswith("speed.png"):
                run = _find(rows, scenario, corner, "paper", "id_paper")
                ax.plot(run.t, np.hypot(run.velocity_d[:, 0], run.velocity_d[:, 1]), "k--", lw=1.0, label="desired")
            ax.set_title(f"{scenario}, corners {corner}")
            ax.set_xlabel("t [s]")
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        save(fig, name)

    err = lambda r: np.hypot(r.pose[:, 0] - r.pose_d[:, 0], r.pose[:, 1] - r.pose_d[:, 1]) * 1e3  # noqa: E731 (a one-line helper of these plots)
    series("trajectory1", "fig7_trajectory1_error.png", "position error [mm]", err, log=True)
    # Angles on plots in degrees, as analyze draws them (tables: heading error in mrad in both).
    series("step", "fig9_step_heading.png", "heading phi [deg]", lambda r: np.degrees(r.pose[:, 2]), log=False)
    series(
        "step", "fig10_step_speed.png", "speed [m/s]", lambda r: np.hypot(r.velocity[:, 0], r.velocity[:, 1]), log=False
    )
    series("step", "fig11_step_caster.png", "caster 0 heading alpha [deg]", lambda r: np.degrees(r.alpha[:, 0]),
           log=False)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, scenario in zip(axes, ("trajectory1", "step"), strict=True):
        for (plant, key), color in zip(PAIRS, ("C0", "C3", "C1", "C2", "C4", "C5"), strict=True):
            run = _find(rows, scenario, "blend", plant, key)
            label = next(r.controller_label for r in rows if r.controller == key)
            ax.semilogy(run.t, np.maximum(err(run), 1e-6), color=color, lw=1.0, label=f"{label} / {plant} plant")
        ax.set_title(f"{scenario}, corners blended: model mismatch")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("position error [mm]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    save(fig, "model_mismatch_error.png")
    return written


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="reproduce", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/reproduce"), help="output directory (default out/reproduce)")
    add_vehicle_argument(p)
    p.add_argument("--quick", action="store_true", help="shorter trajectories, no servo sweep (for tests)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    return p


def main(argv: list[str] | None = None) -> int:
    """Console script ``reproduce``."""
    args = _parser().parse_args(argv)
    params = vehicle_or_report(args.params, "reproduce")
    if params is None:
        return 2
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"reproduce: cannot create --out {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    rows = run_study(params, quick=args.quick)
    elapsed = time.perf_counter() - start
    table2 = is_table2(params)
    print(vehicle_line(params, args.params))
    print(format_table(rows, paper_values=table2))
    print(
        ("\n[x]: the paper's value (Section III-B) beside our run of the paper's setting (paper-model plant);"
         " heading [0] stands for the paper's 'negligible', kinematic corner speed [0] for 'approaches zero'."
         if table2 else "")
        + f"\n{len(rows)} runs, controller {CONTROL_RATE:g} Hz ZOH, plant RK4 {PHYSICS_RATE:g} Hz, {elapsed:.1f} s."
        " See docs/control.md for the reconstruction and every difference."
    )
    written = [] if args.no_plots else write_plots(args.out, rows)
    json_path = args.out / "reproduce.json"
    write_json(json_path, rows, params, quick=args.quick, elapsed_s=elapsed)
    print(f"wrote {json_path}" + "".join(f"\nwrote {p}" for p in written))
    from .reproduce_distribution import study_main  # noqa: PLC0415 (the distribution study, its own module)
    study_main(args.out, params, scenarios(args.quick), plots=not args.no_plots)
    return 0


if __name__ == "__main__":
    sys.exit(main())
