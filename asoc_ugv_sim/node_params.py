"""The nodes' parameter system: a node's parameters are the fields of a frozen dataclass.

Each field is made with :func:`param` (default, description, unit, range or choices).
:func:`declare_config` declares every field on the node with a ``ParameterDescriptor``
(description with unit, ``FloatingPointRange`` / ``IntegerRange``, read-only: the
nodes read their parameters once, at start-up), reads the values (from ``--ros-args
-p`` / ``--params-file`` or the node's parameter overrides), validates them and
returns the dataclass. Any bad value raises :class:`ParameterError` whose message
starts with the parameter's name; rules between fields live in the dataclass's
``__post_init__``, which raises :class:`ParameterError` too. An integer where a
floating-point number is expected (``rate: 200`` in YAML) is accepted.

:func:`declare_vehicle_params` does the same for the ``vehicle.*`` block (no
defaults: physical constants come from the params file), returns a
:class:`VehicleParams` and then checks the params files for keys the node does not
declare (:func:`check_params_file`) and the ``-p`` overrides of the command line for
names it does not declare (:func:`check_overrides`, raising :class:`UnknownParameterError`
with the nearest declared name). :func:`parameter_overrides` turns the values of a
command-line front (argparse) into the overrides a node is built with.
"""

from __future__ import annotations

import argparse
import difflib
import math
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.context import Context
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.parameter import Parameter

from .params import _ARRAYS, _SCALARS, ParameterError, VehicleParams, default_params_file, load_params_section

__all__ = [
    "NodeContext",
    "ParamSpec",
    "ParameterError",
    "ParamsFileSection",
    "UnknownParameterError",
    "check_overrides",
    "check_params_file",
    "config_help",
    "declare_config",
    "declare_vehicle_params",
    "node_parser",
    "param",
    "parameter_overrides",
    "vehicle_help",
]

T = TypeVar("T")
_SPEC_KEY = "asoc_ugv_param"

#: One section of a params file: (file, section name such as ``/**`` or ``simulator``, its parameters).
ParamsFileSection = tuple[str, str, dict[str, Any]]


class UnknownParameterError(ParameterError):
    """A ``-p`` override names no parameter the node declares (a typo is not ignored silently)."""


class NodeContext(Context):
    """An rclpy context that carries the params-file sections and ``-p`` names of its command line.

    :func:`~asoc_ugv_sim.node_runtime.run_node` reads every ``--params-file`` and ``-p``
    rule before rcl does and builds its node on such a context, so that the node's
    :func:`check_params_file` sees what the files hold and :func:`check_overrides` which
    names the command line sets for it (rcl itself keeps only the values meant for the
    node, not which file, section or rule they came from).
    """

    def __init__(self, params_file_sections: Iterable[ParamsFileSection] = (),
                 override_names: Iterable[str] = (),
                 per_node: Mapping[str, tuple[Iterable[ParamsFileSection], Iterable[str]]] | None = None) -> None:
        super().__init__()
        self.params_file_sections: tuple[ParamsFileSection, ...] = tuple(params_file_sections)
        self.override_names: tuple[str, ...] = tuple(override_names)
        # several nodes in one process: node name -> (its sections, the -p names qualified with it)
        self.per_node = {name: (tuple(sections), tuple(names)) for name, (sections, names) in (per_node or {}).items()}

    def for_node(self, name: str) -> tuple[tuple[ParamsFileSection, ...], tuple[str, ...]]:
        """(params-file sections, ``-p`` names) to check node ``name`` against.

        One node per process: every section and name of the command line. Several
        (``per_node``): the ``/**`` sections and the node's own, and the names qualified with
        it; a plain ``-p`` is checked against all of them together (``run_node``).
        """
        if name in self.per_node:
            return self.per_node[name]
        return self.params_file_sections, self.override_names


@dataclass(frozen=True)
class ParamSpec:
    """How one parameter is declared and checked.

    ``lo``/``hi`` are inclusive bounds (declared as a ROS range); ``gt`` is a
    strict lower bound checked on top (ROS ranges are inclusive). ``allow_inf``: a
    floating-point parameter may also be ``+inf`` (``-p name:=.inf``, ``name: .inf``),
    meaning "no limit"; NaN and ``-inf`` stay refused.
    """

    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    gt: float | None = None
    choices: tuple[str, ...] = ()
    allow_inf: bool = False

    def text(self) -> str:
        """Return the description with its unit, e.g. ``RK4 integration rate [Hz]``."""
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.description}{unit}"

    def constraint(self) -> str:
        """Return the rule in words (``one of a, b``, ``> 0``, ``>= 10, <= 2000``); empty if none."""
        parts = []
        if self.choices:
            parts.append("one of " + ", ".join(self.choices))
        if self.gt is not None:
            parts.append(f"> {_num(self.gt)}")
        if self.lo is not None:
            parts.append(f">= {_num(self.lo)}")
        if self.hi is not None:
            parts.append(f"<= {_num(self.hi)}")
        if self.allow_inf:
            parts.append(".inf: none")
        return ", ".join(parts)


def _num(value: float) -> str:
    """Format a bound for a message: whole numbers in full (``67108864``, not ``6.71089e+07``), others ``:g``."""
    return str(int(value)) if float(value).is_integer() and abs(value) < 2**53 else f"{value:g}"


def param(
    default: Any,
    description: str,
    *,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
    gt: float | None = None,
    choices: Sequence[str] = (),
    allow_inf: bool = False,
) -> Any:
    """Make a dataclass field that is also a ROS parameter (see :func:`declare_config`).

    ``allow_inf``: a floating-point parameter may be ``+inf`` (no limit) besides its range.
    """
    spec = ParamSpec(description, unit, lo, hi, gt, tuple(choices), allow_inf)
    if isinstance(default, list):
        default = tuple(default)
    return field(default=default, metadata={_SPEC_KEY: spec})


def _field_kind(cls: type, name: str, default: Any) -> str:
    """Return 'double', 'integer', 'bool', 'string', 'double_array' or 'string_array' from the annotation."""
    hints = typing.get_type_hints(cls)
    hint = hints[name]
    if hint is bool:
        return "bool"
    if hint is int:
        return "integer"
    if hint is float:
        return "double"
    if hint is str:
        return "string"
    if typing.get_origin(hint) is tuple:
        return "string_array" if typing.get_args(hint)[:1] == (str,) else "double_array"
    msg = f"{cls.__name__}.{name}: unsupported parameter type {hint!r} (default {default!r})"
    raise TypeError(msg)


_ROS_TYPE = {
    "double": Parameter.Type.DOUBLE,
    "integer": Parameter.Type.INTEGER,
    "bool": Parameter.Type.BOOL,
    "string": Parameter.Type.STRING,
    "double_array": Parameter.Type.DOUBLE_ARRAY,
    "string_array": Parameter.Type.STRING_ARRAY,
}
_ARRAY_KINDS = ("double_array", "string_array")


def _descriptor(spec: ParamSpec, kind: str) -> ParameterDescriptor:
    desc = ParameterDescriptor(description=spec.text(), read_only=True)
    desc.additional_constraints = spec.constraint()
    lo = spec.lo if spec.lo is not None else spec.gt  # a strict bound is declared inclusive, checked strictly
    if lo is not None and spec.hi is not None:
        if kind == "double":
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(spec.hi), step=0.0)]
        elif kind == "integer":
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(spec.hi), step=1)]
    return desc


def _declare_one(node: Any, name: str, kind: str, default: Any, spec: ParamSpec) -> Any:
    """Declare ``name`` and return its value (None if it has none: declared without default, not set).

    A parameter without default (a vehicle constant) or with an empty list as default
    is declared by its type only: rclpy cannot tell the type of an empty list. Such a
    list parameter left unset (or set to an empty list, which has no type either) is
    its default, the empty list.
    """
    desc = _descriptor(spec, kind)
    empty_list = kind in _ARRAY_KINDS and default is not None and not default
    if default is None or empty_list:
        initial: Any = _ROS_TYPE[kind]
    else:
        initial = list(default) if kind in _ARRAY_KINDS else default
    try:
        node.declare_parameter(name, initial, desc)
    except (InvalidParameterTypeException, InvalidParameterValueException):
        # The given value has another type (an integer for a floating-point parameter is
        # fine) or is out of the declared range: declare it untyped and unbounded to read
        # it, and let _check_value accept it or say what is wrong with it.
        loose = _descriptor(spec, kind)
        loose.dynamic_typing = True
        loose.floating_point_range = []
        loose.integer_range = []
        node.declare_parameter(name, None, loose)
    try:
        value = node.get_parameter(name).value
    except ParameterUninitializedException:
        value = None
    return tuple(default) if value is None and empty_list else value


_KIND_TEXT = {
    "double": "a floating-point number",
    "integer": "an integer",
    "bool": "true or false",
    "string": "a string",
    "double_array": "a list of numbers",
    "string_array": "a list of strings",
}


def _check_value(name: str, kind: str, value: Any, spec: ParamSpec) -> Any:
    """Check the type and range of one value; returns it converted (int -> float, list -> tuple)."""
    if kind in _ARRAY_KINDS:
        return _check_array(name, kind, value, spec)
    what = spec.text()
    if kind == "double":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{name}: must be a floating-point number, got {value!r} ({what})")
        value = float(value)
        if spec.allow_inf and value == math.inf:
            return value
        if not math.isfinite(value):
            rule = "finite or .inf" if spec.allow_inf else "finite"
            raise ParameterError(f"{name}: must be {rule}, got {value!r} ({what})")
        _check_range(name, value, spec)
        return value
    if kind == "integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{name}: must be an integer, got {value!r} ({what})")
        _check_range(name, value, spec)
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ParameterError(f"{name}: must be true or false, got {value!r} ({what})")
        return value
    if kind == "string":
        if not isinstance(value, str):
            raise ParameterError(f"{name}: must be a string, got {value!r} ({what})")
        if spec.choices and value not in spec.choices:
            raise ParameterError(f"{name}: must be one of {', '.join(spec.choices)}, got {value!r} ({what})")
        return value
    msg = f"{name}: unknown parameter kind {kind!r}"
    raise TypeError(msg)


def _check_array(name: str, kind: str, value: Any, spec: ParamSpec) -> tuple[Any, ...]:
    """Check a list value item by item (the range applies to every number); returns a tuple."""
    what = spec.text()
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence | np.ndarray):
        raise ParameterError(f"{name}: must be {_KIND_TEXT[kind]}, got {value!r} ({what})")
    if kind == "string_array":
        for j, item in enumerate(value):
            if not isinstance(item, str):
                raise ParameterError(f"{name}[{j}]: must be a string, got {item!r} ({what})")
        return tuple(value)
    items = []
    for j, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
            raise ParameterError(f"{name}[{j}]: must be a finite number, got {item!r} ({what})")
        _check_range(f"{name}[{j}]", float(item), spec)
        items.append(float(item))
    return tuple(items)


def _check_range(name: str, value: float, spec: ParamSpec) -> None:
    if spec.gt is not None and not value > spec.gt:
        raise ParameterError(f"{name}: must be > {_num(spec.gt)}, got {value!r} ({spec.text()})")
    if spec.lo is not None and value < spec.lo:
        raise ParameterError(f"{name}: must be >= {_num(spec.lo)}, got {value!r} ({spec.text()})")
    if spec.hi is not None and value > spec.hi:
        raise ParameterError(f"{name}: must be <= {_num(spec.hi)}, got {value!r} ({spec.text()})")


def declare_config(node: Any, cls: type[T], prefix: str = "") -> T:
    """Declare the fields of the frozen dataclass ``cls`` as parameters of ``node`` and read them.

    Every field must come from :func:`param`. The dataclass's ``__post_init__``
    may check relations between fields and raise :class:`ParameterError`.

    Raises
    ------
    ParameterError
        A value of the wrong type, out of range, not among the choices, or
        rejected by ``__post_init__``; the message starts with the parameter name.
    """
    values: dict[str, Any] = {}
    for f in fields(cls):  # type: ignore[arg-type]
        spec = f.metadata.get(_SPEC_KEY)
        if spec is None:
            msg = f"{cls.__name__}.{f.name}: not declared with param()"
            raise TypeError(msg)
        name = prefix + f.name
        kind = _field_kind(cls, f.name, f.default)
        value = _declare_one(node, name, kind, f.default, spec)
        values[f.name] = _check_value(name, kind, value, spec)
    return cls(**values)


def node_parser(prog: str, description: str, parameters: str, *, ros_args: str = "--ros-args ...",
                see: str | None = None) -> argparse.ArgumentParser:
    """The argument parser of a node's command line.

    Its help ends with a note that ROS arguments (``ros_args``: an example) go to the node, a pointer to
    the document ``see`` if given, and ``parameters`` (the node's parameters, e.g. :func:`config_help`),
    printed as written.
    """
    note = f"ROS arguments ({ros_args}) are passed to the node." + (f" See {see}." if see else "")
    return argparse.ArgumentParser(prog=prog, description=description, epilog=f"{note}\n\n{parameters}",
                                   formatter_class=argparse.RawDescriptionHelpFormatter)


def config_help(cls: type, prefix: str = "") -> str:
    """One line per parameter of ``cls``: name, default, description, constraint (for ``--help``)."""
    lines = []
    for f in fields(cls):
        spec: ParamSpec = f.metadata[_SPEC_KEY]
        default = list(f.default) if isinstance(f.default, tuple) else f.default
        rule = spec.constraint()
        tail = f"; {rule}" if rule else ""
        lines.append(f"  {prefix}{f.name} (default {default!r}): {spec.text()}{tail}")
    return "\n".join(lines)


_VEHICLE_TEXT = {
    "chassis_mass": "mass of the body without casters",
    "chassis_inertia": "body inertia about the vertical axis through its c.o.m.",
    "caster_mass": "mass of one ASOC with its wheels",
    "caster_inertia": "inertia of one ASOC about the vertical axis through its c.o.m.",
    "caster_com_offset": "caster c.o.m. ahead of the wheel axle, towards the swivel axis",
    "wheel_split": "distance between the two wheels of a caster",
    "caster_offset": "swivel axis to wheel axle",
    "wheel_radius": "wheel radius",
    "wheel_inertia": "inertia of one wheel about its axle",
    "gear_ratio": "wheel torque per motor torque",
    "caster_mount_radius": "distance of each swivel axis from the body origin, one per caster",
    "caster_mount_angle": "body-frame angle of each swivel axis, one per caster",
}


def _vehicle_spec(name: str) -> tuple[str, ParamSpec, Any]:
    text = _VEHICLE_TEXT.get(name, name.replace("_", " "))
    if name in _SCALARS:
        sym, unit, rule = _SCALARS[name]
        gt = 0.0 if rule == "gt0" else None
        lo = 0.0 if rule == "ge0" else None
        return "double", ParamSpec(f"{text} ({sym})", unit, lo=lo, gt=gt), None
    sym, unit = _ARRAYS[name]
    default = next(f.default for f in fields(VehicleParams) if f.name == name)
    return "double_array", ParamSpec(f"{text} ({sym})", unit), default


def _default_vehicle(node: Any, prefix: str) -> dict[str, Any]:
    """The shipped vehicle (``config/asoc_ugv.yaml``) as defaults, for a command line that sets no ``vehicle.*``.

    Only for a node started by :func:`~asoc_ugv_sim.node_runtime.run_node` (a
    :class:`NodeContext`, which knows its command line): with neither a params file holding
    a ``vehicle`` block nor a ``-p vehicle.*`` override, the node runs the Table II vehicle
    of :func:`~asoc_ugv_sim.params.default_params_file` and logs which file that is.
    Otherwise (a partial vehicle is a mistake, not a request for defaults) none.
    """
    context = node.context
    if not isinstance(context, NodeContext):
        return {}
    if any(name.startswith(prefix) for _, _, values in context.params_file_sections for name in _flatten(values)):
        return {}
    if any(name.startswith(prefix) for name in context.override_names):
        return {}
    path = default_params_file()
    vehicle = load_params_section(path).get("vehicle", {})
    node.get_logger().info(f"no params file with a vehicle given: the vehicle of {path}")
    return {k: list(v) if isinstance(v, (list, tuple)) else v for k, v in vehicle.items()}


def declare_vehicle_params(node: Any, prefix: str = "vehicle.") -> VehicleParams:
    """Declare ``vehicle.*`` on ``node`` and build the :class:`VehicleParams` they describe.

    The scalar constants have no default in general: a node whose command line names
    none of them runs the shipped Table II vehicle (:func:`_default_vehicle`, with an
    info line naming the file); one that sets only some stops with a message saying so.
    The nodes declare their vehicle last, so this then checks the params files for keys
    the node does not declare (:func:`check_params_file`), before the node logs that it started.
    """
    values: dict[str, Any] = {}
    shipped = _default_vehicle(node, prefix)
    for f in fields(VehicleParams):
        kind, spec, default = _vehicle_spec(f.name)
        name = prefix + f.name
        value = _declare_one(node, name, kind, shipped.get(f.name, default), spec)
        if value is None:
            raise ParameterError(
                f"{name}: not set ({spec.text()}); physical constants have no default: "
                "pass --ros-args --params-file config/asoc_ugv.yaml"
            )
        values[f.name] = _check_value(name, kind, value, spec)
    try:
        params = VehicleParams(**values)
        check_params_file(node)
        check_overrides(node)
        return params
    except ParameterError:
        raise
    except (TypeError, ValueError) as exc:  # pragma: no cover - VehicleParams raises ParameterError
        raise ParameterError(str(exc)) from None


def vehicle_help(prefix: str = "vehicle.") -> str:
    """List the ``vehicle.*`` parameters, one line each (for ``--help``)."""
    lines = []
    for f in fields(VehicleParams):
        _, spec, default = _vehicle_spec(f.name)
        shown = "required" if default is None else f"default {list(default)!r}"
        lines.append(f"  {prefix}{f.name} ({shown}): {spec.text()}")
    return "\n".join(lines)


#: Parameters every rclpy node accepts without declaring them itself.
_BUILTIN_PARAMETERS = ("use_sim_time", "start_type_description_service")


def _flatten(values: dict[str, Any], prefix: str = "") -> list[str]:
    names: list[str] = []
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            names += _flatten(value, name + ".")
        else:
            names.append(name)
    return names


def check_params_file(node: Any, sections: Iterable[ParamsFileSection] | None = None) -> None:
    """Refuse an unknown key in a params file (an error, not silently ignored).

    The node's own section must hold only parameters it declares. The ``/**``
    section is shared by every node, so there only the ``vehicle.*`` block (which
    every asoc_ugv node declares) is checked.

    ``sections`` default to those the node's context carries (a :class:`NodeContext`,
    as :func:`~asoc_ugv_sim.node_runtime.run_node` builds it from the command line); a
    node on another context (a test's, a composed process's) has none.

    Raises
    ------
    ParameterError
        A key the node does not declare, naming the file, the section and the known names.
    """
    if sections is None:
        context = node.context
        sections = context.for_node(node.get_name())[0] if isinstance(context, NodeContext) else ()
    for path, section, values in sections:
        for name in _flatten(values):
            if section == "/**" and not name.startswith("vehicle."):
                continue
            if _ignored(name):
                continue
            if not node.has_parameter(name):
                known = ", ".join(sorted(p for p in node._parameters if p not in _BUILTIN_PARAMETERS))
                msg = f"{name}: unknown parameter in params file {path} (section {section!r}); known: {known}"
                raise ParameterError(msg)


def _ignored(name: str) -> bool:
    """Parameters the check leaves alone: rclpy's own and the QoS overrides (declared on use)."""
    return name in _BUILTIN_PARAMETERS or name.startswith("qos_overrides.")


def check_overrides(node: Any, names: Iterable[str] | None = None, others: Iterable[Any] = ()) -> None:
    """Refuse a ``-p`` override of a name the node does not declare, suggesting the nearest declared one.

    ``others``: more nodes of the same process; a name any of them declares is accepted.

    ``names`` default to those the node's context carries (a :class:`NodeContext`: the
    plain ``-p name:=value`` rules and those qualified with the node's name); a node on
    another context has none.

    Raises
    ------
    UnknownParameterError
        ``unknown parameter 'torqe_limit' (did you mean 'torque_limit'?)``.
    """
    if names is None:
        context = node.context
        names = context.for_node(node.get_name())[1] if isinstance(context, NodeContext) else ()
    nodes = (node, *others)
    for name in names:
        if _ignored(name) or any(n.has_parameter(name) for n in nodes):
            continue
        declared = sorted({p for n in nodes for p in n._parameters if not _ignored(p)})
        close = difflib.get_close_matches(name, declared, n=1)
        hint = f"did you mean {close[0]!r}?" if close else f"see {node.get_name()} --help"
        raise UnknownParameterError(f"unknown parameter {name!r} ({hint})")


def parameter_overrides(values: Mapping[str, Any]) -> list[Parameter]:
    """Build a node's overrides from a command-line front; ``None`` (option not given) is left out.

    A list or tuple becomes a string array (the list parameters the fronts set are
    topic names and ``KEY=VALUE`` entries); other values keep their type, so an
    argparse ``type=float`` option becomes a ``double``.
    """
    out = []
    for name, value in values.items():
        if value is None:
            continue
        if isinstance(value, (list, tuple)):
            out.append(Parameter(name, Parameter.Type.STRING_ARRAY, [str(v) for v in value]))
        else:
            out.append(Parameter(name, value=value))
    return out
