"""Image and label stacks: one TIFF, one frame or a time-lapse, as a ``(T, Y, X)`` array.

The pipeline reads its boundary images and label stacks through
:func:`read_stack`; images stay in their file's dtype and pixel grid (the
convention of :mod:`tfminfer.grid`: pixel ``[row, col]`` centred at
``((col + 0.5) p, (row + 0.5) p)`` for pixel size ``p``).
"""

from __future__ import annotations

import numpy as np

from tfminfer.errors import InputError
from tfminfer.io.tiff import _read_tiff_array

__all__ = ["read_stack"]


def read_stack(path, *, what):
    """Read a TIFF image or stack as frames.

    Parameters
    ----------
    path : str or path-like
        A TIFF file holding one ``(Y, X)`` image or a ``(T, Y, X)`` stack.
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
        Missing or unreadable file, an array that is not 2-D or 3-D, or a file
        declaring more than :data:`~tfminfer.io._source.MAX_ARRAY_BYTES` per page or
        :data:`~tfminfer.io._source.MAX_FILE_BYTES` in all (checked before reading).
    """
    try:
        data = _read_tiff_array(path)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file ({what})") from None
    except InputError as exc:
        raise InputError(f"{exc} ({what})") from None
    except Exception as exc:  # tifffile raises many types for corrupt files
        raise InputError(f"{path}: not a readable TIFF ({what}): {exc}") from None
    data = np.asarray(data)
    if data.ndim == 2:
        data = data[None]
    if data.ndim != 3:
        raise InputError(f"{path}: expected a 2-D image or a (T, Y, X) stack for {what}; got "
                         f"shape {data.shape}")
    return data
