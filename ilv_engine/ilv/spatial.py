"""The spatial half of the 5D structure: which records' validity spheres contain a point
(paper section 3; the directional half is ``icosahedron``).

The paper stores positions in a 3d-tree. Here the records' validity spheres
(centre x_B, radius r_B <= d_avg_B) go into a multi-level hashed grid: a
record of radius r is entered, at the level whose cell size h_l = h_0 2^l is at
least r, into the (at most 3 x 3 x 3) cells its sphere overlaps. A query point
then meets every record whose sphere may contain it by looking up *one* cell
per level. All of it is sorted uint64 keys searched by binary search (a
compiled pass, ``_contains_kernel``, per level and table), and insertions go to a small sorted
side table merged into the main one only when it grows (records are added
between frames without a full rebuild). ``benchmarks/bench_query.py``
(``python -m ilv_engine bench-query``) measures the whole 5D lookup and compares this
index with ``mathutils.kdtree`` (the paper's 3d-tree, one Python call per query). A numpy
form of the search is kept as the tests' oracle (``tests/core/oracles/ilv.py``).
"""
from __future__ import annotations

import numpy as np

from .. import jit

# key = level (4 bits) | channel (21 bits) | i, j, k (13 bits each), as uint64. Cell indices wrap
# modulo 2^13: distinct far-apart cells may share a key, which only adds candidates that the
# exact distance test removes. The channel files records by a second, discrete coordinate:
# the icosahedron face of their direction (the directional half of the 5D structure).
_BITS = 13
_MASK = (1 << _BITS) - 1
_CHANNEL_BITS = 21
MAX_CHANNEL = (1 << _CHANNEL_BITS) - 1


def _pack(level, ijk, channel):
    ijk = (ijk & _MASK).astype(np.uint64)
    return ((level.astype(np.uint64) << np.uint64(3 * _BITS + _CHANNEL_BITS))
            | (channel.astype(np.uint64) << np.uint64(3 * _BITS))
            | (ijk[:, 0] << np.uint64(2 * _BITS)) | (ijk[:, 1] << np.uint64(_BITS)) | ijk[:, 2])


class _Table:
    """Entries sorted by key: the owner id and the owner's sphere (x, y, z, r^2) beside each key,
    so a lookup reads candidates' spheres from contiguous memory.

    The three arrays are replaced together, never changed in place (``data`` is one tuple), so a
    reader that took ``data`` once sees one consistent table while a writer inserts.
    """

    def __init__(self):
        self.data = (np.zeros(0, np.uint64), np.zeros(0, np.int64), np.zeros((0, 4), np.float32))

    keys = property(lambda self: self.data[0])
    ids = property(lambda self: self.data[1])
    sphere = property(lambda self: self.data[2])

    def __len__(self):
        return len(self.data[0])

    def add_sorted(self, keys, ids, sphere):
        k, i, sph = self.data
        at = np.searchsorted(k, keys, "right")
        self.data = (np.insert(k, at, keys), np.insert(i, at, ids), np.insert(sph, at, sphere, axis=0))

    def keep(self, mask):
        k, i, sph = self.data
        self.data = (k[mask], i[mask], sph[mask])


class SpatialIndex:
    """Records (centre, radius) in a multi-level grid; batched containment queries."""

    def __init__(self, base_cell, origin=(0.0, 0.0, 0.0), max_level=14):
        self.h0 = float(base_cell)
        self.origin = np.asarray(origin, np.float64)
        self.max_level = int(max_level)
        self._main = _Table()
        self._side = _Table()
        self.levels = set()

    def __len__(self):
        return len(self._main) + len(self._side)

    def _level(self, radius):
        # cell size >= the sphere's radius, so the sphere overlaps at most 3 cells per axis
        # (up to 27 entries a record, about 15 on average; a query meets ~30-60 N r^3 candidates)
        lvl = np.ceil(np.log2(np.maximum(radius, 1e-30) / self.h0))
        return np.clip(lvl, 0, self.max_level).astype(np.int64)

    def insert(self, ids, centres, radii, channel=None):
        """Enter records ``ids`` with validity spheres (centres (n, 3), radii (n,)), optionally in channels."""
        ids = np.asarray(ids, np.int64)
        if len(ids) == 0:
            return
        channel = np.zeros(len(ids), np.int64) if channel is None else np.asarray(channel, np.int64)
        if (channel < 0).any() or (channel > MAX_CHANNEL).any():
            raise ValueError("channel out of range")
        c = np.asarray(centres, np.float64) - self.origin
        r = np.asarray(radii, np.float64)
        sph = np.concatenate([c, (r * r)[:, None]], axis=1).astype(np.float32)
        lvl = self._level(r)
        h = self.h0 * np.exp2(lvl)[:, None]
        lo = np.floor((c - r[:, None]) / h).astype(np.int64)
        hi = np.floor((c + r[:, None]) / h).astype(np.int64)
        self.levels.update(int(v) for v in np.unique(lvl))
        keys, rows = [], []
        huge = ((hi - lo) > 2).any(axis=1)  # wider than 3 top-level cells: enter every cell it overlaps
        for i in np.nonzero(huge)[0]:
            g = np.stack(np.meshgrid(*[np.arange(lo[i, a], hi[i, a] + 1) for a in range(3)], indexing="ij"), -1)
            g = g.reshape(-1, 3)
            keys.append(_pack(np.full(len(g), lvl[i]), g, np.full(len(g), channel[i])))
            rows.append(np.full(len(g), i))
        small = np.nonzero(~huge)[0]
        for dx in (0, 1, 2):
            for dy in (0, 1, 2):
                for dz in (0, 1, 2):
                    ijk = lo[small] + np.array([dx, dy, dz])
                    ok = (ijk <= hi[small]).all(axis=1)
                    keys.append(_pack(lvl[small][ok], ijk[ok], channel[small][ok]))
                    rows.append(small[ok])
        k = np.concatenate(keys)
        row = np.concatenate(rows)
        order = np.argsort(k)  # entries with equal keys may come in any order
        k, row = k[order], row[order]
        self._side.add_sorted(k, ids[row], sph[row])
        if len(self._side) > max(4096, len(self._main) // 4):
            self._merge()

    def _merge(self):
        # both tables are sorted: insert the side table at its positions (linear, no full sort)
        self._main.add_sorted(self._side.keys, self._side.ids, self._side.sphere)
        self._side = _Table()

    def remove(self, ids, channel=None):
        """Drop the entries of records ``ids`` (only those in ``channel`` when given)."""
        ids = np.asarray(ids, np.int64)
        for table in (self._main, self._side):
            drop = np.isin(table.ids, ids)
            if channel is not None:
                drop &= ((table.keys >> np.uint64(3 * _BITS)) & np.uint64(MAX_CHANNEL)) == np.uint64(channel)
            table.keep(~drop)

    def remove_pairs(self, ids, channels):
        """Drop the entries of (record, channel) pairs, all in one pass."""
        if len(ids) == 0:
            return
        ids = np.asarray(ids, np.int64)
        channels = np.asarray(channels, np.int64)
        span = int(max(ids.max(), 0)) + 1
        drop_keys = np.unique(channels * span + ids)
        for table in (self._main, self._side):
            ch = ((table.keys >> np.uint64(3 * _BITS)) & np.uint64(MAX_CHANNEL)).astype(np.int64)
            inside = table.ids < span
            key = ch * span + np.where(inside, table.ids, 0)
            table.keep(~(inside & np.isin(key, drop_keys)))

    def clear(self):
        self.__init__(self.h0, self.origin, self.max_level)

    def snapshot(self):
        """A consistent read-only view for queries that run while another thread inserts
        (the caller takes it under the lock that guards insertions; the queries need none)."""
        return Snapshot(self.h0, self.origin, tuple(sorted(self.levels)), (self._main.data, self._side.data))

    def contains(self, points, channel=None):
        """See :meth:`Snapshot.contains`."""
        return self.snapshot().contains(points, channel)


class Snapshot:
    """The index's levels and tables at one moment; queries on it are pure reads."""

    def __init__(self, h0, origin, levels, tables):
        self.h0, self.origin, self.levels, self.tables = h0, origin, levels, tables

    def contains(self, points, channel=None):
        """Pairs (query index, record id) of the records whose spheres contain the point (in the
        query's channel), by level, table, query and entry."""
        p = np.asarray(points, np.float64) - self.origin
        channel = np.zeros(len(p), np.int64) if channel is None else np.asarray(channel, np.int64)
        return self._pairs(_contains_kernel, p, channel)

    def centres_within(self, points, radius):
        """Pairs (query, record id) of the records whose centres lie within ``radius`` of ``points``
        (channel 0), each pair once (neighbour clamping's search, ``clamping``)."""
        p = np.asarray(points, np.float64) - self.origin
        rad = np.asarray(radius, np.float64) * (1.0 + 1e-5)  # the entries' centres are float32
        return self._pairs(_centres_within_kernel, p, rad)

    def _pairs(self, kernel, p, per_query):
        """``kernel(p, per_query, h, level, keys, ids, sphere)`` over every level and table, its
        pairs (query, record id) concatenated."""
        qs, rs = [], []
        for lvl in self.levels:
            for keys, ids, sphere in self.tables:
                if len(keys) == 0:
                    continue
                q, r = kernel(p, per_query, float(self.h0 * 2.0 ** lvl), int(lvl), keys, ids, sphere)
                qs.append(q)
                rs.append(r)
        if not qs:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.concatenate(qs), np.concatenate(rs)


@jit.helper
def cell_key(x, y, z, channel, h, lvl):
    """The key of the cell of size ``h`` at level ``lvl`` holding (x, y, z) (relative to the
    index's origin), for compiled kernels: ``_pack`` of one point."""
    mask = np.uint64(_MASK)
    ci = np.int64(np.floor(x / h))
    cj = np.int64(np.floor(y / h))
    ck = np.int64(np.floor(z / h))
    return ((np.uint64(lvl) << np.uint64(3 * _BITS + _CHANNEL_BITS)) | (np.uint64(channel) << np.uint64(3 * _BITS))
            | ((np.uint64(ci) & mask) << np.uint64(2 * _BITS)) | ((np.uint64(cj) & mask) << np.uint64(_BITS))
            | (np.uint64(ck) & mask))


@jit.kernel
def _contains_kernel(p, channel, h, lvl, keys, ids, sphere):
    """``Snapshot.contains`` for one level and one table: the pairs by query, then by entry."""
    n = p.shape[0]
    cap = max(2 * n, 16)
    q_out = np.empty(cap, np.int64)
    r_out = np.empty(cap, np.int64)
    m = 0
    for i in range(n):
        key = cell_key(p[i, 0], p[i, 1], p[i, 2], channel[i], h, lvl)
        a = np.searchsorted(keys, key)
        if a >= keys.shape[0] or keys[a] != key:
            continue
        x, y, z = np.float32(p[i, 0]), np.float32(p[i, 1]), np.float32(p[i, 2])
        e = a
        while e < keys.shape[0] and keys[e] == key:
            dx, dy, dz = x - sphere[e, 0], y - sphere[e, 1], z - sphere[e, 2]
            if dx * dx + dy * dy + dz * dz < sphere[e, 3]:
                if m == cap:
                    cap *= 2
                    q2, r2 = np.empty(cap, np.int64), np.empty(cap, np.int64)
                    q2[:m], r2[:m] = q_out[:m], r_out[:m]
                    q_out, r_out = q2, r2
                q_out[m] = i
                r_out[m] = ids[e]
                m += 1
            e += 1
    return q_out[:m].copy(), r_out[:m].copy()


# -- records whose centres lie near a point (neighbour clamping, ``clamping``) --------------------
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
    """``Snapshot.centres_within`` for one level (cell size ``h``) and one table of the index (channel 0):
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
