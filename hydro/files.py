"""Input files read whole (rainfall CSV, terrain grids): a regular file under a size bound.

:func:`read_regular` stats the path first and refuses, before anything is read, what is not
a regular file (a FIFO would block the open forever, ``/dev/zero`` reads without end) and a
file over ``max_bytes``; it then opens without blocking, checks the open file again (the path
may have changed in between) and reads at most ``max_bytes``. The refusal is an
:class:`InputFileError` (a ``ValueError``) whose message says what is wrong, without the path:
the caller names its key and file.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

__all__ = ["InputFileError", "check_regular", "file_kind", "read_regular"]


class InputFileError(ValueError):
    """A path that is not a readable regular file within the size bound."""


def file_kind(mode: int) -> str:
    """What a non-regular ``st_mode`` is, in words."""
    for test, what in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return what
    return "not a regular file"


def _check(st: os.stat_result, max_bytes: int) -> None:
    if not stat.S_ISREG(st.st_mode):
        raise InputFileError(f"not a regular file ({file_kind(st.st_mode)})")
    if st.st_size > max_bytes:
        raise InputFileError(f"{st.st_size} bytes, more than the {max_bytes} bytes such a file "
                             "may have")


def check_regular(path: str | Path, max_bytes: int) -> None:
    """Refuse (:class:`InputFileError`) ``path`` unless it is a regular file of at most
    ``max_bytes`` bytes (for a reader that opens the path itself)."""
    try:
        st = os.stat(path)
    except (OSError, ValueError) as err:
        raise InputFileError(f"cannot be read ({getattr(err, 'strerror', None) or err})") \
            from None
    _check(st, max_bytes)


def read_regular(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path`` (at most ``max_bytes``); refuses anything else
    with :class:`InputFileError` before reading it."""
    check_regular(path, max_bytes)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as err:
        raise InputFileError(f"cannot be read ({err.strerror or err})") from None
    try:
        _check(os.fstat(fd), max_bytes)  # the file opened is the one checked
        with os.fdopen(fd, "rb") as f:
            fd = -1
            data = f.read(max_bytes + 1)
    except OSError as err:
        raise InputFileError(f"cannot be read ({err.strerror or err})") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > max_bytes:  # grew since the stat
        raise InputFileError(f"more than the {max_bytes} bytes such a file may have")
    return data
