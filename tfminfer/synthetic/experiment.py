"""A synthetic TFM experiment: what a microscope would give a user, plus the exact answer.

A named *case* (a small JSON file, see ``synthetic/README.md``) fixes an SPV
tissue, how long it moves before it is imaged, how many frames are taken and
how the experiment is degraded. :func:`make_experiment` simulates it and, for
every frame, produces

- the cell network (``spv.to_network``) and its shape-based ground truth
  (pressures, tensions, cell and tissue stresses; ``tfminfer.stress``);
- exact vertex tractions and exact gridded tractions on square elements of
  side ``element_size`` (``tfminfer.synthetic.tractions``), and the
  "observed" field after an optional Gaussian point spread (like TFM's blur) and
  Gaussian noise at a chosen signal-to-noise ratio;
- an exact label image (``tfminfer.raster``) and a membrane-stain image
  (``tfminfer.synthetic.images``) at ``px_per_diameter`` pixels per cell diameter.

:func:`write_experiment` writes it as files a user's pipeline reads: TIFF
images with calibration, the traction field as CSV and a TIFF pair, and the
ground truth as CSV tables with ``metadata.json``. Everything is in simulation
units (length ``sqrt(a0)``); the metadata says so.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import ndimage

from tfminfer import __version__, export, raster, spv
from tfminfer import stress as st
from tfminfer._atomic import atomic_write_json, atomic_write_text
from tfminfer._output_folder import replacing_folder
from tfminfer.errors import InputError
from tfminfer.io import write_calibrated_tiff, write_traction_csv, write_traction_tiff
from tfminfer.network import CellNetwork
from tfminfer.synthetic import images, tractions
from tfminfer.traction import TractionField
from tfminfer.units import SIMULATION

__all__ = [
    "Case",
    "Experiment",
    "Frame",
    "add_traction_noise",
    "case_names",
    "load_case",
    "make_experiment",
    "smooth_tractions",
    "truth_tables",
    "write_experiment",
]

#: ``metadata.json``'s ``format`` of a synthetic experiment folder.
FORMAT = "tfminfer-synthetic-experiment/1"


@dataclass(frozen=True)
class Case:
    """A synthetic experiment's recipe; lengths are in cell diameters unless noted.

    Attributes
    ----------
    name : str
    description : str
    n_cells : int
        Number of cells (at least ``spv.MIN_CELLS``).
    params : spv.Params
        SPV model parameters; their defaults and checks are those of ``spv.Params``.
    seed : int
        Seeds the tissue, the noise of the dynamics and of the images
        (``0 .. 2**64 - 1``).
    relax_steps : int
        Steps the tissue moves before the first frame.
    n_frames : int
        Frames imaged (1 for a snapshot).
    frame_every : int
        Steps between frames.
    element_size : float
        TFM element side [cell diameters], rounded so that a whole number of
        elements tiles the box (as a TFM grid over a periodic tissue would).
    px_per_diameter : float
        Image resolution [pixels per cell diameter], rounded so that a whole
        number of pixels spans the box.
    traction_snr : float or None
        Signal-to-noise ratio of the observed tractions (rms traction over
        noise standard deviation per component); None for no noise.
    traction_smoothing : float
        Standard deviation of the Gaussian point spread of the observed
        tractions [cell diameters] (TFM's blur, applied to the continuous
        traction before it is integrated over the elements:
        :func:`~tfminfer.synthetic.tractions.blurred_grid_tractions`); 0 for none.
    line_width, psf_sigma : float
        Membrane line width (FWHM) and PSF standard deviation [cell diameters].
    background, peak, read_noise : float
        Camera background, line peak intensity and read noise [counts].
    """

    name: str
    description: str = ""
    n_cells: int = 400
    params: spv.Params = field(default_factory=spv.Params)
    seed: int = 0
    relax_steps: int = 10_000
    n_frames: int = 1
    frame_every: int = 100
    element_size: float = 0.5
    px_per_diameter: float = 20.0
    traction_snr: float | None = None
    traction_smoothing: float = 0.0
    line_width: float = 0.06
    psf_sigma: float = 0.04
    background: float = 100.0
    peak: float = 1000.0
    read_noise: float = 5.0

    def __post_init__(self):
        if not isinstance(self.params, spv.Params):
            raise InputError(f"case {self.name!r}: params must be a tfminfer.spv.Params; got "
                             f"{type(self.params).__name__} (load_case builds one from a dict)")
        spv.check_n_cells(self.n_cells, f"case {self.name!r}: n_cells")
        spv.check_seed(self.seed, f"case {self.name!r}: seed")
        ints = {"relax_steps": 0, "n_frames": 1, "frame_every": 1}
        for name, low in ints.items():
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
                raise InputError(f"case {self.name!r}: {name} must be an integer >= {low}; "
                                 f"got {value!r}")
        positive = ("element_size", "px_per_diameter")
        nonneg = ("traction_smoothing", "line_width", "psf_sigma", "background", "peak",
                  "read_noise")
        for name in positive + nonneg:
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and np.isfinite(value) and (
                value > 0 if name in positive else value >= 0)
            if not ok:
                bound = "> 0" if name in positive else ">= 0"
                raise InputError(f"case {self.name!r}: {name} must be a number {bound}; "
                                 f"got {value!r}")
        if self.traction_snr is not None and not (
                isinstance(self.traction_snr, (int, float)) and self.traction_snr > 0):
            raise InputError(f"case {self.name!r}: traction_snr must be > 0 or null; got "
                             f"{self.traction_snr!r}")

    @property
    def box_side(self) -> float:
        return float(np.sqrt(self.n_cells * self.params.a0))

    @property
    def diameter(self) -> float:
        """Mean cell diameter ``sqrt(4 A / pi)`` [sqrt(a0)], A the mean cell area."""
        return float(np.sqrt(4.0 * self.box_side**2 / self.n_cells / np.pi))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["params"] = self.params.to_dict()
        return d


def _cases_dir():
    return resources.files("tfminfer.synthetic") / "cases"


def case_names() -> list[str]:
    """Names of the bundled cases (``tfminfer/synthetic/cases/*.json``)."""
    return sorted(p.name[:-5] for p in _cases_dir().iterdir() if p.name.endswith(".json"))


def load_case(name_or_path, **overrides) -> Case:
    """Load a bundled case by name or a case JSON file by path.

    Parameters
    ----------
    name_or_path : str or path
        ``"solid"``, ``"liquid"``, ``"ci"``, ... or a path to a JSON file with
        the fields of :class:`Case` (``params`` a dict of ``spv.Params``).
    **overrides
        Fields to replace, e.g. ``n_frames=5``.
    """
    path = Path(name_or_path)
    if path.suffix == ".json" and path.exists():
        text, source = path.read_text(), str(path)
    else:
        bundled = _cases_dir() / f"{name_or_path}.json"
        if not bundled.is_file():
            raise InputError(f"no synthetic case {str(name_or_path)!r}; bundled cases are "
                             f"{case_names()}, or pass the path of a case .json file")
        text, source = bundled.read_text(), f"bundled case {name_or_path}"
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{source}: not valid JSON ({exc})") from None
    if not isinstance(raw, dict):
        raise InputError(f"{source}: a case is a JSON object of its fields "
                         f"({sorted(f.name for f in fields(Case))}); got a "
                         f"{type(raw).__name__}")
    raw.update(overrides)
    known = {f.name for f in fields(Case)}
    unknown = set(raw) - known
    if unknown:
        raise InputError(f"{source}: unknown case fields {sorted(unknown)}; valid fields are "
                         f"{sorted(known)}")
    params = spv.Params.from_dict(raw.pop("params", {}), source=source)
    raw.setdefault("name", path.stem)
    return Case(params=params, **raw)


@dataclass(frozen=True, eq=False)
class Frame:
    """One imaged frame of a synthetic experiment and its ground truth."""

    step: int
    network: CellNetwork
    truth: st.ShapeStress
    tissue: st.TissueStress
    vertex_tractions: np.ndarray
    exact_field: TractionField
    field: TractionField
    labels: np.ndarray
    membrane: np.ndarray


@dataclass(frozen=True, eq=False)
class Experiment:
    """A synthetic experiment: the case, its pixel size and its frames."""

    case: Case
    pixel_size: float
    element_size: float
    frames: list


def add_traction_noise(field: TractionField, *, snr, rng) -> TractionField:
    """Add Gaussian noise of standard deviation ``rms(t) / snr`` to each component.

    ``rms(t)`` is the root mean square of the traction magnitude over valid
    elements divided by sqrt(2), so ``snr`` is signal over noise per component.
    """
    rng = np.random.default_rng(rng)
    if not snr > 0:
        raise InputError(f"snr must be > 0; got {snr!r}")
    valid = field.mask
    rms = np.sqrt(np.mean(field.tx[valid] ** 2 + field.ty[valid] ** 2) / 2.0)
    sigma = rms / snr
    noise = rng.normal(scale=sigma, size=(2, *field.shape))
    return _with_tractions(field, field.tx + noise[0], field.ty + noise[1],
                           {"noise_sigma": float(sigma), "snr": float(snr)})


def smooth_tractions(field: TractionField, *, sigma, periodic) -> TractionField:
    """Gaussian smoothing of the traction components, like FTTC regularisation.

    ``sigma`` is in the field's length unit; ``periodic`` wraps at the edges
    (an SPV box), otherwise the field is zero beyond its edges.
    """
    if not sigma >= 0:
        raise InputError(f"sigma must be >= 0; got {sigma!r}")
    if sigma == 0:
        return field
    s = sigma / field.element_size
    mode = "wrap" if periodic else "constant"
    # Smooth the force per element, not the traction, so that partial elements
    # keep their weight and (with wrap) the net force is unchanged.
    cover = field.coverage
    tx = ndimage.gaussian_filter(field.tx * cover, s, mode=mode) / cover
    ty = ndimage.gaussian_filter(field.ty * cover, s, mode=mode) / cover
    return _with_tractions(field, tx, ty, {"smoothing_sigma": float(sigma)})


def _with_tractions(field, tx, ty, note):
    meta = dict(field.metadata)
    meta["exact"] = False
    meta.update(note)
    return TractionField(x=field.x, y=field.y, tx=tx, ty=ty, element_size=field.element_size,
                         length_unit=field.length_unit, traction_unit=field.traction_unit,
                         mask=field.mask, metadata=meta, coverage=field.coverage)


def make_experiment(case: Case, *, progress=False) -> Experiment:
    """Simulate a case and build every frame's data and ground truth.

    Returns
    -------
    Experiment
    """
    p = case.params
    rng = np.random.default_rng([case.seed, 1])
    state = spv.init(case.n_cells, p, rng=[case.seed, 0])
    state = spv.run(state, p, case.relax_steps, progress=progress)
    d = case.diameter
    side = case.box_side
    # Whole numbers of pixels and of TFM elements tile the periodic box.
    pixel_size = side / max(1, round(side * case.px_per_diameter / d))
    h = side / max(1, round(side / (case.element_size * d)))
    frames = []
    for k in range(case.n_frames):
        if k:
            state = spv.run(state, p, case.frame_every, progress=False)
        net = spv.to_network(state)
        truth = st.shape_stress(net, ka=p.ka, kp=p.kp, a0=p.a0, p0=p.p0)
        exact = tractions.grid_tractions(net, truth.pressure, truth.edge_tension,
                                         element_size=h)
        observed = exact
        if case.traction_smoothing > 0:
            observed = tractions.blurred_grid_tractions(
                net, truth.pressure, truth.edge_tension, element_size=h,
                psf=case.traction_smoothing * d, oversample=16)
        if case.traction_snr is not None:
            observed = add_traction_noise(observed, snr=case.traction_snr, rng=rng)
        labels = raster.label_image(net, pixel_size=pixel_size)
        membrane = images.membrane_image(
            labels, pixel_size=pixel_size, rng=rng, line_width=case.line_width * d,
            psf_sigma=case.psf_sigma * d, background=case.background, peak=case.peak,
            read_noise=case.read_noise, periodic=True, network=net)
        frames.append(Frame(
            step=state.step, network=net, truth=truth,
            tissue=st.tissue_stress(net, truth.stress),
            vertex_tractions=tractions.vertex_tractions(net, truth.pressure,
                                                        truth.edge_tension),
            exact_field=exact, field=observed, labels=labels, membrane=membrane))
    return Experiment(case=case, pixel_size=pixel_size, element_size=h, frames=frames)


def truth_tables(frame: Frame, *, frame_index=0):
    """Ground truth of one frame as pandas DataFrames (``cells``, ``edges``, ``vertices``).

    Units are simulation units, named in the columns (``_sim``).
    """
    net, t = frame.network, frame.truth
    cells = pd.DataFrame({"frame": frame_index, "cell": np.arange(net.n_cells),
                          "label": np.arange(net.n_cells) + 1}
                         | export.cell_columns(net, t.pressure, t.stress, cell_tension=t.tension))
    edges = pd.DataFrame({"frame": frame_index} | export.edge_columns(net, t.edge_tension))
    vertices = pd.DataFrame({
        "frame": frame_index,
        "vertex": np.arange(net.n_vertices),
        "x_sim": net.vertices[:, 0],
        "y_sim": net.vertices[:, 1],
        "traction_x_sim": frame.vertex_tractions[:, 0],
        "traction_y_sim": frame.vertex_tractions[:, 1],
    })
    return {"cells": cells, "edges": edges, "vertices": vertices}


def write_experiment(exp: Experiment, out) -> dict:
    """Write a synthetic experiment to a folder; return the metadata written.

    Files: ``labels.tif`` and ``membrane.tif`` (one page per frame, ImageJ
    calibration in simulation units), ``traction_FFFF.csv`` and
    ``traction_FFFF_tx.tif`` / ``_ty.tif`` per frame (observed field; the exact
    one as ``traction_exact_FFFF.csv``), ``truth_cells.csv``,
    ``truth_edges.csv``, ``truth_vertices.csv``, ``truth_tissue.csv`` and
    ``metadata.json``. The folder is written whole into a fresh sibling and
    swapped in (an earlier synthetic experiment there is replaced; a folder
    of other files, results included, is refused).
    """
    with replacing_folder(out, format=FORMAT, what="synthetic experiment") as folder:
        return _write_files(exp, folder)


def _write_files(exp, out):
    frames = exp.frames
    for name, stack, what in (("labels", [f.labels for f in frames], "labels (0 = none)"),
                              ("membrane", [f.membrane for f in frames], "membrane stain")):
        stack = np.stack(stack).squeeze()
        write_calibrated_tiff(out / f"{name}.tif", stack, pixel_size=exp.pixel_size,
                              unit=SIMULATION.key,
                              metadata={"axes": "TYX" if stack.ndim == 3 else "YX",
                                        "Info": f"tfminfer synthetic case {exp.case.name}: {what}"})
    tables = {"cells": [], "edges": [], "vertices": []}
    tissue_rows = []
    for k, f in enumerate(frames):
        write_traction_csv(f.field, out / f"traction_{k:04d}.csv")
        write_traction_tiff(f.field, out / f"traction_{k:04d}.tif", paired=True)
        write_traction_csv(f.exact_field, out / f"traction_exact_{k:04d}.csv")
        for key, df in truth_tables(f, frame_index=k).items():
            tables[key].append(df)
        tissue_rows.append({"frame": k, "step": f.step, "time_sim": f.step * exp.case.params.dt}
                           | export.tissue_columns(SIMULATION, f.tissue))
    for key, parts in tables.items():
        atomic_write_text(out / f"truth_{key}.csv", pd.concat(parts).to_csv(index=False))
    atomic_write_text(out / "truth_tissue.csv", pd.DataFrame(tissue_rows).to_csv(index=False))
    meta = {
        "format": FORMAT,
        "tfminfer_version": __version__,
        "case": exp.case.to_dict(),
        "units": SIMULATION.metadata(),
        "pixel_size_sim": exp.pixel_size,
        "element_size_sim": exp.element_size,
        "box_sim": list(frames[0].network.box),
        "n_frames": len(frames),
        "steps": [f.step for f in frames],
        "image_convention": "x = (col + 0.5) * pixel_size, y = (row + 0.5) * pixel_size; "
                            "label = cell index + 1, 0 = none",
        "traction_sign": "force per area the tissue exerts on the substrate",
    }
    atomic_write_json(out / "metadata.json", meta)
    return meta
