"""Safe file handling for a run's outputs (no h5py here): the output folder's lock, room for a write before it
starts, and atomic writes of whole files.

A full disk must never reach the HDF5 library in the middle of a write (h5py can then crash the process while it
closes the file), so every write first makes sure of its room: :func:`reserve` allocates the bytes of an append to
an existing file before the HDF5 library touches it, and :func:`write_atomic` writes a whole new file from memory
(HDF5 files are built in memory by the callers) through a temporary name, so that a failed write leaves the earlier
file as it was and no temporary file behind.
"""

import errno
import os
import resource
from pathlib import Path

LOCK_NAME = ".warp-rsph.lock"


class OutputError(OSError):
    """An output that could not be written (full disk, a file locked by another program); the message names the
    file and says what to do."""

    def __str__(self) -> str:
        return self.strerror or super().__str__()


def describe(err: OSError) -> str:
    """A short reason for an OS error: 'no space left on the device', 'file size limit reached', ..."""
    reasons = {errno.ENOSPC: "no space left on the device", errno.EFBIG: "the file size limit (ulimit -f) is reached",
               errno.EDQUOT: "the disk quota is exceeded", errno.EROFS: "the file system is read-only",
               errno.EACCES: "permission denied", errno.EAGAIN: "it is locked by another program"}  # fmt: skip
    return reasons.get(err.errno, err.strerror or str(err))


def size_limit() -> int | None:
    """The process's file size limit in bytes (``ulimit -f``), or None when unlimited."""
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    return None if soft == resource.RLIM_INFINITY else int(soft)


def reserve(path: str | os.PathLike, nbytes: int, what: str) -> None:
    """Allocate ``nbytes`` past the end of the existing file ``path`` (an HDF5 file truncates itself back to its
    content when it is closed), or raise :class:`OutputError` naming the file and ``what`` was to be written."""
    path = Path(path)
    size = path.stat().st_size
    limit = size_limit()
    if limit is not None and size + nbytes > limit:
        raise OutputError(errno.EFBIG, f"cannot write {what} to {path}: {describe(OSError(errno.EFBIG, ''))} "
                                       f"({size + nbytes:,} bytes needed, limit {limit:,})")  # fmt: skip
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as err:
        raise OutputError(err.errno, f"cannot write {what} to {path}: {describe(err)}") from None
    try:
        os.posix_fallocate(fd, size, nbytes)
    except OSError as err:
        if err.errno in (errno.EOPNOTSUPP, errno.EINVAL):  # a file system without allocation: write as before
            return
        try:
            os.ftruncate(fd, size)
        except OSError:
            pass
        raise OutputError(err.errno, f"cannot write {what} to {path}: {describe(err)} ({nbytes:,} bytes needed)") \
            from None
    finally:
        os.close(fd)


def write_atomic(path: str | os.PathLike, data: bytes, what: str, *, fsync: bool = False) -> Path:
    """Write ``data`` as the whole file ``path`` through ``path.tmp`` and a rename; on failure the temporary file
    is removed, ``path`` is as it was and :class:`OutputError` names the file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    limit = size_limit()
    if limit is not None and len(data) > limit:
        raise OutputError(errno.EFBIG, f"cannot write {what} {path}: {describe(OSError(errno.EFBIG, ''))} "
                                       f"({len(data):,} bytes, limit {limit:,})")  # fmt: skip
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise OutputError(err.errno, f"cannot write {what} {path}: {describe(err)}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if fsync:
        fsync_dir(path.parent)
    return path


def fsync_dir(path: str | os.PathLike) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class OutputInUse(OutputError):
    """An output that another process holds: the run folder of a running warp-rsph, or a file open elsewhere; the
    run is refused before anything is changed."""


class RunLock:
    """The lock of one output folder: ``OUT/.warp-rsph.lock`` holds an exclusive ``flock`` for as long as the run
    lives (the kernel releases it when the process ends, also on kill -9), so a second run into the same folder is
    refused instead of mixing its files with the first one's."""

    def __init__(self, folder: str | os.PathLike):
        import fcntl

        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / LOCK_NAME
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            holder = ""
            try:
                holder = os.pread(self._fd, 64, 0).decode(errors="replace").strip()
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None
            if err.errno in (errno.EAGAIN, errno.EACCES):
                who = f" (pid {holder})" if holder.isdigit() else ""
                raise OutputInUse(errno.EAGAIN, f"output folder {self.folder} is in use by another warp-rsph "
                                                f"run{who}; wait for it to end or choose another --out") from None
            raise
        try:
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)
        except OSError:
            pass  # a full disk: the lock holds without the pid

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __del__(self):
        self.release()
