"""Writing files so that nothing is ever half-written: one temporary file, then one rename.

Every file dgmp writes (models, plans, case sets, results, URDFs, caches, animations) goes
through :func:`atomic_path`: the content is written to a temporary file in the destination's
folder and renamed onto it only when complete, so a reader sees the old file or the new one,
never a part. A failure or an interrupt removes the temporary file and leaves the destination
as it was. The file gets the permissions an ordinary ``open(path, "w")`` would give (the
process's umask), not the owner-only ones of a temporary file.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "atomic_write_text", "atomic_write_bytes"]


@contextmanager
def atomic_path(path, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed onto ``path`` on success.

    Parameters
    ----------
    path : str or Path
        The destination; its folder is created if missing.
    suffix : str
        Ending of the temporary file's name, for writers that choose the format by it
        (``".npz"``, ``".gif"``).

    Yields
    ------
    Path
        An empty file in the destination's folder. When the ``with`` block ends normally it
        replaces ``path``; when it raises (or is interrupted) it is deleted and ``path`` is left
        untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)          # mkstemp's file is private; the result is not
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path, text: str, newline: str | None = None) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_path`), UTF-8.

    Parameters
    ----------
    path : str or Path
    text : str
    newline : str, optional
        As for :func:`open` (``""``: line endings written as they are in ``text``).

    Returns
    -------
    Path
    """
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline=newline) as fh:
            fh.write(text)
    return Path(path)


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return Path(path)
