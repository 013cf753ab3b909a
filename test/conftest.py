"""Shared test fixtures: ROS isolation and process management.

Every test run talks DDS on its own domain: ``ROS_DOMAIN_ID`` is drawn once per
run (from the process id, in 1..100) and discovery is limited to localhost, so
that two runs on one machine, or any other ROS system on the network, never see
each other. The variables are set here at import time, before any test imports
rclpy, and are inherited by every process a test starts.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from asoc_ugv_control.process_group import ProcessGroup

DOMAIN_ID = int(os.environ.get("ASOC_UGV_TEST_DOMAIN_ID", str(1 + os.getpid() % 100)))
os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONFIG = REPO / "config" / "asoc_ugv.yaml"


def executable(name: str) -> str:
    """Path of a console script of this package in the test's environment; fails if missing."""
    path = BIN / name
    if not path.exists():
        pytest.fail(f"executable {name!r} not found in {BIN}: run scripts/setup.sh (pip install -e .)")
    return str(path)


class Processes(ProcessGroup):
    """The package's ProcessGroup, with the calls the tests use: ``start`` returns the Popen."""

    def start(self, name: str, argv: list[str], env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:  # type: ignore[override]
        return super().start(name, argv, env).proc

    def log(self, name: str) -> str:
        return self.get(name).log()


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for processes that talk DDS: this run's domain, localhost discovery."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture
def processes(tmp_path: Path, ros_env: dict[str, str], request: pytest.FixtureRequest) -> Iterator[Processes]:
    """Processes started by a test; all are stopped (SIGINT, then SIGTERM, then SIGKILL) afterwards."""
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    group = Processes(log_dir, ros_env)
    yield group
    group.stop_all()
    report = getattr(request.node, "rep_call", None)
    if report is not None and report.failed:
        sys.stderr.write(group.dump_logs())


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    outcome = yield
    rep = outcome.get_result()
    setattr(item, f"rep_{rep.when}", rep)


def wait_until(predicate: Callable[[], bool], timeout: float, period: float = 0.05) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` [s] passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()


@pytest.fixture
def context() -> Iterator[Any]:
    """An rclpy context of the test's own (in-process nodes), shut down afterwards."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def count_publishes(publishers: dict[str, Any]) -> dict[str, int]:
    """Count what each of ``publishers`` (name: rclpy publisher) publishes from now on (it still publishes)."""
    sent = dict.fromkeys(publishers, 0)
    for key, pub in publishers.items():
        publish = pub.publish

        def counted(msg: Any, key: str = key, publish: Any = publish) -> None:
            sent[key] += 1
            publish(msg)

        pub.publish = counted
    return sent
