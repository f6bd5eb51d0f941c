"""The displayed image: the render cache's pixels filtered with the scene's pixel filter.

A render-cache pixel holds one point: one sample taken anywhere inside the pixel (a box
filter), or the average of the samples a still view gathered there. F12 and Cycles instead
weight their samples with the pixel filter (Blackman-Harris, 1.5 pixels, by default), which
spreads every sample over about three pixels. Without that the render cache's silhouettes
and shading edges are jagged where the reference's are soft, and after an orbit those
one-pixel-wide edges held most of the last frame's error (78 % in the top 1 % of pixels,
Cornell Box 1 at 256 x 256). The filter is applied to the image shown, never to the points.

With the points' subpixel positions (``offset``: where inside its pixel each point projects) the
filter is F12's own: each pixel's value is a sample at (x + ox, y + oy), and the output pixel
(x + 0.5, y + 0.5) weights its neighbours' samples by the continuous filter at their true distance
(``sampling.filter_weight``, separable as Cycles samples it), normalised by the sum of the weights.
So a point a quarter pixel from the edge counts more in the pixel it is near; on a still camera the
averaged samples sit near their pixel centres and the result is close to the tap filter's.

Before that, :func:`surface_filter` spreads the pixels that hold few samples over their own surface.
A moving view's points hold one to a few samples (the first picture's and the disoccluded regions'
one each, with an 8-ray gather where no record is made yet): shown as they are, and copied into the
holes beside them by the fill, they are speckles and blotches. Each pixel of fewer than ``TARGET``
samples takes the sample-count-weighted mean of the pixels within ``RADIUS`` that lie on its surface
(the G-buffer's object, normal and tangent plane, as the hole fill's test: never across a silhouette,
a crease or another object), with a Gaussian whose width falls from ``SIGMA`` pixels for one sample
to 0 at ``TARGET``: the cross-bilateral filter of a G-buffer (Eisemann & Durand 2004; SVGF's edge
stopping, Schied et al. 2017, with the count in place of the variance), separable (rows, then
columns, as Pham & van Vliet 2005 separate the bilateral filter: the square window cost 145 ms a
moving frame at 512 x 512), so what is well sampled is shown as it is and a still view converges to the F12 image as before. A sparse frame (the progressive
first picture: 8 % of the pixels) spreads its samples as far as they lie apart (``sparse_reach``).
The range term (``range_guide``, as the bilateral filter's range kernel, Tomasi & Manduchi 1998)
lowers a neighbour's weight by how far its log-luminance lies from the pixel's for the two pixels'
noise (their own samples' variance, or the frame's one-sample variance from the steps between
neighbouring samples): without it a sunlit patch spread into its shadow on the same floor. A sparse
frame's holes have no value of their own: ``hole_guide`` gives each the fill's geometric mean of the
samples around it as its value, so a hole takes no sample far from that guess (a firefly's blotch, the
light across a shadow's edge).

Kernels (``jit``); their numpy definitions (shifted sums) are the test oracles
``tests/core/oracles/render_cache.py``.
"""
from __future__ import annotations

import numpy as np

import logging
from functools import lru_cache

from .. import jit
from ..sampling import filter_support, filter_weight, luminance, pixel_taps

log = logging.getLogger("ilv_preview")
PROFILE_STEPS = 4097  # samples of the 1D filter over [0, its half support] (linear interpolation: error ~1e-7)
# surface_filter: pixels of fewer than TARGET samples are spread over their surface, within RADIUS pixels,
# by a Gaussian of SIGMA pixels at one sample (narrowing to 0 at TARGET); a hole (no sample: a value the
# fill guessed) weighs HOLE_WEIGHT samples
TARGET = 16
RADIUS = 3
SIGMA = 2.0
HOLE_WEIGHT = 0.25
SPARSE_SIGMA = 8.0  # the widest Gaussian ``sparse_reach`` gives a sparse frame's pixels (radius 12; a frame of 1.6 % of its pixels)
RANGE_SIGMA = 2.0   # the range term halves a neighbour's weight RANGE_SIGMA noise deviations away (``range_guide``)
RANGE_CUT = 4.0     # a hole's guess (``hole_guide``) takes no sample more than RANGE_CUT noise deviations from it
RANGE_FLOOR = 0.01  # the luminance added before the logarithm (dark pixels), as points.CHANGE_FLOOR
RANGE_MIN_SAMPLES = 8  # a pixel's own variance from this many samples on (as reproject.VARIANCE_MIN_SAMPLES) ...
RANGE_PRIOR_MIN = 64   # ... else the frame's one-sample variance, from this many neighbour steps (else no range term)
RANGE_TINY = np.float32(1e-12)  # added to the pair's variance: pixels of no noise (m2 = 0) divide by no 0
CHI2_MEDIAN = 0.455    # the median of chi-squared with one degree of freedom (a squared step's median over its variance)
SAME_NORMAL = 0.9   # as holes.SAME_NORMAL
SAME_PLANE = 0.01   # as gbuffer.SAME_PLANE


def pixel_filter(image, filter_width=1.5, filter_type="BLACKMAN_HARRIS", offset=None):
    """``image`` (H, W, 3) filtered separably with the pixel filter's taps, renormalised at the border.

    ``offset`` ((H, W, 2) float32 in [0, 1), optional; clamped to [0, 1], not-a-number read as 0):
    where inside its pixel each value was sampled (x, y); the output then weights each sample by
    the filter at its true distance from the pixel centre (module docstring). One of another
    shape is ignored (logged)."""
    taps = pixel_taps(float(filter_width), str(filter_type))
    if len(taps) == 1:
        return image
    img = np.ascontiguousarray(image, np.float32)
    out = np.empty(img.shape, np.float32)
    if offset is not None and np.shape(offset) != img.shape[:2] + (2,):
        log.warning("pixel_filter: offset of shape %s for an image of shape %s; ignored", np.shape(offset), img.shape)
        offset = None
    if offset is None:
        _filter_kernel(img, np.asarray(taps, np.float32), out)
    else:
        profile, half = filter_profile(float(filter_width), str(filter_type))
        _offset_filter_kernel(img, np.ascontiguousarray(offset, np.float32), profile, np.float32(half),
                              len(taps) // 2, out)
    return out


@lru_cache(maxsize=8)
def filter_profile(filter_width=1.5, filter_type="BLACKMAN_HARRIS"):
    """``(profile, half)``: the 1D filter (``sampling.filter_weight``) at ``PROFILE_STEPS`` evenly
    spaced distances over [0, half], half its support; float32, read only."""
    half = filter_support(filter_width, filter_type)
    profile = filter_weight(np.linspace(0.0, half, PROFILE_STEPS), filter_width, filter_type).astype(np.float32)
    profile.flags.writeable = False
    return profile, half


@jit.helper
def _weights_at(profile, scale, o, radius, out, y, x):
    """``out[y, x, j]``: the filter (``profile``, ``scale`` steps a pixel; 0 beyond it) of a sample at
    offset ``o`` (clamped to [0, 1], not-a-number read as 0) inside pixel p + j - radius, seen from
    the centre of pixel p: at distance j - radius + o - 0.5."""
    last = len(profile) - 1
    if not o > 0:
        o = np.float32(0.0)
    elif o > 1:
        o = np.float32(1.0)
    for j in range(2 * radius + 1):
        t = abs(np.float32(j - radius) + o - np.float32(0.5)) * scale
        if t < last:
            i = int(t)
            f = t - np.float32(i)
            out[y, x, j] = profile[i] * (np.float32(1.0) - f) + profile[i + 1] * f
        else:
            out[y, x, j] = profile[last] if t == last else np.float32(0.0)


@jit.kernel
def _offset_filter_kernel(img, offset, profile, half, radius, out):
    """``pixel_filter`` with ``offset``: each pixel's weights toward the output pixels d = -r .. r
    before it in x and in y (``_weights_at``), then each output pixel's normalised sum over its
    (2 r + 1)^2 neighbours, in rows then columns (three taps, the default, written out inside)."""
    H, W = img.shape[0], img.shape[1]
    n = 2 * radius + 1
    scale = np.float32(len(profile) - 1) / half
    wx = np.empty((H, W, n), np.float32)
    wy = np.empty((H, W, n), np.float32)
    for y in range(H):
        for x in range(W):
            _weights_at(profile, scale, offset[y, x, 0], radius, wx, y, x)
            _weights_at(profile, scale, offset[y, x, 1], radius, wy, y, x)
    for y in range(H):
        inner_y = radius <= y < H - radius
        for x in range(W):
            r = g = b = den = np.float32(0.0)
            if n == 3 and inner_y and 0 < x < W - 1:
                for dy in range(-1, 2):
                    yy = y + dy
                    for dx in range(-1, 2):
                        w = wx[yy, x + dx, dx + 1] * wy[yy, x + dx, dy + 1]
                        r += w * img[yy, x + dx, 0]
                        g += w * img[yy, x + dx, 1]
                        b += w * img[yy, x + dx, 2]
                        den += w
            else:
                for dy in range(-radius, radius + 1):
                    yy = y + dy
                    if yy < 0 or yy >= H:
                        continue
                    for dx in range(-radius, radius + 1):
                        xx = x + dx
                        if xx < 0 or xx >= W:
                            continue
                        w = wx[yy, xx, dx + radius] * wy[yy, xx, dy + radius]
                        r += w * img[yy, xx, 0]
                        g += w * img[yy, xx, 1]
                        b += w * img[yy, xx, 2]
                        den += w
            if den > 0:
                out[y, x, 0], out[y, x, 1], out[y, x, 2] = r / den, g / den, b / den
            else:  # (no weight: a filter narrower than a pixel's reach)
                out[y, x, 0], out[y, x, 1], out[y, x, 2] = img[y, x, 0], img[y, x, 1], img[y, x, 2]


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


def sparse_reach(density):
    """(radius, sigma) of ``surface_filter`` for a frame whose pixels hold a point at ``density`` (the
    share of them): the Gaussian at one sample at least as wide as the points' spacing, 1 / sqrt(density)
    pixels (a sparse frame: the progressive first picture holds 8 % of its pixels, 3.5 px apart), at most
    ``SPARSE_SIGMA``; the radius 1.5 of it (``RADIUS`` and ``SIGMA`` for a frame of points everywhere)."""
    density = float(density) if density == density else 1.0  # (nan: no pixel)
    sigma = min(max(SIGMA, 1.0 / np.sqrt(max(density, 1e-6))), SPARSE_SIGMA)
    return max(RADIUS, int(np.ceil(1.5 * sigma))), float(sigma)


def range_guide(image, count, m2, obj, reach=1):
    """(H, W, 2) float32, the surface filter's range term (``tone``): each pixel's log-luminance
    ln(lum + RANGE_FLOOR) and the variance of that, the relative variance of its mean: its own from
    RANGE_MIN_SAMPLES samples on (Welford's ``m2`` of its ``count`` samples' luminance over
    (n - 1) n (lum + RANGE_FLOOR)^2), else one sample's over n, one sample's taken from the frame
    itself: half the median squared log-luminance step between neighbouring sampled pixels (each and
    the next sampled pixel to its right and below within ``reach`` pixels: in a sparse frame the
    samples lie apart) of one object (``obj``, the G-buffer's), over the median of chi-squared with
    one degree (0.455), those steps' counts folded in (robust: the steps at edges are few). Infinite (no range
    term) for holes, and where fewer than RANGE_PRIOR_MIN such steps exist. Two pixels p, q then weigh
    1 / (1 + dl^2 / (RANGE_SIGMA^2 (v_p + v_q))) of their spatial weight (a Lorentzian in the noise's
    deviations, Black et al. 1998): a sunlit patch's edge beside its shadow is kept where the samples'
    noise is far below the step, and noise that crosses the step is still averaged."""
    img = np.ascontiguousarray(image, np.float32)
    H, W = img.shape[:2]
    out = np.empty((H, W, 2), np.float32)
    n = np.ascontiguousarray(count, np.int32)
    steps = np.empty(2 * H * W, np.float32)
    lum = np.ascontiguousarray(np.maximum(luminance(img), 0.0), np.float32)
    k = _log_luminance_steps(lum, n, np.ascontiguousarray(obj, np.int32), np.float32(RANGE_FLOOR), max(int(reach), 1),
                             out, steps)
    # (the median of at most 65,536 of them, evenly taken: a 512 x 512 frame gives half a million)
    one = float(np.median(steps[:k:max(1, k // 65536)])) / CHI2_MEDIAN if k >= RANGE_PRIOR_MIN else np.inf
    _range_variance_kernel(n, np.ascontiguousarray(m2, np.float32), out, np.float32(one), RANGE_MIN_SAMPLES)
    return out


@jit.kernel
def _log_luminance_steps(lum, n, obj, floor, reach, out, steps):
    """``range_guide``'s first pass: each pixel's ln(lum + floor) into ``out[..., 0]`` (``lum``: its
    luminance, not negative), and the squared steps between each sampled pixel and the next sampled
    one to its right and below, within ``reach`` pixels and of one object, each over its variance in
    one sample's (1 / n_p + 1 / n_q), into ``steps``; returns how many."""
    H, W = n.shape
    for y in range(H):
        for x in range(W):
            out[y, x, 0] = np.log(lum[y, x] + floor)
    below = np.full(W, -1 - reach, np.int64)  # each column's last sampled row so far
    k = 0
    for y in range(H):
        left = -1 - reach  # the row's last sampled column so far
        for x in range(W):
            if n[y, x] <= 0 or obj[y, x] < 0:
                continue
            if x - left <= reach and obj[y, left] == obj[y, x]:
                d = out[y, x, 0] - out[y, left, 0]
                steps[k] = d * d / (np.float32(1.0) / n[y, x] + np.float32(1.0) / n[y, left])
                k += 1
            yy = below[x]
            if y - yy <= reach and obj[yy, x] == obj[y, x]:
                d = out[y, x, 0] - out[yy, x, 0]
                steps[k] = d * d / (np.float32(1.0) / n[y, x] + np.float32(1.0) / n[yy, x])
                k += 1
            left = x
            below[x] = y
    return k


@jit.kernel
def _range_variance_kernel(n, m2, out, one, min_samples):
    """``range_guide``'s second pass: ``out[..., 1]``, each sampled pixel's variance of its log-luminance
    (its own from ``min_samples`` samples on, else ``one`` / n), infinite for holes."""
    H, W = n.shape
    for y in range(H):
        for x in range(W):
            c = n[y, x]
            if c <= 0:
                out[y, x, 1] = np.inf
            elif c >= min_samples:
                lum = np.exp(out[y, x, 0])  # (lum + floor)
                out[y, x, 1] = m2[y, x] / ((c - 1.0) * c * lum * lum)
            else:
                out[y, x, 1] = one / c


def surface_filter(image, count, surface, keep=None, threads=1, target=TARGET, radius=RADIUS, sigma=SIGMA, tone=None):
    """``image`` (H, W, 3) with each pixel of fewer than ``target`` samples (``count``, (H, W); 0: a
    filled hole) replaced by the count-weighted Gaussian mean of the pixels within ``radius`` on its
    surface (``surface``: the frame's ``gbuffer.primary_gbuffer``; module docstring), in two passes
    (rows, then columns: each pixel's row sum over its own surface with its own width, then the
    column sum of those; a separable cross-bilateral filter, 2 (2 radius + 1) taps a pixel where the
    square window takes (2 radius + 1)^2). ``keep`` ((H, W) bool, optional): pixels shown as they
    are and left out of the others' means (mirrors and glass, whose neighbours show other things).
    Background pixels are kept. ``tone`` (``range_guide``, optional): the range term, two pixels'
    weight lowered by how far apart their luminances lie for their noise (module docstring). A
    ``count`` or ``surface`` of another shape: ``image`` unchanged (logged)."""
    out = _surface_passes(image, count, surface, keep, threads, target, radius, sigma, False, tone)
    return image if out is None else out[0]


def surface_fill(image, count, surface, keep=None, threads=1, target=TARGET, radius=RADIUS, sigma=SIGMA, tone=None):
    """``surface_filter`` of a frame whose holes (``count`` 0) hold no colour yet: the holes weigh
    nothing, each takes the Gaussian mean of the samples within ``radius`` on its own surface (a
    background hole: of the background samples), so a sparse frame's filter is its hole fill too.
    The ``keep`` pixels are shown as they are but fill the holes of their surface (a hole on a mirror
    or glass has nothing else to take; the hole fill would take them too).
    Returns (image, unreached): ``unreached`` ((H, W) bool) the holes no sample of their surface
    reached (their colour is ``image``'s; ``holes.fill_holes`` with ``known`` fills them). Shapes
    that do not match: (``image``, every hole), logged."""
    scratch = {}  # (the guide's pass and the fill's share the packed surface records)
    if tone is not None:
        tone = _hole_guide(tone, count, surface, keep, threads, target, radius, sigma, scratch)
    out = _surface_passes(image, count, surface, keep, threads, target, radius, sigma, True, tone, scratch)
    return (image, np.asarray(count) <= 0) if out is None else out


def hole_guide(tone, count, surface, keep=None, threads=1, target=TARGET, radius=RADIUS, sigma=SIGMA):
    """``tone`` (``range_guide``'s) with the range term for the holes of a sparse frame too: each hole
    reached by samples of its surface takes the fill's own Gaussian mean of their log-luminance (a
    geometric mean: one bright outlier among six samples moves it by a sixth of its log step, where
    it would lift the plain mean six-fold), and as its variance the frame's one-sample variance (v n of
    a pixel of fewer than RANGE_MIN_SAMPLES samples: range_guide's). The fill then weighs each
    sample by how far it lies from that guess for its noise, and takes none beyond RANGE_CUT
    deviations (the kernels' ``cut``; a Lorentzian alone still let a 300x firefly in): a one-sample
    firefly no longer spreads over the holes around it as a blotch (it was the first picture's
    largest error at 1 % of the pixels: Cornell Box 2's relMSE 0.14-0.76 by seed), and light still
    does not cross a sharp shadow into the holes beside it. Unchanged without such variances or for
    shapes that do not match."""
    return _hole_guide(tone, count, surface, keep, threads, target, radius, sigma, {})


def _hole_guide(tone, count, surface, keep, threads, target, radius, sigma, scratch):
    t = np.ascontiguousarray(tone, np.float32)
    count = np.ascontiguousarray(count, np.int32)
    if t.shape[:2] != count.shape or t.shape[2:] != (2,):
        return tone
    one = _one_sample_variance(t, count, RANGE_MIN_SAMPLES)
    if not one < np.inf:
        return tone
    log_lum = np.zeros(t.shape[:2] + (3,), np.float32)
    log_lum[..., 0] = t[..., 0]
    out = _surface_passes(log_lum, count, surface, keep, threads, target, radius, sigma, True, None, scratch)
    if out is None:
        return tone
    guess, unreached = out
    keep = np.zeros(count.shape, np.bool_) if keep is None else np.ascontiguousarray(keep, np.bool_)
    guided = np.empty_like(t)
    _guide_kernel(t, count, keep, guess, unreached, np.float32(one), guided)
    return guided


@jit.kernel
def _one_sample_variance(tone, count, min_samples):
    """``hole_guide``'s noise: the frame's one-sample variance that ``range_guide`` divided by each
    pixel's count below ``min_samples`` (v n of the first such pixel of finite v); infinite if none."""
    H, W = count.shape
    for y in range(H):
        for x in range(W):
            n = count[y, x]
            if 0 < n < min_samples and tone[y, x, 1] < np.inf:
                return tone[y, x, 1] * n
    return np.inf


@jit.kernel
def _guide_kernel(tone, count, keep, guess, unreached, v_hole, out):
    """``hole_guide``'s tone: ``tone``, and at each reached hole that is not kept its guess and ``v_hole``."""
    H, W = count.shape
    for y in range(H):
        for x in range(W):
            if count[y, x] <= 0 and not unreached[y, x] and not keep[y, x]:
                out[y, x, 0], out[y, x, 1] = guess[y, x, 0], v_hole
            else:
                out[y, x, 0], out[y, x, 1] = tone[y, x, 0], tone[y, x, 1]


def _surface_passes(image, count, surface, keep, threads, target, radius, sigma, fill, tone=None, scratch=None):
    """The two passes of ``surface_filter`` (``fill``: of ``surface_fill``); None for shapes that do not
    match. ``scratch`` (a dict, optional): the packed surface records of an earlier call with the same
    surface, keep and fill are taken from it, and this call's left in it."""
    img = np.ascontiguousarray(image, np.float32)
    H, W = img.shape[:2]
    if np.shape(count) != (H, W) or surface.depth.shape != (H, W):
        log.warning("surface_filter: count %s / G-buffer %s for a %d x %d image; not filtered",
                    np.shape(count), surface.depth.shape, W, H)
        return None
    keep = np.zeros((H, W), np.bool_) if keep is None else np.ascontiguousarray(keep, np.bool_)
    count = np.ascontiguousarray(count, np.int32)
    gauss = _gaussians(int(target), int(radius), float(sigma))
    scratch = {} if scratch is None else scratch
    packed = "geo" in scratch
    geo = scratch["geo"] if packed else np.empty((H, W, 8), np.float32)  # each pixel's surface (``_pack_kernel``)
    rows = scratch.get("rows")
    if rows is None:
        rows = np.empty((H, W, 4), np.float32)  # the row pass: colour sum and weight
    scratch["geo"], scratch["rows"] = geo, rows
    out = np.empty_like(img)
    unreached = np.empty((H, W), np.bool_)
    hole_weight = np.float32(0.0 if fill else HOLE_WEIGHT)
    ranged = tone is not None and np.shape(tone) == (H, W, 2)
    tone = np.ascontiguousarray(tone, np.float32) if ranged else np.zeros((1, 1, 2), np.float32)
    range_k = np.float32(1.0 / RANGE_SIGMA ** 2)
    cut = np.float32(RANGE_CUT ** 2 / RANGE_SIGMA ** 2)
    bands = max(1, min(4 * max(int(threads), 1), H))

    def band(k):
        return k * H // bands, (k + 1) * H // bands

    # (a sparse frame's kept pixels fill the holes of their surface: a hole on a mirror has nothing else)
    if not packed:
        jit.in_turns(lambda k, t: _pack_kernel(surface.depth, surface.normal, surface.object, surface.position, keep,
                                               not fill, geo, *band(k)), bands, threads)
    jit.in_turns(lambda k, t: _surface_rows_kernel(img, count, keep, geo, np.float32(SAME_NORMAL),
                                                   np.float32(SAME_PLANE), gauss, hole_weight, fill, ranged, tone, range_k,
                                                   cut, rows, *band(k)),
                 bands, threads)
    jit.in_turns(lambda k, t: _surface_columns_kernel(img, count, keep, geo, np.float32(SAME_NORMAL),
                                                      np.float32(SAME_PLANE), gauss, fill, ranged, tone, range_k, cut,
                                                      rows, out, unreached, *band(k)), bands, threads)
    return out, unreached


@lru_cache(maxsize=64)
def _gaussians(target, radius, sigma):
    """(target, 2 radius + 1) float32: the filter's 1D Gaussian for a pixel of n samples (n = 0 as 1),
    of width sigma sqrt((target / n - 1) / (target - 1)) pixels (0 at ``target``); below 1e-4: 0."""
    d = np.arange(-radius, radius + 1, dtype=np.float64)
    n = np.maximum(np.arange(target, dtype=np.float64), 1.0)
    s2 = sigma ** 2 * np.maximum(target / n - 1.0, 0.0) / max(target - 1.0, 1.0)
    g = np.exp(-0.5 * d[None] ** 2 / np.maximum(s2, 1e-30)[:, None])
    g[g < 1e-4] = 0.0
    g = g.astype(np.float32)
    g.flags.writeable = False
    return g


KEPT = -3.0  # the object a kept pixel (mirror, glass) has in ``_pack_kernel``'s records: no other pixel's


@jit.kernel
def _pack_kernel(depth, normal, obj, position, keep, exclude, geo, y0, y1):
    """Rows ``y0`` to ``y1`` of the surface filter's per-pixel records ``geo`` (H, W, 8): the normal, the
    hit, the depth and the object (``KEPT`` for a kept pixel with ``exclude``: on no other pixel's
    surface), read together by each tap of the passes."""
    W = depth.shape[1]
    for y in range(y0, y1):
        for x in range(W):
            geo[y, x, 0], geo[y, x, 1], geo[y, x, 2] = normal[y, x, 0], normal[y, x, 1], normal[y, x, 2]
            geo[y, x, 3], geo[y, x, 4], geo[y, x, 5] = position[y, x, 0], position[y, x, 1], position[y, x, 2]
            geo[y, x, 6] = depth[y, x]
            geo[y, x, 7] = KEPT if keep[y, x] and exclude else np.float32(obj[y, x])


@jit.kernel
def _surface_rows_kernel(img, count, keep, geo, same_normal, same_plane, gauss, hole_weight, fill, ranged, tone, range_k,
                         cut, rows, y0, y1):
    """Rows ``y0`` to ``y1`` of ``surface_filter``'s row pass: each surface pixel's count-weighted sum over
    the pixels of its row on its surface, with its own width (``gauss``: ``_gaussians``). A pixel q is
    on p's surface where it shows p's object, its normal is within acos(same_normal) of p's and its hit
    within same_plane x p's depth of p's tangent plane (``geo``: ``_pack_kernel``'s records; the test is
    written out here and in the column pass: a helper taking the arrays cost numba's reference counting
    at every call, 3x the pass). With ``fill`` a background pixel sums the background pixels of its row
    (else it is kept: its row sum is 0). With ``ranged``, the range term (``tone``: ``range_guide``; a
    Lorentzian 1 / (1 + range_k dl^2 / (v_p + v_q)), v infinite: none)."""
    W = count.shape[1]
    target = gauss.shape[0]
    radius = gauss.shape[1] // 2
    nxt = np.empty(W + 1, np.int64)  # the row's next pixel of some weight from x on (all, with a hole weight)
    for y in range(y0, y1):
        nxt[W] = W
        for x in range(W - 1, -1, -1):
            nxt[x] = x if count[y, x] > 0 or hole_weight > 0 else nxt[x + 1]
        for x in range(W):
            rows[y, x, 0] = rows[y, x, 1] = rows[y, x, 2] = rows[y, x, 3] = np.float32(0.0)
            d = geo[y, x, 6]
            o = geo[y, x, 7]
            bg = not d < np.inf
            if (keep[y, x] or bg) and not fill:  # (with ``fill`` a kept pixel's row sum serves its column's holes)
                continue
            c0 = count[y, x]
            if c0 >= target:  # (its own value: the column pass of its neighbours reads it)
                w = np.float32(c0)
                rows[y, x, 0], rows[y, x, 1], rows[y, x, 2], rows[y, x, 3] = (w * img[y, x, 0], w * img[y, x, 1],
                                                                              w * img[y, x, 2], w)
                continue
            mx, my, mz = geo[y, x, 0], geo[y, x, 1], geo[y, x, 2]
            h = mx * geo[y, x, 3] + my * geo[y, x, 4] + mz * geo[y, x, 5]
            limit = same_plane * d
            tp, vp = (tone[y, x, 0], tone[y, x, 1]) if ranged else (np.float32(0.0), np.float32(np.inf))
            r = g = b = den = np.float32(0.0)
            end = min(x + radius + 1, W)
            xx = nxt[max(x - radius, 0)] - 1
            while True:
                xx = nxt[xx + 1]  # (a sparse frame's taps are mostly holes of no weight: skipped)
                if xx >= end:
                    break
                c = count[y, xx]
                w = gauss[c0, xx - x + radius] * (np.float32(c) if c > 0 else hole_weight)
                if w == 0 or geo[y, xx, 7] == KEPT:
                    continue
                if bg:
                    if geo[y, xx, 6] < np.inf:
                        continue
                elif xx != x:
                    if geo[y, xx, 7] != o or not geo[y, xx, 6] < np.inf:
                        continue
                    if mx * geo[y, xx, 0] + my * geo[y, xx, 1] + mz * geo[y, xx, 2] < same_normal:
                        continue
                    if abs(mx * geo[y, xx, 3] + my * geo[y, xx, 4] + mz * geo[y, xx, 5] - h) > limit:
                        continue
                    if vp < np.inf and (c0 <= 0 or c > 0):  # (a hole's guess as the column pass: hole_guide)
                        v = vp + tone[y, xx, 1] + RANGE_TINY  # (two exact pixels of one value: weight 1)
                        if v < np.inf:
                            dl = tp - tone[y, xx, 0]
                            q = range_k * dl * dl
                            if c0 <= 0 and q > cut * v:  # (a hole's guess: hole_guide)
                                continue
                            w *= v / (v + q)
                r += w * img[y, xx, 0]
                g += w * img[y, xx, 1]
                b += w * img[y, xx, 2]
                den += w
            rows[y, x, 0], rows[y, x, 1], rows[y, x, 2], rows[y, x, 3] = r, g, b, den


@jit.kernel
def _surface_columns_kernel(img, count, keep, geo, same_normal, same_plane, gauss, fill, ranged, tone, range_k, cut,
                            rows, out, unreached, y0, y1):
    """Rows ``y0`` to ``y1`` of ``surface_filter``'s column pass: each pixel of fewer than the target's
    samples, the sum of the row pass over the pixels of its column on its surface, with its width (with
    ``fill``, a background hole too, over the background). ``unreached``: the holes (count 0) whose sum
    is empty. A row of output pixels at a time, its taps' rows swept in order (a pixel's column walk
    read a cache line a tap: 6x the row pass); each pixel adds its taps in the same order as before."""
    H, W = count.shape
    target = gauss.shape[0]
    radius = gauss.shape[1] // 2
    acc = np.empty((W, 4), np.float32)  # each pixel's colour sum and weight
    act = np.empty(W, np.bool_)  # the row's pixels that take a sum
    cen = np.empty((W, 4), np.float32)  # their plane's offset h, its limit, their tone (value, variance)
    for y in range(y0, y1):
        for x in range(W):
            n = count[y, x]
            bg = not geo[y, x, 6] < np.inf
            unreached[y, x] = False
            act[x] = not (n >= target or keep[y, x] or (bg and (n > 0 or not fill)))
            acc[x, 0] = acc[x, 1] = acc[x, 2] = acc[x, 3] = np.float32(0.0)
            if not act[x]:
                out[y, x, 0], out[y, x, 1], out[y, x, 2] = img[y, x, 0], img[y, x, 1], img[y, x, 2]
                unreached[y, x] = n <= 0 and not keep[y, x]
                continue
            cen[x, 0] = geo[y, x, 0] * geo[y, x, 3] + geo[y, x, 1] * geo[y, x, 4] + geo[y, x, 2] * geo[y, x, 5]
            cen[x, 1] = same_plane * geo[y, x, 6]
            if ranged:
                cen[x, 2], cen[x, 3] = tone[y, x, 0], tone[y, x, 1]
            else:
                cen[x, 2], cen[x, 3] = np.float32(0.0), np.float32(np.inf)
        for yy in range(max(y - radius, 0), min(y + radius + 1, H)):
            k = yy - y + radius
            for x in range(W):
                if not act[x]:
                    continue
                n = count[y, x]
                w = gauss[n, k]
                if w == 0 or rows[yy, x, 3] == 0:  # (a kept pixel's row sum is 0)
                    continue
                if not geo[y, x, 6] < np.inf:  # (a background hole: the background's sums)
                    if geo[yy, x, 6] < np.inf:
                        continue
                elif yy != y:
                    if geo[yy, x, 7] != geo[y, x, 7] or not geo[yy, x, 6] < np.inf:
                        continue
                    mx, my, mz = geo[y, x, 0], geo[y, x, 1], geo[y, x, 2]
                    if mx * geo[yy, x, 0] + my * geo[yy, x, 1] + mz * geo[yy, x, 2] < same_normal:
                        continue
                    if abs(mx * geo[yy, x, 3] + my * geo[yy, x, 4] + mz * geo[yy, x, 5] - cen[x, 0]) > cen[x, 1]:
                        continue
                    # (against the value of the pixel the row sum is centred on; a hole's guess, hole_guide's,
                    # only where this pixel is a hole too: a sample is not held apart from the guesses around it)
                    vp = cen[x, 3]
                    if vp < np.inf and (n <= 0 or count[yy, x] > 0):
                        v = vp + tone[yy, x, 1] + RANGE_TINY
                        if v < np.inf:
                            dl = cen[x, 2] - tone[yy, x, 0]
                            q = range_k * dl * dl
                            if n <= 0 and q > cut * v:
                                continue
                            w *= v / (v + q)
                acc[x, 0] += w * rows[yy, x, 0]
                acc[x, 1] += w * rows[yy, x, 1]
                acc[x, 2] += w * rows[yy, x, 2]
                acc[x, 3] += w * rows[yy, x, 3]
        for x in range(W):
            if not act[x]:
                continue
            den = acc[x, 3]
            if den > 0:
                out[y, x, 0], out[y, x, 1], out[y, x, 2] = acc[x, 0] / den, acc[x, 1] / den, acc[x, 2] / den
            else:
                out[y, x, 0], out[y, x, 1], out[y, x, 2] = img[y, x, 0], img[y, x, 1], img[y, x, 2]
                unreached[y, x] = count[y, x] <= 0
