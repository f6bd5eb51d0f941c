"""The surface each pixel shows: a G-buffer of primary hits (issue 14).

After reprojection the pixels without a point (a disocclusion, the side of an object that just
came into view) are filled from their neighbours (``holes.fill_holes``). Blind, that fill spreads
a wall's colour over the object in front of it. So the surface each hole shows is found first:
one primary ray through the pixel centre (``camera.generate_rays``), traced only for the holes
(``Tracer.intersect``, batched), gives its depth, geometric normal and object, what a deferred
renderer's G-buffer holds (Saito & Takahashi 1990), and the fill takes colour only from
neighbours on the same surface.

The viewport traces every pixel's primary ray each frame (:func:`primary_gbuffer`: one coherent
ray a pixel, 4-20 ms at 256 x 256 to 512 x 512 on two cores, a G-buffer as a hybrid renderer
rasterizes it) and keeps a reprojected point only where it lies on the surface its pixel's ray met
(:func:`keep_visible`). Depth culling alone cannot see a surface that has no points yet: the far side
of a wall the camera swings round, a face that turns into view. Points behind it (the room it
hides) reprojected onto it and showed there until sampled. With the G-buffer such pixels are holes
of a known surface, filled only from that surface and sampled first; geometric edges are where
the pixels' rays put them.

:func:`trace_pixels` is the primary-ray tracing shared with ``flicker.first_hits``.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .. import jit
from ..camera import generate_rays, inverse4, project
from .points import MAX_AGE
from .reproject import _empty_culled_kernel

log = logging.getLogger("ilv_preview")

SAME_PLANE = 0.01   # a point within this share of the pixel's hit depth of the hit's plane lies on its surface
BANDS_PER_THREAD = 4  # pieces of a picture's primary rays a thread takes in turns


@dataclass
class HoleSurface:
    """What the primary ray through each pixel centre of ``mask`` met (other pixels: none)."""

    mask: np.ndarray      # (H, W) bool: the pixels traced (the frame's holes)
    depth: np.ndarray     # (H, W) float32 view-space depth along -Z, as ``reproject.Frame.depth``; inf: background or not traced
    normal: np.ndarray    # (H, W, 3) float32 unit geometric normal facing the camera; 0 where none
    object: np.ndarray    # (H, W) int32 object id (``SceneModel.object_index``), -1 background or not traced
    position: np.ndarray  # (H, W, 3) float32 world position of the hit; 0 where none

    @classmethod
    def empty(cls, shape):
        """Nothing traced (every pixel's surface unknown)."""
        H, W = shape
        return cls(np.zeros((H, W), bool), np.full((H, W), np.inf, np.float32), np.zeros((H, W, 3), np.float32),
                   np.full((H, W), -1, np.int32), np.zeros((H, W, 3), np.float32))


def trace_pixels(tracer, camera, px, py):
    """Primary rays through the pixel centres (px + 0.5, py + 0.5) of ``camera`` traced by ``tracer``
    (a ``tracer.Tracer``; its alpha test applies): ``(hits, origins, dirs, position, normal)`` with
    ``position`` the hit points (0 for background) and ``normal`` the hit triangle's unit geometric
    normal flipped to face the ray's origin (0 for background), (n, 3) float32 each."""
    o, d = generate_rays(camera, np.asarray(px, np.float64) + 0.5, np.asarray(py, np.float64) + 0.5)
    hits = tracer.intersect(o, d)
    hit = hits.hit
    position = np.zeros((len(o), 3), np.float32)
    normal = np.zeros((len(o), 3), np.float32)
    position[hit] = o[hit] + d[hit] * hits.t[hit, None]
    if hit.any():
        tri = np.asarray(tracer.triangles, np.float32)[hits.prim[hit]]
        ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-30)
        flip = np.einsum("ij,ij->i", ng, d[hit]) > 0
        ng[flip] *= -1.0
        normal[hit] = ng
    return hits, o, d, position, normal


def hole_surfaces(ctx, camera, mask, object_index):
    """:class:`HoleSurface` of the pixels ``mask`` ((H, W) bool, the frame's holes) of ``camera``: one
    ray through each one's centre (``ctx.tracer``). ``object_index``: the scene's per-triangle object
    id (``SceneModel.object_index``); one that does not match the triangles gives every hit -1, as
    ``samples.shade_samples`` gives the points. A ``mask`` of another shape than the camera's
    picture traces nothing (logged): the fill then treats the holes as of unknown surface."""
    H, W = int(camera.height), int(camera.width)
    mask = np.asarray(mask, bool)
    if mask.shape != (H, W):
        log.warning("hole_surfaces: mask %s does not match the %d x %d picture; nothing traced", mask.shape, W, H)
        return HoleSurface.empty((H, W))
    surface = HoleSurface.empty((H, W))
    surface.mask = mask.copy()
    flat = np.flatnonzero(mask)
    if len(flat) == 0:
        return surface
    hits, _, _, position, normal = trace_pixels(ctx.tracer, camera, flat % W, flat // W)
    hit = hits.hit
    depth = np.full(len(flat), np.inf, np.float32)
    if hit.any():
        depth[hit] = project(camera, position[hit])[2]
    obj = np.full(len(flat), -1, np.int32)
    object_index = np.asarray(object_index)
    if len(object_index) == int(ctx.tracer.triangle_count):
        obj[hit] = object_index[hits.prim[hit]]
    surface.depth.ravel()[flat] = depth
    surface.normal.reshape(-1, 3)[flat] = normal
    surface.object.ravel()[flat] = obj
    surface.position.reshape(-1, 3)[flat] = position
    return surface


def primary_gbuffer(ctx, camera, object_index, threads=1):
    """:class:`HoleSurface` of every pixel of ``camera`` (``mask`` all True): the ray through each
    pixel centre (as ``camera.generate_rays``), traced in bands on ``threads`` threads
    (``Tracer.intersect`` releases the GIL; its alpha test applies). ``object_index`` as in
    :func:`hole_surfaces`."""
    H, W = int(camera.height), int(camera.width)
    n = H * W
    surface = HoleSurface.empty((H, W))
    surface.mask[:] = True
    if n == 0:
        return surface
    inv = inverse4(camera.projection_matrix @ camera.view_matrix).astype(np.float64)
    o = np.empty((n, 3), np.float32)
    d = np.empty((n, 3), np.float32)
    t = np.empty(n, np.float32)
    prim = np.empty(n, np.int32)
    bands = max(1, min(BANDS_PER_THREAD * max(int(threads), 1), H))

    def band(k, _worker):
        a, b = k * H // bands * W, (k + 1) * H // bands * W
        _pixel_rays_kernel(inv, W, H, a, b, o, d)
        t[a:b], prim[a:b] = ctx.tracer.first_hits(o[a:b], d[a:b])

    jit.in_turns(band, bands, threads)
    object_index = np.asarray(object_index)
    if len(object_index) != int(ctx.tracer.triangle_count):
        object_index = np.full(max(int(ctx.tracer.triangle_count), 1), -1, np.int32)
    vz = camera.view_matrix[2].astype(np.float32)
    _gbuffer_kernel(o, d, t, prim, np.ascontiguousarray(ctx.tri_ng, np.float32),
                    np.ascontiguousarray(object_index, np.int32), vz, surface.depth.ravel(),
                    surface.normal.reshape(-1, 3), surface.object.ravel(), surface.position.reshape(-1, 3))
    return surface


def background_radiance(ctx, camera, mask):
    """(n, 3) float32: what the primary rays through the centres of the pixels ``mask`` ((H, W) bool, their
    rays met no surface: the G-buffer's background) see, as ``camera_chain`` counts a camera ray's miss:
    the world along it and the lights camera rays see. The viewport shows it in a background hole
    instead of a fill from the background samples around it (a world image stays sharp while moving)."""
    H, W = mask.shape
    flat = np.flatnonzero(mask)
    if len(flat) == 0:
        return np.zeros((0, 3), np.float32)
    o, d = generate_rays(camera, (flat % W) + 0.5, (flat // W) + 0.5)
    out = ctx.lights.intersect(o, d, np.full(len(flat), np.inf, np.float32), camera_ray=True)
    env = ctx.lights.environment
    if not env.is_black:
        out = out + env.radiance(d)
    return np.asarray(out, np.float32)


def keep_visible(frame, surface, points, same_plane=SAME_PLANE):
    """Empty the pixels of ``frame`` (a ``reproject.Frame``) whose point does not lie on the surface
    ``surface`` (:func:`primary_gbuffer`) says the pixel shows: another object, the other side, off
    the hit's tangent plane by more than ``same_plane`` of its depth, a surface point where the ray
    met the background or a background point where it met a surface. The points stay cached (another
    view may see them). Returns the count of pixels emptied; a ``surface`` of another shape changes
    nothing (logged)."""
    H, W = frame.point.shape
    if surface.depth.shape != (H, W):
        log.warning("keep_visible: G-buffer %s for a %d x %d frame; nothing checked", surface.depth.shape, W, H)
        return 0
    if frame.change is None:  # (a frame made without them: their defaults for pixels without a point)
        frame.change = np.zeros((H, W), np.float32)
    if frame.offset is None:
        frame.offset = np.full((H, W, 2), 0.5, np.float32)
    if frame.variance is None:
        frame.variance = np.full((H, W), -1.0, np.float32)  # (unknown)
    off = np.zeros((H, W), np.bool_)
    emptied = int(_off_surface_kernel(frame.point, points.object, points.normal, points.position, surface.depth,
                                      surface.normal, surface.object, surface.position, np.float32(same_plane), off))
    if emptied:  # (emptied as reproject empties culled pixels)
        _empty_culled_kernel(frame.point, frame.depth, off, frame.color, frame.age, frame.weight, frame.change,
                             frame.offset, frame.variance, np.uint8(MAX_AGE), 0, H)
    return emptied


@jit.kernel
def _pixel_rays_kernel(inv, W, H, a, b, o, d):
    """Rays ``a`` to ``b`` (row-major pixel indices) through the pixel centres, as ``camera.generate_rays``
    makes them: from the near plane's unprojection toward the far plane's (``inv``: the inverse of
    projection x view, float64)."""
    i = a
    while i < b:
        row = i // W
        y = 1.0 - 2.0 * (row + 0.5) / H
        # the row's terms of the unprojection (its y) once, then each pixel's x; three reciprocals a ray
        # where nine divisions were (15 -> 4 ms for 512 x 512 rays on one core)
        c0, c1 = y * inv[0, 1] + inv[0, 3], y * inv[1, 1] + inv[1, 3]
        c2, c3 = y * inv[2, 1] + inv[2, 3], y * inv[3, 1] + inv[3, 3]
        end = min(b, (row + 1) * W)
        for j in range(i, end):
            x = 2.0 * ((j - row * W) + 0.5) / W - 1.0
            b0 = x * inv[0, 0] + c0
            b1 = x * inv[1, 0] + c1
            b2 = x * inv[2, 0] + c2
            b3 = x * inv[3, 0] + c3
            rn, rf = 1.0 / (b3 - inv[3, 2]), 1.0 / (b3 + inv[3, 2])  # the near (z = -1) and far (z = 1) points' 1 / w
            nx, ny, nz = (b0 - inv[0, 2]) * rn, (b1 - inv[1, 2]) * rn, (b2 - inv[2, 2]) * rn
            dx, dy, dz = (b0 + inv[0, 2]) * rf - nx, (b1 + inv[1, 2]) * rf - ny, (b2 + inv[2, 2]) * rf - nz
            ln = np.sqrt(dx * dx + dy * dy + dz * dz)
            r = 1.0 / ln if ln > 0 else 1.0
            o[j, 0], o[j, 1], o[j, 2] = nx, ny, nz
            d[j, 0], d[j, 1], d[j, 2] = dx * r, dy * r, dz * r
        i = end


@jit.kernel
def _gbuffer_kernel(o, d, t, prim, tri_ng, object_index, vz, depth, normal, obj, position):
    """Each ray's hit: position, view depth (along -Z), the geometric normal facing the ray, object id."""
    for i in range(len(prim)):
        p = prim[i]
        if p < 0 or not t[i] < np.inf:
            continue
        x = o[i, 0] + d[i, 0] * t[i]
        y = o[i, 1] + d[i, 1] * t[i]
        z = o[i, 2] + d[i, 2] * t[i]
        position[i, 0], position[i, 1], position[i, 2] = x, y, z
        depth[i] = -(x * vz[0] + y * vz[1] + z * vz[2] + vz[3])
        nx, ny, nz = tri_ng[p, 0], tri_ng[p, 1], tri_ng[p, 2]
        if nx * d[i, 0] + ny * d[i, 1] + nz * d[i, 2] > 0:
            nx, ny, nz = -nx, -ny, -nz
        normal[i, 0], normal[i, 1], normal[i, 2] = nx, ny, nz
        obj[i] = object_index[p]


@jit.kernel
def _off_surface_kernel(point, p_obj, p_nrm, p_pos, s_depth, s_nrm, s_obj, s_pos, same_plane, off):
    """``keep_visible``'s test: ``off`` set where the pixel's point does not lie on its surface; returns
    their count."""
    H, W = point.shape
    count = 0
    for y in range(H):
        for x in range(W):
            s = point[y, x]
            if s < 0:
                continue
            background = not s_depth[y, x] < np.inf
            p_background = p_nrm[s, 0] == 0 and p_nrm[s, 1] == 0 and p_nrm[s, 2] == 0
            if background:
                ok = p_background
            elif p_background or p_obj[s] != s_obj[y, x]:
                ok = False
            else:
                mx, my, mz = s_nrm[y, x, 0], s_nrm[y, x, 1], s_nrm[y, x, 2]
                facing = mx * p_nrm[s, 0] + my * p_nrm[s, 1] + mz * p_nrm[s, 2]
                plane = (mx * (p_pos[s, 0] - s_pos[y, x, 0]) + my * (p_pos[s, 1] - s_pos[y, x, 1])
                         + mz * (p_pos[s, 2] - s_pos[y, x, 2]))
                ok = facing > 0 and abs(plane) <= same_plane * s_depth[y, x]
            if not ok:
                off[y, x] = True
                count += 1
    return count
