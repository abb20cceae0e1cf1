"""Export: per-cell, per-edge and tissue tables with units; per-cell maps."""

import numpy as np
import pytest

from tfminfer import export, spv
from tfminfer import inference as inf
from tfminfer import stress as st
from tfminfer.io import write_label_tiff, write_map_tiff
from tfminfer.synthetic import tractions as tr


@pytest.fixture(scope="module")
def result():
    params = spv.Params(p0=3.8, v0=0.3)
    net = spv.to_network(spv.run(spv.init(36, params, rng=2), params, 300))
    truth = st.shape_stress(net, ka=1, kp=1, a0=1, p0=3.8)
    field = tr.grid_tractions(net, truth.pressure, truth.edge_tension, element_size=0.5)
    return inf.infer(net, field)


def test_tables_name_their_units(result):
    cells = export.cell_table(result, frame=3, track_ids=np.arange(36) + 100)
    assert len(cells) == 36 and (cells["frame"] == 3).all()
    assert {"pressure_sim", "tension_sim", "sigma_n_sim", "sigma_s_sim", "area_sim2",
            "shape_index", "track_id", "pressure_stderr_sim"} <= set(cells.columns)
    np.testing.assert_allclose(cells["pressure_sim"], result.pressure)
    edges = export.edge_table(result)
    assert len(edges) == result.system.network.n_edges and "tension_sim" in edges
    row = export.tissue_row(result, frame=0, time=0.5)
    assert row["sigma_n_sim"] == pytest.approx(result.tissue_stress.normal)
    assert row["time_sim"] == 0.5


def test_per_cell_map():
    labels = np.array([[0, 1, 1], [2, 2, 3]])
    m = export.per_cell_map(labels, [10.0, 20.0, 30.0])
    assert m.dtype == np.float32
    np.testing.assert_array_equal(m, [[np.nan, 10, 10], [20, 20, 30]])
    m = export.per_cell_map(labels, [5.0], cell_of_label=[-1, -1, 0, -1])
    np.testing.assert_array_equal(m, [[np.nan, np.nan, np.nan], [5, 5, np.nan]])


def test_stacks_written_frame_by_frame_are_the_stacks_written_whole(tmp_path):
    # Movies are written from an iterator of frames (never held whole): the same bytes.
    rng = np.random.default_rng(0)
    maps = rng.normal(size=(3, 5, 7)).astype(np.float32)
    labels = rng.integers(0, 70_000, size=(3, 5, 7))
    for name, whole, streamed in (
            ("map", lambda p: write_map_tiff(p, maps, pixel_size=0.5, unit="um",
                                             quantity="q", interval=2.0),
             lambda p: write_map_tiff(p, iter(maps), pixel_size=0.5, unit="um", quantity="q",
                                      interval=2.0, shape=maps.shape)),
            ("labels", lambda p: write_label_tiff(p, labels, pixel_size=0.5, unit="um"),
             lambda p: write_label_tiff(p, iter(labels), pixel_size=0.5, unit="um",
                                        shape=labels.shape, max_label=int(labels.max()))),
            ("one frame", lambda p: write_map_tiff(p, maps[:1].squeeze(), pixel_size=0.5,
                                                   unit="um", quantity="q"),
             lambda p: write_map_tiff(p, iter(maps[:1]), pixel_size=0.5, unit="um",
                                      quantity="q", shape=(1, 5, 7)))):
        whole(tmp_path / "a.tif")
        streamed(tmp_path / "b.tif")
        assert (tmp_path / "a.tif").read_bytes() == (tmp_path / "b.tif").read_bytes(), name
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
