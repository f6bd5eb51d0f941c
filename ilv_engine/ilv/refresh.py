"""Record refresh (issue 16): old records of a still view gathered again, their estimates averaged.

A record is one hemisphere gather (equation 5) of a few thousand rays: its irradiance carries
that gather's noise for as long as it lives, and the records' noise shows in the image as
blotches of the records' size that no amount of refinement of the render cache's points
removes. ``refresh_records`` gathers again at a record's own position, normal and view direction
and averages the new estimate into it, a running mean over the record's ``gathers``: E, its
gradient, the caustic irradiance, the glossy magnitude M and the light vector D (renormalised);
the radius becomes the smaller of the two (the new gather may have seen a nearer wall), the
other fields (d_avg, the wall's plane) stay. After k gathers a record's variance is 1 / k of one
gather's.

``ViewRefresh`` is the viewport session's use of it (``ILVSettings.refresh_age`` /
``refresh_per_frame``, off at ``refresh_age = 0``): while the camera stays still and the method is
ilv, every frame refreshes up to ``refresh_per_frame`` of the records this view's lookups have
used since it began (``records.uses`` went up) that were made or last refreshed at least
``refresh_age`` viewport frames ago (``records.created``; the session counts ``cache.frame``),
oldest first. What the user sees: a still view's blotches fade over the next frames as the
render cache's refinement re-shades the pixels (with the refreshed records) and averages them
into its points; a moving view is not affected (its records are new anyway).
"""
from __future__ import annotations

import numpy as np

from ..surface import subset_of, surface_at
from ..tracer import offset_distances
from . import records as record_fields

AVERAGED = ("irradiance", "gradient", "caustic", "glossy_magnitude")  # running means by gathers


def record_surfaces(cache, ids):
    """(Surface, rows): the surface interactions at records ``ids``, rebuilt by a short ray along
    each record's view direction onto its own point (triangle, geometric normal, texture rows),
    with the record's position, normal and view direction; ``rows`` are the ids' indices that hit
    their record's surface again (material and side as recorded; forgotten records, radius 0, not)."""
    rec = cache.records
    p = rec.position[ids].astype(np.float32)
    wo = rec.sigma[ids].astype(np.float32)
    n = rec.normal[ids].astype(np.float32)
    h = 8.0 * offset_distances(p, n)
    o = (p + wo * h[:, None]).astype(np.float32)
    hits = cache.ctx.tracer.intersect(o, -wo, 2.0 * h)
    ok = hits.hit & (rec.radius[ids] > 0)
    mat = cache.ctx.scene.material_index[np.maximum(hits.prim, 0)]
    ok &= mat == rec.material[ids]
    rows = np.flatnonzero(ok)
    s = surface_at(cache.ctx, o, -wo, hits, rows)
    same_side = np.einsum("ij,ij->i", s.ng, n[rows]) > 0
    rows, s = rows[same_side], subset_of(s, np.flatnonzero(same_side))
    s.p, s.ns, s.wo = p[rows], n[rows], wo[rows]
    return s, rows


def refresh_records(cache, ids, rng, cancel=None):
    """Gather again at records ``ids`` of ``cache`` and average the new estimates into them (the
    module docstring). Returns how many were refreshed (records whose surface is no longer where
    they are, or whose new gather is not finite, are left as they were)."""
    ids = np.unique(np.asarray(ids, np.int64))
    if len(ids) == 0:
        return 0
    s, rows = record_surfaces(cache, ids)
    if len(rows) == 0:
        return 0
    ids = ids[rows]
    footprint = record_fields.pixel_footprint(cache.camera, s.p)
    new = record_fields.compute(cache.ctx, cache.rt, cache.settings, s, rng, cancel, footprint,
                                cache.diagonal, cache.frame)
    ok = record_fields.finite_rows(new)
    ids, new = ids[ok], {k: np.asarray(v)[ok] for k, v in new.items()}
    with cache.lock:
        rec = cache.records
        g = np.maximum(rec.gathers[ids], 1).astype(np.float32)
        merged = {}
        for name in AVERAGED:
            old = getattr(rec, name)[ids]
            w = g.reshape((-1,) + (1,) * (old.ndim - 1))
            merged[name] = (old * w + new[name]) / (w + 1)
        d = rec.light_vector[ids] * g[:, None] + new["light_vector"]
        dn = np.linalg.norm(d, axis=1, keepdims=True)
        merged["light_vector"] = np.where(dn > 1e-12, d / np.maximum(dn, 1e-30), new["light_vector"])
        merged = record_fields.with_change_rate(merged)
        for name, value in merged.items():
            getattr(rec, name)[ids] = value
        rec.radius[ids] = np.minimum(rec.radius[ids], new["radius"])  # the indexes hold a superset
        rec.gathers[ids] = np.minimum(g.astype(np.int64) + 1, 2 ** 31 - 1)
        rec.created[ids] = cache.frame
        cache.stats["gather_rays"] += len(ids) * cache.settings.gather_m * cache.settings.gather_n
        cache.stats["records_refreshed"] = cache.stats.get("records_refreshed", 0) + len(ids)
    return int(len(ids))


def due(cache, used, age, count):
    """Up to ``count`` ids of the records flagged in ``used`` (bool per record) made or refreshed at
    least ``age`` frames before ``cache.frame``, oldest first (then by id); forgotten ones not."""
    rec = cache.records
    n = min(len(used), len(rec))
    created = rec.created[:n]
    cand = np.flatnonzero(used[:n] & (rec.radius[:n] > 0) & (cache.frame - created >= age))
    return cand[np.argsort(created[cand], kind="stable")[:max(int(count), 0)]]


class ViewRefresh:
    """The viewport session's refresh of a still view's records (the module docstring)."""

    def __init__(self):
        self._cache = self._view = None
        self._uses = np.zeros(0, np.int32)  # the records' uses when the view began

    def after_frame(self, cache, view, still, rng, cancel=None):
        """Call after each frame's shading with the session's view id and whether the camera
        stayed still. Returns the number of records refreshed (0 while the setting is off)."""
        st = cache.settings
        if st.refresh_age <= 0 or st.refresh_per_frame <= 0:
            return 0
        with cache.lock:
            uses = cache.records.uses.copy()
        if not still or view != self._view or cache is not self._cache or len(uses) < len(self._uses):
            self._cache, self._view, self._uses = cache, view, uses
            return 0
        used = uses > 0
        used[:len(self._uses)] = uses[:len(self._uses)] > self._uses
        return refresh_records(cache, due(cache, used, st.refresh_age, st.refresh_per_frame), rng, cancel)
