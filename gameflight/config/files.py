"""Reading input files with a bound: the size is known before a byte is read, special files are refused.

A mission, a vehicle file or a CSV reference is opened without blocking
(``O_NONBLOCK``: a FIFO cannot hang the open), checked with ``fstat`` on the
open descriptor (no race with a file swapped after a ``stat``): it must be a
regular file (a FIFO, a device such as ``/dev/zero``, a socket or a directory
is refused) no larger than the limit; then at most ``limit + 1`` bytes are
read, so a file that grows meanwhile, or one whose size the kernel reports as
0 (``/proc``), still cannot use more memory than the limit.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

__all__ = ["BoundedReadError", "read_bounded"]


class BoundedReadError(Exception):
    """Why a file was not read: ``message`` is a sentence without the path (the caller names the file)."""

    def __init__(self, message: str):
        self.message = message
        super().__init__(message)


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def read_bounded(path: str | os.PathLike, limit: int, what: str) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them; :class:`BoundedReadError` otherwise.

    ``what`` names the file in the messages (``mission file``, ``reference CSV``).
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise BoundedReadError(f"{what} not found") from None
    except IsADirectoryError:
        raise BoundedReadError(f"{what} is a directory") from None
    except OSError as exc:
        raise BoundedReadError(f"cannot read the {what}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise BoundedReadError(f"{what} is {_kind(st.st_mode)}, not a regular file")
        if st.st_size > limit:
            raise BoundedReadError(f"{what} is {st.st_size} bytes, more than the {limit} allowed")
        chunks, total = [], 0
        while total <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > limit:
            raise BoundedReadError(f"{what} is more than the {limit} bytes allowed (it grew while read)")
        return b"".join(chunks)
    except OSError as exc:
        raise BoundedReadError(f"cannot read the {what}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
