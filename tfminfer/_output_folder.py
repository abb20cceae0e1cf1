"""An output folder written whole or not at all.

A run writes every file into a fresh hidden sibling folder and swaps it in at the
end, so that reusing ``--out`` never mixes two runs (an older run's extra frames
left behind, or a run killed half-way beside the previous one's files), and a
folder that is not a tfminfer output (it has files but no ``metadata.json``) is
never touched. A kill between the two renames of the swap leaves the previous
output as ``.NAME.old-PID`` beside it, not lost.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
from contextlib import contextmanager
from pathlib import Path

from tfminfer.errors import InputError

__all__ = ["check_replaceable", "replacing_folder"]


@contextmanager
def replacing_folder(out, *, format, what, legacy_keys=()):
    """Yield a fresh folder that replaces ``out`` when the block finishes without error.

    Parameters
    ----------
    out : path
        The output folder: new, empty, or an earlier output of the same kind
        (its ``metadata.json``, written last, says ``"format": format``).
    format : str
        The kind of output, e.g. ``"tfminfer-results/1"``; its part before the
        ``/`` must match.
    what : str
        The kind in words, for the error message.
    legacy_keys : tuple of str
        Keys that identify an output of this kind written before ``format``
        was recorded.

    Raises
    ------
    InputError
        If ``out`` is a file, or a folder with files that are not such an output.
    """
    out = check_replaceable(out, format=format, what=what, legacy_keys=legacy_keys)
    # Made with mode 0777 so that the umask applies, as for any folder (mkdtemp's are 0700),
    # without touching the process-wide umask.
    fresh = out.parent / f".{out.name}.{os.getpid()}.{secrets.token_hex(4)}.partial"
    fresh.mkdir(mode=0o777)
    try:
        yield fresh
    except BaseException:
        shutil.rmtree(fresh, ignore_errors=True)
        raise
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.replace(out, old)
        os.replace(fresh, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(fresh, out)


def check_replaceable(out, *, format, what, legacy_keys=()) -> Path:
    """``out`` as a Path if :func:`replacing_folder` may replace it, else InputError: checked
    before a long job, so that it does not fail at the end."""
    out = Path(out)
    try:
        if out.exists() and not out.is_dir():
            raise InputError(f"{out} is a file; --out must name a folder")
        if out.is_dir() and any(out.iterdir()) and not _is_output(out, format, legacy_keys):
            raise InputError(f"{out} holds files that are not tfminfer {what}; choose a new "
                             "or empty folder (an earlier output of the same kind is replaced)")
        out.parent.mkdir(parents=True, exist_ok=True)
        if not os.access(out.parent, os.W_OK):
            raise PermissionError(13, "permission denied")
    except OSError as err:
        raise InputError(f"{out}: cannot write there ({err.strerror or err}); choose a folder "
                         "in a place you can write to") from None
    return out


def _is_output(folder, format, legacy_keys):
    try:
        meta = json.loads((folder / "metadata.json").read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(meta, dict):
        return False
    if "format" not in meta:
        return bool(legacy_keys) and all(key in meta for key in legacy_keys)
    return str(meta["format"]).split("/")[0] == format.split("/")[0]
