"""Sampling building blocks: hemisphere, cone, disk, pixel filter, grids."""
import numpy as np
import pytest

from ilv_engine.sampling import (concentric_disk, cosine_hemisphere, filter_table, grid_shape, orthonormal_basis,
                                 sample_filter, stratified_2d, to_world, uniform_cone)


def test_cosine_hemisphere_unit_upper_and_mean_cos():
    rng = np.random.default_rng(0)
    n = 40000
    w = cosine_hemisphere(rng.random(n), rng.random(n))
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, atol=1e-12)
    assert np.all(w[:, 2] >= 0)
    # pdf cos/pi: E[cos] = 2/3, Var[cos] = 1/2 - 4/9 = 1/18; 5 standard errors
    se = np.sqrt(1 / 18 / n)
    assert abs(w[:, 2].mean() - 2 / 3) < 5 * se
    # E[cos^2] = 1/2 (Var[cos^2] = 1/3 - 1/4)
    assert abs((w[:, 2] ** 2).mean() - 0.5) < 5 * np.sqrt((1 / 3 - 1 / 4) / n)
    # azimuth uniform: E[x] = E[y] = 0
    assert abs(w[:, 0].mean()) < 5 * np.sqrt(1 / 6 / n)
    assert abs(w[:, 1].mean()) < 5 * np.sqrt(1 / 6 / n)


def test_cosine_hemisphere_grid_cells_are_zenith_azimuth_cells():
    """Cell (j, k) of an M x N grid lands in zenith ring j (sin^2 theta in [j/M, (j+1)/M)) and azimuth sector k."""
    M, N = 8, 16
    rng = np.random.default_rng(1)
    j = np.repeat(np.arange(M), N * 20)
    k = np.tile(np.repeat(np.arange(N), 20), M)
    u1 = (j + 0.01 + 0.98 * rng.random(len(j))) / M
    u2 = (k + 0.01 + 0.98 * rng.random(len(k))) / N
    w = cosine_hemisphere(u1, u2)
    sin2 = 1.0 - w[:, 2] ** 2
    phi = np.mod(np.arctan2(w[:, 1], w[:, 0]), 2 * np.pi)
    ring = np.floor(sin2 * M).astype(int)
    sector = np.floor(phi / (2 * np.pi) * N).astype(int)
    np.testing.assert_array_equal(ring, j)
    np.testing.assert_array_equal(sector, k)
    assert len(set(zip(ring.tolist(), sector.tolist()))) == M * N
    # the cells have equal projected solid angle pi/(M N): ring edges at sin^2 = j/M
    edges = np.sqrt(1 - np.arange(M + 1) / M)  # cos theta at the ring edges
    proj = np.pi * (edges[:-1] ** 2 - edges[1:] ** 2) / N
    np.testing.assert_allclose(proj, np.pi / (M * N), rtol=1e-12)
    np.testing.assert_allclose(cosine_hemisphere(np.array([0.0]), np.array([0.0])), [[0, 0, 1]], atol=1e-12)


@pytest.mark.parametrize("cos_max", [0.0, 0.5, 0.99])
def test_uniform_cone_stays_in_cone_and_is_uniform(cos_max):
    rng = np.random.default_rng(2)
    n = 20000
    w = uniform_cone(rng.random(n), rng.random(n), cos_max)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, atol=1e-12)
    assert np.all(w[:, 2] >= cos_max - 1e-12)
    # uniform in solid angle: cos theta uniform on [cos_max, 1]
    width = 1 - cos_max
    se = width / np.sqrt(12 * n)
    assert abs(w[:, 2].mean() - (1 + cos_max) / 2) < 5 * se
    frac_low = np.mean(w[:, 2] < cos_max + width / 2)
    assert abs(frac_low - 0.5) < 5 * np.sqrt(0.25 / n)


def test_concentric_disk_inside_and_area_uniform():
    rng = np.random.default_rng(3)
    n = 40000
    x, y = concentric_disk(rng.random(n), rng.random(n))
    r2 = x * x + y * y
    assert np.all(r2 <= 1 + 1e-12)
    sig = np.sqrt(n * 0.25 * 0.75)
    for qx in (1, -1):
        for qy in (1, -1):
            count = np.sum((np.sign(x) == qx) & (np.sign(y) == qy))
            assert abs(count - n / 4) < 5 * sig
    # area density: P(r < 1/2) = 1/4, P(r < sqrt(1/2)) = 1/2
    assert abs(np.mean(r2 < 0.25) - 0.25) < 5 * np.sqrt(0.25 * 0.75 / n)
    assert abs(np.mean(r2 < 0.5) - 0.5) < 5 * np.sqrt(0.25 / n)
    # the centre of the square is the centre of the disk, the square's corners its rim
    cx, cy = concentric_disk(np.array([0.5, 1.0, 0.0]), np.array([0.5, 1.0, 0.0]))
    np.testing.assert_allclose([cx[0], cy[0]], [0, 0], atol=1e-12)
    np.testing.assert_allclose(cx[1:] ** 2 + cy[1:] ** 2, 1.0, atol=1e-12)


def test_concentric_disk_regular_grid_is_equal_area():
    """A regular grid of the square maps to cells of equal area: counts in 8 sectors x 4 rings are equal."""
    g = 256
    u = (np.arange(g) + 0.5) / g
    u1, u2 = np.meshgrid(u, u)
    x, y = concentric_disk(u1.ravel(), u2.ravel())
    sector = np.floor(np.mod(np.arctan2(y, x), 2 * np.pi) / (np.pi / 4)).astype(int)
    ring = np.floor((x * x + y * y) * 4).astype(int)  # equal-area rings
    counts = np.bincount(sector * 4 + ring, minlength=32)
    expected = g * g / 32
    assert np.all(np.abs(counts - expected) < 0.03 * expected)


def bh(x, width=1.5):
    t = np.pi * x / width
    return 0.35875 + 0.48829 * np.cos(t) + 0.14128 * np.cos(2 * t) + 0.01168 * np.cos(3 * t)


def test_filter_table_blackman_harris_shape():
    size = 1024
    t = filter_table(1.5, "BLACKMAN_HARRIS", size)
    assert t.shape == (size,) and t.dtype == np.float32
    assert np.all(t >= -1.5) and np.all(t <= 1.5)
    assert np.all(np.diff(t) >= 0)
    np.testing.assert_allclose(t + t[::-1], 0.0, atol=2e-3)  # symmetric
    # the table is the inverse CDF at (i + 1/2)/size: a histogram of it is the filter shape
    edges = np.linspace(-1.5, 1.5, 16)
    counts = np.histogram(t, edges)[0]
    xs = np.linspace(-1.5, 1.5, 300001)
    f = bh(xs)
    cdf = np.concatenate([[0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(xs))])
    cdf /= cdf[-1]
    expected = size * np.diff(np.interp(edges, xs, cdf))
    assert np.all(np.abs(counts - expected) <= 1.5), (counts, expected)
    # the pixel-space spread: Var of the normalized filter
    var = np.sum(xs * xs * f) / np.sum(f)
    assert abs(np.mean(t.astype(np.float64) ** 2) - var) < 0.01 * var
    # most weight within the central pixel, a little beyond one pixel
    assert 0.4 < np.mean(np.abs(t) < 0.5) < 0.8


def test_filter_table_box_and_gaussian():
    box = filter_table(1.0, "BOX", 1000)
    np.testing.assert_allclose(box, (np.arange(1000) + 0.5) / 1000 - 0.5, atol=1e-5)
    g = filter_table(1.5, "GAUSSIAN", 1024)
    assert np.all(np.abs(g) <= 1.5)
    np.testing.assert_allclose(g + g[::-1], 0.0, atol=2e-3)


def test_sample_filter_lookup():
    t = filter_table(1.5)
    u = np.array([0.0, 0.5 / len(t), 0.999999, 0.5])
    np.testing.assert_array_equal(sample_filter(t, u), [t[0], t[0], t[-1], t[len(t) // 2]])
    rng = np.random.default_rng(5)
    s = sample_filter(t, rng.random(20000))
    assert abs(s.mean()) < 5 * s.std() / np.sqrt(len(s))


@pytest.mark.parametrize("count,shape", [(1, (1, 1)), (2, (1, 2)), (4, (2, 2)), (7, (1, 7)), (8, (2, 4)),
                                         (12, (3, 4)), (16, (4, 4)), (18, (3, 6)), (32, (4, 8)), (64, (8, 8))])
def test_grid_shape(count, shape):
    assert grid_shape(count) == shape


def test_grid_shape_is_most_square_exact_factorization():
    for count in range(1, 200):
        nx, ny = grid_shape(count)
        assert nx * ny == count and nx <= ny
        best = max(a for a in range(1, count + 1) if count % a == 0 and a * a <= count)
        assert nx == best


def test_stratified_2d_one_sample_per_cell():
    rng = np.random.default_rng(6)
    u1, u2 = stratified_2d(3, 4, 5, rng)
    assert u1.shape == (3, 20)
    cell = np.floor(u1 * 4).astype(int) * 5 + np.floor(u2 * 5).astype(int)
    np.testing.assert_array_equal(cell, np.tile(np.arange(20), (3, 1)))


def test_orthonormal_basis_and_to_world():
    rng = np.random.default_rng(7)
    n = rng.normal(size=(500, 3))
    n[:3] = [[0, 0, 1], [0, 0, -1], [1, 0, 0]]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t, b = orthonormal_basis(n)
    for a in (t, b):
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, n), 0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,ij->i", b, n), 0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, b), 0, atol=1e-9)
    np.testing.assert_allclose(np.cross(t, b), n, atol=1e-9)  # right-handed
    local = cosine_hemisphere(rng.random(500), rng.random(500))
    w = to_world(local, n)
    np.testing.assert_allclose(np.einsum("ij,ij->i", w, n), local[:, 2], atol=1e-9)
