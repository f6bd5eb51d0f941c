"""The spatial half of the 5D structure: which records' validity spheres contain a point.

The paper stores positions in a 3d-tree. Here the records' validity spheres
(centre x_B, radius r_B <= d_avg_B) go into a multi-level hashed grid: a
record of radius r is entered, at the level whose cell size h_l = h_0 2^l is at
least 2r, into the (at most 2 x 2 x 2) cells its sphere overlaps. A query point
then meets every record whose sphere may contain it by looking up *one* cell
per level. All of it is sorted int64 keys and ``np.searchsorted``, so thousands
of lookups cost a handful of numpy calls, and insertions go to a small sorted
side table merged into the main one only when it grows (records are added
between frames without a full rebuild). ``benchmarks/bench_ilv_query.py``
compares it with ``mathutils.kdtree`` (the paper's 3d-tree, one Python call per
query).
"""
from __future__ import annotations

import numpy as np

_BITS = 20
_OFFSET = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1


def _pack(level, ijk):
    ijk = (ijk + _OFFSET) & _MASK
    return ((level.astype(np.int64) << (3 * _BITS)) | (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS)
            | ijk[:, 2])


class SpatialIndex:
    """Records (centre, radius) in a multi-level grid; batched containment queries."""

    def __init__(self, base_cell, origin=(0.0, 0.0, 0.0), max_level=14):
        self.h0 = float(base_cell)
        self.origin = np.asarray(origin, np.float64)
        self.max_level = int(max_level)
        self._keys = np.zeros(0, np.int64)
        self._ids = np.zeros(0, np.int64)
        self._side_keys = np.zeros(0, np.int64)
        self._side_ids = np.zeros(0, np.int64)
        self.levels = set()

    def __len__(self):
        return len(self._keys) + len(self._side_keys)

    def _level(self, radius):
        # cell size >= the sphere's diameter, so the sphere overlaps at most 2 cells per axis
        lvl = np.ceil(np.log2(np.maximum(2.0 * radius, 1e-30) / self.h0))
        return np.clip(lvl, 0, self.max_level).astype(np.int64)

    def insert(self, ids, centres, radii):
        """Enter records ``ids`` with validity spheres (centres (n, 3), radii (n,))."""
        ids = np.asarray(ids, np.int64)
        if len(ids) == 0:
            return
        c = np.asarray(centres, np.float64) - self.origin
        r = np.asarray(radii, np.float64)
        lvl = self._level(r)
        h = self.h0 * np.exp2(lvl)[:, None]
        lo = np.floor((c - r[:, None]) / h).astype(np.int64)
        hi = np.floor((c + r[:, None]) / h).astype(np.int64)
        keys, owners = [], []
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    ijk = lo + np.array([dx, dy, dz])
                    ok = (ijk <= hi).all(axis=1)
                    keys.append(_pack(lvl[ok], ijk[ok]))
                    owners.append(ids[ok])
        self.levels.update(int(v) for v in np.unique(lvl))
        k = np.concatenate(keys)
        o = np.concatenate(owners)
        k = np.concatenate([self._side_keys, k])
        o = np.concatenate([self._side_ids, o])
        order = np.argsort(k, kind="stable")
        self._side_keys, self._side_ids = k[order], o[order]
        if len(self._side_keys) > max(4096, len(self._keys) // 4):
            self._merge()

    def _merge(self):
        k = np.concatenate([self._keys, self._side_keys])
        o = np.concatenate([self._ids, self._side_ids])
        order = np.argsort(k, kind="stable")
        self._keys, self._ids = k[order], o[order]
        self._side_keys = np.zeros(0, np.int64)
        self._side_ids = np.zeros(0, np.int64)

    def remove(self, ids):
        """Drop every entry of records ``ids``."""
        ids = np.asarray(ids, np.int64)
        keep = ~np.isin(self._ids, ids)
        self._keys, self._ids = self._keys[keep], self._ids[keep]
        keep = ~np.isin(self._side_ids, ids)
        self._side_keys, self._side_ids = self._side_keys[keep], self._side_ids[keep]

    def clear(self):
        self.__init__(self.h0, self.origin, self.max_level)

    def candidates(self, points):
        """Pairs (query index, record id) for every record whose grid cells hold the point.

        A superset of the records whose spheres contain the point: callers test the
        exact distance (``criteria.spatial_weight`` does).
        """
        p = np.asarray(points, np.float64) - self.origin
        qs, rs = [], []
        for lvl in sorted(self.levels):
            ijk = np.floor(p / (self.h0 * 2.0 ** lvl)).astype(np.int64)
            key = _pack(np.full(len(p), lvl), ijk)
            for keys, ids in ((self._keys, self._ids), (self._side_keys, self._side_ids)):
                if len(keys) == 0:
                    continue
                a = np.searchsorted(keys, key, "left")
                b = np.searchsorted(keys, key, "right")
                n = b - a
                if not n.any():
                    continue
                q = np.repeat(np.arange(len(p)), n)
                start = np.repeat(a - np.cumsum(n) + n, n)
                rs.append(ids[start + np.arange(len(q))])
                qs.append(q)
        if not qs:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.concatenate(qs), np.concatenate(rs)
