"""Network builders shared by the tests."""

import numpy as np

from tfminfer import CellNetwork
from tfminfer.network import cell_polygons


def window_network(net, lo, hi):
    """The cells of a periodic network whose polygons lie inside [lo, hi)^2, as an open network."""
    poly = cell_polygons(net)
    owner = net.cell_of_corner
    inside = np.ones(net.n_cells, dtype=bool)
    out = (poly < lo).any(axis=1) | (poly >= hi).any(axis=1)
    inside[np.unique(owner[out])] = False
    keep = np.flatnonzero(inside)
    corners = [net.cell_vertices[net.cell_offsets[c]:net.cell_offsets[c + 1]] for c in keep]
    used, inverse = np.unique(np.concatenate(corners), return_inverse=True)
    offsets = np.concatenate([[0], np.cumsum([len(c) for c in corners])])
    sub = CellNetwork.from_polygons(net.vertices[used], offsets, inverse, cell_ids=keep)
    return sub, keep
