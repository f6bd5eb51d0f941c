"""Pictures of the ILV cache (people would rather look than read).

* ``weight_image``: the interpolation weight W of section 4.4 at each pixel's
  first shading point (0 where no record is valid: the render cache's maximum priority).
* ``record_image``: the records seen by the camera, splatted as dots (1 on a
  record's pixel, 0.5 on the ring of pixels around it), occluded ones left out.
"""
from __future__ import annotations

import numpy as np

from ..camera import generate_rays, project
from ..integrator import COMPONENTS, camera_chain, subset_of


def _first_shading_points(cache, camera):
    H, W = camera.height, camera.width
    yy, xx = np.mgrid[0:H, 0:W]
    px, py = xx.ravel(), yy.ravel()
    o, d = generate_rays(camera, px + 0.5, py + 0.5)
    n = len(px)
    scratch = {c: np.zeros((n, 3)) for c in COMPONENTS}
    sp = camera_chain(cache.ctx, cache.rt, o, d, np.arange(n), np.zeros(n, np.int64), np.ones(n, np.float32),
                         scratch, np.random.default_rng(0), None)
    return sp


def weight_image(cache, camera):
    """(H, W) float32: W at the first shading point seen through each pixel centre."""
    sp = _first_shading_points(cache, camera)
    out = np.zeros(camera.width * camera.height, np.float32)
    if len(sp.pixel):
        # keep one shading point per pixel (a pixel seen through glass may have several)
        _, first = np.unique(sp.pixel, return_index=True)
        look = cache.lookup(subset_of(sp.surface, first))
        out[sp.pixel[first]] = look.weight
    return out.reshape(camera.height, camera.width)


def record_image(cache, camera):
    """(H, W) float32 dots where visible records are (depth-tested against the pixel's first hit)."""
    H, W = camera.height, camera.width
    img = np.zeros((H, W), np.float32)
    rec = cache.records
    if len(rec) == 0:
        return img
    px, py, depth = project(camera, rec.position)
    ix, iy = np.floor(px).astype(np.int64), np.floor(py).astype(np.int64)
    inside = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H) & (depth > 0)
    ix, iy, pos = ix[inside], iy[inside], rec.position[inside]
    # visible: nothing between the eye and the record
    o, d = generate_rays(camera, ix + 0.5, iy + 0.5)
    to = pos - o
    dist = np.linalg.norm(to, axis=1)
    dirs = (to / np.maximum(dist, 1e-12)[:, None]).astype(np.float32)
    blocked = cache.ctx.tracer.occluded(o, dirs, dist * 0.995)
    ix, iy = ix[~blocked], iy[~blocked]
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            x, y = np.clip(ix + dx, 0, W - 1), np.clip(iy + dy, 0, H - 1)
            img[y, x] = np.maximum(img[y, x], 1.0 if dx == dy == 0 else 0.5)
    return img
