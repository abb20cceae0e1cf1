"""Image and label stacks as ``(T, Y, X)`` frames: lazily (:func:`open_stack`) or whole.

:func:`open_stack` (:mod:`tfminfer.io.stacks`) opens a TIFF, OME-TIFF, folder or glob of
single-frame files, or a microscope file as an :class:`~tfminfer.io.stacks.ImageStack` that
reads one frame when it is indexed; :func:`read_stack` reads every frame into one array.
Images stay in their file's dtype and pixel grid (the convention of :mod:`tfminfer.grid`:
pixel ``[row, col]`` centred at ``((col + 0.5) p, (row + 0.5) p)`` for pixel size ``p``).
"""

from __future__ import annotations

import numpy as np

from tfminfer.io._source import _check_declared
from tfminfer.io.stacks import ImageStack, open_stack, resolve_calibration

__all__ = ["ImageStack", "open_stack", "read_stack", "resolve_calibration"]


def read_stack(path, *, what):
    """Read every frame of an image stack into one array.

    Parameters
    ----------
    path : str or path-like
        Anything :func:`open_stack` opens: a TIFF holding one ``(Y, X)`` image or a
        ``(T, Y, X)`` stack, a folder or glob of single-frame TIFF or PNG files, ...
    what : str
        What the file is for (``"labels"``, ``"boundary images"``), named in
        error messages.

    Returns
    -------
    (T, Y, X) ndarray
        In the file's dtype; a single image is one frame.

    Raises
    ------
    InputError
        What :func:`open_stack` refuses (a missing or unreadable file, frames that are not
        2-D or differ in shape, a page declaring more than
        :data:`~tfminfer.io._source.MAX_ARRAY_BYTES`), and a stack declaring more than
        :data:`~tfminfer.io._source.MAX_FILE_BYTES` in all (checked before reading).
    """
    stack = open_stack(path, what=what)
    whole = "the TIFF image series" if stack.source != "files" else "the image stack"
    _check_declared(stack.path, whole, stack.shape, stack.dtype.itemsize, total=True)
    out = np.empty(stack.shape, stack.dtype)
    with stack:
        for k in range(len(stack)):
            out[k] = stack[k]
    return out
