"""Render cache building blocks (Walter et al. 1999/2002): points, reprojection, culling, filling, priority, dithering."""
import numpy as np
import pytest

from ilv_engine import jit
from ilv_engine.camera import generate_rays
from ilv_engine.render_cache.dither import error_diffusion
from ilv_engine.render_cache.points import MAX_AGE, PointCache
from ilv_engine.render_cache.priority import choose_samples, priority_image
from ilv_engine.render_cache.reproject import fill_holes, reproject
from ilv_engine.scene import Camera


@pytest.fixture(autouse=True, params=["numpy", "compiled"])
def form(request):
    """Every test here runs on both forms of the passes (``ilv_engine.jit``)."""
    if request.param == "compiled":
        assert jit.available(), jit.status()  # numba is in requirements-dev.txt
    with jit.use(request.param == "compiled"):
        yield request.param


def classic_floyd_steinberg(v, threshold=0.5):
    v = v.astype(np.float64).copy()
    H, W = v.shape
    out = np.zeros((H, W), bool)
    for y in range(H):
        for x in range(W):
            on = v[y, x] >= threshold
            out[y, x] = on
            e = v[y, x] - on
            if x + 1 < W:
                v[y, x + 1] += e * 7 / 16
            if y + 1 < H:
                if x > 0:
                    v[y + 1, x - 1] += e * 3 / 16
                v[y + 1, x] += e * 5 / 16
                if x + 1 < W:
                    v[y + 1, x + 1] += e * 1 / 16
    return out


@pytest.mark.parametrize("shape", [(1, 1), (5, 9), (13, 17), (32, 8)])
def test_wavefront_diffusion_equals_the_classic_loop(shape, rng):
    v = rng.random(shape)
    np.testing.assert_array_equal(error_diffusion(v), classic_floyd_steinberg(v))


def test_choose_samples_gives_the_count_and_the_density(rng):
    p = np.full((64, 64), 0.25, np.float32)
    p[:, :32] = 1.0
    for count in (1, 100, 800, 4096):
        idx = choose_samples(p, count)
        assert len(idx) == count == len(np.unique(idx))
    idx = choose_samples(p, 800)
    left = (idx % 64 < 32).sum()
    assert left / (800 - left) == pytest.approx(4.0, rel=0.1)
    # spread: no two chosen pixels adjacent in a flat low-priority region
    idx = choose_samples(np.full((32, 32), 0.2, np.float32), 100)
    img = np.zeros(32 * 32, bool)
    img[idx] = True
    img = img.reshape(32, 32)
    assert not (img[:, 1:] & img[:, :-1]).any()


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
    # few holes take the gather path, many the whole-image filters: both must give the definition
    from ilv_engine.render_cache.reproject import Frame

    H, W = 23, 31
    has = rng.random((H, W)) >= hole_share
    color = np.where(has[..., None], rng.random((H, W, 3)), 0.0).astype(np.float32)
    point = np.where(has, 0, -1)
    f = Frame(color, np.zeros((H, W), np.float32), point, np.zeros((H, W), np.uint8), np.zeros((H, W), np.float32),
              has.astype(np.int32))
    color = color + 0.01 * has[..., None]  # every point has some colour
    f.color = color.copy()
    filled = fill_holes(f).color
    want = naive_fill(color, has)
    defined = want.max(axis=-1) > 0  # the 3x3 and 7x7 filters reach these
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
    # a still camera: every pixel this view has not sampled yet gets the maximum
    p = priority_image(f, still=True)
    assert p[1, 1] == 1.0 and p[4, 4] == 1.0 and p[1, 7] == pytest.approx(0.2, rel=1e-5)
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
    from ilv_engine.render_cache.reconstruction import pixel_filter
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
