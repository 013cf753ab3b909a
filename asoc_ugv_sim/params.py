"""Vehicle parameters: a frozen, validated dataclass loaded from a ROS 2 params YAML.

The YAML file is the one the nodes take with ``--ros-args --params-file``. The
vehicle lives under the ``vehicle`` namespace of a node section (``/**`` or a
node's name)::

    /**:
      ros__parameters:
        vehicle:
          chassis_mass: 1.98      # m_u [kg]
          ...

Symbols follow Table I of Khan and Spenko; the field names say what they are.
"""

from __future__ import annotations

import argparse
import math
import numbers
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

__all__ = [
    "DEFAULT_PARAMS_NAME",
    "ParameterError",
    "VehicleParams",
    "add_vehicle_argument",
    "default_params_file",
    "load_params_section",
    "load_vehicle_params",
    "vehicle_from_arg",
    "vehicle_or_report",
]

DEFAULT_PARAMS_NAME = "asoc_ugv.yaml"  # the Table II vehicle, in config/
_PACKAGE = "asoc_ugv"


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type, or breaks its rule."""


#: name -> (paper symbol, unit, rule) for every scalar; rules: "gt0" positive, "ge0" non-negative.
_SCALARS: dict[str, tuple[str, str, str]] = {
    "chassis_mass": ("m_u", "kg", "gt0"),
    "chassis_inertia": ("J", "kg m^2", "gt0"),
    "caster_mass": ("m", "kg", "gt0"),
    "caster_inertia": ("J_C", "kg m^2", "gt0"),
    "caster_com_offset": ("b", "m", "ge0"),
    "wheel_split": ("L_S", "m", "gt0"),
    "caster_offset": ("L_O", "m", "gt0"),
    "wheel_radius": ("r", "m", "gt0"),
    "wheel_inertia": ("j_W", "kg m^2", "ge0"),
    "gear_ratio": ("k", "-", "gt0"),
}
_ARRAYS: dict[str, tuple[str, str]] = {
    "caster_mount_radius": ("L_i", "m"),
    "caster_mount_angle": ("t_i", "rad"),
}


_MIN_CASTERS = 2  # a single caster cannot carry the body
_SAME_POINT = 1e-6  # [m], two mounting points closer than this are one


def _checked_scalar(name: str, sym: str, unit: str, rule: str, value: Any) -> float:
    """Check one scalar parameter against its rule ("gt0" positive, "ge0" non-negative) and return it as a float."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ParameterError(f"vehicle.{name} ({sym} [{unit}]): must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"vehicle.{name} ({sym} [{unit}]): must be finite, got {value!r}")
    if rule == "gt0" and not value > 0.0:
        raise ParameterError(f"vehicle.{name} ({sym} [{unit}]): must be > 0, got {value!r}")
    if rule == "ge0" and not value >= 0.0:
        raise ParameterError(f"vehicle.{name} ({sym} [{unit}]): must be >= 0, got {value!r}")
    return value


def _checked_array(name: str, sym: str, unit: str, value: Any) -> tuple[float, ...]:
    """Check one list parameter (finite numbers) and return it as a tuple of floats."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise ParameterError(f"vehicle.{name} ({sym} [{unit}]): must be a list of numbers, got {value!r}")
    items = []
    for j, item in enumerate(value):
        if isinstance(item, (bool, np.bool_)) or not isinstance(item, numbers.Real) or not math.isfinite(item):
            raise ParameterError(f"vehicle.{name}[{j}] ({sym} [{unit}]): must be a finite number, got {item!r}")
        items.append(float(item))
    return tuple(items)


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of an n-ASOC vehicle (SI units; Table I symbols in brackets).

    Caster ``i`` is mounted at ``p_i = L_i (cos t_i, sin t_i)`` in the body frame
    (``base_link``), with ``L_i = caster_mount_radius[i]`` and
    ``t_i = caster_mount_angle[i]``. All casters share the same caster parameters.
    """

    chassis_mass: float  # m_u [kg], body without casters
    chassis_inertia: float  # J [kg m^2], body about the vertical axis through its c.o.m.
    caster_mass: float  # m [kg], one ASOC with its wheels
    caster_inertia: float  # J_C [kg m^2], one ASOC about the vertical axis through its c.o.m.
    caster_com_offset: float  # b [m], caster c.o.m. ahead of the wheel axle (towards the swivel axis)
    wheel_split: float  # L_S [m], distance between the two wheels of a caster
    caster_offset: float  # L_O [m], swivel axis to wheel axle
    wheel_radius: float  # r [m]
    wheel_inertia: float  # j_W [kg m^2], one wheel about its axle
    gear_ratio: float  # k [-], wheel torque = k * motor torque
    caster_mount_radius: tuple[float, ...] = field(default=(0.415, 0.415, 0.415, 0.415))  # L_i [m]
    caster_mount_angle: tuple[float, ...] = field(
        default=(0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)
    )  # t_i [rad]

    def __post_init__(self) -> None:
        for name, (sym, unit, rule) in _SCALARS.items():
            object.__setattr__(self, name, _checked_scalar(name, sym, unit, rule, getattr(self, name)))
        for name, (sym, unit) in _ARRAYS.items():
            object.__setattr__(self, name, _checked_array(name, sym, unit, getattr(self, name)))
        n = len(self.caster_mount_radius)
        if n < _MIN_CASTERS:
            raise ParameterError(f"vehicle.caster_mount_radius: at least {_MIN_CASTERS} casters are needed, got {n}")
        if len(self.caster_mount_angle) != n:
            raise ParameterError(
                "vehicle.caster_mount_angle: must have one entry per caster "
                f"({n} in caster_mount_radius), got {len(self.caster_mount_angle)}"
            )
        for j, radius in enumerate(self.caster_mount_radius):
            if radius < 0.0:
                raise ParameterError(f"vehicle.caster_mount_radius[{j}] (L_i [m]): must be >= 0, got {radius!r}")
        points = self.mount_points
        for i in range(n):
            for j in range(i):
                if np.hypot(*(points[i] - points[j])) < _SAME_POINT:
                    raise ParameterError(
                        f"vehicle.caster_mount_radius/caster_mount_angle: casters {j} and {i} "
                        "are mounted at the same point"
                    )

    @property
    def n_casters(self) -> int:
        """Number of ASOCs n."""
        return len(self.caster_mount_radius)

    @property
    def mount_points(self) -> np.ndarray:
        """Caster swivel axes in the body frame, shape (n, 2) [m]."""
        radius = np.asarray(self.caster_mount_radius)
        angle = np.asarray(self.caster_mount_angle)
        return np.column_stack((radius * np.cos(angle), radius * np.sin(angle)))

    @property
    def total_mass(self) -> float:
        """m_u + n m [kg]."""
        return self.chassis_mass + self.n_casters * self.caster_mass

    @classmethod
    def table2(cls) -> VehicleParams:
        """Return the 4-caster prototype of Table II."""
        return cls(
            chassis_mass=1.98,
            chassis_inertia=0.1450,
            caster_mass=7.56,
            caster_inertia=0.1577,
            caster_com_offset=0.051,
            wheel_split=0.285,
            caster_offset=0.1425,
            wheel_radius=0.08,
            wheel_inertia=0.0027,
            gear_ratio=1.0,
        )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> VehicleParams:
        """Build from the ``vehicle`` mapping of a params file; unknown or missing keys are errors."""
        if not isinstance(values, Mapping):
            raise ParameterError(f"vehicle: must be a mapping of parameters, got {type(values).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            msg = f"vehicle: unknown parameter(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            raise ParameterError(msg)
        missing = sorted(name for name in _SCALARS if name not in values)
        if missing:
            msg = f"vehicle: missing parameter(s) {', '.join(missing)} (physical constants have no default)"
            raise ParameterError(msg)
        return cls(**dict(values))

    def to_mapping(self) -> dict[str, Any]:
        """Return the ``vehicle`` mapping of a params file (inverse of :meth:`from_mapping`)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


def load_params_section(path: str | Path, node_name: str | None = None) -> dict[str, Any]:
    """Read a ROS 2 params YAML and return the merged ``ros__parameters`` for a node.

    The ``/**`` section applies to every node; a section named ``node_name``
    (with or without a leading ``/``) overrides it parameter by parameter (nested
    mappings are merged, as ROS merges dotted names like ``vehicle.caster_mass``).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParameterError(f"params file {path}: does not exist") from None
    except OSError as exc:
        raise ParameterError(f"params file {path}: cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ParameterError(f"params file {path}: not valid YAML (not UTF-8 text)") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f"params file {path}: not valid YAML ({exc})") from None
    if not isinstance(doc, Mapping):
        raise ParameterError(f"params file {path}: expected a mapping of node names to ros__parameters")
    merged: dict[str, Any] = {}
    wanted = ["/**"]
    if node_name:
        wanted += [node_name.lstrip("/"), "/" + node_name.lstrip("/")]
    for key in wanted:
        section = doc.get(key)
        if section is None:
            continue
        if not isinstance(section, Mapping) or not isinstance(section.get("ros__parameters"), Mapping):
            raise ParameterError(f"params file {path}: section {key!r} has no ros__parameters mapping")
        _deep_merge(merged, section["ros__parameters"])
    return merged


def _deep_merge(into: dict[str, Any], new: Mapping[str, Any]) -> None:
    """Merge nested parameter mappings key by key, as ROS does with dotted parameter names."""
    for key, value in new.items():
        if isinstance(value, Mapping) and isinstance(into.get(key), dict):
            _deep_merge(into[key], value)
        else:
            into[key] = dict(value) if isinstance(value, Mapping) else value


def load_vehicle_params(path: str | Path, node_name: str | None = None) -> VehicleParams:
    """Load and validate the ``vehicle`` parameters from a ROS 2 params YAML."""
    section = load_params_section(path, node_name)
    if "vehicle" not in section:
        raise ParameterError(f"params file {path}: no 'vehicle' parameters found")
    return VehicleParams.from_mapping(section["vehicle"])


def _params_file_candidates(name: str) -> list[Path]:
    """Where a shipped params file ``config/<name>`` may be: source tree, ament index, this prefix's share/."""
    places = [Path(__file__).resolve().parents[1] / "config" / name]
    try:
        from ament_index_python.packages import get_package_share_directory  # noqa: PLC0415 (optional: only with an ament install)

        places.append(Path(get_package_share_directory(_PACKAGE)) / "config" / name)
    except (ImportError, LookupError, OSError, ValueError):  # no ament install, or the package not in it
        pass
    places.append(Path(sys.prefix) / "share" / _PACKAGE / "config" / name)
    return places


def default_params_file(name: str = DEFAULT_PARAMS_NAME) -> Path:
    """The params file ``config/<name>`` shipped with the package, wherever it is installed.

    Looks in the source tree beside this package first (a checkout, an editable install),
    then in the installed ``share/asoc_ugv/config`` (found through the ament index, else
    under ``sys.prefix``), so that it works from any working directory. ``name`` is
    ``asoc_ugv.yaml`` (Table II's vehicle) or another shipped file such as ``three_caster.yaml``.

    Raises
    ------
    ParameterError
        The file is in none of these places (the message lists them).
    """
    places = _params_file_candidates(name)
    for place in places:
        if place.is_file():
            return place
    raise ParameterError(f"params file {name}: not found in {', '.join(map(str, places))}")


# -- command lines -----------------------------------------------------------------------------


def add_vehicle_argument(parser: argparse.ArgumentParser) -> None:
    """Add the ``--params`` option of the offline commands (a params YAML; none: Table II)."""
    parser.add_argument("--params", type=Path, help="ROS 2 params YAML with a 'vehicle' block (default: Table II)")


def vehicle_from_arg(path: str | Path | None) -> VehicleParams:
    """The vehicle of the params file ``path``, or Table II's when there is none (raises :class:`ParameterError`)."""
    return load_vehicle_params(path) if path else VehicleParams.table2()


def vehicle_or_report(path: str | Path | None, prog: str) -> VehicleParams | None:
    """:func:`vehicle_from_arg` for a command's ``main``: ``None`` after printing ``prog: <error>`` to stderr."""
    try:
        return vehicle_from_arg(path)
    except ParameterError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return None
