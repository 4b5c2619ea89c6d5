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
