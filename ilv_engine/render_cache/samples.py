"""The render cache's new samples (Walter et al. 1999, section 3): how many a frame takes, their
shading and their points, and the ray test of old points that an edit may have hidden.

One sample a chosen pixel per frame, shaded with the integrator's ``shade_pixels`` (the ILV
cache's ``indirect`` where the method is ilv); each sample's point is where its own camera ray hit
(so a silhouette pixel's point is the surface its colour came from). The viewport session
(``session.py``) calls these with its threads, settings and random stream. What
``PointCache.accumulate`` needs to tell whether a sample lies on a point's surface comes from
here too: the world size of a pixel (``pixel_footprint``), whether the sample's material is
view-dependent (``view_dependence``), and where inside its pixel a point lies (``subpixel``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import generate_rays, inverse4, project
from ..integrator import COMPONENTS, shade_pixels
from ..sampling import luminance

SHADE_CHUNK = 16384  # pixels shaded in one batch
# ``sample_count``: a still view's samples get up to this many times the fixed work, and at most this long
STILL_SHADE_RATIO = 4.0
STILL_SHADE_MAX_S = 0.5
MIN_SHADE_SHARE = 0.25  # ``sample_count``: the share of a frame budget the samples get however long the fixed work
# a GGX lobe is view-dependent enough to count as glossy (``view_dependence``) when its share of
# the reflectance, lum(F0) / (lum(kd) + lum(F0)), is at least this: Principled's default specular
# layer on a light diffuse wall (F0 0.034 beside kd 0.68: 5 %) is not, on a dark one (kd 0.05: 40 %) it is
GLOSSY_SHARE = 0.1


@dataclass
class Samples:
    """A frame's new samples (``shade_samples``), one per chosen pixel."""

    radiance: np.ndarray   # (n, 3) float32
    position: np.ndarray   # (n, 3) float32 where the sample's own ray hit (background: far along it)
    weight: np.ndarray     # (n,) float32 ILV weight W
    normal: np.ndarray     # (n, 3) float32 the seen side's geometric normal (0: background)
    object: np.ndarray     # (n,) int32 object id (-1: background)
    material: np.ndarray   # (n,) int32 material index (-1: background)
    direction: np.ndarray  # (n, 3) float32 the ray's unit direction


def pixel_footprint(camera, position):
    """(n,) float32 world size of a pixel at each position's depth: depth x the pixel's angle (the
    larger of its width and height), or an orthographic camera's pixel size."""
    P = camera.projection_matrix
    size = max(2.0 / (camera.width * max(abs(P[0, 0]), 1e-30)), 2.0 / (camera.height * max(abs(P[1, 1]), 1e-30)))
    if camera.is_ortho:
        return np.full(len(position), size, np.float32)
    return (np.maximum(project(camera, position)[2], 0.0) * size).astype(np.float32)


def view_dependence(materials, material):
    """(glossy, delta) (n,) bool of the material indices ``material`` (-1: background, neither) in
    the ``MaterialTable``: delta mirror / glass, and glossy (delta, or a GGX lobe of at least
    GLOSSY_SHARE of the reflectance). Textures that vary a material are not looked at (its row)."""
    lum_s = np.where(materials.spec_on, luminance(materials.f0), 0.0)
    share = lum_s / np.maximum(luminance(materials.kd) + lum_s, 1e-12)
    glossy_row = materials.delta | (materials.spec_on & (share >= GLOSSY_SHARE))
    m = np.asarray(material)
    hit = m >= 0
    rows = np.where(hit, m, 0)
    return hit & glossy_row[rows], hit & materials.delta[rows]


def subpixel(camera, position, idx):
    """(n, 2) float32: where in its pixel ``idx`` (flat indices) each position projects, in [0, 1)^2
    (``Frame.offset``'s convention: (px - x, py - y)); clipped into the pixel."""
    px, py, _ = project(camera, position)
    W = camera.width
    off = np.stack([px - idx % W, py - idx // W], axis=1)
    return np.clip(np.nan_to_num(off, nan=0.5), 0.0, np.float32(1.0 - 1e-6)).astype(np.float32)


def sample_count(npx, fraction, budget_ms, sec_per_pixel, overhead_s, still_frames=0):
    """Pixels to sample this frame: ``fraction`` of the ``npx`` pixels, or with a frame budget
    (``budget_ms``) and a measured cost a pixel what the budget has time for after the fixed work
    of the last frame (``overhead_s``), but at least MIN_SHADE_SHARE of the budget's worth (where the
    fixed work alone overruns the budget, a large viewport on few cores, the frame runs over
    rather than sample nothing: 16 pixels a frame never filled a 1280 x 800 view), at least 16.
    The ``still_frames``-th frame of a still view samples at least min(still_frames, STILL_SHADE_RATIO)
    times its fixed work's worth, at most STILL_SHADE_MAX_S: a frame that repeats its fixed work for a
    few samples converged slowly (Cornell Box 1 at 512 x 512, 100 ms: about 150 samples a still frame,
    relMSE 0.0066 after 10 s against Cycles 1024 spp), and nothing moves meanwhile; the ramp and the
    cap bound how late the first frame of a new move starts (a frame is not stopped midway)."""
    if budget_ms is not None and sec_per_pixel:
        left = max(budget_ms / 1000.0 - overhead_s, MIN_SHADE_SHARE * budget_ms / 1000.0)
        if still_frames > 0:
            left = max(left, min(min(still_frames, STILL_SHADE_RATIO) * overhead_s, STILL_SHADE_MAX_S))
        return int(np.clip(left / sec_per_pixel, 16, npx))
    return int(np.clip(round(fraction * npx), 1, npx))


def store_samples(points, camera, view, still, idx, slot, samples, change, materials, s_dir, offset, since=None):
    """A frame's :class:`Samples` of the pixels ``idx`` (flat) into ``points`` (a ``PointCache``): each
    averages into the point its pixel shows (``slot``, -1: none) where that point lies on its surface
    (``PointCache.accumulate``, with this view's id, ``still``, footprints, ``s_dir`` and ``since``), else it
    becomes a new point (its ``change``, view dependence from the ``MaterialTable`` ``materials`` and
    direction). ``offset`` ((H, W, 2), written): where in each sampled pixel its value lies, its
    point's (mean) position or the new sample's. Returns (the radiance each pixel shows, the slot of
    the point each sample is in now, how many samples a point took)."""
    eye = inverse4(camera.view_matrix)[:3, 3].astype(np.float32)
    taken, shown = points.accumulate(slot, view, still, eye, samples.position, samples.radiance, samples.weight,
                                     samples.object, samples.normal, samples.direction,
                                     pixel_footprint(camera, samples.position), s_dir, since)
    new = ~taken
    glossy, delta = view_dependence(materials, samples.material[new])
    where = np.array(slot, np.int64)
    where[new] = points.add(samples.position[new], shown[new], samples.weight[new], samples.object[new], view,
                            samples.normal[new], change[new], glossy, delta, samples.direction[new])
    offset.reshape(-1, 2)[idx] = subpixel(camera, points.position[where], idx)
    return shown, where, int(taken.sum())


def unfilled_first(chosen, unfilled, count, rng):
    """The frame's sample pixels (flat indices, sorted) with the holes the fill could not reach from
    their own surface first (``Frame.unfilled``, a flat bool image): all of them (``count`` of them at
    random when there are more), then the error diffusion's ``chosen`` pixels, as many as the
    count leaves, picked at random (which keeps their spread in proportion to the priority)."""
    holes = np.flatnonzero(unfilled)
    count = int(count)
    if len(holes) == 0:
        return chosen
    if len(holes) >= count:
        return np.sort(rng.choice(holes, count, replace=False))
    rest = chosen[~unfilled[chosen]]
    if len(rest) > count - len(holes):
        rest = rng.choice(rest, count - len(holes), replace=False)
    return np.sort(np.concatenate([holes, rest]).astype(np.int64))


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
    """The :class:`Samples` of the pixels ``idx``: radiance, reprojection position, ILV weight W, the
    seen side's geometric normal, object id, material and ray direction (one sample each with
    ``settings``; background pixels get a zero normal and a position ``background_distance``
    away, object and material -1; ``object_index``: the scene's per triangle object, ignored when
    it does not match the triangles).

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
    material = np.full(len(idx), -1, np.int32)
    material[hit] = ctx.scene.material_index[prim[hit]]
    return Samples(radiance, position, weights.astype(np.float32), normal, obj, material, d)
