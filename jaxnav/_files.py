"""Result files that are never half-written.

Every file jaxnav writes as a result (a run's ``.npz``, a study's chunks,
summary and plots, the exports) goes through :func:`atomic_write`: it is
written in full under a temporary name in the target's folder, then renamed
over the target, so a kill mid-write leaves the earlier file intact
(``docs/architecture.md``, "Failure is data").
"""

from __future__ import annotations

import os
import tempfile

__all__ = ["atomic_write", "atomic_write_text", "save_figure"]


def atomic_write(path, write) -> str:
    """Write a file atomically: ``write(tmp)`` fills a temporary file beside ``path``, then ``os.replace``.

    The temporary file is in the same folder (the rename is atomic on one
    file system) and keeps the target's suffix (writers that pick a format
    from it, NumPy's ``.npz``, matplotlib's ``.png``, see the right one). On
    any error the temporary file is removed and the target left as it was.

    Args:
        path: the target file.
        write: a callable taking the temporary path and writing the whole file there.

    Returns:
        ``path`` as a str.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    suffix = os.path.splitext(path)[1]
    fd, tmp = tempfile.mkstemp(prefix=".tmp_", suffix=suffix, dir=folder)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a result gets the usual permissions
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def save_figure(fig, path, dpi: int = 110) -> str:
    """Save a matplotlib figure atomically (:func:`atomic_write`); returns the path."""
    return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi))


def atomic_write_text(path, text: str) -> str:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_write`); returns the path."""

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    return atomic_write(path, write)
