"""Movies: frames analysed in parallel, each recorded as it finishes, a killed run resumed.

:func:`run_movie` is what :func:`tfminfer.pipeline.run` does with an
:class:`~tfminfer.pipeline.Experiment`:

1. A work folder ``.NAME.run`` beside the output folder ``NAME`` records the run
   (``run.json``: the options, the inputs' sizes and modification times, the frames)
   and one file per finished frame (``frame_00007.npz``, written atomically: it is
   there whole or not at all). The same command after a kill finds it and analyses
   only the frames that are not there; a command with other options or inputs is
   refused, saying what differs (``restart=True`` starts over).
2. The frames run on local worker processes or a Dask cluster
   (:func:`tfminfer.workers.run_tasks`), each worker reading its own frame from the
   files (:mod:`tfminfer.frames`), so memory does not grow with the number of frames.
   The point-spread width, when ``psf="auto"``, is estimated on the first frame (and
   recorded, so a resumed run uses the same) by one worker while the others extract
   the next frames; those frames, and the first, are then inferred from the
   extractions made (:class:`_Schedule`).
3. The outputs are written from the frame records into a fresh folder swapped in at the
   end (:func:`tfminfer.pipeline.write_records_folder`); then the work folder is
   removed. With workers, the files made frame by frame (tables, label and map stacks)
   are written while the frames run, each taking the records in frame order as they
   come; the rest after the last frame. On one worker everything is written after the
   frames, which run in this process.

Every frame's analysis is deterministic and independent of the others (cells are
tracked afterwards, from the recorded labels), so the outputs are byte for byte the
same whatever the number of workers, and after any number of kills and resumes.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import pickle
import re
import shutil
import warnings
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from tfminfer._atomic import atomic_write_bytes, atomic_write_json
from tfminfer.errors import InputError
from tfminfer.network import CellNetwork
from tfminfer.point_spread import PsfEstimate
from tfminfer.traction import TractionField
from tfminfer.units import Units, units_of
from tfminfer.workers import LATER, connect, run_tasks

__all__ = ["RUN_FORMAT", "frame_record", "open_record", "record_field", "record_network",
           "record_stress_map", "record_table", "record_units", "run_movie"]

#: ``run.json``'s ``format``: the work folder of a run that can be resumed.
RUN_FORMAT = "tfminfer-run/1"
_RECORD = "frame_{:05d}.npz"
# The arrays of a continuum StressMap kept in a record.
CONTINUUM_MAPS = ("sxx", "syy", "sxy", "sn", "ss", "sxx_std", "syy_std", "sxy_std", "sn_std",
                  "ss_std", "fitted_tx", "fitted_ty")
_TABLES = ("cells", "edges")


# ----------------------------------------------------------------------- records
def frame_record(res, *, input_labels, tissue, summary, cell_columns=None) -> dict:
    """One analysed frame as plain arrays (an ``.npz`` without pickles).

    Parameters
    ----------
    res : tfminfer.pipeline.FrameResult
    input_labels : (Y, X) ndarray of int
        The frame's labels as read or segmented (cells are tracked on them).
    tissue, summary : dict
        The frame's row of ``tissue.csv`` and its summary in ``metadata.json``.
    cell_columns : dict of str -> (C,) ndarray, optional
        More columns of ``cells.csv`` (the continuum stress averaged over each cell).

    Returns
    -------
    dict of str -> ndarray
    """
    from tfminfer import export
    from tfminfer.stress import stress_components

    inf, net = res.inference, res.network
    rec = {"frame": np.int64(res.frame), "input_labels": np.asarray(input_labels),
           "labels": np.asarray(res.extraction.labels), "cell_ids": net.cell_ids,
           "units": np.str_(inf.units.key),
           # shape-only inference: the same lengths, forces on a relative scale
           "relative_units": np.bool_(inf.units != units_of(inf.units.key))}
    cells = export.cell_table(inf, frame=res.frame)
    cells["misshapen"] = res.extraction.misshapen
    for name, values in (cell_columns or {}).items():
        cells[name] = values
    for name, table in (("cells", cells), ("edges", export.edge_table(inf, frame=res.frame))):
        rec[f"{name}/columns"] = np.str_(json.dumps(list(table.columns)))
        for i, col in enumerate(table.columns):
            rec[f"{name}/{i}"] = table[col].to_numpy()
    rec["tissue"] = np.str_(json.dumps(_plain(tissue)))
    rec["summary"] = np.str_(json.dumps(_plain(summary)))
    normal, _, shear = stress_components(inf.cell_stress)
    tension = inf.cell_tension if inf.cell_tension is not None else np.full(net.n_cells, np.nan)
    for name, v in (("pressure", inf.pressure), ("tension", tension), ("sigma_n", normal),
                    ("sigma_s", shear)):
        rec[f"map/{name}"] = np.asarray(v, dtype=float)
    rec["cell_stress"] = np.asarray(inf.cell_stress)
    flagged = getattr(inf, "uncertain", np.zeros(net.n_cells, bool))
    rec["flagged"] = np.asarray(flagged | getattr(inf, "prior_dominated", False), dtype=bool)
    rec.update(_dataclass_arrays(net, "network"))
    if res.field is not None:
        rec.update(_dataclass_arrays(res.field, "field"))
    if res.continuum is not None:
        rec.update(_stress_map_arrays(res.continuum))
    return rec


def _stress_map_arrays(m):
    out = {f"continuum/{name}": getattr(m, name) for name in CONTINUUM_MAPS
           if getattr(m, name) is not None}
    out["continuum/tissue"] = m.tissue
    out["continuum/grid"] = np.str_(json.dumps({"origin": list(m.grid.origin),
                                                "spacing": m.grid.spacing,
                                                "shape": list(m.grid.shape)}))
    out["continuum/length_unit"] = np.str_(m.length_unit)
    out["continuum/metadata"] = np.str_(json.dumps(_plain(m.metadata)))
    return out


def record_stress_map(rec):
    """The continuum :class:`~tfminfer.continuum.StressMap` of a frame record, or None."""
    from tfminfer.continuum import StressMap
    from tfminfer.grid import Grid

    if "continuum/sxx" not in rec:
        return None
    grid = json.loads(str(rec["continuum/grid"]))
    maps = {f.name: (rec[f"continuum/{f.name}"] if f"continuum/{f.name}" in rec else None)
            for f in dataclasses.fields(StressMap) if f.name in CONTINUUM_MAPS}
    return StressMap(**maps, grid=Grid(tuple(grid["origin"]), grid["spacing"],
                                       tuple(grid["shape"])),
                     length_unit=str(rec["continuum/length_unit"]),
                     tissue=rec["continuum/tissue"],
                     metadata=json.loads(str(rec["continuum/metadata"])))


def _plain(obj):
    """JSON-ready copy: numpy scalars as Python numbers."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _dataclass_arrays(obj, prefix):
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if v is None:
            continue
        if isinstance(v, (dict, tuple, str)):
            out[f"{prefix}/{f.name}"] = np.str_(json.dumps(_plain(v)))
        else:
            out[f"{prefix}/{f.name}"] = np.asarray(v)
    return out


def _restored(cls, rec, prefix):
    kwargs = {}
    for f in dataclasses.fields(cls):
        key = f"{prefix}/{f.name}"
        if key not in rec:
            continue
        v = rec[key]
        kwargs[f.name] = json.loads(str(v)) if v.dtype.kind == "U" else (
            v.item() if v.ndim == 0 else v)
    if "box" in kwargs and kwargs["box"] is not None:
        kwargs["box"] = tuple(kwargs["box"])
    return cls(**kwargs)


def record_table(rec, name) -> pd.DataFrame:
    """The ``cells`` or ``edges`` table of a frame record."""
    columns = json.loads(str(rec[f"{name}/columns"]))
    return pd.DataFrame({col: rec[f"{name}/{i}"] for i, col in enumerate(columns)})


def record_units(rec) -> Units:
    """The unit system of a frame record's results."""
    units = units_of(str(rec["units"]))
    return units.relative() if bool(rec["relative_units"]) else units


def record_network(rec) -> CellNetwork:
    return _restored(CellNetwork, rec, "network")


def record_field(rec) -> TractionField | None:
    return _restored(TractionField, rec, "field") if "field/tx" in rec else None


# ---------------------------------------------------------------------- the run
def _analyse_task(task, bar=None):
    """Worker: one step of one frame, as ``task = (step, experiment, k, options, extracted)``.

    - ``"frame"``: the frame analysed; returns its record as the bytes of its compressed
      ``.npz``. ``extracted``, when given, is the frame's extraction made already by an
      ``"extract"`` or ``"scan"`` step, so only its inference is left. The worker
      compresses the record: it travels a tenth of its size (4 MB for a 2048² frame),
      and the caller, which receives every frame, only writes it.
    - ``"extract"``: the frame's extraction (the part that does not depend on the point
      spread), pickled and compressed (27 MB for a 2048² frame with its two label
      images, 2 MB so).
    - ``"scan"``: the extraction and the point-spread estimate made on it.

    Returns ``(result, estimate or None, warnings)``; the warnings it raised are
    re-issued by the caller. ``bar`` (in this process) shows the frame's stages.
    """
    from tfminfer.pipeline import _analyse_one, _estimate_psf_of_extracted, _extracted_frame

    step, experiment, k, options, extracted = task
    estimate = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if step == "frame":
            if extracted is not None:
                extracted = pickle.loads(zlib.decompress(extracted))
            record, _ = _analyse_one(experiment, k, options, estimate_psf=False, bar=bar,
                                     extracted=extracted)
            buf = io.BytesIO()
            np.savez_compressed(buf, **record)
            result = buf.getvalue()
        else:
            extracted = _extracted_frame(experiment, k, options, bar=bar,
                                         n=len(experiment.labels))
            if step == "scan":
                estimate = _estimate_psf_of_extracted(experiment, k, options, extracted,
                                                      bar=bar)
            result = zlib.compress(pickle.dumps(extracted, protocol=pickle.HIGHEST_PROTOCOL), 1)
    return result, estimate, [(str(w.message), w.category) for w in caught]


_STEPS = {"frame": 2, "extract": 1, "scan": 2}  # progress-bar steps of each (see run_movie)


def _describe(experiment, options, n_frames):
    inputs = []
    for p in experiment.inputs:
        st = Path(p).stat()
        inputs.append({"path": str(Path(p).resolve()), "size": st.st_size,
                       "mtime_ns": st.st_mtime_ns})
    return json.loads(json.dumps(_plain({
        "format": RUN_FORMAT, "parameters": options.parameters(), "inputs": inputs,
        "frames": n_frames, "missing_frames": list(experiment.missing)})))


def _work_folder(out: Path, description: dict, *, restart: bool) -> Path:
    work = out.parent / f".{out.name}.run"
    record = work / "run.json"
    if work.exists() and restart:
        shutil.rmtree(work)
    if work.exists():
        try:
            old = json.loads(record.read_text())
        except (OSError, ValueError):
            old = None
        if not isinstance(old, dict) or old.get("format") != RUN_FORMAT:
            raise InputError(f"{work} is not the work folder of a tfminfer run (no readable "
                             f"{record.name}); remove it, or pass restart=True (--restart)")
        if old != description and not any(work.glob("frame_*.npz")):
            atomic_write_json(record, description)  # nothing finished: nothing to resume
        elif old != description:
            raise InputError(f"{work} holds a run with other settings "
                             f"({_differences(old, description)}); rerun with the same "
                             "inputs and options to resume it, or pass restart=True "
                             "(--restart) to start over")
        return work
    try:
        work.mkdir(parents=True, mode=0o777)
        atomic_write_json(record, description)
    except OSError as err:
        raise InputError(f"{out}: cannot write there ({err.strerror or err}); choose a folder "
                         "in a place you can write to") from None
    return work


def _differences(old, new, prefix=""):
    said = []
    for key in sorted(set(old) | set(new), key=str):
        a, b = old.get(key), new.get(key)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            said.append(_differences(a, b, f"{prefix}{key}."))
        else:
            said.append(f"{prefix}{key}: {a!r} then, {b!r} now")
    return "; ".join(said)


def run_movie(experiment, out, *, options, workers=1, scheduler=None, restart=False,
              progress=False):
    """Analyse every frame of ``experiment`` (in parallel, resumably) and write the outputs.

    Parameters
    ----------
    experiment : tfminfer.pipeline.Experiment
    out : path
        The output folder (as :func:`tfminfer.pipeline.write_results`); the work folder
        ``.NAME.run`` beside it holds the finished frames until the end.
    options : tfminfer.pipeline.Options
    workers : int
        Local worker processes (1: this process).
    scheduler : str or distributed.Client, optional
        Run the frames on a Dask cluster (``tcp://host:8786``) instead; its workers must
        read the input files at the same paths.
    restart : bool
        Discard the finished frames of an earlier run of the same output.
    progress : bool
        Show progress bars.

    Returns
    -------
    tfminfer.pipeline.RunReport
    """
    from tfminfer.pipeline import write_records_folder

    out = Path(out)
    n = len(experiment.labels)
    client, owned = connect(scheduler) if scheduler is not None else (None, False)
    work = None
    try:
        work = _work_folder(out, _describe(experiment, options, n), restart=restart)
        _remove_abandoned_outputs(out)
        frames = [k for k in range(n) if k not in experiment.missing]
        if not frames:
            raise InputError("no frame has a traction field: nothing to analyse")
        # Two steps a frame (extract, infer) and the point-spread scan; a frame analysed
        # in this process shows its stages, one in a worker its steps when they are done.
        psf_scan = options.psf == "auto" and experiment.fields[frames[0]] is not None
        bar = tqdm(total=2 * len(frames) + psf_scan, disable=not progress, unit="step")
        estimate = _saved_estimate(work) if psf_scan else None
        todo = [k for k in frames if not (work / _RECORD.format(k)).exists()]
        bar.update(2 * (len(frames) - len(todo)) + (psf_scan and estimate is not None))
        schedule = _Schedule(experiment, work, frames[0], todo, options, estimate, psf_scan)
        workers = min(workers, max(1, len(todo)))
        records = [work / _RECORD.format(k) for k in frames]
        produce = None
        if client is None and workers == 1:
            for task in schedule.tasks():
                schedule.finished(task, *_analyse_task(task, bar=bar))
            bar.close()
        else:
            position = {k: i for i, k in enumerate(frames)}

            def produce(arrived):
                # Here this process only collects the frames: the outputs are written
                # from the records meanwhile, in threads (write_records_folder).
                bar.set_description(
                    f"frames on {'the cluster' if client else f'{workers} workers'}")
                sent = []
                for i, result in run_tasks(_analyse_task, schedule.tasks(sent),
                                           workers=workers, client=client):
                    task = sent[i]
                    schedule.finished(task, *result)
                    bar.update(schedule.steps(task))
                    if task[0] == "frame":
                        arrived(position[task[2]])
                bar.close()

        report = write_records_folder(records, out, experiment=experiment, options=options,
                                      psf=lambda: schedule.estimate, workers=workers,
                                      progress=progress, produce=produce)
    except BaseException:
        if work is not None and not any(work.glob("frame_*.npz")):
            shutil.rmtree(work, ignore_errors=True)  # nothing to resume
        raise
    finally:
        if owned:
            client.close()
    shutil.rmtree(work, ignore_errors=True)
    return report


def _remove_abandoned_outputs(out):
    """Remove the half-written output folders of killed runs of ``out``.

    The outputs are written into ``.NAME.PID.HEX.partial`` beside ``out`` while the frames
    are analysed (:func:`tfminfer._output_folder.replacing_folder`); a run killed with
    SIGKILL leaves its folder, as large as the outputs, behind. Those of processes that
    are gone are removed; those of a live process (another run of ``out``) are kept.
    """
    pattern = re.compile(rf"\.{re.escape(out.name)}\.(\d+)\.[0-9a-f]{{8}}\.partial")
    for path in out.parent.iterdir():
        found = pattern.fullmatch(path.name)
        if found and path.is_dir() and not _alive(int(found.group(1))):
            shutil.rmtree(path, ignore_errors=True)


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process (PermissionError), or no such call
        return True
    return True


def _one_frame(experiment, k):
    """The experiment as a worker analysing frame ``k`` needs it: its own traction source
    only (a multi-frame file's fields are all in memory)."""
    fields = experiment.fields
    if hasattr(fields, "only"):
        return dataclasses.replace(experiment, fields=fields.only(k))
    return experiment


class _Schedule:
    """The steps of a run's frames, in the order they can go.

    With ``psf="auto"`` the point-spread width is estimated on the first frame before
    any frame can be inferred: the scan is a step of its own, and while it runs the
    other workers extract the next frames (which does not need the width), so that no
    core waits for it. Then the frames extracted are inferred, first frame first, and
    the rest analysed whole. Which worker runs a step, and when, changes no result.
    """

    def __init__(self, experiment, work, first, todo, options, estimate, psf_scan):
        self.experiment, self.work, self.first = experiment, work, first
        self.todo, self.options, self.estimate = list(todo), options, estimate
        self.scan = psf_scan and estimate is None
        self.extracted = {}  # frame -> its compressed extraction, until it is inferred

    def _task(self, step, k, extracted=None):
        options = self.options
        if step == "frame" and self.estimate is not None:
            options = dataclasses.replace(options, psf=self.estimate.psf)
        return step, _one_frame(self.experiment, k), k, options, extracted

    def tasks(self, sent=None):
        """The steps, each appended to ``sent`` as it is given (see
        :func:`tfminfer.workers.run_tasks`: :data:`~tfminfer.workers.LATER` while every
        step left waits for the estimate or an extraction)."""
        sent = [] if sent is None else sent
        following = iter(self.todo)
        if self.scan:
            sent.append(self._task("scan", self.first))
            yield sent[-1]
            if self.todo and self.todo[0] == self.first:
                next(following)  # inferred from the scan's extraction
            waiting = []
            while self.estimate is None:
                k = next(following, None) if len(waiting) < _PRE_EXTRACTED else None
                if k is None:
                    yield LATER
                    continue
                waiting.append(k)
                sent.append(self._task("extract", k))
                yield sent[-1]
            # The frames extracted (or being extracted) first, as their extractions come;
            # whole frames while none has come.
            pending = ([self.first] if self.first in self.todo else []) + waiting
            while pending:
                ready = next((k for k in pending if k in self.extracted), None)
                if ready is not None:
                    pending.remove(ready)
                    sent.append(self._task("frame", ready, self.extracted.pop(ready)))
                    yield sent[-1]
                    continue
                k = next(following, None)
                if k is None:
                    yield LATER
                    continue
                sent.append(self._task("frame", k))
                yield sent[-1]
        for k in following:
            sent.append(self._task("frame", k))
            yield sent[-1]

    def steps(self, task):
        """Progress-bar steps a finished task stands for (see :data:`_STEPS`)."""
        step, _, k, _, extracted = task
        if step == "scan" and k not in self.todo:
            return 1  # its frame's two steps were counted as done
        return _STEPS[step] - (extracted is not None)

    def finished(self, task, result, estimate, caught):
        """Keep a step's result: a frame's record in the work folder, an extraction until
        its frame is inferred, the estimate in ``psf.json``."""
        step, _, k, _, _ = task
        for message, category in caught:  # say which frame a warning is about
            warnings.warn(f"frame {k}: {message}", category, stacklevel=3)
        if step == "frame":
            atomic_write_bytes(self.work / _RECORD.format(k), result)
            return
        if k in self.todo:  # (a resumed run may scan a frame finished already)
            self.extracted[k] = result
        if step == "scan":
            atomic_write_json(self.work / "psf.json", {
                "psf_um": estimate.psf, "weight": estimate.weight,
                "at_bound": estimate.at_bound, "scan": estimate.table.to_dict(orient="list")})
            # As recorded, so that a resumed run uses the same numbers (JSON round-trips
            # floats).
            self.estimate = _saved_estimate(self.work)


#: Most frames extracted ahead while the point-spread width is estimated: the scan takes
#: about two extractions (a 2048² frame: 6.8 s to extract, 9.9 s to scan). Their
#: compressed extractions wait in this process (2 MB each at 2048²).
_PRE_EXTRACTED = 8


def _saved_estimate(work):
    """The point-spread estimate recorded in the work folder, or None."""
    try:
        d = json.loads((work / "psf.json").read_text())
    except FileNotFoundError:
        return None
    return PsfEstimate(psf=d["psf_um"], weight=d["weight"], at_bound=d["at_bound"],
                       table=pd.DataFrame(d["scan"]))


def open_record(source):
    """A frame record from its ``.npz`` file (read lazily, no pickles) or as it is."""
    if isinstance(source, (str, os.PathLike)):
        return np.load(source, allow_pickle=False)
    return source
