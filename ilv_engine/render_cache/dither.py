"""Floyd-Steinberg error diffusion (Floyd & Steinberg 1976), vectorized along wavefronts.

Pixel (x, y) receives error from (x-1, y), (x-1, y-1), (x, y-1) and (x+1, y-1); all
pixels with the same x + 2y are therefore independent and are thresholded in one
numpy step (W + 2H steps per image instead of W x H Python iterations).

Each step *pulls* the errors of its pixels' four sources (earlier wavefronts) instead of
pushing its own errors forward: one gather of a (k, 5) block [value, 4 weighted errors]
summed left to right, the classical loop's order of additions, so the result is exactly
the classical left-to-right, top-to-bottom diffusion (and a step costs a handful of numpy
calls: the W + 2H steps are Python-bound at viewport sizes).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from .. import jit

# the weights in the order the classical loop adds them to a pixel: the value itself, then the
# errors of (x-1, y-1), (x, y-1), (x+1, y-1) (the row above, left to right) and of (x-1, y)
_WEIGHTS = np.array([1.0, 1 / 16, 5 / 16, 3 / 16, 7 / 16])


@lru_cache(maxsize=8)
def _wavefronts(H, W):
    """Pixel order (by wavefront), wavefront bounds, and each pixel's five gather indices.

    The gather indices point into one buffer: [values in wavefront order (npx), errors in
    wavefront order (npx), one zero]; a source outside the image points at the zero.
    """
    y, x = np.mgrid[0:H, 0:W]
    t = (x + 2 * y).ravel()
    order = np.argsort(t, kind="stable")
    bounds = np.searchsorted(t[order], np.arange(t.max() + 2))
    npx = H * W
    rank = np.empty(npx, np.int64)
    rank[order] = np.arange(npx)  # where each pixel (row-major) sits in wavefront order
    zero = 2 * npx
    yo, xo = y.ravel()[order], x.ravel()[order]
    src = np.empty((npx, 5), np.int64)
    src[:, 0] = np.arange(npx)
    for col, (dx, dy) in enumerate(((-1, -1), (0, -1), (1, -1), (-1, 0)), start=1):
        sx, sy = xo + dx, yo + dy
        inside = (sx >= 0) & (sx < W) & (sy >= 0)
        src[:, col] = np.where(inside, npx + rank[np.where(inside, sy * W + sx, 0)], zero)
    for a in (order, bounds, src):
        a.setflags(write=False)
    return order, bounds, src


def error_diffusion(values, threshold=0.5):
    """Binary image (H, W) bool from values in [0, 1] by Floyd-Steinberg error diffusion."""
    v = np.asarray(values, np.float64)
    H, W = v.shape
    if jit.enabled():
        out = np.zeros((H, W), bool)
        _diffuse_kernel(np.ascontiguousarray(v), float(threshold), out)
        return out
    npx = H * W
    order, bounds, src = _wavefronts(H, W)
    buf = np.zeros(2 * npx + 1)
    buf[:npx] = v.ravel()[order]
    on = np.zeros(npx, bool)
    b_list = bounds.tolist()  # Python ints: cheaper slicing in the W + 2H steps
    for a, b in zip(b_list[:-1], b_list[1:]):
        if a == b:
            continue
        block = buf[src[a:b]]
        block *= _WEIGHTS
        val = block.sum(axis=1)  # five terms: numpy adds them one after another, left to right
        hit = val >= threshold
        on[a:b] = hit
        buf[npx + a:npx + b] = val - hit
    out = np.zeros(npx, bool)
    out[order] = on
    return out.reshape(H, W)


@jit.kernel
def _diffuse_kernel(v, threshold, out):
    """The classical loop, each pixel's value and four incoming errors added in the order above."""
    H, W = v.shape
    prev = np.zeros(W + 2)  # errors of the row above, shifted by one (zero outside the image)
    cur = np.zeros(W + 2)
    w0, w1, w2, w3 = 1.0 / 16, 5.0 / 16, 3.0 / 16, 7.0 / 16
    for y in range(H):
        for x in range(W):
            val = v[y, x] * 1.0 + prev[x] * w0 + prev[x + 1] * w1 + prev[x + 2] * w2 + cur[x] * w3
            hit = val >= threshold
            out[y, x] = hit
            cur[x + 1] = val - (1.0 if hit else 0.0)
        prev, cur = cur, prev
        cur[0] = 0.0
