"""MATLAB files, v5 (``scipy.io.loadmat``) and v7.3 (HDF5, read with h5py).

Both decode to one tree of numeric arrays, lists (cell arrays, in MATLAB's
linear order) and dicts (structs, fields as ``"S.Tx"``), in MATLAB's own
index order (v7.3 arrays are transposed back); the traction frames are then
found in the tree as for ``.npz`` archives (:func:`tfminfer.io.arrays._frames_from_tree`),
3-D arrays holding frames along their last axis. The same tree gives
displacements (PIVlab's ``x``, ``y``, ``u_original``/``u_filtered`` cell arrays).

Numeric variables are only declared in the tree (:class:`~tfminfer.io.arrays._LazyArray`)
and read once chosen, after their declared sizes are checked against
:data:`~tfminfer.io._source.MAX_ARRAY_BYTES` and
:data:`~tfminfer.io._source.MAX_FILE_BYTES`, so unused variables cost nothing.
A v7.3 file must hold its data itself: external links, external raw storage and
virtual datasets (which read other files, or any readable file, possibly a
FIFO that blocks forever) are refused, as are link and reference cycles.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.io import loadmat, whosmat
from scipy.io.matlab import mat_struct

from tfminfer.errors import InputError
from tfminfer.io._source import _check_declared, _guarded, _Options, _Source
from tfminfer.io.arrays import _frames_from_tree, _LazyArray, _Opaque

# Objects (groups, datasets, cell elements) decoded from one v7.3 file, and how deep they
# may nest: a few bytes of references can otherwise describe an exponential tree.
_MAX_NODES = 10**6
_MAX_DEPTH = 64

_MAT5_DTYPES = {
    "double": "f8", "single": "f4", "logical": "u1",
    "int8": "i1", "uint8": "u1", "int16": "i2", "uint16": "u2",
    "int32": "i4", "uint32": "u4", "int64": "i8", "uint64": "u8",
}  # fmt: skip
_MAT5_CONTAINERS = ("struct", "cell", "object")


def _load_mat(p: Path, opts: _Options) -> _Source:
    import h5py

    if _guarded(p, "read", lambda: h5py.is_hdf5(p)):
        with _guarded(p, "read the MATLAB v7.3 (HDF5) file", lambda: h5py.File(p, "r")) as f:
            tree = _guarded(p, "read the MATLAB v7.3 (HDF5) file", lambda: _Mat73(p, f).tree())
            frames, info = _guarded(
                p, "read the MATLAB v7.3 (HDF5) file",
                lambda: _frames_from_tree(p, tree, opts.variables, frames_last=True,
                                         quantity=opts.quantity, variant=opts.variant),
            )  # fmt: skip
        fmt = "mat-v7.3"
    else:
        tree = _guarded(p, "read the MATLAB file", lambda: _read_mat5(p))
        frames, info = _guarded(
            p, "read the MATLAB file",
            lambda: _frames_from_tree(p, tree, opts.variables, frames_last=True,
                                         quantity=opts.quantity, variant=opts.variant),
        )  # fmt: skip
        fmt = "mat-v5"
    return _Source(path=p, format=fmt, frames=frames, files=[str(p)], info=info)


def _read_mat5(p: Path) -> dict:
    """Top-level numeric variables declared (read on use); structs and cells decoded."""
    tree: dict[str, Any] = {}
    containers = []
    for name, shape, cls in whosmat(p):
        if name.startswith("__"):
            continue
        if cls in _MAT5_DTYPES:
            tree[name] = _LazyArray(tuple(shape), np.dtype(_MAT5_DTYPES[cls]),
                                    lambda name=name: _read_mat5_variable(p, name))
        elif cls in _MAT5_CONTAINERS:
            containers.append(name)
        else:
            tree[name] = _Opaque(f"MATLAB {cls}", tuple(shape))
    if containers:
        raw = loadmat(p, struct_as_record=False, squeeze_me=False, variable_names=containers)
        tree.update({k: _decode_mat5(raw[k]) for k in containers if k in raw})
    return tree


def _read_mat5_variable(p: Path, name: str) -> np.ndarray:
    return np.asarray(loadmat(p, squeeze_me=False, variable_names=[name])[name])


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


class _Mat73:
    """Decodes the structure of an open v7.3 file, reading only cell arrays' references."""

    def __init__(self, p: Path, f: Any):
        self.p, self.f, self.nodes = p, f, 0
        self.decoded: dict[Any, tuple[Any, int]] = {}

    def tree(self) -> dict:
        return self._group(self.f, "", ())

    def _group(self, g: Any, prefix: str, ancestors: tuple) -> dict:
        import h5py

        ancestors = (*ancestors, g.id)
        out = {}
        for k in g:
            if k.startswith("#"):
                continue
            name = f"{prefix}{k}"
            link = g.get(k, getlink=True)
            if isinstance(link, h5py.ExternalLink):
                raise InputError(
                    f"{self.p}: variable {name!r} is an external link to "
                    f"{link.filename}:{link.path}; tfminfer reads only data stored in the file "
                    "itself. Save the data into the file (MATLAB: load it, then save -v7.3)."
                )
            out[k] = self._node(g[k], name, ancestors)
        return out

    def _node(self, obj: Any, name: str, ancestors: tuple) -> Any:
        import h5py

        if obj.id in ancestors:
            raise InputError(
                f"{self.p}: variable {name!r} leads back to {obj.name!r}, which contains it (a "
                "cycle of soft links, hard links or object references); the file is corrupt "
                "or hostile. Save the data again from MATLAB."
            )
        # An object met again (a shared reference, no cycle) is decoded once but counts as
        # often as it appears, so that a chain of doubly-referenced cells stays bounded.
        if obj.id in self.decoded:
            value, count = self.decoded[obj.id]
            self._count(count, name, len(ancestors))
            return value
        start = self.nodes
        self._count(1, name, len(ancestors))
        if isinstance(obj, h5py.Group):
            value = self._group(obj, f"{name}.", ancestors)
        elif isinstance(obj, h5py.Dataset):
            value = self._dataset(obj, name, ancestors)
        else:
            value = _Opaque(f"HDF5 {type(obj).__name__}", None)
        self.decoded[obj.id] = (value, self.nodes - start)
        return value

    def _count(self, n: int, name: str, depth: int) -> None:
        self.nodes += n
        if self.nodes > _MAX_NODES or depth > _MAX_DEPTH:
            raise InputError(
                f"{self.p}: variable {name!r}: the file holds more than {_MAX_NODES} objects or "
                f"nests them deeper than {_MAX_DEPTH} levels; it is corrupt or hostile."
            )

    def _dataset(self, ds: Any, name: str, ancestors: tuple) -> Any:
        import h5py

        if ds.is_virtual or ds.external:
            what = "a virtual dataset" if ds.is_virtual else (
                f"stored in the external file(s) {[e[0] for e in ds.external]}")
            raise InputError(
                f"{self.p}: variable {name!r} is {what}: its data are read from other files. "
                "tfminfer reads only data stored in the file itself; save the data into the "
                "file (MATLAB: load it, then save -v7.3)."
            )
        if ds.shape is None:
            return _Opaque("HDF5 null dataspace", None)
        if ds.attrs.get("MATLAB_empty", 0):
            return np.zeros((0, 0))
        shape = ds.shape[::-1]  # MATLAB order
        if h5py.check_ref_dtype(ds.dtype) is h5py.Reference:
            _check_declared(self.p, f"cell array {name!r}", ds.shape, ds.dtype.itemsize)
            if ds.size > _MAX_NODES - self.nodes:
                raise InputError(
                    f"{self.p}: cell array {name!r} declares {ds.size} elements, more than the "
                    f"{_MAX_NODES} objects tfminfer decodes from one file; it is corrupt or "
                    "hostile."
                )
            refs = np.ravel(ds[()])  # row-major order of the transposed array = MATLAB order
            inner = (*ancestors, ds.id)
            return [
                self._node(self._deref(r, name, k), f"{name}{{{k + 1}}}", inner)
                for k, r in enumerate(refs)
            ]
        if ds.dtype.kind in "biuf":  # char arrays (uint16) too: numbers, like v5 files
            return _LazyArray(shape, ds.dtype, lambda: np.asarray(ds[()]).T)
        if h5py.check_string_dtype(ds.dtype) is not None:
            return _Opaque("string", shape)
        return _Opaque(f"HDF5 {ds.dtype}", shape)

    def _deref(self, ref: Any, name: str, k: int) -> Any:
        if not ref:
            raise InputError(f"{self.p}: element {k + 1} of cell array {name!r} is a null "
                             "reference; the file is corrupt.")
        return self.f[ref]
