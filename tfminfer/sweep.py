"""Parameter sweeps of the SPV: a grid of (v0, p0[, dr, a0]) reduced to rheological observables.

Every point of the grid is an independent SPV simulation in a square box of
fixed mean cell area ``mean_area`` (so ``a0`` changes the preferred area, not
the density, as in the paper). Its seed is derived from the sweep seed and the
point's parameter values, so a point's result depends neither on which worker
ran it nor on what else is in the grid. A run is relaxed, then sampled every
``sample_every`` steps and reduced by :func:`observe` to one row:

- ``q``: mean shape index; ``d_eff``: effective diffusivity ``D_s / D_0``;
- ``sigma_n_int``, ``sigma_n_swim``, ``sigma_n_total``: mean interaction, swim
  and total normal stress (swim stress from unwrapped displacements over a lag
  of ``10 / dr``, ``tfminfer.stress.swim_stress``); ``q_err`` and
  ``sigma_n_*_err`` are block-averaged standard errors within the run
  (:func:`tfminfer.timeseries.block_mean`, 5 blocks);
- ``tau_m`` and ``eta_eff``: correlation time (1 %) of the interaction shear
  stress and the Green-Kubo viscosity, NaN with ``tau_m_reached = False`` when
  the correlation does not decay within half the record (longer lags average
  too few time origins to be trusted);
- ``tau_traction_euler`` and ``tau_traction_lagrange``: correlation time (2 %)
  (within half the record) of the paper's ``C_tt = <t_x(t0) t_x(t0 + tau)>``
  (no mean removed) of the vertex traction averaged over 7 circular patches of
  radius 0.1 L, fixed in space (Eulerian) or following the cells first inside
  them (Lagrangian).

:func:`run_sweep` runs the points on local processes or on a
``dask.distributed`` cluster and writes one row per finished point to a CSV
table, atomically; rerunning it skips the points already in the table, so a
crashed sweep resumes where it stopped.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from tfminfer import rheology, spv
from tfminfer import stress as st
from tfminfer._atomic import atomic_write_json, atomic_write_text
from tfminfer._checks import positive_float, positive_int
from tfminfer.errors import InputError
from tfminfer.spv.params import Params, check_n_cells, check_seed
from tfminfer.synthetic.tractions import vertex_tractions
from tfminfer.timeseries import block_mean
from tfminfer.traction_patches import patch_means, patch_members, traction_autocorrelation
from tfminfer.workers import connect, run_tasks

__all__ = ["SweepSpec", "observe", "point_seed", "run_point", "run_sweep", "sample_run"]

_KEY = ("v0", "p0", "dr", "a0", "seed")
#: Version of what :func:`observe` computes, recorded beside every table: rows computed
#: under other definitions must not be mixed into it on resume. 2: correlation times
#: within half the record, the paper's C_tt, block errors, fixed mean area.
OBSERVABLES = 2
# The model defaults of a sweep are those of a single run.
_DEFAULT = Params()


@dataclass(frozen=True)
class SweepSpec:
    """A grid of SPV parameters and how long to run each point.

    Attributes
    ----------
    v0, p0 : sequence of float
        Self-propulsion speeds and preferred perimeters.
    dr, a0 : sequence of float
        Rotational diffusion rates and preferred areas (default one value each).
    n_cells : int
        Cells per point (at least ``spv.MIN_CELLS``).
    mean_area : float
        Mean cell area ``A_bar`` setting the box, ``L = sqrt(n_cells mean_area)``
        [length^2]; the same for every point (default 1, the SPV unit).
    n_steps : int
        Recorded steps per point (after ``relax_steps``).
    relax_steps : int
        Steps each point moves before it is sampled.
    sample_every : int
        Steps between samples of the observables; the sampling interval is
        ``sample_every * dt``.
    dt : float
        SPV integration time step.
    seed : int
        Sweep seed, ``0 .. 2**64 - 1``; a point's generator is seeded by
        :func:`point_seed`.
    options : dict
        Recorded with the spec (free-form notes); not used by the runs.

    Notes
    -----
    The model parameters not swept (``ka``, ``kp``, ``mu``) and the defaults
    of the swept ones and of ``dt`` are those of :class:`tfminfer.spv.Params`,
    and every value is checked as the ``Params`` field it becomes; a point
    runs with :meth:`params`.
    """

    v0: tuple = (_DEFAULT.v0,)
    p0: tuple = (_DEFAULT.p0,)
    dr: tuple = (_DEFAULT.dr,)
    a0: tuple = (_DEFAULT.a0,)
    n_cells: int = 100
    mean_area: float = 1.0
    n_steps: int = 100_000
    relax_steps: int = 10_000
    sample_every: int = 50
    dt: float = _DEFAULT.dt
    seed: int = 0
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        # each value is checked, and made a float, as the Params field it becomes
        for name in ("v0", "p0", "dr", "a0"):
            values = tuple(getattr(Params(**{name: v}), name)
                           for v in np.atleast_1d(getattr(self, name)).tolist())
            if not values:
                raise InputError(f"sweep {name} needs at least one value")
            object.__setattr__(self, name, values)
        object.__setattr__(self, "dt", Params(dt=self.dt).dt)
        object.__setattr__(self, "mean_area",
                           positive_float(self.mean_area, "sweep mean_area", unit="length^2"))
        object.__setattr__(self, "seed", check_seed(self.seed, "sweep seed"))
        object.__setattr__(self, "n_cells", check_n_cells(self.n_cells, "sweep n_cells"))
        for name, low in (("n_steps", 1), ("relax_steps", 0), ("sample_every", 1)):
            object.__setattr__(self, name,
                               positive_int(getattr(self, name), f"sweep {name}", minimum=low))
        if self.n_steps // self.sample_every < 20:
            raise InputError(f"n_steps / sample_every = {self.n_steps // self.sample_every} "
                             "samples is too few for correlations; sample more often or run "
                             "longer (at least 20 samples)")

    def points(self):
        """Every grid point as a dict of its parameters and the sweep seed, in a fixed order."""
        grid = itertools.product(self.v0, self.p0, self.dr, self.a0)
        return [{"v0": v0, "p0": p0, "dr": dr, "a0": a0, "seed": self.seed}
                for v0, p0, dr, a0 in grid]

    def params(self, point) -> Params:
        """The SPV parameters of one grid point (a dict from :meth:`points`)."""
        return Params(v0=point["v0"], p0=point["p0"], dr=point["dr"], a0=point["a0"],
                      dt=self.dt)


def _run_point_task(task):
    return run_point(*task)


def point_seed(point):
    """Seed entropy of one point: the sweep seed and the exact bits of its parameters.

    Ten 32-bit words (the seed's two, then the float64 bit patterns of v0, p0,
    dr and a0), a fixed-width encoding, so two different points never share a
    stream; the same parameters give the same stream whatever grid they
    belong to.
    """
    seed = int(point["seed"])
    values = np.array([point[k] for k in ("v0", "p0", "dr", "a0")], dtype="<f8")
    return [seed & 0xFFFFFFFF, seed >> 32] + values.view("<u4").tolist()


def _lagrangian_vertices(network, cells):
    """Vertices of the given cells, one array per patch."""
    owner = network.cell_of_corner
    return [np.unique(network.cell_vertices[np.isin(owner, c)]) for c in cells]


def sample_run(state, params, n_steps, *, sample_every, rng, n_patches=7):
    """Run from ``state`` and sample what :func:`observe` needs every ``sample_every`` steps.

    The ``n_patches`` circular patches (radius 0.1 L) are placed at random
    from ``rng``; the Lagrangian patches hold the cells inside them at the start.

    Returns
    -------
    dict of ndarray
        ``disp``, ``pol (F, N, 2)``, ``areas``, ``perims (F, N)``, ``stress
        (F, 2, 2)``, ``euler``, ``lagrange (F, P, 2)``.
    """
    box = state.box
    radius = 0.1 * float(np.sqrt(np.prod(box)))
    centres = rng.random((n_patches, 2)) * box
    start_cells = patch_members(state.positions, centres, radius, box=box)
    samples = {"disp": [], "pol": [], "areas": [], "perims": [], "stress": [],
               "euler": [], "lagrange": []}

    def sample(s):
        net = spv.to_network(s)
        shape = st.shape_stress(net, ka=params.ka, kp=params.kp, a0=params.a0, p0=params.p0)
        t = vertex_tractions(net, shape.pressure, shape.edge_tension)
        samples["disp"].append(s.displacements.copy())
        samples["pol"].append(s.polarity)
        samples["areas"].append(shape.areas)
        samples["perims"].append(shape.perimeters)
        samples["stress"].append(st.tissue_stress(net, shape.stress).tensor)
        euler = patch_members(net.vertices, centres, radius, box=net.box)
        samples["euler"].append(patch_means(t, euler))
        samples["lagrange"].append(patch_means(t, _lagrangian_vertices(net, start_cells)))

    spv.run(state, params, n_steps, on_chunk=sample, chunk=sample_every)
    return {k: np.array(v) for k, v in samples.items()}


def run_point(point, spec: SweepSpec) -> dict:
    """Simulate one grid point and reduce it to a row of observables."""
    params = spec.params(point)
    rng = np.random.default_rng(point_seed(point))
    state = spv.init(spec.n_cells, params, rng=rng,
                     box=float(np.sqrt(spec.n_cells * spec.mean_area)))
    state = spv.run(state, params, spec.relax_steps)
    samples = sample_run(state, params, spec.n_steps, sample_every=spec.sample_every, rng=rng)
    area = float(np.prod(state.box))
    row = dict(point)
    row.update(observe(samples, params=params, interval=spec.sample_every * spec.dt,
                       area=area))
    row.update({"n_cells": spec.n_cells, "area": area,
                "n_steps": spec.n_steps,
                "relax_steps": spec.relax_steps, "sample_every": spec.sample_every,
                "dt": spec.dt})
    return row


def _mean_err(series):
    """Mean and block error; the error is NaN when the series is too short for 5 blocks."""
    if len(series) < 5:
        return float(np.mean(series)), np.nan
    return block_mean(series)


def observe(samples, *, params, interval, area) -> dict:
    """Reduce sampled arrays of one run to the sweep's observables.

    Parameters
    ----------
    samples : dict of ndarray
        ``disp (F, N, 2)``, ``pol (F, N, 2)``, ``areas``, ``perims (F, N)``,
        ``stress (F, 2, 2)`` (interaction tissue stress), ``euler`` and
        ``lagrange (F, P, 2)`` patch tractions.
    params : spv.Params
    interval : float
        Time between samples [1/(mu ka a0)], ``sample_every * dt``.
    area : float
        Box area ``A_T`` [a0].

    Returns
    -------
    dict
        The observables of the module docstring, one value each.
    """
    n_frames = len(samples["disp"])
    # correlation times are searched over lags up to half the record: beyond it the
    # unbiased estimator averages so few time origins that its noise crosses any threshold
    half = n_frames // 2
    q, q_err = block_mean(rheology.shape_index_series(samples["areas"], samples["perims"]))
    lags, msd = rheology.msd(samples["disp"], interval=interval)
    try:
        d_eff = rheology.effective_diffusivity(lags, msd, v0=params.v0, dr=params.dr).d_eff \
            if params.v0 > 0 and params.dr > 0 else np.nan
    except InputError:
        d_eff = np.nan
    normal, _, shear = st.stress_components(samples["stress"])
    lag = max(1, int(round(10.0 / max(params.dr, 1e-12) / interval)))
    if lag < n_frames and params.v0 > 0:
        swim = st.swim_stress(samples["pol"], samples["disp"], v0=params.v0, mu=params.mu,
                              total_area=area, lag=lag)
        swim_n = st.stress_components(swim)[0]
        sigma_swim, swim_err = _mean_err(swim_n)
        # the error of the sum from the aligned sum series: int and swim fluctuations correlate
        total_err = _mean_err(normal[lag:] + swim_n)[1]
    else:
        sigma_swim, swim_err, total_err = np.nan, np.nan, np.nan
    sigma_int, int_err = block_mean(normal)
    row = {"q": q, "q_err": q_err, "d_eff": d_eff,
           "sigma_n_int": sigma_int, "sigma_n_int_err": int_err,
           "sigma_n_swim": sigma_swim, "sigma_n_swim_err": swim_err,
           "sigma_n_total": sigma_int + sigma_swim, "sigma_n_total_err": total_err}
    if params.v0 > 0 and params.dr > 0:
        gk = rheology.green_kubo_viscosity(shear, interval=interval, area=area, v0=params.v0,
                                           dr=params.dr, mu=params.mu, max_lag=half)
        row.update({"tau_m": np.nan if gk.correlation_time.value is None
                    else gk.correlation_time.value, "tau_m_reached": gk.reached,
                    "eta_eff": np.nan if gk.viscosity is None else gk.viscosity})
    else:
        row.update({"tau_m": np.nan, "tau_m_reached": False, "eta_eff": np.nan})
    for frame_name in ("euler", "lagrange"):
        corr = traction_autocorrelation(samples[frame_name], max_lag=half)
        t = np.arange(corr.size) * interval
        ct = rheology.correlation_time(t, corr, threshold=rheology.TRACTION_THRESHOLD)
        row[f"tau_traction_{frame_name}"] = np.nan if ct.value is None else ct.value
        row[f"tau_traction_{frame_name}_reached"] = ct.reached
    return row


def _read_done(path):
    if not path.exists():
        return pd.DataFrame()
    try:
        table = pd.read_csv(path)
    except Exception as exc:  # a corrupt table must not be silently overwritten
        raise InputError(f"{path}: not a readable sweep table ({exc}); move it away to start "
                         "afresh") from None
    missing = [k for k in _KEY if k not in table.columns]
    if missing:
        raise InputError(f"{path}: not a sweep table (no column {', '.join(missing)}); move it "
                         "away or choose another output file")
    # a grid of whole numbers reads back as integers: the parameters are floats
    return table.astype({k: float for k in ("v0", "p0", "dr", "a0")})


def _write(path, rows):
    table = pd.DataFrame(rows).sort_values(list(_KEY)).reset_index(drop=True)
    # the parameters round-trip exactly (repr), so a resumed sweep recognises its points
    for k in ("v0", "p0", "dr", "a0"):
        table[k] = table[k].map(lambda x: repr(float(x)))
    atomic_write_text(path, table.to_csv(index=False, float_format="%.10g"))


def run_sweep(spec: SweepSpec, *, out, workers=2, scheduler=None, progress=False):
    """Run every point of a sweep not yet in ``out`` and return the full table.

    Parameters
    ----------
    spec : SweepSpec
    out : path
        Results table (CSV); finished points found in it are not recomputed.
        A ``.json`` beside it records the spec and the observables' version
        (:data:`OBSERVABLES`); a table of another spec or version is refused.
    workers : int
        Local worker processes (ignored with ``scheduler``).
    scheduler : str or distributed.Client, optional
        A ``dask.distributed`` scheduler address (``tcp://host:8786``) or client;
        needs the optional ``dask`` extra.
    progress : bool
        Show a progress bar.

    Returns
    -------
    pandas.DataFrame
        One row per point.
    """
    workers = positive_int(workers, "workers", fix="give the number of local processes (>= 1)")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    spec_file = out.with_suffix(".json")
    description = {**asdict(spec), "observables": OBSERVABLES}
    if spec_file.exists():
        try:
            old = json.loads(spec_file.read_text())
        except ValueError:
            old = None
        if not isinstance(old, dict):
            raise InputError(f"{spec_file} (the record of the sweep in {out}) is not a JSON "
                             "object: it is not a tfminfer sweep; choose another output file")
        if old.get("observables") != OBSERVABLES:
            raise InputError(f"{out} was computed with other definitions of the observables "
                             f"(version {old.get('observables', 1)}, this tfminfer computes "
                             f"version {OBSERVABLES}); its rows cannot be resumed: choose "
                             "another output file")
        now = json.loads(json.dumps(description))
        if old != now:
            differ = ", ".join(f"{k}: {old.get(k)!r} there, {now.get(k)!r} now"
                               for k in sorted(set(old) | set(now)) if old.get(k) != now.get(k))
            raise InputError(f"{out} belongs to a different sweep ({spec_file}: {differ}); "
                             "choose another output file to run a new sweep")
    atomic_write_json(spec_file, description)
    done = _read_done(out)
    rows = done.to_dict("records")
    finished = {tuple(r[k] for k in _KEY) for r in rows}
    todo = [p for p in spec.points() if tuple(p[k] for k in _KEY) not in finished]
    bar = tqdm(total=len(todo), disable=not progress, unit="point")
    client, owned = connect(scheduler) if scheduler is not None else (None, False)
    try:
        for _, row in run_tasks(_run_point_task, [(p, spec) for p in todo],
                                workers=workers, client=client):
            rows.append(row)
            _write(out, rows)
            bar.update(1)
    finally:
        if owned:
            client.close()
    bar.close()
    if not done.empty and not todo:
        return done
    _write(out, rows)
    return _read_done(out)
