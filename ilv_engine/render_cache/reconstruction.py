"""The displayed image: the render cache's pixels filtered with the scene's pixel filter.

A render-cache pixel holds one point: one sample taken anywhere inside the pixel (a box
filter), or the average of the samples a still view gathered there. F12 and Cycles instead
weight their samples with the pixel filter (Blackman-Harris, 1.5 pixels, by default), which
spreads every sample over about three pixels. Without that the render cache's silhouettes
and shading edges are jagged where the reference's are soft, and after an orbit those
one-pixel-wide edges held most of the last frame's error (78 % in the top 1 % of pixels,
Cornell Box 1 at 256 x 256). The filter is applied to the image shown, never to the points.
One kernel (``jit``); its numpy definition (two passes of shifted sums) is the test oracle
``tests/core/oracles/render_cache.py``.
"""
from __future__ import annotations

import numpy as np

from .. import jit
from ..sampling import pixel_taps


def pixel_filter(image, filter_width=1.5, filter_type="BLACKMAN_HARRIS"):
    """``image`` (H, W, 3) filtered separably with the pixel filter's taps, renormalised at the border."""
    taps = pixel_taps(float(filter_width), str(filter_type))
    if len(taps) == 1:
        return image
    img = np.ascontiguousarray(image, np.float32)
    out = np.empty(img.shape, np.float32)
    _filter_kernel(img, np.asarray(taps, np.float32), out)
    return out


@jit.kernel
def _filter_kernel(img, taps, out):
    """``pixel_filter``: the columns' taps, then the rows', each sum the centre first, then the
    neighbours k before and after for k = 1, 2 ..., renormalised at the border by the sum of the
    taps inside the image. Zero taps are skipped (0 x inf would be nan)."""
    H, W = img.shape[0], img.shape[1]
    r = taps.shape[0] // 2
    ny = _border_norm(taps, H)
    nx = _border_norm(taps, W)
    if r == 1 and taps[0] != 0 and taps[2] != 0 and H > 2 and W > 2:
        _filter3(img, taps[0], taps[1], taps[2], ny, nx, out)
        return
    tmp = np.empty((W, 3), np.float32)
    for y in range(H):
        inner_y = r <= y < H - r
        for x in range(W):
            for c in range(3):
                v = img[y, x, c] * taps[r]
                for k in range(1, r + 1):
                    if taps[r - k] != 0 and (inner_y or y - k >= 0):
                        v += taps[r - k] * img[y - k, x, c]
                    if taps[r + k] != 0 and (inner_y or y + k < H):
                        v += taps[r + k] * img[y + k, x, c]
                tmp[x, c] = v
        for x in range(W):
            norm = ny[y] * nx[x]
            inner_x = r <= x < W - r
            for c in range(3):
                v = tmp[x, c] * taps[r]
                for k in range(1, r + 1):
                    if taps[r - k] != 0 and (inner_x or x - k >= 0):
                        v += taps[r - k] * tmp[x - k, c]
                    if taps[r + k] != 0 and (inner_x or x + k < W):
                        v += taps[r + k] * tmp[x + k, c]
                out[y, x, c] = v / norm


@jit.helper
def _filter3(img, t0, t1, t2, ny, nx, out):
    """``_filter_kernel`` for three nonzero taps (the default Blackman-Harris 1.5), written out."""
    H, W = img.shape[0], img.shape[1]
    tmp = np.empty((W, 3), np.float32)
    for y in range(H):
        if 0 < y < H - 1:
            for x in range(W):
                for c in range(3):
                    tmp[x, c] = img[y, x, c] * t1 + t0 * img[y - 1, x, c] + t2 * img[y + 1, x, c]
        elif y == 0:
            for x in range(W):
                for c in range(3):
                    tmp[x, c] = img[y, x, c] * t1 + t2 * img[y + 1, x, c]
        else:
            for x in range(W):
                for c in range(3):
                    tmp[x, c] = img[y, x, c] * t1 + t0 * img[y - 1, x, c]
        for c in range(3):
            out[y, 0, c] = (tmp[0, c] * t1 + t2 * tmp[1, c]) / (ny[y] * nx[0])
            out[y, W - 1, c] = (tmp[W - 1, c] * t1 + t0 * tmp[W - 2, c]) / (ny[y] * nx[W - 1])
        for x in range(1, W - 1):
            norm = ny[y] * nx[x]
            for c in range(3):
                out[y, x, c] = (tmp[x, c] * t1 + t0 * tmp[x - 1, c] + t2 * tmp[x + 1, c]) / norm


@jit.helper
def _border_norm(taps, n):
    """The sum of the taps that fall inside a line of ``n`` pixels, at each pixel (the filter of ones)."""
    r = taps.shape[0] // 2
    out = np.empty(n, np.float32)
    for i in range(n):
        v = taps[r]
        for k in range(1, r + 1):
            if i - k >= 0 and taps[r - k] != 0:
                v += taps[r - k]
            if i + k < n and taps[r + k] != 0:
                v += taps[r + k]
        out[i] = v
    return out
