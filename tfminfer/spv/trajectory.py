"""Long SPV runs on disk: frames, checkpoints and resume.

A trajectory is a folder:

- ``run.json``: parameters, box, number of cells, noise seed, save interval,
  the target number of steps, tfminfer version and units;
- ``checkpoint.npz``: the complete state at the last save (positions,
  displacements, polarities, step, seed and the triangulation), enough to
  continue bit for bit;
- ``frames_NNNNNN.npz``: complete chunks of saved frames, written once;
- ``frames_tail.npz``: the frames saved since the last complete chunk,
  rewritten at every save.

Each frame holds ``step``, ``positions (N, 2)`` (wrapped), ``displacements
(N, 2)`` (unwrapped, since ``init``), ``theta (N,)``, ``areas (N,)`` and
``perimeters (N,)``. Every file is written atomically (temporary file, then
rename), frames before the checkpoint, so a killed run loses at most the steps
since its last save and :func:`resume` continues from there. Chunked ``.npz``
was chosen over HDF5 because a process killed while writing HDF5 can leave the
whole file unreadable, while a rename is all-or-nothing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tfminfer import __version__
from tfminfer._atomic import atomic_savez, atomic_write_json
from tfminfer.errors import InputError
from tfminfer.spv.dynamics import State, geometry, run
from tfminfer.spv.params import Params
from tfminfer.spv.tessellation import Triangulation

__all__ = ["Trajectory", "read_trajectory", "resume", "simulate"]

_FRAME_KEYS = ("positions", "displacements", "theta", "areas", "perimeters")
_CHUNK_BYTES = 16 * 2**20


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


def _save_checkpoint(path, state):
    tr = state.triangulation
    atomic_savez(
        path / "checkpoint.npz",
        positions=state.positions,
        displacements=state.displacements,
        theta=state.theta,
        box=state.box,
        step=np.int64(state.step),
        seed=np.uint64(state.seed),
        **tr.as_dict(),
    )


def _load_checkpoint(path):
    file = path / "checkpoint.npz"
    try:
        with np.load(file) as z:
            tr = Triangulation(z["tri"], z["shift"], z["nbr"], z["nbr_corner"])
            return State(z["positions"], z["displacements"], z["theta"], z["box"],
                         int(z["step"]), int(z["seed"]), tr)
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"{file}: not a readable tfminfer checkpoint ({exc})") from None


class _Writer:
    """Appends frames to a trajectory folder; called by ``run`` every save interval."""

    def __init__(self, path, n_cells, frames=(), n_chunks=0):
        self.path = path
        self.per_chunk = _frames_per_chunk(n_cells)
        self.tail = list(frames)
        self.n_chunks = n_chunks

    def __call__(self, state):
        self.tail.append(_frame(state))
        if len(self.tail) == self.per_chunk:
            atomic_savez(self.path / f"frames_{self.n_chunks:06d}.npz", **_stack(self.tail))
            self.n_chunks += 1
            self.tail = []
            (self.path / "frames_tail.npz").unlink(missing_ok=True)
        elif self.tail:
            atomic_savez(self.path / "frames_tail.npz", **_stack(self.tail))
        _save_checkpoint(self.path, state)


def simulate(state: State, params: Params, n_steps: int, *, out, save_every: int,
             progress=False, overwrite=False) -> State:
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
        Trajectory folder (created).
    save_every : int
        Steps between saved frames (and checkpoints).
    progress : bool
        Show a progress bar.
    overwrite : bool
        Replace an existing trajectory in ``out``.

    Returns
    -------
    State
        The final state.
    """
    if not isinstance(save_every, (int, np.integer)) or save_every < 1:
        raise InputError(f"save_every must be a positive integer; got {save_every!r}")
    path = Path(out)
    if (path / "run.json").exists() and not overwrite:
        raise InputError(
            f"{path} already holds a trajectory; resume it with `tfminfer simulate --resume "
            f"--out {path}` or choose another folder (or pass overwrite=True)"
        )
    path.mkdir(parents=True, exist_ok=True)
    for old in path.glob("frames_*.npz"):
        old.unlink()
    atomic_write_json(path / "run.json", {
        "format": "tfminfer-spv-trajectory/1",
        "tfminfer_version": __version__,
        "params": params.to_dict(),
        "n_cells": state.n_cells,
        "box": [float(b) for b in state.box],
        "seed": str(state.seed),
        "start_step": int(state.step),
        "n_steps": int(n_steps),
        "save_every": int(save_every),
        "units": {"length": "sqrt(a0)", "time": "1/(mu ka a0)", "energy": "ka a0^2"},
    })
    writer = _Writer(path, state.n_cells)
    writer(state)
    return run(state, params, n_steps, progress=progress, on_chunk=writer, chunk=save_every)


def _read_meta(path):
    file = path / "run.json"
    try:
        meta = json.loads(file.read_text())
        params = Params(**meta["params"])
    except FileNotFoundError:
        raise InputError(f"{path} is not a trajectory folder: {file} is missing") from None
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise InputError(f"{file}: not a tfminfer trajectory description ({exc})") from None
    return meta, params


def _chunk_files(path):
    return sorted(path.glob("frames_[0-9]*.npz"))


def _load_frames(files):
    frames = []
    for file in files:
        try:
            with np.load(file) as z:
                for k in range(len(z["steps"])):
                    frame = {"step": int(z["steps"][k])}
                    frame.update({key: z[key][k] for key in _FRAME_KEYS})
                    frames.append(frame)
        except (OSError, KeyError, ValueError) as exc:
            raise InputError(f"{file}: unreadable trajectory frames ({exc})") from None
    return frames


def resume(out, *, progress=False) -> State:
    """Continue a saved trajectory to its target number of steps.

    The continuation is identical, bit for bit, to a run that was never
    interrupted. A finished trajectory is returned unchanged.
    """
    path = Path(out)
    meta, params = _read_meta(path)
    state = _load_checkpoint(path)
    target = int(meta["start_step"]) + int(meta["n_steps"])
    chunks = _chunk_files(path)
    tail_file = path / "frames_tail.npz"
    tail = _load_frames([tail_file]) if tail_file.exists() else []
    # Frames written after the checkpoint (a crash between the two writes) are dropped.
    tail = [f for f in tail if f["step"] <= state.step]
    writer = _Writer(path, state.n_cells, tail, len(chunks))
    if target <= state.step:
        return state
    return run(state, params, target - state.step, progress=progress, on_chunk=writer,
               chunk=int(meta["save_every"]))


def read_trajectory(out) -> Trajectory:
    """Load every saved frame of a trajectory folder.

    Returns
    -------
    Trajectory
        Frames in step order.
    """
    path = Path(out)
    meta, params = _read_meta(path)
    files = _chunk_files(path)
    tail = path / "frames_tail.npz"
    if tail.exists():
        files.append(tail)
    frames = _load_frames(files)
    if not frames:
        raise InputError(f"{path} holds no saved frames")
    checkpoint_step = _load_checkpoint(path).step
    frames = [f for f in frames if f["step"] <= checkpoint_step]
    stacked = _stack(frames)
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
