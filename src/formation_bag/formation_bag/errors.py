"""The bag error hierarchy: every failure of this package is a :class:`BagError`.

Each message names the file or directory and the problem, so a command line prints it as it
is (one line) and exits with status 2.
"""

from __future__ import annotations


class BagError(Exception):
    """A bag that cannot be read, inspected or written; the message names the path and why."""


class NotABagError(BagError):
    """The path does not exist, or is not a rosbag2 directory or an MCAP file."""


class BagReadError(BagError):
    """A bag whose messages cannot be decoded (no schema for a topic, a foreign encoding)."""


class BagWriteError(BagError):
    """A bag that cannot be written or continued: the output is in the way, in use, or misused."""
