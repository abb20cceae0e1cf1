"""``metadata.json`` and the hashes that tie results to their inputs.

:func:`write_metadata` records the tfminfer version, every parameter, the
units, the SHA-256 of every input file (:func:`file_sha256`) and the
conventions the results follow. The file holds no timestamp and is written
atomically, so rerunning with the same inputs reproduces it byte for byte.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from tfminfer import __version__
from tfminfer._atomic import atomic_write_json

__all__ = ["file_sha256", "write_metadata"]


def file_sha256(path) -> str:
    """SHA-256 of a file, or of every file of a folder in name order.

    Parameters
    ----------
    path : str or path-like
        A file, or a folder (its files, recursively, sorted by path, are
        hashed as one stream of bytes).

    Returns
    -------
    str
        The hex digest.
    """
    path = Path(path)
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for file in files:
        with open(file, "rb") as fh:
            for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def write_metadata(path, *, parameters, units, inputs, extra=None):
    """Write ``metadata.json``: tfminfer version, parameters, units and input file hashes.

    Parameters
    ----------
    path : str or path-like
        Output file.
    parameters : dict
        Every parameter of the run, JSON-serialisable.
    units : dict
        The unit of every quantity in the results.
    inputs : sequence of path-like
        Input files or folders, recorded with their :func:`file_sha256`.
    extra : dict, optional
        More top-level entries (e.g. per-frame summaries), added last.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    meta = {
        "tfminfer_version": __version__,
        "parameters": parameters,
        "units": units,
        "inputs": {str(p): file_sha256(p) for p in inputs},
        "conventions": {
            "coordinates": "x = (col + 0.5) * pixel_size, y = (row + 0.5) * pixel_size; y down",
            "traction": "force per area the tissue exerts on the substrate",
            "stress": "positive = contractile (tensile)",
            "pressure_gauge": "zero mean unless a medium boundary fixes it (see gauge)",
        },
    }
    if extra:
        meta.update(extra)
    return atomic_write_json(path, meta)
