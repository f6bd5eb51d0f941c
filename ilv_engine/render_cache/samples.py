"""The render cache's new samples (Walter et al. 1999, section 3): how many a frame takes, their
shading and their points, and the ray test of old points that an edit may have hidden.

One sample a chosen pixel per frame, shaded with the integrator's ``shade_pixels`` (the ILV
cache's ``indirect`` where the method is ilv); each sample's point is where its own camera ray hit
(so a silhouette pixel's point is the surface its colour came from). The viewport session
(``session.py``) calls these with its threads, settings and random stream.
"""
from __future__ import annotations

import numpy as np

from ..camera import generate_rays, project
from ..integrator import COMPONENTS, shade_pixels

SHADE_CHUNK = 16384  # pixels shaded in one batch


def sample_count(npx, fraction, budget_ms, sec_per_pixel, overhead_s):
    """Pixels to sample this frame: ``fraction`` of the ``npx`` pixels, or with a frame budget
    (``budget_ms``) and a measured cost a pixel what the budget has time for after the fixed work
    of the last frame (``overhead_s``), at least 16."""
    if budget_ms is not None and sec_per_pixel:
        left = budget_ms / 1000.0 - overhead_s
        return int(np.clip(left / sec_per_pixel, 16, npx))
    return int(np.clip(round(fraction * npx), 1, npx))


def occluded(ctx, camera, position, normal):
    """Whether other scene geometry hides each position from ``camera`` (one ray per point).

    Hidden: the ray through the point meets a surface clearly before it, or, within a
    thousandth of its distance, a surface of another orientation (a point at the very
    corner of a wall seen from outside, where no offset can tell before from behind).
    """
    px, py, _ = project(camera, position)
    o, d = generate_rays(camera, px, py)
    t = np.einsum("ij,ij->i", position - o, d)
    hits = ctx.tracer.intersect(o, d, t * (1.0 + 1e-3))
    hidden = hits.hit & (hits.t < t * (1.0 - 1e-3))
    near = hits.hit & ~hidden
    if near.any():
        ng = ctx.tri_ng[hits.prim[near]]
        hidden[near] = np.abs(np.einsum("ij,ij->i", ng, normal[near])) < 0.9
    return hidden


def shade_samples(ctx, settings, camera, idx, rng, indirect, pool, threads, background_distance, object_index,
                  chunk=SHADE_CHUNK, shade=shade_pixels):
    """Radiance, reprojection position, ILV weight W, the seen side's geometric normal and object id of
    the pixels ``idx`` (one sample each with ``settings``; background pixels get a zero normal and
    a position ``background_distance`` away, object id -1; ``object_index``: the scene's per
    triangle object, ignored when it does not match the triangles).

    The pixels are shaded in chunks of at most ``chunk`` pixels (a whole first picture would
    otherwise hold every pixel's gather rays at once: +1.2 GB at 256 x 256) on ``threads`` threads
    of ``pool`` (embree and numpy's large array operations release the GIL), each with its own
    random stream drawn from ``rng``; ``shade`` is ``integrator.shade_pixels`` or a stand-in of it.
    """
    W = camera.width
    px, py = idx % W, idx // W
    weights = np.ones(len(idx))
    radiance = np.zeros((len(idx), 3), np.float32)
    # threads threads (one: the ILV cache is filled in a fixed order and a fixed seed gives the same frames)
    threads = threads if len(idx) >= 512 else 1
    chunks = max(threads, -(-len(idx) // chunk))
    chunks = -(-chunks // threads) * threads  # a multiple of the threads keeps them busy to the end
    parts = np.array_split(np.arange(len(idx)), chunks)
    seeds = rng.integers(0, 2 ** 63, len(parts))

    o = np.zeros((len(idx), 3), np.float32)
    d = np.zeros((len(idx), 3), np.float32)
    t = np.zeros(len(idx), np.float32)
    prim = np.zeros(len(idx), np.int32)

    def work(k):
        part = parts[k]
        if len(part) == 0:
            return
        w = np.ones(len(part))
        first = {}
        res = shade(ctx, settings, camera, px[part], py[part],
                    np.random.default_rng(seeds[k]), indirect=indirect, weights=w, sample_xy=first)
        radiance[part] = sum(res[c] for c in COMPONENTS)
        weights[part] = w
        # each sample's own ray and its first hit (the session's sample_settings): the point's position
        o[part], d[part], t[part], prim[part] = first["o"], first["d"], first["t"], first["prim"]

    if threads == 1:
        for k in range(len(parts)):
            work(k)
    else:
        list(pool.map(work, range(len(parts))))
    hit = prim >= 0
    t = np.where(hit, t, background_distance)
    position = (o + d * t[:, None]).astype(np.float32)
    normal = np.zeros((len(idx), 3), np.float32)
    if hit.any():
        ng = ctx.tri_ng[prim[hit]]
        normal[hit] = np.where((np.einsum("ij,ij->i", ng, d[hit]) > 0)[:, None], -ng, ng)
    obj = np.full(len(idx), -1, np.int32)  # the object each point lies on (priority_edges)
    if len(object_index) == len(ctx.tri_ng):
        obj[hit] = object_index[prim[hit]]
    return radiance, position, weights.astype(np.float32), normal, obj
