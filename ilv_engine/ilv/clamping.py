"""Neighbour clamping of record radii (Krivanek, Bouatouch, Pattanaik and Zara 2006, "Making
radiance and irradiance caching practical: adaptive caching and neighbor clamping").

A record's radius comes from its own gather (d_avg, the nearest hit): a record that happened to
see only far surfaces gets a large radius next to a record a wall made small, and its large
sphere paints one value over the small record's neighbourhood (the blotches of the irradiance
cache). Neighbour clamping bounds the radii by the triangle inequality between neighbours,

    r_i <= r_j + |x_i - x_j|,

applied when records are inserted: each new record i is clamped by the existing and the other
new records j near it, and each existing record j by the new ones. A pair can only break the
inequality when the smaller record's centre lies inside the larger one's sphere (r_i > r_j + d
needs r_j < r_i and d < r_i), so the pairs are found without a scan of the store:

* the new records among themselves: a small index of their own spheres, queried at their centres;
* existing records j that bound a new record i (r_j < r_i, x_j inside sphere i): the centres in
  the store's spatial index near x_i (``spatial.Snapshot.centres_within``: every entry of the
  cells within r_i of x_i, each level's rows of cells a run of its sorted keys);
* existing records j that a new record bounds (r_j > r_i + d, so x_i inside sphere j): the
  store's index queried at the new centres.

No radius goes below ``floor`` (the world minimum radius) by clamping, and none grows.
Shrinking a stored radius in place is safe for both indexes: they keep the sphere a record had
when it was entered (a superset of the new one), and every weight reads ``records.radius``
(``criteria``), so a shrunk record stops counting where its new sphere ends. The same superset
is why the search above reads the index's entries but takes the radii from ``records.radius``.
"""
from __future__ import annotations

import numpy as np

from .spatial import SpatialIndex


def _pair_bounds(pos_q, rad_q, pos_i, q, i):
    """r_q + |x_q - x_i| of pairs (q, i)."""
    d = np.linalg.norm(np.asarray(pos_q[q], np.float64) - np.asarray(pos_i[i], np.float64), axis=1)
    return np.asarray(rad_q[q], np.float64) + d


def neighbour_clamp(spatial, position_old, radius_old, position, radius, floor):
    """Clamp the radii of new records (``position`` (k, 3), ``radius`` (k,)) by their neighbours
    among the existing records (``position_old``, ``radius_old``: the store's first n records,
    indexed by the snapshot ``spatial``) and by each other, and the neighbours' by theirs.

    Returns (the new records' radii, ids of the existing records to shrink, their new radii);
    the caller writes them (under the store's lock, by ``np.minimum``: radii only shrink).
    """
    position = np.asarray(position, np.float64)
    radius = np.asarray(radius, np.float64)
    k, n = len(radius), len(radius_old)
    bound = radius.copy()
    none = np.zeros(0, np.int64), np.zeros(0)
    if k == 0:
        return bound, *none
    new = SpatialIndex(spatial.h0, spatial.origin)
    new.insert(np.arange(k), position, radius)
    # new records among themselves: x_q inside sphere i bounds r_i by r_q + d
    q, i = new.contains(position)
    other = q != i
    np.minimum.at(bound, i[other], _pair_bounds(position, radius, position, q[other], i[other]))
    if n:
        # existing records j inside a new sphere i with r_j < r_i: r_i <= r_j + d (forgotten
        # records are out of the index and have radius 0: left out)
        i, j = spatial.centres_within(position, radius)
        rj = radius_old[j]
        keep = (rj > 0) & (rj < radius[i])
        i, j = i[keep], j[keep]
        np.minimum.at(bound, i, _pair_bounds(position_old, radius_old, position, j, i))
    clamped = np.minimum(radius, np.maximum(bound, floor))
    if n == 0:
        return clamped, *none
    # existing records j whose spheres hold a new centre i and r_j > r_i: r_j <= r_i + d
    i, j = spatial.contains(position)
    keep = radius_old[j] > clamped[i]
    i, j = i[keep], j[keep]
    if len(j) == 0:
        return clamped, *none
    ids, at = np.unique(j, return_inverse=True)
    old = np.asarray(radius_old[ids], np.float64)
    shrunk = old.copy()
    np.minimum.at(shrunk, at, _pair_bounds(position, clamped, position_old, i, j))
    shrunk = np.minimum(old, np.maximum(shrunk, floor))
    change = shrunk < old
    return clamped, ids[change], shrunk[change]
