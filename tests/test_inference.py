"""Traction-based inference against exact answers.

Ground truth: shape-based pressures and tensions of SPV tissues and the exact
tractions they exert (vertex and gridded, themselves checked against finite
differences and an independent boundary integral in test_synthetic_tractions).
Noise-free inference must return the truth to round-off wherever the system
determines it; the rank analysis says where it does not.
"""

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from scipy import ndimage

from tests.networks import window_network
from tfminfer import InputError, raster, spv
from tfminfer import inference as inf
from tfminfer import stress as st
from tfminfer import vertexmodel as vm
from tfminfer.synthetic import experiment as ex
from tfminfer.synthetic import tractions as tr
from tfminfer.traction import TractionField

D = np.sqrt(4 / np.pi)  # mean diameter of unit-area cells


def tissue(n=36, seed=1, p0=3.8, steps=1000):
    params = spv.Params(p0=p0, v0=0.5, dr=0.1)
    state = spv.run(spv.init(n, params, rng=seed), params, steps)
    net = spv.to_network(state)
    return net, st.shape_stress(net, ka=1, kp=1, a0=1, p0=p0)


def rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def exact_field(net, truth, spacing_in_diameters):
    side = net.box[0]
    h = side / round(side / (spacing_in_diameters * D))
    return tr.grid_tractions(net, truth.pressure, truth.edge_tension, element_size=h)


@pytest.fixture(scope="module", params=["solid", "liquid"])
def paper_case(request):
    # The paper's Fig. 2 tissues (400 cells), moved for 2000 steps after a random start.
    case = ex.load_case(request.param, relax_steps=2000)
    exp = ex.make_experiment(case)
    return exp.frames[0]


def test_vertex_inference_is_exact(paper_case):
    net, truth = paper_case.network, paper_case.truth
    r = inf.infer(net, vertex_tractions=paper_case.vertex_tractions)
    assert rel(r.pressure, truth.pressure - truth.pressure.mean()) < 1e-8
    assert rel(r.cell_tension, truth.tension) < 1e-8
    assert "zero mean" in r.gauge
    # One tension per edge: 4N unknowns against 4N - 2 independent vertex equations
    # in a periodic tissue, so the edge model is underdetermined and says so.
    with pytest.warns(inf.InferenceWarning, match="too few"):
        inf.infer(net, vertex_tractions=paper_case.vertex_tractions, tension_model="edge")


@pytest.mark.parametrize("method", ["lsmr", "direct"])
def test_grid_inference_reproduces_shape_stresses(paper_case, method):
    net, truth = paper_case.network, paper_case.truth
    r = inf.infer(net, paper_case.exact_field, method=method)  # element side 0.5 diameters
    assert rel(r.pressure, truth.pressure - truth.pressure.mean()) < 1e-8
    assert rel(r.cell_tension, truth.tension) < 1e-8
    # Stresses depend on the pressure constant; compare with the truth in the same gauge.
    shift = truth.pressure.mean()
    n_inf, _, s_inf = st.stress_components(r.cell_stress)
    n_true, _, s_true = st.stress_components(truth.stress)
    assert rel(n_inf, n_true + shift) < 1e-8
    assert rel(s_inf, s_true) < 1e-8
    assert r.stderr_method == "exact" and np.all(np.isfinite(r.pressure_stderr))
    assert r.rank == 2 * net.n_cells - 1  # full rank but for the pressure gauge


def test_rank_transition_with_grid_spacing():
    # 36 cells: 2 x 36 unknowns, one pressure gauge, so full rank is 71.
    net, truth = tissue()
    errors = {}
    for spacing in (0.5, 0.7, 0.93, 1.3):
        field = exact_field(net, truth, spacing)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            r = inf.infer(net, field, method="pinv")
        errors[spacing] = (r.rank, rel(r.pressure, truth.pressure - truth.pressure.mean()),
                           any(issubclass(w.category, inf.InferenceWarning) for w in caught))
    assert errors[0.5][:1] == (71,) and errors[0.5][1] < 1e-10 and not errors[0.5][2]
    assert errors[0.7][0] == 71 and errors[0.7][1] < 1e-10
    # Near one diameter per element the equations no longer determine everything.
    assert errors[0.93][0] < 71 and errors[0.93][1] > 1e-3 and errors[0.93][2]
    assert errors[1.3][0] < 60 and errors[1.3][2]


def test_honeycomb_hides_a_uniform_tension():
    pos, box = spv.hexagonal_lattice(6, 6, cell_area=1.2)
    net = spv.to_network(spv.from_positions(pos, box))
    truth = st.shape_stress(net, ka=1, kp=1, a0=1, p0=3.5)
    field = tr.grid_tractions(net, truth.pressure, truth.edge_tension, element_size=box[0] / 24)
    np.testing.assert_allclose(field.tx, 0, atol=1e-12)  # regular hexagons are balanced
    with pytest.warns(inf.InferenceWarning, match="honeycomb"):
        r = inf.infer(net, field, method="pinv")
    # Rank 2 short of the unknowns: the pressure gauge and the uniform tension.
    assert r.rank == 2 * net.n_cells - 2
    # Minimum norm: the invisible part is 0.
    np.testing.assert_allclose(r.cell_tension, 0, atol=1e-12)
    # At the vertex level each regular hexagon also hides a Laplace mode
    # (dT = sqrt(3) l dPi / 2), one per cell.
    with pytest.warns(inf.InferenceWarning):
        v = inf.infer(net, vertex_tractions=np.zeros((net.n_vertices, 2)), method="pinv")
    assert v.rank == net.n_cells - 1
    # A ridge prior makes the problem well posed, and says so in the result.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ridge = inf.infer(net, field, method="pinv", regularization=1e-3, prior="ridge")
    assert ridge.regularization["prior"] == "ridge" and ridge.rank == 2 * net.n_cells
    # Without tractions the honeycomb is just as degenerate, and says so.
    with pytest.warns(inf.InferenceWarning, match="Laplace"):
        inf.infer(net)


def test_equilibrium_mode_recovers_relative_tensions():
    # An SPV tissue is balanced at its centres, not its vertices: relax the vertices.
    net, _ = tissue(n=100, seed=2, p0=3.7, steps=300)
    relaxed = vm.relax_vertices(net, ka=1, kp=1, a0=1, p0=3.7)
    truth = st.shape_stress(relaxed, ka=1, kp=1, a0=1, p0=3.7)
    for model, true_t in (("cell", truth.tension), ("edge", truth.edge_tension)):
        r = inf.infer(relaxed, tension_model=model)
        found = r.cell_tension if model == "cell" else r.edge_tension
        assert (r.cell_tension is None) == (model == "edge")
        assert found.mean() == pytest.approx(1.0, abs=1e-12)
        expect = true_t / true_t.mean()
        r2 = 1 - np.sum((found - expect) ** 2) / np.sum((expect - expect.mean()) ** 2)
        assert r2 > 0.99
        assert "scale" in r.gauge


def test_standard_errors_match_the_scatter_under_noise():
    net, truth = tissue(n=25, seed=3)
    field = exact_field(net, truth, 0.5)
    rng = np.random.default_rng(0)
    runs = []
    for _ in range(60):
        noisy = ex.add_traction_noise(field, snr=20.0, rng=rng)
        r = inf.infer(net, noisy, method="pinv")
        runs.append(r.cell_tension)
    scatter = np.std(runs, axis=0, ddof=1)
    reported = r.cell_tension_stderr
    assert r.stderr_method == "exact"
    # 60 realisations: the sample std has a relative error of ~9 %, the reported
    # error (from one realisation's residual) ~5 %; 30 % covers both at 3 sigma.
    assert np.median(reported / scatter) == pytest.approx(1.0, rel=0.3)


def test_regularisation_helps_a_coarse_grid():
    # 100 cells, 7 x 7 elements: 98 equations for 200 unknowns.
    net, truth = tissue(n=100, seed=4)
    field = exact_field(net, truth, 1.2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", inf.InferenceWarning)
        plain = inf.infer(net, field, method="pinv")
    results = {}
    for rule in ("gcv", "lcurve"):
        r = inf.infer(net, field, regularization=rule, method="lsmr", uncertainty="none")
        assert r.regularization["rule"] == rule and r.regularization["weight"] > 0
        results[rule] = r
    n_true = st.stress_components(truth.stress)[0] + truth.pressure.mean()

    def r2(result):
        n_inf = st.stress_components(result.cell_stress)[0]
        ok = np.isfinite(st.stress_components(plain.cell_stress)[0])
        resid = n_inf[ok] - n_true[ok]
        return 1 - np.sum(resid**2) / np.sum((n_true[ok] - n_true[ok].mean()) ** 2)

    assert np.isfinite(results["gcv"].pressure).all()  # the prior determines every cell
    assert r2(results["gcv"]) > r2(plain)
    assert r2(results["lcurve"]) > r2(plain)


def test_prior_pinned_cells_have_posterior_errors_and_are_flagged(monkeypatch):
    # A grid of one element per cell leaves some pressures to the smoothness prior.
    net, truth = tissue(n=100, seed=4)
    field = ex.add_traction_noise(exact_field(net, truth, 1.0), snr=10,
                                  rng=np.random.default_rng(1))
    whole = inf.infer(net, field, regularization=0.05)
    assert whole.stderr_method == "exact"
    # The posterior includes the prior: no unknown reports a zero or missing error.
    assert np.all(whole.pressure_stderr > 0) and np.all(whole.cell_tension_stderr > 0)
    flagged = whole.prior_dominated
    assert 0 < flagged.sum() < net.n_cells
    # Without a prior nothing is decided by one (what the data leave open is the
    # minimum-norm part, said by the rank warning); it was all the rank-deficient cells.
    with pytest.warns(inf.InferenceWarning, match="rank"):
        plain = inf.infer(net, field, regularization=None)
    assert not plain.prior_dominated.any()
    res = whole.resolution
    assert np.all((res >= 0) & (res <= 1))
    # The effective number of unknowns the data fix is less than the unknowns.
    assert res.sum() < res.size
    # Above the dense limit the same posterior comes from blocks of cells with a
    # margin of two rings; conditioning on the rest of the tissue makes it
    # slightly low where the data leave long-range modes (a coarse grid, as
    # above: median 0.8 at weight 0.01), close where they do not (this grid).
    net, truth = tissue(n=144, seed=4)
    side = net.box[0]
    h = side / round(side / (0.5 * D))
    blurred = tr.blurred_grid_tractions(net, truth.pressure, truth.edge_tension,
                                        element_size=h, psf=0.25 * D)
    field = ex.add_traction_noise(blurred, snr=10, rng=np.random.default_rng(1))
    whole = inf.infer(net, field, regularization=0.2, psf=0.25 * D)
    monkeypatch.setattr(inf, "DENSE_LIMIT", 10)
    monkeypatch.setattr(inf, "POSTERIOR_BLOCK", 25)
    local = inf.infer(net, field, regularization=0.2, psf=0.25 * D, method="direct")
    assert local.stderr_method == "local posterior"
    ratio = local.pressure_stderr / whole.pressure_stderr
    assert np.median(ratio) == pytest.approx(1.0, abs=0.05)
    assert 0.9 < ratio.min() and ratio.max() < 1.1
    assert np.abs(local.resolution - whole.resolution).max() < 0.05
    assert whole.prior_dominated.sum() > 20
    assert np.mean(local.prior_dominated == whole.prior_dominated) > 0.95


def plain_local_posterior(system, a, prior_rows, weight):
    """The local posterior by whole-network masks per block (the plain reference)."""
    _, _, scale = inf._column_scale(sp.vstack([a, prior_rows]))
    d = sp.diags(scale)
    op, reg = (a @ d).tocsc(), (prior_rows @ d).tocsc()
    data = (op.T @ op).tocsr()
    normal = (data + weight**2 * (reg.T @ reg)).tocsr()
    net, n = system.network, normal.shape[0]
    owner = inf._column_cells(system)
    centres = inf.cell_centroids(net)
    side = np.sqrt(inf.POSTERIOR_BLOCK * inf.cell_areas(net).mean())
    key = np.floor((centres - centres.min(axis=0)) / side).astype(np.int64)
    block_of_cell = key[:, 0] * (key[:, 1].max() + 1) + key[:, 1]
    ec = net.edge_cells[(net.edge_cells >= 0).all(axis=1)]
    adjacency = sp.csr_matrix((np.ones(2 * len(ec)), (np.r_[ec[:, 0], ec[:, 1]],
                                                       np.r_[ec[:, 1], ec[:, 0]])),
                              shape=(net.n_cells, net.n_cells))
    variance, resolution = np.zeros(n), np.zeros(n)
    for b in np.unique(block_of_cell):
        near = block_of_cell == b
        for _ in range(inf.POSTERIOR_RINGS):
            near = near | (adjacency @ near.astype(float) > 0)
        block = np.flatnonzero(np.append(near, False)[owner].any(axis=1) & (scale > 0))
        core = block_of_cell[owner[block, 0]] == b
        if not core.any():
            continue
        nb = normal[block][:, block].toarray()
        val, vec = np.linalg.eigh(nb)
        keep = val > val.max() * nb.shape[0] * np.finfo(float).eps
        inv = (vec[:, keep] / val[keep]) @ vec[:, keep].T
        db = data[block][:, block].toarray()
        variance[block[core]] = np.diag(inv)[core]
        resolution[block[core]] = np.einsum("ij,ji->i", inv[core], db[:, core])
    return variance * scale**2, np.clip(resolution, 0.0, 1.0)


@pytest.mark.parametrize("tension_model", ["cell", "edge"])
def test_local_posterior_equals_the_plain_block_masks(monkeypatch, tension_model):
    """Blocks gathered from index lists (cost per block: its own size) give the posterior of
    whole-network masks per block, to round-off (1e-9 relative: the two eigen-solvers'
    rounding on blocks of condition up to ~1e4)."""
    net, truth = tissue(n=144, seed=4)
    side = net.box[0]
    h = side / round(side / (0.5 * D))
    field = ex.add_traction_noise(
        tr.blurred_grid_tractions(net, truth.pressure, truth.edge_tension, element_size=h,
                                  psf=0.25 * D), snr=10, rng=np.random.default_rng(1))
    monkeypatch.setattr(inf, "POSTERIOR_BLOCK", 25)
    system = inf.grid_system(net, field, tension_model=tension_model, psf=0.25 * D)
    prior_rows = inf._prior_matrix(system, "smooth")
    variance, resolution = inf._local_posterior(system, system.matrix, prior_rows, 0.2)
    ref_variance, ref_resolution = plain_local_posterior(system, system.matrix, prior_rows, 0.2)
    assert len(list(inf._posterior_blocks(system, np.ones(system.shape[1], bool)))) > 4
    assert np.abs(variance - ref_variance).max() <= 1e-9 * np.abs(ref_variance).max()
    assert np.abs(resolution - ref_resolution).max() <= 1e-9


def test_gcv_on_a_central_window_picks_the_whole_systems_weight(monkeypatch):
    net, truth = tissue(n=144, seed=2)
    field = ex.add_traction_noise(exact_field(net, truth, 0.5), snr=5,
                                  rng=np.random.default_rng(2))
    full = inf.infer(net, field, regularization="gcv", uncertainty="none")
    assert "window_unknowns" not in full.regularization
    monkeypatch.setattr(inf, "GCV_WINDOW", 150)
    window = inf.infer(net, field, regularization="gcv", uncertainty="none")
    assert window.regularization["window_unknowns"] <= 150
    # The weights are on a grid of 5 per decade; the window's noise and data
    # density are the tissue's, so its choice lands on the same step (measured for
    # windows of 150-250 unknowns; prior rows cut by the window's edge, kept as
    # ridge rows, had moved it by two steps).
    ratio = window.regularization["weight"] / full.regularization["weight"]
    assert 10 ** -0.1 < ratio < 10 ** 0.1


def test_cropped_field_of_view_uses_only_known_elements():
    net, truth = tissue(n=144, seed=5)
    field = exact_field(net, truth, 0.5)
    sub, keep = window_network(net, 1.0, net.box[0] - 1.0)
    r = inf.infer(sub, field, outside="unknown", method="pinv")
    d = r.system.diagnostics
    assert d["elements_dropped_unknown_outside"] > 0 and d["elements_without_tissue"] > 0
    assert r.uncertain.any() and not r.uncertain.all()
    inner = ~r.uncertain
    # Tensions are absolute; pressures are known up to one constant over the window.
    assert rel(r.cell_tension[inner], truth.tension[keep][inner]) < 1e-8
    p_true = truth.pressure[keep]
    p_inf = r.pressure
    assert rel(p_inf[inner] - p_inf[inner].mean(), p_true[inner] - p_true[inner].mean()) < 1e-8


def test_border_cells_without_redundancy_are_left_out(monkeypatch):
    # Elements of 0.7 diameters leave some cells of the window's border ring with
    # as many rows as unknowns: they would fit those rows exactly whatever the rest.
    net, truth = tissue(n=144, seed=1)
    field = ex.add_traction_noise(exact_field(net, truth, 0.7), snr=10,
                                  rng=np.random.default_rng(3))
    sub, _ = window_network(net, 1.0, net.box[0] - 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", inf.InferenceWarning)
        kept = inf.infer(sub, field, outside="unknown", method="pinv")
        monkeypatch.setattr(inf, "_drop_unchecked_cells", lambda op, keep, *a: keep)
        every = inf.infer(sub, field, outside="unknown", method="pinv")
    left_out = ~np.isfinite(kept.cell_tension)
    assert kept.system.diagnostics["cells_without_redundancy"] == 3
    # (The third has a pressure but no tension column either way.) Without the rule
    # one of them reports a tension of 351 +- 1104 and a pressure of 569: noise fitted exactly.
    assert (left_out & np.isfinite(every.cell_tension)).sum() == 2
    assert kept.uncertain[left_out].all()
    # Their rows are absorbed by their own two unknowns, so leaving them out changes
    # no other cell's least-squares value (round-off of the pseudo-inverse).
    both = np.isfinite(kept.cell_tension)
    np.testing.assert_allclose(kept.cell_tension[both], every.cell_tension[both], rtol=1e-9,
                               atol=1e-9 * np.abs(every.cell_tension[both]).max())


def colony(n=144, seed=6):
    """A free colony: the cells of a window of an SPV tissue, surrounded by medium."""
    net, _ = tissue(n=n, seed=seed)
    sub, _ = window_network(net, 1.0, net.box[0] - 1.0)
    truth = st.shape_stress(sub, ka=1, kp=1, a0=1, p0=3.8)
    origin = sub.vertices.min(axis=0) - 3.0
    shape = tuple(int(s) for s in np.ceil((sub.vertices.max(axis=0) - origin + 3.0) / 0.5))
    field = tr.grid_tractions(sub, truth.pressure, truth.edge_tension, element_size=0.5,
                              origin=origin, shape=shape[::-1])
    return sub, truth, field


def test_free_colony_pressures_are_absolute():
    sub, truth, field = colony()
    r = inf.infer(sub, field, outside="medium", method="direct")
    assert "medium" in r.gauge
    assert rel(r.pressure, truth.pressure) < 1e-8
    assert rel(r.cell_tension, truth.tension) < 1e-8
    # The mean stress of a free colony is minus the first moment of its tractions;
    # on the grid the moment uses element centres, an O(h / size) = 5 % quadrature.
    moment = -field.first_moment(origin=(0.0, 0.0)) / r.tissue_stress.area
    np.testing.assert_allclose(r.tissue_stress.tensor, moment.T, atol=0.05 * np.abs(moment).max())


@pytest.mark.parametrize("sigma", [0.5, 1.0])
def test_blurred_colony_tractions_are_reassigned_from_the_medium(sigma):
    sub, truth, field = colony()
    blurred = ex.smooth_tractions(field, sigma=sigma, periodic=False)
    n_true = st.tissue_stress(sub, truth.stress).normal
    kept = inf.infer(sub, blurred, outside="medium", method="direct")
    dropped = inf.infer(sub, blurred, outside="medium", method="direct", medium_reach=0.0)
    d = kept.system.diagnostics
    assert d["medium_elements_reassigned"] > 0 and "moment_rows" in d
    # Dropping the medium's share biases the mean stress low (by ~2x); keeping it,
    # with the first-moment rows, recovers it to the grid quadrature (~5 %).
    assert kept.tissue_stress.normal == pytest.approx(n_true, rel=0.06)
    assert dropped.tissue_stress.normal < 0.7 * n_true
    moment = -0.5 * np.trace(blurred.first_moment(origin=(0.0, 0.0))) / kept.tissue_stress.area
    assert kept.tissue_stress.normal == pytest.approx(moment, rel=0.06)


@pytest.mark.parametrize("psf", [0.0, 0.5])
def test_tractions_missing_over_the_tissue_are_refused(psf):
    # NaN over the colony and two elements around it, valid zeros beyond: before, the
    # solve ran on the medium alone (every cell NaN and a tissue area of 1 invented,
    # or, with a prior, every value 0).
    sub, truth, field = colony()
    g = field.grid
    inside = raster.cells_on_grid(sub, spacing=g.spacing, shape=g.shape, origin=g.origin) >= 0
    hidden = ndimage.binary_dilation(inside, iterations=2)
    blank = TractionField(x=field.x, y=field.y, tx=np.where(hidden, np.nan, field.tx),
                          ty=np.where(hidden, np.nan, field.ty),
                          element_size=field.element_size, length_unit="sim",
                          traction_unit="sim")
    with pytest.raises(InputError, match="no traction element over the tissue"):
        inf.infer(sub, blank, psf=psf, regularization="auto")


def test_a_corrupt_traction_spike_is_refused():
    sub, truth, field = colony()
    tx = field.tx.copy()
    tx[10, 10] = 1e300
    spiked = TractionField(x=field.x, y=field.y, tx=tx, ty=field.ty,
                           element_size=field.element_size, length_unit="sim",
                           traction_unit="sim")
    with pytest.raises(InputError, match="times the median"):
        inf.infer(sub, spiked)


def test_bad_inputs_are_clear():
    net, truth = tissue(n=25, seed=7, steps=100)
    field = exact_field(net, truth, 0.5)
    far = TractionField(x=field.x + 1000, y=field.y, tx=field.tx, ty=field.ty,
                        element_size=field.element_size, length_unit="sim", traction_unit="sim")
    sub, _ = window_network(net, 0.5, net.box[0] - 0.5)
    with pytest.raises(InputError, match="does not overlap"):
        inf.infer(sub, far)
    um = TractionField(x=field.x, y=field.y, tx=field.tx, ty=field.ty,
                       element_size=field.element_size, length_unit="um", traction_unit="Pa")
    with pytest.raises(InputError, match="length unit"):
        inf.infer(net, um)
    nan = TractionField(x=field.x, y=field.y, tx=np.full(field.shape, np.nan), ty=field.ty,
                        element_size=field.element_size, length_unit="sim", traction_unit="sim")
    with pytest.raises(InputError, match="no valid element"):
        inf.infer(net, nan)
    with pytest.raises(InputError, match="tension_model"):
        inf.infer(net, field, tension_model="junction")
    with pytest.raises(InputError, match="method"):
        inf.infer(net, field, method="magic")
    with pytest.raises(InputError, match="either"):
        inf.infer(net, field, vertex_tractions=np.zeros((net.n_vertices, 2)))


def blurred_system(n, seed, tension_model="cell", steps=1000):
    """A tissue's grid system: tractions at half a diameter blurred by a quarter, SNR 10."""
    net, truth = tissue(n=n, seed=seed, steps=steps)
    side = net.box[0]
    h = side / round(side / (0.5 * D))
    field = ex.add_traction_noise(
        tr.blurred_grid_tractions(net, truth.pressure, truth.edge_tension, element_size=h,
                                  psf=0.25 * D), snr=10, rng=np.random.default_rng(seed))
    return inf.grid_system(net, field, tension_model=tension_model, psf=0.25 * D)


@pytest.mark.parametrize(("tension_model", "prior"),
                         [("cell", "smooth"), ("edge", "smooth"), ("cell", "ridge")])
def test_two_level_cg_finds_the_lsmr_and_direct_minimiser(monkeypatch, tension_model, prior):
    """Conjugate gradients with the tile + aggregate preconditioner solve the same
    regularised least squares as LSMR and the sparse direct solve. 1e-8 relative to the
    largest unknown: LSMR stops at a relative change of 1e-12, the conjugate gradients at a
    relative residual of 1e-11 of the scaled normal equations (measured 2e-10 to 5e-9 from
    LSMR at 5 000-20 000 cells), the direct solve is refined to round-off."""
    system = blurred_system(144, 4, tension_model)
    monkeypatch.setattr(inf, "TILE_CELLS", 8)
    monkeypatch.setattr(inf, "AGGREGATE_CELLS", 30)
    kwargs = {"regularization": 0.2, "prior": prior, "uncertainty": "none"}
    lsmr, lsmr_info = inf.solve(system, **kwargs)
    direct, _ = inf.solve(system, method="direct", **kwargs)
    monkeypatch.setattr(inf, "TWO_LEVEL_MIN", 0)
    cg, cg_info = inf.solve(system, **kwargs)
    assert lsmr_info["solver"] == "LSMR" and cg_info["solver"] == "two-level CG"
    assert cg_info["stop"] == 0 and cg_info["coarse_unknowns"] > 12
    assert np.isfinite(cg).all()
    scale = np.abs(direct).max()
    assert np.abs(cg - direct).max() <= 1e-8 * scale
    assert np.abs(cg - lsmr).max() <= 1e-8 * scale
    # The periodic tissue's pressures keep the zero-mean gauge (a ridge prior fixes the
    # mean itself, and the projection then removes it, as after LSMR).
    c = system.network.n_cells
    assert abs(cg[:c].mean()) <= 1e-12 * scale


def test_two_level_cg_on_a_free_colony_and_without_a_prior(monkeypatch):
    """A free colony (medium pressure 0: no gauge) gives the direct solve's answer; without
    regularisation the system may be singular beyond its gauge and keeps LSMR."""
    sub, truth, field = colony()
    monkeypatch.setattr(inf, "TWO_LEVEL_MIN", 0)
    monkeypatch.setattr(inf, "AGGREGATE_CELLS", 30)
    system = inf.grid_system(sub, ex.add_traction_noise(field, snr=10,
                                                        rng=np.random.default_rng(5)))
    cg, info = inf.solve(system, regularization=0.1, uncertainty="none")
    direct, _ = inf.solve(system, method="direct", regularization=0.1, uncertainty="none")
    assert info["solver"] == "two-level CG"
    assert np.abs(cg - direct).max() <= 1e-8 * np.abs(direct).max()
    _, plain = inf.solve(system, uncertainty="none")
    assert plain["solver"] == "LSMR"


def test_two_level_cg_leaves_a_mode_no_prior_fixes_to_lsmr(monkeypatch):
    """On a regular honeycomb a uniform tension exerts no force and the smoothness prior
    does not see it either: the coarse system is singular and the minimum-norm LSMR
    answers (the invisible uniform tension 0)."""
    pos, box = spv.hexagonal_lattice(12, 12, cell_area=1.2)
    net = spv.to_network(spv.from_positions(pos, box))
    truth = st.shape_stress(net, ka=1, kp=1, a0=1, p0=3.5)
    field = tr.grid_tractions(net, truth.pressure, truth.edge_tension, element_size=box[0] / 48)
    monkeypatch.setattr(inf, "TWO_LEVEL_MIN", 0)
    x, info = inf.solve(inf.grid_system(net, field), regularization=0.1, uncertainty="none")
    assert info["solver"] == "LSMR"
    assert abs(x[net.n_cells:].mean()) < 1e-9


def test_two_level_cg_iterations_do_not_grow_with_the_tissue(monkeypatch):
    """The coarse level carries the long-wavelength modes that made LSMR's iterations grow
    as sqrt(C) (326 / 598 / ~1 250 at 5 000 / 20 000 / 80 000 cells): from 200 to 3 000
    cells the conjugate gradients' count stays within a quarter (42 and 48; 48-50 at 5 000 and
    20 000 cells), while LSMR's grows by half at least."""
    monkeypatch.setattr(inf, "TWO_LEVEL_MIN", 0)
    counts = {}
    for n in (200, 3000):
        system = blurred_system(n, 1, steps=200)
        _, cg = inf.solve(system, regularization=0.2, uncertainty="none")
        x, lsmr = inf._lsmr(system.matrix, system.rhs,
                            damp_rows=inf._prior_matrix(system, "smooth"), weight=0.2,
                            cell_pairs=n)
        counts[n] = cg["iterations"], lsmr["iterations"]
    assert counts[3000][0] <= 1.25 * counts[200][0]
    assert counts[3000][1] >= 1.5 * counts[200][1]


def test_pressures_only_the_prior_reaches_share_the_gauge(monkeypatch):
    """Elements of 1.5 diameters leave six cells to the smoothness prior alone; the
    uniform pressure over all determined cells is then the null mode, and the zero-mean
    gauge over all of them makes LSMR and the two-level solve agree (1e-8, their tolerances
    as above); with the gauge over the data's cells only they differed by 0.26 of the largest
    value on a 2048^2 frame, through an offset of the prior's cells that depends on the
    solver's scaling; the direct solve agrees too."""
    net, truth = tissue(n=100, seed=4)
    field = ex.add_traction_noise(exact_field(net, truth, 1.5), snr=10,
                                  rng=np.random.default_rng(1))
    system = inf.grid_system(net, field)
    prior_only = inf._column_scale(system.matrix)[1] == 0
    assert prior_only[:net.n_cells].any()
    monkeypatch.setattr(inf, "AGGREGATE_CELLS", 30)
    lsmr, _ = inf.solve(system, regularization=0.05, uncertainty="none")
    monkeypatch.setattr(inf, "TWO_LEVEL_MIN", 0)
    cg, info = inf.solve(system, regularization=0.05, uncertainty="none")
    assert info["solver"] == "two-level CG"
    scale = np.abs(lsmr).max()
    assert np.abs(cg - lsmr).max() <= 1e-8 * scale
    assert abs(lsmr[:net.n_cells].mean()) <= 1e-12 * scale
    # The direct solve scales by the regularised columns too (by the data's alone it set
    # the prior's cells to 0).
    direct, _ = inf.solve(system, method="direct", regularization=0.05, uncertainty="none")
    assert np.abs(direct - lsmr).max() <= 1e-8 * scale
