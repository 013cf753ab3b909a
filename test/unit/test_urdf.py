"""The generated URDF, parsed by an independent URDF library (yourdfpy), not by string checks.

What is checked: the committed ``urdf/asoc_ugv.urdf`` is the default vehicle's document; the
tree connects ``base_link`` to every wheel; joint names, types and axes; masses and inertias
equal the parameters (the caster assembly's mass, c.o.m. and yaw inertia J_C recomputed from
the links); the wheel positions follow the caster geometry at any joint angles; a prefix moves
every link and no joint; parameters that have no URDF are refused.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import yourdfpy
from conftest import CONFIG, REPO

from asoc_ugv_sim import interface
from asoc_ugv_sim.params import VehicleParams, load_vehicle_params
from asoc_ugv_sim.urdf import WHEEL_MASS, UrdfError, vehicle_urdf

TABLE2 = VehicleParams.table2()
# Three casters, uneven mounting: nothing may depend on the prototype's symmetry.
ODD = VehicleParams(**{
    **TABLE2.to_mapping(),
    "caster_mount_radius": [0.3, 0.5, 0.42],
    "caster_mount_angle": [0.2, 2.3, -1.9],
    "wheel_split": 0.2,
    "caster_offset": 0.11,
    "caster_com_offset": 0.03,
})  # fmt: skip


def load(params: VehicleParams, **kwargs: object) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(io.StringIO(vehicle_urdf(params, **kwargs)))  # type: ignore[arg-type]


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def test_committed_urdf_is_the_default_vehicle() -> None:
    committed = (REPO / "urdf" / "asoc_ugv.urdf").read_text(encoding="utf-8")
    regenerate = "python -m asoc_ugv_sim.urdf config/asoc_ugv.yaml > urdf/asoc_ugv.urdf"
    assert committed == vehicle_urdf(load_vehicle_params(CONFIG)), f"out of date: {regenerate}"


@pytest.mark.parametrize("params", [TABLE2, ODD], ids=["table2", "odd3"])
def test_tree_connects_base_link_to_every_wheel(params: VehicleParams) -> None:
    urdf = load(params)
    assert urdf.validate()
    assert urdf.base_link == interface.BASE_FRAME
    parent = {j.child: j.parent for j in urdf.robot.joints}
    n = params.n_casters
    wheels = interface.wheel_frame_names(n)
    expected = {interface.BASE_FRAME, interface.CHASSIS_FRAME, *interface.caster_frame_names(n), *wheels}
    assert set(urdf.link_map) == expected
    for i, wheel in enumerate(wheels):
        chain = [wheel]
        while chain[-1] in parent:
            chain.append(parent[chain[-1]])
        assert chain == [wheel, f"caster{i // 2}_link", interface.CHASSIS_FRAME, interface.BASE_FRAME]


@pytest.mark.parametrize("params", [TABLE2, ODD], ids=["table2", "odd3"])
def test_joint_names_types_and_axes(params: VehicleParams) -> None:
    urdf = load(params)
    n = params.n_casters
    assert urdf.actuated_joint_names == interface.joint_names(n)
    assert urdf.joint_map["chassis_joint"].type == "fixed"
    for name in interface.swivel_joint_names(n):
        joint = urdf.joint_map[name]
        assert joint.type == "continuous"
        np.testing.assert_array_equal(joint.axis, [0.0, 0.0, 1.0])
    for name in interface.wheel_joint_names(n):
        joint = urdf.joint_map[name]
        assert joint.type == "continuous"
        np.testing.assert_array_equal(joint.axis, [0.0, 1.0, 0.0])  # the axle: c2 of the caster


@pytest.mark.parametrize("params", [TABLE2, ODD], ids=["table2", "odd3"])
def test_masses_and_inertias_equal_the_parameters(params: VehicleParams) -> None:
    urdf = load(params)
    links = urdf.link_map
    assert links[interface.BASE_FRAME].inertial is None  # KDL refuses an inertia on the root
    chassis = links[interface.CHASSIS_FRAME].inertial
    assert chassis.mass == pytest.approx(params.chassis_mass, rel=1e-9)
    assert chassis.inertia[2, 2] == pytest.approx(params.chassis_inertia, rel=1e-9)
    total = sum(link.inertial.mass for link in urdf.robot.links if link.inertial is not None)
    assert total == pytest.approx(params.total_mass, rel=1e-9)

    n = params.n_casters
    urdf.update_cfg(np.zeros(3 * n))
    for i, caster in enumerate(interface.caster_frame_names(n)):
        parts = [caster, *interface.wheel_frame_names(n)[2 * i : 2 * i + 2]]
        masses, positions, yaw = [], [], []
        for part in parts:
            inertial = links[part].inertial
            pose = urdf.get_transform(part, caster) @ inertial.origin  # c.o.m. frame in the caster frame
            masses.append(inertial.mass)
            positions.append(pose[:3, 3])
            yaw.append((pose[:3, :3] @ inertial.inertia @ pose[:3, :3].T)[2, 2])
        masses_arr, positions_arr = np.array(masses), np.array(positions)
        assert masses_arr.sum() == pytest.approx(params.caster_mass, rel=1e-9)
        com = masses_arr @ positions_arr / masses_arr.sum()
        # b ahead of the axle, which is L_O behind the swivel axis on the caster's x axis (c1)
        np.testing.assert_allclose(com, [-(params.caster_offset - params.caster_com_offset), 0.0, 0.0], atol=1e-9)
        planar = positions_arr[:, :2] - com[:2]
        j_c = sum(yaw) + float(masses_arr @ np.sum(planar**2, axis=1))
        assert j_c == pytest.approx(params.caster_inertia, rel=1e-9)
        for wheel in parts[1:]:
            assert links[wheel].inertial.mass == pytest.approx(WHEEL_MASS)
            assert links[wheel].inertial.inertia[1, 1] == pytest.approx(params.wheel_inertia, rel=1e-9)


@pytest.mark.parametrize("params", [TABLE2, ODD], ids=["table2", "odd3"])
def test_wheel_positions_follow_the_caster_geometry(params: VehicleParams) -> None:
    urdf = load(params)
    n = params.n_casters
    rng = np.random.default_rng(7)
    swivel = rng.uniform(-4.0, 4.0, n)  # beyond +-pi: the swivel turns without limit
    urdf.update_cfg(np.concatenate((swivel, rng.uniform(-20.0, 20.0, 2 * n))))
    points = params.mount_points
    for j, wheel in enumerate(interface.wheel_frame_names(n)):
        i, side = divmod(j, 2)
        lateral = 0.5 * params.wheel_split * (1.0 if side else -1.0)  # right wheel at -L_S / 2 along c2
        expected = points[i] + rot_z(swivel[i]) @ np.array([-params.caster_offset, lateral])
        position = urdf.get_transform(wheel, interface.BASE_FRAME)[:3, 3]
        np.testing.assert_allclose(position, [*expected, params.wheel_radius], atol=1e-12)


def test_prefix_moves_every_link_and_no_joint() -> None:
    urdf = load(ODD, prefix="robot2/")
    assert all(name.startswith("robot2/") for name in urdf.link_map)
    assert urdf.base_link == "robot2/" + interface.BASE_FRAME
    assert urdf.actuated_joint_names == interface.joint_names(ODD.n_casters)
    assert urdf.robot.name == "asoc3"


def test_refuses_what_has_no_urdf() -> None:
    with pytest.raises(UrdfError, match="wheel_mass"):
        vehicle_urdf(TABLE2, wheel_mass=0.0)
    with pytest.raises(UrdfError, match="caster_mass"):
        vehicle_urdf(TABLE2, wheel_mass=4.0)  # two wheels heavier than the caster
    tiny = VehicleParams(**{**TABLE2.to_mapping(), "caster_inertia": 1e-4})
    with pytest.raises(UrdfError, match="caster_inertia"):
        vehicle_urdf(tiny)
