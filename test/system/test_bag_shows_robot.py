"""A bag of the main job shows the robot: /tf, /tf_static and /robot_description are in it.

``run_demo`` records every topic; the simulator publishes the URDF of its vehicle on
``/robot_description`` and ``/tf_static`` once (transient local, so the recorder, started
first, gets them), and ``/tf`` with every state. The bag is read here with the independent
MCAP decoder (``mcap`` + ``mcap_ros2``, not our reader), as Foxglove would: the URDF
parses (yourdfpy), its movable joints are exactly the ``/joint_states`` names, and every
frame of ``/tf`` and ``/tf_static`` connects to ``odom``.
"""

from __future__ import annotations

import io
import subprocess
from collections import defaultdict
from pathlib import Path

import yourdfpy
from conftest import DOMAIN_ID, executable
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def _messages(mcap_path: Path, topics: set[str]) -> dict[str, list[object]]:
    out: dict[str, list[object]] = defaultdict(list)
    with mcap_path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages(topics=sorted(topics)):
            out[channel.topic].append(decoded)
    return out


def test_demo_bag_holds_the_urdf_and_tf_that_connect_every_frame_to_odom(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    argv = [executable("run_demo"), "--shape", "line", "--size", "1.0", "--speed", "1.0", "--out", str(out),
            "--domain-id", str(DOMAIN_ID), "--no-animation"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (mcap_path,) = out.rglob("*.mcap")
    msgs = _messages(mcap_path, {"/tf", "/tf_static", "/robot_description", "/joint_states"})
    for topic in ("/tf", "/tf_static", "/robot_description", "/joint_states"):
        assert msgs[topic], f"{topic} is not in the bag"

    urdf = yourdfpy.URDF.load(io.StringIO(msgs["/robot_description"][-1].data), build_scene_graph=False,
                              load_meshes=False)
    movable = {name for name, joint in urdf.joint_map.items() if joint.type != "fixed"}
    assert movable == set(msgs["/joint_states"][-1].name)

    parent: dict[str, str] = {}
    for msg in (*msgs["/tf_static"], *msgs["/tf"][-50:]):
        for t in msg.transforms:
            parent[t.child_frame_id] = t.header.frame_id
    assert set(parent) >= {link for link in urdf.link_map if link != urdf.base_link}, "a URDF link has no transform"
    for frame in parent:
        seen, f = set(), frame
        while f in parent and f not in seen:
            seen.add(f)
            f = parent[f]
        assert f == "odom", f"frame {frame} ends at {f}, not odom"
