"""Sampling building blocks shared by the integrator, lights and materials.

Everything works on batches: (n, 3) directions, (n,) random numbers.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

TWO_PI = 2.0 * np.pi


def dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def normalize(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-30)


def luminance(rgb):
    rgb = np.asarray(rgb)
    return rgb[..., 0] * 0.2126 + rgb[..., 1] * 0.7152 + rgb[..., 2] * 0.0722


def orthonormal_basis(n):
    """Two unit tangents (t, b) with (t, b, n) right-handed (Duff et al. 2017)."""
    sign = np.where(n[:, 2] >= 0, 1.0, -1.0).astype(n.dtype)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    bt = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return t, bt


def to_world(local, n):
    t, b = orthonormal_basis(n)
    return local[:, :1] * t + local[:, 1:2] * b + local[:, 2:3] * n


def cosine_hemisphere(u1, u2):
    """Local direction with pdf cos(theta)/pi: u1 picks the zenith ring, u2 the azimuth.

    The map is cos(theta) = sqrt(1 - u1), phi = 2 pi u2, so a regular M x N grid of
    (u1, u2) cells is the paper's M x N zenith/azimuth splitting of the hemisphere
    (equation 5) with cells of equal projected solid angle.
    """
    cos_t = np.sqrt(np.clip(1.0 - u1, 0.0, 1.0))
    sin_t = np.sqrt(np.clip(u1, 0.0, 1.0))
    phi = TWO_PI * u2
    return np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)


def uniform_cone(u1, u2, cos_max):
    """Local direction uniform in the cone cos(theta) >= cos_max around +Z; pdf 1/(2 pi (1 - cos_max))."""
    cos_t = 1.0 - u1 * (1.0 - cos_max)
    sin_t = np.sqrt(np.clip(1.0 - cos_t * cos_t, 0.0, 1.0))
    phi = TWO_PI * u2
    return np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)


def concentric_disk(u1, u2):
    """Shirley-Chiu map of the unit square to the unit disk (area preserving)."""
    a, b = 2.0 * u1 - 1.0, 2.0 * u2 - 1.0
    first = np.abs(a) > np.abs(b)
    safe_a = np.where(a == 0, 1.0, a)
    safe_b = np.where(b == 0, 1.0, b)
    r = np.where(first, a, b)
    phi = np.where(first, (np.pi / 4) * (b / safe_a), np.pi / 2 - (np.pi / 4) * (a / safe_b))
    zero = (a == 0) & (b == 0)
    r = np.where(zero, 0.0, r)
    return r * np.cos(phi), r * np.sin(phi)


def stratified_2d(n_points, nx, ny, rng, dtype=np.float32):
    """Jittered samples: (n_points, nx*ny) arrays u1, u2, one sample per cell, cell index j*ny + k."""
    j = np.repeat(np.arange(nx), ny)
    k = np.tile(np.arange(ny), nx)
    u1 = (j[None, :] + rng.random((n_points, nx * ny))) / nx
    u2 = (k[None, :] + rng.random((n_points, nx * ny))) / ny
    return u1.astype(dtype), u2.astype(dtype)


def grid_shape(count):
    """The most square nx x ny >= count grid with nx * ny == count when count is a square or 2x a square."""
    nx = int(np.floor(np.sqrt(count)))
    while count % nx:
        nx -= 1
    return nx, count // nx


# -- pixel filter -----------------------------------------------------------------
def _blackman_harris(x, width):
    """Cycles' Blackman-Harris filter: Cycles doubles the width, so the support is [-width, width] (scene/film.cpp)."""
    t = np.pi * x / width
    return 0.35875 + 0.48829 * np.cos(t) + 0.14128 * np.cos(2 * t) + 0.01168 * np.cos(3 * t)


def filter_support(width=1.5, filter_type="BLACKMAN_HARRIS"):
    """Half the pixel filter's support in pixels: width/2 for Box, width for Gaussian and
    Blackman-Harris (Cycles doubles their width)."""
    return width / 2 if filter_type == "BOX" else width


def filter_weight(x, width=1.5, filter_type="BLACKMAN_HARRIS"):
    """The 1D pixel filter (not normalised; 1 at 0) at offsets ``x`` in pixels, 0 outside its support."""
    x = np.asarray(x, np.float64)
    if filter_type == "BOX":
        f = np.ones_like(x)
    elif filter_type == "GAUSSIAN":
        f = np.exp(-2.0 * (2.0 * x / width) ** 2)  # Cycles: exp(-2 v^2), v over [-2, 2] across the doubled width
    else:
        f = _blackman_harris(x, width)
    return np.where(np.abs(x) <= filter_support(width, filter_type), f, 0.0)


def _filter_cdf(width, filter_type, n):
    """The 1D pixel filter's support sampled at ``n`` points and its normalised CDF there.

    Box covers [-width/2, width/2]; Gaussian and Blackman-Harris [-width, width] (Cycles doubles their width).
    """
    half = filter_support(width, filter_type)
    x = np.linspace(-half, half, n)
    f = filter_weight(x, width, filter_type)
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(x))])
    return x, cdf / cdf[-1]


@lru_cache(maxsize=8)
def filter_table(width=1.5, filter_type="BLACKMAN_HARRIS", size=1024):
    """Inverse CDF of the 1D pixel filter, sampled separably in x and y as Cycles does.

    Returns offsets in pixels for ``size`` evenly spaced CDF values. Box covers
    [-width/2, width/2]; Gaussian and Blackman-Harris [-width, width] (Cycles doubles their width).
    """
    x, cdf = _filter_cdf(width, filter_type, 4 * size + 1)
    targets = (np.arange(size) + 0.5) / size
    table = np.interp(targets, cdf, x).astype(np.float32)
    table.flags.writeable = False  # cached and shared: read only
    return table


@lru_cache(maxsize=8)
def pixel_taps(width=1.5, filter_type="BLACKMAN_HARRIS"):
    """The pixel filter as discrete taps over whole pixels (1D, separable; sums to 1).

    Tap k is the filter's integral over [k - 1/2, k + 1/2]: applied to an image whose pixels
    hold box-filtered values (one sample anywhere inside each pixel, the render cache's points),
    it gives about what samples drawn from the filter itself give (F12, Cycles).
    """
    half = filter_support(width, filter_type)
    radius = max(int(np.ceil(half - 0.5)), 0)
    x, cdf = _filter_cdf(width, filter_type, 8192 + 1)
    edges = np.clip(np.arange(-radius, radius + 2) - 0.5, -half, half)
    taps = np.diff(np.interp(edges, x, cdf)).astype(np.float32)
    taps.flags.writeable = False
    return taps


def sample_filter(table, u):
    """Filter offsets (pixels) for uniform numbers ``u`` in [0, 1)."""
    idx = np.minimum((u * len(table)).astype(np.int64), len(table) - 1)
    return table[idx]
