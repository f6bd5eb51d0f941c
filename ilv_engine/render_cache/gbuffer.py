"""The surfaces behind the render cache's holes: a G-buffer of the empty pixels (issue 14).

After reprojection the pixels without a point (a disocclusion, the side of an object that just
came into view) are filled from their neighbours (``holes.fill_holes``). Blind, that fill spreads
a wall's colour over the object in front of it. So the surface each hole shows is found first:
one primary ray through the pixel centre (``camera.generate_rays``), traced only for the holes
(``Tracer.intersect``, batched), gives its depth, geometric normal and object, what a deferred
renderer's G-buffer holds (Saito & Takahashi 1990), and the fill takes colour only from
neighbours on the same surface.

:func:`trace_pixels` is the primary-ray tracing shared with ``flicker.first_hits``.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..camera import generate_rays, project

log = logging.getLogger("ilv_preview")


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
