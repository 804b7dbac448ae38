"""Atomic file writes and directory swaps: a reader (or a crash) never sees half a file or directory.

Every output of the project (reports, results, robustness tables, run-directory state) is written to a
temporary file in the destination directory and renamed over the target with ``os.replace``, which is
atomic on POSIX file systems. Results are meant to be shared, so files get mode 0644 (``mkstemp``
creates them owner-only). ``durable=True`` also fsyncs the data before the rename (training state,
where a power loss must not leave an empty file behind the rename).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "fsync_file", "replace_directory"]


def atomic_write_bytes(path: str | Path, data: bytes, durable: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically (parent directories are created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str, durable: bool = False) -> Path:
    """UTF-8 ``text`` to ``path`` atomically; see :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"), durable=durable)


def fsync_file(path: Path) -> None:
    """Flush the data of the file ``path`` to disk (before a rename that publishes it)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def replace_directory(staged: str | Path, final: str | Path) -> Path:
    """Move the complete directory ``staged`` to ``final``, replacing what is there; returns ``final``.

    ``os.replace`` cannot replace a non-empty directory, so an existing ``final`` is first renamed aside
    (a unique sibling), then ``staged`` renamed into place, then the old one removed: at every instant
    ``final`` is the old complete directory, the new complete one, or (between the two renames) absent,
    never a partial one. ``staged`` must be on the same file system (a sibling, or inside a sibling).
    """
    staged, final = Path(staged), Path(final)
    if not final.exists():
        os.replace(staged, final)
        return final
    old = final.parent / f".{final.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    os.replace(final, old)
    try:
        os.replace(staged, final)
    except BaseException:
        os.replace(old, final)  # put the old one back: the caller still has its staged copy
        raise
    shutil.rmtree(old, ignore_errors=True)
    return final
