"""Neighbour clamping of record radii (Krivanek, Bouatouch, Pattanaik and Zara 2006, "Making
radiance and irradiance caching practical: adaptive caching and neighbor clamping").

A record's radius comes from its own gather (d_avg, the nearest hit): a record that happened to
see only far surfaces gets a large radius next to a record a wall made small, and its large
sphere paints one value over the small record's neighbourhood (the blotches of the irradiance
cache). Neighbour clamping bounds the radii by the triangle inequality between neighbours,

    r_i <= r_j + |x_i - x_j|,

applied when records are inserted: each new record i is clamped by the existing and the other
new records j near it, and each existing record j by the new ones. Only pairs whose smaller
record lies inside the larger one's sphere can break the inequality (|r_i - r_j| > d needs
d < max(r_i, r_j)), so the pairs are found by containment queries: the new spheres (a small
index of their own) queried at the existing records' centres and at the new centres, and the
store's index queried at the new centres. No radius goes below ``floor`` (the world minimum
radius) by clamping, and none grows.

Shrinking a stored radius in place is safe for both indexes: they keep the sphere a record had
when it was entered (a superset of the new one), and every weight reads ``records.radius``
(``criteria``), so a shrunk record stops counting where its new sphere ends.
"""
from __future__ import annotations

import numpy as np

from .spatial import SpatialIndex


def _pair_bounds(pos_q, rad_q, pos_i, q, i):
    """r_q + |x_q - x_i| of pairs (q, i)."""
    d = np.linalg.norm(np.asarray(pos_q[q], np.float64) - np.asarray(pos_i[i], np.float64), axis=1)
    return np.asarray(rad_q[q], np.float64) + d


def neighbour_clamp(spatial, records, position, radius, floor):
    """Clamp the radii of new records (``position`` (k, 3), ``radius`` (k,)) by their neighbours in
    ``records`` (indexed by ``spatial``) and by each other, and the neighbours' by theirs.

    Returns (the new records' radii, ids of the existing records to shrink, their new radii);
    the caller writes them (under the store's lock).
    """
    position = np.asarray(position, np.float64)
    radius = np.asarray(radius, np.float64)
    k = len(radius)
    bound = radius.copy()
    if k == 0:
        return bound, np.zeros(0, np.int64), np.zeros(0)
    new = SpatialIndex(spatial.h0, spatial.origin)
    new.insert(np.arange(k), position, radius)
    # new records among themselves: x_q inside sphere i bounds r_i by r_q + d
    q, i = new.contains(position)
    other = q != i
    q, i = q[other], i[other]
    np.minimum.at(bound, i, _pair_bounds(position, radius, position, q, i))
    # existing records j inside a new sphere i: r_i <= r_j + d (forgotten records have radius 0: left out)
    n = len(records)
    if n:
        lo, hi = (position - radius[:, None]).min(axis=0), (position + radius[:, None]).max(axis=0)
        pos = records.position
        near = np.nonzero((records.radius > 0) & (pos >= lo).all(axis=1) & (pos <= hi).all(axis=1))[0]
        if len(near):
            q, i = new.contains(pos[near])
            np.minimum.at(bound, i, _pair_bounds(pos, records.radius, position, near[q], i))
    clamped = np.minimum(radius, np.maximum(bound, floor))
    if n == 0:
        return clamped, np.zeros(0, np.int64), np.zeros(0)
    # existing records j whose spheres hold a new centre i: r_j <= r_i + d
    i, j = spatial.contains(position)
    if len(j) == 0:
        return clamped, np.zeros(0, np.int64), np.zeros(0)
    ids, at = np.unique(j, return_inverse=True)
    old = np.asarray(records.radius[ids], np.float64)
    shrunk = old.copy()
    np.minimum.at(shrunk, at, _pair_bounds(position, clamped, records.position, i, j))
    shrunk = np.minimum(old, np.maximum(shrunk, floor))
    change = shrunk < old
    return clamped, ids[change], shrunk[change]
