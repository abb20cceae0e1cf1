"""Surface Evolver reader: topology, mapping of densities and pressures, syntax, errors.

The main fixture ``tests/data/evolver/three_cells.dmp`` is hand-made in the
syntax of a real Surface Evolver dump (see ``tests/data/README.md``): three
cells meet at vertex 1 = (0, 0); the junctions are vertices 1-4, the corners
5-7 of the outer boundary are degree-2 vertices, and every interface is
a chain of 2-4 pieces. Vertex coordinates are multiples of 0.5, so the
areas and the lengths along the straight vertical chain are exact in floating
point; the other expected values are computed from the coordinates with
``rtol=1e-12``. Variants of the file (syntax, damage) are written to
``tmp_path``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.test_shape_inference import double_bubble
from tfminfer import InputError
from tfminfer.io import EvolverTissue, read_surface_evolver
from tfminfer.network import Outside, cell_areas, edge_lengths
from tfminfer.shape_inference import infer_from_shape

FIXTURE = Path(__file__).parent / "data" / "evolver" / "three_cells.dmp"

XY = {1: (0, 0), 2: (0, 4), 3: (-4, -2), 4: (4, -2), 5: (-4, 3), 6: (0, -4), 7: (4, 3),
      8: (0, 1), 9: (0, 2.5), 10: (-2, -0.5), 11: (2, -1), 12: (-2, 3.5), 13: (-4, 0.5),
      14: (-2, -3), 15: (2, -3), 16: (4, 0.5)}  # fmt: skip
# Chains between junctions, as Surface Evolver vertex ids, and their densities.
CHAINS = {
    (1, 2): ([1, 8, 9, 2], 1.5),
    (1, 3): ([1, 10, 3], 0.8),
    (1, 4): ([1, 11, 4], None),  # pieces 1.2 and 1.4 of equal length
    (2, 3): ([2, 12, 5, 13, 3], 2.0),
    (3, 4): ([3, 14, 6, 15, 4], 1.0),  # piece 12 has no density: default 1.0
    (2, 4): ([2, 7, 16, 4], 2.5),
}


def arc(chain):
    pts = np.array([XY[v] for v in chain], float)
    return np.hypot(*np.diff(pts, axis=0).T).sum()


def shoelace(ids):
    p = np.array([XY[v] for v in ids], float)
    q = np.roll(p, -1, axis=0)
    return 0.5 * np.sum(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0])


def by_pair(tissue, values):
    """Per-edge values keyed by the (sorted) Surface Evolver ids of the edge's ends."""
    ends = tissue.vertex_ids[tissue.network.edges]
    return {tuple(sorted(map(int, e))): v for e, v in zip(ends, values, strict=True)}


@pytest.fixture(scope="module")
def chords():
    return read_surface_evolver(FIXTURE)


@pytest.fixture(scope="module")
def pieces():
    return read_surface_evolver(FIXTURE, chords=False)


def variant(tmp_path, old, new, *, count=1, name="variant.dmp"):
    text = FIXTURE.read_text()
    assert text.count(old) >= count, old
    path = tmp_path / name
    path.write_text(text.replace(old, new, count))
    return path


# --------------------------------------------------------------------------- topology


def test_counts(chords, pieces):
    assert isinstance(chords, EvolverTissue)
    net = chords.network
    assert (net.n_cells, net.n_edges, net.n_vertices) == (3, 6, 4)
    assert (pieces.network.n_cells, pieces.network.n_edges, pieces.network.n_vertices) == (
        3,
        18,
        16,
    )
    # Euler characteristic of a disc: V - E + C = 1.
    for t in (chords, pieces):
        n = t.network
        assert n.n_vertices - n.n_edges + n.n_cells == 1
        assert n.box is None and n.length_unit == "sim"
        assert n.boundary.all()
        assert n.metadata["source"] == str(FIXTURE)
    np.testing.assert_array_equal(net.cell_ids, [1, 2, 3])


def test_the_outside_of_the_foam_is_medium(chords, pieces):
    # Three cells around vertex 1: the three edges that meet there are interior.
    for t in (chords, pieces):
        n = t.network
        outer = (n.edge_cells == -1).any(axis=1)
        np.testing.assert_array_equal(n.edge_outside[outer], Outside.MEDIUM)
        np.testing.assert_array_equal(n.edge_outside[~outer], Outside.INTERIOR)
        assert "medium_edges" not in n.metadata and "outside" not in n.metadata
    assert int((chords.network.edge_outside == Outside.MEDIUM).sum()) == 3


def test_polygons_are_counter_clockwise_and_areas_match_face_loops(chords, pieces):
    # Face 1 is written clockwise in the file and must have been reversed.
    np.testing.assert_array_equal(cell_areas(pieces.network), [17.0, 17.0, 18.0])
    loops = {1: [1, 8, 9, 2, 12, 5, 13, 3, 10], 2: [1, 10, 3, 14, 6, 15, 4, 11],
             3: [1, 11, 4, 16, 7, 2, 9, 8]}  # fmt: skip
    expected = [shoelace(loops[f]) for f in (1, 2, 3)]
    np.testing.assert_array_equal(cell_areas(pieces.network), expected)
    # Chord polygons: the triangles of the junctions (arcs=False), between the chords and
    # the pieces with the arcs fitted to the chains (which are not circular here).
    straight = read_surface_evolver(FIXTURE, arcs=False)
    np.testing.assert_array_equal(cell_areas(straight.network), [8.0, 8.0, 8.0])
    assert (straight.arc_residual == 0).all() and not straight.network.edge_curvatures.any()
    assert (cell_areas(chords.network) > 8.0).all() and (chords.arc_residual > 0).any()
    net = pieces.network
    poly = [net.cell_vertices[net.cell_offsets[c] : net.cell_offsets[c + 1]] for c in range(3)]
    first = [list(pieces.vertex_ids[p]) for p in poly]
    for ids, face in zip(first, (1, 2, 3), strict=True):
        k = ids.index(1)
        assert ids[k:] + ids[:k] == loops[face]


def test_chord_endpoints_are_the_junctions(chords, pieces):
    np.testing.assert_array_equal(chords.vertex_ids, [1, 2, 3, 4])
    assert set(by_pair(chords, range(6))) == set(CHAINS)
    # Junction vertices have degree 3 in the piece network, all others degree 2.
    deg = np.bincount(pieces.network.edges.ravel(), minlength=pieces.network.n_vertices)
    junction = pieces.vertex_ids[deg >= 3]
    np.testing.assert_array_equal(junction, chords.vertex_ids)
    # Each chord's pieces run from its srce to its trgt through the chain's vertices.
    off = chords.edge_piece_offsets
    for k, (s, t) in enumerate(chords.vertex_ids[chords.network.edges]):
        walk = [int(s)]
        for piece in chords.edge_pieces[off[k] : off[k + 1]]:
            v1, v2 = EDGE_ENDS[abs(int(piece))]
            a, b = (v1, v2) if piece > 0 else (v2, v1)
            assert a == walk[-1]
            walk.append(b)
        assert walk[-1] == t
        chain = CHAINS[tuple(sorted((int(s), int(t))))][0]
        assert walk in (chain, chain[::-1])


EDGE_ENDS = {1: (1, 8), 2: (9, 8), 3: (9, 2), 4: (1, 10), 5: (10, 3), 6: (1, 11), 7: (11, 4),
             8: (2, 12), 9: (12, 5), 10: (5, 13), 11: (13, 3), 12: (3, 14), 13: (14, 6),
             14: (6, 15), 15: (15, 4), 16: (4, 16), 17: (16, 7), 18: (7, 2)}  # fmt: skip


def test_edge_cells_follow_the_orientation(chords):
    net = chords.network
    cells = by_pair(chords, [tuple(net.cell_ids[c] if c >= 0 else -1 for c in ec)
                             for ec in net.edge_cells])  # fmt: skip
    # srce is the lower vertex id; the cell on the left of srce -> trgt comes first.
    assert cells[(1, 2)] == (1, 3)  # face 1 (CCW) goes 1 -> 2, face 3 goes 2 -> 1
    assert cells[(1, 3)] == (2, 1)
    assert cells[(1, 4)] == (3, 2)
    assert cells[(2, 3)] == (1, -1)
    assert cells[(3, 4)] == (2, -1)
    assert cells[(2, 4)] == (-1, 3)


# ------------------------------------------------------------------ tensions, pressures


def test_densities_map_to_their_edges(chords, pieces):
    tension = by_pair(chords, chords.edge_tension)
    for pair, (_, density) in CHAINS.items():
        if density is not None:
            assert tension[pair] == density
    # Mixed chain: pieces of equal length (sqrt 5) with 1.2 and 1.4.
    assert tension[(1, 4)] == pytest.approx(1.3, rel=1e-12)
    assert chords.metadata["n_mixed_density_edges"] == 1
    assert chords.metadata["density_max_relative_spread"] == pytest.approx(0.2 / 1.3, rel=1e-12)
    # Pieces: every Surface Evolver edge keeps its own density.
    density = {1: 1.5, 2: 1.5, 3: 1.5, 4: 0.8, 5: 0.8, 6: 1.2, 7: 1.4, 8: 2, 9: 2, 10: 2,
               11: 2, 12: 1.0, 13: 1, 14: 1, 15: 1, 16: 2.5, 17: 2.5, 18: 2.5}  # fmt: skip
    assert np.diff(pieces.edge_piece_offsets).tolist() == [1] * 18
    got = dict(zip(np.abs(pieces.edge_pieces).tolist(), pieces.edge_tension, strict=True))
    assert got == density
    assert pieces.metadata["n_mixed_density_edges"] == 0
    assert pieces.metadata["density_max_relative_spread"] == 0.0


def test_missing_density_defaults_to_one_and_is_recorded(chords, pieces):
    for t in (chords, pieces):
        assert t.metadata["n_default_density"] == 1
        assert t.metadata["default_density"] == 1.0


def test_pressures_map_to_cells_through_bodies(chords, pieces):
    for t in (chords, pieces):
        # Body 3 encloses face 3 negatively (-18): its multiplier -0.03 is the
        # pressure +0.03 of the counter-clockwise cell.
        np.testing.assert_array_equal(t.pressure, [0.05, 0.07, 0.03])
        np.testing.assert_array_equal(t.target_area, [17.0, 17.0, 18.0])
        np.testing.assert_array_equal(t.body_ids, [1, 2, 3])
        assert t.metadata["n_pressure_sign_flipped"] == 1
        assert t.metadata["n_cells_without_pressure"] == 0
    np.testing.assert_array_equal(pieces.target_area, cell_areas(pieces.network))


def test_missing_multiplier_or_body_gives_nan(tmp_path):
    path = variant(tmp_path, " lagrange_multiplier 0.07", "")
    t = read_surface_evolver(path)
    np.testing.assert_array_equal(t.pressure, [0.05, np.nan, 0.03])
    assert t.metadata["n_cells_without_pressure"] == 1
    text = path.read_text()
    path.write_text(text[: text.index("\nbodies ")] + text[text.index("\nread\n") :])
    t = read_surface_evolver(path)
    assert np.isnan(t.pressure).all() and (t.body_ids == -1).all()


def test_total_energy_is_the_sum_of_density_times_length(pieces):
    # The dump's "Total energy" comment, for line tensions only: sum of T * l.
    energy = float(np.sum(pieces.edge_tension * pieces.arc_length))
    assert energy == pytest.approx(pieces.metadata["total_energy"], rel=1e-13)


# ----------------------------------------------------------------------- arc / chord


def test_arc_chord_ratio(chords, pieces):
    ratio = by_pair(chords, chords.arc_chord_ratio)
    arcs = by_pair(chords, chords.arc_length)
    assert ratio[(1, 2)] == 1.0  # three collinear pieces on x = 0, exact
    assert arcs[(1, 2)] == 4.0
    assert ratio[(1, 4)] == pytest.approx(1.0, rel=1e-12)  # two collinear pieces
    assert ratio[(1, 3)] > 1.01  # bent at (-2, -0.5)
    for pair, (chain, _) in CHAINS.items():
        chord = np.hypot(*np.subtract(XY[pair[1]], XY[pair[0]]))
        assert arcs[pair] == pytest.approx(arc(chain), rel=1e-12)
        assert ratio[pair] == pytest.approx(arc(chain) / chord, rel=1e-12)
    np.testing.assert_allclose(chords.arc_chord_ratio * edge_lengths(chords.network),
                               chords.arc_length, rtol=1e-12)  # fmt: skip
    np.testing.assert_array_equal(pieces.arc_chord_ratio, 1.0)
    np.testing.assert_array_equal(pieces.arc_length, edge_lengths(pieces.network))


def test_fixed_vertex_is_pinned(chords, pieces):
    assert pieces.vertex_ids[pieces.vertex_pinned].tolist() == [16]
    assert not chords.vertex_pinned.any()
    assert pieces.metadata["n_pinned_vertices"] == 1


# ---------------------------------------------------------------------- syntax variants


def test_syntax_variants_read_the_same(tmp_path, chords):
    text = FIXTURE.read_text()
    text = text.replace("density 1.2 ", "/* two\nline comment */ original 3 TENSION 1.2")
    text = text.replace(
        "  7      11    4      density 1.4  original 6  color red",
        "  7      11    4      color red original 6 Density 1.4 \\\n  ",
    )
    text = text.replace("edges  \n", "EDGES  // pieces\n").replace("faces ", "facets ")
    text = text.replace("\n", "\r\n")
    path = tmp_path / "variant.dmp"
    path.write_bytes(text.encode())
    t = read_surface_evolver(path)
    np.testing.assert_array_equal(t.edge_tension, chords.edge_tension)
    np.testing.assert_array_equal(t.pressure, chords.pressure)
    np.testing.assert_array_equal(t.network.cell_vertices, chords.network.cell_vertices)


def test_unused_vertices_and_edges_are_dropped(tmp_path, pieces):
    path = variant(tmp_path, " 16    4    0.5   FIXED\n",
                   " 16    4    0.5   FIXED\n 17    9    9\n 18   10   10\n")  # fmt: skip
    path.write_text(path.read_text().replace("\nfaces", " 19  17  18  density 3\n\nfaces"))
    t = read_surface_evolver(path, chords=False)
    assert t.network.n_vertices == 16 and t.network.n_edges == 18
    assert t.metadata["n_unused_vertices"] == 2 and t.metadata["n_unused_edges"] == 1


def dump_text(vertices, edges, faces, bodies=()):
    """A minimal dump in the fixture's syntax."""
    out = ["SPACE_DIMENSION 2", "STRING", "", "vertices"]
    out += [f"{k} {x} {y}" for k, (x, y) in vertices.items()]
    out += ["", "edges"] + [f"{k} {a} {b} density 1" for k, (a, b) in edges.items()]
    out += ["", "faces"] + [f"{k} " + " ".join(map(str, loop)) for k, loop in faces.items()]
    out += ["", "bodies"] + [f"{k} {f} volume 1 lagrange_multiplier {p}" for k, f, p in bodies]
    return "\n".join(out + ["", "read", ""])


def square_ring(n, x0=0.0):
    """Vertices 1..4n of a square [x0, x0 + 1] x [0, 1] with n pieces per side, CCW."""
    t = np.arange(n) / n
    zero, one = 0 * t, 1 + 0 * t
    sides = [(t, zero), (one, t), (1 - t, one), (zero, 1 - t)]
    pts = np.concatenate([np.column_stack(side) for side in sides])
    return [(x0 + x, y) for x, y in pts]


def test_a_lone_cell_keeps_three_corners(tmp_path):
    # No junction at all: the chord polygon keeps three subdivision vertices.
    pts = square_ring(3)
    n = len(pts)
    vertices = dict(enumerate(pts, start=1))
    edges = {k: (k, k % n + 1) for k in range(1, n + 1)}
    path = tmp_path / "one.dmp"
    path.write_text(dump_text(vertices, edges, {1: list(range(1, n + 1))}, [(1, 1, 0.5)]))
    t = read_surface_evolver(path)
    assert t.network.n_vertices == 3 and t.network.n_edges == 3
    assert t.metadata["n_kept_subdivision_vertices"] == 3
    assert t.arc_length.sum() == pytest.approx(4.0, rel=1e-12)
    assert t.pressure.tolist() == [0.5]
    assert read_surface_evolver(path, chords=False).network.n_edges == n


def test_two_cells_sharing_one_interface_stay_polygons(tmp_path):
    # Two unit squares side by side: only the two ends (2, 5) of the shared side
    # are junctions, so each cell would be a 2-gon; the middle vertex of every
    # chain is kept: 12 = (0, 0.5), 13 = (1, 0.5) and 9 = (2, 0.5).
    vertices = {1: (0, 0), 2: (1, 0), 3: (2, 0), 4: (2, 1), 5: (1, 1), 6: (0, 1),
                7: (0.5, 0), 8: (1.5, 0), 9: (2, 0.5), 10: (1.5, 1), 11: (0.5, 1),
                12: (0, 0.5), 13: (1, 0.5)}  # fmt: skip
    edges = {1: (1, 7), 2: (7, 2), 3: (2, 8), 4: (8, 3), 5: (3, 9), 6: (9, 4), 7: (4, 10),
             8: (10, 5), 9: (5, 11), 10: (11, 6), 11: (6, 12), 12: (12, 1), 13: (2, 13),
             14: (13, 5)}  # fmt: skip
    faces = {1: [1, 2, 13, 14, 9, 10, 11, 12], 2: [3, 4, 5, 6, 7, 8, -14, -13]}
    path = tmp_path / "two.dmp"
    path.write_text(dump_text(vertices, edges, faces))
    t = read_surface_evolver(path, arcs=False)  # right-angled chains: the chord polygons
    np.testing.assert_array_equal(t.vertex_ids, [2, 5, 9, 12, 13])
    np.testing.assert_array_equal(cell_areas(t.network), [0.5, 0.5])
    assert t.metadata["n_kept_subdivision_vertices"] == 3
    assert np.isnan(t.pressure).all()
    shared = (t.network.edge_cells >= 0).all(axis=1)
    assert t.arc_length[shared].sum() == pytest.approx(1.0, rel=1e-12)


# ------------------------------------------------------------------------------ errors


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_surface_evolver(tmp_path / "nope.dmp")


def test_bad_chords_argument():
    with pytest.raises(InputError, match="chords"):
        read_surface_evolver(FIXTURE, chords="yes")


def test_missing_faces_section(tmp_path):
    text = FIXTURE.read_text()
    path = tmp_path / "nofaces.dmp"
    path.write_text(text[: text.index("\nfaces ")] + text[text.index("\nread\n") :])
    with pytest.raises(InputError, match=r"nofaces\.dmp: no `faces` section"):
        read_surface_evolver(path)


def test_face_with_unknown_edge(tmp_path):
    path = variant(tmp_path, "4 5 12 13 14 15 -7 -6", "4 5 12 13 14 15 -7 -66")
    with pytest.raises(InputError, match=r"variant\.dmp: faces section, line 74 \(face 2\): "
                                         r"edge 66 is not in the edges section"):  # fmt: skip
        read_surface_evolver(path)


def test_face_loop_not_closed(tmp_path):
    path = variant(tmp_path, "4 5 12 13 14 15 -7 -6", "4 5 12 13 15 14 -7 -6")
    with pytest.raises(InputError, match=r"line 74 \(face 2\): the edge loop is not closed"):
        read_surface_evolver(path)


def test_truncated_file(tmp_path):
    text = FIXTURE.read_text()
    path = tmp_path / "cut.dmp"
    path.write_text(text[: text.index("-8 -3 2 -1")])  # cut after "-9 \\\n   "
    with pytest.raises(InputError, match=r"cut\.dmp: line 71: the file ends with a continuation"):
        read_surface_evolver(path)
    path.write_text(text[: text.index("/*actual: 17*/ lagrange_multiplier 0.05") + 5])
    with pytest.raises(InputError, match=r"cut\.dmp: line 79: a /\* comment is never closed"):
        read_surface_evolver(path)
    path.write_text(text[: text.index("  3       -3  volume")])  # a whole body line lost
    with pytest.raises(InputError, match=r"cut\.dmp: the dump has no `read` line after its "
                                         r"bodies section"):  # fmt: skip
        read_surface_evolver(path)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("  3       9    2 ", "  3       9   99 ", r"edges section, line 53: edge 3 uses vertex"),
        ("  2       2  volume", "  2       7  volume", r"bodies section, line 80 .*face 7"),
        ("  9    0    2.5\n", "  9    0    2.5  1.0\n", r"vertices section, line 41: a third"),
        (" 12       3   14 ", " 12       3   14  density", r"line 62: `density` has no value"),
        ("  5      10    3 ", "  5      10    3  density x", r"density: expected a number"),
        ("  2       9", "  1       9", r"edges section, line 52: edge id 1 is defined twice"),
        ("STRING\n", "SOAPFILM\n", r"line 15: the file uses a SOAPFILM"),
        ("SPACE_DIMENSION 2", "SPACE_DIMENSION 3", r"SPACE_DIMENSION 3"),
        ("  3   6 7 16", "  x   6 7 16", r"faces section, line 75: expected an element id"),
    ],
)
def test_bad_content_names_file_section_and_line(tmp_path, old, new, message):
    path = variant(tmp_path, old, new)
    with pytest.raises(InputError, match=r"variant\.dmp: .*" + message):
        read_surface_evolver(path)


def test_overlapping_faces(tmp_path):
    # Face 3 listed again as face 4 runs along the same pieces in the same direction.
    path = variant(tmp_path, "2 -1 /*area 18*/", "2 -1 /*area 18*/\n  4  6 7 16 17 18 -3 2 -1")
    with pytest.raises(InputError, match=r"edge \d+ bounds faces 3 and 4 on the same side"):
        read_surface_evolver(path)


def test_not_a_text_file(tmp_path):
    path = tmp_path / "binary.dmp"
    path.write_bytes(b"\xff\xfe\x00vertices")
    with pytest.raises(InputError, match=r"binary\.dmp: cannot be read"):
        read_surface_evolver(path)


def test_arcs_of_circular_chains_and_their_shape_inference(tmp_path):
    # The exact double bubble of test_shape_inference, written as a Surface Evolver dump
    # whose interfaces are chains of 8 pieces on their circles: the reader recovers the
    # curvatures, and shape-only inference the tensions and pressures of the file.
    net, tension, pressure = double_bubble(1.0, 1.3, 0.8, 0.4)
    # Chains J+ -> J- along the three arcs (vertex 0 = J+, 1 = J-, 2..4 their midpoints).
    ends = {"J+": (0.0, 1.0), "J-": (0.0, -1.0)}
    kappa_of = {}
    for (a, b), k, t in zip(map(tuple, net.edges), net.edge_curvatures, tension, strict=True):
        mid = b if b >= 2 else a
        kappa_of[mid] = (k if a == 0 else -k, t)  # curvature along J+ -> J-
    vertices = {1: ends["J+"], 2: ends["J-"]}
    edges, chains = {}, {}
    for mid in (2, 3, 4):
        _, t = kappa_of[mid]
        # The whole arc J+ -> J- (more than a half circle for the outer ones): half-angle
        # a from its midpoint (-tan(a / 2), 0), centre (cot a, 0), turned through 2a.
        a = -2 * np.arctan(net.vertices[mid, 0])
        centre = np.array([1 / np.tan(a), 0.0])
        turn = 2 * a * np.arange(1, 8) / 8
        start = np.array(ends["J+"]) - centre
        pts = centre + np.column_stack([np.cos(turn) * start[0] - np.sin(turn) * start[1],
                                        np.sin(turn) * start[0] + np.cos(turn) * start[1]])
        ids = [1] + [len(vertices) + 1 + i for i in range(7)] + [2]
        for i, xy in zip(ids[1:-1], pts, strict=True):
            vertices[i] = tuple(xy)
        chain = []
        for a, b in zip(ids[:-1], ids[1:], strict=True):
            e = len(edges) + 1
            edges[e] = (a, b, t)
            chain.append(e)
        chains[mid] = chain
    # Cell 0 (left): down the left arc, back up the middle; cell 1: down the middle,
    # up the right arc; counter-clockwise in (x, y) as in double_bubble.
    faces = {1: chains[2] + [-e for e in reversed(chains[3])],
             2: chains[3] + [-e for e in reversed(chains[4])]}
    text = ["SPACE_DIMENSION 2", "STRING", "", "vertices"]
    text += [f"{k} {float(x)!r} {float(y)!r}" for k, (x, y) in vertices.items()]
    text += ["", "edges"] + [f"{k} {a} {b} density {float(t)!r}"
                             for k, (a, b, t) in edges.items()]
    text += ["", "faces"] + [f"{k} " + " ".join(map(str, loop)) for k, loop in faces.items()]
    text += ["", "bodies"] + [f"{k} {k} volume 1 lagrange_multiplier {float(p)!r}"
                              for k, p in zip((1, 2), pressure, strict=True)]
    dump = tmp_path / "bubble.dmp"
    dump.write_text("\n".join(text + ["", "read", ""]))
    tissue = read_surface_evolver(dump)
    # Two-gons otherwise: each chain keeps its middle vertex, two arcs per interface.
    assert tissue.network.n_cells == 2 and tissue.network.n_edges == 6
    np.testing.assert_allclose(tissue.arc_residual, 0.0, atol=1e-12)
    r = infer_from_shape(tissue.network)
    scale = tissue.edge_tension[(tissue.network.edge_cells >= 0).all(axis=1)].mean()
    np.testing.assert_allclose(r.edge_tension, tissue.edge_tension / scale, rtol=1e-9)
    np.testing.assert_allclose(r.pressure, tissue.pressure / scale, rtol=1e-9)
