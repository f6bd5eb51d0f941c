"""Fireflies in the displayed image: a pixel of few samples far brighter than every sampled pixel near it.

A render-cache point of one or a few samples shows what those samples found. Where a rare path
carries much of a pixel's light (a light seen through a chain of glass spheres, a gather ray that
found a caustic), one sample is tens to thousands of times its pixel's mean: a firefly. Its relMSE
grows with the square of that ratio (Sphere Flake 3's orbit: the top 10 pixels held half a frame's),
and the surface filter and the hole fill, which spread few-sample pixels over their surface, make it
a blotch. Path tracers' viewports meet the same (Cycles clamps indirect light, at 10 by default, and
biases every sample); here only the image shown changes, and only where the pixel's own history
cannot yet tell a firefly from a highlight: a pixel of fewer than ``TARGET`` samples shows at most
``RATIO`` times the brightest other sampled pixel within ``radius`` (plus ``FLOOR``), its colour
scaled. Holes (no sample of their own) are neither clamped nor vouch for a neighbour, nor do the
pixels the caller says cannot (``vouch``: the viewport's mirror and glass points of older views, whose
reflected or refracted light has moved since: a patch of them, each one sample of its own view,
vouched for each other where the glass refracts a light, 10-50x the reference on Sphere Flake 3).

The points keep every sample: a still view converges to the unclamped mean as its points pass
``TARGET`` samples. A highlight or a light seen through glass spans pixels that vouch for each
other; a pixel with no sampled neighbour within ``radius`` is kept (nothing to compare it with).
The same test as the "firefly" or despeckle pass of denoisers' preprocessing (a pixel far above
its neighbourhood's maximum), restricted to what the render cache knows is under-sampled.

The neighbourhood's maximum without the pixel itself is separable: a row pass keeps, for each pixel,
the maximum of the row window with and without its own value; the column pass takes the own row's
"without" and the other rows' "with". Kernels (``jit``); their numpy form is the oracle in
``tests/core/oracles/render_cache.py``.
"""
from __future__ import annotations

import numpy as np

from .. import jit
from ..sampling import luminance

TARGET = 16     # pixels of fewer samples are tested (``reconstruction.TARGET``: the surface filter spreads them)
RATIO = 4.0     # ... and shown at most RATIO x (the brightest other sampled pixel within the radius + FLOOR)
FLOOR = 0.01    # the luminance added to that maximum (dark neighbourhoods), as ``points.CHANGE_FLOOR``


def clamp_fireflies(image, count, radius, target=TARGET, ratio=RATIO, floor=FLOOR, vouch=None):
    """(image (H, W, 3) float32 with its fireflies scaled down, how many). ``count`` (H, W): each
    pixel's samples (0: a hole); ``radius``: the window's half width in pixels (the surface filter's
    reach: a sparse frame's samples lie apart); ``vouch`` ((H, W) bool, optional): the sampled pixels
    that count as neighbours (default: every one)."""
    img = np.ascontiguousarray(image, np.float32)
    H, W = img.shape[:2]
    n = np.ascontiguousarray(count, np.int32).reshape(H, W)
    v = n > 0 if vouch is None else (n > 0) & np.asarray(vouch, bool).reshape(H, W)
    lum = np.ascontiguousarray(np.maximum(luminance(img), 0.0), np.float32).reshape(H, W)
    out = img.copy()
    k = _clamp_kernel(lum, n, np.ascontiguousarray(v), max(int(radius), 1), int(target), np.float32(ratio),
                      np.float32(floor), out)
    return out, int(k)


@jit.helper
def _block_maxima(u, r, pre, suf):
    """Van Herk / Gil-Werman: ``pre[i]`` the maximum of ``u`` from the start of i's block of ``r`` to i,
    ``suf[i]`` from i to its block's end, so that any window of ``r`` [a, a + r - 1] has the maximum
    max(suf[a], pre[a + r - 1]) (two lookups, whatever ``r``)."""
    L = u.shape[0]
    for i in range(L):
        pre[i] = u[i] if i % r == 0 else max(pre[i - 1], u[i])
    for i in range(L - 1, -1, -1):
        suf[i] = u[i] if (i + 1) % r == 0 or i == L - 1 else max(suf[i + 1], u[i])


@jit.kernel
def _clamp_kernel(lum, n, vouch, r, target, ratio, floor, out):
    """``clamp_fireflies``' passes over the sampled pixels' luminance (-1 elsewhere and outside the
    image): each row's windows of ``r`` left and right of each pixel (``without``: their maximum;
    ``with_self``, its rows offset by ``r``: and the pixel's own), then each column's windows of ``r``
    above and below (of ``with_self``), and for each pixel of 0 < n < ``target`` samples the scaling
    of ``out``; returns how many pixels were scaled."""
    H, W = n.shape
    none = np.float32(-1.0)
    L = H + 2 * r
    row, row_pre, row_suf = np.empty(W + 2 * r, np.float32), np.empty(W + 2 * r, np.float32), \
        np.empty(W + 2 * r, np.float32)
    without, with_self = np.empty((H, W), np.float32), np.empty((L, W), np.float32)
    pre, suf = np.empty((L, W), np.float32), np.empty((L, W), np.float32)
    for j in range(r):
        for x in range(W):
            with_self[j, x] = none
            with_self[H + r + j, x] = none
    for y in range(H):
        for i in range(W + 2 * r):
            x = i - r
            row[i] = lum[y, x] if 0 <= x < W and vouch[y, x] else none
        _block_maxima(row, r, row_pre, row_suf)
        for x in range(W):
            i = x + r
            m = max(max(row_suf[i - r], row_pre[i - 1]), max(row_suf[i + 1], row_pre[i + r]))
            without[y, x] = m
            with_self[y + r, x] = max(m, row[i])  # (-1 where it does not vouch)
    for j in range(L):  # (the columns' block maxima, a row at a time)
        start = j % r == 0
        for x in range(W):
            pre[j, x] = with_self[j, x] if start else max(pre[j - 1, x], with_self[j, x])
    for j in range(L - 1, -1, -1):
        end = (j + 1) % r == 0 or j == L - 1
        for x in range(W):
            suf[j, x] = with_self[j, x] if end else max(suf[j + 1, x], with_self[j, x])
    k = 0
    for y in range(H):
        j = y + r
        for x in range(W):
            c = n[y, x]
            if c <= 0 or c >= target:
                continue
            m = max(without[y, x], max(max(suf[j - r, x], pre[j - 1, x]), max(suf[j + 1, x], pre[j + r, x])))
            if m < 0:  # no sampled pixel near it: nothing vouches for or against it
                continue
            bound = ratio * (m + floor)
            v = lum[y, x]
            if v > bound:
                s = bound / v
                out[y, x, 0] *= s
                out[y, x, 1] *= s
                out[y, x, 2] *= s
                k += 1
    return k
