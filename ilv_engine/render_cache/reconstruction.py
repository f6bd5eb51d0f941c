"""The displayed image: the render cache's pixels filtered with the scene's pixel filter.

A render-cache pixel holds one point: one sample taken anywhere inside the pixel (a box
filter), or the average of the samples a still view gathered there. F12 and Cycles instead
weight their samples with the pixel filter (Blackman-Harris, 1.5 pixels, by default), which
spreads every sample over about three pixels. Without that the render cache's silhouettes
and shading edges are jagged where the reference's are soft, and after an orbit those
one-pixel-wide edges held most of the last frame's error (78 % in the top 1 % of pixels,
Cornell Box 1 at 256 x 256). The filter is applied to the image shown, never to the points.
"""
from __future__ import annotations

import numpy as np

from ..sampling import pixel_taps


def _separable(a, taps, axis):
    """Filter ``a`` along ``axis`` with odd-length ``taps`` (zero outside the image)."""
    r = len(taps) // 2
    out = a * np.float32(taps[r])
    n = a.shape[axis]
    for k in range(1, min(r, n - 1) + 1):
        w = np.float32(taps[r + k])
        if w == 0:
            continue
        lo = [slice(None)] * a.ndim
        hi = [slice(None)] * a.ndim
        lo[axis], hi[axis] = slice(0, n - k), slice(k, n)
        lo, hi = tuple(lo), tuple(hi)
        out[hi] += w * a[lo]
        out[lo] += w * a[hi]
    return out


def pixel_filter(image, filter_width=1.5, filter_type="BLACKMAN_HARRIS"):
    """``image`` (H, W, 3) filtered separably with the pixel filter's taps, renormalised at the border."""
    taps = pixel_taps(float(filter_width), str(filter_type))
    if len(taps) == 1:
        return image
    img = np.asarray(image, np.float32)
    H, W = img.shape[:2]
    out = _separable(_separable(img, taps, 0), taps, 1)
    norm = np.outer(_separable(np.ones(H, np.float32), taps, 0), _separable(np.ones(W, np.float32), taps, 0))
    return out / norm[..., None]
