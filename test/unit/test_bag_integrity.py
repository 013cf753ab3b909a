"""Damaged bags: every tool names the damage, skips it only when asked, and recovery salvages the rest.

A bag of 5 flushed chunks (100 /odom and 2 /status messages each; pose.x = the message
index) is written with BagWriter per compression, then damaged: 64 bytes flipped inside a
chunk's compressed data, a chunk header's record length, the summary, the footer, a message
index (outside every chunk), and the file truncated inside a chunk or with a damaged chunk
in the middle of a file without footer. For each: the reader raises BagCorruptError naming
the chunk (byte offset, topics, time range), ``skip_damaged`` reads the intact chunks
exactly, and :func:`recover_bag` rewrites the bag with every intact chunk and reports what
it dropped. The command-line tools are run as processes: one line on stderr, no traceback,
exit 1 (2 for a replay start past the end).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from bag_messages import odometry_cdr, string_cdr
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as RosbagsReader

from asoc_ugv_sim.bag import BagCorruptError, BagReader, BagTruncatedError, BagWriter, recover_bag
from asoc_ugv_sim.bag.storage_mcap import COMPRESSIONS
from asoc_ugv_sim.bag.views import read_odometry

T0_NS = 1_700_000_000_000_000_000
N_CHUNKS = 5
PER_CHUNK = 100  # /odom messages per chunk, 10 ms apart
DAMAGED = 2  # index of the chunk that is damaged
BIN = Path(sys.executable).parent


def write_bag(path: Path, compression: str) -> None:
    with BagWriter(path, compression=compression) as bag:  # type: ignore[arg-type]
        bag.add_topic("/odom", "nav_msgs/msg/Odometry")
        bag.add_topic("/status", "std_msgs/msg/String")
        for i in range(N_CHUNKS * PER_CHUNK):
            t = T0_NS + i * 10_000_000
            bag.write("/odom", t, odometry_cdr(i, (float(i), 0.0, 0.0), (0.1, 0.0, 0.0)))
            if i % 50 == 0:
                bag.write("/status", t + 1, string_cdr(f"s{i}"))
            if i % PER_CHUNK == PER_CHUNK - 1:
                bag.flush()


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("src")
    out = {}
    for c in COMPRESSIONS:
        write_bag(root / f"src_{c}", c)
        out[c] = root / f"src_{c}"
    return out


def chunk_spans(mcap: Path) -> list[tuple[int, int]]:
    with mcap.open("rb") as f:
        indexes = make_reader(f).get_summary().chunk_indexes
    return sorted((ci.chunk_start_offset, ci.chunk_length) for ci in indexes)


def damaged_copy(src: Path, dst: Path, site: str) -> tuple[Path, int]:
    """Copy the bag and damage it at ``site``; returns the bag and the byte offset damaged."""
    shutil.copytree(src, dst)
    mcap = dst / f"{src.name}_0.mcap"
    data = bytearray(mcap.read_bytes())
    start, length = chunk_spans(mcap)[DAMAGED]
    if site == "chunk data":  # 64 bytes in the middle of the (compressed) records
        at, n = start + length // 2, 64
    elif site == "chunk header":  # the record length: the framing is broken
        at, n = start + 3, 4
    elif site == "message index":  # outside every chunk: only the data section CRC sees it
        at, n = start + length + 12, 4
    elif site == "summary":
        at, n = len(data) - 300, 64
    elif site == "footer":
        at, n = len(data) - 8 - 20, 8
    else:
        raise AssertionError(site)
    for k in range(at, at + n):
        data[k] ^= 0xA5
    mcap.write_bytes(bytes(data))
    return dst, at


LOSES_CHUNK = ("chunk data", "chunk header")
SITES = (*LOSES_CHUNK, "message index", "summary", "footer")


def odom_x(reader: BagReader) -> np.ndarray:
    return read_odometry(reader, "/odom").pose[:, 0]


def intact_x() -> np.ndarray:
    lost = np.arange(DAMAGED * PER_CHUNK, (DAMAGED + 1) * PER_CHUNK)
    return np.setdiff1d(np.arange(N_CHUNKS * PER_CHUNK), lost).astype(float)


@pytest.mark.parametrize("compression", COMPRESSIONS)
@pytest.mark.parametrize("site", SITES)
def test_damage_is_named_skipped_on_request_and_recovered(
    tmp_path: Path, sources: dict[str, Path], compression: str, site: str
) -> None:
    bag, _ = damaged_copy(sources[compression], tmp_path / "bag", site)
    with pytest.raises(BagCorruptError) as info:
        BagReader(bag).open()
    text = str(info.value)
    assert "--skip-damaged" in text
    assert "recorder --recover" in text
    assert "\n" not in text
    if site in LOSES_CHUNK:
        start, _length = chunk_spans(sources[compression] / f"src_{compression}_0.mcap")[DAMAGED]
        assert info.value.offset == start
        assert info.value.topics == ("/odom", "/status")
        assert info.value.start_ns == T0_NS + DAMAGED * PER_CHUNK * 10_000_000
        assert info.value.end_ns == T0_NS + ((DAMAGED + 1) * PER_CHUNK - 1) * 10_000_000
        assert f"chunk at byte {start}" in text
        assert "/odom, /status" in text
        assert "log time 2.000 to 2.990 s after the bag start" in text
        assert "102 messages lost" in text
    else:
        assert "no message lost" in text

    expected = intact_x() if site in LOSES_CHUNK else np.arange(N_CHUNKS * PER_CHUNK, dtype=float)
    with BagReader(bag, skip_damaged=True) as r:
        assert r.damage
        np.testing.assert_array_equal(odom_x(r), expected)
        assert r.topics["/odom"].message_count == expected.size
        assert r.message_count == expected.size + (8 if site in LOSES_CHUNK else 10)

    report = recover_bag(bag)
    assert report.recovered
    assert report.message_count == expected.size + (8 if site in LOSES_CHUNK else 10)
    assert report.dropped_messages == (102 if site in LOSES_CHUNK else 0)
    assert report.backup is not None
    assert report.backup.name.endswith(".damaged")
    with BagReader(bag) as r:  # complete and intact now
        np.testing.assert_array_equal(odom_x(r), expected)
    with RosbagsReader(bag) as rb:
        assert rb.message_count == report.message_count
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["asoc_ugv.state"] == "recovered"
    assert meta["message_count"] == report.message_count
    assert not recover_bag(bag).recovered


def _truncated(src: Path, dst: Path, *, damage_header: bool) -> Path:
    """Make a bag without footer (cut inside the last chunk) whose chunk DAMAGED is damaged too."""
    shutil.copytree(src, dst)
    mcap = dst / f"{src.name}_0.mcap"
    data = bytearray(mcap.read_bytes())
    spans = chunk_spans(mcap)
    start, length = spans[DAMAGED]
    at = start + 3 if damage_header else start + length // 2
    for k in range(at, at + (4 if damage_header else 64)):
        data[k] ^= 0xA5
    last_start, last_length = spans[-1]
    mcap.write_bytes(bytes(data[: last_start + last_length // 2]))
    return dst


@pytest.mark.parametrize("compression", COMPRESSIONS)
@pytest.mark.parametrize("damage_header", [False, True], ids=["chunk data", "chunk header"])
def test_truncated_bag_with_a_damaged_chunk(
    tmp_path: Path, sources: dict[str, Path], compression: str, damage_header: bool
) -> None:
    bag = _truncated(sources[compression], tmp_path / "bag", damage_header=damage_header)
    with pytest.raises(BagTruncatedError, match="damaged part"):
        BagReader(bag).open()
    with pytest.raises(BagCorruptError, match="recorder --recover"):
        BagReader(bag, allow_truncated=True).open()
    # Chunks 0, 1 and 3 are intact; 2 is damaged; 4 is cut (a killed writer's partial chunk).
    kept = np.concatenate([np.arange(0, 2 * PER_CHUNK), np.arange(3 * PER_CHUNK, 4 * PER_CHUNK)]).astype(float)
    with BagReader(bag, allow_truncated=True, skip_damaged=True) as r:
        np.testing.assert_array_equal(odom_x(r), kept)
    report = recover_bag(bag)
    assert report.recovered
    assert report.backup is not None
    assert report.backup.name.endswith(".truncated")
    assert report.topics["/odom"] == kept.size
    assert report.dropped_bytes > 0  # the partial last chunk
    (damage,) = report.damage
    if damage_header:  # framing broken: the scan resynchronised on chunk 3; what is between is a region
        assert damage.what == "region"
        assert damage.offset == chunk_spans(sources[compression] /
                                                                       f"src_{compression}_0.mcap")[DAMAGED][0]
    else:  # the framing holds: the chunk is named with its topics and count from its message indexes
        assert damage.what == "chunk"
        assert damage.topics == ("/odom", "/status")
        assert damage.message_count == 102
    with BagReader(bag) as r:
        np.testing.assert_array_equal(odom_x(r), kept)


def test_killed_writer_metadata_is_current_at_each_flush(tmp_path: Path) -> None:
    # metadata.yaml is rewritten at every flush: a killed writer's bag says what it holds.
    w = BagWriter(tmp_path / "open")
    w.open()
    w.add_topic("/s", "std_msgs/msg/String")
    for i in range(30):
        w.write("/s", T0_NS + i * 10**8, string_cdr(str(i)))
    w.flush()
    w.write("/s", T0_NS + 10**10, string_cdr("not flushed"))
    meta = yaml.safe_load((tmp_path / "open" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["asoc_ugv.state"] == "recording"
    assert meta["message_count"] == 30
    assert meta["topics_with_message_count"][0]["message_count"] == 30
    assert meta["duration"]["nanoseconds"] == 29 * 10**8
    w.close()


# ---------------------------------------------------------------------------- the tools, as processes


def _run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(argv, capture_output=True, text=True, timeout=120, check=False)


def _one_line_no_traceback(proc: subprocess.CompletedProcess[str]) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.mark.parametrize("site", ["chunk data", "summary"])
def test_cli_analyze_and_recover_name_the_damage(tmp_path: Path, sources: dict[str, Path], site: str) -> None:
    bag, _ = damaged_copy(sources["zstd"], tmp_path / "bag", site)
    proc = _run(str(BIN / "analyze"), str(bag), "--no-plots")
    assert proc.returncode == 1
    line = _one_line_no_traceback(proc)
    assert line.startswith("analyze: ")
    assert "damaged bag" in line
    if site == "chunk data":
        assert "/odom, /status" in line
        assert "2.000 to 2.990 s" in line
    # --skip-damaged gets past the damage (and then misses /controller/reference: a named error too).
    proc = _run(str(BIN / "analyze"), str(bag), "--no-plots", "--skip-damaged")
    assert proc.returncode == 1
    assert "/controller/reference" in _one_line_no_traceback(proc)

    proc = _run(str(BIN / "recorder"), "--recover", str(bag))
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "recovered" in proc.stdout
    assert "left out 1 damaged part(s)" in proc.stdout
    if site == "chunk data":
        assert "102 messages lost" in proc.stdout
        assert "/odom, /status" in proc.stdout
    proc = _run(str(BIN / "recorder"), "--recover", str(bag))
    assert proc.returncode == 0
    assert "nothing to do" in proc.stdout


def test_cli_replay_refuses_damage_and_a_start_past_the_end(tmp_path: Path, sources: dict[str, Path]) -> None:
    bag, _ = damaged_copy(sources["lz4"], tmp_path / "bag", "chunk data")
    proc = _run(str(BIN / "replay"), str(bag))
    assert proc.returncode == 1
    line = _one_line_no_traceback(proc)
    assert "damaged bag" in line
    assert "--skip-damaged" in line
    proc = _run(str(BIN / "replay"), str(sources["lz4"]), "--start", "60")
    assert proc.returncode == 2
    line = _one_line_no_traceback(proc)
    assert "past the end" in line
    assert "4.990 s long" in line
