"""Edge-aware hole filling (Walter, Drettakis, Greenberg 2002, section 4): the render cache's empty pixels.

Pixels left without a point after reprojection and depth culling are filled from their
neighbours: a 3x3 filter with weights 4 (centre), 2 (edges) and 1 (corners) over the pixels
that have points, and where the 3x3 finds none a 7x7 box prefilter. Pixels farther than that
from every point (a sparse first picture, a wide disocclusion) are filled by growing the
filled region: 7x7 box passes, each from the colours of the pass before, until every pixel
has a colour (at most 16 passes). One kernel (``jit``); its numpy definition is the test
oracle ``tests/core/oracles/render_cache.py``.
"""
from __future__ import annotations

import numpy as np

from .. import jit


def fill_holes(frame):
    """Fill the pixels of ``frame`` (a ``reproject.Frame``) without a point from their neighbours."""
    has = ~frame.empty
    n_holes = int(has.size - has.sum())
    if n_holes == 0 or n_holes == has.size:  # nothing to fill, or nothing to fill from
        return frame
    color = np.array(frame.color, np.float32, order="C")  # a copy: the frame's colours are the points'
    _fill_kernel(color, has)
    frame.color = color
    return frame


@jit.helper
def _window_sum(color, mask, y, x, radius, tent):
    """Colour sum and weight over the ``mask`` pixels within ``radius`` of (y, x): weights 1, or with
    ``tent`` (2 - |dy|) (2 - |dx|) (4 at the centre, 2 at the edges, 1 at the corners for radius 1)."""
    H, W = mask.shape
    r = g = b = den = np.float32(0.0)
    for yy in range(max(y - radius, 0), min(y + radius + 1, H)):
        for xx in range(max(x - radius, 0), min(x + radius + 1, W)):
            if mask[yy, xx]:
                w = np.float32((2 - abs(yy - y)) * (2 - abs(xx - x))) if tent else np.float32(1.0)
                r += w * color[yy, xx, 0]
                g += w * color[yy, xx, 1]
                b += w * color[yy, xx, 2]
                den += w
    return r, g, b, den


@jit.kernel
def _fill_kernel(color, has):
    """``fill_holes`` in place: the 3x3 weighted filter, the 7x7 box where it finds nothing, then
    7x7 growth passes (each from the colours of the pass before) until every pixel is filled."""
    H, W = has.shape
    known = has.copy()
    left = np.zeros((H, W), np.bool_)
    n_left = 0
    for y in range(H):
        for x in range(W):
            if has[y, x]:
                continue
            r, g, b, den = _window_sum(color, has, y, x, 1, True)
            if den == 0:
                r, g, b, den = _window_sum(color, has, y, x, 3, False)
            if den > 0:  # (writing into the hole now is safe: these filters read points only)
                known[y, x] = True
                color[y, x, 0], color[y, x, 1], color[y, x, 2] = r / den, g / den, b / den
            else:
                left[y, x] = True
                n_left += 1
    ys = np.empty(n_left, np.int64)
    xs = np.empty(n_left, np.int64)
    k = 0
    for y in range(H):
        for x in range(W):
            if left[y, x]:
                ys[k], xs[k] = y, x
                k += 1
    new = np.zeros((n_left, 3), np.float32)
    for _ in range(16):
        if k == 0:
            break
        got = np.zeros(k, np.bool_)
        n_got = 0
        for i in range(k):
            y, x = ys[i], xs[i]
            r, g, b, den = _window_sum(color, known, y, x, 3, False)
            if den > 0:
                new[i, 0], new[i, 1], new[i, 2] = r / den, g / den, b / den
                got[i] = True
                n_got += 1
        if n_got == 0:
            break
        j = 0
        for i in range(k):
            if got[i]:
                color[ys[i], xs[i], 0], color[ys[i], xs[i], 1], color[ys[i], xs[i], 2] = new[i, 0], new[i, 1], new[i, 2]
                known[ys[i], xs[i]] = True
            else:
                ys[j], xs[j] = ys[i], xs[i]
                j += 1
        k = j
