"""Atomic file writes: a file appears under its final name only once it is complete.

Every writer in the project goes through here (the URDF, demo files, session.json, run records, figures),
so a killed process leaves at most `NAME.partial` beside the target, never a half-written `NAME`. It lives
in the base package because every other package imports this one and none may import a higher layer.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

PARTIAL_SUFFIX = ".partial"


def partial_path(path: str | os.PathLike) -> Path:
    """Where `path` is written until complete: beside it, so the final rename stays on one file system."""
    path = Path(path)
    return path.with_name(path.name + PARTIAL_SUFFIX)


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield the partial path for a writer that wants a file name (torch.save, savefig); rename it over
    `path` when the block ends normally, remove it when the block raises."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = partial_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write(path: str | os.PathLike, data: bytes | str) -> Path:
    """Write `data` (text as UTF-8, newlines as given) to `path` atomically; synced before the rename, so a
    crash right after cannot leave an empty file under the final name."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data.encode("utf-8") if isinstance(data, str) else data)
        f.flush()
        os.fsync(f.fileno())
    return path


LOCK_FILE = ".lock"


class FolderInUse(ValueError):
    """Another process is writing into the folder (one line: which folder, which pid)."""


class FolderLock:
    """An exclusive `fcntl.flock` on `DIR/.lock` while a process writes into DIR (`record`, `train`,
    `evaluate --record`): a second writer is refused at once instead of interleaving files, and start-up
    clean-up of stale `*.partial` files runs only under the lock, so it never deletes a live writer's file.
    The lock file holds the owner's pid and is removed on release; a lock whose file was replaced while we
    waited for it is taken again on the new file, so two writers never both hold one. The kernel drops the
    lock of a killed process, so a crash never leaves a folder locked."""

    def __init__(self, folder: str | os.PathLike) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> FolderLock:
        """Take the lock (creating the folder); a lock already held by this object is kept as it is."""
        import fcntl

        if self._fd is not None:
            return self
        self.folder.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = os.read(fd, 32).decode("ascii", "replace").strip() or "?"
                os.close(fd)
                raise FolderInUse(f"{self.folder} is in use by pid {owner}") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False  # released (and removed) by its owner between our open and our lock
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)  # while still held: a waiter then finds a fresh file
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
