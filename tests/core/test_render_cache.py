"""Render cache building blocks (Walter et al. 1999/2002): points, reprojection, culling, filling, priority,
dithering, the display filter; and each pass's kernel against its numpy oracle (tests/core/oracles/render_cache.py).

The oracle comparisons take their points from a real session orbiting a room with a block
(disocclusions, edges, thin geometry), so every rule of the z-buffer and the depth culling is exercised.
"""
import copy

import numpy as np
import pytest

from ilv_engine.camera import generate_rays
from ilv_engine.render_cache.dither import JITTER, NOISE_TILE, error_diffusion, threshold_noise
from ilv_engine.render_cache.holes import fill_holes
from ilv_engine.render_cache.points import MAX_AGE, PointCache
from ilv_engine.render_cache.priority import (SPECULAR_MOVING, UNKNOWN_STILL, choose_samples, priority_image,
                                               specular_priority)
from ilv_engine.render_cache.reconstruction import pixel_filter
from ilv_engine.render_cache.reproject import VARIANCE_MIN_SAMPLES, Frame, reproject
from ilv_engine.scene import Camera
from ilv_engine.camera import orbit_cameras
from ilv_engine.session import ViewportSession
from oracles import render_cache as oracle
from test_session import ILV, SETTINGS, room

FIELDS = ("color", "depth", "point", "age", "weight", "count", "change", "offset", "variance")


@pytest.mark.parametrize("shape", [(1, 1), (5, 9), (13, 17), (32, 8), (70, 131)])
def test_error_diffusion_equals_the_classic_loop(shape, rng):
    v = rng.random(shape)
    np.testing.assert_array_equal(error_diffusion(v), oracle.error_diffusion(v))
    noise = threshold_noise(rng)  # (tiled: 70 x 131 spans it more than once)
    np.testing.assert_array_equal(error_diffusion(v, noise=noise), oracle.error_diffusion(v, noise=noise))
    assert noise.min() >= -JITTER / 2 and noise.max() < JITTER / 2 and noise.std() > JITTER / 4


def test_threshold_noise_breaks_the_rows_of_a_sparse_frame():
    """At 2 % of the pixels the classical loop lays its samples in rows with empty rows between (the
    per-row counts vary 1.6x their mean, empty rows 17 %); reprojected over an orbit those rows
    stacked into bands on Cornell Box 1's ceiling. The modulated threshold spreads them closer to a
    random choice (0.6-0.75x; a binomial's 0.2x), and the count still follows the values."""
    v = np.full((256, 256), 0.02)
    plain = error_diffusion(v).sum(1)
    assert plain.std() / plain.mean() > 1.2  # (the failure this guards against)
    for seed in range(3):
        m = error_diffusion(v, noise=threshold_noise(np.random.default_rng(seed)))
        rows = m.sum(1)
        assert rows.std() / rows.mean() < 0.9 and (rows == 0).mean() < 0.12
        assert m.sum() == pytest.approx(v.sum(), rel=0.08)  # (the border loses a few: choose_samples tops up)
    with pytest.raises(ValueError):
        error_diffusion(v, noise=np.zeros((48, 48)))


def test_choose_samples_gives_the_count_and_the_density(rng):
    p = np.full((64, 64), 0.25, np.float32)
    p[:, :32] = 1.0
    for count in (1, 100, 800, 4096):
        idx = choose_samples(p, count)
        assert len(idx) == count == len(np.unique(idx))
    idx = choose_samples(p, 800)
    left = (idx % 64 < 32).sum()
    assert left / (800 - left) == pytest.approx(4.0, rel=0.1)
    # spread: in a flat low-priority region few chosen pixels touch, far fewer than a random choice's
    # 2 x 32 x 31 x (100 / 1024)^2 = 19 pairs (the modulated threshold lets a few through: 3.5 on average)
    pairs = []
    for seed in range(8):
        idx = choose_samples(np.full((32, 32), 0.2, np.float32), 100, np.random.default_rng(seed))
        img = np.zeros(32 * 32, bool)
        img[idx] = True
        img = img.reshape(32, 32)
        pairs.append((img[:, 1:] & img[:, :-1]).sum() + (img[1:] & img[:-1]).sum())
    assert np.mean(pairs) < 6


def test_drawing_the_rest_ends_where_the_pixels_left_weigh_a_sliver():
    """``choose_samples``' top-up: more draws than pixels of any weight left (5 of weight 1 among
    4,000 of weight 1e-12). Batched draws land on the 5 again and again; the draw must end (it ran
    for minutes in a viewport orbit) with distinct pixels, the heavy ones among them."""
    import threading

    from ilv_engine.render_cache.priority import _draw_without_replacement

    w = np.full(4005, 1e-12)
    w[[3, 700, 1800, 2500, 4000]] = 1.0
    cdf = np.cumsum(w)
    out = []
    t = threading.Thread(target=lambda: out.append(_draw_without_replacement(cdf, 4004, 100,
                                                                             np.random.default_rng(1))), daemon=True)
    t.start()
    t.join(timeout=30)
    assert out, "the draw did not end"
    idx = out[0]
    assert len(idx) == 100 == len(np.unique(idx)) and {3, 700, 1800, 2500, 4000} <= set(idx.tolist())


def plane_points(camera, z=0.0):
    """Points of the plane z = z seen through every pixel centre of ``camera``; (H*W, 3) and pixel ids."""
    H, W = camera.height, camera.width
    yy, xx = np.mgrid[0:H, 0:W]
    o, d = generate_rays(camera, xx.ravel() + 0.5, yy.ravel() + 0.5)
    t = (z - o[:, 2]) / d[:, 2]
    return (o + d * t[:, None]).astype(np.float32), np.arange(H * W)


def test_still_camera_maps_every_point_to_its_own_pixel():
    cam = Camera.look_at((0, -3, 2), (0, 0, 0), width=24, height=16, fov_deg=50)
    pts, pix = plane_points(cam)
    cache = PointCache(1000)
    slots = cache.add(pts, np.ones((len(pts), 3), np.float32))
    f = reproject(cache, cam)
    np.testing.assert_array_equal(f.point.ravel(), slots)
    assert not f.empty.any() and (f.count == 1).all()


def test_a_known_rotation_sends_a_known_point_to_a_known_pixel():
    cam = Camera.look_at((0, -4, 0), (0, 0, 0), up=(0, 0, 1), width=21, height=21, fov_deg=60)
    # rotate the eye 90 degrees about +Z: now at (4, 0, 0) looking at the origin
    cam2 = Camera.look_at((4, 0, 0), (0, 0, 0), up=(0, 0, 1), width=21, height=21, fov_deg=60)
    cache = PointCache(4)
    cache.add(np.array([[0, 0, 0], [0, -1, 0]], np.float32), np.ones((2, 3), np.float32))
    # before the rotation both lie on the view axis: the nearer one, (0, -1, 0), wins the centre pixel
    assert reproject(cache, cam).point[10, 10] == 1
    f = reproject(cache, cam2)
    assert f.point[10, 10] == 0  # the origin stays at the centre
    # (0, -1, 0) is 1 unit to the left of the centre seen from +X: x pixel = 10.5 - 10.5 tan / tan(30)
    px = 10.5 - 10.5 * (1 / 4) / np.tan(np.radians(30))
    assert f.point[10, int(np.floor(px))] == 1


def test_depth_culling_drops_far_points_seen_through_gaps():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=16, height=16, fov_deg=40)
    near, _ = plane_points(cam, z=1.0)
    far, _ = plane_points(cam, z=-3.0)
    keep = np.ones(len(near), bool)
    keep[8 * 16 + 8] = False  # a one-pixel gap in the near layer
    cache = PointCache(1000)
    cache.add(near[keep], np.ones((keep.sum(), 3), np.float32))
    far_slot = cache.add(far[8 * 16 + 8:8 * 16 + 9], np.zeros((1, 3), np.float32))
    cache.grow_older()  # reprojected from an earlier frame (points of the last frame are never culled)
    f = reproject(cache, cam)
    assert f.point[8, 8] == -1 and far_slot[0] not in f.point
    f = fill_holes(f)
    np.testing.assert_allclose(f.color[8, 8], 1.0)  # filled from its near neighbours


@pytest.mark.parametrize("with_normals", [False, True])
def test_one_near_point_culls_a_surface_around_it_but_not_the_background(with_normals):
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=16, height=16, fov_deg=40)
    far, _ = plane_points(cam, z=-100.0)  # 105 away, 4 for the near point: its 3x3 average is 94
    near, _ = plane_points(cam, z=1.0)
    cache = PointCache(1000)
    up = np.tile(np.float32([0, 0, 1]), (len(far), 1)) if with_normals else None  # without: background
    cache.add(far, np.zeros((len(far), 3), np.float32), normal=up)
    cache.add(near[8 * 16 + 8:8 * 16 + 9], np.ones((1, 3), np.float32), normal=up[:1] if with_normals else None)
    cache.grow_older()
    f = reproject(cache, cam)
    assert f.point[8, 8] >= 0
    ring = np.ones((3, 3), bool)
    ring[1, 1] = False
    if with_normals:  # a surface: the average rule (Walter et al.) culls the 8 farther neighbours
        assert f.empty[7:10, 7:10][ring].all()
    else:  # background: only 1 of each one's 8 neighbours lies in front of it, so it stays
        assert not f.empty.any()


def test_isolated_older_points_are_ray_tested():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=16, height=16, fov_deg=40)
    pts, _ = plane_points(cam, z=0.0)
    up = np.tile(np.float32([0, 0, 1]), (len(pts), 1))
    keep = np.zeros((16, 16), bool)
    keep[2:7, 2:7] = True  # a surface: every inner point agrees with its 3x3
    keep[12, 12] = True    # a point alone among holes (a surface in front may have no points yet)
    keep = keep.ravel()
    cache = PointCache(1000)
    slots = cache.add(pts[keep], np.ones((keep.sum(), 3), np.float32), normal=up[keep])
    cache.grow_older()
    asked = []

    def occluded(camera, position, normal):
        asked.append(position.copy())
        return np.ones(len(position), bool)  # everything asked is hidden

    f = reproject(cache, cam, occluded=occluded)
    asked = np.concatenate(asked)
    lone = pts[12 * 16 + 12]
    assert any(np.allclose(a, lone) for a in asked) and f.empty[12, 12]
    assert not any(np.allclose(a, pts[4 * 16 + 4]) for a in asked) and f.point[4, 4] in slots


@pytest.mark.parametrize("ortho", [False, True])
def test_points_seen_from_behind_their_surface_are_dropped(ortho):
    # points on the plane z = 0 computed from above (normal +z): a camera below sees the other side
    scale = 4.0 if ortho else None
    above = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=16, height=16, fov_deg=40, ortho_scale=scale)
    below = Camera.look_at((0, 0, -5), (0, 0, 0), up=(0, 1, 0), width=16, height=16, fov_deg=40, ortho_scale=scale)
    assert above.is_ortho == ortho
    pts, _ = plane_points(above, z=0.0)
    cache = PointCache(1000)
    up = np.tile(np.float32([0, 0, 1]), (len(pts), 1))
    cache.add(pts, np.ones((len(pts), 3), np.float32), normal=up)
    assert not reproject(cache, above).empty.any()
    assert reproject(cache, below).empty.all()
    # points without a side (background, normal 0) are kept from both sides
    cache.clear()
    cache.add(pts, np.ones((len(pts), 3), np.float32))
    assert (~reproject(cache, below).empty).sum() > 0


def test_hole_filling_weights_and_prefilter():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=9, height=9, fov_deg=40)
    pts, _ = plane_points(cam)
    value = np.arange(81, dtype=np.float32)
    cache = PointCache(100)
    keep = np.ones(81, bool)
    keep[4 * 9 + 4] = False
    cache.add(pts[keep], np.repeat(value[keep, None], 3, 1))
    f = fill_holes(reproject(cache, cam))
    nb = value.reshape(9, 9)[3:6, 3:6]
    w = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]], np.float32)
    w[1, 1] = 0
    np.testing.assert_allclose(f.color[4, 4, 0], (nb * w).sum() / w.sum(), rtol=1e-6)
    # a 3x3 hole: its centre has no 3x3 neighbour, the 7x7 prefilter fills it
    keep = np.ones(81, bool)
    keep[[r * 9 + c for r in (3, 4, 5) for c in (3, 4, 5)]] = False
    cache = PointCache(100)
    cache.add(pts[keep], np.ones((keep.sum(), 3), np.float32))
    f = fill_holes(reproject(cache, cam))
    np.testing.assert_allclose(f.color[4, 4], 1.0)


def naive_fill(color, has):
    H, W = has.shape
    out = color.copy()
    w3 = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]], np.float64)
    for y in range(H):
        for x in range(W):
            if has[y, x]:
                continue
            for r, wt in ((1, w3), (3, np.ones((7, 7)))):
                num, den = np.zeros(3), 0.0
                for dy in range(-r, r + 1):
                    for dx in range(-r, r + 1):
                        yy, xx = y + dy, x + dx
                        if 0 <= yy < H and 0 <= xx < W and has[yy, xx]:
                            num += wt[dy + r, dx + r] * color[yy, xx]
                            den += wt[dy + r, dx + r]
                if den > 0:
                    out[y, x] = num / den
                    break
    return out


@pytest.mark.parametrize("hole_share", [0.05, 0.6, 0.97])
def test_hole_filling_matches_the_definition(hole_share, rng):
    # few holes and many (the oracle's gather and whole-image paths): both must give the definition
    H, W = 23, 31
    has = rng.random((H, W)) >= hole_share
    color = np.where(has[..., None], rng.random((H, W, 3)), 0.0).astype(np.float32)
    point = np.where(has, 0, -1)
    f = Frame(color, np.zeros((H, W), np.float32), point, np.zeros((H, W), np.uint8), np.zeros((H, W), np.float32),
              has.astype(np.int32))
    color = color + 0.01 * has[..., None]  # every point has some colour
    want = naive_fill(color, has)
    defined = want.max(axis=-1) > 0  # the 3x3 and 7x7 filters reach these
    for fill in (fill_holes, oracle.fill_holes):  # the product's kernel and its oracle
        f.color = color.copy()
        filled = fill(f).color
        np.testing.assert_allclose(filled[defined], want[defined], rtol=1e-5, atol=1e-6)
        # farther from every point (a sparse first picture) the filled region grows until it covers all
        assert (filled.max(axis=-1) > 0).all()


def test_aging_and_eviction():
    cache = PointCache(4)
    s = cache.add(np.zeros((3, 3), np.float32), np.ones((3, 3), np.float32))
    cache.grow_older(amount=100)
    cache.grow_older(s[:1], amount=200)
    assert len(cache) == 2 and not cache.alive[s[0]]
    assert (cache.age[s[1:]] == 100).all()
    # full: new points replace free slots, then the oldest
    cache.add(np.zeros((3, 3), np.float32), np.ones((3, 3), np.float32))
    assert len(cache) == 4
    assert (cache.age[cache.alive] == 0).sum() == 3


def test_priority_from_age_density_and_weight():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=8, height=8, fov_deg=40)
    pts, _ = plane_points(cam)
    cache = PointCache(100)
    w = np.ones(64, np.float32)
    w[0] = 0.5
    w[1] = 0.0
    cache.add(pts, np.ones((64, 3), np.float32), weight=w)
    cache.grow_older(amount=51)  # age 0.2
    f = reproject(cache, cam)
    f.point[7, 7] = -1  # one empty pixel in a corner, its three neighbours at priority 0.2
    f.point[2:6, 2:6] = -1  # an empty 4 x 4 region
    p = priority_image(f)
    assert p[0, 1] == 1.0                           # W = 0: maximum
    assert p[0, 0] == pytest.approx(0.4, rel=1e-5)  # age 0.2 / W 0.5
    assert p[1, 7] == pytest.approx(0.2, rel=1e-5)  # age 0.2 in a full 3x3
    assert p[4, 4] == 1.0                           # no point in its 3x3: maximum
    assert p[2, 2] == pytest.approx(1 - 5 / 9)      # the region's corner: its 3x3's emptiness
    assert p[7, 7] == pytest.approx(0.25)           # a lone hole: its 3x3's emptiness (1 - 3/4) ...
    f.point[7, 7], f.point[1, 1] = 0, -1            # ... or its neighbours' mean priority if higher:
    p = priority_image(f)                           # next to the W = 0 point (1)
    around = [p[y, x] for y in range(3) for x in range(3) if (y, x) not in ((1, 1), (2, 2))]
    assert p[1, 1] == pytest.approx(np.mean(around), rel=1e-5) and p[1, 1] > 2 / 9
    # a still camera: every pixel this view has not sampled yet gets the maximum, and a point of
    # unknown variance (fewer than VARIANCE_MIN_SAMPLES samples) at least UNKNOWN_STILL
    p = priority_image(f, still=True)
    assert p[1, 1] == 1.0 and p[4, 4] == 1.0 and p[1, 7] == pytest.approx(UNKNOWN_STILL, rel=1e-5)
    f.variance = None  # (a frame without variances: age and density alone)
    assert priority_image(f, still=True)[1, 7] == pytest.approx(0.2, rel=1e-5)
    assert MAX_AGE == 255


# -- the displayed image's pixel filter (render_cache/reconstruction.py) -------------------------
def test_pixel_taps_are_the_filter_integrated_over_whole_pixels():
    from ilv_engine.sampling import pixel_taps

    bh = pixel_taps(1.5, "BLACKMAN_HARRIS")
    assert len(bh) == 3 and bh.sum() == pytest.approx(1.0, abs=1e-6)
    assert bh[0] == pytest.approx(bh[2]) and 0.7 < bh[1] < 0.8
    assert list(pixel_taps(1.0, "BOX")) == [1.0]  # a 1-pixel box: the image as it is
    assert pixel_taps(1.5, "BOX") == pytest.approx([1 / 6, 2 / 3, 1 / 6])
    assert len(pixel_taps(3.0, "BLACKMAN_HARRIS")) == 7


def test_filtering_one_sample_pixels_brings_edges_closer_to_the_filtered_image():
    # an edge at x = 10.3 px; each pixel holds one sample taken anywhere inside it (a render-cache
    # point: 0 or 1 here), against the exact Blackman-Harris-filtered pixels (what F12 and Cycles
    # estimate): the pixel filter on the shown image more than halves the squared error
    from ilv_engine.sampling import _blackman_harris

    rng = np.random.default_rng(0)
    W, H, edge = 24, 200, 10.3
    x = np.linspace(-1.5, 1.5, 3001)
    f = _blackman_harris(x, 1.5)
    exact = np.array([np.trapz(f * (c + x >= edge), x) / np.trapz(f, x) for c in np.arange(W) + 0.5])
    sample_x = np.arange(W)[None, :] + rng.random((H, W))
    img = np.repeat((sample_x >= edge).astype(np.float32)[..., None], 3, axis=2)
    shown = pixel_filter(img, 1.5, "BLACKMAN_HARRIS")[..., 0]
    assert ((shown - exact) ** 2).mean() < 0.5 * ((img[..., 0] - exact) ** 2).mean()
    flat = np.full((6, 7, 3), 0.25, np.float32)
    assert np.allclose(pixel_filter(flat), 0.25)  # renormalised at the border
    assert pixel_filter(img, 1.0, "BOX") is img  # a one-pixel box filter leaves the image alone


# -- each pass's kernel against its numpy oracle (tests/core/oracles/render_cache.py) ------------
@pytest.fixture(scope="module")
def orbit():
    sc = room()
    c = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=64, height=48)
    cams = orbit_cameras(c, sc, 12, 40.0)
    s = ViewportSession(sc, SETTINGS, "ilv", copy.deepcopy(ILV), fraction=0.1, seed=2)
    for cam in cams[:8]:
        s.step(cam)
    return s, cams


def assert_same_frames(a, b, what=""):
    for k in FIELDS:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=f"{k} {what}")


@pytest.mark.parametrize("threads", [1, 3])
@pytest.mark.parametrize("case", ["next view", "current view", "no view id", "edit region", "orthographic"])
def test_reprojection_matches_its_oracle(orbit, case, threads):
    s, cams = orbit
    cam, view, suspect = cams[9], 10_000, None
    if case == "current view":
        cam, view = cams[7], s.view_id
    elif case == "no view id":
        view = None
    elif case == "edit region":
        region = np.zeros((cam.height, cam.width), bool)
        region[10:30, 20:50] = True
        suspect = (region, s.view_id - 2)
    elif case == "orthographic":
        cam = Camera.look_at((0.3, -0.9, 1.1), (0.0, 1.0, 0.7), width=64, height=48, ortho_scale=2.5)
    asked = []

    def occluded(camera, positions, normals):
        asked.append(positions.copy())
        return s._occluded(camera, positions, normals)

    a = oracle.reproject(s.points, cam, view=view, occluded=occluded, suspect=suspect)
    b = reproject(s.points, cam, view=view, occluded=occluded, suspect=suspect, threads=threads)
    assert (a.point >= 0).sum() > 0.3 * a.point.size
    assert_same_frames(a, b)
    assert len(asked[0]) > 0
    np.testing.assert_array_equal(asked[0], asked[1])  # the same pixels were sent to the ray test


@pytest.mark.parametrize("drop", [0.0, 0.6, 0.995])
def test_hole_filling_matches_its_oracle(orbit, drop):
    s, cams = orbit
    frame = reproject(s.points, cams[10], view=10_000)
    frame.point[np.random.default_rng(4).random(frame.point.shape) < drop] = -1
    a = oracle.fill_holes(copy.deepcopy(frame)).color
    b = fill_holes(copy.deepcopy(frame)).color
    assert np.isfinite(b).all()
    np.testing.assert_allclose(a, b, rtol=2e-3, atol=1e-6)  # float32 sums in another order
    has = frame.point >= 0
    np.testing.assert_array_equal(a[has], frame.color[has])
    np.testing.assert_array_equal(b[has], frame.color[has])


@pytest.mark.parametrize("shape, density", [((48, 64), 0.08), ((7, 300), 0.5), ((200, 3), 0.95)])
def test_error_diffusion_matches_its_oracle(shape, density, rng):
    v = np.clip(rng.random(shape) * 2 * density, 0, 1)
    np.testing.assert_array_equal(error_diffusion(v), oracle.error_diffusion(v))


@pytest.mark.parametrize("density", [0.3, 1.0, 3.0])
def test_reprojection_rules_on_random_points(density, rng):
    """Random points with few distinct depths, ages and views (ties everywhere), sparse and dense,
    random normals (facing tests, disagreeing neighbourhoods), some mixed."""
    cam = Camera.look_at((0.0, -3.0, 0.0), (0.0, 0.0, 0.0), width=40, height=30)
    n = int(density * 40 * 30)
    pc = PointCache(n + 50)
    xz = rng.uniform(-1.2, 1.2, (n, 2))
    y = rng.integers(0, 4, n) * 0.5 - 0.5  # four depths: ties
    pos = np.stack([xz[:, 0], y, xz[:, 1]], 1).astype(np.float32)
    nrm = rng.normal(size=(n, 3)).astype(np.float32)
    nrm[:, 1] = -np.abs(nrm[:, 1]) * (rng.random(n) < 0.8) + np.abs(nrm[:, 1]) * (rng.random(n) < 0.1)
    slots = pc.add(pos, rng.random((n, 3)).astype(np.float32), weight=rng.random(n).astype(np.float32),
                   normal=nrm)
    pc.age[slots] = rng.integers(0, 4, n)
    pc.view[slots] = rng.integers(5, 8, n)
    pc.mixed[slots] = rng.random(n) < 0.1
    pc.alive[slots[::17]] = False
    region = rng.random((30, 40)) < 0.3
    hide = rng.random(1 << 16) < 0.5

    def occluded(camera, positions, normals):  # a fixed pseudo-random answer per position
        key = (np.abs(positions[:, 0] * 1e4).astype(np.int64) ^ np.abs(positions[:, 2] * 1e4).astype(np.int64))
        return hide[key & 0xFFFF]

    for view in (6, None):
        for suspect in (None, (region, 7)):
            a = oracle.reproject(pc, cam, view=view, occluded=occluded, suspect=suspect, depth_tolerance=0.05)
            for threads in (1, 2, 5):  # 5: more z-buffers than runs of slots hold points
                b = reproject(pc, cam, view=view, occluded=occluded, suspect=suspect, depth_tolerance=0.05,
                              threads=threads)
                assert_same_frames(a, b, f"view={view} threads={threads}")


@pytest.mark.parametrize("width, kind", [(1.5, "BLACKMAN_HARRIS"), (2.5, "GAUSSIAN"), (3.0, "BOX")])
@pytest.mark.parametrize("shape", [(1, 1), (2, 7), (37, 53)])
def test_display_filter_matches_its_oracle(width, kind, shape, rng):
    img = (rng.random(shape + (3,)) ** 4 * 50).astype(np.float32)
    np.testing.assert_array_equal(pixel_filter(img, width, kind), oracle.pixel_filter(img, width, kind))


def test_mirror_and_glass_points_get_their_own_priority_while_the_view_moves():
    """Issue 15: a pixel seen through glass or in a mirror lags while orbiting (its colour belongs to
    the old view): in a moving view its point gets at least SPECULAR_MOVING, in a still one nothing
    changes, and the other points keep their priority."""
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=8, height=8, fov_deg=40)
    pts, _ = plane_points(cam)
    cache = PointCache(100)
    delta = np.zeros(64, bool)
    delta[:16] = True  # the first two rows: glass
    cache.add(pts, np.ones((64, 3), np.float32), delta=delta, glossy=delta)
    cache.grow_older(amount=51)  # age 0.2
    f = reproject(cache, cam)
    p = priority_image(f, use_weight=False)
    moving = specular_priority(p, f, cache, still=False)
    glass = np.zeros((8, 8), bool)
    glass[cache.delta[f.point] & (f.point >= 0)] = True
    assert glass.sum() == 16
    np.testing.assert_allclose(moving[glass], SPECULAR_MOVING)
    np.testing.assert_array_equal(moving[~glass], p[~glass])
    assert specular_priority(p, f, cache, still=True) is p


@pytest.mark.parametrize("still", [False, True])
@pytest.mark.parametrize("use_weight", [False, True])
def test_priority_image_matches_its_oracle(orbit, still, use_weight, rng):
    s, cams = orbit
    frame = reproject(s.points, cams[8], view=s.view_id + 1)
    frame.point[rng.random(frame.point.shape) < 0.2] = -1  # scattered holes as well as the disoccluded ones
    frame.age[frame.point < 0] = 255
    frame.weight[frame.point < 0] = 0
    frame.weight[rng.random(frame.point.shape) < 0.05] = 0  # W = 0 points
    assert frame.empty.mean() > 0.2 and (frame.age < 255).any()
    np.testing.assert_array_equal(priority_image(frame, use_weight=use_weight, still=still),
                                  oracle.priority_image(frame, use_weight=use_weight, still=still))
    for shape in ((1, 1), (1, 5), (4, 1)):
        small = reproject(s.points, Camera(cams[8].view_matrix, cams[8].projection_matrix, shape[1], shape[0], False))
        np.testing.assert_array_equal(priority_image(small, use_weight=use_weight, still=still),
                                      oracle.priority_image(small, use_weight=use_weight, still=still))


@pytest.mark.parametrize("dead_share", [0.0, 0.01, 0.5])
def test_point_cache_slots_and_aging_match_their_oracle(dead_share):
    def run(add, grow_older):
        cache = PointCache(5000)
        add(cache, np.zeros((5000, 3), np.float32), np.zeros((5000, 3), np.float32))
        cache.age[:] = np.random.default_rng(3).integers(0, 40, 5000)  # many equal ages
        cache.alive[np.random.default_rng(4).random(5000) < dead_share] = False
        slots = [add(cache, np.ones((k, 3), np.float32), np.ones((k, 3), np.float32)) for k in (10, 700, 3000)]
        grow_older(cache, None, 250)  # the points left from before the adds, ages 5 and up, reach MAX_AGE
        grow_older(cache, None, 1)
        grow_older(cache, slots[0][::2], 2)  # some of the newest, by slot
        return slots, cache.age.copy(), cache.alive.copy()

    (sa, aa, la) = run(oracle.add, oracle.grow_older)
    (sb, ab, lb) = run(PointCache.add, lambda c, slots, amount: c.grow_older(slots, amount))
    for x, y in zip(sa, sb):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(aa, ab)
    np.testing.assert_array_equal(la, lb)
    assert 0 < la.sum() < 5000  # some aged out
    assert (aa[sa[0][::2]] == 253).all() and (aa[sa[0][1::2]] == 251).all()


def test_point_cache_stores_match_their_oracle(rng):
    """The viewport's add (W, normal, view id) over live, dead, refined and mixed slots, and the
    resize's add (W and object ids, no view id)."""
    data = [(rng.random((k, 3), dtype=np.float32), rng.random((k, 3), dtype=np.float32),
             rng.random(k, dtype=np.float32), rng.standard_normal((k, 3)).astype(np.float32)) for k in (300, 900)]

    def run(add):
        cache = PointCache(1000)
        add(cache, np.zeros((1000, 3), np.float32), np.zeros((1000, 3), np.float32), obj=np.arange(1000))
        cache.age[:] = np.random.default_rng(3).integers(0, 40, 1000)
        cache.alive[::7] = False
        cache.mixed[::5] = True
        cache.samples[::3] = 9
        slots = [add(cache, p, r, w, view=v, normal=n) for v, (p, r, w, n) in enumerate(data, start=4)]
        p, r, w, _ = data[0]
        slots.append(add(cache, p[:50], r[:50], w[:50], np.arange(50) + 7, normal=None))
        fields = ("position", "radiance", "age", "weight", "object", "normal", "samples", "view", "mixed", "alive")
        return slots, [getattr(cache, f).copy() for f in fields]

    sa, fa = run(oracle.add)
    sb, fb = run(PointCache.add)
    for x, y in zip(sa + fa, sb + fb):
        np.testing.assert_array_equal(x, y)
    assert (fa[1] == 0).any() and (fa[7] == 5).any() and (fa[4] == -1).any() and fa[8].any()
    assert (fa[4] >= 7).sum() >= 50 and (fa[7] == -1).sum() >= 50  # the resize's object ids and view


def test_a_session_gives_the_same_frames_from_the_same_seed():
    """The render cache's passes add no randomness and no dependence on timing (one thread)."""
    sc = room()
    c = Camera.look_at((0.0, -0.95, 1.0), (0.0, 1.0, 0.7), fov_deg=70, width=40, height=30)
    cams = orbit_cameras(c, sc, 5, 20.0)

    def run():
        s = ViewportSession(sc, SETTINGS, "rc", fraction=0.1, seed=5)
        return [s.step(cam).image for cam in cams]

    for x, y in zip(run(), run()):
        np.testing.assert_array_equal(x, y)


# -- the frame's subpixel offsets and variances, the variance priority (issue 14) -----------------
def test_frame_offsets_are_where_each_point_falls_in_its_pixel(rng):
    """A point thrown through a random spot of each pixel: the frame gives that spot back; holes 0.5."""
    cam = Camera.look_at((0, -3, 2), (0, 0, 0), width=24, height=16, fov_deg=50)
    H, W = cam.height, cam.width
    yy, xx = np.mgrid[0:H, 0:W]
    spot = rng.uniform(0.05, 0.95, (H, W, 2)).astype(np.float32)
    o, d = generate_rays(cam, xx.ravel() + spot[..., 0].ravel(), yy.ravel() + spot[..., 1].ravel())
    t = -o[:, 2] / d[:, 2]
    cache = PointCache(1000)
    cache.add((o + d * t[:, None]).astype(np.float32)[:-5], np.ones((H * W - 5, 3), np.float32))
    f = reproject(cache, cam)
    has = ~f.empty
    assert has.sum() == H * W - 5
    np.testing.assert_allclose(f.offset[has], spot[has], atol=2e-3)
    assert (f.offset[~has] == 0.5).all() and (f.variance == -1).all()  # one sample each: unknown


def test_frame_variance_is_the_relative_variance_of_the_mean(rng):
    cam = Camera.look_at((0, -3, 2), (0, 0, 0), width=24, height=16, fov_deg=50)
    pts, _ = plane_points(cam)
    cache = PointCache(1000)
    slots = cache.add(pts, np.full((len(pts), 3), 0.5, np.float32))
    n = rng.integers(0, 2 * VARIANCE_MIN_SAMPLES, len(pts))
    cache.samples[slots] = n
    cache.m2 = np.zeros(cache.capacity, np.float32)  # the cache's Welford sums (set here by hand)
    cache.m2[slots] = rng.random(len(pts)).astype(np.float32)
    f = reproject(cache, cam)
    var = f.variance.ravel()
    ok = n >= VARIANCE_MIN_SAMPLES  # (fewer: unknown)
    assert 0 < ok.mean() < 1
    expect = cache.m2[slots][ok] / (n[ok] * (n[ok] - 1)) / (0.5 ** 2 + 0.01)
    np.testing.assert_allclose(var[ok], expect, rtol=1e-5)
    assert (var[~ok] == -1).all()
    np.testing.assert_array_equal(f.variance, oracle.reproject(cache, cam).variance)
    del cache.m2  # a cache without variances: every pixel unknown
    assert (reproject(cache, cam).variance == -1).all()


@pytest.mark.parametrize("threads", [1, 3])
def test_reprojection_offsets_and_variances_match_their_oracle(orbit, threads, rng):
    s, cams = orbit
    points = copy.deepcopy(s.points)
    points.samples[:] = rng.integers(0, 2 * VARIANCE_MIN_SAMPLES, points.capacity)
    points.m2 = (rng.random(points.capacity) * 0.1).astype(np.float32)
    a = oracle.reproject(points, cams[9], view=10_000)
    b = reproject(points, cams[9], view=10_000, threads=threads)
    assert (b.variance >= 0).mean() > 0.2 and ((b.offset > 0) & (b.offset < 1)).all()
    assert_same_frames(a, b)


def test_noisy_points_get_priority_up_to_one():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=8, height=8, fov_deg=40)
    pts, _ = plane_points(cam)
    cache = PointCache(100)
    cache.add(pts, np.ones((64, 3), np.float32))
    cache.grow_older(amount=51)  # age 0.2
    f = reproject(cache, cam)
    f.variance = np.full((8, 8), -1.0, np.float32)
    f.variance[1, 1] = 0.05 ** 2    # 5 % relative error of the mean: half way to the maximum
    f.variance[1, 4] = 0.5          # far beyond 10 %: the maximum
    f.variance[1, 6] = 0.01 ** 2    # 1 %: below the age's 0.2, nothing changes
    f.variance[6, 6] = 0.0          # converged: nothing changes
    p = priority_image(f, use_weight=False)
    assert p[1, 1] == pytest.approx(0.5, rel=1e-5) and p[1, 4] == 1.0
    assert p[1, 6] == pytest.approx(0.2, rel=1e-5) and p[6, 6] == pytest.approx(0.2, rel=1e-5)
    assert p[4, 1] == pytest.approx(0.2, rel=1e-5)  # unknown (-1): age alone
    np.testing.assert_array_equal(p, oracle.priority_image(f, use_weight=False))
    f.variance = None
    assert priority_image(f, use_weight=False)[1, 4] == pytest.approx(0.2, rel=1e-5)


@pytest.mark.parametrize("still", [False, True])
def test_priority_image_with_variances_matches_its_oracle(orbit, still, rng):
    s, cams = orbit
    frame = reproject(s.points, cams[8], view=s.view_id + 1)
    frame.point[rng.random(frame.point.shape) < 0.2] = -1
    frame.variance = np.where(rng.random(frame.point.shape) < 0.5, -1.0,
                              rng.random(frame.point.shape) ** 4 * 0.05).astype(np.float32)
    a = priority_image(frame, use_weight=True, still=still, edges=0.3, change=0.5, points=s.points)
    np.testing.assert_array_equal(a, oracle.priority_image(frame, use_weight=True, still=still, edges=0.3,
                                                           change=0.5, points=s.points))
    assert (a > priority_image(frame, still=still, edges=0.3, change=0.5, points=s.points,
                               variance=np.full(frame.point.shape, -1, np.float32))).any()


def _choose_samples_numpy(priority, count, rng):
    """``choose_samples`` as numpy steps (its form before the fused kernels): the reference its kernels
    must give the same samples as (numpy's sums, ``np.cumsum``, the same draws of ``rng``)."""
    H, W = priority.shape
    count = int(min(max(count, 0), H * W))
    if count == 0:
        return np.zeros(0, np.int64)
    p = priority.astype(np.float64)
    total = p.sum()
    if total <= 0:
        p = np.ones_like(p)
        total = p.sum()
    scale = count / total
    for _ in range(8):
        got = np.minimum(p * scale, 1.0).sum()
        if got >= count * 0.999 or got >= (p > 0).sum():
            break
        scale *= count / max(got, 1e-12)
    noise = rng.random((NOISE_TILE, NOISE_TILE)) * JITTER - JITTER / 2  # (the threshold's noise, drawn first)
    idx = np.flatnonzero(oracle.error_diffusion(np.minimum(p * scale, 1.0), noise=noise))
    if len(idx) > count:
        idx = rng.choice(idx, count, replace=False)
    elif len(idx) < count:
        rest = np.setdiff1d(np.arange(H * W), idx)
        w = p.ravel()[rest] + 1e-12
        k = count - len(idx)
        if 2 * k > len(rest):
            extra = rng.choice(rest, k, replace=False, p=w / w.sum())
        else:
            cdf, taken, out = np.cumsum(w), np.zeros(len(rest), bool), []
            while k > 0:
                j = np.minimum(np.searchsorted(cdf, rng.random(2 * k + 8) * cdf[-1], side="right"), len(rest) - 1)
                j = j[~taken[j]]
                _, first = np.unique(j, return_index=True)
                j = j[np.sort(first)][:k]
                taken[j] = True
                out.append(j)
                k -= len(j)
            extra = rest[np.concatenate(out)]
        idx = np.concatenate([idx, extra])
    return np.sort(idx)


@pytest.mark.parametrize("shape", [(1, 1), (3, 5), (4, 6), (7, 3), (9, 130), (61, 47)])
def test_choose_samples_equals_its_numpy_steps(shape, rng):
    """The fused kernels (numpy's summation order, the wavefront diffusion, the running sum of the
    unchosen pixels) choose exactly the samples of the numpy steps: sparse and dense counts, values
    that saturate, zero priorities, an all-zero image."""
    H, W = shape
    images = [rng.random(shape).astype(np.float32), (rng.random(shape) ** 8).astype(np.float32),
              np.zeros(shape, np.float32), np.where(rng.random(shape) < 0.5, 0, 1).astype(np.float32)]
    images[1][0, 0] = 1.0
    for p in images:
        for count in sorted({1, 2, 5, H * W // 7, H * W // 2, H * W - 1, H * W}):
            a = choose_samples(p, count, np.random.default_rng(count))
            b = _choose_samples_numpy(p, count, np.random.default_rng(count))
            np.testing.assert_array_equal(a, b)
            assert len(a) == min(max(count, 0), H * W)


def test_choose_samples_on_a_frame_equals_its_numpy_steps(orbit):
    """A real frame's priority image (the orbit's points seen from a moved camera): the kernel's
    samples are the numpy steps' at a frame's counts."""
    s, cams = orbit
    p = priority_image(reproject(s.points, cams[8], view=s.view_id + 1))
    assert 0 < p.mean() < 1
    for count in (16, 200, 1500):
        np.testing.assert_array_equal(choose_samples(p, count, np.random.default_rng(7)),
                                      _choose_samples_numpy(p, count, np.random.default_rng(7)))


@pytest.mark.parametrize("shape", [(4, 1), (4, 5), (5, 6), (6, 7), (8, 6), (11, 3), (2, 40), (3, 64)])
def test_error_diffusion_wavefront_edges_equal_the_classic_loop(shape, rng):
    """The four-row wavefront's start, end and last group of fewer rows, and images narrower than it."""
    for scale in (1.0, 0.05):
        v = rng.random(shape) * scale
        np.testing.assert_array_equal(error_diffusion(v), oracle.error_diffusion(v))
