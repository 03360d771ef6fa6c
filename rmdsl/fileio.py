"""Safe output writes: a path given for output never destroys what it points at.

Semantics of :func:`write_bytes`, by what the output path is:

* **missing, or a regular file** — written *atomically*: the data goes to a
  temporary file in the same folder, is flushed to disk, then renamed over the
  target, so readers see the old file or the complete new one, never half of
  one. An existing file keeps its permission bits (a plain rename would reset
  them to the umask's).
* **a symbolic link** (or a chain of them) — followed: its final target is
  written as above and the link itself stays a link. A dangling link creates
  its target, as ``open(path, "w")`` would.
* **a character device or a FIFO** (``/dev/null``, ``/dev/stdout`` on a
  terminal or pipe, a named pipe) — written *in place*, never replaced. A FIFO
  with no reader is refused at once instead of blocking forever.
* **anything else** (a folder, a block device, a socket) — refused.

Every failure — a refused target, a full disk (``ENOSPC``, ``/dev/full``), a
missing folder, a read-only file system — raises :class:`OutputError`
naming the path, so the CLI exits non-zero with a message and never reports
success having written nothing. The original code wrote with ``open(p, "w")``
(not atomic); the first version of this module renamed over *any* target,
which replaced device nodes and symlinks with regular files.
"""

from __future__ import annotations

import errno
import os
import secrets
import stat
from pathlib import Path

from rmdsl.errors import OutputError, RmdslError

__all__ = ["OutputError", "write_bytes", "write_bytes_atomic", "write_text", "write_text_atomic"]


def _describe(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _fail(path: Path, exc: OSError, what: str = "cannot write") -> OutputError:
    reason = exc.strerror or str(exc)
    return OutputError(f"{what} {path}: {reason}")


def _write_in_place(path: Path, data: bytes, is_fifo: bool) -> None:
    """Writes to a character device or FIFO through the path, without replacing it."""
    flags = os.O_WRONLY | getattr(os, "O_BINARY", 0)
    if is_fifo:
        flags |= os.O_NONBLOCK  # open fails with ENXIO instead of waiting for a reader
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        if exc.errno == errno.ENXIO:
            raise OutputError(f"cannot write {path}: it is a FIFO and no process is reading it") from exc
        raise _fail(path, exc) from exc
    try:
        if is_fifo:
            os.set_blocking(fd, True)  # a reader is there; let large writes wait for it
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]
    except OSError as exc:
        raise _fail(path, exc) from exc
    finally:
        os.close(fd)


def _replace_atomically(target: Path, data: bytes, mode: int | None) -> None:
    """Writes ``data`` next to ``target`` and renames it over (``target`` is no symlink)."""
    directory = target.parent
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        tmp = directory / f".{target.name}.{secrets.token_hex(6)}.tmp"
        try:
            fd = os.open(tmp, flags, 0o666)  # the umask applies, as for a plain open()
        except FileExistsError:  # pragma: no cover - astronomically unlikely
            continue
        except OSError as exc:
            raise _fail(target, exc) from exc
        break
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if mode is not None:
            os.chmod(tmp, stat.S_IMODE(mode))
        os.replace(tmp, target)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise _fail(target, exc) from exc
        raise


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Writes ``data`` to ``path`` by the rules of this module's docstring.

    Missing parent folders of a new regular file are created.

    Args:
        path: The output path, as the user gave it.
        data: The whole content.

    Returns:
        The path that was written (a symlink's final target for regular files).

    Raises:
        OutputError: The target is not writable by these rules, or the write failed.
    """
    path = Path(path)
    try:
        st = os.stat(path)  # follows symlinks: the type of what would be written
    except FileNotFoundError:
        st = None
    except OSError as exc:  # e.g. a symlink loop, a permission problem on the way
        raise _fail(path, exc) from exc
    if st is not None and (stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode)):
        _write_in_place(path, data, is_fifo=stat.S_ISFIFO(st.st_mode))
        return path
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(f"cannot write {path}: it is {_describe(st.st_mode)}")
    # Regular or missing: resolve symlinks so the rename lands on the target, not the link.
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    if st is None:
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _fail(target, exc, "cannot create the folder of") from exc
    _replace_atomically(target, data, st.st_mode if st is not None else None)
    return target


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Writes UTF-8 text by the rules of :func:`write_bytes`."""
    return write_bytes(path, text.encode("utf-8"))


# The names the first version exported; regular files are still written atomically.
write_bytes_atomic = write_bytes
write_text_atomic = write_text


#: How non-regular files are named in messages, by ``stat`` test.
NOT_REGULAR = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO (named pipe) or pipe"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


class NotRegularFileError(OSError):
    """An input path that is not a regular file; ``what`` names its kind (e.g. ``"a directory"``)."""

    def __init__(self, path: str, what: str) -> None:
        super().__init__(f"{path} is {what}")
        self.what = what


def read_bounded(path: str | os.PathLike[str], limit: int) -> tuple[bytes, int]:
    """Reads at most ``limit + 1`` bytes of a regular file; returns them and the size it reports.

    Only regular files are read (symlinks are followed): a FIFO could block
    forever waiting for a writer, a device such as ``/dev/zero`` never ends.
    The file is opened non-blocking (a FIFO is refused right after, not
    waited on), and the read is bounded whatever size the file reports (files
    in ``/proc`` report 0, files may grow meanwhile). A result longer than
    ``limit`` means the file is over the limit.

    Raises:
        NotRegularFileError: Not a regular file.
        OSError: It cannot be opened or read.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    fd = os.open(path, flags)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            what = next((w for test, w in NOT_REGULAR if test(info.st_mode)), "an unknown kind of file")
            raise NotRegularFileError(str(path), what)
        chunks: list[bytes] = []
        left = limit + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 16))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        return b"".join(chunks), info.st_size
    finally:
        os.close(fd)


def read_text_file(path: str | os.PathLike[str], limit: int, kind: str) -> str:
    """The UTF-8 text of a small input file (a config, a study file), read by :func:`read_bounded`.

    Args:
        path: The file.
        limit: The most bytes it may have.
        kind: What the file is, for messages (``"config file"``).

    Raises:
        RmdslError: It cannot be read, is not a regular file, is over
            ``limit`` or is not UTF-8; the message names the path.
    """
    try:
        data, _ = read_bounded(path, limit)
    except NotRegularFileError as exc:
        raise RmdslError(f"cannot read {kind} {path}: it is {exc.what}; {kind}s must be regular files") from None
    except OSError as exc:
        raise RmdslError(f"cannot read {kind} {path}: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise RmdslError(f"{path}: {kind}s are limited to {limit // 1024} KiB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RmdslError(f"{path}: not a UTF-8 text file (byte {exc.start})") from None
