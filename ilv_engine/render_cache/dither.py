"""Floyd-Steinberg error diffusion (Floyd & Steinberg 1976): the samples of a frame (Walter et al. 1999, section 5).

The classical loop, left to right and top to bottom, as one kernel (``jit``): each pixel adds
its value and the errors of (x-1, y-1), (x, y-1), (x+1, y-1) (weights 1/16, 5/16, 3/16) and of
(x-1, y) (7/16), thresholds, and passes its own error on. The test oracle is the same loop in
plain Python (``tests/core/oracles/render_cache.py``).
"""
from __future__ import annotations

import numpy as np

from .. import jit


def error_diffusion(values, threshold=0.5):
    """Binary image (H, W) bool from values in [0, 1] by Floyd-Steinberg error diffusion."""
    v = np.ascontiguousarray(values, np.float64)
    out = np.zeros(v.shape, bool)
    _diffuse_kernel(v, float(threshold), out)
    return out


@jit.kernel
def _diffuse_kernel(v, threshold, out):
    """The classical loop, each pixel's value and four incoming errors added in the order above
    (the row above left to right, then the left neighbour)."""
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
