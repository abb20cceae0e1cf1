"""Reading substrate displacement fields (PIV output) for traction force microscopy.

:func:`read_displacements` returns one :class:`~tfminfer.displacement.DisplacementField`
(a multi-frame file needs ``frame=``); :func:`read_displacement_series` returns every
frame. The loaders are those of the traction readers (:mod:`tfminfer.io.traction`),
reading the displacement components instead: text tables ``x y ux uy [|u|]`` (ImageJ
PIV, the ImageJ FTTC plugin's input), PIVlab ``.mat`` files (cell arrays of frames
``x``, ``y``, ``u_original``/``v_original``, ``u_filtered``/``v_filtered``),
``.npz``, ``.npy`` pairs (pyTFM's ``05u.npy``/``05v.npy``), TIFF pairs
(``*_ux.tif``/``*_uy.tif``) and two-channel TIFFs. This module resolves the units
once, in :func:`_build`: displacements are usually in pixels of the bead image, and
the result is in µm.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from tfminfer.displacement import DisplacementField
from tfminfer.errors import InputError
from tfminfer.io._source import _LENGTH_ALIASES, DISPLACEMENT, _frame_index, _Options, _Source
from tfminfer.io.traction import (
    _canonical_unit,
    _check_options,
    _components,
    _frame_grid,
    _frame_metadata,
    _load,
)

__all__ = ["DISPLACEMENT_UNITS", "DisplacementWarning", "read_displacement_series",
           "read_displacements"]

#: Units a file's displacements can be in: pixels, micrometres, simulation units.
DISPLACEMENT_UNITS: tuple[str, ...] = ("px", "um", "sim")
_ROLES = {"x": "x", "y": "y", "ux": "tx", "uy": "ty", "magnitude": "magnitude"}


class DisplacementWarning(UserWarning):
    """A displacement file read but suspicious (a magnitude column that disagrees with
    ``hypot(ux, uy)``)."""


def _options(*, format, units, pixel_size, coordinates, variables, grid_step, image_shape,
             variant) -> _Options:
    if variables is not None:
        if not isinstance(variables, Mapping):
            raise InputError(
                f"variables: expected a dict such as {{'ux': 'u_filtered', 'uy': "
                f"'v_filtered'}}, got {type(variables).__name__}."
            )
        bad = [k for k in variables if k not in _ROLES]
        if bad:
            raise InputError(
                f"variables: unknown keys {bad}; expected keys among {list(_ROLES)} mapping "
                "to names (or column numbers) in the file."
            )
        variables = {_ROLES[k]: v for k, v in variables.items()}
    if variant is not None and (not isinstance(variant, str) or not variant.strip()):
        raise InputError(
            f"variant: expected a name fragment such as 'filtered' or 'original', got "
            f"{variant!r}."
        )
    opts = _check_options(
        format=format, units=None, pixel_size=pixel_size, coordinates=coordinates, sign=1,
        variables=variables, grid_step=grid_step, image_shape=image_shape,
    )  # fmt: skip
    units = _canonical_unit(units, "units", _LENGTH_ALIASES, DISPLACEMENT_UNITS,
                            "the unit of the displacements in the file")
    return dataclasses.replace(opts, units=units, quantity=DISPLACEMENT, variant=variant)


def read_displacements(
    path: str | os.PathLike,
    *,
    frame: int | None = None,
    units: str | None = None,
    pixel_size: float | None = None,
    coordinates: str | None = None,
    grid_step: float | None = None,
    image_shape: tuple[int, int] | None = None,
    variables: Mapping[str, str | int] | None = None,
    variant: str | None = None,
    format: str = "auto",
) -> DisplacementField:
    """Read one frame of a substrate displacement field from a file or a folder.

    Parameters
    ----------
    path : str or path-like
        A file, or a folder of component pairs (``*u.npy``/``*v.npy``,
        ``*_ux.tif``/``*_uy.tif``). For a pair, either file may be given.
    frame : int, optional
        0-based frame of a multi-frame file (PIVlab cell arrays, 3-D arrays,
        multi-page TIFFs, folders of pairs); required when there are several.
    units : {"px", "um", "sim"}, optional
        Unit of the displacements in the file. PIVlab, pyTFM and ImageJ PIV write
        pixels of the bead image: pass ``units="px"`` with ``pixel_size``.
        Default: what the file declares (a table header such as ``ux_px`` or
        ``ux [um]``); a file that declares none is refused, since a displacement
        read in the wrong unit gives tractions wrong by the pixel size.
    pixel_size : float, optional
        Bead-image pixel size [µm/px]; converts pixel displacements and pixel
        coordinates (``x_um = x_px * pixel_size``).
    coordinates : {"px", "um", "sim"}, optional
        Unit of the file's coordinates (of ``grid_step`` for bare grids).
        Default: what the file declares, else the unit of the displacements.
    grid_step : float, optional
        For bare grids (``.npy`` pairs, ``.npz`` without x/y, uncalibrated TIFF):
        the distance between grid points in ``coordinates`` units.
    image_shape : (int, int), optional
        For bare grids, ``(H, W)`` of the bead image in pixels instead of
        ``grid_step``: the step is ``mean(H / ny, W / nx)``, pyTFM's rule.
    variables : dict, optional
        Names of the data in the file, keys among ``"ux"``, ``"uy"``, ``"x"``,
        ``"y"``, ``"magnitude"``: MATLAB variables, ``.npz`` keys, or table header
        names or 0-based column numbers. Default: detected (see Notes).
    variant : str, optional
        Which of several candidate arrays to read when a file holds more than one
        version of the field, by a fragment of its name: ``"filtered"`` or
        ``"original"`` for PIVlab's ``u_filtered``/``u_original`` (also
        ``"smoothed"``). Default: the filtered field when there is a choice
        (PIVlab's validated and interpolated vectors), else the only one.
    format : {"auto", "table", "npy", "npz", "mat", "tiff"}, optional
        ``"auto"`` (default) detects it from the extension, then the content.

    Returns
    -------
    DisplacementField
        In µm (``length_unit="um"``; ``"sim"`` for simulation units), NaN holes
        masked; ``metadata`` records the source, format, frame, the variables
        read, the units in the file and the pixel size used.

    Raises
    ------
    InputError
        Missing, unreadable or unrecognised file; the displacement unit unknown,
        or in pixels with no ``pixel_size``; a grid that is not regular; ux/uy
        of different shapes; no valid displacement; more than one frame and no
        ``frame``. The size limits of :func:`~tfminfer.io.read_traction` apply.

    Warns
    -----
    DisplacementWarning
        A table's magnitude column that disagrees with ``hypot(ux, uy)``.

    Notes
    -----
    Names detected (case and underscores ignored): ux from ``ux, u, dx,
    u_original, u_filtered, u_smoothed, displacement_x, disp_x``; uy from ``uy,
    v, dy, v_original, v_filtered, v_smoothed, displacement_y, disp_y``; x, y
    as for tractions. Component files: ``<stem>u``/``<stem>v``,
    ``<stem>ux``/``<stem>uy`` or ``<stem>dx``/``<stem>dy`` before the extension.
    Tables without a header have 4 or 5 columns ``x y ux uy [|u|]``.

    Examples
    --------
    An ImageJ PIV table (``x y ux uy`` in pixels of 0.5 µm):

    >>> import pathlib, tempfile
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "PIV1.txt"
    >>> _ = path.write_text("\\n".join(f"{x} {y} 2.0 0.0" for y in (8, 24) for x in (8, 24)))
    >>> u = read_displacements(path, units="px", pixel_size=0.5)
    >>> u.shape, u.element_size, float(u.ux[0, 0]), u.length_unit
    ((2, 2), 8.0, 1.0, 'um')

    PIVlab: ``read_displacements("PIVlab.mat", frame=0, units="px",
    pixel_size=0.646875)``; pyTFM: ``read_displacements("05u.npy", units="px",
    pixel_size=0.201, image_shape=(1984, 2026))``.
    """
    opts = _options(format=format, units=units, pixel_size=pixel_size,
                    coordinates=coordinates, variables=variables, grid_step=grid_step,
                    image_shape=image_shape, variant=variant)
    src = _load(path, opts)
    k = _frame_index(src, frame, "read_displacement_series")
    fld = _build(src, k, opts)
    _warn(src.notes)
    return fld


def read_displacement_series(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    units: str | None = None,
    pixel_size: float | None = None,
    coordinates: str | None = None,
    grid_step: float | None = None,
    image_shape: tuple[int, int] | None = None,
    variables: Mapping[str, str | int] | None = None,
    variant: str | None = None,
    format: str = "auto",
) -> list[DisplacementField]:
    """Read every frame of one multi-frame file, or of several files in order.

    Parameters
    ----------
    paths : path-like or sequence of path-like
        One path (all its frames, in file order) or a sequence of paths (their
        frames concatenated in the given order).
    units, pixel_size, coordinates, grid_step, image_shape, variables, variant, format
        As in :func:`read_displacements`, applied to every file.

    Returns
    -------
    list of DisplacementField
        One per frame; ``metadata["frame"]`` is the index within its file.
    """
    opts = _options(format=format, units=units, pixel_size=pixel_size,
                    coordinates=coordinates, variables=variables, grid_step=grid_step,
                    image_shape=image_shape, variant=variant)
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    elif not isinstance(paths, Sequence) or len(paths) == 0:
        raise InputError(f"paths: expected a path or a non-empty sequence of paths, got {paths!r}.")
    fields: list[DisplacementField] = []
    notes: list[str] = []
    for p in paths:
        src = _load(p, opts)
        fields.extend(_build(src, k, opts) for k in range(len(src.frames)))
        notes.extend(src.notes)
    _warn(notes)
    return fields


def _warn(notes: list[str]) -> None:
    for note in dict.fromkeys(notes):
        warnings.warn(note, DisplacementWarning, stacklevel=3)


def _resolve_units(src: _Source, opts: _Options) -> tuple[str, str]:
    """(displacement unit in file, coordinate unit in file)."""
    where = src.path
    if src.traction_unit is not None and src.traction_unit not in DISPLACEMENT_UNITS:
        raise InputError(
            f"{where}: the file declares tractions in {src.traction_unit!r}, not "
            "displacements; read it with read_traction()."
        )
    for given, declared, arg in ((opts.units, src.traction_unit, "units"),
                                 (opts.coordinates, src.length_unit, "coordinates")):
        if given is not None and declared is not None and given != declared:
            raise InputError(
                f"{where}: {arg}={given!r} contradicts the file, which declares {declared!r}; "
                f"drop {arg}= to use the file's unit, or fix the file."
            )
    d_unit = opts.units or src.traction_unit
    if d_unit is None:
        raise InputError(
            f"{where}: the unit of the displacements is unknown (the file does not say); pass "
            "units='px' with pixel_size=<µm per pixel of the bead image> for PIV output in "
            "pixels (PIVlab, pyTFM, ImageJ PIV), or units='um' if they are micrometres."
        )
    c_unit = opts.coordinates or src.length_unit or d_unit
    if "px" in (d_unit, c_unit) and opts.pixel_size is None:
        which = "displacements" if d_unit == "px" else "coordinates"
        raise InputError(
            f"{where}: the {which} are in pixels but no pixel_size was given; pass "
            "pixel_size=<µm per pixel of the bead image>."
        )
    if "px" not in (d_unit, c_unit) and opts.pixel_size is not None:
        raise InputError(
            f"{where}: pixel_size={opts.pixel_size!r} was given but neither the displacements "
            f"({d_unit!r}) nor the coordinates ({c_unit!r}) are in pixels; drop pixel_size, "
            "or pass units='px' / coordinates='px'."
        )
    if (c_unit == "sim") != (d_unit == "sim"):
        raise InputError(
            f"{where}: coordinates in {c_unit!r} with displacements in {d_unit!r}; simulation "
            "units must be used for both (coordinates='sim', units='sim') or for neither."
        )
    return d_unit, c_unit


def _build(src: _Source, k: int, opts: _Options) -> DisplacementField:
    fr = src.frames[k]
    where = src.path
    d_unit, c_unit = _resolve_units(src, opts)
    px = opts.pixel_size
    ux, uy, valid = _components(src, k, px if d_unit == "px" else 1.0, ("ux", "uy"),
                                "displacement", read="variables=, variant=")
    meta = _frame_metadata(src, k, {
        "quantity": "substrate displacement",
        "displacement_unit_in_file": d_unit,
        "coordinates_in_file": c_unit,
        "pixel_size_um": px if "px" in (d_unit, c_unit) else None,
    })
    if opts.variant is not None:
        meta["variant"] = opts.variant
    x, y, h = _frame_grid(src, fr, opts, c_unit, meta)
    c_scale = px if c_unit == "px" else 1.0
    try:
        return DisplacementField(
            x=np.asarray(x, dtype=float) * c_scale,
            y=np.asarray(y, dtype=float) * c_scale,
            ux=ux,
            uy=uy,
            element_size=h * c_scale,
            length_unit="sim" if d_unit == "sim" else "um",
            mask=valid,
            metadata=meta,
        )
    except InputError as err:
        raise InputError(f"{where}: {err}") from err

