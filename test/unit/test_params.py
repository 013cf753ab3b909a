"""Vehicle parameters: every validation rule, the config file, and the YAML round trip; the nodes' parameter system.

Each bad value must raise :class:`ParameterError` (a ``ValueError``) whose message
names the parameter (``vehicle.<name>``) and the rule it breaks, so that a user who
mistypes one line of ``config/asoc_ugv.yaml`` is told which line and why. The last
part checks the same for the recorder's and the replay's parameters (declared with
``param()`` fields), the params-file check and ``run_node``'s start-up errors.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from asoc_ugv_sim.params import ParameterError, VehicleParams, load_params_section, load_vehicle_params

CONFIG = Path(__file__).resolve().parents[2] / "config" / "asoc_ugv.yaml"

#: Scalars that must be strictly positive: masses, inertias of bodies, lengths that are
#: denominators or define the geometry (L_S, L_O, r), and the gear ratio.
STRICTLY_POSITIVE = (
    "chassis_mass",
    "chassis_inertia",
    "caster_mass",
    "caster_inertia",
    "wheel_split",
    "caster_offset",
    "wheel_radius",
    "gear_ratio",
)
#: Scalars that may be zero: b = 0 (c.o.m. on the axle) and j_W = 0 (massless wheels) are
#: physical limits the model handles (no division by either).
NON_NEGATIVE = ("caster_com_offset", "wheel_inertia")
SCALARS = STRICTLY_POSITIVE + NON_NEGATIVE


def table2_mapping(**changes: Any) -> dict[str, Any]:
    """Table II as a ``vehicle`` mapping, with some entries replaced."""
    values = VehicleParams.table2().to_mapping()
    values.update(changes)
    return values


def make(**changes: Any) -> VehicleParams:
    return VehicleParams(**table2_mapping(**changes))


def write_params(path: Path, document: Any) -> Path:
    path.write_text(yaml.safe_dump(document), encoding="utf-8")
    return path


def params_document(vehicle: Any, section: str = "/**") -> dict[str, Any]:
    return {section: {"ros__parameters": {"vehicle": vehicle}}}


# -- scalars -------------------------------------------------------------------------------


def test_scalar_list_covers_every_field() -> None:
    # If a scalar field is added to VehicleParams without a rule here, the grid below
    # silently stops covering it; this makes the omission fail.
    array_fields = {"caster_mount_radius", "caster_mount_angle"}
    names = {f.name for f in dataclasses.fields(VehicleParams)} - array_fields
    assert names == set(SCALARS)


@pytest.mark.parametrize("name", STRICTLY_POSITIVE)
@pytest.mark.parametrize("value", [0.0, 0, -1e-9, -2.5])
def test_strictly_positive_scalars_reject_zero_and_negative(name: str, value: float) -> None:
    with pytest.raises(ParameterError) as info:
        make(**{name: value})
    message = str(info.value)
    assert f"vehicle.{name}" in message
    assert "must be > 0" in message


@pytest.mark.parametrize("name", NON_NEGATIVE)
def test_non_negative_scalars_accept_zero_reject_negative(name: str) -> None:
    assert getattr(make(**{name: 0.0}), name) == 0.0
    with pytest.raises(ParameterError) as info:
        make(**{name: -1e-6})
    message = str(info.value)
    assert f"vehicle.{name}" in message
    assert "must be >= 0" in message


@pytest.mark.parametrize("name", SCALARS)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_scalars_reject_non_finite(name: str, value: float) -> None:
    # NaN compares False with everything, so a rule written as ``value <= 0 -> error``
    # would let it through; the finiteness check must come first.
    with pytest.raises(ParameterError) as info:
        make(**{name: value})
    message = str(info.value)
    assert f"vehicle.{name}" in message
    assert "must be finite" in message


@pytest.mark.parametrize("name", SCALARS)
@pytest.mark.parametrize("value", [True, False, "1.0", None, [1.0], {"value": 1.0}])
def test_scalars_reject_wrong_types(name: str, value: Any) -> None:
    # bool is an int subclass in Python: True would pass as 1.0 without an explicit check.
    # A quoted YAML number ("1.0") is a str and must not be coerced silently.
    with pytest.raises(ParameterError) as info:
        make(**{name: value})
    message = str(info.value)
    assert f"vehicle.{name}" in message
    assert "must be a number" in message


def test_integers_are_accepted_and_stored_as_float() -> None:
    # ``gear_ratio: 1`` in YAML is an int; the model wants float64 everywhere.
    params = make(gear_ratio=1, chassis_mass=2)
    assert type(params.gear_ratio) is float
    assert params.gear_ratio == 1.0
    assert type(params.chassis_mass) is float


def test_scalar_message_names_symbol_and_unit() -> None:
    with pytest.raises(ParameterError, match=r"vehicle\.wheel_radius \(r \[m\]\): must be > 0, got -0\.08"):
        make(wheel_radius=-0.08)
    with pytest.raises(ParameterError, match=r"vehicle\.caster_inertia \(J_C \[kg m\^2\]\)"):
        make(caster_inertia=0.0)


# -- mounting arrays -----------------------------------------------------------------------


def test_negative_mount_radius_is_rejected_with_its_index() -> None:
    with pytest.raises(ParameterError) as info:
        make(caster_mount_radius=[0.4, 0.4, -0.4, 0.4])
    message = str(info.value)
    assert "vehicle.caster_mount_radius[2]" in message
    assert "must be >= 0" in message


def test_zero_mount_radius_is_allowed_for_one_caster() -> None:
    # A caster whose swivel axis passes through the body's c.o.m. is a valid design.
    params = make(caster_mount_radius=[0.0, 0.4, 0.4, 0.4])
    assert params.mount_points[0].tolist() == [0.0, 0.0]


@pytest.mark.parametrize("field", ["caster_mount_radius", "caster_mount_angle"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, True, "0.4", None])
def test_mount_array_items_must_be_finite_numbers(field: str, bad: Any) -> None:
    values = [0.4, 0.5, 0.6, 0.7] if field == "caster_mount_radius" else [0.0, 1.0, 2.0, 3.0]
    values[1] = bad
    with pytest.raises(ParameterError) as info:
        make(**{field: values})
    message = str(info.value)
    assert f"vehicle.{field}[1]" in message
    assert "must be a finite number" in message


@pytest.mark.parametrize("field", ["caster_mount_radius", "caster_mount_angle"])
@pytest.mark.parametrize("bad", [0.4, "0.4, 0.4", None, {"a": 1.0}])
def test_mount_arrays_must_be_lists(field: str, bad: Any) -> None:
    # A string is a Sequence in Python; it must not be taken as a list of characters.
    with pytest.raises(ParameterError) as info:
        make(**{field: bad})
    message = str(info.value)
    assert f"vehicle.{field}" in message
    assert "must be a list of numbers" in message


@pytest.mark.parametrize("count", [0, 1])
def test_fewer_than_two_casters_is_rejected(count: int) -> None:
    # One ASOC cannot hold a heading (it is a unicycle about its swivel axis); the paper
    # needs n >= 2 for omnidirectional motion.
    with pytest.raises(ParameterError) as info:
        make(caster_mount_radius=[0.4] * count, caster_mount_angle=[0.0] * count)
    message = str(info.value)
    assert "vehicle.caster_mount_radius" in message
    assert "at least 2 casters" in message
    assert f"got {count}" in message


def test_two_casters_are_enough() -> None:
    params = make(caster_mount_radius=[0.3, 0.5], caster_mount_angle=[0.2, 2.9])
    assert params.n_casters == 2


@pytest.mark.parametrize(("radius", "angle"), [([0.4] * 4, [0.0] * 3), ([0.4] * 3, [0.0, 1.0, 2.0, 3.0])])
def test_mismatched_mount_arrays_are_rejected(radius: list[float], angle: list[float]) -> None:
    with pytest.raises(ParameterError) as info:
        make(caster_mount_radius=radius, caster_mount_angle=angle)
    message = str(info.value)
    assert "vehicle.caster_mount_angle" in message
    assert "one entry per caster" in message
    assert f"({len(radius)} in caster_mount_radius), got {len(angle)}" in message


@pytest.mark.parametrize(
    ("radius", "angle", "pair"),
    [
        # the same point written twice, once with the angle wrapped by 2 pi
        ([0.4, 0.4, 0.4], [0.0, 2.0 * math.pi, 1.0], "casters 0 and 1"),
        # two casters on the body's c.o.m.: the angle is irrelevant at radius 0
        ([0.4, 0.0, 0.0], [0.0, 1.0, 2.0], "casters 1 and 2"),
        # (0.4, pi) is the point (-0.4, 0); so is (0.4, -pi)
        ([0.4, 0.4, 0.4], [math.pi, 0.5, -math.pi], "casters 0 and 2"),
    ],
)
def test_coincident_casters_are_rejected(radius: list[float], angle: list[float], pair: str) -> None:
    # Two swivel axes at one point would make the wheel constraints redundant (and G^T G
    # singular when all coincide); they are a typo, never a design.
    with pytest.raises(ParameterError) as info:
        make(caster_mount_radius=radius, caster_mount_angle=angle)
    message = str(info.value)
    assert "caster_mount_radius/caster_mount_angle" in message
    assert pair in message
    assert "same point" in message


def test_mount_points_and_derived_properties() -> None:
    params = VehicleParams.table2()
    # Table II: four casters at L = 0.415 m, at body angles 0, pi/2, pi, 3 pi/2.
    expected = 0.415 * np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    np.testing.assert_allclose(params.mount_points, expected, atol=1e-15)
    assert params.n_casters == 4
    # m_u + 4 m = 1.98 + 4 * 7.56 = 32.22 kg ("approximately 30 kg" in the paper)
    assert params.total_mass == pytest.approx(32.22, abs=1e-12)


def test_params_are_frozen() -> None:
    params = VehicleParams.table2()
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.chassis_mass = 3.0  # type: ignore[misc]


# -- from_mapping / to_mapping -------------------------------------------------------------


def test_unknown_key_is_rejected_and_named() -> None:
    # A typo must not be ignored: it would leave the intended parameter at... nothing,
    # or (for the mounting arrays) at the Table II default.
    values = table2_mapping()
    values["chasis_mass"] = values.pop("chassis_mass")
    with pytest.raises(ParameterError) as info:
        VehicleParams.from_mapping(values)
    message = str(info.value)
    assert "unknown parameter(s) chasis_mass" in message
    assert "known:" in message


@pytest.mark.parametrize("name", SCALARS)
def test_missing_scalar_is_rejected_and_named(name: str) -> None:
    values = table2_mapping()
    del values[name]
    with pytest.raises(ParameterError) as info:
        VehicleParams.from_mapping(values)
    message = str(info.value)
    assert f"missing parameter(s) {name}" in message
    assert "no default" in message


@pytest.mark.parametrize("value", [None, [1.0, 2.0], "chassis_mass: 1.0", 3.0])
def test_vehicle_block_must_be_a_mapping(value: Any) -> None:
    with pytest.raises(ParameterError, match="vehicle: must be a mapping of parameters"):
        VehicleParams.from_mapping(value)


@pytest.mark.parametrize(
    "params",
    [
        VehicleParams.table2(),
        make(
            caster_mount_radius=[0.31, 0.52, 0.47],
            caster_mount_angle=[0.1, 2.2, -2.0],
            wheel_split=0.2,
            caster_com_offset=0.0,
            gear_ratio=12.5,
        ),
    ],
    ids=["table2", "three_casters"],
)
def test_mapping_round_trip(params: VehicleParams, tmp_path: Path) -> None:
    mapping = params.to_mapping()
    # plain YAML types only: lists, not tuples, so that yaml.safe_dump can write it
    assert isinstance(mapping["caster_mount_radius"], list)
    assert VehicleParams.from_mapping(mapping) == params
    # and through a params file on disk (PyYAML writes floats with repr: exact round trip)
    path = write_params(tmp_path / "round_trip.yaml", params_document(mapping))
    assert load_vehicle_params(path) == params


# -- the params file -----------------------------------------------------------------------


def test_config_file_is_exactly_table2() -> None:
    # Exact equality of every float: the config and VehicleParams.table2() are the same
    # vehicle, to the last bit (pi/2 etc. are written with 17 significant digits).
    assert load_vehicle_params(CONFIG) == VehicleParams.table2()
    assert load_vehicle_params(CONFIG, node_name="simulator") == VehicleParams.table2()


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    with pytest.raises(ParameterError) as info:
        load_vehicle_params(path)
    assert str(path) in str(info.value)
    assert "does not exist" in str(info.value)


def test_directory_instead_of_file(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="cannot be read"):
        load_params_section(tmp_path)


def test_invalid_yaml(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("/**:\n  ros__parameters:\n    vehicle: [unclosed\n", encoding="utf-8")
    with pytest.raises(ParameterError) as info:
        load_vehicle_params(path)
    assert str(path) in str(info.value)
    assert "not valid YAML" in str(info.value)


def test_binary_file_is_a_parameter_error(tmp_path: Path) -> None:
    # Passing a bag or an image by mistake (--params-file out/run.mcap) must give the
    # same clear error as any other non-YAML file, not a UnicodeDecodeError traceback.
    path = tmp_path / "image.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    with pytest.raises(ParameterError) as info:
        load_vehicle_params(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("text", ["", "- 1\n- 2\n", "just a string\n", "42\n"])
def test_yaml_that_is_not_a_mapping(tmp_path: Path, text: str) -> None:
    path = tmp_path / "not_mapping.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ParameterError, match="expected a mapping of node names to ros__parameters"):
        load_vehicle_params(path)


def test_yaml_without_vehicle(tmp_path: Path) -> None:
    path = write_params(tmp_path / "no_vehicle.yaml", {"/**": {"ros__parameters": {"physics_rate": 1000.0}}})
    with pytest.raises(ParameterError, match="no 'vehicle' parameters found"):
        load_vehicle_params(path)
    # a node section that is not the one asked for does not count either
    path = write_params(tmp_path / "other_node.yaml", params_document(table2_mapping(), section="controller"))
    with pytest.raises(ParameterError, match="no 'vehicle' parameters found"):
        load_vehicle_params(path, node_name="simulator")


@pytest.mark.parametrize("section", [{"vehicle": {}}, {"ros__parameters": None}, "text", None])
def test_section_without_ros_parameters(tmp_path: Path, section: Any) -> None:
    # ``/**: {vehicle: ...}`` (ros__parameters forgotten) is the classic mistake; the
    # file must be refused, not read as "no parameters". A null section is skipped.
    path = write_params(tmp_path / "no_ros_parameters.yaml", {"/**": section})
    if section is None:
        with pytest.raises(ParameterError, match="no 'vehicle' parameters found"):
            load_vehicle_params(path)
        return
    with pytest.raises(ParameterError, match=r"section '/\*\*' has no ros__parameters mapping"):
        load_vehicle_params(path)


def test_bad_value_in_file_names_the_parameter(tmp_path: Path) -> None:
    path = write_params(tmp_path / "bad.yaml", params_document(table2_mapping(caster_offset=-0.1)))
    with pytest.raises(ParameterError, match=r"vehicle\.caster_offset \(L_O \[m\]\): must be > 0"):
        load_vehicle_params(path)
    # YAML 1.1 (PyYAML) reads "1e-3" without a dot as a string: the error says so.
    path = tmp_path / "exponent.yaml"
    text = CONFIG.read_text(encoding="utf-8").replace("wheel_inertia: 0.0027", "wheel_inertia: 27e-4")
    assert "27e-4" in text
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ParameterError, match=r"vehicle\.wheel_inertia .*must be a number, got '27e-4'"):
        load_vehicle_params(path)


def test_node_section_overrides_wildcard(tmp_path: Path) -> None:
    # ``/**`` applies to every node, the node's own section (with or without the leading
    # slash) wins over it.
    other = table2_mapping(chassis_mass=5.0)
    for name in ("simulator", "/simulator"):
        doc = {
            "/**": {"ros__parameters": {"vehicle": table2_mapping(), "physics_rate": 500.0}},
            name: {"ros__parameters": {"vehicle": other}},
        }
        path = write_params(tmp_path / "override.yaml", doc)
        section = load_params_section(path, node_name="simulator")
        assert section["physics_rate"] == 500.0
        assert load_vehicle_params(path, node_name="simulator").chassis_mass == 5.0
        assert load_vehicle_params(path, node_name="/simulator").chassis_mass == 5.0
        assert load_vehicle_params(path).chassis_mass == 1.98  # no node: only /**


def test_node_section_overrides_one_vehicle_parameter_as_ros_does(tmp_path: Path) -> None:
    # ROS 2 flattens nested parameter mappings into dotted names (vehicle.chassis_mass)
    # and merges the node's section over /** name by name. A node section that changes one
    # vehicle parameter therefore keeps all the others in the running node; the offline
    # loader must read the same file to the same vehicle, or the tools and the nodes
    # simulate different vehicles from one params file.
    doc = {
        "/**": {"ros__parameters": {"vehicle": table2_mapping()}},
        "simulator": {"ros__parameters": {"vehicle": {"chassis_mass": 5.0}}},
    }
    path = write_params(tmp_path / "partial_override.yaml", doc)
    assert load_vehicle_params(path, node_name="simulator") == make(chassis_mass=5.0)


def test_numpy_numbers_and_arrays_are_accepted_as_plain_floats() -> None:
    # Users build vehicles in notebooks from numpy values: np.float32 scalars and arrays
    # must be accepted and stored as plain Python floats / tuples (hashable, frozen).
    import dataclasses

    p = dataclasses.replace(
        VehicleParams.table2(),
        chassis_mass=np.float32(2.5),
        caster_mount_radius=np.array([0.5, 0.5, 0.5]),
        caster_mount_angle=np.array([0.0, 2.0, 4.0]),
    )
    assert type(p.chassis_mass) is float and p.chassis_mass == 2.5
    assert p.caster_mount_radius == (0.5, 0.5, 0.5)
    assert p.n_casters == 3
    with pytest.raises(ParameterError, match="chassis_mass"):
        dataclasses.replace(VehicleParams.table2(), chassis_mass=np.bool_(True))


# -- the nodes' parameter system (declare_config, the params-file check, run_node's refusals) ------
#
# In-process rclpy on a context of each test's own; the nodes' rules (recorder, replay) are
# checked where they are declared, without starting the nodes.




def _declared(ctx: Any, cls: type, overrides: dict[str, Any]) -> Any:
    import rclpy

    from asoc_ugv_sim.node_params import declare_config, parameter_overrides

    node = rclpy.create_node("params_probe", context=ctx, parameter_overrides=parameter_overrides(overrides))
    try:
        return declare_config(node, cls)
    finally:
        node.destroy_node()


def test_recorder_parameters_declared_and_checked(context: Any) -> None:
    from asoc_ugv_sim.recorder_node import RecorderConfig

    cfg = _declared(context, RecorderConfig, {})
    assert cfg == RecorderConfig()  # the dataclass defaults are the parameter defaults
    assert cfg.topics == ()  # an empty string array (declared by its type)
    assert cfg.metadata == ()
    cfg = _declared(context, RecorderConfig, {
        "topics": ["/odom", "/joint_states"], "metadata": ["a=1", "b=x=y"], "flush_period": 1, "compression": "lz4",
    })
    assert cfg.topics == ("/odom", "/joint_states")
    assert cfg.custom_data() == {"a": "1", "b": "x=y"}
    assert cfg.flush_period == 1.0
    assert isinstance(cfg.flush_period, float)  # an integer is accepted
    for overrides, message in [
        ({"flush_period": 0.001}, r"^flush_period: must be >= 0.01, got 0.001"),
        ({"chunk_size": 10}, r"^chunk_size: must be >= 1024, got 10"),
        ({"chunk_size": 2**27}, r"^chunk_size: must be <= 67108864"),
        ({"compression": "gzip"}, r"^compression: must be one of none, lz4, zstd"),
        ({"topics": ["odom"]}, r"^topics: topic names must be absolute"),
        ({"exclude": "("}, r"^exclude: not a regular expression"),
        ({"metadata": ["novalue"]}, r"^metadata: entries are KEY=VALUE"),
        ({"queue_depth": 0}, r"^queue_depth: must be >= 1"),
    ]:
        with pytest.raises(ParameterError, match=message):
            _declared(context, RecorderConfig, overrides)


def test_replay_parameters_declared_and_checked(context: Any) -> None:
    from asoc_ugv_sim.replay_node import ReplayConfig

    cfg = _declared(context, ReplayConfig, {"bag": "run1", "remap": ["/odom:=/odom2"], "rate": 2})
    assert (cfg.bag, cfg.rate, cfg.renames()) == ("run1", 2.0, {"/odom": "/odom2"})
    for overrides, message in [
        ({}, r"^bag: a bag path is required"),
        ({"bag": "b", "rate": 0.0}, r"^rate: must be >= 0.01"),
        ({"bag": "b", "wait_timeout": 0.0}, r"^wait_timeout: must be > 0"),
        ({"bag": "b", "tick_period": 1.0}, r"^tick_period: must be <= 0.1"),
        ({"bag": "b", "remap": ["/odom=/x"]}, r"^remap: entries are /from:=/to"),
        ({"bag": "b", "remap": ["odom:=/x"]}, r"^remap: entries are /from:=/to with absolute names"),
    ]:
        with pytest.raises(ParameterError, match=message):
            _declared(context, ReplayConfig, overrides)


def test_params_file_check_travels_with_the_nodes_context(tmp_path: Path) -> None:
    # run_node reads the params files and builds the node on a NodeContext carrying them; the
    # unknown-key check (at the end of declare_vehicle_params) reads them from there, so a node on
    # any other context is not checked against a file it was not started with.
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from asoc_ugv_sim.node_params import NodeContext, declare_vehicle_params
    from asoc_ugv_sim.node_runtime import params_file_sections

    doc = yaml.safe_load(CONFIG.read_text())
    doc.setdefault("probe", {}).setdefault("ros__parameters", {})["not_a_parameter"] = 1.0
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(doc))
    sections = params_file_sections(["probe", "--ros-args", "--params-file", str(path)], "probe")
    assert [s[:2] for s in sections] == [(str(path), "/**"), (str(path), "probe")]
    vehicle = [Parameter(f"vehicle.{k}", value=v) for k, v in load_params_section(CONFIG)["vehicle"].items()]
    for ctx, refused in ((NodeContext(sections), True), (Context(), False)):
        rclpy.init(context=ctx)
        node = rclpy.create_node("probe", context=ctx, parameter_overrides=vehicle)
        try:
            if refused:
                with pytest.raises(ParameterError, match=r"^not_a_parameter: unknown parameter in params file"):
                    declare_vehicle_params(node)
            else:
                assert declare_vehicle_params(node) == VehicleParams.table2()
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)


def test_run_node_refuses_bad_command_lines_before_ros_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from asoc_ugv_sim.node_runtime import run_node, split_ros_args

    def factory(**_: Any) -> Any:
        raise AssertionError("the node must not be built")

    assert run_node("probe", "usage: probe", factory, ["probe", "--help"]) == 0
    assert capsys.readouterr().out.startswith("usage: probe")
    missing = tmp_path / "absent.yaml"
    assert run_node("probe", "", factory, ["probe", "--ros-args", "--params-file", str(missing)]) == 2
    assert str(missing) in capsys.readouterr().err
    assert run_node("probe", "", factory, ["probe", "stray"]) == 2
    assert "unexpected argument(s) stray" in capsys.readouterr().err
    assert split_ros_args(["-o", "x", "--ros-args", "-p", "a:=1"]) == (["-o", "x"], ["--ros-args", "-p", "a:=1"])
    assert split_ros_args(["x"]) == (["x"], [])


def test_run_node_start_up_errors_are_one_line_with_their_exit_code(capsys: pytest.CaptureFixture[str]) -> None:
    from asoc_ugv_sim.node_runtime import run_node

    class NodeInputError(Exception):
        pass

    def bad_parameter(**_: Any) -> Any:
        raise ParameterError("rate: must be > 0")

    def bad_input(**_: Any) -> Any:
        raise NodeInputError("run1: no such bag")

    assert run_node("probe", "", bad_parameter, ["probe"]) == 2
    assert capsys.readouterr().err.strip() == "probe: bad parameter: rate: must be > 0"
    assert run_node("probe", "", bad_input, ["probe"], errors={NodeInputError: 1}) == 1
    assert capsys.readouterr().err.strip() == "probe: run1: no such bag"


def test_run_node_ends_with_the_nodes_done_future_and_on_shutdown_gives_the_code() -> None:
    import rclpy
    from rclpy.task import Future

    from asoc_ugv_sim.node_runtime import run_node

    class ShutdownError(Exception):
        pass

    calls = []

    def factory(context: Any) -> Any:
        node = rclpy.create_node("probe", context=context)
        node.done = Future()
        node.create_timer(0.01, lambda: node.done.set_result(True))
        node.on_exit = lambda: calls.append("on_exit")

        def on_shutdown() -> None:
            calls.append("on_shutdown")
            raise ShutdownError("bag not written")

        node.on_shutdown = on_shutdown
        return node

    assert run_node("probe", "", factory, ["probe"], errors={ShutdownError: 1}, executor="single") == 1
    assert calls == ["on_exit", "on_shutdown"]


@pytest.mark.parametrize("given", ["empty", "untyped", "absent"])
def test_an_empty_list_for_a_vehicle_array_is_refused_not_defaulted(context: Any, given: str) -> None:
    # Only list parameters whose default is the empty list fall back to it when unset; the
    # caster arrays have Table II as default, and an empty list there must be refused.
    import rclpy
    from rclpy.parameter import Parameter

    from asoc_ugv_sim.node_params import declare_vehicle_params

    vehicle = load_params_section(CONFIG)["vehicle"]
    over = [Parameter(f"vehicle.{k}", value=v) for k, v in vehicle.items() if not k.startswith("caster_mount")]
    names = ("caster_mount_radius", "caster_mount_angle")
    if given == "empty":
        over += [Parameter(f"vehicle.{k}", Parameter.Type.DOUBLE_ARRAY, []) for k in names]
    elif given == "untyped":  # as rcl gives `caster_mount_radius: []` of a params file: no type, no value
        over += [Parameter(f"vehicle.{k}", Parameter.Type.NOT_SET, None) for k in names]
    node = rclpy.create_node("p_empty", context=context, parameter_overrides=over)
    try:
        if given != "absent":
            with pytest.raises(ParameterError, match=r"^vehicle\.caster_mount_radius"):
                declare_vehicle_params(node)
        else:  # not given: Table II's four casters
            assert declare_vehicle_params(node).n_casters == 4
    finally:
        node.destroy_node()


# -- .inf where allowed; -p overrides: unknown names refused, node-qualified ones under a namespace


@functools.cache
def _limit_config() -> type:
    """Make a config dataclass with one ``allow_inf`` field (made on first use: node_params imports rclpy)."""
    from asoc_ugv_sim.node_params import param

    @dataclasses.dataclass(frozen=True)
    class LimitConfig:
        torque_limit: float = param(10.0, "a limit", unit="N m", gt=0.0, allow_inf=True)
        rate: float = param(100.0, "a rate", unit="Hz", gt=0.0)

    return LimitConfig


def test_allow_inf_accepts_plus_inf_only_where_the_spec_allows_it(context: Any) -> None:
    assert _declared(context, _limit_config(), {"torque_limit": math.inf}).torque_limit == math.inf
    assert _declared(context, _limit_config(), {"torque_limit": 5}).torque_limit == 5.0
    for overrides, message in [
        ({"rate": math.inf}, r"^rate: must be finite, got inf"),
        ({"torque_limit": -math.inf}, r"^torque_limit: must be finite or \.inf, got -inf"),
        ({"torque_limit": math.nan}, r"^torque_limit: must be finite or \.inf, got nan"),
        ({"torque_limit": 0.0}, r"^torque_limit: must be > 0"),
    ]:
        with pytest.raises(ParameterError, match=message):
            _declared(context, _limit_config(), overrides)
    from asoc_ugv_sim.node_params import config_help

    assert ".inf: none" in config_help(_limit_config())


def test_param_rules_and_the_node_identity_are_read_from_the_ros_args() -> None:
    from asoc_ugv_sim.node_runtime import node_identity, override_names, param_rules

    argv = ["sim", "--ros-args", "-r", "__ns:=/robot1", "-p", "a:=1", "--param", "simulator:b.c:=[1, 2]",
            "-p", "controller:d:=x", "--", "--ros-args", "-r", "simulator:__node:=sim2", "-p", "sim2:e:=.inf"]
    rules = param_rules(argv)
    assert [(r.node, r.name, r.value) for r in rules] == [
        (None, "a", "1"), ("simulator", "b.c", "[1, 2]"), ("controller", "d", "x"), ("sim2", "e", ".inf")]
    assert argv[rules[1].index] == "simulator:b.c:=[1, 2]"
    assert node_identity(argv, "simulator") == ("sim2", "/robot1")
    assert node_identity(["sim"], "simulator") == ("simulator", "/")
    assert node_identity(["sim", "--ros-args", "-r", "controller:__ns:=/x"], "simulator") == ("simulator", "/")
    assert override_names(argv, "sim2") == ("a", "e")
    assert override_names(argv, "simulator") == ("a", "b.c")


@pytest.mark.parametrize("namespace", [None, "/robot1"])
def test_node_qualified_overrides_apply_with_and_without_a_namespace(tmp_path: Path, namespace: str | None) -> None:
    # rcl matches `-p simulator:x:=v` by "/simulator" against the fully qualified name, so under a
    # namespace it would be ignored; the rewrite hands it over as a params file section of the FQN.
    import rclpy
    from rclpy.context import Context

    from asoc_ugv_sim.node_runtime import rewrite_node_overrides

    ns = ["-r", f"__ns:={namespace}"] if namespace else []
    pf = tmp_path / "p.yaml"
    pf.write_text("probe:\n  ros__parameters:\n    a: 1\n    b: 1\n")
    argv = ["probe", "--ros-args", *ns, "--params-file", str(pf), "-p", "probe:a:=2", "-p", "probe:v.w:=1e3",
            "-p", "probe:s:=lockstep", "-p", "probe:i:=.inf", "-p", "other:a:=9", "-p", "c:=3"]
    fqn = f"{namespace or ''}/probe"
    rewritten = rewrite_node_overrides(argv, "probe", fqn, tmp_path)
    assert "other:a:=9" in rewritten
    assert "c:=3" in rewritten
    assert "probe:a:=2" not in rewritten
    ctx = Context()
    rclpy.init(args=rewritten, context=ctx)
    try:
        node = rclpy.create_node("probe", context=ctx)
        got = {k: p.value for k, p in node._parameter_overrides.items()}
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    expected = {"a": 2, "v.w": 1000.0, "s": "lockstep", "i": math.inf, "c": 3}
    if namespace is None:
        expected["b"] = 1  # the file's `probe:` section applies to /probe only (rcl), not to /robot1/probe
    assert got == expected


def _limit_node(context: Any) -> Any:
    import rclpy
    from rclpy.task import Future

    from asoc_ugv_sim.node_params import declare_config

    node = rclpy.create_node("probe", context=context)
    node.config = declare_config(node, _limit_config())
    node.done = Future()
    node.done.set_result(True)
    print(f"probe: torque_limit {node.config.torque_limit}, namespace {node.get_namespace()}")
    return node


@pytest.mark.parametrize("namespace", [None, "/robot1"])
@pytest.mark.parametrize("qualified", [False, True])
def test_run_node_refuses_an_unknown_override_and_suggests_the_nearest_name(
    capsys: pytest.CaptureFixture[str], namespace: str | None, qualified: bool
) -> None:
    from asoc_ugv_sim.node_runtime import run_node

    ns = ["-r", f"__ns:={namespace}"] if namespace else []
    prefix = "probe:" if qualified else ""
    argv = ["probe", "--ros-args", *ns, "-p", f"{prefix}torqe_limit:=5.0"]
    assert run_node("probe", "", _limit_node, argv, executor="single") == 2
    assert capsys.readouterr().err.strip() == "probe: unknown parameter 'torqe_limit' (did you mean 'torque_limit'?)"
    argv = ["probe", "--ros-args", *ns, "-p", f"{prefix}torque_limit:=5.0", "-p", "use_sim_time:=false"]
    assert run_node("probe", "", _limit_node, argv, executor="single") == 0
    assert f"probe: torque_limit 5.0, namespace {namespace or '/'}" in capsys.readouterr().out
    assert run_node("probe", "", _limit_node, ["probe", "--ros-args", "-p", "zzz:=1"], executor="single") == 2
    assert "unknown parameter 'zzz' (see probe --help)" in capsys.readouterr().err
