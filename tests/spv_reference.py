"""Slow plain-numpy/scipy references for the compiled SPV kernels.

The Voronoi tiling is taken from ``scipy.spatial.Voronoi`` of the 3 x 3
periodic tiling, so it shares no code with the engine's triangulation.
"""

import numpy as np
from scipy.spatial import Voronoi


def tiled(positions, box):
    offsets = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)])
    offsets = offsets[np.lexsort((offsets[:, 1], offsets[:, 0]))]
    central = int(np.flatnonzero((offsets == 0).all(axis=1))[0])
    pts = np.concatenate([positions + o * box for o in offsets])
    return pts, central * len(positions)


def voronoi_polygons(positions, box):
    """CCW Voronoi polygon of every cell, as a list of (k, 2) arrays."""
    pts, start = tiled(np.mod(positions, box), box)
    vor = Voronoi(pts)
    polys = []
    for i in range(len(positions)):
        region = vor.regions[vor.point_region[start + i]]
        assert -1 not in region and region
        poly = vor.vertices[region]
        centre = pts[start + i]
        ang = np.arctan2(poly[:, 1] - centre[1], poly[:, 0] - centre[0])
        polys.append(poly[np.argsort(ang)])
    return polys


def areas_perimeters(positions, box):
    areas, perims = [], []
    for poly in voronoi_polygons(positions, box):
        q = np.roll(poly, -1, axis=0)
        areas.append(0.5 * np.sum(poly[:, 0] * q[:, 1] - poly[:, 1] * q[:, 0]))
        perims.append(np.sum(np.hypot(*(q - poly).T)))
    return np.array(areas), np.array(perims)


def energy(positions, box, ka, kp, a0, p0):
    a, p = areas_perimeters(positions, box)
    return float(np.sum(ka * (a - a0) ** 2 + kp * (p - p0) ** 2))


def fd_forces(energy_fn, positions, h=1e-6):
    """Central finite differences of an energy, -dE/dr, (N, 2)."""
    f = np.zeros_like(positions)
    for i in range(len(positions)):
        for ax in range(2):
            x = positions.copy()
            x[i, ax] += h
            ep = energy_fn(x)
            x[i, ax] -= 2 * h
            em = energy_fn(x)
            f[i, ax] = -(ep - em) / (2 * h)
    return f


MASK64 = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15


def mix(z):
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)


def normal_noise(seed, step, n):
    """Pure-Python reimplementation of the counter-based Gaussian noise."""
    key = (mix(mix(seed ^ GOLDEN) + step & MASK64)) & MASK64
    out = np.empty(n)
    for i in range(n):
        h1 = mix((key + ((2 * i + 1) * GOLDEN & MASK64)) & MASK64)
        h2 = mix(h1)
        u1 = ((h1 >> 11) + 0.5) * 2.0**-53
        u2 = (h2 >> 11) * 2.0**-53
        out[i] = np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
    return out
