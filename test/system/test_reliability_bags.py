"""Reliability: recording where it cannot be written, and replaying what is not a good bag.

Already covered elsewhere, and referenced in docs/reliability.md rather than repeated:
recording into an existing bag (test_recorder.py::test_refuses_to_overwrite_an_existing_bag),
analysing a missing, empty, truncated, non-MCAP or message-less bag, or one without the
topics the analysis needs (test_analyze.py::test_bad_bags_exit_nonzero_naming_the_problem),
replaying a missing or truncated bag or an unknown topic (test_replay.py::test_replay_errors),
a SIGKILLed recorder (test_recorder.py::test_sigkill..., and with the real system in
test_reliability_faults.py).

Here:

* **unwritable directory**: ``recorder -o <dir>/bag`` where ``<dir>`` cannot be written.
  As root, permissions do not stop a write, so the directory is a read-only tmpfs
  (``mount -t tmpfs -o ro``); a non-root run uses ``chmod 555``; root without the right
  to mount runs the recorder as user ``nobody`` (uid 65534) on a ``chmod 555`` directory.
* **full disk**: a 2 MiB tmpfs (``mount -t tmpfs -o size=2m``) when this machine lets us
  mount, and in any case a file-size limit of 2 MiB (``RLIMIT_FSIZE``, set by a small
  wrapper that then execs the recorder; Python ignores SIGXFSZ, so a write past the
  limit fails with EFBIG instead of killing the process). The probe publishes 8 KiB
  messages at 100 Hz (an 800 KiB/s stream, uncompressed) carrying a counter.
* **replay** of an empty file, a non-MCAP file, an empty directory, a bag without messages.

Expected: a clear error naming the bag and the cause, a non-zero exit, no traceback, and
for the full disk, everything written out before the disk filled is recoverable.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from conftest import Processes, executable
from reliability_common import Probe, wait
from std_msgs.msg import Float64MultiArray

from asoc_ugv_sim.bag import BagReader, BagWriter
from asoc_ugv_sim.bag.views import read_float64_arrays

FLUSH_PERIOD = 0.2  # [s] recorder --flush-period in these tests
PAYLOAD = 1024  # doubles per message: 8 KiB
RATE = 100.0  # [Hz]
LIMIT = 2 * 1024 * 1024  # [bytes] tmpfs size and RLIMIT_FSIZE

_WRAP = r"""
import os, resource, sys
kind, value = sys.argv[1], sys.argv[2]
if kind == "fsize":
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(value), int(value)))
elif kind == "uid":
    os.setgid(int(value)); os.setuid(int(value))
os.execv(sys.argv[3], sys.argv[3:])
"""


def _mount(target: Path, options: str) -> bool:
    """Mount a tmpfs on ``target``; False if not permitted here."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)],
                       capture_output=True, check=False, timeout=20)
    return r.returncode == 0


@contextmanager
def _tmpfs(target: Path, options: str) -> Iterator[bool]:
    target.mkdir(parents=True, exist_ok=True)
    mounted = _mount(target, options)
    try:
        yield mounted
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(target)], check=False, timeout=20)


def _wait_exit(proc: subprocess.Popen[bytes], timeout: float) -> int | None:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return None


# -- unwritable directory ---------------------------------------------------------------------


def test_recording_into_an_unwritable_directory_fails_clearly(processes: Processes, tmp_path: Path) -> None:
    parent = tmp_path / "readonly"
    argv_prefix: list[str] = []
    with _tmpfs(parent, "ro,size=1m") as mounted:
        if mounted:
            how = "read-only tmpfs"
        else:
            parent.mkdir(exist_ok=True)
            parent.chmod(stat.S_IRUSR | stat.S_IXUSR | stat.S_IRGRP | stat.S_IXGRP | stat.S_IROTH | stat.S_IXOTH)
            how = "chmod 555"
            if os.geteuid() == 0:  # root ignores permissions: run the recorder as nobody
                how += ", recorder as uid 65534"
                argv_prefix = [sys.executable, "-c", _WRAP, "uid", "65534"]
                tmp_path.chmod(0o755)
        bag = parent / "bag"
        env = {"ROS_LOG_DIR": str(tmp_path / "roslog"), "HOME": str(tmp_path)}
        (tmp_path / "roslog").mkdir(mode=0o777, exist_ok=True)
        (tmp_path / "roslog").chmod(0o777)
        rec = processes.start("recorder", [*argv_prefix, executable("recorder"), "-o", str(bag)], env=env)
        code = _wait_exit(rec, 30)
        log = processes.log("recorder")
        print(f"unwritable directory ({how}): exit {code}; {log.strip().splitlines()[-1] if log.strip() else ''}")
        assert code is not None, "the recorder ran on with nowhere to write"
        assert code != 0
        assert str(bag) in log, log
        assert "Read-only file system" in log or "Permission denied" in log, log
        assert "Traceback" not in log, log
        assert not bag.exists()


# -- full disk --------------------------------------------------------------------------------


def _record_until_full(processes: Processes, tmp_path: Path, out_dir: Path, prefix: list[str]) -> tuple[
        int | None, str, Path, np.ndarray, float]:
    """Record the probe's stream into ``out_dir/bag`` until the recorder stops (at most 30 s).

    Returns the exit code, the log, the bag, the send times [s, monotonic] of each message
    (index = counter), and the time the recorder stopped (or the time we gave up).
    """
    bag = out_dir / "bag"
    with Probe("full_disk_probe") as probe:
        pub = probe.publisher(Float64MultiArray, "/bulk")
        sent: list[float] = []
        rng = np.random.default_rng(7)
        noise = rng.standard_normal(PAYLOAD - 1).tolist()  # incompressible, and uncompressed anyway
        msg = Float64MultiArray()

        def tick() -> None:
            if pub.get_subscription_count() == 0:
                return
            msg.data = [float(len(sent)), *noise]
            pub.publish(msg)
            sent.append(time.monotonic())

        rec = processes.start(
            "recorder",
            [
                *prefix,
                executable("recorder"),
                "-o",
                str(bag),
                "/bulk",
                "--compression",
                "none",
                "--flush-period",
                str(FLUSH_PERIOD),
                "--status-period",
                "0",
            ],
        )
        probe.timer(1.0 / RATE, tick)
        # 2 MiB at 800 KiB/s is about 2.6 s once the recorder subscribes
        wait(lambda: rec.poll() is not None, 30.0, period=0.05)
        t_end = time.monotonic()
        code = rec.poll()
    return code, processes.log("recorder"), bag, np.array(sent), t_end


def _check_full_disk(  # noqa: PLR0917 (the outcome of _record_until_full, unpacked)
    code: int | None, log: str, bag: Path, sent: np.ndarray, t_end: float, tmp_path: Path, why: str
) -> None:
    print(f"full disk: recorder exit {code} after {len(sent)} messages sent; last line: "
          f"{log.strip().splitlines()[-1] if log.strip() else ''}")
    assert len(sent) > 100  # recording ran before the limit was hit
    assert code is not None, "the recorder kept running on a full disk without saying so"
    assert code != 0, log
    # Nothing written out before the disk filled is lost: copy the bag off the full disk,
    # recover it as documented, and find an unbroken prefix of the stream.
    copy = tmp_path / "copied_bag"
    shutil.copytree(bag, copy)
    r = subprocess.run([executable("recorder"), "--recover", str(copy)], capture_output=True, text=True,
                       timeout=60, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    with BagReader(copy) as reader:
        _, data = read_float64_arrays(reader, "/bulk")
    counters = data[:, 0]
    n = len(counters)
    np.testing.assert_array_equal(counters, np.arange(n))  # in order, nothing missing
    # LIMIT / 8 KiB = 256 messages fit; what was in the chunk being written when the
    # write failed (at most one flush period of data, 0.2 s = 20 messages) may be lost.
    print(f"full disk: {n} messages recovered of {len(sent)} sent ({LIMIT // (8 * PAYLOAD)} fit in {LIMIT} bytes)")
    assert n >= 0.8 * LIMIT / (8 * PAYLOAD) - RATE * FLUSH_PERIOD, n
    # and the recorder said what happened, in one message, not a traceback
    assert (
        why in log.lower() or {"disk full": "no space left", "file too large": "file too large"}[why] in log.lower()
    ), log
    assert str(bag) in log, log
    assert "Traceback" not in log, log


def test_full_disk_tmpfs_or_rlimit(processes: Processes, tmp_path: Path) -> None:
    """A 2 MiB tmpfs when mounting is permitted, else RLIMIT_FSIZE (printed which)."""
    target = tmp_path / "small"
    with _tmpfs(target, f"size={LIMIT}") as mounted:
        prefix = [] if mounted else [sys.executable, "-c", _WRAP, "fsize", str(LIMIT)]
        print(f"full disk by {'tmpfs size=2m' if mounted else 'RLIMIT_FSIZE 2 MiB (mount not permitted)'}")
        result = _record_until_full(processes, tmp_path, target, prefix)
        _check_full_disk(*result, tmp_path, "disk full" if mounted else "file too large")


def test_full_disk_by_file_size_limit(processes: Processes, tmp_path: Path) -> None:
    """RLIMIT_FSIZE = 2 MiB on the recorder: a write past it fails with EFBIG (works without root)."""
    prefix = [sys.executable, "-c", _WRAP, "fsize", str(LIMIT)]
    result = _record_until_full(processes, tmp_path, tmp_path, prefix)
    _check_full_disk(*result, tmp_path, "file too large")


# -- replay of bad bags -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ("empty_file", "0 bytes"),
        ("not_mcap", "not an MCAP file"),
        ("empty_directory", "not a bag"),
        ("no_messages", "no messages"),
    ],
)
def test_replay_of_a_bad_bag_exits_1_naming_the_problem(
    processes: Processes, tmp_path: Path, case: str, expected: str
) -> None:
    bag = tmp_path / "bag"
    if case == "empty_file":
        bag = tmp_path / "empty.mcap"
        bag.write_bytes(b"")
    elif case == "not_mcap":
        bag = tmp_path / "text.mcap"
        bag.write_text("this is not a bag\n")
    elif case == "empty_directory":
        bag.mkdir()
    else:
        with BagWriter(bag) as w:
            w.add_topic("/odom", "nav_msgs/msg/Odometry")
    proc = processes.start("replay", [executable("replay"), str(bag)])
    code = _wait_exit(proc, 30)
    log = processes.log("replay")
    assert code == 1, (code, log)
    assert expected in log, log
    assert str(bag) in log or bag.name in log, log
    assert "Traceback" not in log, log
