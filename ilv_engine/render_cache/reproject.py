"""Reprojection, depth culling and hole filling (Walter et al. 1999, sections 3-4; 2002).

Each frame every cached point is projected with the new camera and z-buffered
(the nearest point wins a pixel). A point that won its pixel but lies much
farther than the average depth of its 3x3 neighbourhood is an occluded point seen
through a gap between nearer points, and is culled (unless it was computed for the
last frame or for the current view: those are right by construction, silhouettes
included, where the average mixes near and far depths). Pixels left without a point
are filled from their neighbours: a 3x3 filter with weights 4 (centre), 2 (edges)
and 1 (corners) over the pixels that have points, and where the 3x3 finds none a
7x7 box prefilter (Walter, Drettakis, Greenberg 2002).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import project
from .points import MAX_AGE


@dataclass
class Frame:
    """The reprojected image; pixels without a point have ``point == -1``."""

    color: np.ndarray    # (H, W, 3) float32 (holes filled by ``fill_holes``)
    depth: np.ndarray    # (H, W) float32, inf where empty
    point: np.ndarray    # (H, W) int64 slot of the winning point, -1 where empty
    age: np.ndarray      # (H, W) uint8, MAX_AGE where empty
    weight: np.ndarray   # (H, W) float32 ILV weight W of the point (0 where empty)
    count: np.ndarray    # (H, W) int32 points that projected into the pixel (before z-test)

    @property
    def empty(self):
        return self.point < 0


def _neighbour_sum(a, weights):
    """Sum over the 3x3 neighbourhood with a 3x3 weight table (zero padding)."""
    H, W = a.shape[:2]
    pad = np.pad(a, ((1, 1), (1, 1)) + ((0, 0),) * (a.ndim - 2))
    out = np.zeros_like(a, dtype=np.float32)
    for dy in range(3):
        for dx in range(3):
            w = weights[dy][dx]
            if w:
                out += w * pad[dy:dy + H, dx:dx + W]
    return out


def reproject(points, camera, depth_tolerance=0.1, view=None):
    """Project the live points of ``points`` (a PointCache) into ``camera``; z-buffer and depth-cull them.

    ``view``: the id of the current camera view; points computed for it are never culled.
    """
    H, W = camera.height, camera.width
    npx = H * W
    slots = np.nonzero(points.alive)[0]
    depth_img = np.full(npx, np.inf, np.float32)
    point_img = np.full(npx, -1, np.int64)
    count = np.zeros(npx, np.int32)
    if len(slots):
        px, py, depth = project(camera, points.position[slots])
        ix, iy = np.floor(px).astype(np.int64), np.floor(py).astype(np.int64)
        near = 0.0 if camera.is_ortho else 1e-6
        ok = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H) & (depth > near) & np.isfinite(depth)
        slots, pix, depth = slots[ok], (iy * W + ix)[ok], depth[ok].astype(np.float32)
        count = np.bincount(pix, minlength=npx).astype(np.int32)
        # a point computed for the current view was hit by its own pixel's ray: it wins that pixel
        zkey = depth if view is None else np.where(points.view[slots] == view, -1.0, depth).astype(np.float32)
        zbuf = np.full(npx, np.inf, np.float32)
        np.minimum.at(zbuf, pix, zkey)
        win = np.nonzero(zkey <= zbuf[pix])[0]
        np.minimum.at(depth_img, pix[win], depth[win])
        # ties (equal depth): the youngest point of the pixel
        order = win[np.lexsort((points.age[slots[win]], pix[win]))]
        upix, first = np.unique(pix[order], return_index=True)
        point_img[upix] = slots[order[first]]
    depth2 = depth_img.reshape(H, W)
    point2 = point_img.reshape(H, W)
    # depth culling: farther than the 3x3 neighbourhood's average depth by more than the tolerance
    has = point2 >= 0
    dsum = _neighbour_sum(np.where(has, depth2, 0.0).astype(np.float32), ((1, 1, 1), (1, 1, 1), (1, 1, 1)))
    dcnt = _neighbour_sum(has.astype(np.float32), ((1, 1, 1), (1, 1, 1), (1, 1, 1)))
    avg = dsum / np.maximum(dcnt, 1)
    # points computed for the previous frame (age 0) are exempt: shot through their own pixel, they
    # are right at silhouettes, where the average mixes near and far depths (else they would be
    # culled and recomputed forever there)
    slot = np.where(has, point2, 0)
    fresh = has & ((points.age[slot] == 0) | ((points.view[slot] == view) if view is not None else False))
    culled = has & ~fresh & (depth2 > avg * (1.0 + depth_tolerance)) & (dcnt >= 3)
    point2 = np.where(culled, -1, point2)
    depth2 = np.where(culled, np.inf, depth2).astype(np.float32)
    has = point2 >= 0
    sel = np.where(has, point2, 0)
    color = np.where(has[..., None], points.radiance[sel], 0.0).astype(np.float32)
    age = np.where(has, points.age[sel], MAX_AGE).astype(np.uint8)
    weight = np.where(has, points.weight[sel], 0.0).astype(np.float32)
    return Frame(color, depth2, point2, age, weight, count.reshape(H, W))


FILL_3X3 = ((1, 2, 1), (2, 4, 2), (1, 2, 1))


def fill_holes(frame):
    """Fill pixels without a point from their neighbours (3x3 weighted, 7x7 prefilter where sparse)."""
    has = ~frame.empty
    hasf = has.astype(np.float32)
    num = _neighbour_sum(frame.color * hasf[..., None], FILL_3X3)
    den = _neighbour_sum(hasf, FILL_3X3)
    color = frame.color.copy()
    hole = ~has
    near = hole & (den > 0)
    color[near] = num[near] / den[near, None]
    sparse = hole & (den == 0)
    if sparse.any():
        # 7x7 box prefilter: three passes of the 3x3 box reach three pixels out
        box = ((1, 1, 1), (1, 1, 1), (1, 1, 1))
        n, d = frame.color * hasf[..., None], hasf
        for _ in range(3):
            n, d = _neighbour_sum(n, box), _neighbour_sum(d, box)
        ok = sparse & (d > 0)
        color[ok] = n[ok] / d[ok, None]
    frame.color = color
    return frame
