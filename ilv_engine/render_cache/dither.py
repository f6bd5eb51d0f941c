"""Floyd-Steinberg error diffusion (Floyd & Steinberg 1976): the samples of a frame (Walter et al. 1999, section 5).

The classical loop, left to right and top to bottom: each pixel adds its value and the errors of
(x-1, y-1), (x, y-1), (x+1, y-1) (weights 1/16, 5/16, 3/16) and of (x-1, y) (7/16), in that order,
thresholds, and passes its own error on. The test oracle is that loop in plain Python
(``tests/core/oracles/render_cache.py``).

The kernel (``jit``) computes exactly that loop, four rows at a time along a wavefront: pixel (x, y)
needs (x+1, y-1) and (x-1, y) only, so row y + 1 two pixels behind row y runs beside it. Each pixel
adds the same terms in the same order (the same bits as one row after another), and the four
rows' chains of dependent additions overlap instead of waiting on each other.
``diffuse_samples`` scales the values in the same sweep and lists the chosen pixels (the frame's
sample choice, ``priority.choose_samples``): no image-sized temporaries. The frame's choice
modulates the threshold with noise (``threshold_noise``): at a moving frame's densities the
classical loop lays its samples in rows.
"""
from __future__ import annotations

import numpy as np

from .. import jit

ROWS = 4  # rows diffused side by side (``_diffuse_kernel``'s four chains)
NOISE_TILE = 64  # the side of ``threshold_noise``'s table (a power of two: its pixels repeat every 64)
JITTER = 0.25    # ``threshold_noise``'s default amplitude: thresholds uniform in [0.375, 0.625)


def error_diffusion(values, threshold=0.5, noise=None):
    """Binary image (H, W) bool from values in [0, 1] by Floyd-Steinberg error diffusion; ``noise``
    (optional): the threshold's modulation (``threshold_noise``)."""
    v = np.ascontiguousarray(values, np.float64)
    out = np.empty(v.shape, bool)
    _diffuse_kernel(v, 1.0, np.inf, float(threshold), _noise_table(noise), out, np.empty(v.size, np.int64))
    return out


def diffuse_samples(values, scale=1.0, cap=np.inf, threshold=0.5, noise=None):
    """``error_diffusion`` of min(values * scale, cap) (each value as float64, as numpy's
    ``np.minimum(values.astype(np.float64) * scale, cap)`` gives it), and the flat indices of its
    chosen pixels in increasing order: ``(mask, indices)``."""
    v = values if values.flags.c_contiguous else np.ascontiguousarray(values)
    out = np.empty(v.shape, bool)
    idx = np.empty(v.size, np.int64)
    n = _diffuse_kernel(v, float(scale), float(cap), float(threshold), _noise_table(noise), out, idx)
    return out, idx[:n]


def threshold_noise(rng, amplitude=JITTER):
    """(NOISE_TILE, NOISE_TILE) float64 uniform in [-amplitude / 2, amplitude / 2) from ``rng``: the
    threshold of pixel (x, y) is ``threshold + noise[y % NOISE_TILE, x % NOISE_TILE]``. At the low
    densities of a moving frame (1-2 % of the pixels), plain error diffusion lays its samples in
    regular rows and diagonal chains ("worms", Ulichney 1987, chapter 8), and a frame after frame
    the same ones; reprojected, they stack into bands of points with empty rows between, which the
    reconstruction shows as bands. A random threshold (Ulichney's threshold modulation, Knuth 1987)
    breaks the chains and changes from frame to frame, while the diffused error still makes the
    number of samples follow the values."""
    return rng.random((NOISE_TILE, NOISE_TILE)) * float(amplitude) - 0.5 * float(amplitude)


def _noise_table(noise):
    if noise is None:
        return _NO_NOISE
    t = np.ascontiguousarray(noise, np.float64)
    if t.ndim != 2 or t.shape[0] != t.shape[1] or t.shape[0] & (t.shape[0] - 1):
        raise ValueError(f"error diffusion: a noise table of shape {t.shape}; a square of a power of two expected")
    return t


_NO_NOISE = np.zeros((1, 1))


@jit.helper
def _diffuse_pixel(v, scale, cap, threshold, noise, y, x, W, prev, cur, left, out, hits, n):
    """Pixel (x, y): its value and the four incoming errors added in the classical order, against the
    threshold plus its ``noise`` (a square table of a power-of-two side, repeated); writes its error
    to ``cur`` and, when chosen, lists it in ``hits`` (branch-free: always written, counted when
    chosen). Returns (its error, the hits so far)."""
    val = (min(v[y, x] * scale, cap) * 1.0 + prev[x] * (1.0 / 16) + prev[x + 1] * (5.0 / 16)
           + prev[x + 2] * (3.0 / 16) + left * (7.0 / 16))
    m = noise.shape[0] - 1
    hit = val >= threshold + noise[y & m, x & m]
    out[y, x] = hit
    e = val - (1.0 if hit else 0.0)
    cur[x + 1] = e
    hits[n] = y * W + x
    return e, n + (1 if hit else 0)


@jit.kernel
def _diffuse_kernel(v, scale, cap, threshold, noise, out, idx):
    """Error diffusion of min(v * scale, cap) into ``out``; the chosen flat indices, in order, into
    ``idx``; returns their count. Rows in groups of four, row r of a group 2 r pixels behind the
    first (the wavefront: a start, a middle where all four rows step with no test, an end); each
    row's errors in a ring of five rows (a zero at each end). A last group of fewer rows, or an
    image narrower than the wavefront, takes the same steps with a test for each row."""
    H, W = v.shape
    err = np.zeros((ROWS + 1, W + 2))  # the errors of row y in slot y % 5 (row -1: slot 4, zeros)
    hits = np.empty((ROWS, W + 1), np.int64)  # a group's chosen pixels, row by row
    lag = 2 * (ROWS - 1)
    n = 0
    for y0 in range(0, H, ROWS):
        rows = min(ROWS, H - y0)
        e0 = e1 = e2 = e3 = 0.0
        n0 = n1 = n2 = n3 = 0
        p0, c0 = err[(y0 + 4) % 5], err[y0 % 5]
        p1, c1 = c0, err[(y0 + 1) % 5]
        p2, c2 = c1, err[(y0 + 2) % 5]
        p3, c3 = c2, err[(y0 + 3) % 5]
        h0, h1, h2, h3 = hits[0], hits[1], hits[2], hits[3]
        if rows == ROWS and W >= lag:
            for t in range(lag):
                e0, n0 = _diffuse_pixel(v, scale, cap, threshold, noise, y0, t, W, p0, c0, e0, out, h0, n0)
                if t >= 2:
                    e1, n1 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 1, t - 2, W, p1, c1, e1, out, h1, n1)
                if t >= 4:
                    e2, n2 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 2, t - 4, W, p2, c2, e2, out, h2, n2)
            for t in range(lag, W):
                e0, n0 = _diffuse_pixel(v, scale, cap, threshold, noise, y0, t, W, p0, c0, e0, out, h0, n0)
                e1, n1 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 1, t - 2, W, p1, c1, e1, out, h1, n1)
                e2, n2 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 2, t - 4, W, p2, c2, e2, out, h2, n2)
                e3, n3 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 3, t - 6, W, p3, c3, e3, out, h3, n3)
            for t in range(W, W + lag):
                if t < W + 2:
                    e1, n1 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 1, t - 2, W, p1, c1, e1, out, h1, n1)
                if t < W + 4:
                    e2, n2 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 2, t - 4, W, p2, c2, e2, out, h2, n2)
                e3, n3 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 3, t - 6, W, p3, c3, e3, out, h3, n3)
        else:
            for t in range(W + 2 * (rows - 1)):
                if t < W:
                    e0, n0 = _diffuse_pixel(v, scale, cap, threshold, noise, y0, t, W, p0, c0, e0, out, h0, n0)
                if rows > 1 and 2 <= t < W + 2:
                    e1, n1 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 1, t - 2, W, p1, c1, e1, out, h1, n1)
                if rows > 2 and 4 <= t < W + 4:
                    e2, n2 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 2, t - 4, W, p2, c2, e2, out, h2, n2)
                if rows > 3 and 6 <= t:
                    e3, n3 = _diffuse_pixel(v, scale, cap, threshold, noise, y0 + 3, t - 6, W, p3, c3, e3, out, h3, n3)
        idx[n:n + n0] = h0[:n0]
        n += n0
        idx[n:n + n1] = h1[:n1]
        n += n1
        idx[n:n + n2] = h2[:n2]
        n += n2
        idx[n:n + n3] = h3[:n3]
        n += n3
    return n
