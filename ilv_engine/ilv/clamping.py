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
  the store's spatial index near x_i (``_centres_within_kernel``: every entry of the cells within
  r_i of x_i, each level's rows of cells a run of its sorted keys);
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

from .. import jit
from .spatial import _BITS, _CHANNEL_BITS, _MASK, SpatialIndex


def _pair_bounds(pos_q, rad_q, pos_i, q, i):
    """r_q + |x_q - x_i| of pairs (q, i)."""
    d = np.linalg.norm(np.asarray(pos_q[q], np.float64) - np.asarray(pos_i[i], np.float64), axis=1)
    return np.asarray(rad_q[q], np.float64) + d


def centres_within(spatial, points, radius):
    """Pairs (query, record id) of the records in ``spatial`` (a snapshot) whose centres lie
    within ``radius`` of ``points``, each pair once."""
    p = np.asarray(points, np.float64) - spatial.origin
    rad = np.asarray(radius, np.float64) * (1.0 + 1e-5)  # the entries' centres are float32
    qs, rs = [], []
    for lvl in spatial.levels:
        for keys, ids, sphere in spatial.tables:
            if len(keys):
                q, r = _centres_within_kernel(p, rad, float(spatial.h0 * 2.0 ** lvl), int(lvl), keys, ids, sphere)
                qs.append(q)
                rs.append(r)
    if not qs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(qs), np.concatenate(rs)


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
        i, j = centres_within(spatial, position, radius)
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


_LEVEL_SHIFT = 3 * _BITS + _CHANNEL_BITS
_CELL_BITS = (1 << (3 * _BITS)) - 1  # a key's cell (i, j, k)
_CELL_RUNS = 256  # at most this many (i, j) cells in a query's box: one run of keys each (their k
                   # range), else one run per row i (its j range, every k)


@jit.helper
def _wrapped_runs(c0, c1, mask):
    """Cells c0..c1 as at most two runs (a0, b0), (a1, b1) of masked indices (they wrap modulo
    2^13); an empty run has a > b."""
    if c1 - c0 >= mask:
        return np.int64(0), mask, np.int64(1), np.int64(0)
    if (c0 & mask) <= (c1 & mask):
        return c0 & mask, c1 & mask, np.int64(1), np.int64(0)
    return c0 & mask, mask, np.int64(0), c1 & mask


@jit.helper
def _scan_run(keys, ids, sphere, lo_key, hi_key, h, i, x, y, z, r, q_out, r_out, m):
    """Append (i, id) for the entries with keys lo_key..hi_key that lie in their record's centre's
    cell and whose centre is within r of (x, y, z). Returns (q_out, r_out, m), grown as needed."""
    mask = np.int64(_MASK)
    e = np.searchsorted(keys, lo_key)
    while e < keys.shape[0] and keys[e] <= hi_key:
        sx, sy, sz = sphere[e, 0], sphere[e, 1], sphere[e, 2]
        dx, dy, dz = x - sx, y - sy, z - sz
        if dx * dx + dy * dy + dz * dz < r * r:
            home = (((np.int64(np.floor(sx / h)) & mask) << (2 * _BITS))
                    | ((np.int64(np.floor(sy / h)) & mask) << _BITS) | (np.int64(np.floor(sz / h)) & mask))
            if np.int64(keys[e] & np.uint64(_CELL_BITS)) == home:
                if m == q_out.shape[0]:
                    q2, r2 = np.empty(2 * m, np.int64), np.empty(2 * m, np.int64)
                    q2[:m], r2[:m] = q_out[:m], r_out[:m]
                    q_out, r_out = q2, r2
                q_out[m] = i
                r_out[m] = ids[e]
                m += 1
        e += 1
    return q_out, r_out, m


@jit.kernel
def _centres_within_kernel(p, rad, h, lvl, keys, ids, sphere):
    """``centres_within`` for one level (cell size ``h``) and one table of the index (channel 0):
    for each query i, the entries of the cells within rad_i of p_i (each cell (i, j)'s k range,
    or each row i's j range, is one run of sorted keys) whose record's centre lies within rad_i.
    A record has an entry in every cell its sphere overlaps, so in its centre's cell: only that
    one is taken (each record once)."""
    mask = np.int64(_MASK)
    full = np.int64(1 << _BITS)
    q_out = np.empty(max(16, 4 * p.shape[0]), np.int64)
    r_out = np.empty(q_out.shape[0], np.int64)
    m = 0
    base = np.uint64(lvl) << np.uint64(_LEVEL_SHIFT)
    bits = np.uint64(_BITS)
    for i in range(p.shape[0]):
        x, y, z, r = p[i, 0], p[i, 1], p[i, 2], rad[i]
        ci0, ci1 = np.int64(np.floor((x - r) / h)), np.int64(np.floor((x + r) / h))
        cj0, cj1 = np.int64(np.floor((y - r) / h)), np.int64(np.floor((y + r) / h))
        ck0, ck1 = np.int64(np.floor((z - r) / h)), np.int64(np.floor((z + r) / h))
        ci1, cj1 = min(ci1, ci0 + full - 1), min(cj1, cj0 + full - 1)
        by_cell = (ci1 - ci0 + 1) * (cj1 - cj0 + 1) <= _CELL_RUNS
        for ci in range(ci0, ci1 + 1):
            row = base | (np.uint64(ci & mask) << (bits + bits))
            if by_cell:
                for cj in range(cj0, cj1 + 1):
                    cell = row | (np.uint64(cj & mask) << bits)
                    a0, b0, a1, b1 = _wrapped_runs(ck0, ck1, mask)
                    for a, b in ((a0, b0), (a1, b1)):
                        if a <= b:
                            q_out, r_out, m = _scan_run(keys, ids, sphere, cell | np.uint64(a), cell | np.uint64(b),
                                                        h, i, x, y, z, r, q_out, r_out, m)
            else:
                a0, b0, a1, b1 = _wrapped_runs(cj0, cj1, mask)
                for a, b in ((a0, b0), (a1, b1)):
                    if a <= b:
                        q_out, r_out, m = _scan_run(keys, ids, sphere, row | (np.uint64(a) << bits),
                                                    row | (np.uint64(b) << bits) | np.uint64(mask), h, i, x, y, z,
                                                    r, q_out, r_out, m)
    return q_out[:m].copy(), r_out[:m].copy()
