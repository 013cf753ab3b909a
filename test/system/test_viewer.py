"""The ``viewer`` node as a user runs it: a real process on DDS, read by a Foxglove WebSocket client.

A :class:`~reliability_common.FakeVehicle` in the test process publishes /odom and
/joint_states (and the probe a /path and a reference); the test connects to the viewer's
WebSocket server like the Foxglove app does, subscribes to the scene and decodes a SceneUpdate:
the chassis must be where /odom puts it, the casters at the headings /joint_states gives.
"""

from __future__ import annotations

import json
import math
import re
import socket
import time
from typing import Any

import numpy as np
import pytest
from conftest import CONFIG, Processes, executable, wait_until
from foxglove_client import FoxgloveClient, decode_scene_update
from nav_msgs.msg import Odometry, Path
from reliability_common import LATCHED, FakeVehicle, make_path, probe

from asoc_ugv_control.viewer_scene import SCENE_CHANNEL, TRACKING_CHANNEL
from asoc_ugv_sim import interface

POSE = (1.25, -0.75, 0.5)  # x [m], y [m], yaw [rad]
SWIVEL = 0.3  # [rad]


def _port(processes: Processes) -> int | None:
    found = re.search(r"ws://127\.0\.0\.1:(\d+)", processes.log("viewer"))
    return int(found.group(1)) if found else None


def _complete_scene(client: FoxgloveClient, timeout: float) -> dict[str, Any]:
    """Return the first SceneUpdate with the vehicle, reference and path (the last two come after /odom).

    The fake vehicle stands still, so its trail has one point and no line.
    """
    deadline = time.monotonic() + timeout
    seen: set[str] = set()
    while time.monotonic() < deadline:
        entities = decode_scene_update(client.next_message(SCENE_CHANNEL, timeout=timeout)[1])
        seen = set(entities)
        if {"vehicle", "reference", "path"} <= seen:
            return entities
    pytest.fail(f"no complete scene in {timeout} s (last had {sorted(seen)})")


def test_viewer_serves_the_vehicle_live(processes: Processes) -> None:
    processes.start("viewer", [executable("viewer"), "--port", "0", "--ros-args", "--params-file", str(CONFIG)])
    assert wait_until(lambda: _port(processes) is not None, 60.0), processes.log("viewer")
    port = _port(processes)
    with probe("viewer_probe") as p:
        fake = FakeVehicle(p, rate=50.0)
        fake.set(pose=list(POSE), twist=[1.0, 0.0, 0.0], position=[SWIVEL] * 4 + [0.0] * 8)
        path_pub = p.publisher(Path, interface.PATH_TOPIC, LATCHED)
        path_pub.publish(make_path([(0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (2.0, 2.0, 0.0)]))
        ref_pub = p.publisher(Odometry, interface.REFERENCE_TOPIC)
        ref = Odometry()
        ref.header.frame_id = interface.ODOM_FRAME
        ref.pose.pose.position.x, ref.pose.pose.position.y = POSE[0] + 0.01, POSE[1]
        ref.pose.pose.orientation.z, ref.pose.pose.orientation.w = math.sin(POSE[2] / 2), math.cos(POSE[2] / 2)
        p.timer(0.05, lambda: ref_pub.publish(ref))
        with FoxgloveClient(f"ws://127.0.0.1:{port}") as client:
            client.subscribe(SCENE_CHANNEL, 1)
            client.subscribe(TRACKING_CHANNEL, 2)

            entities = _complete_scene(client, timeout=60.0)
            chassis, link0 = entities["vehicle"]["cubes"][:2]
            np.testing.assert_allclose(chassis["position"][:2], POSE[:2], atol=1e-9)
            x, y, z, w = link0["orientation"]
            assert math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)) == pytest.approx(POSE[2] + SWIVEL)
            assert entities["reference"]["arrows"][0]["position"][0] == pytest.approx(POSE[0] + 0.01)
            tracking = json.loads(client.next_message(TRACKING_CHANNEL, timeout=30.0)[1])
            assert tracking["position_error_m"] == pytest.approx(0.01, abs=1e-9)
            assert tracking["speed_mps"] == pytest.approx(1.0)
    assert processes.get("viewer").proc.poll() is None, processes.log("viewer")


def test_viewer_refuses_a_busy_port(processes: Processes) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        proc = processes.start("viewer", [executable("viewer"), "--port", str(busy), "--ros-args", "--params-file",
                                          str(CONFIG)])  # fmt: skip
        assert proc.wait(timeout=60) == 1
    assert "cannot serve on 127.0.0.1" in processes.log("viewer")
