"""The small JSON documents gameflight keeps between runs (signing state, the record of changed parameters), read
one way: a regular file (no symlink followed, no FIFO waited on), bounded in size, of a stated format and version;
and written one way: a temporary file beside it, fsynced, renamed over it (a crash leaves the old or the new).
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["read_regular", "read_state_document", "write_state_document"]


def read_regular(
    path: Path, *, max_bytes: int, bad: Callable[[Path, str], Exception], follow_symlinks: bool = True
) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes``; FileNotFoundError when there is none,
    ``bad(path, why)`` raised otherwise. Opened without blocking (a FIFO cannot hang the open) and checked with
    ``fstat`` on the open descriptor (a FIFO, a device such as ``/dev/zero``, a directory: refused unread)."""
    flags = os.O_RDONLY | os.O_NONBLOCK | (0 if follow_symlinks else os.O_NOFOLLOW)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise bad(path, f"cannot be read ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise bad(path, "is not a regular file (a FIFO, a device or a directory is not read)")
        if st.st_size > max_bytes:
            raise bad(path, f"is {st.st_size} bytes, more than {max_bytes}")
        raw = b""
        while len(raw) <= max_bytes:  # at most max_bytes + 1: a file that grows meanwhile is still bounded
            chunk = os.read(fd, max_bytes + 1 - len(raw))
            if not chunk:
                break
            raw += chunk
        if len(raw) > max_bytes:
            raise bad(path, f"is more than {max_bytes} bytes (it grew while read)")
        return raw
    except OSError as exc:
        raise bad(path, f"cannot be read ({exc.strerror})") from None
    finally:
        os.close(fd)


def read_state_document(
    path: Path, *, max_bytes: int, fmt: str, version: int, bad: Callable[[Path, str], Exception]
) -> dict | None:
    """The document at ``path`` as a dict, None when there is no file; ``bad(path, why)`` raised otherwise."""
    try:
        raw = read_regular(path, max_bytes=max_bytes, bad=bad, follow_symlinks=False)
    except FileNotFoundError:
        return None
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise bad(path, "is not JSON") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt or doc.get("version") != version:
        raise bad(path, f"is not a {fmt} file of version {version}")
    return doc


def write_state_document(path: Path, doc: dict, *, indent: int | None = None, folder_mode: int = 0o777) -> None:
    """``doc`` as JSON at ``path``, atomically: written to a temporary file in the same folder (created with
    ``folder_mode`` if missing), fsynced, renamed over ``path``; the temporary file removed on any failure."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=folder_mode)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(doc, f, indent=indent)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
