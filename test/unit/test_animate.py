"""The vehicle's part poses (scene.py), the animation (animate.py) and ``analyze --animate``.

The synthetic bag (our BagWriter, no ROS) holds a vehicle driving a quarter circle of radius
2 m at 1 m/s while turning, casters along the velocity, its /path and its vehicle in the
metadata. The animation's frames are read back with Pillow: the chassis outline, drawn in a
colour of its own, must sit where /odom puts the vehicle.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from bag_messages import joint_state_cdr, odometry_cdr
from PIL import Image

from asoc_ugv_control.analyze import analyze_bag, main
from asoc_ugv_control.animate import CHASSIS_EDGE, AnimationError, frame_times, write_animation
from asoc_ugv_control.bag_animation import run_arrays, vehicle_from_custom_data, vehicle_metadata
from asoc_ugv_control.scene import chassis_box, footprint, part_quaternion, vehicle_parts
from asoc_ugv_sim import interface
from asoc_ugv_sim.bag import BagWriter, make_qos
from asoc_ugv_sim.bag.metadata import typestore
from asoc_ugv_sim.params import ParameterError, VehicleParams

T2 = VehicleParams.table2()
RADIUS, SPEED, DURATION = 2.0, 1.0, 3.0  # [m], [m/s], [s]
STAMP0_NS = 50_000_000_000


# ----------------------------------------------------------------------------------- geometry


def test_parts_of_table2_by_hand() -> None:
    """Caster 0 of Table II (mounted at (0.415, 0)) with phi = pi/2 and alpha_0 = pi, every number by hand."""
    pose = np.array([1.0, 2.0, math.pi / 2])
    alpha = np.array([math.pi, 0.0, 0.0, 0.0])
    parts = vehicle_parts(T2, pose, alpha, wheel_angles=np.arange(8.0))
    assert [p.name for p in parts[:4]] == ["base_link", "caster0", "caster0_right_wheel", "caster0_left_wheel"]
    assert len(parts) == 1 + 3 * 4
    chassis, link, right, left = parts[:4]
    np.testing.assert_allclose(chassis.position[:2], (1.0, 2.0), atol=1e-12)  # symmetric mounting: centred
    assert chassis.yaw == pytest.approx(math.pi / 2)
    assert chassis.size[:2] == pytest.approx((0.83, 0.83))
    # C_0 = (1, 2) + R(pi/2) (0.415, 0) = (1, 2.415); c1 = (-1, 0), c2 = (0, -1); axle = C_0 - L_O c1.
    axle = np.array([1.0 + 0.1425, 2.415])
    np.testing.assert_allclose(link.position[:2], (1.0 + 0.1425 / 2, 2.415), atol=1e-12)
    np.testing.assert_allclose(right.position[:2], axle + np.array([0.0, 0.1425]), atol=1e-12)  # axle - c2 L_S / 2
    np.testing.assert_allclose(left.position[:2], axle - np.array([0.0, 0.1425]), atol=1e-12)
    assert right.position[2] == pytest.approx(0.08)  # axle at the wheel radius
    assert (right.spin, left.spin) == (0.0, 1.0)
    assert right.yaw == pytest.approx(math.pi)


def test_two_caster_chassis_has_a_width() -> None:
    p = VehicleParams(**{**T2.to_mapping(), "caster_mount_radius": [0.3, 0.3], "caster_mount_angle": [0.0, math.pi]})
    centre, (length, width) = chassis_box(p)
    assert centre == pytest.approx((0.0, 0.0), abs=1e-12)
    assert (length, width) == pytest.approx((0.6, p.wheel_split))


def test_footprint_and_quaternion() -> None:
    part = vehicle_parts(T2, np.array([0.0, 0.0, 0.3]), np.full(4, 0.3))[0]
    corners = footprint(part)
    np.testing.assert_allclose(corners.mean(axis=0), part.position[:2], atol=1e-12)
    edge = corners[1] - corners[0]  # along the part's x axis
    assert math.atan2(edge[1], edge[0]) == pytest.approx(0.3)
    assert np.linalg.norm(edge) == pytest.approx(part.size[0])
    wheel = vehicle_parts(T2, np.zeros(3), np.full(4, 0.7), wheel_angles=np.full(8, 0.4))[2]
    x, y, z, w = part_quaternion(wheel)
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    # The axle (y) stays horizontal along c2; the x axis is pitched down by the spin about it.
    np.testing.assert_allclose(rot[:, 1], (-math.sin(0.7), math.cos(0.7), 0.0), atol=1e-12)
    x_axis = (math.cos(0.7) * math.cos(0.4), math.sin(0.7) * math.cos(0.4), -math.sin(0.4))
    np.testing.assert_allclose(rot[:, 0], x_axis, atol=1e-12)


def test_frame_times() -> None:
    assert frame_times(0.0, 2.0, 10.0).size == 21
    np.testing.assert_allclose(frame_times(1.0, 3.0, 10.0, speedup=2.0), 1.0 + 0.2 * np.arange(11))
    assert frame_times(0.0, 14.0, 10.0, duration=3.0).size == 31
    for bad in ({"speedup": 0.0}, {"duration": -1.0}, {"speedup": 1.0, "duration": 1.0}):
        with pytest.raises(AnimationError):
            frame_times(0.0, 1.0, 10.0, **bad)
    with pytest.raises(AnimationError):
        frame_times(0.0, 1.0, 0.0)


def test_vehicle_metadata_round_trip() -> None:
    p = VehicleParams(**{**T2.to_mapping(), "caster_offset": 0.2, "caster_mount_radius": [0.5, 0.5, 0.4],
                          "caster_mount_angle": [0.0, 2.0, 4.0]})
    assert vehicle_from_custom_data(vehicle_metadata(p)) == p
    assert vehicle_from_custom_data({"label": "x"}) is None
    with pytest.raises(ParameterError, match="caster_offset"):
        vehicle_from_custom_data({**vehicle_metadata(T2), "vehicle.caster_offset": "-1"})


# ----------------------------------------------------------------------------------- a bag


def motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose (T, 3), inertial velocity (T, 2) and caster headings (T, 4) of the synthetic run."""
    ang = SPEED * t / RADIUS
    pose = np.column_stack([RADIUS * np.sin(ang), RADIUS * (1 - np.cos(ang)), 0.4 * t])
    vel = SPEED * np.column_stack([np.cos(ang), np.sin(ang)])
    return pose, vel, np.repeat(ang[:, None], 4, axis=1)


def _path_cdr(xy: np.ndarray) -> bytes:
    t = typestore().types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="odom")
    poses = [
        t["geometry_msgs/msg/PoseStamped"](
            header=header,
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
        )
        for x, y in xy
    ]
    return bytes(typestore().serialize_cdr(t["nav_msgs/msg/Path"](header=header, poses=poses), "nav_msgs/msg/Path"))


def write_bag(path: Path, *, custom: dict[str, str] | None = None) -> None:
    t = np.arange(0.0, DURATION + 1e-9, 0.01)
    pose, vel, alpha = motion(t)
    names = interface.joint_names(4)
    with BagWriter(path, custom_data=custom or {}) as bag:
        for topic, msgtype in ((interface.ODOM_TOPIC, "nav_msgs/msg/Odometry"),
                               (interface.REFERENCE_TOPIC, "nav_msgs/msg/Odometry"),
                               (interface.JOINT_STATES_TOPIC, "sensor_msgs/msg/JointState")):  # fmt: skip
            bag.add_topic(topic, msgtype, qos=[make_qos()])
        bag.add_topic(interface.PATH_TOPIC, "nav_msgs/msg/Path", qos=[make_qos(durability="transient_local", depth=1)])
        bag.write(interface.PATH_TOPIC, STAMP0_NS, _path_cdr(motion(np.linspace(0, DURATION, 50))[0][:, :2]))
        for k in range(t.size):
            stamp = STAMP0_NS + round(t[k] * 1e9)
            c, s = math.cos(pose[k, 2]), math.sin(pose[k, 2])
            body = (c * vel[k, 0] + s * vel[k, 1], -s * vel[k, 0] + c * vel[k, 1], 0.4)
            bag.write(interface.ODOM_TOPIC, stamp + 1, odometry_cdr(stamp, pose[k], body))
            ref = pose[k] + (0.01, 0.0, 0.0)
            ref_cdr = odometry_cdr(stamp, ref, body, child_frame_id=interface.REFERENCE_FRAME)
            bag.write(interface.REFERENCE_TOPIC, stamp + 2, ref_cdr)
            swivel = np.angle(np.exp(1j * (alpha[k] - pose[k, 2])))
            bag.write(interface.JOINT_STATES_TOPIC, stamp + 3, joint_state_cdr(stamp, names, [*swivel, *np.zeros(8)]))


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("anim") / "bag"
    write_bag(path, custom={"label": "circle", **vehicle_metadata(T2)})
    return path


def _edge_centroid(frame: Image.Image, box: tuple[int, int, int, int]) -> np.ndarray:
    """Pixel centroid (column, row) of the chassis-outline colour inside ``box``."""
    rgb = np.asarray(frame.convert("RGB")).astype(int)
    key = np.array([int(CHASSIS_EDGE[i : i + 2], 16) for i in (1, 3, 5)])
    mask = np.all(np.abs(rgb - key) <= 40, axis=2)
    c0, r0, c1, r1 = box
    inside = np.zeros_like(mask)
    inside[r0:r1, c0:c1] = True
    rows, cols = np.nonzero(mask & inside)
    assert rows.size > 20, "the chassis outline is not in the frame"
    return np.array([cols.mean(), rows.mean()])


def test_frames_show_the_vehicle_where_odom_says(bag: Path, tmp_path: Path) -> None:
    run = run_arrays(analyze_bag(bag))
    assert run.path_xy is not None
    assert run.path_xy.shape == (50, 2)
    assert run.alpha is not None
    out = tmp_path / "a.gif"
    info = write_animation(run, out, fps=10.0, speedup=1.0)
    assert info.frame_times.size == 31  # 0 .. 3 s at 10 fps
    with Image.open(out) as gif:
        assert gif.n_frames == 31
        assert gif.size == info.size_px
        for k in (0, 15, 30):
            gif.seek(k)
            expected = info.overview_to_pixel(motion(np.array([info.frame_times[k]]))[0][:, :2])[0]
            found = _edge_centroid(gif, info.overview_box_px)
            assert np.hypot(*(found - expected)) < 2.0, (k, found, expected)


def test_cli_animate(bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "analysis"
    assert main([str(bag), "--out", str(out), "--no-plots", "--animate", "--fps", "5", "--duration", "2"]) == 0
    gif = out / "animation.gif"
    assert f"animation: {gif} (11 frames at 5 fps)" in capsys.readouterr().out
    with Image.open(gif) as im:
        assert im.n_frames == 11
        assert im.info["duration"] == 200  # [ms]
    for bad in (["--animate", str(tmp_path / "x.png")], ["--animate", "--fps", "0"]):
        with pytest.raises(SystemExit) as exit_info:
            main([str(bag), *bad])
        assert exit_info.value.code == 2


def test_bag_without_vehicle_or_path_is_drawn_as_table2(tmp_path: Path) -> None:
    path = tmp_path / "plain"
    write_bag(path)
    notes: list[str] = []
    run = run_arrays(analyze_bag(path), notes)
    assert run.params == T2
    assert any("Table II" in n for n in notes)
