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

__all__ = ["BoundedReadError", "read_bounded", "check_bounded", "max_log_bytes", "MAX_LOG_BYTES", "LOG_LIMIT_ENV"]

#: the largest flight log ``report`` and ``identify`` read, by kind (docs/safety.md): a CSV is parsed in memory
#: (about 4 bytes of memory per byte of file), a ULog and a tlog are parsed by pyulog and pymavlink from the file
MAX_LOG_BYTES = {"csv": 256_000_000, "tlog": 512_000_000, "ulog": 1_000_000_000, "summary": 4_000_000}
#: the environment variable that sets another bound (bytes) for every log kind but ``summary``
LOG_LIMIT_ENV = "GAMEFLIGHT_MAX_LOG_BYTES"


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


def max_log_bytes(kind: str) -> int:
    """The size bound of a log of ``kind`` (:data:`MAX_LOG_BYTES`), or the one :data:`LOG_LIMIT_ENV` sets."""
    raw = os.environ.get(LOG_LIMIT_ENV, "").strip()
    if raw and kind != "summary":
        try:
            return max(0, int(float(raw)))
        except (ValueError, OverflowError):
            raise BoundedReadError(f"{LOG_LIMIT_ENV}={raw!r} is not a number of bytes") from None
    return MAX_LOG_BYTES[kind]


def _open_regular(path: Path, limit: int, what: str) -> tuple[int, os.stat_result]:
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
            hint = f" (set {LOG_LIMIT_ENV} to read a larger log)" if what.lower().endswith("log") else ""
            raise BoundedReadError(f"{what} is {st.st_size} bytes, more than the {limit} allowed{hint}")
    except BaseException:
        os.close(fd)
        raise
    return fd, st


def check_bounded(path: str | os.PathLike, limit: int, what: str) -> int:
    """The size of ``path`` if it is a regular file of at most ``limit`` bytes; :class:`BoundedReadError` otherwise.

    For a reader that opens the file itself (pyulog, pymavlink): opened ``O_NONBLOCK`` and checked, never read.
    """
    fd, st = _open_regular(Path(path), limit, what)
    os.close(fd)
    return st.st_size


def read_bounded(path: str | os.PathLike, limit: int, what: str) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them; :class:`BoundedReadError` otherwise.

    ``what`` names the file in the messages (``mission file``, ``reference CSV``).
    """
    fd, _ = _open_regular(Path(path), limit, what)
    try:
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
