"""What ``sweep`` runs: the parameters it can vary, the grid and Monte Carlo expansion, the seeds, one run.

ROS-free and Dask-free (the console script :mod:`asoc_ugv_control.sweep` distributes
:func:`run_one` over a cluster). A study is a list of runs, each a dict of concrete
values (:class:`RunSpec`): the grid's Cartesian product, times ``samples`` Monte Carlo
draws made here, in the calling process, from ``seed``. A run is then a pure function
of its values, so where it runs (which worker, which cluster) cannot change its result.

Names (:data:`KNOBS`)
    * controller: ``controller_type``, ``model`` (the controller's internal model),
      ``kp``, ``kd``, ``hold_compensation``, ``kinematic_kp``, ``wheel_gain``,
      ``kinematic_feedforward``, ``torque_limit`` (0: none), ``control_rate``,
      ``max_accel``, ``max_yaw_accel`` (as the controller node's parameters);
    * path: ``shape``, ``speed``, ``size``, ``steps``, ``corner``, ``heading`` (as run_demo's options);
    * plant: ``plant_model`` (the plant's dynamics variant);
    * vehicle: every ``VehicleParams`` field (``chassis_mass``, ``caster_mass``, ...). In a grid,
      ``NAME`` is the vehicle (plant and controller model alike: a design variant) and
      ``plant.NAME`` the plant only (the controller's model stays nominal: a model error).
      A list parameter (``caster_mount_radius``) takes one value for every caster;
    * sensors: ``encoder_counts_per_rev``, ``wheel_radius_error`` (one value: every wheel),
      ``wheel_slip_noise``, see :mod:`asoc_ugv_sim.sensors`.

Monte Carlo (``--mc NAME=REL``)
    The *plant's* vehicle parameter is drawn, the controller's model stays nominal:
    ``p = p0 (1 + REL z)`` with ``z`` standard normal clipped to +-3 (``distribution
    "normal"``, the default) or uniform on [-1, 1] (``"uniform"``); a list parameter is
    drawn per element. ``wheel_radius_error=REL`` draws each wheel's relative radius error
    as ``REL z``. Sample ``j``'s draws of ``NAME`` come from
    ``SeedSequence(seed, spawn_key=(j, crc32(NAME)))`` (``SeedSequence(seed).spawn``'s
    children, one stream per name), its sensor noise seed from ``spawn_key=(j, 0)``: every
    grid point sees the same draws (common random numbers), and adding a name leaves the
    other names' draws as they were.
"""

from __future__ import annotations

import difflib
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import product
from typing import Any

import numpy as np

from asoc_ugv_sim.model import AsocModel
from asoc_ugv_sim.params import _ARRAYS, _SCALARS, ParameterError, VehicleParams
from asoc_ugv_sim.sensors import SensorConfig, dead_reckoning

from .controllers import InverseDynamicsController, KinematicController
from .metrics import tracking_metrics
from .reproduce import PHYSICS_RATE, simulate
from .shapes import SHAPES, make_path
from .trajectory import Trajectory

__all__ = [
    "DEFAULTS",
    "KNOBS",
    "METRICS",
    "Knob",
    "RunSpec",
    "SweepError",
    "draw",
    "expand",
    "flat_values",
    "knob",
    "parse_grid",
    "parse_mc",
    "run_one",
    "sample_seed",
    "value_columns",
]

DISTRIBUTIONS = ("normal", "uniform")
_CLIP = 3.0  # normal draws clipped to +-3 sd, so that a positive parameter stays positive for REL < 1/3
_INTEGER_TOL = 1e-9
_FALSE = ("false", "0", "no", "off")
_TRUE = ("true", "1", "yes", "on")


class SweepError(ValueError):
    """A bad ``--grid`` or ``--mc`` name or value; the message says which and suggests the nearest name."""


@dataclass(frozen=True)
class Knob:
    """A parameter ``sweep`` can vary: where it acts and what values it takes."""

    name: str
    group: str  # "controller", "path", "plant", "vehicle", "sensor"
    kind: str  # "float", "int", "bool", "choice"
    lo: float | None = None  # inclusive
    gt: float | None = None  # strict
    hi: float | None = None
    choices: tuple[str, ...] = ()
    mc: bool = False  # may be drawn by --mc

    def parse(self, text: str) -> Any:
        """One value from its text, checked (SweepError naming the knob)."""
        t = text.strip()
        if self.kind == "choice":
            if t not in self.choices:
                close = difflib.get_close_matches(t, self.choices, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise SweepError(f"{self.name}: {t!r} is not one of {', '.join(self.choices)}{hint}")
            return t
        if self.kind == "bool":
            if t.lower() not in _TRUE + _FALSE:
                raise SweepError(f"{self.name}: {t!r} is not true or false")
            return t.lower() in _TRUE
        try:
            value: float = int(t) if self.kind == "int" else float(t)
        except ValueError:
            what = "an integer" if self.kind == "int" else "a number"
            raise SweepError(f"{self.name}: {t!r} is not {what}") from None
        self.check(value)
        return value

    def check(self, value: float) -> None:
        """Range check of a number (SweepError naming the knob)."""
        if not math.isfinite(value):
            raise SweepError(f"{self.name}: must be finite, got {value!r}")
        if self.gt is not None and not value > self.gt:
            raise SweepError(f"{self.name}: must be > {self.gt:g}, got {value!r}")
        if self.lo is not None and value < self.lo:
            raise SweepError(f"{self.name}: must be >= {self.lo:g}, got {value!r}")
        if self.hi is not None and value > self.hi:
            raise SweepError(f"{self.name}: must be <= {self.hi:g}, got {value!r}")


def _vehicle_knobs() -> list[Knob]:
    out = []
    for name, (_, _, rule) in _SCALARS.items():
        out.append(Knob(name, "vehicle", "float", gt=0.0 if rule == "gt0" else None,
                        lo=0.0 if rule == "ge0" else None, mc=True))
    out += [Knob(name, "vehicle", "float", mc=True) for name in _ARRAYS]
    return out


#: every name ``sweep`` takes, by name (``plant.NAME`` is a vehicle knob's plant-only form)
KNOBS: dict[str, Knob] = {k.name: k for k in [
    Knob("controller_type", "controller", "choice", choices=("inverse_dynamics", "kinematic")),
    Knob("model", "controller", "choice", choices=("exact", "paper")),
    Knob("kp", "controller", "float", gt=0.0, hi=1e6),
    Knob("kd", "controller", "float", lo=0.0, hi=1e6),
    Knob("hold_compensation", "controller", "bool"),
    Knob("kinematic_kp", "controller", "float", lo=0.0, hi=1e6),
    Knob("wheel_gain", "controller", "float", gt=0.0, hi=1e6),
    Knob("kinematic_feedforward", "controller", "bool"),
    Knob("torque_limit", "controller", "float", lo=0.0, hi=1e6),
    Knob("control_rate", "controller", "float", gt=0.0, hi=PHYSICS_RATE),
    Knob("max_accel", "controller", "float", gt=0.0, hi=1000.0),
    Knob("max_yaw_accel", "controller", "float", gt=0.0, hi=1000.0),
    Knob("shape", "path", "choice", choices=SHAPES),
    Knob("speed", "path", "float", gt=0.0, hi=100.0),
    Knob("size", "path", "float", gt=0.0, hi=1e4),
    Knob("steps", "path", "int", lo=1, hi=1000),
    Knob("corner", "path", "choice", choices=("blend", "impulse")),
    Knob("heading", "path", "float", lo=-math.pi, hi=math.pi),
    Knob("plant_model", "plant", "choice", choices=("exact", "paper")),
    *_vehicle_knobs(),
    Knob("encoder_counts_per_rev", "sensor", "int", lo=0, hi=2**30),
    Knob("wheel_radius_error", "sensor", "float", gt=-0.5, hi=0.49, mc=True),
    Knob("wheel_slip_noise", "sensor", "float", lo=0.0, hi=10.0),
]}

#: the defaults of a run: the controller node's, run_demo's path, ideal sensors
DEFAULTS: dict[str, Any] = {
    "controller_type": "inverse_dynamics", "model": "exact", "kp": 3.0, "kd": 1.0, "hold_compensation": False,
    "kinematic_kp": 3.0, "wheel_gain": 2.0, "kinematic_feedforward": False, "torque_limit": 0.0,
    "control_rate": 200.0, "max_accel": 3.0, "max_yaw_accel": 2.0,
    "shape": "step", "speed": 3.0, "size": 6.0, "steps": 3, "corner": "blend", "heading": 0.0,
    "plant_model": "exact", "encoder_counts_per_rev": 0, "wheel_radius_error": 0.0, "wheel_slip_noise": 0.0,
}

#: the result columns of a run, in order
METRICS: tuple[str, ...] = (
    "rms_position_error_mm", "max_position_error_mm", "final_position_error_mm", "max_heading_error_mrad",
    "peak_torque_nm", "saturations", "completed", "odom_final_error_mm", "odom_max_error_mm", "error",
)


def knob(name: str) -> Knob:
    """The knob of ``name`` (``plant.NAME`` for a vehicle knob's plant-only form); SweepError with a hint."""
    base = name.removeprefix("plant.")
    k = KNOBS.get(base)
    if k is not None and (base == name or k.group == "vehicle"):
        return k
    if k is not None:
        raise SweepError(f"unknown parameter {name!r} (plant. takes a vehicle parameter; {base!r} is a {k.group} one)")
    names = [*KNOBS, *(f"plant.{n}" for n, v in KNOBS.items() if v.group == "vehicle")]
    close = difflib.get_close_matches(name, names, n=1)
    hint = f"did you mean {close[0]!r}?" if close else "see sweep --help"
    raise SweepError(f"unknown parameter {name!r} ({hint})")


def parse_assignment(text: str, option: str) -> tuple[str, str]:
    """Split ``NAME=VALUE`` (SweepError if there is no ``=`` or no value)."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip() or not value.strip():
        raise SweepError(f"{option} {text!r}: expected NAME=VALUE")
    return name.strip(), value.strip()


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``NAME=V1,V2,...`` (or ``NAME=LO:HI:N``, N values evenly spaced) for each ``--grid``, checked."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        name, text = parse_assignment(item, "--grid")
        k = knob(name)
        if name in grid:
            raise SweepError(f"--grid {name}: given twice")
        parts = text.split(":")
        if len(parts) == 3 and k.kind in ("float", "int"):  # noqa: PLR2004 (LO:HI:N)
            lo, hi = k.parse(parts[0]), k.parse(parts[1])
            try:
                count = int(parts[2])
            except ValueError:
                raise SweepError(f"--grid {name}: N of LO:HI:N must be an integer, got {parts[2]!r}") from None
            if count < 1:
                raise SweepError(f"--grid {name}: N of LO:HI:N must be >= 1, got {count}")
            raw = np.linspace(lo, hi, count)
            values = sorted({round(v) for v in raw}) if k.kind == "int" else [float(v) for v in raw]
        else:
            values = [k.parse(v) for v in text.split(",")]
        if len(set(map(repr, values))) != len(values):
            raise SweepError(f"--grid {name}: a value is given twice")
        grid[name] = values
    return grid


def parse_mc(items: Sequence[str], distribution: str) -> dict[str, float]:
    """``NAME=REL`` for each ``--mc``: a vehicle parameter (drawn for the plant) or ``wheel_radius_error``."""
    if distribution not in DISTRIBUTIONS:
        raise SweepError(f"--mc-dist: must be one of {', '.join(DISTRIBUTIONS)}, got {distribution!r}")
    out: dict[str, float] = {}
    for item in items:
        name, text = parse_assignment(item, "--mc")
        k = knob(name)
        if not k.mc:
            drawn = ", ".join(n for n, v in KNOBS.items() if v.mc)
            raise SweepError(f"--mc {name}: only these are drawn: {drawn} (the plant's; the controller's model "
                             "stays nominal)")
        key = k.name if k.group == "sensor" else f"plant.{k.name}"
        if key in out:
            raise SweepError(f"--mc {name}: given twice")
        try:
            rel = float(text)
        except ValueError:
            raise SweepError(f"--mc {name}: {text!r} is not a number") from None
        # clipped normal: 3 REL; uniform: REL. A positive parameter must stay positive, a radius error < 0.5.
        reach = (_CLIP if distribution == "normal" else 1.0) * rel
        limit = 0.5 if k.group == "sensor" else 1.0
        if not (math.isfinite(rel) and rel > 0.0 and reach < limit):
            bound = limit / (_CLIP if distribution == "normal" else 1.0)
            raise SweepError(f"--mc {name}: REL must be > 0 and < {bound:.4g} ({distribution} draws), got {text!r}")
        out[key] = rel
    return out


def sample_seed(seed: int, sample: int, stream: int) -> np.random.SeedSequence:
    """The seed of ``stream`` of sample ``sample``: ``SeedSequence(seed).spawn(...)[sample]``'s ``stream`` child."""
    return np.random.SeedSequence(seed, spawn_key=(sample, stream))


def _stream(name: str) -> int:
    """A stable stream number of a drawn name (never 0, the sensor noise's)."""
    return 1 + zlib.crc32(name.encode())


def draw(mc: Mapping[str, float], nominal: VehicleParams, sample: int, seed: int,
         distribution: str = "normal") -> dict[str, Any]:
    """The Monte Carlo values of sample ``sample``: drawn plant parameters, radius errors, the sensor seed."""
    values: dict[str, Any] = {"sensor_seed": int(sample_seed(seed, sample, 0).generate_state(1)[0])}
    n_wheels = 2 * nominal.n_casters
    for name, rel in mc.items():
        base = name.removeprefix("plant.")
        p0 = np.asarray(0.0 if base == "wheel_radius_error" else getattr(nominal, base), dtype=float)
        size = n_wheels if base == "wheel_radius_error" else p0.size
        rng = np.random.default_rng(sample_seed(seed, sample, _stream(name)))
        z = np.clip(rng.standard_normal(size), -_CLIP, _CLIP) if distribution == "normal" \
            else rng.uniform(-1.0, 1.0, size)
        if base == "wheel_radius_error":
            values[name] = tuple(float(v) for v in rel * z)
        elif p0.ndim:
            values[name] = tuple(float(v) for v in p0 * (1.0 + rel * z))
        else:
            values[name] = float(p0 * (1.0 + rel * z[0]))
    return values


@dataclass(frozen=True)
class RunSpec:
    """One run: its index, the grid point and Monte Carlo sample it belongs to, and its values."""

    index: int
    point: int  # index of the grid point
    sample: int
    values: dict[str, Any] = field(default_factory=dict)  # grid values, then drawn values (NAME or plant.NAME)


def expand(grid: Mapping[str, Sequence[Any]], mc: Mapping[str, float], *, samples: int, seed: int,
           nominal: VehicleParams, distribution: str = "normal") -> list[RunSpec]:
    """Every run: the grid's points (last name fastest) times ``samples`` draws (one per point if no ``mc``)."""
    if samples < 1:
        raise SweepError(f"--samples: must be >= 1, got {samples}")
    overlap = sorted({n.removeprefix("plant.") for n in grid} & {n.removeprefix("plant.") for n in mc})
    if overlap:
        raise SweepError(f"{overlap[0]}: both in --grid and --mc")
    draws = [draw(mc, nominal, j, seed, distribution) for j in range(samples)]
    runs = []
    for p, combo in enumerate(product(*grid.values())):
        point = dict(zip(grid, combo, strict=True))
        for j, drawn in enumerate(draws):
            runs.append(RunSpec(len(runs), p, j, {**point, **drawn}))
    return runs


# -- one run ---------------------------------------------------------------------------------------


def _vehicles(values: Mapping[str, Any], nominal: VehicleParams) -> tuple[VehicleParams, VehicleParams]:
    """(plant, controller) vehicles: ``NAME`` sets both, ``plant.NAME`` the plant only."""
    both = nominal.to_mapping()
    plant: dict[str, Any] = {}
    n = nominal.n_casters
    for name, value in values.items():
        base = name.removeprefix("plant.")
        k = KNOBS.get(base)
        if k is None or k.group != "vehicle":
            continue
        if base in _ARRAYS:  # one value: every caster
            value = list(value) if isinstance(value, (tuple, list)) else [value] * n  # noqa: PLW2901 (normalised)
        (plant if name.startswith("plant.") else both)[base] = value
    try:
        return VehicleParams.from_mapping({**both, **plant}), VehicleParams.from_mapping(both)
    except ParameterError as exc:
        raise SweepError(str(exc)) from None


def _setting(values: Mapping[str, Any], base: Mapping[str, Any], name: str) -> Any:
    return values.get(name, base.get(name, DEFAULTS[name]))


def build(values: Mapping[str, Any], base: Mapping[str, Any], nominal: VehicleParams) -> dict[str, Any]:
    """Everything a run needs, checked (SweepError): plant, controller, trajectory, sensors, rates."""
    s = {name: _setting(values, base, name) for name in DEFAULTS}
    plant_params, ctl_params = _vehicles(values, nominal)
    sub = PHYSICS_RATE / s["control_rate"]
    if abs(sub - round(sub)) > _INTEGER_TOL:
        raise SweepError(f"control_rate: {PHYSICS_RATE:g} Hz / control_rate must be a whole number, "
                         f"got {s['control_rate']!r} Hz")
    limit = s["torque_limit"] if s["torque_limit"] > 0.0 else math.inf
    model = AsocModel(ctl_params, s["model"])
    hold = s["hold_compensation"] and s["controller_type"] == "inverse_dynamics"
    try:
        if s["controller_type"] == "inverse_dynamics":
            ctl: Any = InverseDynamicsController(model, kp=s["kp"], kd=s["kd"], torque_limit=limit,
                                                 hold_period=1.0 / s["control_rate"] if hold else None)
        else:
            ctl = KinematicController(model, kp=s["kinematic_kp"], wheel_gain=s["wheel_gain"], torque_limit=limit,
                                      feedforward=s["kinematic_feedforward"])
        poses = make_path(s["shape"], size=s["size"], heading=s["heading"], steps=s["steps"])
        traj = Trajectory.from_poses(poses, nominal_speed=s["speed"], corner=s["corner"], max_accel=s["max_accel"],
                                     max_yaw_accel=s["max_yaw_accel"])
        radius = values.get("wheel_radius_error", s["wheel_radius_error"])
        sensors = SensorConfig(
            encoder_counts_per_rev=int(s["encoder_counts_per_rev"]),
            wheel_radius_error=tuple(radius) if isinstance(radius, (tuple, list)) else
            ((radius,) * 2 * nominal.n_casters if radius else ()),
            wheel_slip_noise=s["wheel_slip_noise"], sensor_seed=int(values.get("sensor_seed", 0)),
        )
    except ValueError as exc:  # ControllerError, ShapeError, TrajectoryError, ParameterError
        raise SweepError(str(exc)) from None
    return {"plant": AsocModel(plant_params, s["plant_model"]), "controller": ctl, "trajectory": traj,
            "sensors": sensors, "odometry_vehicle": ctl_params, "hold": hold, "settings": s}


def _failed(error: str) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(METRICS, math.nan)
    row.update(saturations=0, completed=False, error=error)
    return row


def run_one(spec: RunSpec, base: Mapping[str, Any], nominal: Mapping[str, Any]) -> dict[str, Any]:
    """Run one closed loop (``reproduce.simulate``) and return its metrics (:data:`METRICS`).

    ``base`` holds the study's settings (the command line's path options), ``nominal`` the
    nominal vehicle's mapping. A run that fails (diverges, a bad drawn value) is a row with
    ``completed`` False and the reason in ``error``, not an exception; ``completed`` is True
    for a run that reached the path's end (the controller node's ``complete``) with a finite
    state, however far from the path (``final_position_error_mm`` says how far).
    """
    vehicle = VehicleParams.from_mapping(nominal)
    try:
        b = build(spec.values, base, vehicle)
    except SweepError as exc:
        return _failed(str(exc))
    s, traj = b["settings"], b["trajectory"]
    try:
        with np.errstate(all="ignore"):
            run = simulate(b["plant"], b["controller"], traj, t_end=traj.duration, control_rate=s["control_rate"],
                           physics_rate=PHYSICS_RATE, hold=b["hold"])
    except (ValueError, ArithmeticError) as exc:  # a diverging loop: non-finite state in the controller
        return _failed(f"{type(exc).__name__}: {exc}")
    m = tracking_metrics(run.t, run.pose, run.pose_d, run.velocity, desired_speed=s["speed"], alpha=run.alpha,
                         corner_times=traj.corner_times(), speed_window=traj.cruise_window)
    odo = dead_reckoning(b["odometry_vehicle"], b["sensors"], run.pose[0], run.alpha - run.pose[:, 2:3],
                         run.wheel_angles, dt=1.0 / s["control_rate"])
    drift = np.hypot(odo[:, 0] - run.pose[:, 0], odo[:, 1] - run.pose[:, 1])
    end = traj.sample(traj.duration).position
    final = math.hypot(run.pose[-1, 0] - end[0], run.pose[-1, 1] - end[1])
    finite = bool(np.isfinite(run.pose).all())
    return {
        "rms_position_error_mm": 1e3 * m["rms_position_error_m"],
        "max_position_error_mm": 1e3 * m["max_position_error_m"],
        "final_position_error_mm": 1e3 * final,
        "max_heading_error_mrad": 1e3 * m["max_heading_error_rad"],
        "peak_torque_nm": float(np.max(np.abs(run.tau))),
        "saturations": int(run.saturation_count),
        "completed": finite,  # to the path's end (the controller node's "complete"), the state finite throughout
        "odom_final_error_mm": 1e3 * float(drift[-1]),
        "odom_max_error_mm": 1e3 * float(np.max(drift)),
        "error": "" if finite else "non-finite state",
    }


def value_columns(grid: Mapping[str, Any], mc: Mapping[str, float], runs: Sequence[RunSpec]) -> list[str]:
    """The CSV's value columns: grid names, then drawn names (lists flattened as ``NAME[i]``), the sensor seed."""
    cols = list(grid)
    first = runs[0].values if runs else {}
    for name in mc:
        v = first.get(name)
        cols += [f"{name}[{i}]" for i in range(len(v))] if isinstance(v, tuple) else [name]
    return [*cols, "sensor_seed"]


def flat_values(spec: RunSpec) -> dict[str, Any]:
    """A run's values with lists flattened as ``NAME[i]`` (the CSV's columns)."""
    out: dict[str, Any] = {}
    for name, v in spec.values.items():
        if isinstance(v, tuple):
            out.update({f"{name}[{i}]": x for i, x in enumerate(v)})
        else:
            out[name] = v
    return out


def knob_help() -> str:
    """The names by group, for ``--help``."""
    groups: dict[str, list[str]] = {}
    for k in KNOBS.values():
        groups.setdefault(k.group, []).append(k.name)
    return "\n".join(f"  {g}: {', '.join(names)}" for g, names in groups.items())

