"""The named errors of the bag format layer; every one is a :class:`BagError`.

Each message names the bag (or its file) and what is wrong, so that a tool can print it
as it is. Where an error is also a builtin (``FileExistsError``, ``KeyError``,
``OSError``), code that catches the builtin keeps working.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "BagCorruptError",
    "BagEmptyError",
    "BagError",
    "BagExistsError",
    "BagNotFoundError",
    "BagTopicError",
    "BagTruncatedError",
    "BagWriteError",
    "NotAnMcapError",
    "UnknownMessageTypeError",
]


class BagError(Exception):
    """Base class of the errors of this package; the message names the bag and what is wrong."""


class BagExistsError(BagError, FileExistsError):
    """The target of a writer exists already; bags are never overwritten."""


class BagNotFoundError(BagError, FileNotFoundError):
    """No bag (directory with metadata.yaml or .mcap file) at the path."""


class BagEmptyError(BagError):
    """The bag's storage file has no bytes, or the bag holds no messages where some are needed."""


class NotAnMcapError(BagError):
    """The storage file is not MCAP (wrong magic), or the bag is not a rosbag2 MCAP bag."""


class BagCorruptError(BagError):
    """The storage file is damaged inside: a chunk, the data section or the summary fails its check.

    The message names each damaged part (its byte offset, its topics and time range where
    known); ``damage`` holds them (:class:`~asoc_ugv_sim.bag.integrity.Damage`), and
    ``offset``, ``topics``, ``start_ns`` and ``end_ns`` are those of the first one.
    Readers skip damaged chunks only when asked (``skip_damaged``); ``recorder --recover``
    rewrites the bag without them.
    """

    def __init__(self, message: str, damage: tuple[Any, ...] = ()) -> None:
        super().__init__(message)
        self.damage = tuple(damage)
        first = self.damage[0] if self.damage else None
        self.offset: int | None = first.offset if first else None  # [bytes] in the storage file
        self.topics: tuple[str, ...] = first.topics if first else ()
        self.start_ns: int | None = first.start_ns if first else None  # log time of its first message
        self.end_ns: int | None = first.end_ns if first else None  # log time of its last message


class BagTruncatedError(BagError):
    """The MCAP file has no footer (its writer was killed): recover it with ``recorder --recover``."""


class BagTopicError(BagError, KeyError):
    """A topic that is needed is not in the bag, or has an unexpected type or shape."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class BagWriteError(BagError, OSError):
    """The bag cannot be created or written (read-only or missing directory, disk full, file too large).

    What was written before the failure stays readable (recover it with ``recorder --recover``).
    """


class UnknownMessageTypeError(BagError):
    """No message definition is known for a type (neither in the typestore nor in the bag)."""
