"""Error metrics against a reference image (linear radiance, (H, W, 3))."""
from __future__ import annotations

import numpy as np

from .sampling import luminance

RELMSE_EPS = 0.01


def relmse(image, reference, eps=RELMSE_EPS):
    """Mean over pixels and channels of (x - ref)^2 / (ref^2 + eps)."""
    x = np.asarray(image, np.float64)[..., :3]
    r = np.asarray(reference, np.float64)[..., :3]
    return float(np.mean((x - r) ** 2 / (r * r + eps)))


def mean_radiance(image):
    return float(np.mean(np.asarray(image, np.float64)[..., :3]))


def hdr_flip(image, reference):
    """Mean HDR-FLIP (development tool only: needs the ``flip-evaluator`` package)."""
    import flip_evaluator  # noqa: PLC0415  (dev dependency, not bundled in the extension)

    ref = np.ascontiguousarray(np.clip(np.nan_to_num(reference[..., :3]), 0, None), np.float32)
    test = np.ascontiguousarray(np.clip(np.nan_to_num(image[..., :3]), 0, None), np.float32)
    _, mean, _ = flip_evaluator.evaluate(ref, test, "HDR", inputsRGB=False, applyMagma=False, computeMeanError=True)
    return float(mean)


def _pixel_relmse(image, reference, eps):
    """(H, W) float64: the relMSE of each pixel, its channels averaged."""
    x = np.asarray(image, np.float64)[..., :3]
    r = np.asarray(reference, np.float64)[..., :3]
    if x.shape != r.shape:
        raise ValueError(f"image {x.shape} and reference {r.shape} differ in shape")
    return np.mean((x - r) ** 2 / (r * r + eps), axis=-1)


def worst_error(image, reference, share=0.01, eps=RELMSE_EPS):
    """The error of the worst pixels: the mean, over the ``share`` of pixels with the largest
    per-pixel relMSE (``(x - ref)^2 / (ref^2 + eps)`` averaged over the channels), of that relMSE
    (at least one pixel). ``relmse`` averages the same per-pixel figure over every pixel, so a
    few pixels far off (a leak, a fireflied record) vanish in it and show here."""
    e = _pixel_relmse(image, reference, eps).ravel()
    if not 0.0 < float(share) <= 1.0:
        raise ValueError(f"share must be in (0, 1], not {share}")
    k = max(1, int(round(float(share) * e.size)))
    return float(np.mean(np.partition(e, e.size - k)[e.size - k:]))


def gaussian_blur(image, sigma):
    """``image`` (H, W, ...) blurred with a Gaussian of standard deviation ``sigma`` pixels: separable,
    the kernel cut at 4 sigma and normalized, the edges mirrored (``np.pad(mode="symmetric")``)."""
    a = np.asarray(image, np.float64)
    if sigma <= 0:
        return a.copy()
    half = max(1, int(np.ceil(4.0 * sigma)))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / float(sigma)) ** 2)
    k /= k.sum()
    for axis in (0, 1):
        pad = [(0, 0)] * a.ndim
        pad[axis] = (half, half)
        p = np.pad(a, pad, mode="symmetric")
        n = a.shape[axis]
        a = sum(w * np.take(p, np.arange(j, j + n), axis=axis) for j, w in enumerate(k))
    return a


def blotch_share(image, reference, radius=3.0, eps=RELMSE_EPS):
    """The share of the error's energy in its low frequencies, in [0, 1]: irradiance-cache blotches
    (smooth patches of wrong brightness a record wide) against noise.

    ``e = (lum(x) - lum(ref)) / sqrt(lum(ref)^2 + eps)`` is the relative luminance error per pixel
    (Rec. 709 luminance, ``sampling.luminance``), ``blur(e)`` its Gaussian blur of sigma ``radius``
    pixels (``gaussian_blur``), and the share ``sum(blur(e)^2) / sum(e^2)`` (0 where e is 0
    everywhere). White noise keeps ``sum of the kernel's squares = 1 / (4 pi sigma^2)`` of its
    energy (0.009 at 3 pixels); an error smooth over more than sigma keeps nearly all of it (~1).
    Issue 16's target for F12 ILV is at most 0.5.
    """
    x = np.asarray(image, np.float64)[..., :3]
    r = np.asarray(reference, np.float64)[..., :3]
    if x.shape != r.shape:
        raise ValueError(f"image {x.shape} and reference {r.shape} differ in shape")
    lr = luminance(r)
    e = (luminance(x) - lr) / np.sqrt(lr * lr + eps)
    energy = float(np.sum(e * e))
    if not np.isfinite(energy):
        return float("nan")  # (as relmse: a NaN or inf pixel shows in the figure)
    if energy == 0:
        return 0.0
    return float(min(1.0, np.sum(gaussian_blur(e, float(radius)) ** 2) / energy))
