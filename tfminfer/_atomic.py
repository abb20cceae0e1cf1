"""Atomic file writes: a reader never sees half a file, a crash never leaves one.

Each writer writes into a hidden temporary file ``.NAME.XXXXXXXX.tmp`` in the
destination folder, flushes it to disk and renames it over the destination
(``os.replace`` is atomic on POSIX and Windows within one file system). The
temporary file is opened with mode ``0o666`` so the kernel applies the
process umask (and any default ACL) exactly as for an ordinary ``open``;
``tempfile.mkstemp`` would make every output ``0o600``. A process killed
between the two steps leaves its temporary file behind:
:func:`remove_temporaries` removes those of given destinations.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import secrets
from pathlib import Path

import numpy as np

__all__ = [
    "atomic_path",
    "atomic_savez",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "remove_temporaries",
]

_TMP_SUFFIX = ".tmp"


def _open_temporary(path: Path) -> tuple[int, str]:
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}{_TMP_SUFFIX}"
        try:
            return os.open(tmp, flags, 0o666), str(tmp)
        except FileExistsError:  # a 32-bit name collision: draw again
            continue


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; return the path.

    The file gets the permissions of a newly created file (``0o666`` less the
    umask).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _open_temporary(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path`` to write a large file into piece by piece;
    it is flushed and renamed over ``path`` when the block finishes, removed on error."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _open_temporary(path)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, obj) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def atomic_savez(path, *, compressed=False, **arrays) -> Path:
    """``np.savez`` (``np.savez_compressed`` with ``compressed``) to ``path`` atomically."""
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def remove_temporaries(folder, is_destination) -> list[Path]:
    """Remove the temporary files a killed atomic write left in ``folder``.

    Parameters
    ----------
    folder : path
        Folder to clean (a missing folder holds nothing).
    is_destination : callable
        ``is_destination(name) -> bool`` for a destination file name; only
        temporaries of destinations it accepts are removed, so that other
        programs' hidden files are left alone.

    Returns
    -------
    list of Path
        The files removed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for tmp in folder.glob(f".*.*{_TMP_SUFFIX}"):
        name, dot, token = tmp.name[1:-len(_TMP_SUFFIX)].rpartition(".")
        if dot and len(token) == 8 and is_destination(name):
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            removed.append(tmp)
    return removed
