"""Floyd-Steinberg error diffusion (Floyd & Steinberg 1976), vectorized along wavefronts.

Pixel (x, y) receives error from (x-1, y), (x-1, y-1), (x, y-1) and (x+1, y-1); all
pixels with the same x + 2y are therefore independent and are thresholded in one
numpy step (W + 2H steps per image instead of W x H Python iterations). The
result is exactly the classical left-to-right, top-to-bottom diffusion.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=8)
def _wavefronts(H, W):
    y, x = np.mgrid[0:H, 0:W]
    t = (x + 2 * y).ravel()
    order = np.argsort(t, kind="stable")
    bounds = np.searchsorted(t[order], np.arange(t.max() + 2))
    Wp = W + 2  # padded row: one column each side, one extra row below
    flat = (y.ravel() * Wp + x.ravel() + 1)[order]
    # the three pixels below each pixel; within one wavefront no two pixels share a row, so
    # these targets never repeat and one fancy-indexed add serves all three
    below = flat[:, None] + np.array([Wp - 1, Wp, Wp + 1])
    for a in (order, bounds, flat, below):
        a.setflags(write=False)
    return order, bounds, flat, below, Wp


def error_diffusion(values, threshold=0.5):
    """Binary image (H, W) bool from values in [0, 1] by Floyd-Steinberg error diffusion."""
    v = np.asarray(values, np.float64)
    H, W = v.shape
    order, bounds, flat, below, Wp = _wavefronts(H, W)
    spread = np.array([3 / 16, 5 / 16, 1 / 16])
    buf = np.zeros((H + 1) * Wp + 2)
    buf[(np.arange(H)[:, None] * Wp + np.arange(W)[None, :] + 1).ravel()] = v.ravel()
    out = np.zeros(H * W, bool)
    for i in range(len(bounds) - 1):
        a, b = bounds[i], bounds[i + 1]
        if a == b:
            continue
        f = flat[a:b]
        val = buf[f]
        on = val >= threshold
        err = val - on
        out[order[a:b]] = on
        buf[f + 1] += err * (7 / 16)
        buf[below[a:b]] += err[:, None] * spread
    return out.reshape(H, W)
