"""Shape-only inference against exact equilibria: Maxwell's reciprocal tensions of a
Voronoi tiling, a double bubble with unequal tensions solved in closed form, and
foams relaxed by Surface Evolver."""

from pathlib import Path

import numpy as np
import pytest

from tests.networks import window_network
from tfminfer import CellNetwork, InputError, inference, spv
from tfminfer import shape_inference as si
from tfminfer.forcebalance import grid_for, grid_operator, vertex_operator
from tfminfer.io import read_surface_evolver
from tfminfer.network import Outside, minimum_image


def interior(net):
    """Edges with a cell on both sides: the ones whose mean tension sets the scale."""
    return (net.edge_cells >= 0).all(axis=1)


def voronoi_tissue(n, seed):
    state = spv.init(n, spv.Params(), rng=seed)
    return spv.to_network(state), state.positions


def maxwell_tensions(net, centres):
    """Edge tensions |r_i - r_j| (minimum image): a Voronoi edge is perpendicular to the
    line between its cells' centres, so at every vertex the three tensions, each along
    its edge, are a triangle of those lines turned by 90 degrees and add up to zero."""
    left, right = net.edge_cells.T
    return np.hypot(*minimum_image(centres[left] - centres[right], net.box).T)


def test_voronoi_tensions_are_recovered_exactly():
    net, centres = voronoi_tissue(80, seed=4)
    truth = maxwell_tensions(net, centres)
    r = si.infer_from_shape(net)
    # Exact data, dense SVD: machine precision up to the conditioning of the system.
    np.testing.assert_allclose(r.edge_tension, truth / truth.mean(), rtol=1e-9)
    assert r.rank_deficiency == 0 and r.singular_values[0] < 1e-12 * r.singular_values[-1]
    assert np.nanmax(r.junction_residual) < 1e-12
    # Straight edges: no pressure differences; periodic, no medium: zero-mean gauge.
    np.testing.assert_allclose(r.pressure, 0.0, atol=1e-12)
    assert "zero mean" in r.gauge
    assert np.nanmax(r.edge_tension_stderr) < 1e-9  # no residual, no uncertainty


def test_sparse_and_dense_solvers_agree(monkeypatch):
    net, centres = voronoi_tissue(60, seed=7)
    dense = si.infer_from_shape(net)
    monkeypatch.setattr(si, "DENSE_LIMIT", 10)
    sparse = si.infer_from_shape(net)
    np.testing.assert_allclose(sparse.edge_tension, dense.edge_tension, rtol=1e-8)
    assert np.isnan(sparse.edge_tension_stderr).all()  # no covariance without the SVD


def test_sparse_young_laplace_equals_the_dense_pressures(monkeypatch):
    """Curved edges beside a medium (absolute gauge): the factorised normal equations give
    the pseudo-inverse's pressures (to the 1e-12 ridge's ~1e-9)."""
    from tfminfer.io import read_surface_evolver

    net = read_surface_evolver(Path(__file__).parent / "data" / "evolver_foams"
                               / "disc60_curved_h02.dmp").network
    tension = np.ones(net.n_edges)
    dense = si._young_laplace(net, tension)
    monkeypatch.setattr(si, "DENSE_LIMIT", 10)
    sparse = si._young_laplace(net, tension)
    assert "absolute" in dense[3] and np.ptp(dense[0]) > 0
    np.testing.assert_allclose(sparse[0], dense[0], rtol=0, atol=1e-8 * np.abs(dense[0]).max())
    np.testing.assert_allclose(sparse[2], dense[2], rtol=0, atol=1e-8 * np.abs(dense[0]).max())


def test_standard_errors_follow_the_scatter_of_noisy_vertices():
    net, centres = voronoi_tissue(40, seed=2)
    rng = np.random.default_rng(5)
    runs, reported = [], []
    for _ in range(60):
        moved = CellNetwork(net.vertices + rng.normal(0, 2e-3, net.vertices.shape), net.edges,
                            net.edge_cells, net.cell_offsets, net.cell_vertices,
                            net.cell_edges, box=net.box)
        r = si.infer_from_shape(moved)
        runs.append(r.edge_tension)
        reported.append(r.edge_tension_stderr)
    scatter = np.std(runs, axis=0, ddof=1)
    ratio = np.median(np.mean(reported, axis=0) / scatter)
    # The errors are first order in the residual and treat the rows as independent;
    # a moved vertex disturbs the rows of its neighbours too, which makes them
    # conservative (measured ~1.8 here). They must be the right size, not exact.
    assert 1.0 < ratio < 3.0, ratio


def double_bubble(t_left, t_right, t_middle, theta_middle):
    """Two cells in the medium, bounded by circular arcs through J+ = (0, 1), J- = (0, -1).

    Arc k, followed from J+ to J-, leaves J+ along (-sin a_k, -cos a_k): a_k is half the
    angle it subtends, signed (> 0 bulges to -x), its curvature sin(a_k) (signed as
    tfminfer's for the direction J+ -> J-) and its midpoint (-tan(a_k / 2), 0). Balance at
    J+: the three tension vectors close a triangle; Young–Laplace then gives the
    pressures, consistently because the x balance is sum_k T_k kappa_k = 0.
    """
    e = lambda a: np.array([np.sin(a), np.cos(a)])  # noqa: E731
    c = -t_middle * e(theta_middle)
    phi = np.arctan2(c[0], c[1])
    alpha = np.arccos((t_left**2 + t_middle**2 - t_right**2) / (2 * t_left * t_middle))
    a_left = np.angle(np.exp(1j * (phi - alpha)))  # wrapped into (-pi, pi]
    rest = c - t_left * e(a_left)
    a_right = np.arctan2(rest[0], rest[1])
    assert np.isclose(np.hypot(*rest), t_right) and a_left > 0 > a_right
    arcs = {"left": (a_left, t_left), "middle": (theta_middle, t_middle),
            "right": (a_right, t_right)}
    mids = {k: (-np.tan(a / 2), 0.0) for k, (a, _) in arcs.items()}
    # vertices: 0 J+, 1 J-, 2 left midpoint, 3 middle midpoint, 4 right midpoint
    vertices = np.array([(0.0, 1.0), (0.0, -1.0), mids["left"], mids["middle"], mids["right"]])
    net = CellNetwork.from_polygons(vertices, [0, 4, 8], [0, 2, 1, 3, 0, 3, 1, 4])
    arc_of_mid = {2: "left", 3: "middle", 4: "right"}
    kappa, tension = np.zeros(net.n_edges), np.zeros(net.n_edges)
    for k, (a, b) in enumerate(net.edges):
        mid = b if b >= 2 else a
        angle, t = arcs[arc_of_mid[mid]]
        # Both halves lie on the arc's circle; srce < trgt, so the edge runs J+ -> mid
        # (the arc's own direction) from vertex 0 and J- -> mid (against it) from 1.
        kappa[k] = np.sin(angle) * (1.0 if a == 0 else -1.0)
        tension[k] = t
    net = CellNetwork(net.vertices, net.edges, net.edge_cells, net.cell_offsets,
                      net.cell_vertices, net.cell_edges, edge_curvatures=kappa)
    pressure = np.array([t_left * np.sin(a_left), -t_right * np.sin(a_right)])
    return net, tension, pressure


@pytest.mark.parametrize("tensions, theta", [((1.0, 1.0, 1.0), 0.3), ((1.0, 1.3, 0.8), 0.4),
                                             ((1.4, 0.9, 1.1), -0.2)])
def test_double_bubble_tensions_and_pressures_are_exact(tensions, theta):
    net, truth_t, truth_p = double_bubble(*tensions, theta)
    assert (net.edge_outside[(net.edge_cells == -1).any(axis=1)] == Outside.MEDIUM).all()
    r = si.infer_from_shape(net)
    scale = truth_t[interior(net)].mean()  # the gauge: mean interior tension 1
    np.testing.assert_allclose(r.edge_tension, truth_t / scale, rtol=1e-10)
    # The medium around the bubble has pressure 0: pressures are absolute.
    np.testing.assert_allclose(r.pressure, truth_p / scale, rtol=1e-10, atol=1e-12)
    assert "absolute" in r.gauge
    np.testing.assert_allclose(r.laplace_residual, 0.0, atol=1e-12)


def test_cell_tension_model_on_a_honeycomb():
    positions, box = spv.hexagonal_lattice(6, 6)
    net = spv.to_network(spv.from_positions(positions, box))
    r = si.infer_from_shape(net, tension_model="cell")
    np.testing.assert_allclose(r.edge_tension, 1.0, rtol=1e-10)
    np.testing.assert_allclose(r.cell_tension, 0.5, rtol=1e-10)  # T_e = T_j + T_k


def test_field_of_view_cut_edges_are_not_trusted():
    net, centres = voronoi_tissue(120, seed=3)
    truth = maxwell_tensions(net, centres)
    sub, keep = window_network(net, 1.5, 8.5)
    sides = np.full(sub.cell_vertices.size, Outside.UNKNOWN)
    cut = CellNetwork.from_polygons(sub.vertices, sub.cell_offsets, sub.cell_vertices,
                                    cell_ids=sub.cell_ids, side_outside=sides)
    r = si.infer_from_shape(cut)
    outer = cut.edge_outside == Outside.UNKNOWN
    assert np.isnan(r.edge_tension[outer]).all()
    # Interior edges keep their exact relative tensions (matched through the cells).
    cells = np.asarray(keep)[cut.edge_cells[~outer]]
    expect = {tuple(sorted(p)): t for p, t in zip(map(tuple, net.edge_cells), truth,
                                                  strict=True)}
    true_inner = np.array([expect[tuple(sorted(c))] for c in cells])
    got = r.edge_tension[~outer]
    ok = np.isfinite(got)
    assert ok.mean() > 0.8  # edges whose both ends are cut junctions stay undetermined
    np.testing.assert_allclose(got[ok] / got[ok].mean(), true_inner[ok] / true_inner[ok].mean(),
                               rtol=1e-9)


def test_parts_without_a_common_junction_are_undetermined():
    # Two separate double bubbles: two independent scales; the larger part keeps its
    # exact relative tensions, the other is undetermined.
    small, _, _ = double_bubble(1.0, 1.0, 1.0, 0.3)
    big, truth, _ = double_bubble(1.0, 1.3, 0.8, 0.4)
    v = np.vstack([big.vertices, small.vertices + [10.0, 0.0]])
    net = CellNetwork.from_polygons(v, [0, 4, 8, 12, 16], np.concatenate(
        [big.cell_vertices, small.cell_vertices + big.n_vertices]))
    # Curvatures of the combined edges: the same arcs, matched by their end vertices.
    kappa = {tuple(e): k for e, k in zip(map(tuple, big.edges), big.edge_curvatures,
                                         strict=True)}
    kappa |= {(a + 5, b + 5): k for (a, b), k in zip(map(tuple, small.edges),
                                                     small.edge_curvatures, strict=True)}
    net = CellNetwork(net.vertices, net.edges, net.edge_cells, net.cell_offsets,
                      net.cell_vertices, net.cell_edges,
                      edge_curvatures=[kappa[tuple(e)] for e in net.edges])
    with pytest.warns(si.ShapeWarning, match="2 parts"):
        r = si.infer_from_shape(net)
    in_big = (net.edges < big.n_vertices).all(axis=1)
    assert np.isnan(r.edge_tension[~in_big]).all() and np.isnan(r.pressure[2:]).all()
    expect = {tuple(e): t for e, t in zip(map(tuple, big.edges), truth, strict=True)}
    true_big = np.array([expect[tuple(e)] for e in net.edges[in_big]])
    scale = true_big[interior(net)[in_big]].mean()
    np.testing.assert_allclose(r.edge_tension[in_big], true_big / scale, rtol=1e-10)


def test_bad_input():
    with pytest.raises(InputError, match="CellNetwork"):
        si.infer_from_shape("network")
    with pytest.raises(InputError, match="tension_model"):
        si.infer_from_shape(double_bubble(1, 1, 1, 0.3)[0], tension_model="vertex")
    # One square whose every side is the field of view's edge: no junction to trust.
    square = CellNetwork.from_polygons([[0, 0], [1, 0], [1, 1], [0, 1]], [0, 4], [0, 1, 2, 3],
                                       side_outside=np.full(4, Outside.UNKNOWN))
    with pytest.raises(InputError, match="no trusted junction"):
        si.infer_from_shape(square)


def test_a_free_double_bubble_has_no_mean_stress():
    # No traction on a free colony: sum_i A_i sigma_i = -integral x t dA = 0, with the
    # tensions integrated along the arcs and the areas between them.
    net, _, _ = double_bubble(1.0, 1.3, 0.8, 0.4)
    r = si.infer_from_shape(net)
    np.testing.assert_allclose(r.tissue_stress.tensor, 0.0, atol=1e-10)
    assert np.isfinite(r.cell_stress).all() and np.abs(r.cell_stress).max() > 0.1
    assert r.units.column("tension") == "tension_rel" and r.condition > 1


FOAMS = sorted((Path(__file__).parent / "data" / "evolver_foams").glob("*.dmp"))


@pytest.mark.parametrize("dump", FOAMS, ids=[p.stem for p in FOAMS])
def test_surface_evolver_foams_give_their_tensions_and_pressures(dump):
    # Foams relaxed by the real Surface Evolver (tests/data/README.md): their junctions
    # balance along the arc tangents to 3e-4 - 2e-2 of the mean tension and Young-Laplace
    # holds to ~1e-3, which bounds what the inference can match; measured errors are
    # 0.03-0.35 %, so 1 % leaves room for rounding without hiding a real loss.
    tissue = read_surface_evolver(dump)
    r = si.infer_from_shape(tissue.network)
    truth = tissue.edge_tension
    ok = np.isfinite(r.edge_tension)
    assert ok.all()
    scale = np.sum(r.edge_tension * truth) / np.sum(truth**2)
    assert np.median(np.abs(r.edge_tension / (scale * truth) - 1)) < 0.01
    ec = tissue.network.edge_cells
    inner = (ec >= 0).all(axis=1)
    dp = r.pressure[ec[inner, 0]] - r.pressure[ec[inner, 1]]
    dp_true = tissue.pressure[ec[inner, 0]] - tissue.pressure[ec[inner, 1]]
    assert np.corrcoef(dp, dp_true)[0, 1] > 0.999
    # The medium around the colony fixes the pressures absolutely, on the tensions' scale.
    # (inferred tensions = scale x true ones, so pressures = scale x true ones too).
    np.testing.assert_allclose(r.pressure, scale * tissue.pressure, rtol=0.01,
                               atol=0.002 * scale * np.abs(tissue.pressure).max())


def test_the_foams_are_there():
    assert len(FOAMS) >= 9  # the benchmark set of synthetic/evolver/make_foams.py


def test_the_traction_operators_see_an_arc_foam_in_balance():
    # With curved edges the vertex operator loads each end with the tangent tension and
    # the unbalanced pressure jump (P_left - P_right - T kappa) n l / 2: a double bubble
    # in Young-Laplace balance exerts no force anywhere, so its tractions vanish.
    net, tension, pressure = double_bubble(1.0, 1.3, 0.8, 0.4)
    unknowns = np.concatenate([pressure, tension])
    np.testing.assert_allclose(vertex_operator(net) @ unknowns, 0.0, atol=1e-12)
    op, outside = grid_operator(net, grid_for(net, element_size=0.25))
    # Element forces sum to the vertex forces: zero in total. Per element the chord loads
    # are not exactly where the arc is, so only the sum is exact.
    total = (op @ unknowns).reshape(-1, 2).sum(axis=0) + (outside @ unknowns)
    np.testing.assert_allclose(total, 0.0, atol=1e-12)


def test_on_straight_edges_shape_only_and_vertex_model_equilibria_agree():
    # Equal pressures, straight edges: the vertex model's equilibrium (tractions-free
    # inference.infer) and the junction balance are the same equations.
    net, centres = voronoi_tissue(50, seed=8)
    shape = si.infer_from_shape(net)
    vertex = inference.infer(net, tension_model="edge")
    np.testing.assert_allclose(vertex.edge_tension, shape.edge_tension, rtol=1e-8)


def _noisy_foam(dump, rng, *, sagitta, shift):
    """An Evolver foam as a measurement gives it: every curvature off by a sagitta error
    of std ``sagitta`` and every vertex moved by ``shift`` (both x the mean chord)."""
    tissue = read_surface_evolver(dump)
    net = tissue.network
    chord = np.hypot(*np.diff(net.vertices[net.edges], axis=1)[:, 0].T)
    mean = chord.mean()
    vertices = net.vertices + rng.normal(0, shift * mean, net.vertices.shape)
    kappa = net.edge_curvatures + 8 * rng.normal(0, sagitta * mean, net.n_edges) / chord**2
    limit = 1.9 / np.hypot(*np.diff(vertices[net.edges], axis=1)[:, 0].T)
    moved = CellNetwork(vertices, net.edges, net.edge_cells, net.cell_offsets,
                        net.cell_vertices, net.cell_edges,
                        edge_curvatures=np.clip(kappa, -limit, limit),
                        edge_outside=net.edge_outside)
    return moved, tissue


def _median_error(found, truth):
    scale = np.sum(found * truth) / np.sum(truth**2)
    return float(np.median(np.abs(found / (scale * truth) - 1)))


def test_the_joint_fit_recovers_tensions_the_measured_curvatures_blur():
    # Sagitta errors of 0.5 % of the mean chord (0.05 px on a 10 px edge) and junctions
    # off by 0.2 %: the measured arcs' tangents turn by ~1 degree on the shorter edges.
    # The joint fit takes each curvature from the pressures instead; through images it
    # halved the median error (docs/validation/shape_inference.md). Here, over eight
    # noise draws, it gave 0.45-1.0 times the measured arcs' error (0.62 overall): it
    # must not do worse on any draw, and cut the error by a quarter overall.
    dump = next(p for p in FOAMS if p.stem == "disc60_curved_h02")
    before, after = [], []
    for seed in range(8):
        net, tissue = _noisy_foam(dump, np.random.default_rng(seed), sagitta=5e-3, shift=2e-3)
        measured = si.infer_from_shape(net, curvatures="measured")
        joint = si.infer_from_shape(net)
        before.append(_median_error(measured.edge_tension, tissue.edge_tension))
        after.append(_median_error(joint.edge_tension, tissue.edge_tension))
        # The junctions balance along the fitted arcs: residuals no larger than with the
        # measured ones, though the fitted curvatures also answer to Young-Laplace.
        assert np.nanmedian(joint.junction_residual) < np.nanmedian(measured.junction_residual)
    assert np.all(np.array(after) <= 1.02 * np.array(before)), (before, after)
    assert sum(after) < 0.75 * sum(before), (before, after)


def test_the_joint_problems_jacobian_is_its_derivative():
    """The analytic Jacobian of the joint fit against central differences of its residual,
    on a noisy foam away from the solution (every block: tensions, pressures)."""
    dump = next(p for p in FOAMS if p.stem == "disc13_curved_h05")
    net, _ = _noisy_foam(dump, np.random.default_rng(3), sagitta=1e-2, shift=5e-3)
    for model in ("edge", "cell"):
        matrix, junctions = si.junction_system(net)
        cmap = si._tension_map(net, model)
        start = si.infer_from_shape(net, tension_model=model, curvatures="measured")
        unknowns = start.edge_tension if model == "edge" else start.cell_tension
        solved = np.isfinite(unknowns)
        gauge = np.asarray(cmap[interior(net)].sum(axis=0)).ravel() / interior(net).sum()
        problem = si._joint_problem(net, junctions, cmap, solved, unknowns, gauge,
                                    start.pressure)
        x = problem.start * (1 + 0.05 * np.random.default_rng(1).normal(size=problem.start.size))
        jac = problem.jacobian(x).toarray()
        h = 1e-6
        numeric = np.column_stack([(problem.residual(x + h * e) - problem.residual(x - h * e))
                                   / (2 * h) for e in np.eye(x.size)])
        # Central differences of a smooth residual: error ~h^2 x third derivatives.
        np.testing.assert_allclose(jac, numeric, atol=1e-6 * np.abs(numeric).max())


def test_arc_tangents_and_their_rates_match_closed_form_arcs_and_finite_differences():
    # The double bubble's arc k leaves J+ = vertex 0 along (-sin a_k, -cos a_k), and the
    # midpoint that ends its first half sits at (-tan(a_k / 2), 0).
    net, _, _ = double_bubble(1.0, 1.3, 0.8, 0.4)
    first = np.flatnonzero(net.edges[:, 0] == 0)
    angle = -2 * np.arctan(net.vertices[net.edges[first, 1], 0])
    tangents = si.arc_tangents(net, net.edge_curvatures)
    np.testing.assert_allclose(tangents[first, 0],
                               np.column_stack([-np.sin(angle), -np.cos(angle)]), atol=1e-12)
    tissue = read_surface_evolver(next(p for p in FOAMS if p.stem == "disc60_curved_h02"))
    foam = tissue.network
    _, rates = si.arc_tangents(foam, foam.edge_curvatures, rates=True)
    h = 1e-7
    numeric = (si.arc_tangents(foam, foam.edge_curvatures + h)
               - si.arc_tangents(foam, foam.edge_curvatures - h)) / (2 * h)
    np.testing.assert_allclose(rates, numeric, atol=1e-6 * np.abs(numeric).max())


def test_the_joint_standard_errors_follow_the_scatter_of_noisy_foams():
    dump = next(p for p in FOAMS if p.stem == "disc60_curved_h02")
    rng = np.random.default_rng(11)
    runs, reported = [], []
    for _ in range(30):
        net, _ = _noisy_foam(dump, rng, sagitta=5e-3, shift=2e-3)
        r = si.infer_from_shape(net)
        runs.append(r.edge_tension)
        reported.append(r.edge_tension_stderr)
    ratio = np.median(np.mean(reported, axis=0) / np.std(runs, axis=0, ddof=1))
    # First order in the residual, rows taken as independent: the right size, not exact
    # (0.83 of the scatter here; the measured-curvature errors above are ~1.8 times it).
    assert 0.5 < ratio < 3.0, ratio


def test_measured_curvatures_are_the_linear_estimate_and_bad_choices_are_refused():
    tissue = read_surface_evolver(FOAMS[0])
    a = si.infer_from_shape(tissue.network, curvatures="measured")
    b = si.infer_from_shape(tissue.network)
    # Exact shapes: the joint fit starts at the solution and stays there (this foam
    # balances to ~1e-4; measured change below 1e-4).
    np.testing.assert_allclose(b.edge_tension, a.edge_tension, rtol=1e-3)
    with pytest.raises(InputError, match="curvatures"):
        si.infer_from_shape(tissue.network, curvatures="fitted")


def test_the_joint_cell_model_ignores_the_curvatures_beyond_the_field_of_view():
    # Edges on the unknown outside carry no known tension (in the cell model one of their
    # cells is missing) and border no known pressure: their measured curvatures must not
    # move anything. Before, the joint fit took the missing side for the medium at 0.
    dump = next(p for p in FOAMS if p.stem == "disc60_curved_h02")
    net, _ = _noisy_foam(dump, np.random.default_rng(0), sagitta=5e-3, shift=2e-3)
    outside = net.edge_outside.copy()
    cut = np.flatnonzero(outside == Outside.MEDIUM)[:14]
    outside[cut] = Outside.UNKNOWN

    def with_cut_curvatures(kappa):
        curvatures = net.edge_curvatures.copy()
        curvatures[cut] = kappa
        return CellNetwork(net.vertices, net.edges, net.edge_cells, net.cell_offsets,
                           net.cell_vertices, net.cell_edges, edge_curvatures=curvatures,
                           edge_outside=outside)

    for model in ("edge", "cell"):
        a = si.infer_from_shape(with_cut_curvatures(0.0), tension_model=model)
        b = si.infer_from_shape(with_cut_curvatures(net.edge_curvatures[cut] + 0.3),
                                tension_model=model)
        np.testing.assert_allclose(b.edge_tension, a.edge_tension, rtol=1e-9)
        np.testing.assert_allclose(b.pressure, a.pressure, rtol=1e-9, atol=1e-12)


def test_cells_joined_only_among_themselves_get_a_gauge_or_keep_young_laplace():
    # Two pairs of interior cells whose other edges carry (nearly) no tension keep their
    # shared edge's Young-Laplace equation only: each pair's pressure offset is free.
    # Before, the offsets were held by the normal equations' ridge alone and their errors
    # came out ~1000. Now the largest such part (the whole tissue when there is no
    # medium) gets zero mean as a constraint, with errors of the usual size, and the
    # others keep their Young-Laplace pressures (and curvatures) instead of a constraint
    # each (10 000 Voronoi cells had 52 such parts).
    dump = next(p for p in FOAMS if p.stem == "disc60_curved_h02")
    net, _ = _noisy_foam(dump, np.random.default_rng(0), sagitta=5e-3, shift=2e-3)
    start = si.infer_from_shape(net, curvatures="measured")
    ec = net.edge_cells
    tension = start.edge_tension.copy()
    pairs, taken = [], set()
    for e in np.flatnonzero(net.edge_outside == Outside.INTERIOR):
        near = np.isin(ec, ec[e]).any(axis=1)
        if net.medium_edges[near].any() or taken & set(ec[near].ravel()):
            continue
        pairs.append((e, ec[e]))
        taken |= set(ec[near].ravel())
        tension[near & (np.arange(net.n_edges) != e)] = 0.01
        if len(pairs) == 2:
            break
    _, junctions = si.junction_system(net)
    cmap = si._tension_map(net, "edge")
    gauge = interior(net) / interior(net).sum()
    _, pressure, fitted, _, p_err = si._joint_fit(net, junctions, cmap, np.isfinite(tension),
                                                  tension, gauge, start.pressure)
    fitted_pairs = [np.isfinite(p_err[cells]).all() for _, cells in pairs]
    assert sorted(fitted_pairs) == [False, True]
    for (edge, cells), fit in zip(pairs, fitted_pairs, strict=True):
        if fit:
            assert abs(pressure[cells].mean()) < 1e-9
            assert np.all(p_err[cells] < 10 * np.nanmedian(p_err)), p_err[cells]
        else:
            np.testing.assert_array_equal(pressure[cells], start.pressure[cells])
            assert np.isnan(p_err[cells]).all() and fitted[edge] == net.edge_curvatures[edge]


def test_tensions_that_concentrate_on_a_few_edges_are_warned_about():
    # Out of equilibrium (10 000 Voronoi cells from labels) the smallest singular vector
    # can sit on a few edges, and "mean tension 1" then scales the rest to ~0 and those to
    # 7e18: the participation ratio (1 for equal tensions, 1/n for one) says so.
    positions, box = spv.hexagonal_lattice(6, 6)
    honeycomb = spv.to_network(spv.from_positions(positions, box))
    assert si._participation(si.infer_from_shape(honeycomb).edge_tension) == pytest.approx(1.0)
    concentrated = np.full(200, 1e-6)
    concentrated[:2] = 1.0
    assert si._participation(concentrated) == pytest.approx(1 / 100, rel=1e-6)
    concentrated[1:] = 0.0  # all on one of 200 edges: 1/200
    with pytest.warns(si.ShapeWarning, match="concentrate on a few edges"):
        si._warn_if_localised(np.append(concentrated, np.nan))
