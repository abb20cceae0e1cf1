"""MATLAB files, v5 (``scipy.io.loadmat``) and v7.3 (HDF5, read with h5py).

Both decode to one tree of numeric arrays, lists (cell arrays, in MATLAB's
linear order) and dicts (structs, fields as ``"S.Tx"``), in MATLAB's own
index order (v7.3 arrays are transposed back); the traction frames are then
found in the tree as for ``.npz`` archives (:func:`tfminfer.io.arrays._frames_from_tree`),
3-D arrays holding frames along their last axis.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.io import loadmat
from scipy.io.matlab import mat_struct

from tfminfer.io._source import _guarded, _Options, _Source
from tfminfer.io.arrays import _frames_from_tree


def _load_mat(p: Path, opts: _Options) -> _Source:
    import h5py

    if _guarded(p, "read", lambda: h5py.is_hdf5(p)):
        tree = _guarded(p, "read the MATLAB v7.3 (HDF5) file", lambda: _read_mat73(p))
        fmt = "mat-v7.3"
    else:
        tree = _guarded(p, "read the MATLAB file", lambda: _read_mat5(p))
        fmt = "mat-v5"
    frames, info = _frames_from_tree(p, tree, opts.variables, frames_last=True)
    return _Source(path=p, format=fmt, frames=frames, files=[str(p)], info=info)


def _read_mat5(p: Path) -> dict:
    raw = loadmat(p, struct_as_record=False, squeeze_me=False)
    return {k: _decode_mat5(v) for k, v in raw.items() if not k.startswith("__")}


def _decode_mat5(v: Any) -> Any:
    """MATLAB v5 value -> numeric ndarray, list (cell array, MATLAB order) or dict (struct)."""
    if isinstance(v, mat_struct):
        return {f: _decode_mat5(getattr(v, f)) for f in v._fieldnames}
    if isinstance(v, np.ndarray) and v.dtype == object:
        items = [_decode_mat5(e) for e in v.ravel(order="F")]
        if v.size == 1 and isinstance(items[0], dict):
            return items[0]
        return items
    return v


def _read_mat73(p: Path) -> dict:
    import h5py

    with h5py.File(p, "r") as f:
        return {k: _decode_h5(f, f[k]) for k in f if not k.startswith("#")}


def _decode_h5(f: Any, node: Any) -> Any:
    """MATLAB v7.3 node -> as :func:`_decode_mat5`; undoes MATLAB's transposition."""
    import h5py

    if isinstance(node, h5py.Group):
        return {k: _decode_h5(f, node[k]) for k in node if not k.startswith("#")}
    cls = node.attrs.get("MATLAB_class", b"")
    cls = cls.decode() if isinstance(cls, bytes) else str(cls)
    if node.attrs.get("MATLAB_empty", 0):
        return np.zeros((0, 0))
    data = node[()]
    if node.dtype == h5py.ref_dtype or cls == "cell":
        # HDF5 row-major order of the stored (transposed) array = MATLAB linear order
        return [_decode_h5(f, f[ref]) for ref in np.ravel(data)]
    if cls == "char":
        return np.asarray(data).T  # kept as numbers; never matched as a traction
    return np.asarray(data).T
