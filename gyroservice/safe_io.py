"""Opening files named by a user (config, sensor profile, DBC, logs) without surprises.

A path in a config can name anything: ``/dev/zero`` (endless), a FIFO (blocks until a
writer comes), a directory, a 100 MB file, a symlink a hostile user planted. These
helpers look at what the path is *after* opening it without blocking (``O_NONBLOCK``,
``fstat`` on the descriptor, so there is no check-then-open race) and refuse anything
that is not a regular file, naming the problem: "is a FIFO", "is a character device".
Reads are capped: a file over its size cap is refused from its size, without reading
it, and text lines are read at most ``max_len`` bytes at a time.

:class:`UnsafeFileError` is an ``OSError`` (so ``except OSError`` callers still catch
it) whose ``str()`` is the whole message.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Iterator
from typing import BinaryIO

from .errors import GyroserviceError

__all__ = [
    "CREATED_XATTR",
    "MIB",
    "UnsafeFileError",
    "capped_lines",
    "check_append_target",
    "created_here",
    "file_kind",
    "mark_created",
    "open_append_owned",
    "open_append_regular",
    "open_regular",
    "read_capped",
    "text_lines",
]

MIB = 1024 * 1024


class UnsafeFileError(GyroserviceError, OSError):
    """A path that is not a regular file, too large, or otherwise refused."""

    def __init__(self, path: str | os.PathLike[str], problem: str, err: int = errno.EINVAL) -> None:
        super().__init__(err, problem, os.fspath(path))
        self.problem = problem

    def __str__(self) -> str:
        return f"{self.filename}: {self.problem}"


def file_kind(mode: int) -> str:
    """'a regular file', 'a directory', 'a FIFO', 'a character device', ... for ``st_mode``."""
    for test, name in (
        (stat.S_ISREG, "a regular file"),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISLNK, "a symbolic link"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def _os_problem(e: OSError) -> str:
    if e.errno == errno.ENOENT:
        return "no such file"
    if e.errno == errno.EISDIR:
        return "is a directory, not a file"
    if e.errno == errno.ELOOP:
        return "is a symbolic link (refused: it could point anywhere)"
    if e.errno == errno.ENXIO:
        return "is a FIFO (named pipe) or a device without a reader, not a regular file"
    return f"cannot open: {e.strerror or e}"


def _open_regular_fd(path: str | os.PathLike[str], flags: int, max_bytes: int | None = None) -> int:
    """``os.open`` with ``O_NONBLOCK`` (a FIFO must not block us), then refuse on the
    descriptor's ``fstat`` anything but a regular file of at most ``max_bytes``;
    returns the descriptor in blocking mode."""
    try:
        fd = os.open(path, flags | os.O_NONBLOCK | os.O_CLOEXEC, 0o640)
    except OSError as e:
        raise UnsafeFileError(path, _os_problem(e), e.errno or errno.EINVAL) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UnsafeFileError(path, f"is {file_kind(st.st_mode)}, not a regular file")
        if max_bytes is not None and st.st_size > max_bytes:
            raise UnsafeFileError(
                path,
                f"is {st.st_size} bytes, over the {_size(max_bytes)} limit for this kind of file",
                errno.EFBIG,
            )
        os.set_blocking(fd, True)
        return fd
    except BaseException:
        os.close(fd)
        raise


def open_regular(path: str | os.PathLike[str], max_bytes: int | None = None) -> BinaryIO:
    """Open ``path`` for binary reading if it is a regular file of at most ``max_bytes``;
    else raise :class:`UnsafeFileError` naming what it is. Never blocks on a FIFO."""
    return os.fdopen(_open_regular_fd(path, os.O_RDONLY, max_bytes), "rb")


def read_capped(path: str | os.PathLike[str], max_bytes: int) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (one byte more is never read,
    so a file that grows while it is read is refused too)."""
    with open_regular(path, max_bytes) as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise UnsafeFileError(path, f"grew past the {_size(max_bytes)} limit while being read", errno.EFBIG)
    return data


def check_append_target(path: str | os.PathLike[str]) -> None:
    """Refuse a log path that is not (or would not be) a regular file we can create.

    An existing entry must be a regular file and not a symbolic link (a link could be
    re-pointed at /etc/shadow); a missing one needs its nearest existing ancestor to be
    a writable directory (the writer creates missing directories)."""
    p = os.path.abspath(os.fspath(path))
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise UnsafeFileError(p, _os_problem(e), e.errno or errno.EINVAL) from None
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise UnsafeFileError(
                p, "is a symbolic link (refused: it could point anywhere); name the file itself"
            )
        if not stat.S_ISREG(st.st_mode):
            raise UnsafeFileError(p, f"is {file_kind(st.st_mode)}, not a regular file")
        if not os.access(p, os.W_OK):
            raise UnsafeFileError(p, "is not writable", errno.EACCES)
        return
    parent = os.path.dirname(p)
    while not os.path.lexists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise UnsafeFileError(p, f"cannot be created: {parent} is not a directory", errno.ENOTDIR)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UnsafeFileError(p, f"cannot be created: directory {parent} is not writable", errno.EACCES)


def open_append_regular(path: str | os.PathLike[str], *, truncate: bool = False) -> BinaryIO:
    """Open (creating it, mode 0640) a regular file for appending; refuse symbolic links,
    devices, FIFOs and directories, checked on the opened descriptor."""
    fd = _open_regular_fd(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_NOFOLLOW)
    if truncate:
        os.ftruncate(fd, 0)
    return os.fdopen(fd, "ab")


#: The extended attribute that marks a file gyroservice created (the N2K candump log, the
#: recorder's files): the bytes stay exactly what readers expect (a ``#`` header line would
#: make python-can's ``CanutilsLogReader`` raise; a raw recording must concatenate back to
#: the stream) and the mark travels with the file through a rename (rotation).
CREATED_XATTR = "user.gyroservice.created"

#: The refusal of a file gyroservice did not create (the caller names the config key).
NOT_CREATED_HERE = (
    "exists and was not created by gyroservice: refusing to write to it or rotate it away "
    "(move it, or set append = true in this table to write to it)"
)


def mark_created(fd: int, what: str) -> bool:
    """Mark the open file ``fd`` as created by gyroservice (``what``: which writer);
    False when the file system keeps no user extended attributes (the file then reads as
    not ours at the next start)."""
    try:
        os.setxattr(fd, CREATED_XATTR, what.encode("ascii", "replace"))
    except OSError:
        return False
    return True


def created_here(path: str | os.PathLike[str]) -> bool | None:
    """True when ``path`` carries gyroservice's creation mark, False when it exists without
    it (or its file system keeps no marks), None when nothing is there. A symbolic link is
    never followed (it is not ours either)."""
    try:
        os.getxattr(path, CREATED_XATTR, follow_symlinks=False)
    except FileNotFoundError:
        return None
    except OSError:
        return False if os.path.lexists(path) else None
    return True


def open_append_owned(path: str | os.PathLike[str], what: str, *, adopt: bool = False) -> BinaryIO:
    """Open a regular file for appending that gyroservice owns: created (``O_EXCL``, mode
    0640) and marked (:func:`mark_created`) when missing, reopened when it carries the
    mark; an existing file without it is refused (:class:`UnsafeFileError`, errno EEXIST)
    unless ``adopt``. Symbolic links, devices, FIFOs and directories are refused as by
    :func:`open_append_regular`."""
    flags = os.O_WRONLY | os.O_APPEND | os.O_NOFOLLOW
    try:
        fd = _open_regular_fd(path, flags | os.O_CREAT | os.O_EXCL)
    except UnsafeFileError as e:
        if e.errno != errno.EEXIST:
            raise
    else:
        mark_created(fd, what)
        return os.fdopen(fd, "ab")
    fd = _open_regular_fd(path, flags)
    if not adopt:
        try:
            os.getxattr(fd, CREATED_XATTR)
        except OSError:
            os.close(fd)
            raise UnsafeFileError(path, NOT_CREATED_HERE, errno.EEXIST) from None
    return os.fdopen(fd, "ab")


def capped_lines(fh: BinaryIO, max_len: int) -> Iterator[bytes | None]:
    """The lines of a binary file, each at most ``max_len`` bytes (newline included).

    A longer line is skipped in ``max_len`` pieces (memory stays O(max_len)) and yields
    None once, so the caller can count it."""
    while True:
        line = fh.readline(max_len + 1)
        if not line:
            return
        if len(line) <= max_len:
            yield line
            continue
        while not line.endswith(b"\n"):
            line = fh.readline(max_len)
            if not line:
                break
        yield None


def text_lines(path: str | os.PathLike[str], max_len: int) -> Iterator[str | None]:
    """The lines of the regular file ``path`` as ASCII text (undecodable bytes replaced),
    each at most ``max_len`` bytes; a longer line yields None once (:func:`capped_lines`)."""
    with open_regular(path) as fh:
        for raw in capped_lines(fh, max_len):
            yield None if raw is None else raw.decode("ascii", "replace")


def _size(n: int) -> str:
    return f"{n / MIB:g} MiB" if n >= MIB else f"{n} bytes"
