"""Record refresh (issue 16): old records of a still view gathered again, their estimates averaged.

A record is one hemisphere gather (equation 5) of a few thousand rays: its irradiance carries
that gather's noise for as long as it lives, and the records' noise shows in the image as
blotches of the records' size that no amount of refinement of the render cache's points
removes. ``refresh_records`` gathers again at a record's own position, normal and view direction
and averages the new estimate into it, a running mean over the record's ``gathers``: E, its
gradient, the caustic irradiance and the glossy magnitude M; the light vector D is the mean of
the gathers' unit vectors weighted by what each gather saw along it (the luminance of M for a
glossy record, whose D is the lobe's mean direction; of E for a diffuse one, whose D is the
irradiance's), renormalised. After k gathers a record's variance is 1 / k of one gather's.

The radius stays the record's unless the new gather's is clearly smaller (below
``CLOSER`` times it): a nearest hit the first gather missed (a thin wall, a corner; the radius
then drops to ``NEAREST_HIT_MARGIN`` d_min). Keeping the smaller of the two on every refresh made
the radius the minimum over k noisy gathers (the nearest hit of a few thousand rays is a noisy
minimum itself): it kept shrinking while the view stayed, coverage fell and more records were
made. d_avg and the wall's plane stay the first gather's.

``ViewRefresh`` is the viewport session's use of it (``ILVSettings.refresh_age`` /
``refresh_per_frame``, off at ``refresh_age = 0``): while the camera stays still and the method is
ilv, every frame refreshes up to ``refresh_per_frame`` (at most ``MAX_PER_FRAME``) of the records
this view's lookups have used since it began (``records.uses`` went up) that were made or last
refreshed at least ``refresh_age`` viewport frames ago (``records.created``; the session counts
``cache.frame``), oldest first. With a records thread (the session's, where deferred records are
made) it runs there, one job at a time, so it never lengthens a frame, and a stop event ends it
after its current batch of ``BATCH`` records (the camera moved, the settings or scene changed);
without one it runs after the frame's shading, bounded by what is left of the frame's time budget.
A lookup on a shading thread that reads a record while the records thread writes it may see its
old and new fields mixed for that one sample (both estimates of the same record), which still
frames' refinement averages away. What the user sees: a still view's blotches fade over the next
frames as the render cache's refinement re-shades the pixels (with the refreshed records) and
averages them into its points; a moving view is not affected (its records are new anyway).
"""
from __future__ import annotations

import threading
import time

import numpy as np

from ..sampling import luminance
from ..surface import subset_of, surface_at
from ..tracer import offset_distances
from . import records as record_fields

AVERAGED = ("irradiance", "gradient", "caustic", "glossy_magnitude")  # running means by gathers
CLOSER = 0.5         # a new radius below this share of the record's is a nearer wall, not noise
BATCH = 4            # records one gather call of the records thread refreshes (a stop waits for one)
MAX_PER_FRAME = 1024  # refresh_per_frame's bound (the Blender property's max)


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


def refresh_records(cache, ids, rng, cancel=None, stop=None, batch=None):
    """Gather again at records ``ids`` of ``cache`` and average the new estimates into them (the
    module docstring). Returns how many were refreshed (records whose surface is no longer where
    they are, or whose new gather is not finite, are left as they were).

    ``cancel`` is the gathers' (``integrator.check_cancel``: it raises ``Cancelled``); ``stop``
    (a ``threading.Event``) is read before each batch of at most ``batch`` records (None: all in
    one) and ends the work there."""
    ids = np.unique(np.asarray(ids, np.int64))
    step = len(ids) if batch is None else max(int(batch), 1)
    done = 0
    for a in range(0, len(ids), max(step, 1)):
        if stop is not None and stop.is_set():
            break
        done += _refresh_batch(cache, ids[a:a + step], rng, cancel)
    return done


def _refresh_batch(cache, ids, rng, cancel):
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
        merged["light_vector"] = _merged_light_vector(cache, rec, ids, g, new)
        merged = record_fields.with_change_rate(merged)
        for name, value in merged.items():
            getattr(rec, name)[ids] = value
        r = rec.radius[ids]
        rec.radius[ids] = np.where(new["radius"] < CLOSER * r, new["radius"], r)  # the indexes hold a superset
        rec.reach[ids] = np.minimum(rec.reach[ids], rec.radius[ids])
        rec.gathers[ids] = np.minimum(g.astype(np.int64) + 1, 2 ** 31 - 1)
        rec.created[ids] = cache.frame
        cache.stats["gather_rays"] += len(ids) * cache.settings.gather_m * cache.settings.gather_n
        cache.stats["records_refreshed"] = cache.stats.get("records_refreshed", 0) + len(ids)
    return int(len(ids))


def _merged_light_vector(cache, rec, ids, g, new):
    """D of records ``ids`` after one more gather ``new``: the unit vectors weighted by the
    luminance each gather saw along them (M for glossy records, E for diffuse ones; the old
    vector counts ``g`` gathers of the old mean), renormalised; by gather count where both are 0."""
    glossy = cache.ctx.materials.spec_on[rec.material[ids]]
    field = np.where(glossy[:, None], rec.glossy_magnitude[ids], rec.irradiance[ids])
    new_field = np.where(glossy[:, None], new["glossy_magnitude"], new["irradiance"])
    w_old, w_new = g * luminance(field), luminance(new_field)
    none = (w_old + w_new) <= 0
    w_old, w_new = np.where(none, g, w_old), np.where(none, 1.0, w_new)
    d = rec.light_vector[ids] * w_old[:, None] + new["light_vector"] * w_new[:, None]
    dn = np.linalg.norm(d, axis=1, keepdims=True)
    return np.where(dn > 1e-12, d / np.maximum(dn, 1e-30), new["light_vector"])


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
        self._job = None                    # the records thread's refresh, if one runs
        self._stop = threading.Event()      # ends it
        self._sec_per_record = None         # measured by the refreshes run in the frame

    def after_frame(self, cache, view, still, rng, pool=None, seconds_left=None, cancel=None):
        """Call after each frame's shading with the session's view id and whether the camera
        stayed still. ``pool`` (an executor: the records thread) runs the refresh there, else it
        runs now, on at most the records ``seconds_left`` has time for (None: no bound).
        Returns the number of records refreshed now, or handed to ``pool``; 0 while the setting
        is off, the view moves, or the records thread's refresh is still running. Re-raises what
        the last finished job raised."""
        if not still:
            self._stop.set()  # the camera moved: the running job ends after its batch
        if self._job is not None:
            if not self._job.done():
                return 0
            job, self._job = self._job, None
            job.result()
        ids = self._due(cache, view, still)
        if pool is None and seconds_left is not None:
            afford = seconds_left / self._sec_per_record if self._sec_per_record else BATCH
            ids = ids[:max(int(afford), 0) if seconds_left > 0 else 0]
        if len(ids) == 0:
            return 0
        if pool is None:
            return self._timed(cache, ids, rng, cancel, None)
        self._stop = threading.Event()
        job_rng = np.random.default_rng(rng.integers(0, 2 ** 63))
        self._job = pool.submit(self._timed, cache, ids, job_rng, cancel, self._stop)
        return int(len(ids))

    def _due(self, cache, view, still):
        st = cache.settings
        if st.refresh_age <= 0 or st.refresh_per_frame <= 0:
            return np.zeros(0, np.int64)
        with cache.lock:
            uses = cache.records.uses.copy()
        if not still or view != self._view or cache is not self._cache or len(uses) < len(self._uses):
            self._cache, self._view, self._uses = cache, view, uses
            return np.zeros(0, np.int64)
        used = uses > 0
        used[:len(self._uses)] = uses[:len(self._uses)] > self._uses
        with cache.lock:
            return due(cache, used, st.refresh_age, min(st.refresh_per_frame, MAX_PER_FRAME))

    def _timed(self, cache, ids, rng, cancel, stop):
        t = time.perf_counter()
        n = refresh_records(cache, ids, rng, cancel, stop, BATCH if stop is not None else None)
        if n:
            self._sec_per_record = (time.perf_counter() - t) / n
        return n

    def join(self):
        """End the records thread's refresh after its current batch and wait for it; re-raises
        what it raised."""
        self._stop.set()
        job, self._job = self._job, None
        if job is not None:
            job.result()
