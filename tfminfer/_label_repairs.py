"""Label-level repairs of a label image, before and between tracing passes.

Gap closing, 4-connected pieces, tiny pieces merged or dropped, non-contiguous
labels split, holes of cells filled, cells merged into a neighbour: the steps
of ``docs/extract.md`` that change which pixel belongs to which cell. Labels
are int32 images with values ``0..n`` (0 = medium); every change is appended to
the ``repairs`` dict that :class:`tfminfer.extract.ExtractionReport` carries.
"""

from __future__ import annotations

import heapq

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse.csgraph import connected_components
from skimage.measure import label as sk_label

from tfminfer.errors import InputError

_STEPS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
_WEIGHTS = np.array([1, 2, 1, 2, 2, 1, 2, 1], dtype=np.int16)  # 4-neighbours count double


def close_gaps(lab, periodic):
    """Give one-pixel gaps between labels to a neighbouring label (``docs/extract.md``, step 1)."""
    zero = lab == 0
    if not zero.any():
        return lab, 0
    ny, nx = lab.shape
    square = np.ones((3, 3), dtype=bool)
    # A pixel is in a large 0-region when some all-zero 3 x 3 window covers it; outside the
    # image counts as 0.
    zp = np.pad(zero, 2, mode="wrap") if periodic else np.pad(zero, 2, constant_values=True)
    full = ndimage.binary_erosion(zp, structure=square, border_value=1)
    covered = ndimage.binary_dilation(full, structure=square)[2:-2, 2:-2]
    rows, cols = np.nonzero(zero & ~covered)
    out = lab.copy()
    n_closed = 0
    # Filling thin pixels never uncovers or covers another pixel, so the thin set is fixed
    # and the assignment can be repeated until nothing changes.
    while rows.size:
        lp = np.pad(out, 1, mode="wrap") if periodic else np.pad(out, 1, constant_values=0)
        nb = np.stack([lp[rows + 1 + dr, cols + 1 + dc] for dr, dc in _STEPS], axis=1)
        srt = np.sort(nb, axis=1)
        distinct = ((srt[:, 1:] != srt[:, :-1]) & (srt[:, 1:] > 0)).sum(axis=1)
        distinct += srt[:, 0] > 0
        gap = distinct >= 2
        if not gap.any():
            break
        nb = nb[gap]
        score = np.zeros(nb.shape, dtype=np.int16)
        for q in range(8):
            score += _WEIGHTS[q] * (nb[:, q:q + 1] == nb)
        score[nb == 0] = -1
        best_score = score.max(axis=1, keepdims=True)
        big = np.iinfo(np.int32).max
        best = np.where(score == best_score, nb, big).min(axis=1)
        out[rows[gap], cols[gap]] = best
        n_closed += int(gap.sum())
        rows, cols = rows[~gap], cols[~gap]
    return out, n_closed


def _pieces(lab, periodic):
    """4-connected pieces of equal value (0 stays 0), wrapped across the seams if periodic."""
    pieces = sk_label(lab, background=0, connectivity=1).astype(np.int32)
    if periodic and pieces.max() > 0:
        a = np.concatenate([pieces[:, -1], pieces[-1, :]])
        b = np.concatenate([pieces[:, 0], pieces[0, :]])
        va = np.concatenate([lab[:, -1], lab[-1, :]])
        vb = np.concatenate([lab[:, 0], lab[0, :]])
        join = (va == vb) & (va > 0) & (a != b)
        if join.any():
            n = int(pieces.max()) + 1
            g = sp.coo_matrix((np.ones(join.sum()), (a[join], b[join])), shape=(n, n))
            _, comp = connected_components(g, directed=False)
            # Renumber the components so that the background (node 0, isolated) stays 0.
            inv = np.unique(comp, return_inverse=True)[1].reshape(-1)
            z = inv[0]
            new = np.where(inv == z, 0, np.where(inv < z, inv + 1, inv)).astype(np.int32)
            pieces = new[pieces]
    return pieces


def _neighbour_pairs(img, periodic):
    """The two views ``(a, b)`` of vertically, then horizontally adjacent pixels."""
    if periodic:
        return [(img, np.roll(img, -1, axis=0)), (img, np.roll(img, -1, axis=1))]
    return [(img[:-1, :], img[1:, :]), (img[:, :-1], img[:, 1:])]


def _pair_counts(img, periodic, mask=None):
    """Unordered pairs ``(a, b)`` of 4-adjacent pixels with ``a != b`` and their counts."""
    pairs = []
    for a, b in _neighbour_pairs(img, periodic):
        sel = a != b
        if mask is not None:
            sel &= mask[a] | mask[b]
        pairs.append(np.stack([a[sel], b[sel]], axis=1))
    pairs = np.concatenate(pairs).astype(np.int64)
    pairs.sort(axis=1)
    if pairs.size == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64)
    uniq, counts = np.unique(pairs, axis=0, return_counts=True)
    return uniq, counts


def merge_tiny_and_split(lab, ids, min_area, periodic, repairs):
    """Merge tiny pieces, split non-contiguous labels; values ``1..C`` and their cell ids."""
    pieces = _pieces(lab, periodic)
    n_pieces = int(pieces.max())
    piece_value = np.zeros(n_pieces + 1, dtype=np.int64)
    piece_value[pieces.reshape(-1)] = lab.reshape(-1)
    areas = np.bincount(pieces.reshape(-1), minlength=n_pieces + 1).astype(np.int64)
    tiny = areas < min_area
    tiny[0] = False
    if tiny.any():
        target = _merge_tiny(pieces, areas, tiny, min_area, periodic)
        survivors = np.unique(target[target > 0])
        alive_values = set(piece_value[survivors].tolist())
        for p in np.flatnonzero(tiny).tolist():
            label = int(ids[piece_value[p] - 1])
            if target[p] == 0:
                repairs["tiny_dropped"].append({"label": label, "pixels": int(areas[p])})
            elif target[p] != p:
                repairs["tiny_merged"].append({
                    "label": label,
                    "pixels": int(areas[p]),
                    "into": int(ids[piece_value[target[p]] - 1]),
                    "fragment": bool(piece_value[p] in alive_values),
                })
        # Merged pieces take the target's label; re-cut the pieces of the repaired labels.
        lab = piece_value[target][pieces].astype(np.int32)
        pieces = _pieces(lab, periodic)
        n_pieces = int(pieces.max())
        piece_value = np.zeros(n_pieces + 1, dtype=np.int64)
        piece_value[pieces.reshape(-1)] = lab.reshape(-1)
        areas = np.bincount(pieces.reshape(-1), minlength=n_pieces + 1).astype(np.int64)
    # Non-contiguous labels: the largest piece keeps the label, the others get new ids.
    cell_ids = np.zeros(n_pieces + 1, dtype=np.int64)
    cell_ids[1:] = ids[piece_value[1:] - 1]
    order = np.lexsort((np.arange(n_pieces), -areas[1:], piece_value[1:])) + 1
    first = np.ones(order.size, dtype=bool)
    first[1:] = piece_value[order[1:]] != piece_value[order[:-1]]
    next_id = int(ids.max()) + 1
    for p in np.sort(order[~first]).tolist():
        repairs["split"].append(
            {"label": int(cell_ids[p]), "new_id": next_id, "pixels": int(areas[p])}
        )
        cell_ids[p] = next_id
        next_id += 1
    return pieces, cell_ids


def _merge_tiny(pieces, areas, tiny, min_area, periodic):
    """Target piece of every piece (itself, a neighbour, or 0 = dropped), smallest first."""
    n = areas.size
    uniq, counts = _pair_counts(pieces, periodic, mask=tiny)
    adj = {}
    for (a, b), k in zip(uniq.tolist(), counts.tolist(), strict=True):
        if a == 0:
            continue
        if tiny[a]:
            adj.setdefault(a, {})[b] = k
        if tiny[b]:
            adj.setdefault(b, {})[a] = k
    parent = np.arange(n)

    def find(x):
        root = x
        while parent[root] != root:
            root = parent[root]
        while parent[x] != root:
            parent[x], x = root, parent[x]
        return root

    area = areas.copy()
    members = {}
    heap = [(int(area[p]), int(p)) for p in np.flatnonzero(tiny)]
    heapq.heapify(heap)
    dropped = set()
    while heap:
        a_p, p = heapq.heappop(heap)
        if find(p) != p or p in dropped or area[p] != a_p:
            continue
        shared = {}
        for m in members.get(p, [p]):
            for q, k in adj.get(m, {}).items():
                rq = find(q)
                if rq != p and rq not in dropped:
                    shared[rq] = shared.get(rq, 0) + k
        if not shared:
            dropped.add(p)
            continue
        best = min(shared, key=lambda q: (-shared[q], q))
        parent[p] = best
        area[best] += area[p]
        members[best] = members.get(best, [best]) + members.pop(p, [p])
        if tiny[best] and area[best] < min_area:
            heapq.heappush(heap, (int(area[best]), int(best)))
    target = np.array([find(p) for p in range(n)])
    for p in dropped:
        target[target == p] = 0
    target[0] = 0
    return target


def fill_holes(lab, loops, cell_ids, periodic, repairs):
    """Fill the holes of cells in place (``docs/extract.md``, step 6); True if any was filled."""
    path_i, path_j, _, loop_cell, loop_off, loop_area2, loop_closed = loops
    # A cell that wraps around the periodic box has an unclosed loop, or only loops
    # around the box (never traced: they have no top side), so no positive outer loop.
    present = np.zeros(cell_ids.size, dtype=bool)
    present[lab.reshape(-1)] = True
    present[0] = False
    outer_ok = np.zeros(cell_ids.size, dtype=bool)
    outer_ok[loop_cell[(loop_area2 > 0) & loop_closed]] = True
    bad = np.unique(np.concatenate([loop_cell[~loop_closed],
                                    np.flatnonzero(present & ~outer_ok)]))
    if bad.size:
        raise InputError(
            f"cells {cell_ids[bad][:5].tolist()} wrap around the whole periodic box; such a "
            "tiling has no polygon network: use a larger image or periodic=False"
        )
    holes = np.flatnonzero(loop_area2 < 0)
    if holes.size == 0:
        return False
    ny, nx = lab.shape
    outer = {int(loop_cell[k]): k for k in np.flatnonzero(loop_area2 > 0)}
    for v in np.unique(loop_cell[holes]).tolist():
        k = outer[v]
        si, sj = path_i[loop_off[k]:loop_off[k + 1]], path_j[loop_off[k]:loop_off[k + 1]]
        r0, r1, c0, c1 = si.min() - 1, si.max() + 1, sj.min() - 1, sj.max() + 1
        if periodic:
            if r1 - r0 > ny or c1 - c0 > nx:
                raise InputError(
                    f"cell {int(cell_ids[v])} spans the whole periodic box; "
                    "use a larger image or periodic=False"
                )
            rows, cols = np.arange(r0, r1) % ny, np.arange(c0, c1) % nx
        else:
            rows, cols = np.arange(max(r0, 0), min(r1, ny)), np.arange(max(c0, 0), min(c1, nx))
        crop = lab[np.ix_(rows, cols)]
        mask = crop == v
        if not mask.any():
            continue  # already swallowed by an enclosing cell filled before
        new = ndimage.binary_fill_holes(mask) & ~mask
        inside = crop[new]
        enclosed = np.unique(inside[inside > 0])
        repairs["holes_filled"].append({
            "cell_id": int(cell_ids[v]),
            "medium_pixels": int((inside == 0).sum()),
            "enclosed_cells": cell_ids[enclosed].tolist(),
            "enclosed_pixels": int((inside > 0).sum()),
        })
        crop[new] = v
        lab[np.ix_(rows, cols)] = crop
    return True


def apply_merges(lab, merges):
    """Relabel ``lab`` by ``merges`` (value -> target value, 0 = drop), following chains.

    Cells that would merge into each other in a cycle all go to the smallest of them.
    """
    lut = np.arange(int(lab.max()) + 1)
    for v in merges:
        path = []
        t = v
        while t in merges and t not in path:
            path.append(t)
            t = merges[t]
        lut[v] = min(path[path.index(t):]) if t in path else t
    return lut[lab].astype(np.int32)


def longest_neighbour(cell, nb):
    """The cell sharing the most pixel sides with ``cell`` (``nb``: values across its
    boundary cracks), smallest value on a tie; 0 if it touches no other cell."""
    nb = np.asarray(nb)
    nb = nb[(nb > 0) & (nb != cell)]
    if nb.size == 0:
        return 0
    return int(np.argmax(np.bincount(nb)))


def medium_holes(lab, periodic):
    """0-regions (4-connected) that do not reach the image border (all of them if periodic)."""
    zero = lab == 0
    if not zero.any():
        return 0
    comp, n = ndimage.label(zero)
    if periodic:
        a = np.concatenate([comp[:, -1], comp[-1, :]])
        b = np.concatenate([comp[:, 0], comp[0, :]])
        join = (a > 0) & (b > 0) & (a != b)
        if join.any():
            g = sp.coo_matrix((np.ones(join.sum()), (a[join], b[join])), shape=(n + 1, n + 1))
            n_comp, _ = connected_components(g, directed=False)
            return int(n_comp - 1)
        return int(n)
    edge = np.unique(np.concatenate([comp[0], comp[-1], comp[:, 0], comp[:, -1]]))
    return int(n - np.count_nonzero(edge))
