"""Shared test fixtures: ROS isolation and process management.

Every test run talks DDS on its own domain: ``ROS_DOMAIN_ID`` is drawn once per
run (from the process id, in 1..100) and discovery is limited to localhost, so
that two runs on one machine, or any other ROS system on the network, never see
each other. The variables are set here at import time, before any test imports
rclpy, and are inherited by every process a test starts.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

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


class Processes:
    """Start processes with logs in a folder; stop every one of them at the end, whatever happens."""

    def __init__(self, log_dir: Path, env: dict[str, str]) -> None:
        self.log_dir = log_dir
        self.env = env
        self.procs: list[tuple[str, subprocess.Popen[bytes], Path]] = []

    def start(self, name: str, argv: list[str], env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
        log = self.log_dir / f"{name}.log"
        handle = log.open("wb")
        proc = subprocess.Popen(  # noqa: S603
            argv,
            stdout=handle,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**self.env, **(env or {})},
            start_new_session=True,
        )
        handle.close()
        self.procs.append((name, proc, log))
        return proc

    def log(self, name: str) -> str:
        for n, _, log in self.procs:
            if n == name:
                return log.read_text(errors="replace")
        raise KeyError(name)

    def wait_for_log(self, name: str, text: str, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for ``text`` to appear in the log of ``name``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log(name):
                return True
            time.sleep(0.05)
        return False

    def stop(self, name: str, sig: int = signal.SIGINT, timeout: float = 10.0) -> int | None:
        for n, proc, _ in self.procs:
            if n == name:
                return _stop(proc, sig, timeout)
        raise KeyError(name)

    def stop_all(self) -> None:
        for _, proc, _ in reversed(self.procs):
            _stop(proc, signal.SIGINT, 10.0)

    def dump_logs(self) -> str:
        return "\n".join(f"----- {n} -----\n{log.read_text(errors='replace')[-4000:]}" for n, _, log in self.procs)


def _stop(proc: subprocess.Popen[bytes], sig: int, timeout: float) -> int | None:
    if proc.poll() is not None:
        return proc.returncode
    for s, t in ((sig, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, s)
        except ProcessLookupError:
            break
        try:
            return proc.wait(timeout=t)
        except subprocess.TimeoutExpired:
            continue
    return proc.poll()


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
