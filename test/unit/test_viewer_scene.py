"""The live view's Foxglove side without ROS: the SceneUpdate's entities, and the server over WebSocket."""

from __future__ import annotations

import json
import math
import threading

import numpy as np
import pytest
from foxglove_client import FoxgloveClient, decode_scene_update

from asoc_ugv_control.scene import vehicle_parts
from asoc_ugv_control.viewer_scene import (
    MAX_PATH_POINTS,
    SCENE_CHANNEL,
    TRACKING_CHANNEL,
    LiveView,
    scene_update,
)
from asoc_ugv_sim.params import VehicleParams

T2 = VehicleParams.table2()
POSE = np.array([1.5, -0.5, 0.3])
ALPHA = np.array([0.3, 1.0, -2.0, 0.5])


def test_scene_update_entities_follow_the_parts() -> None:
    path = np.column_stack([np.linspace(0, 10, 5000), np.zeros(5000)])
    update = scene_update(T2, POSE, ALPHA, np.arange(8.0), stamp_ns=5_000_000_123, reference=np.array([1.6, -0.5, 0.0]),
                          trail_xy=np.zeros((3, 2)), path_xy=path)  # fmt: skip
    entities = decode_scene_update(update.encode())
    assert set(entities) == {"vehicle", "reference", "trail", "path"}
    vehicle = entities["vehicle"]
    assert vehicle["frame_id"] == "odom"
    parts = vehicle_parts(T2, POSE, ALPHA, np.arange(8.0))
    wheels = [p for p in parts if p.kind == "wheel"]
    assert len(vehicle["cylinders"]) == len(wheels) == 8
    # Cubes: chassis, then per caster its link and a spoke per wheel.
    assert len(vehicle["cubes"]) == 1 + 4 * 3
    np.testing.assert_allclose(vehicle["cubes"][0]["position"], parts[0].position, atol=1e-12)
    np.testing.assert_allclose(vehicle["cubes"][0]["size"], parts[0].size, atol=1e-12)
    for cyl, wheel in zip(vehicle["cylinders"], wheels, strict=True):
        np.testing.assert_allclose(cyl["position"], wheel.position, atol=1e-12)
        x, y, z, w = cyl["orientation"]
        axis = (2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y))  # the cylinder's z axis
        np.testing.assert_allclose(axis, (-math.sin(wheel.yaw), math.cos(wheel.yaw), 0.0), atol=1e-12)  # the axle
    arrow = entities["reference"]["arrows"][0]
    assert arrow["position"][:2] == pytest.approx((1.6, -0.5))
    assert entities["path"]["lines"] == 1
    assert MAX_PATH_POINTS < 5000  # the path was decimated


def test_live_view_serves_the_scene_over_websocket() -> None:
    view = LiveView(port=0)
    stop = threading.Event()

    def feed() -> None:
        k = 0
        while not stop.is_set():
            k += 1
            view.publish(scene_update(T2, POSE, ALPHA, stamp_ns=k * 1_000_000), pose=POSE, stamp_ns=k * 1_000_000,
                         tracking={"position_error_m": 0.002, "speed_mps": 1.0})  # fmt: skip
            stop.wait(0.05)

    thread = threading.Thread(target=feed, daemon=True)
    thread.start()
    try:
        with FoxgloveClient(f"ws://127.0.0.1:{view.port}") as client:
            scene = client.wait_for_channel(SCENE_CHANNEL)
            assert scene["encoding"] == "protobuf"
            assert scene["schemaName"] == "foxglove.SceneUpdate"
            client.subscribe(SCENE_CHANNEL, 1)
            client.subscribe(TRACKING_CHANNEL, 2)
            _, payload = client.next_message(SCENE_CHANNEL)
            chassis = decode_scene_update(payload)["vehicle"]["cubes"][0]
            assert chassis["position"][:2] == pytest.approx(tuple(POSE[:2]))
            _, data = client.next_message(TRACKING_CHANNEL)
            assert json.loads(data)["position_error_m"] == pytest.approx(0.002)
    finally:
        stop.set()
        thread.join()
        view.close()
