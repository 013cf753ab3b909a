"""Reliability: our runs never talk to another ROS system on the same machine.

Tests run on the domain conftest draws (``ROS_DOMAIN_ID`` = Y, localhost discovery),
the demo on a random one (``isolated_ros_env``). Here a second system runs on another
domain X, as a neighbour's robot or another test run would: a "foreign" publisher of
``/odom`` (the name our simulator uses too), ``/joint_states`` and a marker topic,
and a foreign observer. Our side is a real simulator (its node renamed to a name unique
to this run) and the probe. Each side lists the ROS graph (``get_topic_names_and_types``,
``get_node_names``, publishers of ``/odom``) after a bounded discovery wait:

* positive control first: each side must see the other process of its own domain (our
  probe sees the simulator's topics; the foreign observer sees the foreign publisher's
  marker), so discovery has had time to work (at most 30 s);
* then 3 s more, and neither side may see anything of the other: no marker topic, no
  foreign node, and ``/odom`` published only by the side's own node.

The names carry this run's process id, so a third system on either domain (another
helper's run) cannot be mistaken for ours or theirs.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from conftest import CONFIG, DOMAIN_ID, Processes, executable
from reliability_common import Probe, wait

from asoc_ugv_control.process_group import isolated_ros_env

TAG = f"iso{os.getpid()}"
OUR_NODE = f"simulator_{TAG}"
FOREIGN_NODE = f"foreign_{TAG}"
MARKER = f"/foreign_marker_{TAG}"

FOREIGN_PUBLISHER = r"""
import sys, rclpy
from rclpy.node import Node
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import String
rclpy.init()
node = Node(sys.argv[1])
pubs = [node.create_publisher(Odometry, "/odom", 10), node.create_publisher(JointState, "/joint_states", 10),
        node.create_publisher(String, sys.argv[2], 10)]
def tick():
    pubs[0].publish(Odometry()); pubs[1].publish(JointState()); pubs[2].publish(String(data="foreign"))
node.create_timer(0.05, tick)
print("foreign publisher up", flush=True)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""

FOREIGN_OBSERVER = r"""
import json, sys, time, rclpy
rclpy.init()
node = rclpy.create_node(sys.argv[1] + "_observer")
marker, out = sys.argv[2], sys.argv[3]
deadline = time.monotonic() + 30.0
def topics():
    return {name for name, _ in node.get_topic_names_and_types()}
while time.monotonic() < deadline and marker not in topics():
    rclpy.spin_once(node, timeout_sec=0.1)
seen_marker = marker in topics()
end = time.monotonic() + 3.0
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
result = {
    "seen_marker": seen_marker,
    "topics": sorted(topics()),
    "nodes": sorted(node.get_node_names()),
    "odom_publishers": sorted(i.node_name for i in node.get_publishers_info_by_topic("/odom")),
    "domain": node.get_domain_id() if hasattr(node, "get_domain_id") else None,
}
with open(out, "w") as f:
    json.dump(result, f)
print("observed", flush=True)
"""


def test_two_domains_do_not_see_each_other(processes: Processes, tmp_path: Path) -> None:
    foreign_domain = 1 + (DOMAIN_ID + 49) % 100  # another id of the safe range 1..100
    assert foreign_domain != DOMAIN_ID
    foreign_env = isolated_ros_env(foreign_domain)
    assert foreign_env["ROS_DOMAIN_ID"] == str(foreign_domain)

    pub_script = tmp_path / "foreign_publisher.py"
    pub_script.write_text(FOREIGN_PUBLISHER)
    obs_script = tmp_path / "foreign_observer.py"
    obs_script.write_text(FOREIGN_OBSERVER)
    seen_by_foreign = tmp_path / "foreign_view.json"

    processes.start("simulator", [executable("simulator"), "--ros-args", "--params-file", str(CONFIG),
                                  "-r", f"__node:={OUR_NODE}"])
    processes.start("foreign_publisher", [sys.executable, str(pub_script), FOREIGN_NODE, MARKER], env=foreign_env)
    assert processes.wait_for_log("foreign_publisher", "foreign publisher up", 60), processes.log("foreign_publisher")

    with Probe(f"probe_{TAG}") as probe:
        node = probe.node

        def our_topics() -> set[str]:
            return {name for name, _ in node.get_topic_names_and_types()}

        # positive control on our domain: the simulator's topics are seen (another process)
        assert wait(lambda: {"/joint_states", "/wheel_odom", "/odom"} <= our_topics(), 30.0), our_topics()
        assert wait(lambda: OUR_NODE in node.get_node_names(), 30.0), node.get_node_names()
        # the foreign observer runs while our simulator publishes, and makes its own positive control
        obs = processes.start("foreign_observer", [sys.executable, str(obs_script), FOREIGN_NODE, MARKER,
                                                   str(seen_by_foreign)], env=foreign_env)
        time.sleep(3.0)  # discovery on our side has had ample time to find anything there is to find
        topics_here = our_topics()
        nodes_here = node.get_node_names()
        odom_pubs_here = sorted(i.node_name for i in node.get_publishers_info_by_topic("/odom"))
        assert obs.wait(timeout=60) == 0, processes.log("foreign_observer")

    foreign = json.loads(seen_by_foreign.read_text())
    print(
        f"domain {DOMAIN_ID} (ours) sees {len(topics_here)} topics, /odom from {odom_pubs_here}; "
        f"domain {foreign_domain} (foreign) sees {len(foreign['topics'])} topics, "
        f"/odom from {foreign['odom_publishers']}"
    )
    # the foreign side discovered its own publisher, so its view is a real one
    assert foreign["seen_marker"], foreign
    assert FOREIGN_NODE in foreign["nodes"]
    # ... and it sees nothing of ours
    assert OUR_NODE not in foreign["nodes"], foreign["nodes"]
    assert f"probe_{TAG}" not in foreign["nodes"]
    assert foreign["odom_publishers"] == [FOREIGN_NODE], foreign["odom_publishers"]
    assert "/wheel_odom" not in foreign["topics"] and f"/{OUR_NODE}/reset" not in foreign["topics"]
    # and we see nothing of theirs
    assert MARKER not in topics_here, topics_here
    assert FOREIGN_NODE not in nodes_here and f"{FOREIGN_NODE}_observer" not in nodes_here, nodes_here
    assert odom_pubs_here == [OUR_NODE], odom_pubs_here


def test_the_demo_and_the_tests_run_on_an_isolated_domain() -> None:
    """What the demo (``run_demo`` via ``isolated_ros_env``) and conftest set: a domain of their own, localhost."""
    for _ in range(20):
        env = isolated_ros_env()
        assert 1 <= int(env["ROS_DOMAIN_ID"]) <= 100
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        assert "ROS_LOCALHOST_ONLY" not in env
    assert os.environ["ROS_DOMAIN_ID"] == str(DOMAIN_ID) and os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    demo = Path(__file__).resolve().parents[2] / "asoc_ugv_control" / "demo.py"
    assert "env = isolated_ros_env(args.domain_id)" in demo.read_text()  # every process of the demo gets it
