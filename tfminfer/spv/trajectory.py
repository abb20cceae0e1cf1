"""Long SPV runs on disk: frames, checkpoints and resume.

A trajectory is a folder:

- ``run.json``: parameters, box, number of cells, noise seed (``seed``, the
  key of the noise stream) and the seed the initial state was made from
  (``init_seed``, e.g. ``--seed``; null when not given), save interval, the
  target number of steps, tfminfer version and units;
- ``checkpoint.npz``: the complete state at the last save (positions,
  displacements, polarities, step, seed and the triangulation), enough to
  continue bit for bit, and the manifest of the saved frames: ``n_chunks``
  (how many chunk files hold frames), ``tail_steps`` (the steps of the frames
  since the last chunk) and ``tail_in_file``; while a run is going (or after
  it was killed) these frames are stored in the checkpoint itself
  (``tail_positions``, ...);
- ``frames_NNNNNN.npz``: complete chunks of saved frames, written once;
- ``frames_tail.npz``: the frames since the last complete chunk, written when
  a run ends (``tail_in_file``).

Frames are saved every ``save_every`` steps from the first and at the last
step. Each holds ``step``, ``positions (N, 2)`` (wrapped), ``displacements
(N, 2)`` (unwrapped, since ``init``), ``theta (N,)``, ``areas (N,)`` and
``perimeters (N,)``.

Every file is written atomically (temporary file, then rename), a chunk before
the checkpoint, and only the frames the checkpoint names count: writing the
checkpoint commits a save, in one file (one fsync) unless a chunk is complete.
A run killed at any point therefore reads back and resumes as if it had
stopped at its last checkpoint: a chunk written after it is ignored, and the
next save replaces it. Chunked ``.npz`` was chosen over HDF5 because a process
killed while writing HDF5 can leave the whole file unreadable, while a rename
is all-or-nothing. Chunks are kept small (``_CHUNK_BYTES``) because the frames
since the last chunk are rewritten at every save.
"""

from __future__ import annotations

import contextlib
import json
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tfminfer import __version__
from tfminfer._atomic import atomic_savez, atomic_write_json, remove_temporaries
from tfminfer.errors import InputError
from tfminfer.spv.dynamics import State, geometry, run
from tfminfer.spv.params import Params, check_seed
from tfminfer.spv.tessellation import Triangulation

__all__ = ["Trajectory", "read_trajectory", "resume", "simulate"]

FORMAT = "tfminfer-spv-trajectory/2"
_FRAME_KEYS = ("positions", "displacements", "theta", "areas", "perimeters")
# The frames since the last chunk are rewritten (in the checkpoint) at every save, so the
# chunk size bounds the bytes of a save: at 256 KiB (11 frames of 400 cells) a save costs
# little more than creating, fsyncing and renaming one file (2-3 ms measured).
_CHUNK_BYTES = 2**18
_CHUNK_NAME = re.compile(r"frames_(\d{6})\.npz")
_TAIL = "frames_tail.npz"
_CHECKPOINT = "checkpoint.npz"
_META = "run.json"


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Saved frames of an SPV run, stacked along axis 0.

    Attributes
    ----------
    steps : (F,) ndarray of int
    times : (F,) ndarray
        ``steps * dt`` [1/(mu ka a0)].
    positions, displacements : (F, N, 2) ndarray
    theta, areas, perimeters : (F, N) ndarray
    params : Params
    box : (2,) ndarray
    """

    steps: np.ndarray
    times: np.ndarray
    positions: np.ndarray
    displacements: np.ndarray
    theta: np.ndarray
    areas: np.ndarray
    perimeters: np.ndarray
    params: Params
    box: np.ndarray


def _frames_per_chunk(n_cells):
    frame_bytes = n_cells * 7 * 8
    return int(np.clip(_CHUNK_BYTES // max(frame_bytes, 1), 1, 256))


def _chunk_name(k):
    return f"frames_{k:06d}.npz"


def _is_own_name(name):
    """Whether a trajectory writes a file of this name."""
    return name in (_META, _CHECKPOINT, _TAIL) or _CHUNK_NAME.fullmatch(name) is not None


def _frame(state):
    areas, perimeters = geometry(state)
    return {
        "step": state.step,
        "positions": state.positions,
        "displacements": state.displacements,
        "theta": state.theta,
        "areas": areas,
        "perimeters": perimeters,
    }


def _stack(frames):
    out = {"steps": np.array([f["step"] for f in frames], dtype=np.int64)}
    for key in _FRAME_KEYS:
        out[key] = np.stack([f[key] for f in frames])
    return out


_TRIANGULATION = (("tri", 3), ("shift", 6), ("nbr", 3), ("nbr_corner", 3))


def _save_checkpoint(writer, state):
    """Commit a save: ``state`` and the manifest of the frames ``writer`` holds.

    The scalars and the manifest are one JSON member and the triangulation one
    ``(T, 15)`` int32 array (``tri``, ``shift``, ``nbr``, ``nbr_corner``): a
    save writes this file every interval, and each member of an ``.npz`` costs
    about as much as 10 kB of data.
    """
    tr = state.triangulation
    tail = {}
    if writer.tail and not writer.tail_in_file:
        tail = {f"tail_{key}": value for key, value in _stack(writer.tail).items()
                if key != "steps"}
    manifest = {
        "step": int(state.step), "seed": str(state.seed),
        "box": [float(b) for b in state.box],  # repr round-trips every float64
        "n_chunks": writer.n_chunks, "tail_steps": [int(f["step"]) for f in writer.tail],
        "tail_in_file": writer.tail_in_file,
    }
    packed = np.concatenate([getattr(tr, key).reshape(len(tr.tri), -1)
                             for key, _ in _TRIANGULATION], axis=1).astype(np.int32)
    atomic_savez(
        writer.path / _CHECKPOINT,
        positions=state.positions,
        displacements=state.displacements,
        theta=state.theta,
        triangulation=packed,
        manifest=np.array(json.dumps(manifest)),
        **tail,
    )


@dataclass(frozen=True)
class _Manifest:
    """The frames a checkpoint commits."""

    n_chunks: int
    tail_steps: np.ndarray
    #: Whether the frames since the last chunk are in ``frames_tail.npz``.
    tail_in_file: bool
    #: Else those frames, stored in the checkpoint (None when there are none).
    tail: dict | None


def _load_checkpoint(path):
    """The checkpointed state and its :class:`_Manifest`."""
    file = path / _CHECKPOINT
    try:
        with np.load(file) as z:
            arrays = {key: z[key] for key in z.files}
        manifest = json.loads(str(arrays["manifest"]))
        packed = arrays["triangulation"].astype(np.int64)
        parts = np.split(packed, np.cumsum([w for _, w in _TRIANGULATION])[:-1], axis=1)
        tr = Triangulation(parts[0], parts[1].reshape(-1, 3, 2), parts[2], parts[3])
        state = State(arrays["positions"], arrays["displacements"], arrays["theta"],
                      np.array(manifest["box"], dtype=float), int(manifest["step"]),
                      int(manifest["seed"]), tr)
        steps = np.array(manifest["tail_steps"], dtype=np.int64)
        n_chunks, in_file = int(manifest["n_chunks"]), bool(manifest["tail_in_file"])
    except FileNotFoundError:
        raise InputError(
            f"{file} is missing: the run was stopped before its first save; start it again "
            f"in {path} with overwrite=True") from None
    except KeyError as exc:
        raise InputError(f"{file} lacks {exc}: not a checkpoint of this tfminfer ({FORMAT}); "
                         f"run the simulation again") from None
    except (OSError, ValueError, TypeError) as exc:
        raise InputError(f"{file}: not a readable tfminfer checkpoint ({exc})") from None
    tail = None
    if len(steps) and not in_file:
        try:
            tail = {"steps": steps, **{key: arrays[f"tail_{key}"] for key in _FRAME_KEYS}}
        except KeyError:
            raise InputError(f"{file}: the frames its manifest names are missing") from None
    return state, _Manifest(n_chunks, steps, in_file, tail)


class _Writer:
    """Appends frames to a trajectory folder; called by ``run`` every save interval."""

    def __init__(self, path, n_cells, frames=(), n_chunks=0, *, tail_in_file=False,
                 last_step=None):
        self.path = path
        self.per_chunk = _frames_per_chunk(n_cells)
        self.tail = list(frames)
        self.n_chunks = n_chunks
        #: Whether ``frames_tail.npz`` holds ``tail`` (or more); else the checkpoint does.
        self.tail_in_file = tail_in_file
        #: Step of the last saved frame (None: none yet, or unknown after a drop).
        self.last_step = self.tail[-1]["step"] if self.tail else last_step

    def __call__(self, state, *, final=False):
        """Save ``state`` as a frame and commit it.

        A final frame off the save grid stays in the tail (even a full one) so
        that extending the run can drop it again.
        """
        self.tail.append(_frame(state))
        self.last_step = state.step
        if len(self.tail) >= self.per_chunk and not final:
            atomic_savez(self.path / _chunk_name(self.n_chunks), **_stack(self.tail))
            self.n_chunks += 1
            self.tail = []
        stale, self.tail_in_file = self.tail_in_file, False
        _save_checkpoint(self, state)
        if stale:
            (self.path / _TAIL).unlink(missing_ok=True)

    def drop_last(self, state):
        """Forget the last frame, which is in the tail (the checkpoint alone commits that)."""
        self.tail.pop()
        self.last_step = self.tail[-1]["step"] if self.tail else None
        _save_checkpoint(self, state)

    def finish(self, state):
        """Move the frames since the last chunk out of the checkpoint, into their file."""
        if self.tail and not self.tail_in_file:
            atomic_savez(self.path / _TAIL, **_stack(self.tail))
            self.tail_in_file = True
            _save_checkpoint(self, state)


def _check_steps(n_steps, name="n_steps"):
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
        raise InputError(f"{name} must be a non-negative integer; got {n_steps!r}")
    return int(n_steps)


def _looks_like_frames(file):
    try:
        with np.load(file) as z:
            return set(z.files) == {"steps", *_FRAME_KEYS}
    except (OSError, ValueError):
        return False


def _prepare_folder(path, overwrite):
    """Make ``path`` ready for a new trajectory, deleting only an old trajectory's files."""
    if path.exists() and not path.is_dir():
        raise InputError(f"out {path} is a file; a trajectory is written into a folder: "
                         f"choose a folder name")
    if not path.exists():
        try:
            path.mkdir(parents=True)
        except OSError as err:
            raise InputError(f"out {path}: cannot make the trajectory folder there "
                             f"({err.strerror or err}); choose a folder you can write to"
                             ) from None
        return
    if (path / _META).exists():
        if not overwrite:
            raise InputError(
                f"{path} already holds a trajectory; resume it with `tfminfer simulate "
                f"--resume --out {path}`, choose another folder or replace it with "
                f"overwrite=True")
        old = [path / _META, path / _CHECKPOINT, path / _TAIL]
        old += [f for f in path.iterdir() if _CHUNK_NAME.fullmatch(f.name) and
                _looks_like_frames(f)]
        for file in old:
            file.unlink(missing_ok=True)
    else:
        clash = sorted(f.name for f in path.iterdir() if _is_own_name(f.name))
        if clash:
            raise InputError(
                f"{path} holds {', '.join(clash)} but no {_META}, so these are not a tfminfer "
                f"trajectory and a new one would overwrite them; move them or choose another "
                f"folder")
    remove_temporaries(path, _is_own_name)


def _advance(state, params, target, writer, *, start, save_every, progress):
    """Run to step ``target``, saving on the grid ``start + k save_every`` and at the end."""
    to_grid = -(state.step - start) % save_every
    if to_grid and target - state.step >= to_grid:
        state = run(state, params, to_grid, progress=progress, on_chunk=writer, chunk=to_grid)
    state = run(state, params, target - state.step, progress=progress, on_chunk=writer,
                chunk=save_every)
    if writer.last_step != state.step:
        writer(state, final=True)
    writer.finish(state)
    return state


def _check_init_seed(value):
    """``value`` as JSON: None, a seed, or a sequence of seeds (``init``'s ``rng``)."""
    if value is None:
        return None
    if isinstance(value, (list, tuple)) and value:
        return [check_seed(v, "init_seed entries") for v in value]
    return check_seed(value, "init_seed")


def simulate(state: State, params: Params, n_steps: int, *, out, save_every: int,
             progress=False, overwrite=False, init_seed=None) -> State:
    """Run and save a trajectory folder that :func:`resume` can continue.

    Parameters
    ----------
    state : State
        Initial state; saved as the first frame.
    params : Params
        Model parameters.
    n_steps : int
        Steps to run in total.
    out : path
        Trajectory folder (created). Files of the names a trajectory writes
        (``run.json``, ``checkpoint.npz``, ``frames_*.npz`` as above) that do
        not belong to one are never replaced: the call is refused.
    save_every : int
        Steps between saved frames (and checkpoints); the last step is saved
        too.
    progress : bool
        Show a progress bar.
    overwrite : bool
        Replace an existing trajectory in ``out`` (its own files only).
    init_seed : int or sequence of int, optional
        The seed :func:`~tfminfer.spv.init` made ``state`` from (its ``rng``),
        recorded in ``run.json`` as ``init_seed`` beside the noise key
        ``seed`` that init derived from it, so the run can be made again from
        the number the user chose: ``init(n_cells, params, rng=init_seed)``.
        Default None: recorded as null.

    Returns
    -------
    State
        The final state.
    """
    if isinstance(save_every, bool) or not isinstance(save_every, (int, np.integer)) \
            or save_every < 1:
        raise InputError(f"save_every must be a positive integer; got {save_every!r}")
    n_steps = _check_steps(n_steps)
    init_seed = _check_init_seed(init_seed)
    path = Path(out)
    _prepare_folder(path, overwrite)
    atomic_write_json(path / _META, {
        "format": FORMAT,
        "tfminfer_version": __version__,
        "params": params.to_dict(),
        "n_cells": state.n_cells,
        "box": [float(b) for b in state.box],
        "seed": str(state.seed),
        "init_seed": init_seed,
        "start_step": int(state.step),
        "n_steps": n_steps,
        "save_every": int(save_every),
        "units": {"length": "sqrt(a0)", "time": "1/(mu ka a0)", "energy": "ka a0^2"},
    })
    writer = _Writer(path, state.n_cells)
    writer(state)
    return _advance(state, params, state.step + n_steps, writer, start=state.step,
                    save_every=int(save_every), progress=progress)


def _read_meta(path):
    file = path / _META
    try:
        meta = json.loads(file.read_text())
        params = Params(**meta["params"])
        for key in ("n_cells", "start_step", "n_steps", "save_every"):
            meta[key] = int(meta[key])
    except FileNotFoundError:
        raise InputError(f"{path} is not a trajectory folder: {file} is missing") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{file}: not a tfminfer trajectory description ({exc})") from None
    return meta, params


def _committed_steps(file, keep):
    """Steps of the committed frames of ``file``: all, or the prefix ``keep`` of the tail.

    A tail file holds its committed frames and at most one more (an extension
    drops an old final frame by the checkpoint alone), always as a prefix.
    """
    try:
        with np.load(file) as z:
            steps = z["steps"].astype(np.int64)
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"{file}: unreadable trajectory frames ({exc})") from None
    if keep is None:
        return steps
    if not np.array_equal(steps[:len(keep)], keep):
        raise InputError(f"{file} lacks frames its checkpoint names (steps {keep.tolist()}); "
                         f"the folder was changed by something other than tfminfer")
    return keep


def _read_frames(path, n_cells, manifest):
    """Stacked committed frames, read one array of one file at a time.

    Each output array is allocated once and filled, so reading costs the
    frames' own size plus one array of one file.
    """
    plan = [(path / _chunk_name(k), _committed_steps(path / _chunk_name(k), None))
            for k in range(manifest.n_chunks)]
    if len(manifest.tail_steps) and manifest.tail_in_file:
        plan.append((path / _TAIL, _committed_steps(path / _TAIL, manifest.tail_steps)))
    elif len(manifest.tail_steps):
        plan.append((manifest.tail, manifest.tail_steps))
    steps = np.concatenate([s for _, s in plan]) if plan else np.zeros(0, np.int64)
    if np.any(np.diff(steps) <= 0):
        raise InputError(f"{path}: frame steps are not increasing ({steps.tolist()[:20]} ...)")
    out = {"steps": steps}
    shapes = {"positions": (n_cells, 2), "displacements": (n_cells, 2)}
    for key in _FRAME_KEYS:
        out[key] = np.empty((len(steps), *shapes.get(key, (n_cells,))))
    at = 0
    for source, kept in plan:
        n = len(kept)
        with (contextlib.nullcontext(source) if isinstance(source, dict)
              else np.load(source)) as z:
            name = source if isinstance(source, Path) else path / _CHECKPOINT
            for key in _FRAME_KEYS:
                try:
                    block = z[key]
                except (KeyError, OSError, ValueError) as exc:
                    raise InputError(f"{name}: unreadable trajectory frames ({exc})") from None
                if block.shape[1:] != out[key].shape[1:] or len(block) < n:
                    raise InputError(f"{name}: {key} has shape {block.shape}; expected {n} "
                                     f"frames of {out[key].shape[1:]} for {n_cells} cells")
                out[key][at:at + n] = block[:n]
        at += n
    return out


def _unstack(frames):
    return [{"step": int(s), **{key: frames[key][k] for key in _FRAME_KEYS}}
            for k, s in enumerate(frames["steps"])]


def resume(out, *, n_steps=None, progress=False) -> State:
    """Continue a saved trajectory to its target number of steps, or extend it.

    The continuation is identical, bit for bit, to a run that was never
    interrupted, frames included. A finished trajectory is returned unchanged.

    Parameters
    ----------
    out : path
        Trajectory folder.
    n_steps : int, optional
        New target: steps in total since the run's start (recorded in
        ``run.json``). Default: the recorded target. A run cannot be shortened.
    progress : bool
        Show a progress bar.
    """
    path = Path(out)
    meta, params = _read_meta(path)
    remove_temporaries(path, _is_own_name)
    state, manifest = _load_checkpoint(path)
    start, save_every = meta["start_step"], meta["save_every"]
    if n_steps is not None:
        n_steps = _check_steps(n_steps)
        if start + n_steps < state.step:
            raise InputError(
                f"n_steps {n_steps}: {path} is already at step {state.step - start} of its run; "
                f"a run cannot be shortened (read the frames you need from it instead)")
        if n_steps != meta["n_steps"]:
            atomic_write_json(path / _META, {**meta, "n_steps": n_steps})
            meta["n_steps"] = n_steps
    target = start + meta["n_steps"]
    tail = (_unstack(_read_frames(path, state.n_cells, replace(manifest, n_chunks=0)))
            if len(manifest.tail_steps) else [])
    last_chunk = [] if tail or not manifest.n_chunks else \
        _committed_steps(path / _chunk_name(manifest.n_chunks - 1), None)
    writer = _Writer(path, state.n_cells, tail, manifest.n_chunks,
                     tail_in_file=manifest.tail_in_file,
                     last_step=int(last_chunk[-1]) if len(last_chunk) else None)
    if target <= state.step:
        if writer.last_step != state.step:  # killed between dropping and saving a final frame
            writer(state, final=True)
        writer.finish(state)
        return state
    if writer.last_step is not None and (writer.last_step - start) % save_every:
        writer.drop_last(state)  # the old final frame is off the grid the extension follows
    return _advance(state, params, target, writer, start=start, save_every=save_every,
                    progress=progress)


def read_trajectory(out) -> Trajectory:
    """Load every saved frame of a trajectory folder.

    Only frames committed by the checkpoint are read (a run killed while
    saving reads as it was at its last checkpoint). Memory: the frames' own
    size plus one array of one chunk file.

    Returns
    -------
    Trajectory
        Frames in step order.
    """
    path = Path(out)
    meta, params = _read_meta(path)
    stacked = _read_frames(path, meta["n_cells"], _load_checkpoint(path)[1])
    if not len(stacked["steps"]):
        raise InputError(f"{path} holds no saved frames")
    return Trajectory(
        steps=stacked["steps"],
        times=stacked["steps"] * params.dt,
        positions=stacked["positions"],
        displacements=stacked["displacements"],
        theta=stacked["theta"],
        areas=stacked["areas"],
        perimeters=stacked["perimeters"],
        params=params,
        box=np.asarray(meta["box"], dtype=float),
    )
