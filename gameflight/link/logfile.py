"""Log files of a flight (the tlog here, the CSV log in :mod:`gameflight.sim.log`, ``summary.json``):
created safely, and written so that a failing disk never ends a flight.

Creation (:func:`create_log`): ``O_CREAT | O_EXCL | O_NOFOLLOW``, so a log is
never opened through a symbolic link planted at its path and never truncates
a file someone else made. With ``replace=True`` an existing *regular* file at
the path is unlinked first (its name only: a hard link to a victim file
leaves the victim untouched) and the new file is still created exclusively;
a symbolic link, a FIFO or a device at the path is refused. Failures are
:class:`~gameflight.errors.InputError` (exit 2) naming the file.

Writing (:class:`LogSink`): a file object whose write, flush and close never
raise :class:`OSError`. The first failure (a full disk: ENOSPC; a file-size
limit: EFBIG) is reported once through ``on_warning(text)``, counted in
``errors``, and the log stops there (``dropped`` counts the writes skipped
after it): a log degrades, the flight goes on (docs/safety.md).

Folder names (:func:`safe_name`): a mission name becomes a single path
component of ``[A-Za-z0-9._-]`` (``../../escape/pwn`` -> ``escape_pwn``), and
:func:`make_log_dir` creates the default folder with a random suffix,
exclusively (``tempfile.mkdtemp``: mode 0700, never an existing one).
"""

from __future__ import annotations

import os
import re
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

from gameflight.errors import InputError

__all__ = ["LogSink", "create_log", "make_log_dir", "safe_name"]

_CREATE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)


def create_log(path: str | os.PathLike, *, binary: bool = False, replace: bool = False) -> IO:
    """A new log file at ``path``, open for writing (see the module docstring); :class:`InputError` if it cannot be."""
    path = Path(path)
    try:
        try:
            fd = os.open(path, _CREATE_FLAGS, 0o644)
        except FileExistsError:
            st = os.lstat(path)
            if stat.S_ISLNK(st.st_mode):
                raise InputError(
                    f"the log path {path} is a symbolic link: refusing to write a log through it"
                ) from None
            if not replace or not stat.S_ISREG(st.st_mode):
                raise InputError(f"the log file {path} exists already: choose another log folder") from None
            os.unlink(path)
            fd = os.open(path, _CREATE_FLAGS, 0o644)
    except InputError:
        raise
    except OSError as exc:
        raise InputError(f"cannot create the log {path}: {exc.strerror or exc}") from None
    if binary:
        return os.fdopen(fd, "wb")
    return os.fdopen(fd, "w", encoding="utf-8", newline="")


def safe_name(name: str, *, max_len: int = 64) -> str:
    """``name`` as one harmless path component: ``[A-Za-z0-9._-]`` only, no leading dot, never empty."""
    text = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._-")
    return text[:max_len] or "flight"


def make_log_dir(parent: str | os.PathLike, name: str, stamp: str) -> Path:
    """Create ``parent/NAME-STAMP-RANDOM/`` exclusively (mode 0700); :class:`InputError` (exit 2) if it cannot be."""
    parent = Path(parent)
    try:
        parent.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f"{safe_name(name)}-{stamp}-", dir=parent))
    except OSError as exc:
        raise InputError(f"cannot create a log folder in {parent}: {exc.strerror or exc}") from None


class LogSink:
    """A log file whose failures become a warning and a count, never an exception (see the module docstring).

    Parameters
    ----------
    fh : the open file object (text or binary).
    name : what the warning calls it (e.g. ``the CSV log flight/flight.csv``).
    on_warning : called once, with a sentence, at the first failure.
    """

    def __init__(self, fh: IO, name: str, on_warning: Callable[[str], None] | None = None):
        self._fh = fh
        self.name = name
        self.on_warning = on_warning
        self.errors = 0  #: write, flush or close calls that failed
        self.dropped = 0  #: writes skipped because the log had already failed
        self.error: str | None = None  #: the first failure, as text

    @property
    def failed(self) -> bool:
        return self.error is not None

    @property
    def closed(self) -> bool:
        return self._fh.closed

    def _fail(self, exc: OSError) -> None:
        self.errors += 1
        if self.error is None:
            self.error = exc.strerror or str(exc)
            if self.on_warning is not None:
                self.on_warning(f"{self.name}: {self.error}; logging stopped there, the flight goes on")

    def write(self, data) -> int:
        if self.error is not None:
            self.dropped += 1
            return 0
        try:
            return self._fh.write(data)
        except OSError as exc:
            self._fail(exc)
            return 0

    def flush(self) -> None:
        if self.error is not None or self._fh.closed:
            return
        try:
            self._fh.flush()
        except OSError as exc:
            self._fail(exc)

    def close(self) -> None:
        if self._fh.closed:
            return
        try:
            self._fh.close()  # flushes first; the descriptor is closed even when that flush fails
        except OSError as exc:
            self._fail(exc)
            try:
                self._fh.close()
            except OSError:
                pass

    def summary(self) -> dict:
        """``{"errors": n, "dropped": n, "error": text or None}``."""
        return {"errors": self.errors, "dropped": self.dropped, "error": self.error}
