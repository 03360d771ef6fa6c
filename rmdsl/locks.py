"""One writer at a time: an advisory, exclusive lock on a file, with the holder named when it is taken.

:func:`exclusive_lock` holds an ``flock`` on a lock file for as long as its
``with`` block runs. The kernel releases it when the holder exits however it
exits (a crash, ``kill -9``), so a lock is never stale: a lock file left
behind by a dead process is simply taken by the next writer. The holder
writes who it is (pid, host, command) into the file, so that a refused
writer can say who holds it. Where ``flock`` does not exist (Windows) no
lock is taken.

A lock file that is a symbolic link, a device or anything but a regular
file is refused with its path (a lock on ``/dev/zero`` would lock nothing
anyone else sees).
"""

from __future__ import annotations

import contextlib
import os
import socket
import stat
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from rmdsl.errors import RmdslError

__all__ = ["exclusive_lock"]


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike[str], busy: Callable[[str], str]) -> Iterator[None]:
    """Holds an exclusive lock on ``path`` (created if missing) for the ``with`` block.

    Args:
        path: The lock file.
        busy: Makes the error message when someone else holds the lock,
            from the holder's description (``pid 123 on host: rmc train ...``).

    Raises:
        RmdslError: Someone else holds the lock (``busy``'s message), or the
            lock file cannot be opened or is not a regular file (naming it).
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o666)
    except OSError as exc:
        why = "it is a symbolic link" if exc.errno == 40 else exc.strerror  # ELOOP: O_NOFOLLOW met a link
        raise RmdslError(f"cannot open the lock file {p}: {why}; remove it if nothing is running") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise RmdslError(f"the lock file {p} is not a regular file; remove it")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 300, 0).decode("utf-8", errors="replace").strip() or "another process"
            raise RmdslError(busy(holder)) from None
        command = " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv))[:200]
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}: {command}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock
