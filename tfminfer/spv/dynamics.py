"""SPV state, energy, exact forces and Euler-Maruyama dynamics.

A simulation is data plus pure functions: an immutable :class:`State`,
``init`` to make one and ``run`` / ``step`` to return a later one. The state
carries its own periodic Delaunay triangulation so that stepping only repairs
it (edge flips) instead of rebuilding it, and a noise ``seed`` from which the
noise of step ``k`` is derived, so a run resumed from a saved state is
identical, bit for bit, to an uninterrupted one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from tfminfer.errors import InputError
from tfminfer.network import CellNetwork, cell_areas
from tfminfer.spv import kernels
from tfminfer.spv.params import Params, check_n_cells, check_seed
from tfminfer.spv.tessellation import (
    Triangulation,
    build_triangulation,
    check_positions,
    incircle_tolerance,
    voronoi_geometry,
    wrap_positions,
)

__all__ = [
    "State",
    "energy",
    "forces",
    "geometry",
    "init",
    "run",
    "shape_index",
    "step",
    "to_network",
]


@dataclass(frozen=True, eq=False)
class State:
    """An SPV configuration at one time step.

    Attributes
    ----------
    positions : (N, 2) ndarray
        Cell centres wrapped into ``[0, Lx) x [0, Ly)`` [sqrt(a0)].
    displacements : (N, 2) ndarray
        Unwrapped displacement of every cell since ``init`` [sqrt(a0)]; use it
        for mean-square displacements and swim stress.
    theta : (N,) ndarray
        Polarity angles [rad]; polarity ``n = (cos theta, sin theta)``.
    box : (2,) ndarray
        Box side lengths.
    step : int
        Number of steps taken since ``init``.
    seed : int
        Noise seed: the noise of step ``k`` is a function of ``(seed, k)``.
    triangulation : Triangulation
        Periodic Delaunay triangulation of ``positions``.
    """

    positions: np.ndarray
    displacements: np.ndarray
    theta: np.ndarray
    box: np.ndarray
    step: int
    seed: int
    triangulation: Triangulation

    @property
    def n_cells(self) -> int:
        return len(self.positions)

    @property
    def polarity(self) -> np.ndarray:
        """Unit polarity vectors ``(N, 2)``."""
        return np.column_stack([np.cos(self.theta), np.sin(self.theta)])

    def time(self, params: Params) -> float:
        """Elapsed time ``step * dt`` [1/(mu ka a0)]."""
        return self.step * params.dt


def _box_for(n_cells, params, box):
    if box is None:
        side = float(np.sqrt(n_cells * params.a0))
        return np.array([side, side])
    box = np.asarray(box, dtype=float).reshape(-1)
    if box.size == 1:
        box = np.repeat(box, 2)
    if box.shape != (2,) or not np.all(np.isfinite(box)) or np.any(box <= 0):
        raise InputError(f"box must be a positive side length or (Lx, Ly); got {box!r}")
    return box


def init(n_cells, params: Params, *, rng, box=None, seed=None) -> State:
    """A random initial state: uniform positions and polarities.

    Parameters
    ----------
    n_cells : int
        Number of cells N (at least :data:`~tfminfer.spv.tessellation.MIN_CELLS`,
        and few enough for the memory available: :func:`~tfminfer.spv.check_n_cells`).
    params : Params
        Model parameters; ``a0`` sets the default box.
    rng : int, sequence of int or numpy.random.Generator
        Source of the initial positions and polarities, and of the noise seed
        unless ``seed`` is given; normalised by ``np.random.default_rng``.
    box : float or (2,) array_like, optional
        Box side(s); default ``L = sqrt(N a0)`` square.
    seed : int, optional
        Noise seed of the state (:attr:`State.seed`), an integer in
        ``0 .. 2**64 - 1``; default drawn from ``rng``.

    Returns
    -------
    State
        At step 0 with zero displacements.
    """
    if not isinstance(params, Params):
        raise InputError(f"params must be a tfminfer.spv.Params; got {type(params).__name__}")
    if not isinstance(n_cells, (int, np.integer)) or isinstance(n_cells, bool):
        raise InputError(f"n_cells must be an integer; got {n_cells!r}")
    n_cells = check_n_cells(n_cells)
    box = _box_for(n_cells, params, box)
    rng = np.random.default_rng(rng)
    positions = rng.random((n_cells, 2)) * box
    positions, box = check_positions(positions, box)
    theta = rng.random(n_cells) * 2.0 * np.pi
    seed = int(rng.integers(0, 2**63 - 1)) if seed is None else check_seed(seed)
    return State(
        positions=positions,
        displacements=np.zeros((n_cells, 2)),
        theta=theta,
        box=box,
        step=0,
        seed=seed,
        triangulation=build_triangulation(positions, box),
    )


def from_positions(positions, box, *, theta=None, seed=0) -> State:
    """A state at given centres (e.g. a lattice), wrapped into the box.

    Parameters
    ----------
    positions : (N, 2) array_like
        Cell centres [sqrt(a0)].
    box : (2,) array_like
        Box side lengths.
    theta : (N,) array_like, optional
        Polarity angles; default all zero.
    seed : int, optional
        Noise seed of the state (:attr:`State.seed`), an integer in
        ``0 .. 2**64 - 1``; default 0. It is the key of the noise stream
        itself, not a generator seed: the noise of step ``k`` is a function of
        ``(seed, k)``, as for a state made by :func:`init`.
    """
    positions, box = check_positions(positions, box)
    positions = wrap_positions(positions, box)
    n = len(positions)
    theta = np.zeros(n) if theta is None else np.asarray(theta, dtype=float).copy()
    if theta.shape != (n,):
        raise InputError(f"theta must have shape ({n},); got {theta.shape}")
    return State(positions, np.zeros((n, 2)), theta, box, 0, check_seed(seed),
                 build_triangulation(positions, box))


def geometry(state: State):
    """Voronoi cell areas and perimeters of a state, ``(N,), (N,)``."""
    _, areas, perimeters = voronoi_geometry(state.positions, state.box, state.triangulation)
    return areas, perimeters


def shape_index(state: State) -> float:
    """Mean shape index ``q = <P_i / sqrt(A_i)>`` [dimensionless]."""
    areas, perimeters = geometry(state)
    return float(np.mean(perimeters / np.sqrt(areas)))


def _geometry_of(positions, box):
    positions, box = check_positions(positions, box)
    positions = wrap_positions(positions, box)
    tr = build_triangulation(positions, box)
    off, areas, perimeters = voronoi_geometry(positions, box, tr)
    return tr, off, areas, perimeters


def energy(positions, box, params: Params) -> float:
    """SPV energy ``sum_i ka (A_i - a0)^2 + kp (P_i - p0)^2`` of cell centres.

    Parameters
    ----------
    positions : (N, 2) array_like
        Cell centres (wrapped into the box first).
    box : (2,) array_like
        Box side lengths.
    params : Params
        Uses ``ka, kp, a0, p0``.
    """
    _, _, areas, perimeters = _geometry_of(positions, box)
    return float(kernels.energy_kernel(areas, perimeters, params.ka, params.kp, params.a0,
                                       params.p0))


def forces(positions, box, params: Params) -> np.ndarray:
    """Exact forces ``F_i = -dE/dr_i`` on cell centres, ``(N, 2)``.

    Computed by the chain rule through the Voronoi vertices, not by finite
    differences.
    """
    tr, off, areas, perimeters = _geometry_of(positions, box)
    return kernels.forces_kernel(tr.tri, tr.nbr, tr.nbr_corner, off, areas, perimeters,
                                 params.ka, params.kp, params.a0, params.p0)


def run(state: State, params: Params, n_steps: int, *, progress=False, on_chunk=None,
        chunk: int | None = None) -> State:
    """Advance a state by ``n_steps`` Euler-Maruyama steps.

    Parameters
    ----------
    state : State
        Start; not modified.
    params : Params
        Model parameters.
    n_steps : int
        Steps to take (>= 0).
    progress : bool
        Show a tqdm progress bar.
    on_chunk : callable, optional
        Called as ``on_chunk(state)`` after every ``chunk`` steps (the
        trajectory writer uses it to save frames).
    chunk : int, optional
        Steps between ``on_chunk`` calls; default: all at once.

    Returns
    -------
    State
        The state after ``n_steps`` steps.
    """
    if not isinstance(params, Params):
        raise InputError(f"params must be a tfminfer.spv.Params; got {type(params).__name__}")
    if not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
        raise InputError(f"n_steps must be a non-negative integer; got {n_steps!r}")
    if chunk is not None and (not isinstance(chunk, (int, np.integer)) or chunk < 1):
        raise InputError(f"chunk must be a positive integer; got {chunk!r}")
    pos = state.positions.copy()
    disp = state.displacements.copy()
    theta = state.theta.copy()
    box = np.asarray(state.box, dtype=float)
    tr = state.triangulation.copy()
    n = len(pos)
    eps = incircle_tolerance(box, n)
    max_flips = 20 * n + 100
    step_no = int(state.step)
    interacting = params.ka != 0.0 or params.kp != 0.0
    remaining = int(n_steps)
    block = remaining if chunk is None else int(chunk)
    bar_block = max(1, min(block if block else 1, 1000))
    with tqdm(total=remaining, disable=not progress, unit="step", leave=False) as bar:
        since_chunk = 0
        while remaining > 0:
            todo = min(remaining, bar_block, block - since_chunk)
            done, status, _ = kernels.advance(
                pos, disp, theta, box, tr.tri, tr.shift, tr.nbr, tr.nbr_corner,
                params.ka, params.kp, params.a0, params.p0, params.v0, params.dr,
                params.mu, params.dt, np.uint64(state.seed), step_no, todo, eps, max_flips,
            )
            if status != kernels.OK or not interacting:
                tr = build_triangulation(pos, box)
            step_no += done
            remaining -= done
            since_chunk += done
            bar.update(done)
            if on_chunk is not None and since_chunk == block:
                on_chunk(State(pos.copy(), disp.copy(), theta.copy(), box.copy(), step_no,
                               state.seed, tr.copy()))
                since_chunk = 0
    return State(pos, disp, theta, box, step_no, state.seed, tr)


def step(state: State, params: Params) -> State:
    """One Euler-Maruyama step; ``run(state, params, 1)``."""
    return run(state, params, 1)


def to_network(state: State) -> CellNetwork:
    """The Voronoi tiling of a state as a periodic :class:`~tfminfer.network.CellNetwork`.

    Cell ``i`` is particle ``i``; vertex ``t`` is the circumcentre of
    triangle ``t``, wrapped into the box.

    Raises
    ------
    InputError
        If a cell neighbours its own periodic image or an edge is longer than
        half the box: such tilings exist in the engine but cannot be written
        with minimum-image edge vectors.
    """
    tr = state.triangulation
    box = np.asarray(state.box, dtype=float)
    off, areas, perimeters = voronoi_geometry(state.positions, box, tr)
    self_image = (tr.tri[:, 0] == tr.tri[:, 1]) | (tr.tri[:, 1] == tr.tri[:, 2]) | (
        tr.tri[:, 0] == tr.tri[:, 2]
    )
    if self_image.any():
        raise InputError(
            "a cell neighbours its own periodic image, so the tiling has edges with the same "
            "cell on both sides; simulate more cells or a less elongated box"
        )
    corner0 = state.positions[tr.tri[:, 0]] + tr.shift[:, 0] * box
    vertices = wrap_positions(corner0 + off[:, 0], box)
    offsets, triangles, _ = kernels.cell_cycles(tr.tri, tr.nbr, tr.nbr_corner, state.n_cells)
    net = CellNetwork.from_polygons(
        vertices, offsets, triangles, box=box, cell_ids=np.arange(state.n_cells),
        metadata={"source": "spv", "step": int(state.step)},
    )
    if not np.allclose(cell_areas(net), areas, rtol=1e-9, atol=1e-12 * box.prod()):
        raise InputError(
            "some Voronoi edge is longer than half the box, so minimum-image edge vectors are "
            "ambiguous; simulate more cells"
        )
    return net
