"""The /tf transforms against the model and the URDF (ROS-free).

A wheel frame's position in ``odom``, composed from the transforms, is where the model puts
that wheel (body pose, mounting point, absolute caster heading alpha_i, L_O, L_S); every
frame's pose equals the URDF's forward kinematics at the same joint angles; the order, names,
quaternions (unit, w >= 0), prefix and the wheel-odometry pose are as documented.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import yourdfpy

from asoc_ugv_sim import interface
from asoc_ugv_sim.model import AsocModel
from asoc_ugv_sim.params import VehicleParams
from asoc_ugv_sim.transforms import Transform, static_transforms, vehicle_transforms
from asoc_ugv_sim.urdf import vehicle_urdf

TABLE2 = VehicleParams.table2()
ODD = VehicleParams(**{
    **TABLE2.to_mapping(),
    "caster_mount_radius": [0.3, 0.5, 0.42],
    "caster_mount_angle": [0.2, 2.3, -1.9],
    "wheel_split": 0.2,
    "caster_offset": 0.11,
})  # fmt: skip


def matrix(t: Transform) -> np.ndarray:
    """Homogeneous 4x4 matrix of a transform."""
    x, y, z, w = t.rotation
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = t.translation
    return out


def poses_in_root(transforms: list[Transform]) -> dict[str, np.ndarray]:
    """Every frame's pose in the tree's root, composed parent first."""
    by_child = {t.child: t for t in transforms}
    root = next(t.parent for t in transforms if t.parent not in by_child)
    poses = {root: np.eye(4)}

    def pose(frame: str) -> np.ndarray:
        if frame not in poses:
            t = by_child[frame]
            poses[frame] = pose(t.parent) @ matrix(t)
        return poses[frame]

    for frame in by_child:
        pose(frame)
    return poses


def random_state(model: AsocModel, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = model.initial_state(pose=(1.3, -0.7, 2.9), caster_headings=rng.uniform(-7.0, 7.0, model.n))
    x[6 + model.n :] = rng.uniform(-50.0, 50.0, 2 * model.n)  # wheel angles after many turns
    return x


@pytest.mark.parametrize("params", [TABLE2, ODD], ids=["table2", "odd3"])
def test_wheel_frames_sit_where_the_model_puts_the_wheels(params: VehicleParams) -> None:
    model = AsocModel(params)
    x = random_state(model, 3)
    pose, _, alpha, _ = model.split(x)
    frames = poses_in_root([*static_transforms(params), *vehicle_transforms(model, x)])
    assert next(iter(frames)) == interface.ODOM_FRAME
    body = np.array([[math.cos(pose[2]), -math.sin(pose[2])], [math.sin(pose[2]), math.cos(pose[2])]])
    for j, wheel in enumerate(interface.wheel_frame_names(model.n)):
        i, side = divmod(j, 2)
        c1 = np.array([math.cos(alpha[i]), math.sin(alpha[i])])  # caster heading (absolute)
        c2 = np.array([-c1[1], c1[0]])
        lateral = 0.5 * params.wheel_split * (1.0 if side else -1.0)
        expected = pose[:2] + body @ params.mount_points[i] - params.caster_offset * c1 + lateral * c2
        np.testing.assert_allclose(frames[wheel][:3, 3], [*expected, params.wheel_radius], atol=1e-12)
        # the axle is c2 (the wheel frame's y axis), whatever the wheel angle
        np.testing.assert_allclose(frames[wheel][:2, 1], c2, atol=1e-12)


@pytest.mark.parametrize("params", [TABLE2, ODD], ids=["table2", "odd3"])
def test_transforms_equal_the_urdf_kinematics(params: VehicleParams) -> None:
    model = AsocModel(params)
    x = random_state(model, 5)
    urdf = yourdfpy.URDF.load(io.StringIO(vehicle_urdf(params)))  # type: ignore[arg-type]
    urdf.update_cfg(np.concatenate((model.swivel_angles(x), model.split(x)[3])))
    transforms = vehicle_transforms(model, x)
    frames = poses_in_root([*static_transforms(params), *transforms[1:]])  # base_link as the root
    assert set(frames) == set(urdf.link_map)
    for frame, pose in frames.items():
        np.testing.assert_allclose(pose, urdf.get_transform(frame, interface.BASE_FRAME), atol=1e-12)


def test_order_names_and_quaternions() -> None:
    model = AsocModel(TABLE2)
    x = random_state(model, 11)
    transforms = vehicle_transforms(model, x, prefix="r1/")
    n = model.n
    assert (transforms[0].parent, transforms[0].child) == ("r1/odom", "r1/base_link")
    casters = ["r1/" + f for f in interface.caster_frame_names(n)]
    assert [t.child for t in transforms[1:]] == casters + ["r1/" + f for f in interface.wheel_frame_names(n)]
    assert [t.parent for t in transforms[1 : 1 + n]] == ["r1/chassis"] * n
    assert [t.parent for t in transforms[1 + n :]] == [c for c in casters for _ in range(2)]
    for t in transforms:
        assert math.fsum(q * q for q in t.rotation) == pytest.approx(1.0, abs=1e-12)
        assert t.rotation[3] >= 0.0  # wrapped angles: no sign flips between samples
    assert static_transforms(TABLE2, "r1/") == [
        Transform("r1/base_link", "r1/chassis", (0.0, 0.0, TABLE2.wheel_radius), (0.0, 0.0, 0.0, 1.0))
    ]


def test_joint_angles_are_the_joint_states_ones() -> None:
    model = AsocModel(TABLE2)
    x = random_state(model, 13)
    transforms = vehicle_transforms(model, x)
    n = model.n
    swivel = [2.0 * math.atan2(t.rotation[2], t.rotation[3]) for t in transforms[1 : 1 + n]]
    np.testing.assert_allclose(swivel, model.swivel_angles(x), atol=1e-12)
    wheels = np.array([2.0 * math.atan2(t.rotation[1], t.rotation[3]) for t in transforms[1 + n :]])
    np.testing.assert_allclose(np.cos(wheels - model.split(x)[3]), 1.0, atol=1e-12)


def test_base_pose_replaces_the_ground_truth() -> None:
    model = AsocModel(TABLE2)
    x = random_state(model, 17)
    odom = vehicle_transforms(model, x, base_pose=np.array([0.5, 0.25, -3.0]))[0]
    assert odom.translation == (0.5, 0.25, 0.0)
    np.testing.assert_allclose(odom.rotation, (0.0, 0.0, math.sin(-1.5), math.cos(-1.5)), atol=1e-15)
    truth = vehicle_transforms(model, x)[0]
    assert truth.translation == (1.3, -0.7, 0.0)


@pytest.mark.parametrize("params", [TABLE2, ODD])
def test_transform_values_are_vehicle_transforms_bit_for_bit(params: VehicleParams) -> None:
    from asoc_ugv_sim.tf_output import SerializedTf
    from asoc_ugv_sim.transforms import transform_values

    model = AsocModel(params)
    rng = np.random.default_rng(8)
    out = np.empty((3 * model.n + 1, 7))
    cdr = SerializedTf(vehicle_transforms(model, model.initial_state(), prefix="r1/"))
    for k in range(100):
        x = model.initial_state(pose=tuple(rng.normal(scale=20.0, size=3)), velocity=tuple(rng.normal(size=3)),
                                caster_headings=rng.normal(scale=20.0, size=model.n))
        x[6 + model.n :] = rng.normal(scale=100.0, size=2 * model.n)
        base = rng.normal(scale=5.0, size=3) if k % 2 else None
        transforms = vehicle_transforms(model, x, base_pose=base, prefix="r1/")
        expected = np.array([(*t.translation, *t.rotation) for t in transforms])
        got = transform_values(model, x, out, base_pose=base)
        assert np.array_equal(got.view(np.int64), expected.view(np.int64))
        assert cdr.fill_values(123, got) == cdr.fill(123, transforms)
