"""The named errors of the bag format layer; every one is a :class:`BagError`.

Each message names the bag (or its file) and what is wrong, so that a tool can print it
as it is. Where an error is also a builtin (``FileExistsError``, ``KeyError``,
``OSError``), code that catches the builtin keeps working.
"""

from __future__ import annotations

__all__ = [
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
