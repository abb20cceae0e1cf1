"""Write the small segmentation fixtures of ``tests/test_segment.py`` (``tests/data/README.md``).

Run from the repository root: ``python tests/data/segment/make_fixtures.py``. The
files are committed; the tests never run this script.
"""

from pathlib import Path

import cv2
import numpy as np
import tifffile

from tfminfer import spv
from tfminfer.raster import label_image

HERE = Path(__file__).parent
N_CELLS = 100
PX_PER_DIAMETER = 24
PAD = 12


def colony():
    """Exact labels of a 100-cell SPV tissue; cells cut by the box edge removed; padded."""
    state = spv.run(spv.init(N_CELLS, spv.Params(), rng=11), spv.Params(v0=0), 300)
    net = spv.to_network(state)
    side = net.box[0]
    diameter = np.sqrt(4.0 * side**2 / N_CELLS / np.pi)
    m = int(round(side / diameter * PX_PER_DIAMETER))
    labels = label_image(net, pixel_size=side / m).astype(np.int64)
    edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    labels[np.isin(labels, edge)] = 0
    ids, inverse = np.unique(labels, return_inverse=True)
    labels = inverse.reshape(labels.shape)  # 0 stays 0 (it is the smallest id)
    return np.pad(labels, PAD).astype(np.uint16)


def skeleton(labels):
    """1-px boundaries: pixels whose right or lower neighbour has another label (incl. 0)."""
    lines = np.zeros(labels.shape, dtype=bool)
    lines[:, :-1] |= labels[:, 1:] != labels[:, :-1]
    lines[:-1, :] |= labels[1:, :] != labels[:-1, :]
    return lines


def main():
    truth = colony()
    rng = np.random.default_rng(5)
    n = int(truth.max())
    tifffile.imwrite(HERE / "truth.tif", truth, compression="zlib")
    # Non-consecutive ids, some above 65 535 (uint32), in random order.
    sparse_ids = np.r_[0, np.sort(rng.choice(np.arange(2, 200_000), n, replace=False))]
    rng.shuffle(sparse_ids[1:])
    tifffile.imwrite(HERE / "labels_sparse.tif", sparse_ids[truth].astype(np.uint32),
                     compression="zlib")
    # A 16-bit PNG, as Cellpose writes its _masks files, ids 3, 6, 9, ...
    cv2.imwrite(str(HERE / "masks.png"), (3 * truth).astype(np.uint16))
    # A Cellpose-like _seg.npy: np.save of a dict (a pickled 0-d object array).
    seg = {"masks": truth.astype(np.uint8), "filename": "synthetic", "diams": 24.0}
    np.save(HERE / "cells_seg.npy", seg, allow_pickle=True)
    # ForSys-style RGB skeleton: 255 on 1-px boundaries (colony outline included).
    lines = skeleton(truth)
    rgb = np.repeat((255 * lines).astype(np.uint8)[..., None], 3, axis=2)
    tifffile.imwrite(HERE / "skeleton_rgb.tif", rgb, photometric="rgb", compression="zlib")
    # 3-px-wide boundary mask with gaps: the skeleton dilated by a 3x3 square, then 12
    # gaps 2 px long cut across straight horizontal or vertical runs of the lines.
    wide = cv2.dilate(lines.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    sites = []
    for r in range(PAD, truth.shape[0] - PAD):
        for c in range(PAD, truth.shape[1] - PAD):
            if lines[r, c - 2:c + 4].all() and not (lines[r - 1, c - 2:c + 4].any()
                                                   or lines[r + 1, c - 2:c + 4].any()):
                sites.append((r, c, 0))
            if lines[r - 2:r + 4, c].all() and not (lines[r - 2:r + 4, c - 1].any()
                                                   or lines[r - 2:r + 4, c + 1].any()):
                sites.append((r, c, 1))
    for k in rng.choice(len(sites), 12, replace=False):
        r, c, vertical = sites[k]
        if vertical:
            wide[r:r + 2, c - 1:c + 2] = False
        else:
            wide[r - 1:r + 2, c:c + 2] = False
    cv2.imwrite(str(HERE / "boundaries.png"), (255 * wide).astype(np.uint8))


if __name__ == "__main__":
    main()
