"""Start a set of processes with their logs in a folder, and stop every one of them.

Used by ``run_demo`` and by the tests, which need the same guarantees: each
process in its own session (so a signal reaches its children too), output to a
log file, and ``stop_all`` that escalates SIGINT -> SIGTERM -> SIGKILL so that
nothing is left behind.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ManagedProcess", "ProcessGroup", "isolated_ros_env"]


def isolated_ros_env(domain_id: int | None = None, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """An environment on its own DDS domain with localhost-only discovery.

    ``domain_id`` defaults to a random id in 1..100 (the range that is safe for
    Fast DDS's port mapping on every platform).
    """
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(random.randint(1, 100) if domain_id is None else domain_id)  # noqa: S311 (a DDS domain id, not a secret)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class ManagedProcess:
    """A started process and its log file."""

    name: str
    proc: subprocess.Popen[bytes]
    log_path: Path

    def log(self, tail: int | None = None) -> str:
        """The process's log so far (its last ``tail`` characters if given)."""
        text = self.log_path.read_text(errors="replace") if self.log_path.exists() else ""
        return text if tail is None else text[-tail:]

    @property
    def returncode(self) -> int | None:
        """The exit code, or None while the process runs."""
        return self.proc.poll()


class ProcessGroup:
    """Processes started together; ``stop_all`` (or leaving the ``with`` block) stops them all."""

    def __init__(self, log_dir: Path, env: Mapping[str, str]) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(env)
        self.members: list[ManagedProcess] = []

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()

    def start(self, name: str, argv: list[str], env: Mapping[str, str] | None = None) -> ManagedProcess:
        """Start ``argv`` as member ``name`` in its own session, output to its log file."""
        log_path = self.log_dir / f"{name}.log"
        with log_path.open("wb") as handle:
            proc = subprocess.Popen(  # noqa: S603 (argv from our own callers, no shell)
                argv,
                stdout=handle,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env={**self.env, **(env or {})},
                start_new_session=True,
            )
        member = ManagedProcess(name, proc, log_path)
        self.members.append(member)
        return member

    def get(self, name: str) -> ManagedProcess:
        """The member called ``name`` (KeyError if none)."""
        for member in self.members:
            if member.name == name:
                return member
        raise KeyError(name)

    def dead(self) -> list[ManagedProcess]:
        """Members that have exited (for whatever reason)."""
        return [m for m in self.members if m.proc.poll() is not None]

    def wait_for_log(self, name: str, text: str, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for ``text`` in the log of ``name``; False if it exits first."""
        member = self.get(name)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in member.log():
                return True
            if member.proc.poll() is not None:
                return text in member.log()
            time.sleep(0.05)
        return False

    def stop(self, name: str, sig: int = signal.SIGINT, timeout: float = 10.0) -> int | None:
        """Stop one member: ``sig``, then SIGTERM, then SIGKILL; returns its exit code."""
        return stop_process(self.get(name).proc, sig, timeout)

    def stop_all(self, timeout: float = 10.0) -> None:
        """Stop the members, last started first (SIGINT, then SIGTERM, then SIGKILL)."""
        for member in reversed(self.members):
            stop_process(member.proc, signal.SIGINT, timeout)

    def dump_logs(self, tail: int = 4000) -> str:
        """The tails of all members' logs, each under a header with its exit code."""
        return "\n".join(f"----- {m.name} (exit {m.proc.poll()}) -----\n{m.log(tail)}" for m in self.members)


def stop_process(proc: subprocess.Popen[bytes], sig: int = signal.SIGINT, timeout: float = 10.0) -> int | None:
    """Signal a process's session, escalating to SIGTERM and SIGKILL; returns its exit code."""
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
