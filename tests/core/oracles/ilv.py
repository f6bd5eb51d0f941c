"""numpy forms of the ILV cache's compiled passes, kept as test oracles (issue 17: one form per pass).

* :func:`candidates`          every record entered under a query point's cells (a superset of
                              the containing ones: what the grid's keys alone give)
* :func:`contains`            ``ilv.spatial.Snapshot.contains`` (``_contains_kernel``): the same
                              pairs in the same order
* :func:`lookup_irradiance`   the diffuse part of ``ilv.lookup.lookup`` (``_irradiance_kernel``):
                              containment, w_B (``criteria.spatial_weight_rate``) and the weighted
                              sums, array at a time (the kernel sums in another order)
"""
from __future__ import annotations

import numpy as np

from ilv_engine.ilv.criteria import spatial_weight_rate
from ilv_engine.ilv.lookup import needs_irradiance
from ilv_engine.ilv.spatial import _pack


def _ranges(snapshot, points, channel):
    """Per level and table: (table, query index, entry) of every entry under each query's key."""
    p = np.asarray(points, np.float64) - snapshot.origin
    p32 = p.astype(np.float32)
    channel = np.zeros(len(p), np.int64) if channel is None else np.asarray(channel, np.int64)
    for lvl in snapshot.levels:
        ijk = np.floor(p / (snapshot.h0 * 2.0 ** lvl)).astype(np.int64)
        key = _pack(np.full(len(p), lvl), ijk, channel)
        for table in snapshot.tables:
            keys = table[0]
            if len(keys) == 0:
                continue
            a = np.searchsorted(keys, key, "left")
            n = np.searchsorted(keys, key, "right") - a
            q = np.repeat(np.arange(len(p)), n)
            entry = np.repeat(a - np.cumsum(n) + n, n) + np.arange(len(q))
            yield table, q, entry, p32


def candidates(snapshot, points, channel=None):
    """Pairs (query index, record id) for every record whose grid cells hold the point."""
    qs, rs = [], []
    for table, q, entry, _ in _ranges(snapshot, points, channel):
        qs.append(q)
        rs.append(table[1][entry])
    if not qs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(qs), np.concatenate(rs)


def contains(snapshot, points, channel=None):
    """Pairs (query index, record id) of the records whose spheres contain the point."""
    qs, rs = [], []
    for table, q, entry, p in _ranges(snapshot, points, channel):
        sph = table[2][entry]
        d = p[q] - sph[:, :3]
        inside = np.einsum("ij,ij->i", d, d) < sph[:, 3]
        qs.append(q[inside])
        rs.append(table[1][entry[inside]])
    if not qs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(qs), np.concatenate(rs)


def lookup_irradiance(cache, s):
    """(count, W, E, Ec, uses) of ``cache.lookup(s)``'s diffuse part at every point of ``s``
    (points without a diffuse lobe get zeros); ``uses``: how many of the points used each record.
    A record counts within its radius at points seen through mirrors or glass (``s.footprint``
    finite), within its reach elsewhere."""
    n = len(s.p)
    crit = cache.settings.criteria
    rec = cache.records
    di = np.nonzero(needs_irradiance(cache.ctx.materials, s.mat))[0]
    q, r = contains(cache.spatial.snapshot(), s.p[di])
    qi = di[q]
    fp = np.full(n, np.nan) if getattr(s, "footprint", None) is None else np.asarray(s.footprint, np.float64)
    radius = np.where(np.isfinite(fp[qi]), rec.radius[r], rec.reach[r])
    w = spatial_weight_rate(crit, s.p[qi], s.ns[qi], rec.position[r], rec.normal[r], radius,
                            rec.change_rate[r], rec.wall[r])
    keep = w > 0
    qi, r, w = qi[keep], r[keep], w[keep]
    e = rec.irradiance[r]
    if cache.settings.use_gradient:
        delta = (s.p[qi] - rec.position[r]).astype(np.float32)
        e = np.maximum(e + np.einsum("kcx,kx->kc", rec.gradient[r], delta), 0.0)
    ec = rec.caustic[r]
    count = np.bincount(qi, minlength=n)
    wsum = np.bincount(qi, weights=w, minlength=n)
    safe = np.maximum(wsum, 1e-30)[:, None]
    irradiance = np.stack([np.bincount(qi, weights=w * e[:, c], minlength=n) for c in range(3)], 1) / safe
    caustic = np.stack([np.bincount(qi, weights=w * ec[:, c], minlength=n) for c in range(3)], 1) / safe
    weight = np.where(count > 0, wsum / np.maximum(count, 1), 0.0)
    return count, weight, irradiance, caustic, np.bincount(r, minlength=len(rec))
