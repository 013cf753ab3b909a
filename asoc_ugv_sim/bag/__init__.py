"""rosbag2 bags with MCAP storage: writer, reader, recovery, and numpy views of topics.

The format layer of the recorder, the replay and the analysis; it imports no rclpy.
A bag is a directory as ``ros2 bag`` writes it (metadata.yaml version 9 and one
``<name>_0.mcap`` file, ``storage_identifier: mcap``), readable by ``ros2 bag``,
Foxglove, rosbags and the ``mcap`` readers:

* MCAP profile ``ros2``; one schema per message type, encoding ``ros2msg``, the full
  ``.msg`` text with its dependencies (rosbags' typestore generates it, the same text
  rosbag2 stores); channels with encoding ``cdr`` and the metadata rosbag2 writes
  (``offered_qos_profiles`` as YAML, ``topic_type_hash`` as ``RIHS01_...``).
* Messages carry the receive time as log time and the publisher's send time as
  publish time, both integer nanoseconds since the Unix epoch (``*_ns`` names).
* An MCAP metadata record ``asoc_ugv`` (written first, so it survives a crash) holds
  the run's parameters and the software version; the same keys go into
  ``custom_data`` of metadata.yaml. At close a ``rosbag2`` metadata record with the
  serialized metadata.yaml follows, as rosbag2 writes it.
* Chunks are compressed with ``none``, ``lz4`` or ``zstd``. :meth:`BagWriter.flush`
  closes the chunk in progress, hands it to the operating system and rewrites
  metadata.yaml with the counts so far: after a crash of the writing process
  everything up to the last flush is on disk, and :func:`recover_bag` rewrites the
  file with its summary and footer.
* Integrity: chunks carry the CRC of their records, the data section and the summary
  theirs; readers check them on opening and raise :class:`BagCorruptError` naming a
  damaged chunk (offset, topics, time range), or leave damaged chunks out when asked
  (``skip_damaged``); :func:`recover_bag` salvages every intact chunk.

Times in this package are integer nanoseconds (``*_ns``) unless a name says ``_s``.

Modules, one role each (import what is not exported here from its module):

* :mod:`.errors`: the named errors, all :class:`BagError`.
* :mod:`.metadata`: typestore and message definitions, QoS, :class:`~.metadata.TopicInfo`,
  metadata.yaml.
* :mod:`.storage_mcap`: compressions, checks and the salvaging sequential scan of an MCAP file.
* :mod:`.integrity`: CRC checks of chunks, data section and summary; :class:`~.integrity.Damage`.
* :mod:`.writer`: :class:`BagWriter`.
* :mod:`.reader`: :class:`BagReader` and :class:`~.reader.BagMessage`.
* :mod:`.recovery`: :func:`recover_bag` and its :class:`RecoveryReport`.
* :mod:`.views`: numpy arrays of odometry, joint states, torque commands, stamped vectors,
  strings and message times (``read_odometry``, ...).
"""

from __future__ import annotations

from .errors import (
    BagCorruptError,
    BagEmptyError,
    BagError,
    BagExistsError,
    BagNotFoundError,
    BagTopicError,
    BagTruncatedError,
    BagWriteError,
    NotAnMcapError,
    UnknownMessageTypeError,
)
from .metadata import make_qos
from .reader import BagReader
from .recovery import RecoveryReport, recover_bag
from .writer import BagWriter

__all__ = [
    "BagCorruptError",
    "BagEmptyError",
    "BagError",
    "BagExistsError",
    "BagNotFoundError",
    "BagReader",
    "BagTopicError",
    "BagTruncatedError",
    "BagWriteError",
    "BagWriter",
    "NotAnMcapError",
    "RecoveryReport",
    "UnknownMessageTypeError",
    "make_qos",
    "recover_bag",
]
